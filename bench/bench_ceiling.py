"""How close a headless trial comes to PyBullet's own ceiling: whole process, start-up and steady state.

    python bench/bench_ceiling.py [--task A] [--repeats 9]

The *bare process* is the least any program can do for the same physics: import PyBullet,
load the same robot, the same person and the same brace constraint with the same solver
settings, put them at the trial's start pose, and step the same number of 1 ms steps with the
same calls a step needs (read the robot's joints, send the robot's and the person's torques,
step). It computes no control law: it sends the start pose's gravity torques each step
(so its robot sinks to its joint limits; its physics costs about what the trial's does:
PyBullet's step is about 20 us in both, measured in-process with ``TherapyWorld(profile=True)``).

Measured side by side, alternating, ``--repeats`` times each (medians, with min-max, and
the median ratio of each trial run to the bare run just before it):

- **whole process**: the wall time of ``bullet-therapy trial --headless --task A`` against the
  bare process, from before the process is started to its exit;
- **start-up**: from before the process is started to the first of the N physics steps the two
  share (the trial's settle; the world's own first silenced step does not count), found by a
  counting wrapper around ``pybullet.stepSimulation`` that both processes get (so its cost
  is on both sides);
- **steady state**: the wall time of those N steps divided by N (the trial's includes its
  100 Hz session loop, map, participant and log);
- with the project's modules byte-compiled, as after a first run on a user's machine
  (``PYTHONDONTWRITEBYTECODE`` is dropped for the runs: every start would compile them);
- the trial with its deterministic start-up cache cold (``BULLET_THERAPY_CACHE`` pointed at
  an empty folder each run) and warm (a folder the first run filled).

Targets (issue 16): whole process <= 1.5x, steady state <= 1.6x, start-up <= 3x the bare
process's.
"""

import json
import os
from statistics import median
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _marking_stepper(p, marks):
    """Wrap ``p.stepSimulation``: count calls and time the first few and the last."""
    step = p.stepSimulation
    perf = time.perf_counter

    def stepper(*a, **kw):
        t = perf()
        if len(marks["first"]) < 4:
            marks["first"].append(t)
        marks["n"] += 1
        marks["last"] = t
        return step(*a, **kw)

    p.stepSimulation = stepper


def _report(marks, path, origin_wall, origin_perf):
    """Write the marks as wall-clock times (the parent compares them with its own clock)."""
    def wall(t):
        return origin_wall + (t - origin_perf)

    Path(path).write_text(json.dumps({"n": marks["n"], "first": [wall(t) for t in marks["first"]],
                                      "last": wall(marks["last"])}))


