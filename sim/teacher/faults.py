"""Cue faults: a teacher whose cues are wrong, one setting for a whole session (issue "wrong cues").

A fault is a property of the session: every condition of an experiment learns from the same
faulty demonstrations. The names (:data:`CUE_FAULTS`) and where each acts:

``none``         the cues as the teacher gives them
``swap-gaze``    the teacher looks at the other object before each event (the cube before the
                 grasp, the cylinder before the release): the head moves there
                 (:class:`cuebench.sim.teacher.demonstrator.Teacher`); the hand's motion is unchanged
``swap-speech``  the stress falls on the other words, "take" and "put it", just before each event
                 ("this" and "there" said flat; the narrator's ``stress="swap"``)
``shift``        every cue trace late by half the demonstration (rolled in time by half the
                 steps): the teacher-side twin of the ``bayes-placebo`` condition
``gaze-off``     no gaze information: the saliency uniform, ``1/M`` for each of the M objects
``speech-off``   no stress (the narrator's ``stress="none"``)

:func:`cuebench.sim.teacher.cues.annotate` applies the cue-side faults; the set records the
fault in ``attrs["cue_fault"]``. Speech faults change the synthesized narration, so they refuse a
set that carries the teacher's recorded audio.
"""
from __future__ import annotations

import xarray as xr
from cuebench.models.common.data import cue_names, cue_variable
from cuebench.models.common.errors import CuebenchError

from cuebench.sim.teacher.profiles import CUE_FAULTS

__all__ = ["CUE_FAULTS", "check_cue_fault", "narration_stress", "rolled_cues", "uniform_gaze", "with_fault"]


def check_cue_fault(fault) -> str:
    """The fault name, ``"none"`` for ``None``; a clear error naming the faults otherwise."""
    fault = "none" if fault is None else fault
    if not isinstance(fault, str) or fault not in CUE_FAULTS:
        raise CuebenchError(f"cue fault: expected one of {', '.join(CUE_FAULTS)}, got {fault!r}")
    return fault


def set_fault(ds: xr.Dataset) -> str:
    """The fault a set was recorded with (``attrs["cue_fault"]``, ``"none"`` when absent)."""
    return check_cue_fault(ds.attrs.get("cue_fault", "none"))


def narration_stress(fault: str) -> str:
    """The narrator's ``stress`` for a fault (:func:`cuebench.sim.teacher.voice.narrate`)."""
    return {"swap-speech": "swap", "speech-off": "none"}.get(check_cue_fault(fault), "correct")


def rolled_cues(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with every cue trace ``p_<name>`` rolled in time by half the steps (late by half the
    demonstration; the wrapped end comes first)."""
    cues = [cue_variable(n) for n in cue_names(ds)]
    if not cues:
        raise CuebenchError("shift: the demonstrations carry no cue traces (p_gaze, p_speech, ...)")
    shift = ds.sizes["time"] // 2
    return ds.assign({v: ds[v].roll(time=shift, roll_coords=False) for v in cues})


def uniform_gaze(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with ``p_gaze`` ``1/M`` everywhere (M objects): a gaze that tells no object apart."""
    if "p_gaze" not in ds:
        raise CuebenchError("gaze-off: the demonstrations carry no gaze trace p_gaze")
    p = ds["p_gaze"]
    return ds.assign(p_gaze=xr.full_like(p, 1.0 / p.sizes["object"], dtype=float))


def with_fault(ds: xr.Dataset, fault: str) -> xr.Dataset:
    """The cue-side part of ``fault`` on an annotated set (``shift``, ``gaze-off``), and the fault recorded.

    ``swap-gaze`` acts in the teacher's head motion and the speech faults in the narration, before
    the traces exist; here they are only recorded.
    """
    fault = check_cue_fault(fault)
    if fault == "shift":
        ds = rolled_cues(ds)
    elif fault == "gaze-off":
        ds = uniform_gaze(ds)
    return ds.assign_attrs(cue_fault=fault)
