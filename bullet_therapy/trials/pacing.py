"""What paces a trial's samples: as fast as they go, on the wall clock, or from Tk's ``after()``.

The session loop (:class:`bullet_therapy.trials.loop.TrialLoop`) runs physics at 1 kHz and takes a
sample every ``t_s``. `bullet_therapy.trials.trial.Trial.tick` is the one step of every trial's
run loop: its pacer runs the samples due now, then the trial watches what they did (the
real-time factor, an input silent from the start, PyBullet's window). The pacers:

- `Unpaced`: ``step`` samples a tick, as fast as they go (a headless trial, a study);
- `WallClock`: the same, then it sleeps until the last sample is due (``--realtime``, a real
  input device, PyBullet's window);
- `RealtimeDriver`: called again and again from the Tk thread (one thread: the GUI, the loop
  and the physics), each tick runs, one `TrialLoop.advance` (1) at a time, every sample the
  wall clock says is due, so the session clock never drifts from the wall clock: it is
  computed from one fixed origin, never by adding up intervals. Pausing stops the session
  clock (the loop logs nothing, the task's clock stands still) while the physics goes on at
  1 kHz (`TrialLoop.idle`), holding the arm; so does the time after the trial has ended, so
  that the scene stays alive (a protective stop leaves the robot compliant).

Every pacer has ``realtime`` (whether the samples keep to the wall clock), ``start`` (session
time 0 is now: ``wall0``), ``tick`` (returns the samples run) and ``elapsed_s`` (the wall time
since session time 0, pauses left out); `RealtimeFactor` is the watch on the wall clock's pace.

What the driver measures (`DriverStats`): for every sample its *lateness*, the wall time at
which it was taken minus the wall time it was due (what "the physics lags the wall clock"
means), the drift of that lateness over the trial, the work and the gaps of the ticks, and the
real-time factor. Nothing here knows Tk: a test can drive it with a fake clock.

>>> class FakeLoop:                       # the part of TrialLoop the driver uses
...     config = type("C", (), {"t_s": 0.01})()
...     k, paused, stopped, n_total = 1, False, False, 100
...     done = property(lambda self: self.k >= self.n_total or self.stopped)
...     def advance(self, n=1): self.k += 1; return 1
...     def idle(self, n): pass
>>> now = [0.0]
>>> d = RealtimeDriver(FakeLoop(), clock=lambda: now[0]); d.start()
>>> now[0] = 0.105; d.tick()             # samples 1 ... 10 were due by 0.105 s
10
>>> round(d.physics_t, 3), round(d.session_now(), 3)
(0.1, 0.105)
"""

from __future__ import annotations

import math
import time
from collections import deque

__all__ = ["Unpaced", "WallClock", "RealtimeDriver", "DriverStats", "RealtimeFactor"]

PHYSICS_HZ = 1000


class Unpaced:
    """``step`` samples a tick, as fast as they go: a headless trial, a study, a bench."""

    realtime = False

    def __init__(self, loop, step, clock=time.perf_counter):
        self.loop = loop
        self.step = max(1, int(step))
        self.clock = clock
        self.wall0 = None

    def start(self, wall0=None):
        """Session time 0 is now (right after `TrialLoop.begin`)."""
        self.wall0 = self.clock() if wall0 is None else float(wall0)

    def elapsed_s(self, now=None):
        """Wall time since session time 0, s (nothing pauses a headless trial)."""
        return (self.clock() if now is None else now) - self.wall0

    def tick(self):
        return self.loop.advance(self.step)


class WallClock(Unpaced):
    """``step`` samples a tick, then a sleep until the last of them is due: a headless trial
    on the wall clock (``--realtime``, a real input device, PyBullet's window). A trial that
    falls behind catches up at full speed (`RealtimeFactor` says so if it stays behind)."""

    realtime = True

    def __init__(self, loop, step, clock=time.perf_counter, sleep=time.sleep):
        super().__init__(loop, step, clock)
        self.sleep = sleep

    def tick(self):
        ran = self.loop.advance(self.step)
        ahead = self.loop.t - self.elapsed_s()
        if ahead > 0:
            self.sleep(ahead)
        return ran


class RealtimeFactor:
    """Whether a trial on the wall clock keeps real time: `update` (wall s, session s) returns
    the factor once, the first time it has stayed below `THRESHOLD` over `WINDOW_S` of wall
    time (a sustained slowness, not one stall), else None."""

    WINDOW_S = 5.0
    THRESHOLD = 0.95

    def __init__(self):
        self._history = []
        self.reported = False

    def update(self, wall_s, session_s):
        self._history.append((wall_s, session_s))
        while len(self._history) > 2 and wall_s - self._history[1][0] >= self.WINDOW_S:
            self._history.pop(0)
        w0, s0 = self._history[0]
        if self.reported or wall_s - w0 < self.WINDOW_S:
            return None
        factor = (session_s - s0) / (wall_s - w0)
        if factor < self.THRESHOLD:
            self.reported = True
            return factor
        return None


