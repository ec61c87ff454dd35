"""Strain maps in the partner group's layout (issue 15): synthetic files only."""

import pickle

import numpy as np
import pytest

from bullet_therapy.discomfort_map import DiscomfortMap, grid_axes
from bullet_therapy.errors import BadInput
from bullet_therapy.storage.strain_map import (MAX_FILE_BYTES, THEIR_SHAPE, StrainMapError, combined,
                                       display_map, load_for_grid, normalised, read_strain_map,
                                       their_axes, to_our_grid, to_their_layout, write_their_layout)

OURS = grid_axes(4.0)


def _idx(axis, deg):
    (k,) = np.flatnonzero(np.isclose(axis, deg))
    return int(k)


def test_their_grid_is_the_layout_of_the_issue():
    ar, pe, se = their_axes()
    assert (len(ar), len(pe), len(se)) == THEIR_SHAPE == (48, 45, 36)
    assert (ar[0], ar[-1], pe[0], pe[-1], se[0], se[-1]) == (-90, 98, -20, 156, 0, 140)


def test_a_spike_lands_on_our_node_at_the_same_angles(tmp_path):
    # AR 2, PE 40, SE 88 (AR 0 and SE 90 are not nodes of either 4 deg grid):
    # their index (92/4, 60/4, 88/4) = (23, 15, 22), and ours is the same.
    s = np.zeros(THEIR_SHAPE)
    s[23, 15, 22] = 7.0
    np.save(tmp_path / "spike.npy", s)
    g = load_for_grid(tmp_path / "spike.npy", OURS)
    assert g.scale == 7.0
    k = (_idx(OURS[0], 2), _idx(OURS[1], 40), _idx(OURS[2], 88))
    assert k == (23, 15, 22)
    assert g.values[k] == 1.0
    assert np.nansum(g.values) == 1.0
    # hand-worked corners: their (0, 0, 0) = (-90, -20, 0) is our (0, 0, 0); their last AR
    # that we have is 45 (90 deg); our PE 45 (160) and SE 36 (144) have no node of theirs
    s = np.arange(np.prod(THEIR_SHAPE), dtype=float).reshape(THEIR_SHAPE)
    o = to_our_grid(s, OURS)
    assert o.shape == (46, 46, 37)
    assert o[0, 0, 0] == s[0, 0, 0] and o[45, 44, 35] == s[45, 44, 35]
    assert np.isnan(o[:, 45, :]).all() and np.isnan(o[:, :, 36]).all()
    assert np.isfinite(o[:, :45, :36]).all()


def test_round_trip_ours_theirs_ours_on_the_overlap(tmp_path):
    m = DiscomfortMap()
    m.update([2.0, 40.0, 88.0], 0.9)
    m.update([-50.0, 100.0, 30.0], 0.6)
    p = write_their_layout(tmp_path / "ours_in_theirs.npy", m.values, m.axes)
    theirs = read_strain_map(p)
    assert theirs.shape == THEIR_SHAPE and np.isnan(theirs[46:]).all()    # AR 94, 98: not ours
    back = to_our_grid(theirs, m.axes)
    overlap = np.isfinite(back)
    assert overlap[:, :45, :36].all() and overlap.sum() == 46 * 45 * 36
    assert np.array_equal(back[overlap], m.values[overlap])
    assert np.array_equal(to_their_layout(back, m.axes)[:46, :45, :36], theirs[:46, :45, :36])


def test_a_finer_grid_of_ours_matches_only_the_shared_nodes():
    ax = grid_axes(2.0)
    s = np.ones(THEIR_SHAPE)
    o = to_our_grid(s, ax)
    assert np.isfinite(o[0, 0, 0]) and np.isnan(o[1, 0, 0]) and np.isfinite(o[2, 2, 2])


def test_normalised_and_combined():
    s = np.array([[-2.0, 0.0], [np.nan, 4.0]])
    assert np.array_equal(normalised(s), [[0.0, 0.0], [np.nan, 1.0]], equal_nan=True)
    assert np.isnan(normalised(np.full(3, np.nan))).all()
    assert normalised(np.zeros(2)).tolist() == [0.0, 0.0]
    d = np.array([0.3, 0.1, np.nan, np.nan])
    c = combined(d, np.array([0.2, 0.5, 0.4, np.nan]))
    assert np.array_equal(c, [0.3, 0.5, 0.4, np.nan], equal_nan=True)
    with pytest.raises(ValueError):
        combined(d, np.zeros(3))
    shown = display_map(to_our_grid(normalised(np.ones(THEIR_SHAPE)), OURS))
    assert shown.values.shape == (46, 46, 37) and np.isfinite(shown.values).all()


def _bad(tmp_path, name, data):
    p = tmp_path / name
    if isinstance(data, bytes):
        p.write_bytes(data)
    else:
        np.save(p, data, allow_pickle=True)
    with pytest.raises(StrainMapError) as e:
        read_strain_map(p)
    msg = str(e.value)
    assert isinstance(e.value, BadInput)
    assert "\n" not in msg and msg.startswith(f"{p}: strain map: "), msg
    return msg