def bare(n_steps, setup_json, marks_path=None):
    """The bare process (see the module docstring). Imports only PyBullet."""
    origin_wall, origin_perf = time.time(), time.perf_counter()
    import pybullet as p

    marks = {"n": 0, "first": [], "last": 0.0}
    if marks_path:
        _marking_stepper(p, marks)
    s = json.loads(Path(setup_json).read_text())
    c = p.connect(p.DIRECT)
    p.setTimeStep(0.001, physicsClientId=c)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    p.setPhysicsEngineParameter(numSolverIterations=10, physicsClientId=c)
    p.setPhysicsEngineParameter(constraintSolverType=p.CONSTRAINT_SOLVER_LCP_DANTZIG, physicsClientId=c)
    robot = p.loadURDF(s["robot_urdf"], [0, 0, 0], [0, 0, 0, 1], useFixedBase=True,
                       flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    body = p.loadURDF(s["human_urdf"], s["body_pos"], s["body_quat"], useFixedBase=True,
                      flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    rj, hj = list(range(7)), s["human_joints"]
    p.setJointMotorControlArray(robot, rj, p.VELOCITY_CONTROL, forces=[0.0] * 7, physicsClientId=c)
    p.setJointMotorControlArray(body, hj, p.VELOCITY_CONTROL, forces=[0.0] * 3, physicsClientId=c)
    for i, v in enumerate(s["q0"]):
        p.resetJointState(robot, i, v, 0.0, physicsClientId=c)
    for j, v in zip(hj, s["hq0"]):
        p.resetJointState(body, j, v, 0.0, physicsClientId=c)
    k = p.createConstraint(robot, 7, body, s["forearm_link"], p.JOINT_FIXED, [0, 0, 0],
                           s["parent_pivot"], s["child_pivot"], s["parent_quat"], [0, 0, 0, 1],
                           physicsClientId=c)
    p.changeConstraint(k, maxForce=5000.0, physicsClientId=c)
    g = list(p.calculateInverseDynamics(robot, s["q0"], [0.0] * 7, [0.0] * 7, physicsClientId=c))
    tau_h = [0.0, 0.0, 0.0]
    get, send, step, torque = p.getJointStates, p.setJointMotorControlArray, p.stepSimulation, p.TORQUE_CONTROL
    for _ in range(n_steps):
        get(robot, rj, physicsClientId=c)
        send(robot, rj, torque, forces=g, physicsClientId=c)
        send(body, hj, torque, forces=tau_h, physicsClientId=c)
        step(physicsClientId=c)
    p.disconnect(c)
    if marks_path:
        _report(marks, marks_path, origin_wall, origin_perf)


def trial_child(marks_path, argv):
    """The trial's command line with the same counting wrapper as the bare process."""
    origin_wall, origin_perf = time.time(), time.perf_counter()
    import pybullet as p

    marks = {"n": 0, "first": [], "last": 0.0}
    _marking_stepper(p, marks)
    sys.path.insert(0, str(ROOT))
    from bullet_therapy.commands.cli import main

    try:
        rc = main(argv)
    finally:
        _report(marks, marks_path, origin_wall, origin_perf)
    return rc


def _setup(task_name, tmp):
    """The bare process's bodies, brace and start pose, taken from a real world at the task's start."""
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from bullet_therapy.tasks import load_task
    from bullet_therapy.sim.world import _H_FOREARM, TherapyWorld, assets_dir, iiwa, p

    task = load_task(task_name)
    w = TherapyWorld(side="left")
    w.check_path(task.path(1.0))
    w.settle(task.start_deg, duration_s=0.0)
    c = w.cid
    info = p.getConstraintInfo(w.constraint, physicsClientId=c)
    q0 = [s[0] for s in p.getJointStates(w.robot, w._rj, physicsClientId=c)]
    hq0 = [s[0] for s in p.getJointStates(w.body, w._hj, physicsClientId=c)]
    pos, quat = p.getBasePositionAndOrientation(w.body, physicsClientId=c)
    setup = {"robot_urdf": str(assets_dir() / "urdf" / "iiwa7.urdf"),
             "human_urdf": str(assets_dir() / "urdf" / "human_left.urdf"),
             "body_pos": list(pos), "body_quat": list(quat), "human_joints": list(w._hj),
             "forearm_link": _H_FOREARM, "q0": q0, "hq0": hq0,
             "parent_pivot": list(info[6]), "child_pivot": list(info[7]), "parent_quat": list(info[8])}
    assert iiwa.FLANGE_LINK == 7 and info[1] == 7
    w.close()
    path = Path(tmp) / "setup.json"
    path.write_text(json.dumps(setup))
    n = int(round((1.0 + task.duration_s) / 0.001))   # the settle's second and the task's path
    return path, n, np.nan


def _run(cmd, env=None):
    t0 = time.time()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.time() - t0
    if r.returncode != 0:
        sys.stderr.write(r.stderr)
        raise SystemExit(f"bench_ceiling: {cmd[2:4]} failed (exit {r.returncode})")
    return t0, wall


def _fmt(xs, unit="s", scale=1.0, digits=3):
    m = median(xs) * scale
    return f"{m:.{digits}f} {unit} ({min(xs) * scale:.{digits}f}-{max(xs) * scale:.{digits}f})"


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="A")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--bare", nargs=2, metavar=("N", "SETUP"), help=argparse.SUPPRESS)
    ap.add_argument("--marks", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--trial-child", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.bare:
        bare(int(a.bare[0]), a.bare[1], a.marks)
        return 0
    if a.trial_child is not None:
        return trial_child(a.marks, a.trial_child)

    py, me = sys.executable, str(Path(__file__).resolve())
    with tempfile.TemporaryDirectory(prefix="bench_ceiling_") as tmp:
        tmp = Path(tmp)
        setup, n, _ = _setup(a.task, tmp)
        warm_cache = tmp / "cache_warm"
        # PYTHONDONTWRITEBYTECODE (set on some CI machines) would make every trial compile the
        # project's modules again: measured as on a user's machine, where the first run writes them.
        base_env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "PYTHONDONTWRITEBYTECODE")}
        env_warm = dict(base_env, BULLET_THERAPY_CACHE=str(warm_cache))

        def trial_cmd(out, marks=None):
            args = ["trial", "--headless", "--task", a.task, "--out", str(out), "--audio", "none"]
            if marks:
                return [py, me, "--marks", str(marks), "--trial-child"] + args
            return [py, str(ROOT / "run_app.py")] + args

        # fill the warm cache once (not timed)
        _run(trial_cmd(tmp / "out_fill"), env_warm)
        rows = {k: [] for k in ("bare", "warm", "cold", "bare_start", "warm_start", "cold_start",
                                "bare_step", "warm_step", "cold_step")}
        for r in range(a.repeats):
            # whole process, unwrapped
            rows["bare"].append(_run([py, me, "--bare", str(n), str(setup)], base_env)[1])
            rows["warm"].append(_run(trial_cmd(tmp / f"out_w{r}"), env_warm)[1])
            env_cold = dict(base_env, BULLET_THERAPY_CACHE=str(tmp / f"cache_cold{r}"))
            rows["cold"].append(_run(trial_cmd(tmp / f"out_c{r}"), env_cold)[1])
            # start-up and steady state, with the counting wrapper on both sides
            for key, cmd, env in (
                    ("bare", [py, me, "--marks", str(tmp / "m.json"), "--bare", str(n), str(setup)], base_env),
                    ("warm", trial_cmd(tmp / f"out_mw{r}", tmp / "m.json"), env_warm),
                    ("cold", trial_cmd(tmp / f"out_mc{r}", tmp / "m.json"),
                     dict(base_env, BULLET_THERAPY_CACHE=str(tmp / f"cache_mcold{r}")))):
                t0, _ = _run(cmd, env)
                m = json.loads((tmp / "m.json").read_text())
                extra = m["n"] - n          # the world's own silenced first step(s)
                if extra < 0:
                    raise SystemExit(f"bench_ceiling: {key} stepped {m['n']} times, expected >= {n}")
                first = m["first"][extra]
                rows[f"{key}_start"].append(first - t0)
                rows[f"{key}_step"].append((m["last"] - first) / (n - 1))
            print(f"  repeat {r + 1}/{a.repeats}: bare {rows['bare'][-1]:.2f} s, trial warm {rows['warm'][-1]:.2f} s, "
                  f"cold {rows['cold'][-1]:.2f} s", file=sys.stderr)

    b, bs, bt = median(rows["bare"]), median(rows["bare_start"]), median(rows["bare_step"])
    print(f"task {a.task}, {n} physics steps of 1 ms, {a.repeats} runs each, medians (min-max), {os.cpu_count()} cores")
    print(f"  bare PyBullet process: whole {_fmt(rows['bare'])}, start-up {_fmt(rows['bare_start'])}, "
          f"per step {_fmt(rows['bare_step'], 'us', 1e6, 1)}")
    for key, label in (("warm", "trial, start-up cache warm"), ("cold", "trial, start-up cache cold")):
        w, s, t = median(rows[key]), median(rows[f"{key}_start"]), median(rows[f"{key}_step"])
        print(f"  {label}: whole {_fmt(rows[key])} = {w / b:.2f}x; start-up {_fmt(rows[f'{key}_start'])} = "
              f"{s / bs:.2f}x; per step {_fmt(rows[f'{key}_step'], 'us', 1e6, 1)} = {t / bt:.2f}x")
    # This machine's speed drifts by 10-20 % from one minute to the next: each trial run is
    # paired with the bare run just before it, and the ratios' median is the figure.
    print("  ratios of each trial run to the bare run next to it (median, min-max); targets (issue 16):")
    for key, label in (("warm", "cache warm"), ("cold", "cache cold")):
        parts = []
        for what, suffix, target in (("whole process", "", 1.5), ("start-up", "_start", 3.0),
                                     ("per step", "_step", 1.6)):
            ratios = [x / y for x, y in zip(rows[key + suffix], rows["bare" + suffix])]
            m = median(ratios)
            parts.append(f"{what} {m:.2f}x ({min(ratios):.2f}-{max(ratios):.2f}; <= {target:g}x: "
                         f"{'met' if m <= target else 'not met'})")
        print(f"    {label}: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
