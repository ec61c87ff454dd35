"""The board's line protocol: what ``discomfort_button.ino`` prints, and `LineParser`, which turns
its bytes into readings and counts everything else it drops.

The sketch prints one ASCII line per sample at 100 Hz, 115200 baud::

    t_ms,adc\\r\\n          e.g. 123450,512   (millis() since reset, 10-bit ADC 0-1023)

Lines starting with ``#`` are comments (the sketch prints a banner after reset).
"""

from __future__ import annotations

import re

#: The firmware's serial settings and ADC range.
BAUDRATE = 115200
ADC_MAX = 1023
T_MS_MAX = 2 ** 32 - 1          # millis() is an unsigned long: it wraps after 49.7 days
#: Longest line kept (bytes, without the terminator); ``4294967295,1023`` is 15.
MAX_LINE = 64
_TERMINATOR = re.compile(rb"[\r\n]")
_INTEGER = re.compile(r"[+-]?[0-9]+")


class LineParser:
    """Bytes from the board -> valid ``(t_ms, adc)`` readings; everything else dropped, counted.

    Lines end at ``\\r`` or ``\\n`` (blank lines are ignored). A line is valid when it is ASCII,
    has exactly two comma-separated integer fields, ``0 <= adc <= 1023``,
    ``0 <= t_ms <= 2**32 - 1`` and ``t_ms`` does not go backwards by more than
    ``backwards_ms`` (a corrupted or stale line). ``rebase_after`` consecutive, mutually
    consistent backward readings are taken as a restarted board (a new time base) and accepted.
    The first line after `restart` (a port just opened) may be a tail and is dropped
    (``partial``); lines longer than ``max_line`` bytes are discarded up to their end
    (``overlong``), so the buffer never grows past ``max_line``.

    Feeding the same bytes in any chunking gives the same readings and the same counts.

    >>> p = LineParser(skip_first=False)
    >>> p.feed(b"# banner\\r\\n10,512\\r\\n20,5x\\r\\n30,2000\\r\\n40,")
    [(10, 512)]
    >>> p.feed(b"7\\r\\n")
    [(40, 7)]
    >>> p.lines_ok, {k: n for k, n in p.dropped.items() if n}
    (2, {'comment': 1, 'not_integer': 1, 'adc_range': 1})
    """

    REASONS = ("partial", "overlong", "not_ascii", "comment", "fields", "not_integer",
               "adc_range", "t_range", "t_backwards")

    def __init__(self, max_line=MAX_LINE, skip_first=True, backwards_ms=100, rebase_after=5):
        self.max_line = int(max_line)
        self.backwards_ms = int(backwards_ms)
        self.rebase_after = int(rebase_after)
        self.lines_ok = 0
        self.dropped = dict.fromkeys(self.REASONS, 0)   # every key exists: safe to copy from
        self.rebased = 0                                 # another thread at any time
        self.bytes = 0
        self._buf = b""
        self._discarding = False
        self._skip_first = bool(skip_first)
        self._last_t = None
        self._chain = None            # (last t, length) of consecutive backward readings

    def restart(self, skip_first=True):
        """A new connection: forget the partial line and the time base, keep the counts."""
        self._buf = b""
        self._discarding = False
        self._skip_first = bool(skip_first)
        self._last_t = None
        self._chain = None

    def feed(self, data):
        """Take some bytes; return the valid readings completed by them, oldest first."""
        self.bytes += len(data)
        parts = _TERMINATOR.split(self._buf + bytes(data))
        tail = parts.pop()
        out = []
        for line in parts:
            reading = self._line(line)
            if reading is not None:
                out.append(reading)
        if self._discarding:
            tail = b""
        elif len(tail) > self.max_line:
            self._drop("overlong")
            self._skip_first = False
            self._discarding = True
            tail = b""
        self._buf = tail
        return out

    def _drop(self, reason):
        self.dropped[reason] += 1

    def _line(self, line):
        if self._discarding:          # the end of an overlong line, already counted
            self._discarding = False
            return None
        if len(line) > self.max_line:
            self._skip_first = False
            self._drop("overlong")
            return None
        if self._skip_first:
            self._skip_first = False
            if line:
                self._drop("partial")
            return None
        line = line.strip(b" \t")
        if not line:
            return None
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            self._drop("not_ascii")
            return None
        if text.startswith("#"):
            self._drop("comment")
            return None
        fields = text.split(",")
        if len(fields) != 2:
            self._drop("fields")
            return None
        t_text, adc_text = (f.strip(" \t") for f in fields)
        if not (_INTEGER.fullmatch(t_text) and _INTEGER.fullmatch(adc_text)):
            self._drop("not_integer")
            return None
        t_ms, adc = int(t_text), int(adc_text)
        if not 0 <= adc <= ADC_MAX:
            self._drop("adc_range")
            return None
        if not 0 <= t_ms <= T_MS_MAX:
            self._drop("t_range")
            return None
        if self._last_t is not None and t_ms < self._last_t - self.backwards_ms:
            # A corrupted line, or the board restarted (millis() from 0, or its wrap).
            chain = self._chain
            if chain is not None and chain[0] <= t_ms <= chain[0] + 1000:
                chain = (t_ms, chain[1] + 1)
            else:
                chain = (t_ms, 1)
            if chain[1] < self.rebase_after:
                self._chain = chain
                self._drop("t_backwards")
                return None
            self.rebased += 1
            self._last_t = t_ms
        else:
            self._last_t = t_ms if self._last_t is None else max(self._last_t, t_ms)
        self._chain = None
        self.lines_ok += 1
        return (t_ms, adc)
