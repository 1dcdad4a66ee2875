"""Incremental teaching (Fig. 2) and kinesthetic scaffolding (Sec. II-C).

* :func:`learning_curve`: after each demonstration the skill model is updated
  incrementally (direct or generative EM, the demonstrations are not kept) and
  reproduced in fresh situations: success against the number of demonstrations.
* :func:`scaffolding`: the robot reproduces in training situations; where it
  fails, the teacher holds a subset of joints and steers the hand with them
  while the robot drives the others; the corrected motion (read through the
  encoders) is added incrementally when it stacked and stayed near the
  teacher's own hand path; the scaffold fades: fewer joints are held at each
  attempt, until the robot acts alone.

Why the hand and the acceptance test: the model encodes the hand path, not the
joints. Copying the teacher's angles into the held joints while the robot's
other joints are off puts the hand wherever that mix takes it (40-160 mm from
the teacher's path with 1-3 joints held, naive seed 0), and learning those
motions undid the first attempt's gain (test success 0.07 -> 0.47 -> 0.00).
Steering the hand brings 3 held joints to 2-26 mm; with 1-2 held joints the
teacher often cannot show the motion, and learning every correction anyway
still lost the gain in one of three sessions (0.87 -> 0.00, seed 2).

* :func:`scaffolding_with_control`: the scaffold beside its yoked control, which gets
  the same number of ordinary observational demonstrations (:meth:`Teacher.demonstrate`)
  in the same training situations where the scaffold learned a correction, learned
  incrementally the same way and tested in the same situations: "kinesthetic
  corrections help" told apart from "more demonstrations in new situations help".

What the acceptance rule (:func:`accept_correction`) uses, and whether a teacher can know it:
that the corrected attempt stacked (the teacher watched the attempt they guided: yes), and
the mean distance between the hand and the teacher's own hand path for that attempt
(:func:`hand_deviation`; how far the arm strayed from where the teacher was moving it: yes,
the reference is the teacher's own intended motion, not the robot's or the test's). The
threshold (20 mm) is a fixed constant, the world's grasp tolerance, chosen before any
evaluation session; the simulation measures the deviation exactly where a person would judge
it by eye, which makes the rule a sharp version of one a teacher can apply. No ingredient
uses the test situations, the robot's model or anything only the simulator knows.
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.common.data import build_demo_set, select_demos
from cuebench.models.common.errors import CuebenchError
from cuebench.models.success_analysis.success import hdi_rule
from cuebench.models.mixtures.skill import SkillModel
from cuebench.sim.loop.evaluate import run_situations, wilson
from cuebench.sim.loop.reproduce import CHANNELS, execute, plan, with_elevation
from cuebench.sim.loop.run_cache import memo_fit
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
from cuebench.sim.world.situations import GRASP_TOL, sample_situations
from cuebench.sim.world.stacking import StackingWorld

#: Joints the teacher moves at successive attempts (0 pitch, 1 roll, 2 torsion, 3 elbow): the scaffold fades.
DEFAULT_SCHEDULE = ((0, 1, 2, 3), (0, 1, 3), (0, 3), (0,), ())


def hand_deviation(hand, reference) -> float:
    """Mean distance (m) between two hand paths of the same shape (n, 3), sample by sample."""
    a, b = np.asarray(hand, float), np.asarray(reference, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape or a.shape[0] < 1:
        raise CuebenchError(f"hand paths: expected two arrays of the same shape (n, 3), got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise CuebenchError("hand paths: contain NaN or infinite positions")
    return float(np.linalg.norm(a - b, axis=1).mean())


def accept_correction(stacked: bool, deviation: float, max_deviation: float = GRASP_TOL) -> bool:
    """Whether a teacher keeps a kinesthetic correction: it stacked and strayed at most ``max_deviation`` (m).

    Both inputs are what the teacher knows (module docstring): the outcome of the attempt they
    guided, and how far the hand strayed from their own path (:func:`hand_deviation`).
    """
    if not isinstance(stacked, (bool, np.bool_)):
        raise CuebenchError(f"stacked: expected True or False, got {stacked!r}")
    for name, v in (("deviation", deviation), ("max_deviation", max_deviation)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v) \
                or v < 0:
            raise CuebenchError(f"{name}: must be a finite non-negative distance (m), got {v!r}")
    if max_deviation <= 0:
        raise CuebenchError(f"max_deviation: must be a positive distance (m), got {max_deviation}")
    return bool(stacked) and float(deviation) <= float(max_deviation)


def update(model: SkillModel, ds: xr.Dataset, method: str = "generative-bic") -> SkillModel:
    """Incremental update with the robot channels (gripper, elbow elevation) derived as in :func:`learn`."""
    return model.update(with_elevation(ds), method=method)


def _success(model, sits, priors, alpha, jobs):
    rows = run_situations(model, sits, {"priors": priors, "alpha": alpha}, jobs=jobs)
    outcomes = [int(bool(r["success"])) for r in rows]
    k = sum(outcomes)
    lo, hi = wilson(k, len(rows))
    return {"success_rate": k / len(rows), "ci95": [lo, hi], "successes": int(k), "situations": len(rows),
            "outcomes": outcomes}


_SCORE_KEYS = ("success_rate", "ci95", "successes", "situations", "outcomes")


def learning_curve(teacher: str = "expert", n_max: int = 10, priors: str = "none", n_situations: int = 20,
                   seed: int = 0, *, method: str = "generative-bic", alpha: float = 0.5, jobs: int = 1,
                   k_range=range(2, 11)) -> list[dict]:
    """Success in the same fresh situations after 1, 2, ..., ``n_max`` demonstrations, learned incrementally."""
    if int(n_max) < 1:
        raise CuebenchError(f"n_max: need at least 1 demonstration, got {n_max}")
    demos = with_elevation(session_demos(teacher, max(2, int(n_max)), seed, cues=priors != "none"))
    sits = new_situations(n_situations, seed)
    model = SkillModel(gmm_fit=memo_fit, k_range=k_range, channels=CHANNELS, random_state=seeds(seed)["model"] % (2 ** 31))
    out = []
    for n in range(1, int(n_max) + 1):
        if n == 1:
            model.fit(select_demos(demos, [0]), min_demos=1)
        else:
            model.update(select_demos(demos, [n - 1]), method=method)
        row = {"demos": n, **_success(model, sits, priors, alpha, jobs),
               "components": {o: int(g.n_components_) for o, g in model.frame_gmms_.items()}}
        out.append(row)
    return out


def learning_curves(teacher: str = "expert", n_max: int = 6, priors=("none", "alpha"), n_situations: int = 8,
                    seed: int = 0, *, method: str = "generative-bic", alpha: float = 0.5, jobs: int = 1,
                    k_range=range(2, 11)) -> dict:
    """:func:`learning_curve` for several priors at once, paired: one model, the same situations.

    The cue traces do not enter the GMMs (they are kept as running means beside them), so one
    model learned from the cue-annotated demonstrations is the model of every prior; each prior
    is tested in the same fresh situations after each demonstration. Returns ``{prior: rows}``.
    """
    priors = list(priors)
    if not priors or len(set(priors)) != len(priors) or any(p not in ("none", "alpha") for p in priors):
        raise CuebenchError(f"priors: distinct names among 'none', 'alpha', got {priors}")
    if isinstance(n_max, bool) or not isinstance(n_max, (int, np.integer)) or n_max < 1:
        raise CuebenchError(f"n_max: need at least 1 demonstration, got {n_max!r}")
    demos = with_elevation(session_demos(teacher, max(2, int(n_max)), seed, cues=priors != ["none"]))
    sits = new_situations(n_situations, seed)
    model = SkillModel(gmm_fit=memo_fit, k_range=k_range, channels=CHANNELS, random_state=seeds(seed)["model"] % (2 ** 31))
    out = {p: [] for p in priors}
    for n in range(1, int(n_max) + 1):
        if n == 1:
            model.fit(select_demos(demos, [0]), min_demos=1)
        else:
            model.update(select_demos(demos, [n - 1]), method=method)
        comps = {o: int(g.n_components_) for o, g in model.frame_gmms_.items()}
        for p in priors:
            out[p].append({"demos": n, **_success(model, sits, p, alpha, jobs), "components": comps})
    return out


def _check_scaffold_args(learn_from, max_deviation, guide, n_train, n_test):
    if learn_from not in ("stacked", "all"):
        raise CuebenchError(f"learn_from: expected 'stacked' or 'all', got {learn_from!r}")
    if not (np.isfinite(max_deviation) and max_deviation > 0):
        raise CuebenchError(f"max_deviation: must be a positive distance (m), got {max_deviation}")
    if guide not in ("hand", "joints"):
        raise CuebenchError(f"guide: expected 'hand' or 'joints', got {guide!r}")
    if int(n_train) < 1 or int(n_test) < 1:
        raise CuebenchError(f"n_train, n_test: need at least 1 situation each, got {n_train}, {n_test}")


def _observed_model(teacher, n_demos, seed):
    """The session's model from ``n_demos`` observational demonstrations (the scaffold's and the control's start)."""
    demos = with_elevation(session_demos(teacher, n_demos, seed, cues=False))
    return SkillModel(gmm_fit=memo_fit, channels=CHANNELS, random_state=seeds(seed)["model"] % (2 ** 31)).fit(demos)


