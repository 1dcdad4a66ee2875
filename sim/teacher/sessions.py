"""Evaluation of the teaching loop: success in situations the robot never saw.

A session is: a simulated teacher gives N demonstrations (optionally annotated
with gaze and speech cues), the robot learns the skill and reproduces it in M
new situations drawn from the same seed. Everything derives from one seed
through :class:`numpy.random.SeedSequence`, so a seed gives the same numbers.
Situations run in parallel with joblib (locally) or on a Dask cluster
(``scheduler=ADDRESS``, joblib's dask backend); results are identical.
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.errors import CuebenchError
from cuebench.sim.teacher.cues import annotate
from cuebench.sim.teacher.demonstrator import PROFILES, Teacher
from cuebench.sim.world.situations import Situation, sample_situations


def seeds(seed: int) -> dict:
    """Independent streams of one session: teacher, test situations, cues, model."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise CuebenchError(f"seed: must be a non-negative integer, got {seed!r}")
    ss = np.random.SeedSequence(int(seed)).spawn(4)
    return {k: int(s.generate_state(1)[0]) for k, s in zip(("teacher", "situations", "cues", "model"), ss)}


def session_demos(teacher: str, n_demos: int, seed: int, cues: bool = True, *, gaze_error=None,
                  speech_error=None, sensor_noise: float = 1.0, detector=None, spread: float | None = None,
                  cue_reliability=None) -> xr.Dataset:
    """The teacher's demonstrations of one session, annotated with cue traces when ``cues``.

    ``spread`` and ``cue_reliability`` go to :class:`cuebench.sim.teacher.demonstrator.Teacher`
    (near-copies with that spread; the session's cue quality, else drawn from the profile's population).
    """
    if teacher not in PROFILES:
        raise CuebenchError(f"teacher: expected one of {PROFILES}, got {teacher!r}")
    if int(n_demos) < 2:
        raise CuebenchError(f"demos: need at least 2 demonstrations to learn from, got {n_demos}")
    s = seeds(seed)
    ds = Teacher(teacher, seed=s["teacher"], gaze_error=gaze_error, sensor_noise=sensor_noise, spread=spread,
                 cue_reliability=cue_reliability).demo_set(int(n_demos))
    if cues:
        ds = annotate(ds, detector=detector, seed=s["cues"], speech_error=speech_error)
    return ds


def new_situations(n: int, seed: int) -> list[Situation]:
    if int(n) < 1:
        raise CuebenchError(f"situations: need at least 1, got {n}")
    return sample_situations(int(n), np.random.default_rng(seeds(seed)["situations"]))


