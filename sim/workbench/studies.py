"""What a study notebook calls to record its results for the generated report.

A study (``notebooks/NN_name.py``) records

- its *headline numbers* with :func:`headline` (one row each in the summary
  table of ``reports/index.html``),
- the *seeds* it used with :func:`seed` or :func:`rng`,
- figures it wants as files with :func:`savefig` (figures shown in the
  notebook are embedded in its HTML page anyway; use :func:`embed_image` to
  show a saved GIF or PNG inline),
- its *verdict* with :func:`verdict`, at the end: the question in one line, the
  answer in one sentence built from the numbers it computed, its key figure and
  the 2-4 headline numbers that carry the answer. The report's front page shows
  these per study (a study that records none shows "no verdict recorded").

Everything goes to ``<report dir>/studies/NN_name.json`` (written atomically and
merged, so each call adds to or replaces one entry). The report dir is the
environment variable ``CUEBENCH_REPORT_DIR`` when set (``python -m cuebench.sim.workbench.report``
sets it, as well as ``CUEBENCH_STUDY``), else ``<repo>/reports``. Paths to
inputs should be built from :data:`ROOT` so a notebook runs the same from the
report (working directory: ``notebooks/``) and from Jupyter Lab.

A study notebook, ``notebooks/01_encoding.py`` (jupytext percent format; the
first markdown heading is its title in the index; ``$...$`` TeX is drawn)::

    # %% [markdown]
    # # Encoding and generalization (Fig. 2)
    # Question, data, model ... with $\\hat{\\xi}_t$ from GMR.

    # %%
    import matplotlib.pyplot as plt
    from cuebench.sim.workbench import studies

    studies.start("01_encoding")          # must match the file name
    g = studies.rng(0, name="teacher")   # seeded Generator, seed listed in the report

    # %%
    fig, ax = plt.subplots()             # shown figures are embedded in the page
    ...
    plt.show()
    studies.headline("rmse_3_demos", rmse, fmt=".4f", unit="m",
                     description="GMR RMSE after 3 demonstrations")
    studies.headline("rmse_6_demos", rmse6, fmt=".4f", unit="m",
                     description="GMR RMSE after 6 demonstrations")

    # %%
    studies.verdict(question="Does GMR reproduce the demonstrations?",
                    sentence=f"After 3 demonstrations the RMSE is {rmse * 1000:.1f} mm.",
                    key_figure=fig, key_numbers=["rmse_3_demos", "rmse_6_demos"])

Run it alone with ``python -m cuebench.sim.workbench.report --only 01``.
"""
from __future__ import annotations

import base64
import json
import logging
import math
import os
import re
import sys
from numbers import Integral, Real
from pathlib import Path

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path, write_json

#: Repository root (the directory holding ``models/``, ``sim/``, ``data/``).
from cuebench.sim.paths import REPO as ROOT  # noqa: E402
from cuebench.sim.workbench import pytensor_blas

STUDY_RE = re.compile(r"^\d{2}_[A-Za-z0-9_]+$")


def report_dir() -> Path:
    """The report output directory (``$CUEBENCH_REPORT_DIR`` or ``<repo>/reports``)."""
    return Path(os.environ.get("CUEBENCH_REPORT_DIR") or ROOT / "reports")


def data_path(*parts) -> Path:
    """``<repo>/data/<parts...>``, independent of the working directory."""
    return ROOT.joinpath("data", *parts)


_current: str | None = None


def _check_name(study) -> str:
    if not isinstance(study, str) or not STUDY_RE.match(study):
        raise CuebenchError(f"study name {study!r} is not of the form NN_name (two digits, underscore, name)")
    return study