def _scaffold_run(teacher, n_demos, seed, schedule, n_train, n_test, method, guide, learn_from, max_deviation, jobs):
    """Scaffolding rows, and per attempt the training situations whose correction was learned."""
    _check_scaffold_args(learn_from, max_deviation, guide, n_train, n_test)
    s = seeds(seed)
    model = _observed_model(teacher, n_demos, seed)
    tutor = Teacher(teacher, seed=s["teacher"] + 1)
    rng = np.random.default_rng(s["situations"] + 1)
    tests = new_situations(n_test, seed)
    rows = [{"attempt": 0, "joints_corrected": None, "corrections": 0, "learned": 0, "train_successes": None,
             "not_correctable": 0,
             "correction_hand_error_mm": None, "learned_in": [], **_success(model, tests, "none", 0.5, jobs)}]
    learned_sits = [[]]
    for a, joints in enumerate(schedule, start=1):
        train = sample_situations(int(n_train), rng)
        corrections, learned_in, train_ok, errs, skipped = _scaffold_attempt(model, tutor, train, joints, guide,
                                                                             learn_from, max_deviation, method)
        # nothing learned: the model is the last attempt's, and so is its (deterministic) test result
        score = _success(model, tests, "none", 0.5, jobs) if learned_in else {k: rows[-1][k] for k in _SCORE_KEYS}
        rows.append({"attempt": a, "joints_corrected": list(joints), "corrections": corrections,
                     "learned": len(learned_in), "train_successes": train_ok, "learned_in": learned_in,
                     "not_correctable": skipped,
                     "correction_hand_error_mm": 1e3 * float(np.mean(errs)) if errs else None, **score})
        learned_sits.append([train[i] for i in learned_in])
    return rows, learned_sits


