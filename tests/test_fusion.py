"""Eq. 3: joint spotlight, covariance shrinking, cue traces onto the rescaled axis."""
import numpy as np
import pytest
import xarray as xr
from cuebench.models.cues import fusion
from cuebench.models.common.data import Recording, build_demo_set
from cuebench.models.common.errors import CuebenchError
from hypothesis import given, settings
from hypothesis import strategies as st


def _recording(duration, n=50, t0=0.0):
    t = t0 + np.linspace(0, duration, n)
    s = np.linspace(0, 1, n)
    return Recording(t=t, hand=np.c_[s, s, s], joints=np.zeros((n, 4)), gripper=s,
                     objects={"cylinder": ([0.3, -0.1, 0.0], 0.0), "cube": ([0.3, 0.1, 0.0], 0.0)},
                     events={"grasp": t0 + 0.3 * duration, "release": t0 + 0.7 * duration})


@pytest.fixture(scope="module")
def demo_set():
    return build_demo_set([_recording(4.0), _recording(10.0, t0=2.0)], n_steps=41, duration=8.0)


def test_eq3_worked_example():
    # Two demonstrations, one time step, two objects.
    p_gaze = np.array([[[0.9, 0.1]], [[0.7, 0.3]]])           # mean over demos: 0.8, 0.2
    p_speech = np.array([[0.6], [0.4]])                        # mean: 0.5
    joint = fusion.joint_cue(p_gaze, p_speech)
    np.testing.assert_allclose(joint, [[0.4, 0.1]])
    covs = np.stack([np.diag([4.0, 1.0])[None], np.diag([2.0, 2.0])[None]])   # (object, time, 2, 2)
    out = fusion.apply_alpha(covs, joint, alpha=0.5)
    np.testing.assert_allclose(out[0, 0], np.diag([4.0, 1.0]) * 0.8)
    np.testing.assert_allclose(out[1, 0], np.diag([2.0, 2.0]) * 0.95)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.99))
def test_matches_elementwise_definition(seed, alpha):
    rng = np.random.default_rng(seed)
    nd, nt, no, D = rng.integers(1, 6), rng.integers(1, 30), rng.integers(1, 4), rng.integers(1, 5)
    pg = rng.uniform(0, 1, (nd, nt, no))
    ps = rng.uniform(0, 1, (nd, nt))
    A = rng.normal(size=(no, nt, D, D))
    covs = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(D)
    joint = fusion.joint_cue(pg, ps)
    out = fusion.apply_alpha(covs, joint, alpha)
    for j in range(nt):
        for i in range(no):
            w = np.mean(pg[:, j, i]) * np.mean(ps[:, j])
            assert joint[j, i] == pytest.approx(w, rel=1e-12, abs=1e-15)
            np.testing.assert_allclose(out[i, j], covs[i, j] * (1 - alpha * w), rtol=1e-12)
    # Shrinks by at most 1/(1 - alpha), never grows, stays SPD.
    ev0, ev1 = np.linalg.eigvalsh(covs), np.linalg.eigvalsh(out)
    assert np.all(ev1 > 0) and np.all(ev1 <= ev0 * (1 + 1e-12)) and np.all(ev1 >= ev0 * (1 - alpha) * (1 - 1e-12))


def test_alpha_zero_is_identity():
    covs = np.tile(np.eye(3), (2, 5, 1, 1))
    np.testing.assert_array_equal(fusion.apply_alpha(covs, np.ones((5, 2)), alpha=0.0), covs)


def test_resample_linear_cue_onto_rescaled_axis(demo_set):
    tt = demo_set["time"].values
    # Demo 0: own duration 4 s on a 0..4 s clock, cue rises linearly: on the 8 s axis it is t/8.
    t_own = np.arange(0.0, 4.0 + 1e-9, 0.01)
    out = fusion.resample_cues_to(demo_set, t_own, t_own / 4.0, demo=0)
    np.testing.assert_allclose(out, tt / 8.0, atol=1e-12)
    # Demo 1: own duration 10 s on a clock starting at 2 s; two cue columns.
    t_own = 2.0 + np.linspace(0, 10, 1001)
    vals = np.c_[(t_own - 2) / 10, 1 - (t_own - 2) / 10]
    out = fusion.resample_cues_to(demo_set, t_own, vals, demo=1, t0=2.0)
    np.testing.assert_allclose(out, np.c_[tt / 8, 1 - tt / 8], atol=1e-12)


