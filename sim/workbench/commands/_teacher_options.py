"""``--teacher``, ``--spread``, ``--cue-reliability`` and ``--cue-fault``: defined once for ``demos``, ``evaluate``
and ``experiment`` (``--cue-fault`` also for ``cues``); ``--voice`` for ``demos`` and ``experiment``.

Not a command (the leading underscore keeps :mod:`cuebench.sim.workbench.cli` from listing it).
The options are built from :mod:`cuebench.sim.teacher.profiles` so that help does not import the
teacher; their values are checked by :class:`cuebench.sim.teacher.demonstrator.Teacher` itself,
so every command accepts and refuses the same settings.
"""
from __future__ import annotations

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher.profiles import CUE_FAULTS, MAX_SPREAD, PROFILES, VOICES


def add_teacher_arguments(parser, default: str = "expert") -> None:
    """Add ``--teacher`` (one of the profiles, default ``default``), ``--spread`` and ``--cue-reliability``."""
    if default not in PROFILES:
        raise ValueError(f"default: expected one of {', '.join(PROFILES)}, got {default!r}")
    parser.add_argument("--teacher", choices=PROFILES, default=default,
                        help=f"teacher profile (default {default}): expert covers the table, naive gives "
                             "near-copies of one situation, graded moves the objects step by step, different "
                             "changes situations and motion at random")
    parser.add_argument("--spread", type=float, default=None,
                        help=f"near-copies of one situation: standard deviation (m, 0 to {MAX_SPREAD}) of each "
                             "object's x and y across a session's demonstrations, yaws spread/0.1 rad "
                             "(default: the profile's situations)")
    parser.add_argument("--cue-reliability", type=float, default=None,
                        help="probability in [0, 1] that the glance and the stress before each event mark the "
                             "right object and time, no timing jitter; 1 scripted, 0 chance (default: drawn "
                             "for the session from the profile's population)")
    add_cue_fault_argument(parser)


def add_cue_fault_argument(parser, default: str | None = "none") -> None:
    """Add ``--cue-fault`` (one of :data:`cuebench.sim.teacher.profiles.CUE_FAULTS`); ``default`` None
    means the set's own (``cuebench cues``)."""
    own = "the set's own" if default is None else default
    parser.add_argument("--cue-fault", default=default, metavar="FAULT",
                        help=f"the session's cue fault, one of {', '.join(CUE_FAULTS)} (default {own}): the "
                             "teacher looks at the other object before each event, stresses the other words, "
                             "gives both cues half the demonstration late, no gaze information, no stress")


def add_voice_argument(parser) -> None:
    """Add ``--voice`` (one of :data:`cuebench.sim.teacher.profiles.VOICES`, default espeak)."""
    parser.add_argument("--voice", choices=VOICES, default="espeak",
                        help="who narrates the demonstrations the robot hears (default espeak): espeak, the "
                             "espeak-ng narration; real, recordings of a speaker the speech detector never heard, "
                             "stressed by PSOLA at the teacher's 'this' and 'there'")


def cue_fault_from_args(args) -> str | None:
    """``--cue-fault`` checked (None: not given, where the default is the set's own); a bad value raises
    :class:`CuebenchError` naming the option."""
    if args.cue_fault is not None and args.cue_fault not in CUE_FAULTS:
        raise CuebenchError(f"--cue-fault: expected one of {', '.join(CUE_FAULTS)}, got {args.cue_fault!r}")
    return args.cue_fault


#: The first word of a :class:`Teacher` error and the option it is about.
_OPTIONS = (("profile", "--teacher"), ("spread", "--spread"), ("cue", "--cue-reliability"))


def teacher_from_args(args, **kwargs):
    """The Teacher of ``--teacher``, ``--spread`` and ``--cue-reliability`` (``kwargs`` go to it, seed 0
    unless given); a bad setting raises :class:`CuebenchError` naming its option."""
    from cuebench.sim.teacher.demonstrator import Teacher

    kwargs.setdefault("seed", 0)
    kwargs.setdefault("cue_fault", cue_fault_from_args(args))
    try:
        return Teacher(args.teacher, spread=args.spread, cue_reliability=args.cue_reliability, **kwargs)
    except CuebenchError as exc:
        msg = str(exc)
        for key, opt in _OPTIONS:
            if msg.startswith(key):
                raise CuebenchError(f"{opt}: {msg}") from None
        raise
