"""Bayesian analysis of paired success outcomes: which condition succeeds more often in a new session.

A hierarchical logistic regression on episodes ``y[c, s, j]`` (condition, teacher session, test
situation), ``logit P(y = 1) = beta_c + u_s + v_sj`` with non-centred session and situation
effects, sampled in identified coordinates (:func:`split_levels`); population success per
condition by a Bayesian bootstrap over sessions (Rubin, Ann. Statist. 9(1), 1981), contrasts with
94% HDIs, and the exact sign test over sessions beside it (:func:`sign_test`).
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy.special import expit

from ..common import compat
from ..common.compute import sampler_cores
from ..common.errors import CuebenchError

R_HAT_MAX = 1.01
ESS_BULK_MIN = 400
HDI_PROB = 0.94
BETA_SD = 1.5
SIGMA_SD = 1.5   # HalfNormal scale of sigma_session and sigma_situation
FREE = ("gamma", "sigma_session", "sigma_situation", "w_session", "z_situation")
_GH_X, _GH_W = np.polynomial.hermite.hermgauss(40)


def check_outcomes(y, conditions=None) -> np.ndarray:
    """Validate paired 0/1 outcomes.

    Parameters
    ----------
    y : array-like of shape (condition, session, situation)
        0/1; at least 2 conditions, 2 sessions and 1 situation.
    conditions : sequence of str, optional
        Distinct names, one per condition.

    Returns
    -------
    y : ndarray of shape (condition, session, situation), int8

    Raises
    ------
    CuebenchError
        Wrong shape, values other than 0/1, or bad condition names.
    """
    try:
        a = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise CuebenchError("outcomes: expected a numeric array of 0/1") from None
    if a.ndim != 3:
        raise CuebenchError(f"outcomes: expected shape (condition, session, situation), got {a.shape}")
    if a.shape[0] < 2 or a.shape[1] < 2 or a.shape[2] < 1:
        raise CuebenchError(f"outcomes: need >= 2 conditions, >= 2 sessions, >= 1 situation, got {a.shape}")
    if not np.all(np.isin(a, (0.0, 1.0))):
        raise CuebenchError("outcomes: every episode must be 0 (failure) or 1 (success); found other values or NaN")
    if conditions is not None:
        names = [str(c) for c in conditions]
        if len(names) != a.shape[0] or len(set(names)) != len(names):
            raise CuebenchError(f"conditions: expected {a.shape[0]} distinct names, got {names}")
    return a.astype(np.int8)


def sign_test(y_a, y_b) -> dict:
    """Exact two-sided sign test over sessions of paired outcomes.

    A session counts for ``a`` when ``a`` succeeded in more of its situations than ``b``; ties are
    dropped; ``scipy.stats.binomtest(k, n, 0.5)``.

    Parameters
    ----------
    y_a, y_b : array-like of shape (session, situation)
        0/1 outcomes of two conditions.

    Returns
    -------
    dict
        ``sessions_a_better``, ``sessions_b_better``, ``exact_p``, ``exact_test``.
    """
    from scipy.stats import binomtest

    ra, rb = np.asarray(y_a, float).mean(axis=1), np.asarray(y_b, float).mean(axis=1)
    k, m = int(np.sum(ra > rb)), int(np.sum(rb > ra))
    p = 1.0 if k + m == 0 else float(binomtest(k, k + m, 0.5, alternative="two-sided").pvalue)
    return {"sessions_a_better": k, "sessions_b_better": m, "exact_p": p, "exact_test": "sign test over sessions"}


def build_model(y):
    """The PyMC model of the paired outcomes, in the identified coordinates the sampler runs in.

    As written, ``logit P(y[c, s, j] = 1) = beta_c + u_s + v_sj`` with ``beta_c ~ N(0, 1.5)``,
    ``u_s = sigma_session z_s``, ``v_sj = sigma_situation z_sj`` (``z ~ N(0, 1)``) and
    ``sigma ~ HalfNormal(1.5)``. Sampled as ``logit p = gamma_c + sigma_session w_s + v_sj`` with
    ``w`` zero-sum normal and ``gamma_c = beta_c + ubar`` (``ubar`` the mean session effect), whose
    prior is ``MvNormal(0, 1.5^2 I + (sigma_session^2 / S) J)`` (:func:`level_prior_logp`); the
    likelihood only sees ``beta_c + u_s``, and these coordinates remove that ridge.
    :func:`with_direct_effects` recovers ``beta`` and ``u``.

    Parameters
    ----------
    y : ndarray of shape (condition, session, situation)
        0/1 outcomes (:func:`check_outcomes`).

    Returns
    -------
    model : pymc.Model
    """
    import pymc as pm

    C, S, M = y.shape
    dims = ("condition", "session", "situation")
    coords = {"condition": np.arange(C), "session": np.arange(S), "situation": np.arange(M)}
    with pm.Model(coords=coords) as model:
        sigma_s = pm.HalfNormal("sigma_session", SIGMA_SD)
        sigma_j = pm.HalfNormal("sigma_situation", SIGMA_SD)
        # gamma ~ MvNormal(0, BETA_SD^2 I + sigma_s^2/S J), its log density in closed form: no Cholesky
        # factor and triangular solves for numba to compile in every fit.
        gamma = pm.Flat("gamma", dims="condition")
        pm.Potential("gamma_prior", level_prior_logp(gamma, sigma_s ** 2 / S))
        w_s = pm.ZeroSumNormal("w_session", sigma=1.0, dims="session")
        z_j = pm.Normal("z_situation", 0.0, 1.0, dims=("session", "situation"))
        # Broadcast over (condition, session, situation) rather than gather by index: the gradient is then
        # sums, not scatter-adds, and the log-likelihood below skips Bernoulli's probability round trip
        # and checks (a large share of the sampler's time; same log density, tested).
        eta = gamma[:, None, None] + (sigma_s * w_s)[None, :, None] + (sigma_j * z_j)[None, :, :]
        outcomes = pm.Data("y_obs", y, dims=dims)   # data, so a compiled sampler takes other outcomes
        pm.CustomDist("y", eta, logp=bernoulli_logit_logp, observed=outcomes, dims=dims)
    return model


def _sample_nutpie(y, draws: int, tune: int, chains: int, seed: int, target_accept: float, cores=None):
    """nutpie on the model's log density compiled once for every shape (:mod:`cuebench.models.kernels.success_kernel`)."""
    import nutpie

    from ..kernels.success_kernel import nutpie_model

    return nutpie.sample(nutpie_model(y, BETA_SD, SIGMA_SD), draws=draws, tune=tune, chains=chains, seed=seed,
                         target_accept=target_accept, cores=sampler_cores(chains, cores), progress_bar=False)


