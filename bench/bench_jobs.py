"""How well a study uses a second core: ``study --jobs 2`` against ``--jobs 1``, and the ceiling.

    python bench/bench_jobs.py [--participants 4] [--repetitions 2] [--tasks A,B,C] [--repeats 2]

Runs the same study (the real command line, into fresh folders, ``--audio none``) with
``--jobs 1`` and with ``--jobs 2``, alternating, ``--repeats`` times each, and prints the
median wall times and their ratio (the scaling). The ceiling is what this machine gives two
independent processes: two plain ``trial --headless --task A`` one after the other against
side by side, in the same run. The deterministic start-up IK (`bullet_therapy.sim.ik_cache`) is
warm for every run (a shared cache folder filled once, untimed), as it is on a machine that
has run a trial of these tasks before; ``--cold`` gives every run an empty one instead.

Target (issue 16): ``--jobs 2`` >= 1.6x over ``--jobs 1``.
"""

from __future__ import annotations

import argparse
import os
from statistics import median
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _cmd(*args):
    return [sys.executable, str(ROOT / "run_app.py"), *args]


def _timed(cmds, env):
    """Start every command at once; wall time until the last one ends."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for c in cmds]
    for c, pr in zip(cmds, procs):
        _, err = pr.communicate()
        if pr.returncode != 0:
            sys.stderr.write(err.decode(errors="replace")[-2000:])
            raise SystemExit(f"bench_jobs: {' '.join(c[2:5])} failed (exit {pr.returncode})")
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=4)
    ap.add_argument("--repetitions", type=int, default=2)
    ap.add_argument("--tasks", default="A,B,C")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--cold", action="store_true", help="an empty IK cache for every run")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_jobs_") as tmp:
        tmp = Path(tmp)
        base = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
        warm = dict(base, BULLET_THERAPY_CACHE=str(tmp / "cache"))
        n_runs = [0]

        def env():
            if not a.cold:
                return warm
            n_runs[0] += 1
            return dict(base, BULLET_THERAPY_CACHE=str(tmp / f"cache{n_runs[0]}"))

        if not a.cold:
            for task in a.tasks.split(","):
                _timed([_cmd("trial", "--headless", "--task", task, "--audio", "none", "--out", str(tmp / "fill"))],
                       warm)

        def study(jobs, r):
            out = tmp / f"study_j{jobs}_{r}"
            return _cmd("study", "--participants", str(a.participants), "--repetitions", str(a.repetitions),
                        "--tasks", a.tasks, "--seed", "0", "--audio", "none", "--jobs", str(jobs), "--out", str(out))

        def trial(name):
            return _cmd("trial", "--headless", "--task", "A", "--audio", "none", "--out", str(tmp / name))

        rows = {"j1": [], "j2": [], "seq": [], "par": []}
        for r in range(a.repeats):
            rows["j1"].append(_timed([study(1, r)], env()))
            rows["j2"].append(_timed([study(2, r)], env()))
            rows["seq"].append(_timed([trial(f"s{r}a")], env()) + _timed([trial(f"s{r}b")], env()))
            rows["par"].append(_timed([trial(f"p{r}a"), trial(f"p{r}b")], env()))
            print(f"  repeat {r + 1}/{a.repeats}: --jobs 1 {rows['j1'][-1]:.1f} s, --jobs 2 {rows['j2'][-1]:.1f} s, "
                  f"two trials one after the other {rows['seq'][-1]:.1f} s, side by side {rows['par'][-1]:.1f} s",
                  file=sys.stderr)
    j1, j2, seq, par = (median(rows[k]) for k in ("j1", "j2", "seq", "par"))
    print(f"study {a.participants} x {a.repetitions} x {a.tasks} (+ familiarisation), IK cache "
          f"{'cold' if a.cold else 'warm'}, {a.repeats} runs each, medians, {os.cpu_count()} cores:")
    print(f"  --jobs 1 {j1:.1f} s, --jobs 2 {j2:.1f} s: scaling {j1 / j2:.2f}x (target >= 1.6x)")
    print(f"  ceiling: two plain trials of task A one after the other {seq:.2f} s, side by side {par:.2f} s: "
          f"{seq / par:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
