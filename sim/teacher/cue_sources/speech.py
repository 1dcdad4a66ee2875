"""The speech cue: attention heard in the teacher's voice, Table III's prosody HMMs (Eq. 2).

A demonstration that carries the teacher's recorded speech (variables ``audio``,
``audio_length``, ``audio_offset`` as :mod:`cuebench.sim.teacher.session_folder` imports them) is
heard from it (:func:`recorded_speech_trace`). Any other demonstration is narrated "You take THIS and you put it THERE" by
:func:`cuebench.sim.teacher.voice.narrate` with the stresses at the times the teacher says "this"
and "there" (the set's ``this_time`` / ``there_time`` when present, as
:mod:`cuebench.sim.teacher.demonstrator` writes them, else ``grasp_time`` / ``release_time``), mapped
onto the demo's own clock (``t_own = t_rescaled * duration / set_duration``); the detector
(``cuebench.sim.teacher.detector.default_detector()`` unless given) turns the audio into
``p^S`` every 10 ms, which is put onto the set's rescaled axis by
:func:`cuebench.models.cues.fusion.resample_cues_to`. A speaker-normalised detector
(``norm="speaker"``, the default one) hears the synthesized narration as a robot that has
listened to this teacher before: its running speaker estimate starts from the narration
voice's neutral corpus sentences (:func:`cuebench.sim.teacher.voice.listened_state`), not
from the narration's first frame (a 1-10 s narration alone is too short a baseline: its
stressed words would raise the estimate they are compared with). Any other narrator, such as the
teacher's real voice (:func:`cuebench.sim.teacher.real_voice.narrate`, a speaker the detector was
not trained on), is heard unenrolled: from the detector's speaker-independent cold start.

``stress``: passed to the narrator as ``narrate(..., stress=stress)``: ``"correct"``
(default) stresses "this" and "there", ``"swap"`` "take" and "put it" (the wrong words, heard
just before each event), ``"none"`` nothing (see :func:`cuebench.sim.teacher.voice.narrate`); the
session's cue faults ``swap-speech`` and ``speech-off`` (:mod:`cuebench.sim.teacher.faults`) set it.
A narrator without a ``stress`` keyword raises :class:`CuebenchError` for any value but ``"correct"``.

Its trace ``p_speech`` is (demo, time): what is heard applies to every object frame.
``attrs["speech_source"]`` of the set says where it was heard (:func:`speech_source`).
"""
from __future__ import annotations

import inspect

import numpy as np
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import resample_cues_to
from cuebench.sim.teacher.detector import default_detector
from cuebench.sim.teacher.voice import listened_state
from cuebench.sim.teacher.voice import narrate as voice_narrate

from cuebench.sim.teacher.cue_sources.base import Traces

NAME = "speech"
DIMS = ("demo", "time")
STREAM = 1
SET_ATTRS = ("speech_source",)
EXTRA_VARS = ()
PARAMETERS = {"detector": None, "stress": "correct", "voice": None, "narrate": None, "use_audio": True,
              "progress": False}


def has_audio(ds: xr.Dataset) -> np.ndarray:
    """Which demonstrations carry the teacher's recorded speech (``audio``, ``audio_length`` > 0), (demo,) bool."""
    if "audio" not in ds:
        return np.zeros(ds.sizes["demo"], bool)
    for name in ("audio_length", "audio_offset"):
        if name not in ds:
            raise CuebenchError(f"demonstration set: 'audio' without '{name}'")
    n = np.asarray(ds["audio_length"].values)
    if np.any(n < 0) or np.any(n > ds.sizes["audio_sample"]):
        raise CuebenchError("demonstration set: 'audio_length' outside 0..the stored samples")
    return n > 0


def recorded_speech_trace(ds: xr.Dataset, demo: int, detector) -> np.ndarray:
    """Eq. 2 on demonstration ``demo``'s recorded audio, on the set's axis, ``(time,)``.

    The audio's first sample plays at ``audio_offset`` on the demonstration's own clock; the
    detector's ``p^S`` (every 10 ms) is put onto the rescaled axis by the same time warp as the
    motion (``t_own = t * duration / T``); steps outside the audio get 0 (nothing heard).
    """
    rate = int(ds["audio"].attrs.get("rate", 16000))
    n = int(ds["audio_length"].values[demo])
    audio = np.asarray(ds["audio"].values[demo, :n], float)
    try:
        times, p = detector.attention(audio, rate)
    except CuebenchError as exc:
        raise CuebenchError(f"demo {demo}: recorded audio: {exc}") from None
    set_duration = float(ds.attrs.get("duration", ds["time"].values[-1]))
    own = ds["time"].values * float(ds["duration"].values[demo]) / set_duration
    if len(times) == 0:
        return np.zeros_like(own)
    return np.interp(own, np.asarray(times) + float(ds["audio_offset"].values[demo]), p, left=0.0, right=0.0)


def _narration_listener(detector, narrate, voice) -> dict:
    """Keyword arguments of ``detector.attention`` for the synthesized narration: the running speaker
    estimate of a listener who knows the narration voice, for a speaker-normalised detector hearing
    :func:`cuebench.sim.teacher.voice.narrate` (another narrator's voice is unknown: nothing)."""
    if getattr(detector, "norm", None) != "speaker" or narrate is not voice_narrate:
        return {}
    return {"running": listened_state(voice, detector.method)}


