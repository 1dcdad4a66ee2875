"""Envelope calibration (coverage, PIT) and the renormalised model (d): the fused path ignores a common scale."""
import numpy as np
import pytest
from cuebench.models.bayesian import calibration as C
from cuebench.models.bayesian.bayes_compare import (
    CALIBRATION_FIELDS,
    RenormalisedShapeFitted,
    calibration_table,
    common_scale_statistics,
    compare_models,
    gmr_envelope,
    WidenedFitted,
    precision_shares,
    relative_weighting_cost,
    renormalise_scale,
    scale_parts,
)
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.bayesian.cue_models import Session
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.frames import product_of_gaussians
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.optimize import minimize_scalar


def _spd(rng, shape, D=3):
    """Random SPD matrices with strong correlations and unequal axes, shape (*shape, D, D)."""
    A = rng.normal(size=shape + (D, D))
    return A @ np.swapaxes(A, -1, -2) + 0.05 * np.eye(D)


@pytest.fixture(scope="module")
def gaussian():
    """20 000 points drawn from a known Gaussian envelope: (demo, frame, time, D) = (250, 2, 40, 3)."""
    rng = np.random.default_rng(20260)
    mean = rng.normal(size=(2, 40, 3))
    cov = _spd(rng, (2, 40))
    eps = rng.normal(size=(250, 2, 40, 3))
    x = mean[None] + np.einsum("jtab,njtb->njta", np.linalg.cholesky(cov), eps)
    return x, mean, cov


def assert_calibrated(x, mean, cov, tol=0.015):
    """Coverage within ``tol`` of nominal at 50% and 90% (marginal and Mahalanobis), PIT uniform (KS p > 0.01).

    Binomial sd of a coverage over 20 000 points is at most 0.0035, so ``tol`` is over 4 sd."""
    cov_ = C.band_coverage(x, mean, cov)
    for kind in ("marginal", "mahalanobis"):
        for p, c in cov_[kind].items():
            assert abs(c - p) < tol, (kind, p, c)
    pit = C.pit_values(x, mean, cov)
    assert C.pit_ks(pit)["p_value"] > 0.01
    assert np.abs(C.pit_histogram(pit) - 0.1).max() < tol


def test_a_known_gaussian_is_calibrated(gaussian):
    assert_calibrated(*gaussian)


@pytest.mark.parametrize("factor", [0.8, 1.25])
def test_a_mis_scaled_envelope_fails_the_check(gaussian, factor):
    x, mean, cov = gaussian
    with pytest.raises(AssertionError):
        assert_calibrated(x, mean, factor * cov)
    # too narrow: more mass in the PIT's outer bins and less coverage; too wide: the reverse
    h, c = C.pit_histogram(C.pit_values(x, mean, factor * cov)), C.band_coverage(x, mean, factor * cov)
    assert (h[0] + h[-1] > 0.2) == (factor < 1) and (c["mahalanobis"][0.9] < 0.9) == (factor < 1)


def test_ignoring_correlations_fails_the_mahalanobis_band():
    rng = np.random.default_rng(5)
    cov = np.full((3, 3), 0.9) + 0.1 * np.eye(3)                          # correlation 0.9 between axes
    x = rng.multivariate_normal(np.zeros(3), cov, size=(4000, 1, 1))
    mean, cov = np.zeros((1, 1, 3)), cov[None, None]
    diag = np.eye(3)[None, None]
    assert abs(C.band_coverage(x, mean, cov)["mahalanobis"][0.9] - 0.9) < 0.015
    right, wrong = C.band_coverage(x, mean, diag)["marginal"], C.band_coverage(x, mean, diag)["mahalanobis"]
    # the marginals do not see it; the ellipsoid, here a sphere around an elongated cloud, does
    assert abs(right[0.5] - 0.5) < 0.015 and abs(right[0.9] - 0.9) < 0.015
    assert wrong[0.5] > 0.56 and wrong[0.9] < 0.875


