"""Gaussian mixture encoding of demonstrations (Table I), K chosen by BIC.

EM is :func:`cuebench.models.mixtures.em.fit_mixture` (scikit-learn's
:class:`~sklearn.mixture.GaussianMixture` algorithm with compiled iterations, equal to its
parameters to rounding); this module adds the BIC sweep over K (Schwarz, Ann. Statist. 6(2), 1978;
the paper's reference [13]), the paper's model object (weights, means, covariances, BIC curve),
input checks, plain-data save/load and the links to GMR (:mod:`cuebench.models.mixtures.gmr`) and
incremental learning (:mod:`cuebench.models.mixtures.incremental`).
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.special import logsumexp
from threadpoolctl import threadpool_limits

from ..common.checks import as_float_array
from .em import MixtureFit, fit_mixture
from ..common.errors import CuebenchError
from .gmr import Conditioner
from ..common.io import write_netcdf


def check_data(X, min_points: int = 2) -> np.ndarray:
    """Check a data matrix for mixture fitting.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Finite values, at least ``min_points`` rows and one column.
    min_points : int, default=2
        Fewest rows accepted.

    Returns
    -------
    X : ndarray of shape (n_samples, n_features)
        The data as float.

    Raises
    ------
    CuebenchError
        Not 2-D, too few rows, non-finite values, a constant column, or linearly dependent columns
        (a covariance would be singular).
    """
    X = as_float_array(X, "X", ndim=2, min_rows=min_points)
    if X.shape[1] < 1:
        raise CuebenchError("X: needs at least one column")
    spread = X.std(axis=0)
    scale = np.maximum(np.abs(X).max(axis=0), 1.0)
    flat = np.flatnonzero(spread <= 1e-12 * scale)
    if flat.size:
        raise CuebenchError(f"X: degenerate data, column(s) {flat.tolist()} are constant "
                            "(a covariance would be singular); drop them or add variability")
    sv = np.linalg.svd((X - X.mean(0)) / spread, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise CuebenchError("X: degenerate data, the columns are linearly dependent "
                            "(the data lie on a lower-dimensional subspace)")
    return X


class GMM:
    """Full-covariance Gaussian mixture with the number of components chosen by BIC.

    Parameters
    ----------
    k_range : iterable of int
        Candidate numbers of components; the one with the lowest BIC is kept.
    reg_covar, n_init, max_iter, tol, random_state :
        EM settings, scikit-learn GaussianMixture's (:func:`cuebench.models.mixtures.em.fit_mixture`).
    n_effective : float, optional
        Effective number of independent points for the BIC (default: the number of points, the
        paper's BIC). Points sampled along smooth demonstrations are strongly correlated, so the
        paper's BIC counts each demonstration as hundreds of independent observations and keeps
        adding components; with ``n_effective = m`` every point counts ``m / n`` (the log-likelihood
        is scaled by it) and the penalty is ``p ln m``:
        ``BIC = -2 (m / n) log L + p ln m``. EM itself is unchanged.

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, D)
    covariances_ : ndarray of shape (K, D, D)
    n_components_ : int
    n_samples_ : float
        Number of data points the model summarises (used by incremental updates).
    bic_ : dict {K: BIC}
    """

    def __init__(self, k_range=range(1, 11), reg_covar: float = 1e-6, n_init: int = 1,
                 max_iter: int = 500, tol: float = 1e-4, random_state: int = 0, n_effective: float | None = None):
        if n_effective is not None:
            if isinstance(n_effective, bool) or not isinstance(n_effective, (int, float, np.integer, np.floating)) \
                    or not (np.isfinite(n_effective) and n_effective >= 2):
                raise CuebenchError(f"n_effective: an effective number of points >= 2, got {n_effective!r}")
            n_effective = float(n_effective)
        self.n_effective = n_effective
        self.k_range = k_range
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    # -- fitting -------------------------------------------------------
    def _k_values(self, n_points: int) -> list[int]:
        ks = sorted({int(k) for k in self.k_range})
        if not ks:
            raise CuebenchError("k_range: empty range of component numbers")
        if ks[0] < 1:
            raise CuebenchError(f"k_range: component numbers must be >= 1, got {ks[0]}")
        if n_points < ks[-1]:
            raise CuebenchError(f"X: too few points ({n_points}) for {ks[-1]} components")
        return ks

    def _em(self, X, k: int, start=None, max_iter: int | None = None) -> MixtureFit:
        return fit_mixture(X, k, reg_covar=self.reg_covar, n_init=self.n_init,
                           max_iter=self.max_iter if max_iter is None else max_iter, tol=self.tol,
                           random_state=self.random_state, start=start)

    def fit(self, X) -> "GMM":
        """Fit every K in ``k_range`` by EM and keep the lowest-BIC model.

        EM starts from k-means with ``random_state``: with an integer seed the fit is a deterministic
        function of ``X`` and the settings (:meth:`settings_key`), which is what lets a caller memoize
        it (the teaching loop does, :mod:`cuebench.sim.loop.fit_memo`).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training data (checked by :func:`check_data`); at least ``max(k_range)`` rows.

        Returns
        -------
        self : GMM
            Fitted: ``weights_``, ``means_``, ``covariances_``, ``bic_`` set.
        """
        X = check_data(X)
        self._fit(X, self._k_values(X.shape[0]))
        return self

    def settings_key(self, X) -> tuple | None:
        """What a fit on ``X`` depends on (data hash and every setting), or None if not repeatable.

        None when ``random_state`` is not an integer seed (a Generator or None gives another fit each
        time). Two calls with equal keys give identical parameters.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        key : tuple or None
            ``(sha256 of X, X.shape, K values, reg_covar, n_init, max_iter, tol, random_state[, n_effective])``.
        """
        if not isinstance(self.random_state, (int, np.integer)) or isinstance(self.random_state, bool):
            return None
        X = check_data(X)
        return (hashlib.sha256(np.ascontiguousarray(X).tobytes()).hexdigest(), X.shape,
                tuple(self._k_values(X.shape[0])), float(self.reg_covar), int(self.n_init), int(self.max_iter),
                float(self.tol), int(self.random_state)) + (() if self.n_effective is None else (self.n_effective,))

    def set_fitted(self, weights, means, covariances, n_samples: float, bic: dict) -> "GMM":
        """Take the result of an earlier identical :meth:`fit` (copies), as a memo hit does.

        The parameters are taken as they are: :meth:`fit` already normalised the weights and
        symmetrised the covariances, and normalising again would move the weights by an ulp, so a
        hit would not reproduce the fit bit for bit (and outcomes downstream would differ in the
        last digits).

        Parameters
        ----------
        weights : array-like of shape (n_components,)
        means : array-like of shape (n_components, n_features)
        covariances : array-like of shape (n_components, n_features, n_features)
        n_samples : float
            Number of points the fit summarised.
        bic : dict of {int: float}
            BIC per K of the fit.

        Returns
        -------
        self : GMM
        """
        self.weights_ = np.array(weights, float)
        self.means_ = np.array(means, float)
        self.covariances_ = np.array(covariances, float)
        self.n_components_ = self.means_.shape[0]
        self.n_samples_ = float(n_samples)
        self.bic_ = {int(k): float(v) for k, v in dict(bic).items()}
        return self

    def _fit(self, X, ks):
        best, self.bic_ = None, {}
        # k-means (OpenMP) and EM (BLAS) on small matrices: one thread is far faster on 2 cores
        with threadpool_limits(limits=1):
            for k in ks:
                em = self._em(X, k)
                self.bic_[k] = self._bic(em, X)
                if best is None or self.bic_[k] < self.bic_[best[0]]:
                    best = (k, em)
        self._set(best[1].weights, best[1].means, best[1].covariances, X.shape[0])

    def _bic(self, em: MixtureFit, X) -> float:
        """The paper's BIC (scikit-learn's ``bic``), or with ``n_effective`` points (class docstring)."""
        k, d = em.means.shape
        n_params = (k - 1) + k * d + k * d * (d + 1) / 2
        if self.n_effective is None:
            return float(-2 * em.score * X.shape[0] + int(n_params) * np.log(X.shape[0]))
        m = min(self.n_effective, float(X.shape[0]))
        return float(-2.0 * m * em.score + n_params * np.log(m))

    def refit(self, X, max_iter: int | None = None) -> "GMM":
        """EM on ``X`` started from the current parameters (same K, no k-means).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Same number of columns as the fitted model.
        max_iter : int, optional
            EM iterations (default: the model's ``max_iter``).

        Returns
        -------
        gmm : GMM
            A new model with this model's settings and BIC curve; ``n_samples_`` is ``len(X)``.
        """
        self._check_fitted()
        X = check_data(X)
        if X.shape[1] != self.means_.shape[1]:
            raise CuebenchError(f"X: expected {self.means_.shape[1]} columns, got {X.shape[1]}")
        start = (self.weights_, self.means_, np.linalg.inv(self.covariances_))
        with threadpool_limits(limits=1):
            em = self._em(X, self.n_components_, start=start, max_iter=max_iter)
        out = self._clone_params()
        out._set(em.weights, em.means, em.covariances, X.shape[0])
        return out

    def _set(self, weights, means, covariances, n_samples):
        self.weights_ = np.asarray(weights, float) / np.sum(weights)
        self.means_ = np.asarray(means, float)
        cov = np.asarray(covariances, float)
        self.covariances_ = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        self.n_components_ = self.means_.shape[0]
        self.n_samples_ = float(n_samples)
        if not hasattr(self, "bic_"):
            self.bic_ = {}

    def _clone_params(self) -> "GMM":
        out = GMM(self.k_range, self.reg_covar, self.n_init, self.max_iter, self.tol, self.random_state,
                  n_effective=self.n_effective)  # same settings
        out.bic_ = dict(getattr(self, "bic_", {}))
        return out

    @classmethod
    def from_params(cls, weights, means, covariances, n_samples: float = 0.0, **kwargs) -> "GMM":
        """A GMM from given parameters.

        Parameters
        ----------
        weights : array-like of shape (n_components,)
            Normalised to sum 1.
        means : array-like of shape (n_components, n_features)
        covariances : array-like of shape (n_components, n_features, n_features)
            Symmetric positive definite.
        n_samples : float, default=0.0
            Number of points the model summarises (for incremental updates).
        **kwargs
            Constructor settings (``k_range``, ``reg_covar``, ...).

        Returns
        -------
        gmm : GMM
        """
        from .gmr import _check_mixture
        w, m, c = _check_mixture(weights, means, covariances)
        try:
            np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            raise CuebenchError("covariances: must be positive definite") from None
        out = cls(**kwargs)
        out._set(w, m, c, n_samples)
        return out

    # -- evaluation ----------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, "means_"):
            raise CuebenchError("GMM: not fitted yet; call fit() first")

    def score_samples(self, X) -> np.ndarray:
        """Log density of each point under the mixture (log-sum-exp over components).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        log_prob : ndarray of shape (n_samples,)
        """
        self._check_fitted()
        X = as_float_array(X, "X", shape=(None, self.means_.shape[1]))
        return logsumexp(self.log_joint(X), axis=1)

    def log_joint(self, X) -> np.ndarray:
        """Per point and component ``log pi_k + log N(x; mu_k, Sigma_k)``.

        Parameters
        ----------
        X : ndarray of shape (n_samples, n_features)
            Not checked (callers pass checked data).

        Returns
        -------
        log_joint : ndarray of shape (n_samples, n_components)
        """
        chol = np.linalg.cholesky(self.covariances_)
        diff = X[None, :, :] - self.means_[:, None, :]                         # (K, N, D)
        white = np.linalg.solve(chol[:, None], diff[..., None])[..., 0]       # batched L^-1 d
        maha = np.einsum("knd,knd->kn", white, white)
        logdet = 2 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)
        D = X.shape[1]
        with np.errstate(divide="ignore"):
            lw = np.log(self.weights_)
        return (lw[:, None] - 0.5 * (maha + logdet[:, None] + D * np.log(2 * np.pi))).T

    def responsibilities(self, X) -> np.ndarray:
        """Posterior probability of each component for each point, ``p(k | x)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        resp : ndarray of shape (n_samples, n_components)
            Rows sum to 1.
        """
        lj = self.log_joint(as_float_array(X, "X", shape=(None, self.means_.shape[1])))
        return np.exp(lj - logsumexp(lj, axis=1, keepdims=True))

    def score(self, X) -> float:
        """Mean log-likelihood per point (scikit-learn's ``score``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        score : float
        """
        return float(np.mean(self.score_samples(X)))

    def n_parameters(self) -> int:
        """Number of free parameters, ``K D (D + 1) / 2 + K D + K - 1``.

        Returns
        -------
        n : int
        """
        K, D = self.means_.shape
        return int(K * D * (D + 1) / 2 + K * D + K - 1)

    def bic(self, X) -> float:
        """The paper's BIC of this mixture on ``X``, ``-2 log L + p ln N`` (ignores ``n_effective``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        bic : float
        """
        X = as_float_array(X, "X", ndim=2)
        return float(-2 * self.score(X) * X.shape[0] + self.n_parameters() * np.log(X.shape[0]))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw points from the mixture, in random order.

        Parameters
        ----------
        n : int
            Number of points.
        rng : numpy.random.Generator

        Returns
        -------
        X : ndarray of shape (n, n_features)
        """
        self._check_fitted()
        counts = rng.multinomial(int(n), self.weights_)
        out = [rng.multivariate_normal(m, c, size=k) for m, c, k in zip(self.means_, self.covariances_, counts)]
        return np.concatenate(out)[rng.permutation(int(n))]

    def conditioner(self, in_dims, out_dims) -> Conditioner:
        """GMR on this mixture (Table I); see :func:`cuebench.models.mixtures.gmr.regress`.

        Parameters
        ----------
        in_dims, out_dims : sequence of int
            Input and output dimensions (disjoint).

        Returns
        -------
        conditioner : Conditioner
        """
        self._check_fitted()
        return Conditioner(self.weights_, self.means_, self.covariances_, in_dims, out_dims)

    def regress(self, x_in, in_dims, out_dims, covariance: str = "paper"):
        """GMR of the output dimensions given inputs (Table I).

        Parameters
        ----------
        x_in : array-like of shape (n_queries, len(in_dims))
        in_dims, out_dims : sequence of int
        covariance : {"paper", "total"}, default="paper"
            See :func:`cuebench.models.mixtures.gmr.regress`.

        Returns
        -------
        mean : ndarray of shape (n_queries, len(out_dims))
        cov : ndarray of shape (n_queries, len(out_dims), len(out_dims))
        """
        return self.conditioner(in_dims, out_dims).regress(x_in, covariance=covariance)

    # -- plain-data persistence ---------------------------------------------
    def to_dataset(self) -> xr.Dataset:
        """The fitted model as plain data.

        Returns
        -------
        ds : xarray.Dataset
            ``weights`` (component,), ``means`` (component, dim), ``covariances`` (component, dim, dim_),
            ``bic`` (k,); settings in ``attrs``, ``kind="cuebench.GMM"``.
        """
        self._check_fitted()
        ks = np.array(sorted(self.bic_), dtype=int)
        return xr.Dataset(
            {"weights": ("component", self.weights_), "means": (("component", "dim"), self.means_),
             "covariances": (("component", "dim", "dim_"), self.covariances_),
             "bic": ("k", np.array([self.bic_[k] for k in ks], float))},
            coords={"k": ks},
            attrs={"n_samples": self.n_samples_, "reg_covar": self.reg_covar, "random_state": self.random_state,
                   "k_range": np.array(sorted({int(k) for k in self.k_range}), dtype=int), "kind": "cuebench.GMM"})

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> "GMM":
        """A GMM from :meth:`to_dataset`'s data.

        Parameters
        ----------
        ds : xarray.Dataset

        Returns
        -------
        gmm : GMM

        Raises
        ------
        CuebenchError
            ``ds`` is not a cuebench GMM (``attrs["kind"]``).
        """
        if ds.attrs.get("kind") != "cuebench.GMM":
            raise CuebenchError("not a cuebench GMM file (attribute kind != 'cuebench.GMM')")
        out = cls.from_params(ds["weights"].values, ds["means"].values, ds["covariances"].values,
                              n_samples=float(ds.attrs.get("n_samples", 0.0)),
                              reg_covar=float(ds.attrs.get("reg_covar", 1e-6)),
                              random_state=int(ds.attrs.get("random_state", 0)),
                              k_range=[int(k) for k in np.atleast_1d(ds.attrs.get("k_range", range(1, 11)))])
        out.bic_ = {int(k): float(b) for k, b in zip(ds["k"].values, ds["bic"].values)}
        return out

    def save(self, path) -> Path:
        """Write the model to a NetCDF file, atomically.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        path : Path
        """
        return write_netcdf(self.to_dataset(), path)

    @classmethod
    def load(cls, path) -> "GMM":
        """Read a model written by :meth:`save`.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        gmm : GMM

        Raises
        ------
        CuebenchError
            Missing or unreadable file, or not a cuebench GMM.
        """
        path = Path(path)
        if not path.is_file():
            raise CuebenchError(f"{path}: no such file")
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                return cls.from_dataset(ds.load())
        except CuebenchError:
            raise
        except Exception as exc:
            raise CuebenchError(f"{path}: unreadable GMM file ({type(exc).__name__}: {exc})") from None
