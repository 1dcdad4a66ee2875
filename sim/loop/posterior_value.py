"""When the posterior pays: model (d) against its point estimate as its calibration thins.

Model (d)'s variance factor is the posterior predictive ``E[exp(2 b_new cbar)]`` of the cue strength
learned across expert sessions; ``bayes-point`` uses ``exp(2 E[b_new] cbar)``. By Jensen's inequality the
first is the larger (a looser envelope where the cues point), by a ratio that grows with the spread of
``b_new`` and so with fewer calibration sessions. Here (d) is calibrated on the first 1, 2, 3 and 6
expert sessions of :data:`cuebench.sim.loop.bayes_priors.SHAPE_SEEDS` (:func:`calibration_prior`, the
6-session one the stored prior), and per (teacher, cue fault) one paired experiment runs ``none`` and,
per calibration size, ``bayes`` and ``bayes-point`` on the same sessions (:func:`run_posterior_value`).
A fault changes cue traces only, so ``none`` runs once per teacher and is shared, as in
:mod:`cuebench.sim.loop.robustness`. :func:`summarize_posterior_value` fits the hierarchical success model
per teacher; :func:`verdicts` applies :data:`RULE`. Two sizes (:data:`SIZES`, ``CUEBENCH_FULL=1``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json, write_netcdf
from cuebench.models.success_analysis.success import fit_success, hdi_rule
from cuebench.sim.cores import available_cores, count_from_env
from cuebench.sim.derived import Derived, ensure, source_digest
from cuebench.sim.loop.bayes_priors import (
    SHAPE_PRIOR,
    SHAPE_SEEDS,
    build_shape_prior,
    converged_prior,
    ensure_shape_prior,
)
from cuebench.sim.loop.evaluate import run_episode
from cuebench.sim.loop.experiment import _condition_plan, _parallel, demonstrated, session_seeds, to_dataset
from cuebench.sim.loop.methods import learn_paper
from cuebench.sim.loop.peer_experiments import size_name
from cuebench.sim.loop.population_experiments import CODE, JOBS_ENV, load_with_summary, summary_path
from cuebench.sim.teacher.detector import DETECTOR
from cuebench.sim.teacher.faults import CUE_FAULTS
from cuebench.sim.teacher.sessions import new_situations, session_demos

#: Expert sessions (the first n of SHAPE_SEEDS) that model (d)'s cue strength is calibrated on.
CALIBRATION_SIZES = (1, 2, 3, 6)
TEACHERS = ("naive", "graded")
N_DEMOS = 5
#: The rule, fixed before the numbers: per (teacher, fault, calibration size) the population contrast
#: bayes - bayes-point with its 94% HDI; "the posterior pays" when the HDI lies above 0, "the posterior
#: costs" when below, "no measurable difference" otherwise; an unconverged success fit concludes nothing.
RULE = {"above": "the posterior pays", "below": "the posterior costs", "contains 0": "no measurable difference"}
#: Sessions x situations per cell; the small size is what ``make report`` runs (its CPU is the report's).
SIZES = {"small": {"teachers": TEACHERS, "faults": ("none", "swap-gaze"), "n_expert": (1, 6),
                   "n_sessions": 4, "n_situations": 3},
         "full": {"teachers": TEACHERS, "faults": CUE_FAULTS, "n_expert": CALIBRATION_SIZES,
                  "n_sessions": 10, "n_situations": 10}}
EXPECTED_S = {"small": 40.0, "full": 900.0}
#: Posterior draws per chain of the success model.
DRAWS = 1000


def calibration_derived(n: int) -> Derived:
    """Model (d)'s calibration on the first ``n`` expert sessions of SHAPE_SEEDS (all of them: the stored prior)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= len(SHAPE_SEEDS):
        raise CuebenchError(f"calibration sessions: expected a whole number in 1..{len(SHAPE_SEEDS)}, got {n!r}")
    if n == len(SHAPE_SEEDS):
        return SHAPE_PRIOR
    seeds = tuple(SHAPE_SEEDS[:n])
    return Derived(f"shape_prior_n{n}", f"shape_prior_n{n}.json", check=lambda p: ShapePrior.load(p),
                   build=lambda path: build_shape_prior(path, seeds=seeds, idata_name=f"shape_calibration_n{n}.nc"),
                   inputs=lambda: {**SHAPE_PRIOR.inputs(), "seeds": list(seeds)},
                   companions=(f"shape_calibration_n{n}.nc",), needs=("speech_detector",), expected_s=20.0,
                   description=f"model (d) calibrated on {n} expert session(s) (PyMC NUTS)")


