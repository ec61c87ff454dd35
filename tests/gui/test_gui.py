"""The operator's and the participant's windows, in a real X server (Xvfb) with real Tk.

The tests start their own Xvfb on a free display number (skipped, with the reason, where Xvfb
is not installed: ``apt-get install xvfb xdotool imagemagick``), run trials with the simulated
participant, the on-screen slider and the keyboard, and drive the windows with generated events
(``event_generate``) and real X key events (``xdotool``). Screenshots of both windows land in
``screenshots/`` (git-ignored) for a person to look at.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import spawn
from gui_helpers import press_button, shot

ROOT = Path(__file__).resolve().parents[2]
from conftest import SHOTS  # noqa: E402

pytestmark = [pytest.mark.sim, pytest.mark.gui, pytest.mark.filterwarnings("ignore::DeprecationWarning")]


# ----------------------------------------------------------------------------- fixtures

def _app(tmp_path, *argv, say=None):
    import tkinter as tk

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", "--out", str(tmp_path / "runs"), *argv])
    return OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"), autostart=args.autostart,
                       say=say)






def _key(widget, sequence):
    widget.focus_force()
    widget.update()
    widget.event_generate(sequence)


def _events(path):
    from bullet_therapy.storage.session_file import read_session

    s = read_session(path)
    return s, [e["kind"] for e in s.events]


# ----------------------------------------------------------------------------- tests

def test_autostart_sim_map_grows_then_escape_stops_and_ctrl_q_saves(xdisplay, tmp_path, near_task, capsys):
    heard = []
    app = _app(tmp_path, "--task", near_task, "--input", "sim", "--autostart", "--audio", "none",
               say=lambda text, stream: heard.append((stream, text)))
    try:
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        loop = app.loop
        app.pump(0.5)
        before = app.maps.map_view.image_array().copy()
        assert before.shape[0] > 100 and before.shape[1] > 100
        # the simulated participant hears the beeps speed up and presses: the map grows
        assert app.pump(8, until=lambda: float(loop.map.values.max()) > 0.15)
        app.pump(0.3)
        after = app.maps.map_view.image_array()
        assert before.shape == after.shape
        changed = np.any(before != after, axis=2).mean()
        assert changed > 0.002, f"only {changed:.2%} of the map's pixels changed"
        assert app.maps.map_view.image_puts >= 2
        # the reference map beside it shows the task's cloud, the participant window never a map
        assert app.maps.ref_view.image_array().max() > 200
        def widgets(w):
            yield w
            for c in w.winfo_children():
                yield from widgets(c)
        from bullet_therapy.gui.map_view import MapView
        assert not any(isinstance(w, MapView) for w in widgets(app.participant))
        assert sum(isinstance(w, MapView) for w in widgets(app.root)) == 2
        # real time: the session clock keeps up with the wall clock
        st = app.driver.stats.summary()
        assert st["lateness_p99_s"] < 0.020, st
        assert abs(st["drift_s"]) < 0.010, st
        assert 0.9 < app.driver.realtime_factor() < 1.1
        assert app.frames.rate() >= 30
        # views: maximum over AR, then the cross-section (AR x SE axes)
        for mode in ("max", "section", "layer"):
            app.maps.var_view.set(mode)
            app.maps.view_changed()
            app.pump(0.15)
            assert app.maps.map_view.x_axis.index == (0 if mode == "section" else 1)
        shot(app, "sim_running")

        # Escape in the operator window: protective stop, robot compliant, data saved
        _key(app.root, "<Escape>")
        assert loop.stopped and loop.world.mode == "compliant"
        kinds = [e["kind"] for e in loop.events]
        assert kinds.count("protective_stop") == 1
        assert app.state == "ended" and app.saved_path is not None
        app.pump(0.5)            # the physics goes on (compliant), nothing is logged any more
        n = loop.k
        app.pump(0.3)
        assert loop.k == n
        shot(app, "sim_stopped")
        saved = app.saved_path
        s, kinds = _events(saved)
        assert "protective_stop" in kinds
        assert s.n_samples > 100 and float(np.nanmax(s.intensity)) > 0.15
        assert np.array_equal(s.map, loop.map.values)

        _key(app.root, "<Control-q>")
        assert app.closed and app.exit_status == 0
        assert sorted((tmp_path / "runs").glob("*.npz")) == [saved]
        assert not list((tmp_path / "runs").glob("*.journal"))     # replaced by the file
        # the saved file's summary line went to the command's say, once; the window printed nothing
        assert heard == app.said and [stream for stream, _ in heard] == ["stdout"]
        assert heard[0][1].startswith(f"{saved}  duration ") and " map_score " in heard[0][1]
        assert str(saved) not in capsys.readouterr().out
    finally:
        if not app.closed:
            app._destroy()


def test_slider_start_button_pause_and_participant_escape(xdisplay, tmp_path, near_task):
    app = _app(tmp_path, "--task", near_task, "--input", "slider", "--audio", "none",
               "--participant", "P7")
    try:
        assert app.state == "idle"
        press_button(app, app.header.btn_start)            # Start, clicked
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        loop = app.loop
        assert loop.source.name == "slider"
        slider = app.participant.slider
        app.pump(0.3)
        assert slider.winfo_ismapped()
        x = slider.winfo_width() // 2
        slider.event_generate("<ButtonPress-1>", x=x, y=int(slider.y_of(0.5)))
        slider.event_generate("<B1-Motion>", x=x, y=int(slider.y_of(0.7)))
        t_in = time.perf_counter()
        assert app.pump(1.0, until=lambda: app.participant.bar.drawn_value is not None
                        and abs(app.participant.bar.drawn_value - 0.7) < 0.02)
        latency = app.participant.bar.drawn_at - t_in
        assert latency < 0.05, f"input reached the screen after {1000 * latency:.0f} ms"
        assert abs(loop.last["intensity"] - 0.7) < 0.02
        assert abs(app.strip.op_bar.drawn_value - 0.7) < 0.02
        app.pump(0.5)
        shot(app, "slider_pressed")
        slider.event_generate("<ButtonRelease-1>", x=x, y=int(slider.y_of(0.7)))
        assert app.pump(0.5, until=lambda: loop.last["intensity"] == 0.0)    # spring return

        # Pause holds the arm and stops the session clock; Resume goes on
        press_button(app, app.header.btn_pause)
        assert app.state == "paused" and loop.paused and loop.world.mode == "hold"
        k = loop.k
        app.pump(0.5)
        assert loop.k == k
        press_button(app, app.header.btn_pause)
        assert app.state == "running" and not loop.paused
        assert app.pump(1.0, until=lambda: loop.k > k + 20)

        # Escape in the PARTICIPANT window is the protective stop too
        _key(app.participant, "<Escape>")
        assert loop.stopped and loop.world.mode == "compliant"
        saved = app.saved_path
        assert saved is not None and saved.name.startswith("sub-P7_task-near_run-")
        _key(app.participant, "<Control-q>")
        assert app.closed and app.exit_status == 0
        s, kinds = _events(saved)
        assert kinds.count("protective_stop") == 1 and "pause" in kinds and "resume" in kinds
        assert 0.65 < float(np.nanmax(s.intensity)) < 0.75
        assert s.metadata["input"] == "slider"
    finally:
        if not app.closed:
            app._destroy()


def test_ctrl_q_mid_trial_saves_the_running_trial(xdisplay, tmp_path, near_task):
    app = _app(tmp_path, "--task", near_task, "--input", "sim", "--autostart", "--audio", "none")
    try:
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        app.pump(1.0)
        loop = app.loop
        _key(app.root, "<Control-q>")                  # quit while running: saved, not lost
        assert app.closed and app.exit_status == 0
        files = sorted((tmp_path / "runs").glob("*.npz"))
        assert len(files) == 1
        s, kinds = _events(files[0])
        # ended by the operator's quit, not stopped, and not the path running out
        assert "protective_stop" not in kinds and kinds.count("trial_ended") == 1, kinds
        assert loop.ended == "trial_ended" and s.metadata["ended_by"] == "operator_end"
        assert s.n_samples == loop.k
    finally:
        if not app.closed:
            app._destroy()


def _gui_process(tmp_path, *argv):
    return spawn("gui", *argv, cwd=str(tmp_path), env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _xdotool(*args, timeout=20):
    return subprocess.run(["xdotool", *args], capture_output=True, text=True, timeout=timeout)


def _window(name, proc, timeout=20.0):
    end = time.time() + timeout
    while time.time() < end and proc.poll() is None:
        out = _xdotool("search", "--name", name).stdout.split()
        if out:
            return out[0]
        time.sleep(0.2)
    return None


@pytest.mark.cli
def test_keyboard_real_x_keys_into_the_window(xdisplay, tmp_path, near_task):
    """xdotool sends real X key events: hold 7 (70 %), then Escape, then Ctrl+Q."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed")
    out = tmp_path / "runs"
    proc = _gui_process(tmp_path, "--task", near_task, "--input", "keyboard", "--autostart",
                        "--audio", "none", "--out", str(out))
    try:
        wid = _window("bullet_therapy - operator", proc)
        pid_ = _window("bullet_therapy - participant", proc)
        assert wid and pid_, proc.stderr.read() if proc.poll() is not None else "no window"
        time.sleep(3.0)                                 # the trial starts (settling the robot)
        _xdotool("windowfocus", wid)
        _xdotool("keydown", "--window", wid, "7")
        time.sleep(1.0)
        if shutil.which("import"):
            _xdotool("windowraise", pid_)
            time.sleep(0.3)
            subprocess.run(["import", "-window", pid_, str(SHOTS / "keyboard_participant.png")],
                           capture_output=True, timeout=20)
            _xdotool("windowraise", wid)
            time.sleep(0.3)
            subprocess.run(["import", "-window", wid, str(SHOTS / "keyboard_operator.png")],
                           capture_output=True, timeout=20)
        _xdotool("keyup", "--window", wid, "7")
        time.sleep(0.3)
        _xdotool("key", "--window", wid, "Escape")
        time.sleep(0.5)
        _xdotool("key", "--window", wid, "ctrl+q")
        rc = proc.wait(30)
        stdout, stderr = proc.communicate()
        assert rc == 0, stderr
        files = sorted(out.glob("*.npz"))
        assert len(files) == 1 and str(files[0]) in stdout
        s, kinds = _events(files[0])
        assert "protective_stop" in kinds
        assert s.metadata["input"] == "keyboard"
        assert 0.65 < float(np.nanmax(s.intensity)) < 0.75
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.cli
def test_cli_gui_autostart_starts_a_demo_trial(xdisplay, tmp_path):
    """`bullet-therapy gui --task A --input sim --autostart --out DIR` starts at once."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed")
    out = tmp_path / "runs"
    proc = _gui_process(tmp_path, "--task", "A", "--input", "sim", "--autostart", "--audio", "none",
                        "--out", str(out))
    try:
        wid = _window("bullet_therapy - operator", proc, timeout=15)
        if wid is None:
            stdout, stderr = proc.communicate(timeout=120)
            raise AssertionError(f"no window: {stderr}")
        # the trial has begun once its journal exists (settling the robot can take a while on
        # a loaded machine); then let it run for a while on the wall clock
        journal, end = out / "sub-01_task-A_run-1.journal", time.time() + 60
        while not journal.exists() and time.time() < end and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(2.0)
        _xdotool("key", "--window", wid, "ctrl+q")
        rc = proc.wait(30)
        stdout, stderr = proc.communicate()
        assert rc == 0, stderr
        files = sorted(out.glob("sub-01_task-A_run-*.npz"))
        assert len(files) == 1
        s, _ = _events(files[0])
        assert s.n_samples > 100
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.parametrize("what", ["task", "port"])
@pytest.mark.cli
def test_bad_input_with_autostart_exits_2_without_a_dialog(xdisplay, tmp_path, what):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x"}')
    argv = (["--task", str(bad)] if what == "task" else ["--input", "serial:/dev/no-such-board"])
    proc = _gui_process(tmp_path, *argv, "--autostart", "--out", str(tmp_path / "runs"))
    rc = proc.wait(60)
    _, stderr = proc.communicate()
    assert rc == 2, stderr
    assert ("bad.json" if what == "task" else "no-such-board") in stderr
    assert "Traceback" not in stderr


def test_map_image_is_the_map_view():
    """Without a display: the image pipeline (LUT, interpolation) is exact at the grid nodes."""
    from bullet_therapy.discomfort_map import DiscomfortMap
    from bullet_therapy.gui.map_view import LUT, GridImage, View

    m = DiscomfortMap()
    m.update([0.0, 40.0, 88.0], 1.0)
    values, pe, se = View("layer", 0.0).slice(m)
    g = GridImage(pe, se, (-20, 160), (0, 144), 180, 144)    # one pixel a degree
    rgb = g.rgb(values)
    # the pixel whose centre is nearest (PE 40, SE 88) is the cloud's peak colour
    assert tuple(rgb[144 - 88 - 1, 40 + 20]) in {tuple(LUT[v]) for v in range(240, 256)}
    assert tuple(rgb[0, 0]) == tuple(LUT[0])


def test_the_gui_offers_to_recover_trials_cut_short(xdisplay, tmp_path, near_task, monkeypatch):
    """A journal left by a killed trial: the GUI asks on start and assembles it."""
    from tkinter import messagebox

    from bullet_therapy.storage.session_file import read_session
    from bullet_therapy.trials.trial import Trial, TrialSpec

    out = tmp_path / "runs"
    trial = Trial.open(TrialSpec(task=near_task, out=str(out), audio="none"))
    trial.begin()
    trial.loop.advance(250)
    trial.loop.recorder.flush(trial.loop)   # what a killed process leaves: a journal, no file
    trial.loop.world.close()
    journal = out / "sub-01_task-near_run-1.journal"
    assert journal.exists()
    asked = []
    monkeypatch.setattr(messagebox, "askyesno", lambda *a, **k: asked.append(a) or True)
    app = _app(tmp_path, "--task", near_task, "--input", "sim", "--audio", "none")
    try:
        app.pump(1.0, until=lambda: not journal.exists())
    finally:
        app.quit()
    assert asked and "cut short" in asked[0][1]
    s = read_session(out / "sub-01_task-near_run-1.npz")
    assert s.metadata["recovered"] is True and s.n_samples == 251


def test_replay_grows_the_map_back_to_the_files_map(xdisplay, tmp_path, near_task):
    """`replay` plays a trial back: mid-way the map is part-drawn, at the end it is the file's."""
    import numpy as np

    from bullet_therapy.commands.app import run_trial
    from bullet_therapy.gui.replay_window import ReplayWindow
    from bullet_therapy.storage.session_file import read_session
    from bullet_therapy.trials.trial import TrialSpec

    out = tmp_path / "runs"
    assert run_trial(TrialSpec(task=near_task, out=str(out), audio="none")) == 0
    path = out / "sub-01_task-near_run-1.npz"
    s = read_session(path)
    w = ReplayWindow(path, speed=10.0)
    end = time.perf_counter() + 30
    half = None
    while not w.closed and time.perf_counter() < end and not w.replay.done:
        w.root.update()
        if half is None and w.replay.k > len(s.t) // 2:
            half = w.replay.map.values.copy()
        time.sleep(0.005)
    assert w.replay.done
    w.root.update()
    np.testing.assert_allclose(w.replay.map.values, s.map, atol=1e-12)
    assert half is not None and half.max() < s.map.max() + 1e-12 and np.any(half < s.map - 1e-6)
    w.quit()


