"""Gaze saliency from a cone of vision cut by the table plane (Table II, Eq. 1).

Per time step the cone of vision (apex, direction, half angle) is cut by the table plane; the
ellipse of the cut defines a 2-D Gaussian in plane coordinates, and each object's saliency is its
likelihood under it normalised over the objects, ``p_i = L_i / sum_n L_n`` (Eq. 1), in log space.
Steps where the cut is no ellipse (parabola, hyperbola, backward nappe, apex on the plane) are
flagged (:data:`FLAG_NAMES`) and get a uniform saliency (or zero, ``on_degenerate="zero"``).
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from ..common.checks import as_float_array
from ..common.errors import CuebenchError

ELLIPSE, PARABOLA, HYPERBOLA, BEHIND, APEX_ON_PLANE = 0, 1, 2, 3, 4
FLAG_NAMES = ("ellipse", "parabola", "hyperbola", "behind", "apex_on_plane")
PARABOLA_TOL = 1e-9  # on the largest eigenvalue of C_R, = cos^2(elevation) - cos^2(theta)
APEX_TOL = 1e-9      # metres between apex and plane
ORTHO_TOL = 1e-6


def _check_plane(plane_origin, plane_axes):
    t2 = as_float_array(plane_origin, "plane_origin", shape=(3,))
    axes = as_float_array(plane_axes, "plane_axes", shape=(2, 3))
    gram = axes @ axes.T
    if not np.allclose(gram, np.eye(2), atol=ORTHO_TOL, rtol=0.0):
        raise CuebenchError("plane_axes: the two plane directions must be orthonormal "
                            f"(Gram matrix {np.round(gram, 6).tolist()})")
    return t2, axes


def _check_half_angle(half_angle):
    theta = as_float_array(half_angle, "half_angle", ndim=0)
    theta = float(theta)
    if not (0.0 < theta < np.pi / 2):
        raise CuebenchError(f"half_angle: must lie in (0, pi/2) radians, got {theta:.6g}")
    return theta


def _check_rays(apex, direction):
    t1 = as_float_array(apex, "apex", ndim=(1, 2))
    d = as_float_array(direction, "direction", ndim=(1, 2))
    t1 = np.atleast_2d(t1)
    d = np.atleast_2d(d)
    if t1.shape[1] != 3 or d.shape[1] != 3:
        raise CuebenchError(f"apex, direction: expected shape (n, 3), got {t1.shape} and {d.shape}")
    if t1.shape[0] != d.shape[0]:
        raise CuebenchError(f"apex, direction: different numbers of time steps ({t1.shape[0]} vs {d.shape[0]})")
    if t1.shape[0] == 0:
        raise CuebenchError("apex, direction: no time steps")
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm < 1e-12):
        k = int(np.argmax(norm < 1e-12))
        raise CuebenchError(f"direction: zero vector at time step {k}")
    return t1, d / norm[:, None]


def _ellipses(t1, d, theta, t2, axes):
    """Core of Table II on checked inputs. Returns mean (n,2), R (n,2,2), ab2 (n,2), flags (n,)."""
    n = t1.shape[0]
    # Cone of vision as a quadric, M = d d^T - cos^2(theta) I, applied without forming M:
    # u^T M v = (d.u)(d.v) - cos^2(theta) u.v. Conic coefficients c1..c6 from x = t2 + x1 d21 + x2 d22.
    c2th = np.cos(theta) ** 2
    t12 = t2[None, :] - t1                                          # (n, 3)
    dA = d @ axes.T                                                 # d . d2k          (n, 2)
    dt = np.einsum("ni,ni->n", d, t12)                              # d . t12          (n,)
    C_R = dA[:, :, None] * dA[:, None, :] - c2th * (axes @ axes.T)  # [[c1, c2], [c2, c3]]
    C_t = dt[:, None] * dA - c2th * (t12 @ axes.T)                  # (c4, c5)
    c6 = dt * dt - c2th * np.einsum("ni,ni->n", t12, t12)
    C_R = 0.5 * (C_R + np.swapaxes(C_R, 1, 2))                      # exact symmetry for eigh
    # Canonical form by diagonalising C_R (PCA): C_R = R Lambda R^T, eigenvalues ascending.
    lam, R = np.linalg.eigh(C_R)
    lam_max = lam[:, 1]
    normal = np.cross(axes[0], axes[1])
    height = t1 @ normal - t2 @ normal                              # signed apex height over the plane

    flags = np.full(n, ELLIPSE, dtype=np.int8)
    flags[lam_max > PARABOLA_TOL] = HYPERBOLA
    flags[np.abs(lam_max) <= PARABOLA_TOL] = PARABOLA
    ell = flags == ELLIPSE
    safe = np.where(ell[:, None], lam, -1.0)                        # no division by ~0 on flagged rows
    # t = -R Lambda^-1 R^T C_t ; Cc3 = c6 + C_t . t (the conic's value at its centre).
    Rt_Ct = np.einsum("nji,nj->ni", R, C_t)
    centre = -np.einsum("nij,nj->ni", R, Rt_Ct / safe)
    Cc3 = c6 + np.einsum("ni,ni->n", C_t, centre)
    # The ellipse belongs to the forward nappe iff its centre lies ahead of the apex.
    ahead = np.einsum("ni,ni->n", d, t2[None, :] + centre @ axes - t1)
    flags[ell & (ahead <= 0)] = BEHIND
    flags[ell & ((np.abs(height) <= APEX_TOL) | (Cc3 <= 0))] = APEX_ON_PLANE
    ok = flags == ELLIPSE
    ab2 = np.where(ok[:, None], -Cc3[:, None] / safe, 0.0)          # (a^2, b^2)
    foot = (t1 - t2[None, :]) @ axes.T                              # apex projected onto the plane
    mean = np.where(ok[:, None], centre, foot)
    return mean, R, ab2, flags


def gaze_ellipses(apex, direction, half_angle, plane_origin, plane_axes):
    """Gaussian of the cone-plane cut at every time step (Table II), vectorized.

    Parameters
    ----------
    apex : ndarray of shape (n, 3)
        Cone vertex (eye/head point) per time step, world frame (m).
    direction : ndarray of shape (n, 3)
        Gaze direction per time step (normalised here; must be non-zero).
    half_angle : float
        Half angle of the cone of vision, radians, in (0, pi/2).
    plane_origin : ndarray of shape (3,)
        A point of the table plane.
    plane_axes : ndarray of shape (2, 3)
        Two orthonormal directions spanning the plane.

    Returns
    -------
    mean : ndarray of shape (n, 2)
        Centre ``t`` in plane coordinates (foot of the apex on flagged steps).
    cov : ndarray of shape (n, 2, 2)
        ``R diag(a^2, b^2) R^T`` (zeros on flagged steps).
    flags : ndarray of shape (n,), int8
        :data:`ELLIPSE`, :data:`PARABOLA`, :data:`HYPERBOLA`, :data:`BEHIND` or
        :data:`APEX_ON_PLANE` (see the module docstring).
    """
    t1, d = _check_rays(apex, direction)
    theta = _check_half_angle(half_angle)
    t2, axes = _check_plane(plane_origin, plane_axes)
    mean, R, ab2, flags = _ellipses(t1, d, theta, t2, axes)
    cov = np.einsum("nik,nk,njk->nij", R, ab2, R)
    return mean, cov, flags


def gaze_ellipse(apex, direction, half_angle, plane_origin, plane_axes):
    """Gaussian ``N(t, R Sigma_c R^T)`` of one cone-plane cut (Table II), plane coordinates.

    Parameters
    ----------
    apex, direction : ndarray of shape (3,)
    half_angle : float
        Radians, in (0, pi/2).
    plane_origin : ndarray of shape (3,)
    plane_axes : ndarray of shape (2, 3), orthonormal rows.

    Returns
    -------
    mean : ndarray of shape (2,)
    cov : ndarray of shape (2, 2)

    Raises
    ------
    CuebenchError
        On bad input, or when the cut is not an ellipse seen by the forward cone
        (parabola, hyperbola, looking away, apex on the plane); use
        :func:`gaze_ellipses` to get flags instead of an error.
    """
    as_float_array(apex, "apex", shape=(3,))
    as_float_array(direction, "direction", shape=(3,))
    mean, cov, flags = gaze_ellipses(np.reshape(apex, (1, 3)), np.reshape(direction, (1, 3)),
                                     half_angle, plane_origin, plane_axes)
    if flags[0] != ELLIPSE:
        raise CuebenchError(f"gaze: the cone of vision does not cut the plane in an ellipse ahead of the "
                            f"apex ({FLAG_NAMES[flags[0]]})")
    return mean[0], cov[0]


def gaze_loglik(apex, direction, half_angle, plane_origin, plane_axes, object_positions):
    """Log-likelihood ``log L_ij`` of each object's position under each step's gaze Gaussian.

    Parameters
    ----------
    apex, direction : array-like of shape (n, 3)
        Cone apex (the head) and direction of vision per time step.
    half_angle : float
        Radians, in (0, pi/2).
    plane_origin : array-like of shape (3,)
    plane_axes : array-like of shape (2, 3)
        Orthonormal axes of the table plane.
    object_positions : array-like of shape (M, 3)
        Projected orthogonally onto the plane.

    Returns
    -------
    loglik : ndarray of shape (n, M)
        ``-inf`` on flagged steps (no Gaussian there).
    flags : ndarray of shape (n,)
        :data:`FLAG_NAMES` codes, ``ELLIPSE`` (0) where the Gaussian exists.
    """
    t1, d = _check_rays(apex, direction)
    theta = _check_half_angle(half_angle)
    t2, axes = _check_plane(plane_origin, plane_axes)
    obj = as_float_array(object_positions, "object_positions", shape=(None, 3), min_rows=1)
    mean, R, ab2, flags = _ellipses(t1, d, theta, t2, axes)
    ok = flags == ELLIPSE
    x = (obj - t2[None, :]) @ axes.T                                # (M, 2) plane coordinates
    diff = x[None, :, :] - mean[:, None, :]                         # (n, M, 2)
    z = np.einsum("nji,nmj->nmi", R, diff)                          # canonical coordinates
    var = np.where(ok[:, None], ab2, 1.0)
    maha = np.einsum("nmi,ni->nm", z * z, 1.0 / var)
    logdet = np.log(var).sum(axis=1)
    loglik = -0.5 * maha - 0.5 * logdet[:, None] - np.log(2 * np.pi)
    loglik[~ok] = -np.inf
    return loglik, flags


def saliency(apex, direction, half_angle, plane_origin, plane_axes, object_positions,
             on_degenerate: str = "uniform", return_flags: bool = False):
    """Saliency ``p^G_ij`` of each object at each time step (Eq. 1), in log space.

    Parameters
    ----------
    apex, direction : ndarray of shape (n, 3)
    half_angle : float
        Radians, in (0, pi/2).
    plane_origin : ndarray of shape (3,)
    plane_axes : ndarray of shape (2, 3)
    object_positions : ndarray of shape (M, 3)
        Initial object positions (world frame), projected orthogonally onto the plane.
    on_degenerate : {"uniform", "zero"}
        Saliency on flagged steps: ``1/M`` each (default) or 0 each.
    return_flags : bool
        Also return the per-step flags.

    Returns
    -------
    p : ndarray of shape (n, M)
        Rows sum to 1 (rows of flagged steps are uniform, or 0 with ``on_degenerate="zero"``).
    flags : ndarray of shape (n,), only with ``return_flags=True``.
    """
    if on_degenerate not in ("uniform", "zero"):
        raise CuebenchError(f"on_degenerate: expected 'uniform' or 'zero', got {on_degenerate!r}")
    loglik, flags = gaze_loglik(apex, direction, half_angle, plane_origin, plane_axes, object_positions)
    ok = flags == ELLIPSE
    m = loglik.shape[1]
    p = np.full(loglik.shape, 1.0 / m if on_degenerate == "uniform" else 0.0)
    if ok.any():
        ll = loglik[ok]
        p[ok] = np.exp(ll - logsumexp(ll, axis=1, keepdims=True))
    return (p, flags) if return_flags else p


def table_plane(height: float):
    """The horizontal plane ``z = height`` of the world frame, with axes x and y.

    Parameters
    ----------
    height : float
        Table height (m).

    Returns
    -------
    origin : ndarray of shape (3,)
    axes : ndarray of shape (2, 3)
    """
    h = float(as_float_array(height, "table height", ndim=0))
    return np.array([0.0, 0.0, h]), np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
