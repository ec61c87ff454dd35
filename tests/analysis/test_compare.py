"""Issue 15, a patient's progress: the comparison's core worked by hand, a real command-line run
on two short trials, and its bad inputs (one line, exit 2)."""

import json
import math

import numpy as np
import pytest

from bullet_therapy.analysis.compare import (DEFAULT_NOISE, K_SPREAD, changes, compare_files, difference,
                                    last_two, noise_level, sessions_of)
from bullet_therapy.errors import BadInput
from bullet_therapy.storage.session_file import empty_arrays, example_metadata, read_session, write_session

from cli_helpers import ROOT, cli
from cli_helpers import one_line_exit_2 as _one_line_exit_2

AXES = (np.arange(-8, 9, 4.0), np.arange(20, 61, 4.0), np.arange(80, 101, 4.0))


def one_line_exit_2(r, *words):
    """The shared refusal check, and nothing on stdout."""
    line = _one_line_exit_2(r, *words)
    assert r.stdout.strip() == ""
    return line


def cloud(center, intensity=0.6, sigma=(8.0, 6.0, 6.0), axes=AXES):
    g = np.meshgrid(*axes, indexing="ij")
    z2 = sum(((x - c) / s) ** 2 for x, c, s in zip(g, center, sigma))
    return intensity * np.exp(-0.5 * z2)


def session(path, m, participant="01", task="A", run=1, started="2026-01-01T10:00:00+00:00", axes=AXES):
    a = empty_arrays(*axes, n=2)
    a["t"] = np.arange(2) * 0.01
    a["map"] = m
    meta = example_metadata(participant=participant, task=task, run=run, started_at=started)
    return write_session(path, a, meta)


# ----------------------------------------------------------------------------- the core

def test_a_cloud_added_rose_exactly_there_and_nothing_fell():
    base = cloud((0, 28, 88), 0.5)                     # centres on grid nodes: peaks exact
    added = cloud((0, 48, 88), 0.7, sigma=(4.0, 3.0, 3.0))
    later = np.maximum(base, added)
    d = difference(base, later)
    assert np.array_equal(d, later - base)
    noise = 0.02
    c = changes(base, later, noise)
    cut = K_SPREAD * math.sqrt(2) * noise
    assert c.cut == pytest.approx(cut)
    assert np.array_equal(c.rose, later - base > cut) and c.n_rose > 0 and c.n_fell == 0
    # the cells that rose are the added cloud's, around PE = 48
    pe = np.meshgrid(*AXES, indexing="ij")[1]
    assert np.all(np.abs(pe[c.rose] - 48) <= 8)
    assert c.peak_a == pytest.approx(0.5) and c.peak_change == pytest.approx(0.7 - 0.5)
    assert c.area_a_cells == int((base > 0.01).sum()) and c.area_b_cells == int((later > 0.01).sum())
    assert c.area_change_pct == pytest.approx(100 * (c.area_b_cells - c.area_a_cells) / c.area_a_cells)
    # the other way round: it fell exactly there
    back = changes(later, base, noise)
    assert np.array_equal(back.fell, c.rose) and back.n_rose == 0


def test_changes_below_the_cut_are_not_changes_and_shapes_must_match():
    a = np.zeros((2, 2, 2))
    b = a.copy()
    b[0, 0, 0], b[1, 1, 1] = 0.05, -0.2
    c = changes(a, b, 0.05, k=1 / math.sqrt(2))      # the cut is the noise level itself
    assert c.n_rose == 0 and c.n_fell == 1 and c.fell[1, 1, 1]
    with pytest.raises(ValueError, match="different grids"):
        difference(a, np.zeros((2, 2, 3)))


