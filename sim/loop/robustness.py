"""Study 07's experiment: the working cue models under wrong cues, noisy sensors, another W, a poorer pitch tracker.

One paired ``cuebench experiment`` per (variant, teacher) on evaluation sessions, the conditions
:data:`CONDITIONS` (``none``, tuned Eq. 3, the default cue model (d), and (d) with one cue only; the full
size adds model (t), :data:`SIZE_CONDITIONS`). A variant (:data:`VARIANTS`)
changes one thing from the default session:

* a cue fault of :mod:`cuebench.sim.teacher.faults` (the teacher's cues wrong, every condition
  learning from the same faulty session);
* sensor noise: ``sensor_noise`` of :class:`cuebench.sim.teacher.demonstrator.Teacher` (x0.5, x2.5);
* the window ``W`` of Table III: :func:`with_window` gives the same trained HMM pair scored on
  another window, the demonstrations' ``p^S`` recomputed with it;
* the pitch tracker: :class:`NoisyProsodyDetector` perturbs the pitch track between the tracker and
  the HMMs (Gaussian jitter in semitones on every voiced frame, or octave errors on a fraction of
  them, the typical gross error of a tracker).

Only sensor noise changes the demonstrations' motion; the other variants change cue traces only, so
``none`` (which reads no cue) is run once per motion and shared (:data:`SAME_MOTION`): its outcomes
are those episodes exactly. Two sizes (:data:`SIZES`) as :mod:`cuebench.sim.loop.peer_experiments`
(``CUEBENCH_FULL=1``: ``make report-full``); the file holds ``success`` over (variant, teacher,
condition, session, situation) and, beside it as JSON, one hierarchical success fit per teacher.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json, write_netcdf
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.models.success_analysis.success import fit_success
from cuebench.sim.cores import available_cores, count_from_env
from cuebench.sim.derived import Derived, source_digest
from cuebench.sim.loop.bayes_priors import SHAPE_PRIOR, TRUST_PRIOR
from cuebench.sim.loop.peer_experiments import size_name
from cuebench.sim.loop.population_experiments import CODE, JOBS_ENV, load_with_summary, summary_path
from cuebench.sim.loop.protocol import DEFAULT_BAYES_MODEL, EVALUATION_BASE_SEED, TUNED_ALPHA, run_protocol_experiment
from cuebench.sim.teacher.detector import DETECTOR, default_detector
from cuebench.sim.teacher.faults import CUE_FAULTS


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


#: The conditions: no cue, Eq. 3 at the tuned alpha, the default cue model, and that model with one cue
#: only (which cue carries the effect, and whether a fault of the other cue reaches it).
CONDITIONS = ("none", "alpha-tuned", "bayes", "bayes-gaze", "bayes-speech")
#: Conditions per size: the full size adds model (t) (``bayes-trust``), whose trust prior is a NUTS fit
#: over 12 teacher sessions, more than the small size's budget leaves.
SIZE_CONDITIONS = {"small": CONDITIONS, "full": CONDITIONS + ("bayes-trust",)}
#: The teachers (profiles), 5 demonstrations each.
TEACHERS = ("naive", "graded")
N_DEMOS = 5
#: What a variant sets: the cue fault, the sensor-noise scale, W (s, None = the detector's own) and the
#: pitch tracker's corruption (jitter sd in semitones, fraction of octave errors).
_DEFAULT = {"cue_fault": "none", "sensor_noise": 1.0, "window": None, "pitch_sd": 0.0, "octave_rate": 0.0}
#: label -> (group, settings that differ from the default session).
VARIANTS = {
    "correct cues": ("reference", {}),
    **{f: ("cue fault", {"cue_fault": f}) for f in CUE_FAULTS if f != "none"},
    "sensor noise x0.5": ("sensor noise", {"sensor_noise": 0.5}),
    "sensor noise x2.5": ("sensor noise", {"sensor_noise": 2.5}),
    "W = 0.2 s": ("speech window", {"window": 0.2}),
    "W = 1 s": ("speech window", {"window": 1.0}),
    "pitch jitter 3 st": ("pitch tracker", {"pitch_sd": 3.0}),
    "octave errors 20%": ("pitch tracker", {"octave_rate": 0.2}),
}
#: The variants whose motion is another one's (only cue traces differ): variant -> the one whose
#: ``none`` episodes it shares.
SAME_MOTION = {v: "correct cues" for v, (_, kw) in VARIANTS.items()
               if v != "correct cues" and "sensor_noise" not in kw}
#: Sessions x new situations per (variant, teacher, condition) cell; ``small`` is what ``make report`` runs.
SIZES = {"small": {"n_sessions": 10, "n_situations": 3}, "full": {"n_sessions": 10, "n_situations": 10}}
#: Expected build time (s) on one core per size, the report scheduler's last fallback.
EXPECTED_S = {"small": 300.0, "full": 900.0}
#: Posterior draws per chain of the success model (the default); per size, what :func:`summarize_robustness`
#: starts from: R-hat near the rule's 1.01 falls with more draws, and the full size's fits have ten times the data.
DRAWS = 1000
SIZE_DRAWS = {"small": 1000, "full": 2000}


def settings(variant: str) -> dict:
    """A variant's full settings (:data:`VARIANTS` over the default session)."""
    if variant not in VARIANTS:
        raise CuebenchError(f"robustness variant: expected one of {', '.join(VARIANTS)}, got {variant!r}")
    return {**_DEFAULT, **VARIANTS[variant][1]}


