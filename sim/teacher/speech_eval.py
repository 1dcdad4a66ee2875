"""Leave-one-speaker-out evaluation of the speech detector on the real-voice corpus.

Speakers
--------
The evaluation speakers of :mod:`cuebench.sim.teacher.real_corpus` (role
``"evaluation"``) are held out in turn. The training set of a fold is every
other evaluation speaker, the training-only codec2 clips and the espeak-ng
training corpus (``raw/speech/train``, one speaker per espeak voice). The
first :data:`ENROL` utterances of the held-out speaker are its enrolment
(their neutral versions give the speaker's :class:`SpeakerReference`); they
are never tested, for any detector. Training speakers' references use all
their neutral utterances.

Scores
------
Per frame, ``p^S`` from the streaming detector fed the whole-file features
(window W = 0.5 s, Eq. 2 through the calibration); windows with fewer than
``min_voiced`` voiced frames have ``p^S = 0``. The score of an utterance is
the 90th percentile of its frames' ``p^S`` (what ``cuebench speech --csv``
users look at). Hit: an attentional utterance scoring above 0.5; false alarm:
a neutral one above 0.5; frame false alarms: neutral voiced windows (at least
``min_voiced`` voiced frames) with ``p^S > 0.5``. A second utterance score,
the mean ``p^S`` over the voiced windows (the expected fraction of
attentional windows once ``p^S`` is a probability), is reported beside it
(``rows_mean``); it was added after the first run showed the 90th percentile
of calibrated windows firing on neutral speech, so it is not a choice made
blind to the evaluation speakers. A third (``rows_decision``) answers the
false alarms that both leave: the utterance's own probability of being a bid,
a Platt fit of the 90th-percentile window LLR (:func:`llr_score`) on the
*other* speakers' out-of-fold utterances, so that 0.5 is a decision threshold
tuned without the held-out speaker (the AUC within a speaker is that of the
90th-percentile score).

Detectors compared
------------------
* ``baseline``: the paper's structure (per-utterance normalisation, Eq. 2
  uncalibrated, Praat AC), trained on the same folds.
* ``utterance+cal``: the baseline's HMMs, window LLR calibrated (Platt).
* ``speaker+cal``: speaker-normalised HMMs (enrolment reference), calibrated,
  pitch tracker chosen by leave-one-speaker-out.
* ``running+cal``: the same HMMs with no enrolment: the causal running
  estimate over the speaker's speech so far (the enrolment utterances, then
  the test utterances in corpus order), calibrated.

Calibration and tracker choice never see the held-out speaker's scores: for
held-out speaker ``s`` the Platt fit uses the out-of-fold windows of the
other evaluation speakers, and the tracker is the one with the best pooled
AUC over the other speakers. (Those out-of-fold scores come from folds whose
training set included ``s``; a nested loop would remove that and cost five
times the fits.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cuebench.models.cues import prosody
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import Features, SpeakerReference, SpeechDetector
from cuebench.sim.derived import Derived, ensure
from cuebench.sim.paths import raw_dir

ENROL = 2          # enrolment utterances per held-out speaker
N_ITER = 30        # Baum-Welch iterations (the fits change little after 30 at tol 1e-2)
QUANTILE = 0.9     # utterance score: this quantile of the frames' p^S
RANDOM_STATE = 0
GOALS = {"pooled_auc": 0.95, "min_speaker_auc": 0.85, "false_alarms": 0.10, "hits": 0.90}


@dataclass(frozen=True)
class Item:
    """One utterance file of the evaluation."""
    key: str             # id + label
    uid: str             # utterance id (both versions share it)
    speaker: str
    label: str
    role: str            # "evaluation" | "training"
    path: str
    order: int           # position of the utterance within its speaker

    @property
    def attentional(self) -> bool:
        return self.label == "attentional"


def real_items(manifest: dict) -> list[Item]:
    """Items of the real-voice corpus manifest (paths absolute), in manifest order."""
    order: dict[str, dict[str, int]] = {}
    out = []
    for f in manifest["files"]:
        pos = order.setdefault(f["speaker"], {})
        pos.setdefault(f["id"], len(pos))
        out.append(Item(f"{f['id']}_{f['label']}", f["id"], f["speaker"], f["label"], f["role"], f["path"],
                        pos[f["id"]]))
    return out


def espeak_items() -> list[Item]:
    """The espeak-ng training corpus (``raw/speech/train``) as training-only speakers, one per voice."""
    import json
    root = raw_dir("speech")
    m = json.loads((root / "manifest.json").read_text())
    out = []
    for k, u in enumerate(x for x in m["utterances"] if x["split"] == "train"):
        out.append(Item(f"espeak_{k:02d}_{u['label']}", f"espeak_{k:02d}", f"espeak_{u['voice']}", u["label"],
                        "training", str(root / u["file"]), k))
    return out


def extract_all(items, method: str) -> dict[str, Features]:
    """Whole-file features of every item."""
    return {it.key: prosody.extract(*prosody.read_wav(it.path), method=method) for it in items}


def references(items, feats, enrol: dict[str, set] | None = None) -> dict[str, SpeakerReference]:
    """Each speaker's reference from its neutral utterances (only the enrolment ones where ``enrol`` names them)."""
    by: dict[str, list] = {}
    for it in items:
        if it.label == "neutral" and (enrol is None or it.speaker not in enrol or it.uid in enrol[it.speaker]):
            by.setdefault(it.speaker, []).append(feats[it.key])
    return {s: SpeakerReference.from_features(f) for s, f in by.items()}