def test_resample_holds_end_values_outside_the_trace(demo_set):
    out = fusion.resample_cues_to(demo_set, [1.0, 2.0], [0.2, 0.6], demo=0)   # covers 2..4 s of 8
    tt = demo_set["time"].values
    np.testing.assert_allclose(out[tt <= 2.0], 0.2)
    np.testing.assert_allclose(out[tt >= 4.0], 0.6)


def test_joint_cue_of_set(demo_set):
    rng = np.random.default_rng(1)
    pg = rng.uniform(0, 1, (2, 41, 2))
    ps = rng.uniform(0, 1, (2, 41))
    ds = demo_set.assign(p_gaze=(("demo", "time", "object"), pg), p_speech=(("demo", "time"), ps))
    ds = ds.assign_coords(object=["cylinder", "cube"])
    joint = fusion.joint_cue_of_set(ds)
    assert joint.dims == ("time", "object")
    np.testing.assert_allclose(joint.sel(object="cube").values, pg[:, :, 1].mean(0) * ps.mean(0))
    # a set with gaze only fuses gaze alone (speech absent is speech uninformative)
    np.testing.assert_array_equal(fusion.joint_cue_of_set(ds.drop_vars("p_speech")).values, pg.mean(0))
    with pytest.raises(CuebenchError, match="missing cue trace 'p_speech'"):
        fusion.joint_cue_of_set(ds.drop_vars("p_speech"), require=("gaze", "speech"))
    with pytest.raises(CuebenchError, match="none per object"):
        fusion.joint_cue_of_set(ds.drop_vars("p_gaze"))
    with pytest.raises(CuebenchError, match="no cue traces"):
        fusion.joint_cue_of_set(ds.drop_vars(["p_gaze", "p_speech"]))


@pytest.mark.parametrize("pg, ps, match", [
    (np.full((2, 3, 2), 1.2), np.ones((2, 3)), "cue 0: values must lie in"),
    (np.ones((2, 3, 2)), -np.ones((2, 3)), "cue 1: values must lie in"),
    (np.ones((2, 3, 2)), np.ones((3, 3)), r"\(demo, time\) differ"),
    (np.ones((2, 3, 2)), np.ones((2, 4)), r"\(demo, time\) differ"),
    (np.ones((2, 3, 2)), np.ones((2, 3, 3)), "different numbers of objects"),
    (np.ones((2, 3)), np.ones((2, 3)), "no per-object trace"),
    (np.ones((2, 3, 2, 1)), np.ones((2, 3)), "cue 0: expected"),
    (np.full((2, 3, 2), np.nan), np.ones((2, 3)), "cue 0: contains NaN"),
    (np.ones((0, 3, 2)), np.ones((0, 3)), "empty"),
])
def test_joint_cue_bad_inputs(pg, ps, match):
    with pytest.raises(CuebenchError, match=match):
        fusion.joint_cue(pg, ps)


@pytest.mark.parametrize("covs, joint, alpha, match", [
    (np.tile(np.eye(2), (2, 3, 1, 1)), np.ones((3, 2)), 1.0, "alpha"),
    (np.tile(np.eye(2), (2, 3, 1, 1)), np.ones((3, 2)), -0.1, "alpha"),
    (np.tile(np.eye(2), (2, 3, 1, 1)), np.ones((3, 2)), np.nan, "alpha"),
    (np.tile(np.eye(2), (2, 3, 1, 1)), np.ones((2, 3)), 0.5, "joint: expected shape"),
    (np.tile(np.eye(2), (2, 3, 1, 1)), np.full((3, 2), 2.0), 0.5, "joint: values must lie in"),
    (np.tile(-np.eye(2), (2, 3, 1, 1)), np.ones((3, 2)), 0.5, "positive definite"),
    (np.tile(np.eye(2), (3, 1, 1)), np.ones((3, 2)), 0.5, "covs: expected 4-D"),
])
def test_apply_alpha_bad_inputs(covs, joint, alpha, match):
    with pytest.raises(CuebenchError, match=match):
        fusion.apply_alpha(covs, joint, alpha)