def scaffolding(teacher: str = "naive", n_demos: int = 3, seed: int = 0, *, schedule=DEFAULT_SCHEDULE,
                n_train: int = 4, n_test: int = 15, method: str = "generative-bic", guide: str = "hand",
                learn_from: str = "stacked", max_deviation: float = GRASP_TOL, jobs: int = 1) -> list[dict]:
    """Kinesthetic scaffolding after ``n_demos`` observational demonstrations.

    At attempt ``a`` the robot reproduces in ``n_train`` training situations. Each failure is corrected
    by the teacher moving the joints ``schedule[a]`` while the robot drives the rest
    (:meth:`cuebench.sim.teacher.demonstrator.Teacher.kinesthetic`; ``guide="hand"``: the teacher steers the hand along
    their own path with the joints they hold). The corrected motion is what the arm did, read through
    the encoders; it is executed in PyBullet to see whether the corrected attempt stacked. With
    ``learn_from="stacked"`` (default) a correction is added to the model incrementally only if
    :func:`accept_correction`: it stacked and the hand stayed on average within ``max_deviation``
    (default the grasp tolerance, 20 mm) of the teacher's own hand path: with few joints held the
    teacher cannot always make the arm do what they would, and such a correction demonstrates
    something else (learning from every correction, ``learn_from="all"``, undid the gain in one of
    three sessions; module docstring). After each attempt, success is measured on ``n_test`` fixed
    test situations. Returns one row per attempt (attempt 0 = before any scaffolding) with
    ``corrections`` (failures the teacher corrected), ``learned`` (corrections added to the model),
    ``learned_in`` (their indices among the attempt's training situations), ``not_correctable``
    (failures in situations the teacher cannot demonstrate, left uncorrected), the test ``outcomes``
    (0/1 per test situation) and the mean hand error of the corrected motion against the
    teacher's own hand path (``correction_hand_error_mm``).
    """
    return _scaffold_run(teacher, n_demos, seed, schedule, n_train, n_test, method, guide, learn_from,
                         max_deviation, jobs)[0]