def level_prior_logp(gamma, a):
    """``log MvNormal(gamma; 0, b I + a J)`` with ``b = BETA_SD^2``, ``J`` all ones: the prior of the levels.

    ``(b I + a J)^-1 = (I - a J / (b + a C)) / b`` and ``det = b^(C-1) (b + a C)`` (matrix determinant lemma).

    Parameters
    ----------
    gamma : pytensor vector of shape (C,)
    a : pytensor scalar
        ``sigma_session^2 / S``.

    Returns
    -------
    logp : pytensor scalar
    """
    import pytensor.tensor as pt

    b, C = BETA_SD ** 2, gamma.shape[0]
    quad = (pt.sum(gamma ** 2) - a / (b + a * C) * pt.sum(gamma) ** 2) / b
    return -0.5 * (quad + (C - 1) * np.log(b) + pt.log(b + a * C) + C * np.log(2 * np.pi))


def bernoulli_logit_logp(value, eta):
    """``log P(value | logit eta)`` of a 0/1 outcome: ``value * eta - log(1 + exp(eta))``.

    Parameters
    ----------
    value : pytensor tensor
        0/1 outcomes.
    eta : pytensor tensor
        Logits, broadcast against ``value``.

    Returns
    -------
    logp : pytensor tensor
        Elementwise.
    """
    import pytensor.tensor as pt

    return value * eta - pt.softplus(eta)


