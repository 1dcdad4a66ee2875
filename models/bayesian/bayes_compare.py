"""Held-out comparison of the cue models: Eq. 3 against models (a)-(d).

Exact leave-one-demonstration-out refits (time steps are not exchangeable): per model the held-out
log predictive density of whole demonstrations, 1- and 2-sigma coverage, sharpness, the Monte
Carlo error of the lpd and the worst convergence diagnostics; :func:`best_model` names a best
model only when its lead exceeds that error.
"""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from . import calibration
from .bayes import (
    ESS_MIN,
    PARETO_K_MAX,
    RHAT_MAX,
    CuePrior,
    log_mean_exp,
)
from . import cue_models
from ..common.checks import as_float_array, check_probability, check_spd
from ..common.data import object_names
from ..common.errors import CuebenchError
from ..mixtures.frames import Frame
from ..cues.fusion import apply_alpha, cue_traces, joint_cue
from ..mixtures.gmm import GMM

MODELS = ("no cues", "no cues, widened", "alpha 0.5", "alpha estimated", "(a) generic", "(a) calibrated", "(b) NIW",
          "(d) shape", "(d) renormalised")

#: Common variance factor of "(d) renormalised": the held-out residuals' variance relative to the
#: renormalised envelope (rule "precision"), pooled over the leave-one-demonstration-out folds of
#: development sessions 1001-1004 of :mod:`cuebench.sim.loop.protocol` (naive teacher, 5
#: demonstrations): 4.20 (per session 4.08, 3.90, 4.13, 4.69), recomputed by
#: ``python -m cuebench.sim.loop.lpd_sessions --only scale``. The rule was chosen there too: with its
#: own factor, "precision" gave a summed LODO lpd of 73913 nats over those sessions, "geometric"
#: (factor 5.09) 73772. Held-out paths of 4 near-copies stray about 4 times further (in variance)
#: than the GMR envelope fitted to them; a constant factor cancels from the fused mean.
RENORMALISED_COMMON_SCALE = 4.2
#: Constant variance factor of "no cues, widened" (the GMR envelope times it), chosen the same way on the
#: same sessions (:func:`common_scale_statistics` with ``model="no cues, widened"``): 4.37 (per session
#: 4.20, 4.09, 4.14, 5.04). The reference for the renormalised model: what a calibrated width alone gains.
WIDENED_COMMON_SCALE = 4.37


def session_arrays(ds, objects=None):
    """The arrays these models take, from an annotated demonstration set.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set (``cuebench.models.common.data`` format) with cue traces (``p_gaze``, ``p_speech``, ...).
    objects : sequence of str, optional
        Object frames in order (default: the set's objects).

    Returns
    -------
    dict with ``x`` (demo, frame, time, 3) hand in each object's frame (the
    object's initial pose in that demonstration), ``cue`` (demo, frame, time) = the product of the
    cues (``p_gaze[..., obj] * p_speech``, :func:`cuebench.models.cues.fusion.cue_product`), ``time`` (time,),
    ``traces`` (cue name -> (demo, time, frame) or (demo, time),
    :func:`cuebench.models.cues.fusion.set_cue_traces`), ``objects``.
    """
    if "hand" not in ds:
        raise CuebenchError("demonstration set: missing variable 'hand'")
    names = list(objects) if objects is not None else object_names(ds)
    missing = [o for o in names if f"position_{o}" not in ds]
    if missing:
        raise CuebenchError(f"objects: {missing} not in the set (it has {object_names(ds)})")
    traces, cue = cue_traces(ds, names)
    hand = ds["hand"].transpose("demo", "time", "space").values
    x = np.stack([np.stack([Frame.from_pose(ds[f"position_{o}"].values[d], float(ds[f"yaw_{o}"].values[d]))
                            .to_local(hand[d]) for o in names]) for d in range(hand.shape[0])])
    return {"x": x, "cue": cue, "time": np.asarray(ds["time"].values, float), "traces": traces, "objects": names}


def gmr_envelope(x, time, k_range=range(2, 8), covariance: str = "paper", random_state: int = 0):
    """Per-frame GMM on all demonstrations' (t, x), K by BIC, and its GMR envelope.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
    time : ndarray of shape (time,)
    k_range : iterable of int, default=range(2, 8)
        Candidate K for the BIC.
    covariance : {"paper", "total"}, default="paper"
        GMR covariance mode.
    random_state : int, default=0
        EM's k-means seed.

    Returns
    -------
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D)
    ks : list of int
        K per frame.
    """
    x = as_float_array(x, "x", ndim=4)
    n, J, T, D = x.shape
    time = as_float_array(time, "time", shape=(T,))
    means, covs, ks = [], [], []
    for j in range(J):
        X = np.concatenate([np.broadcast_to(time, (n, T))[..., None], x[:, j]], -1).reshape(-1, D + 1)
        g = GMM(k_range, random_state=random_state).fit(X)
        mu, cv = g.regress(time[:, None], [0], list(range(1, D + 1)), covariance=covariance)
        means.append(mu)
        covs.append(cv)
        ks.append(int(g.n_components_))
    return np.stack(means), np.stack(covs), ks


