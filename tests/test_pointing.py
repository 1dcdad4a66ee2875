"""The pointing cue: the teacher's free hand, Table II's cone on its ray, and its independence from gaze."""
import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher import cues
from cuebench.sim.teacher.cue_sources import pointing
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.pointing_motion import PointingReliability
from scipy.optimize import brentq
from scipy.stats import multivariate_normal


def _set(profile="expert", seed=5, n=3, reliability=None, **teacher):
    t = Teacher(profile, seed=seed, **teacher)
    if reliability is not None:
        t.free_hand.reliability = reliability
    return t.demo_set(n)


@pytest.fixture(scope="module")
def scripted():
    """Two expert demonstrations with a perfectly reliable pointing hand."""
    return _set(n=2, reliability=PointingReliability())


def test_pointing_peaks_on_the_pointed_object_before_its_event(scripted):
    p = pointing.traces(scripted, seed=0).values
    t = scripted["time"].values
    objects = list(scripted.attrs["objects"].split())
    for k in range(scripted.sizes["demo"]):
        for obj, event in (("cylinder", "grasp_time"), ("cube", "release_time")):
            j, te = objects.index(obj), float(scripted[event].values[k])
            window = (t > te - 0.5) & (t < te)
            assert p[k, window, j].min() > 0.85, (k, obj)               # pointed at, before its event
            assert p[k, window, 1 - j].max() < 0.15
            assert t[np.argmax(p[k, :, j])] < te + 0.3
        first = float(scripted["grasp_time"].values[k]) - 1.6
        assert np.all(p[k, t < first] == 0.0)                          # the hanging arm points at nothing
    assert np.all((p >= 0) & (p <= 1))


def _cut(apex, ray, theta, z):
    """The cone-plane cut by root finding on the cone's angle: centre (2,) and semi-axes along and across
    the ray's horizontal direction (an independent derivation of Table II's ellipse)."""
    d = ray / np.linalg.norm(ray)
    angle = lambda x: np.arccos(np.clip(np.dot(x - apex, d) / np.linalg.norm(x - apex), -1, 1))  # noqa: E731
    foot = apex + d * (z - apex[2]) / d[2]                                        # the axis meets the plane
    u = np.r_[d[:2] / np.linalg.norm(d[:2]), 0.0]
    v = np.array([-u[1], u[0], 0.0])
    edge = lambda w, c: brentq(lambda r: angle(c + r * w) - theta, 0.0, 2.0)  # noqa: E731
    far, near = edge(u, foot), edge(-u, foot)
    centre = foot + 0.5 * (far - near) * u
    return centre[:2], 0.5 * (far + near), edge(v, centre), u[:2], v[:2]


def test_pointing_value_equals_an_independent_cone_ellipse_computation():
    shoulder = np.array([-0.035, 0.111, 0.125])
    objects = {"cylinder": np.array([0.16, -0.05, -0.0]), "cube": np.array([0.14, 0.07, -0.015])}
    rays = np.array([objects["cylinder"] - shoulder + [0.01, 0.02, 0.0],
                     objects["cube"] - shoulder + [-0.02, 0.0, 0.0],
                     [0.45, 0.1, -0.9]])                                     # a half-raised arm
    z, theta = -0.03, np.radians(5.0)
    ds = xr.Dataset({"pointing_position": (("demo", "time", "space"), np.broadcast_to(shoulder, (1, 3, 3)).copy()),
                     "pointing_direction": (("demo", "time", "space"), rays[None]),
                     **{f"position_{o}": (("demo", "space"), p[None]) for o, p in objects.items()}},
                    attrs={"objects": "cylinder cube", "table_z": z})
    got = pointing.pointing_traces(ds, half_angle=theta)[0]
    for j, ray in enumerate(rays):
        centre, a, b, u, v = _cut(shoulder, ray, theta, z)
        R = np.c_[u, v]
        lik = [multivariate_normal(centre, R @ np.diag([a * a, b * b]) @ R.T).logpdf(p[:2]) for p in objects.values()]
        share = np.exp(lik - np.logaddexp(*lik))
        down = np.degrees(np.arctan2(np.linalg.norm(ray[:2]), -ray[2]))
        lift = np.clip((down - 20.0) / 15.0, 0.0, 1.0)
        np.testing.assert_allclose(got[j], lift * share, rtol=1e-6, atol=1e-12)
    assert 0 < got[2].sum() < 1                                             # the half-raised arm: partly


