"""The compiled streaming kernel (models/kernels/window_forward.py) against independent computations.

From raw frames (pitch Hz with unvoiced frames, energy dB) cut into random chunks that straddle
the window's blocks: the observations equal the running speaker estimate written from its
definition (mean and spread of the voiced frames so far, np.mean / np.var per frame), or a fixed
SpeakerReference's ``apply``; the window log-likelihoods equal hmmlearn's ``score`` on the voiced
frames of each window; ``p^S`` is the calibrated Eq. 2 where the window holds enough voiced frames.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.special import expit

from cuebench.models.kernels import window_forward
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import PRIOR_FRAMES, SpeakerReference, SpeechDetector, fit_hmm


@pytest.fixture(scope="module")
def hmms():
    rng = np.random.default_rng(7)
    a = fit_hmm([rng.normal(size=(300, 2)) * [1.5, 2.0] + [0.8, 0.5]], random_state=0)
    n = fit_hmm([rng.normal(size=(300, 2))], random_state=0)
    return a, n


def _detector(hmms, norm, window=0.5, calibration=(0.6, -0.4), min_voiced=3):
    return SpeechDetector.from_hmmlearn(*hmms, norm=norm, window=window, calibration=calibration,
                                        prior_scale=(2.5, 4.0), min_voiced=min_voiced, silent_p=0.1)


def _frames(rng, n, p_unvoiced):
    f0 = 110 * 2 ** (rng.normal(0, 4, n) / 12)
    f0[rng.random(n) < p_unvoiced] = 0.0
    return f0, 62 + rng.normal(0, 6, n)


def _running_observations(det, f0, e):
    """Each frame against the voiced frames up to and including it, from the definitions."""
    voiced = f0 > 0
    x = np.column_stack([12 * np.log2(np.where(voiced, f0, 1.0)), e])
    prior = np.square(det.prior_scale)
    out = np.empty_like(x)
    for t in range(len(x)):
        past = x[: t + 1][voiced[: t + 1]]
        nv = len(past)
        mean = past.mean(0) if nv else np.zeros(2)
        out[t] = x[t] - mean
        if det.norm == "speaker":
            var = past.var(0) if nv else np.zeros(2)
            out[t] /= np.sqrt((nv * var + PRIOR_FRAMES * prior) / (nv + PRIOR_FRAMES))
    out[~voiced, 0] = np.nan
    return out


def _window_scores(det, obs, voiced):
    """hmmlearn's score of both models on the voiced frames of every window (t - W, t], and p^S."""
    B = int(round(det.window / 0.01))
    ma, mn = det.to_hmmlearn(0), det.to_hmmlearn(1)
    ll = np.full((len(obs), 2), np.nan)
    p = np.full(len(obs), det.silent_p)
    for t in range(len(obs)):
        o = obs[max(0, t - B + 1): t + 1][voiced[max(0, t - B + 1): t + 1]]
        if len(o):
            ll[t] = ma.score(o), mn.score(o)
        if len(o) >= det.min_voiced:
            p[t] = expit(det.calibration[0] * (ll[t, 0] - ll[t, 1]) + det.calibration[1])
    return ll, p


def _push_in_chunks(stream, f0, e, cuts):
    i = 0
    for c in list(cuts) + [len(f0)]:
        if i >= len(f0):
            break
        stream.push_features(f0[i:i + c], e[i:i + c])
        i += c
    return stream


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10 ** 6), cuts=st.lists(st.integers(1, 120), min_size=1, max_size=8),
       norm=st.sampled_from(["speaker", "utterance", "reference"]), p_unvoiced=st.sampled_from([0.0, 0.3, 0.8]),
       window=st.sampled_from([0.5, 0.13, 0.01]))
