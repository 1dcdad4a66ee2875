"""Atomic writers for the plain-data files users exchange (NetCDF, NPZ, JSON).

Nothing half-written is left on disk: each writer fills a temporary file in
the target directory and renames it into place only when complete.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(obj, path) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")
    return Path(path)


def write_npz(path, **arrays) -> Path:
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)  # np.savez, allow_pickle is irrelevant on write; load with allow_pickle=False
    return Path(path)


def write_netcdf(ds, path) -> Path:
    """Write an xarray Dataset (or ArviZ InferenceData) to NetCDF atomically."""
    with atomic_path(path, suffix=".nc") as tmp:
        if hasattr(ds, "to_netcdf") and ds.__class__.__name__ == "InferenceData":
            ds.to_netcdf(str(tmp), engine="h5netcdf")
        else:
            ds.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
