"""The operator's window: set up a trial, watch the map grow, stop the robot.

One Tk thread runs everything: the session loop (`bullet_therapy.trials.loop.TrialLoop`, paced to
the wall clock by `gui.runner.RealtimeDriver` from ``after()``), the drawing of both windows,
and the forwarding of the participant's key and slider events to their input source. A serial
board's reader thread only fills its own slot (`bullet_therapy.devices.inputs.serial`). The GUI owns
no science: the map, the beep law, the safety logic, the file format are the core's.

Layout, top to bottom, left to right:

- the header: what is running (participant, task, run, time, phase), the trial buttons and a
  large red STOP (also Escape, in either window) that calls ``loop.protective_stop("operator")``;
- the set-up column: participant, side, task (A, B, C, free, fam, or a task file), run, input
  (sim, keyboard, slider, a serial board with its port and Calibrate), audio and volume, the
  output folder, the visual beep cue, the 3-D view; and the study protocol (paper Sec. III-D,
  `gui.protocol`): familiarisation, then A, B, C K times each, with a BREAK between trials that
  waits for the operator's Start, files named as the headless study names them, resumable;
- the maps: the map being drawn (with the trail of estimated states, paper Fig. 4) and the task's
  reference map (operator only), both with the reference path and numbered phases (Fig. 6),
  and the view: the PE x SE layer at a chosen AR, the maximum over AR, or the AR x SE
  cross-section at a chosen PE (Fig. 3); with ``--strain-map FILE`` the right-hand map shows,
  at the operator's choice, the reference, the strain map (normalised) or the combined map
  (`bullet_therapy.storage.strain_map.StrainViews`);
- the live column: the 3-D camera view, the participant's input, a 10 s strip chart of input and
  reference intensity, the beep lamp, the shoulder state, the robot, the input device, timing.

Ctrl+Q (either window) or closing a window saves and quits (exit status 0); a trial that has
not been saved is saved first (`bullet_therapy.trials.trial.Trial.save`), never dropped.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
import time
import traceback
import tkinter as tk
from collections import deque
from tkinter import filedialog, messagebox, ttk

import numpy as np

from ..errors import BadInput
from ..storage.strain_map import SECOND_VIEWS, StrainViews

from .map_view import MapView, Trail, View, colour_top, ppm_bytes
from .participant_window import ParticipantWindow
from .protocol import DEFAULT_REPETITIONS, DEFAULT_TASKS, Protocol, set_aside
from .controller import TrialController
from .frame_scheduler import TICK_S, FrameScheduler
from .runner import RateMeter
from .widgets import InfoPanel, InputBar, Lamp, StripChart, first_sentence, fmt_deg, wrap_to_width

__all__ = ["OperatorApp", "TASK_CHOICES", "INPUT_CHOICES", "AUDIO_CHOICES"]

TASK_CHOICES = ("A", "B", "C", "free", "fam")
INPUT_CHOICES = ("sim", "keyboard", "slider", "serial")
AUDIO_CHOICES = ("auto", "sounddevice", "simpleaudio", "wav", "none")

TICK_MS = round(1000 * TICK_S)   # the after() period of the driver
CAMERA_SIZE = (320, 240)
# Samples due within this much are taken now: the sample clock is rounded to the nearest
# tick instead of always late (half a 10 ms sample).
LOOKAHEAD_S = 0.004

STATE_COLOURS = {"idle": "#495057", "preparing": "#1971c2", "running": "#2b8a3e",
                 "paused": "#e67700", "ended": "#495057", "stopped": "#c92a2a",
                 "break": "#6741d9", "complete": "#2b8a3e"}


def _input_kind(spec):
    return "serial" if str(spec).startswith("serial:") else str(spec)


class OperatorApp:
    """The operator's window and the participant's, around one trial at a time.

    ``spec``: the `bullet_therapy.trials.trial.TrialSpec` the set-up starts from (the command line's
    trial options); ``autostart``: start that trial at once, no dialog. Build it, then `run`
    (Tk's main loop) or, in tests, `pump` for a while. ``exit_status`` is what `run` returns.
    """

    # What the window shows of its trial comes from the controller.
    trial = property(lambda self: self.ctl.trial)
    loop = property(lambda self: self.ctl.loop)
    driver = property(lambda self: self.ctl.driver)
    audio = property(lambda self: self.ctl.sink)
    saved_path = property(lambda self: self.ctl.saved_path)
    saved_paths = property(lambda self: self.ctl.saved_paths)
    save_error = property(lambda self: self.ctl.save_error)

    def __init__(self, spec, root=None, autostart=False):
        self.args = spec
        self.autostart = bool(autostart)
        self.ctl = TrialController(on_sample=self._on_sample)
        self.signal_name = None         # "SIGINT" / "SIGTERM" once one arrived
        self.signal_status = None
        self.root = root if root is not None else tk.Tk(className="bullet_therapy")
        self.root.title("bullet_therapy - operator")
        self.exit_status = 0
        self.closed = False
        self.source = None
        self.state = "idle"
        self.last_error = None
        self.view = View("layer", 0.0, 40.0)
        self.trail = Trail(spacing_deg=5.0)
        self.hist = deque(maxlen=1200)
        self.frames = RateMeter()
        self.map_puts = RateMeter()
        self.scheduler = FrameScheduler(clock=time.perf_counter, tick_s=TICK_MS / 1000.0)
        self._events_shown = 0
        self._bars_value = None
        self._event_clock = None
        self._tick_id = None
        self._camera_photo = None
        self._error_reported = False
        # the study protocol (gui.protocol): None when no protocol is going on
        self.protocol = None
        self.protocol_phase = None      # "trial" (a step runs), "break" (waits for Start), None
        self.protocol_outcome = None    # after one: "complete" or "stopped: <why>"
        self.protocol_breaks = []       # (steps done, next step) of every break shown
        self._protocol_step = None      # the step the current trial is
        self._protocol_after = None
        self._break_text = None         # (title, subtitle) shown in the header during a break

        self._styles()
        self._build()
        self.participant = ParticipantWindow(self.root, on_slider_drag=self._slider_drag,
                                             on_slider_release=self._slider_release)
        self._place_windows()
        self._task_selected()          # the participant window shows the task's path too
        for w in (self.root, self.participant):
            w.bind("<Escape>", lambda e: self.protective_stop())
            w.bind("<Control-q>", lambda e: self.quit())
            w.bind("<Control-Q>", lambda e: self.quit())
            w.bind("<KeyPress>", self._key_down, add="+")
            w.bind("<KeyRelease>", self._key_up, add="+")
            w.bind("<FocusOut>", self._focus_out, add="+")
            w.protocol("WM_DELETE_WINDOW", self.quit)
        self._refresh_controls()
        self._tick_id = self.root.after(TICK_MS, self._tick)
        self.root.after(10, self._offer_recovery)
        if self.autostart:
            self.root.after(50, self.start_trial)

    def _offer_recovery(self):
        """Trials cut short (a crash, a kill) leave journals: offer to assemble them."""
        from ..trials.journal import SUFFIX, recover

        out = Path(self.args.out)
        journals = sorted(out.glob(f"*{SUFFIX}")) + sorted(out.glob(f"sub-*/*{SUFFIX}")) if out.is_dir() else []
        if not journals:
            return
        names = ", ".join(j.name for j in journals[:3]) + (" ..." if len(journals) > 3 else "")
        if self.autostart:     # no dialogs: say what to do, change nothing
            print(f"bullet-therapy: {len(journals)} trial(s) cut short in {out} ({names}): "
                  f"bullet-therapy recover {out} assembles them", file=sys.stderr)
            return
        if not messagebox.askyesno(
                "Unfinished trials", f"{len(journals)} trial(s) in {out} were cut short (a crash "
                f"or a kill) and not saved:\n{names}\n\nAssemble them into session files now?",
                parent=self.root):
            return
        done = []
        for j in journals:
            try:
                done.append(recover(j).name)
            except Exception as e:   # noqa: BLE001 - one bad journal must not stop the others
                self._report(f"{j.name}: {e}")
        if done:
            self._set_status(f"recovered: {', '.join(done)}")

    # ------------------------------------------------------------------ building
    def _styles(self):
        st = ttk.Style(self.root)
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

    def _build(self):
        r = self.root
        a = self.args
        # -- header ----------------------------------------------------------------------
        head = ttk.Frame(r, padding=(10, 6))
        head.grid(row=0, column=0, columnspan=3, sticky="we")
        self.state_badge = tk.Label(head, text="READY", font=("DejaVu Sans", 13, "bold"), fg="#ffffff",
                                    bg=STATE_COLOURS["idle"], padx=10, pady=4, width=10)
        self.state_badge.pack(side="left")
        info = ttk.Frame(head)
        info.pack(side="left", padx=12)
        self.head_title = ttk.Label(info, text="No trial yet: set it up on the left, then Start",
                                    style="Head.TLabel")
        self.head_title.pack(anchor="w")
        self.head_sub = ttk.Label(info, text="", style="Sub.TLabel")
        self.head_sub.pack(anchor="w")
        self.stop_button = tk.Button(head, text="STOP\n(Esc)", command=self.protective_stop,
                                     font=("DejaVu Sans", 18, "bold"), fg="#ffffff", bg="#e03131",
                                     activebackground="#c92a2a", activeforeground="#ffffff",
                                     width=8, height=2, relief="raised", bd=3)
        self.stop_button.pack(side="right", padx=(12, 0))
        btns = ttk.Frame(head)
        btns.pack(side="right")
        self.btn_start = ttk.Button(btns, text="Start", style="Big.TButton", command=self.start_trial)
        self.btn_pause = ttk.Button(btns, text="Pause", style="Big.TButton", command=self.toggle_pause)
        self.btn_end = ttk.Button(btns, text="End trial", style="Big.TButton", command=self.end_trial)
        self.btn_save = ttk.Button(btns, text="Save", style="Big.TButton", command=self.save)
        for b in (self.btn_start, self.btn_pause, self.btn_end, self.btn_save):
            b.pack(side="left", padx=3)

        # -- set-up column -----------------------------------------------------------------
        setup = ttk.LabelFrame(r, text="Set-up", padding=8, style="Section.TLabelframe")
        setup.grid(row=1, column=0, sticky="nsw", padx=(10, 4), pady=4)
        self.var_participant = tk.StringVar(r, str(a.participant))
        self.var_side = tk.StringVar(r, a.side)
        task = str(a.task)
        self.var_task = tk.StringVar(r, task if task in TASK_CHOICES else "file")
        self.task_file = None if task in TASK_CHOICES else task
        self.var_run = tk.StringVar(r, "auto" if a.run is None else str(a.run))
        kind = _input_kind(a.input)
        self.var_input = tk.StringVar(r, kind)
        self.var_port = tk.StringVar(r, a.input[len("serial:"):] if kind == "serial" else "auto")
        self.var_audio = tk.StringVar(r, a.audio)
        self.var_volume = tk.DoubleVar(r, 80.0)
        self.var_out = tk.StringVar(r, str(a.out))
        self.var_cue = tk.BooleanVar(r, a.audio in ("none", "wav"))
        self.var_camera = tk.BooleanVar(r, True)
        self.var_calibrate = tk.BooleanVar(r, bool(a.calibrate_shoulder))

        row = 0

        def label(text):
            nonlocal row
            ttk.Label(setup, text=text).grid(row=row, column=0, sticky="w", pady=2)

        label("Participant id")
        self.w_participant = ttk.Entry(setup, textvariable=self.var_participant, width=14)
        self.w_participant.grid(row=row, column=1, columnspan=2, sticky="we")
        row += 1
        label("Treated arm")
        self.w_side = ttk.Combobox(setup, textvariable=self.var_side, values=("left", "right"),
                                   state="readonly", width=12)
        self.w_side.grid(row=row, column=1, columnspan=2, sticky="we")
        row += 1
        label("Task")
        self.w_task = ttk.Combobox(setup, textvariable=self.var_task, values=TASK_CHOICES + ("file",),
                                   state="readonly", width=7)
        self.w_task.grid(row=row, column=1, sticky="we")
        self.w_task.bind("<<ComboboxSelected>>", lambda e: self._task_selected())
        self.w_task_file = ttk.Button(setup, text="File...", width=6, command=self._choose_task_file)
        self.w_task_file.grid(row=row, column=2, sticky="we", padx=(4, 0))
        row += 1
        self.task_desc = wrap_to_width(ttk.Label(setup, text="", wraplength=215, style="Sub.TLabel", justify="left"))
        self.task_desc.grid(row=row, column=0, columnspan=3, sticky="we", pady=(0, 4))
        row += 1
        label("Run")
        self.w_run = ttk.Spinbox(setup, textvariable=self.var_run, values=("auto",) + tuple(map(str, range(1, 100))),
                                 width=12)
        self.w_run.grid(row=row, column=1, columnspan=2, sticky="we")
        row += 1
        label("Input")
        self.w_input = ttk.Combobox(setup, textvariable=self.var_input, values=INPUT_CHOICES,
                                    state="readonly", width=12)
        self.w_input.grid(row=row, column=1, columnspan=2, sticky="we")
        self.w_input.bind("<<ComboboxSelected>>", lambda e: self._refresh_controls())
        row += 1
        label("Serial port")
        self.w_port = ttk.Combobox(setup, textvariable=self.var_port, values=("auto",), width=12)
        self.w_port.grid(row=row, column=1, sticky="we")
        self.w_port_refresh = ttk.Button(setup, text="Scan", width=6, command=self._scan_ports)
        self.w_port_refresh.grid(row=row, column=2, sticky="we", padx=(4, 0))
        row += 1
        self.w_calibrate = ttk.Button(setup, text="Calibrate the board...", command=self.calibrate)
        self.w_calibrate.grid(row=row, column=1, columnspan=2, sticky="we", pady=(2, 4))
        row += 1
        label("Audio")
        self.w_audio = ttk.Combobox(setup, textvariable=self.var_audio, values=AUDIO_CHOICES,
                                    state="readonly", width=12)
        self.w_audio.grid(row=row, column=1, columnspan=2, sticky="we")
        row += 1
        label("Volume")
        self.w_volume = ttk.Scale(setup, variable=self.var_volume, from_=0, to=100,
                                  command=lambda v: self._volume_changed())
        self.w_volume.grid(row=row, column=1, columnspan=2, sticky="we")
        row += 1
        label("Save to")
        self.w_out = ttk.Entry(setup, textvariable=self.var_out, width=10)
        self.w_out.grid(row=row, column=1, sticky="we")
        self.w_out_browse = ttk.Button(setup, text="...", width=3, command=self._choose_out)
        self.w_out_browse.grid(row=row, column=2, sticky="we", padx=(4, 0))
        row += 1
        self.w_cue = ttk.Checkbutton(setup, text="Visual beep cue for the participant",
                                     variable=self.var_cue, command=self._cue_changed)
        self.w_cue.grid(row=row, column=0, columnspan=3, sticky="w", pady=(6, 0))
        row += 1
        self.w_camera = ttk.Checkbutton(setup, text="3-D view (10 Hz)", variable=self.var_camera)
        self.w_camera.grid(row=row, column=0, columnspan=3, sticky="w")
        row += 1
        self.w_gh_calibrate = ttk.Checkbutton(setup, text="Calibrate the shoulder centre first",
                                              variable=self.var_calibrate)
        self.w_gh_calibrate.grid(row=row, column=0, columnspan=3, sticky="w")
        row += 1
        ttk.Button(setup, text="Show the participant window", command=self._show_participant).grid(
            row=row, column=0, columnspan=3, sticky="we", pady=(6, 0))
        row += 1
        self.btn_fam = ttk.Button(setup, text="Familiarisation (task fam)",
                                  command=lambda: self.start_trial(task="fam"))
        self.btn_fam.grid(row=row, column=0, columnspan=3, sticky="we", pady=(10, 2))
        row += 1
        self.btn_compare = ttk.Button(setup, text="Compare with the last session",
                                      command=self.compare_last)
        self.btn_compare.grid(row=row, column=0, columnspan=3, sticky="we", pady=(2, 2))
        row += 1
        prot = ttk.LabelFrame(setup, text="Study protocol (participant above)", padding=(6, 2),
                              style="Section.TLabelframe")
        prot.grid(row=row, column=0, columnspan=3, sticky="we", pady=(6, 0))
        self.var_repetitions = tk.StringVar(r, str(DEFAULT_REPETITIONS))
        ttk.Label(prot, text="Repetitions").grid(row=0, column=0, sticky="w")
        self.w_repetitions = ttk.Spinbox(prot, textvariable=self.var_repetitions, from_=1, to=50,
                                         increment=1, width=5)
        self.w_repetitions.grid(row=0, column=1, sticky="w", padx=(6, 0))
        self.protocol_plan = ttk.Label(prot, text="fam, then A, B, C", style="Sub.TLabel")
        self.protocol_plan.grid(row=0, column=2, sticky="w", padx=(6, 0))
        self.btn_protocol = ttk.Button(prot, text="Start protocol", command=self.start_protocol)
        self.btn_protocol.grid(row=1, column=0, columnspan=2, sticky="we", pady=(3, 0))
        self.btn_protocol_stop = ttk.Button(prot, text="Stop protocol", command=self.stop_protocol)
        self.btn_protocol_stop.grid(row=1, column=2, sticky="we", padx=(4, 0), pady=(3, 0))
        self.protocol_label = wrap_to_width(ttk.Label(prot, text="Not started: familiarisation, then "
                                                                 "each task K times, a break after each.",
                                                      wraplength=225, style="Sub.TLabel", justify="left"))
        self.protocol_label.grid(row=2, column=0, columnspan=3, sticky="we", pady=(3, 2))
        prot.columnconfigure(2, weight=1)
        row += 1
        ttk.Separator(setup).grid(row=row, column=0, columnspan=3, sticky="we", pady=6)
        row += 1
        help_text = ("Esc: protective STOP; Ctrl+Q: save, quit\n"
                     "Pause holds the arm; End trial saves it.")
        ttk.Label(setup, text=help_text, style="Sub.TLabel", justify="left").grid(
            row=row, column=0, columnspan=3, sticky="w")
        setup.columnconfigure(1, weight=1)

        # -- maps ------------------------------------------------------------------------------
        centre = ttk.Frame(r, padding=(4, 0))
        centre.grid(row=1, column=1, sticky="nsew", pady=4)
        maps = ttk.Frame(centre)
        maps.pack(fill="x")
        maps.bind("<Configure>", self._maps_resized)
        self.map_view = MapView(maps, title="Discomfort map being drawn", colour_bar=False,
                                width=400, height=360)
        self.map_view.grid(row=0, column=0, sticky="nw")
        self.ref_view = MapView(maps, title="Reference map of the task (operator only)",
                                colour_bar=True, width=460, height=360)
        self.ref_view.grid(row=0, column=1, sticky="nw", padx=(6, 0))
        # widths are set by _maps_resized
        self.map_note = wrap_to_width(ttk.Label(centre, text="", style="Sub.TLabel"))
        self.map_note.pack(anchor="w", fill="x", pady=(2, 0))
        vc = ttk.Frame(centre)
        vc.pack(fill="x", pady=(2, 0))
        ttk.Label(vc, text="View:").pack(side="left", padx=(0, 4))
        self.var_view = tk.StringVar(r, "layer")
        for text, mode in (("PE x SE layer at AR", "layer"), ("maximum over AR", "max"),
                           ("AR x SE cross-section at PE", "section")):
            ttk.Radiobutton(vc, text=text, value=mode, variable=self.var_view,
                            command=self._view_changed).pack(side="left", padx=(0, 8))
        # --strain-map: the right-hand view shows the reference, the strain or the combined map
        self.strain = StrainViews(a.strain_map) if getattr(a, "strain_map", None) else None
        self.var_second = tk.StringVar(r, "reference")
        self._held_note = None
        if self.strain is not None:
            self.strain.on(4.0)          # read now: the CLI has checked the file already
            sv = ttk.Frame(centre)
            sv.pack(fill="x")
            ttk.Label(sv, text="Right-hand map:").pack(side="left", padx=(0, 4))
            for text, choice in (("reference", "reference"), (SECOND_VIEWS["strain"], "strain"),
                                 ("combined", "combined")):
                ttk.Radiobutton(sv, text=text, value=choice, variable=self.var_second,
                                command=self._second_changed).pack(side="left", padx=(0, 8))
        self.var_ar = tk.DoubleVar(r, 0.0)
        self.var_pe = tk.DoubleVar(r, 40.0)
        vc2 = ttk.Frame(centre)
        vc2.pack(fill="x")
        ttk.Label(vc2, text="AR layer").pack(side="left")
        self.w_ar = ttk.Scale(vc2, from_=-90, to=90, variable=self.var_ar, length=220,
                              command=lambda v: self._view_changed())
        self.w_ar.pack(side="left", padx=4)
        self.ar_label = ttk.Label(vc2, text="0 deg", width=8)
        self.ar_label.pack(side="left")
        ttk.Label(vc2, text="PE of the cross-section").pack(side="left", padx=(12, 0))
        self.w_pe = ttk.Scale(vc2, from_=-20, to=160, variable=self.var_pe, length=220,
                              command=lambda v: self._view_changed())
        self.w_pe.pack(side="left", padx=4)
        self.pe_label = ttk.Label(vc2, text="40 deg", width=8)
        self.pe_label.pack(side="left")

        inp = ttk.LabelFrame(centre, text="Participant input i(t) and the reference intensity, last 10 s",
                             padding=4, style="Section.TLabelframe")
        inp.pack(fill="both", expand=True, pady=(6, 0))
        left_in = ttk.Frame(inp)
        left_in.pack(side="left", fill="y")
        self.op_bar = InputBar(left_in, orient="horizontal", thickness=30, length=300, font_size=9)
        self.op_bar.pack(anchor="w")
        self.beep_lamp = Lamp(left_in, text="beep sounding", diameter=26, font_size=10)
        self.beep_lamp.pack(anchor="w", pady=(6, 0))
        # the event log takes the room under the bar (the set-up column has none to spare)
        ttk.Label(left_in, text="Events", style="Sub.TLabel").pack(anchor="w", pady=(6, 0))
        self.events_list = tk.Listbox(left_in, height=5, width=30, font=("DejaVu Sans Mono", 8),
                                      activestyle="none")
        self.events_list.pack(fill="both", expand=True)
        self.strip = StripChart(inp, window_s=10.0, width=520, height=150)
        self.strip.pack(side="left", fill="both", expand=True, padx=(8, 0))

        # -- live column ---------------------------------------------------------------------
        live = ttk.Frame(r, padding=(4, 0))
        live.grid(row=1, column=2, sticky="nse", padx=(4, 10), pady=4)
        cam = ttk.LabelFrame(live, text="3-D view (PyBullet)", padding=4, style="Section.TLabelframe")
        cam.pack(fill="x")
        self._camera_photo = tk.PhotoImage(width=CAMERA_SIZE[0], height=CAMERA_SIZE[1])
        self._camera_photo.put("#f8f9fa", to=(0, 0, CAMERA_SIZE[0], CAMERA_SIZE[1]))
        self.camera_label = tk.Label(cam, image=self._camera_photo, compound="center",
                                     text="The robot and the arm appear here\nwhen a trial starts.",
                                     font=("DejaVu Sans", 10), fg="#495057", bd=0)
        self.camera_label.pack()

        self.panel_state = InfoPanel(live, "Shoulder state (deg)",
                                     ("estimate", "reference", "true (sim)", "phase", "i / i_ref"),
                                     value_width=28)
        self.panel_state.pack(fill="x", pady=(6, 0))
        self.panel_robot = InfoPanel(live, "Robot", ("mode", "stiffness", "tracking error",
                                                     "joint margin", "task clock"), value_width=28)
        self.panel_robot.pack(fill="x", pady=(6, 0))
        self.panel_input = InfoPanel(live, "Input device", ("source", "connected", "fault",
                                                            "calibration"), value_width=28)
        self.panel_input.pack(fill="x", pady=(6, 0))
        self.panel_timing = InfoPanel(live, "Timing", ("real-time factor", "physics lag",
                                                       "redraw", "3-D view"), value_width=28)
        self.panel_timing.pack(fill="x", pady=(6, 0))

        self.status = ttk.Label(r, text="", style="Sub.TLabel", anchor="w", padding=(10, 2))
        self.status.grid(row=2, column=0, columnspan=3, sticky="we")
        r.columnconfigure(1, weight=1)
        r.rowconfigure(1, weight=1)
        self._task_selected()

    def _maps_resized(self, event):
        """Give both maps the same plot size (one colour bar, on the reference map, serves
        both) and make them as tall as their width needs; the strip chart takes the rest."""
        lm, rm_bar, rm = 52, MapView.BAR_MARGIN, 14
        plot_w = max((event.width - 6 - 2 * lm - rm - rm_bar) // 2, 100)
        want_h = int(plot_w * 144 / 180 * 1.15) + 26 + 42
        widths = (plot_w + lm + rm, event.width - 6 - (plot_w + lm + rm))
        for v, w in zip((self.map_view, self.ref_view), widths):
            if abs(int(v.cget("height")) - want_h) > 3 or abs(int(v.cget("width")) - w) > 3:
                v.configure(height=want_h, width=w)

    def _place_windows(self):
        """The operator's window on the left; the participant's on a second monitor when the
        screen is wide enough for both side by side, else at the bottom right (drag it to the
        participant's monitor)."""
        sw, sh = self.root.winfo_screenwidth(), self.root.winfo_screenheight()
        w, h = min(1560, sw), min(980, sh - 20)
        self.root.geometry(f"{w}x{h}+0+0")
        self.root.minsize(1100, 720)
        pw, ph = min(1000, sw), min(720, sh)
        x = w if sw >= w + pw else max(0, sw - pw)
        self.participant.geometry(f"{pw}x{ph}+{x}+{max(0, sh - ph)}")

    def _show_participant(self):
        self.participant.deiconify()
        self.participant.lift()

    # ------------------------------------------------------------------ set-up helpers
    def _task_selected(self):
        choice = self.var_task.get()
        if choice == "file" and not self.task_file:
            self._choose_task_file()
            return
        try:
            from ..tasks import load_task
            t = load_task(self.task_file if choice == "file" else choice)
            # the first sentence, whole (wrapped): the set-up column has room for no more
            desc = first_sentence(t.description or t.name)
            self.task_desc.configure(text=f"{t.name}: {t.n_phases} phase(s), {t.duration_s:.0f} s. {desc}")
        except Exception as e:  # noqa: BLE001 - shown, not raised: the operator picks again
            self.task_desc.configure(text=f"cannot load: {e}")
            return
        if self.loop is None:
            self._preview_task(t)

    def _preview_task(self, task):
        """Before the first trial: the selected task's path and reference map."""
        self._preview = task.reference_map() if task.has_reference else None
        waypoints = task.waypoints_deg if task.n_phases else None
        for v in (self.map_view, self.ref_view):
            v.set_path(waypoints)
        self.ref_view.set_note(self._reference_note(task))
        self.map_view.set_note("drawn here as the participant presses")
        if hasattr(self, "participant"):
            self.participant.plot.set_path(waypoints)
        self.scheduler.redraw_soon()

    @staticmethod
    def _reference_note(task):
        if task.familiarisation is not None:
            return "familiarisation: no map; levels are played as beeps"
        if not task.has_reference:
            return "no reference map (free mode)"
        return ""

    def _choose_task_file(self):
        path = None if self.autostart else filedialog.askopenfilename(
            parent=self.root, title="Task file", filetypes=(("Task JSON", "*.json"), ("All files", "*")))
        if path:
            self.task_file = path
            self.var_task.set("file")
        elif not self.task_file:
            self.var_task.set("A")
        self._task_selected()

    def _choose_out(self):
        path = filedialog.askdirectory(parent=self.root, title="Folder for the session files",
                                       initialdir=self.var_out.get() or ".")
        if path:
            self.var_out.set(path)

    def _scan_ports(self):
        try:
            from ..devices.inputs.serial import list_ports
            ports = [p.device for p in list_ports()]
        except Exception as e:  # noqa: BLE001 - pyserial missing or no permission
            ports = []
            self._set_status(f"cannot list serial ports: {e}")
        self.w_port.configure(values=("auto",) + tuple(ports))
        self._set_status(f"serial ports: {', '.join(ports) if ports else 'none found'}")

    def _port_spec(self):
        port = self.var_port.get().strip() or "auto"
        return f"serial:{port}"

    def calibrate(self):
        """Guided calibration of the serial board (rest, then full press), saved per board."""
        if self.state in ("running", "paused", "preparing"):
            return
        try:
            from ..devices.inputs import serial as potentiometer
        except ImportError as e:
            self._report(f"calibration needs bullet_therapy.devices.inputs.serial: {e}")
            return
        lines = []

        class _Out:
            def write(s, text):
                lines.append(text)
                self._set_status(text.strip().splitlines()[-1] if text.strip() else "")
                self.root.update_idletasks()

            def flush(s):
                pass

        def prompt(text):
            messagebox.showinfo("Calibrate the button", text + "\n\nClick OK when ready.", parent=self.root)
            self._set_status("reading the board: hold still ...")
            self.root.update_idletasks()

        try:
            cal = potentiometer.calibrate(self._port_spec(), prompt=prompt, out=_Out())
        except BadInput as e:
            self._report(str(e))
            return
        except Exception as e:  # noqa: BLE001 - a device problem, told to the operator
            self._report(f"calibration failed: {e}")
            return
        self._set_status(f"calibrated: rest {cal.rest}, full {cal.full}")

    def _volume_changed(self):
        if self.audio is not None:
            try:
                self.audio.set_volume(self.var_volume.get() / 100.0)
            except Exception:  # noqa: BLE001 - a volume change never stops a trial
                pass

    def _cue_changed(self):
        self.participant.set_visual_cue(self.var_cue.get())

    def show_second(self, choice):
        """The right-hand map: \"reference\", \"strain\" or \"combined\" (with --strain-map)."""
        self.var_second.set(choice)
        self._second_changed()

    def _second_changed(self):
        choice = self.var_second.get()
        self.ref_view.set_title(SECOND_VIEWS.get(choice) or "Reference map of the task (operator only)")
        if choice == "reference" and self._held_note is not None:
            self.ref_view.set_note(self._held_note)          # e.g. "no reference map (free mode)"
            self._held_note = None
        elif choice != "reference" and self._held_note is None:
            self._held_note = getattr(self.ref_view, "_note", "")
            self.ref_view.set_note("")
        self.scheduler.redraw_soon()

    def _second_map(self, dmap, reference):
        if self.strain is None:
            return reference
        return self.strain.second(self.var_second.get(), dmap, reference)

    def _view_changed(self):
        res = self.loop.map.resolution_deg if self.loop is not None else 4.0
        ar = round(self.var_ar.get() / res) * res
        pe = -20.0 + round((self.var_pe.get() + 20.0) / res) * res
        ar = min(max(ar, -90.0), 90.0)
        pe = min(max(pe, -20.0), 160.0)
        self.ar_label.configure(text=f"{ar:g} deg")
        self.pe_label.configure(text=f"{pe:g} deg")
        self.view = View(self.var_view.get(), ar, pe)
        self.scheduler.redraw_soon()

    def _set_status(self, text):
        self.status.configure(text=text)

    def _report(self, text, title="bullet_therapy"):
        """Tell the operator: a dialog, or one line on stderr with --autostart (no dialogs)."""
        self.last_error = text
        self._set_status(text)
        if self.autostart:
            print(f"bullet-therapy: {text}", file=sys.stderr)
        else:
            messagebox.showerror(title, text, parent=self.root)

    def _refresh_controls(self):
        trial = self.state in ("running", "paused", "preparing")
        setup_state = "disabled" if trial else "normal"
        # a protocol fixes who, what, which run and where, from its start to its end
        protocol = self.protocol is not None
        fixed = "disabled" if trial or protocol else "normal"
        for w in (self.w_participant, self.w_run, self.w_out, self.w_repetitions):
            w.configure(state=fixed)
        for w in (self.w_side, self.w_task):
            w.configure(state="disabled" if trial or protocol else "readonly")
        for w in (self.w_input, self.w_audio):
            w.configure(state="disabled" if trial else "readonly")
        for w in (self.w_task_file, self.w_out_browse, self.btn_fam, self.btn_protocol):
            w.configure(state=fixed)
        self.w_camera.configure(state=setup_state)
        self.w_gh_calibrate.configure(state=setup_state)
        self.btn_protocol_stop.configure(state="normal" if protocol else "disabled")
        serial = self.var_input.get() == "serial"
        self.w_port.configure(state="normal" if serial and not trial else "disabled")
        for w in (self.w_port_refresh, self.w_calibrate):
            w.configure(state="normal" if serial and not trial else "disabled")
        asking = self.protocol_phase == "question"     # the dialog after a protective stop
        self.btn_start.configure(state="disabled" if trial or asking else "normal",
                                 style="Next.TButton" if self.protocol_phase == "break" and not trial
                                 else "Big.TButton")
        self.btn_pause.configure(state="normal" if self.state in ("running", "paused") else "disabled",
                                 text="Resume" if self.state == "paused" else "Pause")
        self.btn_end.configure(state="normal" if self.state in ("running", "paused") else "disabled")
        unsaved = self.loop is not None and self.saved_path is None and self.state == "ended"
        self.btn_save.configure(state="normal" if unsaved else "disabled")
        self.btn_compare.configure(state="normal" if not trial and len(self._compare_candidates()) >= 2
                                   else "disabled")
        label = {"idle": "READY", "preparing": "PREPARING", "running": "RUNNING", "paused": "PAUSED",
                 "ended": "ENDED", "stopped": "STOPPED", "break": "BREAK", "complete": "COMPLETE"}
        shown = "stopped" if (self.loop is not None and self.loop.stopped) else self.state
        if not trial and self.protocol_phase == "break":
            shown = "break"
        elif not trial and self.protocol_outcome == "complete" and self._break_text is not None:
            shown = "complete"
        self.state_badge.configure(text=label[shown], bg=STATE_COLOURS[shown])

    # ------------------------------------------------------------------ the trial
    def _trial_args(self, task=None, overrides=None):
        """The `TrialSpec` of the set-up column (over the command line's), with ``overrides``."""
        opts = {}
        choice = task or self.var_task.get()
        opts["task"] = self.task_file if choice == "file" else choice
        if choice != (self.args.task if self.args.task in TASK_CHOICES else "file"):
            opts["duration_s"] = None
        if opts["task"] in ("A", "B", "C", "fam"):
            opts["duration_s"] = None
        opts["participant"] = self.var_participant.get().strip() or "01"
        opts["side"] = self.var_side.get()
        run = self.var_run.get().strip()
        if run in ("", "auto"):
            opts["run"] = None
        else:
            try:
                opts["run"] = int(run)
                if opts["run"] < 1:
                    raise ValueError
            except ValueError:
                raise BadInput(f"run: expected a whole number >= 1 or 'auto', got {run!r}") from None
        kind = self.var_input.get()
        opts["input"] = self._port_spec() if kind == "serial" else kind
        opts["audio"] = self.var_audio.get()
        opts["out"] = self.var_out.get().strip() or "runs"
        opts["volume"] = self.var_volume.get() / 100.0
        # the GUI's operator decides about a long discomfort hold (no timeout)
        opts["hold_timeout_s"] = None
        if not self.var_camera.get():
            opts["renderer"] = "tiny"        # nothing to draw: no GL context to open
        opts["calibrate_shoulder"] = bool(self.var_calibrate.get())
        opts.update(overrides or {})
        return self.args.replace(**opts)

    def _make_source(self, args):
        kind = _input_kind(args.input)
        if kind == "keyboard":
            from ..devices.inputs.buttons import KeyboardInput
            return KeyboardInput()
        if kind == "slider":
            from ..devices.inputs.buttons import SliderInput
            return SliderInput()
        if kind == "serial":
            from ..devices.inputs.serial import PotentiometerInput
            return PotentiometerInput(args.input)
        return None       # sim: Trial.open makes the simulated participant from the seed

    def start_trial(self, task=None):
        """Build the trial from the set-up column (or the command line), settle the robot at
        the start pose and start the real-time loop. During a protocol: its next step."""
        if self.closed or self.state in ("running", "paused", "preparing"):
            return False
        if self.protocol is not None:
            if self.protocol_phase == "question":
                return False
            if task is not None:
                self._set_status("a study protocol is going on: Start runs its next step "
                                 "(Stop protocol first for another trial)")
                return False
            return self._start_step()
        return self._begin_trial(task)

    def _begin_trial(self, task=None, overrides=None, extra=None):
        """`start_trial`'s work; ``overrides``: trial options over the set-up's (a protocol
        step's participant, run, folder, seed); ``extra``: metadata for the session file."""
        if self.loop is not None and self.saved_path is None:
            if not self.save():
                return False
        self._teardown_trial()
        if task is not None:
            self.var_task.set(task)
        self._break_text = None
        if self.protocol is None:
            self.protocol_outcome = None
        self.state = "preparing"
        self._refresh_controls()
        self._set_status("preparing: checking the path and settling the robot at the start pose ...")
        self.participant.set_message("Please wait: the robot is getting ready.")
        self.root.update_idletasks()
        source = None
        try:
            args = self._trial_args(task, overrides)
            if extra:
                args = args.replace(extra={**args.extra, **extra})
            source = self._make_source(args)
            self.ctl.open(args, source=source, sink=self._open_audio(args))
        except (BadInput, ValueError, OSError) as e:
            if source is not None:
                source.close()
            self.state = "idle"
            self._refresh_controls()
            self._report(f"cannot start the trial: {e}")
            if self.autostart:
                self.exit_status = 2
                self.root.after(10, self._destroy)
            return False
        loop = self.loop
        self.trial_args = args
        from ..devices.inputs.buttons import EventClock
        self._event_clock = EventClock(clock=self.driver.session_now)
        self.trail.clear()
        self.hist.clear()
        self._on_sample(loop)
        self._events_shown = 0
        self.events_list.delete(0, "end")
        waypoints = loop.task.waypoints_deg if loop.task.n_phases else None
        for v in (self.map_view, self.ref_view):
            v.set_path(waypoints)
        self.ref_view.set_note(self._reference_note(loop.task))
        self.map_view.set_note("")
        kind = _input_kind(args.input)
        key_table = None
        if kind == "keyboard":
            from ..devices.inputs.buttons import KEY_TABLE
            key_table = KEY_TABLE
        self.participant.configure_for(kind, key_table, self.var_cue.get(), waypoints)
        self.state = "running"
        self._refresh_controls()
        t = loop.task
        step = self._protocol_step
        self.head_title.configure(text=f"sub-{loop.config.participant}  task {t.label}  "
                                       f"run {loop.config.run if loop.config.run else 'next'}  -  {t.name}"
                                       + (f"   (protocol step {step.index} of {len(self.protocol)})"
                                          if step is not None and self.protocol is not None else ""))
        self._set_status(f"running: input {loop.source.name}, audio {loop.config.audio}; "
                         f"Esc = protective stop")
        if kind == "keyboard":
            self.root.focus_force()
        # Draw everything once (first layouts, the first 3-D frame) before the clock starts,
        # so that session time 0 is not already late.
        self._draw_frame()
        if self.var_camera.get():
            self._draw_camera()
        self.root.update_idletasks()
        # The first beep was scheduled at t = 0 when the trial began: binding session time 0
        # to the wall clock now plays it, and every one after it, on time.
        self.ctl.go()
        self.scheduler.restart()
        return True

    def _open_audio(self, spec):
        """The trial's sink (the GUI runs on the wall clock: auto means a live device if one
        works); a named backend that cannot work falls back to none, saying why."""
        from ..devices.audio import NullSink, open_audio

        try:
            sink, message = open_audio(spec.audio, volume=spec.volume)
        except BadInput as e:
            sink, message = NullSink(spec.volume), f"{e}; the beeps are only logged"
        if message:
            print(message, file=sys.stderr)
            self._set_status(message)
        if sink.name == "none" and not self.var_cue.get():
            self.var_cue.set(True)          # no sound: the participant needs the visual cue
        return sink

    def toggle_pause(self):
        if self.driver is None:
            return
        if self.state == "running":
            if self.ctl.pause():
                self.state = "paused"
        elif self.state == "paused":
            if self.ctl.resume():
                self.state = "running"
                # the session clock stood still: learn the X clock's offset afresh
                from ..devices.inputs.buttons import EventClock
                self._event_clock = EventClock(clock=self.driver.session_now)
        self._refresh_controls()

    def end_trial(self, reason="operator"):
        """End the running trial now (the robot holds where it is) and save it."""
        if self.state not in ("running", "paused") or self.loop is None:
            return
        self.ctl.end(reason)
        self._trial_over()

    def protective_stop(self):
        """The protective stop (STOP button, Escape in either window): the robot goes compliant
        before the next physics step, the event is logged, the data is kept and saved."""
        loop = self.loop
        if loop is None:
            self._set_status("protective stop: no trial (the robot is not moving)")
            return
        self.ctl.protective_stop("operator")      # after a saved trial the robot just lets go
        self._set_status("PROTECTIVE STOP: the robot is compliant; the data is kept")
        if self.state in ("running", "paused"):
            self._trial_over()
        self._refresh_controls()

    def _trial_over(self):
        """The trial has ended (path done, stop, protective stop, hold timeout): save it."""
        loop = self.loop
        self.state = "ended"
        why = "PROTECTIVE STOP" if loop.stopped else (f"ended: {loop.ended}" if loop.ended else "done")
        self.save()
        if loop.stopped:
            reason = next((e["detail"] for e in reversed(loop.events) if e["kind"] == "protective_stop"), "")
            self.participant.set_message("STOPPED", "The robot has let go: you can move your arm freely.",
                                         colour="#ff6b6b")
            self._set_status(f"PROTECTIVE STOP ({reason}): the robot is compliant; "
                             + (f"saved {self.saved_path}" if self.saved_path else "NOT SAVED yet"))
        else:
            self.participant.set_message("Done. Thank you!", "The trial is over.")
            if self.saved_path:
                self._set_status(f"{why}: saved {self.saved_path}")
        if self._protocol_step is not None:
            self._protocol_trial_over(loop)
        self._draw_frame()
        self._refresh_controls()

    def save(self):
        """Write the trial's session file (once). True if it is saved."""
        loop = self.loop
        if loop is None:
            return True
        if self.saved_path is not None:
            return True
        if self.state in ("running", "paused"):
            self.end_trial("operator")
            return self.saved_path is not None
        from ..errors import NotSaved

        try:
            saved = self.ctl.save()
        except NotSaved as e:           # the data is kept (memory, journal): the operator can retry
            self._report(str(e), title="Not saved")
            self._refresh_controls()
            return False
        path, arrays = saved.path, saved.arrays
        score = float(arrays["intensity_score"])
        mscore = float(arrays["map_score"])
        print(f"{path}  duration {float(arrays['t'][-1]) if len(arrays['t']) else 0.0:.1f} s  "
              f"intensity_score {score:.3f}  map_score {mscore:.3f}  "
              f"map_score_layer {float(arrays['map_score_layer']):.3f}", flush=True)
        if saved.note:
            print(f"bullet-therapy: {saved.note}", file=sys.stderr)
        self._set_status(f"saved {path}" + (f" ({saved.note})" if saved.note else ""))
        self._refresh_controls()
        return True

    # ------------------------------------------------------------------ progress (issue 15)
    def _compare_who(self):
        """(output folder, participant, task label) of the set-up, for `compare_last`."""
        choice = self.var_task.get()
        task = choice
        if choice == "file":
            # a task file's label is its sanitised name: taken from the last saved trial's file
            # name (cheap; loading the file here would check its path on every refresh)
            from ..storage.session_file import parse_session_name
            parsed = parse_session_name(self.saved_path) if self.saved_path else None
            task = parsed[1] if parsed else None
        folder = self.var_out.get().strip() or "runs"
        return folder, self.var_participant.get().strip() or "01", task

    def _compare_candidates(self):
        folder, participant, task = self._compare_who()
        if task is None:
            return []
        from ..analysis.compare import sessions_of
        return sessions_of(folder, participant, task)

    def compare_last(self):
        """Compare the last two saved sessions of the set-up's participant and task
        (`bullet_therapy.analysis.compare`): the summary line in the status bar, the figure in a window."""
        from ..analysis.compare import compare_files, last_two

        folder, participant, task = self._compare_who()
        try:
            result = compare_files(last_two(folder, participant, task or "?"), stream=sys.stderr)
        except BadInput as e:
            self._set_status(f"compare: {e}")
            self.compare_result = None
            return None
        self.compare_result = result
        self._set_status(result.line)
        png = next((p for p in result.files if p.suffix == ".png"), None)
        if png is not None:
            win = tk.Toplevel(self.root)
            win.title(f"bullet_therapy - compare: {result.line.split(':')[0]}")
            self._compare_photo = tk.PhotoImage(master=win, file=str(png))
            photo = self._compare_photo
            if photo.width() > 1400:      # the 150 dpi figure: halve it to fit a laptop screen
                photo = photo.subsample(2, 2)
                self._compare_photo = photo
            ttk.Label(win, image=photo).pack()
            ttk.Label(win, text=result.line, style="Sub.TLabel", wraplength=photo.width()).pack(
                anchor="w", padx=6, pady=4)
            win.bind("<Escape>", lambda e: win.destroy())
            self.compare_window = win
        return result

    # ------------------------------------------------------------------ the study protocol
    def start_protocol(self, tasks=None, repetitions=None, participant=None):
        """Start (or resume) the study protocol for the set-up's participant (paper Sec. III-D).

        Familiarisation, then every task ``repetitions`` times (default: the Repetitions
        box), in the order of ``tasks`` (names or task files; default fam, A, B, C; a
        familiarisation task runs once): the steps and file names of the headless study,
        under ``<Save to>/sub-<id>/``. Steps whose file exists and reads back are kept, so
        re-opening it resumes at the first missing step. The first step to do starts now;
        after each saved trial a break waits for Start. Input, side and audio are the
        set-up's. Returns True if a step started.
        """
        if self.closed or self.state in ("running", "paused", "preparing"):
            self._set_status("a trial is running: end it before starting the protocol")
            return False
        if self.protocol is not None:
            self._set_status("the protocol is going on already (Stop protocol leaves it)")
            return False
        if participant is not None:
            self.var_participant.set(str(participant))
        if repetitions is not None:
            self.var_repetitions.set(str(repetitions))
        try:
            p = Protocol(self.var_participant.get(), self.var_out.get().strip() or "runs",
                         tasks=tuple(tasks) if tasks is not None else DEFAULT_TASKS,
                         repetitions=self.var_repetitions.get().strip(), seed=self.args.seed)
        except BadInput as e:
            self._report(f"cannot start the protocol: {e}")
            return False
        self.var_participant.set(p.participant)
        done, total = p.progress()
        self.protocol_breaks = []
        if done == total:
            self.protocol_outcome = "complete"
            text = (f"sub-{p.participant}: the protocol is complete already (all {total} files in "
                    f"{p.sub_dir} read back): nothing to run")
            self.protocol_label.configure(text=text)
            self._set_status(text)
            p.close()          # its study-folder lock: nothing will be written
            return False
        self.protocol = p
        self.protocol_outcome = None
        labels = list(dict.fromkeys(s.label for s in p.steps))
        fam = [s.label for s in p.steps if s.familiarisation and s.index == 1]
        rest = [x for x in labels if x not in fam]
        self.protocol_plan.configure(text=(f"{fam[0]}, then " if fam else "") + ", ".join(rest))
        note = (f"resumed: {done} of {total} steps done already, their files kept" if done
                else f"{total} steps")
        self._refresh_controls()
        return self._start_step(note)

    def _preselect(self, step):
        """Show the step's task and run in the set-up column."""
        if step.task in TASK_CHOICES:
            self.var_task.set(step.task)
        else:
            self.task_file = step.task
            self.var_task.set("file")
        self.var_run.set(str(step.run))
        self._task_selected()

    def _start_step(self, note=""):
        """Run the protocol's next step (the first one without a valid file)."""
        p = self.protocol
        step = p.next_step()
        if step is None:
            self._protocol_complete()
            return False
        try:
            moved = p.prepare(step)
        except OSError as e:
            self._report(f"protocol: cannot free the name {step.path.name}: {e}")
            self._protocol_break("the step could not start")
            return False
        self._preselect(step)
        self._protocol_step = step
        self.protocol_phase = "trial"
        ok = self._begin_trial(overrides={"task": step.task, "participant": p.participant,
                                          "run": step.run, "out": str(p.sub_dir),
                                          "seed": step.seed, "duration_s": None},
                               extra={"protocol": p.metadata(step)})
        if not ok:
            self._protocol_step = None
            if not self.closed and self.protocol is not None:
                self._protocol_break("the step could not start")
            return False
        done, total = p.progress()
        notes = [n for n in [note, *moved] if n]
        if self.loop.config.run != step.run:       # prepare() freed the name: not expected
            notes.append(f"the trial took run {self.loop.config.run}, not {step.run}")
        self.protocol_label.configure(text=f"sub-{p.participant}: step {step.index} of {total} "
                                           f"running, {step.describe()} ({done} done)"
                                           + (f". {'; '.join(notes)}." if notes else "."))
        self._set_status(f"protocol step {step.index} of {total}: {step.describe()}"
                         + (f" ({'; '.join(notes)})" if notes else "")
                         + f"; input {self.loop.source.name}, audio {self.loop.config.audio}; "
                           f"Esc = protective stop")
        return True

    def _protocol_trial_over(self, loop):
        """A protocol step's trial is saved: a break before the next step, or after a
        protective stop the question whether to repeat the step."""
        step, self._protocol_step = self._protocol_step, None
        p = self.protocol
        if p is None:
            return
        saved = self.saved_path
        if saved is None:            # the save failed (the operator was told): still to do
            self._protocol_break("the trial is NOT SAVED yet: Start saves it first")
            return
        if loop.stopped:
            if self.autostart:       # no dialogs: the protocol ends here, the file is kept
                self._abandon_protocol(f"protective stop in step {step.index}, {step.describe()}; "
                                       f"its file is kept: {saved.name}")
                return
            self.protocol_phase = "question"
            self._protocol_after = self.root.after(20, lambda: self._ask_after_stop(step, saved))
            return
        self._protocol_break()

    def _ask_after_stop(self, step, saved):
        self._protocol_after = None
        if self.closed or self.protocol is None:
            return
        total = len(self.protocol)
        aside = f"{saved.name}.stopped"
        answer = messagebox.askyesnocancel(
            "Protective stop during the protocol",
            f"Step {step.index} of {total}, {step.describe()}, ended with a protective stop. "
            f"Its file is kept ({saved.name}).\n\n"
            f"Yes: repeat this step (the stopped trial's file is kept as {aside}).\n"
            "No: go on to the next step (the stopped trial counts as this step).\n"
            "Cancel: stop the protocol (the files are kept; Start protocol resumes it).",
            icon="warning", parent=self.root)
        if self.closed or self.protocol is None:
            return
        self.protocol_phase = None
        if answer is None:
            self._abandon_protocol(f"after a protective stop in step {step.index}")
            return
        note = "the stopped trial counts as this step"
        if answer:
            try:
                moved = set_aside(saved, "stopped")
            except OSError as e:
                self._report(f"protocol: cannot set {saved.name} aside to repeat the step: {e}")
                moved = None
            if moved is not None:
                self.ctl.saved_paths[:] = [moved if q == saved else q for q in self.ctl.saved_paths]
                self.ctl.saved.path = moved
                note = f"the stopped trial is kept as {moved.name}; the step runs again"
        self._protocol_break(note)

    def _protocol_break(self, note=""):
        """Between two steps: say what comes next and wait for Start."""
        p = self.protocol
        step = p.next_step()
        if step is None:
            self._protocol_complete()
            return
        done, total = p.progress()
        self.protocol_phase = "break"
        self._preselect(step)
        self.protocol_breaks.append((done, step))
        title = f"Break. Next: {step.describe()}"
        sub = f"Press Start when the participant is ready.   Steps done: {done} of {total}."
        self._break_text = (title, sub)
        self.head_title.configure(text=title)
        self.head_sub.configure(text=sub)
        saved = f"saved {self.saved_path.name}; " if self.saved_path is not None else ""
        self._set_status(f"{saved}{note + '; ' if note else ''}Break. Next: {step.describe()} "
                         f"\N{EM DASH} press Start when the participant is ready "
                         f"({done} of {total} steps done)")
        self.protocol_label.configure(text=f"sub-{p.participant}: {done} of {total} steps done. "
                                           f"Next: {step.describe()}.")
        self.participant.set_message("Break: time for a rest",
                                     f"{done} of {total} done. We go on when you are ready.")
        self._refresh_controls()

    def _protocol_complete(self):
        p = self.protocol
        total = len(p)
        p.close()              # the study-folder lock goes with the protocol
        self.protocol = None
        self.protocol_phase = None
        self.protocol_outcome = "complete"
        title = f"Protocol complete: sub-{p.participant}, all {total} steps"
        sub = f"files in {p.sub_dir};  bullet-therapy analyze {p.out_dir} reads them"
        self._break_text = (title, sub)
        self.head_title.configure(text=title)
        self.head_sub.configure(text=sub)
        saved = f"saved {self.saved_path.name}; " if self.saved_path is not None else ""
        self._set_status(f"{saved}protocol complete: {total} of {total} steps, files in {p.sub_dir}")
        self.protocol_label.configure(text=f"sub-{p.participant}: complete, {total} of {total} steps.")
        self.participant.set_message("All done. Thank you!", "The session is over.")
        self.var_run.set("auto")
        self._refresh_controls()

    def _abandon_protocol(self, why):
        p = self.protocol
        if p is None:
            return
        if self._protocol_after is not None:
            try:
                self.root.after_cancel(self._protocol_after)
            except tk.TclError:
                pass
            self._protocol_after = None
        done, total = p.progress()
        p.close()              # the study-folder lock goes with the protocol
        self.protocol = None
        self.protocol_phase = None
        self._protocol_step = None
        self.protocol_outcome = f"stopped: {why}"
        title = f"Protocol stopped: sub-{p.participant}, {done} of {total} steps done"
        sub = "The files are kept; Start protocol again resumes at the first missing step."
        self._break_text = (title, sub)
        self.head_title.configure(text=title)
        self.head_sub.configure(text=sub)
        self._set_status(f"protocol stopped ({why}): {done} of {total} steps done, files kept in "
                         f"{p.sub_dir}; Start protocol resumes it")
        self.protocol_label.configure(text=f"sub-{p.participant}: stopped, {done} of {total} steps "
                                           "done (files kept).")
        if self.loop is None or not self.loop.stopped:
            self.participant.set_message("Thank you!", "The session is over for now.")
        self.var_run.set("auto")
        self._refresh_controls()

    def stop_protocol(self):
        """Leave the protocol; every file is kept (Start protocol again resumes it). A step
        that is running is ended and saved first, as End trial would."""
        if self.protocol is None:
            return
        if self.state in ("running", "paused"):
            self._protocol_step = None      # saved by end_trial; no break follows
            self.end_trial("operator (protocol stopped)")
        self._abandon_protocol("by the operator")

    def _teardown_trial(self):
        self.ctl.close()                # world, input, sink (the wav track is written on save)
        self._event_clock = None

    def quit(self):
        """Ctrl+Q, a window closed, SIGINT or SIGTERM: save what is not saved, close
        everything; exit 0 (130 / 143 after a signal), 4 if a trial could not be saved."""
        from ..errors import EXIT_NOT_SAVED

        if self.closed:
            return
        why = f"{self.signal_name}" if self.signal_name else "operator (quit)"
        if self.loop is not None and self.saved_path is None:
            if self.state in ("running", "paused"):
                self.end_trial(why)
            if self.saved_path is None and not self.save():
                if self.autostart or self.signal_name or not messagebox.askyesno(
                        "Quit without saving?", f"{self.save_error or self.last_error} "
                        "Quit anyway (the journal stays for bullet-therapy recover)?", parent=self.root):
                    if self.autostart or self.signal_name:
                        self.exit_status = EXIT_NOT_SAVED
                    else:
                        return
        if self.signal_status is not None and self.exit_status == 0:
            self.exit_status = self.signal_status
            if self.saved_paths:
                print(f"bullet-therapy: {self.signal_name}: saved {self.saved_paths[-1]}", file=sys.stderr)
        self._destroy()

    def _destroy(self):
        if self.closed:
            return
        self.closed = True
        for after_id in (self._tick_id, self._protocol_after):
            if after_id is not None:
                try:
                    self.root.after_cancel(after_id)
                except tk.TclError:
                    pass
        self._teardown_trial()
        try:
            self.root.destroy()
        except tk.TclError:
            pass

    # ------------------------------------------------------------------ input events
    def _typing(self):
        try:
            w = self.root.focus_get()
        except (KeyError, tk.TclError):
            return False
        if w is None:
            return False
        return w.winfo_class() in ("TEntry", "Entry", "TSpinbox", "Spinbox", "TCombobox") and \
            str(w.cget("state")) == "normal"

    def _keyboard(self, presses=True):
        """The keyboard input source, if the trial has one: presses count only while the
        trial runs; releases always (a key let go during a pause must not stay held)."""
        src = self.loop.source if self.loop is not None else None
        if not hasattr(src, "key_down") or self.driver is None:
            return None
        return src if (self.state == "running" or not presses) else None

    def _event_time(self, event):
        """The event's time on the session clock (Tk's event.time through an EventClock),
        never later than the session clock itself."""
        now = self.driver.session_now()
        if self._event_clock is None:
            return now
        return min(self._event_clock(getattr(event, "time", 0) or 0), now)

    def _key_down(self, event):
        kb = self._keyboard()
        if kb is not None and not self._typing():
            kb.key_down(event.keysym, self._event_time(event))

    def _key_up(self, event):
        kb = self._keyboard(presses=False)
        if kb is not None and not self._typing():
            kb.key_up(event.keysym, self._event_time(event))

    def _focus_out(self, event):
        def check():
            try:
                focused = self.root.focus_get()
            except (KeyError, tk.TclError):
                focused = None
            kb = self._keyboard(presses=False)
            if focused is None and kb is not None:
                kb.release_all(self.driver.session_now())
        if not self.closed:
            self.root.after(30, check)

    def _slider_drag(self, level):
        src = self.loop.source if self.loop is not None else None
        if self.state == "running" and hasattr(src, "drag"):
            src.drag(level, self.driver.session_now())

    def _slider_release(self):
        src = self.loop.source if self.loop is not None else None
        if self.driver is not None and hasattr(src, "release"):
            src.release(self.driver.session_now())

    # ------------------------------------------------------------------ the tick
    def _on_sample(self, loop):
        last = loop.last
        if not last:
            return
        self.hist.append((last["t"], last["intensity"], last["reference_intensity"]))
        self.trail.add(last["alpha_hat"])

    def _tick(self):
        """One after() tick: physics due now, then a frame, the 3-D view or the numbers."""
        if self.closed:
            return
        try:
            self._tick_body()
        except Exception:  # noqa: BLE001 - an internal error: make the robot safe, keep the data
            self._internal_error()
        if not self.closed:
            self._tick_id = self.root.after(TICK_MS, self._tick)

    def _tick_body(self):
        sched, d = self.scheduler, self.driver
        sched.tick_started()
        if d is not None:
            ran, over = self.ctl.tick(lookahead_s=LOOKAHEAD_S)
            if over and self.state in ("running", "paused"):
                self._trial_over()
            if ran and self.loop is not None:
                # fast path: the participant's input reaches the screen within a sample
                i = self.loop.last.get("intensity")
                prev = self._bars_value
                same = prev is not None and (i == prev or (i != i and prev != prev))
                if i is not None and not same:
                    self._bars_value = i
                    self.op_bar.set(i)
                    self.participant.bar.set(i)
        kind = sched.due(physics=d is not None, camera_on=self.var_camera.get())
        if kind is None:
            return
        if d is not None:
            d.tick(lookahead_s=LOOKAHEAD_S + sched.lead(kind))
        draw = {"frame": self._draw_frame, "camera": self._draw_camera, "panel": self._draw_panels}[kind]
        t0 = sched.clock()
        draw()
        sched.drawn(kind, t0, sched.clock())

    def _internal_error(self):
        text = traceback.format_exc()
        print(text, file=sys.stderr)
        self.exit_status = 1
        loop = self.loop
        if loop is not None:
            try:
                self.ctl.protective_stop("internal error in the GUI", fault=True)
            except Exception:  # noqa: BLE001
                pass
            if self.state in ("running", "paused"):
                self.state = "ended"
                try:
                    self.save()
                except Exception:  # noqa: BLE001
                    pass
            self.ctl.driver = None   # no more physics from a broken tick
        if self.protocol is not None:
            self._protocol_step = None
            self._abandon_protocol("an internal error")
        if not self._error_reported:
            self._error_reported = True
            self._set_status("INTERNAL ERROR (see the terminal): the robot was made compliant, "
                             "the trial saved; please report it")
        self._refresh_controls()

    # ------------------------------------------------------------------ drawing
    def _draw_frame(self):
        loop, d = self.loop, self.driver
        self.frames.hit()
        if loop is None:
            second = self._second_map(None, getattr(self, "_preview", None))
            if second is not None:
                self.ref_view.show(second, self.view)
            return
        last = loop.last
        i = last.get("intensity", 0.0)
        t_now = d.session_now() if d is not None else last.get("t", 0.0)
        self.op_bar.set(i)
        lead = getattr(self.audio, "lead_s", 0.0) if self.audio is not None else 0.0
        beeping = self.state == "running" and loop.beeps.sounding(t_now - lead)
        self.beep_lamp.set(beeping)
        if self.hist:
            step = max(1, len(self.hist) // 400)
            h = list(self.hist)[::-1][::step][::-1]
            ts, ii, rr = zip(*h)
            self.strip.set(ts, ii, rr, last.get("t", t_now))
        # one colour scale for both maps, up to the drawn map's maximum: a faint map is seen,
        # and the reference beside it is coloured alike (white where it is above that maximum)
        top = colour_top(float(loop.map.values.max()))
        if self.map_view.show(loop.map, self.view, top):
            self.map_puts.hit()
        self.ref_view.show(self._second_map(loop.map, loop.reference), self.view, top)
        alpha_hat, alpha_ref = last.get("alpha_hat"), last.get("alpha_ref")
        self.map_view.set_state(alpha_hat, alpha_ref)
        self.map_view.set_trail(self.trail)
        self.ref_view.set_state(alpha_hat, alpha_ref)
        phase = loop.status()["phase"]
        for v in (self.map_view, self.ref_view):
            v.set_phase(phase)
        # between the steps of a protocol the participant is not asked for anything: an empty bar
        self.participant.show(0.0 if self._break_text is not None else i, alpha_hat, alpha_ref,
                              beeping, phase)
        self._bars_value = i
        self._participant_message(phase)
        self._head(t_now, phase)
        while self._events_shown < len(loop.events):
            e = loop.events[self._events_shown]
            self.events_list.insert("end", f"{e['t']:7.2f} s  {e['kind']}  {e['detail']}")
            if e["kind"] in ("protective_stop", "input_fault", "discomfort_hold", "hold_timeout"):
                self.events_list.itemconfigure("end", foreground="#c92a2a")
            self.events_list.see("end")
            self._events_shown += 1

    def _head(self, t_now, phase):
        if self._break_text is not None:       # a protocol's break: the header says what is next
            return
        loop = self.loop
        dur = loop.duration_s
        n = loop.task.n_phases
        ph = f"phase {phase} of {n}" if phase else "no phases"
        self.head_sub.configure(text=f"session time {min(t_now, 1e9):6.1f} s   task {100 * loop.progress:5.1f} % "
                                     f"of {dur:.0f} s   {ph}   input {loop.source.name}   audio {loop.config.audio}")

    def _participant_message(self, phase):
        loop = self.loop
        if self.state == "running":
            fam = loop.task.familiarisation
            if fam is not None:
                t = loop.last.get("t", 0.0)
                if t < fam.explore_s:
                    self.participant.set_message("Try the button", "The beeps follow your press: "
                                                 "press harder, they come faster.")
                else:
                    self.participant.set_message("Press what you hear", "Match the button to the beep rate.")
            elif loop.status()["holding"]:
                self.participant.set_message("The robot is holding", "It waits until the "
                                             "discomfort has passed.")
            else:
                n = loop.task.n_phases
                mode = loop.config.mode
                text = ("Relax: the robot moves your arm" if mode == "therapy"
                        else "Move your arm; press when it is uncomfortable")
                self.participant.set_message(text, f"movement {phase} of {n}" if phase else "")
        elif self.state == "paused":
            self.participant.set_message("Paused", "The robot holds your arm still.")

    def _draw_camera(self):
        loop = self.loop
        if loop is None:
            return
        rgb = loop.camera_image(*CAMERA_SIZE)
        self._camera_photo.configure(data=ppm_bytes(rgb), format="PPM")
        if self.camera_label.cget("text"):
            self.camera_label.configure(text="")

    def _draw_panels(self):
        loop, d = self.loop, self.driver
        if loop is None:
            return
        last = loop.last
        status = loop.status()
        st = status["robot"]
        ae = st.get("tracking_error_deg")
        phase = status["phase"]
        i, ir = last.get("intensity", math.nan), last.get("reference_intensity", math.nan)
        self.panel_state.update_values({
            "estimate": fmt_deg(last.get("alpha_hat")),
            "reference": fmt_deg(last.get("alpha_ref")),
            "true (sim)": fmt_deg(last.get("alpha_true")),
            "phase": f"{phase} of {loop.task.n_phases}" if phase else "-",
            "i / i_ref": f"{i:.2f} / {ir:.2f}" if ir == ir else (f"{i:.2f} / -" if i == i else "- / -"),
        })
        k = st.get("stiffness", (0, 0))
        err = float(np.max(np.abs(ae))) if ae is not None else math.nan
        margin = st.get("min_joint_margin_deg", math.nan)
        rate = status["task_rate"]
        clock = ("advancing" if rate == 1.0 else "holding" if rate == 0 else
                 "backing off" if rate < 0 else f"rate {rate:g}")
        if loop.stopped:
            clock = "STOPPED"
        elif self.state == "paused":
            clock = "paused"
        elif self.state == "ended":
            clock = "ended"
        self.panel_robot.update_values({
            "mode": st.get("mode", "-") + ("  (protective stop)" if loop.stopped else ""),
            "stiffness": f"{k[0]:g} N/m, {k[1]:g} Nm/rad",
            "tracking error": f"{err:.1f} deg (worst axis)",
            "joint margin": f"{margin:.0f} deg" if math.isfinite(margin) else "-",
            "task clock": clock,
        }, styles={"mode": "Warn.TLabel" if st.get("mode") == "compliant" and loop.stopped else "Value.TLabel",
                   "task clock": "Warn.TLabel" if clock in ("STOPPED", "holding", "backing off") else "Value.TLabel"})
        src = loop.source
        healthy = bool(getattr(src, "healthy", True))
        faults = sum(1 for e in loop.events if e["kind"] == "input_fault")
        cal = getattr(src, "calibration", None)
        if cal is not None:
            cal_text = f"rest {cal.rest}, full {cal.full} ({getattr(src, 'calibration_source', '')})"
        elif src.name == "sim":
            cal_text = "simulated (seed %d)" % loop.config.seed
        else:
            cal_text = "on-screen, none needed"
        self.panel_input.update_values({
            "source": src.name,
            "connected": "yes" if healthy else "NO",
            "fault": ("NO READING NOW" if i != i else "none") + (f" ({faults} so far)" if faults else ""),
            "calibration": cal_text,
        }, styles={"connected": "Value.TLabel" if healthy else "Warn.TLabel",
                   "fault": "Warn.TLabel" if i != i else "Value.TLabel"})
        if d is not None:
            s = d.stats
            recent = s.lateness[-100:]
            now_lag = max(recent) if recent else math.nan
            worst = s.max_lateness
            rtf = d.realtime_factor()
            running = self.state == "running"
            self.panel_timing.update_values({
                "real-time factor": (f"{rtf:.2f}" if rtf == rtf else "-") if running else "- (not running)",
                "physics lag": (f"{1000 * now_lag:.1f} ms now, {1000 * worst:.1f} max" if running
                                else f"{1000 * worst:.1f} ms max in the trial"),
                "redraw": f"{self.frames.rate():.0f} fps, map {self.map_puts.rate():.0f}/s",
                "3-D view": (f"{loop.world.renderer}, {1000 * self.scheduler.cost['camera']:.1f} ms a frame at 10 Hz"
                             if self.var_camera.get() else "off"),
            })
        res = loop.map.resolution_deg
        self.map_note.configure(text=f"{self.view.title()} (grid {res:g} deg, map max "
                                     f"{float(loop.map.values.max()):.2f}; both maps coloured 0 - "
                                     f"{self.map_view.top:g}, white above).  Red dot: estimate; "
                                     f"circles: earlier states; blue: path, + robot target")

    # ------------------------------------------------------------------ running
    def run(self):
        """Tk's main loop until the windows close; returns the exit status. SIGINT and SIGTERM
        save the trial and quit (exit 130 / 143), as Ctrl+Q does."""
        from ..trials.trial import interrupts_end

        with interrupts_end(self._signalled):
            try:
                self.root.mainloop()
            except KeyboardInterrupt:
                self._signalled("SIGINT")
                self.quit()
            if not self.closed:
                self.quit()
        return self.exit_status

    def _signalled(self, name):
        """A signal arrived (Ctrl+C in the terminal, SIGTERM): quit from Tk's loop, saving."""
        from ..errors import EXIT_SIGINT, EXIT_SIGTERM

        self.signal_status = {"SIGINT": EXIT_SIGINT, "SIGTERM": EXIT_SIGTERM}.get(name, EXIT_SIGINT)
        self.signal_name = name
        if not self.closed:
            try:
                self.root.after(0, self.quit)
            except (tk.TclError, RuntimeError):
                pass

    def pump(self, seconds, until=None):
        """Process Tk events for ``seconds`` (tests, bench), or until ``until()`` is true."""
        end = time.perf_counter() + seconds
        while time.perf_counter() < end and not self.closed:
            self.root.update()
            if until is not None and until():
                return True
            time.sleep(0.001)
        return until() if until is not None else True