def envelope_scores(x_test, mean, cov) -> dict:
    """Coverage at 1 and 2 sigma, sharpness and mean PIT of Gaussian envelopes on test paths.

    Parameters
    ----------
    x_test : ndarray of shape (demo, frame, time, D)
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D)

    Returns
    -------
    dict
        ``coverage_1sd``, ``coverage_2sd`` (fractions of coordinates within 1 and 2 sd),
        ``sharpness`` (mean sd), ``pit_mean`` (mean probability integral transform; 0.5 if unbiased).
    """
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))                      # (J, T, D)
    u = np.abs(x_test - mean[None]) / sd[None]
    bands = calibration.band_coverage(x_test, mean, cov, calibration.LEVELS)
    return {"coverage_1sd": float((u <= 1).mean()), "coverage_2sd": float((u <= 2).mean()),
            "sharpness": float(sd.mean()), "pit_mean": float(ndtr((x_test - mean[None]) / sd[None]).mean()),
            **{f"coverage_{round(100 * p)}": c for p, c in bands["marginal"].items()},
            **{f"coverage_{round(100 * p)}_mahal": c for p, c in bands["mahalanobis"].items()},
            "pit": calibration.pit_values(x_test, mean, cov)}


def compare_models(x, time, cue, calibrated: CuePrior | None = None, models=MODELS, traces=None,
                   k_range=range(2, 8), covariance: str = "paper", fit_kwargs=None,
                   niw_kwargs=None, test=None, seed: int = 0, shape_prior=None, shape_draws: int = 400,
                   renormalise: str = "precision", common_scale: float = RENORMALISED_COMMON_SCALE,
                   widened_scale: float = WIDENED_COMMON_SCALE):
    """Leave-one-demonstration-out comparison table of the cue models.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
        One session's demonstrations in each object frame (at least 3).
    time : ndarray of shape (time,)
    cue : ndarray of shape (demo, frame, time)
        Joint cue per demonstration, in [0, 1].
    calibrated : CuePrior, optional
        From :func:`cuebench.models.bayesian.bayes.calibrate`; needed for "(a) calibrated".
    models : subset of :data:`MODELS`
    shape_prior : cuebench.models.bayesian.bayes_shape.ShapePrior, optional
        Needed for "(d) shape": its ``b`` draws give the predictive mixture
        ``log mean_s N(x; mu, exp(2 b_s cbar) Sigma)`` (``shape_draws`` of them,
        evenly thinned); coverage and sharpness use the posterior-mean factor, as
        reproduction does.
    shape_draws : int, default=400
    traces : dict of cue name -> ndarray of shape (demo, time, frame) or (demo, time), optional
        The cue traces (``session_arrays(ds)["traces"]``); when given, Eq. 3's rows use the paper's
        product of demonstration means (:func:`cuebench.models.cues.fusion.joint_cue`).
    seed : int, default=0
        Seed of every fit (sampler, NIW and per-fold GMM).
    k_range, covariance : GMM / GMR settings (BIC per fold).
    fit_kwargs : dict passed to :func:`cuebench.models.bayesian.bayes.fit_envelope` (draws, tune, chains...).
    niw_kwargs : dict passed to :class:`cuebench.models.bayesian.bayes_niw.CueNIWGMM`.
    test : (x_test, cue_test), optional
        Held-out demonstrations of another teacher (e.g. an expert): scored by models
        fitted on all of ``x`` (rows with ``split="test"``).
    renormalise : one of :data:`RENORMALISATIONS`
        The per-time-step common factor of "(d) renormalised" (:func:`renormalise_scale`).
    common_scale : float
        Its constant factor (default :data:`RENORMALISED_COMMON_SCALE`).
    widened_scale : float
        The constant factor of "no cues, widened" (default :data:`WIDENED_COMMON_SCALE`).

    Returns
    -------
    list of dict, one per (model, split): ``model``, ``split`` ("lodo" or "test"),
    ``lpd`` (sum over held-out demonstrations), ``lpd_per_demo`` (list), ``lpd_mcse``
    (Monte Carlo standard error of ``lpd``), ``pareto_k_max`` (None for plug-in models),
    ``coverage_1sd``, ``coverage_2sd``, ``sharpness``, ``rhat_max``, ``ess_bulk_min``,
    ``divergences``, ``fit_seconds``, and the calibration fields :data:`CALIBRATION_FIELDS`
    (:mod:`cuebench.models.bayesian.calibration`: ``coverage_50``/``coverage_90`` marginal and
    ``coverage_50_mahal``/``coverage_90_mahal`` Mahalanobis coverage of the central bands,
    ``pit_hist`` the fractions of the pooled PIT in 10 bins, ``pit_ks`` its KS distance from
    the uniform). ``pandas.DataFrame(rows)`` shows it.
    """
    x, time, cue, traces, models, test = _check_comparison(
        x, time, cue, calibrated, models, traces, shape_prior, shape_draws, test)
    if renormalise not in RENORMALISATIONS:
        raise CuebenchError(f"renormalise: expected one of {RENORMALISATIONS}, got {renormalise!r}")
    for what, value in (("common_scale", common_scale), ("widened_scale", widened_scale)):
        if not (np.isfinite(value) and value > 0):
            raise CuebenchError(f"{what}: must be positive and finite, got {value}")
    fit_kwargs = {"seed": seed, "predictive": 0, **dict(fit_kwargs or {})}
    fitters = {name: cue_models.make(_LETTER.get(name, name), cue_prior=calibrated, shape_prior=shape_prior,
                                     fit_kwargs=fit_kwargs, niw_kwargs={"random_state": seed, **dict(niw_kwargs or {})},
                                     shape_draws=shape_draws)
               for name in models if name in _LETTER or name == "alpha estimated"}
    if "(d) renormalised" in models:
        fitters["(d) renormalised"] = lambda s: RenormalisedShapeFitted(s, shape_prior, renormalise, common_scale)
    fitters["no cues, widened"] = lambda s: WidenedFitted(s, widened_scale)
    acc = {}
    for split, session, x_te, c_te in _folds(x, time, cue, traces, k_range, covariance, seed, test):
        for name in models:
            lp, sc, diag = _score_model(name, session, fitters.get(name), x_te, c_te)
            a = acc.setdefault((name, split), {"lp": [], "mcse": [], "k": [], "sc": [], "diag": []})
            a["lp"].extend(np.atleast_1d(lp["lpd"]).tolist())
            a["mcse"].extend(np.atleast_1d(lp["mcse"]).tolist())
            a["k"].extend(np.atleast_1d(lp["pareto_k"]).tolist())
            a["sc"].append((sc, len(np.atleast_1d(lp["lpd"]))))
            if diag:
                a["diag"].append(diag)
    return [_comparison_row(name, split, a) for (name, split), a in acc.items()]


