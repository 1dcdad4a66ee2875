"""ProMP and DMP baselines (cuebench.models.mixtures.primitives) on synthetic demonstrations."""
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.frames import rotation_z
from cuebench.models.mixtures.primitives import (
    ORACLE_ATTACHMENT,
    ContextualProMP,
    SegmentDMP,
    ViaPointProMP,
    attach_events,
    condition_via_points,
    gripper_events,
    make_skill,
    promp_basis_weights,
)
from movement_primitives.promp import ProMP, via_points

DURATION, STEPS = 8.0, 101
TIMES = np.linspace(0.0, DURATION, STEPS)
GRASP_OFFSET = np.array([0.0, 0.0, 0.01])        # hand at the grasp, in the grasped object's frame
DROP_OFFSET = np.array([0.01, -0.005, 0.05])     # hand at the release, in the target's frame (turns with yaw)
START = np.array([0.13, -0.18, 0.07])


def minjerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def demo_set(n_demos=6, seed=0, grasp_on="cylinder", noise=1e-4, jitter_events=0.2):
    """Demonstrations start -> grasp point -> drop point -> start, the grasp point fixed in ``grasp_on``'s frame
    and the drop point in the other object's frame (with its yaw); gripper closed in between."""
    rng = np.random.default_rng(seed)
    other = {"cylinder": "cube", "cube": "cylinder"}[grasp_on]
    n = n_demos
    pos = {o: np.c_[rng.uniform(0.08, 0.2, n), rng.uniform(-0.25, 0.0, n), np.full(n, z)]
           for o, z in (("cylinder", 0.0), ("cube", -0.01))}
    yaw = {"cylinder": np.zeros(n), "cube": rng.uniform(-0.7, 0.7, n)}
    tg = 2.8 + jitter_events * rng.uniform(-1, 1, n)
    tr = 6.0 + jitter_events * rng.uniform(-1, 1, n)
    hand, grip = np.empty((n, STEPS, 3)), np.empty((n, STEPS))
    for d in range(n):
        grasp = pos[grasp_on][d] + rotation_z(yaw[grasp_on][d]) @ GRASP_OFFSET
        drop = pos[other][d] + rotation_z(yaw[other][d]) @ DROP_OFFSET
        t = TIMES
        s1, s2, s3 = minjerk(t / (tg[d] - 0.3)), minjerk((t - tg[d] - 0.3) / (tr[d] - tg[d] - 0.6)), \
            minjerk((t - tr[d] - 0.3) / (DURATION - tr[d] - 0.5))
        path = START + s1[:, None] * (grasp - START)
        path = path + s2[:, None] * (drop - grasp) + s3[:, None] * (START - drop)
        hand[d] = path + noise * rng.standard_normal((STEPS, 3))
        grip[d] = np.clip((t - tg[d]) / 0.2 + 0.5, 0, 1) * np.clip((tr[d] - t) / 0.2 + 0.5, 0, 1)
    data = {"hand": (("demo", "time", "space"), hand), "gripper": (("demo", "time"), grip),
            "elevation": (("demo", "time"), 0.5 + 0.1 * np.sin(TIMES / DURATION * np.pi)[None] + 0.01 * rng.standard_normal((n, 1)))}
    for o in ("cylinder", "cube"):
        data[f"position_{o}"] = (("demo", "space"), pos[o])
        data[f"yaw_{o}"] = ("demo", yaw[o])
    ds = xr.Dataset(data, coords={"demo": np.arange(n), "time": TIMES, "space": list("xyz")})
    ds.attrs["objects"] = "cylinder cube"
    return ds, {"grasp": tg, "release": tr}


def poses(cyl_xy=(0.15, -0.05), cube_xy=(0.14, -0.15), cube_yaw=0.3):
    return {"cylinder": (np.r_[cyl_xy, 0.0], 0.0), "cube": (np.r_[cube_xy, -0.01], cube_yaw)}


def targets(p, grasp_on="cylinder"):
    other = {"cylinder": "cube", "cube": "cylinder"}[grasp_on]
    return (p[grasp_on][0] + rotation_z(p[grasp_on][1]) @ GRASP_OFFSET,
            p[other][0] + rotation_z(p[other][1]) @ DROP_OFFSET)


def at(g, t):
    return np.array([np.interp(t, g.times, g.mean[:, k]) for k in range(3)])


