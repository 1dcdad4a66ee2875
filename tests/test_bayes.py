"""Bayesian cue models: envelope model (a), NIW MAP-EM (b), calibration (c), comparison."""
import json
import warnings

import arviz as az
import numpy as np
import pytest
from cuebench.models.bayesian import bayes as B
from cuebench.models.common import compat
from cuebench.models.bayesian.bayes_compare import (
    MODELS,
    compare_models,
    comparison_table,
    gmr_envelope,
)
from cuebench.models.bayesian.bayes_niw import CueNIWGMM, niw_envelope, niw_mode, weighted_stats
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import apply_alpha
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize
from scipy.special import logsumexp
from scipy.stats import invwishart, multivariate_normal
from sklearn.mixture import GaussianMixture

FAST = dict(draws=300, tune=300, chains=2, cores=1, seed=1)


def _session(seed=0, n=4, T=50, b=-1.0, **kw):
    return B.simulate_session(np.random.default_rng(seed), n_demos=n, n_steps=T, b=b, **kw)


def _prep(sim):
    return B.prepare(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"])


def _scipy_logpdf(x, mean, cov, s2):
    """Independent sum of log N(x_djt; mean_jt, s2_djt cov_jt) with scipy."""
    n, J, T, _ = x.shape
    s2 = np.broadcast_to(s2, (n, J, T))
    return sum(multivariate_normal.logpdf(x[d, j, t], mean[j, t], s2[d, j, t] * cov[j, t])
               for d in range(n) for j in range(J) for t in range(T))


# --- whitening ---------------------------------------------------------------
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.05, 5.0))
def test_whitened_logpdf_equals_scipy(seed, scale):
    rng = np.random.default_rng(seed)
    n, J, T, D = 2, 2, 4, 3
    A = rng.standard_normal((J, T, D, D))
    cov = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(D)
    mean = rng.standard_normal((J, T, D))
    x = mean + rng.standard_normal((n, J, T, D))
    cue = rng.uniform(size=(n, J, T))
    data = B.prepare(x, mean, cov, cue)
    s2 = scale * (1 + cue)
    assert np.isclose(B.envelope_logpdf(data, s2).sum(), _scipy_logpdf(x, mean, cov, s2), rtol=1e-10)


def _obs_logp(model, point):
    f = model.compile_logp(vars=model.observed_RVs, jacobian=False, sum=True)
    return float(f(point))


def test_model_likelihood_equals_independent_computation():
    sim = _session(seed=2, n=3, T=20)
    data = _prep(sim)
    spec = B.EnvelopeSpec(smooth="hsgp", n_basis=6)
    model = B.build_model(data, spec)
    rng = np.random.default_rng(0)
    point = {"a": np.array([0.2, -0.3]), "b": np.array(-0.7), "eta_log__": np.array(np.log(0.4)),
             "beta_raw": rng.standard_normal((2, 6))}
    # log s from an independent formula: a_j + b c + HSGP term with the ExpQuad spectrum.
    phi, omega = B.hsgp_basis(data.tau, 6)
    sqrt_psd = 0.4 * np.sqrt(np.sqrt(2 * np.pi) * 0.2) * np.exp(-0.25 * 0.2 ** 2 * omega ** 2)
    f = (point["beta_raw"] * sqrt_psd) @ phi.T
    log_s = point["a"][None, :, None] - 0.7 * data.cue + f[None]
    ours = _obs_logp(model, point) + data.shape[0] * data.log_jac.sum()
    assert np.isclose(ours, _scipy_logpdf(sim["x"], sim["mean"], sim["cov"], np.exp(2 * log_s)), rtol=1e-9)


def test_random_walk_likelihood_equals_independent_computation():
    sim = _session(seed=4, n=3, T=20)
    data = _prep(sim)
    model = B.build_model(data, B.EnvelopeSpec(smooth="rw", n_basis=5))
    rng = np.random.default_rng(1)
    steps = rng.standard_normal((2, 5))
    point = {"a": np.array([0.1, 0.0]), "b": np.array(-0.5), "sigma_rw_log__": np.array(np.log(0.3)),
             "steps": steps}
    walk = np.cumsum(0.3 * steps, axis=1)
    walk -= walk.mean(1, keepdims=True)
    knots = np.linspace(0, 1, 5)
    f = np.stack([np.interp(data.tau, knots, w) for w in walk])            # (frame, time)
    log_s = point["a"][None, :, None] - 0.5 * data.cue + f[None]
    ours = _obs_logp(model, point) + data.shape[0] * data.log_jac.sum()
    assert np.isclose(ours, _scipy_logpdf(sim["x"], sim["mean"], sim["cov"], np.exp(2 * log_s)), rtol=1e-9)


