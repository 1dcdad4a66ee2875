"""Annotate a demonstration set with the social-cue traces of Section III (Eqs. 1-2).

:func:`annotate` adds to a set (``cuebench.models.common.data`` format) the trace ``p_<cue>`` of each
registered cue it computes (:data:`cuebench.sim.teacher.cue_sources.CUES`), by default

``p_gaze``      (demo, time, object)  gaze saliency of each object (Table II, Eq. 1;
                :mod:`cuebench.sim.teacher.cue_sources.gaze`)
``gaze_flag``   (demo, time)          :mod:`cuebench.models.cues.gaze` flag of each step (0 = elliptical cut)
``p_speech``    (demo, time)          attention heard in the narration (Table III, Eq. 2;
                :mod:`cuebench.sim.teacher.cue_sources.speech`)

Each cue draws its noise from its own stream of the seed, so a cue's trace does not depend on
which other cues are computed. A session's cue fault (``cue_fault``, :mod:`cuebench.sim.teacher.faults`)
acts here on the traces (or, for ``swap-gaze``, already in the teacher's head traces). The teacher's
voice (``teacher_voice``: espeak-ng or a recorded speaker, :mod:`cuebench.sim.teacher.real_voice`) is the
set's own unless given.
"""
from __future__ import annotations

import xarray as xr
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.data import cue_variable, object_names, validate_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher.cue_sources import CUES, get
from cuebench.sim.teacher.cue_sources.gaze import DEFAULT_HALF_ANGLE, gaze_traces, table_height
from cuebench.sim.teacher.cue_sources.speech import has_audio, recorded_speech_trace, speech_source, speech_traces
from cuebench.sim.teacher import real_voice
from cuebench.sim.teacher.faults import check_cue_fault, narration_stress, set_fault, with_fault
from cuebench.sim.teacher.real_voice import check_voice

__all__ = ["DEFAULT_HALF_ANGLE", "annotate", "gaze_traces", "has_audio", "recorded_speech_trace", "speech_source",
           "speech_traces", "table_height"]


