"""Model (t): how far to trust one session's cues, learned from its own demonstrations.

Model (d) (:mod:`cuebench.models.bayesian.bayes_shape`) applies the relation learned across expert sessions to
any session's joint cue, right or wrong. Here the session's own envelope says whether its cues agree
with it: its shape standardized, ``y'_jt = (y_jt - mean y) / sd y``, follows the cue,
``y'_jt ~ N(a + beta c_jt, sigma)``, with ``beta`` from a two-component population, reliable cues
(``beta ~ N(mu_1, tau_1)``, tightening where they point) or not (``N(mu_0, tau_0)``, ``mu_0 > mu_1``),
in proportion ``pi`` (:func:`calibrate_trust`, on teachers with right and faulty cues). The trust ``w``
is the posterior probability of the reliable component; the variance factor is the predictive
``w F_d(cbar) + (1 - w)``, ``F_d`` model (d)'s factor: ``w = 1`` is (d), ``w = 0`` no cue.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bayes_shape import ShapePrior, ShapeSession
from ..common.checks import as_float_array, check_probability
from ..common.compute import sampler_cores
from ..common.errors import CuebenchError
from ..common.io import read_json_record, write_json

#: NUTS settings (draws, tune, target_accept) tried in turn; a fit failing all of them is refused.
TRUST_ATTEMPTS = ((1000, 1000, 0.95), (2000, 2000, 0.995))


def standardized_shape(session: ShapeSession) -> np.ndarray:
    """The session's envelope shape in units of its own spread, ``(y - mean y) / sd y``, (frame, n_thinned).

    Near-copies give a flat envelope and a strongly varying one a steep shape; standardized, both ask
    only whether the shape falls where the cue rises, not how far.

    Parameters
    ----------
    session : ShapeSession

    Returns
    -------
    y_std : ndarray of the shape of ``session.y``
    """
    session = _check_session(session)
    sd = float(session.y.std())
    if not sd > 0:
        raise CuebenchError("session: the envelope shape is constant; nothing says whether the cues agree with it")
    return (session.y - session.y.mean()) / sd


def trust_factor(joint_cue, w, shape_prior) -> np.ndarray:
    """Variance factor ``w F_d(cbar) + (1 - w)``, ``F_d`` model (d)'s ``E[exp(2 b cbar)]``.

    Parameters
    ----------
    joint_cue : array-like of any shape
        Eq. 3's joint spotlight, in [0, 1] (e.g. (frame, time)).
    w : float
        Trust in the cues, in [0, 1].
    shape_prior : ShapePrior
        Model (d)'s relation (:meth:`cuebench.models.bayesian.bayes_shape.ShapePrior.factor`).

    Returns
    -------
    factor : ndarray of the shape of ``joint_cue``
    """
    w = float(check_probability(as_float_array(w, "w", ndim=0), "w"))
    if not isinstance(shape_prior, ShapePrior):
        raise CuebenchError("shape_prior: expected a ShapePrior (model (d)'s relation)")
    return w * shape_prior.factor(joint_cue) + (1.0 - w)


@dataclass
class TrustPrior:
    """The population's slopes of standardized shape on cue, reliable and not (plain data, JSON).

    Parameters
    ----------
    pi : float
        Share of sessions with reliable cues, in (0, 1).
    mu : tuple of 2 floats
        Mean slope of the reliable and the unreliable component, ``mu[0] < mu[1]``.
    tau : tuple of 2 floats
        Their spreads across sessions, > 0.
    summary : dict
        Where it comes from: population summaries and the calibration's diagnostics.
    """

    pi: float
    mu: tuple
    tau: tuple
    summary: dict = field(default_factory=dict)

    def __post_init__(self):
        try:
            self.mu = tuple(float(v) for v in self.mu)
            self.tau = tuple(float(v) for v in self.tau)
            self.pi = float(self.pi)
        except (TypeError, ValueError):
            raise CuebenchError(f"TrustPrior: pi a number, mu and tau two numbers each, got {self.pi}, {self.mu}, "
                                f"{self.tau}") from None
        vals = (self.pi, *self.mu, *self.tau)
        if (len(self.mu) != 2 or len(self.tau) != 2 or not all(np.isfinite(v) for v in vals)
                or not 0 < self.pi < 1 or min(self.tau) <= 0 or not self.mu[0] < self.mu[1]):
            raise CuebenchError(f"TrustPrior: need 0 < pi < 1, mu[0] < mu[1], tau > 0, all finite; got pi {self.pi}, "
                                f"mu {self.mu}, tau {self.tau}")

    def responsibility(self, beta) -> np.ndarray:
        """``P(reliable | beta)`` under the population's two components.

        Parameters
        ----------
        beta : array-like
            Slopes.

        Returns
        -------
        r : ndarray of the shape of ``beta``, in [0, 1]
        """
        from scipy import stats

        b = np.asarray(beta, float)
        l1 = np.log(self.pi) + stats.norm.logpdf(b, self.mu[0], self.tau[0])
        l0 = np.log1p(-self.pi) + stats.norm.logpdf(b, self.mu[1], self.tau[1])
        return np.exp(l1 - np.logaddexp(l1, l0))

    def save(self, path) -> Path:
        """Write the prior as JSON (``kind="cuebench.TrustPrior"``), atomically.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        path : Path
        """
        return write_json({"kind": "cuebench.TrustPrior", "pi": self.pi, "mu": list(self.mu), "tau": list(self.tau),
                           "summary": self.summary}, path)

    @classmethod
    def load(cls, path) -> "TrustPrior":
        """Read a prior written by :meth:`save`.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        prior : TrustPrior

        Raises
        ------
        CuebenchError
            Missing, unreadable, or not a trust prior.
        """
        return read_json_record(path, "cuebench.TrustPrior", "trust prior", lambda d: cls(d["pi"], d["mu"], d["tau"], dict(d.get("summary", {}))))


def _check_session(session, name="session") -> ShapeSession:
    if not isinstance(session, ShapeSession):
        raise CuebenchError(f"{name}: expected a ShapeSession (cuebench.models.bayesian.bayes_shape.ShapeSession)")
    if session.y.shape != session.c.shape or session.y.size < 4:
        raise CuebenchError(f"{name}: y {session.y.shape} and c {session.c.shape} must agree, at least 4 points")
    if not (np.all(np.isfinite(session.y)) and np.all(np.isfinite(session.c))):
        raise CuebenchError(f"{name}: y and c must be finite")
    check_probability(session.c, f"{name}.c")
    return session


def build_model(session: ShapeSession, prior: TrustPrior):
    """The PyMC model (t) of one session.

    ``y'_jt ~ N(a + beta c_jt, sigma)`` (:func:`standardized_shape`), ``beta ~ pi N(mu_1, tau_1) +
    (1 - pi) N(mu_0, tau_0)`` (the population's components, the session's component summed out),
    ``a ~ N(0, 1)``, ``sigma ~ HalfNormal(1)``.

    Parameters
    ----------
    session : ShapeSession
        The session's envelope shape ``y`` and joint cue ``c`` (frame, n_thinned).
    prior : TrustPrior

    Returns
    -------
    model : pymc.Model
    """
    import pymc as pm

    y = standardized_shape(session)
    with pm.Model() as model:
        a = pm.Normal("a", 0.0, 1.0)
        beta = pm.NormalMixture("beta", w=np.array([prior.pi, 1.0 - prior.pi]), mu=np.array(prior.mu),
                                sigma=np.array(prior.tau), initval=float(np.mean(prior.mu)))
        sigma = pm.HalfNormal("sigma", 1.0)
        pm.Normal("y", a + beta * session.c.ravel(), sigma, observed=y.ravel())
    return model


@dataclass
class TrustFit:
    """A session's posterior: its slope ``beta`` and, per draw, the probability that its cues are reliable.

    Parameters
    ----------
    beta_draws : ndarray of shape (n_draws,)
    r_draws : ndarray of shape (n_draws,)
        ``P(reliable | beta)`` per draw; the trust ``w`` is their mean.
    diagnostics : dict
        :func:`cuebench.models.bayesian.bayes.diagnostics` of the accepted fit, with the attempts made.
    """

    beta_draws: np.ndarray
    r_draws: np.ndarray
    diagnostics: dict

    @property
    def w(self) -> float:
        """The trust: posterior probability that the session's cues are reliable."""
        return float(np.mean(self.r_draws))

    def factor(self, joint_cue, shape_prior) -> np.ndarray:
        """The predictive variance factor ``w F_d(cbar) + (1 - w)`` (:func:`trust_factor`).

        Parameters
        ----------
        joint_cue : array-like of shape (frame, time)
        shape_prior : ShapePrior

        Returns
        -------
        factor : ndarray of the shape of ``joint_cue``
        """
        return trust_factor(joint_cue, self.w, shape_prior)

    def summary(self) -> dict:
        """Trust ``w``, the 3-97% interval of ``P(reliable | beta)``, the slope's mean, and the diagnostics.

        Returns
        -------
        summary : dict
        """
        lo, hi = np.quantile(self.r_draws, [0.03, 0.97])
        return {"w_mean": self.w, "w_3_97": [float(lo), float(hi)], "slope_mean": float(self.beta_draws.mean()),
                "diagnostics": self.diagnostics}


