"""``--input serial:PORT``: the paper's handheld spring-return potentiometer on a microcontroller.

The paper (Sec. II-C) reads discomfort from a handle with a spring-return linear potentiometer:
0 % when the button is fully extended (released), 100 % when it is fully pushed in, linear in
between. Here the potentiometer's wiper goes to A0 of an Arduino-class board running
``assets/firmware/discomfort_button/discomfort_button.ino``, which prints one ASCII line per
sample at 100 Hz, 115200 baud::

    t_ms,adc\\r\\n          e.g. 123450,512   (millis() since reset, 10-bit ADC 0-1023)

Lines starting with ``#`` are comments (the sketch prints a banner after reset).

`PotentiometerInput` is an `~bullet_therapy.devices.inputs.base.InputSource`. A small reader thread only
turns bytes into readings and keeps the NEWEST one (plus counters and a short history for
calibration); ``read(t)`` on the caller's thread maps the newest reading through the board's
`Calibration` (rest -> 0, full press -> 1, linear, clipped), so a backlog never turns into lag.
Anything that is not a valid line is dropped and counted by reason (`LineParser`), never raised.

Faults: when no valid reading has arrived for ``fault_after_s`` (0.15 s, so that ``read``
returns NaN at most 200 ms after the last reading) or the port errors or disappears (unplugged),
``read`` returns NaN, ``healthy`` is False and `poll_events` yields ``("input_fault", why)``
once; the reader reopens the port with backoff (0.1, 0.2, 0.5, 1 s, 1 s, ...), and once valid
readings flow again `poll_events` yields ``("input_restored", detail)``.

Calibration is per board (`calibrate`, `run_calibrate_command`, the CLI's
``bullet-therapy calibrate serial:PORT``), saved in ``calibration.json`` under
``$BULLET_THERAPY_CONFIG`` (a directory) or ``$XDG_CONFIG_HOME/bullet_therapy`` (default
``~/.config/bullet_therapy``), keyed by the board's USB serial number (or the port name when it
has none); a board never calibrated reads rest 0, full 1023.

Example (needs a board)::

    src = PotentiometerInput("serial:auto")     # or "serial:/dev/ttyACM0", "serial:COM3"
    i = src.read(t)                             # in [0, 1], NaN while faulted
    for kind, detail in src.poll_events(): ...
    src.close()
"""

from __future__ import annotations

import collections
import datetime
import errno as _errno
import json
import math
import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ....storage.atomic import atomic_file
from ....errors import BadInput
from ..base import InputSource

#: The firmware's serial settings and ADC range.
BAUDRATE = 115200
ADC_MAX = 1023
T_MS_MAX = 2 ** 32 - 1          # millis() is an unsigned long: it wraps after 49.7 days
#: Longest line kept (bytes, without the terminator); ``4294967295,1023`` is 15.
MAX_LINE = 64
#: Calibration refuses rest and full readings closer than this (counts).
MIN_SPAN = 100
#: USB vendor ids of common Arduino-class boards and their USB-serial chips.
BOARD_VIDS = {
    0x2341: "Arduino", 0x2A03: "Arduino.org", 0x1A86: "QinHeng CH340", 0x0403: "FTDI",
    0x10C4: "Silicon Labs CP210x", 0x239A: "Adafruit", 0x1B4F: "SparkFun",
    0x2E8A: "Raspberry Pi", 0x303A: "Espressif", 0x16C0: "Teensy", 0x067B: "Prolific",
}
_BOARD_NAME = re.compile(r"ttyACM|ttyUSB|usbmodem|usbserial|wchusbserial")
_TERMINATOR = re.compile(rb"[\r\n]")
_INTEGER = re.compile(r"[+-]?[0-9]+")

CALIBRATION_SCHEMA = "bullet_therapy.calibration/1"
CONFIG_ENV = "BULLET_THERAPY_CONFIG"


# -- the line protocol ---------------------------------------------------------------------------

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


