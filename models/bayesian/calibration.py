"""Calibration of Gaussian envelopes on held-out paths: central-band coverage and the PIT.

An envelope predicts each held-out point ``x_djt`` (demonstration ``d``, object frame ``j``,
time step ``t``, ``D`` coordinates) by ``N(mu_jt, Sigma_jt)``. It is calibrated when the
held-out points fall inside its central bands as often as the bands' probability says:

* *marginal coverage* at level ``p``: the fraction of held-out coordinates ``x_djti`` with
  ``|x_djti - mu_jti| <= z_p sqrt(Sigma_jt,ii)``, ``z_p = Phi^-1((1 + p) / 2)``, over all
  (demonstration, frame, time step, coordinate); nominal ``p``;
* *Mahalanobis coverage* at level ``p``: the fraction of held-out points (all D coordinates
  at once) with ``(x - mu)^T Sigma^-1 (x - mu) <= chi2_D^-1(p)``; nominal ``p``;
* the *probability integral transform* (PIT) of each held-out coordinate under the
  envelope's marginal, ``Phi((x_djti - mu_jti) / sqrt(Sigma_jt,ii))``: uniform on [0, 1] when
  the envelope is calibrated, U-shaped when it is too narrow, peaked when it is too wide
  (Gneiting, Balabdaoui & Raftery 2007, "Probabilistic forecasts, calibration and sharpness").

Both bands are exact for a Gaussian (``scipy.stats.norm`` and ``chi2`` quantiles). Points of one
held-out path are not independent (paths are smooth in time), so on demonstrations a KS p-value
of the PIT is no test; :func:`pit_ks` gives the KS distance as a summary of how far from uniform.
"""
from __future__ import annotations

import numpy as np
from scipy import stats

from ..common.checks import as_float_array, check_spd
from ..common.errors import CuebenchError

#: Central-band probabilities reported by default.
LEVELS = (0.5, 0.9)
#: PIT histogram bins on [0, 1] (each holds 1/PIT_BINS of a calibrated envelope's points).
PIT_BINS = 10


def _check(x_test, mean, cov):
    """Validated (x_test (demo, frame, time, D), mean (frame, time, D), SPD cov (frame, time, D, D))."""
    x_test = as_float_array(x_test, "x_test", ndim=4)
    _, J, T, D = x_test.shape
    mean = as_float_array(mean, "mean", shape=(J, T, D))
    cov = check_spd(as_float_array(cov, "cov", shape=(J, T, D, D)), "cov")
    return x_test, mean, cov


def _check_levels(levels) -> tuple:
    levels = tuple(float(p) for p in np.atleast_1d(levels))
    if not levels or any(not (0.0 < p < 1.0) for p in levels):
        raise CuebenchError(f"levels: central-band probabilities must lie strictly between 0 and 1, got {levels}")
    return levels


def standardized_residuals(x_test, mean, cov) -> np.ndarray:
    """Each held-out coordinate's residual in units of the envelope's marginal sd, ``(x - mu) / sqrt(Sigma_ii)``.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
        Held-out paths in each object frame.
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D), symmetric positive definite
        The envelope.

    Returns
    -------
    z : ndarray of shape (demo, frame, time, D)
        Standard normal per coordinate when the envelope is calibrated.
    """
    x_test, mean, cov = _check(x_test, mean, cov)
    return (x_test - mean[None]) / np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))[None]


def mahalanobis2(x_test, mean, cov) -> np.ndarray:
    """Squared Mahalanobis distance of each held-out point, ``(x - mu)^T Sigma^-1 (x - mu)``.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
        Held-out paths in each object frame.
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D), symmetric positive definite
        The envelope.

    Returns
    -------
    q : ndarray of shape (demo, frame, time)
        Chi-squared with D degrees of freedom when the envelope is calibrated.
    """
    x_test, mean, cov = _check(x_test, mean, cov)
    r = x_test - mean[None]
    sol = np.linalg.solve(np.broadcast_to(cov[None], r.shape + r.shape[-1:]), r[..., None])[..., 0]
    return np.einsum("njtd,njtd->njt", r, sol)


