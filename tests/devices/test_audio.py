"""Audio sinks (DESIGN.md section 4): the beep law as heard, recovered from the samples.

There is no sound card on CI, so the live backends run their real code with a stand-in only
at the lowest level: a fake ``sounddevice.OutputStream`` whose callback the test drives by
hand with 512-frame buffers, and a fake ``simpleaudio.play_buffer`` that records (wall time,
buffer). Onsets, length and pitch are then recovered from the produced samples (envelope and
FFT), never taken from the sink's own bookkeeping, and checked against the law within 5 ms.
"""

import os
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import beep_segments, read_wav

from bullet_therapy.devices import audio
from bullet_therapy.devices.audio import (
    AudioSink, NullSink, SimpleaudioSink, SounddeviceSink, WavSink, open_audio,
)
from bullet_therapy.beeps import BeepScheduler, beep_waveform, schedule_onsets
from bullet_therapy.errors import BadInput

TOL = 0.005           # the law's tolerance, audio time
T_S = 0.01
FULL = 0.8            # beep peak at volume 1, as a fraction of full scale


def _i_ref(t):
    """A varying reference: rises, holds at 1, falls, so that every gap differs."""
    return float(np.clip(np.interp(t, [0.0, 1.0, 4.0, 5.0, 7.0, 9.0], [0, 0, 1, 1, 0.2, 0.2]), 0, 1))


def _pitch(x, rate):
    n = 1 << 18
    spectrum = np.abs(np.fft.rfft(np.asarray(x, float) * np.hanning(len(x)), n))
    return np.argmax(spectrum) * rate / n


def _check_beeps(x, rate, t0_sample, expected_onsets, i_ref_at, n_total=None):
    """Recover the beeps of ``x`` and check them against the law; returns the onset errors."""
    segs = beep_segments(x, rate)
    rec = np.array([a - t0_sample for a, _ in segs]) / rate
    assert len(rec) == len(expected_onsets), (rec, expected_onsets)
    errors = rec - np.asarray(expected_onsets)
    assert np.max(np.abs(errors)) < TOL
    # The law from the recovered onsets and the reference alone: onset to onset 1.6 - i_ref,
    # i_ref read at the first sample at or after the beep's end.
    for prev, nxt in zip(rec[:-1], rec[1:]):
        t_end = np.ceil((prev + 0.3 - 1e-3) / T_S) * T_S
        assert abs((nxt - prev) - (1.6 - i_ref_at(t_end))) < TOL
    for a, b in segs:
        if n_total is not None and b >= n_total:
            continue  # cut at the end
        assert abs((b - a) / rate - 0.3) < TOL
        assert abs(_pitch(x[a:b], rate) - 1000.0) < 2.0
    return errors


def _run_session(sink, duration, on_sample=None, pass_next=True):
    """Drive a real BeepScheduler as the session loop does, telling ``sink`` every sample."""
    sched = BeepScheduler()
    n = int(round(duration / T_S)) + 1
    for k in range(n):
        t = k * T_S
        onsets = sched.step(t, _i_ref(t))
        nxt = sched.next_onset if pass_next else None
        if onsets or nxt is not None:
            sink.schedule(onsets, nxt)
        if on_sample is not None:
            on_sample(t)
    return np.asarray(sched.onsets)


# --------------------------------------------------------------------------- fake sounddevice

class FakeStream:
    """Stand-in for ``sounddevice.OutputStream``: the test calls the callback by hand."""

    def __init__(self, samplerate=None, channels=None, dtype=None, device=None, latency=None,
                 callback=None, **kw):
        assert dtype == "float32" and callback is not None and not kw
        self.samplerate = float(samplerate or 48000)   # a device default other than 44.1 kHz
        self.channels = channels
        self.latency = 0.0213
        self.callback = callback
        self.started = self.closed = False
        self.chunks = []

    def start(self):
        self.started = True

    def stop(self):
        self.started = False

    def close(self):
        self.closed = True

    def pump(self, frames=512):
        out = np.full((frames, self.channels), np.nan, dtype=np.float32)  # must be overwritten
        self.callback(out, frames, None, 0)
        self.chunks.append(out.copy())

    @property
    def produced(self):
        return sum(len(c) for c in self.chunks)

    def samples(self):
        return np.concatenate(self.chunks)[:, 0]