def start(study: str) -> None:
    """Name the study this notebook is (call once, at the top); later calls default to it.

    Under ``python -m cuebench.sim.workbench.report`` the name must match the notebook's file name
    (``$CUEBENCH_STUDY``), which catches a notebook copied without renaming, and the samplers'
    progress goes to the report log (:func:`route_progress_logs`). PyTensor is pointed at
    scipy's OpenBLAS (:func:`cuebench.sim.workbench.pytensor_blas.configure`).
    """
    global _current
    _check_name(study)
    env = os.environ.get("CUEBENCH_STUDY")
    if env and env != study:
        raise CuebenchError(f"this notebook calls itself {study!r} but is the file {env}.py")
    _current = study
    pytensor_blas.configure()   # in Jupyter Lab too: PyTensor links scipy's OpenBLAS
    if env:
        route_progress_logs()


#: Loggers whose INFO records are sampler progress ("Sampling 2 chains ... took 20 seconds").
PROGRESS_LOGGERS = ("pymc", "nutpie", "arviz")


class _Below:
    """Logging filter: records below ``level``."""

    def __init__(self, level):
        self.level = level

    def filter(self, record):
        return record.levelno < self.level


#: Set by the report for each kernel: its log file (``<out>/logs/NN_name.log``).
KERNEL_LOG_ENV = "CUEBENCH_KERNEL_LOG"


def route_progress_logs(stream=None) -> None:
    """Send the samplers' progress (log records below WARNING) to ``stream``, not the page.

    ``stream`` defaults to the report's log of this kernel (``$CUEBENCH_KERNEL_LOG``,
    opened for appending; the kernel's own stderr would not do, ipykernel forwards
    it to the notebook); without it nothing changes. Warnings and errors stay
    on the notebook's stderr, where the report sees them. Works whether PyMC
    is imported before or after (PyMC adds no handler of its own to a logger
    that has one); the records do not propagate to the root logger. Called by
    :func:`start` under the report.
    """
    if stream is None:
        path = os.environ.get(KERNEL_LOG_ENV)
        if not path:
            return
        stream = open(path, "a", buffering=1)  # noqa: SIM115 (open for the kernel's lifetime)
    for name in PROGRESS_LOGGERS:
        log = logging.getLogger(name)
        if any(getattr(h, "_cuebench_progress", False) for h in log.handlers):
            continue
        for h in log.handlers:   # PyMC's own handler, made at import on the notebook's stderr
            if type(h) is logging.StreamHandler:
                h.setLevel(max(h.level, logging.WARNING))
        if not log.handlers:
            notebook = logging.StreamHandler(sys.stderr)
            notebook.setLevel(logging.WARNING)
            log.addHandler(notebook)
        progress = logging.StreamHandler(stream)
        progress.addFilter(_Below(logging.WARNING))
        progress._cuebench_progress = True
        log.addHandler(progress)
        if log.level == logging.NOTSET or log.level > logging.INFO:
            log.setLevel(logging.INFO)
        # The kernel's root logger may have a handler on the notebook's stderr (then PyMC adds none of
        # its own): the records stop at this logger, whose two handlers split them.
        log.propagate = False


def _study(study: str | None) -> str:
    study = study or _current or os.environ.get("CUEBENCH_STUDY")
    if not study:
        raise CuebenchError("study name missing: call studies.start('NN_name') first (or pass study=)")
    return _check_name(study)


def results_path(study: str | None = None) -> Path:
    """Path of the JSON file holding a study's headline numbers and seeds."""
    return report_dir() / "studies" / f"{_study(study)}.json"


def load_results(study: str | None = None, path=None) -> dict:
    """Read a study's results file; an empty record when it does not exist yet."""
    path = Path(path) if path is not None else results_path(study)
    if not path.exists():
        return {"study": path.stem, "headlines": {}, "seeds": {}, "verdict": None}
    with open(path) as fh:
        rec = json.load(fh)
    rec.setdefault("headlines", {})
    rec.setdefault("seeds", {})
    rec.setdefault("verdict", None)
    return rec


def _update(study: str | None, section: str, key: str | None, entry) -> Path:
    """Set ``rec[section][key]`` (or ``rec[section]`` when ``key`` is None) in the study's JSON."""
    study = _study(study)
    path = results_path(study)
    rec = load_results(path=path)
    rec["study"] = study
    if key is None:
        rec[section] = entry
    else:
        rec[section][key] = entry
    return write_json(rec, path)


