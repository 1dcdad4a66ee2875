"""Development and evaluation sessions: what is tuned where, and the values chosen.

Everything tuned (Eq. 3's ``alpha-tuned``, which Bayesian model is the default, TP-GMM's K range,
``reg_covar`` and frames) is
chosen on :data:`DEVELOPMENT_SEEDS` only; reported numbers come from sessions
derived from :data:`EVALUATION_BASE_SEED` (:func:`cuebench.sim.loop.experiment.session_seeds`),
which are disjoint from them. The chosen values are recorded as constants below,
so a run never re-tunes silently; ``python -m cuebench.sim.loop.protocol`` recomputes
them (:func:`tune_alpha`, :func:`choose_bayes_model`, :func:`compare_tpgmm_settings`,
:func:`check_cue_transfer`) and prints what it measured.

Conditions by name (``cuebench experiment --conditions``): ``none``; ``alpha`` (Eq. 3 at
``--alpha``); ``alpha-tuned`` (Eq. 3 at :data:`TUNED_ALPHA`); ``bayes`` (model
:data:`DEFAULT_BAYES_MODEL`); ``bayes-a`` .. ``bayes-d``; ``bayes-point`` (the default
model at its posterior mean, without posterior uncertainty); ``bayes-placebo`` (the
default model given the cue traces rolled in time by half the duration); ``bayes-gaze`` and
``bayes-speech`` (the default model given one cue only, the other the constant 1, which carries no
information for the product the cue models read: :func:`cuebench.sim.loop.experiment.one_cue`; for
Eq. 3 the factor of that cue stays 1 likewise; the same stored calibration); ``bayes-trust`` (model (d)
weighted by the session's learned trust in its cues, :mod:`cuebench.models.bayesian.bayes_trust`); ``tpgmm`` (TP-GMM/GMR,
:func:`cuebench.sim.loop.methods.learn_tpgmm`, no cues); ``tpgmm-bayes`` (TP-GMM whose object
frames' component covariances are scaled by the default Bayesian model's factor, which must be a
model of :data:`cuebench.sim.loop.experiment.SCALE_ANY_METHOD`); ``promp``, ``promp-via``,
``promp-oracle`` (an upper bound, told which object matters at which event) and ``dmp`` (the
movement-primitive peers of :mod:`cuebench.models.mixtures.primitives`, no cues; their hyperparameters
chosen on development sessions by :mod:`cuebench.sim.loop.primitive_tuning`).
"""
from __future__ import annotations

import argparse
import json

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import check_alpha
from cuebench.sim.loop.bayes_priors import MODELS, covariance_scale, ensure_calibration, ensure_shape_prior
from cuebench.sim.loop.evaluate import run_episode
from cuebench.sim.loop.experiment import Condition, run_experiment, session_seeds
from cuebench.sim.loop.methods import learn_paper, learn_tpgmm
from cuebench.sim.teacher.sessions import new_situations, session_demos

#: Teacher sessions used for all tuning (never reported).
DEVELOPMENT_SEEDS = tuple(range(1001, 1009))
#: Base seed of the sessions the report uses (session seeds derive from it and the session index).
EVALUATION_BASE_SEED = 2026
#: Eq. 3 weights tried for ``alpha-tuned`` (alpha must stay below 1).
ALPHA_GRID = tuple(round(a, 2) for a in np.arange(0.0, 1.0, 0.05))
#: The tuning cell: the one the workbench's question is about (a naive teacher, few demonstrations).
TUNING_CELL = {"teacher": "naive", "n_demos": 5}

