"""Faulty cues against the cue models: does a model that learns its trust in the cues degrade gracefully?

A cue fault is a property of the session: every condition learns from the same faulty demonstrations
(:func:`faulty_session`, the faults of :mod:`cuebench.sim.teacher.faults`, :data:`FAULTS`).

:func:`run_fault_cell` runs the paired experiment of one (teacher, fault) cell and records each session's
posterior trust; :func:`contrasts` fits the hierarchical success model (:func:`cuebench.models.success_analysis.success.fit_success`).
``python -m cuebench.sim.loop.trust_study --split dev|eval ...`` writes one NetCDF and one JSON per cell.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json, write_netcdf
from cuebench.models.success_analysis.success import fit_success, hdi_rule
from cuebench.sim.cores import available_cores
from cuebench.sim.loop.bayes_priors import covariance_scale
from cuebench.sim.loop.evaluate import run_episode
from cuebench.sim.loop.experiment import (
    _condition_plan,
    _parallel,
    _shared_priors,
    demonstrated,
    session_seeds,
    to_dataset,
    with_demonstrated,
)
from cuebench.sim.loop.methods import learn_paper
from cuebench.sim.teacher.faults import CUE_FAULTS
from cuebench.sim.teacher.sessions import new_situations, session_demos

FAULTS = CUE_FAULTS
#: The conditions compared: no cues, model (d), (d) at its posterior mean, model (t).
STUDY_CONDITIONS = ("none", "bayes", "bayes-point", "bayes-trust")
#: The degradation goal: contrast to ``none`` with mean >= -0.02 and 94% HDI lower end > -0.08.
GOAL_MEAN, GOAL_LOWER = -0.02, -0.08


def faulty_session(teacher: str, n_demos: int, seed: int, fault: str = "none") -> xr.Dataset:
    """One session's demonstrations with their cue traces under ``fault`` (:mod:`cuebench.sim.teacher.faults`)."""
    if fault not in FAULTS:
        raise CuebenchError(f"cue fault: expected one of {', '.join(FAULTS)}, got {fault!r}")
    return session_demos(teacher, n_demos, seed, cues=True, cue_fault=fault)


def _prepare(seed, teacher, n_demos, fault, conditions, n_situations, shared):
    ds = faulty_session(teacher, n_demos, seed, fault)
    skills = {"paper": learn_paper(ds, seed)}
    plans, trust = [], {}
    for c in conditions:
        if c.bayes_model == "trust":
            scale, info = covariance_scale(ds, skills["paper"], which="trust", seed=seed, **shared.get("trust", {}))
            plans.append((skills["paper"], {"priors": "bayes", "alpha": c.alpha, "cov_scale": scale}))
            trust = {"w_mean": info["w_mean"], "beta_hat": info["beta_hat"], "se": info["se"]}
        else:
            plans.append(_condition_plan(c, ds, skills, seed, shared))
    return new_situations(n_situations, seed), plans, demonstrated(ds), trust


def run_fault_cell(teacher: str, n_demos: int, fault: str, seeds, n_situations: int, conditions=STUDY_CONDITIONS,
                   jobs: int = 1, progress: bool = False, shared: dict | None = None) -> xr.Dataset:
    """The paired experiment of one (teacher, fault) cell; ``trust_w_mean`` (session,) is model (t)'s posterior
    mean trust. ``shared``: the cross-session priors by model (default the built ones)."""
    from joblib import delayed

    from cuebench.sim.loop.protocol import parse_conditions

    conds = parse_conditions(",".join(conditions))
    seeds = [int(s) for s in seeds]
    shared = _shared_priors(conds) if shared is None else shared
    prep = _parallel([delayed(_prepare)(s, teacher, n_demos, fault, conds, n_situations, shared) for s in seeds],
                     len(seeds), jobs, None, progress, "sessions")
    tasks = [delayed(run_episode)(m, sit, kw) for sits, plans, _, _ in prep for m, kw in plans for sit in sits]
    rows = _parallel(tasks, len(tasks), jobs, None, progress, "episodes")
    rows = np.array(rows, dtype=object).reshape(len(seeds), len(conds), n_situations).transpose(1, 0, 2)
    ds = with_demonstrated(to_dataset(rows, [c.name for c in conds], seeds, [p[0] for p in prep]), [p[2] for p in prep])
    for k in ("w_mean", "beta_hat", "se"):
        ds[f"trust_{k}"] = ("session", np.array([p[3].get(k, np.nan) for p in prep], float))
    ds.attrs.update(teacher=teacher, demos=int(n_demos), cue_fault=fault)
    return ds


