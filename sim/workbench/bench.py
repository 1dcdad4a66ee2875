"""Gather every benchmark into one page: ``python -m cuebench.sim.workbench.bench --out reports/benchmarks.md``.

Imports each ``tests/bench/bench_*.py`` by path (they are not a package, and
pytest does not collect them), calls its ``run() -> list[dict]`` and writes a
Markdown table with, per row, the benchmark, our time, the peer, the peer's
time measured in the same run, the ratio (peer / ours: above 1 means we are
faster), the goal and a note, followed by the machine it ran on (CPU model,
cores, Python and key package versions, date, git commit).

A module that fails to import or whose ``run()`` raises, or returns rows
without the expected keys, is listed as failed on the page (with the error)
and the command exits with status 1 after writing the page.
"""
from __future__ import annotations

import os

# Benchmarks are of single-threaded small-matrix work (see the Makefile); a BLAS
# loaded later (scipy's own OpenBLAS) reads this when it loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import importlib.util  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

from cuebench.models.common.errors import CuebenchError  # noqa: E402
from cuebench.models.common.io import atomic_path  # noqa: E402
from cuebench.sim.paths import REPO as ROOT
from cuebench.sim.workbench.report.metadata import (  # noqa: E402
    git_commit,
    machine_info,
    package_versions,
    utc_now,
)

KEYS = ("name", "ours_s", "peer", "peer_s", "ratio", "goal", "note")


def best_of(fn, repeat: int = 5, number: int = 1) -> float:
    """Best (smallest) mean wall time of ``number`` calls of ``fn`` over ``repeat`` rounds (s).

    The minimum is the least disturbed by other load on a shared 2-core machine.
    """
    best = math.inf
    for _ in range(int(repeat)):
        t0 = time.perf_counter()
        for _ in range(int(number)):
            fn()
        best = min(best, (time.perf_counter() - t0) / int(number))
    return best


def discover(bench_dir, only=None) -> list[Path]:
    """``bench_*.py`` files of ``bench_dir``, sorted; ``only`` filters by area (``gaze``)."""
    bench_dir = Path(bench_dir)
    if not bench_dir.is_dir():
        raise CuebenchError(f"benchmark directory {bench_dir} does not exist")
    found = sorted(bench_dir.glob("bench_*.py"))
    if only:
        wanted = {o.removeprefix("bench_").removesuffix(".py") for o in only}
        missing = sorted(wanted - {p.stem.removeprefix("bench_") for p in found})
        if missing:
            raise CuebenchError(f"no benchmark module bench_{missing[0]}.py in {bench_dir}")
        found = [p for p in found if p.stem.removeprefix("bench_") in wanted]
    return found


def _load(path: Path):
    name = f"_cuebench_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses and pickling look modules up by name
    spec.loader.exec_module(mod)
    return mod


def _check_rows(rows) -> list[dict]:
    if not isinstance(rows, (list, tuple)) or not rows:
        raise CuebenchError(f"run() must return a non-empty list of dicts, got {type(rows).__name__}")
    for row in rows:
        if not isinstance(row, dict):
            raise CuebenchError(f"run() returned a {type(row).__name__}, not a dict")
        missing = [k for k in KEYS if k not in row]
        if missing:
            raise CuebenchError(f"benchmark row {row.get('name', '?')!r} lacks keys {missing}")
        if not (isinstance(row["ours_s"], (int, float)) and math.isfinite(row["ours_s"]) and row["ours_s"] > 0):
            raise CuebenchError(f"benchmark row {row['name']!r}: ours_s must be a positive time in seconds")
    return list(rows)


