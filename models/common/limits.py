"""Size limits on the inputs people exchange (demonstration sets, session folders, WAV files).

Sets and folders arrive from people the user does not control; a small compressed file can
declare a set of many gigabytes. Every reader checks the sizes a file declares (NetCDF and WAV
headers, before any value is loaded) or counts them as it reads (CSV rows, stopping at the
limit) against one :class:`Limits`. The defaults are generous for real use; each command that
reads such files has an option raising each limit (:data:`OPTIONS`).

A limit exceeded is a :class:`~cuebench.models.common.errors.CuebenchError` naming the limit and
the option, e.g. ``set.nc: 40000 demonstrations, more than the limit of 10000 (--max-demos
raises it)``.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from .errors import CuebenchError


@dataclass(frozen=True)
class Limits:
    """Largest accepted sizes of one input.

    Parameters
    ----------
    demos : int
        Demonstrations in a set or a session folder.
    steps : int
        Time steps per demonstration: rows of a session folder's CSV, the time axis of a set,
        ``--steps`` of an import.
    joints : int
        Joint-angle columns (``joint_<name>``) per demonstration.
    objects : int
        Objects of a session.
    audio_s : float
        Seconds of audio in one recording (a WAV file, or one demonstration's audio in a set).
    sample_rate : int
        Sampling rate of a WAV file (Hz).
    values : int
        Numbers held by a whole set (all its variables), or read from a folder's CSV files:
        bounds the memory a file can ask for (8 bytes each).
    """

    demos: int = 10_000
    steps: int = 100_000
    joints: int = 64
    objects: int = 64
    audio_s: float = 3600.0
    sample_rate: int = 384_000
    values: int = 250_000_000

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or v != v:
                raise CuebenchError(f"{OPTIONS[f.name]}: must be a positive number, got {v!r}")

    def check(self, name: str, value, what: str) -> None:
        """Raise when ``value`` exceeds limit ``name``.

        Parameters
        ----------
        name : str
            One of the fields, e.g. ``"demos"``.
        value : int or float
            The size found.
        what : str
            Whose value it is (a file, a line), for the message.

        Raises
        ------
        CuebenchError
            One line naming the limit and the option that raises it.
        """
        limit = getattr(self, name)
        if value > limit:
            raise CuebenchError(f"{what}: {_amount(name, value)}, more than the limit of {_amount(name, limit)} "
                                f"({OPTIONS[name]} raises it)")


#: Command-line option of each limit.
OPTIONS = {"demos": "--max-demos", "steps": "--max-steps", "joints": "--max-joints", "objects": "--max-objects",
           "audio_s": "--max-audio-s", "sample_rate": "--max-sample-rate", "values": "--max-values"}

_UNITS = {"demos": "demonstrations", "steps": "time steps", "joints": "joints", "objects": "objects",
          "audio_s": "s of audio", "sample_rate": "Hz", "values": "values"}

#: The limits used when a caller gives none.
DEFAULT = Limits()


def _amount(name, v) -> str:
    return f"{v:g} {_UNITS[name]}" if isinstance(v, float) else f"{v} {_UNITS[name]}"


def check_set_sizes(sizes, n_objects: int, n_values: int, what: str, limits: Limits = DEFAULT,
                    audio_rate: float = 16000.0) -> None:
    """Check a demonstration set's declared sizes (dims ``demo``, ``time``, ``joint``, ``audio_sample``).

    Parameters
    ----------
    sizes : mapping dim name -> length, as a lazily opened NetCDF file declares it.
    n_objects : objects of the set.
    n_values : numbers held by all its variables.
    what : the file's name, for the message.
    limits : Limits, default=DEFAULT
        Largest sizes accepted.
    audio_rate : sampling rate (Hz) of the set's ``audio`` variable.

    Raises
    ------
    CuebenchError
        The first size over its limit.
    """
    limits.check("demos", sizes.get("demo", 0), what)
    limits.check("steps", sizes.get("time", 0), what)
    limits.check("joints", sizes.get("joint", 0), what)
    limits.check("objects", n_objects, what)
    audio = sizes.get("audio_sample", 0)
    if audio:
        limits.check("audio_s", audio / audio_rate, f"{what}: audio of one demonstration")
    limits.check("values", n_values, what)


def check_audio_header(rate: int, frames: int, what: str, limits: Limits = DEFAULT) -> None:
    """Check a WAV header's sampling rate and length before its samples are read.

    Parameters
    ----------
    rate : int
        Sampling rate (Hz) the header declares.
    frames : int
        Samples per channel the header declares.
    what : str
        The file's name, for the message.
    limits : Limits, default=DEFAULT
        Largest sizes accepted.

    Raises
    ------
    CuebenchError
        The rate or the length is over its limit.
    """
    limits.check("sample_rate", rate, what)
    if rate > 0:
        limits.check("audio_s", frames / rate, what)
