"""Drawing a discomfort map on a Tk canvas: one PhotoImage, axes, colour bar, path and trail.

The map (``DiscomfortMap.values``, a grid of levels in [0, 1]) is shown as a 2-D view
(paper Figs. 3, 4 and 6): the PE x SE layer at one AR, the maximum over AR, or the SE x AR
cross-section at one PE (`View`). The view's array is turned into pixels with exact bilinear
interpolation between the grid nodes (two small matrix products) and a 256-entry colour
look-up table, and written as PPM bytes into ONE ``tk.PhotoImage`` that is updated in place:
about 1-2 ms a frame, and only when the view's values have changed. Over it the canvas draws
the task's reference path with numbered phases (Fig. 6), the robot's current reference, the
current estimated state as a filled red dot and earlier states as hollow circles (Fig. 4).

What a view *means* (which slice, the grid's axes) comes from the core
(:mod:`bullet_therapy.discomfort_map`); nothing here computes a map.
"""

from __future__ import annotations

import math
import tkinter as tk
import tkinter.font as tkfont
from dataclasses import dataclass

import numpy as np

from ..shoulder import RANGES_DEG

__all__ = ["hot_lut", "colour_hex", "colour_top", "GridImage", "ppm_bytes", "Axis", "View", "Trail",
           "PlotArea", "MapView", "StatePlot", "VIEW_MODES"]

# -- colours --------------------------------------------------------------------------------

# matplotlib's 'hot' colour map (black - red - yellow - white), as its segment data.
_HOT = {
    "r": ((0.0, 0.0416), (0.365079, 1.0), (1.0, 1.0)),
    "g": ((0.0, 0.0), (0.365079, 0.0), (0.746032, 1.0), (1.0, 1.0)),
    "b": ((0.0, 0.0), (0.746032, 0.0), (1.0, 1.0)),
}


def hot_lut(n=256):
    """The 'hot' colour map as an ``(n, 3)`` uint8 look-up table (entry k: level k/(n-1)).

    >>> lut = hot_lut()
    >>> lut.shape, lut[0].tolist(), lut[-1].tolist()
    ((256, 3), [11, 0, 0], [255, 255, 255])
    """
    x = np.linspace(0.0, 1.0, n)
    cols = []
    for c in "rgb":
        xs, ys = zip(*_HOT[c])
        cols.append(np.interp(x, xs, ys))
    return np.round(np.stack(cols, axis=1) * 255.0).astype(np.uint8)


LUT = hot_lut()


def colour_hex(level):
    """The map's colour of a level in [0, 1] as ``#rrggbb`` (grey for NaN: no reading)."""
    if level is None or level != level:
        return "#808080"
    r, g, b = LUT[int(round(min(max(level, 0.0), 1.0) * 255))]
    return f"#{r:02x}{g:02x}{b:02x}"


def colour_top(peak, floor=0.05, step=0.05):
    """The top of the colour scale for a map whose maximum is ``peak``, so that a faint map
    (a maximum of 0.25 on a 0-1 scale is nearly black in 'hot') is seen: the peak rounded up
    to a multiple of ``step`` (the colours of a growing map change now and then, not every
    frame), never below ``floor`` (an empty map is not stretched into noise), at most 1.

    >>> colour_top(0.25), colour_top(0.251), colour_top(0.0), colour_top(float("nan")), colour_top(0.97)
    (0.25, 0.3, 0.05, 0.05, 1.0)
    """
    peak = float(peak) if peak == peak else 0.0
    return min(round(math.ceil(max(peak, floor) / step - 1e-9) * step, 10), 1.0)


def ppm_bytes(rgb):
    """Binary PPM (P6) of an ``(h, w, 3)`` uint8 image: what ``PhotoImage`` reads fastest."""
    h, w, _ = rgb.shape
    return b"P6 %d %d 255\n" % (w, h) + np.ascontiguousarray(rgb).tobytes()