def test_alpha_rule_is_nested_case():
    sim = _session(seed=3, n=3, T=15)
    data = _prep(sim)
    jac = data.shape[0] * data.log_jac.sum()
    expected = _scipy_logpdf(sim["x"], sim["mean"], sim["cov"], 1 - 0.5 * sim["cue"])
    fixed = B.build_model(data, B.EnvelopeSpec(link="alpha", intercept=False, smooth=None, alpha=0.5))
    free = B.build_model(data, B.ALPHA_ESTIMATED)
    a = 0.5
    assert np.isclose(_obs_logp(fixed, {}) + jac, expected, rtol=1e-10)
    assert np.isclose(_obs_logp(free, {"alpha_logodds__": np.array(np.log(a / (1 - a)))}) + jac, expected,
                      rtol=1e-10)
    # With one shared cue time course the nested model is Eq. 3 itself (cuebench.models.cues.fusion).
    cue_same = np.broadcast_to(sim["cue"][:1], sim["cue"].shape)
    d2 = B.prepare(sim["x"], sim["mean"], sim["cov"], cue_same, sim["time"])
    cov3 = apply_alpha(sim["cov"], cue_same[0].T, 0.5)
    eq3 = sum(multivariate_normal.logpdf(sim["x"][d, j, t], sim["mean"][j, t], cov3[j, t])
              for d in range(3) for j in range(2) for t in range(15))
    m2 = B.build_model(d2, B.EnvelopeSpec(link="alpha", intercept=False, smooth=None, alpha=0.5))
    assert np.isclose(_obs_logp(m2, {}) + jac, eq3, rtol=1e-10)


