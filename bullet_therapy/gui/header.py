"""The operator window's header: what is running, the trial buttons and the large red STOP.

Left to right: the state badge (READY, RUNNING, PAUSED, STOPPED, BREAK, ...), the title (who,
which task and run) with a line under it (session time, task progress, phase, input, audio),
then Start / Pause / End trial / Save and the STOP (also Escape, in either window). During a
protocol's break, or after it, the title and the line say what comes next: they are pinned
(`pin`) until the next trial begins.
"""

from __future__ import annotations

import tkinter as tk
from tkinter import ttk

__all__ = ["Header", "STATE_COLOURS"]

STATE_COLOURS = {"idle": "#495057", "preparing": "#1971c2", "running": "#2b8a3e",
                 "paused": "#e67700", "ended": "#495057", "stopped": "#c92a2a",
                 "break": "#6741d9", "complete": "#2b8a3e"}
STATE_LABELS = {"idle": "READY", "preparing": "PREPARING", "running": "RUNNING", "paused": "PAUSED",
                "ended": "ENDED", "stopped": "STOPPED", "break": "BREAK", "complete": "COMPLETE"}


class Header:
    """The header row of the operator's window, in ``parent``'s grid row 0.

    ``on_start``, ``on_pause``, ``on_end``, ``on_save``, ``on_stop``: what its buttons do."""

    def __init__(self, parent, on_start, on_pause, on_end, on_save, on_stop):
        head = ttk.Frame(parent, padding=(10, 6))
        head.grid(row=0, column=0, columnspan=3, sticky="we")
        self.state_badge = tk.Label(head, text="READY", font=("DejaVu Sans", 13, "bold"), fg="#ffffff",
                                    bg=STATE_COLOURS["idle"], padx=10, pady=4, width=10)
        self.state_badge.pack(side="left")
        info = ttk.Frame(head)
        info.pack(side="left", padx=12)
        self.title = ttk.Label(info, text="No trial yet: set it up on the left, then Start",
                               style="Head.TLabel")
        self.title.pack(anchor="w")
        self.sub = ttk.Label(info, text="", style="Sub.TLabel")
        self.sub.pack(anchor="w")
        self.stop_button = tk.Button(head, text="STOP\n(Esc)", command=on_stop,
                                     font=("DejaVu Sans", 18, "bold"), fg="#ffffff", bg="#e03131",
                                     activebackground="#c92a2a", activeforeground="#ffffff",
                                     width=8, height=2, relief="raised", bd=3)
        self.stop_button.pack(side="right", padx=(12, 0))
        btns = ttk.Frame(head)
        btns.pack(side="right")
        self.btn_start = ttk.Button(btns, text="Start", style="Big.TButton", command=on_start)
        self.btn_pause = ttk.Button(btns, text="Pause", style="Big.TButton", command=on_pause)
        self.btn_end = ttk.Button(btns, text="End trial", style="Big.TButton", command=on_end)
        self.btn_save = ttk.Button(btns, text="Save", style="Big.TButton", command=on_save)
        for b in (self.btn_start, self.btn_pause, self.btn_end, self.btn_save):
            b.pack(side="left", padx=3)
        self.pinned = None        # (title, line) a protocol's break or end shows, or None

    def pin(self, title, sub):
        """Show ``title`` and ``sub`` until `unpin`: the trial's time line does not replace them."""
        self.pinned = (title, sub)
        self.title.configure(text=title)
        self.sub.configure(text=sub)

    def unpin(self):
        self.pinned = None

    def show_trial(self, loop, step_text=""):
        """The title of a trial that has just started."""
        t = loop.task
        run = loop.config.run if loop.config.run else "next"
        self.title.configure(text=f"sub-{loop.config.participant}  task {t.label}  run {run}  -  {t.name}"
                                  + step_text)

    def show_time(self, loop, t_now, phase):
        """The line under the title while a trial is on (unless something is pinned)."""
        if self.pinned is not None:
            return
        n = loop.task.n_phases
        ph = f"phase {phase} of {n}" if phase else "no phases"
        self.sub.configure(text=f"session time {min(t_now, 1e9):6.1f} s   task {100 * loop.progress:5.1f} % "
                                f"of {loop.duration_s:.0f} s   {ph}   input {loop.source.name}   "
                                f"audio {loop.config.audio}")

    def refresh(self, state, *, stopped, unsaved, asking, next_step, complete):
        """The buttons and the badge for the window's ``state`` ("idle", "running", ...).

        ``stopped``: the trial had a protective stop; ``unsaved``: an ended trial is not saved;
        ``asking``: the question after a protective stop is open; ``next_step``: a protocol's
        break waits for Start; ``complete``: the protocol has just been completed."""
        trial = state in ("running", "paused", "preparing")
        self.btn_start.configure(state="disabled" if trial or asking else "normal",
                                 style="Next.TButton" if next_step and not trial else "Big.TButton")
        on = state in ("running", "paused")
        self.btn_pause.configure(state="normal" if on else "disabled",
                                 text="Resume" if state == "paused" else "Pause")
        self.btn_end.configure(state="normal" if on else "disabled")
        self.btn_save.configure(state="normal" if unsaved else "disabled")
        shown = "stopped" if stopped else state
        if not trial and next_step:
            shown = "break"
        elif not trial and complete and self.pinned is not None:
            shown = "complete"
        self.state_badge.configure(text=STATE_LABELS[shown], bg=STATE_COLOURS[shown])
