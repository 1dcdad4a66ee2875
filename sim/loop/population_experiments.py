"""The report's population experiments: paired ``cuebench experiment`` runs on evaluation sessions.

Studies 04-06 report population numbers from two designs (:data:`DESIGNS`), run on
sessions derived from :data:`cuebench.sim.loop.protocol.EVALUATION_BASE_SEED` (never
the development sessions the constants were tuned on):

- ``naive``: the naive teacher, 5 demonstrations, the conditions ``none, alpha,
  alpha-tuned, bayes, bayes-point, bayes-placebo``, 20 sessions x 20 new situations;
- ``expert``: the expert teacher, 6 demonstrations, ``none, alpha``, 20 sessions x 10.

Each is derived data (:class:`cuebench.sim.derived.Derived`): the outcomes as NetCDF
(``experiment_<name>.nc``, :func:`cuebench.sim.loop.experiment.to_dataset`) and the
hierarchical success analysis as JSON beside it (``experiment_<name>.json``,
:func:`cuebench.sim.loop.experiment.summarize`), keyed by the design, the tuned
constants, model (d)'s shape prior, the speech detector and the source of every
module an episode runs through. A study reads them with :func:`load`; the report
builds them once, before the studies that declare ``# needs: experiment_naive``.

:data:`ARM_COMPARISON` is no population design: the expert design's first 4 sessions (the
same demonstrations), 5 new situations each, reproduced by the Franka Panda
(:mod:`cuebench.sim.robot.panda`), a comparison at that stated size (pooled success over its
episodes; :func:`load_arm_comparison`), too few sessions for a population estimate.
"""
from __future__ import annotations

import json
from pathlib import Path

import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json, write_netcdf
from cuebench.sim.cores import available_cores, count_from_env
from cuebench.sim.derived import Derived, ensure, source_digest
from cuebench.sim.loop.bayes_priors import SHAPE_PRIOR
from cuebench.sim.loop.experiment import summarize
from cuebench.sim.loop.protocol import (
    DEFAULT_BAYES_MODEL,
    EVALUATION_BASE_SEED,
    TUNED_ALPHA,
    parse_conditions,
    run_protocol_experiment,
)
from cuebench.sim.teacher.detector import DETECTOR

#: The designs the report runs (>= 20 sessions each; the naive one >= 20 situations per session).
DESIGNS = {
    "naive": {"teacher": "naive", "n_demos": 5, "n_sessions": 20, "n_situations": 20,
              "conditions": "none,alpha,alpha-tuned,bayes,bayes-point,bayes-placebo", "alpha": 0.5,
              "base_seed": EVALUATION_BASE_SEED},
    # 10 situations: the expert question needs sessions (>= 20), and its episodes are the dearest
    "expert": {"teacher": "expert", "n_demos": 6, "n_sessions": 20, "n_situations": 10,
               "conditions": "none,alpha", "alpha": 0.5, "base_seed": EVALUATION_BASE_SEED},
}
#: The second arm on the expert design's first sessions: a comparison at this stated size, not a population
#: design (its episodes cost about twice HOAP-3's: seven joints, a heavier scene).
ARM_COMPARISON = {"teacher": "expert", "n_demos": 6, "n_sessions": 4, "n_situations": 5, "conditions": "none,alpha",
                  "alpha": 0.5, "base_seed": EVALUATION_BASE_SEED, "robot": "panda"}
#: Everything an episode or a session's preparation runs through.
CODE = ("models", "sim/robot", "sim/world", "sim/teacher", "sim/loop", "sim/derived.py", "sim/paths.py")
#: Worker processes of a build (default: :func:`cuebench.sim.cores.available_cores`).
JOBS_ENV = "CUEBENCH_EXPERIMENT_JOBS"
#: Expected build time (s) on one core, the report scheduler's last fallback
#: (:mod:`cuebench.sim.workbench.report.expected_times`).
EXPECTED_S = {"naive": 336.0, "expert": 135.0, "arm_comparison_panda": 90.0}
#: Posterior draws per chain of the success model.
DRAWS = 1000


def _key_of(d: Derived) -> str:
    return d.key()["sha256"]


def _inputs(name: str) -> dict:
    return {"design": DESIGNS[name], "tuned_alpha": TUNED_ALPHA, "bayes_default": DEFAULT_BAYES_MODEL,
            "shape_prior": _key_of(SHAPE_PRIOR), "speech_detector": _key_of(DETECTOR), "draws": DRAWS,
            "code_sha256": source_digest(CODE)}


def _comparison_inputs() -> dict:
    return {"comparison": ARM_COMPARISON, "speech_detector": _key_of(DETECTOR), "code_sha256": source_digest(CODE)}


def summary_path(path: Path) -> Path:
    """The JSON summary that lies beside an experiment's NetCDF file."""
    return Path(path).with_suffix(".json")


