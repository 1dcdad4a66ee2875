"""TP-GMM/GMR (Calinon 2016): the product of transformed Gaussians, single-frame equivalence with
plain GMM/GMR, a via-point carried by its frame, the cue scaling, and input errors."""
import numpy as np
import pytest
from cuebench.models.common.data import Recording, build_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.frames import Frame
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.mixtures.skill import SkillModel, frame_data
from cuebench.models.mixtures.tpgmm import (
    TPGMMSkill,
    extended_frame,
    fit_in_span,
    scale_spatial,
    span_basis,
    transformed_product,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal


def random_spd(rng, d, lo=0.05):
    m = rng.standard_normal((d, d))
    return m @ m.T + lo * np.eye(d)


def random_frame(rng, d=4):
    """A time-space frame: identity on time, a yaw and a position on space."""
    return extended_frame(Frame.from_pose(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi)))


def test_product_matches_brute_force_density():
    """The product's log-density minus the sum of the transformed log-densities is a constant."""
    rng = np.random.default_rng(0)
    J, K, D = 3, 2, 4
    frames = [random_frame(rng) for _ in range(J)]
    means = rng.standard_normal((J, K, D))
    covs = np.stack([[random_spd(rng, D) for _ in range(K)] for _ in range(J)])
    mean, cov = transformed_product(frames, means, covs)
    pts = rng.standard_normal((50, D))
    for k in range(K):
        # brute force: each frame's density evaluated at A^T (x - b) (the world Gaussian's density is
        # the frame's one at the mapped point: |det A| = 1), summed over frames
        summed = sum(multivariate_normal(means[j, k], covs[j, k]).logpdf(frames[j].to_local(pts)) for j in range(J))
        diff = multivariate_normal(mean[k], cov[k]).logpdf(pts) - summed
        np.testing.assert_allclose(diff, diff[0], atol=1e-8)


def test_product_of_one_frame_is_the_frame_mapped():
    rng = np.random.default_rng(1)
    f = random_frame(rng)
    m, c = rng.standard_normal((1, 3, 4)), np.stack([[random_spd(rng, 4) for _ in range(3)]])
    mean, cov = transformed_product([f], m, c)
    np.testing.assert_allclose(mean, m[0] @ f.A.T + f.b, atol=1e-10)
    np.testing.assert_allclose(cov, f.A @ c[0] @ f.A.T, atol=1e-10)


@st.composite
def gaussian_sets(draw):
    seed = draw(st.integers(0, 2 ** 31 - 1))
    J = draw(st.integers(1, 4))
    rng = np.random.default_rng(seed)
    frames = [random_frame(rng) for _ in range(J)]
    means = rng.standard_normal((J, 2, 4))
    covs = np.stack([[random_spd(rng, 4, lo=0.2) for _ in range(2)] for _ in range(J)])
    return rng, frames, means, covs


@settings(max_examples=40, deadline=None)
@given(gaussian_sets())
def test_product_invariants(case):
    rng, frames, means, covs = case
    mean, cov = transformed_product(frames, means, covs)
    # the order of the frames does not matter
    order = rng.permutation(len(frames))
    m2, c2 = transformed_product([frames[i] for i in order], means[order], covs[order])
    np.testing.assert_allclose(m2, mean, atol=1e-8)
    np.testing.assert_allclose(c2, cov, atol=1e-8)
    # a common rigid motion of every frame moves the product with it
    g = random_frame(rng)
    moved = [Frame(g.A @ f.A, g.A @ f.b + g.b) for f in frames]
    m3, c3 = transformed_product(moved, means, covs)
    np.testing.assert_allclose(m3, mean @ g.A.T + g.b, atol=1e-8)
    np.testing.assert_allclose(c3, g.A @ cov @ g.A.T, atol=1e-8)
    # the product is at least as certain as each factor (Loewner order)
    for f, c in zip(frames, covs):
        gap = f.A @ c @ f.A.T - cov
        assert np.linalg.eigvalsh(gap).min() > -1e-9
    # J identical Gaussians multiply to the same mean and a J-times smaller covariance
    same = [frames[0]] * len(frames)
    m4, c4 = transformed_product(same, np.repeat(means[:1], len(frames), 0), np.repeat(covs[:1], len(frames), 0))
    np.testing.assert_allclose(m4, means[0] @ frames[0].A.T + frames[0].b, atol=1e-8)
    np.testing.assert_allclose(c4 * len(frames), frames[0].A @ covs[0] @ frames[0].A.T, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.05, 20.0))
