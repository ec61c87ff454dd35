"""A text progress bar on stderr, for long work (trials, studies)."""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """``[########------------]  40%  12/30 trials``, redrawn at most 10 times a second.

    On a terminal it redraws in place. Into a file or pipe it writes a line every 25 %, and at
    least every ``every_s`` seconds while work goes on (a log must show a long study is alive);
    with ``each_item`` also at every whole unit done (a study's every finished trial). Whole
    counts show as whole numbers (``3/160``), fractions with one decimal.
    """

    def __init__(self, label, total, unit="", stream=None, width=30, every_s=10.0, each_item=False):
        self.label, self.total, self.unit, self.width = label, float(total), unit, width
        self.stream = stream or sys.stderr
        self.every_s, self.each_item = float(every_s), bool(each_item)
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_draw = 0.0
        self._last_quarter = -1
        self._last_whole = None
        self._t0 = self._last_line = time.perf_counter()

    def update(self, done):
        frac = 0.0 if self.total <= 0 else min(max(done / self.total, 0.0), 1.0)
        now = time.perf_counter()
        if self._tty:
            if now - self._last_draw < 0.1 and frac < 1.0:
                return
            self._last_draw = now
            self.stream.write("\r" + self._line(done, frac))
        else:
            quarter, whole = int(frac * 4), int(done)
            new_item = self.each_item and whole != self._last_whole
            if quarter == self._last_quarter and not new_item and now - self._last_line < self.every_s:
                return
            self._last_quarter, self._last_whole, self._last_line = quarter, whole, now
            self.stream.write(self._line(done, frac) + "\n")
        self.stream.flush()

    def _line(self, done, frac):
        n = int(round(frac * self.width))
        bar = "#" * n + "-" * (self.width - n)
        elapsed = time.perf_counter() - self._t0
        return (f"{self.label} [{bar}] {frac * 100:3.0f}%  {_count(done)}/{_count(self.total)}{self.unit}"
                f"  {elapsed:.1f} s elapsed")

    def close(self):
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()


def _count(x):
    """``3`` for a whole number of things, ``12.5`` for a fraction."""
    x = float(x)
    return f"{int(x)}" if x.is_integer() else f"{x:.1f}"