def _folds(x, time, cue, traces, k_range, covariance, seed, test=None):
    """(split, training Session, held-out x, held-out cue) of every leave-one-demonstration-out fold
    (GMMs, K by BIC, and GMR envelopes refitted on the other demonstrations), then the ``test`` split."""
    n = x.shape[0]
    splits = [("lodo", [d], [i for i in range(n) if i != d]) for d in range(n)]
    for split, held, train in splits + ([("test", None, list(range(n)))] if test is not None else []):
        mean, cov, ks = gmr_envelope(x[train], time, k_range, covariance, seed)
        x_te, c_te = (x[held], cue[held]) if held is not None else test
        joint = joint_cue({k: v[train] for k, v in traces.items()}) if traces is not None else cue[train].mean(0).T
        yield split, cue_models.Session(x[train], mean, cov, cue[train], time, joint=joint,
                                        n_components=int(round(np.median(ks))), covariance=covariance), x_te, c_te


def common_scale_statistics(x, time, cue, traces, shape_prior, rule: str = "precision",
                            k_range=range(2, 8), covariance: str = "paper", seed: int = 0,
                            model: str = "(d) renormalised") -> dict:
    """What one session says about the common factor of ``model`` ("(d) renormalised" or "no cues,
    widened"), over its LODO folds.

    The maximum-likelihood constant ``kappa`` for ``N(mu, kappa S)`` on held-out points is
    ``sum (x - mu)^T S^-1 (x - mu) / (D N)``, with ``S`` the model's envelope at ``kappa = 1`` (the
    renormalised (d) envelope, or the plain GMR envelope for "no cues, widened"); sessions pool by
    adding the sums and the counts.

    Parameters
    ----------
    x, time, cue, traces : as for :func:`compare_models` (``traces`` required)
    shape_prior : cuebench.models.bayesian.bayes_shape.ShapePrior (unused for "no cues, widened")
    rule : one of :data:`RENORMALISATIONS`, default="precision"
        The per-time-step renormalisation of "(d) renormalised" (:func:`renormalise_scale`; unused
        for "no cues, widened").
    k_range : iterable of int, default=range(2, 8)
        Candidate K for each fold's BIC (:func:`gmr_envelope`).
    covariance : {"paper", "total"}, default="paper"
        GMR covariance mode.
    seed : int, default=0
        Each fold's GMM seed.
    model : {"(d) renormalised", "no cues, widened"}, default="(d) renormalised"

    Returns
    -------
    dict with ``sum_q`` (whitened squared residuals summed over held-out points), ``n_coordinates``
    (held-out points times D) and ``kappa`` (their ratio).
    """
    if model not in ("(d) renormalised", "no cues, widened"):
        raise CuebenchError(f"model: '(d) renormalised' or 'no cues, widened', got {model!r}")
    x, time, cue, traces, _, _ = _check_comparison(x, time, cue, None, (model,), traces, shape_prior, 1, None)
    if traces is None:
        raise CuebenchError("traces: the cue traces are needed for the joint cue reproduction uses")
    total, count = 0.0, 0
    for _, session, x_te, c_te in _folds(x, time, cue, traces, k_range, covariance, seed):
        fitted = (RenormalisedShapeFitted(session, shape_prior, rule, 1.0) if model == "(d) renormalised"
                  else WidenedFitted(session, 1.0))
        q = calibration.mahalanobis2(x_te, *fitted.envelope())
        total, count = total + float(q.sum()), count + q.size * x.shape[-1]
    return {"sum_q": total, "n_coordinates": int(count), "kappa": total / count}


