"""When the operator's window redraws, while the physics keeps its 10 ms samples on time.

The window has one thread. Every ``after()`` tick it first runs the physics samples that are
due, then at most one heavy thing: a frame (the maps, the input bar, the strip chart; 40 a
second), the 3-D view (10 a second) or the numbers of the live panels (10 a second). A drawing
and the repaint Tk does after it hold the thread; a sample due meanwhile would be late. So
before a drawing the physics runs ahead by what that drawing and its repaint have been taking
(`lead`), each learnt as a moving average of what it took (`drawn`, `tick_started`).

No Tk here: the clock is a callable (``time.perf_counter`` in the window, a fake in the tests),
and the window does the drawing between the calls:

>>> times = iter([0.0, 0.0, 0.0, 0.005])
>>> s = FrameScheduler(clock=lambda: next(times))
>>> s.tick_started()
>>> s.due(physics=True, camera_on=True)
'frame'
>>> round(s.lead("frame"), 4)       # the first frame's guess: 4 ms to draw, 2 ms to repaint
0.006
>>> s.drawn("frame", s.clock(), s.clock())
>>> s.next_at["frame"], round(s.cost["frame"], 4)
(0.025, 0.0042)
"""

from __future__ import annotations

__all__ = ["FrameScheduler", "TICK_S", "FRAME_S", "CAMERA_S", "PANEL_S"]

TICK_S = 0.002            # the after() period of the window's tick
FRAME_S = 1.0 / 40        # panels and map: 40 frames a second (>= 30 with margin)
CAMERA_S = 0.1            # the 3-D view: 10 Hz
PANEL_S = 0.1             # numbers: 10 Hz

#: The weight of the newest measurement in each moving average.
NEW = 0.2
#: A repaint gap longer than this is the window waiting (an idle Tk, a dialog), not a repaint.
MAX_REPAINT_S = 0.05


class FrameScheduler:
    """Which drawing is due now, and how far ahead the physics runs before it.

    Periods: ``frame_s``, ``camera_s``, ``panel_s``; ``tick_s`` is the window's tick period (a
    gap between two ticks longer than it is Tk's repaint). A drawing that comes late is due
    again one period after its last due time, but never sooner than half a period after it
    was drawn: a stall is not made up by a burst of frames.
    """

    def __init__(self, clock, *, tick_s=TICK_S, frame_s=FRAME_S, camera_s=CAMERA_S, panel_s=PANEL_S):
        self.clock = clock
        self.tick_s = tick_s
        self.period = {"frame": frame_s, "camera": camera_s, "panel": panel_s}
        # first guesses, before anything is measured (a 400 x 360 map, a 320 x 240 3-D view)
        self.cost = {"frame": 0.004, "camera": 0.006}
        self.repaint = {"frame": 0.002, "camera": 0.001, "panel": 0.001}
        self.next_at = {"frame": 0.0, "camera": 0.0, "panel": 0.0}
        self._heavy = None        # (kind, the clock when it was drawn) of the last drawing
        self._now = 0.0

    def restart(self):
        """Everything is due now (a trial has just started)."""
        self.next_at = dict.fromkeys(self.next_at, 0.0)

    def redraw_soon(self):
        """The next tick draws a frame (the view or the task changed)."""
        self.next_at["frame"] = 0.0

    def tick_started(self):
        """A tick begins: the time since the last drawing, less one tick, was Tk's repaint of
        it (the canvases are repainted between our ticks)."""
        start = self.clock()
        if self._heavy is not None:
            kind, end = self._heavy
            gap = max(start - end - self.tick_s, 0.0)
            self.repaint[kind] = (1 - NEW) * self.repaint[kind] + NEW * min(gap, MAX_REPAINT_S)
            self._heavy = None

    def due(self, physics, camera_on):
        """After the physics of this tick: "frame", "camera", "panel" or None (nothing).

        ``physics``: a trial is being driven (the 3-D view is drawn only then); ``camera_on``:
        the operator wants the 3-D view (when off, its turn passes with nothing drawn)."""
        now = self._now = self.clock()
        if now >= self.next_at["frame"]:
            return "frame"
        if physics and now >= self.next_at["camera"]:
            if camera_on:
                return "camera"
            self._advance("camera", now)
            return None
        if now >= self.next_at["panel"]:
            return "panel"
        return None

    def lead(self, kind):
        """How far ahead of the wall clock the physics runs before drawing ``kind``: what it
        takes to draw and repaint (the numbers are cheap: none)."""
        if kind == "panel":
            return 0.0
        return self.cost[kind] + self.repaint[kind]

    def drawn(self, kind, t0, t1):
        """``kind`` was drawn from ``t0`` to ``t1`` (clock readings): learn its cost and say
        when it is due next (a frame counts from when it began, the others from `due`)."""
        if kind in self.cost:
            self.cost[kind] = (1 - NEW) * self.cost[kind] + NEW * (t1 - t0)
        self._advance(kind, t0 if kind == "frame" else self._now)
        self._heavy = (kind, t1)

    def _advance(self, kind, since):
        period = self.period[kind]
        self.next_at[kind] = max(self.next_at[kind] + period, since + period / 2)
