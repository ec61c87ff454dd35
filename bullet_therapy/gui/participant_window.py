"""The participant's monitor (paper Sec. III-A): what the person in the chair sees.

Their input as a large colour bar, their estimated shoulder state and the robot's reference
trajectory (a plot of the plane of elevation against the elevation, with the path's phases
numbered), a visual beep cue for when the sound is off, and, depending on the input, the
on-screen slider they press or the keys they hold. NEVER the discomfort map being drawn
(paper Fig. 5 caption: it is not shown to the participant, to avoid distraction) and never
the reference map.

Large and readable from a chair: big fonts, high contrast, few words.
"""

from __future__ import annotations

import textwrap
import tkinter as tk

from .map_view import StatePlot
from .widgets import InputBar, Lamp, SpringSlider, wrap_to_width

__all__ = ["ParticipantWindow"]

BG = "#1b1f24"
FG = "#f1f3f5"


class ParticipantWindow(tk.Toplevel):
    """A second top-level window for the participant's monitor (it can be moved to a second
    screen). ``on_slider_drag(level)`` / ``on_slider_release()`` receive the slider's events."""

    def __init__(self, master, on_slider_drag=None, on_slider_release=None, geometry=None):
        super().__init__(master, bg=BG)
        self.title("bullet_therapy - participant")
        if geometry:
            self.geometry(geometry)
        self.minsize(760, 560)
        big = ("DejaVu Sans", 20, "bold")
        huge = ("DejaVu Sans", 30, "bold")

        # both lines wrap at the window's width: a long message takes two lines, never clipped
        self.message = wrap_to_width(tk.Label(self, text="Please wait: the session has not started yet.",
                                              font=huge, bg=BG, fg=FG, anchor="w", justify="left"))
        self.message.grid(row=0, column=0, columnspan=3, sticky="we", padx=18, pady=(12, 2))
        self.detail = wrap_to_width(tk.Label(self, text="", font=("DejaVu Sans", 16), bg=BG, fg="#adb5bd",
                                             anchor="w", justify="left"))
        self.detail.grid(row=1, column=0, columnspan=3, sticky="we", padx=18)

        left = tk.Frame(self, bg=BG)
        left.grid(row=2, column=0, sticky="ns", padx=(18, 6), pady=10)
        tk.Label(left, text="Your discomfort", font=big, bg=BG, fg=FG).pack(anchor="w")
        self.bar = InputBar(left, orient="vertical", thickness=80, length=420, font_size=16,
                            bg=BG, fg=FG)
        self.bar.pack(fill="y", expand=True, pady=6)

        self.slider_frame = tk.Frame(self, bg=BG)
        tk.Label(self.slider_frame, text="Press here", font=big, bg=BG, fg=FG).pack()
        self.slider = SpringSlider(self.slider_frame, length=420, thickness=90,
                                   on_drag=on_slider_drag, on_release=on_slider_release)
        self.slider.pack(fill="y", expand=True, pady=6)
        tk.Label(self.slider_frame, text="hold the mouse button\nand drag up; let go = 0",
                 font=("DejaVu Sans", 12), bg=BG, fg="#adb5bd").pack()

        right = tk.Frame(self, bg=BG)
        right.grid(row=2, column=2, sticky="nsew", padx=(6, 18), pady=10)
        legend = tk.Canvas(right, height=34, bg=BG, highlightthickness=0)
        legend.pack(side="bottom", fill="x")
        self.plot = StatePlot(right, title="Your arm", width=640, height=420)
        self.plot.pack(side="top", fill="both", expand=True)
        f = ("DejaVu Sans", 13)
        legend.create_oval(8, 8, 26, 26, fill="#ff2020", outline="#ffffff", width=2)
        legend.create_text(32, 17, text="your arm", anchor="w", fill=FG, font=f)
        legend.create_oval(130, 5, 154, 29, outline="#2fb4ff", width=3)
        legend.create_text(160, 17, text="robot's target", anchor="w", fill=FG, font=f)
        legend.create_line(296, 17, 336, 17, fill="#2fb4ff", width=2, arrow="last")
        legend.create_text(342, 17, text="robot's path", anchor="w", fill=FG, font=f)

        bottom = tk.Frame(self, bg=BG)
        bottom.grid(row=3, column=0, columnspan=3, sticky="we", padx=18, pady=(0, 12))
        self.beep = Lamp(bottom, text="beep", diameter=54, font_size=22, bg=BG, fg=FG,
                         on_colour="#ffd43b", off_colour="#343a40")
        self.beep.pack(side="left")
        self.keys = tk.Label(bottom, text="", font=("DejaVu Sans Mono", 13), bg=BG, fg=FG,
                             justify="left", anchor="w")
        self.keys.pack(side="left", padx=24)

        self.columnconfigure(2, weight=1)
        self.rowconfigure(2, weight=1)
        self._slider_shown = False
        self._cue = True
        self._shown = {}

    # -- configuration for a trial ---------------------------------------------------------
    def configure_for(self, input_kind, key_table=None, visual_cue=True, path=None):
        """Show the slider (``slider``) or the keys (``keyboard``, ``key_table`` = rows of
        (keys, meaning)); the visual beep cue; the task's path (``(m, 3)`` waypoints)."""
        if input_kind == "slider" and not self._slider_shown:
            self.slider_frame.grid(row=2, column=1, sticky="ns", padx=6, pady=10)
            self._slider_shown = True
        elif input_kind != "slider" and self._slider_shown:
            self.slider_frame.grid_forget()
            self._slider_shown = False
        if input_kind == "keyboard" and key_table:
            lines = ["Keys (hold them down):"]
            for k, v in key_table:
                wrapped = textwrap.wrap(v, 52) or [""]
                lines.append(f"  {k:<10} {wrapped[0]}")
                lines += [f"  {'':<10} {w}" for w in wrapped[1:]]
            self.keys.configure(text="\n".join(lines))
        else:
            self.keys.configure(text="")
        self.set_visual_cue(visual_cue)
        self.plot.set_path(path)

    def set_visual_cue(self, on):
        self._cue = bool(on)
        if self._cue:
            self.beep.pack(side="left", before=self.keys)
        else:
            self.beep.pack_forget()

    # -- every frame -----------------------------------------------------------------------
    def show(self, intensity, alpha_hat, alpha_ref, beeping, phase=None):
        self.bar.set(intensity)
        self.plot.set_state(alpha_hat, alpha_ref)
        self.plot.set_phase(phase)
        self.beep.set(beeping and self._cue)

    def set_message(self, text, detail="", colour=FG):
        if self._shown.get("msg") != (text, detail, colour):
            self._shown["msg"] = (text, detail, colour)
            self.message.configure(text=text, fg=colour)
            self.detail.configure(text=detail)

    def follow(self, loop, state, phase):
        """The message for where the trial is (``state``: the operator window's, "running"
        or "paused"; other states keep the message they set; ``phase``: the task's now)."""
        if state == "running":
            fam = loop.task.familiarisation
            if fam is not None:
                if loop.last.get("t", 0.0) < fam.explore_s:
                    self.set_message("Try the button", "The beeps follow your press: "
                                     "press harder, they come faster.")
                else:
                    self.set_message("Press what you hear", "Match the button to the beep rate.")
            elif loop.status()["holding"]:
                self.set_message("The robot is holding", "It waits until the discomfort has passed.")
            else:
                text = ("Relax: the robot moves your arm" if loop.config.mode == "therapy"
                        else "Move your arm; press when it is uncomfortable")
                self.set_message(text, f"movement {phase} of {loop.task.n_phases}" if phase else "")
        elif state == "paused":
            self.set_message("Paused", "The robot holds your arm still.")