def test_coverage_equals_the_closed_form_for_a_known_variance_ratio(gaussian):
    """Envelope variance v times the truth: marginal coverage 2 Phi(z_p sqrt(v)) - 1, Mahalanobis F_chi2(q_p v)."""
    x, mean, cov = gaussian
    v = 1.6
    c = C.band_coverage(x, mean, v * cov)
    for p in C.LEVELS:
        assert c["marginal"][p] == pytest.approx(2 * stats.norm.cdf(stats.norm.ppf(0.5 + p / 2) * np.sqrt(v)) - 1,
                                                 abs=0.015)
        assert c["mahalanobis"][p] == pytest.approx(stats.chi2.cdf(stats.chi2.ppf(p, 3) * v, 3), abs=0.015)
    assert C.coverage_by_time(x, mean, cov, 0.9).shape == (2, 40)


def test_calibration_bad_inputs(gaussian):
    x, mean, cov = gaussian
    with pytest.raises(CuebenchError, match="levels"):
        C.band_coverage(x, mean, cov, levels=(0.5, 1.0))
    with pytest.raises(CuebenchError, match="levels"):
        C.coverage_by_time(x, mean, cov, 0.0)
    with pytest.raises(CuebenchError, match="mean"):
        C.band_coverage(x, mean[:, :-1], cov)
    with pytest.raises(CuebenchError, match="cov"):
        C.pit_values(x, mean, -cov)
    with pytest.raises(CuebenchError, match="x_test"):
        C.pit_values(x[0], mean, cov)
    with pytest.raises(CuebenchError, match="NaN|finite"):
        C.mahalanobis2(np.where(x > 2, np.nan, x), mean, cov)
    with pytest.raises(CuebenchError, match="pit"):
        C.pit_histogram([0.2, 1.5])
    with pytest.raises(CuebenchError, match="pit"):
        C.pit_ks([])
    with pytest.raises(CuebenchError, match="bins"):
        C.pit_histogram([0.2], bins=1)


# --- the fused path and the absolute scale ------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), J=st.integers(1, 3), log_lam=st.floats(-6, 6))
def test_fused_mean_ignores_a_common_scale_of_all_frames(seed, J, log_lam):
    rng = np.random.default_rng(seed)
    means, covs = rng.normal(size=(J, 5, 3)), _spd(rng, (J, 5))
    lam = np.exp(log_lam + rng.normal(size=5))                             # one factor per time step
    m0, c0 = product_of_gaussians(means, covs)
    m1, c1 = product_of_gaussians(means, covs * lam[None, :, None, None])
    np.testing.assert_allclose(m1, m0, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c1, c0 * lam[:, None, None], rtol=1e-8)
    # ... while a change of the frames' relative scale moves it (J >= 2)
    if J >= 2:
        rel = np.ones((J, 5))
        rel[0] = 50.0
        m2, _ = product_of_gaussians(means, covs * rel[..., None, None])
        assert np.abs(m2 - m0).max() > 1e-3


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), J=st.integers(2, 3), rule=st.sampled_from(["precision", "geometric"]))
def test_renormalising_keeps_the_ratios_between_frames(seed, J, rule):
    s = np.exp(np.random.default_rng(seed).normal(0, 2, size=(J, 7)))
    r = renormalise_scale(s, rule)
    np.testing.assert_allclose(r / r[0], s / s[0], rtol=1e-10)
    np.testing.assert_allclose(scale_parts(r)["log_relative"], scale_parts(s)["log_relative"], atol=1e-10)
    if rule == "geometric":
        np.testing.assert_allclose(np.prod(r, axis=0), 1.0, rtol=1e-9)
    else:   # the common factor that maximizes sum_j E log N(e; 0, lambda s_j Sigma_j) when e ~ N(0, Sigma_j)
        for t in range(s.shape[1]):
            best = minimize_scalar(lambda ll: np.sum(ll + np.log(s[:, t]) + 1 / (np.exp(ll) * s[:, t])),
                                   bounds=(-20, 20), method="bounded", options={"xatol": 1e-10})
            assert r[0, t] / s[0, t] == pytest.approx(np.exp(best.x), rel=1e-5)
    assert np.allclose(renormalise_scale(np.full((J, 4), 0.01)), 1.0)   # a common factor is no information
    w = precision_shares(_spd(np.random.default_rng(seed), (J, 7)), s)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)