class DriverStats:
    """Timing of a real-time trial: sample lateness, tick work and gaps, real-time factor."""

    def __init__(self):
        self.lateness = []          # s, per sample: wall time taken - wall time due (> 0: late)
        self.session_t = []         # s, the sample's session time (for the drift)
        self.tick_work = []         # s, per tick: time spent in tick()
        self.tick_gap = []          # s, per tick: start of this tick - start of the previous
        self.slips = []             # (session t, s): the clock was re-based after a stall
        self.max_lateness = float("nan")
        self._last_tick = None

    def sample(self, t, late):
        self.session_t.append(t)
        self.lateness.append(late)
        if not late <= self.max_lateness:     # also replaces the initial NaN
            self.max_lateness = late

    def tick(self, start, end):
        if self._last_tick is not None:
            self.tick_gap.append(start - self._last_tick)
        self._last_tick = start
        self.tick_work.append(end - start)

    def drift_s(self, window_s=30.0):
        """Mean lateness over the last ``window_s`` of session time minus over the first:
        how much the physics has fallen behind (> 0) or run ahead over the trial."""
        if len(self.session_t) < 2:
            return 0.0
        t, late = self.session_t, self.lateness
        t_end = t[-1]
        w = min(window_s, max(t_end / 3.0, 1e-9))
        first = [x for s, x in zip(t, late) if s <= t[0] + w]
        last = [x for s, x in zip(t, late) if s >= t_end - w]
        return sum(last) / len(last) - sum(first) / len(first)

    def summary(self):
        """A dict of the figures (seconds), for the operator's panel and the bench."""
        late = sorted(self.lateness)
        n = len(late)

        def pct(q):
            return late[min(n - 1, int(q * (n - 1) + 0.5))] if n else float("nan")

        work = self.tick_work
        return {
            "samples": n,
            "lateness_max_s": late[-1] if n else float("nan"),
            "lateness_p99_s": pct(0.99),
            "lateness_median_s": pct(0.5),
            "earliness_max_s": -late[0] if n and late[0] < 0 else 0.0,
            "drift_s": self.drift_s(),
            "late_over_20ms": sum(1 for x in self.lateness if x > 0.020),
            "tick_work_max_s": max(work) if work else float("nan"),
            "tick_work_mean_s": sum(work) / len(work) if work else float("nan"),
            "tick_gap_max_s": max(self.tick_gap) if self.tick_gap else float("nan"),
            "slips": len(self.slips),
        }


