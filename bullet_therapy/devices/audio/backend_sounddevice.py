"""``--audio sounddevice``: sample-accurate beeps through a PortAudio callback stream.

The callback mixes each beep into the output buffer at the exact frame
``frame0 + round(onset * rate)``. python-sounddevice is imported here only, when the sink opens.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ...beeps import beep_waveform
from ._base import SCHEDULING_MARGIN_S, AudioSink, _import, _one_line, _quiet_c_stderr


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


def open_sink(volume, lead_s, **kw):
    """``(SounddeviceSink, None)`` on the default output, or ``(None, (reason, fix))``."""
    sd, why = _import("sounddevice", (
        "the sounddevice package is not installed",
        "pip install sounddevice (it needs PortAudio: sudo apt-get install libportaudio2)"))
    if sd is None:
        return None, why
    try:
        with _quiet_c_stderr():
            return SounddeviceSink(sd, volume=volume, lead_s=lead_s, **kw), None
    except Exception as e:
        return None, (f"PortAudio found no usable output device ({_one_line(e)})",
                      "connect a sound card and unmute it (python -m sounddevice lists the devices)")
