"""Running one study: discover the notebooks, execute one in a fresh kernel, keep its page, notebook and log.

Each study is a jupytext percent-format script ``notebooks/NN_name.py``,
executed with nbclient in a kernel of this virtualenv whose working directory
is the notebooks directory. The kernel sees ``CUEBENCH_REPORT_DIR``,
``CUEBENCH_STUDY``, the inline matplotlib backend and ``PYTHONHASHSEED=0``. A
failing study never raises here: its page shows the notebook up to the failing
cell, and the traceback and the kernel's own output go to
``<out>/logs/NN_name.log``. A code cell that writes to stderr fails the study
unless it declares ``# stderr: expected (why)``. On the report's Ctrl-C
(``stopped`` set, :func:`interrupt_children`) an interrupted study leaves no page, results or figures.
The whole report is described in :mod:`cuebench.sim.workbench.report.scheduling`.
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path
from cuebench.sim.workbench import pytensor_blas, studies
from cuebench.sim.workbench.report.metadata import utc_now
from cuebench.sim.workbench.report.rendering import export_html

NOTEBOOK_RE = re.compile(r"^(\d{2})_[A-Za-z0-9_]+\.py$")
ANSI_RE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: A code cell whose stderr is expected says why: ``# stderr: expected (PyMC warns about ...)``.
STDERR_OK_RE = re.compile(r"#\s*stderr:\s*expected\s*\((.+)\)\s*$", re.M)


def discover(notebooks_dir, only=None) -> list[Path]:
    """Numbered study scripts ``NN_name.py`` in ``notebooks_dir``, sorted.

    ``only`` is a list of two-digit numbers or full ``NN_name`` stems.
    """
    notebooks_dir = Path(notebooks_dir)
    if not notebooks_dir.is_dir():
        raise CuebenchError(f"notebooks directory {notebooks_dir} does not exist")
    found = sorted(p for p in notebooks_dir.iterdir() if p.is_file() and NOTEBOOK_RE.match(p.name))
    if not only:
        return found
    wanted = {str(o).removesuffix(".py") for o in only}
    bad = [w for w in wanted if not re.fullmatch(r"\d{1,2}(_[A-Za-z0-9_]+)?", w)]
    if bad:
        raise CuebenchError(f"--only expects study numbers like 01 or names like 01_encoding, got {bad}")
    wanted = {w.zfill(2) if w.isdigit() else w for w in wanted}
    missing = sorted(w for w in wanted if not any(w in (p.stem, p.stem[:2]) for p in found))
    if missing:
        raise CuebenchError(f"no study notebook matches {', '.join(missing)} in {notebooks_dir}")
    return [p for p in found if p.stem in wanted or p.stem[:2] in wanted]


def notebook_title(nb) -> str:
    """The first markdown heading of a notebook, or ``""``."""
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return ""


@dataclass
class StudyResult:
    """Outcome of running one study notebook."""
    study: str
    title: str = ""
    status: str = "not run"          # "ok" | "failed" | "not run"
    wall_s: float | None = None
    started: str = ""
    error: str = ""
    error_cell: int | None = None
    n_cells: int = 0
    cell_s: list = field(default_factory=list)   # wall time of each code cell, in order
    headlines: dict = field(default_factory=dict)
    seeds: dict = field(default_factory=dict)
    verdict: dict | None = None
    stderr: list = field(default_factory=list)   # code cells that wrote to stderr (see stderr_cells)
    page: str = ""
    notebook: str = ""                           # the executed .ipynb, beside the page
    results: str = ""                            # the study's JSON (headlines, seeds, verdict)
    log: str = ""


class Interrupted(Exception):
    """A study or data build stopped by the report's Ctrl-C."""


def interrupt_children(sig=signal.SIGINT) -> None:
    """Signal the process group of every child of this process: the kernels and data builds.

    Each leads its own process group (so a terminal's Ctrl-C reaches it, and the workers it forks,
    only this way). SIGINT: cells raise KeyboardInterrupt and atomic writes remove their
    temporaries; ``signal.SIGKILL`` for those that do not stop.
    """
    import psutil

    for child in psutil.Process().children():
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(child.pid, sig)


