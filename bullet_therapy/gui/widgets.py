"""Small Tk widgets of the two windows: the input bar, the strip chart, lamps, a value panel,
the participant's on-screen slider. They draw what they are given and nothing else.

Every widget changes its canvas items only when what it shows changed (a Tk canvas redraws the
damaged area at idle time), so redrawing the panels at 30-60 frames a second stays cheap.
"""

from __future__ import annotations

import math
import re
import time
import tkinter as tk
import tkinter.font as tkfont
from tkinter import ttk

from .map_view import colour_hex

__all__ = ["apply_styles", "InputBar", "StripChart", "Lamp", "InfoPanel", "SpringSlider", "INPUT_COLOUR",
           "REFERENCE_COLOUR", "wrap_to_width", "first_sentence", "half_width"]

INPUT_COLOUR = "#e8590c"       # the participant's input i(t) in the strip chart
REFERENCE_COLOUR = "#1c7ed6"   # the reference intensity i_ref


def apply_styles(root):
    """The ttk styles of the operator's window (its labels, buttons and sections)."""
    st = ttk.Style(root)
    try:
        st.theme_use("clam")
    except tk.TclError:
        pass
    st.configure(".", font=("DejaVu Sans", 10))
    st.configure("Key.TLabel", foreground="#495057")
    st.configure("Value.TLabel", font=("DejaVu Sans Mono", 10))
    st.configure("Warn.TLabel", font=("DejaVu Sans Mono", 10, "bold"), foreground="#c92a2a")
    st.configure("Ok.TLabel", font=("DejaVu Sans Mono", 10, "bold"), foreground="#2b8a3e")
    st.configure("Head.TLabel", font=("DejaVu Sans", 14, "bold"))
    st.configure("Sub.TLabel", font=("DejaVu Sans", 10), foreground="#495057")
    st.configure("Big.TButton", font=("DejaVu Sans", 11, "bold"), padding=(10, 6))
    # Start during a protocol's break: the one thing to press next
    st.configure("Next.TButton", font=("DejaVu Sans", 11, "bold"), padding=(10, 6),
                 background="#6741d9", foreground="#ffffff")
    st.map("Next.TButton", background=[("active", "#5f3dc4"), ("disabled", "#dee2e6")],
           foreground=[("disabled", "#868e96")])
    st.configure("Section.TLabelframe.Label", font=("DejaVu Sans", 10, "bold"))