def test_scale_spatial_keeps_time_and_scales_the_conditional(seed, f):
    rng = np.random.default_rng(seed)
    c = random_spd(rng, 4)
    s = scale_spatial(c, f)
    np.testing.assert_allclose(s[0, :], c[0, :], atol=1e-10)        # time variance and time-space covariance kept

    def conditional(m):
        return m[1:, 1:] - np.outer(m[1:, 0], m[0, 1:]) / m[0, 0]
    np.testing.assert_allclose(conditional(s), f * conditional(c), rtol=1e-8, atol=1e-10)
    assert np.linalg.eigvalsh(s).min() > 0


def path_set(n=6, seed=0, via_frame="cube", spread=0.08, one_object=False, fixed_start=False):
    """Demos through a via-point fixed in ``via_frame`` (offset (0.03, 0, 0.05), the cube's turned by its
    yaw), held from 3.5 to 4.5 s; elsewhere loose (``fixed_start``: all start at one world point)."""
    rng = np.random.default_rng(seed)
    recs = []
    s = np.linspace(0, 1, 201)
    for _ in range(n):
        cyl = np.array([0.15, -0.10, 0.0]) + spread * rng.uniform(-1, 1, 3) * [1, 1, 0]
        cube = np.array([0.15, 0.10, 0.0]) + spread * rng.uniform(-1, 1, 3) * [1, 1, 0]
        yaw = rng.uniform(-0.6, 0.6)
        poses = {"cylinder": (cyl, 0.0), "cube": (cube, yaw)}
        if one_object:
            poses = {"cube": poses["cube"]}
        p, y = poses[via_frame]
        via = Frame.from_pose(p, y).to_world(np.array([0.03, 0.0, 0.05]))
        start = np.array([0.0, -0.15, 0.10]) + (0.0 if fixed_start else 0.03) * rng.standard_normal(3)
        end = np.array([0.05, 0.0, 0.15]) + 0.03 * rng.standard_normal(3)
        way = np.stack([start, via, via, end])
        # the hand rests at the via-point for a second (as it does at a grasp)
        hand = np.column_stack([np.interp(s, [0, 0.44, 0.56, 1], way[:, i]) for i in range(3)])
        loose = np.clip(np.abs(s - 0.5) - 0.06, 0, None)    # free between the ends and the via-point
        if fixed_start:
            loose = np.minimum(loose, s)
        hand += 0.1 * loose[:, None] * rng.standard_normal(3) + 0.0005 * rng.standard_normal(hand.shape)
        grip = (s > 0.5).astype(float)
        recs.append(Recording(t=8 * s, hand=hand, joints=None, gripper=grip, objects=poses,
                              events={"grasp": 4.0, "release": 6.0}))
    return build_demo_set(recs, n_steps=80, duration=8.0)


def test_fit_in_span_is_sklearn_em_on_the_degenerate_data():
    """Frames on one table share the height: EM in the span equals scikit-learn's EM on all columns."""
    from sklearn.mixture import GaussianMixture

    ds = path_set(4, seed=2)
    t = np.tile(ds["time"].values, 4)
    X = np.column_stack([t, frame_data(ds, "cylinder").reshape(-1, 3), frame_data(ds, "cube").reshape(-1, 3)])
    assert span_basis(X).shape == (7, 6)              # the two heights differ by a constant
    _, w, m, c = fit_in_span(GMM([3], reg_covar=1e-6, random_state=0), X)
    sk = GaussianMixture(3, covariance_type="full", reg_covar=1e-6, random_state=0, tol=1e-4, max_iter=500).fit(X)
    order = np.argsort(m[:, 0])
    sk_order = np.argsort(sk.means_[:, 0])
    np.testing.assert_allclose(w[order], sk.weights_[sk_order], atol=1e-4)
    np.testing.assert_allclose(m[order], sk.means_[sk_order], atol=1e-4)
    np.testing.assert_allclose(c[order], sk.covariances_[sk_order], atol=1e-6)