def _interp_taps(nodes, lo, hi, n_pixels, reverse=False):
    """Pixel centres on [lo, hi] -> (index, weight) of linear interpolation between the grid
    nodes: value = v[i] * (1 - w) + v[i + 1] * w, on the values padded with their last node
    (so beyond the last node a pixel takes the last node's value)."""
    nodes = np.asarray(nodes, dtype=float)
    centres = lo + (np.arange(n_pixels) + 0.5) * (hi - lo) / n_pixels
    if reverse:
        centres = centres[::-1]
    m = len(nodes)
    if m == 1:
        return np.zeros(n_pixels, dtype=np.intp), np.zeros(n_pixels)
    u = np.clip((centres - nodes[0]) / (nodes[1] - nodes[0]), 0.0, m - 1.0)
    i0 = np.minimum(u.astype(np.intp), m - 1)
    return i0, u - i0


class GridImage:
    """Turns a grid of levels ``values[iy, ix]`` into a ``(height, width, 3)`` RGB image.

    ``x_nodes``/``y_nodes``: the grid's axis values; the image spans ``x_range`` left to right
    and ``y_range`` bottom to top (top row = highest y). Bilinear between nodes, exact at them.
    Gathers and element-wise arithmetic only (no BLAS call, whose worker threads stall when the
    machine is busy): about 1-2 ms for a 400 x 300 image.

    >>> g = GridImage([0, 10], [0, 10], (0, 10), (0, 10), 4, 2)
    >>> g.levels(np.array([[0.0, 1.0], [0.0, 1.0]])).round(3).tolist()
    [[0.125, 0.375, 0.625, 0.875], [0.125, 0.375, 0.625, 0.875]]
    """

    def __init__(self, x_nodes, y_nodes, x_range, y_range, width, height, lut=LUT):
        self.width, self.height = int(width), int(height)
        self._ix, wx = _interp_taps(x_nodes, *x_range, self.width)
        self._iy, wy = _interp_taps(y_nodes, *y_range, self.height, reverse=True)
        self._wx1, self._wx0 = wx, 1.0 - wx
        self._wy1, self._wy0 = wy[:, None], 1.0 - wy[:, None]
        self._lut = lut

    def levels(self, values):
        """The image's levels, ``(height, width)`` float (bilinear between the nodes)."""
        return self._interp(np.asarray(values, dtype=float))

    def _interp(self, v):
        v = np.concatenate([v, v[:, -1:]], axis=1)
        # along x on the small grid first, then whole rows along y (contiguous copies)
        cols = v.take(self._ix, axis=1) * self._wx0
        cols += v.take(self._ix + 1, axis=1) * self._wx1                     # (ny, W)
        cols = np.concatenate([cols, cols[-1:]], axis=0)
        out = cols.take(self._iy, axis=0)
        out *= self._wy0
        out += cols.take(self._iy + 1, axis=0) * self._wy1
        return out

    def rgb(self, values):
        # scaled to LUT indices before interpolating (it is linear): levels in [0, 1] give
        # [0.5, 255.5], which truncates to 0 ... 255
        v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0) * 255.0 + 0.5
        idx = self._interp(v).astype(np.uint8)
        return self._lut.take(idx, axis=0)


# -- views ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """A plot axis: shoulder coordinate index (0 AR, 1 PE, 2 SE), range, ticks, label."""

    index: int
    lo: float
    hi: float
    label: str
    tick_step: float = 20.0

    @property
    def ticks(self):
        first = math.ceil(self.lo / self.tick_step) * self.tick_step
        return list(np.arange(first, self.hi + 1e-9, self.tick_step))


AR_AXIS = Axis(0, *RANGES_DEG[0], "AR, axial rotation (deg)")
PE_AXIS = Axis(1, *RANGES_DEG[1], "PE, plane of elevation (deg)")
SE_AXIS = Axis(2, *RANGES_DEG[2], "SE, elevation (deg)")

VIEW_MODES = ("layer", "max", "section")