# -- calibration ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Calibration:
    """A board's rest (released) and full-press ADC readings; either may be the larger.

    >>> c = Calibration(rest=900, full=100)
    >>> c.intensity(900), c.intensity(500), c.intensity(0), c.intensity(1023)
    (0.0, 0.5, 1.0, 0.0)
    """

    rest: float = 0
    full: float = ADC_MAX

    def __post_init__(self):
        for field in ("rest", "full"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= ADC_MAX:
                raise BadInput(f"calibration: {field} = {v!r} is not a reading in 0..{ADC_MAX}")
        if self.rest == self.full:
            raise BadInput(f"calibration: rest and full are both {self.rest}")

    def intensity(self, adc):
        """The discomfort intensity of one reading: rest -> 0, full -> 1, linear, clipped."""
        x = (adc - self.rest) / (self.full - self.rest)
        return float(min(1.0, max(0.0, x)))


DEFAULT_CALIBRATION = Calibration(0, ADC_MAX)


def calibration_path():
    """Where calibrations live: ``$BULLET_THERAPY_CONFIG/calibration.json`` if that is set,
    else ``$XDG_CONFIG_HOME/bullet_therapy/calibration.json`` (``~/.config`` by default)."""
    root = os.environ.get(CONFIG_ENV)
    if root:
        return Path(root).expanduser() / "calibration.json"
    xdg = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(xdg) / "bullet_therapy" / "calibration.json"


def _load_boards(path):
    """The ``boards`` object of a calibration file ({} when there is no file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise BadInput(f"{path}: cannot read the calibration file ({e.strerror or e})") from None
    fix = "run `bullet-therapy calibrate serial:PORT` again, or delete the file"
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise BadInput(f"{path}: not a calibration file (bad JSON: {e}); {fix}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("boards"), dict):
        raise BadInput(f"{path}: not a calibration file (no \"boards\" object); {fix}")
    if doc.get("schema", CALIBRATION_SCHEMA) != CALIBRATION_SCHEMA:
        raise BadInput(f"{path}: schema {doc.get('schema')!r} is not {CALIBRATION_SCHEMA!r}; {fix}")
    return doc["boards"]


def load_calibration(key, path=None):
    """The saved `Calibration` of a board (see `board_key`), or None if it was never calibrated.

    A file that exists but cannot be used is `BadInput` naming the file and the entry."""
    path = Path(path) if path is not None else calibration_path()
    entry = _load_boards(path).get(key)
    if entry is None:
        return None
    try:
        cal = Calibration(entry["rest"], entry["full"])
    except (TypeError, KeyError, BadInput) as e:
        why = f"missing {e}" if isinstance(e, KeyError) else str(e)
        raise BadInput(f"{path}: boards[{key!r}]: {why}; calibrate the board again") from None
    if abs(cal.full - cal.rest) < MIN_SPAN:
        raise BadInput(f"{path}: boards[{key!r}]: rest {cal.rest} and full {cal.full} are less "
                       f"than {MIN_SPAN} counts apart; calibrate the board again")
    return cal


def save_calibration(key, calibration, path=None, **info):
    """Save a board's calibration (other boards' entries are kept), atomically; return the path.

    ``info`` (port, description, ...) is stored beside ``rest`` and ``full``."""
    path = Path(path) if path is not None else calibration_path()
    try:
        boards = dict(_load_boards(path))
    except BadInput:
        boards = {}                      # an unusable file is replaced by a good one
    boards[key] = {"rest": calibration.rest, "full": calibration.full, **info,
                   "calibrated_at": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
    doc = {"schema": CALIBRATION_SCHEMA, "boards": boards}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2, sort_keys=True)
            f.write("\n")
    except OSError as e:
        raise BadInput(f"{path}: cannot write the calibration file ({e.strerror or e})") from None
    return path


# -- ports ---------------------------------------------------------------------------------------

def list_ports():
    """The serial ports pyserial sees (``serial.tools.list_ports.comports()``), by device name."""
    from serial.tools import list_ports as _lp
    return sorted(_lp.comports(), key=lambda p: p.device)


def _is_board(port):
    return getattr(port, "vid", None) in BOARD_VIDS or bool(_BOARD_NAME.search(port.device))


def _describe(port):
    desc = getattr(port, "description", None)
    return f"{port.device} ({desc})" if desc and desc != "n/a" and desc != port.device else port.device


def resolve_port(spec, ports=None):
    """``serial:PORT`` -> the port's path; ``serial:auto`` -> the one connected board's port.

    ``ports`` (default `list_ports()`) is what ``serial:auto`` chooses from: ports with the USB
    vendor id of a common Arduino-class board (`BOARD_VIDS`) or named ttyACM*/ttyUSB* (macOS:
    cu.usbmodem*/cu.usbserial*). No board, or more than one, is `BadInput` saying what was found
    and how to name the port. A bare path (no ``serial:``) is taken as the port itself."""
    spec = str(spec)
    port = spec[len("serial:"):] if spec.startswith("serial:") else spec
    if not port.strip():
        raise BadInput(f"{spec!r}: no port named; e.g. serial:/dev/ttyACM0, serial:COM3 or serial:auto")
    if port != "auto":
        return port
    ports = list_ports() if ports is None else list(ports)
    boards = [p for p in ports if _is_board(p)]
    if len(boards) == 1:
        return boards[0].device
    example = "serial:COM3" if sys.platform.startswith("win") else "serial:/dev/ttyACM0"
    if not boards:
        others = ", ".join(_describe(p) for p in ports)
        seen = f"only {others}" if others else "no serial ports at all"
        raise BadInput(f"serial:auto: no potentiometer board found ({seen}); plug the board in, "
                       f"or name its port, e.g. {example}")
    found = ", ".join(_describe(p) for p in boards)
    raise BadInput(f"serial:auto: {len(boards)} boards found ({found}); name one, "
                   f"e.g. serial:{boards[0].device}")


def _port_info(path, ports=None):
    """The list_ports entry of a port path (symlinks such as /dev/serial/by-id/... followed)."""
    try:
        ports = list_ports() if ports is None else ports
    except Exception:            # listing is a convenience: never the reason a trial fails
        return None
    real = os.path.realpath(path)
    for p in ports:
        if p.device == path or os.path.realpath(p.device) == real:
            return p
    return None


def board_key(path, ports=None):
    """The calibration key of the board on ``path``: ``sn:<USB serial number>`` when the board
    has one (so the calibration follows the board from port to port), else ``port:<path>``."""
    info = _port_info(path, ports)
    sn = getattr(info, "serial_number", None) if info is not None else None
    return f"sn:{sn}" if sn else f"port:{path}"


def _why(exc):
    """A short reason from a pyserial / OS exception."""
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code:
        reason = os.strerror(code)
        if code == _errno.EACCES and sys.platform.startswith("linux"):
            reason += " (add yourself to the dialout group, then log in again)"
        return reason
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


# -- the input source ----------------------------------------------------------------------------

class PotentiometerInput(InputSource):
    """The potentiometer board on a serial port, as an input source named ``serial:PORT``.

    ``port``: ``serial:PORT``, ``serial:auto`` or a bare port path. ``calibration``: a
    `Calibration`, a ``(rest, full)`` pair, or None for the board's saved calibration (rest 0,
    full 1023 when it was never calibrated). The port is opened here (`BadInput` naming the
    port if it cannot be), and the constructor waits up to ``wait_first_s`` for the first valid
    reading (the board resets when the port opens; `BadInput` if nothing valid arrives; 0 or
    None: do not wait). Until the first reading ``read`` is NaN without a fault; if none has
    come ``startup_s`` after opening, that is a fault.

    Counters (`counters`, `lines_ok`, `lines_dropped`) say what the reader saw; ``recent``
    readings (about 10 s) serve calibration.
    """

    def __init__(self, port, calibration=None, *, baudrate=BAUDRATE, fault_after_s=0.15,
                 wait_first_s=3.0, startup_s=3.0, silent_reopen_s=3.0,
                 backoff_s=(0.1, 0.2, 0.5, 1.0), restore_after=3, config_path=None,
                 serial_factory=None):
        self.path = resolve_port(port)
        self.name = f"serial:{self.path}"
        self.baudrate = int(baudrate)
        self.fault_after_s = float(fault_after_s)
        self.startup_s = float(startup_s)
        self.silent_reopen_s = float(silent_reopen_s)
        self.backoff_s = tuple(float(b) for b in backoff_s) or (1.0,)
        self.restore_after = max(1, int(restore_after))
        self._factory = serial_factory
        info = _port_info(self.path)
        self.serial_number = getattr(info, "serial_number", None) if info is not None else None
        self.description = getattr(info, "description", None) if info is not None else None
        self.key = f"sn:{self.serial_number}" if self.serial_number else f"port:{self.path}"
        if calibration is None:
            saved = load_calibration(self.key, config_path)
            self.calibration = saved or DEFAULT_CALIBRATION
            self.calibration_source = ("saved" if saved else "default (never calibrated)")
        elif isinstance(calibration, Calibration):
            self.calibration, self.calibration_source = calibration, "given"
        else:
            rest, full = calibration
            self.calibration, self.calibration_source = Calibration(rest, full), "given"

        self._parser = LineParser()
        self._lock = threading.Lock()            # the reader's slot and counters
        self._caller_lock = threading.RLock()    # the fault state (read, healthy, poll_events)
        self._stop = threading.Event()
        self._first = threading.Event()
        # Filled by the reader thread (under the lock):
        self._newest = None              # (arrival monotonic s, t_ms, adc)
        self._seq = 0                    # readings received
        self._recent = collections.deque(maxlen=1024)
        self._connected = True
        self._port_error = None
        self._reconnects = 0
        self._port_errors = 0
        self._current_path = self.path
        # The caller's state:
        self._opened_at = time.monotonic()
        self._faulted = False
        self._fault_since = None
        self._fault_seq = 0
        self._fault_reconnects = 0
        self._ever = False
        self._events = []
        self._last_read_seq = 0
        self._skipped = 0

        try:
            ser = self._open(self.path)
        except Exception as e:
            raise BadInput(f"{self.name}: cannot open the port ({_why(e)}); check the cable, "
                           f"or name the board's port (serial:auto picks the one connected board)"
                           ) from None
        self._thread = threading.Thread(target=self._run, args=(ser,), name=f"reader {self.name}",
                                        daemon=True)
        self._thread.start()
        if wait_first_s and not self._first.wait(float(wait_first_s)):
            seen = self.lines_dropped
            seen = ", ".join(f"{n} {k}" for k, n in seen.items() if n) or "nothing"
            err = self._port_error
            self.close()
            raise BadInput(f"{self.name}: no valid `t_ms,adc` line in {float(wait_first_s):g} s "
                           f"(dropped: {seen}{'; ' + err if err else ''}); is the "
                           f"discomfort_button sketch uploaded, at {self.baudrate} baud?")

    # -- the reader thread: bytes -> the newest reading, counters; nothing else --

    def _open(self, path):
        if self._factory is not None:
            return self._factory(path, self.baudrate)
        import serial
        return serial.Serial(path, self.baudrate, timeout=0.05)

    def _reopen_path(self):
        """The port to reopen: the same path, or where the same board (serial number) is now."""
        if os.path.exists(self.path) or not self.serial_number:
            return self.path
        try:
            for p in list_ports():
                if getattr(p, "serial_number", None) == self.serial_number:
                    return p.device
        except Exception:
            pass
        return self.path

    def _run(self, ser):
        attempt = 0
        last_valid = time.monotonic()
        try:
            while not self._stop.is_set():
                if ser is None:
                    if self._stop.wait(self.backoff_s[min(attempt, len(self.backoff_s) - 1)]):
                        break
                    attempt += 1
                    path = self._reopen_path()
                    try:
                        ser = self._open(path)
                    except Exception as e:
                        with self._lock:
                            self._port_error = f"cannot reopen {path}: {_why(e)}"
                        continue
                    self._parser.restart()
                    last_valid = time.monotonic()
                    with self._lock:
                        self._connected, self._port_error = True, None
                        self._reconnects += 1
                        self._current_path = path
                    continue
                try:
                    data = ser.read(1)
                    if data:
                        waiting = ser.in_waiting
                        if waiting:
                            data += ser.read(waiting)
                except Exception as e:         # unplugged, EIO, a closed handle, ...
                    self._lost(ser, f"port error: {_why(e)}")
                    ser = None
                    continue
                now = time.monotonic()
                readings = self._parser.feed(data) if data else ()
                if readings:
                    t_ms, adc = readings[-1]
                    with self._lock:
                        self._newest = (now, t_ms, adc)
                        self._seq += len(readings)
                        self._recent.extend((now, r[0], r[1]) for r in readings)
                    self._first.set()
                    attempt = 0
                    last_valid = now
                elif now - last_valid > self.silent_reopen_s:
                    # Open but silent: reopen (that also resets an Arduino whose sketch hung).
                    self._lost(ser, f"no valid line for {now - last_valid:.1f} s")
                    ser = None
        except Exception as e:                  # a bug: never a traceback from this thread
            with self._lock:
                self._connected = False
                self._port_error = f"reader stopped: {type(e).__name__}: {e}"
        finally:
            if ser is not None:
                try:
                    ser.close()
                except Exception:
                    pass

    def _lost(self, ser, why):
        try:
            ser.close()
        except Exception:
            pass
        with self._lock:
            self._connected = False
            self._port_error = why
            self._port_errors += 1

    # -- the caller's side --

    def _check(self, now):
        """Update the fault state; return (usable, newest reading)."""
        with self._caller_lock:
            return self._check_locked(now)

    def _check_locked(self, now):
        with self._lock:
            newest, seq, connected = self._newest, self._seq, self._connected
            err, reconnects, path = self._port_error, self._reconnects, self._current_path
        fresh = newest is not None and now - newest[0] <= self.fault_after_s
        ok = fresh and connected
        if not self._faulted:
            if ok:
                self._ever = True
                return True, newest
            if not self._ever and now - self._opened_at < self.startup_s and connected:
                return False, newest             # still starting up: not a fault yet
            if not connected:
                why = err or "port lost"
            elif newest is None:
                why = f"no valid reading since the port opened {now - self._opened_at:.1f} s ago"
            else:
                why = f"no valid reading for {1000 * (now - newest[0]):.0f} ms"
            self._faulted, self._fault_since = True, now
            self._fault_seq, self._fault_reconnects = seq, reconnects
            self._events.append(("input_fault", f"{self.name}: {why}"))
            return False, newest
        if ok and seq - self._fault_seq >= self.restore_after:
            self._faulted, self._ever = False, True
            detail = f"{self.name}: readings again after {now - self._fault_since:.2f} s"
            if reconnects > self._fault_reconnects:
                detail += f" (port reopened: {path})"
            self._events.append(("input_restored", detail))
            return True, newest
        return False, newest

    def read(self, t=None):
        """The intensity now, in [0, 1], from the newest reading; NaN while faulted."""
        with self._caller_lock:
            ok, newest = self._check(time.monotonic())
            if not ok:
                return math.nan
            with self._lock:
                seq = self._seq
            if seq > self._last_read_seq + 1:
                self._skipped += seq - self._last_read_seq - 1
            self._last_read_seq = seq
            return self.calibration.intensity(newest[2])

    @property
    def healthy(self):
        return self._check(time.monotonic())[0]

    def poll_events(self):
        with self._caller_lock:
            self._check(time.monotonic())
            events, self._events = self._events, []
            return events

    def newest_raw(self):
        """The newest reading ``(t_ms, adc)`` as it came (None before the first), fresh or not."""
        with self._lock:
            return None if self._newest is None else self._newest[1:]

    def recent(self, since=None):
        """Readings ``(arrival monotonic s, t_ms, adc)`` of the last ~10 s, arrived after ``since``."""
        with self._lock:
            items = list(self._recent)
        return items if since is None else [r for r in items if r[0] > since]

    @property
    def lines_ok(self):
        return self._parser.lines_ok

    @property
    def lines_dropped(self):
        """Dropped lines by reason (`LineParser.REASONS`)."""
        return dict(self._parser.dropped)

    @property
    def counters(self):
        """What the reader saw: lines_ok, lines_dropped (by reason), readings_skipped (newer
        readings superseded older ones before ``read`` took them), port_errors, reconnects,
        rebased (board restarts seen in the time stamps), bytes."""
        with self._lock:
            reconnects, errors = self._reconnects, self._port_errors
        return {"lines_ok": self._parser.lines_ok, "lines_dropped": self.lines_dropped,
                "readings_skipped": self._skipped, "port_errors": errors,
                "reconnects": reconnects, "rebased": self._parser.rebased,
                "bytes": self._parser.bytes}

    def close(self):
        self._stop.set()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"PotentiometerInput({self.name!r}, {self.calibration})"


# -- the guided calibration ----------------------------------------------------------------------

def _median(values):
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2


def _collect(source, seconds, what):
    start = time.monotonic()
    time.sleep(seconds)
    values = [r[2] for r in source.recent(since=start)]
    expected = int(100 * seconds)
    if len(values) < max(5, expected // 4):
        raise BadInput(f"{source.name}: only {len(values)} readings in {seconds:g} s while "
                       f"reading the {what} (expected ~{expected}); check the cable and the sketch")
    v = sorted(values)
    spread = v[int(0.9 * (len(v) - 1))] - v[int(0.1 * (len(v) - 1))]
    return _median(values), spread, len(values)


def calibrate(port, *, prompt=None, out=None, collect_s=1.0, settle_s=0.2, min_span=MIN_SPAN,
              max_spread=40, save=True, config_path=None, **input_options):
    """Guided two-step calibration of one board; returns its `Calibration` (and saves it).

    Step 1, "release the button": ~``collect_s`` of readings -> rest (median); step 2, "press
    fully and hold": -> full (median). ``prompt(text)`` shows a step and returns when the
    person is ready (default: print on ``out`` and wait for Enter on stdin); ``out`` (default
    stderr) gets the rest of the talk. Refused (`BadInput`, nothing saved) when rest and full
    are less than ``min_span`` counts apart, or a step's readings moved by more than
    ``max_spread`` counts (10-90 % range). Saved under `board_key` in `calibration_path`
    (or ``config_path``)."""
    out = sys.stderr if out is None else out
    if prompt is None:
        prompt = console_prompt(sys.stdin, out)

    def say(text):
        out.write(text + "\n")
        out.flush()

    path = resolve_port(port)
    say(f"Calibrating serial:{path} (opening the port; the board may restart) ...")
    with PotentiometerInput(path, calibration=DEFAULT_CALIBRATION, config_path=config_path,
                            **input_options) as src:
        steps = (("rest", "Step 1 of 2: RELEASE the button (let it spring fully out) and keep "
                          "your hand off it."),
                 ("full press", "Step 2 of 2: PRESS the button FULLY in and hold it there."))
        found = {}
        for what, text in steps:
            prompt(text)
            time.sleep(settle_s)
            say(f"  reading the {what} for {collect_s:g} s: hold still ...")
            value, spread, n = _collect(src, collect_s, what)
            if spread > max_spread:
                raise BadInput(f"{src.name}: the {what} readings moved by {spread} counts (more "
                               f"than {max_spread}); hold the button still and calibrate again")
            say(f"  {what}: {value:g} ({n} readings, spread {spread} counts)")
            found[what] = value
        rest, full = found["rest"], found["full press"]
        if abs(full - rest) < min_span:
            raise BadInput(f"{src.name}: rest {rest:g} and full press {full:g} are only "
                           f"{abs(full - rest):g} counts apart (need at least {min_span}): check "
                           f"the wiring (ends to 5 V and GND, wiper to A0) and press fully; "
                           f"nothing saved")
        cal = Calibration(int(round(rest)), int(round(full)))
        key, description = src.key, src.description
    if save:
        info = {"port": path}
        if description:
            info["description"] = description
        where = save_calibration(key, cal, config_path, **info)
        say(f"Saved {key}: rest {cal.rest} -> 0 %, full {cal.full} -> 100 % in {where}")
    return cal


def console_prompt(stdin, out, wait_s=3.0):
    """A ``prompt`` for `calibrate`: on a terminal, wait for Enter; otherwise (scripts, tests)
    go on after ``wait_s`` seconds."""
    try:
        interactive = stdin.isatty()
    except (AttributeError, ValueError):
        interactive = False

    def prompt(text):
        if interactive:
            out.write(f"{text}\n  Press Enter when ready. ")
            out.flush()
            if stdin.readline() == "":
                raise BadInput("calibration cancelled (end of input); nothing saved")
        else:
            out.write(f"{text}\n  (stdin is not a terminal: going on in {wait_s:g} s)\n")
            out.flush()
            time.sleep(wait_s)
    return prompt


def run_calibrate_command(port_spec, *, stdin=None, out=None, step_wait_s=3.0, **options):
    """``bullet-therapy calibrate serial:PORT|serial:auto``: prompts on stderr, Enter on stdin
    (on a fixed ``step_wait_s`` timer when stdin is not a terminal). Returns the exit status 0;
    bad input (no board, port cannot be opened, a refused calibration) raises `BadInput`, which
    the CLI reports in one line with exit status 2. ``options`` go to `calibrate`."""
    stdin = sys.stdin if stdin is None else stdin
    out = sys.stderr if out is None else out
    calibrate(port_spec, prompt=console_prompt(stdin, out, step_wait_s), out=out, **options)
    return 0
