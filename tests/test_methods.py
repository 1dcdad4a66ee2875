"""Skill-learning methods in the experiment: the registry, a condition's method, TP-GMM conditions,
and experiment files written before conditions had a method."""
import json

import numpy as np
import pytest
import xarray as xr
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.skill import Generalization
from cuebench.models.mixtures.tpgmm import TPGMMSkill, scale_spatial
from cuebench.sim.loop import experiment as exp
from cuebench.sim.loop.bayes_priors import covariance_scale
from cuebench.sim.loop.methods import METHODS, learn_paper, learn_tpgmm
from cuebench.sim.loop.protocol import DEFAULT_BAYES_MODEL, condition, parse_conditions
from cuebench.sim.loop.reproduce import plan
from cuebench.sim.teacher.sessions import new_situations, session_demos


@pytest.fixture(scope="module")
def naive3():
    return session_demos("naive", 3, 7, cues=True)


@pytest.fixture(scope="module")
def tpgmm(naive3):
    return learn_tpgmm(naive3, 7, k_range=range(3, 6))


def test_registry_is_a_plain_dict_of_fit_functions():
    assert isinstance(METHODS, dict) and METHODS["paper"] is learn_paper and METHODS["tpgmm"] is learn_tpgmm
    assert all(callable(f) for f in METHODS.values())


def test_conditions_default_to_the_paper_and_name_tpgmm():
    assert all(c.method == "paper" for c in parse_conditions("none,alpha,alpha-tuned,bayes,bayes-point,bayes-placebo"))
    tp, tb = condition("tpgmm"), condition("tpgmm-bayes")
    assert (tp.method, tp.priors) == ("tpgmm", "none") and not tp.needs_cues
    assert (tb.method, tb.priors, tb.bayes_model) == ("tpgmm", "bayes", DEFAULT_BAYES_MODEL) and tb.needs_cues
    with pytest.raises(CuebenchError, match="method must be one of"):
        exp.Condition("x", method="nope")
    with pytest.raises(CuebenchError, match="takes cue priors only"):
        exp.Condition("x", "alpha", 0.5, method="tpgmm")
    with pytest.raises(CuebenchError, match="takes cue priors only"):
        exp.Condition("x", "bayes", bayes_model="a", method="tpgmm")
    with pytest.raises(CuebenchError, match="takes cue priors only"):
        condition("tpgmm-bayes", default_model="b")
    assert ("tpgmm-bayes", "tpgmm") in exp.contrast_pairs(["none", "tpgmm", "tpgmm-bayes"])


def test_conditions_json_and_old_files():
    conds = parse_conditions("none,bayes,tpgmm-bayes")
    ds = xr.Dataset(attrs={"conditions_json": exp._conditions_json(conds)})
    recs = exp.condition_records(ds)
    assert [r["method"] for r in recs] == ["paper", "paper", "tpgmm"]
    assert [exp.Condition(**r) for r in recs] == conds           # the record rebuilds the condition
    old = [{k: v for k, v in c.__dict__.items() if k != "method"} for c in conds[:2]]   # before methods
    recs = exp.condition_records(xr.Dataset(attrs={"conditions_json": json.dumps(old)}))
    assert [exp.Condition(**r) for r in recs] == conds[:2]
    for attrs, msg in (({}, "no conditions_json"), ({"conditions_json": "{"}, "not JSON"),
                       ({"conditions_json": "[1]"}, "not a list of conditions")):
        with pytest.raises(CuebenchError, match=msg):
            exp.condition_records(xr.Dataset(attrs=attrs))


def test_tpgmm_skill_plans_like_the_paper(naive3, tpgmm):
    assert isinstance(tpgmm, TPGMMSkill) and tpgmm.frames_ == ["cylinder", "cube"]
    sit = new_situations(1, 7)[0]
    p = plan(tpgmm, sit)
    g = p.generalization
    assert isinstance(g, Generalization) and g.mean.shape == (naive3.sizes["time"], 3)
    assert set(g.channels) == {"gripper", "elevation"} and p.q.shape == (naive3.sizes["time"], 4)
    assert set(np.unique(p.gripper)) <= {0.0, 1.0} and p.gripper.max() == 1.0    # it grasps at some point
    # learned from the demonstrations only: same data, same seed, same skill
    again = learn_tpgmm(naive3, 7, k_range=range(3, 6))
    np.testing.assert_array_equal(again.means_, tpgmm.means_)


def test_tpgmm_bayes_scales_with_the_papers_cue_factor(naive3, tpgmm):
    prior = ShapePrior(np.random.default_rng(0).normal(-1.5, 0.3, 500))
    skills = {"paper": learn_paper(naive3, 7), "tpgmm": tpgmm}
    skill, kw = exp._condition_plan(condition("tpgmm-bayes"), naive3, skills, 7, {"d": {"shape_prior": prior}})
    want, _ = covariance_scale(naive3, skills["paper"], which="d", shape_prior=prior)
    assert skill is tpgmm and kw["priors"] == "bayes"
    np.testing.assert_array_equal(kw["cov_scale"], want)
    # what reproduction then does: each object frame's components scaled at their time centres
    sit = new_situations(1, 7)[0]
    g = plan(tpgmm, sit, priors="bayes", cov_scale=kw["cov_scale"]).generalization
    m, c = tpgmm.frame_components()
    t = naive3["time"].values
    centres = tpgmm.means_[:, 0]
    scaled = np.stack([scale_spatial(c[j], np.interp(centres, t, want[j])) for j in range(2)])
    from cuebench.models.mixtures.gmr import regress
    from cuebench.models.mixtures.tpgmm import product_given_time
    assert tpgmm.product == "given-time"
    mp, cp = product_given_time(tpgmm.task_frames(sit.objects()), m, scaled)
    np.testing.assert_allclose(g.mean, regress(tpgmm.weights_, mp, cp, t, [0], [1, 2, 3])[0], atol=1e-12)
    # and none of it leaks into the paper's conditions
    skill, kw = exp._condition_plan(condition("none"), naive3, skills, 7, {})
    assert skill is skills["paper"] and "cov_scale" not in kw


