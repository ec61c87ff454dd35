"""Which real trials Table I counts (issue 21): a trial cut short by a real SIGTERM is out of its
row's n and mean and in ``n_incomplete``, files from before ``completed`` are judged by their
reference and their task, a /1 file joins its task's row, every valid file is counted whether
a study planned it or not, and a file a reader cannot use is skipped in one line."""

import csv
import json
import signal
import time

import numpy as np
import pytest

from bullet_therapy.commands.analyze import run_analyze
from bullet_therapy.commands.app import run_trial
from bullet_therapy.storage.session_file import (ARRAYS_ADDED_IN_2, METADATA_ADDED_IN_2, OLD_SCHEMAS, read_session,
                                         write_session)
from bullet_therapy.trials.trial import TrialSpec

from cli_helpers import spawn

pytestmark = [pytest.mark.sim, pytest.mark.cli]

SHORT = {"name": "short", "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, 56, 90]],
         "speed_deg_s": 4.0, "clouds": [{"center_deg": [0, 48, 90], "intensity": 0.9}]}


def table(out):
    with open(out / "table1.csv", newline="") as f:
        return {r["task"]: r for r in csv.DictReader(f)}


def members(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


def rewrite(path, target, metadata=None, drop=(), schema=None):
    """``path``'s archive again at ``target`` with other metadata, without ``drop``, and another
    schema: a file as an older version (or another program) wrote it."""
    m = members(path)
    meta = json.loads(str(m["metadata"])) if metadata is None else metadata
    m = {k: v for k, v in m.items() if k not in drop}
    m["metadata"] = np.str_(json.dumps(meta))
    if schema is not None:
        m["schema"] = np.str_(schema)
    with open(target, "wb") as f:
        np.savez(f, **m)
    return target


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """sub-01: three whole trials of a 5 s task (the third unplanned: study.json names two) and
    a fourth cut short by a real SIGTERM 1 s into it."""
    root = tmp_path_factory.mktemp("study")
    task = root / "short.json"
    task.write_text(json.dumps(SHORT))
    sub = root / "sub-01"
    for run in (1, 2, 3):
        assert run_trial(TrialSpec(task=str(task), run=run, seed=run, audio="none", out=str(sub))) == 0
    proc = spawn("trial", "--headless", "--task", str(task), "--run", "4", "--seed", "4", "--realtime", "--audio",
                 "none", "--out", str(sub))
    journal = sub / "sub-01_task-short_run-4.journal"
    end = time.time() + 60
    while not journal.exists() and time.time() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    (root / "study.json").write_text(json.dumps({"plan": [{"file": f"sub-01/sub-01_task-short_run-{r}.npz"}
                                                          for r in (1, 2)]}))
    return root


def test_a_trial_cut_short_by_sigterm_is_out_of_table_1_and_in_n_incomplete(study, tmp_path, capsys):
    cut = read_session(study / "sub-01" / "sub-01_task-short_run-4.npz")
    assert cut.metadata["ended_by"] == "signal" and cut.metadata["completed"] is False
    assert float(cut.t[-1]) < 4.0
    whole = [read_session(study / "sub-01" / f"sub-01_task-short_run-{r}.npz") for r in (1, 2, 3)]
    assert all(s.metadata["ended_by"] == "path_end" and s.metadata["completed"] for s in whole)
    out = tmp_path / "report"
    assert run_analyze(str(study), str(out)) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "1 incomplete kept out of Table I" in cap.out
    row = table(out)["short"]
    # every whole file counts, the unplanned run 3 too; the cut one only in n_incomplete
    assert (row["n_trials"], row["n_incomplete"]) == ("3", "1")
    assert list(table(out)["short"])[-1] == "n_incomplete"              # after every other column
    scores = [float(s.map_score) for s in whole]
    assert float(row["map_score_mean"]) == pytest.approx(np.mean(scores), rel=1e-5)
    assert float(row["map_score_std"]) == pytest.approx(np.std(scores, ddof=1), rel=1e-5)
    assert float(row["intensity_score_mean"]) == pytest.approx(np.mean([float(s.intensity_score) for s in whole]),
                                                               rel=1e-5)
    with open(out / "delays.csv", newline="") as f:
        assert sorted(r["file"] for r in csv.DictReader(f)) == [
            f"sub-01/sub-01_task-short_run-{r}.npz" for r in (1, 2, 3)]
    md = (out / "report.md").read_text()
    assert "Kept out of Table I: 1 incomplete trial(s)" in md
    line = next(x for x in md.splitlines() if "sub-01_task-short_run-4.npz" in x)
    assert "| short | signal |" in line and f"{float(cut.t[-1]):.1f} s" in line
    assert (out / "table1.md").read_text().splitlines()[0].endswith("| n_incomplete |")


def test_files_from_before_completed_are_judged_by_their_reference_and_their_task(study, tmp_path, capsys):
    root = tmp_path / "old"
    (root / "sub-01").mkdir(parents=True)
    for run in (1, 2, 3, 4):
        src = study / "sub-01" / f"sub-01_task-short_run-{run}.npz"
        meta = json.loads(str(members(src)["metadata"]))
        for k in ("ended_by", "completed"):
            del meta[k]
        if run == 3:
            meta["task_source"] = str(tmp_path / "gone.json")    # its task file is nowhere now
        rewrite(src, root / "sub-01" / src.name, meta)
    out = tmp_path / "report"
    assert run_analyze(str(root), str(out)) == 0
    row = table(out)["short"]
    # 1 and 2 reached the final waypoint (their task file says where); 3's task is not found,
    # and its events say nothing ended it; 4 logged the SIGTERM that ended it
    assert (row["n_trials"], row["n_incomplete"]) == ("3", "1")
    md = (out / "report.md").read_text()
    assert "1 trial(s) from before `completed` was recorded whose task was not found" in md
    assert "- `sub-01/sub-01_task-short_run-3.npz`" in md
    line = next(x for x in md.splitlines() if "sub-01_task-short_run-4.npz" in x)
    assert "| signal (from its events) |" in line
    # a file cut short whose events do not tell is incomplete by its reference alone: it
    # stopped short of the task's final waypoint
    path = root / "sub-01" / "sub-01_task-short_run-4.npz"
    meta = json.loads(str(members(path)["metadata"]))
    meta["events"] = []
    rewrite(path, path, meta)
    assert run_analyze(str(root), str(tmp_path / "report2")) == 0
    assert table(tmp_path / "report2")["short"]["n_incomplete"] == "1"
    md = (tmp_path / "report2" / "report.md").read_text()
    assert "| not recorded |" in next(x for x in md.splitlines() if "sub-01_task-short_run-4.npz" in x)


def test_a_schema_1_file_joins_the_row_of_the_task_whose_reference_map_it_carries(tmp_path, capsys):
    out = tmp_path / "runs"
    assert run_trial(TrialSpec(task="A", audio="none", out=str(out))) == 0
    capsys.readouterr()
    new = out / "sub-01_task-A_run-1.npz"
    # the same trial as the /1 reader's upgrade path expects an older file: without what /2 added
    old = out / "sub-01_task-A_run-2.npz"
    meta = json.loads(str(members(new)["metadata"]))
    for k in METADATA_ADDED_IN_2 + ("ended_by", "completed", "strain_map"):
        meta.pop(k, None)
    rewrite(new, old, {**meta, "run": 2}, drop=ARRAYS_ADDED_IN_2, schema=OLD_SCHEMAS[0])
    s = read_session(old)
    assert s.schema == OLD_SCHEMAS[0] and s.metadata["task_sha256"] is None
    report = tmp_path / "report"
    assert run_analyze(str(out), str(report)) == 0
    assert capsys.readouterr().err == ""                     # no "2 different task definitions"
    rows = table(report)
    assert list(rows) == ["A"] and (rows["A"]["n_trials"], rows["A"]["n_incomplete"]) == ("2", "0")
    scores = [float(read_session(p).map_score) for p in (new, old)]
    assert float(rows["A"]["map_score_mean"]) == pytest.approx(np.mean(scores), rel=1e-5)
    # a /1 file whose reference map is no built-in task's (a custom task, its file gone) keeps a row of its own
    m = members(old)
    m["reference_map"] = m["reference_map"] * 0.5
    with open(out / "sub-01_task-A_run-3.npz", "wb") as f:
        np.savez(f, **m)
    assert run_analyze(str(out), str(tmp_path / "report2")) == 0
    assert list(table(tmp_path / "report2")) == ["A", "A@nohash"]


def _spoil(change):
    def spoil(path, target):
        m = members(path)
        meta = json.loads(str(m["metadata"]))
        change(m, meta)
        m["metadata"] = np.str_(json.dumps(meta))
        with open(target, "wb") as f:
            np.savez(f, **m)
    return spoil


def _value(key, index, value):
    def change(m, meta):
        m[key][index] = value
    return change


@pytest.mark.parametrize("change, key", [
    (_value("alpha_hat_deg", (30, 1), np.nan), "alpha_hat_deg"),      # one n/a in an imported TSV
    (_value("t", 30, 0.29), "t"),                                       # a time stamp twice
    (lambda m, meta: meta.update(resolution_deg=0), "metadata.resolution_deg"),
    (_value("intensity", 30, 1.5), "intensity"),
    (_value("intensity", 30, -0.1), "intensity"),
])
def test_analyze_skips_a_file_a_reader_cannot_use_in_one_line_and_analyses_the_rest(study, tmp_path, capsys,
                                                                                    change, key):
    root = tmp_path / "study"
    (root / "sub-01").mkdir(parents=True)
    for run in (1, 2):
        p = study / "sub-01" / f"sub-01_task-short_run-{run}.npz"
        write_session(root / "sub-01" / p.name, read_session(p).arrays, read_session(p).metadata)
    bad = root / "sub-01" / "sub-01_task-short_run-3.npz"
    _spoil(change)(study / "sub-01" / "sub-01_task-short_run-3.npz", bad)
    assert run_analyze(str(root), str(tmp_path / "report")) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"analyze: skipped {bad}: {key}: ")
    assert table(tmp_path / "report")["short"]["n_trials"] == "2"
    assert "Skipped 1 broken file(s)" in (tmp_path / "report" / "report.md").read_text()
