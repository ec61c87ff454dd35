"""The default simulated patient cohort through tasks A-C: how much of the recovery gap the
corrections close (issue 14).

    python bench/bench_patients.py [--patients 10] [--repetitions 1] [--tasks A,B,C] [--jobs 2]
                                   [--seed 0] [--out DIR] [--figure docs/img/recovery.png]

Runs ``bullet-therapy study --patients N`` (a subprocess, as a user would; the patients are
`bullet_therapy.patient.COHORT`'s, whose distributions its docstring states and which were
fixed before any result was seen), then ``bullet-therapy analyze``, and prints the waterfall
per task (raw, + delay, + gain, + GH calibration, all together, the floor, and the share of the
gap each closes; `bullet_therapy.recovery`), whether the target is met on every task (all
corrections together close >= 50 % of the gap between raw recovery error and floor; a
corrected error below the floor is over-correction, not success), the wall time, and copies
the report's ``recovery.png`` to ``--figure``. Into a fresh temporary folder unless ``--out``
is given (then re-running resumes it).

Until the command line has ``--patients`` the study is run through
`bullet_therapy.study.run.run_study` in a subprocess (said in one line).
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def command():
    """How to run ``bullet-therapy`` from this checkout."""
    return [sys.executable, str(ROOT / "run_app.py")]


def study_command(a, out, env):
    """The study's command line: the real CLI when it has ``--patients``, else `run_study`
    in a subprocess with the same options."""
    help_text = subprocess.run(command() + ["study", "--help"], cwd=ROOT, env=env, capture_output=True,
                               text=True).stdout
    if "--patients" in help_text:
        return command() + ["study", "--patients", str(a.patients), "--repetitions", str(a.repetitions),
                            "--tasks", a.tasks, "--out", str(out), "--seed", str(a.seed), "--jobs", str(a.jobs),
                            "--audio", "none"], True
    code = ("import sys; from bullet_therapy.study.run import StudySpec, "
            "run_study; sys.exit(run_study(StudySpec(participants=0, patients=%d, repetitions=%d, tasks=%r, "
            "out=%r, seed=%d, jobs=%d)))" % (a.patients, a.repetitions, a.tasks, str(out), a.seed, a.jobs))
    return [sys.executable, "-c", code], False


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patients", type=int, default=10)
    ap.add_argument("--repetitions", type=int, default=1)
    ap.add_argument("--tasks", default="A,B,C")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="study folder (default: a temporary one)")
    ap.add_argument("--figure", default=str(ROOT / "docs" / "img" / "recovery.png"),
                    help="where the report's recovery.png is copied ('' for nowhere)")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_patients_"))
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    cmd, real_cli = study_command(a, out, env)
    if not real_cli:
        print("bench_patients: the command line has no `study --patients` yet: running "
              "bullet_therapy.study.run.run_study in a subprocess with the same options")
    t0 = time.perf_counter()
    # stderr (the progress bar) is shown as it runs: this takes minutes
    r = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(f"bench_patients: the study failed (exit {r.returncode})")
        return r.returncode
    print(r.stdout.strip())
    report = out / "report"
    t1 = time.perf_counter()
    ra = subprocess.run(command() + ["analyze", str(out), "--out", str(report)], cwd=ROOT, env=env,
                        stdout=subprocess.PIPE, text=True)
    wall_a = time.perf_counter() - t1
    if ra.returncode != 0:
        print(f"bench_patients: analyze failed (exit {ra.returncode})")
        return ra.returncode
    text = (report / "recovery.md").read_text(encoding="utf-8")
    print("\n" + text.split("\n\nRecovery error:")[0].split("\n", 2)[2])
    rows = read_csv(report / "recovery_tasks.csv")
    met = all(row["target"] == "met" for row in rows)
    for row in rows:
        print(f"task {row['task']}: all corrections together close {100 * float(row['all_share'] or 'nan'):.0f} % "
              f"of the gap ({row['all_verdict']}; {row['all_n_over']} of {row['all_n']} trials below their "
              f"floor): target {row['target']}")
    print(f"target (>= 50 % on every task, no over-correction): {'met' if met else 'NOT met'}")
    trials = read_csv(report / "recovery.csv")
    uncal = sum(t["twin_calibrated"] == "no" for t in trials)
    if uncal:
        print(f"note: {uncal} of {len(trials)} calibrated twins ran without a calibration (gh_calibration "
              "null): the GH step is the raw trial again")
    print(f"wall time: study {wall:.1f} s ({wall / 60:.2f} min, --jobs {a.jobs}, {os.cpu_count()} cores), "
          f"analyze {wall_a:.1f} s; study folder {out}")
    if a.figure:
        target = Path(a.figure)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(report / "recovery.png", target)
        print(f"figure: {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