def _plain_number(value, what: str):
    """A finite Python int/float (or bool/str) from a numpy or Python scalar."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        value = float(value)
        if not math.isfinite(value):
            raise CuebenchError(f"{what} is {value}, not a finite number")
        return value
    raise CuebenchError(f"{what} must be a number, bool or string, got {type(value).__name__}")


def headline(key: str, value, fmt: str = ".3g", *, description: str = "", unit: str = "",
             ci=None, scope: str = "", study: str | None = None) -> dict:
    """Record one headline number of a study (a row of the report's summary table).

    Parameters
    ----------
    key : str
        Short identifier, unique within the study (``"success_rate_priors"``).
    value : float, int, bool or str
        The number (numpy scalars accepted; NaN and inf are refused).
    fmt : str
        Python format spec used in the table (``".3f"``, ``".1%"``, ``"d"``).
    description : str
        One line saying what the number is, for the reader of the table.
    unit : str
        Shown after the value (``"m"``, ``"s"``).
    ci : (float, float), optional
        A confidence or credible interval, shown as ``[lo, hi]`` with ``fmt``.
    scope : str, optional
        Where the number holds: ``"one session"`` or ``"20 sessions"`` (the README's "What it found" table says it).
    study : str, optional
        ``NN_name``; defaults to ``$CUEBENCH_STUDY``.

    Returns
    -------
    dict
        The stored entry.
    """
    if not isinstance(key, str) or not key:
        raise CuebenchError("headline key must be a non-empty string")
    value = _plain_number(value, f"headline {key!r}")
    entry = {"value": value, "fmt": fmt, "description": description, "unit": unit}
    if scope:
        entry["scope"] = _one_line(scope, "scope", 60)
    if ci is not None:
        lo, hi = (_plain_number(c, f"headline {key!r} interval bound") for c in ci)
        entry["ci"] = [lo, hi]
    format_value(entry)  # refuse a fmt that cannot format the value now, not at report time
    _update(study, "headlines", key, entry)
    return entry


def seed(value: int, name: str = "seed", *, study: str | None = None) -> int:
    """Record a seed a study used (listed in the report's run metadata); returns it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral) or value < 0:
        raise CuebenchError(f"seed {name!r} must be a non-negative integer, got {value!r}")
    _update(study, "seeds", name, int(value))
    return int(value)


def rng(value: int, name: str = "seed", *, study: str | None = None) -> np.random.Generator:
    """Record a seed and return ``numpy.random.default_rng(seed)``."""
    return np.random.default_rng(seed(value, name, study=study))


def format_value(entry: dict) -> str:
    """Render a headline entry as text: ``value unit [lo, hi]``."""
    fmt = entry.get("fmt") or ""

    def one(v):
        if isinstance(v, str):
            return v
        try:
            return format(v, fmt)
        except (ValueError, TypeError) as exc:
            raise CuebenchError(f"format spec {fmt!r} cannot format {v!r}: {exc}") from None

    text = one(entry["value"])
    if entry.get("unit"):
        text += f" {entry['unit']}"
    if entry.get("ci") is not None:
        lo, hi = entry["ci"]
        text += f" [{one(lo)}, {one(hi)}]"
    return text


def _one_line(text, what: str, limit: int) -> str:
    if not isinstance(text, str) or not text.strip():
        raise CuebenchError(f"verdict {what} must be a non-empty string")
    text = " ".join(text.split())
    if len(text) > limit:
        raise CuebenchError(f"verdict {what} is {len(text)} characters; keep it to one line (<= {limit})")
    return text


def verdict(question: str, sentence: str, key_figure=None, key_numbers=(), *,
            study: str | None = None) -> dict:
    """Record what the study found, for the report's front page (call once, at the end).

    Parameters
    ----------
    question : str
        The study's question in one line (<= 160 characters).
    sentence : str
        The answer in one sentence (<= 400 characters), built from numbers the
        notebook computed (an f-string), never retyped.
    key_figure : matplotlib Figure or str, optional
        The figure that shows the answer: a Figure (saved as ``key_figure.png``
        with :func:`savefig`) or the name of a figure saved earlier with
        :func:`savefig` (``"robustness"`` or ``"robustness.png"``).
    key_numbers : sequence of str
        2 to 4 keys of headline numbers recorded earlier with :func:`headline`
        (shown with their intervals).
    study : str, optional
        ``NN_name``; defaults to the current study.

    Returns
    -------
    dict
        The stored verdict: question, sentence, key_figure (path relative to the
        report's ``studies/`` folder, or None) and key_numbers.
    """
    study = _study(study)
    question = _one_line(question, "question", 160)
    sentence = _one_line(sentence, "sentence", 400)
    if isinstance(key_numbers, str) or not all(isinstance(k, str) for k in key_numbers):
        raise CuebenchError("verdict key_numbers must be a list of headline keys (strings)")
    keys = list(key_numbers)
    if not 2 <= len(keys) <= 4 or len(set(keys)) != len(keys):
        raise CuebenchError(f"verdict key_numbers: give 2 to 4 distinct headline keys, got {keys}")
    recorded = load_results(study)["headlines"]
    missing = [k for k in keys if k not in recorded]
    if missing:
        raise CuebenchError(f"verdict key_numbers {missing} are not headline numbers of {study} "
                            f"(record them with studies.headline first; recorded: {sorted(recorded)})")
    figure = None
    if key_figure is not None:
        if isinstance(key_figure, str):
            path = figure_dir(study) / (key_figure if Path(key_figure).suffix else f"{key_figure}.png")
            if "/" in key_figure or not path.is_file():
                raise CuebenchError(f"verdict key_figure {key_figure!r}: no figure of that name saved with "
                                    f"studies.savefig in {figure_dir(study)}")
        elif hasattr(key_figure, "savefig"):
            path = savefig(key_figure, "key_figure.png", study=study)
        else:
            raise CuebenchError("verdict key_figure must be a matplotlib Figure or the name of a saved figure")
        figure = f"{study}/{path.name}"
    entry = {"question": question, "sentence": sentence, "key_figure": figure, "key_numbers": keys}
    _update(study, "verdict", None, entry)
    return entry


def figure_dir(study: str | None = None) -> Path:
    """Where a study's saved figures go: ``<report dir>/studies/NN_name/``."""
    return report_dir() / "studies" / _study(study)


def savefig(fig, name: str, *, study: str | None = None, dpi: int = 100, **kwargs) -> Path:
    """Save a matplotlib figure atomically as ``<report dir>/studies/NN_name/<name>``.

    ``name`` without a suffix is saved as PNG. PNG metadata carries no date, so
    the same figure gives the same bytes on a second run.
    """
    if not name or "/" in name or name.startswith("."):
        raise CuebenchError(f"figure name {name!r} must be a plain file name")
    path = figure_dir(study) / (name if Path(name).suffix else f"{name}.png")
    meta = {"Software": None} if path.suffix == ".png" else None
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix[1:], metadata=meta, **kwargs)
    return path


_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml", ".webp": "image/webp"}


def embed_image(path, alt: str = "", width: int | None = None):
    """Show an image file inline in the notebook, embedded as a data URI.

    Works for animated GIFs (the HTML page then carries the animation, no
    external file). Returns an ``IPython.display.HTML`` object.
    """
    from html import escape

    from IPython.display import HTML

    path = Path(path)
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise CuebenchError(f"{path}: unsupported image type {path.suffix!r} (use one of {sorted(_MIME)})")
    if not path.is_file():
        raise CuebenchError(f"{path}: no such image file")
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    size = f' width="{int(width)}"' if width else ""
    return HTML(f'<img src="data:{mime};base64,{data}" alt="{escape(alt or path.name)}"{size}>')
