"""Atomic writers for the files users exchange (NetCDF, NPZ, JSON, and any other via :func:`atomic_path`).

Each writer fills a temporary file in the target directory and renames it into place only when
complete, so a reader (another process, or a rerun after ``kill -9``) sees the old file, the new
one or none, never a truncated one. The temporary file gets the mode a plain ``open(path, "w")``
gives a new file (``0o666`` less the umask), not :func:`tempfile.mkstemp`'s 600.
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np
from cuebench.models.common.errors import CuebenchError

#: Mode of a new file before the umask applies, as for ``open(path, "w")``.
NEW_FILE_MODE = 0o666


def _create_temporary(path: Path, suffix: str) -> Path:
    """Create an empty, exclusive temporary file beside ``path`` with the umask's mode."""
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{os.urandom(4).hex()}{suffix}"
        try:
            # The kernel applies the umask to NEW_FILE_MODE, exactly as for open(); no need to
            # read the umask (os.umask sets it too, which would race with other threads).
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, NEW_FILE_MODE)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"{path.parent}: cannot create a temporary file for {path.name}")


def _flush_to_disk(tmp: Path) -> None:
    """fsync the finished temporary, so a crash after the rename cannot expose an empty file."""
    with contextlib.suppress(FileNotFoundError):
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` when the block succeeds.

    The block may write the temporary in any way (``np.savez``, ``fig.savefig``, h5netcdf,
    imageio), even delete and recreate it: the writer's own ``open()`` gives it the same
    umask mode. On any exception, including :class:`KeyboardInterrupt`, the temporary is
    removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or Path
        Destination; its directory is created if missing.
    suffix : str, optional
        End of the temporary's name (default: that of ``path``), for writers that choose the
        format from it.

    Yields
    ------
    tmp : Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temporary(path, path.suffix if suffix is None else suffix)
    try:
        yield tmp
        _flush_to_disk(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
    text : str
    encoding : str, default="utf-8"

    Returns
    -------
    path : Path
    """
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(path)


def write_json(obj, path) -> Path:
    """Write ``obj`` as indented JSON with sorted keys (a given object gives the same bytes), atomically.

    NumPy scalars and arrays and paths are converted to plain JSON values.

    Parameters
    ----------
    obj : JSON-ready object
    path : str or Path

    Returns
    -------
    path : Path
    """
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def write_npz(path, **arrays) -> Path:
    """Write arrays to an uncompressed NPZ file atomically (read it back with ``allow_pickle=False``).

    Parameters
    ----------
    path : str or Path
    **arrays : ndarray
        Arrays by name.

    Returns
    -------
    path : Path
    """
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)  # np.savez, allow_pickle is irrelevant on write; load with allow_pickle=False
    return Path(path)


def write_netcdf(ds, path) -> Path:
    """Write an xarray Dataset (or ArviZ InferenceData) to NetCDF (h5netcdf engine) atomically.

    Parameters
    ----------
    ds : xarray.Dataset or arviz.InferenceData
    path : str or Path

    Returns
    -------
    path : Path
    """
    with atomic_path(path, suffix=".nc") as tmp:
        if hasattr(ds, "to_netcdf") and ds.__class__.__name__ == "InferenceData":
            ds.to_netcdf(str(tmp), engine="h5netcdf")
        else:
            ds.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)


def read_json_record(path, kind: str, what: str, build):
    """``build(d)`` of the JSON object at ``path`` whose ``"kind"`` is ``kind``; every failure a CuebenchError.

    Parameters
    ----------
    path : str or Path
    kind : str
        The ``"kind"`` the file must carry (e.g. ``"cuebench.ShapePrior"``).
    what : str
        What the file is, for the messages (e.g. ``"shape prior"``).
    build : callable
        ``dict -> object``; a missing key or a wrong type in it is reported as an unreadable file.

    Returns
    -------
    object
        What ``build`` returns.
    """
    path = Path(path)
    if not path.is_file():
        raise CuebenchError(f"{path}: no such file")
    try:
        d = json.loads(path.read_text())
        if not isinstance(d, dict) or d.get("kind") != kind:
            raise CuebenchError(f"{path}: not a cuebench {what}")
        return build(d)
    except CuebenchError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CuebenchError(f"{path}: unreadable {what} ({exc})") from None


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