def variant_detector(variant: str, base=None):
    """The speech detector a variant hears the narration with (None: the default detector, unchanged)."""
    s = settings(variant)
    if s["window"] is None and s["pitch_sd"] == 0 and s["octave_rate"] == 0:
        return None
    det = base if base is not None else default_detector()
    if s["window"] is not None:
        det = with_window(det, s["window"])
    if s["pitch_sd"] > 0 or s["octave_rate"] > 0:
        det = NoisyProsodyDetector(det, s["pitch_sd"], s["octave_rate"], rng=np.random.SeedSequence([EVALUATION_BASE_SEED, 7]))
    return det


def design(size: str) -> dict:
    """The design of one size: variants, teachers, conditions, demonstrations, sessions, situations, base seed."""
    if size not in SIZES:
        raise CuebenchError(f"robustness experiment size: expected one of {', '.join(SIZES)}, got {size!r}")
    return {"variants": {v: settings(v) for v in VARIANTS}, "teachers": list(TEACHERS),
            "conditions": ",".join(SIZE_CONDITIONS[size]), "n_demos": N_DEMOS, **SIZES[size],
            "base_seed": EVALUATION_BASE_SEED, "size": size}


def run_variant(variant: str, teacher: str, n_sessions: int, n_situations: int, jobs: int = 1,
                progress: bool = False, conditions=CONDITIONS) -> xr.Dataset:
    """One (variant, teacher) experiment; ``none`` left out where :data:`SAME_MOTION` shares it."""
    s = settings(variant)
    conds = [c for c in conditions if not (c == "none" and variant in SAME_MOTION)]
    return run_protocol_experiment(teacher, N_DEMOS, ",".join(conds), n_sessions, n_situations,
                                   EVALUATION_BASE_SEED, jobs=jobs, progress=progress, cue_fault=s["cue_fault"],
                                   sensor_noise=s["sensor_noise"], detector=variant_detector(variant))


def run_robustness(size: str, jobs: int = 1, progress: bool = False) -> xr.Dataset:
    """Every variant and teacher at ``size``: ``success`` over (variant, teacher, condition, session, situation)."""
    d = design(size)
    runs, costs = {}, {}
    for teacher in TEACHERS:
        for variant in VARIANTS:
            ds = run_variant(variant, teacher, d["n_sessions"], d["n_situations"], jobs, progress,
                             conditions=SIZE_CONDITIONS[size])
            costs[f"{variant}|{teacher}"] = {k: float(ds.attrs[k]) for k in (
                "preparation_cpu_s", "episodes_cpu_s", "preparation_s", "episodes_s")}
            costs[f"{variant}|{teacher}"]["episodes"] = int(ds["success"].size)
            runs[(variant, teacher)] = ds["success"]
    cells = []
    for variant in VARIANTS:
        per_teacher = []
        for teacher in TEACHERS:
            y = runs[(variant, teacher)]
            if variant in SAME_MOTION:
                y = xr.concat([runs[(SAME_MOTION[variant], teacher)].sel(condition=["none"]), y], dim="condition")
            per_teacher.append(y.sel(condition=list(SIZE_CONDITIONS[size])))
        cells.append(xr.concat(per_teacher, dim=pd.Index(list(TEACHERS), name="teacher")))
    success = xr.concat(cells, dim=pd.Index(list(VARIANTS), name="variant"))
    out = xr.Dataset({"success": success.astype(np.int8)})
    out["success"].attrs["description"] = "1 when the cylinder ended stacked on the cube"
    out.attrs.update(size=size, n_sessions=d["n_sessions"], n_situations=d["n_situations"], demos=N_DEMOS,
                     base_seed=d["base_seed"], conditions=d["conditions"], tuned_alpha=TUNED_ALPHA,
                     bayes_default=DEFAULT_BAYES_MODEL, variants_json=json.dumps(d["variants"]),
                     groups_json=json.dumps({v: g for v, (g, _) in VARIANTS.items()}), costs_json=json.dumps(costs))
    return out