def _nuts(model, draws, tune, chains, cores, seed, target_accept):
    import pymc as pm

    with model:
        return pm.sample(draws=draws, tune=tune, chains=chains, cores=sampler_cores(chains, cores),
                         random_seed=seed, target_accept=target_accept, progressbar=False,
                         nuts_sampler="pymc", compute_convergence_checks=False)


def _gated_sample(model, var_names, chains, cores, seed, attempts):
    """NUTS with each of ``attempts`` until R-hat <= 1.01, bulk ESS >= 400 and no divergence; else refuse."""
    from .bayes import diagnostics

    tried = []
    for draws, tune, acc in attempts:
        idata = _nuts(model, int(draws), int(tune), chains, cores, seed, float(acc))
        diag = diagnostics(idata, var_names=var_names)
        tried.append({"draws": int(draws), "tune": int(tune), "target_accept": float(acc), **diag})
        if diag["ok"]:
            return idata, {**diag, "attempts": tried}
    raise CuebenchError(f"trust model: NUTS did not converge (R-hat {diag['rhat_max']:.3f}, bulk ESS "
                        f"{diag['ess_bulk_min']:.0f}, {diag['divergences']} divergences) after {len(tried)} "
                        "attempts; refusing to use the fit")


def fit_trust(session: ShapeSession, prior: TrustPrior, chains: int = 2, seed: int = 0, cores: int | None = None,
              attempts=TRUST_ATTEMPTS) -> TrustFit:
    """Fit model (t) to one session by NUTS (PyMC); a fit that fails its checks is refused.

    Parameters
    ----------
    session : ShapeSession
    prior : TrustPrior
    chains : int, default=2
    seed : int, default=0
    cores : int, optional
        Chains sampled at once; the draws do not depend on it.
    attempts : sequence of (draws, tune, target_accept), default=TRUST_ATTEMPTS

    Returns
    -------
    fit : TrustFit

    Raises
    ------
    CuebenchError
        Bad inputs, or no attempt passed R-hat <= 1.01, bulk ESS >= 400 and no divergence.
    """
    if not isinstance(prior, TrustPrior):
        raise CuebenchError("prior: expected a TrustPrior")
    model = build_model(session, prior)
    idata, diag = _gated_sample(model, ["a", "beta", "sigma"], int(chains), cores, int(seed), attempts)
    beta = idata.posterior["beta"].values.ravel()
    return TrustFit(beta, prior.responsibility(beta), diag)


