"""Speaker normalisation, calibration of p^S and the reliability diagram (cuebench.models.cues.prosody)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import Features, SpeakerReference, SpeechDetector, fit_hmm
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import expit


@pytest.fixture(scope="module")
def toy():
    rng = np.random.default_rng(1)
    a = fit_hmm([rng.normal(size=(200, 2)) * [3, 4] + [1, 0]], random_state=0)
    n = fit_hmm([rng.normal(size=(200, 2))], random_state=0)
    return SpeechDetector.from_hmmlearn(a, n)


def _frames(rng, n=200, f0=180.0):
    f = f0 * 2 ** (rng.normal(0, 2, n) / 12)
    f[rng.random(n) < 0.3] = 0.0
    return f, 60 + rng.normal(0, 5, n)


def test_reference_from_features_is_mean_and_std_of_voiced_frames():
    rng = np.random.default_rng(0)
    feats = []
    for _ in range(3):
        f0, e = _frames(rng)
        feats.append(Features(np.arange(f0.size) * 0.01, f0, e, f0 > 0))
    ref = SpeakerReference.from_features(feats)
    st_all = np.concatenate([12 * np.log2(f.f0[f.voiced]) for f in feats])
    e_all = np.concatenate([f.energy[f.voiced] for f in feats])
    assert ref.pitch_st == pytest.approx(st_all.mean()) and ref.pitch_scale == pytest.approx(st_all.std())
    assert ref.energy_db == pytest.approx(e_all.mean()) and ref.energy_scale == pytest.approx(e_all.std())
    obs = ref.apply(feats[0].f0, feats[0].energy)
    v = feats[0].voiced
    np.testing.assert_allclose(obs[v, 0], (12 * np.log2(feats[0].f0[v]) - ref.pitch_st) / ref.pitch_scale)
    np.testing.assert_allclose(obs[:, 1], (feats[0].energy - ref.energy_db) / ref.energy_scale)
    assert np.isnan(obs[~v, 0]).all()
    np.testing.assert_allclose(feats[0].observations(ref), obs[v])


def test_reference_bad_inputs():
    with pytest.raises(CuebenchError, match="positive scales"):
        SpeakerReference(40.0, 0.0, 60.0, 1.0)
    with pytest.raises(CuebenchError, match="non-empty list"):
        SpeakerReference.from_features([])
    f = Features(np.arange(5) * 0.01, np.full(5, 100.0), np.zeros(5), np.ones(5, bool))
    with pytest.raises(CuebenchError, match="at least 10"):
        SpeakerReference.from_features([f])


def test_stream_with_reference_scores_the_reference_observations(toy):
    rng = np.random.default_rng(2)
    f0, e = _frames(rng)
    ref = SpeakerReference(12 * np.log2(180.0), 2.0, 60.0, 5.0)
    det = SpeechDetector(toy.startprob, toy.transmat, toy.means, toy.covars, norm="speaker", calibration=(0.3, -1.0))
    s = det.stream(reference=ref)
    _, p = s.push_features(f0, e)
    np.testing.assert_allclose(s.observations, ref.apply(f0, e))
    _, ll = det.stream().push_observations(ref.apply(f0, e), f0 > 0, return_loglik=True)
    count = np.array([(f0[max(0, t - 49): t + 1] > 0).sum() for t in range(f0.size)])
    ok = count >= 3
    np.testing.assert_allclose(p[ok], expit(0.3 * (ll[ok, 0] - ll[ok, 1]) - 1.0))
    with pytest.raises(CuebenchError, match="speaker-normalised"):
        toy.stream(reference=ref)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10 ** 6), cut=st.integers(1, 199))
def test_running_speaker_estimate_is_causal_and_carries_over(toy, seed, cut):
    rng = np.random.default_rng(seed)
    f0, e = _frames(rng)
    det = SpeechDetector(toy.startprob, toy.transmat, toy.means, toy.covars, norm="speaker", prior_scale=(2.0, 4.0))
    s = det.stream()
    s.push_features(f0, e)
    obs = s.observations
    # independent computation, frame by frame from the voiced frames up to it
    v = f0 > 0
    st_ = np.where(v, 12 * np.log2(np.where(v, f0, 1)), 0)
    for j in range(0, f0.size, 17):
        sel = v[: j + 1]
        x = np.column_stack([st_[: j + 1], e[: j + 1]])[sel]
        n = len(x)
        mean = x.mean(0) if n else np.zeros(2)
        ss = ((x - mean) ** 2).sum(0) if n else np.zeros(2)
        scale = np.sqrt((ss + prosody.PRIOR_FRAMES * np.square([2.0, 4.0])) / (n + prosody.PRIOR_FRAMES))
        want = (np.array([st_[j], e[j]]) - mean) / scale
        np.testing.assert_allclose(obs[j, 1], want[1], rtol=1e-9, atol=1e-9)
        if v[j]:
            np.testing.assert_allclose(obs[j, 0], want[0], rtol=1e-9, atol=1e-9)
    # two utterances of one speaker: the second stream continues the first's estimate
    a = det.stream()
    a.push_features(f0[:cut], e[:cut])
    b = det.stream(running=a.running_state)
    b.push_features(f0[cut:], e[cut:])
    np.testing.assert_allclose(np.vstack([a.observations, b.observations]), obs, atol=1e-9)


def test_fit_calibration_recovers_the_posterior_logit():
    # equal classes N(+mu, 1) and N(-mu, 1): log-odds 2 mu x, i.e. a = 2 mu, b = 0
    rng = np.random.default_rng(4)
    mu, n = 0.8, 20000
    x = np.concatenate([rng.normal(mu, 1, n), rng.normal(-mu, 1, n)]) * 7.0   # an LLR on another scale
    y = np.r_[np.ones(n, bool), np.zeros(n, bool)]
    a, b = prosody.fit_calibration(x, y)
    assert a == pytest.approx(2 * mu / 7.0, rel=0.05) and abs(b) < 0.05
    # unequal counts: balanced weights keep the threshold where the classes' likelihoods cross
    a2, b2 = prosody.fit_calibration(x[: n + n // 4], y[: n + n // 4])
    assert a2 == pytest.approx(a, rel=0.1) and abs(b2) < 0.1
    with pytest.raises(CuebenchError, match="both classes"):
        prosody.fit_calibration(x[:10], y[:10])
    with pytest.raises(CuebenchError, match="does not increase"):
        prosody.fit_calibration(x, ~y)
    with pytest.raises(CuebenchError, match="shape"):
        prosody.fit_calibration(x, y[:5])


def test_reliability_of_calibrated_and_saturated_probabilities():
    rng = np.random.default_rng(5)
    p = rng.random(50000)
    y = rng.random(p.size) < p                     # calibrated by construction
    r = prosody.reliability(p, y)
    assert r["count"].sum() == p.size and r["ece"] < 0.01
    np.testing.assert_allclose(r["frequency"], r["mean_p"], atol=0.02)
    sat = prosody.reliability(np.where(p > 0.5, 1.0, 0.0), y)   # Eq. 2 saturated: 0 or 1
    assert sat["ece"] > 0.2
    with pytest.raises(CuebenchError, match="shape"):
        prosody.reliability(p, y[:3])


def test_detector_file_keeps_normalisation_and_calibration(tmp_path, toy):
    det = SpeechDetector(toy.startprob, toy.transmat, toy.means, toy.covars, norm="speaker", calibration=(0.2, 0.5),
                         prior_scale=(2.5, 3.5))
    path = det.save(tmp_path / "d.npz", manifest_sha256="abc")
    back = SpeechDetector.load(path)
    assert (back.norm, back.calibration, back.prior_scale) == ("speaker", (0.2, 0.5), (2.5, 3.5))
    assert SpeechDetector.load_meta(path)["manifest_sha256"] == "abc"
    # a file of the first format (no normalisation / calibration keys) is the paper's detector
    meta = {"method": "ac", "window": 0.5, "min_voiced": 3, "silent_p": 0.0, "format": "cuebench-speech-detector-1"}
    old = tmp_path / "old.npz"
    np.savez(old, startprob=toy.startprob, transmat=toy.transmat, means=toy.means, covars=toy.covars,
             meta=np.array(json.dumps(meta)))
    o = SpeechDetector.load(old)
    assert (o.norm, o.calibration) == ("utterance", (1.0, 0.0))
    with pytest.raises(CuebenchError, match="norm must be"):
        SpeechDetector(toy.startprob, toy.transmat, toy.means, toy.covars, norm="speakers")
    with pytest.raises(CuebenchError, match="slope must be positive"):
        toy.with_calibration((-1.0, 0.0))
    with pytest.raises(CuebenchError, match="SpeakerReference"):
        det.score(Features(np.zeros(3), np.full(3, 100.0), np.zeros(3), np.ones(3, bool)))


def test_running_state_of_earlier_speech_equals_the_streamed_state(toy):
    """running_state_of(utterances) is the state a stream ends in after hearing them one after another,
    so a listener primed with it scores the next utterance exactly as one that streamed them all."""
    rng = np.random.default_rng(4)
    det = SpeechDetector(toy.startprob, toy.transmat, toy.means, toy.covars, norm="speaker", prior_scale=(2.0, 4.0))
    utts = [_frames(rng, n) for n in (80, 120)]
    feats = [Features(np.arange(f.size) * 0.01, f, e, f > 0) for f, e in utts]
    state = None
    for f, e in utts:
        s = det.stream(running=state)
        s.push_features(f, e)
        state = s.running_state
    got = prosody.running_state_of(feats)
    assert got[0] == state[0]
    np.testing.assert_allclose(got[1], state[1], rtol=1e-12)
    np.testing.assert_allclose(got[2], state[2], rtol=1e-12)
    f0, e = _frames(rng, 60)
    a, b = det.stream(running=state), det.stream(running=got)
    np.testing.assert_allclose(a.push_features(f0, e)[1], b.push_features(f0, e)[1], atol=1e-12)
    with pytest.raises(CuebenchError, match="list of Features"):
        prosody.running_state_of([np.zeros(3)])
