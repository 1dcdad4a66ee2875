"""Speech detectors as derived data: the default (real voices, speaker-normalised, calibrated) and the paper's.

``speech_detector.npz`` (:data:`DETECTOR`, the default used by ``cuebench
speech``, ``cuebench cues``, the cue annotation and the teaching loop) holds
the two 3-state HMMs of Table III trained on every speaker of the real-voice
corpus (:mod:`cuebench.sim.teacher.real_corpus`, both classes) plus the
espeak-ng training corpus, with

* speaker normalisation (``norm="speaker"``): each training speaker's frames
  as z-scores against its neutral utterances; a recording analysed without an
  enrolment is normalised by the causal running estimate of its speaker's
  baseline (:meth:`cuebench.models.cues.prosody.StreamingDetector.normalise`),
  which a listener who has heard the speaker before continues
  (``attention(..., running=...)``; the narration of the teaching loop is
  heard that way, :func:`cuebench.sim.teacher.voice.listened_state`);
* the calibration ``(a, b)`` of the window log-likelihood ratio, a Platt fit
  on the out-of-fold windows of a leave-one-speaker-out run in which each
  held-out speaker is heard with that running estimate carried over its
  speech so far (:func:`primed_tracks`; :data:`CALIBRATION`,
  ``speech_calibration.json``);
* the pitch tracker :data:`METHOD` (SHR; study 03 says whether its development
  speakers choose the same, :func:`cuebench.sim.teacher.speech_eval.evaluate`, and
  the comment at :data:`METHOD` why the default may differ).

``speech_detector_paper.npz`` (:data:`PAPER_DETECTOR`, ``cuebench speech
--model data/processed/speech_detector_paper.npz``) is the paper-structure
baseline: Table III trained on ``raw/speech/train`` by
:func:`cuebench.models.cues.prosody.train_detector`, per-utterance normalisation,
Eq. 2 uncalibrated (the baseline row of study 03).

All files are keyed by their inputs (:mod:`cuebench.sim.derived`): the corpora
(the real corpus by its selection, parameters and code), the training
parameters and the prosody code; the default detector file records the key
of the corpus it was trained on (``manifest_sha256`` in its metadata).
"""
from __future__ import annotations

import json
from pathlib import Path

from cuebench.models.cues import prosody
from cuebench.models.common.io import write_json
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.sim.derived import Derived, ensure, file_digest, source_digest
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher import real_corpus, speech_eval

# pitch tracker of the real-voice detector: Sun's SHR. Study 03's development speakers choose Praat SHS
# (speech_eval.evaluate's "tracker", by pooled AUC; within each of them all three trackers separate the classes
# perfectly), but trained on the recorded corpus with SHS the detector loses most of the contrast between the
# stressed and unstressed words of the espeak narration the teaching loop hears (tests/test_voice.py,
# tests/test_cues.py); study 03's held-out numbers are those of the development choice
METHOD = "shr"
RANDOM_STATE = speech_eval.RANDOM_STATE
_CODE = ["models/cues/prosody.py", "models/cues/shr.py", "models/kernels/window_forward.py", "sim/teacher/detector.py",
         "sim/teacher/speech_eval.py"]


def _corpus_inputs() -> dict:
    return {"real_corpus": real_corpus.REAL_CORPUS.key()["sha256"],
            "espeak_manifest": file_digest(raw_dir("speech", "manifest.json")), "method": METHOD,
            "narration_speakers": list(real_corpus.NARRATION_SPEAKERS), "random_state": RANDOM_STATE,
            "n_iter": speech_eval.N_ITER, "enrol": speech_eval.ENROL,
            "code_sha256": source_digest(_CODE)}


def _items_and_features():
    items = speech_eval.real_items(real_corpus.manifest()) + speech_eval.espeak_items()
    items = [it for it in items if it.speaker not in real_corpus.NARRATION_SPEAKERS]   # the teacher's real voices
    return items, speech_eval.extract_all(items, METHOD)


