"""Bayesian cue priors for reproduction: demonstrations + skill model -> covariance scale.

Wires :mod:`cuebench.models.bayesian.bayes` (envelope models (a) and (c)) and :mod:`cuebench.models.bayesian.bayes_niw`
(model (b)) into :func:`cuebench.sim.loop.reproduce.plan` (``priors="bayes"``): each returns a
variance factor per object frame and time step that replaces Eq. 3's
``1 - alpha pbar^G pbar^S``.

* ``"a"``: hierarchical envelope model with the generic prior on the cue coefficient.
* ``"c"``: the same with the prior calibrated across expert sessions (model (c));
  the calibration is built once into ``data/processed/cue_prior.json`` (plain JSON;
  its InferenceData beside it as NetCDF) by :func:`ensure_calibration`.
* ``"b"``: Normal-inverse-Wishart cue-informed GMM components (MAP-EM), whose GMR
  covariances divided by the plain GMR's give the factor.
* ``"d"``: the cue-tightness relation learned across expert sessions from the shape
  of their envelopes (:mod:`cuebench.models.bayesian.bayes_shape`); the factor ``E[exp(2 b cbar)]``
  multiplies the new session's GMR covariances (``data/processed/shape_prior.json``).
* ``"trust"``: model (d) weighted by the session's trust ``w`` in its cues, learned from the
  session's own envelope (:mod:`cuebench.models.bayesian.bayes_trust`); its Beta prior on ``w`` is learned
  across a population of teachers with reliable and faulty cues (``data/processed/trust_prior.json``).
"""
from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import xarray as xr
from cuebench.models.bayesian import cue_models
from cuebench.models.bayesian.bayes import CuePrior, calibrate, prepare
from cuebench.models.bayesian.bayes_shape import (
    ShapePrior,
    ShapeSession,
    calibrate_shape,
    save_calibration,
)
from cuebench.models.bayesian.bayes_trust import TrustPrior, calibrate_trust, posterior_trust
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import cue_traces, joint_cue
from cuebench.models.mixtures.skill import SkillModel, frame_data
from cuebench.sim.cores import available_cores
from cuebench.sim.derived import Derived, RefusedBuild, ensure, source_digest
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.detector import DETECTOR
from cuebench.sim.teacher.sessions import session_demos

CALIBRATION_IDATA = "cue_calibration.nc"
SHAPE_IDATA = "shape_calibration.nc"
CALIBRATION_SEEDS = (101, 102, 103)
SHAPE_SEEDS = (101, 102, 103, 104, 105, 106)
CALIBRATION_STRIDE = 8    # model (d) thins its envelope to every 10th step for the same reason
MODELS = tuple(cue_models.CUE_MODELS)
#: Models reproduction can use: the registry's letters, and ``"trust"`` (reproduction only: it has no
#: held-out density in :mod:`cuebench.models.bayesian.bayes_compare`).
REPRODUCTION_MODELS = MODELS + ("trust",)
#: Default for ``--priors bayes``: chosen on development sessions only (``DEFAULT_BAYES_MODEL`` in
#: :mod:`cuebench.sim.loop.protocol`, which records how; a test keeps the two equal).
DEFAULT_MODEL = "d"


def envelope_inputs(ds: xr.Dataset, model: SkillModel):
    """Arrays for :func:`cuebench.models.bayesian.bayes.prepare`: x (demo, frame, time, 3), GMR mean/cov per frame, cue, time."""
    _, cue = cue_traces(ds, model.objects_)
    x = np.stack([frame_data(ds, o) for o in model.objects_], axis=1)
    mean, cov = model.local()
    return x, mean, cov, cue, ds["time"].values


#: Code whose changes change the calibrations: everything that makes and encodes an expert session.
CALIBRATION_CODE = ("models", "sim/robot", "sim/world", "sim/teacher", "sim/loop/reproduce.py",
                    "sim/loop/bayes_priors.py", "sim/loop/run_cache.py")


def _progress(msg: str) -> None:
    """One progress line on stderr (builds take minutes)."""
    print(f"data: {msg}", file=sys.stderr, flush=True)


#: NUTS settings tried in turn for a calibration: the default, then longer tuning and smaller steps.
#: (draws, tune, target_accept): R-hat of these fits sits near 1.01, and more draws are what lowers it.
CALIBRATION_ATTEMPTS = ((1000, 1000, 0.99), (2000, 1000, 0.995))
#: Model (c)'s calibration (four chains, non-centred session effects): 0.95 first, then smaller steps.
CUE_PRIOR_ATTEMPTS = ((1000, 1000, 0.95), (2000, 1000, 0.99))


