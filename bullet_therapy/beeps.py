"""The discomfort-emulating beep: its schedule and its waveform.

The reference intensity ``i_ref`` (the reference map at the estimated shoulder state) is
conveyed to the participant as a 1 kHz beep whose repetition rate rises with ``i_ref``
(DESIGN.md section 4). This module is pure: it computes *when* beeps start and *what* they
sound like; playing them is the audio backend's job, and it reuses :func:`beep_waveform` and
:attr:`BeepScheduler.next_onset` so that what is heard is what is logged.

Example
-------
>>> s = BeepScheduler()
>>> [s.step(k * 0.01, 0.0) for k in (0, 1)]
[[0.0], []]
>>> onsets = schedule_onsets(np.arange(400) * 0.01, 1.0)
>>> np.round(onsets, 6).tolist()
[0.0, 0.6, 1.2, 1.8, 2.4, 3.0, 3.6]
"""

from __future__ import annotations

import math

import numpy as np


__all__ = [
    "TONE_HZ",
    "BEEP_S",
    "RAMP_S",
    "SAMPLE_RATE",
    "AMPLITUDE",
    "TIME_EPS_S",
    "BeepScheduler",
    "silence_after",
    "schedule_onsets",
    "beep_waveform",
    "render_track",
    "check_audio_args",
]

TONE_HZ = 1000.0
BEEP_S = 0.3  # tau_0, the beep's own length
RAMP_S = 0.005
SAMPLE_RATE = 44100
# Headroom below full scale, so that resampling or mixing in the sound card cannot clip.
AMPLITUDE = 0.8 * 32767
# Sample clocks are built as k * t_s or as running sums, which differ by a few ulps; without
# this slack a beep ending exactly on a sample could pick either that sample or the next.
TIME_EPS_S = 1e-9


def _clean_intensity(i_ref) -> float:
    if i_ref is None:
        return 0.0
    i = float(i_ref)
    if math.isnan(i):
        return 0.0
    return min(max(i, 0.0), 1.0)


def silence_after(i_ref) -> float:
    """Silence after a beep, ``tau_b = (1 - i_ref) + tau_0`` seconds (paper eq. 8).

    ``i_ref`` is clipped to [0, 1]; NaN or None (no reference: free mode, or a fault) counts
    as 0, the slowest rate. Onset to onset is therefore ``BEEP_S + tau_b = 1.6 - i_ref``:
    the paper's Discussion gives 1.6 s for a full cycle at ``i_ref = 0``.

    >>> silence_after(0.0), silence_after(1.0), silence_after(float("nan"))
    (1.3, 0.3, 1.3)
    """
    return (1.0 - _clean_intensity(i_ref)) + BEEP_S


class BeepScheduler:
    """Streaming beep schedule for a sampled session loop.

    Call :meth:`step` once per sample with the sample's session time and the reference
    intensity at that sample. The first beep starts at time 0. The intensity that sets the
    silence after a beep is the one passed at the first step whose time is at or after the
    beep's end: the schedule is causal (it never looks ahead) and is at most one sample late
    in *reading* ``i_ref``, while the onsets themselves are exact times, not rounded to
    samples.

    Attributes
    ----------
    onsets : list of float
        Every onset emitted so far, in order.
    """

    def __init__(self) -> None:
        self.onsets: list[float] = []
        self._next: float | None = 0.0
        self._end: float | None = None
        self._last_t: float | None = None

    @property
    def next_onset(self) -> float | None:
        """Onset of the next beep once it is fixed, else None.

        It is fixed from construction (0.0) until emitted, and again as soon as the current
        beep's end has been processed, ``tau_b`` ahead of that onset: an audio backend with
        latency can start the beep early by that much.
        """
        return self._next

    @property
    def last_onset(self) -> float | None:
        return self.onsets[-1] if self.onsets else None

    def sounding(self, t: float) -> bool:
        """Whether a scheduled beep is sounding at time ``t`` (a simulated listener's ear)."""
        last = self.last_onset
        return last is not None and last <= t < last + BEEP_S

    def step(self, t: float, i_ref) -> list[float]:
        """Advance to time ``t`` and return the onsets in (previous t, t].

        Parameters
        ----------
        t : float
            Session time of this sample, s; non-decreasing from call to call.
        i_ref : float or None
            Reference intensity at this sample; clipped to [0, 1], NaN or None means 0.

        Returns
        -------
        list of float
            The onsets that fall in (previous t, t]; the first call returns ``[0.0]``
            when ``t >= 0``.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t: sample time must be finite, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"t: sample time went backwards ({t!r} after {self._last_t!r})")
        self._last_t = t
        out: list[float] = []
        # A loop, not an if: a step longer than a beep cycle must still emit every onset.
        while True:
            if self._next is None:
                if t + TIME_EPS_S < self._end:
                    break
                self._next = self._end + silence_after(i_ref)
            if self._next > t + TIME_EPS_S:
                break
            onset = self._next
            out.append(onset)
            self.onsets.append(onset)
            self._end = onset + BEEP_S
            self._next = None
        return out


def schedule_onsets(t, i_ref) -> np.ndarray:
    """Beep onsets over a whole sampled trial, as :class:`BeepScheduler` emits them live.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s, non-decreasing.
    i_ref : array_like, shape (N,) or scalar
        Reference intensity at each sample (NaN: no reference).

    Returns
    -------
    numpy.ndarray, shape (M,)
        Onsets up to and including the last sample time; empty when ``t`` is empty.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t: expected a 1-D array of sample times, got shape {t.shape}")
    i_ref = np.broadcast_to(np.asarray(i_ref, dtype=float), t.shape)
    s = BeepScheduler()
    for tk, ik in zip(t.tolist(), i_ref.tolist()):
        s.step(tk, ik)
    return np.asarray(s.onsets, dtype=float)


