"""``cuebench speech`` and ``cuebench train-speech``: outputs, conversions and clear errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.sim.teacher import voice
from cuebench.sim.workbench.cli import main
from scipy.io import wavfile

CORPUS = voice.CORPUS


@pytest.fixture(scope="module")
def narration(tmp_path_factory):
    path = tmp_path_factory.mktemp("wav") / "narr.wav"
    audio, sr = voice.narrate(1.8, 4.2, 5.5, rng=np.random.default_rng(0))
    wavfile.write(path, sr, (audio * 32767).astype(np.int16))
    return path, audio


def _csv(path):
    lines = Path(path).read_text().splitlines()
    return lines[0], np.loadtxt(path, delimiter=",", skiprows=1)


def test_speech_csv_and_plot(tmp_path, narration, capsys):
    path, _ = narration
    assert main(["speech", str(path), "--csv", str(tmp_path / "o.csv"), "--plot", str(tmp_path / "o.png")]) == 0
    header, table = _csv(tmp_path / "o.csv")
    assert header == "time,f0,energy,p_attention"
    t, f0, e, p = table.T
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-6)
    assert ((p >= 0) & (p <= 1)).all() and (f0 >= 0).all()
    # higher at THIS (1.8 s) than over the voiced frames far from both stressed words. A fresh espeak voice
    # heard with no baseline of its speaker is a weak case for the detector trained on recorded voices: about
    # 0.7 at THIS and 0.5 on average elsewhere, so only the ordering and a 0.6 floor are asserted. Nothing
    # before the first voiced frame (the leading silence is no bid).
    far = (np.abs(t - 1.8) > 0.75) & (np.abs(t - 4.2) > 0.75) & (f0 > 0)
    at_this = p[(t > 1.7) & (t < 2.1)].mean()
    assert at_this > 0.6 and at_this > p[far].mean() + 0.1 and p[t < t[f0 > 0][0]].max() == 0.0
    assert (tmp_path / "o.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "max p_attention" in capsys.readouterr().out
    assert sorted(x.name for x in tmp_path.iterdir()) == ["o.csv", "o.png"]  # no temporaries left


def test_stereo_and_other_rates_are_converted(tmp_path, narration):
    path, audio = narration
    main(["speech", str(path), "--csv", str(tmp_path / "mono.csv")])
    stereo = tmp_path / "stereo.wav"
    pcm = (audio * 32767).astype(np.int16)
    wavfile.write(stereo, 16000, np.column_stack([pcm, pcm]))
    assert main(["speech", str(stereo), "--csv", str(tmp_path / "stereo.csv")]) == 0
    np.testing.assert_allclose(_csv(tmp_path / "stereo.csv")[1], _csv(tmp_path / "mono.csv")[1])
    from scipy.signal import resample_poly
    hi = tmp_path / "44k.wav"
    wavfile.write(hi, 44100, resample_poly(audio, 441, 160).astype(np.float32))
    assert main(["speech", str(hi), "--csv", str(tmp_path / "44k.csv")]) == 0
    a, b = _csv(tmp_path / "44k.csv")[1], _csv(tmp_path / "mono.csv")[1]
    n = min(len(a), len(b))
    assert np.mean(np.abs(a[:n, 3] - b[:n, 3]) < 0.1) > 0.9


def _bad_files(tmp):
    files = {}
    files["missing"] = (tmp / "nope.wav", "no such file")
    (tmp / "garbage.wav").write_bytes(b"RIFF this is not a wave file at all")
    files["garbage"] = (tmp / "garbage.wav", "unreadable")
    wavfile.write(tmp / "empty.wav", 16000, np.zeros(0, np.int16))
    files["empty"] = (tmp / "empty.wav", "empty")
    wavfile.write(tmp / "silent.wav", 16000, np.zeros(16000, np.int16))
    files["silent"] = (tmp / "silent.wav", "silent")
    wavfile.write(tmp / "short.wav", 16000, (np.random.default_rng(0).normal(0, 0.1, 300) * 3e4).astype(np.int16))
    files["short"] = (tmp / "short.wav", "too short")
    wavfile.write(tmp / "odd.wav", 2000, (np.random.default_rng(0).normal(0, 0.1, 4000) * 3e4).astype(np.int16))
    files["odd rate"] = (tmp / "odd.wav", "sampling rate")
    nan = np.full(16000, np.nan, np.float32)
    wavfile.write(tmp / "nan.wav", 16000, nan)
    files["nan"] = (tmp / "nan.wav", "NaN")
    return files


@pytest.mark.parametrize("case", ["missing", "garbage", "empty", "silent", "short", "odd rate", "nan"])
def test_bad_wavs_give_one_line_errors(tmp_path, case, capsys):
    path, msg = _bad_files(tmp_path)[case]
    out = tmp_path / "out"
    out.mkdir()
    assert main(["speech", str(path), "--csv", str(out / "o.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cuebench: error:") and msg in err and "\n" not in err
    assert list(out.iterdir()) == []


def test_train_speech_roundtrip(tmp_path, narration, capsys):
    out = tmp_path / "mine.npz"
    args = ["train-speech", str(CORPUS / "train" / "attentional"), str(CORPUS / "train" / "neutral"),
            "--out", str(out), "--method", "shr"]
    assert main(args) == 0
    det = SpeechDetector.load(out)
    assert det.method == "shr" and det.n_states == 3
    assert main(["speech", str(narration[0]), "--model", str(out), "--csv", str(tmp_path / "o.csv")]) == 0
    assert _csv(tmp_path / "o.csv")[1].shape[1] == 4


@pytest.mark.parametrize("args,msg", [
    (["train-speech", "/nonexistent", "/nonexistent", "--out", "x.npz"], "not a directory"),
    (["train-speech", ".", ".", "--out", "x.pkl"], "must end in .npz"),
])
def test_train_speech_bad_input(tmp_path, args, msg, capsys):
    assert main(args) == 2
    assert msg in capsys.readouterr().err


def test_train_speech_empty_folder(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    assert main(["train-speech", str(tmp_path / "a"), str(CORPUS / "train" / "neutral"),
                 "--out", str(tmp_path / "x.npz")]) == 2
    assert "no .wav files" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_speech_bad_model_file(tmp_path, narration, capsys):
    bogus = tmp_path / "bogus.npz"
    bogus.write_bytes(b"not a zip")
    assert main(["speech", str(narration[0]), "--model", str(bogus)]) == 2
    assert "not a speech detector" in capsys.readouterr().err


def test_enrolment_with_the_default_detector(tmp_path):
    """--enrol: neutral recordings of the speaker as the baseline; the attentional twin then scores
    above its neutral version for every tested pair."""
    from cuebench.sim.teacher import detector, real_corpus
    model = detector.ensure_default_detector()
    files = [f for f in real_corpus.manifest()["files"] if f["speaker"] == "carlo"]
    enrol = [f["path"] for f in files if f["label"] == "neutral"][:2]
    q90 = {}
    for f in files[4:8]:
        out = tmp_path / f"{f['id']}_{f['label']}.csv"
        assert main(["speech", f["path"], "--model", str(model), "--enrol", *enrol, "--csv", str(out)]) == 0
        q90[(f["id"], f["label"])] = np.quantile(_csv(out)[1][:, 3], 0.9)
    for uid in {k[0] for k in q90}:
        assert q90[(uid, "attentional")] > q90[(uid, "neutral")]


def test_enrolment_needs_a_speaker_normalised_detector(tmp_path, narration, capsys):
    from cuebench.sim.teacher import detector
    path, _ = narration
    paper = detector.ensure_paper_detector()          # per-utterance normalisation
    capsys.readouterr()                               # its build line, on a fresh machine
    assert main(["speech", str(path), "--model", str(paper), "--enrol", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cuebench: error:") and "speaker-normalised" in err and len(err.strip().splitlines()) == 1
