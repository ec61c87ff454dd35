"""KUKA LBR iiwa 7 R800: constants, forward kinematics, Jacobian and inverse kinematics.

Pure numpy (no PyBullet): this is the robot's *own* model, the one its controller and the
shoulder-state estimator use, so that nothing the robot computes comes from the simulator.
It must agree with ``assets/urdf/iiwa7.urdf`` (written by :func:`urdf_text`); the tests check
the FK against PyBullet's ``getLinkState``.

Kinematic convention (as the real robot and iiwa_stack): at ``q = 0`` the arm stands straight
up along the base z axis and every link frame is parallel to the base frame; the joint axes
are z, y, z, -y, z, y, z. Link offsets d = 0.34 / 0.40 / 0.40 / 0.126 m: shoulder (A2) at
0.34 m above the base, elbow (A4) 0.40 m further, wrist (A6) 0.40 m further, flange 0.126 m
beyond the wrist. Masses and inertias follow iiwa_stack's ``iiwa7.xacro`` (re-expressed in
these frames).

>>> p, R = fk(np.zeros(7))
>>> [round(float(v), 3) + 0.0 for v in p]
[0.0, 0.0, 1.266]
"""

from __future__ import annotations

import math

import numpy as np

N_JOINTS = 7

#: Link offsets d1 (base to A2), d3 (A2 to A4), d5 (A4 to A6), d7 (A6 to flange), metres.
D_BS, D_SE, D_EW, D_WF = 0.34, 0.40, 0.40, 0.126

#: Joint limits, velocity limits and torque limits (KUKA LBR iiwa 7 R800 data sheet).
JOINT_LIMITS_DEG = np.array([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0])
VELOCITY_LIMITS_DEG_S = np.array([98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0])
TORQUE_LIMITS_NM = np.array([176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0])
JOINT_LIMITS = np.radians(JOINT_LIMITS_DEG)
VELOCITY_LIMITS = np.radians(VELOCITY_LIMITS_DEG_S)

#: Joint axes in the parent link frame (all frames parallel to the base at q = 0).
AXES = np.array([[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]], float)
_AXIS_ID = (2, 1, 2, -1, 2, 1, 2)  # z, y, z, -y, z, y, z

#: Position of joint i's origin in link i-1's frame (link 0 = base), metres; the last row is
#: the flange (link ``iiwa_link_ee``) in link 7's frame. Joints 1, 3, 5, 7 sit on the link
#: axes where iiwa_stack puts them (0.15, 0.55, 0.95, 1.221 m at q = 0).
OFFSETS = np.array([
    [0.0, 0.0, 0.15],
    [0.0, 0.0, 0.19],   # A2 at 0.34
    [0.0, 0.0, 0.21],
    [0.0, 0.0, 0.19],   # A4 at 0.74
    [0.0, 0.0, 0.21],
    [0.0, 0.0, 0.19],   # A6 at 1.14
    [0.0, 0.0, 0.081],
    [0.0, 0.0, 0.045],  # flange at 1.266
])

#: Link inertial data (link 0 = base, 1..7, and the flange plate with the brace mount):
#: mass kg, centre of mass in the link frame m, principal inertia about the COM kg m^2
#: (axes parallel to the link frame). Links 0-7 from iiwa_stack's iiwa7.xacro.
LINK_INERTIA = [
    (5.0, (-0.1, 0.0, 0.07), (0.05, 0.06, 0.03)),
    (4.0, (0.0, -0.03, 0.12), (0.1, 0.09, 0.02)),
    (4.0, (-0.0003, 0.042, 0.059), (0.05, 0.044, 0.018)),
    (3.0, (0.0, 0.03, 0.13), (0.08, 0.075, 0.01)),
    (2.7, (0.0, -0.034, 0.067), (0.03, 0.029, 0.01)),
    (1.7, (-0.0001, -0.021, 0.076), (0.02, 0.018, 0.005)),
    (1.8, (0.0, -0.0603, 0.0006), (0.005, 0.0047, 0.0036)),
    (0.3, (0.0, 0.0, 0.02), (0.001, 0.001, 0.001)),
    # media flange + brace mounting plate, rigid with link 7 (COM at the flange origin)
    (0.4, (0.0, 0.0, 0.0), (0.0006, 0.0006, 0.001)),
]