#: Comparison-table names of the registry's models (:data:`cuebench.models.bayesian.cue_models.CUE_MODELS`).
_LETTER = {label: letter for letter, label in cue_models.CUE_MODELS.items()}


def _check_comparison(x, time, cue, calibrated, models, traces, shape_prior, shape_draws, test):
    """Validated inputs of :func:`compare_models` (errors name the argument)."""
    x = as_float_array(x, "x", ndim=4)
    n, J, T, D = x.shape
    if n < 3:
        raise CuebenchError(f"x: too few demonstrations for leave-one-out ({n}, need at least 3)")
    cue = check_probability(as_float_array(cue, "cue", shape=(n, J, T)), "cue")
    time = as_float_array(time, "time", shape=(T,))
    models = tuple(models)
    bad = [m for m in models if m not in MODELS]
    if bad:
        raise CuebenchError(f"models: unknown {bad}; choose from {MODELS}")
    if "(a) calibrated" in models and calibrated is None:
        raise CuebenchError("models: '(a) calibrated' needs a calibrated CuePrior (cuebench.models.bayesian.bayes.calibrate)")
    for name in ("(d) shape", "(d) renormalised"):
        if name in models and shape_prior is None:
            raise CuebenchError(f"models: {name!r} needs a ShapePrior (cuebench.models.bayesian.bayes_shape.calibrate_shape)")
    if {"(d) shape", "(d) renormalised"} & set(models) and int(shape_draws) < 1:
        raise CuebenchError(f"shape_draws: need at least 1 draw, got {shape_draws}")
    traces = _check_traces(traces, n, T, J)
    if test is not None:
        xt = as_float_array(test[0], "test x", ndim=4)
        if xt.shape[1:] != (J, T, D):
            raise CuebenchError(f"test x: expected (demo, {J}, {T}, {D}), got {xt.shape}")
        test = (xt, check_probability(as_float_array(test[1], "test cue", shape=xt.shape[:3]), "test cue"))
    return x, time, cue, traces, models, test


def _check_traces(traces, n, T, J):
    """The cue traces checked against ``n`` demonstrations, ``T`` time steps and ``J`` frames, or None."""
    if traces is None:
        return None
    if not isinstance(traces, dict) or not traces:
        raise CuebenchError("traces: expected a dict of cue name -> trace (session_arrays(ds)['traces'])")
    out = {}
    for name, v in traces.items():
        v = np.asarray(v)
        shape = (n, T, J) if v.ndim == 3 else (n, T)
        out[name] = as_float_array(v, f"trace {name}", shape=shape)
    return out


def _exact(lp) -> dict:
    """A plug-in model's log densities (no Monte Carlo): zero error, no Pareto k."""
    lp = np.atleast_1d(np.asarray(lp, float))
    return {"lpd": lp, "mcse": np.zeros_like(lp), "pareto_k": np.full_like(lp, np.nan)}