def run_module(path: Path) -> dict:
    """Run one benchmark module; ``{"module", "rows", "error", "wall_s"}``, never raising."""
    t0 = time.perf_counter()
    out = {"module": path.name, "rows": [], "error": "", "traceback": ""}
    try:
        mod = _load(path)
        if not callable(getattr(mod, "run", None)):
            raise CuebenchError(f"{path.name} defines no run() function")
        out["rows"] = _check_rows(mod.run())
    except Exception as exc:  # a broken benchmark is reported on the page, not fatal
        out["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
        out["traceback"] = traceback.format_exc()
    out["wall_s"] = time.perf_counter() - t0
    return out


def fmt_time(s) -> str:
    """Seconds as a readable time (``12.3 µs``, ``4.56 ms``, ``1.23 s``)."""
    if s is None:
        return "–"
    if not isinstance(s, (int, float)) or not math.isfinite(s):
        return str(s)
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if abs(s) >= scale or unit == "ns":
            return f"{s / scale:.3g} {unit}"
    return str(s)


def fmt_ratio(r) -> str:
    """Peer / ours as ``1,690x``, ``2.71x`` or ``0.45x``; ``–`` when there is no peer."""
    if r is None:
        return "–"
    if not isinstance(r, (int, float)) or not math.isfinite(r):
        return _cell(r)
    return f"{r:,.0f}x" if r >= 100 else f"{r:.3g}x"


def _cell(x) -> str:
    text = "–" if x is None or x == "" else str(x)
    return text.replace("|", "\\|").replace("\n", " ")


def render(results: list[dict], meta: dict) -> str:
    """The Markdown page."""
    lines = ["# cuebench benchmarks", "",
             f"Generated {meta['generated']} by `python -m cuebench.sim.workbench.bench` at commit `{meta['git_commit']}`. "
             "Ratio = peer time / our time, both measured in this run (above 1: ours is faster).", ""]
    failed = [r for r in results if r["error"]]
    if failed:
        lines += [f"**{len(failed)} benchmark module(s) failed:** "
                  + ", ".join(f"`{r['module']}`" for r in failed), ""]
    lines += ["| benchmark | module | ours | peer | peer time | ratio | goal | note |",
              "|---|---|---:|---|---:|---:|---|---|"]
    for r in results:
        if r["error"]:
            lines.append(f"| **FAILED** | `{r['module']}` | – | – | – | – | – | {_cell(r['error'])} |")
            continue
        for row in r["rows"]:
            ratio = row["ratio"]
            ratio = fmt_ratio(ratio)
            lines.append(f"| {_cell(row['name'])} | `{r['module']}` | {fmt_time(row['ours_s'])} | "
                         f"{_cell(row['peer'])} | {fmt_time(row['peer_s'])} | {ratio} | "
                         f"{_cell(row['goal'])} | {_cell(row['note'])} |")
    m = meta["machine"]
    lines += ["", "## Machine", "",
              f"- CPU: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), {m['memory_gib']} GiB",
              f"- {m['platform']}, Python {m['python']}",
              f"- BLAS: {m['blas']} (OPENBLAS_NUM_THREADS={m['blas_threads']})",
              f"- date: {meta['generated']}; total time {meta['total_wall_s']:.1f} s",
              "- packages: " + ", ".join(f"{k} {v}" for k, v in meta["packages"].items()
                                         if v != "not installed"), ""]
    if failed:
        lines += ["## Failures", ""]
        for r in failed:
            lines += [f"### `{r['module']}`", "", "```", r["traceback"].rstrip(), "```", ""]
    return "\n".join(lines).rstrip() + "\n"


def build(out, bench_dir=None, only=None, quiet=False) -> list[dict]:
    """Run the benchmarks and write the page; return the per-module results."""
    from threadpoolctl import threadpool_limits

    bench_dir = Path(bench_dir) if bench_dir is not None else ROOT / "tests" / "bench"
    paths = discover(bench_dir, only)
    say = (lambda *_: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    # bench modules may import siblings or the tests' helpers
    for p in (str(bench_dir.resolve()), str(ROOT)):
        if p not in sys.path:
            sys.path.insert(0, p)
    t0 = time.perf_counter()
    results = []
    for k, path in enumerate(paths, 1):
        say(f"[{k}/{len(paths)}] {path.name}: running")
        # re-entered per module so BLAS libraries loaded by earlier modules are limited too
        with threadpool_limits(limits=1, user_api="blas"):
            r = run_module(path)
        results.append(r)
        say(f"[{k}/{len(paths)}] {path.name}: " + (f"FAILED ({r['error']})" if r["error"]
                                                   else f"{len(r['rows'])} rows in {r['wall_s']:.1f} s"))
    with threadpool_limits(limits=1, user_api="blas"):
        machine = machine_info()  # the BLAS thread count the benchmarks ran with
    meta = {"generated": utc_now(), "git_commit": git_commit(), "machine": machine,
            "packages": package_versions(), "total_wall_s": time.perf_counter() - t0}
    with atomic_path(out) as tmp:
        tmp.write_text(render(results, meta), encoding="utf-8")
    say(f"bench: wrote {out}")
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports/benchmarks.md", help="Markdown page to write")
    parser.add_argument("--dir", default=str(ROOT / "tests" / "bench"), help="directory of bench_*.py")
    parser.add_argument("--only", nargs="+", metavar="AREA", help="run only bench_AREA.py modules")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    from cuebench.sim.workbench import pytensor_blas
    pytensor_blas.configure()   # PyTensor's C ops link scipy's OpenBLAS, as in the report
    try:
        results = build(args.out, args.dir, args.only, args.quiet)
    except CuebenchError as exc:
        print(f"bench: error: {exc}", file=sys.stderr)
        return 2
    failed = [r["module"] for r in results if r["error"]]
    if failed:
        print(f"bench: {len(failed)} of {len(results)} benchmark modules failed: {', '.join(failed)} "
              f"(details in {args.out})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    with contextlib.suppress(BrokenPipeError):
        sys.exit(main())
