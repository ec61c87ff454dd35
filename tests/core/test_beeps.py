"""The beep law (paper eq. 8, DESIGN.md section 4) checked against hand-worked schedules and
against the samples of a rendered WAV file, never against the code's own output."""

import math
import os

import numpy as np
import pytest
from conftest import beep_segments, read_wav
from hypothesis import given, settings, strategies as st

from bullet_therapy import beeps
from bullet_therapy.devices.audio import write_wav
from bullet_therapy.beeps import (
    BeepScheduler, beep_waveform, render_track, schedule_onsets,
)

RATE = 44100
FULL = 0.8 * 32767


# --------------------------------------------------------------------------- hand-worked law

def test_constants():
    assert beeps.TONE_HZ == 1000.0
    assert beeps.BEEP_S == 0.3
    assert beeps.RAMP_S == 0.005
    assert beeps.SAMPLE_RATE == 44100


def test_no_discomfort_beeps_every_1_6_s():
    t = np.arange(500) * 0.01  # 0 .. 4.99 s
    np.testing.assert_allclose(schedule_onsets(t, 0.0), [0.0, 1.6, 3.2, 4.8], atol=1e-12)


def test_full_discomfort_beeps_every_0_6_s():
    t = np.arange(201) * 0.01  # 0 .. 2.00 s
    np.testing.assert_allclose(schedule_onsets(t, 1.0), [0.0, 0.6, 1.2, 1.8], atol=1e-12)


def test_step_up_applies_from_the_next_beep_end():
    # i_ref jumps 0 -> 1 at 1.0 s. Beep 0 ends at 0.3 (i = 0): next at 0.3 + 1.3 = 1.6.
    # Beep 1 ends at 1.9 (i = 1): next at 1.9 + 0.3 = 2.2, then every 0.6 s.
    t = np.arange(391) * 0.01  # up to 3.90 s
    i = np.where(t >= 1.0, 1.0, 0.0)
    np.testing.assert_allclose(schedule_onsets(t, i), [0.0, 1.6, 2.2, 2.8, 3.4], atol=1e-12)


def test_intensity_is_read_at_the_first_sample_at_or_after_the_end():
    # Samples every 40 ms: 0.28, 0.32, ... The first beep ends at 0.30, between samples.
    t = np.arange(60) * 0.04
    # i_ref rises to 1 at 0.31: at the end itself it was 0, but the sample that reads it is
    # 0.32, so the silence is 0.3 s and the next onset 0.6.
    up = np.where(t >= 0.31, 1.0, 0.0)
    assert schedule_onsets(t, up)[:2] == pytest.approx([0.0, 0.6], abs=1e-12)
    # i_ref falls from 1 to 0 at 0.29: the sample before the end (0.28) is not used.
    down = np.where(t >= 0.29, 0.0, 1.0)
    assert schedule_onsets(t, down)[:2] == pytest.approx([0.0, 1.6], abs=1e-12)


def test_a_sample_on_the_end_counts_whatever_its_rounding():
    # A running-sum clock can land an ulp short of the end; that sample still reads i_ref.
    t = np.arange(200) * 0.01
    t[30] = np.nextafter(0.3, 0.0)
    i = np.zeros(200)
    i[30:] = 1.0
    assert schedule_onsets(t, i)[:2] == pytest.approx([0.0, 0.6], abs=1e-12)
    i = np.ones(200)
    i[30:] = 0.0
    assert schedule_onsets(t, i)[:2] == pytest.approx([0.0, 1.6], abs=1e-12)


def test_nan_counts_as_no_discomfort_and_values_are_clipped():
    t = np.arange(400) * 0.01
    np.testing.assert_allclose(schedule_onsets(t, np.nan), [0.0, 1.6, 3.2], atol=1e-12)
    np.testing.assert_allclose(schedule_onsets(t, -3.0), [0.0, 1.6, 3.2], atol=1e-12)
    np.testing.assert_allclose(schedule_onsets(t, 7.0), np.arange(7) * 0.6, atol=1e-12)
    np.testing.assert_allclose(schedule_onsets(t, 0.5), [0.0, 1.1, 2.2, 3.3], atol=1e-12)