# --- posterior recovers the truth -------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    sim = _session(seed=5, n=4, T=60, b=-1.0, a=[0.3, -0.2])
    data = _prep(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = B.fit_envelope(data, B.EnvelopeSpec(n_basis=8), predictive=40, **FAST)
    return sim, fit


def test_credible_interval_covers_true_cue_effect(fitted):
    _, fit = fitted
    b = fit.draws("b")
    lo, hi = np.quantile(b, [0.025, 0.975])
    assert lo < -1.0 < hi
    assert hi < 0            # the data identify the direction of the effect
    a = fit.draws("a")
    for j, truth in enumerate([0.3, -0.2]):
        lo, hi = np.quantile(a[:, j], [0.005, 0.995])
        assert lo < truth < hi


def test_fit_outputs_for_reproduction(fitted, tmp_path):
    sim, fit = fitted
    s2 = fit.covariance_scale()
    assert s2.shape == (2, 60) and np.all(s2 > 0)
    # Posterior-mean factor equals the mean over draws of exp(2 log s) at the mean cue.
    ls = fit.log_scale_draws(sim["cue"].mean(0))
    assert np.allclose(s2, np.exp(2 * ls).mean(0))
    assert np.all(fit.covariance_scale(statistic="median") > 0)
    cue_only = fit.covariance_scale(part="cue")
    assert np.allclose(cue_only, np.exp(2 * fit.draws("b")[:, None, None] * sim["cue"].mean(0)).mean(0))
    diag = fit.diagnostics()
    assert set(diag) >= {"rhat_max", "ess_bulk_min", "ess_tail_min", "divergences", "ok"}
    assert diag["n_draws"] == 600 and np.isfinite(diag["rhat_max"])
    checks = B.predictive_checks(fit)
    for key in ("p_mean_log_q_prior", "p_mean_log_q_posterior", "p_cue_corr_posterior"):
        assert len(checks[key]) == 2 and all(0 <= p <= 1 for p in checks[key])
    assert checks["cue_corr_obs"][0] < 0      # wider where the cue is low: the simulated effect
    # Whole-demonstration log-likelihood group, consistent with an independent sum.
    ll = fit.idata.log_likelihood["z"].values.reshape(-1, 4)
    d0 = fit.data.subset([0])
    ls0 = B._log_scale(fit.idata.posterior, fit.spec, fit.data.tau, fit.data.cue[0])
    k = 17
    ref = _scipy_logpdf(d0.x, d0.mean, d0.cov, np.exp(2 * ls0[k])[None])
    assert np.isclose(ll[k, 0], ref, rtol=1e-9)
    path = fit.save(tmp_path / "fit.nc")
    back = az.from_netcdf(path)
    assert {"posterior", "prior_predictive", "posterior_predictive", "log_likelihood"} <= set(compat.groups(back))
    assert np.allclose(back.posterior["b"].values, fit.idata.posterior["b"].values)


def test_predictive_log_density_is_log_mean_of_whole_demo_density(fitted):
    sim, fit = fitted
    test = B.prepare(sim["x"][:2], sim["mean"], sim["cov"], sim["cue"][:2], sim["time"])
    lpd = B.predictive_log_density(fit, test)
    ls = fit.log_scale_draws()
    per_draw = np.array([[_scipy_logpdf(sim["x"][[d]], sim["mean"], sim["cov"], np.exp(2 * ls[s])[None])
                          for d in range(2)] for s in range(0, 600, 60)])
    sub = np.array([B.envelope_logpdf(test, np.exp(2 * ls[s])[None]).sum(axis=(1, 2))
                    for s in range(0, 600, 60)])
    assert np.allclose(sub, per_draw, rtol=1e-9)
    full = np.array([B.envelope_logpdf(test, np.exp(2 * ls[s])[None]).sum(axis=(1, 2)) for s in range(600)])
    assert np.allclose(lpd, logsumexp(full, axis=0) - np.log(600))


def test_calibration_across_sessions_recovers_shared_effect(tmp_path):
    sessions = [_prep(_session(seed=s, n=3, T=40, b=-1.0)) for s in (11, 12, 13)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = B.calibrate(sessions, B.EnvelopeSpec(n_basis=6), **FAST)
    per = cal.idata.posterior["b_session"].values.reshape(-1, 3)
    lo, hi = np.quantile(per, [0.01, 0.99], axis=0)
    assert np.all(lo < -1.0) and np.all(-1.0 < hi)
    assert cal.prior.b_mu < 0 and cal.prior.n_sessions == 3
    mu = cal.idata.posterior["mu_b"].values.reshape(-1)
    assert cal.prior.b_sd >= 0.9 * mu.std()     # predictive for a new session is wider than mu_b
    paths = cal.save(tmp_path / "cal.nc", tmp_path / "prior.json")
    back = B.CuePrior.load(paths["prior"])
    assert back == B.CuePrior.from_dict(json.loads(paths["prior"].read_text()))
    assert np.isclose(back.b_mu, cal.prior.b_mu) and back.source == "calibrated"
    assert "posterior" in compat.groups(az.from_netcdf(paths["idata"]))


# --- (b) NIW MAP-EM ------------------------------------------------------------
def _blobs(seed=0, n=150):
    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.normal([0, 0, 0], [1, .4, .3], (n, 3)), rng.normal([4, 1, -1], [.6, .8, .5], (n, 3))])
    gm = GaussianMixture(2, random_state=0).fit(X)
    init = {"weights": gm.weights_, "means": gm.means_ + 0.2, "covariances": gm.covariances_ * 1.3}
    return X, init


def _sk(init, max_iter, tol=1e-3):
    return GaussianMixture(2, weights_init=init["weights"], means_init=init["means"],
                           precisions_init=np.linalg.inv(init["covariances"]), max_iter=max_iter, tol=tol,
                           reg_covar=1e-6)


