"""The factored GaussianHMM (cuebench.models.cues.gaussian_hmm) gives hmmlearn's numbers to the bit."""
import numpy as np
import pytest
from cuebench.models.cues.gaussian_hmm import cholesky_factors, factored_class, log_density_full
from cuebench.models.cues.prosody import _hmm, fit_hmm
from hmmlearn.hmm import GaussianHMM
from hmmlearn.stats import _log_multivariate_normal_density_full
from hypothesis import given, settings
from hypothesis import strategies as st


def _covariances(rng, k, d, scale):
    a = rng.normal(size=(k, d, d)) * scale
    return a @ np.swapaxes(a, 1, 2) + np.eye(d) * scale ** 2 * rng.uniform(1e-4, 1.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1, 300), k=st.integers(1, 4), d=st.integers(1, 3),
       scale=st.floats(1e-2, 1e2))
def test_log_density_equals_hmmlearn(seed, n, k, d, scale):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)) * scale
    means = rng.normal(size=(k, d)) * scale
    covars = _covariances(rng, k, d, scale)
    ours = log_density_full(X, means, cholesky_factors(covars))
    assert ours.shape == (n, k)
    assert np.array_equal(ours, _log_multivariate_normal_density_full(X, means, covars))


def test_jitter_fallback_as_hmmlearn():
    # singular (rank 1) covariance: hmmlearn adds its 1e-7 jitter; a negative definite one is refused
    X = np.random.default_rng(0).normal(size=(20, 2))
    covars = np.array([[[1.0, 1.0], [1.0, 1.0]], [[2.0, 0.3], [0.3, 1.0]]])
    means = np.zeros((2, 2))
    assert np.array_equal(log_density_full(X, means, cholesky_factors(covars)),
                          _log_multivariate_normal_density_full(X, means, covars))
    with pytest.raises(ValueError, match="positive-definite"):
        cholesky_factors(-np.eye(2)[None])


def _sequences(seed):
    """Prosody-like 2-D sequences from a 3-state chain (pitch and energy z-scores)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[-1.0, -0.5], [0.0, 0.5], [1.5, 1.0]])
    seqs = []
    for _ in range(40):
        states = np.minimum(np.cumsum(rng.random(rng.integers(15, 80)) < 0.1), 2)
        seqs.append(centres[states] + rng.normal(scale=0.4, size=(states.size, 2)))
    return seqs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_equals_hmmlearn(seed):
    seqs = _sequences(seed)
    X, lengths = np.concatenate(seqs), [len(s) for s in seqs]
    ours = _hmm(3, random_state=seed)
    assert isinstance(ours, factored_class()) and isinstance(ours, GaussianHMM)
    ref = GaussianHMM(**ours.get_params())
    assert type(ref) is GaussianHMM
    ours.fit(X, lengths=lengths)
    ref.fit(X, lengths=lengths)
    assert list(ours.monitor_.history) == list(ref.monitor_.history)
    assert ours.monitor_.iter == ref.monitor_.iter
    for name in ("startprob_", "transmat_", "means_", "covars_"):
        assert np.array_equal(getattr(ours, name), getattr(ref, name)), name
    # outside an E-step the factored class is hmmlearn's (scoring uses the fitted covariances)
    assert ours._factors is None
    assert ours.score(X, lengths=lengths) == ref.score(X, lengths=lengths)


def test_fit_hmm_recovers_states():
    model = fit_hmm(_sequences(3), n_states=3, random_state=0)
    order = np.argsort(model.means_[:, 0])
    assert np.allclose(model.means_[order], [[-1.0, -0.5], [0.0, 0.5], [1.5, 1.0]], atol=0.15)
