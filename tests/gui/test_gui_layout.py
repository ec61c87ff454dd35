"""What a newcomer sees of the operator window at 1600 x 1000 (the test X server's screen, as
on a lab's laptop): every label and button as large as its text needs, measured here with the
font's own metrics (not with what Tk asked for), canvas texts inside their canvas, the event
log a few rows tall, and a faint map drawn with contrast on a colour scale that says its range.
"""

from __future__ import annotations

import tkinter as tk
import tkinter.font as tkfont
from tkinter import ttk

import pytest

from gui_helpers import shot

pytestmark = [pytest.mark.sim, pytest.mark.gui, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

TEXT_WIDGETS = (tk.Label, tk.Button, tk.Checkbutton, tk.Radiobutton,
                ttk.Label, ttk.Button, ttk.Checkbutton, ttk.Radiobutton)


@pytest.fixture
def short_task(make_task):
    """The GUI tests' task near a cloud, with a description of two sentences (the set-up
    column shows the first only)."""
    return make_task("near", 70, "test task: PE 40 -> 70 at SE 90 through a cloud. A second "
                                 "sentence that the set-up column leaves out.")


def _walk(w):
    yield w
    for c in w.winfo_children():
        yield from _walk(c)


def _text(w):
    var = str(w.cget("textvariable"))
    return str(w.getvar(var)) if var else str(w.cget("text"))


def _font(w):
    if "font" in w.keys() and str(w.cget("font")):
        return tkfont.Font(root=w, font=w.cget("font"))
    style = ttk.Style(w)
    name = str(w.cget("style")) or w.winfo_class()
    return tkfont.Font(root=w, font=style.lookup(name, "font") or "TkDefaultFont")


def _pixels(w, value):
    """Tk distances (``5``, ``"2 4"``, ``(10, 6)``) as a list of ints, [] for none."""
    if isinstance(value, (tuple, list)):
        parts = [str(v) for v in value]
    else:
        parts = str(value if value is not None else "").split()
    return [int(w.winfo_fpixels(str(p))) for p in parts]


def _padding(w):
    """(horizontal, vertical) pixels a widget keeps around its text: its border and padding."""
    if isinstance(w, ttk.Widget):
        pad = _pixels(w, w.cget("padding")) if "padding" in w.keys() else []
        if not pad:
            pad = _pixels(w, ttk.Style(w).lookup(str(w.cget("style")) or w.winfo_class(), "padding"))
        pad = pad or [0]
        # ttk's order: left [top [right [bottom]]], the missing ones as their opposites
        left = pad[0]
        top = pad[1] if len(pad) > 1 else left
        right = pad[2] if len(pad) > 2 else left
        bottom = pad[3] if len(pad) > 3 else top
        # a label's and a button's element has a 1 px border (ttk's layouts; check and radio
        # buttons have none)
        border = 2 if isinstance(w, (ttk.Label, ttk.Button)) else 0
        return left + right + border, top + bottom + border
    bd, hl, padx, pady = (_pixels(w, w.cget(o))[0] for o in ("bd", "highlightthickness", "padx", "pady"))
    return 2 * (bd + hl + padx), 2 * (bd + hl + pady)


def _wrapped(font, text, wrap):
    """The lines Tk shows of ``text`` wrapped at ``wrap`` pixels: greedy, at spaces (the slow
    way, one word at a time, as Tk_ComputeTextLayout does); ``wrap`` <= 0: no wrapping."""
    lines = []
    for para in text.split("\n"):
        if wrap <= 0:
            lines.append(para)
            continue
        line = None
        for word in para.split(" "):
            cand = word if line is None else f"{line} {word}"
            if line is None or font.measure(cand) <= wrap:
                line = cand
            else:
                lines.append(line)
                line = word
        lines.append(line or "")
    return lines


def _clipped(root):
    """Every mapped text widget under ``root`` smaller than its text, or cut by its window's
    edge; every canvas text item outside its canvas. One line each."""
    bad = []
    for w in _walk(root):
        if not w.winfo_ismapped() or not w.winfo_viewable():
            continue
        top = w.winfo_toplevel()
        x, y = w.winfo_rootx() - top.winfo_rootx(), w.winfo_rooty() - top.winfo_rooty()
        if x + w.winfo_width() > top.winfo_width() or y + w.winfo_height() > top.winfo_height():
            bad.append(f"{w}: beyond the window's edge ({x}+{w.winfo_width()}, {y}+{w.winfo_height()})")
        if isinstance(w, tk.Canvas):
            for item in w.find_all():
                if w.type(item) == "text" and w.itemcget(item, "text"):
                    x0, y0, x1, y1 = w.bbox(item)
                    if x0 < 0 or y0 < 0 or x1 > w.winfo_width() or y1 > w.winfo_height():
                        bad.append(f"{w}: text {w.itemcget(item, 'text')!r} at {(x0, y0, x1, y1)} outside "
                                   f"{w.winfo_width()}x{w.winfo_height()}")
            continue
        if not isinstance(w, TEXT_WIDGETS) or not _text(w):
            continue
        font, text = _font(w), _text(w)
        wrap = _pixels(w, w.cget("wraplength")) if "wraplength" in w.keys() else []
        lines = _wrapped(font, text, wrap[0] if wrap else 0)
        pad_w, pad_h = _padding(w)
        need_w = max(font.measure(line) for line in lines) + pad_w
        if isinstance(w, (tk.Checkbutton, tk.Radiobutton, ttk.Checkbutton, ttk.Radiobutton)):
            need_w += font.metrics("linespace")          # the indicator, about a line square
        need_h = len(lines) * font.metrics("linespace") + pad_h
        if w.winfo_width() < need_w or w.winfo_height() < need_h:
            bad.append(f"{w}: {w.winfo_width()}x{w.winfo_height()} for {len(lines)} line(s) needing "
                       f"{need_w}x{need_h}: {text[:60]!r}")
    return bad


def _rows_shown(listbox):
    """Whole rows a Listbox shows: its inside height over a row's pitch (linespace + 1)."""
    font = tkfont.Font(root=listbox, font=listbox.cget("font"))
    bd, hl, sel = (_pixels(listbox, listbox.cget(o))[0] for o in ("bd", "highlightthickness", "selectborderwidth"))
    return (listbox.winfo_height() - 2 * (bd + hl)) // (font.metrics("linespace") + 1 + 2 * sel)


def test_nothing_is_clipped_at_1600x1000_and_the_events_show_five_rows(xdisplay, tmp_path, short_task):
    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", "--out", str(tmp_path / "runs"), "--task", short_task,
                                      "--input", "sim", "--audio", "none"])
    app = OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"))
    try:
        app.pump(0.5)
        assert (app.root.winfo_screenwidth(), app.root.winfo_screenheight()) == (1600, 1000)
        assert (app.root.winfo_width(), app.root.winfo_height()) == (1560, 980)
        # the description's whole first sentence, not the second
        assert app.setup.task_desc.cget("text").endswith("through a cloud.")
        assert _clipped(app.root) == []
        assert _rows_shown(app.strip.events_list) >= 5
        # a long task description wraps onto more lines and still fits
        app.setup.var_task.set("C")
        app.setup.task_selected()
        app.pump(0.3)
        assert "phase 3)." in app.setup.task_desc.cget("text")
        assert _clipped(app.root) == []
        assert _rows_shown(app.strip.events_list) >= 5
        app.setup.var_task.set("file")
        app.setup.task_selected()

        app.start_trial()
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        app.pump(2.0)                    # the panels, the timing and the map note filled in
        assert app.live.panel_timing.get("3-D view") != "-"
        assert _clipped(app.root) == []
        assert _rows_shown(app.strip.events_list) >= 5
        # one colour scale for both maps, said on the bar
        assert app.maps.ref_view.top == app.maps.map_view.top
        assert app.maps.ref_view.itemcget("caption", "text") == f"discomfort (0 - {app.maps.map_view.top:g})"
        shot(app, "layout_running")
    finally:
        app.quit()