LINK_NAMES = [f"iiwa_link_{i}" for i in range(8)] + ["iiwa_link_ee"]
JOINT_NAMES = [f"iiwa_joint_{i}" for i in range(1, 8)] + ["iiwa_joint_ee"]
#: PyBullet link index of the flange (the fixed joint after joint 7).
FLANGE_LINK = 7


def _rot(axis_id, c, s):
    if axis_id == 2:
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    if axis_id == 1:
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    # -y: rotation by -q about y
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _frames_scalar(q, every=True):
    """Scalar-Python FK (faster than small numpy matmuls): list of (p, x, y, z) tuples, of
    every link or (``every`` false) of the flange only."""
    x0, x1, x2 = 1.0, 0.0, 0.0
    y0, y1, y2 = 0.0, 1.0, 0.0
    z0, z1, z2 = 0.0, 0.0, 1.0
    p0 = p1 = 0.0
    p2 = 0.0
    out = []
    cos, sin = math.cos, math.sin
    for i in range(7):
        d = _OFFSET_Z[i]
        p0 += z0 * d
        p1 += z1 * d
        p2 += z2 * d
        qi = float(q[i])
        c, s = cos(qi), sin(qi)
        a = _AXIS_ID[i]
        if a == 2:
            x0, x1, x2, y0, y1, y2 = (c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2,
                                      c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2)
        elif a == 1:
            x0, x1, x2, z0, z1, z2 = (c * x0 - s * z0, c * x1 - s * z1, c * x2 - s * z2,
                                      s * x0 + c * z0, s * x1 + c * z1, s * x2 + c * z2)
        else:
            x0, x1, x2, z0, z1, z2 = (c * x0 + s * z0, c * x1 + s * z1, c * x2 + s * z2,
                                      c * z0 - s * x0, c * z1 - s * x1, c * z2 - s * x2)
        if every:
            out.append((p0, p1, p2, x0, x1, x2, y0, y1, y2, z0, z1, z2))
    d = _OFFSET_Z[7]
    out.append((p0 + z0 * d, p1 + z1 * d, p2 + z2 * d, x0, x1, x2, y0, y1, y2, z0, z1, z2))
    return out


_OFFSET_Z = tuple(float(v) for v in OFFSETS[:, 2])


def fk_frames(q):
    """Joint origins and orientations of links 1..7 and the flange, base frame.

    Returns ``(P, R)`` with P (8, 3) and R (8, 3, 3): rows 0..6 are links 1..7 (at their
    joint origin, after the joint rotation), row 7 the flange.
    """
    F = np.array(_frames_scalar(q))
    P = F[:, :3]
    R = F[:, 3:].reshape(8, 3, 3).transpose(0, 2, 1)  # columns x, y, z
    return P, R


def fk(q):
    """Flange pose ``(p (3,), R (3, 3))`` in the robot base frame for joint angles q (rad)."""
    f = _frames_scalar(q, every=False)[0]
    return np.array(f[:3]), np.array(f[3:]).reshape(3, 3).T


def jacobian(q):
    """Geometric Jacobian (6, 7) of the flange, base frame: rows [v; omega].

    Also returns the flange pose: ``J, p, R``.
    """
    F = _frames_scalar(q)
    f7 = F[7]
    ex, ey, ez = f7[0], f7[1], f7[2]
    cols = []
    for i in range(7):
        f = F[i]
        # joint i's axis in the base frame is link i's axis (the joint rotation leaves it
        # alone): z for joints 1, 3, 5, 7, +-y for 2, 4, 6
        if i % 2 == 0:
            z0, z1, z2 = f[9], f[10], f[11]
        elif i == 3:
            z0, z1, z2 = f[6] * -1.0, f[7] * -1.0, f[8] * -1.0
        else:
            z0, z1, z2 = f[6], f[7], f[8]
        r0, r1, r2 = ex - f[0], ey - f[1], ez - f[2]
        cols.append((z1 * r2 - z2 * r1, z2 * r0 - z0 * r2, z0 * r1 - z1 * r0, z0, z1, z2))   # z x r; z
    J = np.array(cols).T.copy()          # C order, as BLAS saw it before (the same sums)
    return J, np.array(f7[:3]), np.array(f7[3:]).reshape(3, 3).T