def test_niw_vanishing_prior_is_plain_em():
    X, init = _blobs()
    cue = np.random.default_rng(1).uniform(size=len(X))
    one = CueNIWGMM(2, prior_weight=0.0, init=init, max_iter=1).fit(X, cue)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sk1 = _sk(init, 1).fit(X)
    assert np.allclose(one.means_, sk1.means_, atol=1e-12)
    assert np.allclose(one.covariances_, sk1.covariances_, atol=1e-12)
    assert np.allclose(one.weights_, sk1.weights_, atol=1e-12)
    full = CueNIWGMM(2, prior_weight=0.0, init=init, max_iter=1000, tol=1e-13).fit(X, cue)
    skf = _sk(init, 1000, tol=1e-12).fit(X)
    assert np.allclose(full.means_, skf.means_, atol=1e-5)
    assert np.allclose(full.covariances_, skf.covariances_, atol=1e-5)


def test_niw_m_step_is_posterior_mode():
    rng = np.random.default_rng(4)
    X = rng.normal(size=(40, 2)) @ np.array([[1.0, 0.3], [0.0, 0.5]]) + [1.0, -2.0]
    r = rng.uniform(0.2, 1.0, size=40)
    m0, kappa0, lam = np.array([0.5, -1.0]), 2.0, 10.0
    psi0 = lam * np.array([[0.6, 0.1], [0.1, 0.3]])
    nu0 = lam - 2 - 2
    nk, xbar, S = weighted_stats(X, r[:, None])
    mu, sig = niw_mode(nk, xbar, S, m0[None], kappa0, psi0[None], nu0)

    def unpack(p):
        L = np.array([[np.exp(p[2]), 0.0], [p[3], np.exp(p[4])]])
        return p[:2], L @ L.T

    def neg(p):
        m, C = unpack(p)
        return -(np.dot(r, multivariate_normal.logpdf(X, m, C)) + invwishart.logpdf(C, df=nu0, scale=psi0)
                 + multivariate_normal.logpdf(m, m0, C / kappa0))

    res = optimize.minimize(neg, np.array([0, 0, 0, 0, 0.0]), method="BFGS", options={"gtol": 1e-9})
    m_num, C_num = unpack(res.x)
    assert np.allclose(mu[0], m_num, atol=1e-4)
    assert np.allclose(sig[0], C_num, atol=1e-4)


def test_niw_cue_shrinks_cued_component_and_posterior_increases():
    X, init = _blobs(2)
    cue = (X[:, 0] > 2).astype(float)                 # second blob fully cued
    plain = CueNIWGMM(2, prior_weight=0.0, init=init).fit(X, cue)
    strong = CueNIWGMM(2, shrink=0.5, prior_weight=1e7, init=init).fit(X, cue)
    k = int(np.argmax(strong.cue_mass_))
    assert strong.cue_mass_[k] > 0.95 and strong.cue_mass_[1 - k] < 0.05
    # Huge prior weight: the spatial block is Eq. 3 on the initial covariance, time untouched.
    c0 = init["covariances"][k]
    assert np.allclose(strong.covariances_[k][1:, 1:], c0[1:, 1:] * (1 - 0.5 * strong.cue_mass_[k]), rtol=1e-4)
    assert np.isclose(strong.covariances_[k][0, 0], c0[0, 0], rtol=1e-4)
    mid = CueNIWGMM(2, shrink=0.5, init=init).fit(X, cue)
    assert np.linalg.det(mid.covariances_[k][1:, 1:]) < np.linalg.det(plain.covariances_[k][1:, 1:])
    assert np.all(np.diff(mid.log_posterior_) >= -1e-8 * abs(mid.log_posterior_[-1]))


def test_niw_envelope_shapes_and_gmr():
    sim = _session(seed=7, n=3, T=40)
    mean, cov, models = niw_envelope(sim["x"], sim["time"], sim["cue"], n_components=3)
    assert mean.shape == (2, 40, 3) and cov.shape == (2, 40, 3, 3)
    np.linalg.cholesky(cov)
    m2, c2 = models[1].to_gmm().regress(sim["time"][:, None], [0], [1, 2, 3])
    assert np.allclose(m2, mean[1]) and np.allclose(c2, cov[1])


