"""Study 06's real-voice arm: the default cue model heard in the teacher's real voice, paired with espeak.

The naive design of :mod:`cuebench.sim.loop.population_experiments` is run again on its first
sessions (:data:`SIZES`) with ``voice="real"`` (:mod:`cuebench.sim.teacher.real_voice`: a recorded
speaker the default detector was not trained on, never enrolled) and the default cue model
(``bayes``) only. Session ``i`` is the naive experiment's session ``i`` (same seed), so its
demonstrations and test situations are the same; what differs is the narration the robot hears, and
so ``p_speech`` and the covariance scale. The file puts three conditions over those sessions and
all their situations: ``none`` and ``bayes-espeak`` (the naive experiment's ``none`` and ``bayes``)
and ``bayes-real`` (this run), with the hierarchical success analysis
(:func:`cuebench.sim.loop.experiment.summarize`) and the contrasts of :data:`PAIRS` beside it.

Two sizes, chosen by ``CUEBENCH_FULL`` as study 10's (:func:`cuebench.sim.loop.peer_experiments.size_name`):
``small`` for ``make report``, ``full`` (every session of the naive design) for ``make report-full``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json, write_netcdf
from cuebench.sim.derived import Derived, source_digest
from cuebench.sim.loop import population_experiments as pe
from cuebench.sim.loop.bayes_priors import SHAPE_PRIOR
from cuebench.sim.loop.experiment import summarize
from cuebench.sim.loop.peer_experiments import size_name
from cuebench.sim.loop.protocol import run_protocol_experiment
from cuebench.sim.teacher.detector import DETECTOR

#: Sessions of the naive design per size (each with all of its test situations).
SIZES = {"small": {"n_sessions": 8}, "full": {"n_sessions": pe.DESIGNS["naive"]["n_sessions"]}}
#: The conditions of the file: the naive experiment's two and this run's.
CONDITIONS = ("none", "bayes-espeak", "bayes-real")
#: The contrasts reported (first minus second).
PAIRS = [("bayes-real", "bayes-espeak"), ("bayes-real", "none"), ("bayes-espeak", "none")]
EXPECTED_S = {"small": 60.0, "full": 140.0}
#: The paired variables that must agree between the two runs (same sessions, same situations, same demos).
_PAIRED = ("cylinder", "cube", "cylinder_yaw", "cube_yaw", "demo_cylinder", "demo_cube", "demo_cube_yaw")


def run_real(size: str, jobs: int = 1, progress: bool = False) -> xr.Dataset:
    """The naive design's first sessions with the real voice and the default cue model (nothing written)."""
    if size not in SIZES:
        raise CuebenchError(f"voice experiment size: expected one of {', '.join(SIZES)}, got {size!r}")
    d = pe.DESIGNS["naive"]
    return run_protocol_experiment(d["teacher"], d["n_demos"], "bayes", SIZES[size]["n_sessions"], d["n_situations"],
                                   d["base_seed"], alpha=d["alpha"], jobs=jobs, progress=progress, voice="real")


def paired(naive: xr.Dataset, real: xr.Dataset) -> xr.Dataset:
    """One dataset over :data:`CONDITIONS`: ``naive``'s ``none`` and ``bayes`` on ``real``'s sessions, and ``real``'s ``bayes``.

    Raises :class:`CuebenchError` if the sessions, situations or demonstrated situations differ.
    """
    sessions = real["session"].values
    if not np.isin(sessions, naive["session"].values).all():
        raise CuebenchError("voice experiment: the real-voice sessions are not among the naive experiment's")
    espeak = naive.sel(session=sessions)
    for v in _PAIRED:
        if not np.array_equal(espeak[v].values, real[v].values):
            raise CuebenchError(f"voice experiment: {v} differs between the two runs (not paired)")
    success = xr.concat([espeak["success"].sel(condition="none"), espeak["success"].sel(condition="bayes"),
                         real["success"].sel(condition="bayes")], dim="condition")
    out = espeak.drop_vars(["success", "grasp_error", "drop_error", "condition"]).assign(success=success.drop_vars(
        "condition", errors="ignore"))
    for err in ("grasp_error", "drop_error"):
        out[err] = xr.concat([espeak[err].sel(condition="none"), espeak[err].sel(condition="bayes"),
                              real[err].sel(condition="bayes")], dim="condition").drop_vars("condition", errors="ignore")
    out = out.assign_coords(condition=list(CONDITIONS))
    out.attrs.update({k: real.attrs[k] for k in ("teacher", "demos", "base_seed", "package_version")},
                     voices_json=json.dumps({"none": "espeak", "bayes-espeak": "espeak", "bayes-real": "real"}),
                     real_preparation_cpu_s=float(real.attrs["preparation_cpu_s"]),
                     real_episodes_cpu_s=float(real.attrs["episodes_cpu_s"]))
    return out


