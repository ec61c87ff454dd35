"""The simulated therapy world, headless (p.DIRECT): estimation, tracking, compliant mode,
refusal of unreachable paths, the URDFs."""

import subprocess
import sys

import numpy as np
import pytest

from bullet_therapy import iiwa
from bullet_therapy.shoulder import BraceTie
from bullet_therapy.sim.world import (DT, HumanArm, Placement, TherapyWorld, UnreachableError,
                                  assets_dir, human_urdf_text, p)

pytestmark = [pytest.mark.sim]


def trapezoid(waypoints, speed=5.0, accel=5.0):
    """Piecewise-linear path with a trapezoidal speed profile per segment (stops at every
    waypoint). Returns f(t) -> (alpha, alpha_dot) and the duration."""
    wps = np.asarray(waypoints, float)
    segs, t0 = [], 0.0
    for a, b in zip(wps[:-1], wps[1:]):
        d = float(np.max(np.abs(b - a)))
        ta = speed / accel
        if d < speed * ta:
            ta = np.sqrt(d / accel)
            T, vmax = 2 * ta, accel * np.sqrt(d / accel)
        else:
            T, vmax = d / speed + ta, speed
        segs.append((t0, T, a, b, d, ta, vmax))
        t0 += T

    def f(t):
        for s0, T, a, b, d, ta, vmax in segs:
            if t <= s0 + T:
                tt = min(max(t - s0, 0.0), T)
                if tt < ta:
                    s, v = 0.5 * accel * tt ** 2, accel * tt
                elif tt > T - ta:
                    s, v = d - 0.5 * accel * (T - tt) ** 2, accel * (T - tt)
                else:
                    s, v = 0.5 * accel * ta ** 2 + vmax * (tt - ta), vmax
                u = (b - a) / d if d > 0 else np.zeros(3)
                return a + u * s, u * v
        return wps[-1].copy(), np.zeros(3)

    return f, t0


def run(w, waypoints, mode="therapy", speed=5.0, every=10):
    f, T = trapezoid(waypoints, speed)
    w.set_mode(mode)
    w.settle(f(0)[0])
    est, tru, ref = [], [], []
    for k in range(int(round(T / DT)) + 500):  # 0.5 s beyond the end: settle at the last waypoint
        a, v = f(k * DT)
        w.step(a, v)
        if k % every == 0:
            est.append(w.estimate())
            tru.append(w.ground_truth())
            ref.append(a)
    return np.array(est), np.array(tru), np.array(ref), w.status()


def rms(x):
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=0))


@pytest.fixture(scope="module", params=["left", "right"])
def world(request):
    w = TherapyWorld(side=request.param)
    yield w
    w.close()


def test_start_state_estimate_equals_truth(world):
    world.set_mode("therapy")
    world.settle([0, 0, 90])
    assert np.allclose(world.estimate(), world.ground_truth(), atol=0.01)
    # the arm's weight is carried: SE stays within 2 deg of the reference at 400 N/m
    assert abs(world.ground_truth()[2] - 90.0) < 2.0
    pos_mm, ang_deg = world.brace_error()
    assert pos_mm < 0.1 and ang_deg < 0.05


def _check_targets(est, tru, ref, st):
    e = est - tru
    assert np.all(rms(e) <= 0.5), rms(e)
    t = (ref - tru)[:, 1:]
    assert np.all(rms(t) <= 3.0), rms(t)
    assert np.all(np.abs(t).max(axis=0) <= 8.0), np.abs(t).max(axis=0)
    assert st["min_joint_margin_deg"] > 0.0  # no joint-limit contact
    assert st["max_velocity_fraction"] < 1.0
    assert np.all(np.isfinite(st["tau_rate_rms_nm_s"]))
    assert np.max(st["tau_rate_rms_nm_s"]) < 500.0  # no chatter (a smooth run: ~30 Nm/s)
    assert st["saturated_samples"] == 0


def test_task_a_like(world):
    # the first 45 deg of task A at 5 deg/s
    est, tru, ref, st = run(world, [[0, 0, 90], [0, 45, 90]])
    _check_targets(est, tru, ref, st)


