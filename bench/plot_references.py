"""The default tasks' reference maps and what a participant hears along each path.

    python bench/plot_references.py [--out docs/img/references.png]

Top row: each task's reference map (the PE x SE layer at AR = 0, interpolated between the
AR = -2 and +2 grid layers) with its path and numbered phases. Bottom row: the reference
intensity along the recorded path of a real trial (``bench/data/path-*.npz``) against time,
next to the exact clouds evaluated at the same states (the grid's interpolation loss is the
gap between the two).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bullet_therapy.analysis.figures import draw_path, extent, pyplot  # noqa: E402
from bullet_therapy.discomfort_map import interpolate_layer  # noqa: E402
from bullet_therapy.tasks import load_task, trilinear  # noqa: E402
from fit_participant import load_path  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "references.png"))
    args = ap.parse_args(argv)
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.2), constrained_layout=True,
                             gridspec_kw={"height_ratios": [1.6, 1]})
    for j, name in enumerate("ABC"):
        task = load_task(name)
        ref = task.reference_map()
        ar, pe, se = ref.axes
        layer = interpolate_layer(ref.values, ar, 0.0)
        t, alpha = load_path(name)
        ax = axes[0, j]
        im = ax.imshow(layer.T, origin="lower", extent=extent(pe, se), cmap="hot", vmin=0, vmax=1,
                       interpolation="bilinear", aspect="auto")
        draw_path(ax, task.alpha_ref(t), 0.01)
        ax.set_xlim(-10, 110)
        ax.set_ylim(70, 135)
        peaks = ", ".join(f"{c.intensity:g}" for c in task.clouds)
        ax.set_title(f"{name}: reference, layer AR = 0 (peaks {peaks})", fontsize=10)
        ax.set_xlabel("PE (deg)")
        ax.set_ylabel("SE (deg)")
        ax = axes[1, j]
        ax.plot(t, trilinear(ref.values, ref.axes, alpha), color="tab:blue", lw=1.5,
                label="i_ref heard (grid, trilinear)")
        ax.plot(t, task.cloud_field(alpha), color="grey", lw=1.0, ls="--", label="the clouds, exact")
        ax.axhline(0.3, color="tab:green", lw=0.8, ls=":", label="0.3: a region crossing")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(t[0], t[-1])
        ax.set_xlabel("time (s)")
        if j == 0:
            ax.set_ylabel("reference intensity")
            ax.legend(fontsize=8, loc="upper right")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="discomfort")
    fig.suptitle("Default references: one cloud per region on the path, sigma [15, 6.25, 6.25] deg; "
                 "the path of a real trial (left arm)", fontsize=11)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
