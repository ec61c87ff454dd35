"""The operator window's set-up column: who, which arm, which task and run, which input and audio,
where the files go, and the switches (visual beep cue, 3-D view, shoulder calibration).

It starts from the command line's `bullet_therapy.trials.trial.TrialSpec` and gives the next
trial's (`trial_spec`). The column also holds the familiarisation button, the compare button
(`gui.compare_panel`) and the study protocol's box (`gui.protocol_panel`), built into it in
that order by the window, then `finish` adds the key help at the bottom.
"""

from __future__ import annotations

import tkinter as tk
from tkinter import filedialog, messagebox, ttk

from ..errors import BadInput
from .widgets import first_sentence, wrap_to_width

__all__ = ["SetupPanel", "TASK_CHOICES", "INPUT_CHOICES", "AUDIO_CHOICES", "input_kind"]

TASK_CHOICES = ("A", "B", "C", "free", "fam")
INPUT_CHOICES = ("sim", "keyboard", "slider", "serial")
AUDIO_CHOICES = ("auto", "sounddevice", "simpleaudio", "wav", "none")


def input_kind(spec):
    """"serial" for ``serial:PORT``, else the input's own name."""
    return "serial" if str(spec).startswith("serial:") else str(spec)


class _StatusLines:
    """A text stream whose last line goes to the status bar as it is written (the board's
    calibration tells its steps on one)."""

    def __init__(self, app):
        self.app = app

    def write(self, text):
        self.app.set_status(text.strip().splitlines()[-1] if text.strip() else "")
        self.app.root.update_idletasks()

    def flush(self):
        pass