def cell_name(variant: str, condition: str) -> str:
    """The name of a (variant, condition) row in a teacher's success fit."""
    return f"{variant} | {condition}"


def summarize_robustness(ds: xr.Dataset, draws: int = DRAWS, seed: int = 0) -> dict:
    """One hierarchical success fit per teacher over every (variant, condition), with each variant's
    conditions contrasted with its ``none`` (:func:`cuebench.models.success_analysis.success.fit_success`); a fit that
    fails its checks is refitted once with twice the draws (as :func:`cuebench.sim.loop.experiment.summarize`)."""
    out = {}
    for teacher in ds["teacher"].values:
        sub = ds["success"].sel(teacher=teacher)
        names = [cell_name(v, c) for v in sub["variant"].values for c in sub["condition"].values]
        y = sub.transpose("variant", "condition", "session", "situation").values
        y = y.reshape(-1, *y.shape[2:])
        pairs = [(cell_name(v, c), cell_name(v, "none")) for v in sub["variant"].values
                 for c in sub["condition"].values if c != "none"]
        fit = fit_success(y, names, pairs=pairs, draws=draws, tune=draws, seed=seed, cores=available_cores())
        if not fit["diagnostics"]["converged"]:
            fit = fit_success(y, names, pairs=pairs, draws=2 * draws, tune=2 * draws, seed=seed,
                              target_accept=0.95, cores=available_cores())
        out[str(teacher)] = fit
    return out


def contrast_table(summary: dict) -> pd.DataFrame:
    """Rows (teacher, variant, condition): the population contrast to ``none`` (mean, 94% HDI) and both rates."""
    rows = []
    for teacher, fit in summary.items():
        conds = fit["conditions"]
        for c in fit["contrasts"]:
            variant, condition = c["a"].split(" | ")
            rows.append({"teacher": teacher, "variant": variant, "condition": condition,
                         "success": conds[c["a"]]["population"]["mean"],
                         "none": conds[c["b"]]["population"]["mean"], "contrast": c["mean"],
                         "hdi_low": c["hdi94"][0], "hdi_high": c["hdi94"][1],
                         "converged": bool(fit["diagnostics"]["converged"])})
    return pd.DataFrame(rows)


def _inputs(size: str) -> dict:
    out = {"design": design(size), "tuned_alpha": TUNED_ALPHA, "bayes_default": DEFAULT_BAYES_MODEL,
           "shape_prior": SHAPE_PRIOR.key()["sha256"], "speech_detector": DETECTOR.key()["sha256"],
           "draws": SIZE_DRAWS[size], "code_sha256": source_digest(CODE)}
    if "bayes-trust" in SIZE_CONDITIONS[size]:
        out["trust_prior"] = TRUST_PRIOR.key()["sha256"]
    return out


def _check(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if "success" not in ds or ds["success"].dims != ("variant", "teacher", "condition", "session", "situation"):
            raise CuebenchError(f"{path}: not a robustness experiment file (no 5-d 'success')")
    json.loads(summary_path(path).read_text())


def _builder(size: str):
    def build(path: Path) -> None:
        jobs = count_from_env(JOBS_ENV, available_cores(), "worker processes")
        ds = run_robustness(size, jobs=jobs, progress=True)
        write_json(summarize_robustness(ds, draws=SIZE_DRAWS[size], seed=EVALUATION_BASE_SEED),
                   summary_path(path))   # the summary first
        write_netcdf(ds, path)
    return build


def robustness_derived(size: str) -> Derived:
    """The derived file of one size (its own file name and key)."""
    d = design(size)
    return Derived("experiment_robustness", f"experiment_robustness_{size}.nc", build=_builder(size),
                   inputs=lambda: _inputs(size), check=_check, companions=(f"experiment_robustness_{size}.json",),
                   needs=("speech_detector", "shape_prior"), expected_s=EXPECTED_S[size],
                   description=f"{len(VARIANTS)} variants x {', '.join(TEACHERS)} teachers, {N_DEMOS} demos, "
                               f"{d['conditions']}: {d['n_sessions']} evaluation sessions x {d['n_situations']} "
                               f"situations ({size} size)")


#: The derivative of the size the environment selects (``CUEBENCH_FULL``, read once at import).
ROBUSTNESS_EXPERIMENT = robustness_derived(size_name())


def load() -> tuple[xr.Dataset, dict]:
    """The robustness experiment of the selected size and its success fits (built first when missing or stale)."""
    return load_with_summary(ROBUSTNESS_EXPERIMENT)
