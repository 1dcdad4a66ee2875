"""Bases of the envelope model's smooth term over time (:mod:`cuebench.models.bayes`): HSGP and random walk.

Apart from :mod:`cuebench.models.bayes` so that its compiled log density
(:mod:`cuebench.models.envelope_kernel`) reads the same random-walk basis without importing the model.
"""
from __future__ import annotations

import numpy as np


def hsgp_basis(tau, m: int, c: float = 1.5):
    """Hilbert-space GP basis on [0, 1] (Solin & Sarkka; as ``pm.gp.HSGP``).

    Returns ``phi`` (len(tau), m), columns centred over ``tau``, and the square
    roots of the Laplacian eigenvalues ``omega`` (m,), for inputs centred on 0 with
    half-range 0.5.
    """
    xs = np.asarray(tau, float) - 0.5
    L = c * 0.5
    omega = np.arange(1, m + 1) * np.pi / (2 * L)
    phi = np.sqrt(1 / L) * np.sin(omega[None, :] * (xs[:, None] + L))
    # Centred columns: f has zero mean over the movement, so it does not compete
    # with the intercept a_j (which mixes badly under a diagonal mass matrix).
    return phi - phi.mean(axis=0), omega


def rw_basis(tau, k: int) -> np.ndarray:
    """Linear interpolation weights (len(tau), k) from k equispaced knots on [0, 1]."""
    knots = np.linspace(0.0, 1.0, k)
    eye = np.eye(k)
    return np.stack([np.interp(tau, knots, eye[i]) for i in range(k)], axis=1)
