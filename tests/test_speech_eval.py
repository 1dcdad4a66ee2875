"""Leave-one-speaker-out evaluation (cuebench.sim.teacher.speech_eval) on a few real speakers."""
from __future__ import annotations

import numpy as np
import pytest
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher import real_corpus, speech_eval

SPEAKERS = ("allison", "carlo", "june")


@pytest.fixture(scope="module")
def small():
    items = [it for it in speech_eval.real_items(real_corpus.manifest()) if it.speaker in SPEAKERS]
    feats = speech_eval.extract_all(items, "ac")
    tracks = speech_eval.loso_tracks(items, feats, "speaker", "ac")
    return items, feats, tracks


def test_folds_never_test_enrolment_or_training_speakers(small):
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    for variant in ("speaker", "running"):
        keys = set(tracks[variant])
        assert {by_key[k].speaker for k in keys} == set(SPEAKERS)
        assert all(by_key[k].order >= speech_eval.ENROL for k in keys)
        want = {it.key for it in items if it.order >= speech_eval.ENROL}
        assert keys == want


def test_calibrated_detector_is_reliable_on_held_out_speakers(small):
    """Platt calibration fitted on the other speakers: on the held-out speakers' voiced windows the
    expected calibration error drops below 0.15 and below the uncalibrated (Eq. 2) error."""
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    per = {s: tracks["speaker"] for s in SPEAKERS}
    cal = speech_eval.assemble(per, True, by_key, SPEAKERS)
    raw = speech_eval.assemble(per, False, by_key, SPEAKERS)
    print("ECE calibrated", cal["reliability"]["ece"], "uncalibrated", raw["reliability"]["ece"])
    assert cal["reliability"]["ece"] < 0.15
    assert cal["reliability"]["ece"] < raw["reliability"]["ece"]
    for s in SPEAKERS:      # each speaker's calibration came from the others: refit and compare
        others = [k for k in tracks["speaker"] if by_key[k].speaker != s]
        want = prosody.fit_calibration(*speech_eval.window_data(tracks["speaker"], by_key, others))
        np.testing.assert_allclose(cal["calibration"][s], want)
    # the AUC of a calibrated score is the AUC on the LLR scale (the tracker choice relies on it)
    for s in SPEAKERS:
        mine = [k for k in tracks["speaker"] if by_key[k].speaker == s]
        assert cal["rows"][s]["auc"] == pytest.approx(speech_eval.llr_auc(tracks["speaker"], mine, by_key))


def test_metrics_match_their_definitions(small):
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    res = speech_eval.assemble({s: tracks["speaker"] for s in SPEAKERS}, True, by_key, SPEAKERS)
    sc = res["scores"]
    att = [k for k in sc if by_key[k].attentional]
    neu = [k for k in sc if not by_key[k].attentional]
    pooled = res["rows"]["pooled"]
    assert pooled["hits"] == pytest.approx(np.mean([sc[k] > 0.5 for k in att]))
    assert pooled["false_alarms"] == pytest.approx(np.mean([sc[k] > 0.5 for k in neu]))
    wins = sum((sc[a] > sc[n]) + 0.5 * (sc[a] == sc[n]) for a in att for n in neu)
    assert pooled["auc"] == pytest.approx(wins / (len(att) * len(neu)))


def test_speakers_without_test_utterances_are_refused(small):
    items, _, _ = small
    few = [it for it in items if it.speaker != "allison" or it.order < speech_eval.ENROL]
    with pytest.raises(CuebenchError, match="allison"):
        speech_eval.check_items(few)


