"""The default speech detector: Table III trained on the committed corpus, as derived data.

``speech_detector.npz`` (plain NPZ, no pickle) under ``processed/`` is built
from ``raw/speech/train`` by :func:`cuebench.models.prosody.train_detector`
and keyed by the corpus manifest, the training parameters and the source of
the prosody code (:mod:`cuebench.sim.derived`): a changed corpus, a changed
detector or a truncated file is rebuilt on first use, with one line saying why.
"""
from __future__ import annotations

from pathlib import Path

from cuebench.models.prosody import SpeechDetector, train_detector
from cuebench.sim.derived import Derived, ensure, file_digest, source_digest
from cuebench.sim.paths import raw_dir

METHOD = "ac"          # pitch tracker of the default detector (study 03 compares the three)
RANDOM_STATE = 0


def _corpus() -> Path:
    return raw_dir("speech")


def _inputs() -> dict:
    corpus = _corpus()
    return {"manifest_sha256": file_digest(corpus / "manifest.json"), "method": METHOD,
            "random_state": RANDOM_STATE,
            "code_sha256": source_digest(["models/prosody.py", "models/shr.py", "sim/teacher/detector.py"])}


def _build(path: Path) -> None:
    corpus = _corpus()
    det = train_detector(corpus / "train" / "attentional", corpus / "train" / "neutral", method=METHOD,
                         random_state=RANDOM_STATE)
    det.save(path)


DETECTOR = Derived("speech_detector", "speech_detector.npz", build=_build, inputs=_inputs,
                   check=lambda p: SpeechDetector.load(p),
                   description="Table III speech detector (HMMs of attentional / neutral pitch and energy) "
                               "trained on raw/speech")


def ensure_default_detector(path=None, force: bool = False) -> Path:
    """Build the default detector if missing, stale or unreadable; its path."""
    return ensure(DETECTOR, path, force=force)


def default_detector(path=None) -> SpeechDetector:
    """The default detector (built first when needed)."""
    return SpeechDetector.load(ensure_default_detector(path))
