"""EM for full-covariance Gaussian mixtures: scikit-learn's algorithm, compiled.

The steps of :class:`sklearn.mixture.GaussianMixture` (``covariance_type="full"``,
``init_params="kmeans"``; Bishop, *Pattern Recognition and Machine Learning*, 2006, Sec. 9.2),
with all iterations of a start in one compiled call (:mod:`cuebench.models.kernels.em_kernels`).
Results equal scikit-learn's to rounding; scikit-learn is the tests' oracle (``tests/test_em.py``).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils import check_random_state

from ..kernels import em_kernels
from ..common.errors import CuebenchError

_ILL_DEFINED = ("EM failed: some components have an ill-defined covariance (for instance a component on "
                "a single point or on collapsed points); use fewer components, a larger reg_covar, or "
                "rescale the data")


@dataclass(frozen=True)
class MixtureFit:
    """Result of :func:`fit_mixture`.

    Parameters
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    covariances : ndarray of shape (K, D, D)
    precisions_cholesky : ndarray of shape (K, D, D)
        Upper-triangular ``U_k`` with ``U_k U_k^T = Sigma_k^-1``.
    lower_bound : float
        Mean log-likelihood at the last E-step (parameters before the last M-step).
    score : float
        Mean log-likelihood of the data under the returned parameters (scikit-learn's ``score``).
    n_iter : int
        EM iterations of the kept start.
    converged : bool
        Whether the lower bound changed by less than ``tol``.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    precisions_cholesky: np.ndarray
    lower_bound: float
    score: float
    n_iter: int
    converged: bool


def check_settings(reg_covar, n_init, max_iter, tol) -> None:
    """Check EM settings against scikit-learn's ranges.

    Parameters
    ----------
    reg_covar : float
        >= 0.
    n_init : int
        >= 1.
    max_iter : int
        >= 0.
    tol : float
        >= 0.

    Raises
    ------
    CuebenchError
        Naming the first setting out of range.
    """
    def whole(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    def real(v):
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and np.isfinite(v)

    if not (real(reg_covar) and reg_covar >= 0):
        raise CuebenchError(f"reg_covar: a number >= 0, got {reg_covar!r}")
    if not (whole(n_init) and n_init >= 1):
        raise CuebenchError(f"n_init: a whole number >= 1, got {n_init!r}")
    if not (whole(max_iter) and max_iter >= 0):
        raise CuebenchError(f"max_iter: a whole number >= 0, got {max_iter!r}")
    if not (real(tol) and tol >= 0):
        raise CuebenchError(f"tol: a number >= 0, got {tol!r}")


def precision_cholesky(covariances) -> np.ndarray:
    """Upper Cholesky factors of the precisions, ``(L_k^-1)^T`` with ``L_k L_k^T = Sigma_k``.

    Parameters
    ----------
    covariances : ndarray of shape (K, D, D)

    Returns
    -------
    prec_chol : ndarray of shape (K, D, D)

    Raises
    ------
    CuebenchError
        A covariance is not positive definite (an ill-defined component).
    """
    K, D, _ = covariances.shape
    eye = np.eye(D)
    out = np.empty((K, D, D))
    for k in range(K):   # K LAPACK calls without scipy's wrappers: microseconds each
        chol, info = lapack.dpotrf(covariances[k], lower=1, clean=1)
        if info != 0:
            raise CuebenchError(_ILL_DEFINED)
        inv, info = lapack.dtrtrs(chol, eye, lower=1)
        if info != 0:
            raise CuebenchError(_ILL_DEFINED)
        out[k] = inv.T
    return out


def _precision_cholesky_from_precisions(precisions) -> np.ndarray:
    """Upper factors ``U_k U_k^T = P_k``: Cholesky of the row- and column-reversed precision, reversed back."""
    out = np.empty_like(precisions)
    for k, p in enumerate(precisions):
        chol, info = lapack.dpotrf(p[::-1, ::-1], lower=1, clean=1)
        if info != 0:
            raise CuebenchError("precisions_init: must be symmetric positive definite")
        out[k] = chol[::-1, ::-1]
    return out


def gaussian_parameters(X, resp, reg_covar: float):
    """M-step moments from responsibilities, ``reg_covar`` on the covariances' diagonal.

    Parameters
    ----------
    X : ndarray of shape (N, D)
    resp : ndarray of shape (K, N)
    reg_covar : float

    Returns
    -------
    nk : ndarray of shape (K,)
        Component masses (plus ``10 eps``).
    means : ndarray of shape (K, D)
    covariances : ndarray of shape (K, D, D)
    """
    by_point = np.ascontiguousarray(resp.T)                                    # (N, K)
    nk = by_point.sum(axis=0) + 10 * np.finfo(resp.dtype).eps
    means = (by_point.T @ X) / nk[:, None]
    D = X.shape[1]
    XT = np.ascontiguousarray(X.T)
    diff = XT[None, :, :] - means[:, :, None]                                  # (K, D, N): along n, fast
    cov = np.matmul(resp[:, None, :] * diff, np.swapaxes(diff, 1, 2)) / nk[:, None, None]
    cov.reshape(cov.shape[0], -1)[:, :: D + 1] += reg_covar
    return nk, means, cov


def kmeans_start(X, n_components: int, reg_covar: float, random_state: np.random.RandomState):
    """GaussianMixture's k-means start: one M-step on the hard k-means labels (weights = nk / N).

    Parameters
    ----------
    X : ndarray of shape (N, D)
    n_components : int
    reg_covar : float
    random_state : numpy.random.RandomState
        The state scikit-learn's GaussianMixture draws k-means' seed from.

    Returns
    -------
    start : tuple
        ``(weights (K,), means (K, D), covariances (K, D, D), prec_chol (K, D, D))``.
    """
    N = X.shape[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)   # k-means finding fewer distinct clusters
        labels = KMeans(n_clusters=n_components, n_init=1, random_state=random_state).fit(X).labels_
    resp = np.zeros((n_components, N), dtype=X.dtype)
    resp[labels, np.arange(N)] = 1
    nk, means, cov = gaussian_parameters(X, resp, reg_covar)
    return nk / N, means, cov, precision_cholesky(cov)


def check_start(weights, means, precisions, n_components: int, n_features: int):
    """Check a given start as scikit-learn checks ``weights_init``, ``means_init``, ``precisions_init``.

    Parameters
    ----------
    weights : array-like of shape (n_components,)
        In [0, 1], summing to 1.
    means : array-like of shape (n_components, n_features)
    precisions : array-like of shape (n_components, n_features, n_features)
        Symmetric positive definite.
    n_components, n_features : int

    Returns
    -------
    start : tuple
        ``(weights, means, None, prec_chol)``, the form the EM loops take.

    Raises
    ------
    CuebenchError
        Wrong shape, non-finite values, weights not a distribution, or a precision not SPD.
    """
    w = np.array(weights, dtype=float)
    mu = np.array(means, dtype=float)
    P = np.array(precisions, dtype=float)
    for name, arr, shape in (("weights_init", w, (n_components,)), ("means_init", mu, (n_components, n_features)),
                             ("precisions_init", P, (n_components, n_features, n_features))):
        if arr.shape != shape:
            raise CuebenchError(f"{name}: expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise CuebenchError(f"{name}: contains NaN or inf values")
    if np.any(w < 0) or np.any(w > 1) or not np.isclose(abs(1.0 - w.sum()), 0.0, atol=1e-8):
        raise CuebenchError(f"weights_init: must lie in [0, 1] and sum to 1, got sum {w.sum():.10g}")
    for p in P:
        if not (np.all(np.isclose(p, p.T)) and np.all(np.linalg.eigvalsh(p) > 0)):
            raise CuebenchError("precisions_init: must be symmetric positive definite")
    return w, mu, None, _precision_cholesky_from_precisions(P)


def _run(X, start, reg_covar: float, max_iter: int, tol: float):
    """EM iterations from ``start`` in one compiled call (:func:`cuebench.models.kernels.em_kernels.run_em`):
    (parameters, lower bound, iterations, converged)."""
    if max_iter == 0:
        return start, -np.inf, 0, False
    weights, means, prec_chol = (np.array(start[i], dtype=np.float64, order="C") for i in (0, 1, 3))
    cov = np.empty_like(prec_chol)
    XT = np.ascontiguousarray(X.T, dtype=np.float64)
    status, lower_bound, n_iter, converged = em_kernels.run_em(XT, weights, means, cov, prec_chol,
                                                               float(reg_covar), int(max_iter), float(tol))
    if status != 0:
        raise CuebenchError(_ILL_DEFINED)
    return (weights, means, cov, prec_chol), float(lower_bound), int(n_iter), bool(converged)


def _score(X, weights, means, prec_chol) -> float:
    """Mean log-likelihood of ``X`` under the parameters."""
    return float(em_kernels.e_step_resp(np.ascontiguousarray(X.T, dtype=np.float64), weights, means, prec_chol,
                                        np.empty((means.shape[0], X.shape[0]))))


def warm_up() -> None:
    """Compile the EM kernels, or load them from numba's on-disk cache, with one tiny fit.

    A program about to start many processes calls this first, so that each process finds the
    cache rather than compiling the kernels itself. The kernels' argument types do not depend on the
    data's size, so the tiny fit compiles what every fit uses.
    """
    X = np.random.default_rng(0).normal(size=(40, 2))
    fit_mixture(X, 2, random_state=0)


def fit_mixture(X, n_components: int, *, reg_covar: float = 1e-6, n_init: int = 1, max_iter: int = 100,
                tol: float = 1e-3, random_state=None, start=None) -> MixtureFit:
    """Fit a full-covariance Gaussian mixture by EM, as ``GaussianMixture(...).fit(X)`` does.

    Parameters
    ----------
    X : ndarray (N, D), float64, finite (checked by the caller, e.g. :func:`cuebench.models.mixtures.gmm.check_data`)
    n_components : int
    reg_covar, n_init, max_iter, tol, random_state :
        GaussianMixture's settings (k-means start; ``random_state`` an int, a RandomState or None).
    start : tuple, optional
        ``(weights, means, precisions)`` to start from instead of k-means (one start, no k-means run).

    Returns
    -------
    MixtureFit
    """
    check_settings(reg_covar, n_init, max_iter, tol)
    N, D = X.shape
    if N < max(n_components, 2):
        raise CuebenchError(f"X: too few points ({N}) for {n_components} components")
    given = None if start is None else check_start(*start, n_components, D)
    rng = check_random_state(random_state)
    best, best_bound, best_iter, best_conv = None, -np.inf, 0, False
    for _ in range(1 if given is not None else int(n_init)):
        init = given if given is not None else kmeans_start(X, n_components, reg_covar, rng)
        params, bound, n_iter, conv = _run(X, init, reg_covar, int(max_iter), tol)
        if max_iter == 0 or bound > best_bound or best_bound == -np.inf:   # GaussianMixture's rule
            best, best_bound, best_iter, best_conv = params, bound, n_iter, conv
    weights, means, cov, prec_chol = best
    if cov is None:   # max_iter = 0 from a given start: the start's covariances
        cov = np.linalg.inv(prec_chol @ np.swapaxes(prec_chol, 1, 2))
    score = _score(X, weights, means, prec_chol)
    return MixtureFit(weights, means, cov, prec_chol, float(best_bound), score, best_iter, best_conv)
