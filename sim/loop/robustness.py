"""Robustness of the teaching loop to its settings and to wrong cues (study 07; Eqs. 2-3, Table III).

What the study varies, and how:

* ``alpha`` of Eq. 3: passed to :func:`cuebench.sim.loop.evaluate.evaluate` (the demonstrations stay the same).
* the window ``W`` of Table III: :func:`with_window` gives the same trained HMM pair scored on
  another window; the demonstrations' ``p^S`` traces are recomputed with it.
* sensor noise: ``sensor_noise`` of :class:`cuebench.sim.teacher.demonstrator.Teacher` (1 = the default X-Sens-like
  model, 0 = perfect sensors).
* pitch noise: :class:`NoisyProsodyDetector` perturbs the pitch track *after* the pitch tracker
  and before the HMMs -- Gaussian jitter in semitones on every voiced frame and/or octave errors
  (a fraction of voiced frames halved or doubled, the typical gross error of a tracker).
* wrong cues: ``gaze_error="swap"`` (the teacher looks at the cube before the grasp and at the
  cylinder before the release), ``speech_error="swap"`` (stress on "take" and "put it", just
  before each event) or ``"none"`` (no stress).

:func:`run_condition` runs one condition over several sessions (seeds) and pools the outcomes:
every condition sees the same teachers (seeds) and the same test situations, so conditions are
compared on paired episodes (:func:`paired_changes`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.sim.loop.evaluate import evaluate, wilson
from cuebench.sim.teacher.detector import default_detector
from cuebench.sim.teacher.sessions import session_demos


def with_window(detector, window: float):
    """The same trained HMM pair scored on a window of ``window`` seconds (Table III's ``W``)."""
    return SpeechDetector(detector.startprob, detector.transmat, detector.means, detector.covars,
                          method=detector.method, window=float(window), min_voiced=detector.min_voiced,
                          silent_p=detector.silent_p, norm=detector.norm, calibration=detector.calibration,
                          prior_scale=detector.prior_scale)


class NoisyProsodyDetector:
    """A speech detector whose pitch track is corrupted between the pitch tracker and the HMMs.

    Has the ``attention(audio, sr)`` contract of :class:`cuebench.models.cues.prosody.SpeechDetector`, so it can
    be passed wherever a detector is (``cuebench.sim.teacher.cues.annotate(detector=...)``,
    ``cuebench.sim.teacher.sessions.session_demos(detector=...)``).

    Parameters
    ----------
    detector : cuebench.models.cues.prosody.SpeechDetector
    pitch_sd : float
        Standard deviation (semitones) of independent Gaussian jitter on each voiced frame's f0.
    octave_rate : float
        Fraction of voiced frames, in [0, 1], whose f0 is halved or doubled (equally likely).
    rng : numpy.random.Generator or int, optional
        Source of the noise (one stream for every call, so a seed gives the same traces).

    Notes
    -----
    With ``pitch_sd = octave_rate = 0`` the output equals ``detector.attention`` (the frames are
    re-scored by a fresh streaming detector, which normalises by the same running means).
    """

    def __init__(self, detector, pitch_sd: float = 0.0, octave_rate: float = 0.0, rng=None):
        self.detector = detector
        self.pitch_sd = float(as_float_array(pitch_sd, "pitch_sd", ndim=0))
        self.octave_rate = float(as_float_array(octave_rate, "octave_rate", ndim=0))
        if self.pitch_sd < 0:
            raise CuebenchError(f"pitch_sd: must be >= 0 semitones, got {self.pitch_sd}")
        if not 0.0 <= self.octave_rate <= 1.0:
            raise CuebenchError(f"octave_rate: must lie in [0, 1], got {self.octave_rate}")
        self.rng = np.random.default_rng(rng)
        self.window = detector.window
        self.method = detector.method
        self.norm = detector.norm

    def corrupt(self, f0) -> np.ndarray:
        """The f0 track (Hz, 0 = unvoiced) with jitter and octave errors on its voiced frames."""
        f0 = as_float_array(f0, "f0", ndim=1).copy()
        v = f0 > 0
        n = int(v.sum())
        semis = self.rng.normal(0.0, self.pitch_sd, n) if self.pitch_sd > 0 else np.zeros(n)
        if self.octave_rate > 0:
            hit = self.rng.random(n) < self.octave_rate
            semis += np.where(hit, 12.0 * self.rng.choice([-1.0, 1.0], n), 0.0)
        f0[v] *= 2.0 ** (semis / 12.0)
        return f0

    def attention(self, audio, sr, return_features: bool = False, running=None):
        """p^S every 10 ms (see :meth:`cuebench.models.cues.prosody.SpeechDetector.attention`) from the corrupted pitch
        (``running``: the speaker estimate the listener starts from, as there)."""
        _, _, feats, _ = self.detector.attention(audio, sr, return_features=True)
        s = self.detector.stream(running=running)
        s.push_features(self.corrupt(feats.f0), feats.energy, feats.times)
        if return_features:
            return s.times, s.p, s.features, s.observations
        return s.times, s.p


@dataclass(frozen=True)
class Condition:
    """One setting of the robustness study (defaults = the paper's setting and the default teacher)."""

    group: str
    label: str
    alpha: float = 0.5
    window: float | None = None      # W (s); None = the detector's own (0.5 s)
    sensor_noise: float = 1.0
    pitch_sd: float = 0.0
    octave_rate: float = 0.0
    gaze_error: str | None = None
    speech_error: str | None = None

    def demo_key(self, seed: int) -> tuple:
        """What the demonstrations depend on (alpha does not: it acts at reproduction)."""
        return (seed, self.window, self.sensor_noise, self.pitch_sd, self.octave_rate, self.gaze_error,
                self.speech_error)


def cue_summary(ds) -> dict:
    """How clear the cues of an annotated set are around the events.

    Returns
    -------
    dict
        ``pS_events``: mean ``p^S`` within 0.25 s of the times the teacher says "this" and "there";
        ``pS_elsewhere``: mean ``p^S`` farther than 0.5 s from both; ``pG_attended``: mean saliency of
        the cylinder in the 0.5 s before the grasp and of the cube in the 0.5 s before the release.
    """
    t = np.asarray(ds["time"].values, float)
    ps = ds["p_speech"].transpose("demo", "time").values
    pg = ds["p_gaze"].transpose("demo", "time", "object")
    near, far, att = [], [], []
    for k in range(ds.sizes["demo"]):
        ev = [float(ds[v].values[k]) for v in ("this_time", "there_time") if v in ds] or \
             [float(ds[v].values[k]) for v in ("grasp_time", "release_time")]
        dist = np.min(np.abs(t[:, None] - np.array(ev)[None]), axis=1)
        near.append(ps[k, dist <= 0.25])
        far.append(ps[k, dist > 0.5])
        for obj, event in (("cylinder", "grasp_time"), ("cube", "release_time")):
            te = float(ds[event].values[k])
            sel = (t > te - 0.5) & (t <= te)
            att.append(pg.sel(object=obj).values[k, sel])
    return {"pS_events": float(np.concatenate(near).mean()), "pS_elsewhere": float(np.concatenate(far).mean()),
            "pG_attended": float(np.concatenate(att).mean())}


def run_condition(cond: Condition, seeds, n_situations: int, *, teacher: str = "naive", n_demos: int = 5,
                  detector=None, jobs: int = 1, cache: dict | None = None) -> dict:
    """Evaluate one condition on each seed's session (priors ``"alpha"``) and pool the outcomes.

    Parameters
    ----------
    cond : Condition
    seeds : sequence of int
        One teaching session per seed (teacher, cues and test situations from
        :func:`cuebench.sim.teacher.sessions.seeds`); the same seeds for every condition make the episodes paired.
    n_situations : int
        Test situations per session.
    detector : cuebench.models.cues.prosody.SpeechDetector, optional
        Default ``cuebench.sim.teacher.detector.default_detector()``.
    cache : dict, optional
        Demonstration sets keyed by :meth:`Condition.demo_key`, shared between conditions that
        differ only in ``alpha``.

    Returns
    -------
    dict
        The condition's fields, ``successes``, ``situations``, ``success_rate``, ``ci95`` (Wilson,
        pooled over seeds), ``outcomes`` (bool per episode, seeds in order), ``per_seed`` rates and
        ``cues`` (:func:`cue_summary` averaged over seeds).
    """

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise CuebenchError("seeds: need at least one session")
    base = detector if detector is not None else default_detector()
    cache = {} if cache is None else cache
    outcomes, per_seed, cues = [], [], []
    for seed in seeds:
        key = cond.demo_key(seed)
        if key not in cache:
            det = with_window(base, cond.window) if cond.window is not None else base
            if cond.pitch_sd > 0 or cond.octave_rate > 0:
                det = NoisyProsodyDetector(det, cond.pitch_sd, cond.octave_rate,
                                           rng=np.random.SeedSequence([seed, 7]))
            cache[key] = session_demos(teacher, n_demos, seed, cues=True, gaze_error=cond.gaze_error,
                                       speech_error=cond.speech_error, sensor_noise=cond.sensor_noise,
                                       detector=det)
        demos = cache[key]
        res = evaluate(teacher, n_demos, "alpha", n_situations, seed, alpha=cond.alpha, demos=demos, jobs=jobs)
        ok = [bool(r["success"]) for r in res["outcomes"]]
        outcomes += ok
        per_seed.append(float(np.mean(ok)))
        cues.append(cue_summary(demos))
    k, n = int(sum(outcomes)), len(outcomes)
    out = asdict(cond)
    out.update(successes=k, situations=n, success_rate=k / n, ci95=list(wilson(k, n)), outcomes=outcomes,
               per_seed=per_seed, cues={name: float(np.mean([c[name] for c in cues])) for name in cues[0]})
    return out


def paired_changes(result: dict, baseline: dict) -> dict:
    """Episodes that changed outcome against the baseline (same seeds and situations).

    Returns ``{"gained": int, "lost": int}``: episodes failed by the baseline and won by this
    condition, and the reverse.
    """
    a = np.asarray(result["outcomes"], bool)
    b = np.asarray(baseline["outcomes"], bool)
    if a.shape != b.shape:
        raise CuebenchError(f"outcomes: {a.size} episodes against {b.size} for the baseline (not paired)")
    return {"gained": int((a & ~b).sum()), "lost": int((~a & b).sum())}
