"""Monte Carlo error of whole-demonstration lpd (models.bayesian.bayes.log_mean_exp) and the best-model rule."""
import numpy as np
import pytest
from cuebench.models.bayesian.bayes import PARETO_K_MAX, log_mean_exp
from cuebench.models.bayesian.bayes_compare import BEST_MARGIN_SE, best_model
from cuebench.models.common.errors import CuebenchError
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), S=st.integers(2, 400), n=st.integers(1, 5), scale=st.floats(1e-3, 30.0))
def test_lpd_is_log_mean_exp_and_mcse_the_delta_method(seed, S, n, scale):
    lp = np.random.default_rng(seed).normal(-500.0, scale, size=(S, n))
    out = log_mean_exp(lp)
    assert np.allclose(out["lpd"], logsumexp(lp, axis=0) - np.log(S), rtol=0, atol=1e-9)
    w = np.exp(lp - lp.max(axis=0))
    assert np.allclose(out["mcse"], w.std(axis=0, ddof=1) / np.sqrt(S) / w.mean(axis=0))
    assert np.all(out["mcse"] >= 0)
    # shifting a demonstration's log densities by a constant shifts its lpd, not its error
    shifted = log_mean_exp(lp + 7.0)
    assert np.allclose(shifted["lpd"], out["lpd"] + 7.0) and np.allclose(shifted["mcse"], out["mcse"])


def test_mcse_matches_the_spread_of_repeated_estimates():
    # well-behaved draws (sd 0.5 nats): the stated error is the spread of the estimate over repeats
    rng = np.random.default_rng(1)
    est, se = [], []
    for _ in range(300):
        r = log_mean_exp(rng.normal(0.0, 0.5, size=(1000, 1)))
        est.append(r["lpd"][0])
        se.append(r["mcse"][0])
    assert np.std(est) == pytest.approx(np.mean(se), rel=0.15)


def test_pareto_k_flags_means_carried_by_a_few_draws():
    rng = np.random.default_rng(2)
    tame = log_mean_exp(rng.normal(0.0, 0.3, size=(2000, 1)))
    wild = log_mean_exp(rng.normal(0.0, 30.0, size=(2000, 1)))   # whole-path densities: tens of nats apart
    assert tame["pareto_k"][0] < PARETO_K_MAX < wild["pareto_k"][0]
    assert np.isnan(log_mean_exp(rng.normal(size=(10, 2)))["pareto_k"]).all()   # too few draws to say
    assert np.isinf(log_mean_exp(np.zeros((1, 3)))["mcse"]).all()


def test_bad_log_densities_are_refused():
    for bad in (np.zeros(5), np.zeros((0, 2)), np.array([[0.0, np.nan]])):
        with pytest.raises(CuebenchError, match="log densities"):
            log_mean_exp(bad)


def _row(model, lpd, mcse=0.0, k=None, split="lodo"):
    return {"model": model, "split": split, "lpd": lpd, "lpd_mcse": mcse, "pareto_k_max": k}


def test_best_model_only_by_more_than_its_monte_carlo_error():
    plug = [_row("no cues", 100.0), _row("alpha 0.5", 90.0), _row("other split", 500.0, split="test")]
    assert best_model(plug)["best"] == "no cues"          # exact lpds: any lead counts
    lead = 2 * BEST_MARGIN_SE
    clear = best_model([_row("(a)", 100.0 + lead * 5.0, mcse=3.0, k=0.4), _row("(d)", 100.0, mcse=4.0, k=0.5)])
    assert clear["best"] == "(a)" and clear["gap"] == pytest.approx(lead * 5.0) and clear["gap_mcse"] == 5.0
    close = best_model([_row("(a)", 109.0, mcse=3.0, k=0.4), _row("(d)", 100.0, mcse=4.0, k=0.5)])
    assert close["best"] is None and close["top"] == "(a)" and close["runner_up"] == "(d)"
    wild = best_model([_row("(a)", 1000.0, mcse=1.0, k=0.9), _row("no cues", 100.0)])
    assert wild["best"] is None and wild["pareto_k_max"] == 0.9
    with pytest.raises(CuebenchError, match="two converged models"):
        best_model([_row("(a)", 1.0)])


def test_a_fit_that_failed_its_diagnostics_is_never_named():
    failed = {**_row("(a)", 1000.0, mcse=0.1, k=0.2), "rhat_max": 1.02, "ess_bulk_min": 900.0, "divergences": 0}
    few = {**_row("(c)", 900.0, mcse=0.1, k=0.2), "rhat_max": 1.001, "ess_bulk_min": 250.0, "divergences": 0}
    good = {**_row("(d)", 150.0, mcse=1.0, k=0.3), "rhat_max": 1.001, "ess_bulk_min": 900.0, "divergences": 0}
    r = best_model([failed, few, good, _row("no cues", 100.0)])
    assert r["top"] == "(d)" and r["best"] == "(d)" and r["not_converged"] == ["(a)", "(c)"]
    diverged = {**good, "divergences": 1}
    assert best_model([diverged, _row("no cues", 100.0), _row("alpha 0.5", 50.0)])["top"] == "no cues"
