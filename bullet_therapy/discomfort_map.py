"""The discomfort map: Gaussian clouds logged over the shoulder's range of motion.

A map holds one discomfort level in [0, 1] per cell of a regular grid over the shoulder
state ``alpha = [AR, PE, SE]`` (degrees, DESIGN.md sections 1-2). Each sample of the
participant's input ``i`` at the estimated state ``alpha_hat`` adds an ellipsoidal Gaussian
cloud centred on ``alpha_hat``, whose height and widths grow with ``i``, and a cell keeps the
highest level any cloud gave it (`DiscomfortMap.update`).

Axis order is ``(AR, PE, SE)`` everywhere, as in ``alpha``:

- AR from -90 to 90, PE from -20 to 160, SE from 0 to 144 degrees, inclusive, in steps of
  ``resolution_deg`` (default 4: 46 x 46 x 37 = 78,292 cells; 1 deg: 181 x 181 x 145).
  When a range is not a multiple of the resolution, its axis stops at the last grid value
  that does not exceed the upper bound (`grid_axes`).

Pure numpy, no I/O. Example:

>>> m = DiscomfortMap()
>>> m.shape
(46, 46, 37)
>>> m.update([2.0, 40.0, 88.0], 1.0)       # a grid node: AR -90 + 4k, PE -20 + 4k, SE 4k
>>> float(m.values.max())
1.0
>>> ar, pe, se = m.axes
>>> float(pe[m.values.max(axis=(0, 2)).argmax()])
40.0
"""

from __future__ import annotations

import math

import numpy as np

# The map's grid spans the anatomical ranges of [AR, PE, SE] (paper Sec. II-A).
from .shoulder import RANGES_DEG

__all__ = ["RANGES_DEG", "WIDTHS_DEG", "DiscomfortMap", "grid_axes", "interpolate_layer"]


#: Default cloud widths [w_AR, w_PE, w_SE] in degrees (the paper's; see DiscomfortMap.update).
WIDTHS_DEG = (60.0, 25.0, 25.0)

#: Levels below this are not drawn. Every cell then stays within _CUTOFF of the exact
#: formula, since a cloud's level is at most i times any one of its three 1-D factors.
_CUTOFF = 1e-4

# Cloud blocks up to this many cells are drawn in one go (all of them on the 4 deg grid);
# bigger ones in slabs of about this size (256 kB), which stay in the CPU cache.
_CHUNK_CELLS = 32768

# Slack on the float grid arithmetic, so that e.g. 180 / 0.1 still counts 1801 values.
_GRID_SLACK = 1e-9

_ALPHA_MESSAGE = "alpha_deg must be 3 finite angles [AR, PE, SE] in degrees; got {!r}"


