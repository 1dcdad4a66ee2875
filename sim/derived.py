"""Derived data keyed by their inputs: build on first use, rebuild when stale or unreadable.

Each file under ``processed/`` (:func:`cuebench.sim.paths.processed_dir`) is
described by a :class:`Derived`: its file name, the inputs that determine it
(the raw files it reads, the builder's parameters, the package version, the
Python and the versions of the numerical stack it ran on (:func:`stack`) and
the source of the code that computes it) and the callable that builds it.
Beside the file a ``<name>.key.json`` records the hash of those inputs.
:func:`ensure` rebuilds the file, with one line on stderr saying why, when

* it is missing,
* its key file is missing or records another hash (the corpus, a parameter or
  the code changed), or
* it cannot be read (a truncated NPZ, invalid JSON: ``Derived.check`` raises).

A build that fails raises :class:`~cuebench.models.common.errors.CuebenchError`
naming the derivative, which the command line turns into one line
``cuebench: error: ...`` and exit status 2.

The builders live in the room that owns the computation (the speech detector
in the teacher room, the Bayesian calibrations in the loop); the workbench's
``python -m cuebench.sim.workbench.build_data`` lists them.
"""
from __future__ import annotations

import hashlib
import json
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from cuebench.models import __version__
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json
from cuebench.sim.paths import processed_dir

_PACKAGE = Path(__file__).resolve().parents[1]

#: The libraries whose versions change derived numbers for the same seed (samplers, physics, linear algebra).
STACK_PACKAGES = ("numpy", "scipy", "scikit-learn", "pymc", "pytensor", "nutpie", "arviz", "pybullet")


def stack() -> dict:
    """Python's minor version and the installed versions of :data:`STACK_PACKAGES`.

    Part of every derived file's key: Python 3.11 (PyMC 5) and 3.13 (PyMC 6) virtualenvs share one
    ``data/processed``, and a file one stack built is not the other's result for the same seed.
    """
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": "%d.%d" % sys.version_info[:2]}
    for name in STACK_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


class RefusedBuild(CuebenchError):
    """A build that ran and produced something not fit for use (a calibration that did not converge).

    :func:`ensure` records it beside the file, keyed by the inputs, and raises it again for the same
    inputs without rebuilding; changed inputs or ``force`` build again.
    """


def file_digest(path) -> str:
    """sha256 of one file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def source_digest(modules) -> str:
    """sha256 over the source files of the named project modules (``"models/bayesian/bayes.py"``, ``"sim/world"``).

    A name that is no file or folder is an error: a stale name would silently leave its code out of the key.
    """
    h = hashlib.sha256()
    for rel in sorted(modules):
        p = _PACKAGE / rel
        if not p.exists():
            raise CuebenchError(f"modules: {rel!r} is no file or folder of the package")
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            if f.is_file():
                h.update(f.relative_to(_PACKAGE).as_posix().encode())
                h.update(f.read_bytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Derived:
    """One derived file.

    Parameters
    ----------
    name : str
        Short name (``speech_detector``), used on the command line and in messages.
    filename : str
        File name under ``processed/``.
    build : callable ``(path) -> None``
        Writes the file atomically at ``path`` (and any companions beside it).
    inputs : callable ``() -> dict``
        JSON-ready description of everything the file depends on; hashed into its key.
    check : callable ``(path) -> None``
        Reads the file and raises if it is unusable.
    description : str
    companions : tuple of str
        Other files the build writes beside it (removed with it on a forced rebuild).
    needs : tuple of str
        Names of the derivatives the build reads (built first on first use): the report builds
        those before it, and may build derivatives that need nothing of each other side by side.
    expected_s : float
        Expected build time (s) on one core, for the report's scheduler when neither the last run's
        ``run.json`` nor ``notebooks/expected_times.json`` has one
        (:mod:`cuebench.sim.workbench.report.expected_times`).
    """
    name: str
    filename: str
    build: Callable[[Path], None]
    inputs: Callable[[], dict]
    check: Callable[[Path], None]
    description: str = ""
    companions: tuple = field(default_factory=tuple)
    needs: tuple = field(default_factory=tuple)
    expected_s: float = 30.0

    @property
    def path(self) -> Path:
        return processed_dir(self.filename)

    def key_path(self, path: Path | None = None) -> Path:
        path = Path(path) if path is not None else self.path
        return path.with_name(path.name + ".key.json")

    def key(self) -> dict:
        inputs = {"package_version": __version__, "stack": stack(), **self.inputs()}
        digest = hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()
        return {"name": self.name, "sha256": digest, "inputs": inputs}


def stale_reason(d: Derived, path: Path | None = None, key: dict | None = None) -> str | None:
    """Why ``d``'s file must be (re)built, or None when it is current and readable."""
    path = Path(path) if path is not None else d.path
    if not path.exists():
        return "missing"
    kp = d.key_path(path)
    try:
        recorded = json.loads(kp.read_text())["sha256"]
    except FileNotFoundError:
        return "no record of its inputs"
    except (ValueError, KeyError, TypeError, OSError):
        return f"{kp.name} is unreadable"
    if recorded != (key or d.key())["sha256"]:
        return "its inputs changed"
    try:
        d.check(path)
    except Exception as exc:  # any failure to read it: rebuild
        return f"unreadable ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
    return None


def _recorded_refusal(d: Derived, path: Path, key: dict) -> str | None:
    """The refusal recorded for exactly these inputs, if any."""
    try:
        rec = json.loads(d.key_path(path).read_text())
    except (OSError, ValueError):
        return None
    if isinstance(rec, dict) and rec.get("sha256") == key["sha256"] and rec.get("refused"):
        return str(rec["refused"])
    return None


def ensure(d: Derived, path=None, force: bool = False, say=None) -> Path:
    """``d``'s file, built first if missing, stale or unreadable (or ``force``); its path.

    The build holds a lock beside the file (:func:`_build_lock`), so processes that need the same
    derivative at once (test workers, notebooks beside a report) build it once: the others wait,
    then find it current.
    """
    say = say or (lambda msg: print(msg, file=sys.stderr, flush=True))
    path = Path(path) if path is not None else d.path
    key = d.key()
    if not force and stale_reason(d, path, key) is None:
        return path
    with _build_lock(path):
        why = "forced" if force else stale_reason(d, path, key)   # built by another process meanwhile?
        if why is None:
            return path
        refused = None if force else _recorded_refusal(d, path, key)
        if refused:
            raise RefusedBuild(f"{refused} (recorded for these inputs; rebuild with --force to retry)")
        say(f"data: {d.name}: building ({why})")
        try:
            d.build(path)
            d.check(path)
        except RefusedBuild as exc:
            write_json({**key, "refused": str(exc)}, d.key_path(path))
            raise
        except CuebenchError as exc:
            raise CuebenchError(f"cannot build {d.name} ({path}): {exc}") from None
        except Exception as exc:
            raise CuebenchError(f"cannot build {d.name} ({path}): {type(exc).__name__}: {exc}") from None
        write_json(key, d.key_path(path))
    return path


@contextmanager
def _build_lock(path: Path):
    """An exclusive advisory lock (``flock``) on ``<file name>.lock`` beside ``path`` while a build runs.

    Where no lock can be had (no ``fcntl``, a directory this process cannot write) the build runs
    unlocked: its writes are atomic, so a concurrent build costs time, never a half-written file.
    """
    try:
        import fcntl
    except ImportError:          # not POSIX
        yield
        return
    lock = path.with_name(f"{path.name}.lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        fh = open(lock, "a")
    except OSError:
        yield
        return
    with fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
