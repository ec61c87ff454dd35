"""GH-centre calibration: the SCoRE fit on poses with a known centre, the refusals, the
calibration motion, and a real TherapyWorld whose person is not where the placement says."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bullet_therapy.gh_calibration import (MIN_AMPLITUDE_DEG, MIN_CONDITION, CalibrationError, GHFit,
                                           calibration_waypoints, check_calibration, score_fit, sphere_fit)
from bullet_therapy.shoulder import BraceTie, RANGES_DEG, elbow_pose
from bullet_therapy.tasks import Task
from bullet_therapy.sim.world import DT, HumanArm, Placement, TherapyWorld

pytestmark = [pytest.mark.sim]

C_GLOBAL = np.array([-0.48, 0.63, 0.71])      # a hand-made centre, base frame (m)
C_LOCAL = np.array([0.004, -0.006, 0.352])    # the same point in the moving frame (a tilted brace)


def poses_about(c_global, c_local, R):
    """Positions of a frame with orientations R whose point c_local sits at c_global."""
    return c_global - R @ c_local


def small_rotations(n, max_deg, seed):
    """Rotations of up to about max_deg about random axes (what a shoulder motion spans)."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-1, 1, (n, 3)) * np.radians(max_deg)
    return Rotation.from_rotvec(v).as_matrix()


def test_score_recovers_a_known_centre_from_random_rotations():
    R = Rotation.random(40, random_state=3).as_matrix()
    fit = score_fit(R, poses_about(C_GLOBAL, C_LOCAL, R))
    np.testing.assert_allclose(fit.center_m, C_GLOBAL, atol=1e-9)
    np.testing.assert_allclose(fit.center_local_m, C_LOCAL, atol=1e-9)
    assert fit.radius_m == pytest.approx(np.linalg.norm(C_LOCAL), abs=1e-9)
    assert fit.residual_mm < 1e-6
    assert fit.method == "SCoRE (Ehrig et al. 2006)"
    assert fit.n_poses == 40


def test_score_with_noise_residual_is_the_noise_and_the_centre_stays_close():
    R = small_rotations(3000, 12.0, seed=5)
    rng = np.random.default_rng(6)
    sd = 0.4e-3                                       # 0.4 mm per coordinate
    p = poses_about(C_GLOBAL, C_LOCAL, R) + rng.normal(0.0, sd, (len(R), 3))
    fit = score_fit(R, p)
    # the per-pose disagreement is the position noise itself: 3 coordinates of sd each
    assert fit.residual_mm == pytest.approx(1000 * sd * np.sqrt(3), rel=0.05)
    assert np.linalg.norm(np.subtract(fit.center_m, C_GLOBAL)) < 1e-3
    check_calibration(fit)


def test_condition_is_about_half_the_rms_rotation_angle():
    # For small rotations theta_i the system's smallest over largest singular value is
    # sqrt(lambda_min(S)) / 2 with S = E[|theta|^2 I - theta theta^T] (the normal matrix is
    # [[N I, -sum R^T], [-sum R, N I]], sum R / N ~ I - S / 2). Rotations about x and y only,
    # uniform in +-a: S = diag(a^2/3, a^2/3, 2 a^2/3), so condition ~ sqrt(a^2 / 3) / 2.
    a = np.radians(10.0)
    rng = np.random.default_rng(7)
    v = np.column_stack([rng.uniform(-a, a, 4000), rng.uniform(-a, a, 4000), np.zeros(4000)])
    R = Rotation.from_rotvec(v).as_matrix()
    fit = score_fit(R, poses_about(C_GLOBAL, C_LOCAL, R))
    assert fit.condition == pytest.approx(np.sqrt(a * a / 3) / 2, rel=0.05)


def test_sphere_fit_agrees_with_score_on_a_point_of_the_frame():
    R = small_rotations(500, 15.0, seed=8)
    pts = C_GLOBAL + np.einsum("nij,j->ni", R, -C_LOCAL)     # the moving frame's origin
    s = sphere_fit(pts)
    np.testing.assert_allclose(s.center_m, C_GLOBAL, atol=1e-8)
    assert s.residual_mm < 1e-5
    assert s.center_local_m is None
    np.testing.assert_allclose(score_fit(R, pts).center_m, s.center_m, atol=1e-8)


def test_rotation_about_one_axis_only_is_refused():
    R = Rotation.from_rotvec(np.outer(np.radians(np.linspace(-20, 20, 200)), [0, 0, 1])).as_matrix()
    fit = score_fit(R, poses_about(C_GLOBAL, C_LOCAL, R))
    assert fit.condition < 1e-6        # the centre can slide along the axis
    with pytest.raises(CalibrationError, match="too little motion") as e:
        check_calibration(fit)
    assert "\n" not in str(e.value)