def _positive_finite(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive finite number of degrees; got {value!r}")
    return v


def _grid_counts(resolution_deg):
    return tuple(int(math.floor((hi - lo) / resolution_deg + _GRID_SLACK)) + 1
                 for lo, hi in RANGES_DEG)


def grid_axes(resolution_deg=4.0):
    """The map's grid axes ``(ar, pe, se)`` in degrees, for a grid step of `resolution_deg`.

    Each axis starts at the lower bound of its range in `RANGES_DEG` and steps by
    `resolution_deg`; when the range is not a multiple of the step, the axis stops at the
    last grid value that does not exceed the upper bound (7 deg: AR runs -90, -83, ..., 85).

    Parameters
    ----------
    resolution_deg : float
        Grid step in degrees, positive and finite.

    Returns
    -------
    (ar, pe, se) : tuple of three 1-D float64 arrays

    Raises
    ------
    ValueError
        If `resolution_deg` is not positive and finite.

    Examples
    --------
    >>> ar, pe, se = grid_axes(4.0)
    >>> len(ar), len(pe), len(se)
    (46, 46, 37)
    >>> float(se[0]), float(se[-1])
    (0.0, 144.0)
    """
    h = _positive_finite(resolution_deg, "resolution_deg")
    axes = []
    for (lo, hi), n in zip(RANGES_DEG, _grid_counts(h)):
        # min() keeps float rounding (e.g. -90 + 1800 * 0.1) from poking past the bound.
        axes.append(np.minimum(lo + h * np.arange(n, dtype=np.float64), hi))
    return tuple(axes)


class DiscomfortMap:
    """A discomfort map over the shoulder grid ``(AR, PE, SE)``, built one sample at a time.

    Parameters
    ----------
    resolution_deg : float, optional
        Grid step in degrees (default 4, as in the paper). See `grid_axes`.
    widths_deg : sequence of 3 floats, optional
        Cloud widths ``[w_AR, w_PE, w_SE]`` in degrees (default 60, 25, 25, the paper's):
        a cloud of intensity ``i`` has standard deviations ``i * widths_deg / 4``.

    Attributes
    ----------
    values : ndarray, shape (n_ar, n_pe, n_se), float64
        The map itself, **live**: it is the array `update` writes into (not a copy), so a
        reference to it follows the map; `reset` zeroes it in place. Writing into it
        changes the map. Use `copy` or ``values.copy()`` for a snapshot.
    axes : tuple of three 1-D arrays
        Grid values ``(ar, pe, se)`` in degrees.
    resolution_deg : float
    widths_deg : tuple of 3 floats
    shape : tuple ``(n_ar, n_pe, n_se)``

    Notes
    -----
    Every cell is within 1e-4 of the exact, dense evaluation of the paper's formula (never
    above it, beyond float rounding): levels below 1e-4 are not drawn, which is what lets
    an update touch only a small box of cells. An update costs about 10 us on the 4 deg
    grid and 0.1 ms on the 1 deg grid (``python bench/bench_map.py``). `update` works in
    scratch buffers of the map, so one map must not be updated from two threads at once.

    Examples
    --------
    >>> m = DiscomfortMap(resolution_deg=4.0)
    >>> m.update([2.0, 40.0, 88.0], 0.8)       # a button press at [AR, PE, SE], on a node
    >>> m.update([2.0, 40.0, 88.0], 0.3)       # a weaker one does not lower the map
    >>> round(float(m.values.max()), 6)
    0.8
    >>> m.layer(2.0).shape                     # PE x SE at AR = 2
    (46, 37)
    """

    def __init__(self, resolution_deg=4.0, widths_deg=WIDTHS_DEG):
        h = _positive_finite(resolution_deg, "resolution_deg")
        try:
            w = tuple(float(v) for v in widths_deg)
        except (TypeError, ValueError):
            w = ()
        if len(w) != 3 or not all(math.isfinite(v) and v > 0.0 for v in w):
            raise ValueError("widths_deg must be 3 positive finite widths [w_AR, w_PE, w_SE] "
                             f"in degrees; got {widths_deg!r}")

        self._h = h
        self._w = w
        self._axes = grid_axes(h)
        for a in self._axes:
            a.flags.writeable = False
        self._shape = tuple(len(a) for a in self._axes)
        self._values = np.zeros(self._shape, dtype=np.float64)

        # Everything update() needs, as Python scalars: math on floats is several times
        # cheaper per call than numpy on scalars. Box limits are worked out in grid steps.
        self._inv_h = 1.0 / h
        self._origin_steps = tuple(lo / h for lo, _ in RANGES_DEG)
        self._last = tuple(n - 1 for n in self._shape)
        self._quarter_w = tuple(v / 4.0 for v in w)
        self._quarter_w_steps = tuple(q / h for q in self._quarter_w)
        self._log_cutoff = math.log(_CUTOFF)

        # The three 1-D Gaussian factors exp(-z^2), z_j = (x - c_j) / (sqrt(2) sigma_j), come
        # out of ONE small matrix product, coef (3, 6) @ basis (6, n_max) with basis rows
        # [x, 1] per axis, then three in-place ufuncs over all axes at once: per-call numpy
        # overhead, not arithmetic, is what costs here. -z^2 <= 0 keeps every level <= i,
        # and z is exactly 0 on a centre that is a grid node. x is measured from the middle
        # of each range, to keep the cancellation in z small.
        self._mid = tuple((lo + hi) / 2.0 for lo, hi in RANGES_DEG)
        self._inv_scale_at_1 = tuple(1.0 / (math.sqrt(2.0) * q) for q in self._quarter_w)
        n_max = max(self._shape)
        basis = np.zeros((6, n_max))
        for j, (a, mid) in enumerate(zip(self._axes, self._mid)):
            basis[2 * j] = a[-1] - mid  # padding past the axis end, never read back
            basis[2 * j, : len(a)] = a - mid
            basis[2 * j + 1] = 1.0
        self._basis = basis
        self._coef = np.zeros((3, 6))
        self._coef_flat = self._coef.reshape(18)  # a view: setting items fills _coef
        self._factors = np.empty((3, n_max))
        # Views prepared once, shaped for the outer product: AR and PE as columns, SE as a row.
        self._g_ar = self._factors[0][:, None]
        self._g_pe = self._factors[1][:, None]
        self._g_se = self._factors[2:3]

        # Scratch for one slab of a big cloud block (allocating it per call would cost more
        # than the arithmetic): a slab is at least one AR row of the largest box, and the
        # box half-width i * w/4 * sqrt(2 ln(i / cutoff)) grows with i, so i = 1 bounds it.
        reach = math.sqrt(-2.0 * self._log_cutoff)
        m_max = [min(n, int(2.0 * q * reach) + 3)
                 for n, q in zip(self._shape, self._quarter_w_steps)]
        self._scratch = np.empty(max(_CHUNK_CELLS, m_max[1] * m_max[2]))

    # ------------------------------------------------------------------ properties
    @property
    def values(self):
        """The live map, shape ``(n_ar, n_pe, n_se)``, float64, in [0, 1] (not a copy)."""
        return self._values

    @property
    def axes(self):
        """Grid values ``(ar, pe, se)`` in degrees, three read-only 1-D arrays."""
        return self._axes

    @property
    def resolution_deg(self):
        """Grid step in degrees."""
        return self._h

    @property
    def widths_deg(self):
        """Cloud widths ``(w_AR, w_PE, w_SE)`` in degrees."""
        return self._w

    @property
    def shape(self):
        """``(n_ar, n_pe, n_se)``."""
        return self._shape

    def __repr__(self):
        return (f"DiscomfortMap(resolution_deg={self._h!r}, widths_deg={self._w!r}) "
                f"shape={self._shape}, max={float(self._values.max()):.3f}")

    # ------------------------------------------------------------------ drawing
    def update(self, alpha_deg, intensity):
        """Log one sample: a Gaussian cloud of `intensity` centred on `alpha_deg`.

        Paper eqs. 2-4::

            f(alpha) = i * prod_j exp(-0.5 ((alpha_j - alpha_hat_j) / sigma_j)^2)   (3)
            sigma    = i * [w_AR, w_PE, w_SE] / 4                                    (4)
            I        = max(I, f)                                                     (2)

        Only the box of cells where each 1-D factor, times ``i``, reaches 1e-4 is touched;
        every cell stays within 1e-4 of the dense formula.

        Parameters
        ----------
        alpha_deg : sequence of 3 floats
            Estimated shoulder state ``[AR, PE, SE]`` in degrees. It may lie outside the
            grid: whatever part of the cloud reaches the grid is drawn.
        intensity : float
            Participant input ``i`` in [0, 1]. ``0`` logs nothing; NaN (no reading, e.g.
            a faulted input device) logs nothing and returns quietly, without looking at
            `alpha_deg`. Levels below 1e-4, including whole clouds with ``i <= 1e-4``,
            are not drawn.

        Raises
        ------
        ValueError
            If `intensity` is outside [0, 1] (and not NaN), or `alpha_deg` is not three
            finite numbers.

        Examples
        --------
        >>> m = DiscomfortMap()
        >>> m.update([2.0, 40.0, 88.0], 1.0)            # on a grid node
        >>> m.update([2.0, 40.0, 88.0], float("nan"))   # input fault: nothing logged
        >>> ar, pe, se = m.axes
        >>> a, p, s = [int(np.flatnonzero(x == v)[0]) for x, v in zip(m.axes, (2, 44, 88))]
        >>> round(float(m.values[a, p, s]), 6)          # one 4-deg step along PE
        0.81481
        """
        try:
            i = float(intensity)
        except (TypeError, ValueError):
            i = 2.0  # not a number: refused below, with the value named
        if i != i:
            return
        if not 0.0 <= i <= 1.0:
            raise ValueError("intensity must be in [0, 1] (or NaN for no reading); "
                             f"got {intensity!r}")
        if type(alpha_deg) is np.ndarray and alpha_deg.shape == (3,):
            a0, a1, a2 = alpha_deg.tolist()
        else:
            a0, a1, a2 = _three_floats(alpha_deg)
        if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)):
            raise ValueError(_ALPHA_MESSAGE.format(alpha_deg))
        if i > _CUTOFF:
            self._draw(a0, a1, a2, i)

    def _draw(self, a0, a1, a2, i):
        # Validated scalars in, no checks here: from_samples validates in bulk and calls this.
        t = i * math.sqrt(2.0 * (math.log(i) - self._log_cutoff))
        inv_h = self._inv_h
        o0, o1, o2 = self._origin_steps
        q0, q1, q2 = self._quarter_w_steps
        l0, l1, l2 = self._last

        # Box per axis, in grid steps from the origin: cells where i * g_j >= cutoff, i.e.
        # |x - c| <= sigma * sqrt(2 ln(i / cutoff)). Comparing in float before ceil/floor
        # keeps centres far off the grid from ever making huge ints.
        u = a0 * inv_h - o0
        r = t * q0
        if u - r > l0 or u + r < 0.0:
            return
        lo0 = math.ceil(u - r) if u > r else 0
        hi0 = math.floor(u + r) + 1 if u + r < l0 else l0 + 1
        u = a1 * inv_h - o1
        r = t * q1
        if u - r > l1 or u + r < 0.0:
            return
        lo1 = math.ceil(u - r) if u > r else 0
        hi1 = math.floor(u + r) + 1 if u + r < l1 else l1 + 1
        u = a2 * inv_h - o2
        r = t * q2
        if u - r > l2 or u + r < 0.0:
            return
        lo2 = math.ceil(u - r) if u > r else 0
        hi2 = math.floor(u + r) + 1 if u + r < l2 else l2 + 1
        m0 = hi0 - lo0
        m1 = hi1 - lo1
        m2 = hi2 - lo2
        if m0 <= 0 or m1 <= 0 or m2 <= 0:
            return  # the box fell between two grid lines

        inv_i = 1.0 / i
        e0, e1, e2 = self._inv_scale_at_1
        e0 *= inv_i
        e1 *= inv_i
        e2 *= inv_i
        mid0, mid1, mid2 = self._mid
        c = self._coef_flat
        c[0] = e0
        c[1] = e0 * (mid0 - a0)
        c[8] = e1
        c[9] = e1 * (mid1 - a1)
        c[16] = e2
        c[17] = e2 * (mid2 - a2)
        g = self._factors
        np.dot(self._coef, self._basis, out=g)
        np.square(g, out=g)
        np.negative(g, out=g)
        np.exp(g, out=g)

        # The outer product as two rank-1 matrix products (BLAS): PE x SE first, then AR
        # against that pair flattened. Much faster than numpy broadcasting, which pays a
        # loop dispatch per short row.
        g_ar = self._g_ar[lo0:hi0]
        g_ar *= i
        m12 = m1 * m2
        f12 = np.dot(self._g_pe[lo1:hi1], self._g_se[:, lo2:hi2]).reshape(1, m12)
        if m0 * m12 <= _CHUNK_CELLS:
            f = np.dot(g_ar, f12).reshape(m0, m1, m2)
            view = self._values[lo0:hi0, lo1:hi1, lo2:hi2]
            np.maximum(view, f, out=view)
            return
        # A big box (fine grids): slabs of AR whose cloud block stays in cache between
        # being written and being read back, reusing one scratch buffer.
        step = max(1, _CHUNK_CELLS // m12)
        values = self._values
        scratch = self._scratch
        for a in range(0, m0, step):
            b = min(a + step, m0)
            f = np.dot(g_ar[a:b], f12, out=scratch[: (b - a) * m12].reshape(b - a, m12))
            view = values[lo0 + a : lo0 + b, lo1:hi1, lo2:hi2]
            np.maximum(view, f.reshape(b - a, m1, m2), out=view)

    def add_cloud(self, center_deg, intensity, sigma_deg):
        """Draw one Gaussian cloud of peak `intensity` and standard deviations `sigma_deg`
        ``[AR, PE, SE]`` (degrees) centred on `center_deg`, keeping the maximum (eq. 2).

        What a task's reference cloud with its own widths is (DESIGN.md section 7); a press
        is `update`, whose widths follow from the intensity. Evaluated on every cell (a
        reference is drawn once per trial), so every cell is the exact formula.

        >>> m = DiscomfortMap()
        >>> m.add_cloud([2.0, 40.0, 88.0], 0.5, [15.0, 8.0, 10.0])
        >>> a, p, s = [int(np.flatnonzero(x == v)[0]) for x, v in zip(m.axes, (2, 48, 88))]
        >>> round(float(m.values[a, p, s]), 6)          # one sigma along PE: 0.5 exp(-1/2)
        0.303265
        """
        i = float(intensity)
        if not 0.0 <= i <= 1.0:
            raise ValueError(f"intensity must be in [0, 1]; got {intensity!r}")
        c = _three_floats(center_deg)
        s = _three_floats(sigma_deg)
        if not all(math.isfinite(v) for v in c) or not all(math.isfinite(v) and v > 0 for v in s):
            raise ValueError(f"center_deg must be finite and sigma_deg positive; got {center_deg!r}, {sigma_deg!r}")
        g = [np.exp(-0.5 * ((ax - cj) / sj) ** 2) for ax, cj, sj in zip(self._axes, c, s)]
        f = i * g[0][:, None, None] * g[1][None, :, None] * g[2][None, None, :]
        np.maximum(self._values, f, out=self._values)

    def reset(self):
        """Zero the map in place (references to `values` stay valid)."""
        self._values.fill(0.0)

    def copy(self):
        """An independent copy of this map (same grid, widths and values)."""
        new = type(self)(self._h, self._w)
        np.copyto(new._values, self._values)
        return new

    @classmethod
    def from_samples(cls, alpha_deg, intensity, resolution_deg=4.0, widths_deg=WIDTHS_DEG):
        """Rebuild a map from logged samples, as `update` would have drawn it.

        Samples are applied in order; samples whose intensity is NaN (no reading) are
        skipped, whatever their state. This is how a saved session's ``map`` is checked
        against its ``alpha_hat_deg`` and ``intensity`` (DESIGN.md section 3).

        Parameters
        ----------
        alpha_deg : array_like, shape (N, 3)
            Shoulder states ``[AR, PE, SE]`` in degrees.
        intensity : array_like, shape (N,)
            Intensities in [0, 1], or NaN.
        resolution_deg, widths_deg
            As for `DiscomfortMap`.

        Raises
        ------
        ValueError
            On mismatched shapes, an intensity outside [0, 1], or a non-finite state in a
            sample that has an intensity. The message gives the first bad sample's index.

        Examples
        --------
        >>> alpha = [[0, 40, 90], [0, 44, 90], [10, 60, 100]]
        >>> m = DiscomfortMap.from_samples(alpha, [0.5, float("nan"), 0.9])
        >>> round(float(m.values.max()), 6)
        0.9
        """
        a = np.asarray(alpha_deg, dtype=np.float64)
        v = np.asarray(intensity, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError("alpha_deg must have shape (N, 3), [AR, PE, SE] per row; "
                             f"got shape {a.shape}")
        if v.shape != (a.shape[0],):
            raise ValueError(f"intensity must have shape ({a.shape[0]},) to match alpha_deg; "
                             f"got shape {v.shape}")
        keep = ~np.isnan(v)
        bad = np.flatnonzero(keep & ~((v >= 0.0) & (v <= 1.0)))
        if bad.size:
            k = int(bad[0])
            raise ValueError("intensity must be in [0, 1] (or NaN for no reading); "
                             f"sample {k} is {float(v[k])!r}")
        bad = np.flatnonzero(keep & ~np.isfinite(a).all(axis=1))
        if bad.size:
            k = int(bad[0])
            raise ValueError("alpha_deg must be finite angles in degrees; "
                             f"sample {k} is {a[k].tolist()!r}")
        m = cls(resolution_deg, widths_deg)
        drawn = keep & (v > _CUTOFF)
        draw = m._draw
        for (a0, a1, a2), i in zip(a[drawn].tolist(), v[drawn].tolist()):
            draw(a0, a1, a2, i)
        return m

    # ------------------------------------------------------------------ views
    def _nearest(self, axis, value, name):
        lo, hi = RANGES_DEG[axis]
        try:
            x = float(value)
        except (TypeError, ValueError):
            x = math.nan
        if not lo <= x <= hi:  # also refuses NaN
            raise ValueError(f"{name} must be in [{lo:g}, {hi:g}] degrees; got {value!r}")
        # Nearest grid index; a tie between two grid values goes to the lower one.
        k = math.ceil((x - lo) * self._inv_h - 0.5)
        return min(max(k, 0), self._last[axis])

    def layer(self, ar_deg):
        """The PE x SE layer at the grid AR nearest to `ar_deg` (paper Fig. 3a, one layer).

        Returns
        -------
        ndarray, shape (n_pe, n_se)
            A copy; rows follow ``axes[1]`` (PE), columns ``axes[2]`` (SE).

        Raises
        ------
        ValueError
            If `ar_deg` is outside [-90, 90].

        Examples
        --------
        >>> m = DiscomfortMap()
        >>> m.update([10.0, 40.0, 88.0], 1.0)
        >>> m.layer(10.0).shape
        (46, 37)
        """
        return self._values[self._nearest(0, ar_deg, "ar_deg")].copy()

    def layer_at(self, ar_deg=0.0):
        """The PE x SE layer at `ar_deg` interpolated linearly between the two nearest AR
        layers (weights by distance): on the 4 deg grid, AR = 0 is half of AR = -2 and half
        of AR = +2. What the layer reading of the map score compares (DESIGN.md section 5).

        >>> m = DiscomfortMap()
        >>> m.update([2.0, 40.0, 88.0], 1.0)
        >>> a = [int(np.flatnonzero(m.axes[0] == v)[0]) for v in (-2, 2)]
        >>> bool(np.allclose(m.layer_at(0.0), 0.5 * (m.values[a[0]] + m.values[a[1]])))
        True
        """
        return interpolate_layer(self._values, self._axes[0], ar_deg)

    def max_over_ar(self):
        """The map's maximum over AR, all layers overlaid (paper Fig. 3a).

        Returns
        -------
        ndarray, shape (n_pe, n_se)
            Rows follow ``axes[1]`` (PE), columns ``axes[2]`` (SE).

        Examples
        --------
        >>> m = DiscomfortMap()
        >>> m.update([10.0, 40.0, 88.0], 1.0)
        >>> round(float(m.max_over_ar().max()), 6)
        1.0
        """
        return self._values.max(axis=0)

    def cross_section(self, pe_deg):
        """The SE x AR cross-section at the grid PE nearest to `pe_deg` (paper Fig. 3b).

        Returns
        -------
        ndarray, shape (n_se, n_ar)
            A copy; rows follow ``axes[2]`` (SE), columns ``axes[0]`` (AR), i.e.
            ``values[:, k, :].T`` for the PE index ``k``.

        Raises
        ------
        ValueError
            If `pe_deg` is outside [-20, 160].

        Examples
        --------
        >>> m = DiscomfortMap()
        >>> m.update([10.0, 40.0, 88.0], 1.0)
        >>> m.cross_section(40.0).shape
        (37, 46)
        """
        return self._values[:, self._nearest(1, pe_deg, "pe_deg"), :].T.copy()


def interpolate_layer(values, ar_axis, ar_deg=0.0):
    """``values`` (n_ar, n_pe, n_se) at AR = `ar_deg`: linear between the two nearest AR
    layers of the grid axis ``ar_axis`` (the nearest face outside it). Returns (n_pe, n_se)."""
    ar = np.asarray(ar_axis, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(ar) == 1:
        return v[0].copy()
    x = min(max(float(ar_deg), float(ar[0])), float(ar[-1]))
    k = min(max(int(np.searchsorted(ar, x, side="right")) - 1, 0), len(ar) - 2)
    w = (x - ar[k]) / (ar[k + 1] - ar[k])
    return (1.0 - w) * v[k] + w * v[k + 1]


def _three_floats(alpha_deg):
    try:
        a0, a1, a2 = alpha_deg
        return float(a0), float(a1), float(a2)
    except (TypeError, ValueError):
        raise ValueError(_ALPHA_MESSAGE.format(alpha_deg)) from None
