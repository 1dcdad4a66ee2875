"""The episode's shortcuts keep the outcomes of the full simulation (README, "Episode cost").

By default resting objects sleep until something moves them and an episode ends once, after the
release, both objects are at rest and the arm cannot reach them (``stopped="at rest"``);
``reference=True`` simulates every body at every step to the end. On a fixed set of new situations,
from an expert's and a naive teacher's learned models, the two must agree.
"""
import numpy as np
import pytest
from cuebench.sim import world as W
from cuebench.sim.loop.evaluate import run_situations
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import new_situations, session_demos

N_SITUATIONS = 100


@pytest.fixture(scope="module")
def paired():
    """(full simulation, with shortcuts) outcome pairs: 100 situations x (expert, naive) models."""
    sits = new_situations(N_SITUATIONS, 11)
    pairs = []
    for teacher, n in (("expert", 6), ("naive", 5)):
        model = learn(session_demos(teacher, n, 0, cues=False))
        full = run_situations(model, sits, {"reference": True}, jobs=2)
        fast = run_situations(model, sits, {}, jobs=2)
        pairs += list(zip(full, fast))
    return pairs


def _close(a, b, tol) -> bool:
    if a is None or b is None:   # NaN in the outcome (not reached) is None in its JSON form
        return a is None and b is None
    return abs(a - b) < tol


@pytest.mark.slow
def test_success_identical_on_99_percent(paired):
    assert len(paired) == 2 * N_SITUATIONS
    same = sum(a["success"] == b["success"] for a, b in paired)
    assert same >= 0.99 * len(paired), f"success differs in {len(paired) - same} of {len(paired)}"
    # The set has successes and failures of both kinds, so both paths are compared on each.
    reasons = {a["failure"] for a, _ in paired}
    assert {"", "missed the grasp"} <= reasons and len(reasons) >= 3


@pytest.mark.slow
def test_grasp_and_drop_errors_agree(paired):
    # Only the resting objects' micro-motion differs before the grasp (sleeping freezes it).
    for a, b in paired:
        assert a["grasped"] == b["grasped"]
        assert _close(a["grasp_error"], b["grasp_error"], 1e-4)
        assert _close(a["drop_error"], b["drop_error"], 1e-3)


@pytest.fixture(scope="module")
def scripted():
    s = W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)
    return s, Teacher("expert", seed=3, sensor_noise=0).plan(s)


@pytest.mark.parametrize("reference", [True, False])
def test_reused_world_equals_fresh_client(scripted, reference):
    # A world rebuilds its scene before each episode after its first, so an episode's outcome
    # does not depend on the episodes before it: equal, to the bit, to a fresh client's.
    s, plan = scripted
    other = new_situations(1, 5)[0]
    with W.StackingWorld() as fresh:
        a = fresh.run_episode(plan["joints"], plan["gripper"], 0.01, s, reference=reference)
    with W.StackingWorld() as used:
        used.run_episode(plan["joints"], plan["gripper"], 0.01, other, reference=reference)
        b = used.run_episode(plan["joints"], plan["gripper"], 0.01, s, reference=reference)
    for f in ("final_cylinder", "final_cube", "grasp_error", "drop_error", "cylinder_speed", "tracking_error",
              "sim_time"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.success == b.success and a.stopped == b.stopped


