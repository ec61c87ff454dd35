"""A text progress bar on stderr, for long work (trials, studies)."""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """``[########------------]  40%  12.0/30.0 s``, redrawn at most 10 times a second.

    On a terminal it redraws in place; into a file or pipe it writes a line every 25 %, so
    logs stay short.
    """

    def __init__(self, label, total, unit="", stream=None, width=30):
        self.label, self.total, self.unit, self.width = label, float(total), unit, width
        self.stream = stream or sys.stderr
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_draw = 0.0
        self._last_quarter = -1
        self._t0 = time.perf_counter()

    def update(self, done):
        frac = 0.0 if self.total <= 0 else min(max(done / self.total, 0.0), 1.0)
        now = time.perf_counter()
        if self._tty:
            if now - self._last_draw < 0.1 and frac < 1.0:
                return
            self._last_draw = now
            self.stream.write("\r" + self._line(done, frac))
        else:
            quarter = int(frac * 4)
            if quarter == self._last_quarter:
                return
            self._last_quarter = quarter
            self.stream.write(self._line(done, frac) + "\n")
        self.stream.flush()

    def _line(self, done, frac):
        n = int(round(frac * self.width))
        bar = "#" * n + "-" * (self.width - n)
        elapsed = time.perf_counter() - self._t0
        return (f"{self.label} [{bar}] {frac * 100:3.0f}%  {done:.1f}/{self.total:.1f}{self.unit}"
                f"  {elapsed:.1f} s elapsed")

    def close(self):
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()
