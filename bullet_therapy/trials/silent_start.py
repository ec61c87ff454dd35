"""An input device silent from the start of a trial stops it: `SilentStart` and `SilentInput`.

On a silent (or faulted) input the watchdog holds the robot (`bullet_therapy.safety`), so a
board that never sends a line would hold it for ever: the trial could never end. A device
that has not given a second's worth of readings by `SILENT_START_S` into the trial stops it,
nothing saved, with one line naming the device and what it heard: exit 2 headless; in the
GUI the operator is told the same line. A fault after data has flowed stays an event (the
watchdog holds the robot until the input is back).

The input is looked at every `LOOK_EVERY_S` of session time, whatever paces the samples (a
headless tick of 0.1 s, or the GUI's ticks of a sample or two), so that the same device gets
the same verdict headless and in the GUI; the stop comes at the first tick past
`SILENT_START_S`.
"""

from __future__ import annotations

from ..errors import NotSaved, UsageError

__all__ = ["SILENT_START_S", "SilentStart", "SilentInput"]

#: An input silent for this long from the start of a trial stops it (exit 2).
SILENT_START_S = 5.0
#: The logged input is looked at every this much session time.
LOOK_EVERY_S = 0.1


class SilentInput(UsageError, NotSaved):
    """The input was silent from the start: the trial was stopped and nothing saved. Bad
    input (exit 2, one line) that also is a trial not saved, which is how the GUI, which
    saves every trial that ends, tells its operator."""


class SilentStart:
    """Counts the readings of the first seconds of a trial: `update(loop)` after samples have
    run raises `SilentInput` once the trial is `SILENT_START_S` old without a second's worth
    of them. ``close_journal()`` removes the trial's journal first (nothing is kept)."""

    def __init__(self, t_s):
        self.every = max(1, int(round(LOOK_EVERY_S / t_s)))
        self.enough = max(1, int(round(1.0 / (self.every * t_s))))
        self.readings = 0
        self._next = self.every          # the next sample looked at (sample 0 is before the clock runs)

    def update(self, loop, close_journal):
        if self.readings >= self.enough:
            return                       # data has flowed: a fault now is an event
        intensity = loop.logged("intensity")
        last = loop.k - 1
        while self._next <= last and self.readings < self.enough:
            i = intensity[self._next]
            self.readings += i == i
            self._next += self.every
        if self.readings < self.enough and loop.t > SILENT_START_S:
            close_journal()
            raise SilentInput(f"{loop.source.name}: no reading to speak of in the first {SILENT_START_S:g} s "
                              f"of the trial{_heard(loop.source)}; the trial was stopped and nothing saved: "
                              "check the board and its cable")


def _heard(source):
    """`` (heard: lines_ok 3, ...)`` from the device's counters, or nothing if it keeps none."""
    counts = getattr(source, "counters", None)
    counts = counts() if callable(counts) else counts
    if not isinstance(counts, dict):
        return ""
    flat = {}
    for k, v in counts.items():
        flat.update({f"{k} {kk}": vv for kk, vv in v.items()} if isinstance(v, dict) else {k: v})
    return f" (heard: {', '.join(f'{k} {v}' for k, v in flat.items() if v) or 'nothing'})"
