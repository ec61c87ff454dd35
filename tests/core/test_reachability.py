"""Task paths against the iiwa 7's reach (pure numpy: IK of the robot's own model)."""

import numpy as np
import pytest

from bullet_therapy import iiwa
from bullet_therapy.reachability import (Placement, UnreachableError, check_path, densify,
                                         flange_pose, solve_state)
from bullet_therapy.shoulder import BraceTie, shoulder_state

TASKS = {
    "A": [[0, 0, 90], [0, 90, 90]],
    "B": [[0, 0, 90], [0, 85, 90], [0, 85, 115]],
    "C": [[0, 0, 90], [0, 80, 90], [0, 80, 115], [0, 20, 115], [0, 0, 90]],
}


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("task", sorted(TASKS))
def test_planned_tasks_are_reachable_with_margin(task, side):
    qs = check_path(TASKS[task], side)
    margins = [iiwa.joint_margin_deg(q) for q in qs]
    assert min(margins) >= 5.0
    # one branch: no joint jumps between consecutive (1 deg apart) states
    assert np.max(np.abs(np.diff(qs, axis=0))) < np.radians(30)
    # and the joint path really puts the elbow where the path says
    dense, _ = densify(TASKS[task])
    pl = Placement.default(side)
    tie = BraceTie()
    for alpha, q in zip(dense[::15], qs[::15]):
        pf, Rf = iiwa.fk(q)
        pe, Re = tie.elbow_from_ee(pf, Rf)
        ps, Rs = pl.to_shoulder(pe, Re)
        assert np.allclose(shoulder_state(ps, Rs, side), alpha, atol=1e-3)


def test_unreachable_path_names_the_first_bad_state():
    path = [[0, 0, 90], [0, 0, 100], [0, 0, 130]]
    with pytest.raises(UnreachableError) as ei:
        check_path(path, "left")
    e = ei.value
    assert isinstance(e, ValueError)
    assert e.index == 2
    assert "[AR, PE, SE]" in str(e) and "left arm" in str(e)
    assert 100.0 < e.state_deg[2] < 130.0 and e.state_deg[1] == 0.0


def test_unreachable_waypoint_itself():
    with pytest.raises(UnreachableError) as ei:
        check_path([[0, 0, 90], [0, 150, 90]], "right")
    assert ei.value.index == 1


def test_state_outside_anatomy_is_a_value_error():
    with pytest.raises(ValueError, match="SE"):
        check_path([[0, 0, 90], [0, 0, 150]], "left")


def test_placement_frames_and_mirror():
    for side in ("left", "right"):
        pl = Placement.default(side)
        R = pl.R
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R[:, 0], [0, -1, 0])  # the person faces the robot's -y axis
        assert np.allclose(R[:, 1], [0, 0, 1])
    assert Placement.default("left").gh_m == (-0.5, 0.6, 0.7)
    assert Placement.default("right").gh_m == (0.5, 0.6, 0.7)
    # the right setup is the mirror image through the robot's yz-plane; with the same brace
    # (flange x along the forearm) the flange frame is mirrored through its own xz-plane,
    # i.e. the mirrored robot's wrist turned 180 deg about the flange axis
    S = np.diag([-1.0, 1.0, 1.0])
    for alpha in ([0, 0, 90], [10, 40, 100], [0, 80, 115]):
        pl_, Rl = flange_pose(alpha, "left", Placement.default("left"))
        pr, Rr = flange_pose(alpha, "right", Placement.default("right"))
        assert np.allclose(pr, S @ pl_) and np.allclose(Rr, S @ Rl @ np.diag([1.0, -1.0, 1.0]))


def test_start_pose_elbow_position():
    # left arm at [0, 0, 90]: elbow 0.34 m lateral (robot +x) of the GH centre
    pf, Rf = flange_pose([0, 0, 90], "left", Placement.default("left"))
    assert np.allclose(pf, [-0.16, 0.6, 0.7])
    # flange z along the humerus towards the shoulder: robot -x
    assert np.allclose(Rf[:, 2], [-1, 0, 0])


def test_solve_state_margin():
    q, m, err = solve_state([0, 0, 90], "left", Placement.default("left"))
    assert q is not None and m > 20.0