#: Chosen by ``python -m cuebench.sim.loop.protocol --only alpha --sessions 8 --situations 10
#: --grid 0,0.25,0.5,0.6,0.7,0.75,0.8,0.85,0.9,0.95`` (development sessions 1001-1008, naive teacher,
#: 5 demonstrations, 80 paired episodes per alpha, the real-voice speech detector): pooled success 0.11,
#: 0.11, 0.11, 0.14, 0.15, 0.15, 0.16, 0.18, 0.19, 0.16 at those alphas. The rule picks the highest pooled
#: success (the smallest alpha on ties): 0.9.
TUNED_ALPHA = 0.9
#: Chosen by ``python -m cuebench.sim.loop.protocol --only bayes --sessions 8 --situations 10
#: --models d,b,a,c`` (the same 80 paired episodes, the real-voice detector): pooled success (d) 0.46,
#: (b) 0.11, (a) 0.13, (c) 0.13 (its calibration converged at the second attempt in that run; a model
#: whose calibration is refused is no candidate). Ties would go to the cheaper model (d, b, c, a).
DEFAULT_BAYES_MODEL = "d"

#: Model (t) (``bayes-trust``, :mod:`cuebench.models.bayesian.bayes_trust`) is measured against it but not
#: the default: ``python -m cuebench.sim.loop.trust_study --split dev --sessions 4 --situations 5``
#: (development sessions 1001-1004 x 5 situations, 5 demonstrations, the faults of
#: :mod:`cuebench.sim.teacher.faults`; pooled success none / (d) / (t)): graded, right cues 0.55 / 0.85 / 0.85,
#: gaze swapped 0.55 / 0.00 / 0.55, speech swapped 0.55 / 0.85 / 0.85, shifted 0.55 / 0.25 / 0.55, gaze off
#: 0.55 each, speech off 0.55 / 0.85 / 0.85; naive, right cues 0.05 / 0.45 / 0.45, gaze swapped 0.05 / 0.00 /
#: 0.05, speech swapped 0.05 / 0.35 / 0.35, shifted 0.05 / 0.00 / 0.05, gaze off 0.05 each, speech off 0.05 /
#: 0.35 / 0.35. (t) - none has a mean >= -0.001 under every fault ((d): -0.46 graded with the gaze swapped,
#: -0.24 shifted) and (t) - (d) with right cues -0.001 [-0.14, 0.13] (graded), 0.000 [-0.16, 0.15] (naive):
#: it wins the mean half of the degradation goal and keeps (d)'s gain. The goal's HDI half (lower end >
#: -0.08) is beyond 20 episodes per cell: with the gaze off, where every condition gives the same episodes,
#: the lower end is -0.11. So (t) is the better default by these numbers; it is not switched here because
#: ``tpgmm-bayes`` scales TP-GMM only by a factor that reads the cues alone (:data:`SCALE_ANY_METHOD` of
#: :mod:`cuebench.sim.loop.experiment`), and a switch re-runs every study.
#: TP-GMM settings compared on development sessions (:func:`compare_tpgmm_settings`): the BIC's K range,
#: EM's ``reg_covar`` and whether the fixed start frame is added. Ordered from the cheapest and
#: plainest; ties go to the earlier. The chosen values are :data:`cuebench.sim.loop.methods.TPGMM_K_RANGE`,
#: :data:`~cuebench.sim.loop.methods.TPGMM_REG_COVAR` and :data:`~cuebench.sim.loop.methods.TPGMM_START_FRAME`.
TPGMM_GRID = tuple({"k_max": k, "reg_covar": r, "start_frame": f}
                   for f in (False, True) for r in (1e-6, 1e-4) for k in (10, 15))
