"""hmmlearn's full-covariance GaussianHMM with each state's Cholesky factor computed once per EM iteration.

:class:`FactoredGaussianHMM` factors the state covariances once when an E-step begins (hmmlearn's
``_estep_begin`` hook) instead of once per training sequence, with the same calls and fallback, and
solves with scipy's ``solve_triangular``, as hmmlearn does: the same numbers as hmmlearn (tested to
the bit, on every scipy, whichever LAPACK or BLAS routine that function calls). Outside an E-step (scoring, decoding) it is hmmlearn's.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy import linalg

#: hmmlearn's jitter when a covariance is not positive definite (stats._log_multivariate_normal_density_full).
MIN_COVAR = 1.0e-7


def cholesky_factors(covars: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Per state, the lower Cholesky factor and log-determinant hmmlearn uses for a covariance.

    As hmmlearn does, a factorisation that fails is retried with ``MIN_COVAR`` on the diagonal.

    Parameters
    ----------
    covars : ndarray of shape (K, D, D)

    Returns
    -------
    factors : list of (ndarray of shape (D, D), float)
        ``(L_k, log det Sigma_k)`` per state.

    Raises
    ------
    ValueError
        A covariance is not positive definite even then (hmmlearn's error).
    """
    nf = covars.shape[-1]
    out = []
    for cv in covars:
        try:
            chol = linalg.cholesky(cv, lower=True)
        except linalg.LinAlgError:
            try:
                chol = linalg.cholesky(cv + MIN_COVAR * np.eye(nf), lower=True)
            except linalg.LinAlgError:
                raise ValueError("'covars' must be symmetric, positive-definite") from None
        out.append((chol, 2 * np.sum(np.log(np.diagonal(chol)))))
    return out


def log_density_full(X: np.ndarray, means: np.ndarray, factors) -> np.ndarray:
    """``log N(x | mean_k, L_k L_k^T)`` of every row of ``X`` for every state.

    Parameters
    ----------
    X : ndarray of shape (n, D)
    means : ndarray of shape (K, D)
    factors : list of (ndarray of shape (D, D), float)
        From :func:`cholesky_factors`.

    Returns
    -------
    log_prob : ndarray of shape (n, K)
    """
    nf = means.shape[1]
    log_prob = []
    for mu, (chol, log_det) in zip(means, factors):
        try:
            sol = linalg.solve_triangular(chol, (X - mu).T, lower=True, check_finite=False)
        except linalg.LinAlgError as err:
            raise ValueError(f"singular Cholesky factor ({err})") from None
        log_prob.append(-.5 * (nf * np.log(2 * np.pi) + (sol.T ** 2).sum(axis=1) + log_det))
    return np.transpose(log_prob)


@functools.cache
def factored_class():
    """The :class:`FactoredGaussianHMM` class, built on first use (hmmlearn is imported only by what
    trains or scores HMMs).

    Returns
    -------
    cls : type
        A subclass of ``hmmlearn.hmm.GaussianHMM`` with the same constructor.
    """
    from hmmlearn.hmm import GaussianHMM

    class FactoredGaussianHMM(GaussianHMM):
        """GaussianHMM whose E-step reuses one Cholesky factor per state (``covariance_type="full"``)."""

        _factors = None

        def _estep_begin(self):
            super()._estep_begin()
            self._factors = cholesky_factors(self._covars_) if self.covariance_type == "full" else None

        def _do_mstep(self, stats):
            self._factors = None   # the covariances change
            super()._do_mstep(stats)

        def _compute_log_likelihood(self, X):
            if self._factors is None:
                return super()._compute_log_likelihood(X)
            return log_density_full(X, self.means_, self._factors)

    return FactoredGaussianHMM