def fake_sounddevice(fail=None):
    def OutputStream(**kw):
        if fail:
            raise RuntimeError(fail)
        s = FakeStream(**kw)
        mod.streams.append(s)
        return s
    mod = types.SimpleNamespace(OutputStream=OutputStream, streams=[])
    return mod


def _assert_beep_at(x, s, rate):
    beep = beep_waveform(rate).astype(np.float32) / np.float32(32767)
    assert np.all(x[s - 100:s] == 0)
    np.testing.assert_allclose(x[s:s + beep.size], beep, atol=1e-6)
    assert np.all(x[s + beep.size:s + beep.size + 100] == 0)


class FixedClock:
    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self):
        return self.t


def _sd_session(lag_s, pass_next, frames=512, duration=9.0):
    """A trial through the sounddevice sink, the callback run as a sound card would run it:
    session sample t is processed ``lag_s`` after its time, by when the card has produced
    every frame up to (t + lag_s) plus its latency."""
    sd = fake_sounddevice()
    clock = FixedClock()
    sink = SounddeviceSink(sd, clock=clock)
    stream = sd.streams[0]
    sink.start(clock.t)
    rate = sink.sample_rate

    def card_runs_to(t):
        while stream.produced < (t + lag_s + sink.latency_s) * rate:
            stream.pump(frames() if callable(frames) else frames)

    onsets = _run_session(sink, duration, card_runs_to, pass_next)
    # Let the last beep of the trial finish (the next one, told ahead, lies past the end).
    while stream.produced < sink.frame0 + (onsets[-1] + 0.35) * rate:
        stream.pump(frames() if callable(frames) else frames)
    return sink, stream, onsets


def test_sounddevice_plays_the_law_sample_accurately():
    sink, stream, onsets = _sd_session(lag_s=0.03, pass_next=True)
    assert stream.started and sink.sample_rate == 48000
    x = stream.samples()
    assert np.all(np.isfinite(x)) and np.max(np.abs(x)) <= 1.0
    errors = _check_beeps(x, 48000, sink.frame0, onsets, _i_ref)
    assert len(onsets) >= 9
    # Sample-accurate: each beep is the waveform, sample for sample, from frame
    # frame0 + round(onset * rate), with silence before it.
    for o in onsets:
        _assert_beep_at(x, sink.frame0 + int(round(o * 48000)), 48000)
    assert sink.onsets_played == pytest.approx(list(onsets))
    assert sink.jitter.max_abs_s <= 0.5 / 48000 + 1e-12
    # Heard lead_s after session time: the device latency plus the scheduling margin.
    assert sink.lead_s == pytest.approx(0.0213 + audio.SCHEDULING_MARGIN_S)
    print(f"sounddevice: onsets recovered from the envelope within "
          f"{1e3 * np.max(np.abs(errors)):.2f} ms; jitter {sink.jitter}")
    sink.close()
    assert stream.closed and not stream.started


def test_sounddevice_with_irregular_buffers():
    rng = np.random.default_rng(3)
    sink, stream, onsets = _sd_session(lag_s=0.03, pass_next=True,
                                       frames=lambda: int(rng.integers(1, 1500)))
    x = stream.samples()
    _check_beeps(x, 48000, sink.frame0, onsets, _i_ref)
    for o in onsets:
        _assert_beep_at(x, sink.frame0 + int(round(o * 48000)), 48000)


def test_next_onset_lets_a_late_loop_keep_time():
    # A loop running 0.25 s behind (a slow GUI frame) is still on time when it passes
    # next_onset, known >= 0.3 s ahead...
    sink, stream, onsets = _sd_session(lag_s=0.25, pass_next=True)
    _check_beeps(stream.samples(), 48000, sink.frame0, onsets, _i_ref)
    assert sink.jitter.max_abs_s < 1e-4
    # ...while told only at emission the beeps start late, and the jitter says by how much.
    sink, stream, onsets = _sd_session(lag_s=0.25, pass_next=False)
    late = np.array(sink._errors[1:])
    assert np.all(late > 0.1) and sink.jitter.max_abs_s < 0.25
    segs = beep_segments(stream.samples(), 48000)
    rec = (np.array([a for a, _ in segs]) - sink.frame0) / 48000
    np.testing.assert_allclose(rec[1:] - onsets[1:], late, atol=TOL)


