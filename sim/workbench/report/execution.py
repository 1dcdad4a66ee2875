"""Running one study: discover the notebooks, execute one in a fresh kernel, keep its page, notebook and log.

Each study is a jupytext percent-format script ``notebooks/NN_name.py``,
executed with nbclient in a kernel of this virtualenv whose working directory
is the notebooks directory. The kernel sees ``CUEBENCH_REPORT_DIR``,
``CUEBENCH_STUDY``, the inline matplotlib backend and ``PYTHONHASHSEED=0``. A
failing study never raises here: its page shows the notebook up to the failing
cell, and the traceback and the kernel's own output go to
``<out>/logs/NN_name.log``. A code cell that writes to stderr fails the study
unless it declares ``# stderr: expected (why)``. On the report's Ctrl-C
(:class:`Stopper`) an interrupted study leaves no page, results or figures.
The whole report is described in :mod:`cuebench.sim.workbench.report.scheduling`.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from cuebench.models.errors import CuebenchError
from cuebench.models.io import atomic_path
from cuebench.sim.workbench import pytensor_blas, studies
from cuebench.sim.workbench.report.metadata import utc_now
from cuebench.sim.workbench.report.rendering import export_html

NOTEBOOK_RE = re.compile(r"^(\d{2})_[A-Za-z0-9_]+\.py$")
ANSI_RE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
def discover(notebooks_dir, only=None) -> list[Path]:
    """Numbered study scripts ``NN_name.py`` in ``notebooks_dir``, sorted.

    ``only`` is a list of two-digit numbers or full ``NN_name`` stems.
    """
    notebooks_dir = Path(notebooks_dir)
    if not notebooks_dir.is_dir():
        raise CuebenchError(f"notebooks directory {notebooks_dir} does not exist")
    found = sorted(p for p in notebooks_dir.iterdir() if p.is_file() and NOTEBOOK_RE.match(p.name))
    if only:
        wanted = {str(o).removesuffix(".py") for o in only}
        bad = [w for w in wanted if not re.fullmatch(r"\d{1,2}(_[A-Za-z0-9_]+)?", w)]
        if bad:
            raise CuebenchError(f"--only expects study numbers like 01 or names like 01_encoding, got {bad}")
        wanted = {w.zfill(2) if w.isdigit() else w for w in wanted}
        picked = [p for p in found if p.stem in wanted or p.stem[:2] in wanted]
        missing = sorted(w for w in wanted if not any(p.stem == w or p.stem[:2] == w for p in found))
        if missing:
            raise CuebenchError(f"no study notebook matches {', '.join(missing)} in {notebooks_dir}")
        found = picked
    return found


def notebook_title(nb) -> str:
    """The first markdown heading of a notebook, or ``""``."""
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return ""


# --------------------------------------------------------------------------- running one study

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
    """A study or data build stopped by :meth:`Stopper.stop` (the report's Ctrl-C)."""


class Stopper:
    """Stops the report's running kernels and data builds from the main thread.

    Workers register the processes they start (a study's kernel, a data build) and check
    :attr:`stopped` before writing anything, so an interrupted study leaves no page, results or
    figures of its own half-run.
    """

    def __init__(self):
        self.stopped = threading.Event()
        self._lock = threading.Lock()
        self._pids: set[int] = set()

    def add(self, pid: int) -> None:
        with self._lock:
            self._pids.add(int(pid))
            if not self.stopped.is_set():
                return
        self._signal({int(pid)}, signal.SIGINT)   # started while stopping

    def discard(self, pid: int) -> None:
        with self._lock:
            self._pids.discard(int(pid))

    def stop(self, sig=signal.SIGINT) -> None:
        """Ask every registered process to stop (SIGINT: cells raise KeyboardInterrupt, atomic
        writes remove their temporaries); ``sig=signal.SIGKILL`` for those that do not."""
        self.stopped.set()
        with self._lock:
            pids = set(self._pids)
        self._signal(pids, sig)

    @staticmethod
    def _signal(pids, sig) -> None:
        for pid in pids:
            try:   # kernels lead their own process group: reach the workers they forked too
                os.killpg(pid, sig) if os.getpgid(pid) == pid else os.kill(pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def check(self) -> None:
        if self.stopped.is_set():
            raise Interrupted()


def discard_partial(out, stem: str) -> None:
    """Remove what an interrupted study wrote of this run: its results, figures and temporaries."""
    studies_dir = Path(out) / "studies"
    (studies_dir / f"{stem}.json").unlink(missing_ok=True)
    shutil.rmtree(studies_dir / stem, ignore_errors=True)
    for tmp in studies_dir.glob(f".{stem}.*"):
        tmp.unlink(missing_ok=True)


#: A code cell whose stderr is expected says why: ``# stderr: expected (PyMC warns about ...)``.
STDERR_OK_RE = re.compile(r"#\s*stderr:\s*expected\s*\((.+)\)\s*$", re.M)


def stderr_cells(nb) -> list[dict]:
    """Code cells of an executed notebook that wrote to stderr.

    One dict per cell: ``cell`` (1-based code cell number), ``text`` (what it
    wrote, ANSI colours removed), ``expected`` (the reason the cell declares in a
    ``# stderr: expected (why)`` comment, or ``""`` when it declares none).
    """
    out, k = [], 0
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        k += 1
        text = "".join(o.get("text", "") for o in cell.get("outputs", [])
                       if o.get("output_type") == "stream" and o.get("name") == "stderr")
        if text.strip():
            m = STDERR_OK_RE.search(cell.source)
            out.append({"cell": k, "text": ANSI_RE.sub("", text), "expected": m.group(1).strip() if m else ""})
    return out


def _error_summary(exc) -> tuple[str, str]:
    """(one-line summary, full text) of an execution error, without ANSI colours."""
    from nbclient.exceptions import CellExecutionError

    if isinstance(exc, CellExecutionError):
        one = f"{exc.ename}: {exc.evalue}" if getattr(exc, "ename", None) else str(exc).splitlines()[-1]
    else:
        one = f"{type(exc).__name__}: {exc}"
    full = ANSI_RE.sub("", str(exc))
    return ANSI_RE.sub("", one).strip().splitlines()[0] if one.strip() else type(exc).__name__, full


def _check_stderr(res: StudyResult, nb) -> None:
    """Fail a study whose code cells wrote to stderr without declaring it expected."""
    res.stderr = stderr_cells(nb)
    bad = [c for c in res.stderr if not c["expected"]]
    if bad and res.status == "ok":
        first = bad[0]["text"].strip().splitlines()[0][:200]
        res.status = "failed"
        res.error = (f"code cell {bad[0]['cell']} wrote to stderr (declare it with '# stderr: expected (why)' "
                     f"if intended): {first}")
        res.error_cell = bad[0]["cell"]


def _save_notebook(nb, path: Path) -> None:
    """The executed notebook, outputs included, beside the page (atomically)."""
    import nbformat

    with atomic_path(path) as tmp:
        nbformat.write(nb, str(tmp))


def run_study(path, out, *, timeout=900, progress=None, extra_env=None, stopper: Stopper | None = None) -> StudyResult:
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
    stopper : Stopper, optional
        When it stops, the kernel is interrupted and :class:`Interrupted` raised instead of a
        page being written; the study's partial results and figures are removed.
    """
    import jupytext
    from nbclient import NotebookClient

    path, out = Path(path), Path(out)
    stem = path.stem
    res = StudyResult(study=stem, started=utc_now())
    page = out / "studies" / f"{stem}.html"
    log = out / "logs" / f"{stem}.log"
    results = out / "studies" / f"{stem}.json"
    executed = out / "studies" / f"{stem}.ipynb"
    res.page, res.log = str(page.relative_to(out)), str(log.relative_to(out))
    res.results, res.notebook = str(results.relative_to(out)), str(executed.relative_to(out))
    # Stale results of an earlier run must not survive into this one.
    results.unlink(missing_ok=True)
    executed.unlink(missing_ok=True)
    shutil.rmtree(out / "studies" / stem, ignore_errors=True)
    log.parent.mkdir(parents=True, exist_ok=True)

    try:
        nb = jupytext.read(path)
    except Exception as exc:  # unreadable notebook: report it as the study's failure
        nb = None
        res.status, res.error = "failed", f"cannot read notebook: {type(exc).__name__}: {exc}"
        full = res.error
    if nb is not None:
        res.title = notebook_title(nb)
        for i, cell in enumerate(nb.cells):  # jupytext draws random ids; pages should repeat
            cell.id = f"cell-{i}"
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        code_idx = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]
        res.n_cells = len(code_idx)
        done = {"n": 0, "t": time.perf_counter()}

        def on_cell_executed(cell, cell_index, execute_reply):
            done["n"] += 1
            now = time.perf_counter()
            res.cell_s.append(round(now - done["t"], 2))
            done["t"] = now
            if progress:
                progress(done["n"], len(code_idx))

        client = NotebookClient(
            nb, timeout=timeout, kernel_name="python3", allow_errors=False, store_widget_state=False,
            resources={"metadata": {"path": str(path.parent.resolve())}},
            on_cell_executed=on_cell_executed)

        kernel_pid = []

        def on_notebook_start(notebook, client=client):
            if stopper is not None:
                kernel_pid.append(client.km.provisioner.process.pid)
                stopper.add(kernel_pid[0])
                stopper.check()   # stopped while the kernel started

        client.on_notebook_start = on_notebook_start
        t0 = done["t"] = time.perf_counter()
        full = ""
        env = {**os.environ, "CUEBENCH_REPORT_DIR": str(out.resolve()), "CUEBENCH_STUDY": stem,
               studies.KERNEL_LOG_ENV: str(log.resolve()),
               "MPLBACKEND": "module://matplotlib_inline.backend_inline",
               "PYTHONHASHSEED": "0", "PYDEVD_DISABLE_FILE_VALIDATION": "1",
               **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                        "MKL_NUM_THREADS")},
               **(extra_env or {})}
        pytensor_blas.configure(env)   # PyTensor's C ops link scipy's OpenBLAS (no BLAS warning)
        log.write_text("")
        # Append mode: the kernel appends its sampler progress to the same file (studies.route_progress_logs).
        with open(log, "a") as kernel_log:
            try:
                # The kernel's own stdout/stderr (warnings, crashes) go to the log.
                # The environment goes to the kernel process only (studies may run concurrently).
                client.execute(stdout=kernel_log, stderr=kernel_log, env=env)
                res.status = "ok"
            except Exception as exc:
                if stopper is not None and stopper.stopped.is_set():
                    discard_partial(out, stem)
                    raise Interrupted() from None
                res.status = "failed"
                res.error, full = _error_summary(exc)
                failed = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"
                          and any(o.get("output_type") == "error" for o in c.get("outputs", []))]
                if failed:
                    res.error_cell = code_idx.index(failed[0]) + 1
                elif done["n"] < len(code_idx):
                    res.error_cell = done["n"] + 1
            finally:
                for pid in kernel_pid:   # the kernel is shut down by now
                    stopper.discard(pid)
        res.wall_s = round(time.perf_counter() - t0, 2)
    if stopper is not None and stopper.stopped.is_set():   # finished as the stop came: no page either
        discard_partial(out, stem)
        raise Interrupted()
    _check_stderr(res, nb)
    _save_notebook(nb, executed)
    if res.status == "failed":
        with open(log, "a") as fh:
            fh.write(f"\n=== {stem} failed ===\n{full}\n")

    rec = studies.load_results(path=results)
    res.headlines, res.seeds, res.verdict = rec["headlines"], rec["seeds"], rec["verdict"]
    import nbformat

    if nb is None:
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(f"# {stem}")])
    info = {"study": stem, "title": res.title, "status": res.status, "wall_s": res.wall_s,
            "error": res.error, "error_cell": res.error_cell, "log": res.log, "stderr": res.stderr,
            "notebook": executed.name if executed.is_file() else "",
            "results": results.name if results.is_file() else ""}
    try:
        export_html(nb, page, info, nb_dir=path.parent.resolve())
    except Exception as exc:  # an output nbconvert cannot render: still give the study a page
        res.status, res.error = "failed", f"page export failed: {type(exc).__name__}: {exc}".splitlines()[0]
        with open(log, "a") as fh:
            fh.write(f"\n=== {stem}: page export failed ===\n{traceback.format_exc()}\n")
        info.update(status=res.status, error=res.error, error_cell=None)
        export_html(nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(f"# {stem}")]),
                    page, info)
    return res


# --------------------------------------------------------------------------- index page

