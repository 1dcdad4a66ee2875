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
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.data import build_demo_set, select_demos
from cuebench.models.errors import CuebenchError
from cuebench.models.skill import SkillModel
from cuebench.sim.loop.evaluate import run_situations, wilson
from cuebench.sim.loop.reproduce import CHANNELS, execute, plan, with_elevation
from cuebench.sim.loop.run_cache import memo_fit
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
from cuebench.sim.world.situations import GRASP_TOL, sample_situations
from cuebench.sim.world.stacking import StackingWorld

#: Joints the teacher moves at successive attempts (0 pitch, 1 roll, 2 torsion, 3 elbow): the scaffold fades.
DEFAULT_SCHEDULE = ((0, 1, 2, 3), (0, 1, 3), (0, 3), (0,), ())


def update(model: SkillModel, ds: xr.Dataset, method: str = "generative-bic") -> SkillModel:
    """Incremental update with the robot channels (gripper, elbow elevation) derived as in :func:`learn`."""
    return model.update(with_elevation(ds), method=method)


def _success(model, sits, priors, alpha, jobs):
    rows = run_situations(model, sits, dict(priors=priors, alpha=alpha), jobs=jobs)
    k = sum(r["success"] for r in rows)
    lo, hi = wilson(k, len(rows))
    return {"success_rate": k / len(rows), "ci95": [lo, hi], "successes": int(k), "situations": len(rows)}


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


def scaffolding(teacher: str = "naive", n_demos: int = 3, seed: int = 0, *, schedule=DEFAULT_SCHEDULE,
                n_train: int = 4, n_test: int = 15, method: str = "generative-bic", guide: str = "hand",
                learn_from: str = "stacked", max_deviation: float = GRASP_TOL, jobs: int = 1) -> list[dict]:
    """Kinesthetic scaffolding after ``n_demos`` observational demonstrations.

    At attempt ``a`` the robot reproduces in ``n_train`` training situations. Each failure is corrected
    by the teacher moving the joints ``schedule[a]`` while the robot drives the rest
    (:meth:`cuebench.sim.teacher.demonstrator.Teacher.kinesthetic`; ``guide="hand"``: the teacher steers the hand along
    their own path with the joints they hold). The corrected motion is what the arm did, read through
    the encoders; it is executed in PyBullet to see whether the corrected attempt stacked. With
    ``learn_from="stacked"`` (default) a correction is added to the model incrementally only if it
    stacked and the hand stayed on average within ``max_deviation`` (default the grasp tolerance,
    20 mm) of the teacher's own hand path: with few joints held the teacher cannot always make the
    arm do what they would, and such a correction demonstrates something else (learning from every
    correction, ``learn_from="all"``, undid the gain in one of three sessions; module docstring). After each
    attempt, success is measured on ``n_test`` fixed test situations. Returns one row per attempt
    (attempt 0 = before any scaffolding) with ``corrections`` (failures the teacher corrected),
    ``learned`` (corrections added to the model) and the mean hand error of the corrected motion
    against the teacher's own hand path (``correction_hand_error_mm``).
    """
    if learn_from not in ("stacked", "all"):
        raise CuebenchError(f"learn_from: expected 'stacked' or 'all', got {learn_from!r}")
    if not (np.isfinite(max_deviation) and max_deviation > 0):
        raise CuebenchError(f"max_deviation: must be a positive distance (m), got {max_deviation}")
    if guide not in ("hand", "joints"):
        raise CuebenchError(f"guide: expected 'hand' or 'joints', got {guide!r}")
    if int(n_train) < 1 or int(n_test) < 1:
        raise CuebenchError(f"n_train, n_test: need at least 1 situation each, got {n_train}, {n_test}")
    s = seeds(seed)
    demos = with_elevation(session_demos(teacher, n_demos, seed, cues=False))
    model = SkillModel(gmm_fit=memo_fit, channels=CHANNELS, random_state=s["model"] % (2 ** 31)).fit(demos)
    tutor = Teacher(teacher, seed=s["teacher"] + 1)
    rng = np.random.default_rng(s["situations"] + 1)
    tests = new_situations(n_test, seed)
    rows = [{"attempt": 0, "joints_corrected": None, "corrections": 0, "learned": 0, "train_successes": None,
             "correction_hand_error_mm": None, **_success(model, tests, "none", 0.5, jobs)}]
    for a, joints in enumerate(schedule, start=1):
        train = sample_situations(int(n_train), rng)
        corrections, learned, train_ok, errs = _scaffold_attempt(model, tutor, train, joints, guide, learn_from,
                                                                 max_deviation, method)
        # nothing learned: the model is the last attempt's, and so is its (deterministic) test result
        score = _success(model, tests, "none", 0.5, jobs) if learned else {
            k: rows[-1][k] for k in ("success_rate", "ci95", "successes", "situations")}
        rows.append({"attempt": a, "joints_corrected": list(joints), "corrections": corrections,
                     "learned": learned, "train_successes": train_ok,
                     "correction_hand_error_mm": 1e3 * float(np.mean(errs)) if errs else None, **score})
    return rows


def _scaffold_attempt(model, tutor, train, joints, guide, learn_from, max_deviation, method):
    """One scaffolding attempt over the training situations: (corrections, learned, stacked, hand errors).

    Each failure is corrected by the teacher holding ``joints``; a correction is learned (the model is
    updated in place) when ``learn_from="all"``, or when it stacked and stayed within ``max_deviation``.
    """
    corrections, learned, train_ok, errs = 0, 0, 0, []
    for sit in train:
        p = plan(model, sit)
        with StackingWorld() as world:
            out, _ = execute(p, sit, world)
        train_ok += bool(out.success)
        if out.success or not joints:
            continue
        # the teacher's own motion, for the hand error of the correction (same rng state, then restored)
        state = tutor.rng.bit_generator.state
        own = tutor.kinesthetic(sit, p.q, p.dt, joints=(0, 1, 2, 3), gripper=None)
        tutor.rng.bit_generator.state = state
        rec = tutor.kinesthetic(sit, p.q, p.dt, joints=joints, gripper=None, guide=guide)
        errs.append(float(np.linalg.norm(rec.hand - own.hand, axis=1).mean()))
        corrections += 1
        if learn_from == "stacked":
            if errs[-1] > max_deviation:
                continue
            with StackingWorld() as world:
                if not world.run_episode(rec.joints, rec.gripper, p.dt, sit).success:
                    continue
        one = build_demo_set([rec], n_steps=model.times_.size, duration=float(model.times_[-1]))
        update(model, one, method)
        learned += 1
    return corrections, learned, train_ok, errs