def annotate(ds: xr.Dataset, detector=None, seed: int = 0, half_angle: float = DEFAULT_HALF_ANGLE,
             cue_fault=None, voice=None, narrate=None, speech: bool = True,
             on_degenerate: str = "uniform", use_audio: bool = True, progress: bool = False,
             cues=None, parameters=None, teacher_voice=None) -> xr.Dataset:
    """Return a copy of ``ds`` with the traces of the registered cues, by default ``p_gaze``,
    ``gaze_flag`` and (``speech=True``) ``p_speech``.

    ``attrs["speech_source"]`` says where ``p_speech`` was heard: ``"recorded audio"`` (every
    demonstration carries the teacher's speech, ``use_audio``), ``"synthesized narration"``, or
    ``"recorded audio for demos i j ..., synthesized narration for the others"``.
    Traces of registered cues not computed are dropped (a set never mixes old and new ones).

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with ``head_position``, ``head_direction`` (demo, time, space),
        ``duration`` and ``grasp_time``, ``release_time`` (or ``this_time``, ``there_time``).
    detector : object with ``attention(audio, sr) -> (times (m,), p (m,))``, optional
        Default ``cuebench.sim.teacher.detector.default_detector()``.
    seed : int
        Seeds the gaze noise and the narration (same seed, same traces).
    half_angle : float
        Cone of vision half angle, radians (default 5 degrees).
    cue_fault : str, optional
        The session's cue fault (:data:`cuebench.sim.teacher.faults.CUE_FAULTS`); default the one
        the set was recorded with (``attrs["cue_fault"]``, else ``"none"``). ``"swap-gaze"`` lives
        in the head traces, so it must be the set's own; it is recorded in ``attrs["cue_fault"]``.
    voice : optional
        Passed to the narrator (with ``teacher_voice="real"`` the speaker, default
        :func:`cuebench.sim.teacher.real_voice.session_speaker` of ``seed``).
    narrate : callable, optional
        ``narrate(grasp_t, release_t, duration, voice=None, rng=None) -> (audio, sr)``;
        default the narrator of ``teacher_voice``.
    speech : bool
        ``False`` annotates gaze only (no audio synthesis); ignored when ``cues`` is given.
    on_degenerate : {"uniform", "zero"}
        Gaze saliency on steps whose cut is not an ellipse ahead of the head
        (:func:`cuebench.models.cues.gaze.saliency`): ``1/M`` per object, or 0 (no spotlight).
    progress : bool
        A bar on stderr over the demonstrations while the speech traces are computed (the long part).
    cues : sequence of str, optional
        Registered cues to compute, in this order (default ``("gaze", "speech")``, or ``("gaze",)``
        when ``speech=False``).
    parameters : dict of cue name -> dict, optional
        Further parameters of a cue (its module's ``PARAMETERS``), over the ones above.
    teacher_voice : {"espeak", "real"}, optional
        Who narrates (:data:`cuebench.sim.teacher.real_voice.VOICES`): espeak-ng
        (:func:`cuebench.sim.teacher.voice.narrate`) or a recorded speaker the detector never heard
        (:func:`cuebench.sim.teacher.real_voice.narrate`); default the set's own (``attrs["voice"]``,
        else ``"espeak"``). Recorded in ``attrs["voice"]`` (and the speaker in ``attrs["narration_speaker"]``).
    """
    ds = validate_demo_set(ds)
    half_angle = float(as_float_array(half_angle, "half_angle", ndim=0))
    names = tuple(cues) if cues is not None else (("gaze", "speech") if speech else ("gaze",))
    fault = _fault(ds, cue_fault)
    teacher_voice = check_voice(ds.attrs.get("voice") if teacher_voice is None else teacher_voice)
    if teacher_voice == "real":
        narrate = narrate or real_voice.narrate
        voice = voice or real_voice.session_speaker(seed)
    own = {"gaze": dict(half_angle=half_angle, on_degenerate=on_degenerate),
           "speech": dict(detector=detector, stress=narration_stress(fault), voice=voice, narrate=narrate,
                          use_audio=use_audio, progress=progress)}
    params = _cue_parameters(names, own, parameters)
    made = {name: get(name).traces(ds, seed, **params[name]) for name in names}
    out = ds.drop_vars([v for cue in CUES.values() for v in (cue_variable(cue.NAME), *cue.EXTRA_VARS) if v in ds])
    for cue in CUES.values():
        for key in cue.SET_ATTRS:
            out.attrs.pop(key, None)
    if "object" in out.coords:
        out = out.drop_vars("object")
    out = out.assign_coords(object=object_names(ds))
    for name, tr in made.items():
        var = cue_variable(name)
        out[var] = (CUES[name].DIMS, tr.values)
        out[var].attrs.update(tr.attrs)
        for extra, (dims, values, attrs) in tr.extra.items():
            out[extra] = (dims, values)
            out[extra].attrs.update(attrs)
    for name, tr in made.items():
        out.attrs.update(tr.set_attrs)
    out.attrs.update(cue_seed=int(seed), voice=teacher_voice)
    out.attrs.pop("narration_speaker", None)
    if teacher_voice == "real":
        out.attrs["narration_speaker"] = voice
    return validate_demo_set(with_fault(out, fault))


def _fault(ds: xr.Dataset, cue_fault) -> str:
    """The fault to apply: ``cue_fault``, else the set's; ``swap-gaze`` only on (and always on) a set recorded with it."""
    recorded = set_fault(ds)
    fault = recorded if cue_fault is None else check_cue_fault(cue_fault)
    if (fault == "swap-gaze") != (recorded == "swap-gaze"):
        raise CuebenchError(f"cue fault {fault!r}: this set was recorded with {recorded!r}, and swap-gaze lives in "
                            "the teacher's head traces (record the set with that fault, cuebench demos --cue-fault)")
    return fault


def _cue_parameters(names, own: dict, parameters) -> dict:
    """Each cue's keyword arguments: annotate's own for gaze and speech, then ``parameters``."""
    parameters = dict(parameters or {})
    unknown = [n for n in parameters if n not in names]
    if unknown:
        raise CuebenchError(f"parameters: for cues {unknown} that are not computed (cues: {', '.join(names)})")
    out = {}
    for name in names:
        cue = get(name)
        p = {**own.get(name, {}), **dict(parameters.get(name, {}))}
        bad = sorted(set(p) - set(cue.PARAMETERS))
        if bad:
            raise CuebenchError(f"cue {name}: unknown parameters {bad}; it takes {sorted(cue.PARAMETERS)}")
        out[name] = p
    return out
