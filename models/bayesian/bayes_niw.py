"""Model (b): cue-informed Normal-inverse-Wishart priors on the GMM components (Table I, Eq. 3).

Each component's conjugate NIW prior is centred on its EM covariance shrunk in space by Eq. 3 with
its own responsibility-weighted cue mass; ``lam`` is a pseudo-count between plain EM (0) and Eq. 3
on every component (infinity). Fitted by MAP-EM in closed form (the NIW posterior mode; Murphy,
*Machine Learning: A Probabilistic Perspective*, 2012, Sec. 4.6.3 and 11.4.2.8).
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.special import logsumexp
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from ..common.checks import as_float_array, check_probability
from ..common.errors import CuebenchError
from ..mixtures.gmm import GMM, check_data


def weighted_stats(X, resp):
    """Soft counts, weighted means and scatter matrices of points under responsibilities.

    Parameters
    ----------
    X : ndarray of shape (N, d)
    resp : ndarray of shape (N, K)

    Returns
    -------
    nk : ndarray of shape (K,)
        Plus ``10 eps``.
    xbar : ndarray of shape (K, d)
    S : ndarray of shape (K, d, d)
        ``sum_n r_nk (x_n - xbar_k)(x_n - xbar_k)^T``.
    """
    nk = resp.sum(0) + 10 * np.finfo(float).eps
    xbar = resp.T @ X / nk[:, None]
    diff = X[None] - xbar[:, None]                                           # (K, N, d)
    S = np.einsum("nk,kna,knb->kab", resp, diff, diff)
    return nk, xbar, S


def niw_mode(nk, xbar, S, m0, kappa0, psi0, nu0):
    """Joint posterior mode (mu, Sigma) of a NIW prior after weighted data.

    ``mu = (kappa0 m0 + n xbar) / (kappa0 + n)``,
    ``Sigma = (psi0 + S + kappa0 n / (kappa0 + n) (xbar - m0)(xbar - m0)^T) / (nu0 + n + d + 2)``.

    Parameters
    ----------
    nk : ndarray of shape (K,)
        Soft counts.
    xbar : ndarray of shape (K, d)
        Weighted means.
    S : ndarray of shape (K, d, d)
        Scatter matrices.
    m0 : ndarray of shape (K, d)
    kappa0 : float
        >= 0.
    psi0 : ndarray of shape (K, d, d)
    nu0 : float

    Returns
    -------
    mu : ndarray of shape (K, d)
    Sigma : ndarray of shape (K, d, d)
    """
    d = xbar.shape[1]
    kn = kappa0 + nk
    mu = (kappa0 * m0 + nk[:, None] * xbar) / kn[:, None]
    dev = xbar - m0
    psi_n = psi0 + S + (kappa0 * nk / kn)[:, None, None] * np.einsum("ka,kb->kab", dev, dev)
    sigma = psi_n / (nu0 + nk + d + 2)[:, None, None]
    return mu, 0.5 * (sigma + np.swapaxes(sigma, 1, 2))


def log_joint(X, weights, means, covs):
    """``log pi_k + log N(x_n; mu_k, Sigma_k)`` for every point and component.

    Parameters
    ----------
    X : ndarray of shape (N, d)
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, d)
    covs : ndarray of shape (K, d, d)

    Returns
    -------
    log_joint : ndarray of shape (N, K)
    """
    chol = np.linalg.cholesky(covs)
    diff = X[None] - means[:, None]
    white = np.linalg.solve(chol[:, None], diff[..., None])[..., 0]
    maha = np.einsum("knd,knd->kn", white, white)
    logdet = 2 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)
    with np.errstate(divide="ignore"):
        lw = np.log(weights)
    return (lw[:, None] - 0.5 * (maha + logdet[:, None] + X.shape[1] * np.log(2 * np.pi))).T


def log_prior(weights, means, covs, m0, kappa0, psi0, nu0, a0):
    """Unnormalised log NIW x Dirichlet prior of mixture parameters (valid also for improper limits).

    Parameters
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, d)
    covs : ndarray of shape (K, d, d)
    m0 : ndarray of shape (K, d)
    kappa0 : float
        The mean prior is dropped when 0.
    psi0 : ndarray of shape (K, d, d)
    nu0 : float
    a0 : float
        Dirichlet concentration.

    Returns
    -------
    log_prior : float
    """
    d = means.shape[1]
    chol = np.linalg.cholesky(covs)
    logdet = 2 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)
    inv = np.linalg.inv(covs)
    out = -0.5 * (nu0 + d + 1) * logdet - 0.5 * np.einsum("kab,kba->k", psi0, inv)
    if kappa0 > 0:
        dev = means - m0
        out += -0.5 * logdet - 0.5 * kappa0 * np.einsum("ka,kab,kb->k", dev, inv, dev)
    with np.errstate(divide="ignore", invalid="ignore"):
        lw = np.where(a0 == 1.0, 0.0, (a0 - 1.0) * np.log(weights))
    return float(out.sum() + lw.sum())


class CueNIWGMM:
    """Gaussian mixture with cue-informed NIW priors, fitted by MAP-EM.

    Parameters
    ----------
    n_components : int
    shrink : float in [0, 1)
        Eq. 3's alpha applied to each component's spatial block in the prior centre.
    prior_weight : float >= 0 or None
        ``lam``, the prior's pseudo-count per component; None: ``N / K`` (prior and
        data weigh about equally for an average component).
    kappa0 : float >= 0
        Pseudo-count of the mean prior (centred on the initial EM means).
    dirichlet : float >= 1
        Symmetric Dirichlet concentration on the weights (1: none).
    spatial_dims : sequence of int or None
        Columns shrunk by the cue (default: all but column 0, which is time).
    reg_covar, max_iter, tol, random_state :
        As scikit-learn's EM (used for the initial fit).
    init : dict or None
        ``{"weights", "means", "covariances"}`` to start from instead of EM.

    Attributes
    ----------
    weights_ (K,), means_ (K, d), covariances_ (K, d, d), cue_mass_ (K,),
    prior_center_ (K, d, d), log_posterior_ (list per iteration), n_iter_, converged_
    """

    def __init__(self, n_components: int = 5, shrink: float = 0.5, prior_weight: float | None = None,
                 kappa0: float = 0.0, dirichlet: float = 1.0, spatial_dims=None, reg_covar: float = 1e-6,
                 max_iter: int = 200, tol: float = 1e-8, random_state: int = 0, init: dict | None = None):
        self.n_components = n_components
        self.shrink = shrink
        self.prior_weight = prior_weight
        self.kappa0 = kappa0
        self.dirichlet = dirichlet
        self.spatial_dims = spatial_dims
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.init = init

    def _check(self, X, cue):
        X = check_data(X, min_points=max(2, int(self.n_components)))
        cue = check_probability(as_float_array(cue, "cue", ndim=1), "cue")
        if cue.shape[0] != X.shape[0]:
            raise CuebenchError(f"cue: {cue.shape[0]} values for {X.shape[0]} points")
        K = int(self.n_components)
        if K < 1:
            raise CuebenchError(f"n_components: must be >= 1, got {self.n_components}")
        if not (0.0 <= float(self.shrink) < 1.0):
            raise CuebenchError(f"shrink: must lie in [0, 1), got {self.shrink}")
        if self.prior_weight is not None and not float(self.prior_weight) >= 0:
            raise CuebenchError(f"prior_weight: must be >= 0, got {self.prior_weight}")
        if not float(self.kappa0) >= 0:
            raise CuebenchError(f"kappa0: must be >= 0, got {self.kappa0}")
        if not float(self.dirichlet) >= 1:
            raise CuebenchError(f"dirichlet: must be >= 1 (mode exists), got {self.dirichlet}")
        return X, cue

    def _initial(self, X):
        if self.init is not None:
            return (np.asarray(self.init["weights"], float), np.asarray(self.init["means"], float),
                    np.asarray(self.init["covariances"], float))
        gm = GaussianMixture(int(self.n_components), covariance_type="full", reg_covar=self.reg_covar,
                             random_state=self.random_state, max_iter=500, tol=1e-4)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(X)
        return gm.weights_, gm.means_, gm.covariances_

    def fit(self, X, cue) -> "CueNIWGMM":
        """MAP-EM with the cue-informed priors (module docstring), from an initial plain EM fit.

        Parameters
        ----------
        X : array-like of shape (N, d)
            Points, column 0 time unless ``spatial_dims`` says otherwise.
        cue : array-like of shape (N,)
            Joint cue of each point, in [0, 1].

        Returns
        -------
        self : CueNIWGMM
        """
        X, cue = self._check(X, cue)
        N, d = X.shape
        K = int(self.n_components)
        w, m, c = self._initial(X)
        resp = np.exp(_normalise(log_joint(X, w, m, c)))
        nk = resp.sum(0) + 1e-12
        self.cue_mass_ = resp.T @ cue / nk
        spatial = np.arange(1, d) if self.spatial_dims is None else np.asarray(self.spatial_dims, int)
        scale = np.ones((K, d))
        scale[:, spatial] = np.sqrt(1.0 - float(self.shrink) * self.cue_mass_)[:, None]
        self.prior_center_ = scale[:, :, None] * c * scale[:, None, :]        # D_k Sigma_k D_k
        lam = N / K if self.prior_weight is None else float(self.prior_weight)
        self.prior_weight_ = lam
        self.m0_ = m.copy()
        self.psi0_ = lam * self.prior_center_
        self.nu0_ = lam - d - 2.0
        a0 = float(self.dirichlet)
        self.log_posterior_ = []
        self.converged_ = False
        for it in range(int(self.max_iter)):
            lj = log_joint(X, w, m, c)
            ll = logsumexp(lj, axis=1)
            self.log_posterior_.append(float(ll.sum()) + log_prior(w, m, c, self.m0_, self.kappa0, self.psi0_,
                                                                   self.nu0_, a0))
            if it and abs(self.log_posterior_[-1] - self.log_posterior_[-2]) <= self.tol * N:
                self.converged_ = True
                break
            resp = np.exp(lj - ll[:, None])
            w, m, c = self.m_step(X, resp)
        self.n_iter_ = it
        self.weights_, self.means_, self.covariances_ = w, m, c
        return self

    def m_step(self, X, resp):
        """Closed-form MAP M-step: NIW joint mode, ``reg_covar`` on the diagonal, and Dirichlet mode.

        Parameters
        ----------
        X : ndarray of shape (N, d)
        resp : ndarray of shape (N, K)

        Returns
        -------
        weights : ndarray of shape (K,)
        means : ndarray of shape (K, d)
        covariances : ndarray of shape (K, d, d)
        """
        nk, xbar, S = weighted_stats(X, resp)
        mu, sigma = niw_mode(nk, xbar, S, self.m0_, float(self.kappa0), self.psi0_, self.nu0_)
        sigma = sigma + self.reg_covar * np.eye(X.shape[1])
        a0 = float(self.dirichlet)
        w = (nk + a0 - 1.0) / (X.shape[0] + nk.size * (a0 - 1.0))
        return w / w.sum(), mu, sigma

    def to_gmm(self) -> GMM:
        """The fitted mixture as a :class:`cuebench.models.mixtures.gmm.GMM` (for GMR and fusion).

        Returns
        -------
        gmm : GMM
        """
        if not hasattr(self, "means_"):
            raise CuebenchError("CueNIWGMM: not fitted yet; call fit() first")
        return GMM.from_params(self.weights_, self.means_, self.covariances_, n_samples=0.0,
                               k_range=[int(self.n_components)], reg_covar=self.reg_covar,
                               random_state=self.random_state)


def _normalise(lj):
    return lj - logsumexp(lj, axis=1, keepdims=True)


def niw_envelope(x, time, cue, n_components: int = 5, covariance: str = "paper", **kwargs):
    """GMR envelopes of every object frame from cue-informed MAP-EM mixtures.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)    hand positions in each object frame
    time : ndarray of shape (time,)
    cue : ndarray of shape (demo, frame, time)     joint cue per demonstration
    n_components : int                  K per frame (e.g. the BIC choice of the plain GMM)
    covariance : "paper" or "total"     GMR covariance (cuebench.models.mixtures.gmr)
    **kwargs : passed to :class:`CueNIWGMM`

    Returns
    -------
    mean : (frame, time, D), cov : (frame, time, D, D), models : list of CueNIWGMM
    """
    x = as_float_array(x, "x", ndim=4)
    n, J, T, D = x.shape
    time = as_float_array(time, "time", shape=(T,))
    cue = check_probability(as_float_array(cue, "cue", shape=(n, J, T)), "cue")
    means, covs, models = [], [], []
    for j in range(J):
        X = np.concatenate([np.broadcast_to(time, (n, T))[..., None], x[:, j]], axis=-1).reshape(-1, D + 1)
        mdl = CueNIWGMM(n_components, **kwargs).fit(X, cue[:, j].reshape(-1))
        mu, cv = mdl.to_gmm().regress(time[:, None], [0], list(range(1, D + 1)), covariance=covariance)
        means.append(mu)
        covs.append(cv)
        models.append(mdl)
    return np.stack(means), np.stack(covs), models
