"""The scaffold's observational control, the acceptance rule, paired curves and the conclusion rule."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import teaching
from cuebench.sim.loop.teaching import (
    accept_correction,
    conclude,
    hand_deviation,
    learning_curve,
    learning_curves,
    scaffolding_with_control,
)
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import seeds
from cuebench.sim.world.situations import GRASP_TOL, sample_situations
from hypothesis import given
from hypothesis import strategies as st


def test_control_learns_as_many_demonstrations_in_the_same_situations(monkeypatch):
    shown, updates = [], []
    demonstrate, update = Teacher.demonstrate, teaching.update
    monkeypatch.setattr(Teacher, "demonstrate", lambda self, sit, **kw: shown.append(sit) or demonstrate(self, sit, **kw))
    monkeypatch.setattr(teaching, "update", lambda m, ds, method="generative-bic": updates.append(
        ds.attrs.get("modality")) or update(m, ds, method))
    seed, n_train, schedule = 5, 2, ((0, 1, 2, 3), ())
    out = scaffolding_with_control("naive", 2, seed, schedule=schedule, n_train=n_train, n_test=1)
    scaf, ctrl = out["scaffold"], out["control"]
    assert [r["attempt"] for r in ctrl] == [r["attempt"] for r in scaf] == [0, 1, 2]
    assert [r["demos_added"] for r in ctrl] == [r["learned"] for r in scaf]
    # the training situations drawn independently from the scaffold's stream, then those where it learned
    rng = np.random.default_rng(seeds(seed)["situations"] + 1)
    expected = []
    for r in scaf[1:]:
        train = sample_situations(n_train, rng)
        expected += [train[i] for i in r["learned_in"]]
    assert len(expected) == sum(r["learned"] for r in scaf) > 0
    # the first 2 x 2 demonstrations are the observed ones the scaffold and the control start from
    assert len(shown) == 2 * 2 + len(expected)
    for a, b in zip(shown[4:], expected):
        np.testing.assert_array_equal(a.cylinder, b.cylinder)
        np.testing.assert_array_equal(a.cube, b.cube)
    # each learned correction and each control demonstration is one incremental update
    assert len(updates) == 2 * len(expected)
    assert ctrl[0]["outcomes"] == scaf[0]["outcomes"]       # same start, same test situations
    for r in ctrl:
        assert len(r["outcomes"]) == 1 and r["successes"] == sum(r["outcomes"])


def test_paired_curves_equal_the_single_prior_curve():
    paired = learning_curves("naive", 2, ("none", "alpha"), 1, seed=3)
    alone = learning_curve("naive", 2, "none", 1, seed=3)
    assert [r["outcomes"] for r in paired["none"]] == [r["outcomes"] for r in alone]
    assert [r["demos"] for r in paired["alpha"]] == [1, 2]
    with pytest.raises(CuebenchError, match="priors"):
        learning_curves(priors=("none", "bayes"))
    with pytest.raises(CuebenchError, match="n_max"):
        learning_curves(n_max=0)


@given(st.booleans(), st.floats(0, 1), st.floats(1e-4, 1))
def test_acceptance_rule(stacked, deviation, tol):
    ok = accept_correction(stacked, deviation, tol)
    assert ok == (stacked and deviation <= tol)
    if ok:   # a looser teacher keeps what a stricter one keeps
        assert accept_correction(stacked, deviation, 2 * tol)
    assert not accept_correction(False, 0.0, tol)


@given(st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=1, max_size=20), st.tuples(*[st.floats(-1, 1)] * 3))
def test_hand_deviation_is_the_mean_distance(points, shift):
    a = np.array(points)
    assert hand_deviation(a, a) == 0.0
    assert hand_deviation(a, a + np.array(shift)) == pytest.approx(np.linalg.norm(shift), abs=1e-12)


def test_acceptance_bad_input():
    with pytest.raises(CuebenchError, match="stacked"):
        accept_correction(1, 0.0)
    with pytest.raises(CuebenchError, match="deviation"):
        accept_correction(True, float("nan"))
    with pytest.raises(CuebenchError, match="max_deviation"):
        accept_correction(True, 0.0, 0.0)
    with pytest.raises(CuebenchError, match="hand paths"):
        hand_deviation(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(CuebenchError, match="NaN"):
        hand_deviation(np.full((2, 3), np.nan), np.zeros((2, 3)))
    assert accept_correction(True, GRASP_TOL) and not accept_correction(True, GRASP_TOL + 1e-6)


def test_conclusion_follows_the_interval():
    ok = {"converged": True}
    assert conclude({"hdi94": [0.05, 0.4]}, ok) == "better"
    assert conclude({"hdi94": [-0.4, -0.01]}, ok) == "worse"
    assert conclude({"hdi94": [-0.1, 0.3]}, ok) == "undetermined"
    assert conclude({"hdi94": [0.05, 0.4]}, {"converged": False}) == "not converged"
    with pytest.raises(CuebenchError, match="hdi94"):
        conclude({"mean": 0.2}, ok)
    with pytest.raises(CuebenchError, match="lo <= hi"):
        conclude({"hdi94": [0.3, 0.1]}, ok)


def test_failures_the_teacher_cannot_show_are_left_uncorrected(monkeypatch):
    def cannot(self, *a, **kw):
        raise CuebenchError("teacher: could not plan a demonstration within the arm's joint ranges")

    monkeypatch.setattr(Teacher, "kinesthetic", cannot)
    out = scaffolding_with_control("naive", 2, 5, schedule=((0, 1, 2, 3),), n_train=1, n_test=1)
    r = out["scaffold"][1]
    assert r["corrections"] == r["learned"] == 0 and r["not_correctable"] == 1 - r["train_successes"]
    assert out["control"][1]["demos_added"] == 0 and out["control"][1]["outcomes"] == out["control"][0]["outcomes"]
