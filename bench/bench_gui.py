#!/usr/bin/env python3
"""Bench of the operator GUI with the physics at 1 kHz in real time.

    python bench/bench_gui.py                 # about 2 x 40 s + 15 s
    python bench/bench_gui.py --minutes 5     # two 5-minute trials (drift over 5 min)

It opens the real windows (on $DISPLAY, or on a private Xvfb it starts itself when there is
no display or with --xvfb), runs a trial with the simulated participant on task A's path
driven back and forth until the time is up, and prints:

- redraw rate: panel frames per second, and how many times a second the map image was put
  (only when the map changed);
- physics lag behind the wall clock: each sample's lateness (wall time it was taken minus the
  wall time it was due), max, 99th percentile and median, the largest earliness (samples run
  ahead of a frame or a 3-D render), and the drift (mean lateness over the last 30 s minus the
  first 30 s);
- the same with the 3-D view off;
- input-to-screen latency: slider changes injected on the participant's slider (Tk events),
  timed until the participant's bar has drawn the new level, and until Tk has repainted it.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _die_with_parent():
    """In the Xvfb child (Linux): SIGTERM when the process that started it dies, so a test
    run killed half-way does not leave an X server behind."""
    try:
        import ctypes
        import signal
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except Exception:
        pass


def start_xvfb():
    for n in range(90, 400):
        if not (Path(f"/tmp/.X{n}-lock").exists() or Path(f"/tmp/.X11-unix/X{n}").exists()):
            break
    if shutil.which("Xvfb") is None:
        sys.exit("bench_gui: no display and no Xvfb (apt-get install xvfb)")
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_die_with_parent)
    for _ in range(100):
        if Path(f"/tmp/.X11-unix/X{n}").exists():
            break
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{n}"
    return proc


def bench_task(seconds, out_dir):
    """Task A's path and clouds, back and forth until ``seconds`` are filled."""
    from bullet_therapy.tasks import load_task

    a = load_task("A")
    start, end = a.waypoints_deg[0].tolist(), a.waypoints_deg[-1].tolist()
    leg = a.path_duration_s / max(a.n_phases, 1)
    n = max(1, int(seconds / leg + 0.999))
    wps = [start] + [end if k % 2 == 0 else start for k in range(n)]
    d = a.to_dict()
    d.update(name="bench", description="task A's path, back and forth (bench)", waypoints_deg=wps)
    d.pop("rom_deg", None)
    path = Path(out_dir) / "bench.json"
    path.write_text(json.dumps(d))
    return str(path)


def make_app(argv):
    import tkinter as tk

    from bullet_therapy.commands.cli import build_parser, spec_from_args
    from bullet_therapy.gui.operator_window import OperatorApp

    args = build_parser().parse_args(["gui", *argv])
    return OperatorApp(spec_from_args(args), root=tk.Tk(className="bullet_therapy"), autostart=args.autostart)


def run_trial(task, seconds, out_dir, camera=True):
    app = make_app(["--task", task, "--input", "sim", "--audio", "none", "--out", out_dir])
    app.setup.var_camera.set(camera)
    app.pump(0.3)
    app.start_trial()
    if app.state != "running":
        sys.exit(f"bench_gui: the trial did not start: {app.last_error}")
    loop = app.loop
    flush_times = []
    recorder = loop.recorder
    if recorder is not None:
        flush = recorder.flush

        def timed_flush(lp):
            t0 = time.perf_counter()
            flush(lp)
            flush_times.append(time.perf_counter() - t0)
        recorder.flush = timed_flush
    frames0, puts0, wall0 = app.frames.count, app.maps.map_view.image_puts, time.perf_counter()
    app.pump(seconds + 5, until=lambda: loop.t >= seconds or loop.done)
    wall = time.perf_counter() - wall0
    stats = app.driver.stats.summary()
    stats["fps"] = (app.frames.count - frames0) / wall
    stats["map_puts_per_s"] = (app.maps.map_view.image_puts - puts0) / wall
    stats["session_s"] = loop.t
    stats["wall_s"] = wall
    stats["camera_ms"] = 1000 * app.scheduler.cost["camera"] if camera else float("nan")
    stats["frame_ms"] = 1000 * app.scheduler.cost["frame"]
    stats["journal_max_s"] = max(flush_times) if flush_times else float("nan")
    work = app.driver.stats.tick_work
    stats["driver_work_max_s"] = max(work) if work else float("nan")
    app.quit()
    return stats


