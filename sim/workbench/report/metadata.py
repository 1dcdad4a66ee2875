"""Generate the studies report: execute every notebook, one HTML page per study.

``python -m cuebench.sim.workbench.report --out reports [--only 01 03]``

Each study is a jupytext percent-format script ``notebooks/NN_name.py``. For
each one this module

1. converts it with jupytext and executes it with nbclient in a fresh kernel
   of this virtualenv (the ``python3`` kernel spec, whose ``python`` is this
   interpreter). The kernel's **working directory is the notebooks directory**,
   as in Jupyter Lab (``make lab``); notebooks build input paths from
   :data:`cuebench.sim.workbench.studies.ROOT` so they do not depend on it. The kernel sees
   ``CUEBENCH_REPORT_DIR`` (the ``--out`` directory), ``CUEBENCH_STUDY``
   (``NN_name``), the inline matplotlib backend and ``PYTHONHASHSEED=0``;
2. exports ``<out>/studies/NN_name.html`` with nbconvert's ``lab`` template,
   figures embedded as data URIs and no script, font or style loaded from
   elsewhere (require.js, MathJax and mermaid references are removed; TeX in
   markdown, ``$...$`` and ``$$...$$``, is drawn by matplotlib's mathtext as
   embedded SVG, see :func:`render_math`);
3. reads the headline numbers, seeds and verdict the notebook recorded through
   :mod:`cuebench.sim.workbench.studies` (``<out>/studies/NN_name.json``);
4. saves the executed notebook, outputs included, as ``<out>/studies/NN_name.ipynb``
   (the page links it, the JSON and the log), and fails the study when a code
   cell wrote to stderr without a ``# stderr: expected (why)`` comment.

Then it writes ``<out>/index.html`` (per study its question, verdict, key figure
and key numbers; links to every study page, the summary table of headline
numbers, run metadata: package versions, seeds, wall time per study, machine,
git commit), ``<out>/run.json`` (the same metadata as
data) and ``<out>/summary.md`` (the headline table in Markdown). All files are written atomically.

A failing study does not stop the others. Its page shows the notebook up to
the failing cell with the error; the full traceback and the kernel's own
output go to ``<out>/logs/NN_name.log``. The command then prints one line
naming the failed studies and exits with status 1. Bad arguments print one
line and exit 2.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import importlib.metadata as _md
import os
import platform
import subprocess
from pathlib import Path

from cuebench.sim.paths import REPO as ROOT

#: Packages whose versions the report and the benchmark page list.
KEY_PACKAGES = ("numpy", "scipy", "scikit-learn", "xarray", "h5netcdf", "matplotlib", "pymc",
                "pytensor", "arviz", "pybullet", "pin", "praat-parselmouth", "hmmlearn", "gmr",
                "joblib", "dask", "distributed", "jupytext", "nbclient", "nbconvert", "ipykernel")

def package_versions(names=KEY_PACKAGES) -> dict[str, str]:
    """Installed version of each distribution (``"not installed"`` when absent)."""
    out = {}
    for name in names:
        try:
            out[name] = _md.version(name)
        except _md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine_info() -> dict:
    """CPU model, cores, memory, OS and Python of this machine."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    mem_gib = None
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem_gib = round(int(line.split()[1]) / 2**20, 1)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "memory_gib": mem_gib,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "blas": _blas_info(),
    }


def _blas_info() -> str:
    """BLAS libraries loaded in this process and their current thread counts."""
    try:
        from threadpoolctl import threadpool_info
        info = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    except Exception:  # threadpoolctl cannot inspect every build; the page says so
        return "unknown"
    return ", ".join(f"{i.get('internal_api')} {i.get('version')} ({i.get('num_threads')} threads)"
                     for i in info) or "none loaded"


def git_commit(root=ROOT) -> str:
    """``<sha>`` of HEAD, with ``+dirty`` when tracked files changed; ``unknown`` outside git."""
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, check=True, timeout=20).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


# --------------------------------------------------------------------------- discovery

