"""Cost of one 1 ms step of the therapy world, and the whole-run real-time factor.

    python bench/bench_step.py [--side left] [--seconds 20] [--sensitivity]

Prints the per-step cost split into slow terms (reference mapping, Jacobian, projector,
gravity and arm-load model, null-space IK; amortised), control (reading encoders and the
flange state, the impedance law, sending the torques), physics (PyBullet's stepSimulation)
and estimation (the session loop's estimate + ground truth every 10 ms, amortised), the
real-time factor of a whole headless trial (task A-like path), the tracking and estimation
errors, and with ``--sensitivity`` a table of the estimation error when the GH centre moves
0-3 cm or the arm length the estimator assumes is off by up to 2 cm.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_therapy.devices.inputs.base import SimInput  # noqa: E402
from bullet_therapy.trials.loop import TrialLoop  # noqa: E402
from bullet_therapy.trials.spec import TrialSpec, session_config  # noqa: E402
from bullet_therapy.tasks import Task, load_task  # noqa: E402
from bullet_therapy.sim.world import DT, HumanArm, TherapyWorld, p  # noqa: E402


def trapezoid(waypoints, speed=4.0):
    """The project's own task path (tasks.Task) through ``waypoints``: ``f(t) -> (alpha,
    alpha_dot)`` and its duration."""
    task = Task("bench", waypoints[0], waypoints, speed)
    return (lambda t: task.reference(t)), task.duration_s


def run_trial(w, ref, T, sample_every=10, mode="therapy"):
    """Run a path; log estimate, truth and reference every ``sample_every`` steps."""
    w.set_mode(mode)
    a0, _ = ref(0.0)
    w.settle(a0)
    n = int(round(T / DT))
    est, tru, refs = [], [], []
    t0 = time.perf_counter()
    for k in range(n):
        a, v = ref(k * DT)
        w.step(a, v)
        if k % sample_every == 0:
            est.append(w.estimate())
            tru.append(w.ground_truth())
            refs.append(a)
    wall = time.perf_counter() - t0
    return np.array(est), np.array(tru), np.array(refs), wall, n


def bench(side, seconds):
    w = TherapyWorld(side=side, profile=True)
    ref, T = trapezoid([[0, 0, 90], [0, 90, 90]], speed=4.0)
    T = min(T, seconds)
    w.check_path([[0, 0, 90], [0, 90, 90]])
    w._prof[:] = [0.0, 0.0, 0.0, 0]
    est, tru, refs, wall, n = run_trial(w, ref, T)
    prof = list(w._prof)
    st = w.status()
    # estimation cost alone (the session loop calls estimate + ground_truth every 10 ms)
    t0 = time.perf_counter()
    for _ in range(2000):
        w.estimate()
        w.ground_truth()
    t_est = (time.perf_counter() - t0) / 2000
    # the ref function's own cost (Python; the caller's)
    t0 = time.perf_counter()
    for k in range(5000):
        ref(k * DT)
    t_ref = (time.perf_counter() - t0) / 5000
    # bare physics with the same bodies
    t0 = time.perf_counter()
    for _ in range(3000):
        p.stepSimulation(physicsClientId=w.cid)
    t_bare = (time.perf_counter() - t0) / 3000
    w.close()
    steps = prof[3]
    # settle steps are in the profile too: normalise by its own count
    per = [1e6 * x / steps for x in prof[:3]]
    print(f"side {side}: {n} steps ({n * DT:.1f} s simulated) in {wall:.2f} s wall: "
          f"real-time factor {n * DT / wall:.1f}x")
    print(f"  per 1 ms step: slow terms {per[0]:.1f} us (amortised), control {per[1]:.1f} us, "
          f"physics {per[2]:.1f} us (bare stepSimulation {1e6 * t_bare:.1f} us), "
          f"estimation {1e6 * t_est / 10:.1f} us (estimate + ground truth every 10 ms: "
          f"{1e6 * t_est:.1f} us each), caller's reference function {1e6 * t_ref:.1f} us")
    err = est - tru
    trk = refs - tru
    print("  estimation RMS [AR, PE, SE] deg:", np.round(np.sqrt(np.mean(err ** 2, 0)), 5),
          " max:", np.round(np.abs(err).max(0), 5))
    print("  tracking RMS [AR, PE, SE] deg:", np.round(np.sqrt(np.mean(trk ** 2, 0)), 3),
          " max:", np.round(np.abs(trk).max(0), 3))
    print("  torque-rate RMS Nm/s per joint:", np.round(st["tau_rate_rms_nm_s"], 1),
          " min joint margin deg:", round(st["min_joint_margin_deg"], 1))


def sensitivity(side="left"):
    """Estimation error vs a displaced GH centre and a wrong assumed arm length."""
    ref, T = trapezoid([[0, 0, 90], [0, 60, 90], [0, 60, 110]], speed=5.0)
    rows = []
    for label, kw in (
            [("nominal", {})]
            + [(f"GH moved {d * 100:.0f} cm {ax}", {"gh": (d, ax)})
               for d in (0.01, 0.02, 0.03) for ax in ("anterior", "superior", "lateral")]
            + [(f"assumed L {dl * 100:+.0f} cm", {"dl": dl}) for dl in (-0.02, -0.01, 0.01, 0.02)]):
        L = 0.34
        human = HumanArm.with_elbow_distance(L)
        if "gh" in kw:
            d, ax = kw["gh"]
            lat = -1.0 if side == "left" else 1.0   # lateral = -z for the left arm
            off = {"anterior": (d, 0, 0), "superior": (0, d, 0), "lateral": (0, 0, lat * d)}[ax]
            human = HumanArm.with_elbow_distance(L, gh_offset_m=off)
        L_assumed = L + kw.get("dl", 0.0)
        w = TherapyWorld(side=side, upper_arm_m=L_assumed, human=human)
        est, tru, refs, wall, n = run_trial(w, ref, T, sample_every=20)
        w.close()
        e = est - tru
        rows.append((label, np.sqrt(np.mean(e ** 2, 0)), np.abs(e).max(0)))
    print(f"\nestimation error vs model mismatch ({side} arm, path [0,0,90]->[0,60,90]->[0,60,110]):")
    print(f"  {'case':28s} {'RMS AR':>8s} {'RMS PE':>8s} {'RMS SE':>8s} {'max PE':>8s} {'max SE':>8s}")
    for label, rms, mx in rows:
        print(f"  {label:28s} {rms[0]:8.3f} {rms[1]:8.3f} {rms[2]:8.3f} {mx[1]:8.3f} {mx[2]:8.3f}")


def tasks():
    """The shipped tasks A-C, both arms, through the real session loop (simulated
    participant, map, beeps, log): the issue's targets and the whole-trial real-time factor."""
    print("\nshipped tasks through the session loop (TrialLoop), samples every 10 ms:")
    print(f"  {'task':4s} {'side':5s} {'est RMS AR/PE/SE deg':>24s} {'track RMS PE/SE':>16s} "
          f"{'track max PE/SE':>16s} {'tau-rate RMS max Nm/s':>22s} {'min margin':>10s} {'RT':>6s}")
    rts = []
    for name in "ABC":
        for side in ("left", "right"):
            w = TherapyWorld(side=side)
            task = load_task(name)
            loop = TrialLoop(task, w, SimInput(), session_config(TrialSpec(side=side), task, None))
            loop.begin()
            t0 = time.perf_counter()
            while not loop.done:
                loop.advance(loop.n_total)
            wall = time.perf_counter() - t0
            st = w.status()
            w.close()
            arrays, _ = loop.result()
            est, tru, refs = arrays["alpha_hat_deg"], arrays["alpha_true_deg"], arrays["alpha_ref_deg"]
            e = np.sqrt(np.mean((est - tru) ** 2, 0))
            t = refs - tru
            tr = np.sqrt(np.mean(t ** 2, 0))
            tm = np.abs(t).max(0)
            rt = loop.duration_s / wall
            rts.append(rt)
            print(f"  {name:4s} {side:5s} {e[0]:8.5f}{e[1]:8.5f}{e[2]:8.5f} {tr[1]:8.3f}{tr[2]:8.3f} "
                  f"{tm[1]:8.3f}{tm[2]:8.3f} {np.max(st['tau_rate_rms_nm_s']):22.1f} "
                  f"{st['min_joint_margin_deg']:10.1f} {rt:6.1f}")
    print(f"  median whole-trial real-time factor {np.median(rts):.1f}x (target >= 20x)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", default="both", choices=["left", "right", "both"])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--sensitivity", action="store_true")
    ap.add_argument("--tasks", action="store_true",
                    help="run the shipped tasks A-C on both arms through the session loop")
    a = ap.parse_args(argv)
    sides = ["left", "right"] if a.side == "both" else [a.side]
    for side in sides:
        bench(side, a.seconds)
    if a.tasks:
        tasks()
    if a.sensitivity:
        sensitivity("left")


if __name__ == "__main__":
    main()
