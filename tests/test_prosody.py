"""Speech features, Sun's SHR, the HMM pair and the streaming detector (Table III, Eq. 2)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import SR, SpeechDetector, fit_hmm, pitch
from cuebench.models.cues.shr import shr_pitch
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher import detector
from cuebench.sim.teacher.pitch_signals import contour, glottal, gross_error, harmonic
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import expit

CORPUS = raw_dir("speech")


# ------------------------------------------------------------------ synthetic voiced signals
# known-f0 sources and the gross pitch error live in cuebench.sim.teacher.pitch_signals (shared with study 03)

SIGNALS = [(gen, base, snr) for gen in (harmonic, glottal) for base in (110.0, 220.0) for snr in (20.0, 10.0)]


@pytest.mark.parametrize("method", ["ac", "shr"])
@pytest.mark.parametrize("gen,base,snr", SIGNALS, ids=[f"{g.__name__}-{b:.0f}Hz-{s:.0f}dB" for g, b, s in SIGNALS])
def test_gross_pitch_error_below_2_percent(method, gen, base, snr):
    rng = np.random.default_rng(int(base + snr))
    t = np.arange(int(1.5 * SR)) / SR
    f0 = contour(t, base)
    x = gen(f0, snr, rng)
    te, fe = pitch(x, SR, method)
    gpe, recall = gross_error(te, fe, t, f0)
    assert gpe < 0.02
    assert recall > 0.95  # voiced frames are found, not skipped


def test_shr_fine_accuracy_and_frame_grid():
    t = np.arange(SR) / SR
    f0 = contour(t, 150.0)
    res = shr_pitch(harmonic(f0, 30.0, np.random.default_rng(0)), SR)
    np.testing.assert_allclose(res.times, 0.02 + 0.01 * np.arange(res.times.size))
    err = np.abs(res.f0 - np.interp(res.times, t, f0)) / np.interp(res.times, t, f0)
    assert np.median(err) < 0.01  # parabolic refinement beats the 1.3 % log-grid step


def test_shr_gates_computed_on_the_frames_they_can_pass_equal_the_rule_on_every_frame():
    """Sun's rule and the periodicity gate run only where the earlier gates left a frame voiced; the
    result equals the rule on every frame with the gates applied afterwards (a narration with pauses)."""
    from cuebench.models.cues import shr as shr_module
    from cuebench.sim.teacher.voice import narrate

    x, sr = narrate(1.2, 3.6, 5.5, rng=np.random.default_rng(3))
    x = np.concatenate([np.zeros(sr // 2), x, 1e-6 * np.random.default_rng(4).standard_normal(sr // 2)])
    got = shr_pitch(x, sr)
    every = shr_pitch(x, sr, silence_db=np.inf, voicing_threshold=0.0)    # the rule on every frame
    seg, hop = int(round(0.040 * sr)), int(round(0.010 * sr))
    frames = np.lib.stride_tricks.sliding_window_view(x, seg)[::hop]
    frames = frames - frames.mean(axis=1, keepdims=True)
    e_db = 10 * np.log10(np.sum(frames ** 2, axis=1) + 1e-20)
    with np.errstate(divide="ignore"):
        periodic = shr_module._periodicity(frames, sr / every.f0) >= 0.45
    want = every.voiced & (e_db > e_db.max() - 40.0) & periodic
    assert 0.2 < want.mean() < 0.8   # both kinds of frame are there
    np.testing.assert_array_equal(got.voiced, want)
    np.testing.assert_allclose(got.f0, np.where(want, every.f0, 0.0), rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.shr, np.where(want, every.shr, 0.0), rtol=1e-12, atol=0)
    silent = shr_pitch(np.zeros(sr // 4), sr)
    assert not silent.voiced.any() and not silent.f0.any()
    assert not shr_pitch(x, sr, silence_db=0.0).voiced.any()   # no frame is louder than the loudest


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), m=st.integers(1, 12), seg=st.integers(8, 700),
       silent=st.booleans())
def test_periodicity_summed_at_its_lags_equals_the_whole_autocorrelation_by_fft(seed, m, seg, silent):
    """The voicing gate's autocorrelation, summed directly at the five lags it reads, equals the one
    read off the FFT of each frame (to rounding), silent frames and lags below 1 (clipped) included.

    Lags up to half the frame: the tracker's (sr / f0_min is half its 40 ms frame). Near the frame's
    length the window's autocorrelation tends to 0 and the FFT's rounding dominates the ratio."""
    from cuebench.models.cues import shr as shr_module

    rng = np.random.default_rng(seed)
    frames = rng.standard_normal((m, seg)) * rng.uniform(1e-4, 1e2, (m, 1))
    if silent:
        frames[0] = 0.0
    lag = rng.uniform(-2.0, seg / 2, m)
    want = shr_module._periodicity_fft(frames, lag)
    got = shr_module._periodicity(frames, lag)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    rw = shr_module._window_autocorrelation(seg)
    w = shr_module._hann_inner(seg)
    k = int(rng.integers(0, seg))
    assert rw[k] == pytest.approx(float(w[:seg - k] @ w[k:]), rel=1e-12, abs=1e-12)


def test_shr_picks_the_subharmonic_under_period_doubling():
    # every other glottal period attenuated: strong subharmonic at f0/2 -> SHR above threshold
    t = np.arange(SR) / SR
    f0 = np.full(t.size, 200.0)
    phase = 2 * np.pi * np.cumsum(f0) / SR
    x = sum(np.sin(k * phase) / k for k in range(1, 30)) + sum(0.9 * np.sin((k - 0.5) * phase) / k for k in range(1, 30))
    res = shr_pitch(x, SR)
    v = res.voiced
    assert v.mean() > 0.9
    assert np.median(res.f0[v]) == pytest.approx(100.0, rel=0.03)
    assert np.median(res.shr[v]) > 0.4
    plain = shr_pitch(sum(np.sin(k * phase) / k for k in range(1, 30)), SR)
    assert np.median(plain.f0[plain.voiced]) == pytest.approx(200.0, rel=0.03)
    assert np.median(plain.shr[plain.voiced]) < 0.4


def test_silence_and_noise_are_unvoiced():
    rng = np.random.default_rng(1)
    x = np.concatenate([np.zeros(SR // 2), harmonic(np.full(SR // 2, 140.0), 30, rng), rng.normal(0, 0.01, SR // 2)])
    for method in prosody.METHODS:
        t, f0 = pitch(x, SR, method)
        assert not (f0[(t > 0.05) & (t < 0.45)] > 0).any(), method
        assert (f0[(t > 0.6) & (t < 0.9)] > 0).mean() > 0.9, method
        assert (f0[(t > 1.1) & (t < 1.45)] > 0).mean() < 0.2, method


# ------------------------------------------------------------------ features

def test_features_normalised_per_utterance_and_no_zero_hz():
    audio, sr = prosody.read_wav(CORPUS / "train" / "neutral" / "n01.wav")
    f = prosody.extract(audio, sr)
    obs = f.observations()
    assert obs.shape == (f.voiced.sum(), 2)
    assert np.isfinite(obs).all()
    np.testing.assert_allclose(obs.mean(axis=0), 0.0, atol=1e-9)  # semitones and dB re voiced means
    # pitch feature is 12 log2(f0 / mean) of the voiced frames: 0 Hz frames never appear
    st = 12 * np.log2(f.f0[f.voiced])
    np.testing.assert_allclose(obs[:, 0], st - st.mean())
    np.testing.assert_allclose(np.diff(f.times), 0.01)


def test_as_audio_conversions():
    x = np.sin(np.linspace(0, 200, 8000))
    stereo = np.column_stack([x, x])
    np.testing.assert_allclose(prosody.as_audio(stereo, 16000)[0], x)
    pcm = (x * 32767).astype(np.int16)
    np.testing.assert_allclose(prosody.as_audio(pcm, 16000)[0], x, atol=1e-4)
    y, sr = prosody.as_audio(x, 8000)
    assert sr == 16000 and y.size == 2 * x.size


@pytest.mark.parametrize("audio,sr,msg", [
    (np.zeros(0), 16000, "empty"),
    (np.full(1000, np.nan), 16000, "NaN"),
    (np.zeros(1000), 1000, "sampling rate"),
    (np.zeros(1000), 22050.5, "sampling rate"),
    (np.zeros((2, 3, 4)), 16000, "expected"),
])
def test_bad_audio(audio, sr, msg):
    with pytest.raises(CuebenchError, match=msg):
        prosody.as_audio(audio, sr)


def test_bad_method_and_short_audio():
    with pytest.raises(CuebenchError, match="pitch method"):
        pitch(np.zeros(2000), SR, "yin")
    with pytest.raises(CuebenchError, match="too short"):
        prosody.extract(np.zeros(100), SR)


# ------------------------------------------------------------------ HMMs and the streaming forward

@pytest.fixture(scope="module")
def toy_detector():
    rng = np.random.default_rng(1)
    a = fit_hmm([rng.normal(size=(200, 2)) * [3, 4] + [1, 0]], random_state=0)
    n = fit_hmm([rng.normal(size=(200, 2))], random_state=0)
    return SpeechDetector.from_hmmlearn(a, n)


def _reference_loglik(det, obs, voiced, B=50):
    """hmmlearn's score on the voiced frames of every window (t - W, t]."""
    ma, mn = det.to_hmmlearn(0), det.to_hmmlearn(1)
    out = np.full((len(obs), 2), np.nan)
    for t in range(len(obs)):
        w = slice(max(0, t - B + 1), t + 1)
        o = obs[w][voiced[w]]
        if len(o):
            out[t] = ma.score(o), mn.score(o)
    return out


