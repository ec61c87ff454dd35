"""``--audio simpleaudio``: one ``simpleaudio.play_buffer`` (a new ALSA stream) per beep,
started by a timer thread ahead of its onset by the measured start-up latency; it measures when
each beep actually finished to report the jitter it gets. simpleaudio is imported here only,
when the sink opens.
"""

from __future__ import annotations

import heapq
import threading
import time

import numpy as np

from ...beeps import BEEP_S, SAMPLE_RATE, beep_waveform
from ._base import SCHEDULING_MARGIN_S, AudioSink, Jitter, _import, _one_line, _quiet_c_stderr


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


def open_sink(volume, lead_s, **kw):
    """``(SimpleaudioSink, None)`` on the default ALSA output, or ``(None, (reason, fix))``."""
    sa, why = _import("simpleaudio", (
        "the simpleaudio package is not installed",
        "pip install simpleaudio (it builds against ALSA: sudo apt-get install libasound2-dev)"))
    if sa is None:
        return None, why
    try:
        with _quiet_c_stderr():
            return SimpleaudioSink(sa, volume=volume, lead_s=lead_s, **kw), None
    except Exception as e:
        return None, (f"ALSA could not open an output ({_one_line(e)})",
                      "connect a sound card (aplay -l lists them)")