def _score_model(name, session, fitter, x_te, c_te):
    """(log predictive per test demo with its Monte Carlo error (:func:`cuebench.models.bayesian.bayes.log_mean_exp`),
    envelope scores, diagnostics or None) of one model in one fold."""
    if name == "no cues":
        return (_exact(cue_models.plugin_log_predictive(session, x_te, c_te)),
                envelope_scores(x_te, session.mean, session.cov), None)
    if name == "alpha 0.5":
        cov_a = apply_alpha(session.cov, session.joint, 0.5)
        return (_exact(cue_models.plugin_log_predictive(session, x_te, c_te, cov=cov_a)),
                envelope_scores(x_te, session.mean, cov_a), None)
    fitted = fitter(session)
    mean, cov = fitted.envelope()
    draws = getattr(fitted, "log_predictive_draws", None)
    lp = log_mean_exp(draws(x_te, c_te)) if draws is not None else _exact(fitted.log_predictive(x_te, c_te))
    return lp, envelope_scores(x_te, mean, cov), fitted.diagnostics


#: Rules for the common factor ``lambda(t)`` of :func:`renormalise_scale`.
RENORMALISATIONS = ("precision", "geometric")


def renormalise_scale(scale, rule: str = "precision") -> np.ndarray:
    """A variance factor times a common factor per time step, ``lambda(t) s_j(t)``.

    The product of Gaussians fuses the frames with the precisions ``Sigma_j^-1 / s_j``; a factor
    common to all frames at a time step cancels from its mean (:func:`cuebench.models.mixtures.frames.
    product_of_gaussians`), so the renormalised factor reproduces the same path and changes only
    the absolute width of every frame's envelope.

    Parameters
    ----------
    scale : ndarray of shape (frame, time), positive
    rule : ``"precision"``: ``lambda = mean_j 1 / s_j``, the factor that maximizes the expected log
        density of points whose residuals have the GMR envelope's own covariance in every frame
        (``d/dlambda sum_j [log(lambda s_j) + 1 / (lambda s_j)] = 0``); ``"geometric"``:
        ``lambda = 1 / (prod_j s_j)^(1/J)``, so the frames' factors multiply to 1.

    Returns
    -------
    ndarray of shape (frame, time)
        Equal to 1 wherever all frames share one factor (rule ``"precision"``).
    """
    if rule not in RENORMALISATIONS:
        raise CuebenchError(f"renormalise: expected one of {RENORMALISATIONS}, got {rule!r}")
    s = as_float_array(scale, "scale", ndim=2)
    if np.any(s <= 0):
        raise CuebenchError("scale: variance factors must be positive")
    lam = np.mean(1.0 / s, axis=0) if rule == "precision" else np.exp(-np.mean(np.log(s), axis=0))
    return s * lam[None]


def scale_parts(scale) -> dict:
    """A variance factor split into its absolute and relative parts.

    Parameters
    ----------
    scale : ndarray of shape (frame, time), positive
        A variance factor ``s_j(t)`` per frame and time step.

    Returns
    -------
    dict
        ``log_absolute`` (ndarray of shape (time,)), the mean over frames of ``log s_j(t)`` (what a
        common factor changes, and the fused mean ignores), and ``log_relative`` (ndarray of shape
        (frame, time)), ``log s_j - log_absolute`` (what the fused mean depends on; sums to 0 over frames).
    """
    s = as_float_array(scale, "scale", ndim=2)
    if np.any(s <= 0):
        raise CuebenchError("scale: variance factors must be positive")
    log_abs = np.log(s).mean(axis=0)
    return {"log_absolute": log_abs, "log_relative": np.log(s) - log_abs[None]}


def relative_weighting_cost(scale, dim: int = 3) -> np.ndarray:
    """Expected lpd a path-preserving envelope loses per held-out demonstration, per time step (nats).

    If held-out residuals have covariance ``kappa Sigma_j`` in every frame, the best envelope is
    ``kappa Sigma_j`` (a common width); an envelope that keeps the frames' ratios ``s_j`` (and so the
    fused path) is at best ``kappa lambda s_j Sigma_j`` with ``lambda = mean_j 1 / s_j``
    (:func:`renormalise_scale`), and loses ``0.5 D sum_j [log(lambda s_j) + 1 / (lambda s_j) - 1]``
    (the Gaussian's expected log density at variance ratio ``a`` is ``0.5 D (log a + 1 / a - 1)``
    below its own). Zero where all frames share one factor.

    Parameters
    ----------
    scale : ndarray of shape (frame, time), positive
    dim : int, the dimension D of each point

    Returns
    -------
    ndarray of shape (time,)
    """
    if int(dim) < 1:
        raise CuebenchError(f"dim: need at least 1, got {dim}")
    a = renormalise_scale(scale, "precision")
    return 0.5 * int(dim) * np.sum(np.log(a) + 1.0 / a - 1.0, axis=0)


