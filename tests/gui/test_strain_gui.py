"""``--strain-map`` in the operator window and in ``replay`` (Xvfb), synthetic strain files."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from gui_helpers import shot

from bullet_therapy.storage.strain_map import THEIR_SHAPE

pytestmark = [pytest.mark.sim, pytest.mark.gui, pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def _spike(tmp_path):
    """A spike at PE 40, SE 88 deg, on both AR layers beside AR 0 (-2 and 2 deg)."""
    s = np.zeros(THEIR_SHAPE)
    s[22:24, 15, 22] = 3.0
    p = tmp_path / "spike.npy"
    np.save(p, s)
    return p


def _bright(img):
    """Pixels that are not the colour of level 0."""
    from bullet_therapy.gui.map_view import LUT

    return np.any(img != LUT[0], axis=2)


def test_operator_window_shows_the_strain_spike_and_the_combined_map(xdisplay, tmp_path):
    import tkinter as tk

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", "--out", str(tmp_path / "runs"), "--task", "free",
                                      "--strain-map", str(_spike(tmp_path))])
    app = OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"))
    try:
        app.pump(0.5)
        app.maps.show_second("strain")
        app.pump(0.3)
        img = app.maps.ref_view.image_array()
        assert app.maps.ref_view._title == "strain map (normalised)"
        lit = _bright(img)
        assert 0 < lit.mean() < 0.2, lit.mean()       # the spike, not a blank or full plot
        # the brightest pixel is near PE 40, SE 88 (the plot spans PE -20..160, SE 0..144)
        h, w = lit.shape
        y, x = np.unravel_index(np.argmax(img.astype(int).sum(axis=2)), (h, w))
        assert abs(-20 + (x + 0.5) * 180 / w - 40) < 6 and abs(144 - (y + 0.5) * 144 / h - 88) < 6
        app.maps.show_second("combined")
        app.pump(0.2)
        assert np.array_equal(_bright(app.maps.ref_view.image_array()), lit)   # no trial yet: the strain
        shot(app, "strain_map")
        app.maps.show_second("reference")
        app.pump(0.2)
        assert not _bright(app.maps.ref_view.image_array()).any()              # free mode: no reference
    finally:
        app.quit()


def test_replay_accepts_a_strain_map_and_shows_it(xdisplay, tmp_path):
    from bullet_therapy.commands.app import run_trial
    from bullet_therapy.commands.cli import main
    from bullet_therapy.gui.replay_window import ReplayWindow
    from bullet_therapy.trials.trial import TrialSpec

    task = tmp_path / "short.json"
    task.write_text(json.dumps({
        "name": "short", "description": "test task", "start_deg": [0, 40, 90],
        "waypoints_deg": [[0, 40, 90], [0, 50, 90]], "speed_deg_s": 5.0,
        "clouds": [{"center_deg": [0, 44, 90], "intensity": 0.9}]}))
    out = tmp_path / "runs"
    assert run_trial(TrialSpec(task=str(task), out=str(out), audio="none")) == 0
    path = out / "sub-01_task-short_run-1.npz"
    spike = _spike(tmp_path)
    assert main(["replay", str(path), "--strain-map", str(spike), "--speed", "50",
                 "--close-at-end"]) == 0
    w = ReplayWindow(path, speed=50.0, strain_map=spike)
    try:
        w.show_second("strain")
        end = time.perf_counter() + 10
        while not w.closed and time.perf_counter() < end and not w.replay.done:
            w.root.update()
            time.sleep(0.005)
        w.root.update()
        lit = _bright(w.ref_view.image_array())
        assert 0 < lit.mean() < 0.2
        w.show_second("combined")
        w.root.update()
        w._tick()
        assert _bright(w.ref_view.image_array()).mean() > lit.mean()      # the drawn map joins in
    finally:
        w.quit()


def test_a_running_trial_draws_the_combined_map(xdisplay, tmp_path):
    import tkinter as tk

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", "--out", str(tmp_path / "runs"), "--task", "A", "--audio", "none",
                                      "--autostart", "--strain-map", str(_spike(tmp_path))])
    app = OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"), autostart=True)
    try:
        assert app.pump(10, until=lambda: app.state == "running"), app.last_error
        app.maps.show_second("combined")
        app.pump(1.0)
        assert app.last_error is None
        shown = app.maps.strain._shown.values            # the map grows between frames: bounds only
        strain = np.nan_to_num(app.maps.strain.on(4.0).values, nan=0.0)
        assert np.all(shown >= strain) and shown[23, 15, 22] == 1.0
        assert np.all(shown <= np.maximum(strain, app.loop.map.values) + 1e-12)
        assert _bright(app.maps.ref_view.image_array()).any()
    finally:
        app.quit()