def calibration_prior(n: int) -> ShapePrior:
    """Model (d)'s prior calibrated on ``n`` expert sessions, built first when missing or stale."""
    if n == len(SHAPE_SEEDS):
        return ensure_shape_prior()
    d = calibration_derived(n)
    return converged_prior(d.name, ShapePrior.load(ensure(d)))


def condition_name(model: str, n: int) -> str:
    """A condition's name in the file: ``bayes`` or ``bayes-point`` with its calibration size."""
    return f"{model} n={n}"


def posterior_ratio(prior: ShapePrior, joint, level: float = 0.5) -> float:
    """Mean log ratio of the posterior's factor to the point factor where the joint cue exceeds ``level``
    (how much looser the posterior makes the cued envelope; 0 where the joint cue never exceeds it)."""
    joint = np.asarray(joint, float)
    sel = joint > level
    if not sel.any():
        return 0.0
    return float(np.mean(np.log(prior.factor(joint[sel])) - np.log(prior.point_factor(joint[sel]))))


def _prepare(seed, teacher, fault, n_situations, priors, with_none):
    from cuebench.sim.loop.protocol import condition

    ds = session_demos(teacher, N_DEMOS, seed, cues=True, cue_fault=fault)
    skills = {"paper": learn_paper(ds, seed)}
    plans = [_condition_plan(condition("none"), ds, skills, seed, {})] if with_none else []
    ratios = {}
    for n, prior in priors.items():
        for name in ("bayes", "bayes-point"):
            plans.append(_condition_plan(condition(name), ds, skills, seed, {"d": {"shape_prior": prior}}))
        ratios[n] = posterior_ratio(prior, skills["paper"].joint_cue())
    return new_situations(n_situations, seed), plans, demonstrated(ds), ratios


def run_cell(teacher: str, fault: str, seeds, n_situations: int, priors: dict, with_none: bool = False,
             jobs: int = 1, progress: bool = False) -> xr.Dataset:
    """One (teacher, fault) paired experiment: (``none``,) then ``bayes``/``bayes-point`` per prior in ``priors``
    (calibration size -> ShapePrior); ``log_ratio`` (n_expert, session) is :func:`posterior_ratio`."""
    from joblib import delayed

    if fault not in CUE_FAULTS:
        raise CuebenchError(f"cue fault: expected one of {', '.join(CUE_FAULTS)}, got {fault!r}")
    if not priors:
        raise CuebenchError("priors: give at least one calibration size")
    seeds = [int(s) for s in seeds]
    names = (["none"] if with_none else []) + [condition_name(m, n) for n in priors for m in ("bayes", "bayes-point")]
    prep = _parallel([delayed(_prepare)(s, teacher, fault, n_situations, priors, with_none) for s in seeds],
                     len(seeds), jobs, None, progress, "sessions")
    tasks = [delayed(run_episode)(m, sit, kw) for sits, plans, _, _ in prep for m, kw in plans for sit in sits]
    rows = _parallel(tasks, len(tasks), jobs, None, progress, "episodes")
    rows = np.array(rows, dtype=object).reshape(len(seeds), len(names), n_situations).transpose(1, 0, 2)
    ds = to_dataset(rows, names, seeds, [p[0] for p in prep])
    ratio = np.array([[p[3][n] for p in prep] for n in priors], float)
    ds["log_ratio"] = (("n_expert", "session"), ratio,
                       {"description": "mean log(posterior factor / point factor) where the joint cue > 0.5"})
    return ds.assign_coords(n_expert=list(priors))


