"""Where the robot's joints go: the IK of a pose to start from, and the joint path a task's
reachability check validated, which the null-space reference posture follows."""

from __future__ import annotations

import numpy as np

from .. import iiwa
from ..reachability import UnreachableError, densify, ik_restarts
from .ik_cache import DISK

__all__ = ["CheckedPath", "solve_pose"]


def solve_pose(alpha, p_f, R_f, side, seed, q_seed=None, nominal=None):
    """Joint angles for the flange pose ``(p_f, R_f)`` that puts the arm at ``alpha``.

    From ``q_seed`` if it gets there; without a seed, ``nominal`` (the flange pose the robot
    assumes for ``alpha``) first gives one: its best IK restart. Else restarts from
    ``seed``; raises UnreachableError (naming ``alpha`` and ``side``) if none is found."""
    if q_seed is None and nominal is not None:
        found = ik_restarts(*nominal, seed=seed, store=DISK)
        q_seed = found[0][0] if found else None
    if q_seed is not None:
        q, err = iiwa.ik(p_f, R_f, q_seed, iters=300)
        if err < 1e-5:
            return q
    rng_best = None
    for k in range(3):
        sols = ik_restarts(p_f, R_f, seed=seed + k, store=DISK)
        if sols:
            rng_best = sols[0][0]
            break
    if rng_best is None:
        raise UnreachableError(
            f"unreachable state [AR, PE, SE] = {list(np.round(alpha, 1))} deg ({side} arm): "
            "no IK solution (out of the robot's reach)", index=0, state_deg=alpha)
    return rng_best


class CheckedPath:
    """A task path (M, 3) deg as the reachability check left it: its densified states and
    the joint path ``joints`` (K, 7) rad it validated (with its margins); ``start`` is where
    the next settle begins. `posture` follows it."""

    def __init__(self, alpha_path_deg, joints):
        self.states, _ = densify(np.atleast_2d(np.asarray(alpha_path_deg, dtype=float)))
        self.joints = joints
        self.start = joints[0]
        self.index = 0                  # where along the path the reference was last

    def posture(self, alpha_ref):
        """The joint path interpolated at the reference (deg), so the robot stays on that
        branch; None when the reference is not within 2 deg of the path near where it was."""
        A, Q = self.states, self.joints
        i0 = self.index
        lo, hi = max(0, i0 - 5), min(len(A), i0 + 60)
        d = np.max(np.abs(A[lo:hi] - alpha_ref), axis=1)
        j = int(np.argmin(d)) + lo
        if not d[j - lo] < 2.0:
            return None
        self.index = j
        # interpolate towards the neighbour on the side of the reference
        best = Q[j]
        for n in (j - 1, j + 1):
            if 0 <= n < len(A):
                seg = A[n] - A[j]
                L2 = float(seg @ seg)
                if L2 > 0:
                    u = float((alpha_ref - A[j]) @ seg) / L2
                    if 0.0 < u <= 1.0:
                        best = Q[j] + u * (Q[n] - Q[j])
                        break
        return best
