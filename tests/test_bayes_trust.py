"""Model (t), the session's trust in its cues: its factor's limits, recovery of a known trust, bad inputs."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cuebench.models.bayesian.bayes_shape import ShapePrior, ShapeSession
from cuebench.models.bayesian.bayes_trust import (
    TrustPrior,
    calibrate_trust,
    fit_trust,
    posterior_trust,
    session_slope,
    trust_factor,
)
from cuebench.models.common.errors import CuebenchError

B_DRAWS = np.random.default_rng(0).normal(-3.0, 0.4, 500)


def _cue(rng, n_frames=2, n=20):
    """A joint cue per frame: a spotlight bump at a frame's event, near 0 elsewhere."""
    t = np.linspace(0, 1, n)
    centres = np.linspace(0.3, 0.7, n_frames)[:, None]
    return np.clip(np.exp(-0.5 * ((t - centres) / 0.08) ** 2) + rng.uniform(0, 0.02, (n_frames, n)), 0, 1)


def _synthetic(rng, beta, a=0.2, sigma=0.5, n=20):
    c = _cue(rng, n=n)
    return ShapeSession(a + beta * c + rng.normal(0, sigma, c.shape), c)


PRIOR = TrustPrior(0.5, (-3.0, 1.0), (0.5, 0.8))


def test_full_trust_is_model_d_and_no_trust_is_no_cue():
    c = _cue(np.random.default_rng(1))
    d = ShapePrior(B_DRAWS)
    np.testing.assert_allclose(trust_factor(c, 1.0, d), d.factor(c), rtol=1e-12)
    np.testing.assert_array_equal(trust_factor(c, 0.0, d), np.ones_like(c))
    cov = np.broadcast_to(np.eye(3) * 0.01, c.shape + (3, 3))
    np.testing.assert_allclose(cov * trust_factor(c, 1.0, d)[..., None, None], cov * d.factor(c)[..., None, None],
                               rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1))
def test_factor_is_the_predictive_mixture_of_d_and_no_cue(w1, w2, cue):
    """Linear in w between (d)'s factor and 1; with (d) tightening, more trust never widens."""
    d = ShapePrior(B_DRAWS[:50])
    lo, hi = sorted((w1, w2))
    f_lo, f_hi = (trust_factor(np.array([cue]), w, d)[0] for w in (lo, hi))
    assert 0 < f_hi <= f_lo * (1 + 1e-12) <= 1 + 1e-12
    np.testing.assert_allclose(f_lo, lo * d.factor(np.array([cue]))[0] + 1 - lo, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(-6, 4))