#: What :func:`compare_tpgmm_settings` measured, K from 2 to ``k_max`` (grid order above: K<=10 and K<=15
#: at reg 1e-6, then at reg 1e-4; the same four with the start frame), pooled success:
#: ``python -m cuebench.sim.loop.protocol --only tpgmm --sessions 8 --situations 10`` (the tuning cell,
#: naive, 5 demonstrations, development sessions 1001-1008, 80 paired episodes per setting):
#: 0.11, 0.11, 0.09, 0.09; with the start frame 0.09, 0.09, 0.06, 0.06 (all near the floor, so also)
#: ``--tpgmm-cell expert:6 --sessions 4 --situations 10`` (1001-1004, 40 episodes per setting):
#: 0.95, 0.82, 0.95, 0.03; with the start frame 0.88, 0.55, 0.17, 0.00. At reg 1e-6 the BIC took the top
#: of the range in most fits (K = 10 in 7 of 8 naive fits; 13-15 with K<=15); at reg 1e-4 and K<=10,
#: 6-8 (naive) and 9-10 (expert). Both cells rank K<=10 at reg 1e-6 without the start frame first (tied
#: with reg 1e-4 in the expert cell; ties go to the earlier setting): those are the values in
#: :mod:`cuebench.sim.loop.methods`. The start frame never helped: the robot starts from one rest pose,
#: and the start frame's tight Gaussian, multiplied with object frames that disagree, moves components
#: in time (the tutorial's product includes the time dimension).
TPGMM_CHOICE = {"k_max": 10, "reg_covar": 1e-6, "start_frame": False}
#: The two products of :data:`cuebench.models.mixtures.tpgmm.PRODUCTS` at the chosen settings (``--tpgmm-grid product``).
TPGMM_PRODUCT_GRID = tuple({**TPGMM_CHOICE, "product": p} for p in ("joint", "given-time"))
#: The grid above ran with the joint product (the tutorial's Eq. 5). On near-copies it moved components
#: in time (a naive development session: centres moved by up to 1.6 s, 3.1 s with the cue scale, so the
#: grasp fell 4-9 cm from the cylinder in 3 of 6 situations). ``--tpgmm-grid product`` then compared
#: the two products at the chosen settings, pooled success joint / given time: naive 5 demos, sessions
#: 1001-1008 x 10, ``tpgmm`` 0.11 / 0.10 (9 / 8 of 80) and (``--tpgmm-cues``) ``tpgmm-bayes`` 0.20 / 0.31
#: (16 / 25 of 80); expert 6 demos, 1001-1004 x 10, ``tpgmm`` 0.95 / 1.00 (38 / 40 of 40). Rule: one product
#: for both TP-GMM conditions (their contrast is then the cues' alone), the higher pooled success over
#: these 200 paired episodes: given time (73 against 63).
TPGMM_PRODUCT_CHOICE = "given-time"
#: ``tpgmm-bayes`` reuses model (d)'s stored relation: recalibrated on TP-GMM fits of the same six expert
#: sessions (``--only tpgmm-cue``, :func:`check_cue_transfer`), b_new = -3.05 (sd 0.54; R-hat 1.004,
#: bulk ESS 751, no divergence) against the stored -3.06 (sd 0.38), sessions' b -2.89 to -3.13 against
#: -3.04 to -3.09: the same relation, so the stored one is used (it needs no second calibration).
TPGMM_CUE_MODEL = "d"

CONDITIONS = ("none", "alpha", "alpha-tuned", "bayes", "bayes-a", "bayes-b", "bayes-c", "bayes-d",
              "bayes-point", "bayes-placebo", "bayes-gaze", "bayes-speech", "bayes-trust", "tpgmm", "tpgmm-bayes",
              "promp", "promp-via", "promp-oracle", "dmp")
_COST_ORDER = ("d", "b", "c", "a")
#: The one-cue conditions and the cue each keeps.
ONE_CUE = {"bayes-gaze": "gaze", "bayes-speech": "speech"}


def condition(name: str, alpha: float = 0.5, default_model: str = DEFAULT_BAYES_MODEL,
              tuned_alpha: float = TUNED_ALPHA) -> Condition:
    """The :class:`Condition` a name stands for (see the module docstring)."""
    if name not in CONDITIONS:
        raise CuebenchError(f"unknown condition {name!r}; known: {', '.join(CONDITIONS)}")
    if name == "none":
        return Condition(name)
    if name in ("tpgmm", "promp", "promp-via", "promp-oracle", "dmp"):
        return Condition(name, method=name)
    if name == "tpgmm-bayes":
        return Condition(name, "bayes", bayes_model=default_model, method="tpgmm")
    if name in ("alpha", "alpha-tuned"):
        return Condition(name, "alpha", check_alpha(alpha if name == "alpha" else tuned_alpha))
    if name == "bayes-trust":
        return Condition(name, "bayes", bayes_model="trust")
    which = name[-1] if name[-2:] in {f"-{m}" for m in MODELS} else default_model
    return Condition(name, "bayes", bayes_model=which, point=name == "bayes-point",
                     placebo=name == "bayes-placebo", only_cue=ONE_CUE.get(name))