@settings(max_examples=15, deadline=None)
@given(cuts=st.lists(st.integers(1, 130), min_size=1, max_size=12), seed=st.integers(0, 10 ** 6),
       p_unvoiced=st.sampled_from([0.0, 0.3]))
def test_streaming_equals_hmmlearn_score_per_window(toy_detector, cuts, seed, p_unvoiced):
    rng = np.random.default_rng(seed)
    n = 260
    obs = rng.normal(size=(n, 2)) * 2
    voiced = rng.random(n) >= p_unvoiced
    ref = _reference_loglik(toy_detector, obs, voiced)
    s = toy_detector.stream()
    got, i = [], 0
    for c in cuts + [n]:
        if i >= n:
            break
        got.append(s.push_observations(obs[i:i + c], voiced[i:i + c], return_loglik=True)[1])
        i += c
    got = np.concatenate(got)
    ok = ~np.isnan(ref[:, 0])
    np.testing.assert_allclose(got[ok], ref[ok], rtol=0, atol=1e-9)


def test_p_is_expit_of_loglik_difference_and_silent_windows(toy_detector):
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(120, 2))
    voiced = np.ones(120, bool)
    voiced[60:115] = False  # a 0.55 s pause: windows inside it hold no voiced frame
    p, ll = toy_detector.stream().push_observations(obs, voiced, return_loglik=True)
    count = np.array([voiced[max(0, t - 49): t + 1].sum() for t in range(120)])
    np.testing.assert_allclose(p[count >= 3], expit(ll[count >= 3, 0] - ll[count >= 3, 1]))
    assert (p[count < 3] == 0.0).all() and (count < 3).any()


