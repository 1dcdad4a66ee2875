"""Generate the studies report: build the derived data, run every study notebook, write the front page.

``python -m cuebench.sim.workbench.report --out reports [--only 01 03] [--workers 2]``

Data builds (``python -m cuebench.sim.workbench.build_data NAME``) and studies
(:func:`cuebench.sim.workbench.report.execution.run_study`) run ``--workers`` at a
time on a thread pool, each once what it reads exists (a study's ``# needs:``
line, a derivative's :attr:`cuebench.sim.derived.Derived.needs`), the one heading
the longest chain of expected work first. Then ``<out>/index.html``,
``<out>/run.json`` and ``<out>/summary.md`` are written atomically, listing every
notebook (those not run keep their last page and numbers). A failing study does
not stop the others; the command then names the failed studies in one line and
exits with status 1. Bad arguments exit 2; Ctrl-C (or SIGTERM, SIGHUP) stops
every task, leaves nothing of the interrupted studies and exits 130. See
``docs/report.md``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path, write_json
from cuebench.sim.cores import CORES_ENV, available_cores
from cuebench.sim.derived import stale_reason
from cuebench.sim.loop.run_cache import RUN_CACHE_ENV
from cuebench.sim.paths import REPO as ROOT
from cuebench.sim.workbench import pytensor_blas, studies
from cuebench.sim.workbench.build_data import BUILDERS
from cuebench.sim.workbench.report.execution import (
    Interrupted,
    StudyResult,
    discover,
    interrupt_children,
    run_study,
)
from cuebench.sim.workbench.report.expected_times import DEFAULT_STUDY_S, expected_times
from cuebench.sim.workbench.report.metadata import git_commit, machine_info, package_versions, utc_now
from cuebench.sim.workbench.report.rendering import BUDGET_S, render_index, render_summary_md

NEEDS_RE = re.compile(r"^# needs:([^(\n]*)", re.M)  # names up to an optional "(comment)"

#: After Ctrl-C, seconds the kernels and data builds get to stop on SIGINT before SIGKILL.
STOP_GRACE_S = 10.0


def study_needs(path) -> set:
    """Derived data (:data:`cuebench.sim.workbench.build_data.BUILDERS` names) a study reads, from its ``# needs: ...`` line.

    ``# needs: none`` or no such line: none (what a study uses without declaring it is built on
    first use by the ``ensure_*`` functions, only without the scheduling).
    """
    known = {b.name for b in BUILDERS}
    m = NEEDS_RE.search(Path(path).read_text(encoding="utf-8"))
    names = set(m.group(1).split()) - {"none"} if m else set()
    if names - known:
        raise CuebenchError(f"{Path(path).name}: '# needs:' names unknown data {sorted(names - known)}; "
                            f"known: {', '.join(sorted(known))}")
    return names


@dataclass
class _Task:
    name: str
    kind: str            # "data" | "study"
    needs: set
    path: Path | None = None
    cost: float = 0.0    # expected seconds


def _data_tasks(wanted: set, ready: set, expected_s: dict) -> list[_Task]:
    """The derivatives to build for ``wanted``: those not ``ready`` among them and what they need, transitively."""
    by_name = {b.name: b for b in BUILDERS}
    todo, stack = set(), [n for n in wanted if n in by_name]
    while stack:
        n = stack.pop()
        if n not in ready and n not in todo:
            todo.add(n)
            stack.extend(m for m in by_name[n].needs if m in by_name)
    return [_Task(b.name, "data", set(b.needs) & set(by_name), cost=expected_s.get(b.name) or b.expected_s)
            for b in BUILDERS if b.name in todo]


def _critical_path(tasks: list[_Task]) -> dict:
    """Per task, its cost plus the longest chain of costs of the tasks waiting on it (its "bottom level"):
    starting the highest first keeps the longest dependency chain moving, the rule of list scheduling."""
    dependents = {t.name: [u for u in tasks if t.name in u.needs] for t in tasks}
    level: dict = {}

    def bottom(t: _Task) -> float:
        if t.name not in level:
            level[t.name] = t.cost + max((bottom(u) for u in dependents[t.name]), default=0.0)
        return level[t.name]

    return {t.name: bottom(t) for t in tasks}


def _build_data(name: str, extra_env, stopped: threading.Event) -> dict:
    """One derivative in a child process leading its own process group; its last ``data:`` line and wall time."""
    t0 = time.perf_counter()
    if stopped.is_set():
        raise Interrupted()
    proc = subprocess.Popen([sys.executable, "-m", "cuebench.sim.workbench.build_data", name], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **extra_env}, start_new_session=True)
    _, err = proc.communicate()
    if stopped.is_set():
        raise Interrupted()
    lines = [ln for ln in err.splitlines() if ln.startswith("data:")]
    return {"name": name, "status": "built" if proc.returncode == 0 else "failed",
            "message": lines[-1] if lines else err.strip()[-300:], "wall_s": round(time.perf_counter() - t0, 2)}


def _run_tasks(selected, out, timeout, say, workers, extra_env, expected_s):
    """Build the missing data and run the studies, ``workers`` at a time, each task once what it needs exists.

    Among the ready tasks the one heading the longest chain of expected work starts first
    (:func:`_critical_path`; seconds per task name from ``expected_s``, else
    :data:`~cuebench.sim.workbench.report.expected_times.DEFAULT_STUDY_S` for a study and the
    derivative's ``expected_s``). A failed build still unblocks its studies, which then fail with
    their own message. Returns (study results in ``selected`` order, data build records).
    """
    tasks = [_Task(p.stem, "study", study_needs(p), p, expected_s.get(p.stem) or DEFAULT_STUDY_S) for p in selected]
    done = {b.name for b in BUILDERS if stale_reason(b) is None}
    data = _data_tasks(set().union(*(t.needs for t in tasks)), done, expected_s)
    level = _critical_path(data + tasks)
    pending = sorted(data + tasks, key=lambda t: -level[t.name])   # stable: ties keep data first, then file order
    number = {t.name: f"[{k}/{len(tasks)}] {t.name}" for k, t in enumerate(tasks, 1)}
    results, data_log, stopped = {}, [], threading.Event()

    def run(t: _Task):
        if t.kind == "data":
            say(f"data: {t.name}: building")
            return _build_data(t.name, extra_env, stopped)
        say(f"{number[t.name]}: running")
        return run_study(t.path, out, timeout=timeout, extra_env=extra_env, stopped=stopped,
                         progress=lambda d, total: say(f"{number[t.name]}: cell {d}/{total} done"))

    pool, running = ThreadPoolExecutor(max_workers=workers), {}
    try:
        while pending or running:
            while len(running) < workers and (t := next((t for t in pending if t.needs <= done), None)):
                pending.remove(t)
                running[pool.submit(run, t)] = t
            for fut in wait(running, return_when=FIRST_COMPLETED).done:
                t, r = running.pop(fut), fut.result()
                done.add(t.name)
                if t.kind == "data":
                    data_log.append(r)
                    say(r["message"] if r["status"] == "built" else f"data: {t.name}: FAILED ({r['message']})")
                else:
                    results[t.name] = r
                    say(f"{number[t.name]}: ok in {r.wall_s:.1f} s, {len(r.headlines)} headline numbers"
                        if r.status == "ok" else f"{number[t.name]}: FAILED ({r.error}); details in {out / r.log}")
    except BaseException:   # Ctrl-C (KeyboardInterrupt) or an error here: stop the workers first
        pool.shutdown(wait=False, cancel_futures=True)
        stopped.set()
        interrupt_children()
        # a future cancelled before it started never counts as done for wait(): leave those out
        late = wait([f for f in running if not f.cancelled()], timeout=STOP_GRACE_S).not_done
        if late:
            interrupt_children(signal.SIGKILL)
            wait(late)   # until no worker can still write
        raise
    pool.shutdown()
    return [results[t.name] for t in tasks], data_log


def cores_per_task(workers: int) -> int:
    """Cores each of ``workers`` side-by-side tasks may use so that together they use no more than
    :func:`cuebench.sim.cores.available_cores` (at least one each)."""
    return max(1, available_cores() // workers)


def _rows(everything, ran: dict, out: Path, run_json: Path) -> list[dict]:
    """One run.json row per notebook: this run's result, else the last run's with its JSON as it stands."""
    previous = {}
    with contextlib.suppress(ValueError, OSError, KeyError, TypeError, AttributeError):
        previous = {r["study"]: r for r in json.loads(run_json.read_text()).get("studies", [])}
    rows = []
    for path in everything:
        r = ran.get(path.stem) or previous.get(path.stem) or asdict(StudyResult(study=path.stem))
        if path.stem not in ran and r["status"] != "not run":
            rec = studies.load_results(path=out / "studies" / f"{path.stem}.json")
            r["headlines"], r["seeds"], r["verdict"] = rec["headlines"], rec["seeds"], rec["verdict"]
        for what in ("page", "notebook", "results", "log"):
            r[f"{what}_exists"] = bool(r.get(what)) and (out / r[what]).is_file()
        rows.append(r)
    return rows


def build_report(out, notebooks_dir=None, only=None, timeout=900, quiet=False, workers: int = 2) -> list[StudyResult]:
    """Build the missing derived data, run the selected studies and (re)write the index; return this run's results.

    ``workers`` tasks (data builds, studies) run at once, each told to use ``cores // workers`` cores
    (``CUEBENCH_CORES``, :func:`cores_per_task`); a study starts when the data it declares
    (``# needs:``) exist. Studies not selected by ``only`` keep the page and numbers of their last
    run (listed from ``out/run.json``) so the index always covers every notebook.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CuebenchError(f"workers: expected a positive integer, got {workers!r}")
    out = Path(out)
    notebooks_dir = Path(notebooks_dir) if notebooks_dir is not None else ROOT / "notebooks"
    everything = discover(notebooks_dir)
    selected = discover(notebooks_dir, only) if only else everything
    run_json = out / "run.json"
    lock = threading.Lock()

    def say(msg):  # one write per line: two workers report at once
        if not quiet:
            with lock:
                sys.stderr.write(msg + "\n")
                sys.stderr.flush()

    t_all = time.perf_counter()
    # Sessions evaluated by several studies, and GMM fits of the same data, are computed once per run
    # (cuebench.sim.loop.run_cache) in a fresh directory. Each task gets its share of the cores.
    with tempfile.TemporaryDirectory(prefix="cuebench-run-") as cache:
        env = {RUN_CACHE_ENV: cache, CORES_ENV: str(cores_per_task(workers))}
        this_run, data_log = _run_tasks(selected, out, timeout, say, workers, env,
                                        expected_times(notebooks_dir, run_json))
    rows = _rows(everything, {r.study: asdict(r) for r in this_run}, out, run_json)
    meta = {
        "generated": utc_now(), "git_commit": git_commit(), "machine": machine_info(),
        "packages": package_versions(), "total_wall_s": round(time.perf_counter() - t_all, 2),
        "workers": workers, "cores_per_task": cores_per_task(workers), "data_builds": data_log,
        "command": "python -m cuebench.sim.workbench.report " + " ".join(sys.argv[1:])
                   if sys.argv[0].endswith("__main__.py") else "cuebench.sim.workbench.report.scheduling.build_report",
        "benchmarks": "benchmarks.md" if (out / "benchmarks.md").is_file() else "",
    }
    write_json({"meta": meta, "studies": rows}, run_json)
    for name, text in (("index.html", render_index(rows, meta)), ("summary.md", render_summary_md(rows, meta))):
        with atomic_path(out / name) as tmp:
            tmp.write_text(text, encoding="utf-8")
    say(f"report: wrote {out / 'index.html'} ({len(rows)} studies, {meta['total_wall_s']:.1f} s)")
    if meta["total_wall_s"] > BUDGET_S:
        say(f"report: warning: took {meta['total_wall_s']:.0f} s, over the {BUDGET_S:.0f} s budget")
    return this_run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.report", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports", help="report directory (default: reports)")
    parser.add_argument("--notebooks", default=str(ROOT / "notebooks"),
                        help="directory of NN_name.py study scripts (default: <repo>/notebooks)")
    parser.add_argument("--only", nargs="+", metavar="NN", help="run only these studies (numbers or names)")
    parser.add_argument("--timeout", type=float, default=900, help="per-cell timeout in seconds (default 900)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--workers", type=int, default=2,
                        help="data builds and studies run at once (default 2: the two cores)")
    args = parser.parse_args(argv)
    # The kernels and data builds lead their own process groups, so a SIGTERM or SIGHUP to the report's
    # group would leave them running: stop them as on Ctrl-C.
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.default_int_handler)
    pytensor_blas.configure()   # data builds and kernels inherit PYTENSOR_FLAGS linking scipy's OpenBLAS
    try:
        results = build_report(args.out, args.notebooks, args.only, args.timeout, args.quiet, args.workers)
    except CuebenchError as exc:
        print(f"report: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("report: interrupted", file=sys.stderr)
        return 130
    failed = [r for r in results if r.status != "ok"]
    if failed:
        print(f"report: {len(failed)} of {len(results)} studies failed: "
              + "; ".join(f"{r.study} ({r.error}) see {Path(args.out) / r.log}" for r in failed),
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
