"""Seeded teacher sessions: the seed streams of a session, its demonstrations, and new test situations.

A session is a simulated teacher giving N demonstrations (annotated with the
gaze and speech cues the robot perceives) from one seed; :func:`seeds` splits
that seed into independent streams (teacher, situations, model, ...), so every
condition that shares a session sees the same demonstrations and test
situations. Used by evaluation, experiments, teaching curves and calibrations.
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher.cues import annotate
from cuebench.sim.teacher.demonstrator import PROFILES, Teacher
from cuebench.sim.teacher.real_voice import check_voice
from cuebench.sim.teacher.voice import narrate
from cuebench.sim.world.situations import Situation, sample_situations


def seeds(seed: int) -> dict:
    """Independent streams of one session: teacher, test situations, cues, model."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise CuebenchError(f"seed: must be a non-negative integer, got {seed!r}")
    ss = np.random.SeedSequence(int(seed)).spawn(4)
    return {k: int(s.generate_state(1)[0]) for k, s in zip(("teacher", "situations", "cues", "model"), ss)}


def session_demos(teacher: str, n_demos: int, seed: int, cues=True, *, cue_fault: str = "none",
                  sensor_noise: float = 1.0, detector=None, spread: float | None = None,
                  cue_reliability=None, voice: str = "espeak") -> xr.Dataset:
    """The teacher's demonstrations of one session, annotated with cue traces when ``cues``.

    ``cues``: ``True`` for the default cues of :func:`cuebench.sim.teacher.cues.annotate` (gaze and
    speech), ``False`` for none, or the names of the registered cues to compute.
    ``spread`` and ``cue_reliability`` go to :class:`cuebench.sim.teacher.demonstrator.Teacher`
    (near-copies with that spread; the session's cue quality, else drawn from the profile's population),
    and ``cue_fault`` (:mod:`cuebench.sim.teacher.faults`) to the teacher and the cues: a property of the
    session, the same demonstrations for every condition. ``voice`` is who narrates
    (:data:`cuebench.sim.teacher.real_voice.VOICES`), recorded in ``attrs["voice"]``.
    """
    if teacher not in PROFILES:
        raise CuebenchError(f"teacher: expected one of {PROFILES}, got {teacher!r}")
    if int(n_demos) < 2:
        raise CuebenchError(f"demos: need at least 2 demonstrations to learn from, got {n_demos}")
    s = seeds(seed)
    ds = Teacher(teacher, seed=s["teacher"], cue_fault=cue_fault, sensor_noise=sensor_noise, spread=spread,
                 cue_reliability=cue_reliability).demo_set(int(n_demos))
    ds.attrs["voice"] = check_voice(voice)
    if cues is not False and cues is not None and (cues is True or len(cues)):
        ds = annotate(ds, detector=detector, seed=s["cues"], cues=None if cues is True else tuple(cues))
    return ds


def new_situations(n: int, seed: int) -> list[Situation]:
    if int(n) < 1:
        raise CuebenchError(f"situations: need at least 1, got {n}")
    return sample_situations(int(n), np.random.default_rng(seeds(seed)["situations"]))




def with_recorded_narration(ds: xr.Dataset, demos=(0,), seed: int = 0, margin: float = 0.3) -> xr.Dataset:
    """A copy of ``ds`` carrying the narration of ``demos`` as if recorded (``audio``, ``audio_length``, ``audio_offset``).

    The narration of :func:`cuebench.sim.teacher.voice.narrate` ("You take THIS and you put it THERE",
    stresses at ``this_time``/``there_time`` on each demonstration's own clock) is cut to its words
    plus ``margin`` s either side and rounded to 16-bit values, as a microphone recording would be.
    """
    demos = sorted({int(k) for k in demos})
    if not demos or demos[0] < 0 or demos[-1] >= ds.sizes["demo"]:
        raise CuebenchError(f"demos: indices in 0..{ds.sizes['demo'] - 1}, got {demos}")
    T = float(ds.attrs.get("duration", ds["time"].values[-1]))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    clips, offsets = {}, {}
    for k in demos:
        dur = float(ds["duration"].values[k])
        this, there = (float(ds[v].values[k]) * dur / T for v in ("this_time", "there_time"))
        audio, sr, segs = narrate(this, there, dur, rng=rng, return_segments=True)
        a = max(0.0, segs[0]["start"] - margin)
        b = min(dur, segs[-1]["end"] + margin)
        i, j = int(round(a * sr)), int(round(b * sr))
        clips[k] = np.clip(np.round(audio[i:j] * 32768.0), -32768, 32767) / 32768.0
        offsets[k] = i / sr
    n = max(c.size for c in clips.values())
    audio = np.zeros((ds.sizes["demo"], n), np.float32)
    for k, c in clips.items():
        audio[k, :c.size] = c
    out = ds.copy()
    out["audio"] = (("demo", "audio_sample"), audio)
    out["audio"].attrs.update(long_name="teacher's speech, mono", rate=16000)
    out["audio_length"] = ("demo", np.array([clips[k].size if k in clips else 0 for k in range(ds.sizes["demo"])]))
    out["audio_length"].attrs["long_name"] = "audio samples per demonstration (0 = none)"
    out["audio_offset"] = ("demo", np.array([offsets.get(k, 0.0) for k in range(ds.sizes["demo"])]))
    out["audio_offset"].attrs["long_name"] = "own-clock time of the first audio sample (s)"
    return out
