"""The compiled-sampler cache (specifications sampled from the PyMC model: the HSGP smooth term): a reused
nutpie model gives the draws of a fresh compile."""
import numpy as np
import pytest
from cuebench.models.bayesian import bayes as B

pytest.importorskip("nutpie")


def _data(seed, n):
    sim = B.simulate_session(np.random.default_rng(seed), n_demos=n, n_steps=40, b=-1.0)
    return B.prepare(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"])


def test_cached_compiled_model_equals_fresh_compile():
    kw = dict(spec=B.EnvelopeSpec(smooth="hsgp", n_basis=8), draws=150, tune=150, chains=2, seed=3, predictive=0,
              sampler="nutpie")
    first, second = _data(1, 4), _data(2, 5)          # same structure, other data and demo count
    prior = B.CuePrior(-0.5, 0.7)
    B._COMPILED.clear()
    B.fit_envelope(first, **kw)                        # compiles and caches
    assert len(B._COMPILED) == 1
    reused = B.fit_envelope(second, prior=prior, **kw)  # swaps data and prior into the cached model
    assert len(B._COMPILED) == 1
    B._COMPILED.clear()
    fresh = B.fit_envelope(second, prior=prior, **kw)
    for name in ("a", "b", "beta_raw"):
        np.testing.assert_array_equal(reused.draws(name), fresh.draws(name))
    np.testing.assert_array_equal(reused.idata.observed_data["z"].values, second.z)
    # the posterior moved with the data: not the first session's draws
    B._COMPILED.clear()
    other = B.fit_envelope(first, prior=prior, **kw)
    assert not np.allclose(other.draws("b"), fresh.draws("b"))