def design(size: str) -> dict:
    """The design of one size (teachers, faults, calibration sizes, sessions, situations, base seed)."""
    from cuebench.sim.loop.protocol import EVALUATION_BASE_SEED

    if size not in SIZES:
        raise CuebenchError(f"posterior-value size: expected one of {', '.join(SIZES)}, got {size!r}")
    s = SIZES[size]
    return {**{k: list(v) if isinstance(v, tuple) else v for k, v in s.items()}, "n_demos": N_DEMOS,
            "base_seed": EVALUATION_BASE_SEED, "size": size}


def run_posterior_value(size: str, jobs: int = 1, progress: bool = False, design_override: dict | None = None,
                        seeds=None) -> xr.Dataset:
    """Every (teacher, fault) cell at ``size``: ``success`` (teacher, fault, condition, session, situation)
    and ``log_ratio`` (teacher, fault, n_expert, session). ``design_override`` replaces entries of the
    design and ``seeds`` the sessions (default the evaluation sessions), for development runs and tests."""
    d = {**design(size), **(design_override or {})}
    seeds = session_seeds(d["base_seed"], d["n_sessions"]) if seeds is None else [int(s) for s in seeds]
    if "none" not in d["faults"]:
        raise CuebenchError("faults: 'none' must be among them (its none condition is every fault's)")
    priors = {int(n): calibration_prior(int(n)) for n in d["n_expert"]}
    per_teacher = []
    for teacher in d["teachers"]:
        cells = {f: run_cell(teacher, f, seeds, d["n_situations"], priors, with_none=f == "none", jobs=jobs,
                             progress=progress) for f in d["faults"]}
        none = cells["none"]["success"].sel(condition=["none"])
        succ = [cells[f]["success"] if f == "none" else xr.concat([none, cells[f]["success"]], dim="condition")
                for f in d["faults"]]
        per_teacher.append(xr.Dataset({
            "success": xr.concat(succ, dim=pd.Index(list(d["faults"]), name="fault")),
            "log_ratio": xr.concat([cells[f]["log_ratio"] for f in d["faults"]], dim=pd.Index(list(d["faults"]), name="fault"))}))
    out = xr.concat(per_teacher, dim=pd.Index(list(d["teachers"]), name="teacher"))
    out["success"] = out["success"].astype(np.int8)
    out.attrs.update(size=size, n_sessions=len(seeds), n_situations=d["n_situations"], demos=N_DEMOS,
                     design_json=json.dumps(d), b_new_json=json.dumps(
                         {str(n): {"mean": float(p.b_draws.mean()), "sd": float(p.b_draws.std(ddof=1))}
                          for n, p in priors.items()}))
    return out


def cell_name(fault: str, condition: str) -> str:
    return f"{fault} | {condition}"


def summarize_posterior_value(ds: xr.Dataset, draws: int = DRAWS, seed: int = 0) -> dict:
    """One hierarchical success fit per teacher over every (fault, condition); contrasts bayes - bayes-point
    per (fault, calibration size) and each to ``none`` (refitted once with twice the draws if unconverged)."""
    out = {}
    for teacher in ds["teacher"].values:
        sub = ds["success"].sel(teacher=teacher)
        faults, conds = [str(f) for f in sub["fault"].values], [str(c) for c in sub["condition"].values]
        names = [cell_name(f, c) for f in faults for c in conds]
        y = sub.transpose("fault", "condition", "session", "situation").values.reshape(-1, *sub.shape[-2:])
        ns = [int(n) for n in ds["n_expert"].values]
        pairs = [(cell_name(f, condition_name("bayes", n)), cell_name(f, condition_name("bayes-point", n)))
                 for f in faults for n in ns]
        pairs += [(cell_name(f, condition_name(m, n)), cell_name(f, "none")) for f in faults for n in ns
                  for m in ("bayes", "bayes-point")]
        fit = fit_success(y, names, pairs=pairs, draws=draws, tune=draws, seed=seed, cores=available_cores())
        if not fit["diagnostics"]["converged"]:
            fit = fit_success(y, names, pairs=pairs, draws=2 * draws, tune=2 * draws, seed=seed,
                              target_accept=0.95, cores=available_cores())
        out[str(teacher)] = fit
    return out


