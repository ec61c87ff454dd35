"""Whole headless trials in the real PyBullet world, checked through their session files."""

import os
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.beeps import schedule_onsets
from bullet_therapy.devices.inputs.base import SimInput
from bullet_therapy.metrics import intensity_score, map_score
from bullet_therapy.trials.loop import TrialLoop
from bullet_therapy.trials.spec import TrialSpec, session_config
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.tasks import Task, load_task
from bullet_therapy.sim.world import TherapyWorld

from cli_helpers import cli

pytestmark = [pytest.mark.sim]

ROOT = Path(__file__).resolve().parents[2]


def dense_rebuild(alpha, intensity, axes, widths=(60.0, 25.0, 25.0)):
    """Eqs. 2-4 evaluated the slow way on every cell, sample by sample."""
    A, P, S = np.meshgrid(*axes, indexing="ij")
    out = np.zeros(A.shape)
    for a, i in zip(alpha, intensity):
        if not np.isfinite(i) or i == 0:
            continue
        sig = i * np.asarray(widths) / 4
        f = i * np.exp(-0.5 * (((A - a[0]) / sig[0]) ** 2 + ((P - a[1]) / sig[1]) ** 2
                               + ((S - a[2]) / sig[2]) ** 2))
        np.maximum(out, f, out=out)
    return out


@pytest.fixture(scope="module")
def trial_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    r = cli("trial", "--headless", "--task", "A", "--input", "sim", "--seed", "0", "--out", str(out), "--audio", "wav",
            timeout=600, cwd=ROOT, env={k: v for k, v in os.environ.items() if k != "DISPLAY"})
    return r, out


def test_headless_trial_prints_one_clean_line_and_writes_the_file(trial_a):
    r, out = trial_a
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1, r.stdout          # no PyBullet banner on stdout
    line = lines[0]
    path = out / "sub-01_task-A_run-1.npz"
    assert line.startswith(str(path))
    for word in ("duration", "intensity_score", "map_score", "real-time factor"):
        assert word in line
    assert "[" in r.stderr and "100%" in r.stderr       # the progress bar
    assert (out / "sub-01_task-A_run-1.wav").exists()


def test_trial_file_is_self_consistent(trial_a):
    _, out = trial_a
    s = read_session(out / "sub-01_task-A_run-1.npz")
    task = load_task("A")
    n = s.n_samples
    assert n == int(round(task.duration_s / 0.01)) + 1
    np.testing.assert_allclose(s.t, np.arange(n) * 0.01, atol=1e-9)
    # The map is the logged samples drawn with eqs. 2-4 (checked the slow, dense way).
    dense = dense_rebuild(s.alpha_hat_deg, s.intensity, (s.ar_deg, s.pe_deg, s.se_deg))
    assert np.max(np.abs(dense - s.map)) < 1e-3
    assert s.map.max() > 0.1                       # the participant did press
    # The reference intensity is the reference map at the *estimated* state.
    np.testing.assert_allclose(s.reference_intensity, task.reference_intensity(s.alpha_hat_deg), atol=1e-12)
    # The beeps follow the law on the logged reference.
    np.testing.assert_allclose(s.beep_onsets, schedule_onsets(s.t, s.reference_intensity), atol=1e-9)
    # The stored scores are the scores of the stored data.
    assert float(s.intensity_score) == pytest.approx(intensity_score(s.reference_intensity, s.intensity))
    assert float(s.map_score) == pytest.approx(map_score(s.map, s.reference_map, 0.01))
    assert 0 < float(s.intensity_score) < 0.5 and 0 < float(s.map_score) < 0.6
    # The robot followed the path, and the estimate is the truth within half a degree.
    assert np.sqrt(np.mean((s.alpha_hat_deg - s.alpha_true_deg) ** 2, axis=0)).max() < 0.5
    assert np.sqrt(np.mean((s.alpha_ref_deg[:, 1:] - s.alpha_true_deg[:, 1:]) ** 2, axis=0)).max() < 3.0
    np.testing.assert_allclose(s.alpha_ref_deg, task.alpha_ref(s.t), atol=1e-9)
    assert s.metadata["participant"] == "01" and s.metadata["task"] == "A" and s.metadata["run"] == 1
    # The path ran to its end: so the file says, and so its last reference shows.
    assert s.metadata["ended_by"] == "path_end" and s.metadata["completed"] is True
    np.testing.assert_allclose(s.alpha_ref_deg[-1], task.waypoints_deg[-1], atol=1e-6)
    assert s.metadata["strain_map"] is None            # none was given