def ubar_conditional(gamma, sigma_session, n_sessions: int):
    """Conditional prior of the session effects' mean ``ubar`` given the sampled levels.

    The data do not inform ``ubar`` given ``gamma`` and ``sigma_session``:
    ``ubar | gamma ~ N(a sum(gamma) / (b + a C), a b / (b + a C))`` with ``a = sigma_session^2 / S``
    and ``b = BETA_SD^2``.

    Parameters
    ----------
    gamma : array-like of shape (n_draws, C)
    sigma_session : array-like of shape (n_draws,)
    n_sessions : int
        S, >= 1.

    Returns
    -------
    mean : ndarray of shape (n_draws,)
    sd : ndarray of shape (n_draws,)
    """
    gamma, sigma = np.asarray(gamma, float), np.asarray(sigma_session, float)
    if gamma.ndim != 2 or sigma.shape != gamma.shape[:1]:
        raise CuebenchError(f"ubar_conditional: need gamma (draw, condition) and sigma_session (draw,), got "
                            f"shapes {gamma.shape} and {sigma.shape}")
    if isinstance(n_sessions, bool) or not isinstance(n_sessions, (int, np.integer)) or n_sessions < 1:
        raise CuebenchError(f"n_sessions: a whole number >= 1, got {n_sessions!r}")
    a = sigma ** 2 / int(n_sessions)
    b, C = BETA_SD ** 2, gamma.shape[1]
    return a * gamma.sum(axis=1) / (b + a * C), np.sqrt(a * b / (b + a * C))


def split_levels(gamma, sigma_session, n_sessions: int, seed: int = 0):
    """Condition effects and the session effects' mean per draw: ``ubar`` drawn from
    :func:`ubar_conditional`, ``beta = gamma - ubar``.

    Parameters
    ----------
    gamma : array-like of shape (n_draws, C)
    sigma_session : array-like of shape (n_draws,)
    n_sessions : int
    seed : int, default=0

    Returns
    -------
    beta : ndarray of shape (n_draws, C)
    ubar : ndarray of shape (n_draws,)
    """
    mean, sd = ubar_conditional(gamma, sigma_session, n_sessions)
    ubar = mean + sd * np.random.default_rng(seed).standard_normal(mean.shape)
    return np.asarray(gamma, float) - ubar[:, None], ubar


def with_direct_effects(idata, n_sessions: int, seed: int = 0):
    """Add the model's own parameters to a posterior sampled in identified coordinates.

    Adds ``beta`` (chain, draw, condition), the condition effects, and ``u_session``
    (chain, draw, session), the session effects ``ubar + sigma_session * w``, to ``idata.posterior``.

    Parameters
    ----------
    idata : arviz.InferenceData
        With ``gamma``, ``sigma_session`` and ``w_session`` in its posterior.
    n_sessions : int
    seed : int, default=0
        For the draws of ``ubar``.

    Returns
    -------
    idata : arviz.InferenceData
        The same object, modified.
    """
    post = compat.group(idata, "posterior")
    ch, dr, C = post["gamma"].shape
    beta, ubar = split_levels(post["gamma"].values.reshape(-1, C), post["sigma_session"].values.ravel(),
                              n_sessions, seed)
    u = ubar.reshape(ch, dr)[..., None] + post["sigma_session"].values[..., None] * post["w_session"].values
    compat.add_group(idata, "posterior", post.assign(beta=(("chain", "draw", "condition"), beta.reshape(ch, dr, C)),
                                                     u_session=(("chain", "draw", "session"), u)))
    return idata


def diagnostics(idata) -> dict:
    """R-hat max, bulk ESS min over the free parameters, divergences, and the convergence verdict.

    Parameters
    ----------
    idata : arviz.InferenceData

    Returns
    -------
    dict
        ``r_hat_max``, ``ess_bulk_min``, ``divergences`` and ``converged`` (R-hat <= 1.01, bulk ESS
        >= 400, no divergence).
    """
    import arviz as az

    post = compat.group(idata, "posterior")[list(FREE)]
    rhat = float(az.rhat(post).to_array().max())
    ess = float(az.ess(post, method="bulk").to_array().min())
    div = int(idata.sample_stats["diverging"].values.sum())
    ok = bool(np.isfinite(rhat) and rhat <= R_HAT_MAX and ess >= ESS_BULK_MIN and div == 0)
    return {"r_hat_max": rhat, "ess_bulk_min": ess, "divergences": div, "converged": ok}


