"""The brace: the rigid tie between the robot's flange and the person's forearm.

In the simulation it is a fixed PyBullet constraint through the end-effector-to-elbow tie
(`bullet_therapy.shoulder.BraceTie`, as it is really clamped); `brace_error` says how far the
solver lets it stray from rigid.
"""

from __future__ import annotations

import math

import numpy as np

from .. import iiwa
from .connection import p, quat_from_matrix
from .human import H_FOREARM

__all__ = ["tie_brace", "brace_error"]


def tie_brace(cid, robot, body, arm, tie):
    """JOINT_FIXED constraint flange <-> forearm (returns its id): the elbow frame is at the
    tie's offset and orientation in the flange frame, and on the humerus axis
    ``arm.brace_offset_m`` beyond the elbow in the forearm link (constraint frames are relative
    to the links' centres of mass)."""
    fl_com = np.asarray(iiwa.LINK_INERTIA[8][1])
    (_, _), (_, c_f) = arm.segments()
    lu = arm.upper_arm_m
    c_f_local = c_f - np.array([0.0, -lu, 0.0])
    elbow_in_forearm = np.array([0.0, -arm.brace_offset_m, 0.0])
    constraint = p.createConstraint(
        robot, iiwa.FLANGE_LINK, body, H_FOREARM, p.JOINT_FIXED, [0, 0, 0],
        list(np.asarray(tie.offset_m, float) - fl_com), list(elbow_in_forearm - c_f_local),
        quat_from_matrix(tie.ee_R_elbow), [0, 0, 0, 1], physicsClientId=cid)
    p.changeConstraint(constraint, maxForce=5000.0, physicsClientId=cid)
    return constraint


def brace_error(cid, robot, body, arm, tie):
    """How far the brace constraint is from rigid: (position mm, angle deg) between the
    flange's elbow frame and the arm's elbow frame."""
    ls = p.getLinkState(robot, iiwa.FLANGE_LINK, computeForwardKinematics=1, physicsClientId=cid)
    R_f = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
    p_e, R_e = tie.elbow_from_ee(np.array(ls[4]), R_f)
    hs = p.getLinkState(body, H_FOREARM, computeForwardKinematics=1, physicsClientId=cid)
    R_h = np.array(p.getMatrixFromQuaternion(hs[5])).reshape(3, 3)
    p_h = np.array(hs[4]) + R_h @ np.array([0.0, -arm.brace_offset_m, 0.0])
    ang = math.degrees(np.linalg.norm(iiwa.rotvec_from_matrix(R_e @ R_h.T)))
    return float(np.linalg.norm(p_e - p_h) * 1000.0), ang
