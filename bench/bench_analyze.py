"""The fixed cost of ``bullet-therapy analyze`` and how often it draws each map.

    python bench/bench_analyze.py [--out DIR] [--repeats 5] [--baseline CHECKOUT]

Makes two small simulated studies with ``bullet-therapy study`` (under ``--out``, reused when
they are there; a temporary folder otherwise): 1 participant x 1 repetition x task A (1
trial) and 2 participants x 2 repetitions x tasks A, B (8 trials). After one untimed run
(bytecode compiled, files in the page cache: ``PYTHONDONTWRITEBYTECODE`` is dropped, as an
installed package has its bytecode), it runs ``bullet-therapy analyze STUDY --out REPORT`` on
each (a subprocess, as a user would) ``--repeats`` times, interleaved, and prints per study
the median wall time and CPU time (user + system), the fixed cost (the intercept of the
median against the number of trials; the 1-trial study's own time is the other reading) and
the cost per trial. Then, from one more run per study in a fresh interpreter with a counting
wrapper around ``DiscomfortMap.from_samples`` (what every map drawn from samples goes
through: the compensated copies, the perfect participant's map, a patient's ideal map), how
many maps were drawn and how many distinct ones (by content: states, intensities, grid,
widths). For context it also prints the bare cost of starting Python and of ``python -c
"import matplotlib.pyplot"``. Target (issue 16): fixed cost <= 1.5 s, every distinct map
drawn once.

``--baseline CHECKOUT``: another copy of the code (a folder holding ``run_app.py`` and
``bullet_therapy/``, e.g. a copy taken before a change) timed side by side in the same run,
its runs interleaved with this checkout's so that both see the same load; the tables
(``.csv``, ``.md``) both write are compared byte for byte.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (name, participants, repetitions, tasks)
STUDIES = (("1x1xA", 1, 1, "A"), ("2x2xA,B", 2, 2, "A,B"))

#: Run in a fresh interpreter with the checkout first on sys.path: analyze in-process, every
#: call of DiscomfortMap.from_samples counted by the content it draws.
COUNT = r"""
import collections, hashlib, io, json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import inspect
try:
    from bullet_therapy.analysis.analyze import analyze
except ImportError:                 # a checkout from before the packages (--baseline)
    from bullet_therapy.analysis import analyze
from bullet_therapy.discomfort_map import DiscomfortMap
calls = collections.Counter()
build = DiscomfortMap.from_samples.__func__
def counted(cls, alpha_deg, intensity, resolution_deg=4.0, widths_deg=(60.0, 25.0, 25.0)):
    h = hashlib.sha256()
    for a in (alpha_deg, intensity):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(repr((float(resolution_deg), tuple(float(w) for w in widths_deg))).encode())
    calls[h.hexdigest()] += 1
    return build(cls, alpha_deg, intensity, resolution_deg, widths_deg)
DiscomfortMap.from_samples = classmethod(counted)
quiet = {"stream": io.StringIO()} if "stream" in inspect.signature(analyze).parameters else {}
analyze(sys.argv[2], sys.argv[3], **quiet)
print(json.dumps(sorted(calls.values())))
"""


def _env():
    # PYTHONDONTWRITEBYTECODE would recompile the checkout's modules on every run: an
    # installed bullet-therapy has its bytecode compiled, and so does any ordinary checkout.
    drop = ("DISPLAY", "PYTHONPATH", "PYTHONDONTWRITEBYTECODE")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env["MPLBACKEND"] = "Agg"
    return env


def make_study(folder, participants, repetitions, tasks):
    """The study under ``folder`` (made, or resumed: kept trials are not run again)."""
    cmd = [sys.executable, str(ROOT / "run_app.py"), "study", "--participants", str(participants),
           "--repetitions", str(repetitions), "--tasks", tasks, "--out", str(folder), "--seed", "0",
           "--audio", "none", "--jobs", "1"]
    r = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        raise SystemExit(f"bench_analyze: the study {folder} failed (exit {r.returncode})")


def time_analyze(checkout, study, report):
    """Wall and CPU time (user + system) of one ``analyze`` run, and the number of trials it
    says it analysed."""
    cmd = [sys.executable, str(Path(checkout) / "run_app.py"), "analyze", str(study), "--out", str(report)]
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=checkout, env=_env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        raise SystemExit(f"bench_analyze: analyze {study} failed (exit {r.returncode})")
    m = re.search(r": (\d+) trial\(s\)", r.stdout)
    return wall, cpu, int(m.group(1)) if m else -1


def count_maps(checkout, study, report):
    """(maps drawn, distinct maps, most draws of one map) in one analyze run."""
    r = subprocess.run([sys.executable, "-c", COUNT, str(checkout), str(study), str(report)],
                       cwd=checkout, env=_env(), capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        raise SystemExit(f"bench_analyze: the counting run on {study} failed (exit {r.returncode})")
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    return sum(counts), len(counts), max(counts, default=0)


def bare(code, repeats):
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=_env(), check=True)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def fit_line(xs, ys):
    """Least-squares intercept and slope of ys against xs."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0
    return my - slope * mx, slope


