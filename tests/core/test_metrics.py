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


# --------------------------------------------------------------------------- readings, baselines

from bullet_therapy.discomfort_map import DiscomfortMap  # noqa: E402
from bullet_therapy.metrics import (arc_length, baselines, location_shifts,  # noqa: E402
                                    map_score_layer)


def test_map_score_layer_hand_worked():
    # AR axis -2, 2: the layer at AR = 0 is the mean of the two layers.
    ar = np.array([-2.0, 2.0])
    drawn = np.zeros((2, 2, 2))
    ref = np.zeros((2, 2, 2))
    ref[0, 0, 0], ref[1, 0, 0] = 0.4, 0.8          # layer value 0.6
    drawn[0, 1, 1], drawn[1, 1, 1] = 0.2, 0.0      # layer value 0.1
    # support: two cells (0.6 vs 0 and 0 vs 0.1)
    assert map_score_layer(drawn, ref, ar) == pytest.approx(math.sqrt((0.36 + 0.01) / 2))
    # off-centre: AR = 1 weights layer 2 by 3/4
    assert map_score_layer(drawn, ref, ar, ar_deg=1.0) == pytest.approx(
        math.sqrt(((0.25 * 0.4 + 0.75 * 0.8) ** 2 + (0.25 * 0.2) ** 2) / 2))


def _straight_trial(speed=3.0, n=3000, t_s=0.01):
    t = np.arange(n) * t_s
    alpha = np.column_stack([np.zeros(n), speed * t, np.full(n, 90.0)])
    return t, alpha


def test_baselines_on_a_hand_built_trial():
    t, alpha = _straight_trial(n=2000)
    ref_map = DiscomfortMap()
    ref_map.add_cloud([0, 30, 90], 0.8, [15, 6.25, 6.25])
    ref_i = 0.8 * np.exp(-0.5 * ((alpha[:, 1] - 30) / 6.25) ** 2)
    b = baselines(alpha, ref_i, ref_map.values)
    assert b["intensity_score_nothing"] == pytest.approx(math.sqrt(np.mean(ref_i ** 2)))
    assert b["intensity_score_perfect"] == 0.0
    r = ref_map.values
    assert b["map_score_nothing"] == pytest.approx(math.sqrt(np.mean(r[r > 0.01] ** 2)))
    # The perfect participant's map is the path drawn with i_ref, eqs. 2-4, the slow way.
    perfect = DiscomfortMap()
    for a, i in zip(alpha, ref_i):
        perfect.update(a, i)
    sup = (perfect.values > 0.01) | (r > 0.01)
    assert b["map_score_perfect"] == pytest.approx(math.sqrt(np.mean((perfect.values - r)[sup] ** 2)))
    assert b["map_score_perfect"] < b["map_score_nothing"]
    assert b["map_score_layer_perfect"] == pytest.approx(
        map_score_layer(perfect.values, r, perfect.axes[0]))


def test_arc_length_in_the_pe_se_plane():
    alpha = np.array([[0, 0, 90], [5, 3, 94], [5, 3, 94], [0, 3, 100]], float)
    np.testing.assert_allclose(arc_length(alpha), [0, 5, 5, 11])


@pytest.mark.parametrize("gain", [1.0, 0.55])
@pytest.mark.parametrize("delay", [0.0, 0.8, 1.4, 2.0])
def test_location_shifts_recover_an_injected_delay(delay, gain):
    speed = 3.0
    t, alpha = _straight_trial(speed)
    bump = lambda pe, c, h: h * np.exp(-0.5 * ((pe - c) / 6.25) ** 2)  # noqa: E731
    pe = alpha[:, 1]
    ref = bump(pe, 30, 0.5) + bump(pe, 70, 1.0)
    late = np.interp(t - delay, t, ref, left=0.0)     # the same bumps, delay s late
    out = location_shifts(alpha, ref, gain * late)
    assert out["n_crossings"] == 2 and out["n_missed"] == 0
    for c in out["crossings"]:
        assert c["leading_edge_shift_deg"] == pytest.approx(speed * delay, abs=0.5)
        assert c["centroid_shift_deg"] == pytest.approx(speed * delay, abs=0.5)
    assert out["location_error_deg"] == pytest.approx(speed * delay, abs=0.5)
    assert out["abs_centroid_shift_deg"] == pytest.approx(speed * delay, abs=0.5)


def test_location_windows_split_between_close_regions_and_clip_to_the_path():
    t, alpha = _straight_trial(3.0, n=1500)            # PE 0 .. 45
    pe = alpha[:, 1]
    ref = np.maximum(np.exp(-0.5 * ((pe - 12) / 3) ** 2), np.exp(-0.5 * ((pe - 30) / 3) ** 2))
    out = location_shifts(alpha, ref, ref)
    a, b = out["crossings"]
    # stretches where ref > 0.3: 12 +- 4.66 and 30 +- 4.66; widened windows overlap and are
    # split at the midpoint of the gap (21); both are clipped to the path (PE 0 .. 44.97).
    assert a["s_from"] == 0.0
    assert a["s_to"] == pytest.approx(21.0, abs=0.05) and b["s_from"] == pytest.approx(21.0, abs=0.05)
    assert b["s_to"] == pytest.approx(44.97)
    assert out["location_error_deg"] == pytest.approx(0.0, abs=1e-9)


def test_location_missed_crossings_and_nan_samples():
    t, alpha = _straight_trial(3.0, n=2000)
    pe = alpha[:, 1]
    ref = np.exp(-0.5 * ((pe - 30) / 6.25) ** 2)
    none = location_shifts(alpha, ref, np.zeros_like(ref))
    assert none["n_crossings"] == 1 and none["n_missed"] == 1 and math.isnan(none["location_error_deg"])
    # NaN (a faulted input, or past the end of a compensated copy) is left out, not zero.
    x = ref.copy()
    x[pe < 28] = np.nan
    out = location_shifts(alpha, ref, x)
    assert out["n_missed"] == 0
    assert out["crossings"][0]["leading_edge_shift_deg"] > 0     # first seen where it resumed
    empty = location_shifts(alpha, np.full_like(ref, 0.1), ref)
    assert empty["n_crossings"] == 0 and math.isnan(empty["centroid_shift_deg"])