def run_latency(task, seconds, out_dir, camera=True, seed=1):
    """Slider changes injected at random moments; time until the bar shows them."""
    app = make_app(["--task", task, "--input", "slider", "--audio", "none", "--out", out_dir])
    app.setup.var_camera.set(camera)
    app.pump(0.3)
    app.start_trial()
    if app.state != "running":
        sys.exit(f"bench_gui: the trial did not start: {app.last_error}")
    bar, slider, root = app.participant.bar, app.participant.slider, app.root
    rng = random.Random(seed)
    drawn, painted = [], []
    pending = {}

    def on_drawn(value):
        if "level" in pending and abs(value - pending["level"]) < 0.006 and "drawn" not in pending:
            now = time.perf_counter()
            pending["drawn"] = now
            drawn.append(now - pending["t"])

            def idle():
                painted.append(time.perf_counter() - pending["t"])
            root.after_idle(idle)

    bar.on_drawn = on_drawn
    x = max(slider.winfo_width() // 2, 10)
    slider.event_generate("<ButtonPress-1>", x=x, y=int(slider.y_of(0.1)))
    level = 0.1
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end and not app.closed:
        app.pump(rng.uniform(0.15, 0.35))
        new = level
        while abs(new - level) < 0.1:
            new = round(rng.uniform(0.05, 0.95), 2)
        level = new
        pending.clear()
        pending["level"] = level
        pending["t"] = time.perf_counter()
        slider.event_generate("<B1-Motion>", x=x, y=int(round(slider.y_of(level))))
    app.pump(0.3)
    slider.event_generate("<ButtonRelease-1>", x=x, y=int(slider.y_of(level)))
    app.quit()
    return drawn, painted


def fmt_ms(x):
    return f"{1000 * x:7.1f} ms"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=None,
                    help="length of each of the two timing trials (default 40 s)")
    ap.add_argument("--latency-s", type=float, default=15.0, help="length of the latency run, s")
    ap.add_argument("--xvfb", action="store_true", help="start a private Xvfb even with a DISPLAY")
    a = ap.parse_args()
    seconds = 60.0 * a.minutes if a.minutes else 40.0
    xvfb = start_xvfb() if a.xvfb or not os.environ.get("DISPLAY") else None
    try:
        with tempfile.TemporaryDirectory(prefix="bench_gui_") as tmp:
            task = bench_task(seconds + 10, tmp)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
            print(f"bench_gui: display {os.environ['DISPLAY']}, {os.cpu_count()} CPUs (load {load:.2f} "
                  f"before), physics 1 kHz in real time, samples every 10 ms, trials of {seconds:.0f} s")
            rows = []
            for camera in (True, False):
                st = run_trial(task, seconds, tmp, camera=camera)
                rows.append(("3-D view on (10 Hz)" if camera else "3-D view off", st))
            print()
            print(f"{'':22s}{'fps':>7s}{'map/s':>7s}{'late max':>11s}{'late p99':>11s}{'late med':>11s}"
                  f"{'early max':>11s}{'drift':>11s}{'tick max':>11s}{'3-D':>9s}  session/wall")
            for name, st in rows:
                print(f"{name:22s}{st['fps']:7.1f}{st['map_puts_per_s']:7.1f}"
                      f"{fmt_ms(st['lateness_max_s'])}{fmt_ms(st['lateness_p99_s'])}"
                      f"{fmt_ms(st['lateness_median_s'])}{fmt_ms(st['earliness_max_s'])}"
                      f"{fmt_ms(st['drift_s'])}{fmt_ms(st['tick_gap_max_s'])}"
                      f"{st['camera_ms']:6.1f} ms  {st['session_s']:.1f} s / {st['wall_s']:.1f} s"
                      + (f"  ({st['slips']} slips)" if st["slips"] else ""))
            for name, st in rows:
                print(f"  {name}: {st['late_over_20ms']} of {st['samples']} samples more than 20 ms late; "
                      f"longest physics tick {fmt_ms(st['driver_work_max_s'])} (journal "
                      f"flush with fsync: max {fmt_ms(st['journal_max_s'])}), frame {st['frame_ms']:.1f} ms "
                      f"on average")
            drawn, painted = run_latency(task, a.latency_s, tmp, camera=True)
            print()
            if drawn:
                drawn.sort()
                painted.sort()
                n = len(drawn)
                print(f"input-to-screen latency (slider -> participant's bar, 3-D view on), {n} changes:")
                print(f"  bar drawn:    median {fmt_ms(drawn[n // 2])}, max {fmt_ms(drawn[-1])}")
                if painted:
                    m = len(painted)
                    print(f"  Tk repainted: median {fmt_ms(painted[m // 2])}, max {fmt_ms(painted[-1])}")
            else:
                print("input-to-screen latency: no change reached the bar (a bug)")
            print()
            print("targets: >= 30 fps; physics never more than 20 ms behind the wall clock, no drift; "
                  "input on screen within 50 ms")
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)


if __name__ == "__main__":
    main()
