"""Can the iiwa 7 hold the brace along a task path? (DESIGN.md section 9.)

Pure numpy: a task path in shoulder space is mapped to flange poses in the robot base frame
(shoulder state -> elbow pose -> flange pose through the brace tie -> base frame through the
placement) and followed with the robot's own damped-least-squares IK
(:func:`bullet_therapy.iiwa.ik`), seeded along the path so that the solution stays on one
branch, the one the controller will follow. A state is reachable when the IK converges and
every joint keeps ``margin_deg`` (5 deg) from its limit.

:func:`check_path` refuses a path with :class:`UnreachableError` naming the first state that
fails; :func:`search_placement` picks, for a path, the person's position relative to the robot
with the largest worst-case joint margin (what a therapist does when positioning the robot
beside the chair).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from . import iiwa
from .shoulder import BraceTie, UPPER_ARM_M, check_state, elbow_pose
from .errors import BadInput

#: Joint margin (deg) a reachable state must keep from every joint limit.
MARGIN_DEG = 5.0
#: IK position / orientation tolerance (m, rad).
IK_TOL = 1e-5
#: Null-space (limit-avoidance) steps of at most 0.02 rad per state along a path: the
#: posture drifts slowly away from the limits, as the controller's null-space term does.
NULLSPACE_STEPS_PER_DEG = 2


class UnreachableError(BadInput):
    """A shoulder state (or a path through it) the robot cannot hold with the joint margin.

    Attributes: ``index`` (row of the offending state in the path given), ``state_deg``,
    ``margin_deg`` (the margin reached there; NaN when the IK did not converge).
    """

    def __init__(self, message, index=None, state_deg=None, margin_deg=float("nan")):
        super().__init__(message)
        self.index = index
        self.state_deg = None if state_deg is None else np.asarray(state_deg, dtype=float)
        self.margin_deg = margin_deg


@dataclass(frozen=True)
class Placement:
    """Where the person sits relative to the robot (robot base frame).

    ``gh_m``: the treated arm's GH centre; ``facing_deg``: direction of the person's anterior
    axis (shoulder x) in the base xy-plane, degrees about +z from +x (-90: the person faces
    the robot's -y axis). The shoulder frame's y is the base +z (upright person).
    """

    gh_m: tuple = (-0.5, 0.6, 0.7)
    facing_deg: float = -90.0

    @classmethod
    def default(cls, side="left"):
        """The probe's placement (DESIGN.md section 9): the person faces the robot's -y
        axis, left GH centre at (-0.5, 0.6, 0.7) m; for the right arm its mirror image
        through the robot's yz-plane, GH at (+0.5, 0.6, 0.7) m."""
        if side == "left":
            return cls((-0.5, 0.6, 0.7), -90.0)
        if side == "right":
            return cls((0.5, 0.6, 0.7), -90.0)
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")

    @cached_property
    def R(self):
        """Rotation base <- shoulder frame (columns: shoulder x, y, z in the base frame)."""
        f = np.radians(self.facing_deg)
        x = np.array([np.cos(f), np.sin(f), 0.0])
        y = np.array([0.0, 0.0, 1.0])
        return np.column_stack([x, y, np.cross(x, y)])

    @cached_property
    def p(self):
        """The GH centre in the base frame, (3,)."""
        return np.asarray(self.gh_m, dtype=float)

    def to_base(self, p_s, R_s):
        """Pose in the shoulder frame (GH at the origin) -> robot base frame."""
        R = self.R
        return self.p + R @ np.asarray(p_s, dtype=float), R @ np.asarray(R_s, dtype=float)

    def to_shoulder(self, p_b, R_b):
        """Pose in the robot base frame -> shoulder frame (GH at the origin)."""
        R = self.R
        return R.T @ (np.asarray(p_b, dtype=float) - self.p), R.T @ np.asarray(R_b, dtype=float)

    def shifted(self, dx=0.0, dy=0.0, dz=0.0, dfacing=0.0):
        g = self.p + np.array([dx, dy, dz])
        return replace(self, gh_m=tuple(float(v) for v in g), facing_deg=self.facing_deg + dfacing)


def flange_pose(alpha_deg, side, placement, tie=BraceTie(), upper_arm_m=UPPER_ARM_M):
    """Flange pose (p, R) in the robot base frame that puts the elbow at ``alpha``."""
    p_s, R_s = elbow_pose(alpha_deg, side, upper_arm_m)
    p_b, R_b = placement.to_base(p_s, R_s)
    return tie.ee_from_elbow(p_b, R_b)


def _seeds(rng, n):
    """Starting configurations for the first IK: a few hand-made postures that suit a person
    beside the robot, then random ones inside the limits."""
    base = [
        np.radians([0, 60, 0, -90, 0, 60, 0]),
        np.radians([90, 45, 0, -90, 0, 45, 0]),
        np.radians([-90, 45, 0, -90, 0, 45, 0]),
        np.radians([120, 60, 0, -60, 0, 60, 0]),
        np.radians([60, 45, 0, -90, 90, 60, 0]),
        np.radians([120, 30, -60, -90, 0, -60, 0]),
    ]
    rand = [rng.uniform(-0.8, 0.8, 7) * iiwa.JOINT_LIMITS for _ in range(max(0, n - len(base)))]
    return base + rand


#: This process's deterministic answers (`remembered`): key -> arrays; and per kind of answer
#: [hits, misses] (a hit in memory or in the store; a miss was computed), for the tests and
#: the benchmarks.
_MEMORY: dict = {}
_MEMORY_MAX = 64
COUNTS: dict = {}


def _canon(v, h):
    """Feed ``v`` to hash ``h`` unambiguously: type tags, exact float bits, array shapes."""
    if v is None:
        h.update(b"N")
    elif isinstance(v, (bool, np.bool_)):
        h.update(b"b1" if v else b"b0")
    elif isinstance(v, (int, np.integer)):
        h.update(b"i" + str(int(v)).encode() + b";")
    elif isinstance(v, (float, np.floating)):
        h.update(b"f" + float(v).hex().encode() + b";")
    elif isinstance(v, str):
        b = v.encode()
        h.update(b"s" + str(len(b)).encode() + b":" + b)
    elif isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v, dtype=float)
        h.update(b"a" + repr(a.shape).encode() + a.tobytes())
    elif isinstance(v, (tuple, list)):
        h.update(b"(" + str(len(v)).encode() + b":")
        for x in v:
            _canon(x, h)
        h.update(b")")
    elif isinstance(v, dict):
        h.update(b"{" + str(len(v)).encode() + b":")
        for k in sorted(v):
            _canon(str(k), h)
            _canon(v[k], h)
        h.update(b"}")
    else:
        raise TypeError(f"answer_key: cannot key a {type(v).__name__}")


