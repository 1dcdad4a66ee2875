"""Study 10's experiment: the paper's method against today's methods, per teacher, on evaluation sessions.

One paired ``cuebench experiment`` per teacher (:data:`TEACHERS`) with every condition of
:data:`CONDITIONS`: within a teacher every method learns from the same demonstrations and is
tested in the same new situations. The sessions are ``0..n-1`` of
:data:`cuebench.sim.loop.protocol.EVALUATION_BASE_SEED` for every teacher, the sessions of the
report's population experiments (:mod:`cuebench.sim.loop.population_experiments`); with the naive
preset and 5 demonstrations they are the naive experiment's first sessions, and since a session's
test situations come from its seed alone, every teacher is tested in the same situations.

Two sizes of the same design (:data:`SIZES`): ``small``, what ``make report`` runs, and ``full``
(>= 10 sessions x >= 10 situations per cell), what ``make report-full`` runs, chosen by the
environment variable :data:`SIZE_ENV` (``CUEBENCH_FULL=1``). Each size is its own derived file
(``experiment_peers_<size>.nc``), keyed by the design, the size, the tuned constants, model (d)'s
shape prior, the speech detector and the source of every module an episode runs through.
The file holds the outcomes over (teacher, condition, session, situation), the test and
demonstrated situations (for :func:`cuebench.sim.loop.experiment.novelty`) and, in its
``teachers_json`` attribute, each teacher's settings and CPU costs.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_netcdf
from cuebench.sim.cores import available_cores, count_from_env
from cuebench.sim.derived import Derived, ensure, source_digest
from cuebench.sim.loop.bayes_priors import SHAPE_PRIOR
from cuebench.sim.loop.population_experiments import CODE, JOBS_ENV
from cuebench.sim.loop.protocol import DEFAULT_BAYES_MODEL, EVALUATION_BASE_SEED, TUNED_ALPHA, run_protocol_experiment
from cuebench.sim.teacher.detector import DETECTOR

#: The conditions, in the study's order: the paper's method without and with the default cue
#: model, its successor TP-GMM without and with the same cue scale, the movement-primitive peers,
#: and ``promp-oracle`` (told which object matters at which event: an upper bound, never a peer).
CONDITIONS = ("none", "bayes", "tpgmm", "tpgmm-bayes", "promp", "promp-via", "dmp", "promp-oracle")
#: The teachers: label -> (profile, spread in m or None for the profile's own).
TEACHERS = {"naive": ("naive", None), "2 mm": ("naive", 0.002), "1 cm": ("naive", 0.01), "3 cm": ("naive", 0.03),
            "graded": ("graded", None), "different": ("different", None), "expert": ("expert", None)}
#: Demonstrations per session (the tuning cell's number, for every teacher).
N_DEMOS = 5
#: The two sizes: sessions x new situations per (teacher, condition) cell. The small one is what fits the
#: report's budget beside the other studies (measured CPU per session preparation and per episode are
#: printed by study 10, with what the full size costs); more sessions rather than more situations,
#: because sessions (the teacher varies between them) are the population unit.
SIZES = {"small": {"n_sessions": 5, "n_situations": 4}, "full": {"n_sessions": 10, "n_situations": 10}}
#: Set to 1 to run the full size (``make report-full``); unset, empty or 0: the small size.
SIZE_ENV = "CUEBENCH_FULL"
#: Expected build time (s) on one core per size, the report scheduler's last fallback.
EXPECTED_S = {"small": 140.0, "full": 500.0}


def size_name(environ=None) -> str:
    """``"full"`` when :data:`SIZE_ENV` is ``1`` in ``environ`` (default ``os.environ``), ``"small"`` when it is
    unset, empty or ``0``; any other value is an error (a typo must not silently run the small size)."""
    value = (os.environ if environ is None else environ).get(SIZE_ENV, "").strip()
    if value in ("", "0"):
        return "small"
    if value == "1":
        return "full"
    raise CuebenchError(f"{SIZE_ENV}: expected 1 (full size) or 0 / unset (small size), got {value!r}")


def design(size: str) -> dict:
    """The design of one size: teachers, conditions, demonstrations, sessions, situations, base seed."""
    if size not in SIZES:
        raise CuebenchError(f"peer experiment size: expected one of {', '.join(SIZES)}, got {size!r}")
    return {"teachers": {k: list(v) for k, v in TEACHERS.items()}, "conditions": ",".join(CONDITIONS),
            "n_demos": N_DEMOS, **SIZES[size], "base_seed": EVALUATION_BASE_SEED, "size": size}


def run_peers(size: str, jobs: int = 1, progress: bool = False) -> xr.Dataset:
    """Run every teacher of :data:`TEACHERS` at ``size``; one dataset over (teacher, condition, session, situation).

    A teacher that cannot demonstrate some session (a :class:`CuebenchError` from the teacher) is
    left out and named in the ``not_run_json`` attribute, not hidden.
    """
    d = design(size)
    runs, costs, not_run = {}, {}, {}
    for label, (profile, spread) in TEACHERS.items():
        try:
            ds = run_protocol_experiment(profile, d["n_demos"], d["conditions"], d["n_sessions"], d["n_situations"],
                                         d["base_seed"], jobs=jobs, progress=progress, spread=spread)
        except CuebenchError as exc:
            not_run[label] = str(exc).splitlines()[0]
            continue
        costs[label] = {k: ds.attrs[k] for k in ("teacher", "spread", "preparation_s", "episodes_s",
                                                 "preparation_cpu_s", "episodes_cpu_s")}
        runs[label] = ds.assign_attrs({}).copy()
        runs[label].attrs = {}
    if not runs:
        raise CuebenchError(f"peer experiment: no teacher could demonstrate: {not_run}")
    out = xr.concat(list(runs.values()), dim=pd.Index(list(runs), name="teacher"), combine_attrs="drop")
    out.attrs.update(size=size, n_sessions=d["n_sessions"], n_situations=d["n_situations"], demos=d["n_demos"],
                     base_seed=d["base_seed"], conditions=d["conditions"], teachers_json=json.dumps(costs),
                     not_run_json=json.dumps(not_run))
    return out


def teacher_run(ds: xr.Dataset, teacher: str) -> xr.Dataset:
    """One teacher's experiment out of the combined file (the shape :func:`run_experiment` returns)."""
    if teacher not in ds["teacher"].values:
        raise CuebenchError(f"peer experiment: no teacher {teacher!r}; has {', '.join(map(str, ds['teacher'].values))}")
    return ds.sel(teacher=teacher, drop=True)