def session_slope(session: ShapeSession) -> tuple[float, float]:
    """Least-squares slope of the standardized shape on the cue, with its standard error.

    ``y'_jt = a + beta c_jt + e`` with Gaussian ``e`` of unknown variance: under flat priors on
    ``a``, ``beta`` and ``log sigma`` the posterior of ``beta`` is centred here with this scale.

    Parameters
    ----------
    session : ShapeSession

    Returns
    -------
    beta_hat, se : float, float
    """
    y = standardized_shape(session).ravel()
    X = np.column_stack([np.ones(y.size), session.c.ravel()])
    if y.size < 4 or np.ptp(X[:, 1]) < 1e-6:
        raise CuebenchError("session: the joint cue hardly varies; its slope is not identified")
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    s2 = float(resid @ resid) / (y.size - 2)
    return float(coef[1]), float(np.sqrt(s2 * np.linalg.inv(X.T @ X)[1, 1]))


def posterior_trust(session: ShapeSession, prior: TrustPrior) -> dict:
    """The session's trust in closed form: the Normal-mixture prior updated by its slope estimate.

    With the slope's likelihood ``N(beta_hat; beta, se^2)`` (:func:`session_slope`), the posterior of
    ``beta`` is a mixture of two Normals and ``w = P(reliable | data)`` is
    ``pi N(beta_hat; mu_1, tau_1^2 + se^2)`` over the sum of both components' such terms: exact, so
    no sampler (and no sampler diagnostics) stands between the data and ``w``. :func:`fit_trust`
    samples the full model (``a``, ``sigma`` free) by NUTS; the two agree (tested).

    Parameters
    ----------
    session : ShapeSession
    prior : TrustPrior

    Returns
    -------
    dict
        ``w_mean`` (the trust), ``beta_hat``, ``se``, ``slope_mean`` (posterior mean of ``beta``).
    """
    if not isinstance(prior, TrustPrior):
        raise CuebenchError("prior: expected a TrustPrior")
    est = np.array([session_slope(session)])
    w = float(_responsibility_hat(prior, est)[0])
    b, se = est[0]
    post_mean = [(m * se ** 2 + b * t ** 2) / (t ** 2 + se ** 2) for m, t in zip(prior.mu, prior.tau)]
    return {"w_mean": w, "beta_hat": float(b), "se": float(se),
            "slope_mean": float(w * post_mean[0] + (1 - w) * post_mean[1])}