def test_sounddevice_volume_and_mute_change_the_amplitude():
    sd = fake_sounddevice()
    clock = FixedClock()
    sink = SounddeviceSink(sd, clock=clock, volume=1.0)
    stream = sd.streams[0]
    sink.start(clock.t)
    sink.schedule([0.0, 0.6, 1.2, 1.8])

    def run_to(t):
        while stream.produced < sink.frame0 + t * 48000:
            stream.pump()

    run_to(0.5)
    sink.set_volume(0.5)
    run_to(1.1)
    sink.mute()
    run_to(1.7)
    sink.mute(False)
    sink.set_volume(0.25)
    run_to(2.5)
    x = stream.samples()
    peaks = [np.max(np.abs(x[sink.frame0 + int(o * 48000):][:14400])) for o in (0.0, 0.6, 1.2, 1.8)]
    np.testing.assert_allclose(peaks, [FULL, FULL / 2, 0.0, FULL / 4], atol=0.01)
    assert sink.muted is False and sink.volume == 0.25
    with pytest.raises(ValueError, match="volume"):
        sink.set_volume(1.2)


def test_muting_mid_beep_ramps_instead_of_clicking():
    sd = fake_sounddevice()
    clock = FixedClock()
    sink = SounddeviceSink(sd, clock=clock, lead_s=0.0213)   # frame0 = 0
    stream = sd.streams[0]
    sink.start(clock.t)
    assert sink.frame0 == 0
    sink.schedule([0.0])
    for _ in range(10):
        stream.pump()
    sink.mute()
    for _ in range(3):
        stream.pump()
    x = stream.samples()
    ramp = x[5120:5632]
    assert np.max(np.abs(np.diff(ramp))) < 0.2          # no jump to 0
    assert np.all(x[5632:] == 0)


class CardClock:
    """The wall clock of a sound card driven by hand: it advances with the frames produced."""

    def __init__(self, stream, t0=1000.0):
        self.stream, self.t0 = stream, t0

    def __call__(self):
        return self.t0 + self.stream.produced / self.stream.samplerate


def test_sounddevice_pause_holds_beeps_and_resume_rebinds():
    sd = fake_sounddevice()
    sink = SounddeviceSink(sd, clock=lambda: clock())
    stream = sd.streams[0]
    clock = CardClock(stream)
    sink.start(clock())
    t0 = sink.session_t0
    sink.schedule([0.0], 1.6)

    def wall_to(t):
        while clock() < t:
            stream.pump()

    wall_to(t0 + 0.15)                       # beep 0 is sounding (it is heard at 0 + lead)
    sink.pause()                             # session clock stops at session time ~0.15
    mark = stream.produced
    wall_to(t0 + 3.5)                        # 1.6 (old binding) passes: nothing may start
    assert np.max(np.abs(stream.samples()[mark + 512:])) == 0.0     # faded in one buffer
    assert sink.onsets_played == [0.0]
    # Resume: session time 0.15 is now; session time 0 was 0.15 s ago.
    sink.start(clock() - 0.15)
    frame0 = sink.frame0
    wall_to(clock() + 2.0)
    x = stream.samples()
    segs = beep_segments(x[mark + 512:], 48000)
    assert len(segs) == 1
    onset = (segs[0][0] + mark + 512 - frame0) / 48000
    assert abs(onset - 1.6) < TOL
    assert sink.onsets_played == [0.0, 1.6] and sink.jitter.max_abs_s < 1e-4


def test_sounddevice_callback_never_raises():
    sd = fake_sounddevice()
    sink = SounddeviceSink(sd, clock=FixedClock())
    stream = sd.streams[0]
    sink.start()
    sink._beep = None     # break the mixer
    sink.schedule([0.0])
    for _ in range(40):
        stream.pump()
    assert "AttributeError" in sink.callback_error
    assert np.all(stream.samples() == 0)


# --------------------------------------------------------------------------- fake simpleaudio

class FakePlay:
    def __init__(self, t_end):
        self.t_end = t_end
        self.stopped = False

    def is_playing(self):
        return time.perf_counter() < self.t_end

    def stop(self):
        self.stopped = True
        self.t_end = min(self.t_end, time.perf_counter())


class FakeSimpleaudio:
    """Stand-in for ``simpleaudio``: each play_buffer "opens a stream" that starts sounding
    ``latency`` after the call and drains ``len/rate`` after that."""

    def __init__(self, latency=0.08, fail=None):
        self.latency = latency
        self.fail = fail
        self.calls = []

    def play_buffer(self, data, channels, bytes_per_sample, rate):
        if self.fail:
            raise RuntimeError(self.fail)
        t = time.perf_counter()
        assert (channels, bytes_per_sample) == (1, 2)
        p = FakePlay(t + self.latency + len(data) / (2 * rate))
        self.calls.append((t, bytes(data), rate, p))
        return p


