"""Playing the beep law (paper eq. 8) on a sound device, into a WAV track, or nowhere.

:mod:`bullet_therapy.beeps` decides *when* beeps start (`BeepScheduler`) and *what* they sound
like (`beep_waveform`); this module only plays them, on the audio **sample clock** where the
backend has one, never with ``sleep`` or Tk's ``after()`` timing the tone.

The sink interface (what the session loop and the GUI talk to)
-------------------------------------------------------------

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

Backends
--------

- ``sounddevice``: a PortAudio callback stream; the callback mixes each beep into the output
  buffer at the exact frame ``frame0 + round(onset * rate)``: sample-accurate.
- ``simpleaudio``: one ``play_buffer`` (a new ALSA stream) per beep, started by a timer thread
  ahead of its onset by the measured start-up latency; it measures when each beep actually
  finished to report the jitter it gets.
- ``wav``: renders the trial's track (sample 0 = session time 0) with
  `beeps.render_track` / `write_wav` on `close` (or `WavSink.save`).
- ``none``: the schedule still runs and is logged; nothing plays.

A live backend plays in real time: give it a trial paced to the wall clock (the GUI,
``--realtime``), not a headless run that goes faster than real time.

Example
-------
>>> sink, message = open_audio("none")
>>> sink.schedule([0.0], None); sink.schedule([], 1.6); sink.schedule([1.6], None)
>>> sink.onsets_scheduled, sink.sounding(0.1), sink.sounding(0.5)
([0.0, 1.6], True, False)
>>> sink.close()
"""

from __future__ import annotations

import bisect
import contextlib
import heapq
import importlib
import math
import os
import re
import sys
import threading
import time
import wave
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...storage.atomic import atomic_file
from ...beeps import BEEP_S, SAMPLE_RATE, _check_audio_args, beep_waveform, render_track
from ...errors import BadInput

__all__ = [
    "BACKENDS",
    "Jitter",
    "AudioSink",
    "NullSink",
    "WavSink",
    "SounddeviceSink",
    "SimpleaudioSink",
    "open_audio",
]

BACKENDS = ("auto", "sounddevice", "simpleaudio", "wav", "none")

# How far ahead of the sound the session clock runs, on top of the device's own latency: the
# loop tells an onset at the first sample at or after it (up to t_s + one GUI frame late)
# unless it passes next_onset, which is known >= 0.3 s ahead.
SCHEDULING_MARGIN_S = 0.1

_INSTALL_HINT = ('pip install "bullet-therapy[audio]" or pip install sounddevice, with '
                 "sudo apt-get install libportaudio2")


