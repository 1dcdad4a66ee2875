"""Where cuebench reads and writes files: the one place that knows paths.

In a clone (editable install) the data root is the repository's ``data/``;
for an installed package it is a per-user directory
(``$XDG_DATA_HOME/cuebench``, default ``~/.local/share/cuebench``), with the
small raw corpus read from the package data that ships with it
(``cuebench.rawdata``). ``CUEBENCH_DATA`` overrides both; its ``raw/`` is
used when present, else the shipped corpus.

Layout under the data root: ``raw/`` (small, immutable inputs: the speech
corpus, the example session folder), ``processed/`` (derived data, rebuilt
from raw by the workbench's data builders, never committed). Reports go to the
repository's ``reports/`` in a clone, else ``./reports``.

This module imports nothing of the project, so every room may use it.
"""
from __future__ import annotations

import os
from pathlib import Path

DATA_ENV = "CUEBENCH_DATA"

_SIM = Path(__file__).resolve().parent
#: The repository root when running from a clone, else None.
REPO: Path | None = _SIM.parent if (_SIM.parent / "pyproject.toml").is_file() and \
    (_SIM.parent / "models").is_dir() else None


def repo_root() -> Path:
    """The repository root; an installed package has none (notebooks, tests and the report need a clone)."""
    if REPO is None:
        raise FileNotFoundError("cuebench is not running from a clone of its repository "
                                "(notebooks/ and the report need one)")
    return REPO


def data_root() -> Path:
    """The data root: ``$CUEBENCH_DATA``, else the clone's ``data/``, else the per-user data directory."""
    env = os.environ.get(DATA_ENV)
    if env:
        return Path(env).expanduser()
    if REPO is not None:
        return REPO / "data"
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "cuebench"


def _shipped_raw() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("cuebench.rawdata")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("the raw corpus (package data cuebench.rawdata) is not installed")
    return Path(list(spec.submodule_search_locations)[0])


def raw_dir(*parts) -> Path:
    """``raw/`` of the data root (small immutable inputs), or the shipped copy when the root has none."""
    root = data_root() / "raw"
    if not root.is_dir():
        root = _shipped_raw()
    return root.joinpath(*parts)


def processed_dir(*parts) -> Path:
    """``processed/`` of the data root: derived data (not created here)."""
    return (data_root() / "processed").joinpath(*parts)


def reports_dir() -> Path:
    """The clone's ``reports/``, else ``./reports``."""
    return REPO / "reports" if REPO is not None else Path.cwd() / "reports"


def notebooks_dir() -> Path:
    """The clone's ``notebooks/`` (the studies)."""
    return repo_root() / "notebooks"