def train(items, feats, norm: str, method: str, refs=None) -> SpeechDetector:
    """Baum-Welch on the items' observations (normalised per utterance or by their speaker's reference)."""
    seqs = {"attentional": [], "neutral": []}
    for it in items:
        ref = refs[it.speaker] if norm == "speaker" else None
        seqs[it.label].append(feats[it.key].observations(ref))
    prior = (1.0, 1.0)
    if norm == "speaker":
        prior = tuple(float(np.median([getattr(r, k) for r in refs.values()])) for k in ("pitch_scale", "energy_scale"))
    return SpeechDetector.fit(seqs["attentional"], seqs["neutral"], random_state=RANDOM_STATE, method=method,
                              n_iter=N_ITER, norm=norm, prior_scale=prior)


def frame_llr(det: SpeechDetector, f: Features, reference=None, running=None):
    """Window LLR and voiced count of every frame of one utterance, and the running state after it."""
    s = det.stream(reference=reference, running=running)
    voiced = f.voiced
    obs = s.normalise(f.f0, f.energy, voiced)
    _, ll = s.push_observations(obs, voiced, return_loglik=True)
    cs = np.cumsum(voiced)
    B = s.B
    count = cs - np.concatenate([np.zeros(B, dtype=int), cs[:-B]])[: cs.size]
    return ll[:, 0] - ll[:, 1], count, s.running_state


def test_speaker(det, items, feats, speaker: str, ref=None, running: bool = False) -> dict[str, tuple]:
    """LLR tracks of the speaker's test utterances (enrolment excluded); ``running``: causal estimate carried
    over the enrolment utterances, then the test utterances in corpus order."""
    mine = sorted((it for it in items if it.speaker == speaker), key=lambda it: (it.order, it.label != "neutral"))
    out, state = {}, None
    for it in mine:
        if it.order < ENROL:
            if running and it.label == "neutral":
                _, _, state = frame_llr(det, feats[it.key], running=state)
            continue
        llr, count, st = frame_llr(det, feats[it.key], reference=None if running else ref,
                                   running=state if running else None)
        if running:
            state = st
        out[it.key] = (llr, count)
    return out


