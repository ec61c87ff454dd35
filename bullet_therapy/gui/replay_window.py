"""``bullet-therapy replay FILE.npz``: a recorded trial played back, 1x or faster.

The map grows again with its trail, beside the task's reference map, with the input bar and
the last 10 s of input and reference intensity. Space pauses, + and - change the speed,
Escape or Ctrl+Q (or closing the window) quit. The science is `bullet_therapy.analysis.replay.Replay`.
With ``--strain-map FILE`` the right-hand view shows, at the operator's choice, the reference
map, the strain map (normalised) or the combined map (`bullet_therapy.storage.strain_map`).
"""

from __future__ import annotations

import time
import tkinter as tk
from tkinter import ttk

from ..analysis.replay import Replay
from ..storage.strain_map import SECOND_VIEWS, StrainViews

from .map_view import MapView, Trail, View
from .maps_panel import second_map_choice
from .widgets import InputBar, StripChart

SPEEDS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
TICK_MS = 33


class ReplayWindow:
    """The replay window; `run` plays until the end or until it is closed."""

    def __init__(self, path, speed=1.0, root=None, close_at_end=False, strain_map=None):
        # ``path``: a session file, a read `Session` or a `Replay` of one
        self.replay = path if isinstance(path, Replay) else Replay(path)
        # --strain-map: the right-hand view shows the reference, the strain or the combined map
        self.strain = StrainViews(strain_map) if strain_map is not None else None
        if self.strain is not None:
            self.strain.on(self.replay.map.resolution_deg)     # a bad file fails here, not mid-play
        self.root = root or tk.Tk(className="bullet_therapy")
        self.root.title(f"bullet_therapy - replay - {self.replay.session.path.name}")
        self.speed = float(speed)
        self.close_at_end = close_at_end
        self.paused = False
        self.closed = False
        self.view = View("layer", 0.0, 40.0)
        self.trail = Trail()
        self._t = 0.0                       # session time shown
        self._wall = time.perf_counter()
        self._build()
        for seq in ("<Escape>", "<Control-q>", "<Control-Q>"):
            self.root.bind(seq, lambda e: self.quit())
        self.root.bind("<space>", lambda e: self.toggle())
        self.root.bind("<plus>", lambda e: self.faster(1))
        self.root.bind("<KP_Add>", lambda e: self.faster(1))
        self.root.bind("<minus>", lambda e: self.faster(-1))
        self.root.bind("<KP_Subtract>", lambda e: self.faster(-1))
        self.root.protocol("WM_DELETE_WINDOW", self.quit)
        self.root.after(TICK_MS, self._tick)

    def _build(self):
        s = self.replay.session
        meta = s.metadata
        top = ttk.Frame(self.root, padding=8)
        top.pack(fill="both", expand=True)
        head = ttk.Frame(top)
        head.pack(fill="x")
        ttk.Label(head, text=f"REPLAY  sub-{meta.get('participant')}  task {meta.get('task')}  "
                             f"run {meta.get('run')}", font=("DejaVu Sans", 14, "bold")).pack(side="left")
        self.clock = ttk.Label(head, text="", font=("DejaVu Sans Mono", 11))
        self.clock.pack(side="left", padx=16)
        ttk.Label(head, text="space: pause   + / -: speed   Esc: quit").pack(side="right")
        maps = ttk.Frame(top)
        maps.pack(fill="x", pady=6)
        self.map_view = MapView(maps, title="Discomfort map (replayed)", colour_bar=False, width=420, height=360)
        self.map_view.grid(row=0, column=0)
        self.ref_view = MapView(maps, title="Reference map of the task", colour_bar=True, width=480, height=360)
        self.ref_view.grid(row=0, column=1, padx=(6, 0))
        path = _path_of(s)
        for v in (self.map_view, self.ref_view):
            v.set_path(path)
        self.var_second = tk.StringVar(self.root, "reference")
        if self.strain is not None:
            second_map_choice(top, self.var_second, self._second_changed)
        low = ttk.Frame(top)
        low.pack(fill="x")
        self.bar = InputBar(low, orient="horizontal", length=260, thickness=30)
        self.bar.pack(side="left", anchor="n")
        self.strip = StripChart(low, width=640, height=170)
        self.strip.pack(side="left", padx=8)

    def show_second(self, choice):
        """The right-hand map: \"reference\", \"strain\" or \"combined\" (with --strain-map)."""
        self.var_second.set(choice)
        self._second_changed()

    def _second_changed(self):
        choice = self.var_second.get()
        self.ref_view.set_title(SECOND_VIEWS.get(choice) or "Reference map of the task")

    def _second_map(self):
        r = self.replay
        if self.strain is None:
            return r.reference
        return self.strain.second(self.var_second.get(), r.map, r.reference)

    def toggle(self):
        self.paused = not self.paused
        self._wall = time.perf_counter()

    def faster(self, step):
        k = min(range(len(SPEEDS)), key=lambda j: abs(SPEEDS[j] - self.speed))
        self.speed = SPEEDS[max(0, min(len(SPEEDS) - 1, k + step))]

    def _tick(self):
        if self.closed:
            return
        now = time.perf_counter()
        if not self.paused:
            self._t = min(self._t + (now - self._wall) * self.speed, self.replay.duration_s)
        self._wall = now
        r = self.replay
        r.advance_to(self._t)
        last = r.last
        if last:
            self.trail.add(last["alpha_hat"])
            self.map_view.show(r.map, self.view)
            self.ref_view.show(self._second_map(), self.view)
            for v in (self.map_view, self.ref_view):
                v.set_state(last["alpha_hat"], last["alpha_ref"])
            self.map_view.set_trail(self.trail)
            self.bar.set(last["intensity"])
            self.strip.set(*r.history(self._t - 10.0, self._t), self._t)
        state = "paused" if self.paused else f"{self.speed:g}x"
        self.clock.configure(text=f"{self._t:6.1f} / {r.duration_s:.1f} s   {state}")
        if r.done and self.close_at_end:
            self.quit()
            return
        self.root.after(TICK_MS, self._tick)

    def quit(self):
        if not self.closed:
            self.closed = True
            self.root.destroy()

    def run(self):
        self.root.mainloop()
        return 0


def _path_of(session):
    """The waypoints of the recorded reference (where the robot's reference turned)."""
    from ..analysis.analyze import phase_waypoints

    return phase_waypoints(session.alpha_ref_deg, float(session.metadata.get("t_s", 0.01)))


def run(file, speed=1.0, close_at_end=False, strain_map=None):
    """``bullet-therapy replay FILE.npz [--speed X]``; a display that cannot be reached is
    one line (UsageError, exit 2), not a traceback."""
    from ..errors import UsageError

    # Everything the window will draw is checked before it opens (levels in [0, 1], the grid):
    # a bad file is one line, and no Tk callback ever meets an out-of-range value.
    replay = Replay(file)
    try:
        root = tk.Tk(className="bullet_therapy")
    except tk.TclError as e:
        raise UsageError(f"bullet-therapy replay: cannot open a window ({str(e).splitlines()[0]}); "
                         "`bullet-therapy analyze` makes figures without one") from None
    return ReplayWindow(replay, speed=speed, root=root, close_at_end=close_at_end,
                        strain_map=strain_map).run()