@pytest.fixture(scope="module")
def demos():
    return demo_set()


def test_gripper_events_interpolate_the_threshold_crossings(demos):
    ds, ev = demos
    grasp, release = gripper_events(ds["gripper"].values, ds["time"].values)
    # the synthetic ramp crosses 0.5 exactly at the event times; linear interpolation is exact on a ramp
    np.testing.assert_allclose(grasp, ev["grasp"], atol=1e-9)
    np.testing.assert_allclose(release, ev["release"], atol=1e-9)


def test_gripper_events_refuse_a_gripper_that_never_closes_or_never_reopens():
    t = np.linspace(0, 1, 11)
    with pytest.raises(CuebenchError, match="never closes"):
        gripper_events(np.zeros((1, 11)), t)
    with pytest.raises(CuebenchError, match="never reopens"):
        gripper_events((t >= 0.5).astype(float)[None], t)


@pytest.mark.parametrize("grasp_on", ["cylinder", "cube"])
def test_attachment_picks_the_object_whose_frame_holds_the_event_constant(grasp_on):
    ds, ev = demo_set(n_demos=5, seed=3, grasp_on=grasp_on)
    att = attach_events(ds, ev)
    other = {"cylinder": "cube", "cube": "cylinder"}[grasp_on]
    assert att["grasp"].obj == grasp_on and att["release"].obj == other
    np.testing.assert_allclose(att["grasp"].offset, GRASP_OFFSET, atol=5e-4)
    np.testing.assert_allclose(att["release"].offset, DROP_OFFSET, atol=5e-4)
    assert att["grasp"].time == pytest.approx(ev["grasp"].mean())
    # the chosen frame's spread is the smallest, by orders of magnitude on this data
    assert att["grasp"].spread[grasp_on] < 1e-3 * att["grasp"].spread[other]


def test_attachment_fixed_by_the_oracle_and_bad_fixings(demos):
    ds, ev = demos
    wrong = attach_events(ds, ev, fixed={"grasp": "cube"})
    assert wrong["grasp"].obj == "cube" and wrong["release"].obj == "cube"
    with pytest.raises(CuebenchError, match="not an object"):
        attach_events(ds, ev, fixed={"grasp": "table"})
    with pytest.raises(CuebenchError, match="unknown event"):
        attach_events(ds, ev, fixed={"lift": "cube"})


def test_contextual_promp_recovers_the_context_relation():
    # the drop point follows the cube (with its yaw); many demonstrations, a small ridge
    ds, _ = demo_set(n_demos=25, seed=1, noise=0.0, jitter_events=0.0)
    m = ContextualProMP(n_basis=25, ridge=1e-8).fit(ds)
    for p in (poses(), poses((0.1, -0.2), (0.17, -0.05), -0.4)):
        g = m.generalize(p)
        grasp, drop = targets(p)
        assert np.linalg.norm(at(g, 2.8) - grasp) < 3e-3
        assert np.linalg.norm(at(g, 5.75) - drop) < 3e-3


