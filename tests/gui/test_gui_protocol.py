"""The study protocol in the operator window (issue 6): familiarisation, then each task K times,
a BREAK after every trial that waits for Start, the headless study's file names, resuming.

Real Tk in a private Xvfb (skipped, with the reason, where Xvfb is not installed), the simulated
participant, and short task files so that a whole protocol takes seconds. A screenshot of the
break state lands in ``screenshots/`` (git-ignored) for a person to look at.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from gui_helpers import press_button, shot

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.sim, pytest.mark.gui, pytest.mark.filterwarnings("ignore::DeprecationWarning")]


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture
def short_tasks(tmp_path):
    """A 3 s familiarisation (label ``fam``) and two 2 s tasks through a cloud: the files
    the protocol is given instead of fam, A, B, C."""
    d = tmp_path / "tasks"
    d.mkdir()
    fam = d / "fam.json"
    fam.write_text(json.dumps({
        "name": "fam", "description": "test familiarisation: 1 s exploring, two 1 s levels",
        "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90]], "speed_deg_s": 5.0, "clouds": [],
        "familiarisation": {"explore_s": 1.0, "level_s": 1.0, "levels": [0.5, 0.0]}}))
    up = d / "up.json"
    up.write_text(json.dumps({
        "name": "up", "description": "test task: PE 40 -> 52 at SE 90 through a cloud",
        "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, 52, 90]], "speed_deg_s": 6.0,
        "clouds": [{"center_deg": [0, 48, 90], "intensity": 0.9}]}))
    down = d / "down.json"
    down.write_text(json.dumps({
        "name": "down", "description": "test task: SE 90 -> 78 at PE 40 through a cloud",
        "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, 40, 78]], "speed_deg_s": 6.0,
        "clouds": [{"center_deg": [0, 40, 84], "intensity": 0.7}]}))
    return str(fam), str(up), str(down)


def _app(tmp_path, *argv):
    import tkinter as tk

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", "--out", str(tmp_path / "runs"), "--input", "sim",
                                      "--audio", "none", *argv])
    return OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"), autostart=args.autostart)






def _wait_for_break(app, timeout=20.0):
    """Pump until the protocol's step is over: a break, or the protocol's end."""
    study = app.protocol_panel
    assert app.pump(timeout, until=lambda: study.phase == "break" or study.protocol is None), \
        (app.state, study.phase, app.last_error)
    app.pump(0.05)


def _check_break(app, step, done, total):
    """The break state on both windows: what is next, how far, Start waits."""
    assert app.protocol_panel.phase == "break" and app.state == "ended" and app.saved_path is not None
    assert app.header.state_badge.cget("text") == "BREAK"
    what = step.describe()
    assert app.header.title.cget("text") == f"Break. Next: {what}"
    assert f"Steps done: {done} of {total}" in app.header.sub.cget("text")
    status = app.status.cget("text")
    assert f"Break. Next: {what} \N{EM DASH} press Start when the participant is ready" in status
    assert f"({done} of {total} steps done)" in status
    assert app.participant.message.cget("text").startswith("Break")
    assert f"{done} of {total} done" in app.participant.detail.cget("text")
    # the next task and run are pre-selected in the set-up column, and fixed there
    assert app.setup.var_task.get() == "file" and app.setup.task_file == step.task
    assert app.setup.var_run.get() == str(step.run)
    assert str(app.header.btn_start.cget("state")) == "normal"
    assert str(app.setup.w_task.cget("state")) == "disabled" and str(app.setup.w_run.cget("state")) == "disabled"
    app.pump(0.3)       # a break lasts: nothing starts by itself, the header stays
    assert app.protocol_panel.phase == "break" and app.header.title.cget("text") == f"Break. Next: {what}"


# ----------------------------------------------------------------------------- tests

def test_the_protocol_plan_is_the_headless_studys():
    """No display needed: the steps, file names and seeds of the default protocol are those of
    `bullet-therapy study` for participant 01."""
    from bullet_therapy.gui.protocol import DEFAULT_TASKS, Protocol
    from bullet_therapy.participant import trial_seed
    from bullet_therapy.study.plan import load_tasks, plan_study
    from bullet_therapy.study.spec import PlannedTrial

    p = Protocol("01", "/nowhere", DEFAULT_TASKS, repetitions=5, seed=7)
    plan = plan_study(1, 5, load_tasks("A,B,C"), 7)
    assert len(p) == len(plan) == 16
    assert all(isinstance(s, PlannedTrial) for s in p.steps + tuple(plan))     # one type of planned trial
    assert [s.path.relative_to("/nowhere").as_posix() for s in p.steps] == [t.rel_path for t in plan]
    assert [(s.label, s.run, s.seed) for s in p.steps] == [(t.label, t.run, t.seed) for t in plan]
    # written out: fam once, then each task 5 times, seeded by (study seed, participant 1, label, run)
    expected = [("fam", 1)] + [(label, run) for label in "ABC" for run in range(1, 6)]
    assert [(s.label, s.run) for s in p.steps] == expected
    assert [s.seed for s in p.steps] == [trial_seed(7, 1, label, run) for label, run in expected]
    assert p.steps[7].path == Path("/nowhere/sub-01/sub-01_task-B_run-2.npz") and p.steps[7].index == 8
    assert p.steps[0].describe() == "familiarisation (task fam)"
    assert p.steps[6].describe() == "task B, repetition 1 of 5"


def test_a_file_that_does_not_read_back_is_set_aside_and_redone(tmp_path, short_tasks):
    from bullet_therapy.gui.protocol import Protocol

    p = Protocol("P2", tmp_path, short_tasks, repetitions=2)
    first = p.steps[0]
    first.path.parent.mkdir(parents=True)
    first.path.write_bytes(b"not a session")
    first.path.with_suffix(".journal").write_bytes(b"left by a kill")
    assert p.next_step() == first and p.progress() == (0, 5)
    notes = p.prepare(first)
    assert len(notes) == 2 and not first.path.exists()
    assert (first.path.parent / f"{first.path.name}.broken").read_bytes() == b"not a session"
    assert (first.path.parent / "sub-P2_task-fam_run-1.journal.broken").exists()


def test_whole_protocol_with_breaks_then_resume_after_reopening(xdisplay, tmp_path, short_tasks,
                                                                monkeypatch):
    import bullet_therapy.gui.protocol_panel as protocol_panel
    from bullet_therapy.analysis.analyze import analyze
    from bullet_therapy.storage.session_file import read_session

    tasks = short_tasks
    out = tmp_path / "runs"
    sub = out / "sub-P1"
    expected = ["sub-P1_task-fam_run-1.npz", "sub-P1_task-up_run-1.npz", "sub-P1_task-up_run-2.npz",
                "sub-P1_task-down_run-1.npz", "sub-P1_task-down_run-2.npz"]

    app = _app(tmp_path)
    try:
        app.pump(0.3)
        assert app.protocol_panel.start(tasks=tasks, repetitions=2, participant="P1")
        p = app.protocol_panel.protocol
        assert [s.path.name for s in p.steps] == expected
        assert app.state == "running" and app.loop.task.label == "fam"
        assert str(app.protocol_panel.btn_stop.cget("state")) == "normal"
        assert str(app.setup.w_participant.cget("state")) == "disabled"
        for k in (1, 2, 3):                               # fam, up 1, up 2: a break after each
            _wait_for_break(app)
            _check_break(app, p.steps[k], k, 5)
            assert sorted(f.name for f in sub.glob("*.npz")) == sorted(expected[:k])
            if k == 2:
                shot(app, "protocol_break")
            if k < 3:
                if k == 1:
                    press_button(app, app.header.btn_start)    # Start, clicked
                else:
                    app.header.btn_start.invoke()
                assert app.state == "running" and app.protocol_panel.phase == "trial"
                assert app.loop.task.label == p.steps[k].label and app.loop.config.run == p.steps[k].run
        assert [(d, s.index) for d, s in app.protocol_panel.breaks] == [(1, 2), (2, 3), (3, 4)]
        app.quit()                                        # the window closes during a break
    finally:
        if not app.closed:
            app._destroy()
    assert app.exit_status == 0

    # Re-opened: the three done steps are kept, the protocol goes on at down 1. This time
    # through the window's own controls (the button's task list made the short one).
    mtimes = {f.name: f.stat().st_mtime_ns for f in sub.glob("*.npz")}
    monkeypatch.setattr(protocol_panel, "DEFAULT_TASKS", tasks)
    app = _app(tmp_path)
    try:
        app.pump(0.3)
        app.setup.var_participant.set("P1")
        app.protocol_panel.var_repetitions.set("2")
        press_button(app, app.protocol_panel.btn_start)              # "Start protocol", clicked
        assert app.protocol_panel.protocol is not None and app.state == "running", app.last_error
        assert app.loop.task.label == "down" and app.loop.config.run == 1
        assert "resumed: 3 of 5 steps done already, their files kept" in app.status.cget("text")
        assert "resumed: 3 of 5" in app.protocol_panel.label.cget("text")
        _wait_for_break(app)
        _check_break(app, app.protocol_panel.protocol.steps[4], 4, 5)
        app.header.btn_start.invoke()
        _wait_for_break(app)
        assert app.protocol_panel.protocol is None and app.protocol_panel.outcome == "complete"
        assert app.header.state_badge.cget("text") == "COMPLETE"
        assert app.header.title.cget("text") == "Protocol complete: sub-P1, all 5 steps"
        assert app.participant.message.cget("text") == "All done. Thank you!"
        assert [(d, s.index) for d, s in app.protocol_panel.breaks] == [(4, 5)]
        # once complete, starting it again runs nothing
        assert not app.protocol_panel.start(tasks=tasks, repetitions=2, participant="P1")
        assert "complete already" in app.status.cget("text")
        app.quit()
    finally:
        if not app.closed:
            app._destroy()

    files = sorted(sub.iterdir())
    assert sorted(f.name for f in files) == sorted(expected)       # nothing else, no journals
    assert not list(out.glob("*.npz"))
    for name, t in mtimes.items():
        assert (sub / name).stat().st_mtime_ns == t                  # kept, not rewritten
    sessions = [read_session(sub / name) for name in expected]
    meta = [s.metadata for s in sessions]
    assert [(m["participant"], m["task"], m["run"]) for m in meta] == [
        ("P1", "fam", 1), ("P1", "up", 1), ("P1", "up", 2), ("P1", "down", 1), ("P1", "down", 2)]
    assert [m["protocol"]["step"] for m in meta] == [1, 2, 3, 4, 5]
    assert all(m["protocol"]["steps"] == 5 and m["protocol"]["study_repetitions"] == 2 for m in meta)
    started = [m["started_at"] for m in meta]
    assert started == sorted(started)                                # ISO 8601: the protocol's order
    written = [(sub / name).stat().st_mtime_ns for name in expected]
    assert written == sorted(written) and len(set(written)) == 5
    assert "familiarisation" in meta[0] and all(s.n_samples > 100 for s in sessions)
    assert len({m["seed"] for m in meta}) == 5                     # each repetition its own seed
    assert all(m["input"] == "sim" and m["side"] == "left" for m in meta)

    # `bullet-therapy analyze <out>` reads the GUI's study like a simulated one
    report = analyze(out, tmp_path / "report")
    assert report.n_valid == 5 and not report.skipped
    assert sorted((t.task, t.run) for t in report.trials) == [("down", 1), ("down", 2), ("up", 1), ("up", 2)]


def test_protective_stop_in_a_step_asks_to_repeat_it_or_go_on(xdisplay, tmp_path, short_tasks,
                                                             monkeypatch):
    from tkinter import messagebox

    from bullet_therapy.storage.session_file import read_session

    fam, up, _ = short_tasks
    sub = tmp_path / "runs" / "sub-P3"
    answers, asked = [True, False], []                    # repeat the first time, then go on
    monkeypatch.setattr(messagebox, "askyesnocancel",
                        lambda title, text, **k: asked.append(text) or answers.pop(0))
    app = _app(tmp_path)
    try:
        app.pump(0.3)
        assert app.protocol_panel.start(tasks=(fam, up), repetitions=1, participant="P3")
        assert app.pump(5, until=lambda: app.loop.k > 50)
        app.root.focus_force()
        app.root.update()
        app.root.event_generate("<Escape>")               # protective stop during fam
        assert app.loop.stopped and app.saved_path == sub / "sub-P3_task-fam_run-1.npz"
        _wait_for_break(app)
        assert len(asked) == 1 and "protective stop" in asked[0] and "repeat" in asked[0].lower()
        # repeat: the stopped trial's file is kept aside, the same step comes next
        stopped = sub / "sub-P3_task-fam_run-1.npz.stopped"
        assert stopped.exists() and not (sub / "sub-P3_task-fam_run-1.npz").exists()
        assert "protective_stop" in [e["kind"] for e in read_session(stopped).events]
        assert app.header.title.cget("text") == "Break. Next: familiarisation (task fam)"
        assert "kept as sub-P3_task-fam_run-1.npz.stopped" in app.status.cget("text")
        app.header.btn_start.invoke()
        _wait_for_break(app)                               # fam done in full this time
        assert app.header.title.cget("text") == "Break. Next: task up, repetition 1 of 1"
        app.header.btn_start.invoke()
        assert app.pump(5, until=lambda: app.loop.k > 50)
        app.protective_stop()                              # the STOP button, during up
        _wait_for_break(app)
        # go on: the stopped trial counts as the step; the protocol is complete
        assert len(asked) == 2 and app.protocol_panel.protocol is None and app.protocol_panel.outcome == "complete"
        s = read_session(sub / "sub-P3_task-up_run-1.npz")
        assert "protective_stop" in [e["kind"] for e in s.events]
        app.quit()
    finally:
        if not app.closed:
            app._destroy()
    assert sorted(f.name for f in sub.iterdir()) == [
        "sub-P3_task-fam_run-1.npz", "sub-P3_task-fam_run-1.npz.stopped", "sub-P3_task-up_run-1.npz"]


def test_with_autostart_a_protective_stop_ends_the_protocol_without_a_dialog(
        xdisplay, tmp_path, short_tasks, monkeypatch):
    from tkinter import messagebox

    def no_dialog(*a, **k):
        raise AssertionError("a dialog with --autostart")

    monkeypatch.setattr(messagebox, "askyesnocancel", no_dialog)
    fam, up, _ = short_tasks
    app = _app(tmp_path, "--autostart", "--task", up)
    try:
        assert app.protocol_panel.start(tasks=(fam, up), repetitions=3, participant="P4")
        assert app.pump(5, until=lambda: app.loop.k > 50)
        assert app.loop.task.label == "fam"               # --autostart's own trial did not start
        app.protective_stop()
        app.pump(0.2)
        assert app.protocol_panel.protocol is None and app.protocol_panel.outcome.startswith("stopped: protective stop")
        assert "Protocol stopped: sub-P4, 1 of 4 steps done" == app.header.title.cget("text")
        assert app.participant.message.cget("text") == "STOPPED"     # the robot let go: say so
        assert app.state == "ended" and str(app.protocol_panel.btn_start.cget("state")) == "normal"
        # Stop protocol keeps the files; re-opening resumes after them
        assert app.protocol_panel.start(tasks=(fam, up), repetitions=3, participant="P4")
        assert app.loop.task.label == "up" and app.loop.config.run == 1
        app.protocol_panel.stop()                                # during a step: it is ended and saved
        assert app.protocol_panel.protocol is None and app.protocol_panel.outcome == "stopped: by the operator"
        app.quit()
    finally:
        if not app.closed:
            app._destroy()
    assert sorted(f.name for f in (tmp_path / "runs" / "sub-P4").iterdir()) == [
        "sub-P4_task-fam_run-1.npz", "sub-P4_task-up_run-1.npz"]
    assert not list((tmp_path / "runs").glob("*.npz"))       # --autostart's task never ran


def _real_trial(task, out, participant, run, end):
    """A real trial of ``task`` (the simulated participant) ended at 0.3 s by ``end(trial)``."""
    from bullet_therapy.trials.trial import Trial, TrialSpec

    trial = Trial.open(TrialSpec(task=task, participant=participant, run=run, out=str(out), audio="none"))
    try:
        trial.begin()
        trial.run(lambda f: trial.loop.t > 0.3 and end(trial))
        return trial.save().path
    finally:
        trial.close()


def test_a_step_cut_short_by_a_signal_is_rerun_and_a_stopped_one_is_done(tmp_path, short_tasks):
    """No display needed: the protocol's rule is resume's (`trial_end.needs_rerun`)."""
    from bullet_therapy.gui.protocol import Protocol
    from bullet_therapy.storage.session_file import read_session
    from bullet_therapy.trial_end import ended_by

    fam, up, _ = short_tasks
    p = Protocol("P5", tmp_path, (fam, up), repetitions=2)
    first, second, third = p.steps
    cut = _real_trial(fam, p.sub_dir, "P5", 1, lambda t: t.interrupt("SIGTERM"))
    stopped = _real_trial(up, p.sub_dir, "P5", 1, lambda t: t.loop.protective_stop("test"))
    assert (cut, stopped) == (first.path, second.path)
    assert ended_by(read_session(cut).metadata) == "signal"
    # the stopped step counts as done (incomplete); the one a signal cut short does not
    assert not p.is_done(first) and p.is_done(second) and p.next_step() == first
    assert p.progress() == (1, 3)
    notes = p.prepare(first)
    assert len(notes) == 1 and "cut short" in notes[0] and not first.path.exists()
    assert (p.sub_dir / f"{first.path.name}.interrupted").exists()      # set aside, never deleted
    assert p.prepare(second) == [] and second.path.exists()            # a done step is left alone
    p.close()
