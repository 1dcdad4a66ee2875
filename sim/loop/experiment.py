"""Paired experiments over many teacher sessions (``cuebench experiment``).

Session ``i`` of an experiment with base seed ``SEED`` is an independent teacher
session whose seed :func:`session_seed` derives from ``(SEED, i)``. Within a
session every condition learns from the same demonstrations and is tested in
the same ``M`` new situations (a paired design), so differences between
conditions are not differences of luck. A condition names its skill-learning method
(:data:`cuebench.sim.loop.methods.METHODS`, default the paper's); each method a session's conditions
name is fitted once on its demonstrations, and every method's skill is reproduced by the same
planner, IK, servo and physics. The outcomes are one NetCDF dataset
(:func:`to_dataset`): ``success``, ``grasp_error``, ``drop_error`` over
(condition, session, situation) and the test situations, stored once.

Sessions are prepared (demonstrations, learning, the Bayesian factors) and
episodes run with joblib locally or on a Dask cluster (``scheduler=ADDRESS``, which runs this
project's code and returns results by pickle: a cluster trusted as much as this machine);
every episode is a fresh PyBullet world, so results do not depend on where or in
which order they ran.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
import xarray as xr
from cuebench.models import __version__
from cuebench.models.common.data import cue_names, cue_variable
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import UNINFORMATIVE, check_alpha
from cuebench.models.success_analysis.success import fit_success
from cuebench.sim.cores import available_cores
from cuebench.sim.loop.bayes_priors import (
    DEFAULT_CUES,
    REPRODUCTION_MODELS,
    covariance_scale,
    ensure_calibration,
    ensure_shape_prior,
    ensure_trust_prior,
)
from cuebench.sim.loop.evaluate import _ignore_interrupts, backend, run_episode
from cuebench.sim.loop.methods import METHODS, SCALABLE, learn_paper
from cuebench.sim.teacher.cue_sources import CUES, parse_cues
from cuebench.sim.robot.arms import check_robot, get_arm
from cuebench.sim.teacher.demonstrator import PROFILES, Teacher
from cuebench.sim.teacher.faults import check_cue_fault, rolled_cues
from cuebench.sim.teacher.population import CueReliability, check_cue_reliability
from cuebench.sim.teacher.real_voice import check_voice
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
from cuebench.sim.world.situations import YAW_LEVER

PRIORS = ("none", "alpha", "bayes")
#: Cue models whose covariance scale reads nothing but the demonstrations' cues (model (d): the
#: relation learned across expert sessions, applied to the session's joint cue), so it can scale
#: any method's covariances; the others score the paper's GMR envelopes.
SCALE_ANY_METHOD = ("d",)


@dataclass(frozen=True)
class Condition:
    """How one condition learns and reproduces: a skill-learning method, and Eq. 3 (``alpha``), a
    Bayesian model, or neither, on its covariances.

    ``point``: the Bayesian model's cue-strength relation at its posterior mean;
    ``placebo``: the Bayesian model given the cue traces rolled in time by half the duration;
    ``only_cue``: the Bayesian model given that cue alone, every other cue replaced by the
    constant 1 (:data:`cuebench.models.cues.fusion.UNINFORMATIVE`, the joint cue's neutral element, so
    the model's joint cue is that cue's trace; the same stored calibration);
    ``method``: a name of :data:`cuebench.sim.loop.methods.METHODS` (default the paper's);
    ``cues``: the registered cues whose N-cue product it learns from (``None``: gaze and speech).
    Conditions of one session with other cue sets share its demonstrations: the session computes
    every cue any of them names, and each condition sees only its own.
    """

    name: str
    priors: str = "none"
    alpha: float = 0.5
    bayes_model: str | None = None
    point: bool = False
    placebo: bool = False
    method: str = "paper"
    cues: tuple | None = None
    only_cue: str | None = None

    def __post_init__(self):
        if self.cues is not None:
            try:
                object.__setattr__(self, "cues", parse_cues(",".join(self.cues) if not isinstance(self.cues, str)
                                                            else self.cues))
            except CuebenchError as exc:
                raise CuebenchError(f"condition {self.name!r}: {exc}") from None
            if self.bayes_model == "c" and self.cues != DEFAULT_CUES:
                raise CuebenchError(f"condition {self.name!r}: model (c)'s calibrated prior is for the cues "
                                    f"{', '.join(DEFAULT_CUES)} only, got {', '.join(self.cues)}")
        if self.method not in METHODS:
            raise CuebenchError(f"condition {self.name!r}: method must be one of {', '.join(METHODS)}, "
                                f"got {self.method!r}")
        if self.method not in SCALABLE and self.priors != "none":
            raise CuebenchError(f"condition {self.name!r}: method {self.method!r} takes no cue priors "
                                f"(only {', '.join(SCALABLE)} do)")
        if self.method != "paper" and (self.priors == "alpha" or (
                self.priors == "bayes" and self.bayes_model not in SCALE_ANY_METHOD)):
            raise CuebenchError(f"condition {self.name!r}: method {self.method!r} takes cue priors only from "
                                f"Bayesian model(s) {', '.join(SCALE_ANY_METHOD)} (the others score the "
                                "paper's GMR envelopes)")
        if self.priors not in PRIORS:
            raise CuebenchError(f"condition {self.name!r}: priors must be one of {PRIORS}, got {self.priors!r}")
        if self.priors == "alpha":
            check_alpha(self.alpha)
        if self.priors == "bayes" and self.bayes_model not in REPRODUCTION_MODELS:
            raise CuebenchError(f"condition {self.name!r}: bayes model must be one of {REPRODUCTION_MODELS}")
        if (self.point or self.placebo or self.only_cue) and self.priors != "bayes":
            raise CuebenchError(f"condition {self.name!r}: point, placebo and one cue go with a Bayesian model")

    @property
    def needs_cues(self) -> bool:
        return self.priors != "none"

    @property
    def cue_names(self) -> tuple:
        """The cues it learns from (:data:`DEFAULT_CUES` unless ``cues`` names others)."""
        return DEFAULT_CUES if self.cues is None else tuple(self.cues)


def session_cues(conditions) -> tuple:
    """The cues a session computes for ``conditions``: every cue one of them learns from, in registry order."""
    wanted = {n for c in conditions if c.needs_cues for n in c.cue_names} or set(DEFAULT_CUES)
    return tuple(n for n in CUES if n in wanted)


def only_cues(ds: xr.Dataset, cues) -> xr.Dataset:
    """The demonstrations with the cue traces of ``cues`` only (the others' ``p_<cue>`` dropped)."""
    missing = [n for n in cues if cue_variable(n) not in ds]
    if missing:
        raise CuebenchError(f"demonstration set: no cue trace for {', '.join(missing)}")
    return ds.drop_vars([cue_variable(n) for n in cue_names(ds) if n not in cues])


def session_seed(base: int, i: int) -> int:
    """Seed of session ``i`` of an experiment with base seed ``base`` (independent streams)."""
    seeds(base)  # a clear error for a negative or non-integer base
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0:
        raise CuebenchError(f"session index: expected a non-negative integer, got {i!r}")
    ss = np.random.SeedSequence(int(base), spawn_key=(int(i),))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def session_seeds(base: int, n: int) -> list[int]:
    """Seeds of sessions 0..n-1 of an experiment with base seed ``base``."""
    return [session_seed(base, i) for i in range(int(n))]


def one_cue(ds: xr.Dataset, name: str) -> xr.Dataset:
    """The demonstrations with cue ``name`` alone: every other cue trace the constant 1
    (:data:`cuebench.models.cues.fusion.UNINFORMATIVE`), so the joint cue is ``name``'s trace."""
    names = cue_names(ds)
    if name not in names:
        raise CuebenchError(f"one cue: the demonstrations carry no {cue_variable(name)} (cues: {', '.join(names)})")
    return ds.assign({cue_variable(n): xr.full_like(ds[cue_variable(n)], UNINFORMATIVE, dtype=float)
                      for n in names if n != name})


def _condition_plan(cond: Condition, ds, skills: dict, seed: int, priors_by_model: dict):
    """(skill, reproduce kwargs) for one condition of one session; ``skills`` maps a method to its fit.

    The Bayesian factor is computed with the paper's model (its envelope inputs and joint cue); for
    another method only a factor that reads the cues alone is allowed (:data:`SCALE_ANY_METHOD`).
    """
    kwargs = {"priors": cond.priors, "alpha": cond.alpha}
    skill = skills[cond.method]
    if cond.needs_cues and set(cue_names(ds)) != set(cond.cue_names):
        ds = only_cues(ds, cond.cue_names)   # the session computed more cues than this condition uses
        skills = {**skills, "paper": learn_paper(ds, seed)}      # the same GMMs (memo), its own joint cue
        skill = skills["paper"] if cond.method == "paper" else skill
    if cond.priors != "bayes":
        return skill, kwargs
    paper = skills["paper"]
    if cond.placebo or cond.only_cue:
        ds = rolled_cues(ds) if cond.placebo else one_cue(ds, cond.only_cue)
        paper = learn_paper(ds, seed)      # the same GMMs (memo), other cues
        if cond.method == "paper":
            skill = paper
    extra = priors_by_model.get((cond.bayes_model, cond.cue_names), priors_by_model.get(cond.bayes_model, {}))
    scale, _ = covariance_scale(ds, paper, which=cond.bayes_model, seed=seed, point=cond.point, **extra)
    kwargs["cov_scale"] = scale
    return skill, kwargs


def prepare_session(seed: int, teacher: str, n_demos: int, conditions, n_situations: int, cues: bool = True,
                    priors_by_model: dict | None = None, *, spread: float | None = None, cue_reliability=None,
                    cue_fault: str = "none", sensor_noise: float = 1.0, detector=None, voice: str = "espeak"):
    """One session: its test situations, per condition the learned skill and reproduction kwargs, and what
    the teacher showed (:func:`demonstrated`). Each method named by a condition is fitted once.
    ``cue_fault``, ``sensor_noise``, ``detector`` and ``voice`` go to
    :func:`cuebench.sim.teacher.sessions.session_demos` (the same demonstrations for every condition)."""
    names = session_cues(conditions)
    ds = session_demos(teacher, n_demos, seed, cues=cues and (True if names == DEFAULT_CUES else names),
                       spread=spread, cue_reliability=cue_reliability,
                       cue_fault=cue_fault, sensor_noise=sensor_noise, detector=detector, voice=voice)
    skills = {"paper": learn_paper(ds, seed)}     # the cue factors read the paper's model too
    for c in conditions:
        if c.method not in skills:
            skills[c.method] = METHODS[c.method](ds, seed)
    plans = [_condition_plan(c, ds, skills, seed, priors_by_model or {}) for c in conditions]
    return new_situations(n_situations, seed), plans, demonstrated(ds)


#: The cue reliability of a session recorded per session (a demonstration set's ``cue_*`` attrs).
CUE_FIELDS = tuple(CueReliability().as_dict())


def demonstrated(ds: xr.Dataset) -> dict:
    """The demonstrated situations of a demonstration set as the robot saw them, and its cue reliability."""
    out = {"cylinder": ds["position_cylinder"].values.astype(float), "cube": ds["position_cube"].values.astype(float),
           "cylinder_yaw": ds["yaw_cylinder"].values.astype(float), "cube_yaw": ds["yaw_cube"].values.astype(float)}
    out.update({f"cue_{k}": float(ds.attrs.get(f"cue_{k}", np.nan)) for k in CUE_FIELDS})
    return out


def check_teacher(teacher, spread=None, cue_reliability=None):
    """Clear errors for a teacher setting that cannot run (the checks of :class:`Teacher`, before any work)."""
    if teacher not in PROFILES:
        raise CuebenchError(f"teacher: expected one of {', '.join(PROFILES)}, got {teacher!r}")
    t = Teacher(teacher, seed=0, spread=spread, cue_reliability=cue_reliability)
    return t.spread, (None if cue_reliability is None else t.cue_reliability)


def novelty(ds: xr.Dataset) -> xr.DataArray:
    """Distance (m) of each test situation from the nearest demonstrated one of its session (session, situation).

    The distance of :func:`cuebench.sim.world.situations.nearest_distance`: Euclidean over the
    cylinder's x, y, the cube's x, y and ``YAW_LEVER`` times the cube's yaw, computed from the
    experiment's file (``cylinder``, ``cube``, ``cube_yaw`` and their ``demo_`` counterparts).
    """
    need = ("cylinder", "cube", "cube_yaw", "demo_cylinder", "demo_cube", "demo_cube_yaw")
    missing = [v for v in need if v not in ds]
    if missing:
        raise CuebenchError(f"novelty: the experiment carries no {', '.join(missing)} (written before the "
                            "demonstrated situations were stored?)")

    def features(cyl, cube, yaw):
        return np.concatenate([cyl[..., :2], cube[..., :2], YAW_LEVER * yaw[..., None]], axis=-1)

    test = features(ds["cylinder"].values, ds["cube"].values, ds["cube_yaw"].values)              # (S, M, 5)
    demo = features(ds["demo_cylinder"].values, ds["demo_cube"].values, ds["demo_cube_yaw"].values)  # (S, N, 5)
    d = np.linalg.norm(test[:, :, None, :] - demo[:, None, :, :], axis=-1).min(axis=2)
    return xr.DataArray(d, dims=("session", "situation"), coords={"session": ds["session"].values},
                        attrs={"units": "m", "description": "distance from the nearest demonstrated situation"})


def check_design(teacher, n_demos, conditions, n_sessions, n_situations, cues: bool = True, *,
                 spread=None, cue_reliability=None):
    """Clear errors for a design that cannot run; returns the conditions as a list."""
    check_teacher(teacher, spread, cue_reliability)
    conditions = list(conditions)
    if not conditions or not all(isinstance(c, Condition) for c in conditions):
        raise CuebenchError("conditions: expected at least one Condition")
    names = [c.name for c in conditions]
    if len(set(names)) != len(names):
        raise CuebenchError(f"conditions: names must be distinct, got {names}")
    for name, v, least in (("sessions", n_sessions, 2), ("situations", n_situations, 1), ("demos", n_demos, 2)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise CuebenchError(f"{name}: need a whole number of at least {least}, got {v!r}")
    needing = [c.name for c in conditions if c.needs_cues]
    if not cues and needing:
        raise CuebenchError(f"condition {needing[0]!r} needs cue traces, but the teacher sessions have none")
    return conditions


def _shared_priors(conditions) -> dict:
    """Cross-session calibrations loaded once here, so workers need not build or read them."""
    used = {c.bayes_model for c in conditions if c.priors == "bayes"}
    out = {}
    if "d" in used:
        out["d"] = {"shape_prior": ensure_shape_prior()}
    for names in {c.cue_names for c in conditions if c.priors == "bayes" and c.bayes_model == "d"} - {DEFAULT_CUES}:
        out[("d", names)] = {"shape_prior": ensure_shape_prior(cues=names)}   # (d) calibrated on these cues
    if "c" in used:
        out["c"] = {"cue_prior": ensure_calibration()}
    if "trust" in used:
        out["trust"] = {"trust_prior": ensure_trust_prior(), "shape_prior": out.get("d", {}).get("shape_prior")
                        or ensure_shape_prior()}
    return out


def _parallel(tasks, n: int, jobs: int, scheduler, progress: bool, desc: str):
    from joblib import Parallel

    if scheduler is not None:
        return _collect(Parallel(n_jobs=-1, return_as="generator")(tasks), n, progress, desc)
    if jobs == 1:
        return _collect((f(*a, **k) for f, a, k in tasks), n, progress, desc)
    # Forked workers (as cuebench.sim.loop.evaluate.run_situations): they start with this process's
    # modules imported, where a fresh worker process would import them again; results in task order.
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(jobs, initializer=_ignore_interrupts) as pool:
        return _collect(pool.imap(_call, tasks), n, progress, desc)


def _call(task):
    f, args, kwargs = task
    return f(*args, **kwargs)


def _collect(it, n: int, progress: bool, desc: str) -> list:
    if not progress:   # tqdm.auto warns on import in a notebook kernel without ipywidgets
        return list(it)
    from tqdm.auto import tqdm

    return list(tqdm(it, total=n, desc=desc, leave=False))


def run_experiment(teacher: str, n_demos: int, conditions, session_seed_list, n_situations: int, *,
                   cues: bool = True, jobs: int = 1, scheduler=None, progress: bool = False,
                   spread: float | None = None, cue_reliability=None, cue_fault: str = "none",
                   sensor_noise: float = 1.0, detector=None, robot: str = "hoap3",
                   voice: str = "espeak") -> xr.Dataset:
    """Run every condition in every session on the same situations; the outcomes as a Dataset.

    Parameters
    ----------
    teacher : a profile of :data:`cuebench.sim.teacher.demonstrator.PROFILES`
    n_demos : demonstrations per session (>= 2)
    conditions : sequence of :class:`Condition`
    session_seed_list : the sessions' seeds (>= 2), e.g. :func:`session_seeds`
    n_situations : test situations per session (>= 1), shared by the conditions
    cues : annotate the demonstrations with cue traces (conditions other than none need them)
    jobs, scheduler : joblib workers, or a Dask scheduler address (same results); the cluster runs
        this project's code and returns results by pickle, so trust it as much as this machine
        (:func:`cuebench.sim.loop.evaluate.backend`)
    spread : near-copies of one situation with this spread (m) whatever the profile (None: the profile's)
    cue_reliability : None (drawn per session from the profile's population), a number in [0, 1]
        (gaze and stress probabilities, no jitter) or a :class:`CueReliability`
    cue_fault : the sessions' cue fault (:data:`cuebench.sim.teacher.faults.CUE_FAULTS`), seen by every
        condition; recorded in the attrs
    sensor_noise : scale of the teacher's orientation-sensor errors (1 = default)
    detector : the speech detector of the cue traces (default the trained one); picklable
    robot : the arm that reproduces (:data:`cuebench.sim.robot.ROBOTS`), with its own IK;
        HOAP-3 (the paper's) by default
    voice : who narrates the demonstrations (:data:`cuebench.sim.teacher.real_voice.VOICES`): espeak-ng, or
        ``"real"``, a recorded speaker the detector never heard; seen by every condition, recorded in the attrs
    """
    from joblib import delayed

    sess = [int(s) for s in session_seed_list]
    for s in sess:
        seeds(s)
    conditions = check_design(teacher, n_demos, conditions, len(sess), n_situations, cues, spread=spread,
                              cue_reliability=cue_reliability)
    cue_fault = check_cue_fault(cue_fault)
    voice = check_voice(voice)
    Teacher(teacher, seed=0, sensor_noise=sensor_noise)   # a clear error for a bad sensor noise
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise CuebenchError(f"jobs: must be a whole number >= 1, got {jobs!r}")
    # The paper's arm reproduces with the defaults of reproduce(); another arm with its own IK.
    arm = {} if check_robot(robot) == "hoap3" else dict(robot=robot, ik_method=get_arm(robot).ik_methods[0])
    t0 = time.perf_counter()
    shared = _shared_priors(conditions)
    with backend(scheduler):
        timed = _parallel([delayed(_cpu_timed)(prepare_session, s, teacher, n_demos, conditions, n_situations,
                                               cues, shared, spread=spread, cue_reliability=cue_reliability,
                                               cue_fault=cue_fault, sensor_noise=float(sensor_noise),
                                               detector=detector, voice=voice)
                           for s in sess], len(sess), int(jobs), scheduler, progress, "sessions")
        prep, prep_cpu = [t[0] for t in timed], sum(t[1] for t in timed)
        t_prep = time.perf_counter()
        tasks = [delayed(_cpu_timed)(run_episode, model, sit, dict(kw, **arm))
                 for sits, plans, _ in prep for model, kw in plans for sit in sits]
        timed = _parallel(tasks, len(tasks), int(jobs), scheduler, progress, "episodes")
        rows, episodes_cpu = [t[0] for t in timed], sum(t[1] for t in timed)
    C, S, M = len(conditions), len(sess), int(n_situations)
    rows = np.array(rows, dtype=object).reshape(S, C, M).transpose(1, 0, 2)
    ds = to_dataset(rows, [c.name for c in conditions], sess, [p[0] for p in prep])
    ds = with_demonstrated(ds, [p[2] for p in prep])
    rel = check_cue_reliability(cue_reliability)
    ds.attrs.update(teacher=teacher, demos=int(n_demos), cues=int(bool(cues)), package_version=__version__, robot=robot,
                    cue_names=",".join(session_cues(conditions)) if cues else "",
                    spread=-1.0 if spread is None else float(spread), cue_fault=cue_fault, voice=voice,
                    sensor_noise=float(sensor_noise),
                    cue_reliability=-1.0 if rel is None else (rel.gaze if _plain(rel) else -2.0),
                    cue_reliability_json="null" if rel is None else json.dumps(rel.as_dict()),
                    conditions_json=_conditions_json(conditions), preparation_s=t_prep - t0,
                    episodes_s=time.perf_counter() - t_prep, preparation_cpu_s=prep_cpu, episodes_cpu_s=episodes_cpu)
    return ds


def _plain(rel: CueReliability) -> bool:
    """Whether ``rel`` is the one-number setting ``r`` (both probabilities ``r``, no jitter)."""
    return rel == CueReliability(gaze=rel.gaze, stress=rel.gaze)


def with_demonstrated(ds: xr.Dataset, shown) -> xr.Dataset:
    """``ds`` with each session's demonstrated situations (session, demo, ...) and cue reliability (session,)."""
    out = ds.copy()
    for k, dims, units in (("cylinder", ("session", "demo", "space"), "m"), ("cube", ("session", "demo", "space"), "m"),
                           ("cylinder_yaw", ("session", "demo"), "rad"), ("cube_yaw", ("session", "demo"), "rad")):
        out[f"demo_{k}"] = (dims, np.stack([d[k] for d in shown]),
                            {"units": units, "description": "demonstrated situation, as the robot saw it"})
    for k in CUE_FIELDS:
        out[f"cue_{k}"] = ("session", np.array([d[f"cue_{k}"] for d in shown], float),
                           {"description": f"the session's cue reliability: {k}"})
    return out.assign_coords(demo=np.arange(out.sizes["demo"]))


def _cpu_timed(f, *args, **kwargs):
    """``(f(*args, **kwargs), CPU seconds of this process spent in it)``: a cost that a busy machine inflates less
    than wall time (recorded as the attrs ``preparation_cpu_s`` and ``episodes_cpu_s``)."""
    c0 = time.process_time()
    out = f(*args, **kwargs)
    return out, time.process_time() - c0


def _conditions_json(conditions) -> str:
    return json.dumps([c.__dict__ for c in conditions])


def condition_records(ds: xr.Dataset) -> list[dict]:
    """The conditions of an experiment's file (its ``conditions_json`` attribute), one dict each.

    Files written before conditions had a ``method`` ran the paper's method: a record without
    one says ``"paper"``.
    """
    text = ds.attrs.get("conditions_json")
    if text is None:
        raise CuebenchError("experiment file: no conditions_json attribute (not written by cuebench experiment?)")
    try:
        records = json.loads(text)
    except (TypeError, ValueError) as exc:
        raise CuebenchError(f"experiment file: conditions_json is not JSON ({exc})") from None
    if not isinstance(records, list) or not all(isinstance(r, dict) and "name" in r for r in records):
        raise CuebenchError("experiment file: conditions_json is not a list of conditions")
    return [{**r, "method": r.get("method", "paper")} for r in records]


def _value(r, key):
    v = r[key]
    return np.nan if v is None else float(v)


def to_dataset(rows, names, session_seed_list, situations) -> xr.Dataset:
    """Outcomes ``rows`` (condition, session, situation) of episode dicts, and situations (session, situation)."""
    get = np.vectorize(_value, otypes=[float])
    succ = np.vectorize(lambda r: int(bool(r["success"])), otypes=[np.int8])(rows)
    dims = ("condition", "session", "situation")
    place = {k: np.array([[getattr(s, k) for s in ss] for ss in situations], float)
             for k in ("cylinder", "cube", "cylinder_yaw", "cube_yaw")}
    M = rows.shape[2]
    return xr.Dataset(
        {"success": (dims, succ, {"description": "1 when the cylinder ended stacked on the cube"}),
         "grasp_error": (dims, get(rows, "grasp_error"), {"units": "m", "description": "NaN where not reached"}),
         "drop_error": (dims, get(rows, "drop_error"), {"units": "m", "description": "NaN where not reached"}),
         "cylinder": (("session", "situation", "space"), place["cylinder"], {"units": "m"}),
         "cube": (("session", "situation", "space"), place["cube"], {"units": "m"}),
         "cylinder_yaw": (("session", "situation"), place["cylinder_yaw"], {"units": "rad"}),
         "cube_yaw": (("session", "situation"), place["cube_yaw"], {"units": "rad"})},
        coords={"condition": list(names), "session": np.asarray(session_seed_list, np.int64),
                "situation": np.arange(M), "space": ["x", "y", "z"]})


#: Movement-primitive peers (``promp-oracle`` is an upper bound, not a peer, so it is not contrasted).
PEER_PRIMITIVES = ("promp", "promp-via", "dmp")


def contrast_pairs(names) -> list[tuple[str, str]]:
    """Contrasts to report: every condition against ``none``, ``bayes`` against each control and
    each peer method, and ``tpgmm-bayes`` against ``tpgmm``."""
    names = list(names)
    pairs = [(c, "none") for c in names if c != "none" and "none" in names]
    if "bayes" in names:
        pairs += [("bayes", c) for c in ("alpha", "alpha-tuned", "bayes-point", "bayes-placebo", "bayes-gaze",
                                         "bayes-speech", "tpgmm", "tpgmm-bayes", *PEER_PRIMITIVES) if c in names]
    if "tpgmm-bayes" in names and "tpgmm" in names:
        pairs.append(("tpgmm-bayes", "tpgmm"))
    if not pairs:
        pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    return pairs


def summarize(ds, draws: int = 1000, seed: int = 0, pairs=None) -> dict:
    """The SUMMARY.json content: the Bayesian analysis of the outcomes plus what was run.

    ``pairs``: the contrasts ``(a, b)`` to report (default :func:`contrast_pairs` of the conditions).

    A fit that fails its checks (R-hat, bulk ESS, divergences) is refitted once with twice the
    draws and tuning and a higher target acceptance; ``diagnostics["attempts"]`` lists both, and a
    second failure stays ``"converged": false`` (never a silent number).
    """
    names = [str(c) for c in ds["condition"].values]
    y, pairs = ds["success"].values, contrast_pairs(names) if pairs is None else [tuple(p) for p in pairs]
    out = fit_success(y, names, pairs=pairs, draws=draws, tune=draws, seed=seed, cores=available_cores())
    attempts = [{"draws": int(draws), "tune": int(draws), "target_accept": 0.9, **out["diagnostics"]}]
    if not out["diagnostics"]["converged"]:
        out = fit_success(y, names, pairs=pairs, draws=2 * draws, tune=2 * draws, seed=seed, target_accept=0.95,
                          cores=available_cores())
        attempts.append({"draws": 2 * int(draws), "tune": 2 * int(draws), "target_accept": 0.95,
                         **out["diagnostics"]})
    out["diagnostics"]["attempts"] = attempts
    out["design"] = {k: (v.item() if hasattr(v, "item") else v) for k, v in ds.attrs.items()}
    out["design"].update(sessions=[int(s) for s in ds["session"].values], situations=int(ds.sizes["situation"]))
    return out