@dataclass(frozen=True)
class View:
    """Which 2-D view of the 3-D map: ``layer`` (PE x SE at AR = ``ar_deg``), ``max`` (PE x SE,
    maximum over AR) or ``section`` (AR x SE at PE = ``pe_deg``, paper Fig. 3b)."""

    mode: str = "layer"
    ar_deg: float = 0.0
    pe_deg: float = 40.0

    @property
    def axes(self):
        return (AR_AXIS, SE_AXIS) if self.mode == "section" else (PE_AXIS, SE_AXIS)

    def slice(self, dmap):
        """``(values[iy, ix], x_nodes, y_nodes)`` of a `DiscomfortMap` for this view."""
        ar, pe, se = dmap.axes
        if self.mode == "layer":
            return dmap.layer(self.ar_deg).T, pe, se
        if self.mode == "max":
            return dmap.max_over_ar().T, pe, se
        if self.mode == "section":
            return dmap.cross_section(self.pe_deg), ar, se
        raise ValueError(f"view mode: expected one of {VIEW_MODES}, got {self.mode!r}")

    def title(self):
        if self.mode == "layer":
            return f"PE x SE at AR = {self.ar_deg:g} deg"
        if self.mode == "max":
            return "PE x SE, maximum over AR"
        return f"AR x SE cross-section at PE = {self.pe_deg:g} deg"


class Trail:
    """A decimated history of estimated states (paper Fig. 4's hollow circles).

    A state joins the trail when it is at least ``spacing_deg`` from the last one kept; when
    ``capacity`` is reached every other point is dropped, so a long trial keeps its whole
    path at a coarser spacing. ``version`` changes whenever the points do.

    >>> tr = Trail(spacing_deg=2.0)
    >>> for pe in range(0, 10): tr.add((0.0, float(pe), 90.0))
    >>> [p[1] for p in tr.points]
    [0.0, 2.0, 4.0, 6.0, 8.0]
    """

    def __init__(self, spacing_deg=3.0, capacity=400):
        self.spacing_deg = float(spacing_deg)
        self.capacity = int(capacity)
        self.points = []
        self.version = 0

    def add(self, alpha):
        a = (float(alpha[0]), float(alpha[1]), float(alpha[2]))
        if not all(math.isfinite(v) for v in a):
            return
        if self.points:
            last = self.points[-1]
            if max(abs(a[j] - last[j]) for j in range(3)) < self.spacing_deg:
                return
        self.points.append(a)
        if len(self.points) > self.capacity:
            self.points = self.points[::2]
            self.spacing_deg *= 2.0
        self.version += 1

    def clear(self):
        self.points = []
        self.version += 1


# -- plotting on a canvas ------------------------------------------------------------------

class PlotArea:
    """Degrees <-> canvas pixels for a plot of two shoulder axes with equal scaling."""

    #: How far the plot may stretch one axis against the other (pixels per degree), to use
    #: the space it has; 1 would keep degrees square.
    MAX_STRETCH = 1.3

    def __init__(self, x_axis, y_axis, left, top, width, height):
        self.x_axis, self.y_axis = x_axis, y_axis
        sx = width / (x_axis.hi - x_axis.lo)
        sy = height / (y_axis.hi - y_axis.lo)
        s = self.MAX_STRETCH
        sx, sy = min(sx, sy * s), min(sy, sx * s)
        self.scale = min(sx, sy)
        self.w = int(round(sx * (x_axis.hi - x_axis.lo)))
        self.h = int(round(sy * (y_axis.hi - y_axis.lo)))
        self.x0 = int(left + (width - self.w) / 2)
        self.y0 = int(top + (height - self.h) / 2)

    def px(self, x, y):
        return (self.x0 + (x - self.x_axis.lo) * self.w / (self.x_axis.hi - self.x_axis.lo),
                self.y0 + self.h - (y - self.y_axis.lo) * self.h / (self.y_axis.hi - self.y_axis.lo))

    def project(self, alpha):
        return self.px(alpha[self.x_axis.index], alpha[self.y_axis.index])

    def contains(self, alpha):
        x, y = alpha[self.x_axis.index], alpha[self.y_axis.index]
        return (self.x_axis.lo - 1e-9 <= x <= self.x_axis.hi + 1e-9
                and self.y_axis.lo - 1e-9 <= y <= self.y_axis.hi + 1e-9)


