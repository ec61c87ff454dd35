"""The operator window's maps: the map being drawn and the task's reference map, side by side.

The left map grows as the participant presses, with the trail of estimated states (paper
Fig. 4); the right one is the task's reference (operator only). Both show the reference path
with numbered phases (Fig. 6), on one colour scale. The view under them chooses the PE x SE
layer at an AR, the maximum over AR, or the AR x SE cross-section at a PE (Fig. 3). With
``--strain-map FILE`` the right-hand map shows, at the operator's choice, the reference, the
strain map (normalised) or the combined map (`bullet_therapy.storage.strain_map.StrainViews`).
"""

from __future__ import annotations

import tkinter as tk
from tkinter import ttk

from ..storage.strain_map import SECOND_VIEWS, StrainViews
from .map_view import MapView, Trail, View, colour_top
from .widgets import wrap_to_width

__all__ = ["MapsPanel", "second_map_choice"]

REFERENCE_TITLE = "Reference map of the task (operator only)"


def reference_note(task):
    """What the reference map says when it has nothing to show."""
    if task.familiarisation is not None:
        return "familiarisation: no map; levels are played as beeps"
    if not task.has_reference:
        return "no reference map (free mode)"
    return ""


def second_map_choice(parent, variable, command):
    """With --strain-map: the row of choices for the right-hand map (here and in the replay)."""
    sv = ttk.Frame(parent)
    sv.pack(fill="x")
    ttk.Label(sv, text="Right-hand map:").pack(side="left", padx=(0, 4))
    for text, choice in (("reference", "reference"), (SECOND_VIEWS["strain"], "strain"),
                         ("combined", "combined")):
        ttk.Radiobutton(sv, text=text, value=choice, variable=variable,
                        command=command).pack(side="left", padx=(0, 8))