def answer_key(kind, fields):
    """The key of a deterministic answer: SHA-256 (hex) of its kind and of its arguments
    ``fields`` (a dict), every float by its exact bits."""
    h = hashlib.sha256()
    _canon(kind, h)
    _canon(fields, h)
    return h.hexdigest()


def clear_memory():
    """Forget this process's answers (a store's stay): the next question asks the store or
    computes."""
    _MEMORY.clear()


def remembered(kind, fields, compute, store=None):
    """The arrays ``compute()`` returns (a dict of name -> ndarray) for the question ``kind``,
    ``fields``: from this process's memory, else from ``store`` (``load(kind, key)`` /
    ``save(kind, key, arrays)``: the shell's `bullet_therapy.sim.ik_cache.DISK`), else computed
    (and kept in both). The caller gets its own copies. An exception from ``compute`` passes
    through and nothing is kept."""
    counts = COUNTS.setdefault(kind, [0, 0])
    key = answer_key(kind, fields)
    found = _MEMORY.get(key)
    if found is None and store is not None:
        found = store.load(kind, key)
    if found is not None:
        counts[0] += 1
    else:
        counts[1] += 1
        found = {k: np.array(v) for k, v in compute().items()}
        if store is not None:
            store.save(kind, key, found)
    if len(_MEMORY) >= _MEMORY_MAX:
        _MEMORY.clear()
    _MEMORY[key] = found
    return {k: v.copy() for k, v in found.items()}


