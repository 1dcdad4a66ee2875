"""Held-out comparison of the cue models (issue 6): Eq. 3 against models (a)-(d).

Scored by whole demonstrations (time steps are not exchangeable): exact
leave-one-demonstration-out refits, where each fold refits the GMM (K by BIC),
the GMR envelopes and every cue model on the other demonstrations and scores the
held-out one. Per model the table gives

* ``lpd``: log predictive density of the held-out demonstration's whole path in
  the object frames, ``log p(x_d | others)`` in nats, summed over folds (Bayesian
  models: log of the posterior-mean density of the whole demonstration; plug-in
  models: the Gaussian's density);
* ``coverage_1sd`` / ``coverage_2sd``: fraction of held-out coordinates inside the
  1- and 2-sigma envelopes (nominal 0.683 and 0.954), with the reproduction's
  envelope ``s^2(j, t) Sigma_jt``;
* ``sharpness``: mean envelope half-width ``sqrt(s^2 Sigma_ii)`` (units of x);
* the worst convergence diagnostics over the folds' fits.

Every prediction is the envelope reproduction would use: the cue entering it is
the training demonstrations' average (frame, time), or Eq. 3's product of means
when ``p_gaze``/``p_speech`` are given.
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp, ndtr

from .bayes import (
    ALPHA_ESTIMATED,
    MODEL_A,
    CuePrior,
    EnvelopeSpec,
    envelope_logpdf,
    fit_envelope,
    predictive_log_density,
    prepare,
)
from .bayes_niw import niw_envelope
from .checks import as_float_array, check_probability
from .data import object_names
from .errors import CuebenchError
from .frames import Frame
from .fusion import apply_alpha, joint_cue
from .gmm import GMM

MODELS = ("no cues", "alpha 0.5", "alpha estimated", "(a) generic", "(a) calibrated", "(b) NIW", "(d) shape")


def session_arrays(ds, objects=None):
    """The arrays these models take, from an annotated demonstration set.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set (``cuebench.models.data`` format) with ``p_gaze`` and ``p_speech``.
    objects : sequence of str, optional
        Object frames in order (default: the set's objects).

    Returns
    -------
    dict with ``x`` (demo, frame, time, 3) hand in each object's frame (the
    object's initial pose in that demonstration), ``cue`` (demo, frame, time) =
    ``p_gaze[..., obj] * p_speech``, ``time`` (time,), ``p_gaze`` (demo, time, frame)
    and ``p_speech`` (demo, time), ``objects``.
    """
    for name in ("hand", "p_gaze", "p_speech"):
        if name not in ds:
            raise CuebenchError(f"demonstration set: missing variable '{name}'")
    names = list(objects) if objects is not None else object_names(ds)
    pg = ds["p_gaze"].transpose("demo", "time", "object")
    stored = [str(o) for o in pg["object"].values] if "object" in pg.coords else object_names(ds)
    missing = [o for o in names if o not in stored or f"position_{o}" not in ds]
    if missing:
        raise CuebenchError(f"objects: {missing} not in the set (it has {stored})")
    hand = ds["hand"].transpose("demo", "time", "space").values
    x = np.stack([np.stack([Frame.from_pose(ds[f"position_{o}"].values[d], float(ds[f"yaw_{o}"].values[d]))
                            .to_local(hand[d]) for o in names]) for d in range(hand.shape[0])])
    pg = check_probability(pg.values[..., [stored.index(o) for o in names]], "p_gaze")
    ps = check_probability(ds["p_speech"].transpose("demo", "time").values, "p_speech")
    cue = np.moveaxis(pg * ps[..., None], -1, 1)
    return {"x": x, "cue": cue, "time": np.asarray(ds["time"].values, float), "p_gaze": pg, "p_speech": ps,
            "objects": names}


def gmr_envelope(x, time, k_range=range(2, 8), covariance: str = "paper", random_state: int = 0):
    """Per-frame GMM on all demonstrations' (t, x), K by BIC, and its GMR envelope.

    Parameters
    ----------
    x : array (demo, frame, time, D); time : array (time,)

    Returns
    -------
    mean : (frame, time, D), cov : (frame, time, D, D), ks : list of K per frame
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
    """Coverage at 1 and 2 sigma and sharpness of Gaussian envelopes on test paths.

    x_test : (demo, frame, time, D); mean : (frame, time, D); cov : (frame, time, D, D).
    """
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))                      # (J, T, D)
    u = np.abs(x_test - mean[None]) / sd[None]
    return {"coverage_1sd": float((u <= 1).mean()), "coverage_2sd": float((u <= 2).mean()),
            "sharpness": float(sd.mean()), "pit_mean": float(ndtr((x_test - mean[None]) / sd[None]).mean())}


def _plugin(x_test, cue_test, mean, cov, time):
    test = prepare(x_test, mean, cov, cue_test, time, min_demos=1)
    lp = envelope_logpdf(test, 1.0).sum(axis=(1, 2))                         # (demo,)
    return lp, envelope_scores(x_test, mean, cov)