def _motion_poses(amplitude_deg, side="left"):
    """Flange poses of the calibration motion of a rigid arm, nominal geometry."""
    task = Task("cal", [0, 0, 90], calibration_waypoints([0, 0, 90], None, None, amplitude_deg), 8.0)
    a = task.alpha_ref(np.arange(0.0, task.path_duration_s, 0.01))
    p_s, R_s = elbow_pose(a, side, 0.34)
    pl = Placement.default(side)
    return BraceTie().ee_from_elbow(pl.p + p_s @ pl.R.T, pl.R @ R_s)


def test_a_few_degrees_of_motion_is_refused_and_the_default_motion_is_not():
    p, R = _motion_poses(3.0)
    with pytest.raises(CalibrationError, match="condition"):
        check_calibration(score_fit(R, p))
    p, R = _motion_poses(MIN_AMPLITUDE_DEG)
    fit = check_calibration(score_fit(R, p))
    assert fit.condition > MIN_CONDITION * 1.2
    np.testing.assert_allclose(fit.center_m, Placement.default("left").p, atol=1e-9)
    assert fit.radius_m == pytest.approx(0.34, abs=1e-9)


def test_a_brace_that_slips_half_way_is_refused():
    R = small_rotations(2000, 12.0, seed=9)
    c_local = np.where(np.arange(len(R))[:, None] < 1000, C_LOCAL, C_LOCAL + [0, 0, 0.006])
    p = C_GLOBAL - np.einsum("nij,nj->ni", R, c_local)
    fit = score_fit(R, p)
    assert fit.residual_mm == pytest.approx(3.0, rel=0.05)     # each half 3 mm off the compromise
    with pytest.raises(CalibrationError, match="residual"):
        check_calibration(fit)


def test_an_implausible_arm_is_refused():
    R = small_rotations(500, 12.0, seed=10)
    fit = score_fit(R, poses_about(C_GLOBAL, np.array([0.0, 0.0, 0.9]), R))
    with pytest.raises(CalibrationError, match="from the flange"):
        check_calibration(fit)


def test_metadata_is_exactly_the_design_keys_and_json_ready():
    fit = GHFit((1.0, 2.0, 3.0), (0.0, 0.0, 0.3), 0.25, 0.06, "SCoRE (Ehrig et al. 2006)", 10)
    md = fit.to_metadata(np.float64(31.2))
    assert set(md) == {"center_m", "residual_mm", "method", "motion_s"}
    assert json.loads(json.dumps(md)) == {"center_m": [1.0, 2.0, 3.0], "residual_mm": 0.25,
                                          "method": "SCoRE (Ehrig et al. 2006)", "motion_s": 31.2}


@pytest.mark.parametrize("start, lo, hi", [
    ([0, 0, 90], None, None),
    ([10, 0, 90], [-90, 0, 0], [90, 160, 144]),       # PE at its lower limit: the sweep slides up
    ([0, 60, 140], None, None),                        # SE near its upper limit
])
def test_calibration_waypoints_span_the_motion_inside_the_rom(start, lo, hi):
    lo_ = np.array([r[0] for r in RANGES_DEG]) if lo is None else np.array(lo, float)
    hi_ = np.array([r[1] for r in RANGES_DEG]) if hi is None else np.array(hi, float)
    wp = calibration_waypoints(start, lo, hi, 12.0, margin_deg=2.0)
    np.testing.assert_array_equal(wp[0], start)
    np.testing.assert_array_equal(wp[-1], start)
    span = wp.max(axis=0) - wp.min(axis=0)
    assert np.all(span >= 2 * 10.0)                    # >= +-10 deg in AR, PE and SE
    inside = (wp >= np.minimum(lo_ + 2.0, start) - 1e-9) & (wp <= np.maximum(hi_ - 2.0, start) + 1e-9)
    assert inside.all()


# ------------------------------------------------------------------------------ the world

@pytest.fixture(scope="module")
def offset_world():
    """A person whose GH centre is 2 cm anterior and 2 cm superior of where the placement says,
    whose arm is 2 cm longer than the robot assumes, in a brace clamped 3 deg off, read through
    encoders with 0.01 deg of noise."""
    off = (0.02, 0.02, 0.0)                            # shoulder frame: x anterior, y superior
    human = HumanArm.with_elbow_distance(0.36, gh_offset_m=off)
    w = TherapyWorld(side="left", upper_arm_m=0.34, human=human, true_tie=BraceTie(mount_deg=3.0),
                     encoder_noise_deg=0.01, noise_seed=2)
    yield w
    w.close()


