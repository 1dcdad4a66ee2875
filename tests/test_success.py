"""The Bayesian analysis of paired success: recovery of known effects, the exact test, convergence flag, bad input."""
import numpy as np
import pytest
from cuebench.models.common import compat
from cuebench.models.common.errors import CuebenchError
from cuebench.models.success_analysis.success import (
    check_outcomes,
    diagnostics,
    fit_success,
    BETA_SD,
    build_model,
    level_prior_logp,
    population_draws,
    population_draws_bootstrap,
    sign_test,
    ubar_conditional,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import expit
from scipy.stats import binomtest


def simulate(beta, sigma_s, sigma_j, S, M, seed):
    rng = np.random.default_rng(seed)
    u, v = rng.normal(0, sigma_s, S), rng.normal(0, sigma_j, (S, M))
    eta = np.asarray(beta)[:, None, None] + u[None, :, None] + v[None]
    return (rng.random(eta.shape) < expit(eta)).astype(int)


def true_population(beta, sigma_s, sigma_j, n=400_000):
    z = np.random.default_rng(99).normal(0, 1, n) * np.hypot(sigma_s, sigma_j)
    return np.array([expit(b + z).mean() for b in beta])


def test_recovers_known_effects():
    beta, ss, sj = np.array([-1.0, 1.2]), 0.5, 0.6
    y = simulate(beta, ss, sj, S=12, M=8, seed=3)
    out = fit_success(y, ["none", "cue"], pairs=[("cue", "none")], draws=2000, tune=1000, seed=1)
    assert out["diagnostics"]["converged"], out["diagnostics"]
    truth = true_population(beta, ss, sj)
    for name, p in zip(("none", "cue"), truth):
        lo, hi = out["conditions"][name]["population"]["hdi94"]
        assert lo <= p <= hi, (name, p, lo, hi)
        assert out["conditions"][name]["session_rates"] == y[("none", "cue").index(name)].mean(1).tolist()
    (c,) = out["contrasts"]
    assert c["hdi94"][0] <= truth[1] - truth[0] <= c["hdi94"][1]
    assert c["hdi94"][0] > 0 and c["p_a_better"] > 0.97 and c["agree"]
    assert c["exact_p"] == sign_test(y[1], y[0])["exact_p"]


def test_population_holds_when_session_effects_are_not_normal():
    # Sessions from a skewed mixture (most fail, a few succeed often): the population mean is the
    # mixture's, which the Bayesian bootstrap over sessions covers; the normal extrapolation need not.
    rng = np.random.default_rng(5)
    S, M, beta = 16, 6, np.array([-0.5, 1.0])
    good = rng.random(S) < 0.3
    u = np.where(good, 2.0, -4.0)
    eta = beta[:, None, None] + u[None, :, None] + rng.normal(0, 0.5, (S, M))[None]
    y = (rng.random(eta.shape) < expit(eta)).astype(int)
    big = 400_000
    mix = np.where(np.random.default_rng(6).random(big) < 0.3, 2.0, -4.0) + np.random.default_rng(7).normal(0, 0.5, big)
    truth = [expit(b + mix).mean() for b in beta]
    out = fit_success(y, ["a", "b"], pairs=[("b", "a")], draws=1000, tune=1000, seed=4)
    for name, p in zip(("a", "b"), truth):
        lo, hi = out["conditions"][name]["population"]["hdi94"]
        assert lo <= p <= hi, (name, p, lo, hi)
        assert abs(out["conditions"][name]["population"]["mean"] - y[("a", "b").index(name)].mean()) < 0.05


def test_population_and_conditional_refuse_bad_input():
    post = compat.group(compat.from_dict({"posterior": {"beta": np.zeros((1, 4, 2)), "sigma_situation": np.ones((1, 4))}},
                                         dims={"beta": ["condition"]}), "posterior")
    with pytest.raises(CuebenchError, match="u_session, z_situation"):
        population_draws_bootstrap(post)
    with pytest.raises(CuebenchError, match="gamma \\(draw, condition\\)"):
        ubar_conditional(np.zeros(3), np.ones(3), 5)
    with pytest.raises(CuebenchError, match="gamma \\(draw, condition\\)"):
        ubar_conditional(np.zeros((3, 2)), np.ones(4), 5)
    with pytest.raises(CuebenchError, match="n_sessions"):
        ubar_conditional(np.zeros((3, 2)), np.ones(3), 0)


def test_population_is_the_integral_over_new_sessions():
    post = compat.group(compat.from_dict({"posterior": {"beta": np.array([[[-0.3, 0.8], [1.5, -2.0]]]),
                                                        "sigma_session": np.array([[0.4, 1.1]]),
                                                        "sigma_situation": np.array([[0.7, 0.2]])}},
                                         dims={"beta": ["condition"]}), "posterior")
    got = population_draws(post)
    want = np.array([true_population(b, s, j) for b, s, j in
                     zip(post["beta"].values[0], post["sigma_session"].values[0], post["sigma_situation"].values[0])])
    np.testing.assert_allclose(got, want, atol=2e-3)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 7), st.integers(2, 40), st.floats(0.05, 4.0), st.integers(0, 2 ** 31))
