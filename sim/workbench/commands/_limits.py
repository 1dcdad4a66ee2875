"""``--max-...`` options of the commands that read files from other people (:mod:`cuebench.models.common.limits`)."""
from __future__ import annotations

#: What each option bounds, for its --help line.
_HELP = {"demos": "demonstrations", "steps": "time steps (CSV rows) per demonstration",
         "joints": "joints", "objects": "objects", "audio_s": "seconds of audio per recording",
         "sample_rate": "WAV sampling rate in Hz", "values": "numbers in the set (or read from the folder)"}
SET = ("demos", "steps", "joints", "objects", "audio_s", "values")
AUDIO = ("audio_s", "sample_rate")


def add_limit_options(parser, names=tuple(_HELP)) -> None:
    """One option per limit in ``names`` (default every limit), spelled as ``limits.OPTIONS`` says."""
    from cuebench.models.common.limits import DEFAULT, OPTIONS   # small: no numerical libraries

    for name in names:
        kind = float if name == "audio_s" else int
        parser.add_argument(OPTIONS[name], dest=f"max_{name}", type=kind, default=None, metavar="N",
                            help=f"limit on the input: {_HELP[name]} (default {_shown(getattr(DEFAULT, name))})")


def limits_from_args(args):
    """The :class:`~cuebench.models.common.limits.Limits` of the parsed ``--max-...`` options."""
    from cuebench.models.common.limits import Limits

    given = {name: getattr(args, f"max_{name}") for name in _HELP if getattr(args, f"max_{name}", None) is not None}
    return Limits(**given)


def _shown(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)