def ik_restarts(p, R, seed=0, restarts=24, store=None):
    """The distinct IK solutions (more than 10 deg apart) of flange pose ``(p, R)`` from
    ``restarts`` starting postures (`_seeds`, drawn with ``seed``), each settled in the null
    space away from the joint limits: a list of ``(q, margin_deg)``, best margin first.
    Deterministic in its arguments (about 0.2 s): `remembered`, in ``store`` too."""
    def compute():
        rng = np.random.default_rng(seed)
        found = []
        for q0 in _seeds(rng, restarts):
            q, err = iiwa.ik(p, R, q0, iters=300)
            if err >= IK_TOL:
                continue
            # let the limit-avoidance term settle the null-space posture
            q, err = iiwa.ik(p, R, q, iters=600, nullspace_steps=150)
            if err < IK_TOL and all(np.max(np.abs(q - f[0])) > np.radians(10) for f in found):
                found.append((q, iiwa.joint_margin_deg(q)))
        found.sort(key=lambda f: -f[1])
        return {"q": np.array([q for q, _ in found]).reshape(len(found), 7),
                "margin_deg": np.array([m for _, m in found], dtype=float)}

    got = remembered("ik_restarts", {"p": np.asarray(p, dtype=float), "R": np.asarray(R, dtype=float),
                                     "seed": int(seed), "restarts": int(restarts), "tol": IK_TOL}, compute, store)
    return [(q, float(m)) for q, m in zip(got["q"], got["margin_deg"])]


def solve_state(alpha_deg, side, placement, tie=BraceTie(), upper_arm_m=UPPER_ARM_M, q_seed=None,
                restarts=24, seed=0, all_solutions=False):
    """IK for one shoulder state. With ``q_seed`` a single seeded solve; otherwise restarts,
    keeping the converged solution with the largest joint margin. Returns ``(q, margin_deg,
    err)``; ``q`` is None when nothing converged. With ``all_solutions`` (and no seed) returns
    the list of distinct converged ``(q, margin_deg)``, best margin first."""
    p, R = flange_pose(alpha_deg, side, placement, tie, upper_arm_m)
    if q_seed is not None:
        q, err = iiwa.ik(p, R, q_seed, iters=100, nullspace_steps=NULLSPACE_STEPS_PER_DEG)
        return (q if err < IK_TOL else None), iiwa.joint_margin_deg(q), err
    found = ik_restarts(p, R, seed, restarts)
    if all_solutions:
        return found
    if not found:
        return None, -np.inf, np.inf
    return found[0][0], found[0][1], 0.0


def densify(path_deg, max_step_deg=1.0):
    """Insert states so that consecutive states differ by at most ``max_step_deg`` per
    coordinate. Returns ``(dense (K, 3), source_index (K,))``, source_index the row of the
    given path each dense state comes after."""
    path = np.atleast_2d(np.asarray(path_deg, dtype=float))
    out = [path[0]]
    src = [0]
    for i in range(1, len(path)):
        n = int(np.ceil(np.max(np.abs(path[i] - path[i - 1])) / max_step_deg))
        for k in range(1, max(n, 1) + 1):
            out.append(path[i - 1] + (path[i] - path[i - 1]) * k / max(n, 1))
            src.append(i if k == max(n, 1) else i - 1)
    return np.array(out), np.array(src)


def _follow(dense, q0, side, placement, tie, upper_arm_m):
    """Seeded IK along a dense path from ``q0``. Returns ``(qs, margins, fail_index)`` with
    fail_index None when the whole path converged on one branch."""
    qs = np.empty((len(dense), 7))
    margins = np.empty(len(dense))
    q = q0
    for k, alpha in enumerate(dense):
        q_prev = q
        if k == 0:
            p, R = flange_pose(alpha, side, placement, tie, upper_arm_m)
            q, err = iiwa.ik(p, R, q_prev, iters=100)
            q = q if err < IK_TOL else None
        else:
            q, _, _ = solve_state(alpha, side, placement, tie, upper_arm_m, q_seed=q_prev)
        if q is None or np.max(np.abs(q - q_prev)) > np.radians(30.0):
            return qs[:k], margins[:k], k  # lost it, or jumped to another branch
        qs[k] = q
        margins[k] = iiwa.joint_margin_deg(q)
    return qs, margins, None


def check_path(path_deg, side="left", placement=None, tie=BraceTie(), upper_arm_m=UPPER_ARM_M,
               margin_deg=MARGIN_DEG, q_start=None, max_step_deg=1.0, candidates=8, store=None):
    """Check that the robot can follow a whole shoulder-space path, before anything moves.

    `remembered` (in ``store`` too: the world keeps it on disk, `bullet_therapy.sim.ik_cache`):
    every trial and every repetition of a study asks the same question (about 0.5 s of IK
    each time), and the answer depends on the arguments alone.

    ``path_deg``: (M, 3) states [AR, PE, SE] (waypoints or a sampled trajectory; the path
    between consecutive states is checked every ``max_step_deg``). The IK is followed along
    the path from each of up to ``candidates`` distinct solutions at the first state (or from
    ``q_start``), and the branch with the largest worst-case margin wins. Returns the joint
    path (K, 7) rad of the densified path. Raises :class:`UnreachableError` naming the first
    unreachable state (index in the given path, the state, and the margin found there) or
    ValueError for a state outside the anatomical ranges.
    """
    a = np.ascontiguousarray(np.asarray(path_deg, dtype=float))
    pl = Placement.default(side) if placement is None else placement
    fields = {"path_deg": a, "side": str(side), "gh_m": tuple(pl.gh_m), "facing_deg": pl.facing_deg,
              "mount_deg": tie.mount_deg, "offset_m": tuple(tie.offset_m), "upper_arm_m": upper_arm_m,
              "margin_deg": margin_deg, "q_start": None if q_start is None else np.asarray(q_start, dtype=float),
              "max_step_deg": max_step_deg, "candidates": int(candidates)}
    return remembered("check_path", fields, lambda: {"q": _check_path(
        a, side, pl, tie, upper_arm_m, margin_deg, q_start, max_step_deg, candidates)}, store)["q"]


