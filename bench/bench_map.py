"""Benchmark: DiscomfortMap.update against the dense formula on the whole grid.

    python bench/bench_map.py [--strict]

For the 4 deg and 1 deg grids: the median wall time of one `DiscomfortMap.update` call

- "realistic": states uniform over the range of motion, intensities uniform in (0, 1];
- "worst i=1": intensity 1 (the widest cloud) at states far enough inside the grid that the
  cloud's box is never clipped by the grid's edges;

and the median time of one dense update on the same grid in the same run, on the same
samples: the map's formula (DESIGN.md section 2) evaluated on every cell over precomputed
meshgrid arrays (one exp of the summed quadratic, the fastest plain dense form), then
``np.maximum(I, f, out=I)``. The dense form is slowest for small intensities (its exp
underflows over most of the grid) and fastest at i = 1, so the 50x verdict is taken against
the faster of the two dense medians. Each call is timed on its own, with the garbage
collector off. The dense maps built during the timing are compared cell by cell with the
fast map built from the same samples, as a sanity check.

Targets (DESIGN.md section 2, bench only): realistic median at 4 deg at least 50x faster
than dense and at most 20 us; at most 1 ms at 1 deg. ``--strict`` exits 1 on a MISS.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bullet_therapy.discomfort_map import (  # noqa: E402
    RANGES_DEG, WIDTHS_DEG, DiscomfortMap, grid_axes)

# (resolution, realistic updates, worst-case updates, dense updates)
PLAN = ((4.0, 5000, 2000, 300), (1.0, 1000, 300, 12))
TARGET_RATIO_4DEG = 50.0
TARGET_US = {4.0: 20.0, 1.0: 1000.0}
# Half-width of the box of an i = 1 cloud, so that worst-case centres keep it whole.
REACH_DEG = tuple(w / 4.0 * np.sqrt(2.0 * np.log(1e4)) for w in WIDTHS_DEG)


def time_each(fn, args):
    """Median and all times, in microseconds, of fn(*a) for a in args, each call timed alone."""
    ts = np.empty(len(args))
    clock = time.perf_counter
    gc.disable()
    try:
        for k, a in enumerate(args):
            t0 = clock()
            fn(*a)
            ts[k] = clock() - t0
    finally:
        gc.enable()
    return float(np.median(ts)) * 1e6


class Dense:
    """The map's formula evaluated on every cell of the grid, the straightforward way."""

    def __init__(self, resolution_deg):
        self.grid = np.meshgrid(*grid_axes(resolution_deg), indexing="ij")
        self.values = np.zeros(self.grid[0].shape)
        self.w4 = np.asarray(WIDTHS_DEG) / 4.0

    def update(self, alpha, i):
        if not i > 0.0:
            return
        s = i * self.w4
        ar, pe, se = self.grid
        f = i * np.exp(-0.5 * (((ar - alpha[0]) / s[0]) ** 2
                               + ((pe - alpha[1]) / s[1]) ** 2
                               + ((se - alpha[2]) / s[2]) ** 2))
        np.maximum(self.values, f, out=self.values)


def states(rng, n, margin=(0.0, 0.0, 0.0)):
    lo = np.array([r[0] + m for r, m in zip(RANGES_DEG, margin)])
    hi = np.array([r[1] - m for r, m in zip(RANGES_DEG, margin)])
    return rng.uniform(lo, hi, size=(n, 3))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(20240607)
    rows = []
    checks = []
    t_start = time.perf_counter()
    for res, n_real, n_worst, n_dense in PLAN:
        alpha = states(rng, n_real)
        inten = 1.0 - rng.uniform(0.0, 1.0, n_real)  # (0, 1]
        real_args = list(zip(alpha, inten.tolist()))  # numpy (3,) states, as a live loop has them

        # Warm up both paths (first calls fault pages in and fill caches).
        warm = DiscomfortMap(res)
        for a, i in real_args[:50]:
            warm.update(a, i)

        fast = DiscomfortMap(res)
        t_real = time_each(fast.update, real_args)

        worst_alpha = states(rng, n_worst, margin=REACH_DEG)
        fast_worst = DiscomfortMap(res)
        t_worst = time_each(fast_worst.update, [(a, 1.0) for a in worst_alpha])

        dense = Dense(res)
        dense.update(real_args[0][0], 1.0)
        dense.values[...] = 0.0
        t_dense = time_each(dense.update, real_args[:n_dense])
        # The dense formula is slower for small i (its exp underflows over most of the
        # grid); i = 1 is its fastest case, timed too for a conservative ratio.
        t_dense_worst = time_each(Dense(res).update, [(a, 1.0) for a in worst_alpha[:n_dense]])

        # Sanity: the dense maps equal the fast map over the same samples.
        ref = DiscomfortMap(res)
        for a, i in real_args[:n_dense]:
            ref.update(a, i)
        checks.append((res, n_dense, float(np.abs(ref.values - dense.values).max())))

        rows.append((res, "realistic", n_real, t_real, t_dense, min(t_dense, t_dense_worst)))
        rows.append((res, "worst i=1", n_worst, t_worst, t_dense_worst, t_dense_worst))

    elapsed = time.perf_counter() - t_start
    print(f"DiscomfortMap.update benchmark  (numpy {np.__version__}, "
          f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs)")
    print()
    head = (f"{'grid':>5} {'cells':>9}  {'case':<10} {'updates':>7} {'median us':>10} "
            f"{'dense us':>10} {'speed-up':>9} {'vs fastest dense':>16}  "
            f"{'target':<22} verdict")
    print(head)
    print("-" * len(head))
    missed = False
    for res, case, n, t, td, td_min in rows:
        cells = int(np.prod([len(a) for a in grid_axes(res)]))
        ratio = td / t
        ratio_min = td_min / t
        limit = TARGET_US[res]
        if case == "realistic":
            if res == 4.0:
                target = f">= {TARGET_RATIO_4DEG:.0f}x, <= {limit:.0f} us"
                ok = ratio_min >= TARGET_RATIO_4DEG and t <= limit
            else:
                target = f"<= {limit / 1000:.0f} ms"
                ok = t <= limit
            verdict = "PASS" if ok else "MISS"
            missed |= not ok
        else:
            target = "(info, worst case)"
            verdict = "-"
        print(f"{res:>4g}d {cells:>9,}  {case:<10} {n:>7} {t:>10.1f} {td:>10.1f} {ratio:>8.1f}x "
              f"{ratio_min:>15.1f}x  {target:<22} {verdict}")
    print()
    print("dense us: the dense formula on the same samples. vs fastest dense: against the")
    print("smaller of the two dense medians (i = 1 is the dense formula's fastest case);")
    print("the 50x verdict uses that one.")
    for res, n, err in checks:
        print(f"check {res:g} deg: max |fast - dense| over {n} samples = {err:.1e} (bound 1e-3)")
    print(f"total {elapsed:.1f} s")
    print("ALL TARGETS PASS" if not missed else "SOME TARGET MISSED")
    return 1 if (missed and args.strict) else 0


if __name__ == "__main__":
    sys.exit(main())
