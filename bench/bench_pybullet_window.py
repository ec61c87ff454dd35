"""PyBullet's own 3-D window and the operator window's 3-D renderers, measured.

    python bench/bench_pybullet_window.py [--task A] [--frames 40]

1. The 3-D view's renderers (``world.camera_image`` at 320 x 240, no display): TinyRenderer
   and PyBullet's OpenGL renderer in an EGL context, median and 90th percentile ms a frame.
2. PyBullet's window (``trial --headless --pybullet-gui``) on a private Xvfb with GLX (Mesa's
   software OpenGL): the window's own frame rate, read from Mesa's Gallium HUD
   (``GALLIUM_HUD=fps`` with ``GALLIUM_HUD_DUMP_DIR``: the driver's count of presented
   frames, written every half second; PyBullet's example browser reports none), and the
   trial's real-time factor from its summary line; beside it the same trial paced to the wall
   clock without the window (``--realtime``).
Needs: xvfb, libgl1-mesa-dri, libegl1 + libegl-mesa0 (all in .ci/run).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def command():
    return [sys.executable, str(ROOT / "run_app.py")]


def renderer_costs(frames):
    """{renderer name: per-frame seconds} for the 3-D view's renderers."""
    from bullet_therapy.sim.world import TherapyWorld

    out = {}
    for choice in ("tiny", "egl"):
        w = TherapyWorld(renderer=choice)
        try:
            w.camera_image()                       # the first frame builds the GL state
            ts = []
            for _ in range(frames):
                t0 = time.perf_counter()
                w.camera_image()
                ts.append(time.perf_counter() - t0)
            out[w.renderer] = np.array(ts)
        finally:
            w.close()
    return out


def run_trial(task, out, extra, env):
    """Run one trial; (wall s, real-time factor from the summary line, stderr)."""
    t0 = time.perf_counter()
    r = subprocess.run(command() + ["trial", "--headless", "--task", task, "--audio", "none",
                                    "--out", str(out)] + extra,
                       capture_output=True, text=True, env=env, timeout=1800)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"trial {' '.join(extra)} failed ({r.returncode}): {r.stderr[-600:]}")
    m = re.search(r"real-time factor ([0-9.]+)x", r.stdout)
    return wall, float(m.group(1)) if m else float("nan"), r.stderr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="A")
    ap.add_argument("--frames", type=int, default=40)
    a = ap.parse_args(argv)

    print("3-D view renderers, 320 x 240, no display:")
    for name, ts in renderer_costs(a.frames).items():
        print(f"  {name:32s} median {1000 * np.median(ts):6.1f} ms   p90 {1000 * np.percentile(ts, 90):6.1f} ms"
              f"   ({len(ts)} frames)")

    from tools.xserver import start_xvfb, stop

    proc, display = start_xvfb("-screen", "0", "1280x1024x24", "+extension", "GLX", "+render")
    if proc is None:
        raise SystemExit(display)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            hud = Path(tmp) / "hud"
            hud.mkdir()
            env = dict(os.environ, DISPLAY=display, GALLIUM_HUD="fps", GALLIUM_HUD_DUMP_DIR=str(hud),
                       PYTHONPATH=str(ROOT))
            wall_w, rtf_w, _ = run_trial(a.task, Path(tmp) / "win", ["--pybullet-gui"], env)
            dump = hud / "fps"
            fps = np.array([float(x) for x in dump.read_text().split()]) if dump.exists() else np.array([])
            plain = {k: v for k, v in env.items() if not k.startswith("GALLIUM")}
            wall_p, rtf_p, _ = run_trial(a.task, Path(tmp) / "plain", ["--realtime"], plain)
    finally:
        stop(proc)
    print(f"\nTask {a.task} on Xvfb (Mesa llvmpipe, {os.cpu_count()} cores):")
    print(f"  {'':28s} {'wall s':>8s} {'real-time factor':>17s} {'window fps (median, p10, p90)':>32s}")
    if len(fps):
        f = f"{np.median(fps):.1f}, {np.percentile(fps, 10):.1f}, {np.percentile(fps, 90):.1f} ({len(fps)} readings)"
    else:
        f = "no HUD readings (not a Gallium driver?)"
    print(f"  {'with PyBullet window':28s} {wall_w:8.1f} {rtf_w:16.2f}x {f:>32s}")
    print(f"  {'paced, no window':28s} {wall_p:8.1f} {rtf_p:16.2f}x {'':>32s}")


if __name__ == "__main__":
    main()