def test_task_c_like(world):
    # task C's shape, shortened: PE up, SE up, PE back, home
    est, tru, ref, st = run(world, [[0, 0, 90], [0, 30, 90], [0, 30, 110], [0, 10, 110], [0, 0, 90]],
                            speed=5.0, every=20)
    _check_targets(est, tru, ref, st)


def test_compliant_mode_estimator_recovers_the_persons_motion(world):
    path = [[0, 0, 90], [0, 25, 90], [0, 25, 105]]
    est, tru, ref, st = run(world, path, mode="compliant", speed=5.0)
    assert st["stiffness"] == (0.0, 0.0)
    e = est - tru
    assert np.all(rms(e) <= 0.5), rms(e)
    # the person really moved along their own path (the robot follows, it does not lead)
    assert abs(tru[-1, 1] - 25.0) < 3.0 and abs(tru[-1, 2] - 105.0) < 3.0
    assert np.all(rms((ref - tru)[:, 1:]) < 4.0)
    world.set_mode("therapy")


def test_hold_mode_holds(world):
    world.set_mode("therapy")
    world.settle([0, 20, 95])
    world.set_mode("hold")
    a0 = world.ground_truth()
    for _ in range(1500):
        world.step([0, 60, 60], [0, 0, 0])  # ignored in hold
    assert np.all(np.abs(world.ground_truth() - a0) < 1.0)
    world.set_mode("therapy")


def test_unreachable_path_refused_before_anything_moves(world):
    world.set_mode("therapy")
    world.settle([0, 0, 90])
    q0 = world.joint_positions()
    with pytest.raises(UnreachableError) as ei:
        world.check_path([[0, 0, 90], [0, 60, 90], [0, 0, 130]])
    assert ei.value.index == 2 and "[AR, PE, SE]" in str(ei.value)
    assert np.array_equal(world.joint_positions(), q0)


def test_reference_twist_is_the_derivative_of_the_reference_pose(world):
    a = np.array([10.0, 40.0, 100.0])
    da = np.array([3.0, -4.0, 5.0])
    ctl = world.controller
    ctl._set_reference(a, da)
    v, w_ = ctl._v_r.copy(), ctl._w_r.copy()
    h = 1e-5
    p1, R1 = world.reference_flange_pose(a)
    p2, R2 = world.reference_flange_pose(a + da * h)
    assert np.allclose((p2 - p1) / h, v, atol=1e-6)
    assert np.allclose(iiwa.rotvec_from_matrix(R2 @ R1.T) / h, w_, atol=1e-6)


def test_modes_and_status_fields(world):
    with pytest.raises(ValueError):
        world.set_mode("fly")
    st = world.status()
    for key in ("mode", "stiffness", "tau_nm", "tracking_error_deg", "alpha_hat_deg",
                "alpha_true_deg", "tau_rate_rms_nm_s", "min_joint_margin_deg"):
        assert key in st


def test_human_joint_axes_are_the_isb_sequence():
    for side, sign in (("right", 1), ("left", -1)):
        w = TherapyWorld(side=side)
        axes = [p.getJointInfo(w.body, j, physicsClientId=w.cid)[13] for j in range(3)]
        assert np.allclose(axes[0], [0, sign, 0])     # PE about +-y
        assert np.allclose(axes[1], [-sign, 0, 0])    # SE about -+x
        assert np.allclose(axes[2], [0, sign, 0])     # AR about +-y
        # velocity motors are off: with the brace and the robot's control off the arm falls
        w.close()


def test_static_human_urdfs_are_current():
    for side in ("left", "right"):
        assert (assets_dir() / "urdf" / f"human_{side}.urdf").read_text() == human_urdf_text(side, HumanArm())