class SetupPanel:
    """The set-up column of ``app`` (the `OperatorApp`), in its root's grid at row 1, column 0.

    ``row`` is the next free grid row of ``frame`` after the fields: the window puts the
    compare button and the protocol's box there, then calls `finish`."""

    def __init__(self, app):
        self.app = app
        r, a = app.root, app.args
        setup = self.frame = ttk.LabelFrame(r, text="Set-up", padding=8, style="Section.TLabelframe")
        setup.grid(row=1, column=0, sticky="nsw", padx=(10, 4), pady=4)
        self.var_participant = tk.StringVar(r, str(a.participant))
        self.var_side = tk.StringVar(r, a.side)
        task = str(a.task)
        self.var_task = tk.StringVar(r, task if task in TASK_CHOICES else "file")
        self.task_file = None if task in TASK_CHOICES else task
        self.var_run = tk.StringVar(r, "auto" if a.run is None else str(a.run))
        kind = input_kind(a.input)
        self.var_input = tk.StringVar(r, kind)
        self.var_port = tk.StringVar(r, a.input[len("serial:"):] if kind == "serial" else "auto")
        self.var_audio = tk.StringVar(r, a.audio)
        self.var_volume = tk.DoubleVar(r, 80.0)
        self.var_out = tk.StringVar(r, str(a.out))
        self.var_cue = tk.BooleanVar(r, a.audio in ("none", "wav"))
        self.var_camera = tk.BooleanVar(r, True)
        self.var_calibrate = tk.BooleanVar(r, bool(a.calibrate_shoulder))
        self.row = 0

        self._label("Participant id")
        self.w_participant = ttk.Entry(setup, textvariable=self.var_participant, width=14)
        self._place(self.w_participant)
        self._label("Treated arm")
        self.w_side = ttk.Combobox(setup, textvariable=self.var_side, values=("left", "right"),
                                   state="readonly", width=12)
        self._place(self.w_side)
        self._label("Task")
        self.w_task = ttk.Combobox(setup, textvariable=self.var_task, values=TASK_CHOICES + ("file",),
                                   state="readonly", width=7)
        self.w_task.bind("<<ComboboxSelected>>", lambda e: self.task_selected())
        self.w_task_file = ttk.Button(setup, text="File...", width=6, command=self.choose_task_file)
        self._place(self.w_task, self.w_task_file)
        self.task_desc = wrap_to_width(ttk.Label(setup, text="", wraplength=215, style="Sub.TLabel", justify="left"))
        self.task_desc.grid(row=self.row, column=0, columnspan=3, sticky="we", pady=(0, 4))
        self.row += 1
        self._label("Run")
        self.w_run = ttk.Spinbox(setup, textvariable=self.var_run, values=("auto",) + tuple(map(str, range(1, 100))),
                                 width=12)
        self._place(self.w_run)
        self._label("Input")
        self.w_input = ttk.Combobox(setup, textvariable=self.var_input, values=INPUT_CHOICES,
                                    state="readonly", width=12)
        self.w_input.bind("<<ComboboxSelected>>", lambda e: app.refresh_controls())
        self._place(self.w_input)
        self._label("Serial port")
        self.w_port = ttk.Combobox(setup, textvariable=self.var_port, values=("auto",), width=12)
        self.w_port_refresh = ttk.Button(setup, text="Scan", width=6, command=self.scan_ports)
        self._place(self.w_port, self.w_port_refresh)
        self.w_calibrate = ttk.Button(setup, text="Calibrate the board...", command=self.calibrate)
        self.w_calibrate.grid(row=self.row, column=1, columnspan=2, sticky="we", pady=(2, 4))
        self.row += 1
        self._label("Audio")
        self.w_audio = ttk.Combobox(setup, textvariable=self.var_audio, values=AUDIO_CHOICES,
                                    state="readonly", width=12)
        self._place(self.w_audio)
        self._label("Volume")
        self.w_volume = ttk.Scale(setup, variable=self.var_volume, from_=0, to=100,
                                  command=lambda v: self.volume_changed())
        self._place(self.w_volume)
        self._label("Save to")
        self.w_out = ttk.Entry(setup, textvariable=self.var_out, width=10)
        self.w_out_browse = ttk.Button(setup, text="...", width=3, command=self.choose_out)
        self._place(self.w_out, self.w_out_browse)
        self.w_cue = ttk.Checkbutton(setup, text="Visual beep cue for the participant",
                                     variable=self.var_cue, command=self.cue_changed)
        self.add_row(self.w_cue, sticky="w", pady=(6, 0))
        self.w_camera = ttk.Checkbutton(setup, text="3-D view (10 Hz)", variable=self.var_camera)
        self.add_row(self.w_camera, sticky="w")
        self.w_gh_calibrate = ttk.Checkbutton(setup, text="Calibrate the shoulder centre first",
                                              variable=self.var_calibrate)
        self.add_row(self.w_gh_calibrate, sticky="w")
        self.add_row(ttk.Button(setup, text="Show the participant window", command=app.show_participant),
                        sticky="we", pady=(6, 0))
        self.btn_fam = ttk.Button(setup, text="Familiarisation (task fam)",
                                  command=lambda: app.start_trial(task="fam"))
        self.add_row(self.btn_fam, sticky="we", pady=(10, 2))

    def _label(self, text):
        ttk.Label(self.frame, text=text).grid(row=self.row, column=0, sticky="w", pady=2)

    def _place(self, widget, button=None):
        """A field after its label; with ``button``, the field and a small button beside it."""
        if button is None:
            widget.grid(row=self.row, column=1, columnspan=2, sticky="we")
        else:
            widget.grid(row=self.row, column=1, sticky="we")
            button.grid(row=self.row, column=2, sticky="we", padx=(4, 0))
        self.row += 1

    def add_row(self, widget, **grid):
        widget.grid(row=self.row, column=0, columnspan=3, **grid)
        self.row += 1

    def finish(self):
        """The bottom of the column: the keys to remember."""
        ttk.Separator(self.frame).grid(row=self.row, column=0, columnspan=3, sticky="we", pady=6)
        self.row += 1
        help_text = ("Esc: protective STOP; Ctrl+Q: save, quit\n"
                     "Pause holds the arm; End trial saves it.")
        ttk.Label(self.frame, text=help_text, style="Sub.TLabel", justify="left").grid(
            row=self.row, column=0, columnspan=3, sticky="w")
        self.frame.columnconfigure(1, weight=1)

    # ------------------------------------------------------------------ choices
    def task_selected(self):
        choice = self.var_task.get()
        if choice == "file" and not self.task_file:
            self.choose_task_file()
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
        if self.app.loop is None:
            self.app.preview_task(t)

    def choose_task_file(self):
        path = None if self.app.autostart else filedialog.askopenfilename(
            parent=self.app.root, title="Task file", filetypes=(("Task JSON", "*.json"), ("All files", "*")))
        if path:
            self.task_file = path
            self.var_task.set("file")
        elif not self.task_file:
            self.var_task.set("A")
        self.task_selected()

    def choose_out(self):
        path = filedialog.askdirectory(parent=self.app.root, title="Folder for the session files",
                                       initialdir=self.var_out.get() or ".")
        if path:
            self.var_out.set(path)

    def preselect(self, step):
        """Show a protocol step's task and run."""
        if step.task in TASK_CHOICES:
            self.var_task.set(step.task)
        else:
            self.task_file = step.task
            self.var_task.set("file")
        self.var_run.set(str(step.run))
        self.task_selected()

    def scan_ports(self):
        try:
            from ..devices.inputs.serial import list_ports
            ports = [p.device for p in list_ports()]
        except Exception as e:  # noqa: BLE001 - pyserial missing or no permission
            ports = []
            self.app.set_status(f"cannot list serial ports: {e}")
        self.w_port.configure(values=("auto",) + tuple(ports))
        self.app.set_status(f"serial ports: {', '.join(ports) if ports else 'none found'}")

    def port_spec(self):
        port = self.var_port.get().strip() or "auto"
        return f"serial:{port}"

    def calibrate(self):
        """Guided calibration of the serial board (rest, then full press), saved per board."""
        app = self.app
        if app.state in ("running", "paused", "preparing"):
            return
        try:
            from ..devices.inputs import serial as potentiometer
        except ImportError as e:
            app.report(f"calibration needs bullet_therapy.devices.inputs.serial: {e}")
            return

        def prompt(text):
            messagebox.showinfo("Calibrate the button", text + "\n\nClick OK when ready.", parent=app.root)
            app.set_status("reading the board: hold still ...")
            app.root.update_idletasks()

        try:
            cal = potentiometer.calibrate(self.port_spec(), prompt=prompt, out=_StatusLines(app))
        except BadInput as e:
            app.report(str(e))
            return
        except Exception as e:  # noqa: BLE001 - a device problem, told to the operator
            app.report(f"calibration failed: {e}")
            return
        app.set_status(f"calibrated: rest {cal.rest}, full {cal.full}")

    def volume_changed(self):
        audio = self.app.audio
        if audio is not None:
            try:
                audio.set_volume(self.var_volume.get() / 100.0)
            except Exception:  # noqa: BLE001 - a volume change never stops a trial
                pass

    def cue_changed(self):
        self.app.participant.set_visual_cue(self.var_cue.get())

    # ------------------------------------------------------------------ the next trial
    def open_audio(self, spec):
        """The trial's sink (the GUI runs on the wall clock: auto means a live device if one
        works); a named backend that cannot work falls back to none, saying why."""
        from ..devices.audio import NullSink, open_audio

        try:
            sink, message = open_audio(spec.audio, volume=spec.volume)
        except BadInput as e:
            sink, message = NullSink(spec.volume), f"{e}; the beeps are only logged"
        if message:
            self.app.say(message, "stderr")
            self.app.set_status(message)
        if sink.name == "none" and not self.var_cue.get():
            self.var_cue.set(True)          # no sound: the participant needs the visual cue
        return sink

    def who(self):
        """(output folder, participant) of the set-up, with their defaults."""
        return self.var_out.get().strip() or "runs", self.var_participant.get().strip() or "01"

    def trial_spec(self, task=None, overrides=None):
        """The `TrialSpec` of the set-up column (over the command line's), with ``overrides``."""
        args = self.app.args
        opts = {}
        choice = task or self.var_task.get()
        opts["task"] = self.task_file if choice == "file" else choice
        if choice != (args.task if args.task in TASK_CHOICES else "file"):
            opts["duration_s"] = None
        if opts["task"] in ("A", "B", "C", "fam"):
            opts["duration_s"] = None
        opts["out"], opts["participant"] = self.who()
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
        opts["input"] = self.port_spec() if kind == "serial" else kind
        opts["audio"] = self.var_audio.get()
        opts["volume"] = self.var_volume.get() / 100.0
        # the GUI's operator decides about a long discomfort hold (no timeout)
        opts["hold_timeout_s"] = None
        if not self.var_camera.get():
            opts["renderer"] = "tiny"        # nothing to draw: no GL context to open
        opts["calibrate_shoulder"] = bool(self.var_calibrate.get())
        opts.update(overrides or {})
        return args.replace(**opts)

    def refresh(self, trial, protocol):
        """Which fields can change: none while a trial runs; who, what, which run and where
        are fixed by a protocol from its start to its end."""
        setup_state = "disabled" if trial else "normal"
        fixed = "disabled" if trial or protocol else "normal"
        for w in (self.w_participant, self.w_run, self.w_out):
            w.configure(state=fixed)
        for w in (self.w_side, self.w_task):
            w.configure(state="disabled" if trial or protocol else "readonly")
        for w in (self.w_input, self.w_audio):
            w.configure(state="disabled" if trial else "readonly")
        for w in (self.w_task_file, self.w_out_browse, self.btn_fam):
            w.configure(state=fixed)
        self.w_camera.configure(state=setup_state)
        self.w_gh_calibrate.configure(state=setup_state)
        serial = "normal" if self.var_input.get() == "serial" and not trial else "disabled"
        for w in (self.w_port, self.w_port_refresh, self.w_calibrate):
            w.configure(state=serial)
