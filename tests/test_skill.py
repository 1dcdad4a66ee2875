"""The object-frame skill model: encoding, cue priors, fusion for new situations, incremental updates."""
import numpy as np
import pytest
from cuebench.models.common.data import Recording, build_demo_set, select_demos
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import joint_cue
from cuebench.models.mixtures.skill import SkillModel


def synthetic_set(n=6, seed=0, spread=0.08, cues=True):
    """Demos that pass through the cylinder at s=0.3 and over the cube at s=0.7, loose elsewhere."""
    rng = np.random.default_rng(seed)
    recs = []
    for _ in range(n):
        cyl = np.array([0.15, -0.10, 0.0]) + spread * rng.uniform(-1, 1, 3) * [1, 1, 0]
        cube = np.array([0.15, 0.10, 0.0]) + spread * rng.uniform(-1, 1, 3) * [1, 1, 0]
        start = np.array([0.0, -0.15, 0.10]) + 0.03 * rng.standard_normal(3)
        end = np.array([0.05, 0.0, 0.15]) + 0.03 * rng.standard_normal(3)
        s = np.linspace(0, 1, 401)
        way_s = [0.0, 0.3, 0.7, 1.0]
        way = np.stack([start, cyl, cube + [0, 0, 0.06], end])
        hand = np.column_stack([np.interp(s, way_s, way[:, i]) for i in range(3)])
        hand += 0.01 * np.sin(np.pi * s)[:, None] * rng.standard_normal(3)
        hand += 0.0005 * rng.standard_normal(hand.shape)
        grip = ((s > 0.3) & (s < 0.7)).astype(float)
        traces = {}
        if cues:
            near = lambda c: np.exp(-0.5 * ((s - c) / 0.05) ** 2)
            pg = np.column_stack([0.5 + 0.5 * near(0.3) - 0.5 * near(0.7), 0.5 - 0.5 * near(0.3) + 0.5 * near(0.7)])
            traces = {"p_gaze": pg, "p_speech": np.clip(near(0.3) + near(0.7), 0, 1)}
        recs.append(Recording(t=8 * s, hand=hand, joints=np.zeros((s.size, 4)), gripper=grip,
                              objects={"cylinder": (cyl, 0.0), "cube": (cube, 0.0)},
                              events={"grasp": 2.4, "release": 5.6}, traces=traces))
    return build_demo_set(recs, n_steps=100, duration=8.0)


def test_generalizes_to_new_situation():
    ds = synthetic_set(8)
    # law-of-total-covariance GMR: the paper's sum beta^2 Sigma shrinks overlapping components
    model = SkillModel(k_range=range(3, 9), covariance="total").fit(ds)
    cyl, cube = np.array([0.2, -0.05, 0.0]), np.array([0.12, 0.15, 0.0])
    g = model.generalize({"cylinder": (cyl, 0.0), "cube": (cube, 0.0)})
    i_grasp, i_drop = np.argmin(abs(g.times - 2.4)), np.argmin(abs(g.times - 5.6))
    # 8 demos: the loose frame still pulls the product a little (measured 2.3 and 1.7 cm)
    assert np.linalg.norm(g.mean[i_grasp] - cyl) < 0.035
    assert np.linalg.norm(g.mean[i_drop] - (cube + [0, 0, 0.06])) < 0.035
    # the cylinder frame is the tight one at grasp, the cube frame at the drop
    tr = np.trace(g.local_cov, axis1=2, axis2=3)
    assert tr[0, i_grasp] < tr[1, i_grasp] and tr[1, i_drop] < tr[0, i_drop]
    assert g.channels["gripper"][i_grasp + 5] > 0.5 > g.channels["gripper"][5]
    assert np.all(np.linalg.eigvalsh(g.cov) > 0)


def test_alpha_prior_is_eq3():
    ds = synthetic_set(5)
    model = SkillModel(k_range=range(4, 7)).fit(ds)
    poses = {"cylinder": (np.array([0.15, -0.1, 0]), 0.0), "cube": (np.array([0.15, 0.1, 0]), 0.0)}
    g0 = model.generalize(poses)
    g1 = model.generalize(poses, priors="alpha", alpha=0.5)
    w = joint_cue(ds["p_gaze"].values, ds["p_speech"].values)
    np.testing.assert_allclose(g1.local_cov, g0.local_cov * (1 - 0.5 * w.T)[:, :, None, None], rtol=1e-12)
    np.testing.assert_allclose(model.joint_cue(), w, atol=1e-12)
    s = np.full((2, 100), 0.25)
    g2 = model.generalize(poses, priors="scale", cov_scale=s)
    np.testing.assert_allclose(g2.cov, g0.cov * 0.25, rtol=1e-9)


def test_incremental_update_keeps_running_cue_mean():
    ds = synthetic_set(5, seed=3)
    model = SkillModel(k_range=range(4, 7)).fit(select_demos(ds, [0, 1]))
    for d in (2, 3, 4):
        model.update(select_demos(ds, [d]))
    assert model.n_demos_ == 5
    np.testing.assert_allclose(model.joint_cue(), joint_cue(ds["p_gaze"].values, ds["p_speech"].values), atol=1e-12)
    batch = SkillModel(k_range=range(4, 7)).fit(ds)
    poses = {"cylinder": (np.array([0.15, -0.1, 0]), 0.0), "cube": (np.array([0.15, 0.1, 0]), 0.0)}
    diff = np.abs(model.generalize(poses).mean - batch.generalize(poses).mean).max()
    assert diff < 0.04  # measured 3.1 cm (direct, paper covariance) on this 5-demo set


