"""Safety logic of a trial, pure and testable without a robot (anchors: IEC 80601-2-78 for
rehabilitation robots, ISO/TS 15066 for collaborative robots' speed and force limits).

- `DiscomfortHold`: when the participant's input stays at or above a level for 0.5 s the
  robot stops advancing, backs off slowly along its path to the last pose where the input was
  below the level, and holds there; it resumes once the input has stayed below the level for
  1 s. This is what the maps are for: mitigating discomfort as it happens, never driving the
  arm further into it.
- `InputWatchdog`: a silent or faulted input for more than 200 ms makes the robot hold (never
  advance on stale input) until the input is back.
- `LimitMonitor`: end-effector speed (default 0.25 m/s) and an interaction force on the brace
  (default 60 N in total, sustained for 100 ms; the arm's weight alone is about 20 N), and any
  non-finite or runaway state, call for a protective stop.

Each `update` returns what the robot's task clock should do: advance (+1), hold (0) or back
off (a negative rate), so the session loop stays the only place that moves the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Task-clock rate while backing off: half the task's own speed, back along its path.
BACK_OFF_RATE = -0.5


class DiscomfortHold:
    """The discomfort hold of ``--discomfort-stop LEVEL`` (see the module docstring)."""

    def __init__(self, level, trigger_s=0.5, release_s=1.0):
        if not (0 < level <= 1):
            raise ValueError(f"discomfort-stop: level must be in (0, 1], got {level!r}")
        self.level, self.trigger_s, self.release_s = float(level), float(trigger_s), float(release_s)
        self.holding = False
        self.since = None           # when the input crossed the level (either way), s
        self.safe_clock = 0.0         # task clock at the last sample below the level
        self.held_since = None

    def update(self, t, intensity, task_clock):
        """Feed one sample; returns ``(rate, event)``: the task-clock rate and an event kind
        (``"discomfort_hold"``, ``"discomfort_release"``) or None. NaN input changes nothing
        here (the input watchdog handles a faulted device)."""
        if intensity != intensity:
            return self._rate(task_clock), None
        above = intensity >= self.level
        if not self.holding:
            if not above:
                self.safe_clock, self.since = task_clock, None
                return 1.0, None
            if self.since is None:
                self.since = t
            if t - self.since >= self.trigger_s - 1e-9:
                self.holding, self.since, self.held_since = True, None, t
                return self._rate(task_clock), "discomfort_hold"
            return 1.0, None
        # Holding: wait for the input to stay below the level for release_s.
        if above:
            self.since = None
        elif self.since is None:
            self.since = t
        elif t - self.since >= self.release_s - 1e-9:
            self.holding, self.since, self.held_since = False, None, None
            return 1.0, "discomfort_release"
        return self._rate(task_clock), None

    def _rate(self, task_clock):
        if not self.holding:
            return 1.0
        return BACK_OFF_RATE if task_clock > self.safe_clock + 1e-9 else 0.0

    def held_for(self, t):
        """How long the current hold has lasted, s (0 when not holding)."""
        return 0.0 if self.held_since is None else t - self.held_since


class InputWatchdog:
    """Hold the robot while the input has been faulted (NaN) for more than ``timeout_s``."""

    def __init__(self, timeout_s=0.2):
        self.timeout_s = float(timeout_s)
        self.bad_since = None

    def update(self, t, intensity, healthy=True):
        """True while the robot must hold on a stale input."""
        if healthy and intensity == intensity:
            self.bad_since = None
            return False
        if self.bad_since is None:
            self.bad_since = t
        return t - self.bad_since > self.timeout_s - 1e-9


@dataclass(frozen=True)
class Limits:
    """Protective-stop limits (defaults from the safety issue; see the module docstring)."""

    ee_speed_m_s: float = 0.25
    brace_force_n: float = 60.0
    force_sustain_s: float = 0.1


class LimitMonitor:
    """Checks the robot's state against `Limits`; `update` returns a reason to stop or None."""

    def __init__(self, limits=Limits()):
        self.limits = limits
        self.force_since = None

    def update(self, t, ee_speed_m_s, brace_force_n, state_finite=True):
        lim = self.limits
        if not state_finite or not (math.isfinite(ee_speed_m_s) and math.isfinite(brace_force_n)):
            return "simulation state is not finite (runaway)"
        if ee_speed_m_s > lim.ee_speed_m_s:
            return f"end-effector speed {ee_speed_m_s:.3f} m/s, over the limit of {lim.ee_speed_m_s:g} m/s"
        if brace_force_n > lim.brace_force_n:
            if self.force_since is None:
                self.force_since = t
            if t - self.force_since >= lim.force_sustain_s - 1e-9:
                return (f"force on the brace {brace_force_n:.0f} N > {lim.brace_force_n:g} N "
                        f"for {lim.force_sustain_s * 1000:.0f} ms")
        else:
            self.force_since = None
        return None
