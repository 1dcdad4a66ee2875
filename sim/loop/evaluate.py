"""Evaluation of the teaching loop: success in situations the robot never saw.

A session is: a simulated teacher gives N demonstrations (optionally annotated
with gaze and speech cues), the robot learns the skill and reproduces it in M
new situations drawn from the same seed. Everything derives from one seed
through :class:`numpy.random.SeedSequence`, so a seed gives the same numbers.
Situations run in parallel in forked worker processes (``jobs``, over pipes: no port is
opened) or on a Dask cluster (``scheduler=ADDRESS``, joblib's dask backend); results are
identical. The cluster runs this project's code and returns results by pickle, so it must be
trusted as much as this machine (:func:`backend`).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import threading
import time

import numpy as np
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import check_alpha
from cuebench.models.common.io import write_json
from cuebench.models.mixtures.skill import SkillModel
from cuebench.sim.loop.bayes_priors import DEFAULT_MODEL, covariance_scale
from cuebench.sim.loop.reproduce import learn, learn_joint_prior, reproduce
from cuebench.sim.loop.run_cache import RUN_CACHE_ENV, run_cache_dir
from cuebench.sim.robot.arms import check_robot, get_arm
from cuebench.sim.teacher.demonstrator import PROFILES, Teacher
from cuebench.sim.teacher.faults import check_cue_fault
from cuebench.sim.teacher.population import CueReliability
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
from cuebench.sim.world.situations import Situation, cube_z, cylinder_z, nearest_distance, situation_features
from cuebench.sim.world.stacking import StackingWorld
from scipy.stats import binomtest

PRIORS = ("none", "alpha", "bayes")


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n (scipy's ``binomtest(...).proportion_ci``)."""
    if n <= 0:
        raise CuebenchError("wilson: need at least one trial")
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    p = k / n   # clamp: at k = 0 or k = n rounding could put a bound a hair past p
    return float(min(p, max(0.0, ci.low))), float(max(p, min(1.0, ci.high)))


#: One world per process and thread (forked workers and Dask's worker threads each make their own).
_WORLDS: dict = {}


def _world(robot: str = "hoap3") -> StackingWorld:
    key = (os.getpid(), threading.get_ident(), robot)
    if key not in _WORLDS:
        _WORLDS[key] = StackingWorld(robot=robot)
    return _WORLDS[key]


def run_episode(model, situation, kwargs: dict) -> dict:
    """One reproduction; the JSON-ready outcome with its situation."""
    # The world rebuilds its scene (resetSimulation) before every episode after its first, so an
    # episode's outcome does not depend on what ran before (tested equal to a fresh client's, to
    # the bit) and the client's start-up is paid once per worker.
    r = reproduce(model, situation, _world(kwargs.get("robot", "hoap3")), **kwargs)
    d = r.as_dict()
    d.update(cylinder=situation.cylinder.tolist(), cube=situation.cube.tolist(),
             cylinder_yaw=situation.cylinder_yaw, cube_yaw=situation.cube_yaw)
    return d


@contextlib.contextmanager
def backend(scheduler):
    """joblib's backend for the block: the default (local), or Dask at ``scheduler`` (an address).

    Trust: the cluster's workers run this project's code (sent to them pickled, with the model
    and situations) and their results come back as pickles, which run code when loaded. A
    scheduler is therefore to be trusted as much as this machine: one's own cluster, reached over a
    network one controls (Dask's TLS, ``tls://`` addresses, protects the link, not against the
    cluster). Without a scheduler nothing listens: local workers talk over pipes.
    """
    if scheduler is None:
        yield None
        return
    import joblib
    from distributed import Client

    client = Client(scheduler, timeout=20)
    try:
        with joblib.parallel_config(backend="dask"):
            yield client
    finally:
        client.close()


def _ignore_interrupts() -> None:
    # Workers leave Ctrl-C to the parent, which stops them (Pool.terminate): a terminal's Ctrl-C
    # reaches the whole process group, and each worker would otherwise print its own traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_star(args):
    return run_episode(*args)


def run_situations(model, situations, kwargs: dict, jobs: int = 1, scheduler=None, progress: bool = False):
    """Reproduce in each situation: in this process, in ``jobs`` forked workers, or on a Dask cluster.

    Results come back in the order of ``situations`` and do not depend on ``jobs`` (each episode
    has its own world). On Ctrl-C the workers are stopped before :class:`KeyboardInterrupt`
    propagates, so none outlives the command or prints its own traceback. Local workers talk over
    pipes (no port is opened); a Dask cluster runs this code and returns pickles (:func:`backend`).
    """
    import multiprocessing

    from tqdm import tqdm   # plain text bar: tqdm.auto warns "IProgress not found" in a kernel without ipywidgets

    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise CuebenchError(f"jobs: must be a whole number >= 1, got {jobs!r}")
    bar = dict(total=len(situations), disable=not progress, desc="situations", leave=False)
    if scheduler is not None:
        from joblib import Parallel, delayed

        with backend(scheduler):
            it = Parallel(n_jobs=-1, return_as="generator")(delayed(run_episode)(model, s, kwargs) for s in situations)
            return list(tqdm(it, **bar))
    if int(jobs) == 1:
        return list(tqdm((run_episode(model, s, kwargs) for s in situations), **bar))
    # fork: the workers start at once, with the model already in memory (no re-import)
    with multiprocessing.get_context("fork").Pool(int(jobs), initializer=_ignore_interrupts) as pool:
        return list(tqdm(pool.imap(_run_star, [(model, s, kwargs) for s in situations]), **bar))