def test_relative_weighting_cost_is_the_expected_log_density_lost():
    """Residuals e ~ N(0, Sigma_j) in every frame: E log N(e; 0, a_j Sigma_j) below E log N(e; 0, Sigma_j)."""
    s = np.array([[0.05, 1.0, 0.3], [1.0, 1.0, 2.0]])
    a = renormalise_scale(s)
    sig = _spd(np.random.default_rng(2), ())
    ent = stats.multivariate_normal(np.zeros(3), sig).entropy()          # -E log N(e; 0, Sigma)
    # E log N(e; 0, a Sigma) = -0.5 [3 log(2 pi) + log|a Sigma| + 3 / a]  (trace of Sigma^-1 Sigma / a)
    lost = [sum(-ent + 0.5 * (3 * np.log(2 * np.pi) + np.linalg.slogdet(ai * sig)[1] + 3 / ai) for ai in a[:, t])
            for t in range(3)]
    np.testing.assert_allclose(relative_weighting_cost(s), lost, rtol=1e-10)
    assert relative_weighting_cost(s)[1] == pytest.approx(0.0, abs=1e-12) and np.all(relative_weighting_cost(s) >= 0)
    with pytest.raises(CuebenchError, match="dim"):
        relative_weighting_cost(s, 0)


def test_precision_shares_of_isotropic_frames():
    cov = np.stack([np.broadcast_to(np.eye(3) * v, (2, 3, 3)) for v in (1.0, 4.0)])     # (frame 2, time 2)
    w = precision_shares(cov, np.array([[1.0, 0.1], [1.0, 1.0]]))
    np.testing.assert_allclose(w[:, 0], [0.8, 0.2])          # precisions 1 and 1/4
    np.testing.assert_allclose(w[:, 1], [10 / 10.25, 0.25 / 10.25])