def _inputs(size: str) -> dict:
    return {"design": design(size), "tuned_alpha": TUNED_ALPHA, "bayes_default": DEFAULT_BAYES_MODEL,
            "shape_prior": SHAPE_PRIOR.key()["sha256"], "speech_detector": DETECTOR.key()["sha256"],
            "code_sha256": source_digest(CODE)}


def _check(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if "success" not in ds or ds["success"].dims != ("teacher", "condition", "session", "situation"):
            raise CuebenchError(f"{path}: not a peer experiment file (no 4-d 'success')")
        json.loads(ds.attrs["teachers_json"])


def _builder(size: str):
    def build(path: Path) -> None:
        jobs = count_from_env(JOBS_ENV, available_cores(), "worker processes")
        write_netcdf(run_peers(size, jobs=jobs, progress=True), path)
    return build


def peer_derived(size: str) -> Derived:
    """The derived file of one size (its own file name and key)."""
    d = design(size)
    return Derived("experiment_peers", f"experiment_peers_{size}.nc", build=_builder(size),
                   inputs=lambda: _inputs(size),
                   check=_check, needs=("speech_detector", "shape_prior"), expected_s=EXPECTED_S[size],
                   description=f"{', '.join(TEACHERS)} teachers, {d['n_demos']} demos, {d['conditions']}: "
                               f"{d['n_sessions']} evaluation sessions x {d['n_situations']} situations ({size} size)")


#: The derivative of the size the environment selects (read once, at import: the report's data
#: builds and study kernels inherit the environment of the command that started them).
PEER_EXPERIMENT = peer_derived(size_name())


def load() -> xr.Dataset:
    """The peer experiment of the selected size (built first when missing or stale)."""
    path = ensure(PEER_EXPERIMENT)
    with xr.open_dataset(path) as ds:
        return ds.load()
