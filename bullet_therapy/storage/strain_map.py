"""Strain maps in the partner group's layout, beside our discomfort map (issue 15).

Their layout: one ``.npy`` file holding a float array ``strain[AR][PE][SE]`` on a 4 deg
grid of shape 48 x 45 x 36 (`THEIR_SHAPE`): AR -90..98, PE -20..156, SE 0..140 degrees,
both ends included (`their_axes`). NaN means "not computed there".

Their nodes sit on ours: on our 4 deg grid (`bullet_therapy.discomfort_map.grid_axes`: AR
-90..90, PE -20..160, SE 0..144, 46 x 46 x 37) their index ``k`` on an axis is our index
``k`` on that axis (both grids start at the same angle, step 4 deg). So

- their AR 0..45 -> our AR 0..45 (their AR 46, 47 = 94, 98 deg are beyond ours: dropped);
- their PE 0..44 -> our PE 0..44 (our PE 45 = 160 deg has no node of theirs: NaN);
- their SE 0..35 -> our SE 0..35 (our SE 36 = 144 deg has no node of theirs: NaN).

On another grid step of ours, only the nodes at the same angles are matched (`to_our_grid`:
the others are NaN). The normalisation (`normalised`) divides by the largest finite value and
clips to [0, 1]. The combined map (`combined`) is, per cell, the larger of the discomfort
level and the normalised strain, NaN only where both are NaN.

Pure numpy except the reader `read_strain_map` and the writers `write_their_layout`,
`export_strain_layout`. Example:

>>> from bullet_therapy.discomfort_map import grid_axes
>>> s = np.zeros(THEIR_SHAPE)
>>> s[23, 15, 22] = 5.0                    # AR 2, PE 40, SE 88 deg in their layout
>>> ours = to_our_grid(normalised(s), grid_axes(4.0))
>>> ours.shape, float(np.nanmax(ours)), [int(i[0]) for i in np.nonzero(ours == 1.0)]
((46, 46, 37), 1.0, [23, 15, 22])
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BadInput

__all__ = ["THEIR_LO_DEG", "THEIR_HI_DEG", "THEIR_STEP_DEG", "THEIR_SHAPE", "MAX_FILE_BYTES",
           "StrainMapError", "their_axes", "read_strain_map", "to_our_grid", "normalised",
           "combined", "to_their_layout", "write_their_layout", "StrainOnGrid", "load_for_grid",
           "display_map", "export_strain_layout", "SECOND_VIEWS", "StrainViews"]

#: Their grid: lower and upper angles [AR, PE, SE] (degrees, both included) and step.
THEIR_LO_DEG = (-90.0, -20.0, 0.0)
THEIR_HI_DEG = (98.0, 156.0, 140.0)
THEIR_STEP_DEG = 4.0
THEIR_SHAPE = (48, 45, 36)
#: A strain file is 622,080 bytes of float64 plus a header; anything over this is refused
#: before it is read.
MAX_FILE_BYTES = 2_000_000

_MAGIC = b"\x93NUMPY"
_NAMES = ("AR", "PE", "SE")
# Two angles closer than this (degrees) are the same node.
_SAME_DEG = 1e-6


class StrainMapError(BadInput):
    """A strain-map file that cannot be used; the message is one line naming the file."""


def their_axes():
    """Their grid axes ``(ar, pe, se)`` in degrees.

    >>> [(len(a), float(a[0]), float(a[-1])) for a in their_axes()]
    [(48, -90.0, 98.0), (45, -20.0, 156.0), (36, 0.0, 140.0)]
    """
    return tuple(lo + THEIR_STEP_DEG * np.arange(n, dtype=np.float64)
                 for lo, n in zip(THEIR_LO_DEG, THEIR_SHAPE))


# -- reading ------------------------------------------------------------------------------

def read_strain_map(path):
    """Read a strain map in their layout: a ``.npy`` file of a float array of shape
    `THEIR_SHAPE`, values finite or NaN, at most `MAX_FILE_BYTES`. No pickles are ever
    loaded. Returns a C-ordered float64 copy ``[AR][PE][SE]``.

    Raises `StrainMapError` (one line naming the file and what is wrong) for anything else:
    a missing file, another format, a pickled or object array, another dtype or shape, a
    cut-short file, bytes after the array, an infinite value.
    """
    p = Path(path)

    def bad(what):
        return StrainMapError(f"{p}: strain map: {what}")

    try:
        size = p.stat().st_size
    except OSError as e:
        raise bad(f"cannot read it ({e.strerror or type(e).__name__})") from None
    if not p.is_file():
        raise bad("not a file")
    if size > MAX_FILE_BYTES:
        raise bad(f"{size} bytes, more than the {MAX_FILE_BYTES} a {THEIR_SHAPE} float array needs")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise bad(f"cannot read it ({e.strerror or type(e).__name__})") from None
    return _parse(data, bad)


def _parse(data, bad):
    if not data.startswith(_MAGIC):
        raise bad("not a .npy file (expected a numpy array saved with numpy.save)")
    f = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except Exception as e:   # noqa: BLE001 - a header numpy cannot parse, whatever it raised
        raise bad(f"not a readable .npy header ({_first_line(e)})") from None
    if dtype.hasobject:
        raise bad("an object (pickled) array: refused, only plain float arrays are read")
    if dtype.kind != "f" or dtype.fields is not None or dtype.subdtype is not None:
        raise bad(f"dtype {dtype}, expected float64 or float32")
    if tuple(shape) != THEIR_SHAPE:
        raise bad(f"shape {tuple(shape)}, expected {THEIR_SHAPE} = [AR][PE][SE] on the 4 deg grid "
                  "AR -90..98, PE -20..156, SE 0..140")
    need = int(np.prod(THEIR_SHAPE)) * dtype.itemsize
    body = data[f.tell():]
    if len(body) < need:
        raise bad(f"cut short: {len(body)} bytes of data, expected {need}")
    if len(body) > need:
        raise bad(f"{len(body) - need} bytes after the array")
    a = np.frombuffer(body, dtype=dtype, count=int(np.prod(THEIR_SHAPE)))
    a = a.reshape(THEIR_SHAPE, order="F" if fortran else "C").astype(np.float64, order="C")
    inf = np.isinf(a)
    if inf.any():
        k = tuple(int(i) for i in np.argwhere(inf)[0])
        angles = ", ".join(f"{n} {lo + THEIR_STEP_DEG * i:g}" for n, lo, i in zip(_NAMES, THEIR_LO_DEG, k))
        raise bad(f"value at index {list(k)} ({angles} deg) is {a[k]!r}: expected finite numbers or NaN")
    return a


def _first_line(e):
    text = str(e).strip().splitlines()
    return (text[0] if text else type(e).__name__)[:160]


# -- grids -------------------------------------------------------------------------------

def _matches(our_axis, j):
    """``(ours, theirs)``: index arrays of the nodes of ``our_axis`` and of their axis ``j``
    at the same angle."""
    a = np.asarray(our_axis, dtype=np.float64)
    u = (a - THEIR_LO_DEG[j]) / THEIR_STEP_DEG
    k = np.rint(u)
    ok = (np.abs(u - k) * THEIR_STEP_DEG < _SAME_DEG) & (k >= 0) & (k < THEIR_SHAPE[j])
    return np.flatnonzero(ok), k[ok].astype(np.intp)


def _check_shape(values, shape, what):
    v = np.asarray(values, dtype=np.float64)
    if v.shape != tuple(shape):
        raise ValueError(f"{what}: expected shape {tuple(shape)}, got {v.shape}")
    return v


def to_our_grid(strain, our_axes):
    """Their-layout ``strain`` (shape `THEIR_SHAPE`) on our grid ``our_axes`` = ``(ar, pe,
    se)``: each of our nodes takes their value at the same angles; NaN where they have no
    node (on the 4 deg grid: PE 160 and SE 144; see the module docstring).

    >>> from bullet_therapy.discomfort_map import grid_axes
    >>> s = np.arange(np.prod(THEIR_SHAPE), dtype=float).reshape(THEIR_SHAPE)
    >>> o = to_our_grid(s, grid_axes(4.0))
    >>> bool(np.array_equal(o[:46, :45, :36], s[:46, :45, :36])), bool(np.isnan(o[:, 45]).all())
    (True, True)
    """
    s = _check_shape(strain, THEIR_SHAPE, "strain")
    out = np.full(tuple(len(a) for a in our_axes), np.nan)
    (o0, t0), (o1, t1), (o2, t2) = (_matches(a, j) for j, a in enumerate(our_axes))
    out[np.ix_(o0, o1, o2)] = s[np.ix_(t0, t1, t2)]
    return out


def to_their_layout(map_values, our_axes):
    """Our map ``map_values`` (on ``our_axes``) in their layout, shape `THEIR_SHAPE`: NaN
    where ours has no node (on the 4 deg grid: AR 94 and 98 deg).

    >>> from bullet_therapy.discomfort_map import grid_axes
    >>> ax = grid_axes(4.0)
    >>> t = to_their_layout(np.ones([len(a) for a in ax]), ax)
    >>> t.shape, bool(np.isnan(t[46:]).all()), bool((t[:46] == 1).all())
    ((48, 45, 36), True, True)
    """
    v = _check_shape(map_values, [len(a) for a in our_axes], "map_values")
    out = np.full(THEIR_SHAPE, np.nan)
    (o0, t0), (o1, t1), (o2, t2) = (_matches(a, j) for j, a in enumerate(our_axes))
    out[np.ix_(t0, t1, t2)] = v[np.ix_(o0, o1, o2)]
    return out


# -- values ------------------------------------------------------------------------------

def normalised(strain):
    """``strain`` divided by its largest finite value, clipped to [0, 1] (negative strain
    counts as 0); NaN stays NaN. All zero (or no positive finite value): zeros, NaN kept.

    >>> normalised(np.array([2.0, 4.0, np.nan, -1.0])).tolist()
    [0.5, 1.0, nan, 0.0]
    """
    s = np.asarray(strain, dtype=np.float64)
    finite = s[np.isfinite(s)]
    top = float(finite.max()) if finite.size else math.nan
    if not (top > 0.0):
        return np.where(np.isnan(s), np.nan, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):   # -1e308 / 1e-300: -inf, then 0
        return np.clip(s / top, 0.0, 1.0)


def combined(discomfort, strain_on_ours):
    """Per cell, the larger of the discomfort level and the normalised strain (both on our
    grid, levels in [0, 1]); NaN only where both are NaN (`numpy.fmax`).

    ``strain_on_ours`` is normalised strain (`normalised`, then `to_our_grid`), e.g.
    `StrainOnGrid.values`.

    >>> combined(np.array([0.2, 0.9, np.nan]), np.array([0.5, np.nan, np.nan])).tolist()
    [0.5, 0.9, nan]
    """
    d = np.asarray(discomfort, dtype=np.float64)
    s = np.asarray(strain_on_ours, dtype=np.float64)
    if d.shape != s.shape:
        raise ValueError(f"combined: the discomfort map {d.shape} and the strain map {s.shape} "
                         "must be on the same grid")
    return np.fmax(d, s)


# -- writing -----------------------------------------------------------------------------

def write_their_layout(path, map_values, our_axes):
    """Write our map in their layout (`to_their_layout`) as a float64 ``.npy`` at ``path``
    (atomically); returns the path."""
    from .atomic import write_atomic

    buf = io.BytesIO()
    np.save(buf, to_their_layout(map_values, our_axes), allow_pickle=False)
    p = Path(path)
    write_atomic(p, buf.getvalue())
    return p


def export_strain_layout(session_path):
    """``bullet-therapy export FILE.npz --strain-layout``: the session's discomfort map in
    their layout, written to ``<stem>_strain_layout.npy`` beside it; returns the path
    written. A broken session file raises `SessionFileError` (one line, exit 2)."""
    from .session_file import read_session

    s = read_session(session_path)
    src = Path(session_path)
    target = src.with_name(f"{src.stem}_strain_layout.npy")
    return write_their_layout(target, s.map, (s.ar_deg, s.pe_deg, s.se_deg))


# -- for the windows and the figures -----------------------------------------------------

@dataclass(frozen=True)
class StrainOnGrid:
    """A strain file read and put on one of our grids: ``values`` is the normalised strain
    on ``axes`` (NaN where their grid has no node), ``scale`` what it was divided by."""

    path: Path
    axes: tuple
    values: np.ndarray
    scale: float

    def combined_with(self, discomfort):
        """`combined` of a discomfort map's values (same grid) and this strain."""
        return combined(discomfort, self.values)


