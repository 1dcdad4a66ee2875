"""Evaluation of the speech detector on real speakers it never heard: development choice, then held-out speakers.

Speakers
--------
The evaluation speakers of :mod:`cuebench.sim.teacher.real_corpus` (role
``"evaluation"``) are split: the *development* speakers
(:data:`cuebench.sim.teacher.real_corpus.DEVELOPMENT`, one per source) make
every design choice (here the pitch tracker: the best pooled AUC of the
enrolled detector over their leave-one-speaker-out folds); only the others, the
*held-out* speakers, are reported on. Two leave-outs over the held-out speakers:

* leave-one-speaker-out: train on every other speaker (development, held-out,
  the training-only clips and the espeak-ng corpus ``raw/speech/train``);
* leave-one-source-out: train on every source set but one (Asterisk prompts,
  codec2 recordings, game dialog; espeak always in), test that source's
  held-out speakers.

The first :data:`ENROL` utterances of a tested speaker are its enrolment
(their neutral versions give its :class:`SpeakerReference`); they are never
tested. Training speakers' references use all their neutral utterances.

Scores
------
Per frame, ``p^S`` from the streaming detector fed the whole-file features
(window W = 0.5 s, Eq. 2 through the calibration); windows with fewer than
``min_voiced`` voiced frames have ``p^S = 0``. Utterance score: the 90th
percentile of its frames' ``p^S``; a second, ``rows_decision``, the
utterance's own probability of being a bid (a Platt fit of the
90th-percentile window LLR, :func:`llr_score`, on the utterances of the
speakers outside the tested one's fold). Frame numbers (:func:`metrics`):
neutral voiced windows above 0.5 (false alarms), attentional voiced windows
above 0.5 (hits: a whole-utterance bid is a stressed event over its whole
length), attentional utterances with a window above 0.5. Pooled numbers carry
95 % intervals from a bootstrap over held-out speakers (:func:`bootstrap`).

Detectors compared
------------------
* ``baseline``: the paper's structure (per-utterance normalisation, Eq. 2
  uncalibrated, Praat AC), trained on the same folds.
* ``utterance+cal``: the baseline's HMMs, window LLR calibrated (Platt).
* ``speaker+cal``: speaker-normalised HMMs (enrolment reference), calibrated,
  the development speakers' pitch tracker.
* ``running+cal``: the same HMMs with no enrolment: the causal running
  estimate over the speaker's speech so far (the enrolment utterances, then
  the test utterances in corpus order), calibrated.

Calibration never sees the tested speaker's scores: the Platt fit for a
held-out speaker uses the out-of-fold windows of the other held-out speakers
(leave-one-source-out: of the other sources' held-out speakers). Those
out-of-fold scores come from folds whose training set included the tested
speaker; a nested loop would remove that and cost a fit per pair.
The default detector's calibration (:mod:`cuebench.sim.teacher.detector`) is
the Platt fit on the running windows of every evaluation speaker's fold.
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
#: issue goals on held-out speakers: pooled utterance AUC enrolled / without enrolment, neutral frames above
#: 0.5, the worst speaker's AUC
GOALS = {"auc_enrolled": 0.95, "auc_running": 0.90, "frame_false_alarms": 0.05, "min_speaker_auc": 0.85}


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
    split: str = "training"     # "development" | "heldout" | "training" (real_corpus.DEVELOPMENT)
    source: str = "espeak"      # source set: "asterisk" | "codec2" | "fillets" | "espeak"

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
                        pos[f["id"]], f.get("split", "heldout" if f["role"] == "evaluation" else "training"),
                        f.get("source_set", "unknown")))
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


def loso_tracks(items, feats, norm: str, method: str, speakers=None) -> dict[str, dict]:
    """Out-of-fold LLR tracks: {variant: {item key: (llr, count)}}, one speaker held out per fold.

    ``speakers``: the held-out speakers (default: every evaluation speaker). Variants:
    ``"utterance"`` for per-utterance HMMs; ``"speaker"`` (enrolment) and ``"running"`` for
    speaker-normalised ones.
    """
    if speakers is None:
        speakers = sorted({it.speaker for it in items if it.role == "evaluation"})
    folds = [([s], [it for it in items if it.speaker != s]) for s in speakers]
    return fold_tracks(items, feats, norm, method, folds)


def loso_source_tracks(items, feats, norm: str, method: str, speakers) -> dict[str, dict]:
    """Leave-one-source-out tracks of ``speakers``: each source set in turn is left out of training
    (all its speakers and training clips) and its speakers among ``speakers`` are tested."""
    by_source: dict[str, list] = {}
    for it in items:
        if it.speaker in speakers and it.speaker not in by_source.get(it.source, []):
            by_source.setdefault(it.source, []).append(it.speaker)
    folds = [(sorted(spk), [it for it in items if it.source != src]) for src, spk in sorted(by_source.items())]
    return fold_tracks(items, feats, norm, method, folds)


def fold_tracks(items, feats, norm: str, method: str, folds) -> dict[str, dict]:
    """Out-of-fold LLR tracks of ``folds``, a list of (test speakers, training items)."""
    tracks: dict[str, dict] = {}
    for test, trn in folds:
        if any(it.speaker in test for it in trn):
            raise CuebenchError("a fold trains on a speaker it tests")
        if norm == "utterance":
            det = train(trn, feats, norm, method)
            for s in test:
                tracks.setdefault("utterance", {}).update(test_speaker(det, items, feats, s))
            continue
        det = train(trn, feats, norm, method, references(trn, feats))
        for s in test:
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
    """AUC, hits, false alarms (utterances, frames) of a set of test utterances.

    Frame numbers are over voiced windows: ``frame_false_alarms``, the fraction of a neutral
    utterance's windows above 0.5; ``frame_hits``, the fraction of an attentional utterance's
    windows above 0.5 (every window of a whole-utterance bid is within W of it);
    ``event_hits``, the fraction of attentional utterances with some window above 0.5.
    """
    from sklearn.metrics import roc_auc_score
    y = np.array([by_key[k].attentional for k in keys])
    sc = np.array([scores[k] for k in keys])
    neutral_frames = np.concatenate([frame_p[k] for k in keys if not by_key[k].attentional])
    att_frames = np.concatenate([frame_p[k] for k in keys if by_key[k].attentional])
    events = [bool(np.any(frame_p[k] > 0.5)) for k in keys if by_key[k].attentional]
    return {"n_attentional": int(y.sum()), "n_neutral": int((~y).sum()),
            "auc": float(roc_auc_score(y, sc)) if 0 < y.sum() < y.size else float("nan"),
            "hits": float(np.mean(sc[y] > 0.5)), "false_alarms": float(np.mean(sc[~y] > 0.5)),
            "frame_false_alarms": float(np.mean(neutral_frames > 0.5)),
            "n_neutral_frames": int(neutral_frames.size), "n_attentional_frames": int(att_frames.size),
            "frame_hits": float(np.mean(att_frames > 0.5)), "event_hits": float(np.mean(events))}


def bootstrap(rows: dict, scores: dict, by_key: dict, speakers, n_boot: int = 2000, seed: int = 0,
              level: float = 0.95) -> dict:
    """Percentile intervals of the pooled numbers, resampling speakers with replacement.

    ``rows`` are one detector's per-speaker :func:`metrics`, ``scores`` its utterance scores.
    Returns ``{name: [low, high]}`` for the pooled AUC, utterance hits and false alarms, frame
    false alarms and hits, event hits, and the median of the speakers' AUCs.
    """
    from sklearn.metrics import roc_auc_score
    speakers = list(speakers)
    if not speakers:
        raise CuebenchError("bootstrap: no speakers")
    per = {}
    for s in speakers:
        keys = [k for k in scores if by_key[k].speaker == s]
        per[s] = (np.array([scores[k] for k in keys]), np.array([by_key[k].attentional for k in keys]))
    rng = np.random.default_rng(seed)
    draws: dict[str, list] = {k: [] for k in ("auc", "hits", "false_alarms", "frame_false_alarms", "frame_hits",
                                               "event_hits", "median_speaker_auc")}
    for _ in range(n_boot):
        pick = [speakers[i] for i in rng.integers(len(speakers), size=len(speakers))]
        sc = np.concatenate([per[s][0] for s in pick])
        y = np.concatenate([per[s][1] for s in pick])
        draws["auc"].append(roc_auc_score(y, sc) if 0 < y.sum() < y.size else np.nan)
        draws["hits"].append(np.mean(sc[y] > 0.5))
        draws["false_alarms"].append(np.mean(sc[~y] > 0.5))
        for name, n in (("frame_false_alarms", "n_neutral_frames"), ("frame_hits", "n_attentional_frames")):
            w = np.array([rows[s][n] for s in pick], dtype=float)
            draws[name].append(np.sum(w * np.array([rows[s][name] for s in pick])) / max(w.sum(), 1.0))
        w = np.array([rows[s]["n_attentional"] for s in pick], dtype=float)
        draws["event_hits"].append(np.sum(w * np.array([rows[s]["event_hits"] for s in pick])) / max(w.sum(), 1.0))
        draws["median_speaker_auc"].append(np.median([rows[s]["auc"] for s in pick]))
    q = [(1 - level) / 2, (1 + level) / 2]
    return {k: [float(x) for x in np.nanquantile(np.array(v, dtype=float), q)] for k, v in draws.items()}


def llr_score(track, min_voiced: int = 3) -> float:
    """The 90th-percentile utterance score on the LLR scale (silent windows -inf; no voiced window: -inf)."""
    llr, count = track
    return float(np.quantile(np.where(count >= min_voiced, llr, -np.inf), QUANTILE, method="higher"))


def decision_scores(tracks: dict, by_key: dict, speaker: str, exclude=()) -> dict[str, float]:
    """Utterance probabilities of ``speaker``'s test utterances: a Platt fit of :func:`llr_score` on the
    other speakers' utterances in ``tracks`` (never the held-out speaker's, nor those of ``exclude``)."""
    others = [k for k in tracks if by_key[k].speaker != speaker and by_key[k].speaker not in exclude]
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


def assemble(variant_tracks: dict, calibrated: bool, by_key: dict, speakers, groups: dict | None = None) -> dict:
    """Rows of one detector: per held-out speaker and pooled.

    ``variant_tracks`` maps each held-out speaker to the LLR tracks used for it (the tracker
    choice is made by the caller); with ``calibrated``, speaker ``s``'s Platt fit uses the windows
    of the tracks of speakers outside its group (``groups``: speaker -> group; default: each
    speaker its own group, so the other speakers).
    """
    groups = groups or {}
    group = lambda spk: groups.get(spk, spk)  # noqa: E731
    rows, rows_mean, rows_dec, scores, scores_mean, scores_dec, frame_p, cals = {}, {}, {}, {}, {}, {}, {}, {}
    for s in speakers:
        tr = variant_tracks[s]
        mine = [k for k in tr if by_key[k].speaker == s]
        cal = (1.0, 0.0)
        if calibrated:
            others = [k for k in tr if group(by_key[k].speaker) != group(s)]
            cal = prosody.fit_calibration(*window_data(tr, by_key, others))
        cals[s] = cal
        for k in mine:      # voiced windows only (silent ones are 0 by construction)
            llr, count = tr[k]
            frame_p[k] = probabilities(llr, count, cal)[count >= 3]
            scores_mean[k] = float(frame_p[k].mean()) if frame_p[k].size else 0.0
        scores.update(utterance_scores({k: tr[k] for k in mine}, cal))
        scores_dec.update(decision_scores(tr, by_key, s, {x for x in speakers if group(x) == group(s)}))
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


def choose_tracker(tracks_by_method: dict, by_key: dict, speakers) -> str:
    """The tracker with the best pooled AUC (:func:`llr_auc`, the same for every calibration) over
    the named (development) speakers' out-of-fold tracks."""
    auc = {m: llr_auc(tr, [k for k in tr if by_key[k].speaker in speakers], by_key)
           for m, tr in tracks_by_method.items()}
    return max(sorted(auc), key=auc.get)