def scaffolding_with_control(teacher: str = "naive", n_demos: int = 3, seed: int = 0, *, schedule=DEFAULT_SCHEDULE,
                             n_train: int = 4, n_test: int = 15, method: str = "generative-bic", guide: str = "hand",
                             learn_from: str = "stacked", max_deviation: float = GRASP_TOL, jobs: int = 1) -> dict:
    """:func:`scaffolding` and its yoked observational control in the same session; ``{"scaffold", "control"}``.

    The control starts from the same model (the same ``n_demos`` observed demonstrations). At each
    attempt where the scaffold learned ``k`` corrections, the control learns ``k`` ordinary
    observational demonstrations by the same teacher (:meth:`Teacher.demonstrate`, through the
    orientation sensors) in the same ``k`` training situations, one at a time with the same
    incremental update, and is tested in the same test situations. The control's rows carry
    ``demos_added`` and ``situations`` (the situations of those demonstrations, JSON-ready).
    """
    rows, learned_sits = _scaffold_run(teacher, n_demos, seed, schedule, n_train, n_test, method, guide, learn_from,
                                       max_deviation, jobs)
    model = _observed_model(teacher, n_demos, seed)
    teacher_ = Teacher(teacher, seed=seeds(seed)["teacher"] + 2)
    tests = new_situations(n_test, seed)
    # before any attempt the control's model is the scaffold's (same demonstrations, same seed): same result
    control = [{"attempt": 0, "demos_added": 0, "situations": [], **{k: rows[0][k] for k in _SCORE_KEYS}}]
    for a, sits in enumerate(learned_sits[1:], start=1):
        for sit in sits:
            one = build_demo_set([teacher_.demonstrate(sit)], n_steps=model.times_.size,
                                 duration=float(model.times_[-1]))
            update(model, one, method)
        score = _success(model, tests, "none", 0.5, jobs) if sits else {k: control[-1][k] for k in _SCORE_KEYS}
        control.append({"attempt": a, "demos_added": len(sits), "situations": [_situation_json(x) for x in sits],
                        **score})
    return {"scaffold": rows, "control": control}


def _situation_json(sit) -> dict:
    return {"cylinder": np.asarray(sit.cylinder).tolist(), "cube": np.asarray(sit.cube).tolist(),
            "cylinder_yaw": float(sit.cylinder_yaw), "cube_yaw": float(sit.cube_yaw)}


def _scaffold_attempt(model, tutor, train, joints, guide, learn_from, max_deviation, method):
    """One attempt over the training situations: (corrections, learned indices, stacked, hand errors, skipped).

    Each failure is corrected by the teacher holding ``joints``; a correction is learned (the model is
    updated in place) when ``learn_from="all"``, or when :func:`accept_correction` keeps it. A failure
    in a situation the teacher cannot demonstrate within the arm's joint ranges is not corrected
    (``skipped``).
    """
    corrections, learned_in, train_ok, errs, skipped = 0, [], 0, [], 0
    for i, sit in enumerate(train):
        p = plan(model, sit)
        with StackingWorld() as world:
            out, _ = execute(p, sit, world)
        train_ok += bool(out.success)
        if out.success or not joints:
            continue
        # the teacher's own motion, for the hand error of the correction (same rng state, then restored)
        state = tutor.rng.bit_generator.state
        try:
            own = tutor.kinesthetic(sit, p.q, p.dt, joints=(0, 1, 2, 3), gripper=None)
        except CuebenchError:   # a situation the teacher cannot show within the arm's ranges: not corrected
            skipped += 1
            continue
        tutor.rng.bit_generator.state = state
        rec = tutor.kinesthetic(sit, p.q, p.dt, joints=joints, gripper=None, guide=guide)
        errs.append(hand_deviation(rec.hand, own.hand))
        corrections += 1
        if learn_from == "stacked":
            if errs[-1] > max_deviation:   # not worth a physics run: rejected whatever the outcome
                continue
            with StackingWorld() as world:
                stacked = bool(world.run_episode(rec.joints, rec.gripper, p.dt, sit).success)
            if not accept_correction(stacked, errs[-1], max_deviation):
                continue
        one = build_demo_set([rec], n_steps=model.times_.size, duration=float(model.times_[-1]))
        update(model, one, method)
        learned_in.append(i)
    return corrections, learned_in, train_ok, errs, skipped


#: What :func:`conclude` can return.
VERDICTS = ("better", "worse", "undetermined", "not converged")


def conclude(contrast: dict, diagnostics: dict) -> str:
    """The rule stated before the data, applied to a contrast ``a - b`` of :func:`cuebench.models.success_analysis.success.fit_success`.

    ``"better"`` when the 94% HDI of the population success difference lies above 0, ``"worse"``
    when below, ``"undetermined"`` when it contains 0; ``"not converged"`` whatever the numbers
    when the fit failed its checks (R-hat, ESS, divergences), so an unconverged fit never
    yields a conclusion.
    """
    try:
        hdi, ok = contrast["hdi94"], diagnostics["converged"]
    except (KeyError, TypeError):
        raise CuebenchError("conclude: expected a contrast with 'hdi94' [lo, hi] and diagnostics with 'converged'") \
            from None
    try:
        where = hdi_rule(hdi, ok)
    except CuebenchError as exc:
        raise CuebenchError(f"conclude: {exc}") from None
    return {"above": "better", "below": "worse", "contains 0": "undetermined", "not converged": "not converged"}[where]