def test_a_faint_map_is_drawn_with_contrast_on_a_scale_that_says_its_range(xdisplay):
    from bullet_therapy.discomfort_map import DiscomfortMap
    from bullet_therapy.gui.map_view import LUT, MapView, View, colour_top

    m = DiscomfortMap()
    m.update([0.0, 40.0, 88.0], 1.0)
    m.values[...] *= 0.25 / m.values.max()        # a faint map: its maximum is 0.25
    root = tk.Tk()
    try:
        v = MapView(root, colour_bar=True, width=480, height=400)
        v.pack()
        root.update()

        def drawn(dmap, top):
            v.show(dmap, View("layer", 0.0), top)
            root.update()
            img = v.image_array().astype(int)
            a = v.area          # the peak's pixel (PE 40, SE 88) and a corner far from it
            px, py = int((40 + 20) / 180 * a.w), int((144 - 88) / 144 * a.h)
            return img[py, px].mean(), img[5, 5].mean()

        peak_fixed, bg = drawn(m, 1.0)           # the fixed 0-1 scale: the peak is dark red
        assert peak_fixed < 90 and bg == LUT[0].mean()
        top = colour_top(m.values.max())
        assert top == 0.25
        peak, bg = drawn(m, top)                  # auto-scaled: the peak is near white
        assert peak > 200 and peak - bg > 190, (peak, bg)
        assert v.itemcget("caption", "text") == "discomfort (0 - 0.25)"
        ticks = [v.itemcget(i, "text") for i in v.find_withtag("scale") if v.type(i) == "text"]
        assert "0.25" in ticks and "0.00" in ticks
        # an almost empty map is not stretched into noise: the floor keeps it dark
        m.values[...] *= 0.004 / m.values.max()
        peak, bg = drawn(m, colour_top(m.values.max()))
        assert colour_top(m.values.max()) == 0.05 and peak < 60
        assert _clipped(root) == []
    finally:
        root.destroy()