def test_single_frame_tpgmm_is_plain_gmm_gmr():
    ds = path_set(5, one_object=True)
    tp = TPGMMSkill(k_range=range(3, 6), channels=("gripper",)).fit(ds)
    # independent: a plain GMM on (t, hand in the cube frame) with the same settings, GMR, mapped
    t = ds["time"].values
    X = np.column_stack([np.tile(t, 5), frame_data(ds, "cube").reshape(-1, 3)])
    gmm = GMM(range(3, 6), reg_covar=1e-6, random_state=0).fit(X)
    pose = (np.array([0.1, 0.2, 0.0]), 0.4)
    m, c = gmm.regress(t, [0], [1, 2, 3])
    wm, wc = Frame.from_pose(*pose).to_world(m, c)
    g = tp.generalize({"cube": pose})
    np.testing.assert_allclose(g.mean, wm, atol=1e-9)
    np.testing.assert_allclose(g.cov, wc, atol=1e-12)
    # and it is the paper's method with one frame
    sm = SkillModel(k_range=range(3, 6), channels=("gripper",)).fit(ds).generalize({"cube": pose})
    np.testing.assert_allclose(g.mean, sm.mean, atol=1e-9)
    np.testing.assert_allclose(g.channels["gripper"], sm.channels["gripper"], atol=1e-9)


@pytest.mark.parametrize("via_frame", ["cube", "cylinder"])
def test_via_point_follows_its_frame(via_frame):
    ds = path_set(8, seed=3, via_frame=via_frame)
    tp = TPGMMSkill(k_range=range(3, 8), covariance="total").fit(ds)
    i = int(np.argmin(abs(ds["time"].values - 4.0)))
    errors, wrong = [], []
    for cyl, cube, yaw in [((0.2, -0.15), (0.1, 0.15), 0.5), ((0.1, -0.05), (0.2, 0.05), -0.5),
                           ((0.25, -0.2), (0.05, 0.25), 0.5), ((0.05, -0.05), (0.25, 0.05), -0.5)]:
        poses = {"cylinder": (np.r_[cyl, 0.0], 0.0), "cube": (np.r_[cube, 0.0], yaw)}
        g = tp.generalize(poses)
        other = "cylinder" if via_frame == "cube" else "cube"
        via, off = (Frame.from_pose(*poses[o]).to_world(np.array([0.03, 0.0, 0.05])) for o in (via_frame, other))
        errors.append(np.linalg.norm(g.mean[i] - via))
        wrong.append(np.linalg.norm(off - via))
        # the frame holding the via-point is the certain one there
        tr = np.trace(g.local_cov[:, i], axis1=1, axis2=2)
        assert tr[g.objects.index(via_frame)] < 0.2 * tr[g.objects.index(other)]
    # The product of time-space Gaussians shifts a component's time centre when the frames disagree
    # (far situations), so a neighbouring component can pull the path at the via time: measured
    # errors 0.2-4 mm for the cube, 0.6-19 mm for the cylinder, against 14-36 cm to the wrong frame's point.
    assert max(errors) < 0.03 and np.median(errors) < 0.012
    assert max(errors) < 0.2 * min(wrong)


def test_start_frame_anchors_the_start():
    """Demos that all start at one world point: the start frame holds the path's start there."""
    ds = path_set(6, seed=4, fixed_start=True)
    start = ds["hand"].values[:, 0].mean(0)
    with_start = TPGMMSkill(k_range=range(3, 7), start_frame=True).fit(ds)
    assert with_start.frames_ == ["cylinder", "cube", "start"]
    objects_only = TPGMMSkill(k_range=range(3, 7)).fit(ds)
    # new situations inside the demonstrated range (far outside it, the product of time-space
    # Gaussians that disagree moves components in time and the first steps stray)
    for cyl, cube, yaw in [((0.2, -0.15), (0.1, 0.15), 0.4), ((0.08, -0.03), (0.22, 0.05), -0.5)]:
        poses = {"cylinder": (np.r_[cyl, 0.0], 0.0), "cube": (np.r_[cube, 0.0], yaw)}
        e_with = np.linalg.norm(with_start.generalize(poses).mean[0] - start)
        e_without = np.linalg.norm(objects_only.generalize(poses).mean[0] - start)
        assert e_with < 0.015 and e_with < 0.3 * e_without


