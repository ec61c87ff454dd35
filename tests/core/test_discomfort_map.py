"""Tests for bullet_therapy.discomfort_map against an independent, dense evaluation of the
paper's eqs. 2-4 (DESIGN.md section 2: every cell within 1e-3 of the exact formula)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bullet_therapy.discomfort_map import RANGES_DEG, DiscomfortMap, grid_axes

TOL = 1e-3  # DESIGN.md section 2
PAPER_RANGES = ((-90.0, 90.0), (-20.0, 160.0), (0.0, 144.0))  # paper eq. 1, typed in again
PAPER_WIDTHS = np.array([60.0, 25.0, 25.0])


# --------------------------------------------------------------------------- reference
def reference_axes(resolution):
    return [np.arange(lo, hi + 1e-9, resolution) for lo, hi in PAPER_RANGES]


def dense_reference(samples, resolution, widths=PAPER_WIDTHS, sparse=False):
    """The map's formula the slow, obvious way: every sample evaluated on every cell.

    ``sparse`` only saves memory (the 1 deg grid): the formula is still evaluated on every
    cell, by broadcasting.
    """
    AR, PE, SE = np.meshgrid(*reference_axes(resolution), indexing="ij", sparse=sparse)
    I = np.zeros(np.broadcast_shapes(AR.shape, PE.shape, SE.shape))
    for alpha, i in samples:
        if math.isnan(i) or i == 0.0:
            continue
        sigma = i * np.asarray(widths) / 4.0
        with np.errstate(over="ignore", under="ignore"):  # tiny i: (d / sigma)^2 -> inf
            f = (i * np.exp(-0.5 * ((AR - alpha[0]) / sigma[0]) ** 2)
                   * np.exp(-0.5 * ((PE - alpha[1]) / sigma[1]) ** 2)
                   * np.exp(-0.5 * ((SE - alpha[2]) / sigma[2]) ** 2))
        I = np.maximum(I, f)
    return I


def drawn(samples, resolution=4.0, widths=tuple(PAPER_WIDTHS)):
    m = DiscomfortMap(resolution, widths)
    for alpha, i in samples:
        m.update(alpha, i)
    return m


def index_of(axis_values, value):
    hits = np.flatnonzero(np.isclose(axis_values, value, rtol=0.0, atol=1e-9))
    assert hits.size == 1, (value, axis_values)
    return int(hits[0])


# --------------------------------------------------------------------------- strategies
def coordinate(lo, hi):
    # Inside the range, beyond it with the cloud's tail still touching the grid, at grid
    # lines and edges, and absurdly far away.
    return st.one_of(
        st.floats(lo, hi),
        st.floats(lo - 120.0, hi + 120.0),
        st.sampled_from([lo, hi, lo - 1.0, hi + 1.0, (lo + hi) / 2.0, lo + 4.0 * 7]),
        st.floats(-1e12, 1e12),
    )


alphas = st.tuples(*(coordinate(lo, hi) for lo, hi in PAPER_RANGES))
intensities = st.one_of(
    st.floats(0.0, 1.0),
    st.floats(0.0, 2e-3),  # near 0, around the drawing cutoff
    st.sampled_from([0.0, 1.0, 1.0, 1e-4, 1.01e-4, 1e-3, 0.5, 1.0 - 1e-12, math.nan]),
)
sample_lists = st.lists(st.tuples(alphas, intensities), min_size=1, max_size=6)


# --------------------------------------------------------------------------- the formula
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=sample_lists, resolution=st.sampled_from([4.0, 8.0]))
def test_every_cell_matches_dense_formula(samples, resolution):
    m = drawn(samples, resolution)
    ref = dense_reference(samples, resolution)
    assert m.values.shape == ref.shape
    np.testing.assert_allclose(m.values, ref, rtol=0.0, atol=TOL)
    assert m.values.min() >= 0.0 and m.values.max() <= 1.0
    # Truncating the clouds may only drop faint levels, never invent any.
    assert (m.values <= ref + 1e-9).all()


def test_many_samples_match_dense_formula():
    rng = np.random.default_rng(7)
    lo = np.array([r[0] for r in PAPER_RANGES]) - 30.0
    hi = np.array([r[1] for r in PAPER_RANGES]) + 30.0
    samples = list(zip(rng.uniform(lo, hi, (80, 3)), rng.uniform(0.0, 1.0, 80)))
    m = drawn(samples, 4.0)
    np.testing.assert_allclose(m.values, dense_reference(samples, 4.0), rtol=0.0, atol=TOL)


def test_other_widths_match_dense_formula():
    widths = (20.0, 40.0, 10.0)
    samples = [((10.0, 30.0, 50.0), 1.0), ((-40.0, 100.0, 120.0), 0.6), ((90.0, -20.0, 0.0), 0.9)]
    m = drawn(samples, 4.0, widths)
    np.testing.assert_allclose(m.values, dense_reference(samples, 4.0, widths), rtol=0.0, atol=TOL)


def test_one_degree_grid_matches_dense_formula():
    samples = [((10.3, 40.7, 90.2), 1.0), ((-85.0, 150.0, 5.0), 0.7),
               ((100.0, -30.0, 150.0), 0.95)]
    m = drawn(samples, 1.0)
    assert m.shape == (181, 181, 145) and m.values.shape == (181, 181, 145)
    ref = dense_reference(samples, 1.0, sparse=True)
    np.testing.assert_allclose(m.values, ref, rtol=0.0, atol=TOL)


def test_hand_worked_single_cloud():
    # i = 1 at a grid node: sigma = [15, 6.25, 6.25] deg, the level is 1 at the node and
    # exp(-0.5 (4 / sigma_j)^2) one 4-deg step away along axis j.
    m = DiscomfortMap()
    ar, pe, se = m.axes
    node = (2.0, 40.0, 88.0)
    k = tuple(index_of(a, v) for a, v in zip(m.axes, node))
    m.update(node, 1.0)
    assert m.values[k] == 1.0
    assert m.values.max() == 1.0
    a, p, s = k
    assert m.values[a, p + 1, s] == pytest.approx(math.exp(-0.5 * (4 / 6.25) ** 2), rel=1e-12)
    assert m.values[a, p - 1, s] == pytest.approx(math.exp(-0.5 * (4 / 6.25) ** 2), rel=1e-12)
    assert m.values[a + 1, p, s] == pytest.approx(math.exp(-0.5 * (4 / 15.0) ** 2), rel=1e-12)
    assert m.values[a, p, s + 1] == pytest.approx(math.exp(-0.5 * (4 / 6.25) ** 2), rel=1e-12)
    assert m.values[a + 1, p + 1, s + 1] == pytest.approx(
        math.exp(-0.5 * ((4 / 15.0) ** 2 + 2 * (4 / 6.25) ** 2)), rel=1e-12)


def test_half_intensity_halves_height_and_widths():
    m = DiscomfortMap()
    node = (2.0, 40.0, 88.0)
    a, p, s = (index_of(ax, v) for ax, v in zip(m.axes, node))
    m.update(node, 0.5)  # sigma = [7.5, 3.125, 3.125]
    assert m.values[a, p, s] == pytest.approx(0.5, rel=1e-12)
    step_pe = 0.5 * math.exp(-0.5 * (4 / 3.125) ** 2)
    assert m.values[a, p + 1, s] == pytest.approx(step_pe, rel=1e-12)


# --------------------------------------------------------------------------- eq. 2: max
def test_weaker_later_cloud_does_not_lower_the_map():
    m = DiscomfortMap()
    m.update((2.0, 40.0, 88.0), 0.9)
    before = m.values.copy()
    m.update((2.0, 40.0, 88.0), 0.4)
    np.testing.assert_array_equal(m.values, before)
    m.update((10.0, 48.0, 96.0), 0.6)  # overlapping: raises only where it is higher
    alone = drawn([((10.0, 48.0, 96.0), 0.6)]).values
    np.testing.assert_array_equal(m.values, np.maximum(before, alone))
    assert (m.values >= before).all() and (m.values > before).any()


def test_stronger_later_cloud_raises_the_map():
    m = DiscomfortMap()
    m.update((2.0, 40.0, 88.0), 0.3)
    m.update((2.0, 40.0, 88.0), 0.8)
    np.testing.assert_array_equal(m.values, drawn([((2.0, 40.0, 88.0), 0.8)]).values)


@pytest.mark.parametrize("nothing", [0.0, 0, math.nan, np.float64("nan"), np.float32("nan")])
def test_zero_and_nan_intensity_log_nothing(nothing):
    m = DiscomfortMap()
    m.update((2.0, 40.0, 88.0), nothing)
    assert not m.values.any()
    m.update((2.0, 40.0, 88.0), 0.7)
    before = m.values.copy()
    m.update((2.0, 40.0, 88.0), nothing)
    np.testing.assert_array_equal(m.values, before)


def test_nan_intensity_returns_quietly_whatever_the_state():
    m = DiscomfortMap()
    assert m.update((math.nan, 0.0, 0.0), math.nan) is None
    assert not m.values.any()


@pytest.mark.parametrize("alpha", [(200.0, 40.0, 88.0), (1e300, 0.0, 0.0), (-1e308, 1e308, 1e308),
                                   (0.0, -200.0, 50.0), (0.0, 50.0, 1e9)])
def test_cloud_far_off_the_grid_draws_nothing(alpha):
    m = DiscomfortMap()
    m.update(alpha, 1.0)
    assert not m.values.any()


@pytest.mark.parametrize("alpha", [(100.0, 40.0, 88.0), (0.0, -35.0, 88.0), (0.0, 40.0, 160.0),
                                   (-110.0, 170.0, -10.0)])
def test_cloud_tail_reaching_the_grid_is_drawn(alpha):
    m = drawn([(alpha, 1.0)])
    assert m.values.any()
    np.testing.assert_allclose(m.values, dense_reference([(alpha, 1.0)], 4.0), rtol=0.0, atol=TOL)


def test_update_accepts_arrays_lists_tuples_and_numpy_scalars():
    ref = drawn([((2.0, 40.0, 88.0), 0.7)]).values
    for alpha in ([2, 40, 88], (2.0, 40.0, 88.0), np.array([2.0, 40.0, 88.0]),
                  np.array([2, 40, 88]), np.array([2.0, 40.0, 88.0], dtype=np.float32)):
        for i in (0.7, np.float64(0.7), np.array(0.7)):
            np.testing.assert_array_equal(drawn([(alpha, i)]).values, ref)


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("bad", [-0.1, -1e-12, 1.0 + 1e-9, 2.0, math.inf, -math.inf, "high", None])
def test_bad_intensity_raises_naming_it(bad):
    m = DiscomfortMap()
    with pytest.raises(ValueError, match="intensity"):
        m.update((2.0, 40.0, 88.0), bad)
    assert not m.values.any()


@pytest.mark.parametrize("bad", [(math.nan, 40.0, 88.0), (2.0, math.inf, 88.0),
                                 (2.0, 40.0, -math.inf), np.array([2.0, np.nan, 88.0]),
                                 (2.0, 40.0), (2.0, 40.0, 88.0, 1.0), np.zeros((1, 3)), "abc",
                                 5.0, None])
@pytest.mark.parametrize("i", [0.5, 0.0])
def test_bad_alpha_raises_naming_it(bad, i):
    m = DiscomfortMap()
    with pytest.raises(ValueError, match="alpha_deg"):
        m.update(bad, i)
    assert not m.values.any()


@pytest.mark.parametrize("bad", [0.0, -4.0, math.nan, math.inf, "four", None])
def test_bad_resolution_raises_naming_it(bad):
    with pytest.raises(ValueError, match="resolution_deg"):
        DiscomfortMap(resolution_deg=bad)
    with pytest.raises(ValueError, match="resolution_deg"):
        grid_axes(bad)


@pytest.mark.parametrize("bad", [(0.0, 25.0, 25.0), (60.0, -25.0, 25.0), (60.0, math.nan, 25.0),
                                 (60.0, 25.0, math.inf), (60.0, 25.0), (60.0, 25.0, 25.0, 1.0),
                                 60.0, "abc"])
def test_bad_widths_raise_naming_them(bad):
    with pytest.raises(ValueError, match="widths_deg"):
        DiscomfortMap(widths_deg=bad)


# --------------------------------------------------------------------------- grid
def test_grid_axes_and_shapes():
    assert RANGES_DEG == PAPER_RANGES
    ar, pe, se = grid_axes(4.0)
    for got, want in zip((ar, pe, se), reference_axes(4.0)):
        np.testing.assert_array_equal(got, want)
        assert got.dtype == np.float64
    assert (len(ar), len(pe), len(se)) == (46, 46, 37)
    assert DiscomfortMap().shape == (46, 46, 37) and DiscomfortMap().values.size == 78_292
    assert [len(a) for a in grid_axes(1.0)] == [181, 181, 145]
    m = DiscomfortMap(1.0)
    assert m.shape == (181, 181, 145) and m.values.dtype == np.float64


@pytest.mark.parametrize("resolution", [7.0, 5.0, 0.1, 3.3, 50.0])
def test_grid_stops_at_last_value_not_above_the_bound(resolution):
    for axis, (lo, hi) in zip(grid_axes(resolution), PAPER_RANGES):
        assert axis[0] == lo
        assert axis[-1] <= hi and axis[-1] + resolution > hi + 1e-9
        np.testing.assert_allclose(np.diff(axis), resolution, rtol=1e-9)
    ar, pe, se = grid_axes(7.0)
    assert (ar[-1], pe[-1], se[-1]) == (85.0, 155.0, 140.0)


def test_properties():
    m = DiscomfortMap(8.0, [30, 20, 10])
    assert m.resolution_deg == 8.0 and m.widths_deg == (30.0, 20.0, 10.0)
    assert m.shape == tuple(len(a) for a in m.axes) == m.values.shape
    for got, want in zip(m.axes, reference_axes(8.0)):
        np.testing.assert_array_equal(got, want)


def test_values_is_live_and_reset_keeps_it_live():
    m = DiscomfortMap()
    v = m.values
    m.update((2.0, 40.0, 88.0), 1.0)
    assert v is m.values and v.max() == 1.0
    m.reset()
    assert not v.any() and v is m.values
    m.update((2.0, 40.0, 88.0), 0.5)
    assert v.max() == pytest.approx(0.5)


def test_copy_is_independent():
    m = drawn([((2.0, 40.0, 88.0), 0.8)], 8.0, (30.0, 20.0, 10.0))
    c = m.copy()
    assert (c.resolution_deg, c.widths_deg) == (m.resolution_deg, m.widths_deg)
    np.testing.assert_array_equal(c.values, m.values)
    c.update((46.0, 100.0, 16.0), 1.0)  # a node of the 8 deg grid
    m.reset()
    assert c.values.max() == 1.0 and not m.values.any()


# --------------------------------------------------------------------------- views
@pytest.fixture(scope="module")
def busy_map():
    rng = np.random.default_rng(3)
    lo = np.array([r[0] for r in PAPER_RANGES])
    hi = np.array([r[1] for r in PAPER_RANGES])
    return drawn(list(zip(rng.uniform(lo, hi, (40, 3)), rng.uniform(0.2, 1.0, 40))))


def nearest(axis_values, value):
    return int(np.argmin(np.abs(axis_values - value)))  # first of a tie: the lower value


@pytest.mark.parametrize("ar", [-90.0, 90.0, 2.0, -2.0, 10.0, 11.3, 12.9, -47.5, 89.0, 0.0, 4.0])
def test_layer_is_the_pe_se_slice_at_nearest_ar(busy_map, ar):
    ar_axis = busy_map.axes[0]
    got = busy_map.layer(ar)
    assert got.shape == (46, 37)
    np.testing.assert_array_equal(got, busy_map.values[nearest(ar_axis, ar), :, :])


@pytest.mark.parametrize("pe", [-20.0, 160.0, 40.0, 41.9, 42.1, 100.0, -18.5, 158.0, 42.0])
def test_cross_section_is_se_by_ar_at_nearest_pe(busy_map, pe):
    pe_axis = busy_map.axes[1]
    got = busy_map.cross_section(pe)
    assert got.shape == (37, 46)  # (n_se, n_ar)
    k = nearest(pe_axis, pe)
    for s in (0, 11, 36):
        for a in (0, 20, 45):
            assert got[s, a] == busy_map.values[a, k, s]
    np.testing.assert_array_equal(got, busy_map.values[:, k, :].T)


def test_max_over_ar_is_the_projection(busy_map):
    got = busy_map.max_over_ar()
    assert got.shape == (46, 37)
    np.testing.assert_array_equal(got, np.max(busy_map.values, axis=0))


def test_views_are_copies(busy_map):
    before = busy_map.values.copy()
    for view in (busy_map.layer(2.0), busy_map.cross_section(40.0), busy_map.max_over_ar()):
        view[...] = 7.0
    np.testing.assert_array_equal(busy_map.values, before)


def test_views_on_a_grid_that_stops_short():
    m = drawn([((85.0, 155.0, 140.0), 1.0)], 7.0)  # AR stops at 85, PE at 155
    np.testing.assert_array_equal(m.layer(90.0), m.values[-1])
    np.testing.assert_array_equal(m.cross_section(160.0), m.values[:, -1, :].T)


@pytest.mark.parametrize("bad", [-90.001, 90.5, 180.0, math.nan, math.inf, "x"])
def test_layer_outside_range_raises(busy_map, bad):
    with pytest.raises(ValueError, match="ar_deg"):
        busy_map.layer(bad)


@pytest.mark.parametrize("bad", [-20.5, 160.001, -90.0, math.nan, None])
def test_cross_section_outside_range_raises(busy_map, bad):
    with pytest.raises(ValueError, match="pe_deg"):
        busy_map.cross_section(bad)


# --------------------------------------------------------------------------- from_samples
@settings(max_examples=25, deadline=None)
@given(samples=st.lists(st.tuples(alphas, intensities), max_size=12),
       resolution=st.sampled_from([4.0, 8.0]))
def test_from_samples_equals_sequential_updates(samples, resolution):
    alpha = np.array([a for a, _ in samples], dtype=float).reshape(-1, 3)
    inten = np.array([i for _, i in samples], dtype=float)
    m = DiscomfortMap.from_samples(alpha, inten, resolution_deg=resolution)
    np.testing.assert_array_equal(m.values, drawn(samples, resolution).values)


def test_from_samples_session_like():
    rng = np.random.default_rng(11)
    n = 3000
    t = np.arange(n) * 0.01
    alpha = np.column_stack([10 * np.sin(t), 60 + 40 * np.sin(0.3 * t), 90 + 20 * np.cos(0.2 * t)])
    inten = np.clip(np.sin(0.5 * t), 0.0, 1.0)
    inten[rng.choice(n, 200, replace=False)] = np.nan  # input faults
    alpha[np.isnan(inten)] = np.nan  # ... whose states are not even looked at
    m = DiscomfortMap.from_samples(alpha, inten, resolution_deg=4.0, widths_deg=(60, 25, 25))
    seq = DiscomfortMap()
    for a, i in zip(alpha, inten):
        seq.update(a, i)
    np.testing.assert_array_equal(m.values, seq.values)
    assert m.values.max() > 0.9


def test_from_samples_empty_and_errors():
    assert not DiscomfortMap.from_samples(np.zeros((0, 3)), np.zeros(0)).values.any()
    with pytest.raises(ValueError, match="alpha_deg"):
        DiscomfortMap.from_samples(np.zeros((4, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="intensity"):
        DiscomfortMap.from_samples(np.zeros((4, 3)), np.zeros(5))
    with pytest.raises(ValueError, match="intensity.*sample 2"):
        DiscomfortMap.from_samples(np.zeros((4, 3)), [0.1, 0.2, 1.5, 0.3])
    with pytest.raises(ValueError, match="alpha_deg.*sample 1"):
        DiscomfortMap.from_samples([[0, 0, 0], [0, np.inf, 0]], [0.5, 0.5])
    with pytest.raises(ValueError, match="resolution_deg"):
        DiscomfortMap.from_samples(np.zeros((1, 3)), [0.5], resolution_deg=0)


@pytest.mark.parametrize("chunk", [1, 50, 700])
def test_big_clouds_drawn_in_slabs_match(monkeypatch, chunk):
    # White box: clouds bigger than _CHUNK_CELLS (on fine grids) are drawn slab by slab.
    import bullet_therapy.discomfort_map as dm

    samples = [((2.0, 40.0, 88.0), 1.0), ((-60.0, 150.0, 10.0), 0.8), ((30.0, 0.0, 130.0), 0.3)]
    whole = drawn(samples, 4.0)
    monkeypatch.setattr(dm, "_CHUNK_CELLS", chunk)
    slabs = drawn(samples, 4.0)
    np.testing.assert_allclose(slabs.values, whole.values, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(slabs.values, dense_reference(samples, 4.0), rtol=0.0, atol=TOL)