def convergence_problem(diag: dict) -> str | None:
    """Why a calibration's fit may not be used (R-hat > 1.01 or any divergence), or None."""
    problems = []
    if not diag.get("rhat_max", np.inf) <= 1.01:
        problems.append(f"R-hat {diag.get('rhat_max')} > 1.01")
    if int(diag.get("divergences", 1)) > 0:
        problems.append(f"{diag.get('divergences')} divergences")
    return "; ".join(problems) or None


def _gated(name: str, fit, diagnostics_of, attempts=CALIBRATION_ATTEMPTS):
    """``fit(draws, tune, target_accept)`` with each of ``attempts`` until it converges; else refuse.

    The refusal is a :class:`cuebench.sim.derived.RefusedBuild`: recorded beside the file, so the same inputs
    are not refitted on every use (``--force`` retries).
    """
    for k, (draws, tune, acc) in enumerate(attempts, 1):
        _progress(f"{name}: NUTS over the sessions ({draws} draws after {tune}, target_accept {acc})")
        result = fit(draws, tune, acc)
        why = convergence_problem(diagnostics_of(result))
        if why is None:
            return result
        _progress(f"{name}: not converged ({why})" + ("; refitting" if k < len(attempts) else ""))
    raise RefusedBuild(f"{name}: the calibration did not converge ({why}) after {len(attempts)} "
                       "attempts; refusing to use it")


def _check_stride(stride):
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise CuebenchError(f"stride: expected a positive integer, got {stride!r}")
    return int(stride)


def build_calibration(path, seeds=CALIBRATION_SEEDS, n_demos: int = 6, stride: int = CALIBRATION_STRIDE):
    """Model (c): calibrate the cue coefficient over expert sessions; save the prior (JSON) and idata (NetCDF).

    Every ``stride``-th time step enters the fit: residuals are smooth in time, so the
    full grid mostly adds correlated copies (which make the posterior of ``b`` too
    narrow, see :mod:`cuebench.models.bayesian.bayes`) and sampling time, which grows with the steps
    kept (stride 8 keeps 25 of 200 steps per demonstration and frame).
    """
    k = _check_stride(stride)
    path = Path(path)
    sessions = []
    for i, s in enumerate(seeds, 1):
        ds = session_demos("expert", n_demos, int(s), cues=True)
        x, mean, cov, cue, t = envelope_inputs(ds, learn(ds, random_state=int(s)))
        sessions.append(prepare(x[:, :, ::k], mean[:, ::k], cov[:, ::k], cue[:, :, ::k], t[::k]))
        _progress(f"cue_prior: expert session {i}/{len(seeds)} (seed {s}) encoded")

    def fit(draws, tune, acc):
        return calibrate(sessions, seed=0, draws=draws, tune=tune, target_accept=acc, cores=available_cores(),
                         source=f"expert sessions {list(seeds)}")

    cal = _gated("cue_prior", fit, lambda c: c.prior.extra["diagnostics"], attempts=CUE_PRIOR_ATTEMPTS)
    cal.save(idata_path=path.with_name(CALIBRATION_IDATA), prior_path=path)


def build_shape_prior(path, seeds=SHAPE_SEEDS, n_demos: int = 6, cues=None, idata_name=None):
    """Model (d): learn the envelope shape against the cues over expert sessions; save prior (JSON) and idata.

    ``cues``: the registered cues whose N-cue product is the joint cue (default gaze and speech).
    ``idata_name``: the InferenceData's file name beside ``path`` (default by the cue set).
    """
    path = Path(path)
    sessions = []
    for i, s in enumerate(seeds, 1):
        ds = session_demos("expert", n_demos, int(s), cues=True if cues is None else tuple(cues))
        model = learn(ds, random_state=int(s))
        sessions.append(ShapeSession.from_envelope(model.local()[1], model.joint_cue().T))
        _progress(f"{path.stem}: expert session {i}/{len(seeds)} (seed {s}) encoded")
    prior, idata_data, _ = _gated(path.stem, lambda draws, tune, acc: calibrate_shape(
        sessions, seed=0, draws=draws, tune=tune, target_accept=acc, cores=available_cores()),
                             lambda res: res[2])
    idata = path.with_name(idata_name or (SHAPE_IDATA if cues is None else f"shape_calibration_{'_'.join(cues)}.nc"))
    save_calibration(prior, idata_data, path, idata)