def population_draws(posterior) -> np.ndarray:
    """Population success in a new session under the model's normal effects.

    ``E[logistic(beta_c + u + v)]`` with ``u + v ~ N(0, sigma_session^2 + sigma_situation^2)``, by
    40-point Gauss-Hermite quadrature. Far-from-normal effects make it extrapolate badly; the studies
    use :func:`population_draws_bootstrap`.

    Parameters
    ----------
    posterior : xarray.Dataset
        With ``beta``, ``sigma_session``, ``sigma_situation``.

    Returns
    -------
    p : ndarray of shape (n_draws, condition)
    """
    beta = posterior["beta"].values.reshape(-1, posterior.sizes["condition"])
    sd = np.hypot(posterior["sigma_session"].values.ravel(), posterior["sigma_situation"].values.ravel())
    eta = beta[:, :, None] + np.sqrt(2.0) * sd[:, None, None] * _GH_X[None, None, :]
    return expit(eta) @ _GH_W / np.sqrt(np.pi)


def population_draws_bootstrap(posterior, seed: int = 0) -> np.ndarray:
    """Population success: the sessions' expected success under Bayesian-bootstrap weights.

    Per draw, each observed session's ``mean_j logistic(beta_c + u_s + v_sj)`` over its situations,
    averaged with weights ``w ~ Dirichlet(1, ..., 1)`` over the sessions (one draw of weights per
    posterior draw, shared by the conditions, so contrasts stay paired).

    Parameters
    ----------
    posterior : xarray.Dataset
        With ``beta`` (condition), ``u_session`` (session; :func:`with_direct_effects`),
        ``sigma_situation`` and ``z_situation`` (session, situation).
    seed : int, default=0
        For the bootstrap weights.

    Returns
    -------
    p : ndarray of shape (n_draws, condition)
    """
    missing = [v for v in ("beta", "u_session", "sigma_situation", "z_situation") if v not in posterior]
    if missing:
        raise CuebenchError(f"population: the posterior has no {', '.join(missing)}")
    C = posterior.sizes["condition"]
    beta = posterior["beta"].values.reshape(-1, C)
    n = beta.shape[0]
    u = posterior["u_session"].values.reshape(n, -1)                                         # (draw, session)
    v = posterior["z_situation"].values.reshape(n, u.shape[1], -1) * \
        posterior["sigma_situation"].values.reshape(n, 1, 1)                               # (draw, session, situation)
    per_session = expit(beta[:, :, None, None] + (u[:, :, None] + v)[:, None]).mean(axis=3)  # (draw, condition, session)
    w = np.random.default_rng(seed).dirichlet(np.ones(u.shape[1]), size=n)                  # (draw, session)
    return np.einsum("dcs,ds->dc", per_session, w)


def _interval(draws) -> dict:
    lo, hi = compat.hdi(np.asarray(draws, float), HDI_PROB)
    return {"mean": float(np.mean(draws)), "hdi94": [float(lo), float(hi)]}


