"""Model (d): the GMR envelope's shape against the joint cue, learned across sessions.

A hierarchical linear model of ``log sd - median log sd`` of the envelope on Eq. 3's joint
spotlight over expert sessions; its posterior predictive ``E[exp(2 b_new cbar)]`` is the prior
variance factor on a new session's covariances, Eq. 3's ``1 - alpha cbar`` with the strength
learned instead of chosen.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.checks import as_float_array, check_probability, check_spd
from ..common.compute import sampler_cores
from ..common.errors import CuebenchError
from ..common.io import read_json_record, write_json, write_netcdf


def envelope_shape(cov, stride: int = 10) -> np.ndarray:
    """The envelope's shape: log envelope sd relative to the frame's median over time, thinned.

    ``sd = sqrt(tr Sigma / D)``; ``y = log sd - median_t log sd``, every ``stride``-th time step.

    Parameters
    ----------
    cov : array-like of shape (frame, time, D, D)
        GMR covariances (SPD).
    stride : int, default=10

    Returns
    -------
    y : ndarray of shape (frame, ceil(time / stride))
    """
    cov = check_spd(as_float_array(cov, "cov", ndim=4), "cov")
    logsd = 0.5 * np.log(np.trace(cov, axis1=2, axis2=3) / cov.shape[-1])
    y = logsd - np.median(logsd, axis=1, keepdims=True)
    return y[:, ::int(stride)]


@dataclass
class ShapeSession:
    """One calibration session: envelope shape and joint cue, both thinned alike.

    Parameters
    ----------
    y : ndarray of shape (frame, n_thinned)
        :func:`envelope_shape`.
    c : ndarray of shape (frame, n_thinned)
        Eq. 3's joint spotlight at the same steps, in [0, 1].
    """

    y: np.ndarray
    c: np.ndarray

    @classmethod
    def from_envelope(cls, cov, joint_cue, stride: int = 10) -> "ShapeSession":
        """A session from its GMR covariances and joint cue.

        Parameters
        ----------
        cov : array-like of shape (frame, time, D, D)
        joint_cue : array-like of shape (frame, time)
            Eq. 3's spotlight, in [0, 1].
        stride : int, default=10

        Returns
        -------
        session : ShapeSession
        """
        y = envelope_shape(cov, stride)
        c = check_probability(as_float_array(joint_cue, "joint_cue", ndim=2), "joint_cue")
        if c.shape != cov.shape[:2]:
            raise CuebenchError(f"joint_cue: expected (frame, time) = {cov.shape[:2]}, got {c.shape}")
        return cls(y, c[:, ::int(stride)])


@dataclass
class ShapePrior:
    """Posterior predictive of the cue coefficient for a new session (plain data, JSON).

    Parameters
    ----------
    b_draws : ndarray of shape (n_draws,)
        Draws of ``b_new ~ N(mu_b, tau_b)`` over the posterior.
    summary : dict
        Posterior summaries and diagnostics.
    """

    b_draws: np.ndarray
    summary: dict = field(default_factory=dict)

    def factor(self, joint_cue) -> np.ndarray:
        """Variance factor ``E[exp(2 b cbar)]`` at each point of a new session's joint cue.

        Parameters
        ----------
        joint_cue : array-like of shape (frame, time)
            In [0, 1] (any shape works; the factor takes it).

        Returns
        -------
        factor : ndarray of the shape of ``joint_cue``
        """
        c = check_probability(as_float_array(joint_cue, "joint_cue"), "joint_cue")
        return np.mean(np.exp(2.0 * self.b_draws.reshape((-1,) + (1,) * c.ndim) * c[None]), axis=0)

    def point_factor(self, joint_cue) -> np.ndarray:
        """Variance factor ``exp(2 E[b] cbar)``: the same relation at the posterior mean, no uncertainty in b.

        Parameters
        ----------
        joint_cue : array-like of shape (frame, time)

        Returns
        -------
        factor : ndarray of the shape of ``joint_cue``
        """
        c = check_probability(as_float_array(joint_cue, "joint_cue"), "joint_cue")
        return np.exp(2.0 * float(np.mean(self.b_draws)) * c)

    def save(self, path) -> Path:
        """Write the prior as JSON (``kind="cuebench.ShapePrior"``), atomically.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        path : Path
        """
        return write_json({"kind": "cuebench.ShapePrior", "b_draws": self.b_draws.tolist(),
                           "summary": self.summary}, path)

    @classmethod
    def load(cls, path) -> "ShapePrior":
        """Read a prior written by :meth:`save`.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        prior : ShapePrior

        Raises
        ------
        CuebenchError
            Missing, unreadable, or not a shape prior.
        """
        return read_json_record(path, "cuebench.ShapePrior", "shape prior", lambda d: cls(np.asarray(d["b_draws"], float), dict(d.get("summary", {}))))


def build_model(sessions):
    """The PyMC model (d) over calibration sessions.

    ``y_sjt ~ N(a_s + b_s c_sjt, sigma)``, ``a_s ~ N(mu_a, tau_a)``, ``b_s ~ N(mu_b, tau_b)``
    (non-centred), ``mu_a ~ N(0, 1)``, ``tau_a ~ HalfNormal(0.5)``, ``mu_b ~ N(0, 2)``,
    ``tau_b ~ HalfNormal(0.5)``, ``sigma ~ HalfNormal(1)``.

    Parameters
    ----------
    sessions : sequence of ShapeSession

    Returns
    -------
    model : pymc.Model
    """
    import pymc as pm

    y = np.concatenate([s.y.ravel() for s in sessions])
    c = np.concatenate([s.c.ravel() for s in sessions])
    idx = np.concatenate([np.full(s.y.size, i) for i, s in enumerate(sessions)])
    with pm.Model(coords={"session": np.arange(len(sessions))}) as model:
        mu_a = pm.Normal("mu_a", 0.0, 1.0)
        tau_a = pm.HalfNormal("tau_a", 0.5)
        mu_b = pm.Normal("mu_b", 0.0, 2.0)
        tau_b = pm.HalfNormal("tau_b", 0.5)
        # non-centred: few sessions put the posterior near tau -> 0
        a = pm.Deterministic("a", mu_a + tau_a * pm.Normal("a_raw", 0.0, 1.0, dims="session"), dims="session")
        b = pm.Deterministic("b", mu_b + tau_b * pm.Normal("b_raw", 0.0, 1.0, dims="session"), dims="session")
        sigma = pm.HalfNormal("sigma", 1.0)
        pm.Normal("y", a[idx] + b[idx] * c, sigma, observed=y)
    return model


def calibrate_shape(sessions, draws: int = 1000, tune: int = 1000, chains: int = 2, seed: int = 0,
                    target_accept: float = 0.99, cores: int | None = None):
    """Fit model (d) by NUTS (PyMC) over calibration sessions.

    Parameters
    ----------
    sessions : sequence of ShapeSession
        At least 1, each with a joint cue that varies (range >= 0.05). With one session the spread of
        ``b`` across sessions (``tau_b``) is its prior's, so ``b_new`` carries that uncertainty.
    draws, tune, chains : int, default=1000, 1000, 2
    seed : int, default=0
    target_accept : float, default=0.99
    cores : int, optional
        Chains sampled at once (default one per core); the draws do not depend on it.

    Returns
    -------
    prior : ShapePrior
    idata : arviz.InferenceData
        With posterior predictive draws.
    diagnostics : dict
        :func:`cuebench.models.bayesian.bayes.diagnostics` over the free parameters.
    """
    import pymc as pm

    from .bayes import diagnostics

    sessions = list(sessions)
    if not sessions:
        raise CuebenchError("sessions: shape calibration needs at least 1 session, got none")
    for i, s in enumerate(sessions):
        if not isinstance(s, ShapeSession):
            raise CuebenchError(f"sessions[{i}]: expected a ShapeSession")
        if s.y.shape != s.c.shape:
            raise CuebenchError(f"sessions[{i}]: y {s.y.shape} and c {s.c.shape} differ")
        if np.ptp(s.c) < 0.05:
            raise CuebenchError(f"sessions[{i}]: the joint cue hardly varies (range {np.ptp(s.c):.3f}); "
                                "nothing to learn its effect from")
    t0 = _time.perf_counter()
    model = build_model(sessions)
    with model:
        idata = pm.sample(draws=draws, tune=tune, chains=chains, cores=sampler_cores(chains, cores),
                          random_seed=seed, target_accept=target_accept, progressbar=False, nuts_sampler="pymc",
                          compute_convergence_checks=False)
        pm.sample_posterior_predictive(idata, extend_inferencedata=True, random_seed=seed, progressbar=False)
    diag = diagnostics(idata, var_names=["mu_a", "tau_a", "mu_b", "tau_b", "a_raw", "b_raw", "sigma"])
    post = idata.posterior
    rng = np.random.default_rng(seed)
    mu_b, tau_b = post["mu_b"].values.ravel(), post["tau_b"].values.ravel()
    b_new = rng.normal(mu_b, tau_b)
    summary = {"mu_b_mean": float(mu_b.mean()), "mu_b_sd": float(mu_b.std(ddof=1)),
               "tau_b_mean": float(tau_b.mean()), "b_new_mean": float(b_new.mean()),
               "b_new_sd": float(b_new.std(ddof=1)), "b_session_mean": post["b"].mean(("chain", "draw")).values.tolist(),
               "sigma_mean": float(post["sigma"].mean()), "n_sessions": len(sessions),
               "diagnostics": diag, "seconds": _time.perf_counter() - t0}
    return ShapePrior(b_new, summary), idata, diag


def save_calibration(prior: ShapePrior, idata, prior_path, idata_path=None):
    """Write a shape calibration: the prior as JSON and, optionally, its InferenceData as NetCDF.

    Parameters
    ----------
    prior : ShapePrior
    idata : arviz.InferenceData
    prior_path : str or Path
    idata_path : str or Path, optional

    Returns
    -------
    paths : dict
        ``{"prior": Path[, "idata": Path]}``.
    """
    out = {"prior": prior.save(prior_path)}
    if idata_path is not None:
        out["idata"] = write_netcdf(idata, idata_path)
    return out