class InputBar(tk.Canvas):
    """The participant's input as a bar 0-100 %, filled with the map's colour of its level.

    ``orient``: ``"vertical"`` (0 at the bottom) or ``"horizontal"``. NaN shows "NO INPUT"
    (a faulted device). ``drawn_value`` / ``drawn_at`` tell when the bar last changed (the
    bench measures input-to-screen latency with them); ``on_drawn(value)`` is called then.
    """

    def __init__(self, master, orient="vertical", thickness=40, length=300, font_size=10,
                 show_value=True, bg="#ffffff", fg="#202020", **kw):
        w, h = ((thickness + 26 + 5 * font_size, length) if orient == "vertical"
                else (length, thickness + 16 + 2 * font_size))
        kw.setdefault("width", w)
        kw.setdefault("height", h)
        super().__init__(master, bg=bg, highlightthickness=0, **kw)
        self.orient = orient
        self.thickness = thickness
        self.fg = fg
        self.font = ("DejaVu Sans", font_size)
        self.big_font = ("DejaVu Sans", int(font_size * 1.8), "bold")
        self.show_value = show_value
        self.value = None
        self.drawn_value = None
        self.drawn_at = None
        self.on_drawn = None
        self._size = (0, 0)
        # the end labels ("0%", "100%") are centred on the track's ends: room for their halves
        if orient == "vertical":
            half_line = tkfont.Font(root=self, font=self.font).metrics("linespace") // 2 + 2
            self._ends = (0, max(12, half_line))
        else:
            self._ends = (max(10, half_width(self, self.font, "0%")), max(14, half_width(self, self.font, "100%")))
        self.bind("<Configure>", self._on_configure)

    def _on_configure(self, event):
        if (event.width, event.height) != self._size:
            self._size = (event.width, event.height)
            self._layout()

    def _track(self):
        w, h = self._size
        t = self.thickness
        if self.orient == "vertical":
            top = 10 + (self.big_font[1] * 2 if self.show_value else 0)
            return (8, top, 8 + t, h - self._ends[1])
        return (self._ends[0], 8, w - self._ends[1], 8 + t)

    def _layout(self):
        self.delete("all")
        x0, y0, x1, y1 = self._track()
        self.create_rectangle(x0, y0, x1, y1, fill="#f1f3f5", outline="", tags="track")
        self.create_rectangle(x0, y1, x1, y1, fill="#000000", outline="", tags="fill")
        self.create_rectangle(x0, y0, x1, y1, outline=self.fg, width=1.5, tags="frame")
        for k in range(0, 11):
            v = k / 10
            major = k % 5 == 0
            if self.orient == "vertical":
                y = y1 - v * (y1 - y0)
                self.create_line(x1, y, x1 + (8 if major else 4), y, fill=self.fg)
                if k % 2 == 0:
                    self.create_text(x1 + 11, y, text=f"{k * 10}%", anchor="w", fill=self.fg, font=self.font)
            else:
                x = x0 + v * (x1 - x0)
                self.create_line(x, y1, x, y1 + (8 if major else 4), fill=self.fg)
                if k % 2 == 0:
                    self.create_text(x, y1 + 10, text=f"{k * 10}%", anchor="n", fill=self.fg, font=self.font)
        if self.show_value:
            if self.orient == "vertical":
                self.create_text((x0 + x1) / 2 + 20, 6, text="", anchor="n", fill=self.fg,
                                 font=self.big_font, tags="value")
            else:
                self.create_text((x0 + x1) / 2, (y0 + y1) / 2, text="", fill=self.fg,
                                 font=self.big_font, tags="value")
        self.create_text((x0 + x1) / 2, (y0 + y1) / 2, text="", fill="#c92a2a", font=self.font,
                         tags="fault", angle=90 if self.orient == "vertical" else 0)
        v, self.value = self.value, None
        if v is not None:
            self.set(v)

    def set(self, value):
        """Show ``value`` in [0, 1] (NaN: no reading). Cheap when nothing changed."""
        if value is None:
            value = 0.0
        nan = value != value
        if self.value is not None:
            old_nan = self.value != self.value
            if nan and old_nan:
                return
            if not nan and not old_nan and abs(value - self.value) < 0.0005:
                return
        self.value = value
        if not self._size[0]:
            return
        x0, y0, x1, y1 = self._track()
        v = 0.0 if nan else min(max(value, 0.0), 1.0)
        if self.orient == "vertical":
            self.coords("fill", x0, y1 - v * (y1 - y0), x1, y1)
        else:
            self.coords("fill", x0, y0, x0 + v * (x1 - x0), y1)
        self.itemconfigure("fill", fill=colour_hex(v))
        self.itemconfigure("track", fill="#ced4da" if nan else "#f1f3f5")
        self.itemconfigure("fault", text="NO INPUT" if nan else "")
        if self.show_value:
            self.itemconfigure("value", text="--" if nan else f"{round(100 * v):d} %")
        self.drawn_value = value
        self.drawn_at = time.perf_counter()
        if self.on_drawn is not None:
            self.on_drawn(value)


