"""The cue room: every social cue the robot perceives, one module each, and their registry.

A cue is a module with this small interface (:func:`check_cue` checks it):

``NAME``        str: the cue's name; its trace is the set variable ``p_<NAME>``
                (:func:`cuebench.models.common.data.cue_variable`)
``DIMS``        ``("demo", "time", "object")`` for a cue that tells the objects apart, or
                ``("demo", "time")`` for one that applies to every object
``STREAM``      int: its random stream, ``numpy.random.SeedSequence([seed, STREAM])``, distinct
                between cues, so a cue's noise never depends on which other cues are computed
``PARAMETERS``  dict: its parameters and their defaults
``SET_ATTRS``   tuple of str: set attributes that describe its trace (removed when a set is
                annotated without it)
``EXTRA_VARS``  tuple of str: set variables it writes besides its trace
``traces(ds, seed, **parameters) -> Traces``
                from a demonstration set (head and hand traces, audio, event times, object
                positions: :mod:`cuebench.models.common.data` format) the saliency of every object at every
                time step of every demonstration, in [0, 1]

:data:`CUES` registers them by name, in the order :func:`cuebench.sim.teacher.cues.annotate` adds
them. The pure saliency math a cue needs lives in ``cuebench.models`` (Table II's cone of vision in
:mod:`cuebench.models.cues.gaze`, Table III's prosody HMMs in :mod:`cuebench.models.cues.prosody`); what a cue
module adds is the teacher's side: which rays, which voice, which noise. Fusion
(:mod:`cuebench.models.cues.fusion`) finds the cues of a set by their ``p_<name>`` variables, so it
needs no registry and reads sets written before a cue existed.

Adding a cue is one module here plus its entry in :data:`CUES` (docs/cues.md).
"""
from __future__ import annotations

from types import ModuleType

from cuebench.models.common.data import CUE_DIMS, cue_variable
from cuebench.models.common.errors import CuebenchError

from cuebench.sim.teacher.cue_sources import gaze, pointing, speech
from cuebench.sim.teacher.cue_sources.base import Traces


_INTERFACE = ("NAME", "DIMS", "STREAM", "PARAMETERS", "SET_ATTRS", "EXTRA_VARS", "traces")


def check_cue(cue: ModuleType) -> ModuleType:
    """Check that a module has the cue interface (module docstring); returns it."""
    missing = [a for a in _INTERFACE if not hasattr(cue, a)]
    if missing:
        raise CuebenchError(f"cue {getattr(cue, '__name__', cue)!r}: missing {missing}")
    cue_variable(cue.NAME)
    if tuple(cue.DIMS) not in CUE_DIMS:
        raise CuebenchError(f"cue {cue.NAME!r}: DIMS must be one of {CUE_DIMS}, got {cue.DIMS}")
    if not callable(cue.traces):
        raise CuebenchError(f"cue {cue.NAME!r}: traces is not callable")
    return cue


def _registry(*modules) -> dict:
    cues = {check_cue(m).NAME: m for m in modules}
    streams = [m.STREAM for m in cues.values()]
    if len(set(streams)) != len(streams):
        raise CuebenchError(f"cues: random streams {streams} must differ between cues")
    return cues


#: The registered cues, name -> module (gaze: Table II, Eq. 1; speech: Table III, Eq. 2; pointing: Table II's
#: cone on the teacher's pointing arm).
CUES = _registry(gaze, speech, pointing)


def get(name: str) -> ModuleType:
    """The registered cue ``name``; a clear error naming the registered ones otherwise."""
    if name not in CUES:
        raise CuebenchError(f"cue: unknown {name!r}; registered cues are {', '.join(CUES)}")
    return CUES[name]


def parse_cues(text: str) -> tuple[str, ...]:
    """Cue names from a comma-separated list (``"gaze,speech"``), each registered, no repeats."""
    names = tuple(n.strip() for n in str(text).split(",") if n.strip())
    if not names:
        raise CuebenchError("cues: name at least one cue")
    for n in names:
        get(n)
    if len(set(names)) != len(names):
        raise CuebenchError(f"cues: {', '.join(names)} names a cue twice")
    return names