def test_bad_input():
    ds = synthetic_set(3, cues=False)
    with pytest.raises(CuebenchError, match="at least 2"):
        SkillModel().fit(select_demos(ds, [0]))
    model = SkillModel(k_range=range(2, 4)).fit(ds)
    poses = {"cylinder": (np.zeros(3), 0.0), "cube": (np.ones(3), 0.0)}
    with pytest.raises(CuebenchError, match="no cue traces"):
        model.generalize(poses, priors="alpha")
    with pytest.raises(CuebenchError, match="missing pose"):
        model.generalize({"cylinder": (np.zeros(3), 0.0)})
    with pytest.raises(CuebenchError, match="priors"):
        model.generalize(poses, priors="magic")
    with pytest.raises(CuebenchError, match="cov_scale"):
        model.generalize(poses, priors="scale", cov_scale=np.ones((3, 3)))
    with pytest.raises(CuebenchError, match="channel"):
        SkillModel(channels=("elevation",)).fit(ds)
    with pytest.raises(CuebenchError, match="not fitted"):
        SkillModel().generalize(poses)


def test_situation_free_regressions_are_memoized_without_going_stale():
    """generalize() reuses the local and channel GMRs across situations; a refit, an update or
    another covariance mode recomputes them, and a caller changing what it got changes nothing."""
    ds = synthetic_set(6, seed=3)
    model = SkillModel(k_range=range(2, 6)).fit(ds)

    def fresh(m):
        return m._local(m.times_)

    pose = {"cylinder": (np.array([0.12, -0.08, 0.0]), 0.2), "cube": (np.array([0.18, 0.12, 0.0]), -0.3)}
    first = model.generalize(pose)
    np.testing.assert_array_equal(first.local_cov, fresh(model)[1])
    first.local_cov[:] = 0.0                       # the caller's copy
    first.channels["gripper"][:] = -1.0
    again = model.generalize(pose)
    np.testing.assert_array_equal(again.local_cov, fresh(model)[1])
    cm, _ = model.channel_gmm_.regress(model.times_, [0], [1])
    np.testing.assert_array_equal(again.channels["gripper"], cm[:, 0])
    model.covariance = "total"                     # another mode: another key
    np.testing.assert_array_equal(model.local()[1], fresh(model)[1])
    model.update(synthetic_set(1, seed=9), method="direct")    # new parameters: another key
    np.testing.assert_array_equal(model.local()[0], fresh(model)[0])
    np.testing.assert_array_equal(model.local(model.times_[::2])[1], model._local(model.times_[::2])[1])


@pytest.mark.parametrize("dims", [("demo", "time", "object"), ("demo", "time")])
def test_an_uninformative_cue_leaves_reproduction_unchanged(dims):
    """The N-cue rule is the product of cue means: a cue constant at 1 (its neutral element,
    cuebench.models.cues.fusion.UNINFORMATIVE) changes no bit of the spotlight, of Eq. 3's covariances, of a
    model (d) factor or of the fused path; a constant below 1 is not neutral (it scales the spotlight)."""
    from cuebench.models.bayesian import cue_models
    from cuebench.models.bayesian.bayes_compare import session_arrays
    from cuebench.models.bayesian.bayes_shape import ShapePrior
    from cuebench.models.cues.fusion import UNINFORMATIVE, joint_cue_of_set

    ds = synthetic_set(5, seed=2)
    shape = (5, 100, 2) if len(dims) == 3 else (5, 100)
    flat = ds.assign(p_flat=(dims, np.full(shape, UNINFORMATIVE)))
    assert "p_flat" in flat and joint_cue_of_set(flat).shape == (100, 2)
    m0, m1 = (SkillModel(k_range=range(4, 7)).fit(d) for d in (ds, flat))
    np.testing.assert_array_equal(m1.joint_cue(), m0.joint_cue())
    np.testing.assert_array_equal(session_arrays(flat)["cue"], session_arrays(ds)["cue"])
    prior = ShapePrior(b_draws=np.random.default_rng(0).normal(-1.0, 0.2, 200))
    scales = [cue_models.make("d", shape_prior=prior)(cue_models.Session(*_session(m, d), joint=m.joint_cue())).scale
              for m, d in ((m0, ds), (m1, flat))]
    np.testing.assert_array_equal(scales[1], scales[0])
    poses = {"cylinder": (np.array([0.17, -0.08, 0]), 0.3), "cube": (np.array([0.12, 0.13, 0]), -0.2)}
    for kw in ({"priors": "alpha", "alpha": 0.5}, {"priors": "scale", "cov_scale": scales[0]}):
        g0, g1 = m0.generalize(poses, **kw), m1.generalize(poses, **kw)
        np.testing.assert_array_equal(g1.mean, g0.mean)
        np.testing.assert_array_equal(g1.cov, g0.cov)
    half = SkillModel(k_range=range(4, 7)).fit(ds.assign(p_flat=(dims, np.full(shape, 0.5))))
    np.testing.assert_allclose(half.joint_cue(), 0.5 * m0.joint_cue(), rtol=1e-15)


def _session(model, ds):
    """(x, mean, cov, cue, time) of a fitted model's demonstrations, as the cue models take them."""
    from cuebench.models.bayesian.bayes_compare import session_arrays

    a = session_arrays(ds, model.objects_)
    mean, cov = model.local()
    return a["x"], mean, cov, a["cue"], a["time"]