def speech_traces(ds: xr.Dataset, detector=None, stress: str = "correct", voice=None, narrate=None, seed=0,
                  use_audio: bool = True, progress: bool = False):
    """Speech attention of every demonstration on the set's axis, ``(demo, time)``.

    Demonstrations that carry recorded audio (``use_audio``) are heard from it
    (:func:`recorded_speech_trace`); the others from the synthesized narration.
    """
    narrate = narrate or voice_narrate
    detector = detector or default_detector()
    recorded = has_audio(ds) if use_audio else np.zeros(ds.sizes["demo"], bool)
    if stress not in ("correct", "swap", "none"):
        raise CuebenchError(f"stress: expected 'correct', 'swap' or 'none', got {stress!r}")
    if stress != "correct" and recorded.any():
        raise CuebenchError(f"stress={stress!r} changes the synthesized narration, but this set carries "
                            "the teacher's recorded audio (ignore it to synthesize instead)")
    if recorded.all():
        return np.stack([recorded_speech_trace(ds, k, detector) for k in _bar(ds.sizes["demo"], progress)])
    kwargs = {}
    if stress != "correct":
        try:
            accepts = "stress" in inspect.signature(narrate).parameters
        except (TypeError, ValueError):
            accepts = False
        if not accepts:
            raise CuebenchError(f"stress={stress!r}: the narrator takes no 'stress' argument")
        kwargs["stress"] = stress
    set_duration = float(ds.attrs.get("duration", ds["time"].values[-1]))
    say_this, say_there = ("this_time", "there_time") if {"this_time", "there_time"} <= set(ds) \
        else ("grasp_time", "release_time")
    for name in (say_this, say_there, "duration"):
        if name not in ds:
            raise CuebenchError(f"demonstration set: missing variable '{name}' needed for the narration")
    seeds = np.random.SeedSequence([int(seed), STREAM]).spawn(ds.sizes["demo"])
    heard = _narration_listener(detector, narrate, voice)
    out = np.empty((ds.sizes["demo"], ds.sizes["time"]))
    for k in _bar(ds.sizes["demo"], progress):
        if recorded[k]:
            out[k] = recorded_speech_trace(ds, k, detector)
            continue
        dur = float(ds["duration"].values[k])
        scale = dur / set_duration
        grasp = float(ds[say_this].values[k]) * scale
        release = float(ds[say_there].values[k]) * scale
        try:
            audio, sr = narrate(grasp, release, dur, voice=voice, rng=np.random.default_rng(seeds[k]), **kwargs)
            times, p = detector.attention(audio, sr, **heard)
        except CuebenchError as exc:
            raise CuebenchError(f"demo {k}: {exc}") from None
        out[k] = resample_cues_to(ds, times, p, k)
    return out


def _bar(n: int, progress: bool):
    """``range(n)``, with a text bar on stderr when ``progress`` (one step per demonstration)."""
    if not progress:
        return range(n)
    from tqdm import tqdm   # plain text bar, as evaluate's

    return tqdm(range(n), desc="speech", leave=False)


def speech_source(recorded) -> str:
    """The ``speech_source`` attribute for a (demo,) mask of demonstrations heard from recorded audio."""
    recorded = np.asarray(recorded, bool)
    if recorded.all():
        return "recorded audio"
    if not recorded.any():
        return "synthesized narration"
    return ("recorded audio for demos " + " ".join(str(k) for k in np.flatnonzero(recorded))
            + ", synthesized narration for the others")


def traces(ds: xr.Dataset, seed: int = 0, detector=None, stress: str = "correct", voice=None, narrate=None,
           use_audio: bool = True, progress: bool = False):
    """Speech attention of every demonstration (Eq. 2) and where it was heard.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with ``duration`` and ``grasp_time``, ``release_time`` (or ``this_time``,
        ``there_time``), and optionally recorded ``audio``.
    seed : int
        Seeds the narration (stream :data:`STREAM`).
    detector : object with ``attention(audio, sr) -> (times (m,), p (m,))``, optional
        Default ``cuebench.sim.teacher.detector.default_detector()``.
    stress : {"correct", "swap", "none"}
        Which words the narration stresses (module docstring).
    voice : optional
        Passed to the narrator.
    narrate : callable, optional
        ``narrate(grasp_t, release_t, duration, voice=None, rng=None) -> (audio, sr)``;
        default :func:`cuebench.sim.teacher.voice.narrate`.
    use_audio : bool
        Hear recorded audio where a demonstration carries it (else synthesize every narration).
    progress : bool
        A bar on stderr over the demonstrations.

    Returns
    -------
    cuebench.sim.teacher.cue_sources.Traces
        ``values`` (demo, time) in [0, 1].
    """
    p = speech_traces(ds, detector, stress, voice, narrate, seed, use_audio, progress)
    heard = has_audio(ds) if use_audio else np.zeros(ds.sizes["demo"], bool)
    return Traces(p, attrs=dict(long_name="speech attention (Eq. 2)", stress=stress),
                  set_attrs={"speech_source": speech_source(heard)})