def load_for_grid(path, our_axes):
    """`read_strain_map`, `normalised` on their whole grid, then `to_our_grid`."""
    raw = read_strain_map(path)
    finite = raw[np.isfinite(raw)]
    scale = float(finite.max()) if finite.size else math.nan
    return StrainOnGrid(Path(path), tuple(np.asarray(a, dtype=float) for a in our_axes),
                        to_our_grid(normalised(raw), our_axes), scale)


def display_map(values, resolution_deg=4.0, into=None):
    """A `DiscomfortMap` holding ``values`` (our grid at ``resolution_deg``) for the map views,
    NaN drawn as 0 (the views take a map, and draw levels in [0, 1]). ``into``: a map of that
    grid to fill instead of a new one (a window redraws every frame)."""
    from ..discomfort_map import DiscomfortMap

    m = into if into is not None and into.resolution_deg == resolution_deg else DiscomfortMap(resolution_deg)
    np.copyto(m.values, np.nan_to_num(np.asarray(values, dtype=float), nan=0.0))
    return m


#: What a window's second map view can show when a strain map is given.
SECOND_VIEWS = {"reference": None, "strain": "strain map (normalised)",
                "combined": "combined map: max(discomfort, strain)"}


class StrainViews:
    """What the windows draw of a strain file: `second` gives, for a choice in `SECOND_VIEWS`,
    the map to show (the reference map itself for ``"reference"``); loaded again on another
    grid step. The windows only draw what this returns."""

    def __init__(self, path):
        self.path = Path(path)
        self._grids = {}
        self._shown = None
        self._blank = None

    def on(self, resolution_deg):
        """`StrainOnGrid` of our grid at ``resolution_deg``."""
        if resolution_deg not in self._grids:
            from ..discomfort_map import grid_axes

            self._grids[resolution_deg] = load_for_grid(self.path, grid_axes(resolution_deg))
        return self._grids[resolution_deg]

    def second(self, choice, dmap, reference):
        """The map for the second view: ``reference`` (None: a blank map), the strain map on
        ``dmap``'s grid, or `combined` of ``dmap`` (a `DiscomfortMap`; None: no trial yet, the
        strain alone on the 4 deg grid) and the strain."""
        if choice == "reference":
            if reference is None:      # free mode: a blank view, not the strain left on it
                from ..discomfort_map import DiscomfortMap

                h = dmap.resolution_deg if dmap is not None else 4.0
                if self._blank is None or self._blank.resolution_deg != h:
                    self._blank = DiscomfortMap(h)
                return self._blank
            return reference
        h = dmap.resolution_deg if dmap is not None else 4.0     # no trial yet: the 4 deg grid
        g = self.on(h)
        values = g.values if choice == "strain" or dmap is None else g.combined_with(dmap.values)
        self._shown = display_map(values, h, into=self._shown)
        return self._shown
