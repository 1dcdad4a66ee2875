"""Inverse kinematics: closed form with elbow elevation, and Jacobian/Lagrange tracking (Sec. II-B)."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import ik
from cuebench.sim.robot import kinematics as k
from hypothesis import given, settings
from hypothesis import strategies as st

LO, HI = k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1]


def reachable_configs(n, seed=0):
    Q = np.random.default_rng(seed).uniform(LO, HI, (n, 4))
    Q[:, 3] = np.minimum(Q[:, 3], -0.05)  # a bent elbow: elevation defined
    return Q


def test_geometric_round_trip_over_workspace():
    Q = reachable_configs(3000)
    X = k.forward_batch(Q)
    psi = ik.elevation_of(Q)
    q = ik.geometric(X, psi)
    assert k.within_limits(q).all()
    assert np.abs(k.forward_batch(q) - X).max() < 1e-6
    np.testing.assert_allclose(ik.elevation_of(q), psi, atol=1e-7)
    # Same elbow position: the closed form recovers the demonstrated arm posture.
    np.testing.assert_allclose(k.arm_frames(q)["elbow"], k.arm_frames(Q)["elbow"], atol=1e-7)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.165, 0.28), st.floats(-1.2, 1.2), st.floats(-1.4, 0.2), st.floats(-0.5, 1.2))
def test_geometric_elbow_geometry(dist, azim, polar, psi):
    # Targets on a sphere around the shoulder; where reachable, the elbow has the law-of-cosines flexion
    # and lies at elevation psi.
    d = np.array([np.cos(polar) * np.cos(azim), np.cos(polar) * np.sin(azim) - 0.3, np.sin(polar)])
    x = k.shoulder_position() + dist * d / np.linalg.norm(d)
    q, ok = ik.geometric(x[None], psi, strict=False)
    assert k.within_limits(q).all()
    if ok[0]:
        assert np.linalg.norm(k.forward_batch(q)[0] - x) < 1e-6
        cos_phi = (dist ** 2 - 0.111 ** 2 - 0.171 ** 2) / (2 * 0.111 * 0.171)
        assert q[0, 3] == pytest.approx(-np.arccos(cos_phi), abs=1e-9)
        assert ik.elevation_of(q)[0] == pytest.approx(psi, abs=1e-7)


def test_geometric_zero_elevation_puts_elbow_in_vertical_plane_below():
    x = np.array([[0.15, -0.12, 0.02], [0.12, -0.16, 0.05]])
    q = ik.geometric(x, np.zeros(2))
    f = k.arm_frames(q)
    s = k.shoulder_position()
    for e, h in zip(f["elbow"], x):
        normal = np.cross(h - s, [0, 0, 1.0])  # vertical plane through the shoulder-hand axis
        assert abs(np.dot(e - s, normal)) < 1e-9
        axis_z = s[2] + np.dot(e - s, h - s) / np.dot(h - s, h - s) * (h - s)[2]
        assert e[2] < axis_z


def test_geometric_unreachable_strict_raises():
    far = k.shoulder_position() + [0.3, 0, 0]
    with pytest.raises(CuebenchError, match="unreachable"):
        ik.geometric(far, 0.0)
    near = k.shoulder_position() + [0.1, 0, 0]
    with pytest.raises(CuebenchError, match="unreachable"):
        ik.geometric(near[None], [0.0])
    # Reachable distance but the elbow would have to point inward past the roll range.
    with pytest.raises(CuebenchError, match="outside the HOAP-3 ranges"):
        ik.geometric(k.shoulder_position() + [0.15, 0.0, -0.1], -np.pi / 2)


def test_geometric_unreachable_flagged_nearest():
    s = k.shoulder_position()
    x = np.array([s + [0.4, 0, 0], s + [0.2, 0, -0.1]])
    q, ok = ik.geometric(x, [0.0, 0.3], strict=False)
    assert ok.tolist() == [False, True]
    assert k.within_limits(q).all()
    # Nearest: on the outer shell along the shoulder-target axis.
    np.testing.assert_allclose(k.forward_batch(q[:1])[0], s + [0.282, 0, 0], atol=1e-9)


@pytest.mark.parametrize("x, psi, msg", [
    (np.zeros((4, 2)), 0.0, "shape"), (np.full(3, np.nan), 0.0, "NaN"),
    (np.zeros((4, 3)) + [0.15, -0.1, 0.0], np.zeros(3), "elevation"),
])
def test_geometric_bad_input(x, psi, msg):
    with pytest.raises(CuebenchError, match=msg):
        ik.geometric(x, psi)


def smooth_joint_path(n=150, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)[:, None]
    a = np.array([0.9, -0.25, -0.2, -1.2])
    b = a + rng.uniform(-0.35, 0.35, 4)
    return a + (b - a) * (3 * t ** 2 - 2 * t ** 3) + 0.1 * np.sin(2 * np.pi * t) * rng.uniform(-1, 1, 4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_track_reaches_hand_path(seed):
    Q = smooth_joint_path(seed=seed)
    X = k.forward_batch(Q)
    q = ik.track(X, q0=Q[0] + 0.05)
    assert k.within_limits(q).all()
    assert np.abs(k.forward_batch(q) - X).max() < 1e-6


def test_track_cold_start_default():
    Q = smooth_joint_path(seed=4)
    X = k.forward_batch(Q)
    q = ik.track(X)
    assert np.abs(k.forward_batch(q) - X).max() < 1e-6


def test_track_respects_limits_for_unreachable_targets():
    s = k.shoulder_position()
    X = s + np.linspace([0.2, 0, -0.1], [0.35, -0.1, -0.1], 40)  # leaves the reachable shell
    q = ik.track(X)
    assert k.within_limits(q).all()
    d = np.linalg.norm(k.forward_batch(q) - s, axis=1)
    assert d.max() <= 0.282 + 1e-9
    assert d[-1] > 0.27  # stretched toward the target


def test_weighted_step_is_the_quadratic_minimiser():
    rng = np.random.default_rng(0)
    n = 30
    J = rng.normal(size=(n, 3, 4))
    dx, dqj = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    A = rng.normal(size=(n, 3, 3))
    Sx = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    B = rng.normal(size=(n, 4, 4))
    Wq = B @ np.swapaxes(B, 1, 2) + 0.1 * np.eye(4)
    got = ik.weighted_step(J, dx, dqj, np.linalg.inv(Wq), Sx)
    # Normal equations of min |dx - J dq|^2_{Sx^-1} + |dq - dqj|^2_Wq (independent derivation).
    Wx = np.linalg.inv(Sx)
    H = np.swapaxes(J, 1, 2) @ Wx @ J + Wq
    g = np.einsum("nji,njk,nk->ni", J, Wx, dx) + np.einsum("nij,nj->ni", Wq, dqj)
    np.testing.assert_allclose(got, np.linalg.solve(H, g[..., None])[..., 0], rtol=1e-9, atol=1e-10)


def test_track_solution_is_stationary_point_of_weighted_objective():
    Q = smooth_joint_path(n=30, seed=5)
    X = k.forward_batch(Q)
    qt = Q + np.array([0.15, 0.05, -0.1, 0.1])  # joint targets away from the hand path
    cov = np.broadcast_to(np.diag([1e-4, 4e-4, 1e-4]), (30, 3, 3))
    w = np.array([1.0, 2.0, 0.5, 1.0])
    q = ik.track(X, cov, qt, w, q0=Q[0])
    assert k.within_limits(q).all()
    J = k.jacobian_batch(q)
    r = X - k.forward_batch(q)
    grad = np.einsum("nji,njk,nk->ni", J, np.linalg.inv(cov), r) - w * (q - qt)
    assert np.abs(grad).max() < 1e-6
    # Compromise: neither the hand path nor the joint targets are met exactly.
    assert np.abs(r).max() > 1e-4 and np.abs(q - qt).max() > 1e-3


def test_track_joint_targets_dominate_with_loose_task():
    Q = smooth_joint_path(n=20, seed=6)
    X = k.forward_batch(Q) + 0.02
    cov = np.broadcast_to(np.eye(3) * 1e3, (20, 3, 3))
    q = ik.track(X, cov, Q, np.ones(4) * 1e3, q0=Q[0])
    np.testing.assert_allclose(q, Q, atol=1e-5)


@pytest.mark.parametrize("kw, msg", [
    (dict(x_targets=np.zeros((5, 2))), "x_targets"),
    (dict(x_targets=np.zeros((5, 3)), x_covs=np.zeros((5, 3, 3))), "positive definite"),
    (dict(x_targets=np.zeros((5, 3)), q_targets=np.zeros((4, 4))), "q_targets"),
    (dict(x_targets=np.zeros((5, 3)), q_weights=np.zeros(3)), "q_weights"),
    (dict(x_targets=np.zeros((5, 3)), q_weights=-np.ones(4)), "positive"),
    (dict(x_targets=np.zeros((5, 3)), q0=[np.nan] * 4), "q0"),
])
def test_track_bad_input(kw, msg):
    with pytest.raises(CuebenchError, match=msg):
        ik.track(**kw)


def test_track_across_workspace_from_nearby_start():
    Q = reachable_configs(150, seed=9)
    Q = Q[k.within_limits(Q + 0.1) & k.within_limits(Q - 0.1)]
    X = k.forward_batch(Q)
    rng = np.random.default_rng(1)
    for q, x in zip(Q, X):
        sol = ik.track(x[None], q0=q + rng.uniform(-0.1, 0.1, 4))
        assert k.within_limits(sol).all()
        assert np.linalg.norm(k.forward_batch(sol)[0] - x) < 1e-6


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 16), n=st.integers(1, 40))
def test_geometric_on_stacked_targets_equals_one_call_per_elevation(seed, n):
    """The teacher solves every candidate elevation in one call: row by row it is the same arithmetic
    (bit for bit) as one call per elevation, reachable or not."""
    rng = np.random.default_rng(seed)
    x = k.shoulder_position() + rng.uniform(-0.2, 0.2, size=(n, 3))
    cand = np.radians(np.arange(0.0, 61.0, 2.5))
    q_one = np.stack([ik.geometric(x, np.full(n, c), strict=False)[0] for c in cand])
    ok_one = np.stack([ik.geometric(x, np.full(n, c), strict=False)[1] for c in cand])
    q, ok = ik.geometric(np.tile(x, (len(cand), 1)), np.repeat(cand, n), strict=False)
    np.testing.assert_array_equal(q.reshape(len(cand), n, 4), q_one)
    np.testing.assert_array_equal(ok.reshape(len(cand), n), ok_one)
