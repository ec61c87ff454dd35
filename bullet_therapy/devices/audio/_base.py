"""What every audio backend shares: the sink interface, its schedule, and opening a backend.

The sink interface (what the session loop and the GUI talk to):

- ``name``: ``"sounddevice"``, ``"simpleaudio"``, ``"wav"`` or ``"none"``.
- ``start(session_t0=None)``: bind session time 0 to the sink's clock; ``session_t0`` is the
  ``time.perf_counter()`` value of session time 0 (default: now). The first ``schedule``
  calls it if nobody did. Called again after ``pause()``, it re-binds and resumes.
- ``schedule(onsets, next_onset=None)``: the onsets `BeepScheduler.step` just emitted, and its
  ``next_onset`` once fixed (``tau_b`` >= 0.3 s ahead) so that a backend starts the beep on
  time even when the loop runs late. Idempotent (an onset told first as ``next_onset``, then
  emitted, plays once): the loop should call it **every sample**,
  ``sink.schedule(onsets, scheduler.next_onset)``.
- ``pause()`` / ``paused``: the session clock stopped; nothing new starts, the sounding beep
  stops.
- ``set_volume(v)`` / ``volume`` (0-1) and ``mute(flag=True)`` / ``muted``: applied to what is
  played from now on; the schedule goes on.
- ``sounding(t)``: whether a scheduled beep sounds at session time ``t``. The sound is heard
  ``lead_s`` after its session time (0 for wav and none): ``sounding(t - sink.lead_s)``
  keeps a visual cue in step with the ear.
- ``onsets_scheduled``, ``onsets_played``: session times of every onset told, and of those
  the backend has started on its clock (muted ones too, silently).
- ``jitter``: a `Jitter` of played minus scheduled onset where the backend can measure it,
  else None.
- ``close(duration_s=None)``: stop; the wav sink writes its track, ``duration_s`` long.

Each backend (``backend_*.py``) subclasses `AudioSink` and overrides its hooks; the chooser,
`bullet_therapy.devices.audio.open_audio`, is in the package's ``__init__``.
"""

from __future__ import annotations

import bisect
import contextlib
import importlib
import math
import os
import re
import time
from dataclasses import dataclass

import numpy as np

from ...beeps import BEEP_S

# How far ahead of the sound the session clock runs, on top of the device's own latency: the
# loop tells an onset at the first sample at or after it (up to t_s + one GUI frame late)
# unless it passes next_onset, which is known >= 0.3 s ahead.
SCHEDULING_MARGIN_S = 0.1


def _check_volume(v) -> float:
    v = float(v)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"volume: expected a value in [0, 1], got {v!r}")
    return v



@dataclass(frozen=True)
class Jitter:
    """Played minus scheduled onset, seconds, over ``n`` beeps (audio time)."""

    n: int
    mean_s: float
    sd_s: float
    max_abs_s: float

    @classmethod
    def of(cls, errors):
        e = np.asarray(list(errors), dtype=float)
        if e.size == 0:
            return None
        return cls(int(e.size), float(e.mean()), float(e.std(ddof=1)) if e.size > 1 else 0.0,
                   float(np.max(np.abs(e))))

    def __str__(self):
        return (f"{self.n} beeps: mean {1e3 * self.mean_s:+.2f} ms, sd {1e3 * self.sd_s:.2f} ms, "
                f"max |error| {1e3 * self.max_abs_s:.2f} ms")


class AudioSink:
    """The sink interface, and the ``none`` backend's behaviour: it keeps the schedule only.

    Backends override the hooks `_bind`, `_enqueue`, `_on_pause`, `_on_resume` and `_close`.
    """

    name = "none"

    def __init__(self, volume: float = 1.0, clock=time.perf_counter):
        self._volume = _check_volume(volume)
        self._muted = False
        self._clock = clock
        self._known: set = set()
        self._closed = False
        self._paused = False
        self.session_t0: float | None = None
        self.lead_s = 0.0
        self.onsets_scheduled: list[float] = []
        self.onsets_played: list[float] = []
        self._errors: list[float] = []   # played minus scheduled, s, where measured

    # -- the interface -------------------------------------------------------------------
    def start(self, session_t0: float | None = None) -> None:
        """Bind session time 0 to the sink's clock (``time.perf_counter()`` value; now if None).

        Called again (after `pause`, when the session clock stood still while the wall clock
        ran on), it re-binds: every beep not yet started follows the new binding.
        """
        self.session_t0 = self._clock() if session_t0 is None else float(session_t0)
        self._bind()
        self._paused = False
        self._on_resume()

    def pause(self) -> None:
        """Hold every beep not yet started, and stop the one sounding, until `start` again."""
        self._paused = True
        self._on_pause()

    @property
    def paused(self) -> bool:
        return self._paused

    def schedule(self, onsets, next_onset: float | None = None) -> None:
        """Play the onsets just emitted, and ``next_onset`` ahead of time when it is known."""
        if self._closed:
            return
        if self.session_t0 is None:
            self.start()
        todo = list(onsets) + ([] if next_onset is None else [next_onset])
        for onset in todo:
            onset = float(onset)
            if not math.isfinite(onset):
                raise ValueError(f"onsets: every onset must be finite, got {onset!r}")
            key = round(onset, 9)
            if key in self._known:
                continue
            self._known.add(key)
            bisect.insort(self.onsets_scheduled, onset)
            self._enqueue(onset)

    @property
    def volume(self) -> float:
        return self._volume

    def set_volume(self, volume: float) -> None:
        self._volume = _check_volume(volume)

    @property
    def muted(self) -> bool:
        return self._muted

    def mute(self, flag: bool = True) -> None:
        self._muted = bool(flag)

    def sounding(self, t: float) -> bool:
        """Whether a scheduled beep sounds at session time ``t``."""
        k = bisect.bisect_right(self.onsets_scheduled, t)
        return k > 0 and t < self.onsets_scheduled[k - 1] + BEEP_S

    @property
    def jitter(self) -> Jitter | None:
        return Jitter.of(self._errors)

    def close(self, duration_s: float | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        self._close(duration_s)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"<{type(self).__name__} {self.name} volume={self._volume:g} muted={self._muted}>"

    # -- backend hooks -------------------------------------------------------------------
    def _bind(self):
        pass

    def _enqueue(self, onset):
        pass

    def _on_pause(self):
        pass

    def _on_resume(self):
        pass

    def _close(self, duration_s):
        pass


# ------------------------------------------------------------------------------ opening

@contextlib.contextmanager
def _quiet_c_stderr():
    """Hide what C libraries print on fd 2 (ALSA's "cannot find card '0'", JACK's "server is
    not running") while a backend is probed: the caller reports one line of its own."""
    # Nothing of Python's is pending on fd 2 to be lost: sys.stderr is line-buffered (3.9+) and
    # only bullet_therapy/commands/ writes to it, whole lines.
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    # simpleaudio: "Error opening PCM device. -- CODE: -2 -- MSG: No such file or directory"
    text = re.sub(r"\.? -- CODE: -?\d+ -- MSG: ", ": ", text)
    return text[:160]


def _import(module_name, not_installed):
    """``(module, None)``, or ``(None, (reason, fix))`` when it cannot be imported;
    ``not_installed`` is the ``(reason, fix)`` when the package is missing."""
    try:
        with _quiet_c_stderr():
            return importlib.import_module(module_name), None
    except ImportError:
        return None, not_installed
    except OSError as e:  # sounddevice imports, but the PortAudio library is missing
        return None, (_one_line(e), "sudo apt-get install libportaudio2")
