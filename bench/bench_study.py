"""Wall time of a whole simulated study through the real command line.

    python bench/bench_study.py [--participants 10] [--repetitions 5] [--tasks A,B,C]
                                [--jobs 2] [--seed 0] [--out DIR] [--analyze]

Runs ``bullet-therapy study`` (a subprocess, as a user would) into a fresh folder (a
temporary one unless ``--out`` is given: then re-running resumes it) and prints the wall
time, the trials per second and the simulated seconds per wall second; ``--analyze`` also
runs ``bullet-therapy analyze`` on it and prints its Table I. Target for the paper's
cohort (10 participants x 5 repetitions x tasks A, B, C, plus familiarisation) with
``--jobs 2``: under 5 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bullet_therapy.study.manifest import read_manifest  # noqa: E402


def command():
    """How to run ``bullet-therapy`` from this checkout."""
    return [sys.executable, str(ROOT / "run_app.py")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=10)
    ap.add_argument("--repetitions", type=int, default=5)
    ap.add_argument("--tasks", default="A,B,C")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="study folder (default: a temporary one)")
    ap.add_argument("--analyze", action="store_true", help="also run analyze and print Table I")
    a = ap.parse_args(argv)
    tmp = None
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_study_"))
    if not a.out:
        tmp = out
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    cmd = command() + ["study", "--participants", str(a.participants),
           "--repetitions", str(a.repetitions), "--tasks", a.tasks, "--out", str(out),
           "--seed", str(a.seed), "--jobs", str(a.jobs), "--audio", "none"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        print(f"bench_study: the study failed (exit {r.returncode})")
        return r.returncode
    manifest = read_manifest(out)          # the plan plus study.jsonl's one line per trial
    done = [e for e in manifest["trials"].values() if e.get("status") == "done"]
    sim_s = sum(e.get("n_samples", 0) for e in done) * 0.01
    trial_wall = sum(e.get("wall_s", 0.0) for e in done)
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"study {a.participants} x {a.repetitions} x {a.tasks} (+ familiarisation), --jobs {a.jobs}: "
          f"{len(done)} trials, {sim_s:.0f} s simulated")
    print(f"wall time {wall:.1f} s ({wall / 60:.2f} min; target < 5 min), {len(done) / wall:.2f} trials/s, "
          f"{sim_s / wall:.1f} simulated s per wall s; trials' own time {trial_wall:.0f} s "
          f"(load average at the end {load:.2f}, {os.cpu_count()} cores)")
    print(r.stdout.strip())
    if a.analyze:
        report = out / "report"
        t1 = time.perf_counter()
        ra = subprocess.run(command() + ["analyze", str(out), "--out", str(report)],
                            cwd=ROOT, env=env, capture_output=True, text=True)
        print(f"analyze: exit {ra.returncode} in {time.perf_counter() - t1:.1f} s")
        if ra.returncode == 0:
            print((report / "table1.md").read_text())
        else:
            sys.stderr.write(ra.stderr)
    if tmp is not None and not a.analyze:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    elif tmp is not None:
        print(f"(study and report kept in {tmp})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