def build_population_model(sessions):
    """The PyMC model of the slopes across a population of sessions with reliable and faulty cues.

    Each session's slope enters by its least-squares estimate and standard error
    (:func:`session_slope`; the two-stage form of a hierarchical regression, its per-session
    parameters integrated out): ``beta_hat_s ~ pi N(mu_1, sqrt(tau_1^2 + se_s^2)) + (1 - pi)
    N(mu_0, sqrt(tau_0^2 + se_s^2))``, ``mu_0 = mu_1 + delta`` (ordered: the reliable component
    tightens more); ``pi ~ Beta(1, 1)``, ``mu_1 ~ N(-2, 2)``, ``delta ~ HalfNormal(4)``,
    ``tau_k ~ HalfNormal(1)``.

    Parameters
    ----------
    sessions : sequence of ShapeSession

    Returns
    -------
    model : pymc.Model
    """
    import pymc as pm
    import pytensor.tensor as pt

    est = np.array([session_slope(s) for s in sessions])                          # (session, 2)
    with pm.Model(coords={"session": np.arange(len(est)), "component": ["reliable", "unreliable"]}) as model:
        pi = pm.Beta("pi", 1.0, 1.0)
        mu_1 = pm.Normal("mu_1", -2.0, 2.0)
        delta = pm.HalfNormal("delta", 4.0)
        tau = pm.HalfNormal("tau", 1.0, dims="component")
        mu = pm.Deterministic("mu", pt.stack([mu_1, mu_1 + delta]), dims="component")
        sd = pt.sqrt(tau[None, :] ** 2 + est[:, 1:2] ** 2)                          # (session, component)
        pm.NormalMixture("beta_hat", w=pt.stack([pi, 1.0 - pi]), mu=mu[None, :], sigma=sd, observed=est[:, 0],
                         dims="session")
    return model


def calibrate_trust(sessions, chains: int = 2, seed: int = 0, cores: int | None = None, attempts=TRUST_ATTEMPTS,
                    labels=None) -> TrustPrior:
    """Learn the population's two slope components; their posterior means are a new session's prior.

    Parameters
    ----------
    sessions : sequence of ShapeSession
        At least 4 sessions of a population of teachers that includes unreliable ones.
    chains, seed, cores, attempts
        As for :func:`fit_trust`.
    labels : sequence of str, optional
        A name per session, recorded in the summary.

    Returns
    -------
    prior : TrustPrior
        ``pi``, ``mu``, ``tau`` at their posterior means; the summary holds each session's slope
        estimate, its probability of the reliable component at those values, and the diagnostics.
    """
    sessions = [_check_session(s, f"sessions[{i}]") for i, s in enumerate(sessions)]
    if len(sessions) < 4:
        raise CuebenchError(f"sessions: the trust calibration needs at least 4 sessions, got {len(sessions)}")
    t0 = _time.perf_counter()
    model = build_population_model(sessions)
    idata, diag = _gated_sample(model, ["pi", "mu_1", "delta", "tau"], int(chains), cores, int(seed), attempts)
    post = idata.posterior
    pi, mu, tau = float(post["pi"].mean()), post["mu"].mean(("chain", "draw")).values, post["tau"].mean(("chain", "draw")).values
    prior = TrustPrior(pi, tuple(mu), tuple(tau))
    est = np.array([session_slope(s) for s in sessions])
    prior.summary = {"pi_sd": float(post["pi"].std()), "mu_sd": post["mu"].std(("chain", "draw")).values.tolist(),
                     "tau_sd": post["tau"].std(("chain", "draw")).values.tolist(),
                     "beta_session_hat": est[:, 0].tolist(), "beta_session_se": est[:, 1].tolist(),
                     "w_session_mean": _responsibility_hat(prior, est).tolist(),
                     "labels": None if labels is None else [str(s) for s in labels], "n_sessions": len(sessions),
                     "diagnostics": diag, "seconds": _time.perf_counter() - t0}
    return prior


def _responsibility_hat(prior: TrustPrior, est) -> np.ndarray:
    """Each calibration session's probability of the reliable component, its slope's error included."""
    from scipy import stats

    b, se = est[:, 0], est[:, 1]
    l1 = np.log(prior.pi) + stats.norm.logpdf(b, prior.mu[0], np.hypot(prior.tau[0], se))
    l0 = np.log1p(-prior.pi) + stats.norm.logpdf(b, prior.mu[1], np.hypot(prior.tau[1], se))
    return np.exp(l1 - np.logaddexp(l1, l0))
