"""Shoulder kinematics against scipy's Euler sequences and hand-worked poses."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from bullet_therapy.shoulder import (
    BraceTie, elbow_pose, rot_x, shoulder_rotation, shoulder_state, wrap_deg)

MIRROR = np.diag([1.0, 1.0, -1.0])

ar = st.floats(-90, 90)
pe = st.floats(-20, 160)
se = st.floats(0, 144)
states = st.tuples(ar, pe, se)


def scipy_right(alpha):
    alpha = np.atleast_2d(alpha)
    return Rotation.from_euler("YXY", np.column_stack([alpha[:, 1], -alpha[:, 2], alpha[:, 0]]),
                               degrees=True).as_matrix()


@given(st.lists(states, min_size=1, max_size=20))
def test_rotation_matches_scipy_yxy_both_sides(alphas):
    a = np.array(alphas)
    R_right = scipy_right(a)
    np.testing.assert_allclose(shoulder_rotation(a, "right"), R_right, atol=1e-12)
    np.testing.assert_allclose(shoulder_rotation(a, "left"), MIRROR @ R_right @ MIRROR, atol=1e-12)


def test_single_state_shapes():
    R = shoulder_rotation([10, 20, 30])
    assert R.shape == (3, 3)
    p, R = elbow_pose([10, 20, 30])
    assert p.shape == (3,) and R.shape == (3, 3)
    assert shoulder_state(p, R).shape == (3,)
    p, R = elbow_pose(np.zeros((5, 3)))
    assert p.shape == (5, 3) and R.shape == (5, 3, 3)
    assert shoulder_state(p, R).shape == (5, 3)


def test_hand_worked_poses_left_arm():
    L = 0.34
    # Hanging at the side: the elbow straight below the GH centre.
    p, _ = elbow_pose([0, 0, 0], "left", L)
    np.testing.assert_allclose(p, [0, -L, 0], atol=1e-12)
    # PE = 0 is the frontal plane: abduction to the horizontal puts the elbow lateral, which
    # is -z for the left arm (z points to the subject's right).
    p, _ = elbow_pose([0, 0, 90], "left", L)
    np.testing.assert_allclose(p, [0, 0, -L], atol=1e-12)
    p, _ = elbow_pose([0, 0, 90], "right", L)
    np.testing.assert_allclose(p, [0, 0, L], atol=1e-12)
    # PE = 90: forward flexion, the elbow in front of the shoulder, on both sides.
    for side in ("left", "right"):
        p, R = elbow_pose([0, 90, 90], side, L)
        np.testing.assert_allclose(p, [L, 0, 0], atol=1e-12)
        # The elbow frame's +y points back up the humerus to the shoulder.
        np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=1e-12)


def test_forearm_points_along_elbow_x():
    # At [0, 0, 90] with no axial rotation the forearm (elbow flexed 90 deg) points forward.
    for side in ("left", "right"):
        _, R = elbow_pose([0, 0, 90], side)
        np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)
    # Positive axial rotation keeps its anatomical meaning on both arms: at 90 deg of
    # abduction, internal rotation turns the forward-pointing forearm down, by sin(AR).
    for side in ("left", "right"):
        _, R = elbow_pose([30, 0, 90], side)
        np.testing.assert_allclose(R[:, 0], [np.cos(np.radians(30)), -0.5, 0], atol=1e-12)


@settings(max_examples=300)
@given(st.lists(st.tuples(ar, pe, st.floats(0.6, 144)), min_size=1, max_size=30),
       st.sampled_from(["left", "right"]), st.floats(0.2, 0.5))
def test_state_round_trip_away_from_gimbal_lock(alphas, side, L):
    a = np.array(alphas)
    p, R = elbow_pose(a, side, L)
    np.testing.assert_allclose(shoulder_state(p, R, side), a, atol=1e-7)


def test_inverse_works_from_scipy_poses_not_only_its_own():
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(-90, 90, 500), rng.uniform(-20, 160, 500), rng.uniform(1, 144, 500)])
    R = scipy_right(a)
    p = R @ np.array([0.0, -0.31, 0.0])
    np.testing.assert_allclose(shoulder_state(p, R, "right"), a, atol=1e-8)
    np.testing.assert_allclose(shoulder_state(p * [1, 1, -1], MIRROR @ R @ MIRROR, "left"), a, atol=1e-8)


def test_gimbal_lock_holds_pe_and_is_continuous():
    # Pass through SE = 0 along a straight line in state space with PE fixed at 40 deg.
    se_path = np.concatenate([np.linspace(10, 0, 50), np.linspace(0, 10, 50)])
    a = np.column_stack([np.full(100, 15.0), np.full(100, 40.0), se_path])
    p, R = elbow_pose(a)
    est = shoulder_state(p, R)
    assert np.all(np.isfinite(est))
    # Below the lock, PE is held at its last value and AR takes the rest: PE + AR is exact.
    np.testing.assert_allclose(est[:, 1] + est[:, 0], 55.0, atol=1e-6)
    np.testing.assert_allclose(est[:, 1], 40.0, atol=1e-6)
    assert np.max(np.abs(np.diff(est, axis=0))) < 1.0


def test_gimbal_lock_uses_previous_or_zero():
    p, R = elbow_pose([20.0, 50.0, 0.0])
    est0 = shoulder_state(p, R)
    np.testing.assert_allclose(est0, [70.0, 0.0, 0.0], atol=1e-9)
    est = shoulder_state(p, R, previous=[5.0, 30.0, 2.0])
    np.testing.assert_allclose(est, [40.0, 30.0, 0.0], atol=1e-9)


@given(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
       st.lists(st.floats(-1e3, 1e3), min_size=9, max_size=9),
       st.sampled_from(["left", "right"]))
def test_never_nan_never_raises_for_finite_pose(p, R, side):
    est = shoulder_state(np.array(p), np.array(R).reshape(3, 3), side)
    assert est.shape == (3,) and np.all(np.isfinite(est))


def test_zero_pose_is_finite():
    assert np.all(np.isfinite(shoulder_state(np.zeros(3), np.zeros((3, 3)))))


def test_reports_states_outside_the_anatomical_range():
    # PE = 175 deg (outside [-20, 160]) built with scipy: measured as it is, not clipped.
    R = scipy_right([0.0, 175.0, 60.0])[0]
    p = R @ [0, -0.34, 0]
    np.testing.assert_allclose(shoulder_state(p, R, "right"), [0, 175, 60], atol=1e-9)


@pytest.mark.parametrize("alpha, name", [([100, 0, 90], "AR"), ([0, -30, 90], "PE"),
                                         ([0, 0, 150], "SE"), ([0, np.nan, 90], "PE")])
def test_forward_range_check_names_the_coordinate(alpha, name):
    with pytest.raises(ValueError, match=name):
        shoulder_rotation(alpha)
    with pytest.raises(ValueError, match=name):
        elbow_pose(alpha)


def test_bad_side_and_non_finite_pose_raise():
    with pytest.raises(ValueError, match="side"):
        shoulder_rotation([0, 0, 0], side="middle")
    with pytest.raises(ValueError, match="finite"):
        shoulder_state([np.nan, 0, 0], np.eye(3))


@given(states, st.floats(-180, 180), st.sampled_from(["left", "right"]))
def test_brace_tie_round_trip_and_default_convention(alpha, mount, side):
    p_el, R_el = elbow_pose(alpha, side)
    tie = BraceTie(mount_deg=mount, offset_m=(0.01, -0.02, 0.05))
    p_ee, R_ee = tie.ee_from_elbow(p_el, R_el)
    p2, R2 = tie.elbow_from_ee(p_ee, R_ee)
    np.testing.assert_allclose(p2, p_el, atol=1e-12)
    np.testing.assert_allclose(R2, R_el, atol=1e-12)


def test_default_tie_flange_z_along_humerus_x_along_forearm():
    _, R_el = elbow_pose([0, 30, 80])
    _, R_ee = BraceTie().ee_from_elbow(np.zeros(3), R_el)
    np.testing.assert_allclose(R_ee, R_el @ rot_x(-90), atol=1e-12)
    np.testing.assert_allclose(R_ee[:, 2], R_el[:, 1], atol=1e-12)   # towards the shoulder
    np.testing.assert_allclose(R_ee[:, 0], R_el[:, 0], atol=1e-12)   # along the forearm


@settings(max_examples=300)
@given(st.lists(st.floats(1e-3, 2) | st.floats(-2, -1e-3), min_size=3, max_size=3),
       st.lists(st.floats(1e-3, 1) | st.floats(-1, -1e-3), min_size=9, max_size=9),
       st.sampled_from(["left", "right"]), st.none() | states)
def test_single_pose_path_equals_the_batch_path(p, R, side, previous):
    # One pose takes a plain-float path for speed; it must agree with the vectorised one.
    # (Exact zeros are left out: atan2 of signed zeros is a matter of rounding order.)
    p, R = np.array(p), np.array(R).reshape(3, 3)
    one = shoulder_state(p, R, side, previous=previous)
    batch = shoulder_state(p[None], R[None], side, previous=previous)[0]
    np.testing.assert_allclose(wrap_deg(one - batch), 0.0, atol=1e-9)