def test_utterance_decision_is_fitted_on_the_other_speakers_only(small):
    """rows_decision: each held-out speaker's utterance probabilities come from a Platt fit of the
    90th-percentile window LLR on the other speakers' utterances; changing the held-out speaker's own
    tracks leaves the map unchanged, and within a speaker the AUC equals that of the 90th percentile."""
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    tr = tracks["running"]
    res = speech_eval.assemble({s: tr for s in SPEAKERS}, True, by_key, SPEAKERS)
    for s in SPEAKERS:
        others = [k for k in tr if by_key[k].speaker != s]
        a, b = prosody.fit_calibration(np.array([speech_eval.llr_score(tr[k]) for k in others]),
                                       np.array([by_key[k].attentional for k in others]))
        for k in (k for k in tr if by_key[k].speaker == s):
            want = 1.0 / (1.0 + np.exp(-(a * speech_eval.llr_score(tr[k]) + b)))
            assert res["scores_decision"][k] == pytest.approx(want)
        assert res["rows_decision"][s]["auc"] == pytest.approx(res["rows"][s]["auc"])
    dec = res["scores_decision"]
    neu = [k for k in dec if not by_key[k].attentional]
    assert res["rows_decision"]["pooled"]["false_alarms"] == pytest.approx(np.mean([dec[k] > 0.5 for k in neu]))


def test_frame_metrics_match_their_definitions(small):
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    tr = tracks["speaker"]
    res = speech_eval.assemble({s: tr for s in SPEAKERS}, True, by_key, SPEAKERS)
    for s in SPEAKERS:
        cal = res["calibration"][s]
        mine = [k for k in tr if by_key[k].speaker == s]
        p = {k: speech_eval.probabilities(*tr[k], cal)[tr[k][1] >= 3] for k in mine}
        neu = np.concatenate([p[k] for k in mine if not by_key[k].attentional])
        att = np.concatenate([p[k] for k in mine if by_key[k].attentional])
        row = res["rows"][s]
        assert row["frame_false_alarms"] == pytest.approx(np.mean(neu > 0.5))
        assert row["frame_hits"] == pytest.approx(np.mean(att > 0.5))
        assert row["n_neutral_frames"] == neu.size
        assert row["event_hits"] == pytest.approx(np.mean([np.any(p[k] > 0.5) for k in mine if by_key[k].attentional]))


def test_speaker_bootstrap_intervals(small):
    """Resampling speakers: the intervals hold the pooled value's range over speakers, and with every
    speaker's utterances identical they collapse onto the single value."""
    items, _, tracks = small
    by_key = {it.key: it for it in items}
    res = speech_eval.assemble({s: tracks["speaker"] for s in SPEAKERS}, True, by_key, SPEAKERS)
    iv = speech_eval.bootstrap(res["rows"], res["scores"], by_key, SPEAKERS, n_boot=300)
    fa = [res["rows"][s]["frame_false_alarms"] for s in SPEAKERS]
    assert min(fa) - 1e-12 <= iv["frame_false_alarms"][0] <= iv["frame_false_alarms"][1] <= max(fa) + 1e-12
    assert iv["auc"][0] <= iv["auc"][1] <= 1.0
    one = SPEAKERS[0]
    same = speech_eval.bootstrap(res["rows"], res["scores"], by_key, [one], n_boot=50)
    assert same["frame_false_alarms"] == pytest.approx([res["rows"][one]["frame_false_alarms"]] * 2)
    assert same["auc"] == pytest.approx([res["rows"][one]["auc"]] * 2)
    with pytest.raises(CuebenchError, match="no speakers"):
        speech_eval.bootstrap(res["rows"], res["scores"], by_key, [])


def test_leave_one_source_out_never_trains_on_the_tested_source(small, monkeypatch):
    items, feats, _ = small
    game = [it for it in speech_eval.real_items(real_corpus.manifest()) if it.speaker == "fillets_cs_big"]
    items, feats = items + game, {**feats, **speech_eval.extract_all(game, "ac")}
    seen = []
    real_train = speech_eval.train
    monkeypatch.setattr(speech_eval, "train", lambda trn, *a, **k: seen.append({it.source for it in trn})
                        or real_train(trn, *a, **k))
    tracks = speech_eval.loso_source_tracks(items, feats, "speaker", "ac", ["allison", "fillets_cs_big"])
    assert seen == [{"fillets"}, {"asterisk"}]           # folds in source order: asterisk out, then fillets out
    by_key = {it.key: it for it in items}
    assert {by_key[k].speaker for k in tracks["speaker"]} == {"allison", "fillets_cs_big"}
    with pytest.raises(CuebenchError, match="trains on a speaker it tests"):
        speech_eval.fold_tracks(items, feats, "speaker", "ac", [(["allison"], items)])
