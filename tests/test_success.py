"""The Bayesian analysis of paired success: recovery of known effects, the exact test, convergence flag, bad input."""
import arviz as az
import numpy as np
import pytest
from cuebench.models.errors import CuebenchError
from cuebench.models.success import (
    check_outcomes,
    diagnostics,
    fit_success,
    population_draws,
    sign_test,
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
    out = fit_success(y, ["none", "cue"], pairs=[("cue", "none")], draws=1000, tune=1000, seed=1)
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


def test_population_is_the_integral_over_new_sessions():
    post = az.from_dict(posterior={"beta": np.array([[[-0.3, 0.8], [1.5, -2.0]]]),
                                   "sigma_session": np.array([[0.4, 1.1]]),
                                   "sigma_situation": np.array([[0.7, 0.2]])},
                        dims={"beta": ["condition"]}).posterior
    got = population_draws(post)
    want = np.array([true_population(b, s, j) for b, s, j in
                     zip(post["beta"].values[0], post["sigma_session"].values[0], post["sigma_situation"].values[0])])
    np.testing.assert_allclose(got, want, atol=2e-3)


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
    post.update(beta=rng.normal(0, 1, (4, 500, 2)), z_session=rng.normal(0, 1, (4, 500, 3)),
                z_situation=rng.normal(0, 1, (4, 500, 3, 2)))
    return az.from_dict(posterior=post, sample_stats={"diverging": diverging})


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


@pytest.mark.parametrize("hdi, converged, expected", [
    ((0.01, 0.3), True, "above"), ((-0.3, -0.01), True, "below"), ((-0.1, 0.2), True, "contains 0"),
    ((0.01, 0.3), False, "not converged"), ((0.0, 0.3), True, "contains 0"),
])
def test_hdi_rule_reads_where_the_interval_lies(hdi, converged, expected):
    from cuebench.models.success import hdi_rule
    assert hdi_rule(hdi, converged) == expected


@pytest.mark.parametrize("hdi, converged", [((0.3, 0.1), True), ((np.nan, 0.1), True), ("ab", True),
                                            ((0.1, 0.2), "yes")])
def test_hdi_rule_bad_input(hdi, converged):
    from cuebench.models.success import hdi_rule
    with pytest.raises(CuebenchError):
        hdi_rule(hdi, converged)
