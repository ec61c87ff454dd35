"""The robot's own model (bullet_therapy.iiwa) against PyBullet's view of iiwa7.urdf."""

import numpy as np
import pytest

from bullet_therapy import iiwa
from bullet_therapy.sim.world import assets_dir, p

pytestmark = [pytest.mark.sim]

URDF = assets_dir() / "urdf" / "iiwa7.urdf"


@pytest.fixture(scope="module")
def robot():
    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    rid = p.loadURDF(str(URDF), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    yield cid, rid
    p.disconnect(cid)


def _set(cid, rid, q):
    for i in range(7):
        p.resetJointState(rid, i, float(q[i]), physicsClientId=cid)


def test_static_urdf_is_the_generated_one():
    assert URDF.read_text() == iiwa.urdf_text()


def test_urdf_limits_and_offsets(robot):
    cid, rid = robot
    assert p.getNumJoints(rid, physicsClientId=cid) == 8
    for i in range(7):
        info = p.getJointInfo(rid, i, physicsClientId=cid)
        assert info[2] == p.JOINT_REVOLUTE
        assert np.isclose(info[9], np.radians(iiwa.JOINT_LIMITS_DEG[i]))
        assert np.isclose(info[8], -np.radians(iiwa.JOINT_LIMITS_DEG[i]))
        assert np.isclose(info[10], iiwa.TORQUE_LIMITS_NM[i])
        assert np.isclose(info[11], np.radians(iiwa.VELOCITY_LIMITS_DEG_S[i]))
    # d = 0.34 / 0.40 / 0.40 / 0.126 m: A2, A4, A6 and the flange at q = 0
    P, _ = iiwa.fk_frames(np.zeros(7))
    assert np.allclose(P[[1, 3, 5, 7], 2], [0.34, 0.74, 1.14, 1.266])
    assert iiwa.JOINT_LIMITS_DEG.tolist() == [170, 120, 170, 120, 170, 120, 175]
    assert iiwa.VELOCITY_LIMITS_DEG_S.tolist() == [98, 98, 100, 130, 140, 180, 180]
    assert iiwa.TORQUE_LIMITS_NM.tolist() == [176, 176, 110, 110, 110, 40, 40]


def test_fk_matches_getlinkstate_every_link(robot):
    cid, rid = robot
    rng = np.random.default_rng(1)
    for _ in range(25):
        q = rng.uniform(-1, 1, 7) * iiwa.JOINT_LIMITS
        _set(cid, rid, q)
        P, R = iiwa.fk_frames(q)
        for link in range(8):
            ls = p.getLinkState(rid, link, computeForwardKinematics=1, physicsClientId=cid)
            Rb = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            assert np.allclose(ls[4], P[link], atol=1e-6)
            assert np.allclose(Rb, R[link], atol=1e-6)
        pf, Rf = iiwa.fk(q)
        assert np.allclose(pf, P[7]) and np.allclose(Rf, R[7])


def test_jacobian_matches_pybullet_and_finite_differences(robot):
    cid, rid = robot
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-1, 1, 7) * iiwa.JOINT_LIMITS
        J, pf, Rf = iiwa.jacobian(q)
        jl, ja = p.calculateJacobian(rid, iiwa.FLANGE_LINK, [0.0, 0.0, 0.0], q.tolist(), [0.0] * 7,
                                     [0.0] * 7, physicsClientId=cid)
        assert np.allclose(J, np.vstack([jl, ja]), atol=1e-10)
        h = 1e-6
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            p2, R2 = iiwa.fk(q + dq)
            assert np.allclose((p2 - pf) / h, J[:3, i], atol=1e-5)
            assert np.allclose(iiwa.rotvec_from_matrix(R2 @ Rf.T) / h, J[3:, i], atol=1e-5)


def test_gravity_torques_match_inverse_dynamics(robot):
    cid, rid = robot
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-1, 1, 7) * iiwa.JOINT_LIMITS
        g = p.calculateInverseDynamics(rid, q.tolist(), [0.0] * 7, [0.0] * 7, physicsClientId=cid)
        assert np.allclose(iiwa.gravity_torques(q), g, atol=1e-9)


def test_total_mass_is_an_iiwa7():
    m = sum(l[0] for l in iiwa.LINK_INERTIA)
    assert 22.0 < m < 26.0   # KUKA: 23.9 kg


def test_ik_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-0.7, 0.7, 7) * iiwa.JOINT_LIMITS
        pt, Rt = iiwa.fk(q)
        q0 = q + rng.normal(0, 0.1, 7)
        qs, err = iiwa.ik(pt, Rt, q0)
        assert err < 1e-6
        p2, R2 = iiwa.fk(qs)
        assert np.allclose(p2, pt, atol=1e-6) and np.allclose(R2, Rt, atol=1e-6)


def test_rotvec_near_pi_and_zero():
    from bullet_therapy.shoulder import rot_x, rot_z
    assert np.allclose(iiwa.rotvec_from_matrix(np.eye(3)), 0)
    assert np.allclose(iiwa.rotvec_from_matrix(rot_z(30.0)), [0, 0, np.radians(30)])
    v = iiwa.rotvec_from_matrix(rot_x(179.99))
    assert np.isclose(np.linalg.norm(v), np.radians(179.99), atol=1e-6)


def test_solve_is_numpys_solve_bit_for_bit():
    """iiwa.solve skips np.linalg.solve's checks, not its arithmetic: the same LAPACK kernel."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        J = rng.normal(size=(6, 7))
        A = J @ J.T + 1e-4 * np.eye(6)
        for b in (rng.normal(size=6), rng.normal(size=(6, 7))):
            assert iiwa.solve(A, b).tobytes() == np.linalg.solve(A, b).tobytes()
