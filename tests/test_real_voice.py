"""The teacher's real voice (``--voice real``): a held-out corpus speaker, stressed by PSOLA at the events."""
from __future__ import annotations

import numpy as np
import parselmouth
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.sim.teacher import real_corpus, real_voice
from cuebench.sim.teacher.cues import annotate
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.detector import ensure_default_detector

SR = real_voice.SR
GRASP, RELEASE, DURATION = 2.1, 5.4, 8.0


def _narration(stress, seed=3, voice=None):
    return real_voice.narrate(GRASP, RELEASE, DURATION, voice=voice, rng=np.random.default_rng(seed), stress=stress,
                              return_segments=True)


def _raise_semitones(audio, word, flat, plain) -> float:
    """Median pitch difference (semitones, Praat AC) between ``word`` of ``audio`` and ``plain`` of ``flat``,
    compared at the same relative positions within each (the stressed word is lengthened uniformly)."""
    def track(x):
        pitch = parselmouth.Sound(x.astype(float), sampling_frequency=SR).to_pitch_ac(
            time_step=0.005, pitch_floor=75.0, pitch_ceiling=600.0)
        return pitch.xs(), pitch.selected_array["frequency"]
    r = np.linspace(0.1, 0.9, 33)
    (ts, fs), (tp, fp) = track(audio), track(flat)
    def at(t, times, f0):   # the nearest frame's f0 (0 where unvoiced)
        return f0[np.clip(np.rint((t - times[0]) / 0.005).astype(int), 0, f0.size - 1)]
    a = at(word["start"] + r * (word["end"] - word["start"]), ts, fs)
    b = at(plain["start"] + r * (plain["end"] - plain["start"]), tp, fp)
    ok = (a > 0) & (b > 0)
    assert ok.sum() > 10
    return float(np.median(12 * np.log2(a[ok] / b[ok])))


def _level_db(audio, a, b):
    x = audio[int(a * SR): int(b * SR)].astype(float)
    return 10 * np.log10(np.mean(x ** 2))


def test_the_narration_speakers_follow_their_rule_and_are_held_out():
    sel = real_corpus.load_selection()
    assert real_corpus.NARRATION_SPEAKERS == real_corpus.narration_speakers(sel)
    by = {it["speaker"]: it for it in sel["utterances"]}
    assert {by[s]["sex"] for s in real_corpus.NARRATION_SPEAKERS} == {"m", "f"}
    for s in real_corpus.NARRATION_SPEAKERS:
        assert by[s]["split"] == "heldout" and s not in real_corpus.DEVELOPMENT


def test_the_default_detector_never_heard_the_narration_speakers():
    meta = SpeechDetector.load_meta(ensure_default_detector())
    heard = set(meta["speakers"])
    assert heard and not heard & set(real_corpus.NARRATION_SPEAKERS)
    others = {it["speaker"] for it in real_corpus.load_selection()["utterances"]} - set(real_corpus.NARRATION_SPEAKERS)
    assert others <= heard    # the filter leaves out those two only


@pytest.mark.parametrize("voice", real_corpus.NARRATION_SPEAKERS)
def test_the_stress_lies_at_the_grasp_and_release_times(voice):
    audio, sr, segs = _narration("correct", voice=voice)
    flat, _, flat_segs = _narration("none", voice=voice)
    assert sr == SR and audio.shape == flat.shape == (int(DURATION * SR),) and audio.dtype == np.float32
    stressed = [s for s in segs if s["stressed"]]
    assert len(stressed) == 2 and not any(s["stressed"] for s in flat_segs)
    for s, event in zip(stressed, (GRASP, RELEASE)):
        assert (s["start"] + s["end"]) / 2 == pytest.approx(event, abs=2e-3)
        # the same word unstressed (same draws): pitch up by STRESS's semitones, louder by its gain
        plain = min((f for f in flat_segs), key=lambda f: abs((f["start"] + f["end"]) / 2 - event))
        assert (plain["start"] + plain["end"]) / 2 == pytest.approx(event, abs=2e-3)
        assert _raise_semitones(audio, s, flat, plain) == pytest.approx(real_voice.STRESS["shift_st"], abs=1.0)
        # louder: the gain less what PSOLA's raised, lengthened periods lose (a few dB at most)
        gain = _level_db(audio, s["start"], s["end"]) - _level_db(flat, plain["start"], plain["end"])
        assert real_voice.STRESS["gain_db"] / 2 < gain < real_voice.STRESS["gain_db"] + 1.0
        assert (s["end"] - s["start"]) / (plain["end"] - plain["start"]) == pytest.approx(
            1 + real_voice.STRESS["slower"], abs=0.05)


def test_swap_stresses_the_word_before_each_event_and_keeps_the_events_flat():
    _, _, segs = _narration("swap")
    for event in (GRASP, RELEASE):
        at = min(segs, key=lambda s: abs((s["start"] + s["end"]) / 2 - event))
        assert not at["stressed"] and (at["start"] + at["end"]) / 2 == pytest.approx(event, abs=2e-3)
        before = max((s for s in segs if s["end"] <= at["start"] + 1e-9), key=lambda s: s["end"])
        assert before["stressed"] and at["start"] - before["end"] < 0.5


def test_same_seed_same_audio():
    a, _, sa = _narration("correct", seed=11)
    b, _, sb = _narration("correct", seed=11)
    c, _, _ = _narration("correct", seed=12)
    np.testing.assert_array_equal(a, b)
    assert sa == sb and not np.array_equal(a, c)