def precision_shares(cov, scale) -> np.ndarray:
    """Each frame's share of the fused precision, ``tr(Sigma_j^-1 / s_j) / sum_k tr(Sigma_k^-1 / s_k)``.

    Parameters
    ----------
    cov : ndarray of shape (frame, time, D, D), SPD (object-frame GMR covariances; a rotation to
        the world leaves the trace of the precision unchanged)
    scale : ndarray of shape (frame, time), positive

    Returns
    -------
    ndarray of shape (frame, time), summing to 1 over frames: how much each frame pulls the fused mean.
    """
    cov = check_spd(as_float_array(cov, "cov", ndim=4), "cov")
    s = as_float_array(scale, "scale", shape=cov.shape[:2])
    if np.any(s <= 0):
        raise CuebenchError("scale: variance factors must be positive")
    p = np.trace(np.linalg.inv(cov), axis1=-2, axis2=-1) / s
    return p / p.sum(axis=0, keepdims=True)


class WidenedFitted:
    """"no cues, widened": the GMR envelope with every covariance times one constant, ``kappa Sigma_jt``.

    A plug-in model: no fit, and no Monte Carlo error in its predictive.

    Parameters
    ----------
    session : cuebench.models.bayesian.cue_models.Session
    common_scale : float, default=WIDENED_COMMON_SCALE
        The constant ``kappa``, positive and finite.

    Attributes
    ----------
    scale : ndarray of shape (frame, time)
        ``common_scale`` everywhere.
    """

    diagnostics = None

    def __init__(self, session, common_scale: float = WIDENED_COMMON_SCALE):
        if not (np.isfinite(common_scale) and common_scale > 0):
            raise CuebenchError(f"common_scale: must be positive and finite, got {common_scale}")
        self.session = session
        self.scale = np.full(session.cov.shape[:2], float(common_scale))

    def envelope(self):
        """The envelope reproduction would use: the session's GMR mean, its covariances times ``scale``.

        Returns
        -------
        mean : ndarray of shape (frame, time, D)
        cov : ndarray of shape (frame, time, D, D)
        """
        return self.session.mean, self.session.cov * self.scale[..., None, None]

    def log_predictive(self, x_test, cue_test) -> np.ndarray:
        """Held-out log predictive density of each whole test demonstration under :meth:`envelope`, in nats.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lpd : ndarray of shape (demo,)
        """
        return cue_models.plugin_log_predictive(self.session, x_test, cue_test, cov=self.envelope()[1])


class RenormalisedShapeFitted:
    """Model (d) with its factor renormalised per time step (:func:`renormalise_scale`) and scaled by a
    common factor: the envelope ``kappa lambda(t) E[exp(2 b cbar_jt)] Sigma_jt``.

    Reproduction uses the posterior-mean factor ``E[exp(2 b cbar)]``; the renormalisation is computed
    from it, so the fused path is (d)'s. Its predictive is that Gaussian envelope (a plug-in, no Monte
    Carlo error): applied to each draw of ``b`` instead, one common ``lambda(t)`` leaves the draws with
    small ``b`` far too sharp, and the mixture is carried by its few widest draws.

    Parameters
    ----------
    session : cuebench.models.bayesian.cue_models.Session
        With ``joint`` (time, frame), the cue reproduction uses.
    shape_prior : cuebench.models.bayesian.bayes_shape.ShapePrior
    rule : one of :data:`RENORMALISATIONS`, default="precision"
        The per-time-step common factor ``lambda(t)`` (:func:`renormalise_scale`).
    common_scale : float, default=RENORMALISED_COMMON_SCALE
        The constant ``kappa``, positive and finite.

    Attributes
    ----------
    scale : ndarray of shape (frame, time)
        ``kappa lambda(t) E[exp(2 b cbar_jt)]``.
    """

    diagnostics = None

    def __init__(self, session, shape_prior, rule: str = "precision", common_scale: float = RENORMALISED_COMMON_SCALE):
        if session.joint is None:
            raise CuebenchError("model d: the session needs the joint cue (time, frame)")
        if not (np.isfinite(common_scale) and common_scale > 0):
            raise CuebenchError(f"common_scale: must be positive and finite, got {common_scale}")
        self.session = session
        self.scale = float(common_scale) * renormalise_scale(shape_prior.factor(session.joint.T), rule)

    def envelope(self):
        """The envelope reproduction would use: the session's GMR mean, its covariances times ``scale``.

        Returns
        -------
        mean : ndarray of shape (frame, time, D)
        cov : ndarray of shape (frame, time, D, D)
        """
        return self.session.mean, self.session.cov * self.scale[..., None, None]

    def log_predictive(self, x_test, cue_test) -> np.ndarray:
        """Held-out log predictive density of each whole test demonstration under :meth:`envelope`, in nats.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lpd : ndarray of shape (demo,)
        """
        return cue_models.plugin_log_predictive(self.session, x_test, cue_test, cov=self.envelope()[1])


