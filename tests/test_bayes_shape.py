"""Model (d): cue-tightness calibration from envelope shapes across sessions."""
import numpy as np
import pytest
from cuebench.models.bayesian.bayes_shape import (
    ShapePrior,
    ShapeSession,
    calibrate_shape,
    envelope_shape,
)
from cuebench.models.common.errors import CuebenchError


def synthetic_sessions(b_true, n_sessions=4, seed=0, T=200, stride=10):
    """Sessions whose envelope sd follows exp(a + b c) times noise, with per-session cue timing."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)
    out = []
    for _ in range(n_sessions):
        c = np.stack([np.exp(-0.5 * ((t - rng.uniform(0.2, 0.4)) / 0.05) ** 2),
                      np.exp(-0.5 * ((t - rng.uniform(0.6, 0.8)) / 0.05) ** 2)])
        logsd = np.log(0.02) + b_true * c + 0.1 * rng.standard_normal(c.shape)
        cov = np.exp(2 * logsd)[..., None, None] * np.eye(3)
        out.append(ShapeSession.from_envelope(cov, c, stride=stride))
    return out


def test_envelope_shape_is_log_sd_relative_to_median():
    cov = np.stack([np.diag([4.0, 4.0, 4.0]), np.diag([1.0, 1.0, 1.0]), np.diag([9.0, 9.0, 9.0])])[None]
    y = envelope_shape(cov, stride=1)
    np.testing.assert_allclose(y, [[0.0, np.log(0.5), np.log(1.5)]], atol=1e-12)


def test_factor_is_lognormal_expectation():
    rng = np.random.default_rng(1)
    m, s = -1.5, 0.3
    prior = ShapePrior(rng.normal(m, s, 200_000))
    c = np.array([[0.0, 0.5, 1.0]])
    np.testing.assert_allclose(prior.factor(c), np.exp(2 * m * c + 2 * s ** 2 * c ** 2), rtol=0.01)


def test_recovers_true_cue_effect(tmp_path):
    b_true = -1.5
    # the calibration's own draws and tuning: the convergence checks below hold for what production
    # runs (with 500 of each, PyMC 6's NUTS leaves one divergence on this seed, PyMC 5's none)
    prior, idata, diag = calibrate_shape(synthetic_sessions(b_true), seed=2)
    mu_b = idata.posterior["mu_b"].values.ravel()
    lo, hi = np.quantile(mu_b, [0.025, 0.975])
    assert lo < b_true < hi
    assert diag["divergences"] == 0 and diag["rhat_max"] <= 1.01
    p = prior.save(tmp_path / "shape.json")
    again = ShapePrior.load(p)
    np.testing.assert_array_equal(again.b_draws, prior.b_draws)
    assert again.factor(np.ones((2, 3))).max() < 0.2  # a full cue shrinks the variance strongly


def test_bad_inputs(tmp_path):
    with pytest.raises(CuebenchError, match="at least 1 session"):
        calibrate_shape([])
    flat = ShapeSession(np.zeros((2, 20)), np.full((2, 20), 0.3))
    with pytest.raises(CuebenchError, match="hardly varies"):
        calibrate_shape([flat, flat])
    with pytest.raises(CuebenchError, match=r"\[0, 1\]"):
        ShapeSession.from_envelope(np.broadcast_to(np.eye(3), (2, 20, 3, 3)), np.full((2, 20), 1.5))
    with pytest.raises(CuebenchError, match="joint_cue"):
        ShapeSession.from_envelope(np.broadcast_to(np.eye(3), (2, 20, 3, 3)), np.full((3, 20), 0.5))
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(CuebenchError, match="not a cuebench shape prior"):
        ShapePrior.load(tmp_path / "x.json")
