"""HOAP-3 right-arm kinematics: pinocchio, PyBullet and the closed form agree; the manual's sanity poses hold."""
import numpy as np
import pybullet as p
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import kinematics as k
from cuebench.sim.robot import urdf_path
from cuebench.sim.robot.urdf import build_urdf
from hypothesis import given, settings
from hypothesis import strategies as st

LO, HI = k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1]
joint_vectors = st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in k.JOINT_LIMITS]).map(np.array)


def random_q(n, seed=0):
    return np.random.default_rng(seed).uniform(LO, HI, (n, 4))


def test_committed_urdf_is_generated_one():
    assert urdf_path().read_text() == build_urdf()


def test_joint_limits_are_manual_ranges():
    np.testing.assert_allclose(np.degrees(k.JOINT_LIMITS), [[-91, 151], [-96, 1], [-91, 91], [-115, 1]])


@settings(max_examples=60, deadline=None)
@given(joint_vectors)
def test_closed_form_equals_pinocchio(q):
    np.testing.assert_allclose(k.forward_batch(q[None])[0], k.forward(q), atol=1e-12)
    np.testing.assert_allclose(k.jacobian_batch(q[None])[0], k.jacobian(q), atol=1e-12)
    x, J = k.fk_jac_one(q)
    np.testing.assert_allclose(x, k.forward(q), atol=1e-12)
    np.testing.assert_allclose(J, k.jacobian(q), atol=1e-12)


def test_jacobian_matches_finite_differences():
    Q = random_q(20, seed=3)
    h = 1e-6
    num = np.stack([(k.forward_batch(Q + h * e) - k.forward_batch(Q - h * e)) / (2 * h) for e in np.eye(4)], -1)
    np.testing.assert_allclose(k.jacobian_batch(Q), num, atol=1e-8)


def test_pybullet_agrees_with_pinocchio():
    cid = p.connect(p.DIRECT)
    try:
        rid = p.loadURDF(str(urdf_path()), useFixedBase=True, physicsClientId=cid)
        names = {p.getJointInfo(rid, j, physicsClientId=cid)[1].decode(): j
                 for j in range(p.getNumJoints(rid, physicsClientId=cid))}
        links = {p.getJointInfo(rid, j, physicsClientId=cid)[12].decode(): j
                 for j in range(p.getNumJoints(rid, physicsClientId=cid))}
        for q in random_q(100, seed=1):
            for name, v in zip(k.JOINT_NAMES, q):
                p.resetJointState(rid, names[name], float(v), physicsClientId=cid)
            pos = p.getLinkState(rid, links["hand"], computeForwardKinematics=True, physicsClientId=cid)[4]
            assert np.linalg.norm(np.array(pos) - k.forward(q)) < 1e-6
        lim = [p.getJointInfo(rid, names[n], physicsClientId=cid)[8:10] for n in k.JOINT_NAMES]
        np.testing.assert_allclose(lim, k.JOINT_LIMITS, atol=1e-9)
    finally:
        p.disconnect(cid)


def test_manual_sanity_poses():
    s = k.shoulder_position()
    np.testing.assert_allclose(s, [-0.035, -0.111, 0.125])
    # All zero: hand 0.282 m in front of the shoulder.
    np.testing.assert_allclose(k.forward(np.zeros(4)), s + [0.282, 0, 0], atol=1e-12)
    # Pitch 90 deg: the arm hangs down.
    np.testing.assert_allclose(k.forward([np.pi / 2, 0, 0, 0]), s + [0, 0, -0.282], atol=1e-12)
    # Roll -90 deg: it points outward (to the right, -y).
    np.testing.assert_allclose(k.forward([0, -np.pi / 2, 0, 0]), s + [0, -0.282, 0], atol=1e-12)
    # Elbow -90 deg from zero: forearm up, elbow 0.111 m in front of the shoulder.
    np.testing.assert_allclose(k.forward([0, 0, 0, -np.pi / 2]), s + [0.111, 0, 0.171], atol=1e-12)


def test_segment_lengths_preserved():
    f = k.arm_frames(random_q(50))
    np.testing.assert_allclose(np.linalg.norm(f["elbow"] - f["shoulder"], axis=1), 0.111)
    np.testing.assert_allclose(np.linalg.norm(f["hand"] - f["elbow"], axis=1), 0.171)
    for R in (f["R2"], f["R3"], f["R4"]):
        np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


@pytest.mark.parametrize("bad, msg", [(np.zeros(3), "shape"), ([0, 0, np.nan, 0], "NaN"), ("abc", "not numeric")])
def test_forward_bad_input(bad, msg):
    with pytest.raises(CuebenchError, match=msg):
        k.forward(bad)


def test_forward_batch_bad_shape():
    with pytest.raises(CuebenchError, match="shape"):
        k.forward_batch(np.zeros((5, 3)))


def test_check_joint_trajectory_rejects_out_of_range():
    Q = np.zeros((3, 4))
    Q[1, 3] = 0.5
    with pytest.raises(CuebenchError, match="configuration 1"):
        k.check_joint_trajectory(Q)