def verdicts(summary: dict, ds: xr.Dataset) -> pd.DataFrame:
    """Rows (teacher, fault, n_expert): bayes - bayes-point (mean, 94% HDI), both rates, :data:`RULE`'s finding,
    and the mean log factor ratio at the cued points."""
    rows = []
    for teacher, fit in summary.items():
        ok = bool(fit["diagnostics"]["converged"])
        for c in fit["contrasts"]:
            fault, a = c["a"].split(" | ")
            b = c["b"].split(" | ")[1]
            if not (a.startswith("bayes n=") and b.startswith("bayes-point")):
                continue
            n = int(a.split("=")[1])
            rule = hdi_rule(c["hdi94"], ok)
            rows.append({"teacher": teacher, "fault": fault, "n_expert": n, "contrast": c["mean"],
                         "hdi_low": c["hdi94"][0], "hdi_high": c["hdi94"][1],
                         "bayes": fit["conditions"][c["a"]]["population"]["mean"],
                         "bayes_point": fit["conditions"][c["b"]]["population"]["mean"],
                         "log_ratio": float(ds["log_ratio"].sel(teacher=teacher, fault=fault, n_expert=n).mean()),
                         "finding": RULE.get(rule, rule), "converged": ok})
    return pd.DataFrame(rows)


def _inputs(size: str) -> dict:
    return {"design": design(size), "shape_prior": SHAPE_PRIOR.key()["sha256"], "draws": DRAWS,
            "speech_detector": DETECTOR.key()["sha256"], "code_sha256": source_digest(CODE)}


def _check(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if "success" not in ds or ds["success"].dims != ("teacher", "fault", "condition", "session", "situation"):
            raise CuebenchError(f"{path}: not a posterior-value experiment file (no 5-d 'success')")
    json.loads(summary_path(path).read_text())


def _builder(size: str):
    def build(path: Path) -> None:
        from cuebench.sim.loop.protocol import EVALUATION_BASE_SEED

        ds = run_posterior_value(size, jobs=count_from_env(JOBS_ENV, available_cores(), "worker processes"),
                                 progress=True)
        write_json(summarize_posterior_value(ds, seed=EVALUATION_BASE_SEED), summary_path(path))
        write_netcdf(ds, path)
    return build


def posterior_value_derived(size: str) -> Derived:
    """The derived file of one size."""
    d = design(size)
    return Derived("experiment_posterior_value", f"experiment_posterior_value_{size}.nc", build=_builder(size),
                   inputs=lambda: _inputs(size), check=_check, companions=(f"experiment_posterior_value_{size}.json",),
                   needs=("speech_detector", "shape_prior"), expected_s=EXPECTED_S[size],
                   description=f"bayes against bayes-point, (d) calibrated on {d['n_expert']} expert sessions, "
                               f"{', '.join(d['teachers'])} x faults {', '.join(d['faults'])}: "
                               f"{d['n_sessions']} evaluation sessions x {d['n_situations']} situations ({size} size)")


#: The derivative of the size the environment selects (``CUEBENCH_FULL``, read once at import).
POSTERIOR_VALUE_EXPERIMENT = posterior_value_derived(size_name())


def load() -> tuple[xr.Dataset, dict]:
    """The experiment of the selected size and its success fits (built first when missing or stale)."""
    return load_with_summary(POSTERIOR_VALUE_EXPERIMENT)