def test_a_set_heard_in_the_real_voice_records_it_and_repeats():
    ds = Teacher("expert", seed=4).demo_set(2)
    one = annotate(ds, seed=9, cues=("speech",), teacher_voice="real")
    two = annotate(ds.assign_attrs(voice="real"), seed=9, cues=("speech",))   # the set's own voice
    np.testing.assert_array_equal(one["p_speech"].values, two["p_speech"].values)
    assert one.attrs["voice"] == "real" and one.attrs["narration_speaker"] == real_voice.session_speaker(9)
    espeak = annotate(ds, seed=9, cues=("speech",))
    assert espeak.attrs["voice"] == "espeak" and "narration_speaker" not in espeak.attrs
    assert not np.array_equal(espeak["p_speech"].values, one["p_speech"].values)
    assert {real_voice.session_speaker(s) for s in range(20)} == set(real_corpus.NARRATION_SPEAKERS)


def test_bad_voices_are_refused():
    for bad in ("Real", "robot", 3):
        with pytest.raises(CuebenchError, match="voice: expected one of espeak, real"):
            real_voice.check_voice(bad)
    assert real_voice.check_voice(None) == "espeak"
    with pytest.raises(CuebenchError, match="unknown speaker 'allison'"):
        real_voice.narrate(1.0, 2.0, 3.0, voice="allison")
    with pytest.raises(CuebenchError, match="grasp_t < release_t"):
        real_voice.narrate(2.0, 1.0, 3.0)
    with pytest.raises(CuebenchError, match="voice: expected one of"):
        annotate(Teacher("expert", seed=4).demo_set(2), cues=("speech",), teacher_voice="robot")


@pytest.mark.parametrize("argv", [
    ["demos", "--voice", "robot", "--out", "{tmp}/o.nc"],
    ["experiment", "--voice", "Real", "--out", "{tmp}/o.nc"],
])
def test_cli_bad_voice_is_one_line_exit_2(tmp_path, capsys, argv):
    from cuebench.sim.workbench.cli import main

    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error: argument --voice: invalid choice")
    assert list(tmp_path.iterdir()) == []


def test_cli_demos_records_the_voice_and_cues_hear_it(tmp_path, capsys):
    from cuebench.models.common.data import load_demo_set
    from cuebench.sim.workbench.cli import main

    raw, cued = tmp_path / "set.nc", tmp_path / "cued.nc"
    assert main(["demos", "--n", "2", "--voice", "real", "--out", str(raw)]) == 0
    assert "real voice" in capsys.readouterr().out
    assert load_demo_set(raw).attrs["voice"] == "real"
    assert main(["cues", str(raw), "--cues", "speech", "--out", str(cued)]) == 0
    out = load_demo_set(cued)
    assert out.attrs["voice"] == "real" and out.attrs["narration_speaker"] in real_corpus.NARRATION_SPEAKERS


def test_the_experiment_records_its_sessions_voice():
    from cuebench.sim.loop.experiment import run_experiment
    from cuebench.sim.loop.protocol import condition

    ds = run_experiment("naive", 2, [condition("none")], [11, 12], 1, voice="real")
    assert ds.attrs["voice"] == "real"
    with pytest.raises(CuebenchError, match="voice: expected one of"):
        run_experiment("naive", 2, [condition("none")], [11, 12], 1, voice="human")


def _outcomes(conditions, sessions, seed):
    rng = np.random.default_rng(seed)
    C, S, M = len(conditions), len(sessions), 3
    dims = ("condition", "session", "situation")
    import xarray as xr
    place = np.random.default_rng(0)   # the same situations for every run
    return xr.Dataset(
        {"success": (dims, rng.integers(0, 2, (C, S, M)).astype(np.int8)),
         "grasp_error": (dims, rng.random((C, S, M))), "drop_error": (dims, rng.random((C, S, M))),
         "cylinder": (("session", "situation", "space"), place.random((S, M, 3))),
         "cube": (("session", "situation", "space"), place.random((S, M, 3))),
         "cylinder_yaw": (("session", "situation"), place.random((S, M))),
         "cube_yaw": (("session", "situation"), place.random((S, M))),
         "demo_cylinder": (("session", "demo", "space"), place.random((S, 2, 3))),
         "demo_cube": (("session", "demo", "space"), place.random((S, 2, 3))),
         "demo_cube_yaw": (("session", "demo"), place.random((S, 2)))},
        coords={"condition": list(conditions), "session": np.asarray(sessions), "situation": np.arange(M)},
        attrs={"teacher": "naive", "demos": 2, "base_seed": 1, "package_version": "x", "preparation_cpu_s": 1.0,
               "episodes_cpu_s": 2.0})


def test_the_voice_experiment_pairs_the_real_run_with_the_naive_one():
    from cuebench.sim.loop.voice_experiment import CONDITIONS, paired

    naive = _outcomes(["none", "alpha", "bayes"], [7, 8, 9], seed=1)
    real = _outcomes(["bayes"], [7, 8, 9], seed=2)
    out = paired(naive, real)
    assert list(out["condition"].values) == list(CONDITIONS)
    for cond, src, name in (("none", naive, "none"), ("bayes-espeak", naive, "bayes"), ("bayes-real", real, "bayes")):
        for v in ("success", "grasp_error", "drop_error"):
            np.testing.assert_array_equal(out[v].sel(condition=cond).values, src[v].sel(condition=name).values)
    moved = real.copy(deep=True)
    moved["cube"].values[0, 0, 0] += 0.01
    with pytest.raises(CuebenchError, match="cube differs"):
        paired(naive, moved)
    with pytest.raises(CuebenchError, match="not among"):
        paired(naive, _outcomes(["bayes"], [7, 10, 9], seed=2).assign_coords(session=[7, 10, 9]))