def test_utterance_score_equals_one_long_window(toy_detector):
    d = toy_detector
    long = SpeechDetector(d.startprob, d.transmat, d.means, d.covars, window=10.0)
    obs = np.random.default_rng(5).normal(size=(300, 2))
    _, ll = long.stream().push_observations(obs, return_loglik=True)
    np.testing.assert_allclose(ll[-1], d.log_likelihood(obs), atol=1e-9)
    assert d.score(obs) == pytest.approx(ll[-1, 0] - ll[-1, 1], abs=1e-9)


def test_streaming_audio_chunks_agree_with_one_shot():
    det = detector.default_detector()
    from cuebench.sim.teacher.voice import narrate
    audio, sr = narrate(1.5, 3.5, 4.5, rng=np.random.default_rng(2))
    t1, p1 = det.attention(audio, sr)
    s = det.stream()
    for i in range(0, audio.size, 1600):  # 100 ms chunks, as a sound card delivers them
        s.push(audio[i:i + 1600])
    s.flush()
    np.testing.assert_allclose(s.times, t1)
    f1 = det.attention(audio, sr, return_features=True)[2]
    both = (f1.f0 > 0) & (s.features.f0 > 0)
    assert both.sum() > 0.9 * (f1.f0 > 0).sum()
    assert np.median(np.abs(s.features.f0[both] / f1.f0[both] - 1)) < 0.01
    assert np.mean(np.abs(s.p - p1) < 0.1) > 0.95


def test_save_load_roundtrip_and_no_pickle(tmp_path, toy_detector):
    path = toy_detector.save(tmp_path / "det.npz")
    with np.load(path, allow_pickle=False) as z:  # plain arrays only
        assert set(z.files) == {"startprob", "transmat", "means", "covars", "meta"}
        assert json.loads(str(z["meta"]))["method"] == "ac"
    back = SpeechDetector.load(path)
    obs = np.random.default_rng(0).normal(size=(70, 2))
    np.testing.assert_array_equal(back.stream().push_observations(obs), toy_detector.stream().push_observations(obs))
    bad = tmp_path / "evil.npz"
    np.savez(bad, startprob=np.array([object()], dtype=object))
    with pytest.raises(CuebenchError, match="not a speech detector"):
        SpeechDetector.load(bad)
    with pytest.raises(CuebenchError, match="no such"):
        SpeechDetector.load(tmp_path / "missing.npz")