class MapsPanel:
    """The two maps and their view controls, packed into ``centre`` (the middle column).

    ``on_change``: called when what the maps show changed (the view, the right-hand map), so
    that the window draws a frame soon; ``resolution_deg()``: the grid of the trial's map (the
    view's AR and PE snap to it)."""

    def __init__(self, centre, strain_map, on_change, resolution_deg):
        self.on_change = on_change
        self.resolution_deg = resolution_deg
        self.view = View("layer", 0.0, 40.0)
        self.trail = Trail(spacing_deg=5.0)
        self.preview = None        # the selected task's reference map, before the first trial
        maps = ttk.Frame(centre)
        maps.pack(fill="x")
        maps.bind("<Configure>", self._resized)
        self.map_view = MapView(maps, title="Discomfort map being drawn", colour_bar=False,
                                width=400, height=360)
        self.map_view.grid(row=0, column=0, sticky="nw")
        self.ref_view = MapView(maps, title=REFERENCE_TITLE, colour_bar=True, width=460, height=360)
        self.ref_view.grid(row=0, column=1, sticky="nw", padx=(6, 0))
        # widths are set by _resized
        self.note = wrap_to_width(ttk.Label(centre, text="", style="Sub.TLabel"))
        self.note.pack(anchor="w", fill="x", pady=(2, 0))
        vc = ttk.Frame(centre)
        vc.pack(fill="x", pady=(2, 0))
        ttk.Label(vc, text="View:").pack(side="left", padx=(0, 4))
        self.var_view = tk.StringVar(centre, "layer")
        for text, mode in (("PE x SE layer at AR", "layer"), ("maximum over AR", "max"),
                           ("AR x SE cross-section at PE", "section")):
            ttk.Radiobutton(vc, text=text, value=mode, variable=self.var_view,
                            command=self.view_changed).pack(side="left", padx=(0, 8))
        self.strain = StrainViews(strain_map) if strain_map else None
        self.var_second = tk.StringVar(centre, "reference")
        self._held_note = None
        if self.strain is not None:
            self.strain.on(4.0)          # read now: the CLI has checked the file already
            second_map_choice(centre, self.var_second, self.second_changed)
        self.var_ar = tk.DoubleVar(centre, 0.0)
        self.var_pe = tk.DoubleVar(centre, 40.0)
        vc2 = ttk.Frame(centre)
        vc2.pack(fill="x")
        ttk.Label(vc2, text="AR layer").pack(side="left")
        self.w_ar = ttk.Scale(vc2, from_=-90, to=90, variable=self.var_ar, length=220,
                              command=lambda v: self.view_changed())
        self.w_ar.pack(side="left", padx=4)
        self.ar_label = ttk.Label(vc2, text="0 deg", width=8)
        self.ar_label.pack(side="left")
        ttk.Label(vc2, text="PE of the cross-section").pack(side="left", padx=(12, 0))
        self.w_pe = ttk.Scale(vc2, from_=-20, to=160, variable=self.var_pe, length=220,
                              command=lambda v: self.view_changed())
        self.w_pe.pack(side="left", padx=4)
        self.pe_label = ttk.Label(vc2, text="40 deg", width=8)
        self.pe_label.pack(side="left")

    def _resized(self, event):
        """Give both maps the same plot size (one colour bar, on the reference map, serves
        both) and make them as tall as their width needs; the strip chart takes the rest."""
        lm, rm_bar, rm = 52, MapView.BAR_MARGIN, 14
        plot_w = max((event.width - 6 - 2 * lm - rm - rm_bar) // 2, 100)
        want_h = int(plot_w * 144 / 180 * 1.15) + 26 + 42
        widths = (plot_w + lm + rm, event.width - 6 - (plot_w + lm + rm))
        for v, w in zip((self.map_view, self.ref_view), widths):
            if abs(int(v.cget("height")) - want_h) > 3 or abs(int(v.cget("width")) - w) > 3:
                v.configure(height=want_h, width=w)

    def set_task(self, task, note=""):
        """The task's path on both maps; ``note`` on the drawn one."""
        waypoints = task.waypoints_deg if task.n_phases else None
        for v in (self.map_view, self.ref_view):
            v.set_path(waypoints)
        self.ref_view.set_note(reference_note(task))
        self.map_view.set_note(note)
        return waypoints

    def preview_task(self, task):
        """Before the first trial: the selected task's path and reference map."""
        self.preview = task.reference_map() if task.has_reference else None
        waypoints = self.set_task(task, "drawn here as the participant presses")
        self.on_change()
        return waypoints

    def new_trial(self, task):
        self.trail.clear()
        return self.set_task(task)

    def show_second(self, choice):
        """The right-hand map: \"reference\", \"strain\" or \"combined\" (with --strain-map)."""
        self.var_second.set(choice)
        self.second_changed()

    def second_changed(self):
        choice = self.var_second.get()
        self.ref_view.set_title(SECOND_VIEWS.get(choice) or REFERENCE_TITLE)
        if choice == "reference" and self._held_note is not None:
            self.ref_view.set_note(self._held_note)          # e.g. "no reference map (free mode)"
            self._held_note = None
        elif choice != "reference" and self._held_note is None:
            self._held_note = getattr(self.ref_view, "_note", "")
            self.ref_view.set_note("")
        self.on_change()

    def _second_map(self, dmap, reference):
        if self.strain is None:
            return reference
        return self.strain.second(self.var_second.get(), dmap, reference)

    def view_changed(self):
        res = self.resolution_deg()
        ar = round(self.var_ar.get() / res) * res
        pe = -20.0 + round((self.var_pe.get() + 20.0) / res) * res
        ar = min(max(ar, -90.0), 90.0)
        pe = min(max(pe, -20.0), 160.0)
        self.ar_label.configure(text=f"{ar:g} deg")
        self.pe_label.configure(text=f"{pe:g} deg")
        self.view = View(self.var_view.get(), ar, pe)
        self.on_change()

    def draw_preview(self):
        """No trial yet: the right-hand map shows the selected task's."""
        second = self._second_map(None, self.preview)
        if second is not None:
            self.ref_view.show(second, self.view)

    def draw(self, loop, phase):
        """Both maps of the trial, the state marks, the trail; True if the drawn map's image
        was put anew."""
        # one colour scale for both maps, up to the drawn map's maximum: a faint map is seen,
        # and the reference beside it is coloured alike (white where it is above that maximum)
        top = colour_top(float(loop.map.values.max()))
        put = self.map_view.show(loop.map, self.view, top)
        self.ref_view.show(self._second_map(loop.map, loop.reference), self.view, top)
        last = loop.last
        alpha_hat, alpha_ref = last.get("alpha_hat"), last.get("alpha_ref")
        self.map_view.set_state(alpha_hat, alpha_ref)
        self.map_view.set_trail(self.trail)
        self.ref_view.set_state(alpha_hat, alpha_ref)
        for v in (self.map_view, self.ref_view):
            v.set_phase(phase)
        return put

    def show_note(self, loop):
        """The line under the maps: what they show and how they are coloured."""
        self.note.configure(text=f"{self.view.title()} (grid {loop.map.resolution_deg:g} deg, map max "
                                 f"{float(loop.map.values.max()):.2f}; both maps coloured 0 - "
                                 f"{self.map_view.top:g}, white above).  Red dot: estimate; "
                                 f"circles: earlier states; blue: path, + robot target")