def write_wav(path, track, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write an int16 mono track as a 16-bit PCM WAV file, atomically; returns the path.

    The file appears complete or not at all: it is written beside its final name and moved
    into place, so a crash never leaves a truncated WAV that players half-read.
    """
    path = Path(path)
    sample_rate, _ = _check_audio_args(sample_rate, 1.0)
    track = np.asarray(track)
    if track.ndim != 1 or track.dtype != np.int16:
        raise ValueError(f"{path}: track: expected a 1-D int16 array, got {track.dtype} {track.shape}")
    with atomic_file(path, "wb") as f:
        with wave.open(f, "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(sample_rate)
            w.writeframes(track.astype("<i2").tobytes())
    return path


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


class NullSink(AudioSink):
    """``--audio none``: the schedule runs and is logged; nothing plays."""

    name = "none"


class WavSink(AudioSink):
    """``--audio wav``: the trial's beeps as a WAV track whose sample 0 is session time 0.

    Each beep is rendered at the volume in effect when it was first scheduled (0 if muted).
    ``path`` may be given late (the session file's name is fixed when it is written):
    `close` writes to ``path`` if set, `save` to any path.
    """

    name = "wav"

    def __init__(self, path=None, sample_rate: int = SAMPLE_RATE, volume: float = 1.0):
        super().__init__(volume)
        self.path = None if path is None else Path(path)
        self.sample_rate = int(sample_rate)
        self._gains: list[tuple[float, float]] = []
        self.written: Path | None = None

    def _enqueue(self, onset):
        # Volumes to 0.1 %: one render_track pass per distinct volume stays cheap.
        self._gains.append((onset, 0.0 if self._muted else round(self._volume, 3)))

    def render(self, duration_s: float | None = None) -> np.ndarray:
        """The int16 track, ``duration_s`` long (default: to the end of the last beep)."""
        if duration_s is None:
            duration_s = max((o for o, _ in self._gains), default=-BEEP_S) + BEEP_S
        sr = self.sample_rate
        track = np.zeros(int(round(duration_s * sr)), dtype=np.int32)
        for gain in sorted({g for _, g in self._gains if g > 0}):
            group = [o for o, g in self._gains if g == gain]
            track += render_track(group, duration_s, sr, gain)
        rendered = [o for o, _ in sorted(self._gains) if 0 <= round(o * sr) < track.size]
        self.onsets_played = rendered
        self._errors = [round(o * sr) / sr - o for o in rendered]
        return np.clip(track, -32768, 32767).astype(np.int16)

    def save(self, path, duration_s: float | None = None) -> Path:
        self.written = write_wav(path, self.render(duration_s), self.sample_rate)
        return self.written

    def _close(self, duration_s):
        if self.path is not None and self.written is None:
            self.save(self.path, duration_s)


class SounddeviceSink(AudioSink):
    """Sample-accurate playback through a PortAudio callback stream (python-sounddevice).

    Session time ``s`` is stream frame ``frame0 + round(s * sample_rate)``; the callback mixes
    each beep into its output buffer from exactly that frame, so onset-to-onset intervals are
    exact on the sound card's clock. A beep told too late to start on its frame starts at the
    first frame still to come, and the delay is counted in `jitter` (played minus scheduled, on
    the sample clock). ``lead_s``: the sound is heard about ``lead_s`` after its session time
    (the device's output latency plus `SCHEDULING_MARGIN_S`, unless given).

    Parameters
    ----------
    sd : module
        The ``sounddevice`` module (tests pass a stand-in with an ``OutputStream``).
    device, sample_rate, latency : passed to ``sd.OutputStream`` (None: the device's default).
    """

    name = "sounddevice"

    def __init__(self, sd, volume: float = 1.0, device=None, sample_rate=None,
                 latency="high", lead_s: float | None = None, clock=time.perf_counter):
        super().__init__(volume, clock)
        self._sd = sd
        self._inbox: deque = deque()        # onsets, from the caller's thread
        self._active: list = []             # [onset, start frame once started], callback only
        self._frame = 0                     # frames produced so far
        self._gain = 0.0 if self._muted else self._volume
        self.frame0: int | None = None
        self.underruns = 0
        self.callback_error: str | None = None
        self._stream = sd.OutputStream(samplerate=sample_rate, channels=1, dtype="float32",
                                       device=device, latency=latency, callback=self._callback)
        try:
            self.sample_rate = int(round(float(self._stream.samplerate)))
            self._beep = beep_waveform(self.sample_rate, 1.0).astype(np.float32) / np.float32(32767)
            lat = getattr(self._stream, "latency", 0.0)
            self.latency_s = float(lat[-1] if isinstance(lat, (tuple, list)) else lat or 0.0)
            self.lead_s = self.latency_s + SCHEDULING_MARGIN_S if lead_s is None else float(lead_s)
            self._stream.start()
        except BaseException:
            self._stream.close()
            raise

    def _bind(self):
        # The callback has produced self._frame frames, which reach the DAC latency_s from now.
        ahead = self.session_t0 + self.lead_s - self.latency_s - self._clock()
        self.frame0 = self._frame + int(round(ahead * self.sample_rate))

    def _enqueue(self, onset):
        self._inbox.append(onset)

    def _callback(self, outdata, frames, time_info, status):
        try:
            if status:
                self.underruns += 1
            self._mix(outdata, frames)
        except Exception as e:  # an exception would abort the stream: stay silent, keep it
            outdata.fill(0)
            self._frame += frames
            self.callback_error = f"{type(e).__name__}: {e}"

    def _mix(self, outdata, frames):
        n0, n1 = self._frame, self._frame + frames
        while self._inbox:
            self._active.append([self._inbox.popleft(), None])
        mono = np.zeros(frames, dtype=np.float32)
        n_beep = self._beep.size
        frame0, rate = self.frame0, self.sample_rate
        paused = self._paused
        keep = []
        for b in self._active:
            onset, start = b
            if start is None and paused:
                keep.append(b)
                continue
            if start is None:
                # Not started yet: placed by the current binding (start() may be called again,
                # e.g. on resuming a pause); told too late for its frame: starts now.
                start = max(frame0 + int(round(onset * rate)), n0)
                if start < n1:
                    b[1] = start
                    self.onsets_played.append(onset)
                    self._errors.append((start - frame0) / rate - onset)
            lo, hi = max(start, n0), min(start + n_beep, n1)
            if lo < hi:
                mono[lo - n0:hi - n0] += self._beep[lo - start:hi - start]
            if start + n_beep > n1 and not paused:   # a pause fades it out in this buffer
                keep.append(b)
        self._active = keep
        # Volume and mute ramp over one buffer: no click when muting in the middle of a beep.
        g0, g1 = self._gain, (0.0 if self._muted or paused else self._volume)
        if g0 != g1:
            mono *= np.linspace(g0, g1, frames, endpoint=False, dtype=np.float32)
        elif g1 != 1.0:
            mono *= np.float32(g1)
        self._gain = g1
        outdata[:] = mono.reshape(-1, 1) if outdata.ndim == 2 else mono
        self._frame = n1

    def _close(self, duration_s):
        try:
            self._stream.stop()
        finally:
            self._stream.close()


class SimpleaudioSink(AudioSink):
    """One ``simpleaudio.play_buffer`` per beep, started ahead by the measured latency.

    simpleaudio opens a new ALSA stream for each buffer and cannot stream gaplessly, but each
    beep is its own 0.3 s buffer. A timer thread starts beep ``s`` at
    ``session_t0 + s + lead_s - latency`` (a coarse sleep, then a spin for the last 2 ms).
    The start-up latency is measured when the sink opens (three short silent buffers: time
    from ``play_buffer`` until the stream has drained, minus the buffer's length) and refined
    after each beep the same way; the beep's actual start, so estimated, minus its intended
    start is what `jitter` reports. ``timer_jitter`` is the timer's own error in calling
    ``play_buffer``.
    """

    name = "simpleaudio"

    _POLL_S = 0.002          # how often a sounding beep is checked for its end
    _PROBE_POLL_S = 0.0005
    _SPIN_S = 0.002          # the last stretch before a beep is busy-waited, not slept

    def __init__(self, sa, volume: float = 1.0, sample_rate: int = SAMPLE_RATE,
                 lead_s: float | None = None, clock=time.perf_counter):
        super().__init__(volume, clock)
        self._sa = sa
        self.sample_rate = int(sample_rate)
        self._buffers: dict = {}
        self._buffer(self._volume)          # built now, not in the first beep's time
        self.latency_s = self._probe_latency()
        self.lead_s = self.latency_s + SCHEDULING_MARGIN_S if lead_s is None else float(lead_s)
        self._timer_errors: list[float] = []
        self._pending: list = []            # heap of onsets
        self._playing = None                # (play object, call time, intended start)
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="simpleaudio-beeps", daemon=True)
        self._thread.start()

    # -- latency -------------------------------------------------------------------------
    def _wait_drained(self, play, limit_s):
        t_end = self._clock() + limit_s
        while play.is_playing():
            if self._clock() > t_end:
                play.stop()
                raise RuntimeError("simpleaudio: a 20 ms buffer did not finish playing within "
                                   f"{limit_s:g} s")
            time.sleep(self._PROBE_POLL_S)
        return self._clock() - 0.5 * self._PROBE_POLL_S

    def _probe_latency(self):
        n = int(round(0.02 * self.sample_rate))
        silence = np.zeros(n, dtype=np.int16).tobytes()
        lat = []
        for _ in range(3):
            t0 = self._clock()
            play = self._sa.play_buffer(silence, 1, 2, self.sample_rate)
            lat.append(self._wait_drained(play, 2.0) - t0 - n / self.sample_rate)
        return max(0.0, float(np.median(lat)))

    # -- playing -------------------------------------------------------------------------
    def _buffer(self, volume):
        """The beep at ``volume`` as bytes for play_buffer (the latest one is kept)."""
        key = round(volume, 3)
        cached = self._buffers.get(key)
        if cached is None:
            cached = beep_waveform(self.sample_rate, key).tobytes()
            self._buffers = {key: cached}
        return cached

    def _intended(self, onset):
        return self.session_t0 + onset + self.lead_s

    def _enqueue(self, onset):
        with self._cv:
            heapq.heappush(self._pending, onset)
            self._cv.notify()

    def set_volume(self, volume: float) -> None:
        super().set_volume(volume)
        self._buffer(self._volume)

    def _stop_sounding(self):
        with self._cv:
            playing = self._playing
        if playing is not None:
            playing[0].stop()

    def mute(self, flag: bool = True) -> None:
        super().mute(flag)
        if flag:
            self._stop_sounding()

    def _on_pause(self):
        self._stop_sounding()

    def _on_resume(self):
        with self._cv:
            self._cv.notify()       # fire times moved, or a pause ended

    def _check_done(self):
        """Measure the beep that just finished: when it started, and the latency it had."""
        play, t_call, intended = self._playing
        if play.is_playing():
            return
        self._playing = None
        started = self._clock() - 0.5 * self._POLL_S - BEEP_S   # seen on average half a poll late
        latency = started - t_call
        if 0.0 <= latency < 1.0 and not self._muted:
            self._errors.append(started - intended)
            self.latency_s = 0.8 * self.latency_s + 0.2 * latency

    def _run(self):
        while True:
            with self._cv:
                if self._closed:
                    return
                if self._playing is not None:
                    self._check_done()
                now = self._clock()
                if not self._pending or self._paused:
                    self._cv.wait(self._POLL_S if self._playing is not None else None)
                    continue
                onset = self._pending[0]
                fire = self._intended(onset) - self.latency_s
                if fire - now > self._SPIN_S:
                    wait = fire - now - self._SPIN_S
                    if self._playing is not None:
                        wait = min(wait, self._POLL_S)
                    self._cv.wait(wait)
                    continue
                heapq.heappop(self._pending)
            muted, data = self._muted, self._buffer(self._volume)
            while self._clock() < fire:
                pass
            t_call = self._clock()
            try:
                play = None if muted else self._sa.play_buffer(data, 1, 2, self.sample_rate)
            except Exception:  # a device gone mid-trial: the schedule goes on, silently
                play = None
            self._timer_errors.append(t_call - fire)
            self.onsets_played.append(onset)
            if play is None:
                continue
            with self._cv:
                self._playing = (play, t_call, self._intended(onset))

    @property
    def timer_jitter(self) -> Jitter | None:
        return Jitter.of(self._timer_errors)

    def _close(self, duration_s):
        with self._cv:
            self._cv.notify_all()
            playing = self._playing
        self._thread.join(timeout=1.0)
        if playing is not None:
            playing[0].stop()


# ------------------------------------------------------------------------------ opening

@contextlib.contextmanager
def _quiet_c_stderr():
    """Hide what C libraries print on fd 2 (ALSA's "cannot find card '0'", JACK's "server is
    not running") while a backend is probed: the caller reports one line of its own."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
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


# (short reason, how to fix it) for each way a backend can fail to open.
def _import(module_name):
    """``(module, None)``, or ``(None, (reason, fix))`` when it cannot be imported."""
    try:
        with _quiet_c_stderr():
            return importlib.import_module(module_name), None
    except ImportError:
        if module_name == "sounddevice":
            return None, ("the sounddevice package is not installed",
                          "pip install sounddevice (it needs PortAudio: sudo apt-get install libportaudio2)")
        return None, ("the simpleaudio package is not installed",
                      "pip install simpleaudio (it builds against ALSA: sudo apt-get install libasound2-dev)")
    except OSError as e:  # sounddevice imports, but the PortAudio library is missing
        return None, (_one_line(e), "sudo apt-get install libportaudio2")


def _open_sounddevice(volume, lead_s, **kw):
    sd, why = _import("sounddevice")
    if sd is None:
        return None, why
    try:
        with _quiet_c_stderr():
            return SounddeviceSink(sd, volume=volume, lead_s=lead_s, **kw), None
    except Exception as e:
        return None, (f"PortAudio found no usable output device ({_one_line(e)})",
                      "connect a sound card and unmute it (python -m sounddevice lists the devices)")


def _open_simpleaudio(volume, lead_s, **kw):
    sa, why = _import("simpleaudio")
    if sa is None:
        return None, why
    try:
        with _quiet_c_stderr():
            return SimpleaudioSink(sa, volume=volume, lead_s=lead_s, **kw), None
    except Exception as e:
        return None, (f"ALSA could not open an output ({_one_line(e)})",
                      "connect a sound card (aplay -l lists them)")


def open_audio(choice: str = "auto", wav_path=None, *, volume: float = 1.0,
               lead_s: float | None = None, **backend_options):
    """The audio sink for ``--audio CHOICE``, and a one-line message for stderr (or None).

    Parameters
    ----------
    choice : {"auto", "sounddevice", "simpleaudio", "wav", "none"}
        ``auto`` takes the first of sounddevice, simpleaudio that imports *and* opens a
        device, else ``none`` with a message saying why and how to get sound. A backend
        named explicitly that cannot work raises `BadInput` (one line: why, and the fix).
    wav_path : path, optional
        Where the ``wav`` sink writes its track on `close` (it may also be set later as
        ``sink.path``).
    volume : float
        Initial volume, 0-1.
    lead_s : float, optional
        Session-time-to-sound delay of a live backend (default: its latency + 0.1 s).

    Returns
    -------
    (AudioSink, str or None)

    >>> open_audio("wav")[0].name
    'wav'
    """
    volume = _check_volume(volume)
    if choice == "none":
        return NullSink(volume), None
    if choice == "wav":
        return WavSink(wav_path, volume=volume, **backend_options), None
    if choice == "sounddevice":
        sink, why = _open_sounddevice(volume, lead_s, **backend_options)
    elif choice == "simpleaudio":
        sink, why = _open_simpleaudio(volume, lead_s, **backend_options)
    elif choice == "auto":
        reasons = []
        for backend, opener in (("sounddevice", _open_sounddevice), ("simpleaudio", _open_simpleaudio)):
            sink, why = opener(volume, lead_s)
            if sink is not None:
                return sink, None
            reasons.append(f"{backend}: {why[0]}")
        return NullSink(volume), (f"audio: no sound, the beeps are only scheduled and logged "
                                  f"({'; '.join(reasons)}); for sound: a sound card, and "
                                  f"{_INSTALL_HINT} (or libasound2-dev for simpleaudio)")
    else:
        raise BadInput(f"--audio {choice}: unknown backend (expected one of {', '.join(BACKENDS)})")
    if sink is None:
        raise BadInput(f"--audio {choice}: {why[0]}; fix: {why[1]} (or use --audio wav or none)")
    return sink, None
