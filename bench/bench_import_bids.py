"""Peak memory of ``import-bids`` on a big dataset, against issue 21's bound.

    python bench/bench_import_bids.py [--rows 2000000] [--before /work/main]

Builds one session of ``--rows`` samples (every channel: the estimated, true and reference
states, the input, the reference and felt intensities; random full-precision floats, so each
number is written with all its digits), exports it with ``export --bids``, then imports it in a
fresh Python process that reports its own peak resident memory (``resource.getrusage``,
``ru_maxrss``) and its time. The bound (issue 21 item 6): peak <= 3 x the restored session's
arrays + 200 MB. ``--before DIR`` also imports with the checkout in DIR (e.g. the code before
the streaming reader) for comparison.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bullet_therapy.storage.bids_export import export_bids  # noqa: E402
from bullet_therapy.storage.session_file import empty_arrays, example_metadata, read_session, write_session  # noqa: E402

_CHILD = """
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
from bullet_therapy.storage.bids_export import import_bids
t0 = time.perf_counter()
done = import_bids(sys.argv[2], sys.argv[3])
hwm = [int(x.split()[1]) / 1024 for x in open("/proc/self/status") if x.startswith("VmHWM:")]
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"seconds": time.perf_counter() - t0, "peak_mb": peak,
                  "hwm_mb": hwm[0] if hwm else None, "files": [str(p) for p in done]}))
"""


def _session(path, rows):
    rng = np.random.default_rng(0)
    a = empty_arrays(np.arange(-90, 91, 4.0), np.arange(-20, 161, 4.0), np.arange(0, 145, 4.0), n=rows)
    a["t"] = np.arange(rows) * 0.01
    for k in ("alpha_hat_deg", "alpha_true_deg", "alpha_ref_deg"):
        a[k] = rng.uniform(-90, 150, (rows, 3))
    for k in ("intensity", "reference_intensity", "felt_intensity"):
        a[k] = rng.uniform(0, 1, rows)
    a["map"] = rng.uniform(0, 1, a["map"].shape)
    return write_session(path, a, example_metadata(participant="01", task="A", run=1))


def _import(checkout, ds, out):
    r = subprocess.run([sys.executable, "-c", _CHILD, str(checkout), str(ds), str(out)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise SystemExit(f"import failed ({checkout}):\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2_000_000, help="samples of the session (default 2,000,000)")
    ap.add_argument("--before", default=None, metavar="DIR", help="also import with the checkout in DIR")
    ap.add_argument("--build", default=None, metavar="DIR", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.build:                      # in a child, so that this process stays small (see below)
        (Path(a.build) / "src").mkdir()
        export_bids(_session(Path(a.build) / "src" / "sub-01_task-A_run-1.npz", a.rows), Path(a.build) / "ds")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # Linux carries a process's peak RSS across fork and exec: the importing child would
        # report this process's size if this process had built the dataset itself.
        subprocess.run([sys.executable, __file__, "--build", str(tmp), "--rows", str(a.rows)], check=True)
        src = tmp / "src" / "sub-01_task-A_run-1.npz"
        tsv_mb = sum(p.stat().st_size for p in (tmp / "ds").rglob("*.tsv")) / 1e6
        motion_mb = sum(p.stat().st_size for p in (tmp / "ds").rglob("*_motion.tsv")) / 1e6
        print(f"dataset: {a.rows:,} samples, {tsv_mb:.0f} MB of TSV ({motion_mb:.0f} MB the motion table)")
        got = _import(ROOT, tmp / "ds", tmp / "back")
        restored = read_session(got["files"][0])
        arrays_mb = sum(np.asarray(v).nbytes for v in restored.arrays.values()) / 2 ** 20
        same = all(np.array_equal(np.asarray(restored.arrays[k]), np.asarray(read_session(src).arrays[k]),
                                  equal_nan=True) for k in restored.arrays)
        bound = 3 * arrays_mb + 200
        verdict = "within" if got["peak_mb"] <= bound else "BEYOND"
        print(f"restored arrays {arrays_mb:.0f} MiB; bound 3 x {arrays_mb:.0f} + 200 = {bound:.0f} MiB")
        print(f"import-bids (this checkout): peak {got['peak_mb']:.0f} MiB (VmHWM {got['hwm_mb']:.0f} MiB), "
              f"{got['seconds']:.1f} s "
              f"({verdict} the bound; arrays bit for bit the same: {same})")
        if a.before:
            old = _import(Path(a.before), tmp / "ds", tmp / "back_before")
            print(f"import-bids ({a.before}): peak {old['peak_mb']:.0f} MiB (VmHWM {old['hwm_mb']:.0f} MiB), "
                  f"{old['seconds']:.1f} s")
        return 0 if verdict == "within" and same else 1


if __name__ == "__main__":
    sys.exit(main())