# --- comparison -----------------------------------------------------------------
def test_comparison_plugin_rows_equal_independent_lodo():
    sim = _session(seed=8, n=3, T=30)
    rows = compare_models(sim["x"], sim["time"], sim["cue"], models=("no cues", "alpha 0.5", "(b) NIW"),
                          k_range=range(2, 4))
    by = {r["model"]: r for r in rows}
    assert set(by) == {"no cues", "alpha 0.5", "(b) NIW"}
    ref_none, ref_alpha = [], []
    for d in range(3):
        tr = [i for i in range(3) if i != d]
        mean, cov, _ = gmr_envelope(sim["x"][tr], sim["time"], range(2, 4))
        cbar = sim["cue"][tr].mean(0)
        ref_none.append(_scipy_logpdf(sim["x"][[d]], mean, cov, 1.0))
        ref_alpha.append(_scipy_logpdf(sim["x"][[d]], mean, cov, (1 - 0.5 * cbar)[None]))
    assert np.allclose(by["no cues"]["lpd_per_demo"], ref_none, rtol=1e-9)
    assert np.allclose(by["alpha 0.5"]["lpd_per_demo"], ref_alpha, rtol=1e-9)
    for r in rows:
        assert 0 <= r["coverage_1sd"] <= r["coverage_2sd"] <= 1 and r["sharpness"] > 0
    # Shrinking covariances can only sharpen the envelope.
    assert by["alpha 0.5"]["sharpness"] <= by["no cues"]["sharpness"]
    assert list(comparison_table(rows)["model"]) == ["no cues", "alpha 0.5", "(b) NIW"]


def test_comparison_shape_row_is_the_predictive_mixture():
    from cuebench.models.bayesian.bayes_shape import ShapePrior
    from scipy.special import logsumexp

    sim = _session(seed=8, n=3, T=30)
    b = np.array([-1.5, -0.5, -0.5, 0.2])
    rows = compare_models(sim["x"], sim["time"], sim["cue"], models=("no cues", "(d) shape"),
                          k_range=range(2, 4), shape_prior=ShapePrior(b))
    by = {r["model"]: r for r in rows}
    ref = []
    for d in range(3):
        tr = [i for i in range(3) if i != d]
        mean, cov, _ = gmr_envelope(sim["x"][tr], sim["time"], range(2, 4))
        cbar = sim["cue"][tr].mean(0)
        lps = [_scipy_logpdf(sim["x"][[d]], mean, cov, np.exp(2 * bb * cbar)[None]) for bb in b]
        ref.append(logsumexp(lps) - np.log(len(b)))
    assert np.allclose(by["(d) shape"]["lpd_per_demo"], ref, rtol=1e-9)
    # b <= 0 on average: the factor E[exp(2 b c)] is < 1 where the cue is on, so sharper
    assert by["(d) shape"]["sharpness"] < by["no cues"]["sharpness"]
    with pytest.raises(CuebenchError, match="ShapePrior"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("(d) shape",))
    with pytest.raises(CuebenchError, match="shape_draws"):
        compare_models(sim["x"], sim["time"], sim["cue"], models=("(d) shape",), shape_prior=ShapePrior(b),
                       shape_draws=0)