def _comparison_row(name, split, a) -> dict:
    """One table row from the folds' accumulated scores."""
    w = np.array([k for _, k in a["sc"]], float)
    k = np.asarray(a["k"], float)
    row = {"model": name, "split": split, "lpd": float(np.sum(a["lp"])), "lpd_per_demo": [float(v) for v in a["lp"]],
           # held-out demonstrations are scored independently: their Monte Carlo errors add in quadrature
           "lpd_mcse": float(np.sqrt(np.sum(np.square(a["mcse"])))),
           "pareto_k_max": None if np.all(np.isnan(k)) else float(np.nanmax(k))}
    for key in ("coverage_1sd", "coverage_2sd", "sharpness", "pit_mean"):
        row[key] = float(np.average([s[key] for s, _ in a["sc"]], weights=w))
    row.update(_calibration_fields([s for s, _ in a["sc"]], w))
    if a["diag"]:
        row.update({"rhat_max": max(d["rhat_max"] for d in a["diag"]),
                    "ess_bulk_min": min(d["ess_bulk_min"] for d in a["diag"]),
                    "divergences": int(sum(d["divergences"] for d in a["diag"])),
                    "fit_seconds": float(sum(d["fit_seconds"] for d in a["diag"]))})
    else:
        row.update({"rhat_max": None, "ess_bulk_min": None, "divergences": None, "fit_seconds": 0.0})
    return row


#: Calibration fields of a comparison row (:mod:`cuebench.models.bayesian.calibration`): marginal and
#: Mahalanobis coverage of the 50% and 90% central bands, the PIT histogram and its KS distance.
CALIBRATION_FIELDS = ("coverage_50", "coverage_90", "coverage_50_mahal", "coverage_90_mahal", "pit_hist", "pit_ks")


def _calibration_fields(scores, weights) -> dict:
    """Folds' band coverages (weighted by held-out demonstrations) and the PIT of all their points pooled."""
    out = {k: float(np.average([s[k] for s in scores], weights=weights)) for k in CALIBRATION_FIELDS[:4]}
    pit = np.concatenate([s["pit"].ravel() for s in scores])
    out["pit_hist"] = calibration.pit_histogram(pit).tolist()
    out["pit_ks"] = calibration.pit_ks(pit)["ks"]
    return out


def calibration_table(rows):
    """Coverage and PIT summary of :func:`compare_models` rows as a pandas DataFrame (for notebooks).

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`compare_models` (with the calibration fields :data:`CALIBRATION_FIELDS`).

    Returns
    -------
    table : pandas.DataFrame
        One row per (model, split); columns ``model``, ``split``, ``lpd``, ``coverage_50``,
        ``coverage_90``, ``coverage_50_mahal``, ``coverage_90_mahal`` (nominal 0.5 and 0.9),
        ``pit_tails`` (the PIT's mass in its outer two bins, 0.2 when calibrated), ``pit_ks``
        (its KS distance from the uniform) and ``sharpness``.
    """
    import pandas as pd

    df = pd.DataFrame(rows)
    df["pit_tails"] = [h[0] + h[-1] for h in df["pit_hist"]]
    return df[["model", "split", "lpd", *CALIBRATION_FIELDS[:4], "pit_tails", "pit_ks", "sharpness"]]


def comparison_table(rows):
    """The rows of :func:`compare_models` as a pandas DataFrame (for notebooks).

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    table : pandas.DataFrame
        Columns ``model``, ``split``, ``lpd``, ``lpd_mcse``, ``pareto_k_max``, coverages,
        ``sharpness`` and the fit diagnostics.
    """
    import pandas as pd

    cols = ["model", "split", "lpd", "lpd_mcse", "pareto_k_max", "coverage_1sd", "coverage_2sd", "sharpness",
            "rhat_max", "ess_bulk_min", "divergences", "fit_seconds"]
    return pd.DataFrame(rows)[cols]