def test_ubar_conditional_is_gaussian_conditioning(C, S, sigma, seed):
    # Joint prior of (ubar, gamma = beta + ubar): conditioned by generic linear algebra, not the closed form.
    gamma = np.random.default_rng(seed).normal(0, 2, (1, C))
    a, b = sigma ** 2 / S, BETA_SD ** 2
    cov_g = b * np.eye(C) + a * np.ones((C, C))
    k = np.linalg.solve(cov_g, a * np.ones(C))
    mean, sd = ubar_conditional(gamma, [sigma], S)
    np.testing.assert_allclose(mean, gamma @ k, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sd, np.sqrt(a - a * np.ones(C) @ k), rtol=1e-9)


def direct_model(y):
    """The model as written in the module docstring (beta_c + sigma_s z_s + sigma_j z_sj), sampled directly."""
    import pymc as pm

    C, S, M = y.shape
    c, s, j = (a.ravel() for a in np.indices(y.shape))
    with pm.Model(coords={"condition": np.arange(C)}) as model:
        beta = pm.Normal("beta", 0.0, BETA_SD, dims="condition")
        sigma_s, sigma_j = pm.HalfNormal("sigma_session", 1.5), pm.HalfNormal("sigma_situation", 1.5)
        z_s, z_j = pm.Normal("z_session", 0, 1, shape=S), pm.Normal("z_situation", 0, 1, shape=(S, M))
        pm.Bernoulli("y", logit_p=beta[c] + sigma_s * z_s[s] + sigma_j * z_j[s, j], observed=y.ravel())
    return model


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 8), st.floats(0.0, 5.0), st.integers(0, 2 ** 31))
def test_level_prior_is_scipys_multivariate_normal(C, a, seed):
    import pytensor.tensor as pt
    from scipy.stats import multivariate_normal

    g = np.random.default_rng(seed).normal(0, 3, C)
    cov = BETA_SD ** 2 * np.eye(C) + a * np.ones((C, C))
    got = float(level_prior_logp(pt.as_tensor_variable(g), pt.as_tensor_variable(np.float64(a))).eval())
    assert np.isclose(got, multivariate_normal(np.zeros(C), cov).logpdf(g), rtol=1e-10, atol=1e-10)


def test_same_outcomes_and_seed_give_the_same_numbers_and_another_seed_other_draws():
    y = simulate(np.array([0.0, 1.0]), 0.5, 0.5, S=4, M=3, seed=1)
    runs = [fit_success(y, ["a", "b"], draws=200, tune=200, seed=s) for s in (1, 1, 2)]
    assert runs[0] == runs[1]
    assert runs[0]["conditions"]["a"]["population"] != runs[2]["conditions"]["a"]["population"]


def test_draws_do_not_depend_on_the_cores():
    """The report runs each fit on one core (CUEBENCH_CORES=1), a user on all: the same numbers."""
    y = simulate(np.array([0.0, 1.0]), 0.5, 0.5, S=4, M=3, seed=5)
    runs = [fit_success(y, ["a", "b"], pairs=[("b", "a")], draws=200, tune=200, seed=3, cores=c) for c in (1, 2)]
    assert runs[0]["conditions"] == runs[1]["conditions"] and runs[0]["contrasts"] == runs[1]["contrasts"]


def test_model_log_density_is_the_bernoulli_models():
    # The sampled model's log density (broadcast predictor, y*eta - softplus(eta)) against the same
    # model written with pm.Bernoulli over gathered indices, at random points of every free variable.
    import pymc as pm
    import pytensor.tensor as pt

    y = simulate(np.array([-0.5, 0.7, 2.0]), 0.8, 3.0, S=4, M=3, seed=5)
    C, S, M = y.shape
    c, s, j = (a.ravel() for a in np.indices(y.shape))
    with pm.Model(coords={"condition": np.arange(C), "session": np.arange(S)}) as ref:
        sigma_s, sigma_j = pm.HalfNormal("sigma_session", 1.5), pm.HalfNormal("sigma_situation", 1.5)
        cov = BETA_SD ** 2 * pt.eye(C) + sigma_s ** 2 / S * pt.ones((C, C))
        gamma = pm.MvNormal("gamma", mu=pt.zeros(C), cov=cov, dims="condition")
        w_s = pm.ZeroSumNormal("w_session", sigma=1.0, dims="session")
        z_j = pm.Normal("z_situation", 0.0, 1.0, shape=(S, M))
        pm.Bernoulli("y", logit_p=gamma[c] + sigma_s * w_s[s] + sigma_j * z_j[s, j], observed=y.ravel())
    ours = build_model(y)
    f_ours, f_ref = ours.compile_logp(), ref.compile_logp()
    rng = np.random.default_rng(0)
    for _ in range(5):
        point = {k: rng.normal(0, 2, np.shape(v)) for k, v in ours.initial_point().items()}
        assert np.isclose(f_ours(point), f_ref(point), rtol=1e-12, atol=1e-9)