def parse_conditions(text: str, alpha: float = 0.5) -> list[Condition]:
    """Comma-separated condition names -> conditions; unknown or repeated names are an error."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise CuebenchError("conditions: name at least one (e.g. none,alpha,bayes)")
    if len(set(names)) != len(names):
        raise CuebenchError(f"conditions: each name once, got {','.join(names)}")
    return [condition(n, alpha) for n in names]


def run_protocol_experiment(teacher: str, n_demos: int, conditions, n_sessions: int, n_situations: int,
                            base_seed: int = EVALUATION_BASE_SEED, alpha: float = 0.5, **kwargs):
    """:func:`run_experiment` over sessions ``0..n_sessions-1`` of ``base_seed``, with the protocol in its attrs.

    ``conditions``: :class:`Condition` objects or a comma-separated string of names (:func:`parse_conditions`).
    """
    if isinstance(conditions, str):
        conditions = parse_conditions(conditions, alpha)
    ds = run_experiment(teacher, n_demos, conditions, session_seeds(base_seed, n_sessions), n_situations, **kwargs)
    ds.attrs.update(alpha=float(alpha), alpha_tuned=float(TUNED_ALPHA), bayes_default=DEFAULT_BAYES_MODEL,
                    base_seed=int(base_seed))
    return ds


def _rates(ds) -> dict:
    return {str(c): float(ds["success"].sel(condition=c).mean()) for c in ds["condition"].values}


def _best(rates: dict, order) -> str:
    """The highest pooled success; ties go to the earliest in ``order``."""
    top = max(rates.values())
    return next(k for k in order if rates[k] == top)


def tune_alpha(n_sessions: int = 4, n_situations: int = 10, grid=ALPHA_GRID, jobs: int = 1, progress=False):
    """Eq. 3's alpha with the highest pooled success on development sessions (paired over the grid)."""
    grid = [check_alpha(a) for a in grid]
    conds = [Condition(f"alpha={a:.2f}", "alpha", a) for a in grid]
    ds = run_experiment(TUNING_CELL["teacher"], TUNING_CELL["n_demos"], conds, DEVELOPMENT_SEEDS[:n_sessions],
                        n_situations, jobs=jobs, progress=progress)
    rates = _rates(ds)
    best = _best(rates, [c.name for c in conds])
    return {"alpha": float(best.split("=")[1]), "rates": rates, "sessions": list(DEVELOPMENT_SEEDS[:n_sessions]),
            "situations": int(n_situations)}


def usable_models(models=MODELS) -> tuple[list, dict]:
    """The models that can reproduce now, and why the others cannot (a refused calibration)."""
    usable, refused = [], {}
    for m in models:
        try:
            if m == "c":
                ensure_calibration()
            elif m == "d":
                ensure_shape_prior()
        except CuebenchError as exc:   # RefusedBuild included: not converged, so not a candidate
            refused[m] = str(exc).splitlines()[0]
            continue
        usable.append(m)
    return usable, refused


def choose_bayes_model(n_sessions: int = 4, n_situations: int = 10, models=MODELS, jobs: int = 1, progress=False):
    """The Bayesian model with the highest pooled success on development sessions (paired).

    A model whose cross-session calibration is refused (not converged) is no candidate; the
    result names it under ``"refused"``.
    """
    models, refused = usable_models(models)
    if not models:
        raise CuebenchError(f"no Bayesian model can reproduce: {refused}")
    conds = [Condition(f"bayes-{m}", "bayes", bayes_model=m) for m in models]
    ds = run_experiment(TUNING_CELL["teacher"], TUNING_CELL["n_demos"], conds, DEVELOPMENT_SEEDS[:n_sessions],
                        n_situations, jobs=jobs, progress=progress)
    rates = _rates(ds)
    best = _best(rates, [f"bayes-{m}" for m in _COST_ORDER if m in models])
    return {"model": best[-1], "rates": rates, "refused": refused, "sessions": list(DEVELOPMENT_SEEDS[:n_sessions]),
            "situations": int(n_situations)}