def loso_tracks(items, feats, norm: str, method: str) -> dict[str, dict]:
    """Out-of-fold LLR tracks: {variant: {item key: (llr, count)}} for every evaluation speaker.

    Variants: ``"utterance"`` for per-utterance HMMs; ``"speaker"`` (enrolment) and
    ``"running"`` for speaker-normalised ones.
    """
    speakers = sorted({it.speaker for it in items if it.role == "evaluation"})
    tracks: dict[str, dict] = {}
    for s in speakers:
        trn = [it for it in items if it.speaker != s]
        if norm == "utterance":
            det = train(trn, feats, norm, method)
            tracks.setdefault("utterance", {}).update(test_speaker(det, items, feats, s))
            continue
        refs = references(trn, feats)
        det = train(trn, feats, norm, method, refs)
        enrol = {s: {it.uid for it in items if it.speaker == s and it.order < ENROL}}
        ref_s = references([it for it in items if it.speaker == s], feats, enrol)[s]
        tracks.setdefault("speaker", {}).update(test_speaker(det, items, feats, s, ref=ref_s))
        tracks.setdefault("running", {}).update(test_speaker(det, items, feats, s, running=True))
    return tracks


def probabilities(llr, count, calibration, min_voiced: int = 3) -> np.ndarray:
    """Frame p^S from an LLR track (silent windows: 0)."""
    a, b = calibration
    return np.where(count >= min_voiced, 1.0 / (1.0 + np.exp(-(a * llr + b))), 0.0)


def window_data(tracks: dict, items_by_key: dict, keys, min_voiced: int = 3):
    """Pooled (llr, attentional) of the voiced windows of the named items."""
    x, y = [], []
    for k in keys:
        llr, count = tracks[k]
        ok = count >= min_voiced
        x.append(llr[ok])
        y.append(np.full(ok.sum(), items_by_key[k].attentional))
    return np.concatenate(x), np.concatenate(y)


def check_items(items) -> None:
    """Each evaluation speaker needs enrolment and test utterances of both classes."""
    for s in {it.speaker for it in items if it.role == "evaluation"}:
        test = [it for it in items if it.speaker == s and it.order >= ENROL]
        if {it.label for it in test} != {"attentional", "neutral"}:
            raise CuebenchError(f"speaker {s}: no test utterances of both classes after {ENROL} enrolment ones")


# ----------------------------------------------------------------------------- metrics

def utterance_scores(tracks: dict, calibration) -> dict[str, float]:
    """Score of each utterance: the :data:`QUANTILE` of its frames' p^S."""
    # an order statistic ("higher", not interpolated): it commutes with any increasing map of p^S, so the
    # AUC of the score is the same for every positive-slope calibration
    return {k: float(np.quantile(probabilities(llr, c, calibration), QUANTILE, method="higher"))
            for k, (llr, c) in tracks.items()}


def metrics(keys, scores: dict, frame_p: dict, by_key: dict) -> dict:
    """AUC, hits, false alarms (utterances, frames) of a set of test utterances."""
    from sklearn.metrics import roc_auc_score
    y = np.array([by_key[k].attentional for k in keys])
    sc = np.array([scores[k] for k in keys])
    neutral_frames = np.concatenate([frame_p[k] for k in keys if not by_key[k].attentional])
    return {"n_attentional": int(y.sum()), "n_neutral": int((~y).sum()),
            "auc": float(roc_auc_score(y, sc)) if 0 < y.sum() < y.size else float("nan"),
            "hits": float(np.mean(sc[y] > 0.5)), "false_alarms": float(np.mean(sc[~y] > 0.5)),
            "frame_false_alarms": float(np.mean(neutral_frames > 0.5))}


def llr_score(track, min_voiced: int = 3) -> float:
    """The 90th-percentile utterance score on the LLR scale (silent windows -inf; no voiced window: -inf)."""
    llr, count = track
    return float(np.quantile(np.where(count >= min_voiced, llr, -np.inf), QUANTILE, method="higher"))