class StripChart(tk.Canvas):
    """The last ``window_s`` seconds of the input and the reference intensity (0-1)."""

    def __init__(self, master, window_s=10.0, width=340, height=150, font_size=9, **kw):
        super().__init__(master, bg="#ffffff", highlightthickness=0, width=width, height=height, **kw)
        self.window_s = float(window_s)
        self.font = ("DejaVu Sans", font_size)
        self._size = (0, 0)
        self._box = None
        self.bind("<Configure>", self._on_configure)

    def _on_configure(self, event):
        if (event.width, event.height) != self._size:
            self._size = (event.width, event.height)
            self._layout()

    def _layout(self):
        self.delete("all")
        w, h = self._size
        # "now" is centred on the right edge of the box: room for its half
        x0, y0, x1, y1 = 34, 20, w - max(8, half_width(self, self.font, "now")), h - 22
        self._box = (x0, y0, x1, y1)
        self.create_rectangle(x0, y0, x1, y1, outline="#495057")
        for k in range(0, 6):
            y = y1 - k / 5 * (y1 - y0)
            self.create_line(x0, y, x1, y, fill="#e9ecef" if 0 < k < 5 else "#495057")
            self.create_text(x0 - 4, y, text=f"{k / 5:.1f}", anchor="e", font=self.font, fill="#495057")
        for s in range(0, int(self.window_s) + 1, 2):
            x = x1 - s / self.window_s * (x1 - x0)
            self.create_line(x, y1, x, y1 + 3, fill="#495057")
            self.create_text(x, y1 + 4, text="now" if s == 0 else f"-{s} s", anchor="n",
                             font=self.font, fill="#495057")
        self.create_line(x0 + 4, 9, x0 + 24, 9, fill=INPUT_COLOUR, width=2)
        self.create_text(x0 + 28, 9, text="input i(t)", anchor="w", font=self.font)
        self.create_line(x0 + 120, 9, x0 + 140, 9, fill=REFERENCE_COLOUR, width=2, dash=(4, 2))
        self.create_text(x0 + 144, 9, text="reference i_ref", anchor="w", font=self.font)
        self.create_line(0, 0, 0, 0, fill=REFERENCE_COLOUR, width=2, dash=(4, 2), tags="ref")
        self.create_line(0, 0, 0, 0, fill=INPUT_COLOUR, width=2, tags="inp")

    def set(self, t, intensity, reference, t_now):
        """Plot samples ``(t, intensity, reference)`` (sequences, oldest first) up to ``t_now``."""
        if self._box is None:
            return
        x0, y0, x1, y1 = self._box
        sx = (x1 - x0) / self.window_s
        sy = (y1 - y0)
        for tag, ys in (("inp", intensity), ("ref", reference)):
            flat = []
            # NaN breaks a line in two; a Tk line is one polyline, so NaN samples are dropped
            # (the gap is visible as a straight segment only where there was no reading).
            for ti, yi in zip(t, ys):
                if yi == yi and ti >= t_now - self.window_s:
                    flat.append(x1 - (t_now - ti) * sx)
                    flat.append(y1 - min(max(yi, 0.0), 1.0) * sy)
            if len(flat) < 4:
                flat = [-10, -10, -10, -10]
            self.coords(tag, *flat)


class Lamp(tk.Canvas):
    """A round indicator with a label: lit (``on_colour``) or dark."""

    def __init__(self, master, text="", diameter=26, on_colour="#ffd43b", off_colour="#495057",
                 font_size=10, bg=None, fg="#202020", **kw):
        self.d = diameter
        self.on_colour, self.off_colour = on_colour, off_colour
        font = ("DejaVu Sans", font_size, "bold")
        tw = max(len(text) * font_size * 1.0 + 6, 10)
        super().__init__(master, width=diameter + 10 + tw, height=diameter + 6, highlightthickness=0,
                         **({"bg": bg} if bg else {}), **kw)
        self.create_oval(3, 3, 3 + diameter, 3 + diameter, fill=off_colour, outline="#212529",
                         width=2, tags="lamp")
        self.create_text(diameter + 10, 3 + diameter / 2, text=text, anchor="w", font=font, fill=fg,
                         tags="label")
        self.lit = False

    def set(self, lit):
        lit = bool(lit)
        if lit != self.lit:
            self.lit = lit
            self.itemconfigure("lamp", fill=self.on_colour if lit else self.off_colour)

    def set_text(self, text):
        self.itemconfigure("label", text=text)


class InfoPanel(ttk.LabelFrame):
    """A titled block of ``name: value`` rows; `update_values` touches only changed rows."""

    def __init__(self, master, title, rows, value_width=22, **kw):
        super().__init__(master, text=title, padding=(6, 2), **kw)
        self._vars = {}
        self._labels = {}
        for r, name in enumerate(rows):
            ttk.Label(self, text=name, style="Key.TLabel").grid(row=r, column=0, sticky="w", padx=(0, 6))
            var = tk.StringVar(self, "-")
            lab = ttk.Label(self, textvariable=var, width=value_width, style="Value.TLabel")
            lab.grid(row=r, column=1, sticky="w")
            wrap_to_width(lab)      # a long value (a renderer's name) takes a second line
            self._vars[name] = var
            self._labels[name] = lab
        self._shown = {}

    def update_values(self, values, styles=None):
        for name, text in values.items():
            if self._shown.get(name) != text:
                self._shown[name] = text
                self._vars[name].set(text)
        for name, style in (styles or {}).items():
            if self._shown.get(("style", name)) != style:
                self._shown[("style", name)] = style
                self._labels[name].configure(style=style)

    def get(self, name):
        return self._vars[name].get()