def primed_tracks(items, feats) -> dict:
    """Out-of-fold LLR tracks of every evaluation speaker's test utterances, heard with the running
    speaker estimate carried over that speaker's speech so far (its enrolment utterances, then its test
    utterances in corpus order): how the narration of a demonstration is heard by a robot that has
    listened to this teacher, and the ``running`` variant of :func:`cuebench.sim.teacher.speech_eval.loso_tracks`."""
    tracks = {}
    for s in sorted({it.speaker for it in items if it.role == "evaluation"}):
        trn = [it for it in items if it.speaker != s]
        det = speech_eval.train(trn, feats, "speaker", METHOD, speech_eval.references(trn, feats))
        tracks.update(speech_eval.test_speaker(det, items, feats, s, running=True))
    return tracks


def _build_calibration(path: Path) -> None:
    items, feats = _items_and_features()
    tracks = primed_tracks(items, feats)
    by_key = {it.key: it for it in items}
    a, b = prosody.fit_calibration(*speech_eval.window_data(tracks, by_key, sorted(tracks)))
    write_json({"method": METHOD, "calibration": [a, b], "n_utterances": len(tracks),
                "source": "Platt fit on out-of-fold windows, leave-one-speaker-out, each held-out speaker "
                          "heard with the running speaker estimate carried over its speech so far"}, path)


def _check_calibration(path: Path) -> None:
    a, _ = json.loads(Path(path).read_text())["calibration"]
    if not a > 0:
        raise ValueError("calibration slope must be positive")


CALIBRATION = Derived("speech_calibration", "speech_calibration.json", build=_build_calibration,
                      inputs=_corpus_inputs, check=_check_calibration, needs=("real_speech",), expected_s=75,
                      description="calibration (a, b) of the default speech detector's window log-likelihood "
                                  "ratio (leave-one-speaker-out)")


def _inputs() -> dict:
    return {**_corpus_inputs(), "calibration": CALIBRATION.key()["sha256"]}


def _build(path: Path) -> None:
    cal = json.loads(ensure(CALIBRATION).read_text())["calibration"]
    items, feats = _items_and_features()
    det = speech_eval.train(items, feats, "speaker", METHOD, speech_eval.references(items, feats))
    det.with_calibration(cal).save(path, manifest_sha256=real_corpus.REAL_CORPUS.key()["sha256"],
                                   speakers=sorted({it.speaker for it in items}))


DETECTOR = Derived("speech_detector", "speech_detector.npz", build=_build, inputs=_inputs,
                   check=lambda p: SpeechDetector.load(p), needs=("real_speech", "speech_calibration"),
                   expected_s=19,
                   description="default speech detector (Table III HMMs, speaker-normalised, calibrated) "
                               "trained on the real-voice corpus and raw/speech")


def ensure_default_detector(path=None, force: bool = False) -> Path:
    """Build the default detector if missing, stale or unreadable; its path."""
    return ensure(DETECTOR, path, force=force)


def default_detector(path=None) -> SpeechDetector:
    """The default detector (built first when needed)."""
    return SpeechDetector.load(ensure_default_detector(path))


# ----------------------------------------------------------------------------- the paper-structure baseline

PAPER_METHOD = "ac"


def _paper_inputs() -> dict:
    corpus = raw_dir("speech")
    return {"manifest_sha256": file_digest(corpus / "manifest.json"), "method": PAPER_METHOD,
            "random_state": RANDOM_STATE,
            "code_sha256": source_digest(["models/cues/prosody.py", "models/cues/shr.py", "sim/teacher/detector.py"])}


def _paper_build(path: Path) -> None:
    corpus = raw_dir("speech")
    det = prosody.train_detector(corpus / "train" / "attentional", corpus / "train" / "neutral",
                                 method=PAPER_METHOD, random_state=RANDOM_STATE)
    det.save(path)


PAPER_DETECTOR = Derived("speech_detector_paper", "speech_detector_paper.npz", build=_paper_build,
                         inputs=_paper_inputs, check=lambda p: SpeechDetector.load(p),
                         description="paper-structure speech detector (Table III HMMs of attentional / neutral "
                                     "pitch and energy, per-utterance normalisation, Eq. 2) trained on raw/speech")


def ensure_paper_detector(path=None, force: bool = False) -> Path:
    """Build the paper-structure detector if missing, stale or unreadable; its path."""
    return ensure(PAPER_DETECTOR, path, force=force)


def paper_detector(path=None) -> SpeechDetector:
    """The paper-structure detector (built first when needed)."""
    return SpeechDetector.load(ensure_paper_detector(path))
