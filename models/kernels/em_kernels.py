"""Compiled EM iterations for full-covariance Gaussian mixtures (numba), used by :mod:`cuebench.models.mixtures.em`.

A whole start's iterations are one compiled call: the E-step through the precision Cholesky factors
with scikit-learn's log-sum-exp, the M-step with ``reg_covar`` and the precision factors by a
Cholesky factorisation and triangular inverse. Same steps as scikit-learn's GaussianMixture, other
rounding. numba compiles on the first call.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import LazyKernels

_kernel = LazyKernels(globals())   # the kernels below, compiled together on first use
ILL_DEFINED = 1          # status of a run stopped by a covariance that is not positive definite


@_kernel
def e_step_resp(XT, weights, means, prec_chol, resp):
    """E-step: the mean log-likelihood of the points and their responsibilities.

    ``resp`` is the work space of the log-densities too, so it is needed for the score alone.

    Parameters
    ----------
    XT : ndarray of shape (D, N)
        The points as columns, C-contiguous.
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    prec_chol : ndarray of shape (K, D, D)
        Upper precision Cholesky factors.
    resp : ndarray of shape (K, N)
        Written: the responsibilities.

    Returns
    -------
    lower_bound : float
    """
    D, N = XT.shape
    K = means.shape[0]
    const = D * math.log(2 * math.pi)
    y = np.empty(N)
    maha = np.empty(N)
    for k in range(K):   # log pi_k + log N(x_n; mu_k, Sigma_k), component by component, vectorised over n
        offset = math.log(weights[k])
        for j in range(D):
            offset += math.log(prec_chol[k, j, j])
        maha[:] = 0.0
        for j in range(D):
            y[:] = 0.0
            for i in range(j + 1):   # U_k upper triangular
                m, u = means[k, i], prec_chol[k, i, j]
                for n in range(N):
                    y[n] += (XT[i, n] - m) * u
            for n in range(N):
                maha[n] += y[n] * y[n]
        for n in range(N):
            resp[k, n] = -0.5 * (const + maha[n]) + offset
    return _normalise(resp) / N


@_kernel
def _normalise(a):
    """Sum over points of log sum_k exp(a[k, n]) in scipy's formula (the maximum apart, ``log1p`` of the
    others' sum divided by the number of maxima); ``a`` (K, N) replaced by the responsibilities
    ``exp(a - norm)``. Loops over points innermost, on contiguous rows."""
    K, N = a.shape
    a_max = a[0].copy()
    for k in range(1, K):
        for n in range(N):
            a_max[n] = max(a_max[n], a[k, n])
    shift = np.empty(N)
    for n in range(N):
        shift[n] = a_max[n] if math.isfinite(a_max[n]) else 0.0
    m = np.zeros(N)
    s = np.zeros(N)
    log_a = a.copy() if not np.all(np.isfinite(a_max)) else a[:0]   # kept for points with no finite maximum
    for k in range(K):
        for n in range(N):
            v = a[k, n]
            e = math.exp(v - shift[n])
            if v == a_max[n]:
                m[n] += 1.0
            else:
                s[n] += e
            a[k, n] = e
    total = 0.0
    scale = np.empty(N)
    for n in range(N):
        s_m = s[n] / m[n] if s[n] != 0 else s[n]
        norm = math.log1p(s_m) + math.log(m[n]) + a_max[n]
        total += norm
        scale[n] = 1.0 / (m[n] + s[n])   # exp(a - norm) = exp(a - a_max) / (m + s): one exponential per term
        if not math.isfinite(a_max[n]):
            for k in range(K):
                log_a[k, n] = math.exp(log_a[k, n] - norm)
    for k in range(K):
        for n in range(N):
            a[k, n] *= scale[n]
    if log_a.shape[0]:
        for n in range(N):
            if not math.isfinite(a_max[n]):
                for k in range(K):
                    a[k, n] = log_a[k, n]
    return total


@_kernel(fastmath={"reassoc"})
def m_step(XT, resp, reg_covar, weights, means, cov, prec_chol):
    """M-step in place: weights, means, covariances and precision factors from responsibilities.

    Parameters
    ----------
    XT : ndarray of shape (D, N)
    resp : ndarray of shape (K, N)
    reg_covar : float
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    cov : ndarray of shape (K, D, D)
    prec_chol : ndarray of shape (K, D, D)
        The four outputs, written.

    Returns
    -------
    status : int
        0, or :data:`ILL_DEFINED` when a covariance is not positive definite.
    """
    D, N = XT.shape
    K = resp.shape[0]
    eps10 = 10 * np.finfo(np.float64).eps
    diff = np.empty((D, N))
    weighted = np.empty((D, N))
    total = 0.0
    for k in range(K):
        nk = 0.0
        for n in range(N):
            nk += resp[k, n]
        nk += eps10
        total += nk
        weights[k] = nk
        for i in range(D):
            s = 0.0
            for n in range(N):
                s += resp[k, n] * XT[i, n]
            means[k, i] = s / nk
        for i in range(D):
            m = means[k, i]
            for n in range(N):
                diff[i, n] = XT[i, n] - m
                weighted[i, n] = resp[k, n] * diff[i, n]
        for i in range(D):
            for j in range(i + 1):
                s = 0.0
                for n in range(N):
                    s += weighted[i, n] * diff[j, n]
                cov[k, i, j] = cov[k, j, i] = s / nk
            cov[k, i, i] += reg_covar
        if not precision_factor(cov[k], prec_chol[k]):
            return ILL_DEFINED
    for k in range(K):
        weights[k] /= total
    return 0


@_kernel
def precision_factor(cov, out):
    """The upper factor ``(L^-1)^T`` of the precision, ``L L^T = cov``, written into ``out``.

    Parameters
    ----------
    cov : ndarray of shape (D, D)
    out : ndarray of shape (D, D)
        Written.

    Returns
    -------
    ok : bool
        False if ``cov`` is not positive definite (a pivot not > 0, as LAPACK's ``potrf``).
    """
    D = cov.shape[0]
    L = np.zeros((D, D))
    for j in range(D):
        s = cov[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0:   # NaN too, as potrf
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, D):
            t = cov[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / L[j, j]
    for c in range(D):          # column c of L^-1 by forward substitution: row c of out
        for i in range(D):
            if i < c:
                out[c, i] = 0.0
                continue
            t = 1.0 if i == c else 0.0
            for p in range(c, i):
                t -= L[i, p] * out[c, p]
            out[c, i] = t / L[i, i]
    return True


@_kernel
def run_em(XT, weights, means, cov, prec_chol, reg_covar, max_iter, tol):
    """EM iterations (at least one) from the parameters given, which are updated in place.

    Parameters
    ----------
    XT : ndarray of shape (D, N)
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    cov : ndarray of shape (K, D, D)
    prec_chol : ndarray of shape (K, D, D)
        The start, then the result (partly updated after a failure).
    reg_covar : float
    max_iter : int
    tol : float
        Change of the lower bound that stops the iterations.

    Returns
    -------
    status : int
        0, or :data:`ILL_DEFINED`.
    lower_bound : float
    n_iter : int
    converged : bool
    """
    N = XT.shape[1]
    K = means.shape[0]
    resp = np.empty((K, N))
    lower_bound = -np.inf
    n_iter = 0
    for it in range(1, max_iter + 1):
        n_iter = it
        previous = lower_bound
        lower_bound = e_step_resp(XT, weights, means, prec_chol, resp)
        if m_step(XT, resp, reg_covar, weights, means, cov, prec_chol) != 0:
            return ILL_DEFINED, lower_bound, n_iter, False
        if abs(lower_bound - previous) < tol:
            return 0, lower_bound, n_iter, True
    return 0, lower_bound, n_iter, False