def _check_path(path_deg, side, placement, tie, upper_arm_m, margin_deg, q_start, max_step_deg,
                candidates):
    placement = Placement.default(side) if placement is None else placement
    path = check_state(np.atleast_2d(np.asarray(path_deg, dtype=float)), what="task path")
    dense, src = densify(path, max_step_deg)
    if q_start is not None:
        starts = [np.asarray(q_start, dtype=float)]
    else:
        starts = [f[0] for f in solve_state(dense[0], side, placement, tie, upper_arm_m,
                                            all_solutions=True)[:candidates]]
    best = None  # (score, qs, margins, fail)
    for q0 in starts:
        qs, margins, fail = _follow(dense, q0, side, placement, tie, upper_arm_m)
        bad = np.nonzero(margins < margin_deg)[0]
        first_bad = int(bad[0]) if len(bad) else fail
        if first_bad is None:
            score = (1, float(margins.min()))
        else:
            score = (0, first_bad)  # the branch that gets furthest explains the failure best
        if best is None or score > best[0]:
            best = (score, qs, margins, fail, first_bad)
        if first_bad is None and score[1] > margin_deg + 10.0:
            break
    if best is None:
        k = 0
        reason = "no IK solution (out of the robot's reach)"
        m = float("nan")
    else:
        _, qs, margins, fail, k = best
        if k is None:
            return qs
        if fail is not None and k == fail:
            reason = "no IK solution on the branch the robot follows (out of reach)"
            m = float("nan")
        else:
            m = float(margins[k])
            reason = f"joint margin {m:.1f} deg < {margin_deg:g} deg"
    alpha = dense[k]
    i = int(src[k])
    raise UnreachableError(
        f"the robot cannot reach [AR, PE, SE] = [{alpha[0]:.1f}, {alpha[1]:.1f}, {alpha[2]:.1f}] deg "
        f"({side} arm, GH at {tuple(round(float(v), 3) for v in placement.gh_m)} m in the robot "
        f"base frame, 5 deg joint margins): {reason}",
        index=(i if np.allclose(alpha, path[i]) else i + 1), state_deg=alpha, margin_deg=m)


def path_margin(path_deg, side="left", placement=None, tie=BraceTie(), upper_arm_m=UPPER_ARM_M,
                max_step_deg=2.0):
    """Worst joint margin (deg) along a path; -inf when the IK loses it somewhere."""
    try:
        qs = check_path(path_deg, side, placement, tie, upper_arm_m, margin_deg=-np.inf,
                        max_step_deg=max_step_deg)
    except UnreachableError:
        return -np.inf
    return float(min(iiwa.joint_margin_deg(q) for q in qs))


def search_placement(path_deg, side="left", start=None, tie=BraceTie(), upper_arm_m=UPPER_ARM_M,
                     step_m=0.1, span=2, max_step_deg=2.0):
    """Grid search of the GH position (x, y in the base frame; height kept) around ``start``
    for the placement with the largest worst-case joint margin along a path.

    Returns ``(placement, margin_deg)``. Cost grows as (2 span + 1)^2 path checks.
    """
    start = Placement.default(side) if start is None else start
    best = (start, path_margin(path_deg, side, start, tie, upper_arm_m, max_step_deg))
    for i in range(-span, span + 1):
        for j in range(-span, span + 1):
            if i == 0 and j == 0:
                continue
            pl = start.shifted(dx=i * step_m, dy=j * step_m)
            m = path_margin(path_deg, side, pl, tie, upper_arm_m, max_step_deg)
            if m > best[1]:
                best = (pl, m)
    return best
