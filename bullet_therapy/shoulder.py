"""Shoulder kinematics: shoulder state <-> elbow pose, both arms (DESIGN.md section 1).

The shoulder state is ``alpha = [AR, PE, SE]`` in degrees (paper eq. 1): axial rotation,
plane of elevation and elevation of the humerus relative to the thorax-fixed shoulder
frame (x anterior, y superior, z lateral to the subject's right, origin at the
glenohumeral (GH) centre). The humerus orientation follows the ISB Y-X'-Y'' sequence,

    R(alpha) = R_y(PE) @ R_x(-SE) @ R_y(AR)          (right arm)

and the left arm is its mirror image through the sagittal plane, ``M = diag(1, 1, -1)``:
``R_left = M R_right M``. The elbow sits at ``R @ [0, -L, 0]`` from the GH centre.

The robot never sees the shoulder: it sees its flange. `BraceTie` is the rigid tie between
the end-effector (flange) frame and the elbow frame that the brace makes, so that the
estimator is ``shoulder_state(*tie.elbow_from_ee(p_ee, R_ee))``.

Everything here is pure numpy and vectorised: a single state is shape (3,), a batch (N, 3).

>>> p, R = elbow_pose([0.0, 0.0, 90.0])          # left arm, abducted to the horizontal
>>> [round(float(v), 3) + 0.0 for v in p]     # medial (-z) for the left arm
[0.0, 0.0, -0.34]
>>> [round(float(v), 6) + 0.0 for v in shoulder_state(p, R)]
[0.0, 0.0, 90.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Anatomical ranges of [AR, PE, SE] in degrees (paper Sec. II-A).
RANGES_DEG = ((-90.0, 90.0), (-20.0, 160.0), (0.0, 144.0))
COORDINATES = ("AR", "PE", "SE")
SIDES = ("left", "right")

#: Upper-arm length plus brace offset, GH centre to the elbow frame origin.
UPPER_ARM_M = 0.34

#: Below this elevation PE and AR are not separable (gimbal lock of the Y-X-Y sequence).
GIMBAL_LOCK_SE_DEG = 0.5

_MIRROR = np.diag([1.0, 1.0, -1.0])


def rot_x(angle_deg):
    """Rotation matrices about x, shape (..., 3, 3), for angles in degrees."""
    return _axis_rotation(angle_deg, 0)


def rot_y(angle_deg):
    """Rotation matrices about y, shape (..., 3, 3), for angles in degrees."""
    return _axis_rotation(angle_deg, 1)


def rot_z(angle_deg):
    """Rotation matrices about z, shape (..., 3, 3), for angles in degrees."""
    return _axis_rotation(angle_deg, 2)


def _axis_rotation(angle_deg, axis):
    a = np.radians(np.asarray(angle_deg, dtype=float))
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out = np.zeros(a.shape + (3, 3))
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def check_state(alpha_deg, ranges_deg=RANGES_DEG, what="shoulder state"):
    """Return alpha as a float array, raising ValueError naming the first bad coordinate.

    ``ranges_deg`` is ``((lo, hi),) * 3`` for [AR, PE, SE]; a task or an operator may pass
    limits narrower than the anatomical ones.
    """
    alpha = np.asarray(alpha_deg, dtype=float)
    if alpha.shape == (3,):
        # one state, the controller's every 40 ms: plain floats, the full check only to name a fault
        (a, b, c), ((a0, a1), (b0, b1), (c0, c1)) = alpha.tolist(), ranges_deg
        if a0 - 1e-9 <= a <= a1 + 1e-9 and b0 - 1e-9 <= b <= b1 + 1e-9 and c0 - 1e-9 <= c <= c1 + 1e-9:
            return alpha
    if alpha.shape[-1:] != (3,) or alpha.ndim > 2:
        raise ValueError(f"{what}: expected [AR, PE, SE] of shape (3,) or (N, 3), got {alpha.shape}")
    for j, (name, (lo, hi)) in enumerate(zip(COORDINATES, ranges_deg)):
        col = alpha[..., j]
        if not np.all(np.isfinite(col)):
            raise ValueError(f"{what}: {name} is not finite")
        bad = (col < lo - 1e-9) | (col > hi + 1e-9)
        if np.any(bad):
            value = float(np.atleast_1d(col)[np.atleast_1d(bad)][0])
            raise ValueError(f"{what}: {name} = {value:g} deg is outside [{lo:g}, {hi:g}]")
    return alpha


def _check_side(side):
    if side not in SIDES:
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")


def shoulder_rotation(alpha_deg, side="left"):
    """Humerus orientation in the shoulder frame for ``alpha = [AR, PE, SE]`` (deg).

    Right arm: ``R_y(PE) @ R_x(-SE) @ R_y(AR)``; left arm ``M R M`` with ``M = diag(1, 1, -1)``.
    Returns (3, 3) for one state or (N, 3, 3) for N. Raises ValueError when a coordinate is
    outside the anatomical range.
    """
    _check_side(side)
    alpha = check_state(alpha_deg)
    R = rot_y(alpha[..., 1]) @ rot_x(-alpha[..., 2]) @ rot_y(alpha[..., 0])
    if side == "left":
        R = _MIRROR @ R @ _MIRROR
    return R


def elbow_pose(alpha_deg, side="left", upper_arm_m=UPPER_ARM_M):
    """Elbow frame (position, rotation) in the shoulder frame, GH centre at the origin.

    The elbow frame is the humerus frame carried to the elbow: its +y points up the humerus
    to the shoulder and the forearm (elbow flexed 90 deg) lies along its +x.
    Returns ``(p, R)`` with shapes (3,), (3, 3) or (N, 3), (N, 3, 3).
    """
    if not (np.isfinite(upper_arm_m) and upper_arm_m > 0):
        raise ValueError(f"upper_arm_m: must be positive and finite, got {upper_arm_m!r}")
    R = shoulder_rotation(alpha_deg, side)
    # M [0, -L, 0] = [0, -L, 0], so the mirrored arm needs no separate position formula.
    p = -upper_arm_m * R[..., :, 1]
    return p, R


def shoulder_state(position, rotation, side="left", previous=None):
    """Estimate ``alpha = [AR, PE, SE]`` (deg) from the elbow pose in the shoulder frame.

    With d the direction GH -> elbow and R the elbow orientation (mirrored into the right
    arm's frame for a left arm):

        PE = atan2(d_x, d_z),  SE = atan2(hypot(d_x, d_z), -d_y),  AR = atan2(-R[1,0], R[1,2])

    exact wherever sin(SE) > 0. Below 0.5 deg of SE (gimbal lock, ``R = R_y(PE + AR)``) PE is
    held at its previous value (``previous[1]``; in a batch, the estimate of the sample
    before; 0 when there is none) and AR takes the rest, so the estimate stays continuous.

    Never raises for a finite pose and never returns NaN: it reports what it measures, even
    outside the anatomical ranges. Accepts (3,), (3, 3) or (N, 3), (N, 3, 3).
    """
    _check_side(side)
    p = np.asarray(position, dtype=float)
    R = np.asarray(rotation, dtype=float)
    if p.shape == (3,) and R.shape == (3, 3):
        return state_of_one_pose(p.tolist(), R.tolist(), side, previous)
    if p.shape[-1:] != (3,) or R.shape[-2:] != (3, 3) or p.shape[:-1] != R.shape[:-2] or p.ndim > 2:
        raise ValueError(f"shoulder_state: position {p.shape} and rotation {R.shape} do not match")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise ValueError("shoulder_state: position or rotation is not finite")
    if side == "left":
        p = p * np.array([1.0, 1.0, -1.0])
        R = _MIRROR @ R @ _MIRROR
    single = p.ndim == 1
    p = np.atleast_2d(p)
    R = R.reshape(-1, 3, 3)

    # atan2 is scale-free, so the direction needs no normalisation (and a zero vector no NaN).
    pe = np.degrees(np.arctan2(p[:, 0], p[:, 2]))
    se = np.degrees(np.arctan2(np.hypot(p[:, 0], p[:, 2]), -p[:, 1]))
    ar = np.degrees(np.arctan2(-R[:, 1, 0], R[:, 1, 2]))

    locked = se < GIMBAL_LOCK_SE_DEG
    if np.any(locked):
        pe_prev = 0.0 if previous is None else float(np.asarray(previous, dtype=float)[1])
        # Forward-fill PE from the last unlocked sample: the "previous" of a locked sample is
        # the estimate just before it, which is itself held if that one was locked too.
        last = np.where(~locked, np.arange(len(pe)), -1)
        last = np.maximum.accumulate(last)
        held = np.where(last >= 0, pe[np.maximum(last, 0)], pe_prev)
        pe = np.where(locked, held, pe)
        psi = np.degrees(np.arctan2(R[:, 0, 2] - R[:, 2, 0], R[:, 0, 0] + R[:, 2, 2]))
        ar = np.where(locked, wrap_deg(psi - pe), ar)
    alpha = np.stack([ar, pe, se], axis=-1)
    return alpha[0] if single else alpha


def state_of_one_pose(p, R, side, previous):
    """`shoulder_state` for one pose given as plain lists (``p`` 3 floats, ``R`` 3 rows of 3),
    without the side and shape checks: the estimator runs it at 100 Hz inside the physics
    loop, where numpy's per-call overhead would cost ten times the work."""
    if not all(map(math.isfinite, p + R[0] + R[1] + R[2])):
        raise ValueError("shoulder_state: position or rotation is not finite")
    x, y, z = p
    if side == "left":
        # Mirror into the right arm's frame: p -> M p, R -> M R M with M = diag(1, 1, -1).
        z = -z
        r10, r12 = R[1][0], -R[1][2]
        r00, r02, r20, r22 = R[0][0], -R[0][2], -R[2][0], R[2][2]
    else:
        r10, r12 = R[1][0], R[1][2]
        r00, r02, r20, r22 = R[0][0], R[0][2], R[2][0], R[2][2]
    pe = math.degrees(math.atan2(x, z))
    se = math.degrees(math.atan2(math.hypot(x, z), -y))
    if se < GIMBAL_LOCK_SE_DEG:
        pe = 0.0 if previous is None else float(previous[1])
        psi = math.degrees(math.atan2(r02 - r20, r00 + r22))
        ar = (psi - pe + 180.0) % 360.0 - 180.0
    else:
        ar = math.degrees(math.atan2(-r10, r12))
    return np.array([ar, pe, se])


def wrap_deg(angle_deg):
    """Wrap angles to [-180, 180)."""
    return (np.asarray(angle_deg, dtype=float) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class BraceTie:
    """The brace's rigid tie between the robot flange frame and the elbow frame.

    ``R_elbow = R_ee @ ee_R_elbow`` and ``p_elbow = p_ee + R_ee @ offset_m``, with
    ``ee_R_elbow = R_z(mount_deg) @ R_x(+90 deg)``: by default (mount 0) the flange z axis
    runs along the humerus towards the shoulder and flange x along the forearm (paper
    Fig. 2: the elbow frame coincides with the end-effector frame); ``mount_deg`` is the
    angle at which the brace is clamped about the flange axis. ``offset_m`` is where the
    elbow frame origin lies in the flange frame.
    """

    mount_deg: float = 0.0
    offset_m: tuple = field(default=(0.0, 0.0, 0.0))

    @property
    def ee_R_elbow(self):
        return rot_z(self.mount_deg) @ rot_x(90.0)

    def elbow_from_ee(self, p_ee, R_ee):
        """Elbow pose from the flange pose (any frame; shapes (3,),(3,3) or batched)."""
        R_ee = np.asarray(R_ee, dtype=float)
        p_elbow = np.asarray(p_ee, dtype=float) + R_ee @ np.asarray(self.offset_m, dtype=float)
        return p_elbow, R_ee @ self.ee_R_elbow

    def ee_from_elbow(self, p_elbow, R_elbow):
        """Flange pose that puts the elbow at ``(p_elbow, R_elbow)`` (inverse of the above)."""
        R_ee = np.asarray(R_elbow, dtype=float) @ self.ee_R_elbow.T
        p_ee = np.asarray(p_elbow, dtype=float) - R_ee @ np.asarray(self.offset_m, dtype=float)
        return p_ee, R_ee


def asl_to_shoulder_frame(asl, side="left"):
    """A displacement given as (anterior, superior, lateral) in the shoulder frame's axes
    (x anterior, y superior, z to the subject's right): lateral is -z for the left arm."""
    _check_side(side)
    a = np.array(asl, dtype=float)
    a[..., 2] *= -1.0 if side == "left" else 1.0
    return a


def shoulder_frame_to_asl(xyz, side="left"):
    """The inverse of `asl_to_shoulder_frame`."""
    return asl_to_shoulder_frame(xyz, side)
