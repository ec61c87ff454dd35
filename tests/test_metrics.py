"""Scores against hand-worked values and the definitions evaluated the slow way."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from bullet_therapy.metrics import intensity_score, map_score, mean_std, response_delay


def test_intensity_score_hand_worked():
    # errors 0, 0, 0.3 -> sqrt(0.09 / 3)
    assert intensity_score([0, 0.5, 1.0], [0, 0.5, 0.7]) == pytest.approx(math.sqrt(0.03))


def test_intensity_score_ignores_nan():
    assert intensity_score([0, 0.5, np.nan, 1.0], [0, np.nan, 0.2, 0.6]) == pytest.approx(math.sqrt(0.16 / 2))
    assert math.isnan(intensity_score([np.nan], [0.3]))


@given(st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=50))
def test_intensity_score_is_the_rmse_written_as_a_loop(pairs):
    total = sum((a - b) ** 2 for a, b in pairs)
    ref, res = zip(*pairs)
    assert intensity_score(ref, res) == pytest.approx(math.sqrt(total / len(pairs)), abs=1e-12)


def test_map_score_counts_only_the_support():
    ref = np.zeros((3, 3, 3))
    drawn = np.zeros((3, 3, 3))
    ref[0, 0, 0] = 1.0
    drawn[0, 0, 0] = 0.5
    drawn[1, 1, 1] = 0.2
    drawn[2, 2, 2] = 0.005          # below the 0.01 threshold: outside the support
    # support = 2 cells: errors 0.5 and 0.2
    assert map_score(drawn, ref) == pytest.approx(math.sqrt((0.25 + 0.04) / 2))
    assert map_score(drawn, ref, threshold=0.001) == pytest.approx(math.sqrt((0.25 + 0.04 + 0.005 ** 2) / 3))
    assert math.isnan(map_score(np.zeros((2, 2, 2)), np.zeros((2, 2, 2))))
    with pytest.raises(ValueError, match="shape"):
        map_score(np.zeros((2, 2, 2)), np.zeros((2, 2, 3)))


@given(st.integers(0, 300), st.floats(0.3, 1.0))
def test_response_delay_recovers_an_injected_delay_within_one_sample(k, gain):
    dt = 0.01
    t = np.arange(2000) * dt
    rng = np.random.default_rng(k)
    # A smooth random reference (bumps that start and end at rest, as a trial does), the
    # response lagging by k samples and scaled down.
    centres = rng.uniform(3, 10, 6)
    ref = np.max([np.exp(-0.5 * ((t - c) / 0.8) ** 2) for c in centres], axis=0)
    res = np.concatenate([np.zeros(k), gain * ref[: len(t) - k]])
    # The gain lowers the response; the best lag is still the injected one.
    assert abs(response_delay(t, ref, res) - k * dt) <= dt + 1e-12


def test_response_delay_is_bounded_and_handles_nan():
    t = np.arange(1000) * 0.01
    ref = np.sin(t)
    res = np.sin(t - 0.5)
    res[100:150] = np.nan
    assert response_delay(t, ref, res) == pytest.approx(0.5, abs=0.011)
    assert 0 <= response_delay(t, ref, np.zeros_like(t)) <= 5.0
    assert math.isnan(response_delay(t[:1], ref[:1], res[:1]))


def test_mean_std_is_sample_std():
    m, s = mean_std([0.2, 0.4, np.nan, 0.6])
    assert m == pytest.approx(0.4)
    assert s == pytest.approx(0.2)        # ddof = 1: sqrt((0.04 + 0 + 0.04) / 2)
    assert all(math.isnan(v) for v in mean_std([]))


def test_familiarisation_summary_recovers_gain_and_delay():
    from bullet_therapy.metrics import familiarisation_summary
    dt, explore, level_s, levels = 0.01, 2.0, 6.0, (0.2, 0.6, 1.0, 0.0)
    t = np.arange(0, explore + level_s * len(levels), dt)
    k = np.clip(((t - explore) // level_s).astype(int), 0, len(levels) - 1)
    played = np.where(t < explore, np.nan, np.array(levels)[k])
    # A participant who presses 0.7 x what they hear, 1.2 s late.
    lag = int(round(1.2 / dt))
    press = 0.7 * np.concatenate([np.zeros(lag), np.nan_to_num(played)[:-lag]])
    out = familiarisation_summary(t, played, press, explore, level_s, levels)
    assert out["gain"] == pytest.approx(0.7, abs=1e-9)
    assert out["delay_s"] == pytest.approx(1.2, abs=dt + 1e-9)
    np.testing.assert_allclose(out["pressed"], 0.7 * np.array(levels), atol=1e-12)