def test_identified_coordinates_give_the_direct_models_posterior():
    import pymc as pm

    y = simulate(np.array([-0.5, 0.7]), 0.8, 0.5, S=8, M=5, seed=11)
    ours = fit_success(y, ["a", "b"], pairs=[("b", "a")], draws=500, tune=500, seed=2)
    with direct_model(y):
        idata = pm.sample(500, tune=500, chains=4, cores=1, random_seed=3, target_accept=0.95,
                          progressbar=False, compute_convergence_checks=False, nuts_sampler="nutpie")
    post = compat.group(idata, "posterior")
    post["u_session"] = post["sigma_session"] * post["z_session"].rename(z_session_dim_0="session")
    pop = population_draws_bootstrap(post, seed=2)
    for i, n in enumerate(("a", "b")):   # posterior means agree within a few Monte Carlo errors
        assert abs(ours["conditions"][n]["population"]["mean"] - pop[:, i].mean()) < 0.02, n
    assert abs(ours["contrasts"][0]["mean"] - (pop[:, 1] - pop[:, 0]).mean()) < 0.02


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 12), st.integers(1, 6), st.integers(0, 2 ** 31))
def test_sign_test_is_scipy_binomtest(S, M, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, 2, (S, M)), rng.integers(0, 2, (S, M))
    got = sign_test(a, b)
    k = sum(int(a[s].sum() > b[s].sum()) for s in range(S))
    m = sum(int(a[s].sum() < b[s].sum()) for s in range(S))
    assert (got["sessions_a_better"], got["sessions_b_better"]) == (k, m)
    assert got["exact_p"] == (binomtest(k, k + m).pvalue if k + m else 1.0)
    assert sign_test(b, a)["exact_p"] == got["exact_p"]


def fake_idata(shift, diverging):
    rng = np.random.default_rng(0)
    post = {name: rng.normal(0, 1, (4, 500)) + shift * np.arange(4)[:, None]
            for name in ("sigma_session", "sigma_situation")}
    post.update(gamma=rng.normal(0, 1, (4, 500, 2)), w_session=rng.normal(0, 1, (4, 500, 3)),
                z_situation=rng.normal(0, 1, (4, 500, 3, 2)))
    return compat.from_dict({"posterior": post, "sample_stats": {"diverging": diverging}})


def test_non_converged_fit_is_flagged():
    ok = diagnostics(fake_idata(0.0, np.zeros((4, 500), bool)))
    assert ok["converged"] and ok["divergences"] == 0 and ok["r_hat_max"] <= 1.01 and ok["ess_bulk_min"] >= 400
    apart = diagnostics(fake_idata(1.0, np.zeros((4, 500), bool)))     # chains disagree
    assert not apart["converged"] and apart["r_hat_max"] > 1.01
    div = np.zeros((4, 500), bool)
    div[1, 7] = True
    d = diagnostics(fake_idata(0.0, div))
    assert not d["converged"] and d["divergences"] == 1


@pytest.mark.parametrize("y,msg", [
    (np.zeros((2, 3)), "shape"),
    (np.zeros((1, 3, 2)), ">= 2 conditions"),
    (np.zeros((2, 1, 2)), ">= 2 sessions"),
    (np.full((2, 2, 2), 2), "0 \\(failure\\) or 1"),
    (np.full((2, 2, 2), np.nan), "0 \\(failure\\) or 1"),
    ([["a"]], "numeric"),
])
def test_bad_outcomes(y, msg):
    with pytest.raises(CuebenchError, match=msg):
        check_outcomes(y)


def test_bad_arguments_fail_before_sampling():
    y = np.zeros((2, 2, 2))
    with pytest.raises(CuebenchError, match="distinct names"):
        fit_success(y, ["a", "a"])
    with pytest.raises(CuebenchError, match="contrast"):
        fit_success(y, ["a", "b"], pairs=[("a", "c")])
    with pytest.raises(CuebenchError, match="sampler"):
        fit_success(y, ["a", "b"], sampler="metropolis")
    with pytest.raises(CuebenchError, match="draws"):
        fit_success(y, ["a", "b"], draws=0)
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(CuebenchError, match="cores"):
            fit_success(y, ["a", "b"], cores=bad)


@pytest.mark.parametrize("hdi, converged, expected", [
    ((0.01, 0.3), True, "above"), ((-0.3, -0.01), True, "below"), ((-0.1, 0.2), True, "contains 0"),
    ((0.01, 0.3), False, "not converged"), ((0.0, 0.3), True, "contains 0"),
])
def test_hdi_rule_reads_where_the_interval_lies(hdi, converged, expected):
    from cuebench.models.success_analysis.success import hdi_rule
    assert hdi_rule(hdi, converged) == expected


@pytest.mark.parametrize("hdi, converged", [((0.3, 0.1), True), ((np.nan, 0.1), True), ("ab", True),
                                            ((0.1, 0.2), "yes")])
def test_hdi_rule_bad_input(hdi, converged):
    from cuebench.models.success_analysis.success import hdi_rule
    with pytest.raises(CuebenchError):
        hdi_rule(hdi, converged)
