"""The speech corpus (data/raw/speech) and the narration of Fig. 7 (cuebench.sim.teacher.voice)."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher import detector, voice
from scipy.io import wavfile

CORPUS = voice.CORPUS
ON_OFF_GAP = 0.3            # p^S near a stressed word minus near the same word unstressed
# mean p^S near a stressed word of the espeak narration, default detector (calibrated on the recorded voices'
# held-out windows: 0.72-0.80 at the two events; the contrast with the unstressed words is the property)
STRESSED_FLOOR = 0.7
NEUTRAL_ABOVE_HALF = 0.5    # fraction of the unstressed narration's voiced windows allowed above 0.5


def test_manifest_matches_files_and_formats():
    m = voice.manifest()
    files = {u["file"] for u in m["utterances"]} | {p["file"] for p in m["narration"]["pieces"]}
    on_disk = {p.relative_to(CORPUS).as_posix() for p in CORPUS.rglob("*.wav")}
    assert files == on_disk
    for rel in sorted(files)[::7]:
        sr, data = wavfile.read(CORPUS / rel)
        assert sr == 16000 and data.dtype == np.int16 and data.ndim == 1
    assert sum((CORPUS / f).stat().st_size for f in files) < 4e6  # "a few MB at most"


def test_corpus_splits():
    u = voice.manifest()["utterances"]
    train = [x for x in u if x["split"] == "train"]
    held = [x for x in u if x["split"] == "heldout"]
    assert sum(x["label"] == "attentional" for x in train) == 10
    assert sum(x["label"] == "neutral" for x in train) == 10
    # held-out: other voices and other phrases
    assert not {x["voice"] for x in train} & {x["voice"] for x in held}
    assert not {x["text"] for x in train} & {x["text"] for x in held}
    assert {x["label"] for x in held} == {"attentional", "neutral"}


def test_attentional_utterances_have_wider_pitch_range():
    def spread(label):
        files = [CORPUS / x["file"] for x in voice.manifest()["utterances"]
                 if x["split"] == "train" and x["label"] == label]
        return np.median([np.ptp(f.observations()[:, 0]) for f in prosody.wav_features(files)])
    assert spread("attentional") > 1.5 * spread("neutral")


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed")
def test_regeneration_is_reproducible(tmp_path):
    m = voice.regenerate(tmp_path)
    for item in m["utterances"][:4] + m["narration"]["pieces"][:3]:
        assert (tmp_path / item["file"]).read_bytes() == (CORPUS / item["file"]).read_bytes()


def test_narration_shape_and_determinism():
    a1, sr = voice.narrate(2.0, 5.0, 7.0, rng=np.random.default_rng(4))
    a2, _ = voice.narrate(2.0, 5.0, 7.0, rng=np.random.default_rng(4))
    a3, _ = voice.narrate(2.0, 5.0, 7.0, rng=np.random.default_rng(5))
    assert sr == 16000 and a1.dtype == np.float32 and a1.shape == (7 * 16000,)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)
    assert np.isfinite(a1).all() and np.abs(a1).max() < 1.0


@pytest.mark.parametrize("stress,expected", [("correct", {"this", "there"}), ("swap", {"take", "put it"}),
                                             ("none", set())])
def test_stressed_words_sit_on_the_events(stress, expected):
    grasp, release = 2.3, 5.6
    _, _, seg = voice.narrate(grasp, release, 8.0, voice="en-us+f3", rng=np.random.default_rng(1),
                              stress=stress, return_segments=True)
    assert {s["word"] for s in seg if s["stressed"]} == expected
    words = {s["word"]: s for s in seg}
    for word, event in (("this", grasp), ("there", release)):
        centre = (words[word]["start"] + words[word]["end"]) / 2
        assert centre == pytest.approx(event, abs=1e-3)
    order = [s["word"] for s in seg]
    assert order == list(voice.PHRASE_1 + voice.PHRASE_2)
    assert all(a["end"] <= b["start"] + 1e-9 for a, b in zip(seg, seg[1:]))


def _near_event(det, stress, t_event, grasp=2.5, release=6.0, dur=8.0, **heard):
    audio, sr = voice.narrate(grasp, release, dur, rng=np.random.default_rng(7), stress=stress)
    t, p = det.attention(audio, sr, **heard)
    near = (t > t_event - 0.15) & (t < t_event + 0.3)
    return p[near].mean(), p


def test_paper_detector_hears_the_stress_where_it_is():
    """The paper-structure detector (Eq. 2, uncalibrated) saturates: ~1 at the stress, ~0 elsewhere."""
    det = detector.paper_detector()
    for event in (2.5, 6.0):
        on, p = _near_event(det, "correct", event)
        off, p_none = _near_event(det, "none", event)
        assert on > 0.8 and off < 0.2
    assert p[:100].max() == 0.0           # leading silence: no bid
    assert p_none.max() < 0.5             # unstressed narration stays neutral


def test_default_detector_hears_the_stress_where_it_is():
    """The default (calibrated, speaker-normalised) detector, heard as the teaching loop hears the narration
    (running estimate primed with the voice's neutral sentences): p^S is high at the stressed words, clearly
    lower at the same place when nothing is stressed, and the unstressed narration's voiced windows are
    mostly below 0.5. (Its p^S is a calibrated probability, not saturated at 0 and 1 like Eq. 2's: the
    bounds below state that property, not the old detector's extremes.)"""
    det = detector.default_detector()
    heard = {"running": voice.listened_state(None, det.method)}
    for event in (2.5, 6.0):
        on, p = _near_event(det, "correct", event, **heard)
        off, p_none = _near_event(det, "none", event, **heard)
        assert on > STRESSED_FLOOR and off < on - ON_OFF_GAP
    assert p[:100].max() == 0.0           # leading silence: no bid
    voiced = p_none > 0                   # p^S = 0 only in windows without voice
    assert np.mean(p_none[voiced] > 0.5) < NEUTRAL_ABOVE_HALF


@pytest.mark.parametrize("args,msg", [
    ((5.0, 2.0, 8.0), "grasp_t < release_t"),
    ((1.0, 9.0, 8.0), "release_t <= duration"),
    ((1.0, 2.0, 0.5), "duration"),
    ((np.nan, 2.0, 8.0), "finite"),
    (("a", 2.0, 8.0), "numbers"),
])
def test_narrate_bad_times(args, msg):
    with pytest.raises(CuebenchError, match=msg):
        voice.narrate(*args)


def test_narrate_bad_voice_and_stress():
    with pytest.raises(CuebenchError, match="unknown voice"):
        voice.narrate(1.0, 2.0, 3.0, voice="klingon")
    with pytest.raises(CuebenchError, match="stress"):
        voice.narrate(1.0, 2.0, 3.0, stress="loud")


def test_events_near_the_start_are_cut_not_crashing():
    a, sr, seg = voice.narrate(0.05, 0.4, 1.0, return_segments=True)
    assert a.shape == (16000,) and seg[0]["start"] == 0.0


def test_listened_state_is_the_voice_neutral_sentences_streamed():
    """listened_state(voice) is what a stream holds after hearing that voice's neutral corpus sentences."""
    m = voice.manifest()
    files = [CORPUS / u["file"] for u in m["utterances"] if u["voice"] == "en-gb+m3" and u["label"] == "neutral"]
    assert len(files) == 3
    det = detector.default_detector()
    state = None
    for f in files:
        s = det.stream(running=state)
        s.push_features(*(lambda ft: (ft.f0, ft.energy))(prosody.extract(*prosody.read_wav(f), method=det.method)))
        state = s.running_state
    got = voice.listened_state("en-gb+m3", det.method)
    assert got[0] == state[0]
    np.testing.assert_allclose(got[1], state[1], rtol=1e-12)
    np.testing.assert_allclose(got[2], state[2], rtol=1e-12)
    with pytest.raises(CuebenchError, match="narration voice"):
        voice.listened_state("klingon")