def test_each_method_is_fitted_once_per_session(monkeypatch, naive3):
    calls = []

    def counting(ds, seed):
        calls.append(seed)
        return learn_tpgmm(ds, seed, k_range=range(3, 5))

    monkeypatch.setitem(METHODS, "tpgmm", counting)
    monkeypatch.setattr(exp, "session_demos", lambda *a, **k: naive3)
    conds = [exp.Condition("tpgmm", method="tpgmm"), exp.Condition("tpgmm-again", method="tpgmm"),
             exp.Condition("none")]
    sits, plans, _ = exp.prepare_session(7, "naive", 3, conds, 2)
    assert calls == [7] and plans[0][0] is plans[1][0] and plans[2][0] is not plans[0][0]


def test_cli_takes_tpgmm_conditions(tmp_path, capsys):
    from cuebench.sim.workbench.cli import main

    out = tmp_path / "o.nc"
    code = main(["experiment", "--no-cues", "--conditions", "none,tpgmm-bayes", "--out", str(out)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and "'tpgmm-bayes' needs cue traces" in err[0]
    assert not out.exists()
    exp.check_design("naive", 3, parse_conditions("none,tpgmm"), 2, 1, cues=False)   # TP-GMM alone needs no cues


def test_tpgmm_settings_are_the_recorded_development_choice():
    from cuebench.sim.loop import methods, protocol

    choice = protocol.TPGMM_CHOICE
    assert choice in protocol.TPGMM_GRID
    assert methods.TPGMM_K_RANGE == range(2, choice["k_max"] + 1)
    assert methods.TPGMM_REG_COVAR == choice["reg_covar"] and methods.TPGMM_START_FRAME == choice["start_frame"]
    assert methods.TPGMM_PRODUCT == protocol.TPGMM_PRODUCT_CHOICE
    assert {**choice, "product": protocol.TPGMM_PRODUCT_CHOICE} in protocol.TPGMM_PRODUCT_GRID
    assert protocol.TPGMM_CUE_MODEL == protocol.DEFAULT_BAYES_MODEL == condition("tpgmm-bayes").bayes_model


def test_primitive_peers_are_conditions_without_cue_priors():
    from cuebench.models.mixtures.primitives import SKILLS
    for name in SKILLS:
        c = condition(name)
        assert (c.method, c.priors) == (name, "none") and not c.needs_cues and name in METHODS
    with pytest.raises(CuebenchError, match="takes no cue priors"):
        exp.Condition("x", "bayes", bayes_model=DEFAULT_BAYES_MODEL, method="promp-via")
    pairs = exp.contrast_pairs(["none", "bayes", "promp", "promp-via", "promp-oracle", "dmp"])
    assert {("bayes", p) for p in ("promp", "promp-via", "dmp")} <= set(pairs)
    assert ("bayes", "promp-oracle") not in pairs            # an upper bound, not a peer


def test_primitive_peers_plan_from_a_session(naive3):
    """Each registered peer learns from the session's demonstrations alone and yields a plan the
    reproduction executes: a path that passes near the new cylinder when the gripper closes."""
    sit = new_situations(1, 7)[0]
    for name in ("promp-via", "promp-oracle", "dmp"):
        skill = METHODS[name](naive3, 7)
        p = plan(skill, sit)
        assert p.q.shape == (p.generalization.times.size, 4) and np.isfinite(p.q).all()
        closed = np.flatnonzero(p.gripper > 0.5)
        assert closed.size, name
        hand_at_grasp = p.generalization.mean[closed[0]]
        assert np.linalg.norm(hand_at_grasp[:2] - sit.cylinder[:2]) < 0.03, name


def test_tpgmm_shape_sessions_pair_component_spreads_with_the_joint_cue():
    """Model (d)'s calibration data from TP-GMM fits: per object frame a relative log spread per
    component (median 0) beside the joint cue at the component's time centre (within [0, 1])."""
    from cuebench.sim.loop.bayes_priors import tpgmm_shape_sessions
    fit = lambda ds, seed: learn_tpgmm(ds, seed, k_range=range(3, 5))
    (session,) = tpgmm_shape_sessions(seeds=(101,), n_demos=3, learn_skill=fit)
    assert session.y.shape == session.c.shape and session.y.shape[0] == 2       # cylinder, cube
    assert np.allclose(np.median(session.y, axis=1), 0.0)
    assert np.all((session.c >= 0) & (session.c <= 1))