def test_renormalise_bad_inputs():
    with pytest.raises(CuebenchError, match="renormalise"):
        renormalise_scale(np.ones((2, 3)), "arithmetic")
    with pytest.raises(CuebenchError, match="positive"):
        renormalise_scale(np.array([[1.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(CuebenchError, match="positive"):
        scale_parts(-np.ones((2, 3)))
    with pytest.raises(CuebenchError, match="scale"):
        precision_shares(_spd(np.random.default_rng(0), (2, 3)), np.ones((2, 4)))


# --- the comparison's new rows -------------------------------------------------------------------
def _session(seed=3, n=4, T=30):
    """A small session: smooth paths in 2 frames, with a cue bump on frame 0 early and frame 1 late."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)
    base = np.stack([np.sin(2 * np.pi * t), np.cos(np.pi * t), t], -1)
    x = np.stack([np.stack([base * (j + 1) + 0.05 * rng.normal(size=(T, 3)).cumsum(0) / 3 for j in range(2)])
                  for _ in range(n)])
    bump = np.stack([np.exp(-((t - 0.3) / 0.08) ** 2), np.exp(-((t - 0.7) / 0.08) ** 2)])
    p_gaze = np.broadcast_to(np.clip(bump.T, 0.05, 0.95), (n, T, 2)).copy()
    p_speech = np.broadcast_to(0.2 + 0.7 * (bump.max(0) > 0.5), (n, T)).copy()
    cue = np.einsum("ntj,nt->njt", p_gaze, p_speech)
    return {"x": x, "time": t, "cue": cue, "p_gaze": p_gaze, "p_speech": p_speech,
            "traces": {"gaze": p_gaze, "speech": p_speech}}


def test_comparison_rows_carry_coverage_and_pit():
    from cuebench.models.cues.fusion import joint_cue

    sim, prior = _session(), ShapePrior(np.array([-2.0, -1.5, -1.0, -0.5]))
    rows = compare_models(sim["x"], sim["time"], sim["cue"],
                          models=("no cues", "no cues, widened", "(d) shape", "(d) renormalised"),
                          traces=sim["traces"], k_range=range(2, 4), shape_prior=prior,
                          common_scale=2.0, widened_scale=3.0)
    by = {r["model"]: r for r in rows}
    for r in rows:
        assert set(CALIBRATION_FIELDS) <= set(r) and len(r["pit_hist"]) == C.PIT_BINS
        assert sum(r["pit_hist"]) == pytest.approx(1.0) and 0 <= r["pit_ks"] <= 1
    # independent recomputation of the folds: coverage averaged over folds, PIT pooled, plug-in lpd
    cov50, pits, lpd = [], [], []
    for d in range(4):
        tr = [i for i in range(4) if i != d]
        mean, cov, _ = gmr_envelope(sim["x"][tr], sim["time"], range(2, 4))
        s = 2.0 * renormalise_scale(prior.factor(joint_cue(sim["p_gaze"][tr], sim["p_speech"][tr]).T))
        cv = cov * s[..., None, None]
        cov50.append(C.band_coverage(sim["x"][[d]], mean, cv)["marginal"][0.5])
        pits.append(C.pit_values(sim["x"][[d]], mean, cv).ravel())
        lpd.append(sum(stats.multivariate_normal(mean[j, t], cv[j, t]).logpdf(sim["x"][d, j, t])
                       for j in range(2) for t in range(30)))
    r = by["(d) renormalised"]
    assert r["coverage_50"] == pytest.approx(np.mean(cov50))
    assert r["pit_ks"] == pytest.approx(stats.kstest(np.concatenate(pits), "uniform").statistic)
    np.testing.assert_allclose(r["lpd_per_demo"], lpd, rtol=1e-9)
    assert r["lpd_mcse"] == 0.0 and r["pareto_k_max"] is None
    # the widened plain envelope: N(mu, 3 Sigma), its lpd in closed form from the plain one's pieces
    q = [C.mahalanobis2(sim["x"][[d]], *gmr_envelope(sim["x"][[i for i in range(4) if i != d]], sim["time"],
                                                      range(2, 4))[:2]).sum() for d in range(4)]
    np.testing.assert_allclose(np.array(by["no cues, widened"]["lpd_per_demo"]) - by["no cues"]["lpd_per_demo"],
                               -0.5 * 3 * 60 * np.log(3.0) + 0.5 * np.array(q) * (1 - 1 / 3.0), rtol=1e-9)
    table = calibration_table(rows)
    assert list(table["model"]) == ["no cues", "no cues, widened", "(d) shape", "(d) renormalised"]
    assert table["pit_tails"].between(0, 1).all()
    with pytest.raises(CuebenchError, match="renormalise"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("no cues",), renormalise="mean")
    with pytest.raises(CuebenchError, match="common_scale"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("no cues",), common_scale=0.0)
    with pytest.raises(CuebenchError, match="widened_scale"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("no cues",), widened_scale=-1.0)
    with pytest.raises(CuebenchError, match="ShapePrior"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("(d) renormalised",))


def test_common_scale_is_the_maximum_likelihood_factor():
    sim, prior = _session(seed=5), ShapePrior(np.array([-1.5, -1.0]))
    args = (sim["x"], sim["time"], sim["cue"], sim["traces"], prior)
    st_ = common_scale_statistics(*args, k_range=range(2, 4))
    lpd = {k: compare_models(sim["x"], sim["time"], sim["cue"], models=("(d) renormalised",), traces=sim["traces"],
                             k_range=range(2, 4), shape_prior=prior,
                             common_scale=k)[0]["lpd"] for k in (st_["kappa"] * 0.9, st_["kappa"], st_["kappa"] * 1.1)}
    ks = sorted(lpd)
    assert lpd[ks[1]] > lpd[ks[0]] and lpd[ks[1]] > lpd[ks[2]]
    assert st_["n_coordinates"] == 4 * 2 * 30 * 3
    with pytest.raises(CuebenchError, match="cue traces are needed"):
        common_scale_statistics(sim["x"], sim["time"], sim["cue"], None, prior)
    with pytest.raises(CuebenchError, match="trace speech: expected shape"):
        common_scale_statistics(sim["x"], sim["time"], sim["cue"], {**sim["traces"], "speech": sim["p_speech"][:2]}, prior)
    with pytest.raises(CuebenchError, match="ShapePrior"):
        common_scale_statistics(*args[:4], None)
    with pytest.raises(CuebenchError, match="model"):
        common_scale_statistics(*args, model="(d) shape")
    plain = common_scale_statistics(*args[:4], None, k_range=range(2, 4), model="no cues, widened")
    assert plain["n_coordinates"] == st_["n_coordinates"] and plain["kappa"] != st_["kappa"]


def test_renormalised_model_bad_inputs():
    sim = _session()
    mean, cov, _ = gmr_envelope(sim["x"], sim["time"], range(2, 4))
    s = Session(sim["x"], mean, cov, sim["cue"], sim["time"])
    with pytest.raises(CuebenchError, match="joint cue"):
        RenormalisedShapeFitted(s, ShapePrior(np.array([-1.0])))
    s.joint = sim["cue"].mean(0).T
    with pytest.raises(CuebenchError, match="common_scale"):
        RenormalisedShapeFitted(s, ShapePrior(np.array([-1.0])), common_scale=np.inf)
    with pytest.raises(CuebenchError, match="common_scale"):
        WidenedFitted(s, 0.0)


# --- reproduction: the renormalised factor gives (d)'s plan ----------------------------------------
def test_renormalised_factor_reproduces_the_same_plan():
    """The geometric IK reads the fused mean only, which a common factor per time step leaves unchanged."""
    from cuebench.sim.loop.reproduce import learn, plan
    from cuebench.sim.teacher.sessions import new_situations, session_demos

    model = learn(session_demos("naive", 3, seed=2, cues=False))
    T = model.times_.size
    t = np.linspace(0, 1, T)
    joint = np.stack([np.exp(-((t - 0.3) / 0.05) ** 2), np.exp(-((t - 0.7) / 0.05) ** 2)])     # (object, time)
    s = ShapePrior(np.random.default_rng(1).normal(-3.0, 0.4, 400)).factor(joint)
    for situation in new_situations(2, seed=7):
        p_d = plan(model, situation, priors="bayes", cov_scale=s)
        for rule in ("precision", "geometric"):
            p_r = plan(model, situation, priors="bayes", cov_scale=4.2 * renormalise_scale(s, rule))
            np.testing.assert_allclose(p_r.generalization.mean, p_d.generalization.mean, rtol=0, atol=1e-12)
            np.testing.assert_allclose(p_r.q, p_d.q, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(p_r.gripper, p_d.gripper)
        # the plain envelope (no factor) does move the path: the identity is not trivial
        p_0 = plan(model, situation, priors="none")
        assert np.abs(p_0.generalization.mean - p_d.generalization.mean).max() > 1e-3


def test_session_comparison_cli_bad_values(tmp_path, capsys):
    from cuebench.sim.loop import lpd_sessions

    assert lpd_sessions.main(["--development", "0", "--out", str(tmp_path / "out.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error: --development")
    assert not (tmp_path / "out.json").exists()