def _clear(out: Path, stem: str) -> None:
    """Remove a study's results, executed notebook, figures and temporaries (stale or half-written)."""
    studies_dir = out / "studies"
    for name in (f"{stem}.json", f"{stem}.ipynb", *(p.name for p in studies_dir.glob(f".{stem}.*"))):
        (studies_dir / name).unlink(missing_ok=True)
    shutil.rmtree(studies_dir / stem, ignore_errors=True)


def stderr_cells(nb) -> list[dict]:
    """Code cells of an executed notebook that wrote to stderr.

    One dict per cell: ``cell`` (1-based code cell number), ``text`` (what it
    wrote, ANSI colours removed), ``expected`` (the reason the cell declares in a
    ``# stderr: expected (why)`` comment, or ``""`` when it declares none).
    """
    code = [c for c in nb.cells if c.cell_type == "code"]
    out = []
    for k, cell in enumerate(code, 1):
        text = "".join(o.get("text", "") for o in cell.get("outputs", [])
                       if o.get("output_type") == "stream" and o.get("name") == "stderr")
        if text.strip():
            m = STDERR_OK_RE.search(cell.source)
            out.append({"cell": k, "text": ANSI_RE.sub("", text), "expected": m.group(1).strip() if m else ""})
    return out


def _error_summary(exc) -> tuple[str, str]:
    """(one-line summary, full text) of an execution error, without ANSI colours."""
    one = f"{exc.ename}: {exc.evalue}" if getattr(exc, "ename", None) else f"{type(exc).__name__}: {exc}"
    one = ANSI_RE.sub("", one).strip()
    return one.splitlines()[0] if one else type(exc).__name__, ANSI_RE.sub("", str(exc))


def _kernel_env(out: Path, stem: str, log: Path, extra_env) -> dict:
    """The kernel's environment (the kernel process's only: studies run side by side)."""
    env = {**os.environ, "CUEBENCH_REPORT_DIR": str(out.resolve()), "CUEBENCH_STUDY": stem,
           studies.KERNEL_LOG_ENV: str(log.resolve()), "MPLBACKEND": "module://matplotlib_inline.backend_inline",
           "PYTHONHASHSEED": "0", "PYDEVD_DISABLE_FILE_VALIDATION": "1",
           **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
           **(extra_env or {})}
    pytensor_blas.configure(env)   # PyTensor's C ops link scipy's OpenBLAS (no BLAS warning)
    return env


def _execute(nb, path: Path, out: Path, res: StudyResult, timeout, progress, env, stopped) -> str:
    """Run ``nb``'s cells in a fresh kernel, filling ``res``; the full error text ("" when it ran through)."""
    from nbclient import NotebookClient

    code_idx = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    res.n_cells = len(code_idx)
    last = [time.perf_counter()]

    def on_cell_executed(cell, cell_index, execute_reply):
        now = time.perf_counter()
        res.cell_s.append(round(now - last[0], 2))
        last[0] = now
        if progress:
            progress(len(res.cell_s), len(code_idx))

    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=False,
                            store_widget_state=False, on_cell_executed=on_cell_executed,
                            resources={"metadata": {"path": str(path.parent.resolve())}})

    def on_notebook_start(notebook):
        if stopped.is_set():   # stopped while the kernel started, after the children were signalled
            raise Interrupted()

    client.on_notebook_start = on_notebook_start
    t0 = last[0] = time.perf_counter()
    full = ""
    (out / res.log).write_text("")
    # Append mode: the kernel appends its sampler progress to the same file (studies.route_progress_logs).
    with open(out / res.log, "a") as kernel_log:
        try:
            client.execute(stdout=kernel_log, stderr=kernel_log, env=env)
            res.status = "ok"
        except Exception as exc:
            res.status = "failed"
            res.error, full = _error_summary(exc)
            failed = [i for i in code_idx if any(o.get("output_type") == "error" for o in nb.cells[i].get("outputs", []))]
            if failed:
                res.error_cell = code_idx.index(failed[0]) + 1
            elif len(res.cell_s) < len(code_idx):
                res.error_cell = len(res.cell_s) + 1
    res.wall_s = round(time.perf_counter() - t0, 2)
    return full