def _along(w, waypoints, speed=6.0):
    task = Task("t", waypoints[0], waypoints, speed)
    w.check_path(task.path())
    w.settle(task.start_deg)
    err = []
    for k in range(int(task.path_duration_s / DT)):
        w.step(*task.reference(k * DT))
        if k % 20 == 0:
            err.append(w.estimate() - w.ground_truth())
    return np.array(err)


def test_world_calibration_finds_the_true_centre_and_fixes_the_estimate(offset_world):
    w = offset_world
    true_c = w._gh_true.copy()
    path = [[0, 0, 90], [0, 25, 90], [0, 25, 105]]
    before = _along(w, path)
    assert np.sqrt(np.mean(before[:, 1:] ** 2)) > 2.0          # 2.8 cm off: about 4.8 deg
    assert w.gh_calibration is None

    fit, motion_s = w.calibrate_shoulder([0, 0, 90])
    assert np.linalg.norm(np.subtract(fit.center_m, true_c)) < 3e-3
    np.testing.assert_array_equal(w._gh_true, true_c)           # the person did not move
    np.testing.assert_allclose(w.gh_center_m, fit.center_m)
    assert w.L == pytest.approx(0.36, abs=2e-3)                  # the real arm, not the assumed one
    assert w.gh_calibration == fit.to_metadata(motion_s)
    assert motion_s > 20 and np.all(np.abs(w.ground_truth()[1:] - [0, 90]) < 2.0)   # back at the start
    # the reference mapping uses the fitted centre and length
    p_ref, _ = w.reference_flange_pose([0, 0, 90])
    np.testing.assert_allclose(p_ref, fit.center_m + Placement.default("left").R @ [0, 0, -w.L], atol=1e-12)

    after = _along(w, path)
    assert np.all(np.sqrt(np.mean(after[:, 1:] ** 2, axis=0)) < 0.5)
    # AR carries the brace's mounting error about the humerus, which no centre fit can see
    assert np.mean(np.abs(after[:, 0])) == pytest.approx(3.0, abs=0.3)


def test_set_gh_center_moves_the_robots_assumptions_not_the_person():
    w = TherapyWorld(side="right")
    try:
        true_c = w._gh_true.copy()
        c = w.gh_center_m + [0.01, -0.02, 0.015]
        q_before = w.check_path([[0, 0, 90], [0, 20, 90]])
        w.set_gh_center(c)
        np.testing.assert_array_equal(w._gh_true, true_c)
        np.testing.assert_allclose(w.gh_center_m, c)
        np.testing.assert_allclose(w.placement.p, c)
        assert not np.allclose(w.check_path([[0, 0, 90], [0, 20, 90]]), q_before)
        np.testing.assert_allclose(w.elbow_world([0, 0, 90]), c + w.placement.R @ [0, 0, 0.34], atol=1e-12)
    finally:
        w.close()


def test_encoder_noise_is_seeded_and_only_in_what_the_robot_reads():
    ws = [TherapyWorld(side="left", encoder_noise_deg=0.05, noise_seed=4) for _ in range(2)]
    quiet = TherapyWorld(side="left")
    try:
        a = np.array([ws[0].estimate() for _ in range(200)])
        b = np.array([ws[1].estimate() for _ in range(200)])
        np.testing.assert_array_equal(a, b)
        assert np.all(a.std(axis=0) > 0.01)
        np.testing.assert_allclose(a.mean(axis=0), quiet.estimate(), atol=0.05)
        np.testing.assert_array_equal(ws[0].joint_positions(), quiet.joint_positions())
        assert len({tuple(quiet.estimate()) for _ in range(5)}) == 1
    finally:
        for w in ws + [quiet]:
            w.close()


@pytest.mark.parametrize("side, lateral_z", [("left", -1.0), ("right", 1.0)])
def test_gh_offset_mm_is_anterior_superior_lateral(side, lateral_z):
    human = HumanArm.with_elbow_distance(0.34, gh_offset_m=(0.01, 0.02, lateral_z * 0.005))
    w = TherapyWorld(side=side, human=human)
    try:
        np.testing.assert_allclose(w.gh_offset_mm, [10.0, 20.0, 5.0])
    finally:
        w.close()
    assert TherapyWorld.gh_offset_mm.fget(type("W", (), {"human": HumanArm(), "side": side})()) is None
