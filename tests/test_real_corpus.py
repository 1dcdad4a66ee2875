"""The real-voice corpus (cuebench.sim.teacher.real_corpus): selection, deterministic build, resynthesis."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher import real_corpus as rc
from cuebench.sim.teacher import word_stress


@pytest.fixture(scope="module")
def selection():
    return rc.load_selection()


def _subset(selection, n_per_speaker=1, speakers=("allison", "carlo", "codec2_vk5qi", "fillets_nl_big")):
    out, seen = [], {}
    for it in selection["utterances"]:
        if it["speaker"] in speakers and seen.get(it["speaker"], 0) < n_per_speaker:
            seen[it["speaker"]] = seen.get(it["speaker"], 0) + 1
            out.append(it)
    return {**selection, "utterances": out}


def test_selection_groups_by_speaker_not_language(selection):
    u = selection["utterances"]
    allison = {x["language"] for x in u if x["speaker"] == "allison"}
    assert allison == {"en", "es"}                      # en_US and es_MX are one woman
    assert {x["speaker"] for x in u if x["language"] == "fr"} == {"june"}
    assert {x["sex"] for x in u if x["speaker"] == "carlo"} == {"m"}
    assert all(not any(bad in x["source"] for bad in ("pocketsphinx", "alsa")) for x in u)
    ev = {x["speaker"] for x in u if x["role"] == "evaluation"}
    assert len(ev) >= 12
    for s in ev:
        assert 3 <= sum(x["speaker"] == s for x in u) <= rc.PER_SPEAKER
    assert len({x["id"] for x in u}) == len(u)


def test_corpus_covers_speakers_languages_sexes_conditions(selection):
    u = selection["utterances"]
    speakers = {x["speaker"]: x for x in u}
    assert len(speakers) >= 20
    assert len({x["language"] for x in u}) >= 4
    assert {x["sex"] for x in speakers.values()} == {"f", "m"}
    assert {x["source_set"] for x in u} == {"asterisk", "codec2", "fillets"}
    rates = {rc.read_source(x["source"], x["start"], x["start"] + 0.1)[1] for x in speakers.values()}
    assert {8000, 16000, 22050} <= rates
    for x in u:   # every label says how it was obtained; an f0-based sex says it is an estimate
        assert all(x[k] for k in ("speaker_source", "language_source", "sex_source"))
        assert x["sex"] in ("f", "m", "unknown")
        assert "folder name" in x["sex_source"] or x["sex_source"].startswith("estimated")
        assert ("pocketsphinx" not in x["source"]) and ("/alsa" not in x["source"])
    dev = {x["speaker"] for x in u if x["split"] == "development"}
    assert dev == set(rc.DEVELOPMENT) and dev <= {x["speaker"] for x in u if x["role"] == "evaluation"}
    assert {x["source_set"] for x in u if x["split"] == "development"} == {"asterisk", "codec2", "fillets"}
    # one speaker of the game is one character: the dialog script gives every chosen line that font
    lines = {s: set(rc.fillets_lines(*spec)) for s, spec in rc.FILLETS_SPEAKERS.items()}
    for x in u:
        if x["source_set"] == "fillets":
            assert Path(x["source"]) in lines[x["speaker"]]


def test_selection_is_regenerated_exactly(selection):
    """The committed selection is what ``--select`` makes from the installed packages."""
    assert rc.select() == selection


def test_build_is_deterministic_and_manifest_complete(tmp_path, selection):
    sub = _subset(selection)
    m1 = rc.build(tmp_path / "a", sub)
    m2 = rc.build(tmp_path / "b", sub)
    assert m1 == m2
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()
    for f in m1["files"]:
        assert (tmp_path / "a" / f["file"]).read_bytes() == (tmp_path / "b" / f["file"]).read_bytes()
        for key in ("speaker", "language", "sex", "rate", "source_rate", "source", "label"):
            assert f[key] not in (None, "")
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["files"] == m1["files"]
    assert len(m1["files"]) == 2 * len(sub["utterances"])
    for f in m1["files"]:
        if f["label"] == "attentional":
            for k, (lo, hi) in rc.BID_RANGES.items():
                assert lo <= f["manipulation"][k] <= hi
    assert not (tmp_path / "a.partial").exists()


def _tracks(x, sr):
    f = prosody.extract(x, sr)
    return f.f0, f.energy, f.voiced


def test_identity_resynthesis_keeps_pitch_and_energy(selection):
    """Tolerance: voicing agrees on >= 90 % of frames; on frames voiced in both the pitch differs by a
    median <= 0.15 semitone (95th percentile <= 1 st); energy on voiced frames by a median <= 0.4 dB
    (95th percentile <= 1.5 dB)."""
    for it in _subset(selection, 1, ("allison", "june", "carlo", "codec2_ve9qrp"))["utterances"]:
        x, sr = rc.read_source(it["source"], it["start"], it["end"])
        y = rc.resynthesize(x, sr, 150.0)
        f0a, ea, va = _tracks(x, sr)
        f0b, eb, vb = _tracks(y, sr)
        n = min(f0a.size, f0b.size)
        assert abs(f0a.size - f0b.size) <= 1
        assert np.mean(va[:n] == vb[:n]) >= 0.9
        both = va[:n] & vb[:n]
        dst = np.abs(12 * np.log2(f0b[:n][both] / f0a[:n][both]))
        de = np.abs(eb[:n] - ea[:n])[va[:n]]
        assert np.median(dst) <= 0.15 and np.quantile(dst, 0.95) <= 1.0, it["id"]
        assert np.median(de) <= 0.4 and np.quantile(de, 0.95) <= 1.5, it["id"]


def test_bid_moves_pitch_duration_and_level_as_drawn(selection):
    it = _subset(selection, 1, ("june",))["utterances"][0]
    x, sr = rc.read_source(it["source"], it["start"], it["end"])
    med = 200.0
    bid = {"shift_st": 5.0, "range_factor": 1.0, "slower": 0.2, "gain_db": 6.0}
    y = rc.resynthesize(x, sr, med, **bid)
    ya = rc.resynthesize(x, sr, med)
    assert y.size / ya.size == pytest.approx(1.2, abs=0.02)
    f0a, ea, va = _tracks(ya, sr)
    f0b, eb, vb = _tracks(y, sr)
    shift = np.median(12 * np.log2(f0b[vb])) - np.median(12 * np.log2(f0a[va]))
    assert shift == pytest.approx(5.0, abs=0.5)
    assert np.median(eb[vb]) - np.median(ea[va]) == pytest.approx(6.0, abs=1.0)
    # range expansion around the median: excursions grow by the factor
    z = rc.resynthesize(x, sr, med, range_factor=2.0)
    f0z, _, vz = _tracks(z, sr)
    iqr = lambda f: np.subtract(*np.quantile(12 * np.log2(f), [0.9, 0.1]))
    assert iqr(f0z[vz]) / iqr(f0a[va]) == pytest.approx(2.0, rel=0.25)


def test_bad_inputs(tmp_path):
    with pytest.raises(CuebenchError, match="missing source"):
        rc.read_source(tmp_path / "nope.wav")
    with pytest.raises(CuebenchError, match="median f0"):
        rc.resynthesize(np.zeros(8000), 8000, -1.0)
    with pytest.raises(CuebenchError, match="selection"):
        rc.load_selection(tmp_path / "none.json")


def test_word_emphasis_changes_the_word_only(selection):
    """Word-level stress on [0.5, 0.8] s of a June prompt: pitch +5 st and level +6 dB inside the
    (moved) word, the word 30 % longer, the rest as the identity resynthesis (tolerances: median
    shift within 0.7 st inside; outside, more than 0.1 s from the word, within 0.5 st: Praat's
    tracker is still pulled a few tenths of a semitone by the raised word next to it; level within 1.5 dB)."""
    it = _subset(selection, 1, ("june",))["utterances"][0]
    x, sr = rc.read_source(it["source"], it["start"], it["end"])
    start, end, ramp = 0.5, 0.8, 0.02
    y, (a, b) = word_stress.emphasise_word(x, sr, 200.0, start, end, shift_st=5.0, slower=0.3, gain_db=6.0, ramp=ramp)
    ref = rc.resynthesize(x, sr, 200.0)
    assert y.size / sr - ref.size / sr == pytest.approx(0.3 * (end - start + ramp), abs=0.015)
    assert b - a == pytest.approx(1.3 * (end - start)) and a == pytest.approx(start + 0.3 * ramp / 2)
    tr, fr = prosody.pitch(ref, sr)
    ty, fy = prosody.pitch(y, sr)
    _, er = prosody.energy(ref, sr)
    _, ey = prosody.energy(y, sr)
    to_input = np.interp(ty, [0, a, b, ty[-1] + 10], [0, start, end, ty[-1] + 10 - (b - a - (end - start)) - (a - start)])

    def shift(sel):
        j = np.clip(np.round(to_input[sel] / prosody.STEP).astype(int), 0, tr.size - 1)
        ok = (fy[sel] > 0) & (fr[j] > 0)
        return (np.median(12 * np.log2(fy[sel][ok] / fr[j][ok])), np.median(ey[sel][ok] - er[j][ok]), ok.sum())

    inside = (ty > a + 0.03) & (ty < b - 0.03)
    outside = (ty < start - ramp - 0.1) | (ty > b + ramp + 0.1)
    st_in, db_in, n_in = shift(inside)
    st_out, db_out, n_out = shift(outside)
    assert n_in >= 10 and n_out >= 20
    assert st_in == pytest.approx(5.0, abs=0.7) and db_in == pytest.approx(6.0, abs=1.5)
    assert abs(st_out) <= 0.5 and abs(db_out) <= 1.5
    with pytest.raises(CuebenchError, match="must lie within"):
        word_stress.emphasise_word(x, sr, 200.0, 0.0, 0.3)


def test_stress_labels_from_the_word_time():
    t = np.arange(300) / 100                      # interval edges off the 10 ms grid: no ties
    near, far = word_stress.stress_labels(t, (1.005, 1.405), 0.5)
    assert not np.any(near & far)
    k = np.arange(300)
    np.testing.assert_array_equal(near, (k >= 101) & (k <= 190))
    np.testing.assert_array_equal(far, (k <= 50) | (k >= 191))
    with pytest.raises(CuebenchError, match="interval"):
        word_stress.stress_labels(t, (1.0, 1.0), 0.5)