def band_coverage(x_test, mean, cov, levels=LEVELS) -> dict:
    """Fraction of held-out data inside the envelope's central bands.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D), symmetric positive definite
    levels : sequence of float in (0, 1)

    Returns
    -------
    dict with ``marginal`` and ``mahalanobis``, each ``{level: fraction}`` (see the module
    docstring); a calibrated envelope gives ``fraction ~ level``.
    """
    levels = _check_levels(levels)
    z = standardized_residuals(x_test, mean, cov)
    m2 = mahalanobis2(x_test, mean, cov)
    D = z.shape[-1]
    return {"marginal": {p: float((np.abs(z) <= stats.norm.ppf(0.5 + 0.5 * p)).mean()) for p in levels},
            "mahalanobis": {p: float((m2 <= stats.chi2.ppf(p, D)).mean()) for p in levels}}


def coverage_by_time(x_test, mean, cov, level: float = 0.9) -> np.ndarray:
    """Marginal coverage at ``level`` per (frame, time), over demonstrations and coordinates.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D), symmetric positive definite
    level : float in (0, 1), default=0.9
        Probability of the central band ``|x - mu| <= z_p sqrt(Sigma_ii)``.

    Returns
    -------
    coverage : ndarray of shape (frame, time)
        Fraction of the held-out coordinates inside the band; ``~ level`` if calibrated.
    """
    (level,) = _check_levels([level])
    z = standardized_residuals(x_test, mean, cov)
    return (np.abs(z) <= stats.norm.ppf(0.5 + 0.5 * level)).mean(axis=(0, 3))


def pit_values(x_test, mean, cov) -> np.ndarray:
    """PIT of each held-out coordinate under the envelope's marginal, ``Phi((x - mu) / sqrt(Sigma_ii))``.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D), symmetric positive definite

    Returns
    -------
    pit : ndarray of shape (demo, frame, time, D)
        In [0, 1]; uniform if the envelope is calibrated.
    """
    return stats.norm.cdf(standardized_residuals(x_test, mean, cov))


def _check_pit(pit) -> np.ndarray:
    pit = np.asarray(pit, float).ravel()
    if pit.size == 0:
        raise CuebenchError("pit: no values")
    if not np.all(np.isfinite(pit)) or pit.min() < 0.0 or pit.max() > 1.0:
        raise CuebenchError("pit: values must be finite and in [0, 1]")
    return pit


def pit_histogram(pit, bins: int = PIT_BINS) -> np.ndarray:
    """Fraction of PIT values in each of ``bins`` equal bins of [0, 1].

    Parameters
    ----------
    pit : array-like of any shape
        PIT values (:func:`pit_values`), finite and in [0, 1]; flattened, at least one.
    bins : int, default=PIT_BINS
        Number of bins, at least 2.

    Returns
    -------
    fractions : ndarray of shape (bins,)
        Summing to 1; ``1 / bins`` each if calibrated.
    """
    pit = _check_pit(pit)
    if int(bins) < 2:
        raise CuebenchError(f"bins: need at least 2, got {bins}")
    counts, _ = np.histogram(pit, bins=int(bins), range=(0.0, 1.0))
    return counts / pit.size


def pit_ks(pit) -> dict:
    """Kolmogorov-Smirnov distance of PIT values from the uniform on [0, 1] (``scipy.stats.kstest``).

    Parameters
    ----------
    pit : array-like of any shape
        PIT values (:func:`pit_values`), finite and in [0, 1]; flattened, at least one.

    Returns
    -------
    dict
        ``ks`` (the KS statistic, in [0, 1]) and ``p_value`` (valid only for independent points,
        which the points of one held-out path are not).
    """
    res = stats.kstest(_check_pit(pit), "uniform")
    return {"ks": float(res.statistic), "p_value": float(res.pvalue)}