def run_study(path, out, *, timeout=900, progress=None, extra_env=None, stopped: threading.Event | None = None
              ) -> StudyResult:
    """Execute one study notebook and write its page; never raises for notebook errors.

    Parameters
    ----------
    path : path-like
        ``notebooks/NN_name.py`` (jupytext percent format).
    out : path-like
        Report directory; page in ``out/studies``, log in ``out/logs``.
    timeout : float
        Per-cell timeout in seconds.
    progress : callable(done, total), optional
        Called after each executed cell.
    extra_env : dict, optional
        More environment variables for the kernel.
    stopped : threading.Event, optional
        The report's Ctrl-C: when it is set (and the kernel interrupted by
        :func:`interrupt_children`), :class:`Interrupted` is raised instead of a page being
        written, and the study's partial results and figures are removed.
    """
    import jupytext
    import nbformat

    path, out, stopped = Path(path), Path(out), stopped or threading.Event()
    stem = path.stem
    res = StudyResult(study=stem, started=utc_now(), page=f"studies/{stem}.html", log=f"logs/{stem}.log",
                      results=f"studies/{stem}.json", notebook=f"studies/{stem}.ipynb")
    _clear(out, stem)   # results of an earlier run must not survive into this one
    (out / "logs").mkdir(parents=True, exist_ok=True)
    (out / "studies").mkdir(parents=True, exist_ok=True)
    placeholder = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(f"# {stem}")])
    try:
        nb = jupytext.read(path)
    except Exception as exc:  # unreadable notebook: report it as the study's failure
        nb, res.status, res.error = placeholder, "failed", f"cannot read notebook: {type(exc).__name__}: {exc}"
        full = res.error
        (out / res.log).write_text("")
    else:
        res.title = notebook_title(nb)
        for i, cell in enumerate(nb.cells):  # jupytext draws random ids; pages should repeat
            cell.id = f"cell-{i}"
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        full = _execute(nb, path, out, res, timeout, progress, _kernel_env(out, stem, out / res.log, extra_env),
                        stopped)
    if stopped.is_set():   # interrupted, or finished as the stop came: no page either
        _clear(out, stem)
        raise Interrupted()
    res.stderr = stderr_cells(nb)
    bad = [c for c in res.stderr if not c["expected"]]
    if bad and res.status == "ok":
        res.status, res.error_cell = "failed", bad[0]["cell"]
        res.error = (f"code cell {bad[0]['cell']} wrote to stderr (declare it with '# stderr: expected (why)' "
                     f"if intended): {bad[0]['text'].strip().splitlines()[0][:200]}")
    with atomic_path(out / res.notebook) as tmp:   # the executed notebook, outputs included
        nbformat.write(nb, str(tmp))
    if res.status == "failed":
        with open(out / res.log, "a") as fh:
            fh.write(f"\n=== {stem} failed ===\n{full}\n")
    rec = studies.load_results(path=out / res.results)
    res.headlines, res.seeds, res.verdict = rec["headlines"], rec["seeds"], rec["verdict"]
    _export_page(nb, placeholder, out, res, path.parent.resolve())
    return res


def _export_page(nb, placeholder, out: Path, res: StudyResult, nb_dir: Path) -> None:
    """The study's page; a placeholder page naming the error when nbconvert cannot render an output."""
    info = {"study": res.study, "title": res.title, "status": res.status, "wall_s": res.wall_s,
            "error": res.error, "error_cell": res.error_cell, "log": res.log, "stderr": res.stderr,
            "notebook": Path(res.notebook).name, "results": Path(res.results).name
            if (out / res.results).is_file() else ""}
    try:
        export_html(nb, out / res.page, info, nb_dir=nb_dir)
    except Exception as exc:
        res.status, res.error = "failed", f"page export failed: {type(exc).__name__}: {exc}".splitlines()[0]
        with open(out / res.log, "a") as fh:
            fh.write(f"\n=== {res.study}: page export failed ===\n{traceback.format_exc()}\n")
        export_html(placeholder, out / res.page, {**info, "status": res.status, "error": res.error, "error_cell": None})