def test_pointing_randomness_is_independent_of_gaze():
    base = _set("naive", seed=9, n=2)
    other_gaze = _set("naive", seed=9, n=2, cue_reliability={"gaze": 0.2, "gaze_timing": 0.3, "stress": 0.1},
                      cue_fault="swap-gaze")
    for v in ("pointing_position", "pointing_direction"):
        np.testing.assert_array_equal(base[v].values, other_gaze[v].values)
    assert not np.array_equal(base["head_direction"].values, other_gaze["head_direction"].values)
    # and the other way round: another pointing hand leaves the gaze (and the motion) as it was
    other_hand = _set("naive", seed=9, n=2, reliability=PointingReliability(right=0.0, timing=0.4, aim=0.1))
    for v in ("head_position", "head_direction", "hand", "this_time"):
        np.testing.assert_array_equal(base[v].values, other_hand[v].values)
    assert not np.array_equal(base["pointing_direction"].values, other_hand["pointing_direction"].values)
    # the cue's own noise: gaze parameters leave p_pointing unchanged
    kw = dict(cues=("gaze", "pointing"), seed=4)
    a = cues.annotate(base, half_angle=np.radians(10.0), **kw,
                      parameters={"pointing": {"pointing_error": 0.02}, "gaze": {"angular_noise": 0.05}})
    b = cues.annotate(base, **kw, parameters={"pointing": {"pointing_error": 0.02}})
    np.testing.assert_array_equal(a["p_pointing"].values, b["p_pointing"].values)
    assert not np.array_equal(a["p_gaze"].values, b["p_gaze"].values)


def test_registry_lists_pointing_with_its_own_stream():
    from cuebench.sim.teacher.cue_sources import CUES, check_cue, parse_cues

    assert list(CUES) == ["gaze", "speech", "pointing"] and CUES["pointing"] is pointing
    assert check_cue(pointing) is pointing and pointing.DIMS == ("demo", "time", "object")
    assert len({c.STREAM for c in CUES.values()}) == len(CUES) and pointing.STREAM == 2
    assert parse_cues("gaze,speech,pointing") == ("gaze", "speech", "pointing")


def test_pointing_errors_are_clear(scripted):
    with pytest.raises(CuebenchError, match="missing trace 'pointing_position'"):
        pointing.traces(scripted.drop_vars("pointing_position"))
    with pytest.raises(CuebenchError, match="pointing_error"):
        pointing.traces(scripted, pointing_error="left")
    with pytest.raises(CuebenchError, match="rest_angle"):
        pointing.traces(scripted, rest_angle=(0.5, 0.2))
    with pytest.raises(CuebenchError, match="a probability"):
        PointingReliability(right=1.5)
    swapped = pointing.traces(scripted, pointing_error="swap").values
    np.testing.assert_array_equal(swapped, pointing.traces(scripted).values[:, :, ::-1])


def test_a_condition_learns_from_its_own_cues_only():
    """A session computes every cue its conditions name; each condition's joint cue is its own set's."""
    from cuebench.sim.loop import experiment as exp
    from cuebench.sim.teacher.sessions import session_demos

    both = session_demos("naive", 2, 7, cues=("gaze", "pointing"))
    gaze_only = session_demos("naive", 2, 7, cues=("gaze",))
    cond = exp.Condition("alpha", "alpha", 0.5, cues=("gaze",))
    assert exp.session_cues([cond, exp.Condition("p", "alpha", 0.5, cues=("pointing", "gaze"))]) == ("gaze", "pointing")
    assert exp.session_cues([exp.Condition("none")]) == ("gaze", "speech")
    skills = {"paper": exp.learn_paper(both, 7)}
    skill, kw = exp._condition_plan(cond, both, skills, 7, {})
    np.testing.assert_array_equal(skill.joint_cue(), exp.learn_paper(gaze_only, 7).joint_cue())
    assert not np.array_equal(skills["paper"].joint_cue(), skill.joint_cue())
    with pytest.raises(CuebenchError, match="unknown 'smell'"):
        exp.Condition("x", "alpha", cues=("smell",))
    with pytest.raises(CuebenchError, match="model \\(c\\)"):
        exp.Condition("x", "bayes", bayes_model="c", cues=("gaze", "pointing"))


def test_the_cue_set_verdict_follows_the_hdi_rule():
    import pandas as pd
    from cuebench.sim.workbench.where_cues import CUE_SETS, cue_set_conditions, cue_set_sentence

    conds = cue_set_conditions()
    assert [c.name for c in conds] == ["none", "bayes", "bayes+pointing"]
    assert [c.cue_names for c in conds[1:]] == list(CUE_SETS.values()) and conds[2].cue_names[-1] == "pointing"
    rates = pd.DataFrame([{"condition": n, "mean": m, "low": m - 0.1, "high": m + 0.1}
                          for n, m in (("none", 0.2), ("bayes", 0.6), ("bayes+pointing", 0.4))])
    for (low, high), word in (((-0.3, -0.1), "takes away from"), ((0.05, 0.2), "adds to"),
                              ((-0.1, 0.1), "neither adds to nor takes away from")):
        contrasts = pd.DataFrame([{"contrast": "bayes+pointing - bayes", "mean": (low + high) / 2, "low": low,
                                   "high": high, "verdict": {"takes away from": "below", "adds to": "above"}.get(
                                       word, "contains 0")}])
        sentence = cue_set_sentence({"rates": rates, "contrasts": contrasts}, 10, 1)
        assert f"situation, pointing {word}" in sentence and "gaze and speech for model (d)" in sentence
        assert "gaze+speech+pointing 0.40 [0.30, 0.50]" in sentence
