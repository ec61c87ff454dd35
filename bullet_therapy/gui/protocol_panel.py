"""The study protocol in the operator's window (paper Sec. III-D): its box in the set-up column
and the steps' flow.

Familiarisation, then A, B, C K times each, with a BREAK between trials that waits for the
operator's Start; files named as the headless study names them; resumable (the steps are
`gui.protocol.Protocol`'s, plain Python). After a protective stop a dialog asks whether to
repeat the step, go on, or stop the protocol (with --autostart, no dialog: it stops).
"""

from __future__ import annotations

import tkinter as tk
from tkinter import messagebox, ttk

from ..errors import BadInput
from .protocol import DEFAULT_REPETITIONS, DEFAULT_TASKS, Protocol, set_aside
from .widgets import wrap_to_width

__all__ = ["ProtocolPanel"]


class ProtocolPanel:
    """The protocol's box in the set-up column (``setup``) of ``app`` and the protocol going on.

    ``protocol``: the `Protocol`, None when none is going on; ``phase``: "trial" (a step
    runs), "break" (waits for Start), "question" (the dialog after a protective stop) or
    None; ``outcome``: after one, "complete" or "stopped: <why>"; ``breaks``: (steps done,
    next step) of every break shown."""

    def __init__(self, app, setup):
        self.app, self.setup = app, setup
        self.protocol = None
        self.phase = None
        self.outcome = None
        self.breaks = []
        self.step = None           # the step the current trial is
        self._after = None         # the after() that opens the question
        prot = ttk.LabelFrame(setup.frame, text="Study protocol (participant above)", padding=(6, 2),
                              style="Section.TLabelframe")
        setup.add_row(prot, sticky="we", pady=(6, 0))
        self.var_repetitions = tk.StringVar(app.root, str(DEFAULT_REPETITIONS))
        ttk.Label(prot, text="Repetitions").grid(row=0, column=0, sticky="w")
        self.w_repetitions = ttk.Spinbox(prot, textvariable=self.var_repetitions, from_=1, to=50,
                                         increment=1, width=5)
        self.w_repetitions.grid(row=0, column=1, sticky="w", padx=(6, 0))
        self.plan = ttk.Label(prot, text="fam, then A, B, C", style="Sub.TLabel")
        self.plan.grid(row=0, column=2, sticky="w", padx=(6, 0))
        self.btn_start = ttk.Button(prot, text="Start protocol", command=self.start)
        self.btn_start.grid(row=1, column=0, columnspan=2, sticky="we", pady=(3, 0))
        self.btn_stop = ttk.Button(prot, text="Stop protocol", command=self.stop)
        self.btn_stop.grid(row=1, column=2, sticky="we", padx=(4, 0), pady=(3, 0))
        self.label = wrap_to_width(ttk.Label(prot, text="Not started: familiarisation, then "
                                                        "each task K times, a break after each.",
                                             wraplength=225, style="Sub.TLabel", justify="left"))
        self.label.grid(row=2, column=0, columnspan=3, sticky="we", pady=(3, 2))
        prot.columnconfigure(2, weight=1)

    def refresh(self, trial):
        fixed = "disabled" if trial or self.protocol is not None else "normal"
        self.w_repetitions.configure(state=fixed)
        self.btn_start.configure(state=fixed)
        self.btn_stop.configure(state="normal" if self.protocol is not None else "disabled")

    def start(self, tasks=None, repetitions=None, participant=None):
        """Start (or resume) the study protocol for the set-up's participant (paper Sec. III-D).

        Familiarisation, then every task ``repetitions`` times (default: the Repetitions
        box), in the order of ``tasks`` (names or task files; default fam, A, B, C; a
        familiarisation task runs once): the steps and file names of the headless study,
        under ``<Save to>/sub-<id>/``. Steps whose file exists and reads back are kept, so
        re-opening it resumes at the first missing step. The first step to do starts now;
        after each saved trial a break waits for Start. Input, side and audio are the
        set-up's. Returns True if a step started.
        """
        app, setup = self.app, self.setup
        if app.closed or app.state in ("running", "paused", "preparing"):
            app.set_status("a trial is running: end it before starting the protocol")
            return False
        if self.protocol is not None:
            app.set_status("the protocol is going on already (Stop protocol leaves it)")
            return False
        if participant is not None:
            setup.var_participant.set(str(participant))
        if repetitions is not None:
            self.var_repetitions.set(str(repetitions))
        try:
            p = Protocol(setup.var_participant.get(), setup.who()[0],
                         tasks=tuple(tasks) if tasks is not None else DEFAULT_TASKS,
                         repetitions=self.var_repetitions.get().strip(), seed=app.args.seed)
        except BadInput as e:
            app.report(f"cannot start the protocol: {e}")
            return False
        lock = p.lock()
        if lock is not None and lock.note:      # taken over from a process that is gone
            app.say(lock.note, "stderr")
        setup.var_participant.set(p.participant)
        done, total = p.progress()
        self.breaks = []
        if done == total:
            self.outcome = "complete"
            text = (f"sub-{p.participant}: the protocol is complete already (all {total} files in "
                    f"{p.sub_dir} read back): nothing to run")
            self.label.configure(text=text)
            app.set_status(text)
            p.close()          # its study-folder lock: nothing will be written
            return False
        self.protocol = p
        self.outcome = None
        labels = list(dict.fromkeys(s.label for s in p.steps))
        fam = [s.label for s in p.steps if s.familiarisation and s.index == 1]
        rest = [x for x in labels if x not in fam]
        self.plan.configure(text=(f"{fam[0]}, then " if fam else "") + ", ".join(rest))
        note = (f"resumed: {done} of {total} steps done already, their files kept" if done
                else f"{total} steps")
        app.refresh_controls()
        return self.start_step(note)

    def start_step(self, note=""):
        """Run the protocol's next step (the first one without a valid file)."""
        app, p = self.app, self.protocol
        step = p.next_step()
        if step is None:
            self._complete()
            return False
        try:
            moved = p.prepare(step)
        except OSError as e:
            app.report(f"protocol: cannot free the name {step.path.name}: {e}")
            self._break("the step could not start")
            return False
        self.setup.preselect(step)
        self.step = step
        self.phase = "trial"
        ok = app.begin_trial(overrides={"task": step.task, "participant": p.participant,
                                        "run": step.run, "out": str(p.sub_dir),
                                        "seed": step.seed, "duration_s": None},
                             extra={"protocol": p.metadata(step)})
        if not ok:
            self.step = None
            if not app.closed and self.protocol is not None:
                self._break("the step could not start")
            return False
        done, total = p.progress()
        notes = [n for n in [note, *moved] if n]
        loop = app.loop
        if loop.config.run != step.run:       # prepare() freed the name: not expected
            notes.append(f"the trial took run {loop.config.run}, not {step.run}")
        self.label.configure(text=f"sub-{p.participant}: step {step.index} of {total} "
                                  f"running, {step.describe()} ({done} done)"
                                  + (f". {'; '.join(notes)}." if notes else "."))
        app.set_status(f"protocol step {step.index} of {total}: {step.describe()}"
                       + (f" ({'; '.join(notes)})" if notes else "")
                       + f"; input {loop.source.name}, audio {loop.config.audio}; "
                         f"Esc = protective stop")
        return True

    def step_text(self):
        """What the header's title adds while a step runs."""
        if self.step is None or self.protocol is None:
            return ""
        return f"   (protocol step {self.step.index} of {len(self.protocol)})"

    def trial_over(self, loop):
        """A protocol step's trial is saved: a break before the next step, or after a
        protective stop the question whether to repeat the step."""
        step, self.step = self.step, None
        if self.protocol is None:
            return
        saved = self.app.saved_path
        if saved is None:            # the save failed (the operator was told): still to do
            self._break("the trial is NOT SAVED yet: Start saves it first")
            return
        if loop.stopped:
            if self.app.autostart:   # no dialogs: the protocol ends here, the file is kept
                self.abandon(f"protective stop in step {step.index}, {step.describe()}; "
                             f"its file is kept: {saved.name}")
                return
            self.phase = "question"
            self._after = self.app.root.after(20, lambda: self._ask_after_stop(step, saved))
            return
        self._break()

    def _ask_after_stop(self, step, saved):
        self._after = None
        app = self.app
        if app.closed or self.protocol is None:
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
            icon="warning", parent=app.root)
        if app.closed or self.protocol is None:
            return
        self.phase = None
        if answer is None:
            self.abandon(f"after a protective stop in step {step.index}")
            return
        note = "the stopped trial counts as this step"
        if answer:
            try:
                moved = set_aside(saved, "stopped")
            except OSError as e:
                app.report(f"protocol: cannot set {saved.name} aside to repeat the step: {e}")
                moved = None
            if moved is not None:
                app.ctl.file_moved(moved)
                note = f"the stopped trial is kept as {moved.name}; the step runs again"
        self._break(note)

    def _break(self, note=""):
        """Between two steps: say what comes next and wait for Start."""
        app, p = self.app, self.protocol
        step = p.next_step()
        if step is None:
            self._complete()
            return
        done, total = p.progress()
        self.phase = "break"
        self.setup.preselect(step)
        self.breaks.append((done, step))
        app.header.pin(f"Break. Next: {step.describe()}",
                       f"Press Start when the participant is ready.   Steps done: {done} of {total}.")
        saved = f"saved {app.saved_path.name}; " if app.saved_path is not None else ""
        app.set_status(f"{saved}{note + '; ' if note else ''}Break. Next: {step.describe()} "
                       f"\N{EM DASH} press Start when the participant is ready "
                       f"({done} of {total} steps done)")
        self.label.configure(text=f"sub-{p.participant}: {done} of {total} steps done. "
                                  f"Next: {step.describe()}.")
        app.participant.set_message("Break: time for a rest",
                                    f"{done} of {total} done. We go on when you are ready.")
        app.refresh_controls()

    def _ended(self, outcome):
        """The protocol is over (``outcome``): its study-folder lock goes with it."""
        p = self.protocol
        p.close()
        self.protocol = None
        self.phase = None
        self.outcome = outcome
        self.setup.var_run.set("auto")
        return p

    def _complete(self):
        app = self.app
        total = len(self.protocol)
        p = self._ended("complete")
        app.header.pin(f"Protocol complete: sub-{p.participant}, all {total} steps",
                       f"files in {p.sub_dir};  bullet-therapy analyze {p.out_dir} reads them")
        saved = f"saved {app.saved_path.name}; " if app.saved_path is not None else ""
        app.set_status(f"{saved}protocol complete: {total} of {total} steps, files in {p.sub_dir}")
        self.label.configure(text=f"sub-{p.participant}: complete, {total} of {total} steps.")
        app.participant.set_message("All done. Thank you!", "The session is over.")
        app.refresh_controls()

    def cancel_question(self):
        """The question after a protective stop will not be asked (the protocol or the
        window is going)."""
        if self._after is not None:
            try:
                self.app.root.after_cancel(self._after)
            except tk.TclError:
                pass
            self._after = None

    def abandon(self, why):
        """Leave the protocol now, saying ``why``; the files are kept."""
        app = self.app
        if self.protocol is None:
            return
        self.cancel_question()
        done, total = self.protocol.progress()
        self.step = None
        p = self._ended(f"stopped: {why}")
        app.header.pin(f"Protocol stopped: sub-{p.participant}, {done} of {total} steps done",
                       "The files are kept; Start protocol again resumes at the first missing step.")
        app.set_status(f"protocol stopped ({why}): {done} of {total} steps done, files kept in "
                       f"{p.sub_dir}; Start protocol resumes it")
        self.label.configure(text=f"sub-{p.participant}: stopped, {done} of {total} steps "
                                  "done (files kept).")
        if app.loop is None or not app.loop.stopped:
            app.participant.set_message("Thank you!", "The session is over for now.")
        app.refresh_controls()

    def stop(self):
        """Leave the protocol; every file is kept (Start protocol again resumes it). A step
        that is running is ended and saved first, as End trial would."""
        if self.protocol is None:
            return
        if self.app.state in ("running", "paused"):
            self.step = None      # saved by end_trial; no break follows
            self.app.end_trial("operator (protocol stopped)")
        self.abandon("by the operator")