def test_streaming_interface():
    s = BeepScheduler()
    assert s.next_onset == 0.0  # known before the session starts
    assert s.step(0.0, 0.0) == [0.0]
    assert s.next_onset is None  # unknown until the beep has ended
    for k in range(1, 30):
        assert s.step(k * 0.01, 0.0) == []
        assert s.next_onset is None
    assert s.step(0.30, 0.25) == []  # the beep ends here: the next onset is now fixed
    assert s.next_onset == pytest.approx(0.3 + 0.75 + 0.3)
    assert s.sounding(0.1) and not s.sounding(0.31)
    got = []
    for k in range(31, 200):
        got += s.step(k * 0.01, 0.0)
    assert got == pytest.approx([1.35])
    assert s.onsets == pytest.approx([0.0, 1.35])


def test_onsets_are_exact_times_not_sample_times():
    s = BeepScheduler()
    s.step(0.0, 0.0)
    s.step(0.3, 0.123)
    out = []
    t = 0.3
    while not out:
        t += 0.01
        out = s.step(t, 0.0)
    assert out == [pytest.approx(1.6 - 0.123, abs=1e-12)]
    assert t >= out[0]


def test_a_long_step_emits_every_onset_it_covers():
    s = BeepScheduler()
    assert s.step(0.0, 1.0) == [0.0]
    assert s.step(3.0, 1.0) == pytest.approx([0.6, 1.2, 1.8, 2.4, 3.0])


def test_time_must_not_go_backwards():
    s = BeepScheduler()
    s.step(1.0, 0.0)
    with pytest.raises(ValueError, match="t"):
        s.step(0.5, 0.0)
    with pytest.raises(ValueError, match="t"):
        s.step(float("nan"), 0.0)


def test_schedule_of_nothing():
    assert schedule_onsets([], []).shape == (0,)


# --------------------------------------------------------------------------- the law, at random

def _clean(i):
    return 0.0 if math.isnan(i) else min(max(i, 0.0), 1.0)


pieces = st.lists(
    st.tuples(st.floats(0.005, 3.0),
              st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0, math.nan, -0.5, 1.5]))),
    min_size=1, max_size=12)


@settings(max_examples=60, deadline=None)
@given(pieces=pieces, t_s=st.sampled_from([0.005, 0.01, 0.02, 0.033, 0.1]))
def test_every_gap_follows_the_law(pieces, t_s):
    bounds = np.cumsum([d for d, _ in pieces])
    levels = np.array([v for _, v in pieces])
    t = np.arange(int(bounds[-1] / t_s) + 1) * t_s
    i = levels[np.minimum(np.searchsorted(bounds, t, side="right"), len(levels) - 1)]
    onsets = schedule_onsets(t, i)
    assert onsets[0] == 0.0
    assert np.all(onsets <= t[-1] + 1e-9)
    for prev, nxt in zip(onsets[:-1], onsets[1:]):
        k = np.searchsorted(t, prev + 0.3 - 1e-9, side="left")  # first sample >= the end
        assert abs((nxt - prev) - (1.6 - _clean(i[k]))) < 1e-9
        assert 0.6 - 1e-9 <= nxt - prev <= 1.6 + 1e-9
    # Nothing is missing after the last onset either.
    k = np.searchsorted(t, onsets[-1] + 0.3 - 1e-9, side="left")
    if k < len(t):
        assert onsets[-1] + 1.6 - _clean(i[k]) > t[-1] - 1e-9


# --------------------------------------------------------------------------- rendered audio

def _read_wav(path):
    x, rate = read_wav(path)
    assert rate == RATE
    return x


def _pitch(x):
    n = 1 << 18
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x)), n))
    return np.argmax(spectrum) * RATE / n