def rotvec_from_matrix(R):
    """Rotation vector (axis * angle, rad) of a rotation matrix; robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    w = _rotvec_fast(R)
    if w is not None:
        return np.array(w)
    # near pi: the axis from the symmetric part
    angle = math.acos(min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    B = (R + np.eye(3)) / 2.0
    k = int(np.argmax(np.diag(B)))
    axis = B[:, k] / math.sqrt(max(B[k, k], 1e-12))
    if np.dot(axis, w) < 0:
        axis = -axis
    return axis * angle


def pose_error(p_target, R_target, p, R):
    """6-vector [p_target - p; rotvec(R_target R^T)] (base frame)."""
    e = np.empty(6)
    e[:3] = np.asarray(p_target) - p
    e[3:] = rotvec_from_matrix(np.asarray(R_target) @ R.T)
    return e


def _rotvec_fast(R):
    """The rotation vector of a (3, 3) array in plain floats (numpy's per-call overhead on
    3-vectors would cost more than the work: the IK's inner loop), or None within 1e-4 rad of
    pi, where `rotvec_from_matrix` takes the axis from the symmetric part."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    c = (r00 + r11 + r22 - 1.0) / 2.0
    c = min(1.0, max(-1.0, c))
    angle = math.acos(c)
    if angle > math.pi - 1e-4:
        return None
    w0, w1, w2 = r21 - r12, r02 - r20, r10 - r01
    if angle < 1e-6:
        return (0.5 * w0, 0.5 * w1, 0.5 * w2)
    f = angle / (2.0 * math.sin(angle))
    return (w0 * f, w1 * f, w2 * f)


def solve(a, b):
    """``np.linalg.solve(a, b)`` for a float (n, n) ``a`` and a (n,) or (n, k) ``b``: LAPACK's
    own kernel without numpy's per-call checks (~10 us: the IK and the controller call it
    on well-conditioned damped 6x6 systems hundreds of times a second), the same numbers."""
    if _umath_linalg is None:  # pragma: no cover - a numpy without the private module
        return np.linalg.solve(a, b)
    return (_umath_linalg.solve1 if b.ndim == 1 else _umath_linalg.solve)(a, b, signature="dd->d")


try:
    from numpy.linalg import _umath_linalg

    _umath_linalg.solve1(np.eye(2), np.ones(2), signature="dd->d")
    _umath_linalg.solve(np.eye(2), np.eye(2), signature="dd->d")
except (ImportError, AttributeError, TypeError):  # pragma: no cover
    _umath_linalg = None


def joint_margin_deg(q):
    """Smallest distance (deg) of any joint to its limit (negative when outside)."""
    return float(np.min(JOINT_LIMITS_DEG - np.abs(np.degrees(q))))


def ik(p_target, R_target, q0, iters=200, tol=1e-7, damping=0.02, nullspace_steps=0,
       nullspace_gain=0.1, nullspace_max_step=0.02):
    """Damped-least-squares IK of the flange pose, base frame, seeded at ``q0`` (rad).

    Converges the pose first; then, ``nullspace_steps`` times, moves the posture along the
    Jacobian's null space away from the joint limits (gradient of sum (q_i / limit_i)^4,
    at most ``nullspace_max_step`` rad per step) and re-converges. Joints are clipped at the
    limits; the caller judges the margin (:func:`joint_margin_deg`). Returns ``(q, err)``
    with err the final norm of [position error m; rotation error rad].
    """
    q = np.array(q0, dtype=float)
    lim = JOINT_LIMITS
    neg_lim = -lim
    err = np.inf
    ns_done = 0
    I6 = np.eye(6)
    ns_damp = 1e-9 * I6
    p_target = np.asarray(p_target)
    R_target = np.asarray(R_target)
    for _ in range(iters):
        J, p, R = jacobian(q)
        e = np.empty(6)
        e[:3] = p_target - p
        R_err = R_target @ R.T
        w = _rotvec_fast(R_err)
        e[3:] = rotvec_from_matrix(R_err) if w is None else w
        err = math.sqrt(e.dot(e))           # np.linalg.norm of a vector, without its wrapper
        JT = J.T
        if err < tol:
            if ns_done >= nullspace_steps:
                break
            ns_done += 1
            grad = -4.0 * (q / lim) ** 3 / lim
            dq = nullspace_gain * (grad - JT @ solve(J @ JT + ns_damp, J @ grad))
            step = np.abs(dq).max()
            if step > nullspace_max_step:
                dq *= nullspace_max_step / step
        else:
            # damped far from the target, nearly plain Gauss-Newton close to it
            lam = damping if err > 1e-3 else 0.05 * damping
            dq = JT @ solve(J @ JT + (lam * lam) * I6, e)
            step = np.abs(dq).max()
            if step > 0.3:
                dq *= 0.3 / step
        q = np.minimum(np.maximum(q + dq, neg_lim), lim)     # np.clip, without its wrapper
    return q, err


def gravity_torques(q, g=9.81, payload=None):
    """Joint torques that hold the robot's own weight (numpy Newton-Euler, static).

    ``payload``: optional ``(force (3,), moment (3,))`` applied *by* the robot at the flange,
    base frame. Returns (7,).
    """
    P, Rs = fk_frames(q)
    # COM of links 1..7 and flange plate in the base frame
    coms = np.empty((8, 3))
    masses = np.empty(8)
    for i in range(8):
        m, c, _ = LINK_INERTIA[i + 1]
        coms[i] = P[i] + Rs[i] @ np.asarray(c)
        masses[i] = m
    J, p_ee, _ = jacobian(q)
    tau = np.zeros(7)
    grav = np.array([0.0, 0.0, -g])
    for j in range(7):
        zj = J[3:, j]
        # moment about joint j of the weight of every link distal to it (links j..7)
        r = coms[j:] - P[j]
        f = masses[j:, None] * grav
        tau[j] = -np.dot(zj, np.cross(r, f).sum(axis=0))
    if payload is not None:
        tau += J.T @ np.concatenate([payload[0], payload[1]])
    return tau


# ----------------------------------------------------------------------------------------
# URDF writer (the static file assets/urdf/iiwa7.urdf is its output)

_ORANGE = "1.0 0.40 0.0 1"
_GREY = "0.55 0.56 0.58 1"
_DARK = "0.25 0.25 0.27 1"


def _inertial(mass, com, inertia):
    return (f'    <inertial>\n      <origin xyz="{com[0]:g} {com[1]:g} {com[2]:g}" rpy="0 0 0"/>\n'
            f'      <mass value="{mass:g}"/>\n'
            f'      <inertia ixx="{inertia[0]:g}" ixy="0" ixz="0" iyy="{inertia[1]:g}" iyz="0" '
            f'izz="{inertia[2]:g}"/>\n    </inertial>\n')


def _cyl(xyz, rpy, radius, length, colour):
    return (f'    <visual>\n      <origin xyz="{xyz}" rpy="{rpy}"/>\n      <geometry><cylinder radius="{radius:g}" '
            f'length="{length:g}"/></geometry>\n      <material name="c{colour.replace(" ", "_")}">'
            f'<color rgba="{colour}"/></material>\n    </visual>\n')


def _sph(xyz, radius, colour):
    return (f'    <visual>\n      <origin xyz="{xyz}" rpy="0 0 0"/>\n      <geometry><sphere radius="{radius:g}"/>'
            f'</geometry>\n      <material name="c{colour.replace(" ", "_")}"><color rgba="{colour}"/></material>\n'
            f'    </visual>\n')


def urdf_text():
    """The iiwa 7 R800 URDF: simple shapes, KUKA orange links and grey base and flange.

    No collision shapes (the world runs without contacts: robot and person are tied by the
    brace constraint, and contacts would only cost time).
    """
    half_pi = f"{math.pi / 2:.9f}"
    # visuals per link: (list of visual snippets), in link frames (parallel to base at q=0)
    vis = {
        0: [_cyl("0 0 0.075", "0 0 0", 0.11, 0.15, _GREY), _cyl("-0.11 0 0.04", "0 0 0", 0.05, 0.08, _DARK)],
        1: [_cyl("0 0 0.07", "0 0 0", 0.075, 0.14, _ORANGE), _cyl("0 0 0.19", f"{half_pi} 0 0", 0.075, 0.15, _ORANGE)],
        2: [_cyl("0 0 0", f"{half_pi} 0 0", 0.075, 0.15, _ORANGE), _cyl("0 0 0.1", "0 0 0", 0.068, 0.2, _ORANGE)],
        3: [_cyl("0 0 0.09", "0 0 0", 0.068, 0.18, _ORANGE), _cyl("0 0 0.19", f"{half_pi} 0 0", 0.07, 0.14, _GREY)],
        4: [_cyl("0 0 0", f"{half_pi} 0 0", 0.07, 0.14, _ORANGE), _cyl("0 0 0.1", "0 0 0", 0.063, 0.2, _ORANGE)],
        5: [_cyl("0 0 0.09", "0 0 0", 0.063, 0.18, _ORANGE), _cyl("0 0 0.19", f"{half_pi} 0 0", 0.062, 0.13, _ORANGE)],
        6: [_cyl("0 0 0", f"{half_pi} 0 0", 0.062, 0.13, _ORANGE), _cyl("0 0 0.045", "0 0 0", 0.05, 0.07, _GREY)],
        7: [_cyl("0 0 0.0225", "0 0 0", 0.045, 0.045, _GREY)],
        8: [_cyl("0 0 -0.004", "0 0 0", 0.05, 0.008, _DARK)],
    }
    limits = JOINT_LIMITS
    out = ['<?xml version="1.0"?>',
           '<!-- KUKA LBR iiwa 7 R800 for bullet_therapy (generated by bullet_therapy.iiwa.urdf_text;',
           '     do not edit by hand). d = 0.34 / 0.40 / 0.40 / 0.126 m; masses and inertias',
           '     after iiwa_stack iiwa7.xacro; limits from the KUKA data sheet. -->',
           '<robot name="iiwa7">']
    for i in range(9):
        m, c, I = LINK_INERTIA[i]
        out.append(f'  <link name="{LINK_NAMES[i]}">\n' + _inertial(m, c, I) + "".join(vis[i]) + "  </link>")
    for i in range(7):
        o = OFFSETS[i]
        a = AXES[i]
        out.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute">\n'
            f'    <parent link="{LINK_NAMES[i]}"/>\n    <child link="{LINK_NAMES[i + 1]}"/>\n'
            f'    <origin xyz="{o[0]:g} {o[1]:g} {o[2]:g}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{a[0]:g} {a[1]:g} {a[2]:g}"/>\n'
            f'    <limit lower="{-limits[i]:.9f}" upper="{limits[i]:.9f}" effort="{TORQUE_LIMITS_NM[i]:g}" '
            f'velocity="{VELOCITY_LIMITS[i]:.9f}"/>\n'
            f'    <dynamics damping="0" friction="0"/>\n  </joint>')
    o = OFFSETS[7]
    out.append(f'  <joint name="iiwa_joint_ee" type="fixed">\n    <parent link="iiwa_link_7"/>\n'
               f'    <child link="iiwa_link_ee"/>\n    <origin xyz="{o[0]:g} {o[1]:g} {o[2]:g}" rpy="0 0 0"/>\n'
               f'  </joint>')
    out.append("</robot>\n")
    return "\n".join(out)