def hdi_rule(hdi, converged) -> str:
    """The conclusion rule of every study, fixed before the data: where a difference's 94% HDI lies.

    An unconverged fit never concludes.

    Parameters
    ----------
    hdi : (float, float)
        ``(low, high)`` of a population difference, finite, ``low <= high``.
    converged : bool
        Whether the fit passed its checks (R-hat, ESS, divergences).

    Returns
    -------
    verdict : {"above", "below", "contains 0", "not converged"}
    """
    try:
        lo, hi = (float(v) for v in hdi)
    except (TypeError, ValueError):
        raise CuebenchError(f"hdi: expected (low, high), got {hdi!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise CuebenchError(f"hdi: expected finite (low, high) with lo <= hi, got {hdi!r}")
    if not isinstance(converged, (bool, np.bool_)):
        raise CuebenchError(f"converged: must be True or False, got {converged!r}")
    if not converged:
        return "not converged"
    return "above" if lo > 0 else "below" if hi < 0 else "contains 0"


def fit_success(y, conditions, pairs=None, draws: int = 1000, tune: int = 1000, chains: int = 4,
                seed: int = 0, target_accept: float = 0.9, sampler: str = "nutpie", cores: int | None = None) -> dict:
    """Fit the model to outcomes ``y`` (condition, session, situation); JSON-ready summary.

    Parameters
    ----------
    y : array of 0/1, shape (condition, session, situation)
    conditions : condition names, one per row of ``y``
    pairs : ordered pairs ``(a, b)`` of names to contrast (default: every ordered pair)
    draws, tune, chains : int, default=1000, 1000, 4
    seed : int, default=0
    target_accept : float, default=0.9
    sampler : ``"nutpie"`` (compiled once, then fast; the default) or ``"pymc"``
    cores : chains sampled at once (default: one per core, :func:`cuebench.models.common.compute.sampler_cores`);
        the draws do not depend on it

    Returns
    -------
    dict with ``"conditions"`` (name -> ``success_rate``, ``session_rates``, ``population``
    ``{"mean", "hdi94"}``), ``"contrasts"`` (``a``, ``b``, ``mean``, ``hdi94``, ``p_a_better``,
    the sign test's counts and ``exact_p``, ``agree`` whether a significant exact test points
    the posterior's way), ``"diagnostics"`` and ``"model"`` (what was fitted).
    """
    y = check_outcomes(y, conditions)
    names = [str(c) for c in conditions]
    pairs = list(itertools.permutations(names, 2)) if pairs is None else [(str(a), str(b)) for a, b in pairs]
    for a, b in pairs:
        if a not in names or b not in names or a == b:
            raise CuebenchError(f"contrast ({a!r}, {b!r}): both must be distinct conditions of {names}")
    if sampler not in ("nutpie", "pymc"):
        raise CuebenchError(f"sampler: 'nutpie' or 'pymc', got {sampler!r}")
    for name, v in (("draws", draws), ("tune", tune), ("chains", chains)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise CuebenchError(f"{name}: expected a positive whole number, got {v!r}")
    cores = sampler_cores(int(chains), cores)   # a clear error for bad cores before any compile
    if sampler == "nutpie":
        idata = _sample_nutpie(y, int(draws), int(tune), int(chains), int(seed), float(target_accept), cores)
    else:
        import pymc as pm

        with build_model(y):
            idata = pm.sample(draws=int(draws), tune=int(tune), chains=int(chains), cores=1, random_seed=int(seed),
                              nuts_sampler="pymc",
                              target_accept=target_accept, progressbar=False, compute_convergence_checks=False)
    idata = with_direct_effects(idata, y.shape[1], seed)
    pop = population_draws_bootstrap(compat.group(idata, "posterior"), seed)
    out = {"conditions": {}, "contrasts": [], "diagnostics": diagnostics(idata),
           "model": {"formula": "logit p = beta_c + u_s + v_sj", "sampled_as": "gamma_c + w_s + v_sj (w sums to 0)",
                     "population": "sessions' expected success, Bayesian bootstrap over sessions", "draws": int(draws), "tune": int(tune),
                     "chains": int(chains), "seed": int(seed), "hdi_prob": HDI_PROB}}
    for i, n in enumerate(names):
        out["conditions"][n] = {"success_rate": float(y[i].mean()),
                                "session_rates": y[i].mean(axis=1).astype(float).tolist(),
                                "population": _interval(pop[:, i])}
    for a, b in pairs:
        ia, ib = names.index(a), names.index(b)
        diff = pop[:, ia] - pop[:, ib]
        row = {"a": a, "b": b, **_interval(diff), "p_a_better": float(np.mean(diff > 0)), **sign_test(y[ia], y[ib])}
        signif = row["exact_p"] < 0.05
        row["agree"] = (not signif) or ((row["sessions_a_better"] > row["sessions_b_better"]) == (row["mean"] > 0))
        out["contrasts"].append(row)
    return out


__all__ = ["bernoulli_logit_logp", "build_model", "level_prior_logp", "check_outcomes", "diagnostics", "fit_success", "hdi_rule", "population_draws", "population_draws_bootstrap", "sign_test",
           "split_levels", "ubar_conditional", "with_direct_effects"]