def decision_scores(tracks: dict, by_key: dict, speaker: str) -> dict[str, float]:
    """Utterance probabilities of ``speaker``'s test utterances: a Platt fit of :func:`llr_score` on the
    other speakers' utterances in ``tracks`` (never the held-out speaker's)."""
    others = [k for k in tracks if by_key[k].speaker != speaker]
    x = np.array([llr_score(tracks[k]) for k in others])
    ok = np.isfinite(x)
    a, b = prosody.fit_calibration(x[ok], np.array([by_key[k].attentional for k in others])[ok])
    out = {}
    for k in (k for k in tracks if by_key[k].speaker == speaker):
        z = llr_score(tracks[k])
        out[k] = float(1.0 / (1.0 + np.exp(-(a * z + b)))) if np.isfinite(z) else 0.0
    return out


def llr_auc(tracks, keys, by_key, min_voiced: int = 3) -> float:
    """AUC of the utterance score computed on the LLR scale (silent windows -inf): the AUC every
    positive-slope calibration of the 90th-percentile score has, free of the ties that Eq. 2's
    saturation at p^S = 1.0 creates in floating point."""
    from sklearn.metrics import roc_auc_score
    sc = [float(np.quantile(np.where(tracks[k][1] >= min_voiced, tracks[k][0], -np.inf), QUANTILE, method="higher"))
          for k in keys]
    return float(roc_auc_score([by_key[k].attentional for k in keys], sc))


def assemble(variant_tracks: dict, calibrated: bool, by_key: dict, speakers) -> dict:
    """Rows of one detector: per held-out speaker and pooled.

    ``variant_tracks`` maps each held-out speaker to the LLR tracks used for it (the tracker
    choice is made by the caller); with ``calibrated``, speaker ``s``'s Platt fit uses the windows
    of the other speakers' tracks.
    """
    rows, rows_mean, rows_dec, scores, scores_mean, scores_dec, frame_p, cals = {}, {}, {}, {}, {}, {}, {}, {}
    for s in speakers:
        tr = variant_tracks[s]
        mine = [k for k in tr if by_key[k].speaker == s]
        cal = (1.0, 0.0)
        if calibrated:
            others = [k for k in tr if by_key[k].speaker != s]
            cal = prosody.fit_calibration(*window_data(tr, by_key, others))
        cals[s] = cal
        for k in mine:      # voiced windows only (silent ones are 0 by construction)
            llr, count = tr[k]
            frame_p[k] = probabilities(llr, count, cal)[count >= 3]
            scores_mean[k] = float(frame_p[k].mean()) if frame_p[k].size else 0.0
        scores.update(utterance_scores({k: tr[k] for k in mine}, cal))
        scores_dec.update(decision_scores(tr, by_key, s))
        rows[s] = metrics(mine, scores, frame_p, by_key)
        rows_mean[s] = metrics(mine, scores_mean, frame_p, by_key)
        rows_dec[s] = metrics(mine, scores_dec, frame_p, by_key)
    rows["pooled"] = metrics(sorted(scores), scores, frame_p, by_key)
    rows_mean["pooled"] = metrics(sorted(scores), scores_mean, frame_p, by_key)
    rows_dec["pooled"] = metrics(sorted(scores), scores_dec, frame_p, by_key)
    keys = sorted(frame_p)
    rel = prosody.reliability(np.concatenate([frame_p[k] for k in keys]),
                              np.concatenate([np.full(frame_p[k].size, by_key[k].attentional) for k in keys]))
    return {"rows": rows, "rows_mean": rows_mean, "rows_decision": rows_dec, "calibration": cals,
            "scores": scores, "scores_mean": scores_mean, "scores_decision": scores_dec, "reliability": {k: np.asarray(v).tolist() for k, v in rel.items()}}


def choose_tracker(tracks_by_method: dict, by_key: dict, speakers) -> dict[str, str]:
    """For each held-out speaker, the tracker with the best pooled AUC over the *other* speakers
    (:func:`llr_auc`: the same for every calibration)."""
    out = {}
    for s in speakers:
        auc = {m: llr_auc(tr, [k for k in tr if by_key[k].speaker != s], by_key) for m, tr in tracks_by_method.items()}
        out[s] = max(sorted(auc), key=auc.get)
    return out


