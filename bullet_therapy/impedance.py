"""Cartesian impedance control with null-space control, as pure numpy functions.

The law (paper Sec. II-D, in the stable form of DESIGN.md section 6) is implemented by
:func:`impedance_torque`; the other functions build its pieces (pose error, damping design,
null-space projector, task-space inertia, saturation). Nothing here touches PyBullet, so the
law is testable on arrays.

Conventions: wrenches and twists are 6-vectors ``[linear; angular]`` in the robot base frame;
the Jacobian is the geometric one, rows ``[v; omega]`` (:func:`bullet_therapy.iiwa.jacobian`).
"""

from __future__ import annotations

import math

import numpy as np

from .iiwa import TORQUE_LIMITS_NM, VELOCITY_LIMITS

#: Published therapy gains of the authors' group: 400 N/m translational, 20 Nm/rad rotational.
K_TRANSLATION = 400.0
K_ROTATION = 20.0


def stiffness(k_translation=K_TRANSLATION, k_rotation=K_ROTATION):
    """Diagonal 6x6 Cartesian stiffness matrix."""
    return np.diag([k_translation] * 3 + [k_rotation] * 3).astype(float)


def damping_unit_mass(K):
    """The paper's ``D = 2 sqrt(K)``: critical damping only for a unit mass (elementwise
    square root of a diagonal stiffness)."""
    K = np.asarray(K, dtype=float)
    return 2.0 * np.diag(np.sqrt(np.clip(np.diag(K), 0.0, None)))


def _sqrtm_spd(A):
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def damping_from_ratio(Lambda, K, zeta=1.0):
    """Damping with ratio ``zeta`` on the task-space inertia ``Lambda`` (6x6).

    Factorisation design ``D = zeta (Lambda^1/2 K^1/2 + K^1/2 Lambda^1/2)``: for a scalar
    mass m and stiffness k it is ``2 zeta sqrt(m k)``, the textbook damping ratio.
    """
    L1 = _sqrtm_spd(np.asarray(Lambda, dtype=float))
    K1 = _sqrtm_spd(np.asarray(K, dtype=float))
    D = zeta * (L1 @ K1 + K1 @ L1)
    return 0.5 * (D + D.T)


def task_inertia(J, M, eps=1e-6):
    """Task-space (operational-space) inertia ``(J M^-1 J^T)^-1`` (6x6), regularised."""
    Minv_Jt = np.linalg.solve(np.asarray(M, dtype=float), np.asarray(J, dtype=float).T)
    A = J @ Minv_Jt
    return np.linalg.inv(A + eps * np.eye(A.shape[0]))


def nullspace_projector(J, rcond=1e-4):
    """``I - J^T J^{+T}`` (7x7) with ``J^+`` the Moore-Penrose pseudo-inverse (paper eq. 7)."""
    J = np.asarray(J, dtype=float)
    Jpinv = np.linalg.pinv(J, rcond=rcond)
    return np.eye(J.shape[1]) - J.T @ Jpinv.T


def impedance_torque(J, e, e_dot, K, D, N, q_err, qd, P_N, D_N, tau_extra=None):
    """Joint torques of the Cartesian impedance controller with null-space control.

    Implements paper eqs. 5-7 in the stable form (DESIGN.md section 6)::

        F        = K (x_r - x) + D (xdot_r - xdot)                    (eq. 5, damping sign fixed)
        tau      = J^T F                                               (eq. 6)
        tau_null = (I - J^T J^{+T}) (P_N (q_r - q) - D_N qdot)        (eq. 7)

    and returns ``tau + tau_null + tau_extra``, where ``tau_extra`` collects the gravity
    compensation and any feed-forward (the caller's, in joint space).

    Parameters: ``J`` (6, n) geometric Jacobian; ``e`` = x_r - x (position; rotation vector);
    ``e_dot`` = xdot_r - xdot (twist); ``K``, ``D`` (6, 6) or (6,) diagonals; ``N`` the (n, n)
    projector of :func:`nullspace_projector`; ``q_err`` = q_r - q; ``qd``; ``P_N``, ``D_N``
    (n, n) or (n,) diagonals.
    """
    K = np.asarray(K, dtype=float)
    D = np.asarray(D, dtype=float)
    F = (K @ e if K.ndim == 2 else K * e) + (D @ e_dot if D.ndim == 2 else D * e_dot)
    P_N = np.asarray(P_N, dtype=float)
    D_N = np.asarray(D_N, dtype=float)
    u = (P_N @ q_err if P_N.ndim == 2 else P_N * q_err) - (D_N @ qd if D_N.ndim == 2 else D_N * qd)
    tau = J.T @ F + N @ u
    if tau_extra is not None:
        tau = tau + tau_extra
    return tau


def velocity_limit_torque(qd, gain=5.0, fraction=0.8, limits=VELOCITY_LIMITS):
    """Damping torque that acts only above ``fraction`` of each joint's velocity limit:
    ``-gain (|qd| - fraction v_max) sign(qd)``. Keeps joint velocities within the limits."""
    qd = np.asarray(qd, dtype=float)
    excess = np.abs(qd) - fraction * np.asarray(limits)
    return np.where(excess > 0.0, -gain * excess * np.sign(qd), 0.0)


def saturate(tau, limits=TORQUE_LIMITS_NM):
    """Clip joint torques at the iiwa 7 limits (176/176/110/110/110/40/40 Nm)."""
    limits = np.asarray(limits, dtype=float)
    return np.clip(tau, -limits, limits)


def arm_support_wrench(p_gh, p_elbow, coms, masses, g=(0.0, 0.0, -9.81)):
    """Wrench ``(f, m)`` the brace must apply at the elbow frame origin to hold an arm
    that pivots freely about the GH centre (a ball joint), against gravity.

    The arm's weight makes a moment ``T = sum r_i x m_i g`` about the GH centre; the brace
    cancels it with the smallest wrench: a force perpendicular to the humerus for the swing
    part of T and a pure moment about the humerus for its axial part. (The GH joint takes
    the rest of the weight as a reaction force.) All vectors in one frame.
    """
    g = np.asarray(g, dtype=float)
    r_e = np.asarray(p_elbow, dtype=float) - np.asarray(p_gh, dtype=float)
    r = np.asarray(coms, dtype=float) - np.asarray(p_gh, dtype=float)
    masses = np.asarray(masses, dtype=float)
    T = _cross(masses @ r, g)  # sum_i r_i x m_i g = (sum_i m_i r_i) x g
    L2 = float(r_e @ r_e)
    u = r_e / math.sqrt(L2)
    T_axial = (T @ u) * u
    a = -(T - T_axial)         # moment the force must make about the GH centre
    f = _cross(a, r_e) / L2    # r_e x f = a for a perpendicular to r_e
    m = -T_axial
    return f, m


def _cross(a, b):
    """Cross product of two 3-vectors (np.cross costs ~10 us on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