def test_second_run_never_overwrites(trial_a, tmp_path):
    _, out = trial_a
    short = tmp_path / "short.json"
    short.write_text('{"name": "A", "start_deg": [0,0,90], "waypoints_deg": [[0,5,90]], '
                     '"speed_deg_s": 5, "clouds": [{"center_deg": [0,3,90], "intensity": 0.5}]}')
    r = cli("trial", "--headless", "--task", str(short), "--out", str(out), "--audio", "none", timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert (out / "sub-01_task-A_run-2.npz").exists() and (out / "sub-01_task-A_run-1.npz").exists()


def test_free_mode_compliant_trial_has_nan_reference(tmp_path):
    task = load_task("free")
    world = TherapyWorld(side="left")
    try:
        loop = TrialLoop(task, world, SimInput(seed=1), session_config(TrialSpec(duration_s=8.0), task, None))
        loop.begin()
        loop.advance(loop.n_total)
    finally:
        world.close()
    arrays, meta = loop.result()
    assert np.all(np.isnan(arrays["reference_intensity"]))
    assert np.all(arrays["reference_map"] == 0)
    assert np.isnan(arrays["intensity_score"]) and np.isnan(arrays["map_score"])
    assert len(arrays["beep_onsets"]) == 6        # 0, 1.6, ..., 8.0: silence is a 1.6 s cycle
    # The person moved their own arm; the robot, compliant, only estimated it.
    err = arrays["alpha_hat_deg"] - arrays["alpha_true_deg"]
    assert np.sqrt(np.mean(err ** 2, axis=0)).max() < 0.5
    assert np.ptp(arrays["alpha_true_deg"][:, 1]) > 20
    # free mode's "path" is its duration: run out, it is complete
    assert arrays["t"][-1] == pytest.approx(8.0)
    assert meta["ended_by"] == "path_end" and meta["completed"] is True


def test_unreachable_task_is_refused_before_anything_moves(tmp_path):
    far = Task("far", [0, 0, 90], [[0, 150, 20]], 5.0)
    world = TherapyWorld(side="left")
    try:
        loop = TrialLoop(far, world, SimInput(), session_config(TrialSpec(), far, None))
        with pytest.raises(ValueError, match="reach"):
            loop.begin()
        assert loop.k == 0
    finally:
        world.close()


def test_familiarisation_beeps_follow_the_press_then_the_levels():
    task = load_task("fam")
    world = TherapyWorld(side="left")
    try:
        loop = TrialLoop(task, world, SimInput(seed=2), session_config(TrialSpec(), task, None))
        loop.begin()
        loop.advance(loop.n_total)
    finally:
        world.close()
    arrays, meta = loop.result()
    t, press, played = arrays["t"], arrays["intensity"], arrays["reference_intensity"]
    f = task.familiarisation
    assert np.all(np.isnan(played[t < f.explore_s])) and np.all(np.isfinite(played[t >= f.explore_s]))
    # While exploring the beeps follow the participant's own previous press; then the levels.
    previous_press = np.concatenate([[0.0], press[:-1]])
    driving = np.where(np.isnan(played), previous_press, played)
    np.testing.assert_allclose(arrays["beep_onsets"], schedule_onsets(t, driving), atol=1e-9)
    summary = meta["familiarisation"]
    # The measured gain is the simulated participant's own (times their day's jitter).
    gain = SimInput(seed=2).participant.gain
    assert abs(summary["gain"] - gain) < 0.1 and 0.5 < summary["delay_s"] < 3.0
    assert np.isfinite(arrays["intensity_score"]) and np.isnan(arrays["map_score"])
    # The robot held the start pose.
    assert np.max(np.abs(arrays["alpha_true_deg"] - task.start_deg)) < 3.0
    assert t[-1] == pytest.approx(f.duration_s) and meta["ended_by"] == "path_end" and meta["completed"] is True


def test_protective_stop_goes_compliant_at_once_and_keeps_the_data():
    task = load_task("A")
    world = TherapyWorld(side="left")
    try:
        loop = TrialLoop(task, world, SimInput(), session_config(TrialSpec(), task, None))
        loop.begin()
        loop.advance(300)
        loop.protective_stop("test")
        assert loop.done and world.status()["mode"] == "compliant"
        assert world.status()["stiffness"] == (0.0, 0.0)
        assert loop.advance(10) == 0
        arrays, meta = loop.result()
    finally:
        world.close()
    assert len(arrays["t"]) == 301
    assert [e["kind"] for e in meta["events"]] == ["protective_stop"]
    assert meta["events"][0]["t"] == pytest.approx(3.01)
    assert meta["ended_by"] == "stop" and meta["completed"] is False


def test_pause_freezes_the_task_clock_and_logging():
    task = load_task("A")
    world = TherapyWorld(side="left")
    try:
        loop = TrialLoop(task, world, SimInput(), session_config(TrialSpec(), task, None))
        loop.begin()
        loop.advance(200)
        loop.pause()
        assert loop.advance(50) == 0
        loop.idle(500)
        loop.resume()
        loop.advance(100)
        arrays, meta = loop.result()
    finally:
        world.close()
    assert len(arrays["t"]) == 301
    np.testing.assert_allclose(np.diff(arrays["t"]), 0.01, atol=1e-9)
    assert [e["kind"] for e in meta["events"]] == ["pause", "resume"]
    # The arm was held while paused: it did not run off the path.
    assert np.abs(arrays["alpha_ref_deg"][-1] - arrays["alpha_true_deg"][-1]).max() < 3