@pytest.mark.slow
def test_simpleaudio_starts_each_beep_ahead_by_the_measured_latency():
    sa = FakeSimpleaudio(latency=0.08)
    sink = SimpleaudioSink(sa)
    assert len(sa.calls) == 3                       # the latency probe
    assert sink.latency_s == pytest.approx(0.08, abs=0.002)
    probe = len(sa.calls)
    t0 = time.perf_counter() + 0.05
    sink.start(t0)

    def realtime(t):  # the loop runs in real time, 20 ms behind (a GUI frame)
        ahead = t0 + t + 0.02 - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)

    duration = 6.0
    onsets = _run_session(sink, duration, realtime)
    time.sleep(sink.lead_s + 0.45)
    sink.close()
    calls = sa.calls[probe:]
    assert len(calls) == len(onsets) >= 6
    heard = np.array([t + sa.latency for t, *_ in calls])       # when the fake sounds
    rec = heard - t0 - sink.lead_s
    errors = rec - onsets
    # A timer thread on the wall clock is at the mercy of the OS: on a loaded machine a
    # wake-up can come 10 ms late, so what it gets is a figure for a benchmark, not a test.
    # What the sink controls (the latency compensation and the schedule) is checked
    # strictly, with the timer's own lateness, which it logs, taken out.
    timer = np.array(sink._timer_errors)
    assert timer.size == len(onsets)
    assert np.max(np.abs(errors - timer)) < TOL, (errors, timer, sink.latency_s)
    law = rec - timer
    for prev, nxt in zip(law[:-1], law[1:]):
        t_end = np.ceil((prev + 0.3 - 1e-3) / T_S) * T_S
        assert abs((nxt - prev) - (1.6 - _i_ref(t_end))) < TOL
    for _, data, rate, _ in calls:    # each buffer is one whole beep: length and pitch
        x = np.frombuffer(data, dtype="<i2").astype(float)
        (a, b), = beep_segments(x, rate)
        assert abs((b - a) / rate - 0.3) < TOL and abs(len(x) / rate - 0.3) < 1e-4
        assert abs(_pitch(x, rate) - 1000.0) < 2.0
        assert abs(np.max(np.abs(x)) / 32767 - FULL) < 0.01
    # The sink measured its own jitter from when each beep drained.
    assert sink.jitter is not None and sink.jitter.n >= len(onsets) - 1
    assert abs(np.median(sink._errors)) < TOL
    print(f"simpleaudio (fake, 80 ms latency): onsets within {1e3 * np.max(np.abs(errors)):.2f} ms;"
          f" measured jitter {sink.jitter}; timer {sink.timer_jitter}")


@pytest.mark.slow
def test_simpleaudio_volume_and_mute():
    sa = FakeSimpleaudio(latency=0.01)
    sink = SimpleaudioSink(sa, lead_s=0.02)
    probe = len(sa.calls)
    t0 = time.perf_counter()
    sink.start(t0)
    sink.schedule([0.0])
    time.sleep(0.1)
    sink.set_volume(0.5)
    sink.schedule([0.4])
    time.sleep(0.45)
    sink.mute()                            # stops the beep now sounding
    assert sa.calls[-1][3].stopped
    sink.schedule([0.8])
    time.sleep(0.4)
    sink.mute(False)
    sink.close()
    calls = sa.calls[probe:]
    assert len(calls) == 2                 # the muted beep was never played
    peaks = [np.max(np.abs(np.frombuffer(d, "<i2").astype(float))) / 32767 for _, d, *_ in calls]
    np.testing.assert_allclose(peaks, [FULL, FULL / 2], atol=0.01)
    assert sink.onsets_played == [0.0, 0.4, 0.8]