#: Directory where :func:`evaluate` memoizes sessions within one report run (set by ``cuebench.sim.workbench.report.scheduling``).
CACHE_ENV = RUN_CACHE_ENV


def _cache_file(key: dict):

    root = run_cache_dir()
    if root is None:
        return None
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:24]
    return root / f"evaluate-{digest}.json"


def _read_cached(path):
    """A memoized result, or None when absent or unreadable (then recomputed and rewritten).

    Entries are written atomically, so a reader never sees one half-written; an unreadable one
    can only come from outside (a disk error, a hand edit) and must not end the run.
    """
    try:
        out = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return out if isinstance(out, dict) and "outcomes" in out else None


def evaluate(teacher: str = "expert", n_demos: int = 6, priors: str = "none", n_situations: int = 100,
             seed: int = 0, *, alpha: float = 0.5, covariance: str = "paper", ik_method: str = "geometric",
             bayes_model: str | None = None, jobs: int = 1, scheduler=None, progress: bool = False,
             cue_fault: str = "none", demos: xr.Dataset | None = None, bayes_kwargs=None,
             spread: float | None = None, cue_reliability=None, bic_points: float | None = None,
             robot: str = "hoap3") -> dict:
    """One evaluation session; returns the JSON-ready result (see ``cuebench evaluate``).

    When ``$CUEBENCH_RUN_CACHE`` names a directory (``python -m cuebench.sim.workbench.report`` sets a fresh one per
    run) and the demonstrations are the seed's own (``demos`` not given), the result is memoized
    there: studies asking for the same session (same arguments; ``jobs`` and ``scheduler`` do not
    change results) share one computation within a report run. A reused result has
    ``"cached": true``; its timings are those of the computation.

    ``spread`` and ``cue_reliability`` are the teacher's settings
    (:class:`cuebench.sim.teacher.demonstrator.Teacher`); the result records the session's cue
    reliability and the demonstrated situations (``demonstrated``, rows of
    :func:`cuebench.sim.world.situations.situation_features`) and each outcome's ``novelty``
    (distance to the nearest demonstrated situation, m). ``bic_points`` selects K by the BIC with
    an effective sample size (:func:`cuebench.sim.loop.reproduce.learn`); None is the paper's BIC.
    ``robot`` is the arm that reproduces (:data:`cuebench.sim.robot.ROBOTS`; HOAP-3 the paper's).
    ``cue_fault`` is the session's cue fault (:mod:`cuebench.sim.teacher.faults`), recorded in the result.
    """

    # inputs are checked before they form the cache key, so bad ones fail with the same clear errors
    if priors not in PRIORS:
        raise CuebenchError(f"priors: expected one of {PRIORS}, got {priors!r}")
    check_robot(robot)
    if ik_method not in get_arm(robot).ik_methods:
        raise CuebenchError(f"ik: expected one of {get_arm(robot).ik_methods} for the {robot} arm, got {ik_method!r}")
    if priors == "alpha":
        check_alpha(alpha)
    if isinstance(n_situations, bool) or not isinstance(n_situations, (int, np.integer)) or n_situations < 1:
        raise CuebenchError(f"situations: need a whole number of at least 1, got {n_situations!r}")
    if demos is None and (isinstance(n_demos, bool) or not isinstance(n_demos, (int, np.integer))):
        raise CuebenchError(f"demos: expected a whole number of demonstrations, got {n_demos!r}")
    seeds(seed)  # a clear error for a negative or non-integer seed
    if demos is None and teacher not in PROFILES:
        raise CuebenchError(f"teacher: expected one of {PROFILES}, got {teacher!r}")
    if demos is None:  # the teacher's settings, checked (and made JSON-ready) before the key
        t_check = Teacher(teacher, seed=0, spread=spread, cue_reliability=cue_reliability)
        cue_reliability = None if cue_reliability is None else t_check.cue_reliability.as_dict()
    if priors == "bayes" and bayes_model is None:
        bayes_model = DEFAULT_MODEL
    cue_fault = check_cue_fault(cue_fault)
    # arguments that do not matter for these priors are left out, so equal sessions share a key
    key = dict(teacher=teacher, n_demos=int(n_demos), priors=priors, n_situations=int(n_situations),
               seed=int(seed), alpha=float(alpha) if priors == "alpha" else None, covariance=covariance,
               ik_method=ik_method, bayes_model=bayes_model if priors == "bayes" else None,
               bayes_kwargs=bayes_kwargs)
    if cue_fault != "none":   # old keys unchanged for the teacher without a fault
        key.update(cue_fault=cue_fault)
    if spread is not None or cue_reliability is not None:  # old keys unchanged for the default teachers
        key.update(spread=spread, cue_reliability=cue_reliability)
    if bic_points is not None:
        SkillModel(bic_points=bic_points)  # a clear error for a bad value
        key.update(bic_points=float(bic_points))
    if robot != "hoap3":  # old keys unchanged for the paper's arm
        key.update(robot=robot)
    cached = _cache_file(key) if demos is None else None
    hit = _read_cached(cached) if cached is not None else None
    if hit is not None:
        hit["cached"] = True
        return hit
    out = _evaluate(teacher, n_demos, priors, n_situations, seed, alpha=alpha, covariance=covariance,
                    ik_method=ik_method, bayes_model=bayes_model, jobs=jobs, scheduler=scheduler,
                    progress=progress, cue_fault=cue_fault, demos=demos,
                    bayes_kwargs=bayes_kwargs, spread=spread, cue_reliability=cue_reliability, bic_points=bic_points,
                    robot=robot)
    if cached is not None:

        cached.parent.mkdir(parents=True, exist_ok=True)
        write_json(out, cached)
        out = json.loads(cached.read_text())  # the same JSON types whether computed or reused
    return out


