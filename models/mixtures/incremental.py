"""Incremental GMM learning without keeping old demonstrations (Sec. II-C).

Two methods of the paper's reference [11] (Calinon & Billard, "Incremental learning of gestures by
imitation in a humanoid robot", HRI 2007) update a fitted :class:`~cuebench.models.mixtures.gmm.GMM` with a
new demonstration: the direct method (:func:`update_direct`: EM on the new points with the old
data summarised by their responsibilities and moments) and the generative method
(:func:`update_generative`: pseudo-demonstrations sampled from the model's GMR, refit).
"""
from __future__ import annotations

import numpy as np

from ..common.errors import CuebenchError
from .gmm import GMM, check_data
from .gmr import Conditioner


def update_direct(gmm: GMM, X_new, max_iter: int = 200, tol: float = 1e-10) -> GMM:
    """Direct incremental EM update, iterated to convergence.

    The old data enter only through ``E0_k = N0 pi0_k`` and the old moments; with
    ``E_k = sum_j p(k|x_j)`` over the new points each iteration sets
    ``pi_k = (E0_k + E_k) / (N0 + N)``,
    ``mu_k = (E0_k mu0_k + sum_j p(k|x_j) x_j) / (E0_k + E_k)`` and
    ``Sigma_k = [E0_k (Sigma0_k + (mu0_k - mu_k)(mu0_k - mu_k)^T) + sum_j p(k|x_j)(x_j - mu_k)(x_j - mu_k)^T] / (E0_k + E_k)``
    plus ``reg_covar`` on the diagonal.

    Parameters
    ----------
    gmm : GMM
        Fitted, with ``n_samples_ > 0`` (the old data it summarises).
    X_new : array-like of shape (n_samples, n_features)
        The new demonstration's points.
    max_iter : int, default=200
    tol : float, default=1e-10
        Relative change of the new data's log-likelihood that stops the iterations.

    Returns
    -------
    gmm : GMM
        A new model summarising old and new data (``n_samples_ = N0 + N``), same K, the old BIC curve.
    """
    gmm._check_fitted()
    X = check_data(X_new)
    if X.shape[1] != gmm.means_.shape[1]:
        raise CuebenchError(f"X_new: expected {gmm.means_.shape[1]} columns, got {X.shape[1]}")
    N, D = X.shape
    N0 = gmm.n_samples_
    if N0 <= 0:
        raise CuebenchError("update_direct: the model records no previous data (n_samples_ = 0)")
    E0 = N0 * gmm.weights_
    mu0, S0 = gmm.means_, gmm.covariances_
    cur = GMM.from_params(gmm.weights_, mu0, S0, n_samples=N0, reg_covar=gmm.reg_covar, k_range=gmm.k_range,
                          random_state=gmm.random_state)
    reg = gmm.reg_covar * np.eye(D)
    prev = -np.inf
    for _ in range(int(max_iter)):
        r = cur.responsibilities(X)                                   # (N, K)
        E = r.sum(axis=0)
        tot = E0 + E
        mu = (E0[:, None] * mu0 + r.T @ X) / tot[:, None]
        d0 = mu0 - mu
        dx = X[None, :, :] - mu[:, None, :]
        S = (E0[:, None, None] * (S0 + np.einsum("ka,kb->kab", d0, d0))
             + np.einsum("nk,kna,knb->kab", r, dx, dx)) / tot[:, None, None] + reg
        cur._set(tot / (N0 + N), mu, S, N0 + N)
        # Objective: new-data log-likelihood plus the old data's expected term (constant weights E0).
        ll = float(cur.score_samples(X).sum())
        if abs(ll - prev) <= tol * max(1.0, abs(ll)):
            break
        prev = ll
    cur.bic_ = dict(gmm.bic_)
    return cur


def update_generative(gmm: GMM, X_new, rng: np.random.Generator, in_dims=(0,),
                      n_pseudo: int | None = None, max_iter: int = 200, reselect_k: bool = False,
                      fit=None) -> GMM:
    """Generative incremental update.

    Parameters
    ----------
    gmm : fitted GMM summarising ``gmm.n_samples_`` old points.
    X_new : ndarray of shape (N, D), one new demonstration.
    rng : numpy Generator for the pseudo-data.
    in_dims : input dims of the demonstrations (time is column 0); pseudo
        demonstrations are drawn from ``p(x_out | x_in)`` at the new demonstration's
        inputs. ``None`` samples from the joint mixture instead.
    n_pseudo : number of pseudo points (default: ``n_samples_``, the old data's size).
    max_iter : int, default=200
        EM iterations of the refit.
    reselect_k : choose K again by BIC over ``gmm.k_range`` (EM from k-means) instead of
        continuing EM from the old parameters with the same K.
    fit : callable ``(gmm, X) -> gmm``, optional
        How the reselected GMM is fitted (default ``gmm.fit(X)``); see :class:`cuebench.models.mixtures.skill.SkillModel`.
    """
    gmm._check_fitted()
    X = check_data(X_new)
    if X.shape[1] != gmm.means_.shape[1]:
        raise CuebenchError(f"X_new: expected {gmm.means_.shape[1]} columns, got {X.shape[1]}")
    n_pseudo = int(round(gmm.n_samples_)) if n_pseudo is None else int(n_pseudo)
    if n_pseudo < 1:
        raise CuebenchError("update_generative: nothing to regenerate (n_samples_ = 0)")
    if in_dims is None:
        pseudo = gmm.sample(n_pseudo, rng)
    else:
        pseudo = sample_conditional(gmm, X, in_dims, n_pseudo, rng)
    mixed = np.vstack([pseudo, X])
    if reselect_k:
        fresh = GMM(gmm.k_range, reg_covar=gmm.reg_covar, n_init=gmm.n_init, max_iter=gmm.max_iter,
                    tol=gmm.tol, random_state=gmm.random_state)
        return fit(fresh, mixed) if fit is not None else fresh.fit(mixed)
    out = gmm.refit(mixed, max_iter=max_iter)
    out.bic_ = dict(gmm.bic_)
    return out


def sample_conditional(gmm: GMM, X_like, in_dims, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points whose inputs cycle through ``X_like[:, in_dims]`` and whose outputs are exact
    samples of the mixture conditional ``p(x_out | x_in)``.

    Parameters
    ----------
    gmm : GMM
        Fitted.
    X_like : ndarray of shape (m, n_features)
        Rows whose input columns are reused in turn.
    in_dims : sequence of int
    n : int
        Number of points.
    rng : numpy.random.Generator

    Returns
    -------
    points : ndarray of shape (n, n_features)
    """
    D = gmm.means_.shape[1]
    in_dims = np.atleast_1d(np.asarray(in_dims, int))
    out_dims = np.setdiff1d(np.arange(D), in_dims)
    cond = Conditioner(gmm.weights_, gmm.means_, gmm.covariances_, in_dims, out_dims)
    x_in = X_like[np.arange(n) % X_like.shape[0]][:, in_dims]
    beta = np.exp(cond.log_beta(x_in))
    k = (rng.random(n)[:, None] > np.cumsum(beta, axis=1)[:, :-1]).sum(axis=1)   # categorical draw
    mean_k = cond.mu_o[k] + np.einsum("noi,ni->no", cond.gain[k], x_in - cond.mu_i[k])
    chol = np.linalg.cholesky(cond.cond_cov)[k]
    y = mean_k + np.einsum("nab,nb->na", chol, rng.standard_normal((n, out_dims.size)))
    pts = np.empty((n, D))
    pts[:, in_dims] = x_in
    pts[:, out_dims] = y
    return pts