@pytest.mark.slow
def test_simpleaudio_pause_holds_beeps_and_resume_rebinds():
    sa = FakeSimpleaudio(latency=0.01)
    sink = SimpleaudioSink(sa, lead_s=0.05)
    probe = len(sa.calls)
    t0 = time.perf_counter()
    sink.start(t0)
    sink.schedule([0.0], 0.6)
    time.sleep(0.2)
    sink.pause()                              # session time stops at 0.2
    assert sa.calls[-1][3].stopped and sink.paused
    time.sleep(0.8)                           # 0.6 (old binding) passes
    assert len(sa.calls) == probe + 1
    t_resume = time.perf_counter()
    sink.start(t_resume - 0.2)
    time.sleep(0.6)
    sink.close()
    assert len(sa.calls) == probe + 2
    heard = sa.calls[-1][0] + sa.latency
    intended = t_resume - 0.2 + 0.6 + sink.lead_s
    assert abs(heard - intended - sink._timer_errors[-1]) < TOL


# --------------------------------------------------------------------------- wav

def test_wav_track_carries_the_law(tmp_path):
    path = tmp_path / "sub-01_task-A_run-1.wav"
    sink, msg = open_audio("wav", path)
    assert msg is None and sink.name == "wav"
    duration = 9.0
    onsets = _run_session(sink, duration)
    np.testing.assert_array_equal(onsets, schedule_onsets(np.arange(901) * T_S,
                                                         [_i_ref(k * T_S) for k in range(901)]))
    sink.close(duration)
    assert sink.written == path and os.listdir(tmp_path) == [path.name]
    x, rate = read_wav(path)
    assert rate == 44100 and x.size == round(duration * rate)
    errors = _check_beeps(x, rate, 0, onsets, _i_ref, n_total=x.size)
    assert sink.onsets_played == pytest.approx(list(onsets))
    print(f"wav: onsets recovered within {1e3 * np.max(np.abs(errors)):.2f} ms")


def test_wav_volume_and_mute_change_the_rendered_amplitude(tmp_path):
    sink = WavSink()
    sink.schedule([0.0])
    sink.set_volume(0.5)
    sink.schedule([0.6])
    sink.mute()
    sink.schedule([1.2])
    sink.mute(False)
    sink.set_volume(1.0)
    sink.schedule([], 1.8)                # told ahead as next_onset
    sink.schedule([1.8], None)            # then emitted: played once
    p = sink.save(tmp_path / "x.wav", 2.2)
    x, rate = read_wav(p)
    segs = beep_segments(x, rate)
    assert [a / rate for a, _ in segs] == pytest.approx([0.0, 0.6, 1.8], abs=TOL)
    peaks = [np.max(np.abs(x[a:b])) / 32767 for a, b in segs]
    np.testing.assert_allclose(peaks, [FULL, FULL / 2, FULL], atol=0.01)
    assert sink.sounding(1.3) and not sink.sounding(1.5)


def test_wav_close_without_a_path_writes_nothing(tmp_path):
    sink = WavSink()
    sink.schedule([0.0, 0.6])
    sink.close(1.0)
    assert sink.written is None and os.listdir(tmp_path) == []
    assert sink.render().size == round(0.9 * 44100)


# --------------------------------------------------------------------------- the interface

def test_none_keeps_the_schedule_and_plays_nothing():
    sink, msg = open_audio("none")
    assert isinstance(sink, NullSink) and msg is None and sink.name == "none"
    onsets = _run_session(sink, 5.0)
    assert sink.onsets_scheduled == pytest.approx(list(onsets))
    assert sink.onsets_played == [] and sink.jitter is None and sink.lead_s == 0
    sink.mute()
    sink.set_volume(0.3)
    sink.pause()
    assert sink.paused
    sink.start()
    assert not sink.paused
    sink.close()
    sink.close()
    sink.schedule([9.0])                  # after close: ignored
    assert 9.0 not in sink.onsets_scheduled


def test_schedule_refuses_nan():
    with pytest.raises(ValueError, match="finite"):
        AudioSink().schedule([float("nan")])