PATH_COLOUR = "#2fb4ff"
TRAIL_COLOUR = "#c8f0ff"
DOT_COLOUR = "#ff2020"
TARGET_COLOUR = "#2fb4ff"


class _AxesCanvas(tk.Canvas):
    """A canvas with a plot area, axis ticks every 20 deg and labels; redrawn on resize."""

    def __init__(self, master, x_axis, y_axis, title="", bg="#ffffff", fg="#202020",
                 plot_bg="#000000", margins=(52, 26, 16, 42), font_size=9, **kw):
        super().__init__(master, bg=bg, highlightthickness=0, **kw)
        self.x_axis, self.y_axis = x_axis, y_axis
        self.fg, self.plot_bg = fg, plot_bg
        self.margins = margins          # left, top, right, bottom
        self.font = ("DejaVu Sans", font_size)
        self.title_font = ("DejaVu Sans", font_size + 1, "bold")
        self._title = title
        self.area = None
        self._path_pts = []
        self._phase = None
        self._size = (0, 0)
        self.bind("<Configure>", self._on_configure)

    # geometry --------------------------------------------------------------------------
    def _on_configure(self, event):
        size = (event.width, event.height)
        if size != self._size and size[0] > 50 and size[1] > 50:
            self._size = size
            self.layout(*size)

    def _plot_box(self, w, h):
        l, t, r, b = self.margins
        return l, t, max(w - l - r, 10), max(h - t - b, 10)

    def layout(self, w, h):
        self.area = PlotArea(self.x_axis, self.y_axis, *self._plot_box(w, h))
        self.delete("axes")
        self._draw_axes()
        self._draw_path()

    def set_axes(self, x_axis, y_axis):
        if (x_axis, y_axis) != (self.x_axis, self.y_axis):
            self.x_axis, self.y_axis = x_axis, y_axis
            if self._size[0]:
                self.layout(*self._size)

    def set_title(self, text):
        self._title = text
        self.itemconfigure("title", text=text)

    def _draw_axes(self):
        a = self.area
        x1, y1 = a.x0 + a.w, a.y0 + a.h
        self.create_rectangle(a.x0, a.y0, x1, y1, fill=self.plot_bg, outline="", tags=("axes", "plotbg"))
        self.tag_lower("plotbg")
        self.create_rectangle(a.x0 - 1, a.y0 - 1, x1 + 1, y1 + 1, outline=self.fg, tags=("axes", "frame"))
        for v in self.x_axis.ticks:
            x, _ = a.px(v, self.y_axis.lo)
            self.create_line(x, y1 + 1, x, y1 + 5, fill=self.fg, tags="axes")
            self.create_text(x, y1 + 7, text=f"{v:g}", anchor="n", fill=self.fg, font=self.font, tags="axes")
        for v in self.y_axis.ticks:
            _, y = a.px(self.x_axis.lo, v)
            self.create_line(a.x0 - 5, y, a.x0 - 1, y, fill=self.fg, tags="axes")
            self.create_text(a.x0 - 7, y, text=f"{v:g}", anchor="e", fill=self.fg, font=self.font, tags="axes")
        # each axis label just beyond its tick labels (measured in this font), inside the margin
        font = tkfont.Font(root=self, font=self.font)
        self.create_text(a.x0 + a.w / 2, y1 + 9 + font.metrics("linespace"), text=self.x_axis.label, anchor="n",
                         fill=self.fg, font=self.font, tags="axes")
        tick_w = max((font.measure(f"{v:g}") for v in self.y_axis.ticks), default=0)
        self.create_text(a.x0 - 12 - tick_w, a.y0 + a.h / 2, text=self.y_axis.label, angle=90, anchor="s",
                         fill=self.fg, font=self.font, tags="axes")
        self.create_text(a.x0, 4, text=self._title, anchor="nw", fill=self.fg, font=self.title_font,
                         tags=("axes", "title"))

    # the reference path -----------------------------------------------------------------
    def set_path(self, waypoints_deg):
        """The task's path (``(m, 3)`` states; each segment a numbered phase)."""
        self._path_pts = [tuple(map(float, w)) for w in (waypoints_deg if waypoints_deg is not None else [])]
        if self.area is not None:
            self._draw_path()

    def set_phase(self, phase):
        """Highlight phase number ``phase`` (1-based), None for none."""
        if phase != self._phase:
            self._phase = phase
            if self.area is not None:
                self._style_phases()

    def _draw_path(self):
        self.delete("path")
        pts = self._path_pts
        a = self.area
        for k in range(1, len(pts)):
            (xa, ya), (xb, yb) = a.project(pts[k - 1]), a.project(pts[k])
            if math.hypot(xb - xa, yb - ya) < 1.0:
                continue          # the segment is seen end-on in this view
            self.create_line(xa, ya, xb, yb, fill=PATH_COLOUR, width=2, arrow="last",
                             arrowshape=(12, 14, 5), tags=("path", f"seg{k}"))
            # the number a third of the way along (midpoints of a closed path can coincide)
            mx, my = xa + 0.35 * (xb - xa), ya + 0.35 * (yb - ya)
            # the number beside the arrow, on its left
            d = math.hypot(xb - xa, yb - ya)
            nx, ny = -(yb - ya) / d * 12, (xb - xa) / d * 12
            self.create_oval(mx + nx - 9, my - ny - 9, mx + nx + 9, my - ny + 9, fill="#ffffff",
                             outline=PATH_COLOUR, width=2, tags=("path", f"ph{k}", "phase"))
            self.create_text(mx + nx, my - ny, text=str(k), fill="#003050",
                             font=(self.font[0], self.font[1], "bold"), tags=("path", f"pht{k}"))
        self._style_phases()
        self.tag_raise("path")
        self.tag_raise("state")

    def _style_phases(self):
        for item in self.find_withtag("phase"):
            tags = self.gettags(item)
            k = next(int(t[2:]) for t in tags if t.startswith("ph") and t[2:].isdigit())
            on = k == self._phase
            self.itemconfigure(item, fill="#ffe060" if on else "#ffffff", width=3 if on else 2)