@pytest.mark.parametrize("kwargs, match", [
    (dict(times_own=[0, 1, 2], values=[0.1, 0.2]), "2 samples for 3 times"),
    (dict(times_own=[0, 2, 1], values=[0.1, 0.2, 0.3]), "strictly increasing"),
    (dict(times_own=[0, 1], values=[0.1, 1.5]), "values: values must lie in"),
    (dict(times_own=[0, 1], values=[0.1, 0.2], demo=2), "demo: expected an index in 0..1"),
    (dict(times_own=[0, 1], values=[0.1, 0.2], demo=-1), "demo"),
    (dict(times_own=[0, np.nan], values=[0.1, 0.2]), "times_own: contains NaN"),
    (dict(times_own=[0], values=[0.1]), "too few points"),
])
def test_resample_bad_inputs(demo_set, kwargs, match):
    args = dict(demo=0)
    args.update(kwargs)
    with pytest.raises(CuebenchError, match=match):
        fusion.resample_cues_to(demo_set, **args)


def test_resample_needs_durations(demo_set):
    with pytest.raises(CuebenchError, match="duration"):
        fusion.resample_cues_to(demo_set.drop_vars("duration"), [0, 1], [0, 1], demo=0)
    assert isinstance(demo_set, xr.Dataset)


# ---------------------------------------------------------------- the N-cue rule


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.lists(st.booleans(), min_size=0, max_size=3))
def test_n_cue_rule_is_the_product_of_cue_means(seed, more_per_object):
    """Any number of cues: ``w_ij = prod_c mean_demo p^c_ij`` (a cue without objects applies to all);
    for gaze and speech the very bits of Eq. 3; a constant-1 cue changes no bit."""
    rng = np.random.default_rng(seed)
    nd, nt, no = rng.integers(1, 9), rng.integers(1, 20), rng.integers(1, 4)
    pg, ps = rng.uniform(0, 1, (nd, nt, no)), rng.uniform(0, 1, (nd, nt))
    others = [rng.uniform(0, 1, (nd, nt, no) if k else (nd, nt)) for k in more_per_object]
    np.testing.assert_array_equal(fusion.joint_cue(pg, ps), pg.mean(0) * ps.mean(0)[:, None])
    np.testing.assert_array_equal(fusion.cue_product({"g": pg, "s": ps}),
                                  np.clip(np.transpose(pg, (0, 2, 1)) * ps[:, None, :], 0, 1))
    traces = [pg, ps, *others]
    joint = fusion.joint_cue(*traces)
    cue = fusion.cue_product(dict(enumerate(traces)))
    for j in range(nt):
        for i in range(no):
            w = np.prod([np.mean(v[:, j, i] if v.ndim == 3 else v[:, j]) for v in traces])
            assert joint[j, i] == pytest.approx(w, rel=1e-12, abs=1e-300)
            for d in range(nd):
                c = np.prod([v[d, j, i] if v.ndim == 3 else v[d, j] for v in traces])
                assert cue[d, i, j] == pytest.approx(c, rel=1e-12, abs=1e-300)
    np.testing.assert_allclose(fusion.joint_cue(*traces[::-1]), joint, rtol=1e-12, atol=1e-300)
    assert np.all(joint <= pg.mean(0) + 1e-15)          # a cue can only lower the spotlight
    for flat in (np.ones((nd, nt)), np.ones((nd, nt, no))):
        assert fusion.UNINFORMATIVE == 1.0
        np.testing.assert_array_equal(fusion.joint_cue(*traces, flat), joint)
        np.testing.assert_array_equal(fusion.cue_product({**dict(enumerate(traces)), "flat": flat}), cue)


def test_cue_names_finds_the_cue_traces_of_a_set(demo_set):
    n, T = demo_set.sizes["demo"], demo_set.sizes["time"]
    ds = demo_set.assign_coords(object=["cylinder", "cube"]).assign(
        p_speech=(("demo", "time"), np.full((n, T), 0.5)), p_gaze=(("demo", "time", "object"), np.full((n, T, 2), 0.5)),
        p_a_better=(("demo",), np.zeros(n)))   # not a cue name (cue names are one word)
    assert fusion.cue_names(ds) == ("gaze", "speech")
    assert fusion.cue_variable("pointing") == "p_pointing"
    with pytest.raises(CuebenchError, match="cue name"):
        fusion.cue_variable("Pointing")
    with pytest.raises(CuebenchError, match="cue trace 'p_bad' has dims"):
        fusion.cue_names(ds.assign(p_bad=(("demo",), np.zeros(n))))
    traces = fusion.set_cue_traces(ds, objects=["cube", "cylinder"])
    assert set(traces) == {"gaze", "speech"} and traces["gaze"].shape == (n, T, 2)
    with pytest.raises(CuebenchError, match="have no gaze trace"):
        fusion.set_cue_traces(ds, objects=["box"])