def _summary(res: dict, by_key: dict, speakers, seed: int) -> dict:
    """One detector's rows (q90 and decision scores) with speaker-bootstrap intervals of the pooled numbers."""
    return {"rows": res["rows"], "rows_decision": res["rows_decision"], "calibration": res["calibration"],
            "scores": res["scores"], "scores_decision": res["scores_decision"], "reliability": res["reliability"],
            "intervals": bootstrap({s: res["rows"][s] for s in speakers}, res["scores"], by_key, speakers, seed=seed),
            "intervals_decision": bootstrap({s: res["rows_decision"][s] for s in speakers}, res["scores_decision"],
                                            by_key, speakers, seed=seed)}


def evaluate(manifest: dict, methods=prosody.METHODS, say=None) -> dict:
    """The development choice and the held-out evaluations (see module docstring); a JSON-ready dict."""
    say = say or (lambda msg: None)
    items = real_items(manifest) + espeak_items()
    check_items(items)
    by_key = {it.key: it for it in items}
    dev = sorted({it.speaker for it in items if it.role == "evaluation" and it.split == "development"})
    held = sorted({it.speaker for it in items if it.role == "evaluation" and it.split == "heldout"})
    if not dev or len(held) < 2:
        raise CuebenchError(f"need development and at least two held-out speakers ({len(dev)}, {len(held)})")
    feats = {}
    for m in sorted(set(methods) | {"ac"}):
        say(f"features ({m})")
        feats[m] = extract_all(items, m)
    dev_tracks = {}
    for m in methods:
        say(f"development folds ({m})")
        dev_tracks[m] = loso_tracks(items, feats[m], "speaker", m, dev)
    chosen = choose_tracker({m: t["speaker"] for m, t in dev_tracks.items()}, by_key, dev)
    say(f"held-out speaker folds (baseline, {chosen})")
    base = loso_tracks(items, feats["ac"], "utterance", "ac", held)["utterance"]
    spk = loso_tracks(items, feats[chosen], "speaker", chosen, held)
    say("held-out source folds")
    src = loso_source_tracks(items, feats[chosen], "speaker", chosen, held)
    per = lambda tr: {s: tr for s in held}  # noqa: E731
    source_of = {s: by_key[next(k for k in by_key if by_key[k].speaker == s)].source for s in held}
    loso = {"baseline": assemble(per(base), False, by_key, held),
            "utterance+cal": assemble(per(base), True, by_key, held),
            "speaker+cal": assemble(per(spk["speaker"]), True, by_key, held),
            "running+cal": assemble(per(spk["running"]), True, by_key, held)}
    losource = {"speaker+cal": assemble(per(src["speaker"]), True, by_key, held, groups=source_of),
                "running+cal": assemble(per(src["running"]), True, by_key, held, groups=source_of)}
    # the default detector's calibration: every evaluation speaker's out-of-fold running windows
    running_all = {**dev_tracks[chosen]["running"], **spk["running"]}
    default_cal = prosody.fit_calibration(*window_data(running_all, by_key, sorted(running_all)))
    dev_auc = {m: {s: llr_auc(t["speaker"], [k for k in t["speaker"] if by_key[k].speaker == s], by_key)
                   for s in dev} for m, t in dev_tracks.items()}
    return {"development": dev, "heldout": held, "sources": source_of, "enrol": ENROL, "quantile": QUANTILE,
            "n_iter": N_ITER, "goals": GOALS, "tracker": chosen, "development_auc": dev_auc,
            "default_calibration": list(default_cal),
            "loso": {d: _summary(r, by_key, held, seed=k) for k, (d, r) in enumerate(loso.items())},
            "losource": {d: _summary(r, by_key, held, seed=10 + k) for k, (d, r) in enumerate(losource.items())},
            "enrol_seconds": {s: float(sum(feats["ac"][it.key].voiced.size * prosody.STEP for it in items
                                           if it.speaker == s and it.label == "neutral" and it.order < ENROL))
                              for s in held},
            "items": {k: {"speaker": it.speaker, "label": it.label, "uid": it.uid, "source": it.source}
                      for k, it in by_key.items() if k in loso["baseline"]["scores"]}}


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
    if "loso" not in r or "baseline" not in r["loso"] or "losource" not in r:
        raise CuebenchError("not a leave-one-speaker-out result")


LOSO = Derived("speech_loso", "speech_loso.json", build=_build, inputs=_inputs, check=_check,
               needs=("real_speech",), expected_s=200,
               description="leave-one-speaker-out and leave-one-source-out evaluation of the speech detectors on "
                           "the real-voice corpus's held-out speakers (study 03)")


def loso_results(path=None) -> dict:
    """The leave-one-speaker-out result (built first when missing or stale)."""
    import json
    return json.loads(ensure(LOSO, path).read_text())