def test_detector_parameter_checks(toy_detector):
    d = toy_detector
    with pytest.raises(CuebenchError, match="rows must be probability"):
        SpeechDetector(d.startprob * 2, d.transmat, d.means, d.covars)
    with pytest.raises(CuebenchError, match="positive definite"):
        SpeechDetector(d.startprob, d.transmat, d.means, -d.covars)
    with pytest.raises(CuebenchError, match="shape"):
        SpeechDetector(d.startprob, d.transmat[:, :2], d.means, d.covars)
    with pytest.raises(CuebenchError, match="16000 Hz"):
        d.stream(sr=44100)
    with pytest.raises(CuebenchError, match="too few voiced frames"):
        fit_hmm([np.zeros((5, 2))])
    with pytest.raises(CuebenchError, match="silent_p"):
        SpeechDetector(d.startprob, d.transmat, d.means, d.covars, silent_p=2.0)
    with pytest.raises(CuebenchError, match="window"):
        SpeechDetector(d.startprob, d.transmat, d.means, d.covars, window=0.0)


# ------------------------------------------------------------------ training on the corpus, held-out AUC

def test_paper_detector_trains_saves_and_reloads(tmp_path):
    path = tmp_path / "sub" / "det.npz"
    det = detector.paper_detector(path)
    assert path.is_file() and not [p for p in path.parent.iterdir() if p.name.startswith(".")]
    assert det.norm == "utterance" and det.calibration == (1.0, 0.0)   # the paper's structure, Eq. 2
    again = detector.paper_detector(path)  # loaded, not retrained
    np.testing.assert_array_equal(again.means, det.means)
    retrained = SpeechDetector.load(detector.ensure_paper_detector(tmp_path / "b.npz"))
    np.testing.assert_allclose(retrained.means, det.means)  # fixed random_state: same models


def test_default_detector_is_the_real_voice_one_and_reloads(tmp_path):
    from cuebench.sim.teacher import real_corpus
    shared = detector.default_detector()
    path = tmp_path / "sub" / "real.npz"
    det = detector.default_detector(path)            # trained again beside the shared one
    assert path.is_file() and not [p for p in path.parent.iterdir() if p.name.startswith(".")]
    np.testing.assert_allclose(det.means, shared.means)  # fixed random_state: same models
    assert det.norm == "speaker" and det.calibration == shared.calibration and det.calibration != (1.0, 0.0)
    meta = SpeechDetector.load_meta(path)
    assert meta["manifest_sha256"] == real_corpus.REAL_CORPUS.key()["sha256"]
    assert {"allison", "carlo", "june", "espeak_en-us"} <= set(meta["speakers"])
    with np.load(path, allow_pickle=False) as z:     # plain arrays only
        assert set(z.files) == {"startprob", "transmat", "means", "covars", "meta"}


def test_heldout_auc_at_least_0_9():
    """The paper's structure trained on the espeak corpus, on other espeak voices and phrases."""
    from cuebench.sim.teacher.voice import manifest
    from sklearn.metrics import roc_auc_score
    det = prosody.train_detector(CORPUS / "train" / "attentional", CORPUS / "train" / "neutral")
    held = [u for u in manifest()["utterances"] if u["split"] == "heldout"]
    feats = prosody.wav_features([CORPUS / u["file"] for u in held], det.method)
    scores = [det.score(f) for f in feats]
    auc = roc_auc_score([u["label"] == "attentional" for u in held], scores)
    print(f"held-out AUC ({det.method}): {auc:.3f} on {len(held)} utterances")
    assert auc >= 0.9


@pytest.mark.parametrize("window,cuts", [(0.13, [5, 1, 30, 7, 100]), (0.01, [3, 50]), (1.0, [150, 1, 99])])
def test_streaming_other_windows(toy_detector, window, cuts):
    d = toy_detector
    det = SpeechDetector(d.startprob, d.transmat, d.means, d.covars, window=window)
    rng = np.random.default_rng(11)
    obs, voiced = rng.normal(size=(250, 2)), rng.random(250) > 0.2
    ref = _reference_loglik(det, obs, voiced, B=int(round(window / 0.01)))
    s, got, i = det.stream(), [], 0
    for c in cuts:
        got.append(s.push_observations(obs[i:i + c], voiced[i:i + c], return_loglik=True)[1])
        i += c
    got = np.concatenate(got)
    ok = ~np.isnan(ref[:i, 0])
    np.testing.assert_allclose(got[ok], ref[:i][ok], atol=1e-9)