def test_noise_from_three_repeats_is_the_std_worked_by_hand():
    # three repeats on a grid of 4 cells; cell 3 is 0 in all (outside the support, left out)
    maps = [np.array([0.2, 0.4, 0.0, 0.0]), np.array([0.3, 0.5, 0.1, 0.0]),
            np.array([0.4, 0.3, 0.2, 0.0])]
    # per cell: mean 0.3, 0.4, 0.1; squared deviations 0.02, 0.02, 0.02 -> var (ddof 1) 0.01 each
    level, reason = noise_level(maps)
    assert level == pytest.approx(0.1) and "3 repeats" in reason
    assert level == pytest.approx(np.sqrt(np.mean(np.var(np.array(maps)[:, :3], axis=0, ddof=1))))
    # two sets pooled: deviations summed, degrees of freedom summed
    level2, _ = noise_level(maps + [np.array([0.0, 0.2, 0.0, 0.0]), np.array([0.0, 0.4, 0.0, 0.0])],
                            groups=["d1"] * 3 + ["d2"] * 2)
    assert level2 == pytest.approx(math.sqrt((3 * 0.02 + 0.02) / (3 * 2 + 1 * 1)))
    # one map per set: nothing to measure -> the stated default, with its reason
    level3, reason3 = noise_level(maps, groups=["a", "b", "c"])
    assert level3 == DEFAULT_NOISE and "default" in reason3