class MapView(_AxesCanvas):
    """The operator's map: a 2-D view of a `DiscomfortMap` with colour bar, path and trail.

    Call `show` with the map every frame; it puts a new image only when the view's values
    changed (returns True then). `set_state` moves the current dot and the target marker,
    `set_trail` redraws the hollow circles when the trail's version changed.
    """

    #: The right margin that a colour bar, its tick labels and its caption need.
    BAR_MARGIN = 84

    def __init__(self, master, title="", colour_bar=True, width=480, height=400, **kw):
        margins = (52, 26, self.BAR_MARGIN if colour_bar else 14, 42)
        super().__init__(master, PE_AXIS, SE_AXIS, title=title, margins=margins,
                         width=width, height=height, **kw)
        self.colour_bar = colour_bar
        self.photo = tk.PhotoImage(width=1, height=1)        # the ONE image, updated in place
        self._bar_photo = tk.PhotoImage(width=1, height=1)
        self._grid = None
        self._grid_key = None
        self._last = None
        self._state = None
        self._target = None
        self._trail = None
        self._trail_drawn = None
        self._trail_items = []
        self.image_puts = 0
        self.top = 1.0                  # the level drawn white (the colour scale is 0 - top)

    def layout(self, w, h):
        super().layout(w, h)
        a = self.area
        self.delete("image")
        self.photo.configure(width=a.w, height=a.h)
        self.create_image(a.x0, a.y0, anchor="nw", image=self.photo, tags=("axes", "image"))
        self.tag_raise("image", "plotbg")
        self._grid = None
        self._last = None
        if self.colour_bar:
            self._draw_colour_bar()
        self._trail_items = []
        self.delete("trail")
        self._trail_drawn = None
        self._redraw_state()
        self._redraw_trail()
        self.set_note(getattr(self, "_note", ""))

    def _draw_colour_bar(self):
        a = self.area
        bw, bh = 14, a.h
        x = a.x0 + a.w + 14
        col = LUT[np.round(np.linspace(255, 0, bh)).astype(int)]
        img = np.repeat(col[:, None, :], bw, axis=1)
        self._bar_photo.configure(width=bw, height=bh)
        self._bar_photo.configure(data=ppm_bytes(img), format="PPM")
        self.create_image(x, a.y0, anchor="nw", image=self._bar_photo, tags="axes")
        self.create_rectangle(x - 1, a.y0 - 1, x + bw, a.y0 + bh, outline=self.fg, tags="axes")
        self._draw_scale()

    def scale_text(self):
        """What the colour bar says of its range, e.g. ``"discomfort (0 - 0.25)"``."""
        return f"discomfort (0 - {self.top:g})"

    def _draw_scale(self):
        """The colour bar's ticks and caption for the scale 0 - ``top``."""
        self.delete("scale")
        a = self.area
        bw, bh = 14, a.h
        x = a.x0 + a.w + 14
        for k in range(6):
            v = k / 5 * self.top
            y = a.y0 + bh - k / 5 * (bh - 1)
            self.create_line(x + bw, y, x + bw + 4, y, fill=self.fg, tags=("axes", "scale"))
            self.create_text(x + bw + 6, y, text=f"{v:.1f}" if self.top == 1.0 else f"{v:.2f}", anchor="w",
                             fill=self.fg, font=self.font, tags=("axes", "scale"))
        self.create_text(x + bw + 38, a.y0 + bh / 2, text=self.scale_text(), angle=90, anchor="n",
                         fill=self.fg, font=self.font, tags=("axes", "scale", "caption"))

    # the image -------------------------------------------------------------------------
    def show(self, dmap, view, top=1.0):
        """Draw ``view`` of ``dmap`` coloured 0 (black) to ``top`` (white; `colour_top`) if its
        values or the scale changed; True if a new image was put."""
        if self.area is None:
            return False
        if top != self.top:
            self.top = float(top)
            self._last = None
            if self.colour_bar:
                self._draw_scale()
        self.set_axes(*view.axes)
        values, xn, yn = view.slice(dmap)
        key = (view.axes, len(xn), len(yn), self.area.w, self.area.h)
        if self._grid is None or self._grid_key != key:
            xa, ya = view.axes
            self._grid = GridImage(xn, yn, (xa.lo, xa.hi), (ya.lo, ya.hi), self.area.w, self.area.h)
            self._grid_key = key
            self._last = None
        if self._last is not None and self._last.shape == values.shape and np.array_equal(self._last, values):
            return False
        self._last = values.copy()
        self.photo.configure(data=ppm_bytes(self._grid.rgb(values / self.top)), format="PPM")
        self.image_puts += 1
        return True

    def set_note(self, text):
        """A note over the plot (e.g. "no reference map in free mode"); "" removes it."""
        self.delete("note")
        if text and self.area is not None:
            a = self.area
            self.create_text(a.x0 + a.w / 2, a.y0 + a.h / 2, text=text, fill="#dee2e6",
                             font=(self.font[0], self.font[1] + 1), justify="center",
                             width=a.w - 20, tags="note")
        self._note = text

    def image_array(self):
        """What the PhotoImage shows now, ``(h, w, 3)`` uint8 (for tests; slow)."""
        w, h = self.photo.width(), self.photo.height()
        data = self.tk.call(self.photo.name, "data", "-format", "ppm")
        if isinstance(data, str):
            data = data.encode("latin-1")
        # header "P6\nW H\n255\n"
        parts = data.split(b"\n", 3)
        return np.frombuffer(parts[3], dtype=np.uint8)[: w * h * 3].reshape(h, w, 3)

    # state and trail ---------------------------------------------------------------------
    def set_state(self, alpha_hat, alpha_ref=None):
        self._state = None if alpha_hat is None else tuple(alpha_hat)
        self._target = None if alpha_ref is None else tuple(alpha_ref)
        if self.area is not None:
            self._redraw_state()

    def _redraw_state(self):
        if self.area is None:
            return
        if not self.find_withtag("dot"):
            self.create_line(0, 0, 0, 0, fill=TARGET_COLOUR, width=2, tags=("state", "target1"))
            self.create_line(0, 0, 0, 0, fill=TARGET_COLOUR, width=2, tags=("state", "target2"))
            self.create_oval(0, 0, 0, 0, fill=DOT_COLOUR, outline="#ffffff", width=2, tags=("state", "dot"))
        for tag, alpha in (("dot", self._state), ("target", self._target)):
            hide = alpha is None or not all(map(math.isfinite, alpha))
            if tag == "dot":
                if hide:
                    self.coords("dot", -20, -20, -10, -10)
                else:
                    x, y = self.area.project(alpha)
                    self.coords("dot", x - 6, y - 6, x + 6, y + 6)
            else:
                if hide:
                    self.coords("target1", -20, -20, -20, -20)
                    self.coords("target2", -20, -20, -20, -20)
                else:
                    x, y = self.area.project(alpha)
                    self.coords("target1", x - 7, y, x + 7, y)
                    self.coords("target2", x, y - 7, x, y + 7)
        self.tag_raise("state")

    def set_trail(self, trail):
        self._trail = trail
        if trail is not None and trail.version != self._trail_drawn:
            self._redraw_trail()

    def _redraw_trail(self):
        tr = self._trail
        if tr is None or self.area is None:
            return
        pts = tr.points
        while len(self._trail_items) < len(pts):
            self._trail_items.append(self.create_oval(-10, -10, -10, -10, outline=TRAIL_COLOUR,
                                                      width=1.5, tags=("trail",)))
        r = 4.5
        for item, alpha in zip(self._trail_items, pts):
            x, y = self.area.project(alpha)
            self.coords(item, x - r, y - r, x + r, y + r)
        for item in self._trail_items[len(pts):]:
            self.coords(item, -10, -10, -10, -10)
        self._trail_drawn = tr.version
        self.tag_raise("trail", "image")
        self.tag_raise("path")
        self.tag_raise("state")


