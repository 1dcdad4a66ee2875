"""The default speech detector: speaker-normalised, calibrated HMMs trained on real and espeak voices.

``speech_detector.npz`` (plain NPZ, no pickle) under ``processed/`` holds the
two 3-state HMMs of Table III trained on every speaker of the real-voice
corpus (:mod:`cuebench.sim.teacher.real_corpus`, both classes) plus the
espeak-ng training corpus (``raw/speech/train``), with

* speaker normalisation (``norm="speaker"``): each training speaker's frames
  as z-scores against its neutral utterances; a recording analysed without an
  enrolment is normalised by the causal running estimate of its speaker's
  baseline (:meth:`cuebench.models.prosody.StreamingDetector.normalise`);
* the calibration ``(a, b)`` of the window log-likelihood ratio, a Platt fit
  on the out-of-fold windows of a leave-one-speaker-out run with that same
  running estimate (:data:`CALIBRATION`, ``speech_calibration.json``);
* the pitch tracker :data:`METHOD`, the one study 03's leave-one-speaker-out
  comparison of the three trackers chooses.

Both files are derived data (:mod:`cuebench.sim.derived`) keyed by the real
corpus (its selection, parameters and code), the espeak manifest, the training
parameters and the prosody code; the detector file records the key of the
corpus it was trained on (``manifest_sha256`` in its metadata).
"""
from __future__ import annotations

import json
from pathlib import Path

from cuebench.models import prosody
from cuebench.models.io import write_json
from cuebench.models.prosody import SpeechDetector
from cuebench.sim.derived import Derived, ensure, file_digest, source_digest
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher import real_corpus, speech_eval

METHOD = "ac"          # pitch tracker: Praat AC, chosen by leave-one-speaker-out in study 03
RANDOM_STATE = speech_eval.RANDOM_STATE
_CODE = ["models/prosody.py", "models/shr.py", "sim/teacher/detector.py", "sim/teacher/speech_eval.py"]


def _corpus_inputs() -> dict:
    return {"real_corpus": real_corpus.REAL_CORPUS.key()["sha256"],
            "espeak_manifest": file_digest(raw_dir("speech", "manifest.json")), "method": METHOD,
            "random_state": RANDOM_STATE, "n_iter": speech_eval.N_ITER, "enrol": speech_eval.ENROL,
            "code_sha256": source_digest(_CODE)}


def _items_and_features():
    items = speech_eval.real_items(real_corpus.manifest()) + speech_eval.espeak_items()
    return items, speech_eval.extract_all(items, METHOD)


def _build_calibration(path: Path) -> None:
    items, feats = _items_and_features()
    tracks = speech_eval.loso_tracks(items, feats, "speaker", METHOD)["running"]
    by_key = {it.key: it for it in items}
    a, b = prosody.fit_calibration(*speech_eval.window_data(tracks, by_key, sorted(tracks)))
    write_json({"method": METHOD, "calibration": [a, b], "n_utterances": len(tracks),
                "source": "Platt fit on out-of-fold windows, leave-one-speaker-out, running speaker estimate"}, path)


def _check_calibration(path: Path) -> None:
    a, b = json.loads(Path(path).read_text())["calibration"]
    if not a > 0:
        raise ValueError("calibration slope must be positive")


CALIBRATION = Derived("speech_calibration", "speech_calibration.json", build=_build_calibration,
                      inputs=_corpus_inputs, check=_check_calibration,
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
                   check=lambda p: SpeechDetector.load(p),
                   description="default speech detector (Table III HMMs, speaker-normalised, calibrated) trained "
                               "on the real-voice corpus and raw/speech")


def ensure_default_detector(path=None, force: bool = False) -> Path:
    """Build the default detector if missing, stale or unreadable; its path."""
    return ensure(DETECTOR, path, force=force)


def default_detector(path=None) -> SpeechDetector:
    """The default detector (built first when needed)."""
    return SpeechDetector.load(ensure_default_detector(path))