def evaluate(manifest: dict, methods=prosody.METHODS, say=None) -> dict:
    """The leave-one-speaker-out table (see module docstring); a JSON-ready dict."""
    say = say or (lambda msg: None)
    items = real_items(manifest) + espeak_items()
    check_items(items)
    by_key = {it.key: it for it in items}
    speakers = sorted({it.speaker for it in items if it.role == "evaluation"})
    feats = {}
    for m in sorted(set(methods) | {"ac"}):
        say(f"features ({m})")
        feats[m] = extract_all(items, m)
    say("baseline folds")
    base = loso_tracks(items, feats["ac"], "utterance", "ac")["utterance"]
    spk, run = {}, {}
    for m in methods:
        say(f"speaker-normalised folds ({m})")
        t = loso_tracks(items, feats[m], "speaker", m)
        spk[m], run[m] = t["speaker"], t["running"]
    chosen = choose_tracker(spk, by_key, speakers)
    per = lambda tr: {s: tr for s in speakers}  # noqa: E731
    detectors = {
        "baseline": assemble(per(base), False, by_key, speakers),
        "utterance+cal": assemble(per(base), True, by_key, speakers),
        "speaker+cal": assemble({s: spk[chosen[s]] for s in speakers}, True, by_key, speakers),
        "running+cal": assemble({s: run[chosen[s]] for s in speakers}, True, by_key, speakers),
    }
    per_method = {}
    for m in methods:
        for v, tr in (("speaker+cal", spk), ("running+cal", run)):
            a = assemble(per(tr[m]), True, by_key, speakers)
            per_method.setdefault(m, {})[v] = {"q90": a["rows"]["pooled"], "mean": a["rows_mean"]["pooled"],
                                               "auc_by_speaker": {s: a["rows"][s]["auc"] for s in speakers}}
    return {"speakers": speakers, "enrol": ENROL, "quantile": QUANTILE, "n_iter": N_ITER, "goals": GOALS,
            "tracker_choice": chosen, "per_method_pooled": per_method, "detectors": detectors,
            "items": {k: {"speaker": it.speaker, "label": it.label, "uid": it.uid} for k, it in by_key.items()
                      if k in detectors["baseline"]["scores"]}}


# ----------------------------------------------------------------------------- derived data

def _inputs() -> dict:
    from cuebench.sim.derived import file_digest, source_digest
    from cuebench.sim.teacher.real_corpus import REAL_CORPUS
    return {"real_corpus": REAL_CORPUS.key()["sha256"], "espeak_manifest": file_digest(raw_dir("speech", "manifest.json")),
            "enrol": ENROL, "n_iter": N_ITER, "quantile": QUANTILE,
            "code_sha256": source_digest(["models/cues/prosody.py", "models/cues/shr.py", "models/kernels/window_forward.py",
                                         "sim/teacher/speech_eval.py"])}


def _build(path) -> None:
    import sys

    from cuebench.models.common.io import write_json
    from cuebench.sim.teacher.real_corpus import manifest
    res = evaluate(manifest(), say=lambda msg: print(f"data: speech_loso: {msg}", file=sys.stderr, flush=True))
    write_json(res, path)


def _check(path) -> None:
    import json
    from pathlib import Path
    r = json.loads(Path(path).read_text())
    if "detectors" not in r or "baseline" not in r["detectors"]:
        raise CuebenchError("not a leave-one-speaker-out result")


LOSO = Derived("speech_loso", "speech_loso.json", build=_build, inputs=_inputs, check=_check,
               needs=("real_speech",), expected_s=99,
               description="leave-one-speaker-out evaluation of the speech detectors on the real-voice corpus "
                           "(study 03)")


def loso_results(path=None) -> dict:
    """The leave-one-speaker-out result (built first when missing or stale)."""
    import json
    return json.loads(ensure(LOSO, path).read_text())