def _setting_name(setting: dict) -> str:
    return (f"K<={setting['k_max']},reg={setting['reg_covar']:g}"
            + (",start" if setting["start_frame"] else "")
            + (f",{setting['product']}" if setting.get("product", "joint") != "joint" else ""))


def _tpgmm_session(seed: int, grid, n_situations: int, cell: dict, shape_prior=None):
    """One development session's TP-GMM fits (one per setting), its test situations and reproduction
    kwargs: no priors, or with a ``shape_prior`` model (d)'s scale (as ``tpgmm-bayes``)."""
    ds = session_demos(cell["teacher"], cell["n_demos"], seed, cues=shape_prior is not None)
    skills = [learn_tpgmm(ds, seed, k_range=range(2, s["k_max"] + 1), reg_covar=s["reg_covar"],
                          start_frame=s["start_frame"], product=s.get("product", "joint")) for s in grid]
    kwargs = {"priors": "none"}
    if shape_prior is not None:
        scale, _ = covariance_scale(ds, learn_paper(ds, seed), which=TPGMM_CUE_MODEL, seed=seed,
                                    shape_prior=shape_prior)
        kwargs = {"priors": "bayes", "cov_scale": scale}
    return skills, new_situations(n_situations, seed), kwargs


def compare_tpgmm_settings(n_sessions: int = 4, n_situations: int = 10, grid=TPGMM_GRID, jobs: int = 1,
                           cell: dict | None = None, cues: bool = False):
    """Pooled success of TP-GMM per setting of ``grid`` on development sessions (paired: the same
    demonstrations and situations for every setting), the BIC's K per fit, and the best setting.

    ``cell``: ``{"teacher", "n_demos"}``, default :data:`TUNING_CELL`; ``cues``: reproduce as
    ``tpgmm-bayes`` (the default cue model's scale) instead of ``tpgmm``."""
    from joblib import Parallel, delayed

    cell = dict(TUNING_CELL if cell is None else cell)
    grid = [dict(s) for s in grid]
    names = [_setting_name(s) for s in grid]
    if len(set(names)) != len(names):
        raise CuebenchError(f"TP-GMM grid: settings must be distinct, got {names}")
    sess = list(DEVELOPMENT_SEEDS[:n_sessions])
    prior = ensure_shape_prior() if cues else None     # loaded (or built) here, not in every worker
    prepared = Parallel(n_jobs=jobs)(delayed(_tpgmm_session)(s, grid, n_situations, cell, prior) for s in sess)
    tasks = [delayed(run_episode)(skill, sit, kw) for skills, sits, kw in prepared for skill in skills for sit in sits]
    rows = Parallel(n_jobs=jobs)(tasks)
    ok = np.array([bool(r["success"]) for r in rows]).reshape(len(sess), len(grid), n_situations)
    rates = {n: float(ok[:, i].mean()) for i, n in enumerate(names)}
    return {"best": _best(rates, names), "rates": rates,
            "session_rates": {n: ok[:, i].mean(axis=1).tolist() for i, n in enumerate(names)},
            "k_chosen": {n: [int(p[0][i].n_components_) for p in prepared] for i, n in enumerate(names)},
            "sessions": sess, "situations": int(n_situations), "cell": cell, "cues": bool(cues)}