def test_cue_scale_tightens_its_frame():
    ds = path_set(6, seed=5)
    tp = TPGMMSkill(k_range=range(3, 6)).fit(ds)
    poses = {"cylinder": (np.array([0.2, -0.1, 0.0]), 0.0), "cube": (np.array([0.1, 0.2, 0.0]), 0.3)}
    T = ds.sizes["time"]
    g0 = tp.generalize(poses)
    ones = tp.generalize(poses, priors="scale", cov_scale=np.ones((2, T)))
    np.testing.assert_allclose(ones.mean, g0.mean, atol=1e-12)
    scale = np.ones((2, T))
    scale[1] = 0.1
    g1 = tp.generalize(poses, priors="scale", cov_scale=scale)
    # independent: scale the cube frame's components by hand, multiply, compare each product
    frames = tp.task_frames(poses)
    m, c = tp.frame_components()
    _, p0 = transformed_product(frames, m, c)
    c_scaled = c.copy()
    c_scaled[1] = scale_spatial(c[1], 0.1)
    mp, p1 = transformed_product(frames, m, c_scaled)
    for a, b in zip(p1, p0):    # a tighter factor makes every component's product tighter
        assert np.linalg.eigvalsh(b - a).min() > -1e-12
    from cuebench.models.mixtures.gmr import regress
    mean, _ = regress(tp.weights_, mp, p1, ds["time"].values, [0], [1, 2, 3])
    np.testing.assert_allclose(g1.mean, mean, atol=1e-12)
    # the fused path moves towards the cube frame's own GMR
    d0 = np.linalg.norm(g0.mean - g0.frame_mean[1], axis=1).mean()
    d1 = np.linalg.norm(g1.mean - g1.frame_mean[1], axis=1).mean()
    assert d1 < 0.8 * d0


def test_cue_scale_is_read_at_each_component_time_centre():
    ds = path_set(5, seed=8)
    tp = TPGMMSkill(k_range=range(3, 6)).fit(ds)
    poses = {"cylinder": (np.array([0.2, -0.1, 0.0]), 0.0), "cube": (np.array([0.1, 0.2, 0.0]), 0.3)}
    t = ds["time"].values
    scale = np.vstack([1.0 + 0.5 * np.sin(t), np.exp(-0.2 * t)])       # smooth in time
    g = tp.generalize(poses, priors="scale", cov_scale=scale)
    m, c = tp.frame_components()
    centres = tp.means_[:, 0]
    c_hand = np.stack([scale_spatial(c[j], np.interp(centres, t, scale[j])) for j in range(2)])
    mp, pp = transformed_product(tp.task_frames(poses), m, c_hand)
    from cuebench.models.mixtures.gmr import regress
    np.testing.assert_allclose(g.mean, regress(tp.weights_, mp, pp, t, [0], [1, 2, 3])[0], atol=1e-12)


def test_bad_input_errors():
    ds = path_set(3, seed=6)
    with pytest.raises(CuebenchError, match="not fitted"):
        TPGMMSkill().generalize({})
    with pytest.raises(CuebenchError, match="need at least 2"):
        TPGMMSkill(k_range=range(2, 3)).fit(ds.isel(demo=[0]))
    with pytest.raises(CuebenchError, match="missing channel variable 'elevation'"):
        TPGMMSkill(channels=("gripper", "elevation")).fit(ds)
    with pytest.raises(CuebenchError, match="covariance"):
        TPGMMSkill(covariance="wide")
    with pytest.raises(CuebenchError, match="bic_points"):
        TPGMMSkill(bic_points=0.5)
    tp = TPGMMSkill(k_range=range(2, 4)).fit(ds)
    pose = (np.zeros(3), 0.0)
    with pytest.raises(CuebenchError, match="missing pose of \\['cube'\\]"):
        tp.generalize({"cylinder": pose})
    with pytest.raises(CuebenchError, match="position"):
        tp.generalize({"cylinder": (np.zeros(2), 0.0), "cube": pose})
    both = {"cylinder": pose, "cube": pose}
    with pytest.raises(CuebenchError, match="priors"):
        tp.generalize(both, priors="alpha")
    with pytest.raises(CuebenchError, match="needs cov_scale"):
        tp.generalize(both, priors="scale")
    with pytest.raises(CuebenchError, match="cov_scale"):
        tp.generalize(both, priors="scale", cov_scale=np.ones((2, 5)))
    with pytest.raises(CuebenchError, match="cov_scale"):
        tp.generalize(both, priors="scale", cov_scale=-np.ones((2, ds.sizes["time"])))
    with pytest.raises(CuebenchError, match="frames"):
        transformed_product([extended_frame(Frame.from_pose(np.zeros(3)))], np.zeros((2, 1, 4)), np.ones((2, 1, 4, 4)))
    with pytest.raises(CuebenchError, match="positive"):
        scale_spatial(np.eye(4), 0.0)