def test_streamed_frames_equal_definitions_and_hmmlearn_per_window(hmms, seed, cuts, norm, p_unvoiced, window):
    rng = np.random.default_rng(seed)
    f0, e = _frames(rng, 180, p_unvoiced)
    det = _detector(hmms, "utterance" if norm == "utterance" else "speaker", window=window)
    ref = SpeakerReference(80.0, 3.0, 60.0, 5.0) if norm == "reference" else None
    s = _push_in_chunks(det.stream(reference=ref), f0, e, cuts)
    want_obs = ref.apply(f0, e) if ref is not None else _running_observations(det, f0, e)
    np.testing.assert_allclose(s.observations, want_obs, rtol=1e-12, atol=1e-12)   # NaN where unvoiced, both
    ll_want, p_want = _window_scores(det, want_obs, f0 > 0)
    _, ll = det.stream().push_observations(s.observations, f0 > 0, return_loglik=True)
    ok = ~np.isnan(ll_want[:, 0])
    np.testing.assert_allclose(ll[ok], ll_want[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.p, p_want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.times, 0.02 + 0.01 * np.arange(len(f0)))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10 ** 6), cuts=st.lists(st.integers(1, 75), min_size=1, max_size=10))
def test_any_chunking_gives_bitwise_the_same_stream(hmms, seed, cuts):
    """The kernel runs frame by frame with all its state carried over, so chunk boundaries never matter."""
    rng = np.random.default_rng(seed)
    f0, e = _frames(rng, 240, 0.3)
    det = _detector(hmms, "speaker")
    one = det.stream()
    one.push_features(f0, e)
    many = _push_in_chunks(det.stream(), f0, e, cuts)
    np.testing.assert_array_equal(many.p, one.p)
    np.testing.assert_array_equal(many.observations, one.observations)
    assert many.running_state[0] == one.running_state[0]
    np.testing.assert_array_equal(many.running_state[1], one.running_state[1])


def test_bad_chunks_are_refused_and_leave_the_stream_untouched(hmms):
    det = _detector(hmms, "speaker")
    rng = np.random.default_rng(0)
    f0, e = _frames(rng, 60, 0.2)
    s = det.stream()
    s.push_features(f0[:30], e[:30])
    bad = e[30:].copy()
    bad[3] = np.nan
    with pytest.raises(CuebenchError, match="energy: contains NaN"):
        s.push_features(f0[30:], bad)
    with pytest.raises(CuebenchError, match="f0: contains inf"):
        s.push_features(np.r_[f0[30:-1], np.inf], e[30:])
    with pytest.raises(CuebenchError, match="energy: expected shape"):
        s.push_features(f0[30:], e[31:])
    with pytest.raises(CuebenchError, match="voiced: expected shape"):
        s.push_observations(np.zeros((4, 2)), np.ones(3, bool))
    with pytest.raises(CuebenchError, match="observations: expected shape"):
        s.push_observations(np.zeros(4))
    s.push_features(f0[30:], e[30:])          # the refused chunks changed nothing
    whole = det.stream()
    whole.push_features(f0, e)
    np.testing.assert_array_equal(s.p, whole.p)


def test_without_a_cache_location_the_kernel_compiles_per_process(monkeypatch):
    """A read-only install with no writable cache directory: numba refuses cache=True; we compile anyway
    (:func:`cuebench.models.kernels.jit.njit_cached`, which every kernel module of ``models/`` compiles with)."""
    import numba
    from cuebench.models.kernels.jit import njit_cached
    real = numba.njit

    def njit(**kw):
        if kw.get("cache"):
            raise RuntimeError("cannot cache function: no locator available")
        return real(**kw)

    monkeypatch.setattr(numba, "njit", njit)

    def add_one(x):
        return x + 1.0

    assert njit_cached(add_one)(1.0) == 2.0
    assert njit_cached(add_one, fastmath=True)(1.0) == 2.0   # options reach numba


def test_importing_the_kernels_leaves_numba_unloaded():
    """Programs that import the speech models but never stream do not pay numba's import."""
    import subprocess
    import sys
    code = "import sys, cuebench.models.cues.prosody; print('numba' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