class SpringSlider(tk.Canvas):
    """The participant's on-screen button (``--input slider``): press and drag the handle
    (or anywhere on the track) to a level; let go and it springs back to 0 at once.

    ``on_drag(level)`` and ``on_release()`` forward the events (to a `SliderInput`).
    """

    def __init__(self, master, length=420, thickness=90, on_drag=None, on_release=None,
                 font_size=14, **kw):
        super().__init__(master, width=thickness + 20, height=length, bg="#e9ecef",
                         highlightthickness=0, cursor="hand2", **kw)
        self.thickness = thickness
        self.on_drag, self.on_release = on_drag, on_release
        self.font = ("DejaVu Sans", font_size, "bold")
        self.level = 0.0
        self.held = False
        self._size = (0, 0)
        self.bind("<Configure>", self._on_configure)
        self.bind("<ButtonPress-1>", self._press)
        self.bind("<B1-Motion>", self._motion)
        self.bind("<ButtonRelease-1>", self._release)

    def _track(self):
        w, h = self._size
        return (10, 52, w - 10, h - 52)

    def _on_configure(self, event):
        if (event.width, event.height) != self._size:
            self._size = (event.width, event.height)
            self.delete("all")
            x0, y0, x1, y1 = self._track()
            self.create_rectangle(x0 + 20, y0, x1 - 20, y1, fill="#adb5bd", outline="#495057")
            self.create_text((x0 + x1) / 2, y0 - 36, text="100 %", font=self.font)
            self.create_text((x0 + x1) / 2, y1 + 36, text="0 %", font=self.font)
            self.create_rectangle(x0, y1 - 20, x1, y1 + 20, fill="#1c7ed6", outline="#0b4f8a",
                                  width=2, tags="handle")
            self._draw()

    def level_at(self, y):
        """The level of canvas height ``y`` on the track (0 at the bottom, 1 at the top)."""
        x0, y0, x1, y1 = self._track()
        return min(max((y1 - y) / max(y1 - y0, 1), 0.0), 1.0)

    def y_of(self, level):
        x0, y0, x1, y1 = self._track()
        return y1 - level * (y1 - y0)

    def _draw(self):
        if not self._size[0]:
            return
        x0, y0, x1, y1 = self._track()
        y = self.y_of(self.level)
        self.coords("handle", x0, y - 20, x1, y + 20)
        self.itemconfigure("handle", fill="#f76707" if self.held else "#1c7ed6")

    def _press(self, event):
        self.held = True
        self._motion(event)

    def _motion(self, event):
        if not self.held:
            return
        self.level = self.level_at(event.y)
        self._draw()
        if self.on_drag is not None:
            self.on_drag(self.level)

    def _release(self, event):
        self.held = False
        self.level = 0.0
        self._draw()
        if self.on_release is not None:
            self.on_release()


def wrap_to_width(label, margin=6):
    """Wrap ``label``'s text at the width the layout gives it, whatever that is, instead of at
    a guessed number of pixels (which clips, or wastes a line). ``margin`` covers the label's
    own border and padding (a ttk label's are 2 px a side), so that the width it then asks
    for never exceeds the width it was given (which would widen the column, and again)."""
    def configure(event):
        want = max(event.width - margin, 40)
        if str(label.cget("wraplength")) != str(want):
            label.configure(wraplength=want)
    label.bind("<Configure>", configure, add="+")
    return label


def first_sentence(text):
    """The first sentence of ``text``, whole: it ends at a full stop before a capitalised word,
    not at an abbreviation ("Sec. III-D") nor inside a number.

    >>> first_sentence("Familiarisation (paper Sec. III-D): the robot holds. A rest follows.")
    'Familiarisation (paper Sec. III-D): the robot holds.'
    >>> first_sentence("one sweep at PE 45.5 deg")
    'one sweep at PE 45.5 deg.'
    """
    m = re.search(r"\.\s+(?=[A-Z]([a-z]|\s))", text)
    return (text[: m.start()] if m else text).rstrip(". ") + "."


def half_width(widget, font, text):
    """Half the width in pixels of ``text`` in ``font`` (a Tk font description) on ``widget``'s
    display, with a pixel to spare: the room a label centred on an edge needs beside it."""
    return tkfont.Font(root=widget, font=font).measure(text) // 2 + 2


def fmt_deg(values, digits=1):
    """``[AR, PE, SE]`` as ``"AR 0.0  PE 12.3  SE 90.0"`` (dashes for missing)."""
    if values is None:
        return "-"
    out = []
    for name, v in zip(("AR", "PE", "SE"), values):
        v = float(v)
        if v == v and math.isfinite(v):
            v = 0.0 if abs(v) < 0.5 * 10 ** -digits else v    # no "-0.0"
            out.append(f"{name}{v:6.{digits}f}")
        else:
            out.append(f"{name}    - ")
    return " ".join(out)