def check_cue_transfer(seed: int = 0) -> dict:
    """Model (d)'s cue-tightness relation recalibrated on TP-GMM fits of its expert sessions, beside the
    stored one (learned on the paper's GMR envelopes): whether ``tpgmm-bayes`` may reuse it.

    The same hierarchical model and sampler settings as the stored calibration
    (:func:`cuebench.models.bayesian.bayes_shape.calibrate_shape`), on the TP-GMM components' spread given
    time against the joint cue at their time centres (:func:`cuebench.sim.loop.bayes_priors.tpgmm_shape_sessions`).
    """
    from cuebench.models.bayesian.bayes_shape import calibrate_shape
    from cuebench.sim.cores import available_cores
    from cuebench.sim.loop.bayes_priors import tpgmm_shape_sessions

    prior, _, diag = calibrate_shape(tpgmm_shape_sessions(), seed=seed, cores=available_cores())
    keep = ("b_new_mean", "b_new_sd", "mu_b_mean", "mu_b_sd", "tau_b_mean", "b_session_mean")
    stored = ensure_shape_prior().summary
    return {"tpgmm": {k: prior.summary[k] for k in keep}, "tpgmm_diagnostics": diag,
            "paper": {k: stored.get(k) for k in keep}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cuebench.sim.loop.protocol",
                                description="recompute TUNED_ALPHA, DEFAULT_BAYES_MODEL and the TP-GMM settings "
                                            "on development sessions")
    p.add_argument("--sessions", type=int, default=4, help=f"first N of {len(DEVELOPMENT_SEEDS)} development sessions")
    p.add_argument("--situations", type=int, default=10)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--only", choices=("alpha", "bayes", "tpgmm", "tpgmm-cue"), default=None)
    p.add_argument("--grid", default=",".join(f"{a:g}" for a in ALPHA_GRID), help="alphas to try, comma-separated")
    p.add_argument("--models", default=",".join(MODELS), help="Bayesian models to compare, comma-separated")
    p.add_argument("--tpgmm-grid", choices=("settings", "product"), default="settings",
                   help="TP-GMM comparison: the settings grid (TPGMM_GRID) or the two products at the chosen "
                        "settings (TPGMM_PRODUCT_GRID)")
    p.add_argument("--tpgmm-cues", action="store_true", help="TP-GMM comparison as tpgmm-bayes (with the cue scale)")
    p.add_argument("--tpgmm-cell", default=None, metavar="TEACHER:DEMOS",
                   help=f"cell of the TP-GMM comparison (default {TUNING_CELL['teacher']}:{TUNING_CELL['n_demos']})")
    a = p.parse_args(argv)
    if not 2 <= a.sessions <= len(DEVELOPMENT_SEEDS):
        p.error(f"--sessions: between 2 and {len(DEVELOPMENT_SEEDS)}")
    grid = [float(x) for x in a.grid.split(",")]
    models = [m.strip() for m in a.models.split(",")]
    if any(m not in MODELS for m in models):
        p.error(f"--models: among {','.join(MODELS)}")
    out = {}
    if a.only in (None, "alpha"):
        out["alpha"] = tune_alpha(a.sessions, a.situations, grid=grid, jobs=a.jobs, progress=True)
        print(json.dumps({"alpha": out["alpha"]}), flush=True)
    if a.only in (None, "bayes"):
        out["bayes"] = choose_bayes_model(a.sessions, a.situations, models=models, jobs=a.jobs, progress=True)
        print(json.dumps({"bayes": out["bayes"]}), flush=True)
    if a.only in (None, "tpgmm"):
        cell = None
        if a.tpgmm_cell:
            teacher, _, demos = a.tpgmm_cell.partition(":")
            if not demos.isdigit() or int(demos) < 2:
                p.error("--tpgmm-cell: TEACHER:DEMOS with at least 2 demonstrations, e.g. expert:6")
            cell = {"teacher": teacher, "n_demos": int(demos)}
        grid = TPGMM_GRID if a.tpgmm_grid == "settings" else TPGMM_PRODUCT_GRID
        out["tpgmm"] = compare_tpgmm_settings(a.sessions, a.situations, grid=grid, jobs=a.jobs, cell=cell,
                                              cues=a.tpgmm_cues)
        print(json.dumps({"tpgmm": out["tpgmm"]}), flush=True)
    if a.only in (None, "tpgmm-cue"):
        out["tpgmm-cue"] = check_cue_transfer()
        print(json.dumps({"tpgmm-cue": out["tpgmm-cue"]}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
