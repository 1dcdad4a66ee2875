"""Object frames of reference and their fusion (Section II-B, Fig. 2).

A frame is data, ``(A, b)``: a rotation ``A`` (D, D) and an origin ``b`` (D,)
in world coordinates. Hand paths are expressed in each object's frame for
learning; for a new situation each frame's GMR Gaussians are mapped back to
the world, ``N(A mu + b, A Sigma A^T)``, and fused at every time step by the
product of Gaussians

    Sigma = (sum_j Sigma_j^-1)^-1,   mu = Sigma sum_j Sigma_j^-1 mu_j.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.checks import as_float_array
from ..common.errors import CuebenchError


def rotation_z(yaw) -> np.ndarray:
    """Rotation matrices about z.

    Parameters
    ----------
    yaw : float or array-like of shape (...)
        Angles (rad).

    Returns
    -------
    R : ndarray of shape (..., 3, 3)
    """
    yaw = np.asarray(yaw, float)
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


@dataclass(frozen=True)
class Frame:
    """A frame of reference: world = A @ local + b.

    Parameters
    ----------
    A : array-like of shape (D, D)
        Rotation (orthonormal columns) from frame to world coordinates.
    b : array-like of shape (D,)
        The frame's origin in world coordinates.
    """

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        A = as_float_array(self.A, "A", ndim=2)
        b = as_float_array(self.b, "b", ndim=1)
        if A.shape != (b.size, b.size):
            raise CuebenchError(f"frame: A has shape {A.shape}, expected ({b.size}, {b.size})")
        if not np.allclose(A.T @ A, np.eye(b.size), atol=1e-8):
            raise CuebenchError("frame: A must be a rotation (orthonormal columns)")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @classmethod
    def from_pose(cls, position, yaw: float = 0.0) -> "Frame":
        """Frame of an object standing upright at ``position`` rotated by ``yaw`` about z.

        Parameters
        ----------
        position : array-like of shape (3,)
        yaw : float, default=0.0
            Rotation about z (rad).

        Returns
        -------
        frame : Frame
        """
        position = as_float_array(position, "position", shape=(3,))
        return cls(rotation_z(float(yaw)), position)

    def to_local(self, points) -> np.ndarray:
        """World points to frame coordinates, ``A^T (x - b)``.

        Parameters
        ----------
        points : array-like of shape (..., D)

        Returns
        -------
        local : ndarray of shape (..., D)
        """
        points = as_float_array(points, "points")
        if points.shape[-1] != self.b.size:
            raise CuebenchError(f"points: last axis must be {self.b.size}, got {points.shape}")
        return (points - self.b) @ self.A

    def to_world(self, mean, cov=None):
        """Frame Gaussians to world coordinates: ``A mu + b``, ``A Sigma A^T``.

        Parameters
        ----------
        mean : array-like of shape (..., D)
        cov : array-like of shape (..., D, D), optional

        Returns
        -------
        mean : ndarray of shape (..., D)
        cov : ndarray of shape (..., D, D)
            Only when ``cov`` is given.
        """
        mean = as_float_array(mean, "mean")
        w_mean = mean @ self.A.T + self.b
        if cov is None:
            return w_mean
        cov = as_float_array(cov, "cov")
        return w_mean, self.A @ cov @ self.A.T


def product_of_gaussians(means, covs):
    """Fuse J Gaussians per time step by their product.

    Parameters
    ----------
    means : ndarray of shape (J, N, D)
    covs : ndarray of shape (J, N, D, D)

    Returns
    -------
    mean : ndarray of shape (N, D)
    cov : ndarray of shape (N, D, D)
    """
    means = as_float_array(means, "means", ndim=3)
    J, N, D = means.shape
    covs = as_float_array(covs, "covs", shape=(J, N, D, D))
    if J < 1:
        raise CuebenchError("product_of_gaussians: need at least one frame")
    try:
        chol = np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        raise CuebenchError("covs: every frame covariance must be positive definite") from None
    eye = np.broadcast_to(np.eye(D), covs.shape)
    chol_inv = np.linalg.solve(chol, eye)
    prec = np.swapaxes(chol_inv, -1, -2) @ chol_inv                          # Sigma_j^-1
    prec_sum = prec.sum(axis=0)
    info = np.einsum("jnab,jnb->na", prec, means)
    cov = np.linalg.inv(prec_sum)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    mean = np.einsum("nab,nb->na", cov, info)
    return mean, cov


def fuse_frames(frames, means_local, covs_local):
    """Map each frame's Gaussians to the world and fuse them (product of Gaussians).

    Parameters
    ----------
    frames : sequence of Frame
        J frames.
    means_local : array-like of shape (J, N, D)
        Each frame's GMR means in its own coordinates.
    covs_local : array-like of shape (J, N, D, D)
        Each frame's GMR covariances, positive definite.

    Returns
    -------
    mean : ndarray of shape (N, D)
    cov : ndarray of shape (N, D, D)
    """
    frames = list(frames)
    means_local = as_float_array(means_local, "means_local", ndim=3)
    covs_local = as_float_array(covs_local, "covs_local", ndim=4)
    if len(frames) != means_local.shape[0] or covs_local.shape[0] != len(frames):
        raise CuebenchError(f"fuse_frames: {len(frames)} frames but {means_local.shape[0]} mean sets "
                            f"and {covs_local.shape[0]} covariance sets")
    w = [f.to_world(m, c) for f, m, c in zip(frames, means_local, covs_local)]
    return product_of_gaussians(np.stack([m for m, _ in w]), np.stack([c for _, c in w]))