def _demonstrated(demos: xr.Dataset):
    """The demonstrated situations as the robot saw them, or None if the set lacks the cylinder or the cube."""
    if not {"position_cylinder", "position_cube"} <= set(demos):
        return None
    cyl = demos["position_cylinder"].transpose("demo", "space").values
    cube = demos["position_cube"].transpose("demo", "space").values
    yaw = demos["yaw_cube"].values if "yaw_cube" in demos else np.zeros(len(cube))
    return [Situation(np.r_[c[:2], cylinder_z()], 0.0, np.r_[b[:2], cube_z()], float(y))
            for c, b, y in zip(cyl, cube, yaw)]


def _evaluate(teacher, n_demos, priors, n_situations, seed, *, alpha, covariance, ik_method, bayes_model, jobs,
              scheduler, progress, cue_fault, demos, bayes_kwargs, spread, cue_reliability,
              bic_points, robot) -> dict:
    t0 = time.perf_counter()
    if demos is None:
        demos = session_demos(teacher, n_demos, seed, cues=priors != "none", cue_fault=cue_fault,
                              spread=spread, cue_reliability=cue_reliability)
    t_demo = time.perf_counter()
    model = learn(demos, covariance=covariance, random_state=seeds(seed)["model"] % (2 ** 31), bic_points=bic_points)
    kwargs = dict(priors=priors, alpha=alpha, ik_method=ik_method)
    if robot != "hoap3":
        kwargs["robot"] = robot
    if ik_method == "jacobian":   # the joint-space constraint, from the same demonstrations
        kwargs["joint_prior"] = learn_joint_prior(demos, random_state=seeds(seed)["model"] % (2 ** 31))
    bayes_info = None
    if priors == "bayes":
        scale, bayes_info = covariance_scale(demos, model, which=bayes_model, seed=seed, **(bayes_kwargs or {}))
        kwargs["cov_scale"] = scale
    t_learn = time.perf_counter()
    sits = new_situations(n_situations, seed)
    rows = run_situations(model, sits, kwargs, jobs=jobs, scheduler=scheduler, progress=progress)
    t_run = time.perf_counter()
    demonstrated = _demonstrated(demos)
    if demonstrated is not None:
        for r, s in zip(rows, sits):
            r["novelty"] = float(nearest_distance([s], demonstrated)[0])
    k = int(sum(r["success"] for r in rows))
    lo, hi = wilson(k, len(rows))
    return {
        "teacher": demos.attrs.get("teacher", teacher), "demos": int(demos.sizes["demo"]), "priors": priors,
        "alpha": alpha if priors == "alpha" else None, "bayes_model": bayes_info, "covariance": covariance,
        "ik": ik_method, "robot": robot, "seed": int(seed), "situations": len(rows), "successes": k,
        "success_rate": k / len(rows), "ci95": [lo, hi],
        "components": {o: int(g.n_components_) for o, g in model.frame_gmms_.items()},
        "bic_points": bic_points, "spread": demos.attrs.get("spread"),
        "cue_fault": str(demos.attrs.get("cue_fault", cue_fault)), "demonstrated": None if demonstrated is None
        else situation_features(demonstrated).tolist(),
        "cue_reliability": {k: float(demos.attrs[f"cue_{k}"]) for k in CueReliability().as_dict() if f"cue_{k}" in demos.attrs},
        "outcomes": rows,
        "timings": {"demonstrations_s": t_demo - t0, "learning_s": t_learn - t_demo,
                    "reproduction_s": t_run - t_learn, "total_s": t_run - t0,
                    "per_episode_s": float(np.mean([r["wall_time"] for r in rows]))},
    }