def test_import_keeps_stdout_clean():
    code = "import bullet_therapy.sim.world as w; x = w.TherapyWorld(); x.close()"
    out = subprocess.run([sys.executable, "-c", code],
                         capture_output=True, text=True, cwd=str(assets_dir().parent), timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""


def test_mount_angle_and_placement_are_parameters():
    pl = Placement.default("left").shifted(dy=0.05)
    w = TherapyWorld(side="left", placement=pl, tie=BraceTie(mount_deg=15.0))
    w.settle([0, 0, 90])
    assert np.allclose(w.estimate(), w.ground_truth(), atol=0.01)
    assert np.allclose(w.ground_truth(), [0, 0, 90], atol=2.0)
    w.close()


def test_fast_law_is_eqs_5_to_7(world):
    """The 1 kHz affine map (Taylor form, at the encoder values it was built at) equals the
    impedance law of bullet_therapy.impedance, eqs. 5-7 plus gravity and the arm load."""
    from bullet_therapy import impedance as imp
    world.set_mode("therapy")
    world.settle([0, 10, 95], duration_s=0.2)
    ctl = world.controller
    ctl._set_reference(np.array([0.0, 12.0, 96.0]), np.array([0.0, 3.0, -2.0]))
    ctl._slow_update()
    st = p.getJointStates(world.robot, list(range(7)), physicsClientId=world.cid)
    q = np.array([s[0] for s in st])
    qd = np.array([s[1] for s in st])
    pf, Rf = iiwa.fk(q)
    J = ctl._J
    e = iiwa.pose_error(ctl._p_r, ctl._R_r, pf, Rf)
    e_dot = np.concatenate([ctl._v_r, ctl._w_r]) - J @ qd
    K = imp.stiffness(400.0, 20.0)
    D = imp.damping_unit_mass(K)
    N = imp.nullspace_projector(J)
    tau = imp.impedance_torque(J, e, e_dot, K, D, N, ctl._q_r - q, qd, 10.0, 2 * np.sqrt(10.0),
                               tau_extra=ctl._g + ctl._tau_ff)
    tau_world = ctl._Gt @ np.concatenate([q, qd, [0.0]]) + ctl._ct
    assert np.allclose(tau_world, tau, atol=1e-5)
    assert np.allclose(D, np.diag([40.0] * 3 + [2 * np.sqrt(20.0)] * 3))


def test_the_world_is_what_the_session_loop_calls(world):
    """TherapyWorld follows `world_interface.World`: every call the loop makes exists and takes
    the loop's arguments (positionally, as the loop passes them)."""
    import inspect

    from bullet_therapy.world_interface import World

    assert isinstance(world, World)
    for name, proto in inspect.getmembers(World, inspect.isfunction):
        if name.startswith("_"):
            continue
        wanted = [p for p in inspect.signature(proto).parameters.values() if p.name != "self"]
        have = inspect.signature(getattr(world, name))
        have.bind(*[None] * len(wanted))              # raises TypeError if it takes fewer
        required = [p for p in wanted if p.default is inspect.Parameter.empty]
        have.bind(*[None] * len(required))            # and asks for no more than the loop gives
    for attr in ("gh_center_m", "gh_calibration", "gh_offset_mm"):   # what the metadata reads
        getattr(world, attr)


def test_a_calibration_is_taken_by_the_world_not_set_on_it():
    """The fit comes back through accept_gh_fit: the world then assumes the fitted centre and
    the fitted distance to the elbow frame (reference mapping and estimate) and reports it;
    gh_fit is read-only."""
    from bullet_therapy.gh_calibration import GHFit
    centre, local = np.array([-0.45, 0.62, 0.66]), np.array([0.01, -0.02, 0.33])
    fit = GHFit(tuple(centre), tuple(local), 0.4, 50.0, "score", 300)
    w = TherapyWorld(side="left")
    try:
        with pytest.raises(AttributeError):
            w.gh_fit = (fit, 12.0)
        assert w.gh_fit is None and w.gh_calibration is None
        w.accept_gh_fit(fit, 12.0)
        assert w.gh_fit == (fit, 12.0) and w.gh_calibration == fit.to_metadata(12.0)
        assert np.array_equal(w.gh_center_m, centre) and w.L == pytest.approx(np.linalg.norm(local))
        p_ref, _ = w.reference_flange_pose([0, 0, 90])
        np.testing.assert_allclose(p_ref, centre + w.placement.R @ [0, 0, -w.L], atol=1e-12)
        assert np.array_equal(w.estimator.gh, centre)
    finally:
        w.close()