def _diag_of(fit):
    d = fit.diagnostics()
    return {"rhat_max": d["rhat_max"], "ess_bulk_min": d["ess_bulk_min"], "divergences": d["divergences"],
            "fit_seconds": fit.seconds}


def compare_models(x, time, cue, calibrated: CuePrior | None = None, models=MODELS, p_gaze=None,
                   p_speech=None, k_range=range(2, 8), covariance: str = "paper", fit_kwargs=None,
                   niw_kwargs=None, test=None, seed: int = 0, shape_prior=None, shape_draws: int = 400):
    """Leave-one-demonstration-out comparison table of the cue models.

    Parameters
    ----------
    x : array (demo, frame, time, D)
        One session's demonstrations in each object frame (at least 3).
    time : array (time,)
    cue : array (demo, frame, time)
        Joint cue per demonstration, in [0, 1].
    calibrated : CuePrior, optional
        From :func:`cuebench.models.bayes.calibrate`; needed for "(a) calibrated".
    models : subset of :data:`MODELS`
    shape_prior : cuebench.models.bayes_shape.ShapePrior, optional
        Needed for "(d) shape": its ``b`` draws give the predictive mixture
        ``log mean_s N(x; mu, exp(2 b_s cbar) Sigma)`` (``shape_draws`` of them,
        evenly thinned); coverage and sharpness use the posterior-mean factor, as
        reproduction does.
    p_gaze : array (demo, time, frame), p_speech : array (demo, time), optional
        When given, Eq. 3's rows use the paper's product of demonstration means.
    k_range, covariance : GMM / GMR settings (BIC per fold).
    fit_kwargs : dict passed to :func:`cuebench.models.bayes.fit_envelope` (draws, tune, chains...).
    niw_kwargs : dict passed to :class:`cuebench.models.bayes_niw.CueNIWGMM`.
    test : (x_test, cue_test), optional
        Held-out demonstrations of another teacher (e.g. an expert): scored by models
        fitted on all of ``x`` (rows with ``split="test"``).

    Returns
    -------
    list of dict, one per (model, split): ``model``, ``split`` ("lodo" or "test"),
    ``lpd`` (sum over held-out demonstrations), ``lpd_per_demo`` (list),
    ``coverage_1sd``, ``coverage_2sd``, ``sharpness``, ``rhat_max``, ``ess_bulk_min``,
    ``divergences``, ``fit_seconds``. ``pandas.DataFrame(rows)`` shows it.
    """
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
        raise CuebenchError("models: '(a) calibrated' needs a calibrated CuePrior (cuebench.models.bayes.calibrate)")
    if "(d) shape" in models and shape_prior is None:
        raise CuebenchError("models: '(d) shape' needs a ShapePrior (cuebench.models.bayes_shape.calibrate_shape)")
    if "(d) shape" in models and int(shape_draws) < 1:
        raise CuebenchError(f"shape_draws: need at least 1 draw, got {shape_draws}")
    if (p_gaze is None) != (p_speech is None):
        raise CuebenchError("p_gaze and p_speech: give both or neither")
    if p_gaze is not None:
        p_gaze = as_float_array(p_gaze, "p_gaze", shape=(n, T, J))
        p_speech = as_float_array(p_speech, "p_speech", shape=(n, T))
    fit_kwargs = dict(fit_kwargs or {})
    fit_kwargs.setdefault("seed", seed)
    fit_kwargs.setdefault("predictive", 0)
    niw_kwargs = dict(niw_kwargs or {})

    splits = [("lodo", [d], [i for i in range(n) if i != d]) for d in range(n)]
    if test is not None:
        xt = as_float_array(test[0], "test x", ndim=4)
        if xt.shape[1:] != (J, T, D):
            raise CuebenchError(f"test x: expected (demo, {J}, {T}, {D}), got {xt.shape}")
        ct = check_probability(as_float_array(test[1], "test cue", shape=xt.shape[:3]), "test cue")
    acc = {}
    for split, held, train in splits + ([("test", None, list(range(n)))] if test is not None else []):
        mean, cov, ks = gmr_envelope(x[train], time, k_range, covariance, seed)
        x_te, c_te = (x[held], cue[held]) if held is not None else (xt, ct)
        if p_gaze is not None:
            joint = joint_cue(p_gaze[train], p_speech[train])                  # (time, frame)
        else:
            joint = cue[train].mean(0).T
        train_data = prepare(x[train], mean, cov, cue[train], time)
        test_data = prepare(x_te, mean, cov, c_te, time, min_demos=1)
        for name in models:
            extra = {}
            if name == "no cues":
                lp, sc = _plugin(x_te, c_te, mean, cov, time)
            elif name == "alpha 0.5":
                cov_a = apply_alpha(cov, joint, 0.5)
                lp, sc = _plugin(x_te, c_te, mean, cov_a, time)
            elif name == "(b) NIW":
                k = int(round(np.median(ks)))
                m_b, c_b, _ = niw_envelope(x[train], time, cue[train], n_components=k,
                                           covariance=covariance, random_state=seed, **niw_kwargs)
                lp, sc = _plugin(x_te, c_te, m_b, c_b, time)
            elif name == "(d) shape":
                b = np.asarray(shape_prior.b_draws, float).ravel()
                b = b[np.linspace(0, b.size - 1, min(int(shape_draws), b.size)).astype(int)]
                s2 = np.exp(2.0 * b[:, None, None] * joint.T[None])             # (S, frame, time)
                lps = envelope_logpdf(test_data, s2[:, None]).sum(axis=(2, 3))  # (S, demo)
                lp = logsumexp(lps, axis=0) - np.log(lps.shape[0])
                sc = envelope_scores(x_te, mean, cov * shape_prior.factor(joint.T)[..., None, None])
            else:
                spec = ALPHA_ESTIMATED if name == "alpha estimated" else MODEL_A
                prior = calibrated if name == "(a) calibrated" else CuePrior()
                fit = fit_envelope(train_data, spec, prior, **fit_kwargs)
                lp = predictive_log_density(fit, test_data, cue=joint.T)
                s2 = fit.covariance_scale(joint.T)
                sc = envelope_scores(x_te, mean, cov * s2[..., None, None])
                extra = _diag_of(fit)
            key = (name, split)
            a = acc.setdefault(key, {"lp": [], "sc": [], "diag": []})
            a["lp"].extend(np.atleast_1d(lp).tolist())
            a["sc"].append((sc, len(np.atleast_1d(lp))))
            if extra:
                a["diag"].append(extra)
    rows = []
    for (name, split), a in acc.items():
        w = np.array([k for _, k in a["sc"]], float)
        row = {"model": name, "split": split, "lpd": float(np.sum(a["lp"])),
               "lpd_per_demo": [float(v) for v in a["lp"]]}
        for key in ("coverage_1sd", "coverage_2sd", "sharpness", "pit_mean"):
            row[key] = float(np.average([s[key] for s, _ in a["sc"]], weights=w))
        if a["diag"]:
            row.update({"rhat_max": max(d["rhat_max"] for d in a["diag"]),
                        "ess_bulk_min": min(d["ess_bulk_min"] for d in a["diag"]),
                        "divergences": int(sum(d["divergences"] for d in a["diag"])),
                        "fit_seconds": float(sum(d["fit_seconds"] for d in a["diag"]))})
        else:
            row.update({"rhat_max": None, "ess_bulk_min": None, "divergences": None, "fit_seconds": 0.0})
        rows.append(row)
    return rows


