"""``--teacher``, ``--spread`` and ``--cue-reliability``: defined once for ``demos``, ``evaluate`` and ``experiment``.

Not a command (the leading underscore keeps :mod:`cuebench.sim.workbench.cli` from listing it).
The options are built from :mod:`cuebench.sim.teacher.profiles` so that help does not import the
teacher; their values are checked by :class:`cuebench.sim.teacher.demonstrator.Teacher` itself,
so every command accepts and refuses the same settings.
"""
from __future__ import annotations

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher.profiles import MAX_SPREAD, PROFILES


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


#: The first word of a :class:`Teacher` error and the option it is about.
_OPTIONS = (("profile", "--teacher"), ("spread", "--spread"), ("cue", "--cue-reliability"))


def teacher_from_args(args, **kwargs):
    """The Teacher of ``--teacher``, ``--spread`` and ``--cue-reliability`` (``kwargs`` go to it, seed 0
    unless given); a bad setting raises :class:`CuebenchError` naming its option."""
    from cuebench.sim.teacher.demonstrator import Teacher

    kwargs.setdefault("seed", 0)
    try:
        return Teacher(args.teacher, spread=args.spread, cue_reliability=args.cue_reliability, **kwargs)
    except CuebenchError as exc:
        msg = str(exc)
        for key, opt in _OPTIONS:
            if msg.startswith(key):
                raise CuebenchError(f"{opt}: {msg}") from None
        raise
