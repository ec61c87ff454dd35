"""The simulated participant: hears the beeps and presses the button (pure numpy, seeded).

A person in the paper's experiment never sees the reference intensity: they hear beeps whose
onset-to-onset interval is ``1.6 - i_ref`` s (DESIGN.md section 4) and can only notice a
change once a whole interval has passed (paper Discussion). So the model:

1. perception: at each beep onset the participant hears the interval since the previous
   onset and takes ``1.6 - interval`` as the discomfort (0 until the second beep);
2. reaction: they act on that percept ``reaction_s`` later;
3. press: they press to ``gain * percept`` (gain < 1: participants underestimated), through a
   first-order lag of ``motor_tau_s`` (a thumb on a spring-loaded button is not a step), with
   slow motor noise of ``noise_sd`` and a spring return to exactly 0 below ``release_level``.

The defaults are a first model; the study issue calibrates them against the paper's Table I.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .beeps import BEEP_S


@dataclass(frozen=True)
class ParticipantModel:
    """Parameters of one simulated participant (see the module docstring)."""

    reaction_s: float = 0.5
    gain: float = 0.8
    motor_tau_s: float = 0.15
    noise_sd: float = 0.03
    noise_tau_s: float = 0.5
    release_level: float = 0.02

    def __post_init__(self):
        for name in ("reaction_s", "motor_tau_s", "noise_sd", "noise_tau_s", "release_level"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"participant model: {name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"participant model: gain must be positive, got {self.gain!r}")


#: Onset-to-onset interval at zero intensity: tau_0 + tau_b(0) = 1.6 s.
SILENT_CYCLE_S = 1.0 + 2 * BEEP_S


class SimulatedParticipant:
    """Turns the beeps heard so far into a button press, one sample at a time.

    >>> p = SimulatedParticipant(ParticipantModel(noise_sd=0.0), seed=0)
    >>> p.step(0.0, [0.0])
    0.0
    """

    def __init__(self, model=ParticipantModel(), seed=0):
        self.model = model
        self._rng = np.random.default_rng(seed)
        self._last_onset = None
        self._percepts = deque()        # (time it becomes actionable, level)
        self._target = 0.0
        self._press = 0.0
        self._noise = 0.0
        self._t = None

    def step(self, t, new_onsets=()):
        """Advance to time t (s), having heard the beeps that started at ``new_onsets``;
        returns the intensity in [0, 1] the participant presses now."""
        m = self.model
        for onset in new_onsets:
            if self._last_onset is not None:
                heard = min(max(SILENT_CYCLE_S - (onset - self._last_onset), 0.0), 1.0)
                if heard < 1e-9:   # a 1.6 s cycle is silence, whatever the rounding of onsets
                    heard = 0.0
                self._percepts.append((onset + m.reaction_s, heard))
            self._last_onset = onset
        while self._percepts and self._percepts[0][0] <= t:
            self._target = m.gain * self._percepts.popleft()[1]
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        if dt > 0:
            a = 1.0 - math.exp(-dt / m.motor_tau_s) if m.motor_tau_s > 0 else 1.0
            self._press += a * (self._target - self._press)
            if m.noise_sd > 0:
                # Ornstein-Uhlenbeck noise: slow drift of the thumb, stationary sd = noise_sd.
                rho = math.exp(-dt / m.noise_tau_s) if m.noise_tau_s > 0 else 0.0
                self._noise = rho * self._noise + math.sqrt(1 - rho * rho) * m.noise_sd * self._rng.standard_normal()
        level = self._press + (self._noise if self._target >= m.release_level else 0.0)
        if level < m.release_level:
            return 0.0
        return min(level, 1.0)
