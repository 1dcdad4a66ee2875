"""Gaussian mixture regression, exactly as the paper's Table I.

For a mixture ``sum_k pi_k N(mu_k, Sigma_k)`` over input dims I and output dims O,
each component's conditional is

    xhat_k(x)  = mu_k^O + Sigma_k^{OI} (Sigma_k^{II})^{-1} (x - mu_k^I)
    Sigmahat_k = Sigma_k^{OO} - Sigma_k^{OI} (Sigma_k^{II})^{-1} Sigma_k^{IO}

with responsibilities ``beta_k(x) = pi_k N(x; mu_k^I, Sigma_k^II) / sum_i ...``
(computed in log space). The regression returns ``xhat = sum_k beta_k xhat_k`` and
one of two covariances, chosen explicitly:

* ``covariance="paper"``: ``sum_k beta_k^2 Sigmahat_k`` (Table I, the paper's choice);
* ``covariance="total"``: the law of total covariance of the conditional mixture,
  ``sum_k beta_k (Sigmahat_k + (xhat_k - xhat)(xhat_k - xhat)^T)``.

Everything is batched over query points; there is no Python loop over points.
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from ..common.checks import as_float_array
from ..common.errors import CuebenchError

COVARIANCE_MODES = ("paper", "total")


def _check_mixture(weights, means, covariances):
    means = as_float_array(means, "means", ndim=2)
    K, D = means.shape
    if K < 1:
        raise CuebenchError("means: need at least one component")
    weights = as_float_array(weights, "weights", shape=(K,))
    if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0, rtol=0, atol=1e-6):
        raise CuebenchError(f"weights: must be non-negative and sum to 1 (sum is {weights.sum():.6g})")
    covariances = as_float_array(covariances, "covariances", shape=(K, D, D))
    if not np.allclose(covariances, np.swapaxes(covariances, 1, 2), rtol=1e-8, atol=1e-12):
        raise CuebenchError("covariances: matrices must be symmetric")
    return weights, means, covariances


def _check_dims(in_dims, out_dims, D):
    in_dims = np.atleast_1d(np.asarray(in_dims, dtype=int))
    out_dims = np.atleast_1d(np.asarray(out_dims, dtype=int))
    if in_dims.size == 0 or out_dims.size == 0:
        raise CuebenchError("in_dims and out_dims must both be non-empty")
    for name, d in (("in_dims", in_dims), ("out_dims", out_dims)):
        if d.min() < 0 or d.max() >= D:
            raise CuebenchError(f"{name}: indices must lie in 0..{D - 1}, got {d.tolist()}")
        if np.unique(d).size != d.size:
            raise CuebenchError(f"{name}: repeated index in {d.tolist()}")
    if np.intersect1d(in_dims, out_dims).size:
        raise CuebenchError(f"in_dims {in_dims.tolist()} and out_dims {out_dims.tolist()} overlap")
    return in_dims, out_dims


class Conditioner:
    """Precomputed per-component conditioning of a mixture on ``in_dims``.

    Build it once and call :meth:`regress` for many query batches (reproduction
    queries the same model at every time step).

    Parameters
    ----------
    weights : array-like of shape (n_components,)
        Non-negative, summing to 1.
    means : array-like of shape (n_components, n_features)
    covariances : array-like of shape (n_components, n_features, n_features)
        Symmetric; each input block ``Sigma^II`` positive definite.
    in_dims, out_dims : sequence of int
        Disjoint, non-empty dimension indices (I and O of them).

    Attributes
    ----------
    gain : ndarray of shape (n_components, O, I)
        ``Sigma^OI (Sigma^II)^-1`` per component.
    cond_cov : ndarray of shape (n_components, O, O)
        Each component's conditional covariance ``Sigmahat_k``.
    """

    def __init__(self, weights, means, covariances, in_dims, out_dims):
        weights, means, covariances = _check_mixture(weights, means, covariances)
        self.in_dims, self.out_dims = _check_dims(in_dims, out_dims, means.shape[1])
        i, o = self.in_dims, self.out_dims
        s_ii = covariances[:, i[:, None], i[None, :]]
        s_oi = covariances[:, o[:, None], i[None, :]]
        s_oo = covariances[:, o[:, None], o[None, :]]
        try:
            chol = np.linalg.cholesky(s_ii)
        except np.linalg.LinAlgError:
            raise CuebenchError("covariances: input block Sigma^II is not positive definite") from None
        self.mu_i = means[:, i]
        self.mu_o = means[:, o]
        # A_k = S_oi S_ii^-1, solved through the Cholesky factor of S_ii.
        self.gain = np.linalg.solve(s_ii, np.swapaxes(s_oi, 1, 2)).swapaxes(1, 2)
        cond = s_oo - self.gain @ np.swapaxes(s_oi, 1, 2)
        self.cond_cov = 0.5 * (cond + np.swapaxes(cond, 1, 2))
        self.chol_inv = np.linalg.inv(chol)  # (K, I, I), lower-triangular inverse factor
        with np.errstate(divide="ignore"):
            log_w = np.log(weights)
        half_logdet = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        self.log_norm = log_w - half_logdet - 0.5 * i.size * np.log(2 * np.pi)

    def log_beta(self, x_in: np.ndarray) -> np.ndarray:
        """Log responsibilities of the components for each input, ``log beta_k(x)``.

        Parameters
        ----------
        x_in : ndarray of shape (n_queries, I)

        Returns
        -------
        log_beta : ndarray of shape (n_queries, n_components)
        """
        diff = x_in[:, None, :] - self.mu_i[None, :, :]                    # (N, K, I)
        white = np.einsum("kij,nkj->nki", self.chol_inv, diff)              # L^-1 (x - mu)
        log_p = self.log_norm[None, :] - 0.5 * np.einsum("nki,nki->nk", white, white)
        return log_p - logsumexp(log_p, axis=1, keepdims=True)

    def regress(self, x_in, covariance: str = "paper", return_beta: bool = False):
        """GMR at each query point (Table I).

        Parameters
        ----------
        x_in : array-like of shape (n_queries, I), or (n_queries,) when I = 1
        covariance : {"paper", "total"}, default="paper"
            ``"paper"``: ``sum_k beta_k^2 Sigmahat_k`` (Table I); ``"total"``: the law of total
            covariance of the conditional mixture.
        return_beta : bool, default=False
            Also return the responsibilities.

        Returns
        -------
        mean : ndarray of shape (n_queries, O)
        cov : ndarray of shape (n_queries, O, O)
        beta : ndarray of shape (n_queries, n_components)
            Only with ``return_beta``.
        """
        if covariance not in COVARIANCE_MODES:
            raise CuebenchError(f"covariance: must be one of {COVARIANCE_MODES}, got {covariance!r}")
        x_in = as_float_array(x_in, "x_in", ndim=(1, 2))
        if x_in.ndim == 1:
            if self.in_dims.size != 1:
                raise CuebenchError(f"x_in: 1-D input needs exactly one input dim, model has {self.in_dims.size}")
            x_in = x_in[:, None]
        if x_in.shape[1] != self.in_dims.size:
            raise CuebenchError(f"x_in: expected {self.in_dims.size} input columns, got {x_in.shape[1]}")
        beta = np.exp(self.log_beta(x_in))                                   # (N, K)
        diff = x_in[:, None, :] - self.mu_i[None, :, :]
        mean_k = self.mu_o[None] + np.einsum("koi,nki->nko", self.gain, diff)  # (N, K, O)
        mean = np.einsum("nk,nko->no", beta, mean_k)
        if covariance == "paper":
            cov = np.einsum("nk,kop->nop", beta ** 2, self.cond_cov)
        else:
            dev = mean_k - mean[:, None, :]
            cov = (np.einsum("nk,kop->nop", beta, self.cond_cov)
                   + np.einsum("nk,nko,nkp->nop", beta, dev, dev))
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        return (mean, cov, beta) if return_beta else (mean, cov)


def regress(weights, means, covariances, x_in, in_dims, out_dims, covariance: str = "paper",
            return_beta: bool = False):
    """Gaussian mixture regression (Table I), batched over query points.

    Parameters
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    covariances : ndarray of shape (K, D, D)
    x_in : ndarray of shape (N, I) or (N,) when I = 1
    in_dims, out_dims : sequence of int
        Disjoint dimension indices (I and O of them).
    covariance : {"paper", "total"}, default="paper"
        ``"paper"``: ``sum_k beta_k^2 Sigmahat_k`` (Table I). ``"total"``: law of total
        covariance of the conditional mixture.
    return_beta : bool, default=False
        Also return the responsibilities.

    Returns
    -------
    mean : ndarray of shape (N, O)
    cov : ndarray of shape (N, O, O)
    beta : ndarray of shape (N, K)
        Only with ``return_beta``.
    """
    return Conditioner(weights, means, covariances, in_dims, out_dims).regress(
        x_in, covariance=covariance, return_beta=return_beta)
