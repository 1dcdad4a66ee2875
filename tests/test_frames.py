"""Object frames and the product of Gaussians."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.frames import Frame, fuse_frames, product_of_gaussians, rotation_z
from hypothesis import given, settings
from hypothesis import strategies as st


def spd(rng, n, d=3):
    A = rng.normal(size=(n, d, d))
    return A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(d)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 1000), yaw=st.floats(-np.pi, np.pi))
def test_local_world_roundtrip_and_covariance(seed, yaw):
    rng = np.random.default_rng(seed)
    f = Frame.from_pose(rng.normal(size=3), yaw)
    x = rng.normal(size=(10, 3))
    np.testing.assert_allclose(f.to_world(f.to_local(x)), x, atol=1e-12)
    # distances are preserved (rigid transform)
    np.testing.assert_allclose(np.linalg.norm(f.to_local(x)[0] - f.to_local(x)[1]), np.linalg.norm(x[0] - x[1]))
    c = spd(rng, 10)
    _, cw = f.to_world(np.zeros((10, 3)), c)
    np.testing.assert_allclose(np.linalg.eigvalsh(cw), np.linalg.eigvalsh(c), atol=1e-10)


def test_fusing_a_frame_with_itself_halves_covariance():
    rng = np.random.default_rng(0)
    m, c = rng.normal(size=(5, 3)), spd(rng, 5)
    fm, fc = product_of_gaussians(np.stack([m, m]), np.stack([c, c]))
    np.testing.assert_allclose(fm, m, atol=1e-12)
    np.testing.assert_allclose(fc, c / 2, atol=1e-12)


def test_broad_frame_has_no_influence():
    rng = np.random.default_rng(1)
    m1, c1 = rng.normal(size=(5, 3)), spd(rng, 5)
    m2, c2 = rng.normal(size=(5, 3)) * 10, np.broadcast_to(1e8 * np.eye(3), (5, 3, 3))
    fm, fc = product_of_gaussians(np.stack([m1, m2]), np.stack([c1, c2]))
    np.testing.assert_allclose(fm, m1, atol=1e-5)
    np.testing.assert_allclose(fc, c1, atol=1e-6)


def test_product_matches_1d_formula():
    m = np.array([[[1.0]], [[3.0]]])
    c = np.array([[[[1.0]]], [[[3.0]]]])
    fm, fc = product_of_gaussians(m, c)
    assert np.isclose(fc[0, 0, 0], 1 / (1 / 1 + 1 / 3))
    assert np.isclose(fm[0, 0], fc[0, 0, 0] * (1 / 1 + 3 / 3))


def test_fuse_frames_maps_to_world_first():
    """Two object frames agreeing on one world point give that point."""
    target = np.array([0.1, -0.2, 0.05])
    frames = [Frame.from_pose([0.2, 0.0, 0.0], 0.3), Frame.from_pose([0.0, 0.1, 0.0], -1.0)]
    local = np.stack([f.to_local(target)[None] for f in frames])
    covs = np.stack([np.eye(3)[None] * 0.01, np.diag([0.02, 0.01, 0.03])[None]])
    m, c = fuse_frames(frames, local, covs)
    np.testing.assert_allclose(m[0], target, atol=1e-12)
    assert np.allclose(rotation_z(0.0), np.eye(3))


def test_bad_inputs():
    with pytest.raises(CuebenchError, match="rotation"):
        Frame(np.ones((3, 3)), np.zeros(3))
    with pytest.raises(CuebenchError, match="shape"):
        Frame.from_pose([0, 0], 0.0)
    with pytest.raises(CuebenchError, match="positive definite"):
        product_of_gaussians(np.zeros((1, 2, 3)), np.zeros((1, 2, 3, 3)))
    with pytest.raises(CuebenchError, match="frames"):
        fuse_frames([Frame.from_pose([0, 0, 0])], np.zeros((2, 1, 3)), np.zeros((2, 1, 3, 3)))
    with pytest.raises(CuebenchError, match="NaN"):
        product_of_gaussians(np.full((1, 2, 3), np.nan), np.broadcast_to(np.eye(3), (1, 2, 3, 3)))
