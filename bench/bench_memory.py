"""Memory over a long trial: a two-hour headless trial (accelerated), RSS sampled as it runs.

    python bench/bench_memory.py [--hours 2]

Runs free mode (the compliant functionality test: the simulated person moves their own arm,
the robot estimates, the simulated participant presses) for the given simulated time through
the real session loop with its journal, and prints the process's resident memory every
simulated 10 minutes, the size of the in-memory log and of the journal on disk.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_therapy.devices.inputs.base import SimInput  # noqa: E402
from bullet_therapy.trials.loop import TrialLoop  # noqa: E402
from bullet_therapy.trials.spec import TrialSpec, session_config  # noqa: E402
from bullet_therapy.tasks import load_task  # noqa: E402
from bullet_therapy.trials.trial import JournalRecorder  # noqa: E402
from bullet_therapy.sim.world import TherapyWorld  # noqa: E402


def rss_mb():
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os
    return pages * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    a = ap.parse_args(argv)
    seconds = a.hours * 3600
    with tempfile.TemporaryDirectory() as out:
        world = TherapyWorld(side="left")
        task = load_task("free")
        loop = TrialLoop(task, world, SimInput(), session_config(TrialSpec(duration_s=seconds), task, None),
                         recorder=JournalRecorder(out))
        loop.begin()
        print(f"{'sim time':>10s} {'wall':>8s} {'RSS MB':>8s} {'log MB':>8s} {'journal MB':>11s}")
        t0 = time.perf_counter()
        base = rss_mb()
        next_report = 0.0
        while not loop.done:
            loop.advance(1000)
            if loop.t >= next_report:
                log_mb = sum(v.nbytes for v in loop._log._data.values()) / 2 ** 20
                j_mb = loop.recorder.path.stat().st_size / 2 ** 20
                print(f"{loop.t / 60:8.0f} min {time.perf_counter() - t0:7.0f}s {rss_mb():8.1f} "
                      f"{log_mb:8.1f} {j_mb:11.1f}",
                      flush=True)
                next_report += 600
        world.close()
        wall = time.perf_counter() - t0
        print(f"{seconds / 3600:g} h simulated in {wall / 60:.1f} min (real-time factor {seconds / wall:.1f}x); "
              f"RSS {base:.0f} MB at the start, {rss_mb():.0f} MB at the end; "
              f"{loop.k:,} samples logged")


if __name__ == "__main__":
    main()