def test_the_3d_view_drawn_by_egl_says_so_in_the_timing_panel(xdisplay, tmp_path, near_task):
    """``gui --renderer egl``: the operator's 3-D view is PyBullet's OpenGL renderer in an EGL
    context (no PyBullet window), the robot is drawn in it, and the timing panel names it."""
    app = _app(tmp_path, "--task", near_task, "--input", "sim", "--autostart", "--audio", "none",
               "--renderer", "egl")
    try:
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        assert app.loop.world.renderer.startswith("OpenGL (EGL, ")
        app.pump(1.0)
        assert app.live.panel_timing.get("3-D view").startswith("OpenGL (EGL, ")
        photo = app.live.camera_photo
        data = app.root.tk.call(photo.name, "data", "-format", "ppm")
        data = data.encode("latin-1") if isinstance(data, str) else data
        img = np.frombuffer(data.split(b"\n", 3)[3], np.uint8)[: photo.width() * photo.height() * 3]
        img = img.reshape(photo.height(), photo.width(), 3).astype(int)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        assert ((r > 90) & (r > 1.4 * g) & (r > 2 * b)).sum() > 500    # the robot's orange
        app.quit()
    finally:
        if not app.closed:
            app._destroy()


def test_a_simulated_patient_in_the_gui_with_the_shoulder_calibrated_first(xdisplay, tmp_path, near_task):
    """``gui --patient FILE --calibrate-shoulder``: the set-up's check button is on, the robot
    fits the GH centre before the trial (the person's is 15 mm superior), the patient presses
    what they feel, and Ctrl+Q saves it all."""
    pfile = tmp_path / "p.json"
    pfile.write_text(json.dumps({"name": "pg", "discomfort_clouds": [
        {"center_deg": [0, 48, 90], "intensity": 0.9, "sigma_deg": [15, 8, 8]}],
        "response": {"delay_s": 0.5, "gain": 0.8}}))
    app = _app(tmp_path, "--task", near_task, "--patient", str(pfile), "--gh-offset-mm", "0,15,0",
               "--calibrate-shoulder", "--autostart")
    try:
        assert app.setup.var_calibrate.get()
        assert app.pump(20, until=lambda: app.state == "running"), app.last_error
        world = app.loop.world
        assert world.gh_calibration is not None
        assert np.linalg.norm(np.subtract(world.gh_center_m, world._gh_true)) < 0.003
        assert app.pump(8, until=lambda: float(app.loop.map.values.max()) > 0.1)
        _key(app.root, "<Control-q>")
        assert app.closed and app.exit_status == 0
        s, kinds = _events(app.saved_path)
        assert s.metadata["patient"]["name"] == "pg" and s.metadata["gh_calibration"]["residual_mm"] < 2
        assert np.allclose(s.metadata["gh_offset_mm"], [0, 15, 0])
        assert np.nanmax(s.felt_intensity) > 0.3 and len(s.beep_onsets) == 0
    finally:
        if not app.closed:
            app._destroy()