# --- bad inputs ------------------------------------------------------------------
def test_bad_inputs_raise_clear_errors():
    sim = _session(seed=9, n=3, T=10)
    x, mean, cov, cue, t = sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"]
    with pytest.raises(CuebenchError, match=r"\[0, 1\]"):
        B.prepare(x, mean, cov, cue * 2, t)
    with pytest.raises(CuebenchError, match="cue: expected"):
        B.prepare(x, mean, cov, cue[:, :, :-1], t)
    with pytest.raises(CuebenchError, match="mean: expected"):
        B.prepare(x, mean[:, :-1], cov, cue, t)
    with pytest.raises(CuebenchError, match="time: 9 time stamps"):
        B.prepare(x, mean, cov, cue, t[:-1])
    with pytest.raises(CuebenchError, match="too few demonstrations"):
        B.prepare(x[:1], mean, cov, cue[:1], t)
    with pytest.raises(CuebenchError, match="NaN"):
        B.prepare(np.where(x > 0, np.nan, x), mean, cov, cue, t)
    with pytest.raises(CuebenchError, match="positive definite"):
        B.prepare(x, mean, -cov, cue, t)
    with pytest.raises(CuebenchError, match="strictly increasing"):
        B.prepare(x, mean, cov, cue, t[::-1])
    with pytest.raises(CuebenchError, match="link"):
        B.EnvelopeSpec(link="probit")
    with pytest.raises(CuebenchError, match="alpha"):
        B.EnvelopeSpec(link="alpha", alpha=1.0)
    with pytest.raises(CuebenchError, match="b_sd"):
        B.CuePrior(0.0, 0.0)
    with pytest.raises(CuebenchError, match="at least 2 sessions"):
        B.calibrate([_prep(sim)])
    with pytest.raises(CuebenchError, match="EnvelopeData"):
        B.fit_envelope(x)
    with pytest.raises(CuebenchError, match="too few demonstrations for leave-one-out"):
        compare_models(x[:2], t, cue[:2])
    with pytest.raises(CuebenchError, match="calibrated"):
        compare_models(x, t, cue, models=MODELS)
    X, init = _blobs()
    with pytest.raises(CuebenchError, match="cue: 10 values"):
        CueNIWGMM(2).fit(X, np.zeros(10))
    with pytest.raises(CuebenchError, match=r"\[0, 1\]"):
        CueNIWGMM(2).fit(X, np.full(len(X), 1.5))
    with pytest.raises(CuebenchError, match="shrink"):
        CueNIWGMM(2, shrink=1.0).fit(X, np.zeros(len(X)))
    with pytest.raises(CuebenchError, match="unreadable|no such file"):
        B.CuePrior.load("/nonexistent/prior.json")


def test_session_envelope_gives_reproduction_covariances():
    from cuebench.models.bayesian.bayes_compare import session_envelope

    sim = _session(seed=21, n=3, T=25)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s2, cov2, fit = session_envelope(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"],
                                         model="alpha estimated", part="cue", predictive=0,
                                         draws=200, tune=200, chains=1, seed=3)
    alpha = fit.draws("alpha")
    assert s2.shape == (2, 25)
    assert np.allclose(s2, (1 - alpha[:, None, None] * sim["cue"].mean(0)).mean(0))
    assert np.allclose(cov2, sim["cov"] * s2[..., None, None])
    with pytest.raises(CuebenchError, match="calibrated"):
        session_envelope(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"], model="(a) calibrated")
    with pytest.raises(CuebenchError, match="model"):
        session_envelope(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"], model="(b) NIW")


def test_session_arrays_from_demo_set():
    import xarray as xr
    from cuebench.models.bayesian.bayes_compare import session_arrays
    from cuebench.models.mixtures.frames import Frame

    rng = np.random.default_rng(0)
    n, T = 2, 6
    hand = rng.normal(size=(n, T, 3))
    pg = rng.uniform(size=(n, T, 2))
    ps = rng.uniform(size=(n, T))
    ds = xr.Dataset({"hand": (("demo", "time", "space"), hand), "p_gaze": (("demo", "time", "object"), pg),
                     "p_speech": (("demo", "time"), ps),
                     "position_cube": (("demo", "space"), rng.normal(size=(n, 3))), "yaw_cube": ("demo", [0.3, -1.0]),
                     "position_cylinder": (("demo", "space"), rng.normal(size=(n, 3))),
                     "yaw_cylinder": ("demo", [0.0, 2.0])},
                    coords={"time": np.linspace(0, 1, T), "object": ["cube", "cylinder"]})
    out = session_arrays(ds, objects=("cylinder", "cube"))
    assert out["x"].shape == (n, 2, T, 3) and out["cue"].shape == (n, 2, T)
    f = Frame.from_pose(ds["position_cylinder"].values[1], 2.0)
    assert np.allclose(out["x"][1, 0], f.to_local(hand[1]))
    assert np.allclose(out["cue"][:, 0], pg[..., 1] * ps) and np.allclose(out["cue"][:, 1], pg[..., 0] * ps)
    with pytest.raises(CuebenchError, match="not in the set"):
        session_arrays(ds, objects=("sphere",))
    assert set(out["traces"]) == {"gaze", "speech"} and np.array_equal(out["traces"]["gaze"], pg[..., ::-1])
    with pytest.raises(CuebenchError, match="none per object"):
        session_arrays(ds.drop_vars("p_gaze"))