def test_component_spread_is_the_conditional_covariance_of_each_frame():
    from cuebench.models.mixtures.gmr import Conditioner

    ds = path_set(4, seed=9)
    tp = TPGMMSkill(k_range=range(3, 5)).fit(ds)
    log_sd, centres = tp.component_spread()
    m, c = tp.frame_components()
    for j in range(2):
        cond = Conditioner(tp.weights_, m[j], c[j], [0], [1, 2, 3]).cond_cov
        np.testing.assert_allclose(log_sd[j], 0.5 * np.log(np.trace(cond, axis1=1, axis2=2) / 3), atol=1e-12)
    np.testing.assert_array_equal(centres, tp.means_[:, 0])
    # scaling a frame by f moves its log spread by log(f) / 2
    scaled = scale_spatial(c[1], 0.25)
    cond = Conditioner(tp.weights_, m[1], scaled, [0], [1, 2, 3]).cond_cov
    np.testing.assert_allclose(0.5 * np.log(np.trace(cond, axis1=1, axis2=2) / 3), log_sd[1] + 0.5 * np.log(0.25),
                               atol=1e-10)


def test_product_given_time_is_the_product_of_the_conditionals():
    """At every t, each component's output is the product of its frames' world-mapped conditionals."""
    from cuebench.models.mixtures.frames import product_of_gaussians
    from cuebench.models.mixtures.gmr import regress
    from cuebench.models.mixtures.tpgmm import product_given_time

    rng = np.random.default_rng(11)
    J, K = 3, 2
    frames = [random_frame(rng) for _ in range(J)]
    shared_t = rng.normal(size=K), np.array([0.7, 1.3])
    means = rng.standard_normal((J, K, 4))
    covs = np.stack([[random_spd(rng, 4) for _ in range(K)] for _ in range(J)])
    means[:, :, 0] = shared_t[0]                       # one time column: the same time marginal in every frame
    for j in range(J):
        for k in range(K):
            a = np.sqrt(shared_t[1][k] / covs[j, k, 0, 0])
            covs[j, k, 0, :] *= a
            covs[j, k, :, 0] *= a
    mean, cov = product_given_time(frames, means, covs)
    np.testing.assert_allclose(mean[:, 0], shared_t[0])
    np.testing.assert_allclose(cov[:, 0, 0], shared_t[1])          # the time marginal is kept
    t = np.linspace(-2, 2, 7)
    for k in range(K):
        got = regress([1.0], mean[k:k + 1], cov[k:k + 1], t, [0], [1, 2, 3])
        per = [Frame(f.A[1:, 1:], f.b[1:]).to_world(*regress([1.0], means[j, k:k + 1], covs[j, k:k + 1],
                                                              t, [0], [1, 2, 3]))
               for j, f in enumerate(frames)]
        want = product_of_gaussians(np.stack([m for m, _ in per]), np.stack([c for _, c in per]))
        np.testing.assert_allclose(got[0], want[0], atol=1e-9)
        np.testing.assert_allclose(got[1], want[1], atol=1e-9)


def test_given_time_with_one_component_is_the_papers_fusion():
    """K = 1: the given-time TP-GMR is each frame's GMR fused by the product, as in the paper's method."""
    ds = path_set(4, seed=12)
    poses = {"cylinder": (np.array([0.2, -0.1, 0.0]), 0.0), "cube": (np.array([0.1, 0.2, 0.0]), 0.3)}
    tp = TPGMMSkill(k_range=[1], product="given-time", channels=()).fit(ds)
    g = tp.generalize(poses)
    from cuebench.models.mixtures.frames import fuse_frames
    mean, cov = fuse_frames([Frame.from_pose(*poses[o]) for o in g.objects], g.local_mean, g.local_cov)
    np.testing.assert_allclose(g.mean, mean, atol=1e-10)
    np.testing.assert_allclose(g.cov, cov, atol=1e-12)
    with pytest.raises(CuebenchError, match="product"):
        TPGMMSkill(product="after")