def tables(report):
    return {p.relative_to(report).as_posix(): p.read_bytes()
            for p in sorted(report.rglob("*")) if p.suffix in (".csv", ".md")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="folder of the studies and reports (default: a temporary one)")
    ap.add_argument("--repeats", type=int, default=5, help="analyze runs per study and checkout (median)")
    ap.add_argument("--baseline", default=None, help="another checkout to time side by side")
    a = ap.parse_args(argv)
    if a.repeats < 3:
        ap.error("--repeats: at least 3 (the figures are medians)")
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    checkouts = [("this checkout", ROOT)]
    if a.baseline:
        b = Path(a.baseline).resolve()
        if not (b / "run_app.py").is_file():
            ap.error(f"--baseline: no run_app.py in {b}")
        checkouts.insert(0, ("baseline", b))
    for name, p, k, tasks in STUDIES:
        make_study(base / name, p, k, tasks)
    walls = {(c, s[0]): [] for c, _ in checkouts for s in STUDIES}
    cpus = {key: [] for key in walls}
    n_trials = {}
    for c, root in checkouts:           # untimed: bytecode compiled, files in the page cache
        time_analyze(root, base / STUDIES[0][0], base / f"report-{c.split()[0]}-warm-up")
    for _ in range(a.repeats):
        for name, *_ in STUDIES:
            for c, root in checkouts:
                w, cpu, n = time_analyze(root, base / name, base / f"report-{c.split()[0]}-{name}")
                walls[(c, name)].append(w)
                cpus[(c, name)].append(cpu)
                n_trials[name] = n
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"analyze, median of {a.repeats} runs each (load average {load:.2f}, {os.cpu_count()} cores):")
    print()
    print("| code | reading | " + " | ".join(f"{n} ({n_trials[n]} trial(s))" for n, *_ in STUDIES)
          + " | fixed cost (intercept) | per trial |")
    print("|---|---|" + "---|" * len(STUDIES) + "---|---|")
    xs = [n_trials[n] for n, *_ in STUDIES]
    for c, _ in checkouts:
        for reading, runs in (("wall", walls), ("CPU", cpus)):
            med = [statistics.median(runs[(c, n)]) for n, *_ in STUDIES]
            intercept, slope = fit_line(xs, med)
            print(f"| {c} | {reading} | " + " | ".join(f"{m:.2f} s" for m in med)
                  + f" | {intercept:.2f} s | {slope:.3f} s |")
    print()
    print("maps drawn from samples in one analyze run: drawn / distinct (most draws of one map)")
    for c, root in checkouts:
        drawn = [count_maps(root, base / n, base / f"count-{c.split()[0]}-{n}") for n, *_ in STUDIES]
        print(f"  {c}: " + "; ".join(f"{n}: {d} / {u} ({mx})" for (n, *_), (d, u, mx) in zip(STUDIES, drawn)))
    print()
    one = STUDIES[0][0]
    print(f"fixed cost = the intercept; the 1-trial study's wall time ({one}) is the other reading. "
          "Target <= 1.5 s, each distinct map drawn once.")
    if a.baseline:
        for name, *_ in STUDIES:
            old, new = tables(base / f"report-baseline-{name}"), tables(base / f"report-this-{name}")
            same = old.keys() == new.keys() and all(old[k] == new[k] for k in old)
            print(f"tables of {name}: {len(new)} .csv/.md file(s), "
                  f"{'byte-identical to the baseline' if same else 'DIFFERENT from the baseline'}")
    print(f"for context: python -c pass {bare('pass', a.repeats):.2f} s, "
          f"python -c 'import matplotlib.pyplot' {bare('import matplotlib.pyplot', a.repeats):.2f} s "
          f"(medians of {a.repeats})")
    print(f"studies and reports in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