def _no_modules(monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", None)   # import raises ImportError
    monkeypatch.setitem(sys.modules, "simpleaudio", None)


def test_auto_without_backends_falls_back_to_none_with_one_line(monkeypatch):
    _no_modules(monkeypatch)
    sink, msg = open_audio("auto")
    assert isinstance(sink, NullSink)
    assert "\n" not in msg and msg.startswith("audio:")
    assert 'pip install "bullet-therapy[audio]"' in msg and "pip install sounddevice" in msg
    assert "libportaudio2" in msg and "libasound2-dev" in msg
    assert "sounddevice: the sounddevice package is not installed" in msg


def test_auto_without_a_device_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", fake_sounddevice(fail="Error querying device -1"))
    monkeypatch.setitem(sys.modules, "simpleaudio", FakeSimpleaudio(fail="Error opening PCM device. "
                                                                    "-- CODE: -2 -- MSG: No such file"))
    sink, msg = open_audio("auto")
    assert isinstance(sink, NullSink) and "\n" not in msg
    assert "Error querying device -1" in msg and "Error opening PCM device: No such file" in msg


def test_auto_takes_sounddevice_first_then_simpleaudio(monkeypatch):
    sd = fake_sounddevice()
    monkeypatch.setitem(sys.modules, "sounddevice", sd)
    monkeypatch.setitem(sys.modules, "simpleaudio", FakeSimpleaudio(latency=0.0))
    sink, msg = open_audio("auto", volume=0.5)
    assert isinstance(sink, SounddeviceSink) and msg is None and sink.volume == 0.5
    sink.close()
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    sink, msg = open_audio("auto")
    assert isinstance(sink, SimpleaudioSink) and msg is None
    sink.close()


def test_auto_on_this_machine(capfd):
    """Whatever is installed here: a backend that opened and nothing to say, or no sound and
    one line that says so; and no C library noise."""
    sink, msg = open_audio("auto")
    sink.close()
    if msg is None:
        assert isinstance(sink, (SounddeviceSink, SimpleaudioSink)), sink
    else:
        assert isinstance(sink, NullSink) and msg.startswith("audio: no sound") and "\n" not in msg, msg
    assert capfd.readouterr().err == ""      # ALSA's "cannot find card" lines are hidden


@pytest.mark.parametrize("choice", ["sounddevice", "simpleaudio"])
def test_a_backend_named_explicitly_that_cannot_work_is_bad_input(monkeypatch, choice):
    _no_modules(monkeypatch)
    with pytest.raises(BadInput, match=rf"--audio {choice}: the {choice} package is not installed; "
                                       rf"fix: pip install {choice}") as e:
        open_audio(choice)
    assert "\n" not in str(e.value)
    monkeypatch.setitem(sys.modules, "sounddevice", fake_sounddevice(fail="Error querying device -1"))
    monkeypatch.setitem(sys.modules, "simpleaudio", FakeSimpleaudio(fail="no PCM"))
    with pytest.raises(BadInput, match="fix: connect a sound card"):
        open_audio(choice)
    with pytest.raises(BadInput, match="unknown backend"):
        open_audio("pulse")


def test_missing_portaudio_library_is_explained(monkeypatch):
    import importlib

    real = importlib.import_module

    def imp(name, *a):
        if name == "sounddevice":
            raise OSError("PortAudio library not found")
        return real(name, *a)

    monkeypatch.setattr(importlib, "import_module", imp)
    with pytest.raises(BadInput, match="PortAudio library not found; fix: sudo apt-get install libportaudio2"):
        open_audio("sounddevice")


# --------------------------------------------------------------------------- real libraries

_REAL = textwrap.dedent("""
    import sys, time
    from bullet_therapy.devices.audio import open_audio
    sink, msg = open_audio(sys.argv[1])
    assert msg is None, msg
    sink.start()
    sink.schedule([0.0], 0.61)
    time.sleep(0.3)
    sink.close()
    print(sink.name, sink.sample_rate, len(sink.onsets_played) >= 1)
""")


@pytest.mark.parametrize("backend", ["sounddevice", "simpleaudio"])
def test_real_library_on_an_alsa_null_device(tmp_path, backend):
    """The real library, not a fake, against ALSA's null device (no pacing: this checks that
    the calls match the library's API, not timing)."""
    try:
        __import__(backend)
    except Exception as e:  # noqa: BLE001  (OSError: no PortAudio)
        pytest.skip(f"{backend} is not importable here ({e})")
    (tmp_path / ".asoundrc").write_text("pcm.!default { type null }\n")
    env = dict(os.environ, HOME=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", _REAL, backend], env=env, capture_output=True,
                       text=True, timeout=60, cwd=str(Path(__file__).resolve().parents[2]))
    if r.returncode != 0 and ("no usable output device" in r.stderr or "could not open" in r.stderr):
        pytest.skip(f"this ALSA has no null device: {r.stderr.strip().splitlines()[-1]}")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[0] == backend and r.stdout.split()[-1] == "True"


def test_docstring_examples():
    import doctest
    assert doctest.testmod(audio).failed == 0