def test_responsibility_is_bayes_rule(beta):
    from scipy import stats

    p1 = 0.5 * stats.norm.pdf(beta, -3.0, 0.5)
    p0 = 0.5 * stats.norm.pdf(beta, 1.0, 0.8)
    if p1 + p0 > 1e-300:
        np.testing.assert_allclose(PRIOR.responsibility(beta), p1 / (p1 + p0), rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("beta, reliable", [(-3.0, True), (1.2, False)])
def test_closed_form_finds_whether_the_cues_agree(beta, reliable):
    session = _synthetic(np.random.default_rng(7), beta, n=40)
    exact = posterior_trust(session, PRIOR)
    assert (exact["w_mean"] > 0.9) if reliable else (exact["w_mean"] < 0.1)


def test_nuts_on_the_full_model_agrees_with_the_closed_form():
    """One ambiguous session (the slope between the two components), where the two could differ most."""
    session = _synthetic(np.random.default_rng(7), -0.8, n=40)
    fit = fit_trust(session, PRIOR, seed=1, cores=1)
    exact = posterior_trust(session, PRIOR)
    assert fit.diagnostics["ok"]
    np.testing.assert_allclose(fit.w, PRIOR.responsibility(fit.beta_draws).mean())
    assert abs(fit.w - exact["w_mean"]) < 0.06
    assert abs(fit.beta_draws.mean() - exact["slope_mean"]) < 0.15


def test_session_slope_is_least_squares_on_the_standardized_shape():
    session = _synthetic(np.random.default_rng(5), -2.0, n=30)
    y = session.y.ravel()
    b, se = session_slope(session)
    res = __import__("scipy").stats.linregress(session.c.ravel(), (y - y.mean()) / y.std())
    np.testing.assert_allclose((b, se), (res.slope, res.stderr), rtol=1e-10)


def test_population_recovers_its_two_components():
    rng = np.random.default_rng(3)
    betas = (-3.0, -3.0, -3.0, -3.0, 1.2, 1.2, 1.2, 1.2)
    prior = calibrate_trust([_synthetic(rng, b, n=30) for b in betas], seed=0, cores=1)
    w = np.array(prior.summary["w_session_mean"])
    assert w[:4].min() > 0.8 and w[4:].max() < 0.2
    assert 0.25 < prior.pi < 0.75
    assert prior.mu[0] < -1.5 and prior.mu[1] > 0.0


def test_unconverged_fit_is_refused():
    session = _synthetic(np.random.default_rng(2), -1.0)
    with pytest.raises(CuebenchError, match="did not converge"):
        fit_trust(session, PRIOR, attempts=((20, 20, 0.8),), cores=1)


def test_prior_roundtrip(tmp_path):
    prior = TrustPrior(0.6, (-2.9, 1.1), (0.4, 0.7), {"n_sessions": 12})
    back = TrustPrior.load(prior.save(tmp_path / "trust.json"))
    assert (back.pi, back.mu, back.tau, back.summary) == (0.6, (-2.9, 1.1), (0.4, 0.7), {"n_sessions": 12})


@pytest.mark.parametrize("args", [(0.0, (-3, 1), (1, 1)), (1.0, (-3, 1), (1, 1)), (0.5, (1, -3), (1, 1)),
                                  (0.5, (-3, 1), (0, 1)), (0.5, (-3, np.nan), (1, 1)), (0.5, (-3,), (1, 1)),
                                  (0.5, "ab", (1, 1))])
def test_bad_prior(args):
    with pytest.raises(CuebenchError, match="TrustPrior"):
        TrustPrior(*args)


def test_bad_inputs(tmp_path):
    c = _cue(np.random.default_rng(0))
    d = ShapePrior(B_DRAWS)
    with pytest.raises(CuebenchError, match="ShapeSession"):
        fit_trust({"y": c, "c": c}, PRIOR)
    with pytest.raises(CuebenchError, match="must agree"):
        fit_trust(ShapeSession(c[:, :-1], c), PRIOR)
    with pytest.raises(CuebenchError, match="finite"):
        fit_trust(ShapeSession(np.where(c > 0.5, np.nan, c), c), PRIOR)
    with pytest.raises(CuebenchError):
        fit_trust(ShapeSession(c, c + 1.0), PRIOR)
    with pytest.raises(CuebenchError, match="constant"):
        fit_trust(ShapeSession(np.zeros_like(c), c), PRIOR)
    with pytest.raises(CuebenchError, match="TrustPrior"):
        fit_trust(ShapeSession(c, c), {"pi": 0.5})
    with pytest.raises(CuebenchError, match="TrustPrior"):
        posterior_trust(ShapeSession(c, c), {"pi": 0.5})
    with pytest.raises(CuebenchError, match="hardly varies"):
        posterior_trust(ShapeSession(c, np.full_like(c, 0.3)), PRIOR)
    with pytest.raises(CuebenchError):
        trust_factor(c, 1.5, d)
    with pytest.raises(CuebenchError, match="ShapePrior"):
        trust_factor(c, 0.5, B_DRAWS)
    with pytest.raises(CuebenchError, match="at least 4 sessions"):
        calibrate_trust([ShapeSession(c, c)] * 3)
    (tmp_path / "x.json").write_text('{"kind": "other"}')
    with pytest.raises(CuebenchError, match="not a cuebench trust prior"):
        TrustPrior.load(tmp_path / "x.json")
    with pytest.raises(CuebenchError, match="no such file"):
        TrustPrior.load(tmp_path / "missing.json")