def check_audio_args(sample_rate, volume) -> tuple[int, float]:
    """``(int sample_rate, float volume)`` once both are valid (a rate >= 8000 Hz, a volume in
    [0, 1]), else `ValueError` naming the argument; the audio backends check theirs with it."""
    if int(sample_rate) != sample_rate or sample_rate < 8000:
        raise ValueError(f"sample_rate: expected an integer rate >= 8000 Hz, got {sample_rate!r}")
    volume = float(volume)
    if not 0.0 <= volume <= 1.0:
        raise ValueError(f"volume: expected a value in [0, 1], got {volume!r}")
    return int(sample_rate), volume


def beep_waveform(sample_rate: int = SAMPLE_RATE, volume: float = 1.0) -> np.ndarray:
    """One beep: a 1 kHz sine of ``BEEP_S`` seconds, int16, mono.

    The phase is 0 at the first sample. Raised-cosine fades of ``RAMP_S`` lie inside the
    beep, so the first and last samples are 0 and full amplitude is reached ``RAMP_S`` after
    the onset; without them the edges click. Peak amplitude is ``volume * AMPLITUDE``.
    """
    sample_rate, volume = check_audio_args(sample_rate, volume)
    n = int(round(BEEP_S * sample_rate))
    n_ramp = int(round(RAMP_S * sample_rate))
    k = np.arange(n)
    wave_ = np.sin(2.0 * np.pi * TONE_HZ * k / sample_rate)
    envelope = np.ones(n)
    ramp = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_ramp + 1) / n_ramp))
    envelope[: n_ramp + 1] = ramp
    envelope[n - n_ramp - 1 :] = ramp[::-1]
    return np.round(volume * AMPLITUDE * envelope * wave_).astype(np.int16)


def render_track(onsets, duration_s: float, sample_rate: int = SAMPLE_RATE,
                 volume: float = 1.0) -> np.ndarray:
    """The beeps of a trial as one int16 mono track whose sample 0 is session time 0.

    Each beep starts at sample ``round(onset * sample_rate)``. The track has
    ``round(duration_s * sample_rate)`` samples; beeps running past its end are cut, and
    parts before time 0 are dropped. Overlapping beeps (impossible under the beep law)
    are summed and clipped.
    """
    sample_rate, volume = check_audio_args(sample_rate, volume)
    onsets = np.asarray(onsets, dtype=float).reshape(-1)
    if not np.all(np.isfinite(onsets)):
        raise ValueError("onsets: every onset must be finite")
    duration_s = float(duration_s)
    if not (math.isfinite(duration_s) and duration_s >= 0):
        raise ValueError(f"duration_s: expected a finite duration >= 0, got {duration_s!r}")
    n_total = int(round(duration_s * sample_rate))
    beep = beep_waveform(sample_rate, volume).astype(np.int32)
    track = np.zeros(n_total, dtype=np.int32)
    for onset in onsets:
        start = int(round(onset * sample_rate))
        lo, hi = max(start, 0), min(start + beep.size, n_total)
        if lo < hi:
            track[lo:hi] += beep[lo - start : hi - start]
    return np.clip(track, -32768, 32767).astype(np.int16)