def tpgmm_shape_sessions(seeds=SHAPE_SEEDS, n_demos: int = 6, learn_skill=None) -> list:
    """Model (d)'s calibration data from TP-GMM fits of the same expert sessions.

    Per session, object frame and component: ``y`` the component's log spread given time
    (:meth:`cuebench.models.mixtures.tpgmm.TPGMMSkill.component_spread`) relative to the frame's median over
    components, and ``c`` the session's joint cue at the component's time centre. Calibrating
    :func:`cuebench.models.bayesian.bayes_shape.calibrate_shape` on them asks whether the cue-tightness
    relation learned on the paper's GMR envelopes also holds for TP-GMM's components.
    ``learn_skill(ds, seed)`` fits the TP-GMM (default :func:`cuebench.sim.loop.methods.learn_tpgmm`).
    """
    from cuebench.sim.loop.methods import learn_tpgmm

    learn_skill = learn_skill or learn_tpgmm
    sessions = []
    for s in seeds:
        ds = session_demos("expert", n_demos, int(s), cues=True)
        skill = learn_skill(ds, int(s))
        log_sd, centres = skill.component_spread()
        traces, _ = cue_traces(ds, skill.objects_)
        joint = joint_cue(traces)                                                 # (time, object)
        c = np.stack([np.interp(centres, ds["time"].values, joint[:, j]) for j in range(joint.shape[1])])
        sessions.append(ShapeSession(log_sd - np.median(log_sd, axis=1, keepdims=True), c))
    return sessions


CUE_PRIOR = Derived(
    "cue_prior", "cue_prior.json", build=build_calibration, check=lambda p: CuePrior.load(p),
    inputs=lambda: {"seeds": list(CALIBRATION_SEEDS), "n_demos": 6, "stride": CALIBRATION_STRIDE,
                    "code_sha256": source_digest(CALIBRATION_CODE), "speech_detector": DETECTOR.key()["sha256"]},
    description="model (c): residual cue coefficient calibrated across 3 expert sessions (PyMC NUTS)",
    companions=(CALIBRATION_IDATA,), needs=("speech_detector",),   # the sessions' cue traces
    expected_s=91)
SHAPE_PRIOR = Derived(
    "shape_prior", "shape_prior.json", build=build_shape_prior, check=lambda p: ShapePrior.load(p),
    inputs=lambda: {"seeds": list(SHAPE_SEEDS), "n_demos": 6, "code_sha256": source_digest(CALIBRATION_CODE),
                    "speech_detector": DETECTOR.key()["sha256"]},   # what its needs= names: the cue traces
    description="model (d): cue-tightness relation learned across 6 expert sessions (PyMC NUTS)",
    companions=(SHAPE_IDATA,), needs=("speech_detector",), expected_s=70)


#: The cues of model (d)'s stored calibration (:data:`SHAPE_PRIOR`): :func:`cuebench.sim.teacher.cues.annotate`'s default.
DEFAULT_CUES = ("gaze", "speech")


def cue_set(cues) -> tuple | None:
    """``None`` for the default cues (or ``None``), else the registered cue names as a tuple (checked)."""
    from cuebench.sim.teacher.cue_sources import parse_cues

    if cues is None:
        return None
    names = parse_cues(",".join(cues) if not isinstance(cues, str) else cues)
    return None if names == DEFAULT_CUES else names


@functools.lru_cache(maxsize=None)
def shape_prior_for(cues) -> Derived:
    """Model (d)'s calibration for another set of cues: the same sessions, model and sampler as
    :data:`SHAPE_PRIOR`, the joint cue being the N-cue product of ``cues`` (a tuple of names)."""
    names = cue_set(cues)
    if names is None:
        return SHAPE_PRIOR
    tag = "_".join(names)
    return Derived(
        f"shape_prior_{tag}", f"shape_prior_{tag}.json", check=lambda p: ShapePrior.load(p),
        build=lambda path: build_shape_prior(path, cues=names),
        inputs=lambda: {**SHAPE_PRIOR.inputs(), "cues": list(names)},
        description=f"model (d) with the cues {', '.join(names)}: cue-tightness relation learned across "
                    f"{len(SHAPE_SEEDS)} expert sessions (PyMC NUTS)",
        companions=(f"shape_calibration_{tag}.nc",), needs=("speech_detector",), expected_s=SHAPE_PRIOR.expected_s)
