"""Bayesian priors in the reproduction loop (priors='bayes')."""
import numpy as np
import pytest
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop.bayes_priors import (
    covariance_scale,
    ensure_calibration,
    envelope_inputs,
)
from cuebench.sim.loop.evaluate import evaluate
from cuebench.sim.loop.reproduce import learn
from cuebench.sim.teacher.sessions import session_demos


@pytest.fixture(scope="module")
def naive():
    ds = session_demos("naive", 3, seed=2, cues=True)
    return ds, learn(ds)


def test_shape_prior_factor_feeds_reproduction(naive):
    ds, model = naive
    prior = ShapePrior(np.random.default_rng(0).normal(-1.6, 0.3, 4000))
    scale, info = covariance_scale(ds, model, which="d", shape_prior=prior)
    np.testing.assert_allclose(scale, prior.factor(model.joint_cue().T))
    assert scale.shape == (2, ds.sizes["time"]) and np.all(scale > 0) and np.all(scale <= 1 + 1e-12)
    # independent closed form for b ~ N(m, s): E[exp(2 b c)] = exp(2 m c + 2 s^2 c^2)
    w = model.joint_cue().T
    np.testing.assert_allclose(scale, np.exp(2 * -1.6 * w + 2 * 0.3 ** 2 * w ** 2), rtol=0.03)
    assert w.max() > 0.5 and scale[np.unravel_index(w.argmax(), w.shape)] < 0.5
    res = evaluate("naive", 3, "bayes", 1, seed=2, demos=ds, bayes_model="d", bayes_kwargs={"shape_prior": prior})
    assert res["bayes_model"]["model"] == "d" and res["situations"] == 1


def test_envelope_inputs_shapes_and_errors(naive):
    ds, model = naive
    x, mean, cov, cue, t = envelope_inputs(ds, model)
    assert x.shape == (3, 2, ds.sizes["time"], 3) and mean.shape == (2, ds.sizes["time"], 3)
    assert cov.shape == (2, ds.sizes["time"], 3, 3) and cue.shape == (3, 2, ds.sizes["time"])
    assert cue.min() >= 0 and cue.max() <= 1
    with pytest.raises(CuebenchError, match="cue traces"):
        envelope_inputs(ds.drop_vars(["p_gaze", "p_speech"]), model)
    with pytest.raises(CuebenchError, match="bayes model"):
        covariance_scale(ds, model, which="z")
    with pytest.raises(CuebenchError, match="stride"):
        ensure_calibration(stride=0)


def test_convergence_gate_refits_then_refuses(monkeypatch):
    """A calibration whose fit has divergences or R-hat > 1.01 is refitted with longer tuning, then refused."""
    from cuebench.sim.loop import bayes_priors as bp

    assert bp.convergence_problem({"rhat_max": 1.005, "divergences": 0}) is None
    assert "divergences" in bp.convergence_problem({"rhat_max": 1.0, "divergences": 1})
    assert "R-hat" in bp.convergence_problem({"rhat_max": 1.02, "divergences": 0})
    assert bp.convergence_problem({"rhat_max": float("nan"), "divergences": 0})      # NaN is not converged
    tried = []

    def fit(draws, tune, acc):
        tried.append((draws, tune, acc))
        return {"rhat_max": 1.0, "divergences": 0 if len(tried) == 2 else 3}

    assert bp._gated("toy", fit, lambda d: d) == {"rhat_max": 1.0, "divergences": 0}
    assert tried == list(bp.CALIBRATION_ATTEMPTS)                 # refitted with the second settings
    with pytest.raises(CuebenchError, match="did not converge .*3 divergences.* refusing"):
        bp._gated("toy", lambda draws, tune, acc: {"rhat_max": 1.0, "divergences": 3}, lambda d: d)


def test_stored_calibration_that_failed_the_gate_is_refused():
    from cuebench.models.bayesian.bayes import CuePrior
    from cuebench.models.bayesian.bayes_shape import ShapePrior
    from cuebench.sim.loop import bayes_priors as bp

    good = CuePrior(-1.0, 0.5, extra={"diagnostics": {"rhat_max": 1.001, "divergences": 0}})
    assert bp.converged_prior("cue_prior", good) is good
    with pytest.raises(CuebenchError, match="did not converge .*2 divergences"):
        bp.converged_prior("cue_prior", CuePrior(-1.0, 0.5, extra={"diagnostics": {"rhat_max": 1.0, "divergences": 2}}))
    with pytest.raises(CuebenchError, match="no convergence diagnostics"):
        bp.converged_prior("shape_prior", ShapePrior(np.array([-1.0, -0.9]), {}))


def test_the_calibrations_are_keyed_by_the_detector_they_read(monkeypatch):
    """Both calibrations declare they read the speech detector (the sessions' cue traces): another
    detector is another key, so they are rebuilt instead of silently kept."""
    from cuebench.sim.loop import bayes_priors as bp

    before = {d.name: d.key()["sha256"] for d in (bp.CUE_PRIOR, bp.SHAPE_PRIOR)}
    assert all("speech_detector" in d.needs for d in (bp.CUE_PRIOR, bp.SHAPE_PRIOR))

    class OtherDetector:
        def key(self):
            return {"sha256": "another detector"}

    monkeypatch.setattr(bp, "DETECTOR", OtherDetector())
    assert all(d.key()["sha256"] != before[d.name] for d in (bp.CUE_PRIOR, bp.SHAPE_PRIOR))