def test_rendered_wav_carries_the_law(tmp_path):
    dt, duration = 0.01, 8.0
    t = np.arange(int(duration / dt)) * dt
    i_ref = np.clip((t - 1.0) / 5.0, 0.0, 1.0)  # a ramp: every gap differs
    onsets = schedule_onsets(t, i_ref)
    assert len(onsets) >= 7
    path = write_wav(tmp_path / "beeps.wav", render_track(onsets, duration), RATE)
    assert os.listdir(tmp_path) == ["beeps.wav"]
    x = _read_wav(path)
    assert x.size == round(duration * RATE)

    segs = beep_segments(x, RATE, exact=True)
    assert len(segs) == len(onsets)
    rec = np.array([a for a, _ in segs]) / RATE
    assert rec[0] < 0.001  # sample 0 is session time 0
    np.testing.assert_allclose(rec, onsets, atol=0.005)
    # The law from the recovered onsets and the reference alone.
    for prev, nxt in zip(rec[:-1], rec[1:]):
        k = np.searchsorted(t, prev + 0.3, side="left")
        assert abs((nxt - prev) - (1.6 - i_ref[k])) < 0.005
    for a, b in segs:
        if b >= x.size:
            continue
        beep = x[a:b]
        assert abs((b - a) / RATE - 0.3) < 0.005
        assert abs(_pitch(beep) - 1000.0) < 2.0
        peak = np.max(np.abs(beep))
        assert 0.75 * 32767 < peak < 32767  # loud, not clipped
        # The fades lie inside the 0.3 s: near-silent edges, full level by 5 ms.
        assert abs(beep[0]) < 0.01 * peak and abs(beep[-1]) < 0.01 * peak
        assert np.max(np.abs(beep[: int(0.001 * RATE)])) < 0.2 * peak
        assert np.max(np.abs(beep[-int(0.001 * RATE):])) < 0.2 * peak
        assert np.max(np.abs(beep[int(0.005 * RATE): int(0.006 * RATE)])) > 0.99 * peak


def test_each_beep_starts_at_phase_zero_on_its_sample():
    onsets = [0.0, 0.61234, 1.5]
    x = render_track(onsets, 2.0).astype(float)
    for onset in onsets:
        s = round(onset * RATE)
        assert x[s] == 0.0
        assert np.all(x[s: s + 22] >= 0) and np.any(x[s: s + 22] > 0)  # first half-cycle rises
        assert np.all(x[max(s - 200, 0): s] == 0)


def test_a_beep_past_the_end_is_cut():
    x = render_track([0.0, 0.9], 1.0)
    assert x.dtype == np.int16 and x.shape == (RATE,)
    assert np.any(x[int(0.95 * RATE):] != 0)
    assert render_track([], 0.5).shape == (round(0.5 * RATE),)
    assert not np.any(render_track([], 0.5))


def test_waveform_and_volume():
    w = beep_waveform(RATE, 1.0)
    assert w.dtype == np.int16 and w.shape == (round(0.3 * RATE),)
    assert w[0] == 0 and w[-1] == 0
    assert abs(np.max(np.abs(w.astype(float))) - FULL) < 0.01 * FULL
    half = beep_waveform(RATE, 0.5).astype(float)
    assert abs(np.max(np.abs(half)) - 0.5 * FULL) < 0.01 * FULL
    with pytest.raises(ValueError, match="volume"):
        beep_waveform(RATE, 1.5)


def test_write_wav_replaces_atomically(tmp_path):
    p = tmp_path / "a.wav"
    write_wav(p, np.zeros(10, np.int16))
    write_wav(p, np.ones(20, np.int16))
    assert os.listdir(tmp_path) == ["a.wav"]
    assert _read_wav(p).tolist() == [1.0] * 20
    with pytest.raises(ValueError, match="track"):
        write_wav(p, np.zeros(10))
    assert os.listdir(tmp_path) == ["a.wav"]


def test_docstring_examples():
    import doctest
    assert doctest.testmod(beeps).failed == 0