def load_with_summary(derived) -> tuple[xr.Dataset, dict]:
    """A derived experiment's outcomes and the summary beside them (built first when missing or stale)."""
    path = ensure(derived)
    with xr.open_dataset(path) as ds:
        out = ds.load()
    return out, json.loads(summary_path(path).read_text())


def _jobs() -> int:
    return count_from_env(JOBS_ENV, available_cores(), "worker processes")


def run_design(name: str, jobs: int = 1, progress: bool = False) -> xr.Dataset:
    """Run one of :data:`DESIGNS` (the outcomes; nothing written)."""
    if name not in DESIGNS:
        raise CuebenchError(f"unknown experiment design {name!r}; known: {', '.join(DESIGNS)}")
    return _run(DESIGNS[name], jobs, progress)


def _run(d: dict, jobs: int, progress: bool) -> xr.Dataset:
    return run_protocol_experiment(d["teacher"], d["n_demos"], d["conditions"], d["n_sessions"], d["n_situations"],
                                   d["base_seed"], alpha=d["alpha"], jobs=jobs, progress=progress,
                                   **({"robot": d["robot"]} if "robot" in d else {}))


def _builder(name: str):
    def build(path: Path) -> None:
        ds = run_design(name, jobs=_jobs(), progress=True)
        summary = summarize(ds, draws=DRAWS, seed=DESIGNS[name]["base_seed"] % (2 ** 31))
        write_json(summary, summary_path(path))   # the summary first: the NetCDF's presence marks completion
        write_netcdf(ds, path)
    return build


def _check(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if "success" not in ds or ds["success"].ndim != 3:
            raise CuebenchError(f"{path}: not an experiment file (no 3-d 'success')")
    json.loads(summary_path(path).read_text())["conditions"]


def _needs(name: str) -> tuple:
    """The derivatives a design's episodes read: the speech detector (cue traces) and the cross-session
    calibration of each Bayesian model a condition uses ((d): ``shape_prior``, (c): ``cue_prior``)."""
    used = {c.bayes_model for c in parse_conditions(DESIGNS[name]["conditions"]) if c.priors == "bayes"}
    return ("speech_detector",) + tuple(p for m, p in (("d", "shape_prior"), ("c", "cue_prior")) if m in used)


def _derived(name: str) -> Derived:
    d = DESIGNS[name]
    return Derived(f"experiment_{name}", f"experiment_{name}.nc", build=_builder(name),
                   inputs=lambda: _inputs(name), check=_check, companions=(f"experiment_{name}.json",),
                   needs=_needs(name), expected_s=EXPECTED_S[name],
                   description=f"{d['teacher']} teacher, {d['n_demos']} demos, {d['conditions']}: "
                               f"{d['n_sessions']} evaluation sessions x {d['n_situations']} situations"
                               + (f", the {d['robot']} arm" if "robot" in d else ""))


def _build_comparison(path: Path) -> None:
    write_netcdf(_run(ARM_COMPARISON, _jobs(), True), path)


def _check_comparison(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if "success" not in ds or ds["success"].ndim != 3 or ds.attrs.get("robot") != ARM_COMPARISON["robot"]:
            raise CuebenchError(f"{path}: not the arm comparison (no 3-d 'success' reproduced by "
                                f"{ARM_COMPARISON['robot']})")


NAIVE_EXPERIMENT = _derived("naive")
EXPERT_EXPERIMENT = _derived("expert")
EXPERIMENTS = {"naive": NAIVE_EXPERIMENT, "expert": EXPERT_EXPERIMENT}
PANDA_COMPARISON = Derived(
    "arm_comparison_panda", "arm_comparison_panda.nc", build=_build_comparison, inputs=_comparison_inputs,
    check=_check_comparison, needs=("speech_detector",), expected_s=EXPECTED_S["arm_comparison_panda"],
    description=f"the {ARM_COMPARISON['robot']} arm on the expert design's first {ARM_COMPARISON['n_sessions']} "
                f"sessions x {ARM_COMPARISON['n_situations']} situations, {ARM_COMPARISON['conditions']} "
                "(a stated-size comparison)")


def load(name: str) -> tuple[xr.Dataset, dict]:
    """One design's outcomes and summary (built first when missing or stale)."""
    if name not in EXPERIMENTS:
        raise CuebenchError(f"unknown experiment design {name!r}; known: {', '.join(EXPERIMENTS)}")
    return load_with_summary(EXPERIMENTS[name])


def load_arm_comparison() -> xr.Dataset:
    """The second arm's outcomes (:data:`ARM_COMPARISON`; built first when missing or stale)."""
    with xr.open_dataset(ensure(PANDA_COMPARISON)) as ds:
        return ds.load()
