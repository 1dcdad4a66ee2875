"""The episode's shortcuts keep the outcomes of the full simulation (docs/episode.md).

By default resting objects sleep until something moves them and an episode ends once, after the
release, both objects are at rest and the arm cannot reach them (``stopped="at rest"``), and
coarse steps are taken where nothing can touch; ``reference=True`` (the reference episode)
simulates every body at every step to the end. On a fixed set of new situations, from an expert's
and a naive teacher's learned models, and for a plan with a Bayesian cue model's covariance
scale, the two must agree.
"""
import numpy as np
import pytest
from cuebench.sim import world as W
from cuebench.sim.loop.bayes_priors import covariance_scale
from cuebench.sim.loop.evaluate import run_situations
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import new_situations, session_demos

N_SITUATIONS = 100


@pytest.fixture(scope="module")
def runs():
    """Outcomes of 100 situations x (expert, naive) models: the reference episode and the default
    (production) episode."""
    sits = new_situations(N_SITUATIONS, 11)
    out = {"reference": [], "production": []}
    for teacher, n in (("expert", 6), ("naive", 5)):
        model = learn(session_demos(teacher, n, 0, cues=False))
        out["reference"] += run_situations(model, sits, {"reference": True}, jobs=2)
        out["production"] += run_situations(model, sits, {}, jobs=2)
    return out


@pytest.fixture(scope="module")
def paired(runs, bayes_runs):
    """(reference, production) outcome pairs: expert, naive, naive with the Bayesian covariance scale."""
    return list(zip(runs["reference"], runs["production"])) + list(zip(*bayes_runs))


def _close(a, b, tol) -> bool:
    if a is None or b is None:   # NaN in the outcome (not reached) is None in its JSON form
        return a is None and b is None
    return abs(a - b) < tol


def _errors_agree(pairs) -> list:
    """The same grasps, grasp errors to 0.1 mm, drops in the same pairs; the drop-error differences (m)."""
    drops = []
    for a, b in pairs:
        assert a["grasped"] == b["grasped"]
        assert _close(a["grasp_error"], b["grasp_error"], 1e-4)
        assert (a["drop_error"] is None) == (b["drop_error"] is None)
        if a["drop_error"] is not None:
            drops.append(abs(a["drop_error"] - b["drop_error"]))
    return drops


@pytest.mark.slow
def test_success_identical_on_99_percent(paired, runs, bayes_runs):
    assert len(paired) == 3 * N_SITUATIONS
    same = sum(a["success"] == b["success"] for a, b in paired)
    assert same >= 0.99 * len(paired), f"success differs in {len(paired) - same} of {len(paired)}"
    # The set has successes and failures of both kinds, so both paths are compared on each.
    reasons = {a["failure"] for a, _ in paired}
    assert {"", "missed the grasp"} <= reasons and len(reasons) >= 3
    assert sum(a["success"] for a, _ in paired) >= 50
    # The Bayesian scale changes the plans: the set is not the no-cue set again.
    assert [a["success"] for a in bayes_runs[0]] != [a["success"] for a in runs["reference"][N_SITUATIONS:]]


@pytest.mark.slow
def test_grasp_and_drop_errors_agree(paired, runs):
    # Only the resting cylinder's sub-micrometre motion differs before the grasp (sleep freezes it
    # after its settling steps; the cube stays awake), and the coarse steps' arm path. On all 300
    # pairs: the same grasps, grasp errors to 0.1 mm, drops to 1 mm on 95%. The plans with the
    # Bayesian scale include failures where the arm or the held cylinder pushes the cube, whose
    # drop can move by centimetres under perturbations of a nanoradian, so the bound on the
    # largest move holds for the no-cue plans (expert and naive) only.
    drops = _errors_agree(paired)
    assert np.mean(np.array(drops) < 1e-3) >= 0.95, sorted(drops)[-5:]
    no_cue = _errors_agree(list(zip(runs["reference"], runs["production"])))
    assert max(no_cue) < 0.025, sorted(no_cue)[-5:]


@pytest.fixture(scope="module")
def bayes_runs():
    """A naive teacher's cue-annotated session reproduced with the default Bayesian cue model's
    covariance scale in 100 new situations: the reference episode and the production episode."""
    demos = session_demos("naive", 5, 0, cues=True)
    model = learn(demos)
    scale, _ = covariance_scale(demos, model, seed=0)
    sits = new_situations(N_SITUATIONS, 12)
    run = dict(priors="bayes", cov_scale=scale)
    return (run_situations(model, sits, {**run, "reference": True}, jobs=2),
            run_situations(model, sits, run, jobs=2))


@pytest.fixture(scope="module")
def scripted():
    s = W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)
    return s, Teacher("expert", seed=3, sensor_noise=0).plan(s)


@pytest.mark.parametrize("reference", [True, False])
def test_reused_world_equals_fresh_client(scripted, reference):
    # A world rebuilds its objects before each episode after its first, so an episode's outcome
    # does not depend on the episodes before it: equal, to the bit, to a fresh client's, also
    # after two episodes of either kind (the coarse steps leave the timestep as it was).
    s, plan = scripted
    others = new_situations(2, 5)
    run = dict(reference=reference)
    with W.StackingWorld() as fresh:
        a = fresh.run_episode(plan["joints"], plan["gripper"], 0.01, s, **run)
    with W.StackingWorld() as used:
        assert used.run_episode(plan["joints"], plan["gripper"], 0.01, s, **run).grasped
        used.run_episode(plan["joints"], plan["gripper"], 0.01, others[0], reference=not reference)
        used.run_episode(plan["joints"], plan["gripper"], 0.01, others[1], **run)
        b = used.run_episode(plan["joints"], plan["gripper"], 0.01, s, **run)
    for f in ("final_cylinder", "final_cube", "grasp_error", "drop_error", "cylinder_speed", "tracking_error",
              "sim_time"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.success == b.success and a.stopped == b.stopped
