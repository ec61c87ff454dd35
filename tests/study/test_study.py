"""The study runner end to end (a real, small cohort through the command line and then the
analysis), its seeds, its manifest and resuming after damage."""

import json
import re
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.commands.cli import UsageError
from bullet_therapy.metrics import mean_std
from bullet_therapy.participant import Cohort
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.commands.study import study_command
from bullet_therapy.study.manifest import MANIFEST_NAME, read_manifest
from bullet_therapy.study.plan import plan_study, trial_seed
from bullet_therapy.study.spec import StudySpec
from bullet_therapy.tasks import load_task

from cli_helpers import cli

pytestmark = [pytest.mark.sim, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[2]

def bullet_therapy(*args, timeout=300):
    """The command line as a user runs it."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    return cli(*args, cwd=ROOT, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """2 simulated participants x 1 repetition of task A (plus familiarisation), 2 jobs."""
    out = tmp_path_factory.mktemp("cohort") / "study"
    r = bullet_therapy("study", "--participants", "2", "--repetitions", "1", "--tasks", "A",
                       "--out", str(out), "--seed", "7", "--jobs", "2")
    return r, out


def test_study_writes_bids_files_and_a_manifest(study):
    r, out = study
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.strip().splitlines()) == 1 and "4 trials" in r.stdout
    assert "study [" in r.stderr and "100%" in r.stderr          # the progress bar
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert names == [".lock", "study.json", "study.jsonl", "sub-01/sub-01_task-A_run-1.npz",
                     "sub-01/sub-01_task-fam_run-1.npz", "sub-02/sub-02_task-A_run-1.npz",
                     "sub-02/sub-02_task-fam_run-1.npz"]
    assert (out / ".lock").read_text() == "released\n"            # a clean exit
    m = read_manifest(out)
    assert m["options"] == {"participants": 2, "repetitions": 1, "tasks": ["A"], "seed": 7,
                            "audio": "none", "side": "left"}
    assert "trials" not in json.loads((out / "study.json").read_text())   # the plan only
    lines = [json.loads(x) for x in (out / "study.jsonl").read_text().splitlines()]
    assert sorted(x["file"] for x in lines if "file" in x) == names[3:]     # one line per trial
    assert [x["invocation"]["command"] for x in lines if "invocation" in x] == [
        f"bullet-therapy study --participants 2 --repetitions 1 --tasks A --out {out} --seed 7 "
        "--audio none --side left --jobs 2"]
    # whole trials: "4/4 trials", never "4.0/4.0" (the elapsed seconds may well read 4.0)
    assert "4/4 trials" in r.stderr and not re.search(r"\d\.\d+/\d", r.stderr)
    for pid, k in (("01", 1), ("02", 2)):
        assert m["participants"][pid]["model"] == Cohort(7).model(k).to_dict()
        for label in ("fam", "A"):
            rel = f"sub-{pid}/sub-{pid}_task-{label}_run-1.npz"
            entry = m["trials"][rel]
            assert entry["status"] == "done" and entry["seed"] == trial_seed(7, k, label, 1)
            s = read_session(out / rel)
            assert s.metadata["seed"] == entry["seed"] and s.metadata["participant"] == pid
            assert s.metadata["participant_model"] == m["participants"][pid]["model"]
            assert s.metadata["study"]["participant_index"] == k
            assert entry["intensity_score"] == pytest.approx(float(s.intensity_score))
    fam = read_session(out / "sub-01/sub-01_task-fam_run-1.npz").metadata["familiarisation"]
    # the familiarisation measures participant 1's own gain (times the day's jitter)
    assert abs(fam["gain"] - Cohort(7).model(1).gain) < 0.1 and 0.5 < fam["delay_s"] < 3.0


def test_study_then_analyze_end_to_end(study, tmp_path):
    r, out = study
    assert r.returncode == 0, r.stderr
    report = tmp_path / "report"
    a = bullet_therapy("analyze", str(out), "--out", str(report))
    assert a.returncode == 0, a.stderr
    assert a.stderr == ""                          # study.json is not a session: ignored
    lines = (report / "table1.csv").read_text().splitlines()
    head = lines[0].split(",")
    row = dict(zip(head, lines[1].split(",")))
    sessions = [read_session(p) for p in sorted(out.glob("sub-*/sub-*_task-A_run-*.npz"))]
    assert row["task"] == "A" and int(row["n_trials"]) == 2
    m, sd = mean_std([float(s.intensity_score) for s in sessions])
    assert float(row["intensity_score_mean"]) == pytest.approx(m, rel=1e-5)
    assert float(row["intensity_score_std"]) == pytest.approx(sd, rel=1e-5)
    m, sd = mean_std([float(s.map_score) for s in sessions])
    assert float(row["map_score_mean"]) == pytest.approx(m, rel=1e-5)
    assert float(row["map_score_std"]) == pytest.approx(sd, rel=1e-5)
    assert 0.5 < float(row["delay_s_mean"]) < 3.0
    assert (report / "compensated" / "sub-01" / "sub-01_task-A_run-1.npz").exists()
    for f in ("fig6.png", "fig6.pdf", "fig7.png", "fig7.pdf", "delays.csv", "table1.md"):
        assert (report / f).exists(), f


def test_resume_keeps_valid_trials_and_redoes_broken_ones(study, tmp_path, capsys):
    r, src = study
    assert r.returncode == 0, r.stderr
    out = tmp_path / "study"
    shutil.copytree(src, out)
    kept = out / "sub-01" / "sub-01_task-fam_run-1.npz"
    kept_bytes = kept.read_bytes()
    truncated = out / "sub-01" / "sub-01_task-A_run-1.npz"
    original = read_session(truncated)
    truncated.write_bytes(truncated.read_bytes()[:20000])
    foreign = out / "sub-02" / "sub-02_task-A_run-1.npz"
    foreign.write_bytes((out / "sub-01" / "sub-01_task-fam_run-1.npz").read_bytes())   # valid, but not this trial
    (out / "sub-02" / "sub-02_task-fam_run-1.npz").unlink()
    args = StudySpec(participants=2, repetitions=1, tasks="A", out=str(out), seed=7, audio="none",
                     side="left", jobs=1)
    assert study_command(args) == 0
    cap = capsys.readouterr()
    notes = [line for line in cap.err.splitlines() if "moved to" in line]
    assert len(notes) == 2 and any("sub-01_task-A_run-1.npz" in n for n in notes)
    assert "(3 run, 1 kept)" in cap.out
    assert kept.read_bytes() == kept_bytes                          # kept as it was
    assert (out / "sub-01" / "sub-01_task-A_run-1.npz.broken").exists()   # never overwritten
    assert (out / "sub-02" / "sub-02_task-A_run-1.npz.broken").exists()
    redone = read_session(truncated)
    # The same seed gives the same trial, whether it ran in a worker process or here.
    np.testing.assert_array_equal(redone.intensity, original.intensity)
    np.testing.assert_array_equal(redone.alpha_hat_deg, original.alpha_hat_deg)
    assert read_session(foreign).metadata["task"] == "A"
    m = read_manifest(out)
    assert all(e["status"] == "done" for e in m["trials"].values())
    # A second resume has nothing to do.
    assert study_command(args) == 0
    assert "(0 run, 4 kept)" in capsys.readouterr().out


def test_resume_with_another_seed_is_refused(study, tmp_path):
    r, src = study
    out = tmp_path / "study"
    shutil.copytree(src, out)
    r = bullet_therapy("study", "--participants", "2", "--repetitions", "1", "--tasks", "A",
                       "--out", str(out), "--seed", "8")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--seed 7" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("tasks, word", [("A,nope", "nope"), ("fam,A", "fam"), ("A,A", "task-A")])
def test_bad_task_lists_are_refused_before_anything_runs(tmp_path, tasks, word):
    with pytest.raises(Exception) as e:
        study_command(StudySpec(participants=1, repetitions=1, tasks=tasks, out=str(tmp_path / "s"),
                            seed=0, audio="none", side="left", jobs=1))
    assert isinstance(e.value, ValueError) and word in str(e.value)
    assert not (tmp_path / "s" / MANIFEST_NAME).exists()


def test_live_audio_is_refused_for_a_study(tmp_path):
    with pytest.raises(UsageError, match="--audio wav"):
        study_command(StudySpec(participants=1, repetitions=1, tasks="A", out=str(tmp_path), seed=0,
                            audio="simpleaudio", side="left", jobs=1))


def test_trial_seeds_are_deterministic_and_distinct():
    tasks = [(n, load_task(n)) for n in ("A", "B", "C")]
    plan = plan_study(10, 5, tasks, seed=0)
    assert len(plan) == 10 * 16
    assert [s.rel_path for s in plan[:3]] == ["sub-01/sub-01_task-fam_run-1.npz",
                                             "sub-01/sub-01_task-A_run-1.npz",
                                             "sub-01/sub-01_task-A_run-2.npz"]
    seeds = [s.seed for s in plan]
    assert len(set(seeds)) == len(seeds)
    assert seeds == [s.seed for s in plan_study(10, 5, tasks, seed=0)]
    assert plan_study(12, 5, tasks, seed=0)[: len(plan)] == plan     # more participants: same ones
    assert trial_seed(0, 1, "A", 1) != trial_seed(1, 1, "A", 1)
    assert all(0 <= s < 2 ** 32 for s in seeds)
    assert [s.participant for s in plan_study(120, 1, tasks[:1], 0)][-1] == "120"


def test_trials_handed_out_one_at_a_time_give_the_files_of_one_process(tmp_path):
    """--jobs 2 hands out single trials (a participant's trials may run side by side): three
    participants give the very arrays --jobs 1 gives, file by file, and the same manifest
    entries (only times differ)."""

    task = tmp_path / "tiny.json"
    task.write_text(json.dumps({"name": "tiny", "start_deg": [0, 40, 90], "speed_deg_s": 6.0,
                                "waypoints_deg": [[0, 40, 90], [0, 46, 90]],
                                "clouds": [{"center_deg": [0, 43, 90], "intensity": 0.8}]}))
    outs = {}
    for jobs in (1, 2):
        outs[jobs] = tmp_path / f"j{jobs}"
        r = bullet_therapy("study", "--participants", "3", "--repetitions", "2", "--tasks", str(task),
                           "--out", str(outs[jobs]), "--seed", "3", "--jobs", str(jobs), "--audio", "none")
        assert r.returncode == 0, r.stderr[-1000:]
    files = sorted(p.relative_to(outs[1]).as_posix() for p in outs[1].rglob("*.npz"))
    assert len(files) == 9 and files == sorted(p.relative_to(outs[2]).as_posix() for p in outs[2].rglob("*.npz"))
    for rel in files:
        a, b = read_session(outs[1] / rel), read_session(outs[2] / rel)
        for k in a.arrays:
            assert np.asarray(a.arrays[k]).tobytes() == np.asarray(b.arrays[k]).tobytes(), (rel, k)
    m1, m2 = read_manifest(outs[1])["trials"], read_manifest(outs[2])["trials"]
    timeless = ("finished_at", "wall_s", "sha256")   # the file's bytes hold its start time
    assert {k: {f: v for f, v in e.items() if f not in timeless} for k, e in m1.items()} == \
        {k: {f: v for f, v in e.items() if f not in timeless} for k, e in m2.items()}


def test_a_study_spec_checks_itself_when_built(tmp_path):
    out = str(tmp_path / "s")
    for changes, word in (({"side": "up"}, "--side"), ({"audio": "simpleaudio"}, "--audio wav"),
                          ({"participants": 0}, "--participants / --patients"),
                          ({"participants": 1001}, "--participants 1001"), ({"repetitions": 0}, "--repetitions")):
        with pytest.raises(UsageError, match=word):
            StudySpec(**{"participants": 1, "repetitions": 1, "out": out, **changes})
    assert not (tmp_path / "s").exists()
    # the command line leaves --participants out with --patients only; auto is no live sound
    spec = StudySpec(participants=None, patients=2, repetitions=1, out=out, audio="auto")
    assert (spec.participants, spec.trial_audio, spec.options(["A"])["audio"]) == (0, "none", "none")
    assert spec.command_line().startswith("bullet-therapy study --participants 0 --patients 2 --repetitions 1")


def test_run_study_returns_what_it_did_and_prints_nothing(study, tmp_path, capsys):
    from bullet_therapy.study.run import StudyResult, run_study

    r, src = study
    assert r.returncode == 0, r.stderr
    out = tmp_path / "study"
    shutil.copytree(src, out)
    (out / "sub-02" / "sub-02_task-A_run-1.npz").rename(out / "sub-02" / "sub-02_task-A_run-1.npz.bak")
    (out / "sub-01" / "sub-01_task-A_run-1.npz").write_bytes(b"not a session")
    reports, notes = [], []
    result = run_study(StudySpec(participants=2, repetitions=1, tasks="A", out=str(out), seed=7),
                       progress=lambda done, total: reports.append((done, total)), note=notes.append)
    assert capsys.readouterr() == ("", "")                       # the command says it, not the library
    assert isinstance(result, StudyResult) and result.stopped is None and not result.errors
    assert (result.planned, result.kept, result.occupied, result.pending) == (4, 2, 0, 2)
    assert sorted(result.ran) == ["sub-01/sub-01_task-A_run-1.npz", "sub-02/sub-02_task-A_run-1.npz"]
    assert result.who == "2 participant(s)" and result.manifest == out / MANIFEST_NAME
    assert reports[0] == (2, 4) and reports[-1] == (4, 4)
    assert len(notes) == 1 and "sub-01_task-A_run-1.npz" in notes[0] and "moved to" in notes[0]