def test_bad_files_are_refused_in_one_line(tmp_path):
    assert "shape (48, 45, 35)" in _bad(tmp_path, "shape.npy", np.zeros((48, 45, 35)))
    assert "shape (45, 48, 36)" in _bad(tmp_path, "swapped.npy", np.zeros((45, 48, 36)))
    assert "object" in _bad(tmp_path, "obj.npy", np.full(THEIR_SHAPE, None, dtype=object))
    assert "dtype int64" in _bad(tmp_path, "int.npy", np.zeros(THEIR_SHAPE, dtype=np.int64))
    assert "dtype complex128" in _bad(tmp_path, "cplx.npy", np.zeros(THEIR_SHAPE, dtype=complex))
    assert "not a .npy" in _bad(tmp_path, "pickle.npy", pickle.dumps(np.zeros(THEIR_SHAPE)))
    assert "not a .npy" in _bad(tmp_path, "text.npy", b"AR,PE,SE\n1,2,3\n")
    assert "not a .npy" in _bad(tmp_path, "empty.npy", b"")
    buf = tmp_path / "good.npy"
    np.save(buf, np.zeros(THEIR_SHAPE))
    good = buf.read_bytes()
    assert "cut short" in _bad(tmp_path, "cut.npy", good[:-8])
    assert "after the array" in _bad(tmp_path, "trail.npy", good + b"\0" * 8)
    assert "header" in _bad(tmp_path, "header.npy", good[:10] + b"{junk" + good[15:])
    assert "more than" in _bad(tmp_path, "huge.npy", good + b"\0" * MAX_FILE_BYTES)
    inf = np.zeros(THEIR_SHAPE)
    inf[1, 2, 3] = np.inf
    assert "AR -86, PE -12, SE 12 deg" in _bad(tmp_path, "inf.npy", inf)
    with pytest.raises(StrainMapError, match="cannot read"):
        read_strain_map(tmp_path / "missing.npy")
    with pytest.raises(StrainMapError, match="not a file"):
        read_strain_map(tmp_path)


def test_float32_fortran_and_nan_are_accepted(tmp_path):
    s = np.asfortranarray(np.random.default_rng(0).random(THEIR_SHAPE).astype(np.float32))
    s[0, 0, 0] = np.nan
    np.save(tmp_path / "f32.npy", s)
    a = read_strain_map(tmp_path / "f32.npy")
    assert a.dtype == np.float64 and a.flags.c_contiguous
    assert np.array_equal(a, s.astype(np.float64), equal_nan=True)


# -- the command line ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def trial_file(tmp_path_factory):
    import json

    from bullet_therapy.commands.app import run_trial
    from bullet_therapy.trials.trial import TrialSpec

    d = tmp_path_factory.mktemp("strain_trial")
    task = d / "tiny.json"
    task.write_text(json.dumps({"name": "tiny", "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, 46, 90]],
                                "speed_deg_s": 3.0, "clouds": [{"center_deg": [0, 44, 90], "intensity": 0.8}]}))
    assert run_trial(TrialSpec(task=str(task), out=str(d / "runs"), audio="none")) == 0
    return d / "runs" / "sub-01_task-tiny_run-1.npz"


@pytest.mark.sim
@pytest.mark.parametrize("command", ["gui", "trial", "replay", "analyze"])
def test_a_bad_strain_file_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys, monkeypatch,
                                                                       trial_file, command):
    from bullet_therapy.commands.cli import main

    monkeypatch.setenv("DISPLAY", ":12345")       # replay / gui would try it: they must not get there
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((46, 46, 37)))
    argv = {"gui": ["gui", "--autostart", "--out", str(tmp_path / "runs")],
            "trial": ["trial", "--headless", "--out", str(tmp_path / "runs")],
            "replay": ["replay", str(trial_file)],
            "analyze": ["analyze", str(trial_file.parent), "--out", str(tmp_path / "report")]}[command]
    assert main(argv + ["--strain-map", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.npy: strain map: shape (46, 46, 37)" in err, err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "report").exists()


@pytest.mark.sim
def test_export_strain_layout_and_analyze_strain_figure(tmp_path, trial_file, capsys):
    from bullet_therapy.commands.cli import main
    from bullet_therapy.storage.session_file import read_session

    assert main(["export", str(trial_file), "--strain-layout"]) == 0
    out = trial_file.with_name(trial_file.stem + "_strain_layout.npy")
    theirs = read_strain_map(out)                       # our own export reads back as theirs
    s = read_session(trial_file)
    back = to_our_grid(theirs, (s.ar_deg, s.pe_deg, s.se_deg))
    ok = np.isfinite(back)
    assert np.array_equal(back[ok], s.map[ok]) and float(s.map.max()) > 0
    assert main(["export", str(trial_file), "--csv", "--strain-layout"]) == 2    # one of them
    strain = tmp_path / "spike.npy"
    spike = np.zeros(THEIR_SHAPE)
    spike[23, 15, 22] = 2.0
    np.save(strain, spike)
    out.unlink()                                        # keep the folder to session files
    report = tmp_path / "report"
    assert main(["analyze", str(trial_file.parent), "--out", str(report), "--strain-map", str(strain)]) == 0
    assert (report / "strain.png").stat().st_size > 10_000 and (report / "strain.pdf").exists()
