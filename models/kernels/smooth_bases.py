"""Bases of the envelope model's smooth term over time (:mod:`cuebench.models.bayesian.bayes`): HSGP and random walk.

Apart from :mod:`cuebench.models.bayesian.bayes` so that its compiled log density
(:mod:`cuebench.models.kernels.envelope_kernel`) reads the same random-walk basis without importing the model.
"""
from __future__ import annotations

import numpy as np


def hsgp_basis(tau, m: int, c: float = 1.5):
    """Hilbert-space GP basis on [0, 1] (Solin & Sarkka, Stat. Comput. 30, 2020; as ``pm.gp.HSGP``).

    Inputs are centred on 0 with half-range 0.5, on the domain ``[-c/2, c/2]``.

    Parameters
    ----------
    tau : array-like of shape (n,)
        Times in [0, 1].
    m : int
        Number of basis functions.
    c : float, default=1.5
        Boundary factor.

    Returns
    -------
    phi : ndarray of shape (n, m)
        Basis functions, columns centred over ``tau``.
    omega : ndarray of shape (m,)
        Square roots of the Laplacian eigenvalues.
    """
    xs = np.asarray(tau, float) - 0.5
    L = c * 0.5
    omega = np.arange(1, m + 1) * np.pi / (2 * L)
    phi = np.sqrt(1 / L) * np.sin(omega[None, :] * (xs[:, None] + L))
    # Centred columns: f has zero mean over the movement, so it does not compete
    # with the intercept a_j (which mixes badly under a diagonal mass matrix).
    return phi - phi.mean(axis=0), omega


def rw_basis(tau, k: int) -> np.ndarray:
    """Linear interpolation weights from ``k`` equispaced knots on [0, 1].

    Parameters
    ----------
    tau : array-like of shape (n,)
    k : int

    Returns
    -------
    weights : ndarray of shape (n, k)
        Rows sum to 1.
    """
    knots = np.linspace(0.0, 1.0, k)
    eye = np.eye(k)
    return np.stack([np.interp(tau, knots, eye[i]) for i in range(k)], axis=1)