#: A model is the best held out only by more than this many Monte Carlo standard errors of the lpd gap.
BEST_MARGIN_SE = 2.0


def fits_converged(row) -> bool:
    """Whether a comparison row's fits pass R-hat <= RHAT_MAX, bulk ESS >= ESS_MIN and no divergence
    in every fold (a plug-in model, with no fit, passes).

    Parameters
    ----------
    row : dict
        A row of :func:`compare_models`.

    Returns
    -------
    converged : bool
    """
    if row.get("rhat_max") is None:
        return True
    return bool(row["rhat_max"] <= RHAT_MAX and row["ess_bulk_min"] >= ESS_MIN and row["divergences"] == 0)


def best_model(rows, split: str = "lodo") -> dict:
    """The model with the highest lpd on ``split`` among those whose fits converged, and whether it is
    clearly the best.

    Rule (fixed before the data): a model whose fits fail their diagnostics (:func:`fits_converged`)
    is never named; among the others the top model is the best when its lpd exceeds the runner-up's
    by more than :data:`BEST_MARGIN_SE` Monte Carlo standard errors of the gap (the two errors in
    quadrature) and neither estimate has a Pareto k above
    :data:`cuebench.models.bayesian.bayes.PARETO_K_MAX` (a mean carried by a few draws).

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`compare_models`; at least two converged models on ``split``.
    split : str, default="lodo"

    Returns
    -------
    dict
        ``best`` (None unless clearly best), ``top``, ``runner_up``, ``gap`` (nats), ``gap_mcse``,
        ``pareto_k_max`` (of the two; None for plug-in models) and ``not_converged`` (the models left out).
    """
    on_split = [r for r in rows if r["split"] == split]
    left_out = [r["model"] for r in on_split if not fits_converged(r)]
    rows = sorted((r for r in on_split if fits_converged(r)), key=lambda r: -r["lpd"])
    if len(rows) < 2:
        raise CuebenchError(f"best model: need at least two converged models on split {split!r}, got {len(rows)}")
    top, second = rows[0], rows[1]
    gap = top["lpd"] - second["lpd"]
    se = float(np.hypot(top["lpd_mcse"], second["lpd_mcse"]))
    ks = [r["pareto_k_max"] for r in (top, second) if r["pareto_k_max"] is not None]
    k = max(ks) if ks else None
    clear = gap > BEST_MARGIN_SE * se and (k is None or k <= PARETO_K_MAX)
    return {"best": top["model"] if clear else None, "top": top["model"], "runner_up": second["model"],
            "gap": float(gap), "gap_mcse": se, "pareto_k_max": k, "not_converged": left_out}


def session_envelope(x, mean, cov, cue, time, model: str = "(a) generic", calibrated: CuePrior | None = None,
                     traces=None, part: str = "all", **fit_kwargs):
    """What reproduction needs from one cue model: scaled GMR covariances.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D)
    cue : ndarray of shape (demo, frame, time)
    time : ndarray of shape (time,)
    model : "alpha estimated", "(a) generic" or "(a) calibrated"
    calibrated : CuePrior for "(a) calibrated"
    traces : dict of cue name -> ndarray, optional, for Eq. 3's product-of-means cue at reproduction
    part : "all" (cue, intercept and smooth term: the recalibrated envelope) or
        "cue" (only the cue's factor on top of the GMR covariance, like Eq. 3)
    **fit_kwargs
        For :func:`cuebench.models.bayesian.bayes.fit_envelope`.

    Returns
    -------
    scale2 : ndarray of shape (frame, time)
        Posterior-mean variance factor (replaces Eq. 3's).
    cov' : ndarray of shape (frame, time, D, D)
    fit : EnvelopeFit
    """
    if model not in ("alpha estimated", "(a) generic", "(a) calibrated"):
        raise CuebenchError(f"model: 'alpha estimated', '(a) generic' or '(a) calibrated', got {model!r}")
    if model == "(a) calibrated" and calibrated is None:
        raise CuebenchError("model '(a) calibrated' needs a calibrated CuePrior")
    joint = joint_cue(_check_traces(traces, x.shape[0], cue.shape[2], cue.shape[1])) if traces is not None else None
    fitter = cue_models.make(_LETTER.get(model, model), cue_prior=calibrated, fit_kwargs=fit_kwargs, part=part)
    fitted = fitter(cue_models.Session(x, mean, cov, cue, time, joint=joint))
    return fitted.scale, fitted.envelope()[1], fitted.fit