def _inputs(size: str) -> dict:
    return {"size": size, "sizes": SIZES, "naive": pe.NAIVE_EXPERIMENT.key()["sha256"],
            "shape_prior": SHAPE_PRIOR.key()["sha256"], "speech_detector": DETECTOR.key()["sha256"],
            "draws": pe.DRAWS, "code_sha256": source_digest(pe.CODE)}


def _builder(size: str):
    def build(path: Path) -> None:
        naive, _ = pe.load("naive")
        ds = paired(naive, run_real(size, jobs=pe._jobs(), progress=True))
        summary = summarize(ds, draws=pe.DRAWS, seed=int(ds.attrs["base_seed"]) % (2 ** 31), pairs=PAIRS)
        write_json(summary, pe.summary_path(path))   # the summary first: the NetCDF's presence marks completion
        write_netcdf(ds, path)
    return build


def _check(path: Path) -> None:
    with xr.open_dataset(path) as ds:
        if list(ds["condition"].values) != list(CONDITIONS):
            raise CuebenchError(f"{path}: not a voice experiment file (conditions {list(ds['condition'].values)})")
    json.loads(pe.summary_path(path).read_text())["conditions"]


def voice_derived(size: str) -> Derived:
    """The derived file of one size (its own file name and key)."""
    return Derived("experiment_voice", f"experiment_voice_{size}.nc", build=_builder(size),
                   inputs=lambda: _inputs(size), check=_check, companions=(f"experiment_voice_{size}.json",),
                   needs=("speech_detector", "shape_prior", "experiment_naive"), expected_s=EXPECTED_S[size],
                   description=f"naive teacher, bayes with the real voice beside espeak: the naive experiment's first "
                               f"{SIZES[size]['n_sessions']} sessions ({size} size)")


#: The derivative of the size the environment selects (read once, at import).
VOICE_EXPERIMENT = voice_derived(size_name())


def load() -> tuple[xr.Dataset, dict]:
    """The paired outcomes and their summary at the selected size (built first when missing or stale)."""
    return pe.load_with_summary(VOICE_EXPERIMENT)


def hearing(n: int = 8, seed: int = 0):
    """What the default detector hears of each narrator: ``n`` narrations each, one row per narrator.

    Every narration lasts 6-10 s with the grasp in its first half and the release 1.5 s or more
    later (drawn from ``seed``; the same times for every narrator). The espeak narration is heard as
    in the experiments (a listener who knows the voice, :func:`cuebench.sim.teacher.voice.listened_state`),
    each real voice from the detector's cold start. Columns: the fraction of stressed words with
    ``p^S > 0.5`` within the window W of the word, the fraction of frames farther than W from every
    stressed word above 0.5, and the mean ``p^S`` near and far
    (:func:`cuebench.sim.teacher.word_stress.stress_labels`).
    """
    import pandas as pd
    from cuebench.sim.teacher import real_voice, voice
    from cuebench.sim.teacher.detector import default_detector
    from cuebench.sim.teacher.real_corpus import NARRATION_SPEAKERS
    from cuebench.sim.teacher.word_stress import stress_labels

    det = default_detector()
    draw = np.random.default_rng(seed)
    times = []
    for _ in range(int(n)):
        dur = draw.uniform(6.0, 10.0)
        grasp = draw.uniform(1.5, dur / 2)
        times.append((grasp, draw.uniform(grasp + 1.5, dur - 0.5), dur))
    rows = []
    for who in ("espeak", *NARRATION_SPEAKERS):
        hits, near_all, far_all = [], [], []
        for k, (g, r, dur) in enumerate(times):
            rng = np.random.default_rng([seed, k])
            if who == "espeak":
                audio, sr, segs = voice.narrate(g, r, dur, rng=rng, return_segments=True)
                t, p = det.attention(audio, sr, running=voice.listened_state(None, det.method))
            else:
                audio, sr, segs = real_voice.narrate(g, r, dur, voice=who, rng=rng, return_segments=True)
                t, p = det.attention(audio, sr)
            far = np.ones(t.size, bool)
            for s in (s for s in segs if s["stressed"]):
                near, far_s = stress_labels(t, (s["start"], s["end"]), det.window)
                hits.append(bool(np.any(p[near] > 0.5)))
                near_all.append(p[near])
                far &= far_s
            far_all.append(p[far])
        near_p, far_p = np.concatenate(near_all), np.concatenate(far_all)
        rows.append({"narrator": who if who == "espeak" else f"real: {who}", "narrations": int(n),
                     "stressed words heard (p^S > 0.5 within W)": float(np.mean(hits)),
                     "far frames above 0.5": float(np.mean(far_p > 0.5)),
                     "mean p^S near": float(near_p.mean()), "mean p^S far": float(far_p.mean())})
    return pd.DataFrame(rows)