@pytest.mark.slow
def test_a_folder_is_ordered_by_start_time_and_the_gui_finds_the_last_two(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    base = cloud((0, 30, 90), 0.5)
    # run 2 started first: time order, not run order
    session(runs / "sub-01_task-A_run-2.npz", base, run=2, started="2026-01-01T09:00:00+00:00")
    session(runs / "sub-01_task-A_run-1.npz", base * 0.9, run=1, started="2026-01-01T09:30:00+00:00")
    session(runs / "sub-01_task-A_run-3.npz", np.maximum(base, cloud((0, 50, 90), 0.8)), run=3,
            started="2026-01-08T09:00:00+00:00")
    session(runs / "sub-02_task-A_run-1.npz", base, participant="02")
    (runs / "notes.npz").write_bytes(b"not a session")
    r = compare_files(runs, participant="01", task="A", out=tmp_path / "out")
    assert [s.metadata["run"] for s in r.sessions] == [2, 1, 3]
    # repeats: runs 2 and 1 on the same day (a set of two)
    assert r.noise == pytest.approx(noise_level([base, base * 0.9])[0]) and r.noise_reason.startswith("pooled")
    assert len(r.pairs) == 3 and r.overall.n_rose > 0
    assert r.line.startswith("sub-01 task-A run-2 -> run-3: peak +")
    doc = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert len(doc["pairs"]) == 3 and doc["overall"]["n_rose"] == r.overall.n_rose
    assert (tmp_path / "out" / "compare.png").stat().st_size > 5000
    assert len((tmp_path / "out" / "compare.csv").read_text().splitlines()) == 4
    assert len(sessions_of(runs, "01", "A")) == 3
    assert [p.name for p in last_two(runs, "01", "A")] == ["sub-01_task-A_run-1.npz", "sub-01_task-A_run-3.npz"]
    with pytest.raises(BadInput, match="an earlier one"):
        last_two(runs, "02", "A")


# ----------------------------------------------------------------------------- the command line

@pytest.fixture(scope="module")
def two_trials(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    task = d / "short.json"
    task.write_text(json.dumps({"name": "short", "start_deg": [0, 30, 90], "waypoints_deg": [[0, 60, 90]],
                                "speed_deg_s": 6.0, "clouds": [{"center_deg": [0, 45, 90], "intensity": 0.8}]}))
    for seed in (1, 2):
        r = cli("trial", "--headless", "--task", str(task), "--seed", str(seed), "--audio", "none",
                "--out", str(d / "runs"))
        assert r.returncode == 0, r.stderr[-500:]
    return sorted((d / "runs").glob("*.npz"))


@pytest.mark.sim
@pytest.mark.cli
def test_compare_two_real_trials_is_one_line_and_exit_0(two_trials, tmp_path):
    a, b = two_trials
    r = cli("compare", str(a), str(b), "--out", str(tmp_path / "c"))
    assert r.returncode == 0, r.stderr[-500:]
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sub-01 task-short run-1 -> run-2: peak ")
    assert "noise 0.03, default" in lines[0]
    for name in ("compare.png", "compare.json", "compare.csv"):
        assert (tmp_path / "c" / name).stat().st_size > 0
    # default --out: a folder beside B (no file but trials beside the trials)
    r = cli("compare", str(a.parent))
    assert r.returncode == 0, r.stderr[-500:]
    assert (b.parent / f"compare_{b.stem}" / "compare.png").exists()
    assert sorted(p.name for p in b.parent.glob("*.npz")) == [a.name, b.name]


@pytest.mark.sim
@pytest.mark.cli
def test_bad_inputs_are_one_line_exit_2(two_trials, tmp_path):
    a, b = two_trials
    other_grid = session(tmp_path / "sub-01_task-short_run-9.npz", cloud((0, 30, 90)), task="short")
    one_line_exit_2(cli("compare", str(a), str(other_grid)), other_grid.name, "another grid")
    s = read_session(a)
    arrays = {k: v for k, v in s.arrays.items()}
    meta = {**s.metadata, "participant": "02"}
    other_person = write_session(tmp_path / "sub-02_task-short_run-1.npz", arrays, meta)
    one_line_exit_2(cli("compare", str(a), str(other_person)), other_person.name, "participant")
    junk = tmp_path / "junk.npz"
    junk.write_text("hello")
    one_line_exit_2(cli("compare", str(a), str(junk)), "junk.npz", "not a .npz archive")
    one_line_exit_2(cli("compare", str(a)), "two session files")
    one_line_exit_2(cli("compare", str(tmp_path / "empty_dir_missing")), "empty_dir_missing")


# ----------------------------------------------------------------------------- the operator window

@pytest.mark.sim
def test_the_operator_window_compares_with_the_last_session(xdisplay, tmp_path):
    import tkinter as tk

    from gui_helpers import press_button

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    runs = tmp_path / "runs"
    runs.mkdir()
    session(runs / "sub-01_task-A_run-1.npz", cloud((0, 28, 88), 0.5), started="2026-01-01T09:00:00+00:00")
    args = build_parser().parse_args(["gui", "--out", str(runs), "--task", "A", "--audio", "none"])
    app = OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"))
    try:
        app.pump(0.2)
        assert str(app.compare.button.cget("state")) == "disabled"      # no earlier session yet
        session(runs / "sub-01_task-A_run-2.npz", np.maximum(cloud((0, 28, 88), 0.5), cloud((0, 48, 88), 0.8)),
                run=2, started="2026-01-08T09:00:00+00:00")
        app.refresh_controls()
        assert str(app.compare.button.cget("state")) == "normal"
        press_button(app, app.compare.button)
        app.pump(0.3)
        text = app.status.cget("text")
        assert text.startswith("sub-01 task-A run-1 -> run-2: peak +0.30") and "rose in" in text
        assert app.compare.result.overall.n_rose > 0 and app.compare.result.overall.n_fell == 0
        assert app.compare.window.winfo_exists() and app.compare.photo.width() > 300
        assert (runs / "compare_sub-01_task-A_run-2" / "compare.png").exists()
    finally:
        if not app.closed:
            app._destroy()


@pytest.mark.cli
def test_the_compare_door_refuses_crafted_files_in_one_line(tmp_path):
    """Issue 12's limits at the new door: a zip declaring gigabytes, a FIFO, a folder of junk."""
    import os
    import zipfile

    good = session(tmp_path / "sub-01_task-A_run-1.npz", cloud((0, 28, 88)))
    bomb = tmp_path / "sub-01_task-A_run-2.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("map.npy", "w", force_zip64=True) as f:
            for _ in range(600):
                f.write(bytes(1 << 20))
    one_line_exit_2(cli("compare", str(good), str(bomb), timeout=30), bomb.name, "declares")
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    one_line_exit_2(cli("compare", str(good), str(fifo), timeout=30), "pipe.npz")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "a.npz").write_bytes(b"PK\x03\x04broken")
    # a folder: one line per broken file skipped (as analyze), then the refusal
    r = cli("compare", str(junk), timeout=30)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(lines) == 2, r.stderr
    assert "skipped" in lines[0] and "a.npz" in lines[0] and "0 valid session file(s)" in lines[1]


# ----------------------------------------------------------------------------- across people or tasks

@pytest.mark.sim
@pytest.mark.cli
def test_refuses_a_patient_against_a_participant_who_share_sub_01(two_trials, tmp_path):
    """Issue 21 item 3: the simulated participant's sub-01 and a simulated patient's sub-01 are
    two people; "progress" between them is a lie."""
    a, _ = two_trials
    task = a.parent.parent / "short.json"
    r = cli("trial", "--headless", "--task", str(task), "--patient", str(ROOT / "docs" / "example_patient.json"),
            "--run", "7", "--out", str(tmp_path / "runs"))
    assert r.returncode == 0, r.stderr[-500:]
    pat = tmp_path / "runs" / "sub-01_task-short_run-7.npz"
    assert read_session(pat).metadata["participant"] == "01"
    line = one_line_exit_2(cli("compare", str(a), str(pat)), pat.name, a.name, "metadata.patient",
                           "simulated patient", "participant")
    assert "progress" in line
    # a folder holding both, chosen by the labels they share: refused alike
    (tmp_path / "runs" / a.name).write_bytes(a.read_bytes())
    one_line_exit_2(cli("compare", str(tmp_path / "runs"), "--participant", "01", "--task", "short"),
                    "metadata.patient")
    # and two patients under one id
    s = read_session(pat)
    other = {**s.metadata, "run": 8, "patient": {**s.metadata["patient"], "name": "someone else"}}
    (tmp_path / "p2").mkdir()
    p2 = write_session(tmp_path / "p2" / "sub-01_task-short_run-8.npz", dict(s.arrays), other)
    one_line_exit_2(cli("compare", str(pat), str(p2)), p2.name, "metadata.patient.name", "someone else")


@pytest.mark.sim
@pytest.mark.cli
def test_refuses_two_task_definitions_that_share_a_label(two_trials, tmp_path):
    a, _ = two_trials
    spec = json.loads((a.parent.parent / "short.json").read_text())
    other_task = tmp_path / "short.json"
    other_task.write_text(json.dumps({**spec, "speed_deg_s": 8.0}))     # the same name, "short"
    r = cli("trial", "--headless", "--task", str(other_task), "--run", "5", "--audio", "none",
            "--out", str(tmp_path / "runs"))
    assert r.returncode == 0, r.stderr[-500:]
    b = tmp_path / "runs" / "sub-01_task-short_run-5.npz"
    assert read_session(b).metadata["task_sha256"] != read_session(a).metadata["task_sha256"]
    one_line_exit_2(cli("compare", str(a), str(b)), b.name, a.name, "metadata.task_sha256", "'short'")


@pytest.mark.slow
def test_refuses_the_other_arm_and_lets_a_schema_1_file_through_on_its_label(tmp_path):
    m = cloud((0, 30, 90))
    left = session(tmp_path / "sub-01_task-A_run-1.npz", m)
    s = read_session(left)
    for d in ("r", "h"):
        (tmp_path / d).mkdir()
    right = write_session(tmp_path / "r" / "sub-01_task-A_run-2.npz", dict(s.arrays),
                          {**s.metadata, "run": 2, "side": "right"})
    with pytest.raises(BadInput, match=r"metadata.side: 'right', but sub-01_task-A_run-1.npz is 'left'"):
        compare_files([left, right], out=tmp_path / "c")
    # no task_sha256 on one side (an older file): nothing to tell them apart by, compared
    hashed = write_session(tmp_path / "h" / "sub-01_task-A_run-3.npz", dict(s.arrays),
                           {**s.metadata, "run": 3, "task_sha256": "0" * 64})
    assert compare_files([left, hashed], out=tmp_path / "c").overall.n_rose == 0