#: The trust calibration's population of teachers, (teacher, cue fault) per session on seeds
#: :data:`TRUST_SEEDS` (neither development nor evaluation sessions of :mod:`cuebench.sim.loop.protocol`):
#: each teacher with right cues twice, the gaze swapped to the other object once and both cue traces
#: late by half the demonstration once (the session's cue fault, :mod:`cuebench.sim.teacher.faults`). A prior
#: learned on expert sessions alone sits at full trust; this population gives faulty cues half its sessions.
TRUST_POPULATION = tuple((t, f) for t in ("expert", "graded", "naive") for f in ("none", "none", "swap-gaze", "shift"))
TRUST_SEEDS = tuple(range(201, 201 + len(TRUST_POPULATION)))
TRUST_DEMOS = 5


def trust_shape_session(model: SkillModel) -> ShapeSession:
    """A session's envelope shape against its joint cue, as model (d) and model (t) read it."""
    return ShapeSession.from_envelope(model.local()[1], model.joint_cue().T)


def build_trust_prior(path, population=TRUST_POPULATION, seeds=TRUST_SEEDS, n_demos: int = TRUST_DEMOS):
    """Model (t): the trust prior learned across a population of reliable and faulty teachers; saved as JSON."""
    from cuebench.sim.teacher.sessions import session_demos

    sessions, labels = [], []
    for i, (s, (teacher, fault)) in enumerate(zip(seeds, population), 1):
        ds = session_demos(teacher, n_demos, int(s), cues=True, cue_fault=fault)
        sessions.append(trust_shape_session(learn(ds, random_state=int(s))))
        labels.append(f"{teacher}/{fault}/{s}")
        _progress(f"trust_prior: session {i}/{len(seeds)} ({teacher}, cue fault {fault}) encoded")
    _progress("trust_prior: NUTS over the population")
    try:
        prior = calibrate_trust(sessions, seed=0, cores=available_cores(), labels=labels)
    except CuebenchError as exc:    # not converged: recorded, so the same inputs are not refitted on every use
        raise RefusedBuild(f"trust_prior: {exc}") from None
    prior.save(path)


def converged_prior(name: str, prior):
    """A loaded calibration, refused when its recorded fit failed the convergence gate."""
    record = prior.extra if isinstance(prior, CuePrior) else prior.summary
    diag = (record or {}).get("diagnostics")
    why = convergence_problem(diag) if diag else "no convergence diagnostics recorded"
    if why:
        raise CuebenchError(f"{name}: the stored calibration did not converge ({why}); rebuild it with "
                            "`python -m cuebench.sim.workbench.build_data --force`")
    return prior


def ensure_calibration(path=None, force: bool = False, stride: int = CALIBRATION_STRIDE) -> CuePrior:
    """Model (c)'s calibrated prior, built first when missing, stale or unreadable."""
    if _check_stride(stride) != CALIBRATION_STRIDE:   # another stride is another derivative: build it here
        path = Path(path) if path is not None else CUE_PRIOR.path.with_name(f"cue_prior_stride{stride}.json")
        build_calibration(path, stride=stride)
        return CuePrior.load(path)
    return converged_prior("cue_prior", CuePrior.load(ensure(CUE_PRIOR, path, force=force)))


TRUST_PRIOR = Derived(
    "trust_prior", "trust_prior.json", build=build_trust_prior, check=lambda p: TrustPrior.load(p),
    inputs=lambda: {"population": [list(p) for p in TRUST_POPULATION], "seeds": list(TRUST_SEEDS),
                    "n_demos": TRUST_DEMOS, "code_sha256": source_digest(CALIBRATION_CODE + ("sim/teacher/faults.py",)),
                    "speech_detector": DETECTOR.key()["sha256"]},
    description="model (t): slopes of envelope shape on cue across 12 reliable and faulty teachers (PyMC NUTS)",
    needs=("speech_detector",), expected_s=120)


def ensure_trust_prior(path=None, force: bool = False) -> TrustPrior:
    """Model (t)'s trust prior learned across a population of teachers, built first when missing or stale."""
    return TrustPrior.load(ensure(TRUST_PRIOR, path, force=force))


def ensure_shape_prior(path=None, force: bool = False, cues=None) -> ShapePrior:
    """Model (d)'s prior learned across expert sessions, built first when missing, stale or unreadable.

    ``cues``: the cue set whose joint cue it relates to the envelope (default gaze and speech,
    :data:`SHAPE_PRIOR`); another set has a calibration of its own (:func:`shape_prior_for`).
    """
    derived = shape_prior_for(cue_set(cues))
    return converged_prior(derived.name, ShapePrior.load(ensure(derived, path, force=force)))


