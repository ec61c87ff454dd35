"""How often the operator window does something (frames drawn, map images put, ...).

The trial's own pacing (the real-time driver the window ticks from ``after()``) is
`bullet_therapy.trials.pacing`.
"""

from __future__ import annotations

import time
from collections import deque

__all__ = ["RateMeter"]


class RateMeter:
    """Events per second over a sliding window (frames drawn, map images put, ...)."""

    def __init__(self, window_s=1.0, clock=time.perf_counter):
        self.window_s = float(window_s)
        self.clock = clock
        self._times = deque()
        self.count = 0

    def hit(self, now=None):
        now = self.clock() if now is None else now
        self._times.append(now)
        self.count += 1
        while self._times and self._times[0] < now - self.window_s:
            self._times.popleft()

    def rate(self, now=None):
        now = self.clock() if now is None else now
        while self._times and self._times[0] < now - self.window_s:
            self._times.popleft()
        return len(self._times) / self.window_s