def comparison_table(rows):
    """The rows of :func:`compare_models` as a pandas DataFrame (for notebooks)."""
    import pandas as pd

    cols = ["model", "split", "lpd", "coverage_1sd", "coverage_2sd", "sharpness", "rhat_max",
            "ess_bulk_min", "divergences", "fit_seconds"]
    return pd.DataFrame(rows)[cols]


def session_envelope(x, mean, cov, cue, time, model: str = "(a) generic", calibrated: CuePrior | None = None,
                     p_gaze=None, p_speech=None, part: str = "all", **fit_kwargs):
    """What reproduction needs from one cue model: scaled GMR covariances.

    Parameters
    ----------
    x : (demo, frame, time, D); mean : (frame, time, D); cov : (frame, time, D, D);
    cue : (demo, frame, time); time : (time,)
    model : "alpha estimated", "(a) generic" or "(a) calibrated"
    calibrated : CuePrior for "(a) calibrated"
    p_gaze, p_speech : optional, for Eq. 3's product-of-means cue at reproduction
    part : "all" (cue, intercept and smooth term: the recalibrated envelope) or
        "cue" (only the cue's factor on top of the GMR covariance, like Eq. 3)

    Returns
    -------
    scale2 : (frame, time)   posterior-mean variance factor (replaces Eq. 3's)
    cov' : (frame, time, D, D)
    fit : EnvelopeFit (idata, diagnostics(), save())
    """
    if model not in ("alpha estimated", "(a) generic", "(a) calibrated"):
        raise CuebenchError(f"model: 'alpha estimated', '(a) generic' or '(a) calibrated', got {model!r}")
    if model == "(a) calibrated" and calibrated is None:
        raise CuebenchError("model '(a) calibrated' needs a calibrated CuePrior")
    data = prepare(x, mean, cov, cue, time)
    spec: EnvelopeSpec = ALPHA_ESTIMATED if model == "alpha estimated" else MODEL_A
    fit = fit_envelope(data, spec, calibrated if model == "(a) calibrated" else CuePrior(), **fit_kwargs)
    cbar = None
    if p_gaze is not None:
        cbar = joint_cue(p_gaze, p_speech).T
    s2 = fit.covariance_scale(cbar, part=part)
    return s2, data.cov * s2[..., None, None], fit