def calibration_idata_path(which: str) -> Path:
    """The InferenceData (NetCDF) of a calibration: ``"c"`` or ``"d"``."""
    return {"c": CUE_PRIOR.path.with_name(CALIBRATION_IDATA), "d": SHAPE_PRIOR.path.with_name(SHAPE_IDATA)}[which]


def covariance_scale(ds: xr.Dataset, model: SkillModel, which: str | None = None, seed: int = 0,
                     part: str = "all", shape_prior=None, cue_prior=None, point: bool = False, trust_prior=None):
    """Posterior-mean variance factor (object, time) for ``priors="bayes"``, and a JSON-ready summary.

    ``which`` is a letter of :data:`cuebench.models.bayesian.cue_models.CUE_MODELS` (default :data:`DEFAULT_MODEL`).
    ``shape_prior`` (model d) and ``cue_prior`` (model c) default to the calibrations built
    into ``processed/`` (built on first use). ``point=True`` gives the same cue-strength
    relation at the posterior mean of its parameters, without posterior uncertainty:
    ``exp(E[log factor])``, for model (d) ``exp(2 E[b] cbar)`` instead of ``E[exp(2 b cbar)]``.
    Model (b) is a MAP estimate with no posterior; its point factor is its factor. ``"trust"``
    (:func:`trust_scale`) takes ``trust_prior`` (default the built one).
    """
    which = DEFAULT_MODEL if which is None else which
    if which not in REPRODUCTION_MODELS:
        raise CuebenchError(f"bayes model: expected one of {REPRODUCTION_MODELS}, got {which!r}")
    x, mean, cov, cue, t = envelope_inputs(ds, model)   # a clear error when the set has no cue traces
    if which == "trust":
        return trust_scale(model, seed, point, shape_prior, trust_prior)
    if which == "d":
        prior = shape_prior if shape_prior is not None else ensure_shape_prior()
        session = cue_models.Session(x, mean, cov, cue, t, joint=model.joint_cue())
        scale = (prior.point_factor(session.joint.T) if point
                 else cue_models.make("d", shape_prior=prior)(session).scale)
        return scale, {"model": "d", "point": bool(point), "b_new_mean": prior.summary.get("b_new_mean"),
                       "b_new_sd": prior.summary.get("b_new_sd"), "diagnostics": prior.summary.get("diagnostics")}
    if which == "b":
        K = max(g.n_components_ for g in model.frame_gmms_.values())
        session = cue_models.Session(x, mean, cov, cue, t, n_components=K, covariance=model.covariance)
        return cue_models.make("b")(session).scale, {"model": "b", "n_components": int(K)}
    prior = (cue_prior if cue_prior is not None else ensure_calibration()) if which == "c" else None
    traces, _ = cue_traces(ds, model.objects_)
    joint = joint_cue(traces)
    fitter = cue_models.make(which, cue_prior=prior, part=part,
                             fit_kwargs={"seed": int(seed), "predictive": 0, "cores": available_cores()})
    fitted = fitter(cue_models.Session(x, mean, cov, cue, t, joint=joint))
    scale = np.exp(2.0 * fitted.fit.log_scale_draws(joint.T, part).mean(axis=0)) if point else fitted.scale
    return np.asarray(scale), {"model": which, "part": part, "point": bool(point),
                               "diagnostics": fitted.fit.diagnostics(),
                               "prior": None if prior is None else prior.to_dict()}


def trust_scale(model: SkillModel, seed: int = 0, point: bool = False, shape_prior=None, trust_prior=None):
    """Model (t)'s variance factor (object, time) for one session's paper model, and a JSON-ready summary.

    The session's own envelope shape against its joint cue (:func:`trust_shape_session`) gives the
    posterior probability ``w`` that its cues are reliable (in closed form,
    :func:`cuebench.models.bayesian.bayes_trust.posterior_trust`); the factor is ``w F_d + (1 - w)`` with
    ``F_d`` model (d)'s factor (``shape_prior``, default the built one), or its point factor
    ``exp(2 E[b] cbar)`` with ``point``. ``seed`` is unused (nothing is drawn).
    """
    prior = trust_prior if trust_prior is not None else ensure_trust_prior()
    shape = shape_prior if shape_prior is not None else ensure_shape_prior()
    post = posterior_trust(trust_shape_session(model), prior)
    joint = model.joint_cue().T
    d = shape.point_factor(joint) if point else shape.factor(joint)
    w = post["w_mean"]
    return np.asarray(w * d + (1.0 - w)), {"model": "trust", "point": bool(point), **post}