class StatePlot(_AxesCanvas):
    """The participant's view of their shoulder: the robot's path, where the robot is taking
    them and where their arm is. Never a map (paper Fig. 5 caption)."""

    def __init__(self, master, title="", width=560, height=460, font_size=12, **kw):
        super().__init__(master, PE_AXIS, SE_AXIS, title=title, bg="#1b1f24", fg="#e8e8e8",
                         plot_bg="#2a3038", margins=(66, 34, 20, 56), font_size=font_size,
                         width=width, height=height, **kw)
        self._state = None
        self._target = None

    def layout(self, w, h):
        super().layout(w, h)
        a = self.area
        for v in self.x_axis.ticks:          # a light grid helps to read the position
            x, _ = a.px(v, self.y_axis.lo)
            self.create_line(x, a.y0, x, a.y0 + a.h, fill="#3a424c", tags=("axes", "grid"))
        for v in self.y_axis.ticks:
            _, y = a.px(self.x_axis.lo, v)
            self.create_line(a.x0, y, a.x0 + a.w, y, fill="#3a424c", tags=("axes", "grid"))
        self.tag_raise("grid", "plotbg")
        self.delete("state")
        self.create_oval(0, 0, 0, 0, outline=TARGET_COLOUR, width=3, tags=("state", "target"))
        self.create_oval(0, 0, 0, 0, fill=DOT_COLOUR, outline="#ffffff", width=2, tags=("state", "dot"))
        self._redraw_state()

    def set_state(self, alpha_hat, alpha_ref=None):
        self._state = None if alpha_hat is None else tuple(alpha_hat)
        self._target = None if alpha_ref is None else tuple(alpha_ref)
        self._redraw_state()

    def _redraw_state(self):
        if self.area is None:
            return
        for tag, alpha, r in (("dot", self._state, 11), ("target", self._target, 16)):
            if alpha is None or not all(map(math.isfinite, alpha)):
                self.coords(tag, -40, -40, -30, -30)
            else:
                x, y = self.area.project(alpha)
                self.coords(tag, x - r, y - r, x + r, y + r)
        self.tag_raise("state")