class RealtimeDriver:
    """Runs a begun `TrialLoop` in real time, one bounded `tick` at a time (the GUI's pacer).

    Parameters
    ----------
    loop : TrialLoop
        A loop on which `begin` has been called (its sample 0, at session time 0, is logged).
    clock : callable
        Wall clock in seconds (default ``time.perf_counter``).
    max_samples_per_tick : int
        Upper bound on the samples one tick runs (each is ``t_s`` of physics, about 0.5 ms of
        work at t_s = 10 ms), so that a tick never blocks the window for long; a backlog is
        caught up over the next ticks.
    slip_s : float
        If the loop has fallen this far behind (the process was stopped, the machine
        suspended), the session clock is re-based instead of racing to catch up, and the loop
        logs a ``realtime_slip`` event.
    on_sample : callable(loop) or None
        Called after each sample (the GUI keeps its strip-chart and trail buffers with it).
    """

    realtime = True

    def __init__(self, loop, clock=time.perf_counter, max_samples_per_tick=20, slip_s=1.0,
                 on_sample=None):
        self.loop = loop
        self.clock = clock
        self.t_s = float(loop.config.t_s)
        self.max_samples_per_tick = int(max_samples_per_tick)
        self.slip_s = float(slip_s)
        self.on_sample = on_sample
        self.stats = DriverStats()
        self.wall0 = None
        self.ended = False          # ended by the operator (the loop itself may be done too)
        self._paused_total = 0.0    # pauses and re-bases: what the session clock leaves out
        self.paused_s = 0.0         # the pauses alone
        self._pause_wall = None
        self._idle_wall0 = None     # physics runs without logging from here on ...
        self._idle_steps = 0        # ... this many 1 ms steps so far
        self._rtf = deque()         # (wall, physics_t) over the last second

    # -- clocks ---------------------------------------------------------------------------
    def start(self, wall0=None):
        """Session time 0 is now (call it right after `TrialLoop.begin`)."""
        self.wall0 = self.clock() if wall0 is None else float(wall0)

    @property
    def started(self):
        return self.wall0 is not None

    @property
    def running(self):
        """Samples are being taken: started, not paused, not over."""
        return (self.started and not self.ended and not self.loop.done
                and not self.loop.paused)

    @property
    def physics_t(self):
        """Session time of the last sample taken (the physics has run up to it), s."""
        return (self.loop.k - 1) * self.t_s

    def session_now(self, now=None):
        """Session time on the wall clock: wall time since session time 0, minus pauses.

        It stands still while paused and after the trial has ended. Input events are
        stamped with it."""
        if self.wall0 is None:
            return 0.0
        now = self.clock() if now is None else now
        if self._pause_wall is not None:
            now = self._pause_wall
        t = now - self.wall0 - self._paused_total
        if self.ended or self.loop.done:
            return min(t, self.physics_t + self.t_s)
        return t

    def elapsed_s(self, now=None):
        """Wall time since session time 0, pauses left out (a stall re-based counts: the
        samples did not keep up with it), s."""
        now = self.clock() if now is None else now
        if self._pause_wall is not None:
            now = self._pause_wall
        return now - self.wall0 - self.paused_s

    def due_wall(self, k):
        """Wall time at which sample ``k`` is due."""
        return self.wall0 + self._paused_total + k * self.t_s

    def lag_s(self, now=None):
        """How far the physics is behind the wall clock right now (s; < t_s when on time)."""
        return self.session_now(now) - self.physics_t

    # -- control --------------------------------------------------------------------------
    def pause(self):
        self.loop.pause()
        if self.loop.paused and self._pause_wall is None:
            self._pause_wall = self.clock()
            self._start_idle(self._pause_wall)

    def resume(self):
        self.loop.resume()
        if not self.loop.paused and self._pause_wall is not None:
            now = self.clock()
            # The session clock restarts where it stood: at the next sample's due time.
            self._paused_total += now - self._pause_wall
            self.paused_s += now - self._pause_wall
            self._pause_wall = None
            self._idle_wall0 = None

    def finish(self):
        """The operator ended the trial: take no more samples (the physics goes on)."""
        self.ended = True

    def _start_idle(self, now):
        self._idle_wall0 = now
        self._idle_steps = 0

    # -- the tick -------------------------------------------------------------------------
    def tick(self, lookahead_s=0.0):
        """Run what is due now; returns the number of samples taken.

        ``lookahead_s``: also take the samples due within this much wall time (the caller is
        about to block for about that long, e.g. rendering the 3-D view); they are taken
        early by at most that much instead of late.
        """
        start = self.clock()
        if self.wall0 is None:
            return 0
        loop, ran = self.loop, 0
        if self.running:
            elapsed = start - self.wall0 - self._paused_total
            due_k = int(math.floor((elapsed + lookahead_s) / self.t_s + 1e-9))
            n = due_k - (loop.k - 1)
            if n > self.max_samples_per_tick:
                behind = elapsed - loop.k * self.t_s
                if behind > self.slip_s:
                    # Re-base: the samples missed are not run at 1000x speed into the past.
                    shift = behind - self.t_s
                    self._paused_total += shift
                    self.stats.slips.append((loop.k * self.t_s, shift))
                    loop.event("realtime_slip", f"the GUI stalled for {shift:.2f} s; the session "
                                                f"clock was re-based")
                    n = 1
                else:
                    n = self.max_samples_per_tick
            for _ in range(max(n, 0)):
                t_run = self.clock()
                due = self.due_wall(loop.k)
                if not loop.advance(1):
                    break
                ran += 1
                self.stats.sample(self.physics_t, t_run - due)
                if self.on_sample is not None:
                    self.on_sample(loop)
            if not self.running and self._idle_wall0 is None:
                self._start_idle(self.clock())
        else:
            if self._idle_wall0 is None:
                self._start_idle(start)
            due_steps = int((start - self._idle_wall0) * PHYSICS_HZ)
            n = min(due_steps - self._idle_steps, 10 * self.max_samples_per_tick)
            if due_steps - self._idle_steps > 2 * PHYSICS_HZ:   # stalled: do not race
                self._idle_steps = due_steps - n
            if n > 0:
                loop.idle(n)
                self._idle_steps += n
        end = self.clock()
        self.stats.tick(start, end)
        self._rtf.append((end, self.physics_t))
        while len(self._rtf) > 2 and self._rtf[0][0] < end - 1.0:
            self._rtf.popleft()
        return ran

    def realtime_factor(self):
        """Session seconds run per wall second over the last second (1.0 when on time;
        0 while paused)."""
        if len(self._rtf) < 2:
            return float("nan")
        (w0, p0), (w1, p1) = self._rtf[0], self._rtf[-1]
        return (p1 - p0) / (w1 - w0) if w1 > w0 else float("nan")