def contrasts(ds: xr.Dataset, draws: int = 1000, seed: int = 0) -> dict:
    """Population success and contrasts to ``none`` (and model (t) against (d)) with 94% HDIs and the goal."""
    names = [str(c) for c in ds["condition"].values]
    pairs = [(c, "none") for c in names if c != "none"]
    if "bayes-trust" in names and "bayes" in names:
        pairs.append(("bayes-trust", "bayes"))
    out = fit_success(ds["success"].values, names, pairs=pairs, draws=draws, tune=draws, seed=seed,
                      cores=available_cores())
    if not out["diagnostics"]["converged"]:   # once more, as the experiments' summary does; then reported as is
        out = fit_success(ds["success"].values, names, pairs=pairs, draws=2 * draws, tune=2 * draws, seed=seed,
                          target_accept=0.95, cores=available_cores())
    ok = bool(out["diagnostics"]["converged"])
    for row in out["contrasts"]:
        row["verdict"] = hdi_rule(row["hdi94"], ok)
        if row["b"] == "none":
            row["meets_goal"] = bool(ok and row["mean"] >= GOAL_MEAN and row["hdi94"][0] > GOAL_LOWER)
    out["trust_w"] = ds["trust_w_mean"].values.tolist() if "trust_w_mean" in ds else None
    out["design"] = {"teacher": ds.attrs.get("teacher"), "cue_fault": ds.attrs.get("cue_fault"),
                     "sessions": [int(s) for s in ds["session"].values], "situations": int(ds.sizes["situation"])}
    return out


def combine_cells(parts) -> xr.Dataset:
    """One cell's experiment from runs of disjoint conditions on the same sessions and situations.

    The runs are paired only if they share the teacher, cue fault, sessions and test situations
    (checked); ``trust_*`` come from the run that has model (t).
    """
    parts = list(parts)
    if not parts:
        raise CuebenchError("combine: no runs given")
    first = parts[0]
    for p in parts[1:]:
        for k in ("teacher", "cue_fault", "demos"):
            if p.attrs.get(k) != first.attrs.get(k):
                raise CuebenchError(f"combine: the runs differ in {k} ({first.attrs.get(k)} / {p.attrs.get(k)})")
        if not (np.array_equal(p["session"].values, first["session"].values)
                and np.allclose(p["cylinder"].values, first["cylinder"].values)
                and np.allclose(p["cube"].values, first["cube"].values)):
            raise CuebenchError("combine: the runs differ in their sessions or test situations (not paired)")
    names = [str(c) for p in parts for c in p["condition"].values]
    if len(set(names)) != len(names):
        raise CuebenchError(f"combine: a condition appears in two runs: {names}")
    per = ["success", "grasp_error", "drop_error"]
    out = xr.concat([p[per] for p in parts], dim="condition")
    rest = first.drop_vars(per + ["condition"] + [v for v in first.data_vars if v.startswith("trust_")])
    out = xr.merge([out, rest], compat="override")
    for p in parts:
        if "bayes-trust" in [str(c) for c in p["condition"].values]:
            out = out.assign({v: p[v] for v in p.data_vars if v.startswith("trust_")})
    out.attrs = dict(first.attrs)
    return out


def _seeds(split: str, n: int) -> list[int]:
    from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS, EVALUATION_BASE_SEED

    if split == "dev":
        if n > len(DEVELOPMENT_SEEDS):
            raise CuebenchError(f"--sessions: at most {len(DEVELOPMENT_SEEDS)} development sessions")
        return list(DEVELOPMENT_SEEDS[:n])
    return session_seeds(EVALUATION_BASE_SEED, n)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cuebench.sim.loop.trust_study")
    p.add_argument("--split", choices=("dev", "eval"), required=True)
    p.add_argument("--teachers", default="naive,graded")
    p.add_argument("--faults", default=",".join(FAULTS))
    p.add_argument("--sessions", type=int, default=4)
    p.add_argument("--situations", type=int, default=5)
    p.add_argument("--demos", type=int, default=5)
    p.add_argument("--conditions", default=",".join(STUDY_CONDITIONS))
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", required=True, help="directory for one NetCDF and one JSON per cell")
    a = p.parse_args(argv)
    out = Path(a.out)
    try:
        faults = [f.strip() for f in a.faults.split(",")]
        bad = [f for f in faults if f not in FAULTS]
        if bad:
            raise CuebenchError(f"--faults: unknown {bad}; choose from {', '.join(FAULTS)}")
        seeds = _seeds(a.split, a.sessions)
        for teacher in [t.strip() for t in a.teachers.split(",")]:
            for fault in faults:
                conds = [c.strip() for c in a.conditions.split(",")]
                ds = run_fault_cell(teacher, a.demos, fault, seeds, a.situations, conditions=conds, jobs=a.jobs)
                stem = out / f"{a.split}_{teacher}_{fault}"
                write_netcdf(ds, stem.with_suffix(".nc"))
                if "none" not in conds or len(conds) < 2:
                    continue
                res = contrasts(ds)
                write_json(res, stem.with_suffix(".json"))
                rates = {c: round(v["success_rate"], 3) for c, v in res["conditions"].items()}
                print(json.dumps({"cell": f"{teacher}/{fault}", "rates": rates, "trust_w": res["trust_w"],
                                  "contrasts": [{k: r[k] for k in ("a", "b", "mean", "hdi94")} for r in res["contrasts"]]}),
                      flush=True)
    except CuebenchError as exc:
        print(f"cuebench: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