def test_contextual_conditioning_equals_the_closed_form_gaussian_conditional(demos):
    ds, _ = demos
    m = ContextualProMP(n_basis=8, ridge=1e-4).fit(ds)
    p = poses()
    mean, cov = m.weight_distribution(p)
    c = np.concatenate([np.r_[p[o][0], p[o][1]] for o in ("cylinder", "cube")])
    k = c.size
    mu, S = m.joint_mean_, m.joint_cov_
    gain = np.linalg.solve(S[:k, :k], S[:k, k:]).T            # S_wc S_cc^-1
    np.testing.assert_allclose(mean, mu[k:] + gain @ (c - mu[:k]), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(cov, S[k:, k:] - gain @ S[:k, k:], rtol=1e-7, atol=1e-12)
    # the ridge is what makes the joint covariance invertible with 6 demonstrations
    assert np.linalg.matrix_rank(S - 1e-4 * np.eye(len(S)), tol=1e-9) <= ds.sizes["demo"] - 1


def test_via_point_promp_passes_through_its_via_points(demos):
    ds, _ = demos
    m = ViaPointProMP(n_basis=20, ridge=1e-4).fit(ds)
    p = poses((0.19, 0.0), (0.09, -0.24), -0.6)            # far from the demonstrations
    g = m.generalize(p)
    times, means, _ = m.via_points(p)
    grasp, drop = targets(p)
    np.testing.assert_allclose(means, [grasp, drop], atol=1e-3)
    for t, target in zip(times, means):
        assert np.linalg.norm(at(g, t) - target) < 1.5e-3
    assert g.mean.shape == (STEPS, 3) and g.cov.shape == (STEPS, 3, 3)
    assert np.all(np.linalg.eigvalsh(g.cov) > 0)


@settings(max_examples=10, deadline=None)
@given(st.floats(0.5, 7.5), st.floats(0.5, 7.5), st.integers(0, 2 ** 16))
def test_chained_conditioning_equals_joint_conditioning_in_trajectory_space(t1, t2, seed):
    """Two via-points conditioned one after the other on the weights equal one joint Gaussian
    conditional of the whole trajectory (numpy, Schur complement) on both points at once."""
    ds, _ = demo_set(n_demos=4, seed=seed % 7)
    rng = np.random.default_rng(seed)
    i1, i2 = (int(np.argmin(abs(TIMES - t))) for t in (t1, t2))
    nb = 8
    w = promp_basis_weights(TIMES, ds["hand"].values, nb)
    prior = ProMP(3, nb).from_weight_distribution(w.mean(0), np.cov(w.T) + 1e-4 * np.eye(3 * nb))
    ys = rng.normal(0.1, 0.05, (2, 3))
    a = rng.normal(size=(2, 3, 3)) * 1e-3
    covs = a @ np.swapaxes(a, 1, 2) + 1e-6 * np.eye(3)
    post = condition_via_points(prior, TIMES[[i1, i2]], ys, covs, DURATION)
    mu = prior.mean_trajectory(TIMES.copy()).T.ravel()             # dimension-major, as the package
    C = prior.cov_trajectory(TIMES.copy())
    idx = np.r_[[d * STEPS + i1 for d in range(3)], [d * STEPS + i2 for d in range(3)]]
    noise = np.zeros((6, 6))
    noise[:3, :3], noise[3:, 3:] = covs
    gain = np.linalg.solve(C[np.ix_(idx, idx)] + noise, C[idx]).T
    mean = mu + gain @ (ys.ravel() - mu[idx])
    cov = C - gain @ C[idx]
    np.testing.assert_allclose(post.mean_trajectory(TIMES.copy()).T.ravel(), mean, atol=1e-9)
    np.testing.assert_allclose(post.cov_trajectory(TIMES.copy()), cov, atol=1e-10)


def test_package_via_points_fails_with_full_covariances():
    """Why :func:`condition_via_points` chains ``condition_position``: the package's ``via_points``
    indexes each covariance as ``cov[[i]]`` (1, 3, 3), which does not broadcast."""
    ds, _ = demo_set(n_demos=4)
    w = promp_basis_weights(TIMES, ds["hand"].values, 6)
    prior = ProMP(3, 6).from_weight_distribution(w.mean(0), np.cov(w.T) + 1e-4 * np.eye(18))
    with pytest.raises(ValueError, match="broadcast"):
        via_points(prior, np.array([0.3, 0.7]), np.full((2, 3), 0.1), np.stack([1e-6 * np.eye(3)] * 2))


def test_oracle_uses_the_told_objects_even_when_the_data_say_otherwise():
    ds, _ = demo_set(n_demos=5, grasp_on="cube")
    m = make_skill("promp-oracle").fit(ds)
    assert {e: a.obj for e, a in m.attachments_.items()} == ORACLE_ATTACHMENT
    learned = make_skill("promp-via").fit(ds)
    assert {e: a.obj for e, a in learned.attachments_.items()} == {"grasp": "cube", "release": "cylinder"}


# Smooth scaling subtracts beta (g - y0) z from the spring; the phase z ends at 1% of its start, so about
# 1% of a segment's start-to-goal distance (here 0.1-0.3 m) is still to go at the segment's end.
@pytest.mark.parametrize("smooth, tol", [(False, 1e-3), (True, 4e-3)])
def test_dmp_reaches_its_goals(demos, smooth, tol):
    ds, ev = demos
    m = SegmentDMP(n_basis=15, smooth_scaling=smooth).fit(ds)
    p = poses((0.18, -0.02), (0.1, -0.2), 0.5)
    g = m.generalize(p)
    goals = m.goals(p)
    grasp, drop = targets(p)
    np.testing.assert_allclose(goals[:2], [grasp, drop], atol=1e-3)
    assert np.linalg.norm(at(g, ev["grasp"].mean()) - goals[0]) < tol
    assert np.linalg.norm(at(g, ev["release"].mean()) - goals[1]) < tol
    assert np.linalg.norm(g.mean[-1] - goals[2]) < tol
    np.testing.assert_allclose(g.mean[0], ds["hand"].values[:, 0].mean(0), atol=1e-9)
    assert np.all(np.isfinite(g.mean)) and np.allclose(g.cov, 0.005 ** 2 * np.eye(3))


@pytest.mark.parametrize("name", ["promp", "promp-via", "promp-oracle", "dmp"])
def test_every_skill_gives_what_the_reproduction_reads(demos, name):
    ds, ev = demos
    m = make_skill(name, n_basis=10).fit(ds)
    t_before = m.times_.copy()
    g = m.generalize(poses(), priors="none", alpha=0.5, cov_scale=None)
    assert g.times.shape == (STEPS,) and g.mean.shape == (STEPS, 3) and g.cov.shape == (STEPS, 3, 3)
    assert set(g.channels) == {"gripper", "elevation"}
    grip = g.channels["gripper"]
    assert set(np.unique(grip)) <= {0.0, 1.0}
    closed = g.times[grip > 0.5]
    assert closed[0] >= ev["grasp"].mean() and closed[-1] < ev["release"].mean()
    assert closed[0] - ev["grasp"].mean() < DURATION / (STEPS - 1)
    # the elevation is the demonstrations' mean curve on the basis
    np.testing.assert_allclose(g.channels["elevation"], ds["elevation"].values.mean(0), atol=5e-3)
    np.testing.assert_array_equal(m.times_, t_before)   # the package normalizes time arrays in place


def test_bad_inputs_are_named(demos):
    ds, _ = demos
    with pytest.raises(CuebenchError, match="not fitted"):
        ViaPointProMP().generalize(poses())
    with pytest.raises(CuebenchError, match="n_basis"):
        ContextualProMP(n_basis=0)
    with pytest.raises(CuebenchError, match="ridge"):
        ViaPointProMP(ridge=-1.0)
    with pytest.raises(CuebenchError, match="ridge"):
        ContextualProMP(ridge=float("nan"))
    with pytest.raises(CuebenchError, match="unknown primitive"):
        make_skill("gp")
    with pytest.raises(CuebenchError, match="attachment"):
        ViaPointProMP(attachment={"lift": "cube"})
    with pytest.raises(CuebenchError, match="gripper"):
        SegmentDMP(channels=("elevation",))
    with pytest.raises(CuebenchError, match="smooth_scaling"):
        SegmentDMP(smooth_scaling="yes")
    with pytest.raises(CuebenchError, match="'elevation'"):
        SegmentDMP().fit(ds.drop_vars("elevation"))
    with pytest.raises(CuebenchError, match="at least 2"):
        ContextualProMP().fit(ds.isel(demo=[0]))
    with pytest.raises(CuebenchError, match="n_basis"):
        ContextualProMP(n_basis=500).fit(ds)
    m = ContextualProMP(n_basis=8).fit(ds)
    with pytest.raises(CuebenchError, match="missing pose"):
        m.generalize({"cylinder": poses()["cylinder"]})
    bad = poses()
    bad["cube"] = (np.array([0.1, np.nan, 0.0]), 0.0)
    with pytest.raises(CuebenchError, match="NaN"):
        m.generalize(bad)
    with pytest.raises(CuebenchError, match=r"must be \(position"):
        m.generalize({**poses(), "cube": 0.3})
    with pytest.raises(CuebenchError, match="cue priors"):
        m.generalize(poses(), priors="alpha")


def test_tuning_refuses_unknown_skills_and_session_counts(capsys):
    from cuebench.sim.loop.primitive_tuning import main, tune

    with pytest.raises(CuebenchError, match="unknown"):
        tune(skills=("gp",))
    with pytest.raises(CuebenchError, match="sessions"):
        tune(n_sessions=0)
    assert main(["--skills", "gp"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error: skills")
