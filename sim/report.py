"""Generate the studies report: execute every notebook, one HTML page per study.

``python -m sim.report --out reports [--only 01 03]``

Each study is a jupytext percent-format script ``notebooks/NN_name.py``. For
each one this module

1. converts it with jupytext and executes it with nbclient in a fresh kernel
   of this virtualenv (the ``python3`` kernel spec, whose ``python`` is this
   interpreter). The kernel's **working directory is the notebooks directory**,
   as in Jupyter Lab (``make lab``); notebooks build input paths from
   :data:`sim.studies.ROOT` so they do not depend on it. The kernel sees
   ``CUEBENCH_REPORT_DIR`` (the ``--out`` directory), ``CUEBENCH_STUDY``
   (``NN_name``), the inline matplotlib backend and ``PYTHONHASHSEED=0``;
2. exports ``<out>/studies/NN_name.html`` with nbconvert's ``lab`` template,
   figures embedded as data URIs and no script, font or style loaded from
   elsewhere (require.js, MathJax and mermaid references are removed; TeX in
   markdown, ``$...$`` and ``$$...$$``, is drawn by matplotlib's mathtext as
   embedded SVG, see :func:`render_math`);
3. reads the headline numbers and seeds the notebook recorded through
   :mod:`sim.studies` (``<out>/studies/NN_name.json``).

Then it writes ``<out>/index.html`` (links to every study page, the summary
table of headline numbers, run metadata: package versions, seeds, wall time
per study, machine, git commit), ``<out>/run.json`` (the same metadata as
data) and ``<out>/summary.md`` (the headline table in Markdown). All files are written atomically.

A failing study does not stop the others. Its page shows the notebook up to
the failing cell with the error; the full traceback and the kernel's own
output go to ``<out>/logs/NN_name.log``. The command then prints one line
naming the failed studies and exits with status 1. Bad arguments print one
line and exit 2.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import html
import importlib.metadata as _md
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from models.errors import CuebenchError
from models.io import RUN_CACHE_ENV, atomic_path, write_json
from sim import studies

ROOT = studies.ROOT
NOTEBOOK_RE = re.compile(r"^(\d{2})_[A-Za-z0-9_]+\.py$")
ANSI_RE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"

#: Packages whose versions the report and the benchmark page list.
KEY_PACKAGES = ("numpy", "scipy", "scikit-learn", "xarray", "h5netcdf", "matplotlib", "pymc",
                "pytensor", "arviz", "pybullet", "pin", "praat-parselmouth", "hmmlearn", "gmr",
                "joblib", "dask", "distributed", "jupytext", "nbclient", "nbconvert", "ipykernel")

# Jinja template on top of nbconvert's "lab" template: no remote scripts, plus a
# header linking back to the index and, for a failed study, a banner.
PAGE_TEMPLATE = r"""{%- extends 'index.html.j2' -%}
{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block jupyter_widgets -%}{%- endblock jupyter_widgets -%}
{%- block extra_css -%}
<style type="text/css">
.cb-header { font-family: sans-serif; padding: 8px 16px; border-bottom: 1px solid #ccc; }
.cb-failed { background: #fde2e1; color: #7a1410; padding: 8px 16px; font-family: sans-serif; }
.cb-failed pre { white-space: pre-wrap; }
</style>
{%- endblock extra_css -%}
{%- block body_header -%}
{{ super() }}
<div class="cb-header"><a href="../index.html">&larr; all studies</a> &middot;
{{ resources.cuebench.study | e }} &middot; {{ resources.cuebench.status | e }}
&middot; {{ resources.cuebench.wall_s }} s</div>
{%- if resources.cuebench.error %}
<div class="cb-failed" id="cb-error"><strong>This study failed</strong>
{%- if resources.cuebench.error_cell is not none %} at code cell {{ resources.cuebench.error_cell }}{% endif -%}:
<pre>{{ resources.cuebench.error | e }}</pre>
Full traceback: <code>{{ resources.cuebench.log | e }}</code></div>
{%- endif %}
{%- endblock body_header -%}
"""


# --------------------------------------------------------------------------- metadata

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
    page: str = ""
    log: str = ""


def _error_summary(exc) -> tuple[str, str]:
    """(one-line summary, full text) of an execution error, without ANSI colours."""
    from nbclient.exceptions import CellExecutionError

    if isinstance(exc, CellExecutionError):
        one = f"{exc.ename}: {exc.evalue}" if getattr(exc, "ename", None) else str(exc).splitlines()[-1]
    else:
        one = f"{type(exc).__name__}: {exc}"
    full = ANSI_RE.sub("", str(exc))
    return ANSI_RE.sub("", one).strip().splitlines()[0] if one.strip() else type(exc).__name__, full


# --------------------------------------------------------------------------- TeX without MathJax

_CODE_RE = re.compile(r"(```.*?```|~~~.*?~~~|`[^`\n]*`)", re.S)
_DISPLAY_RE = re.compile(r"\$\$(.+?)\$\$", re.S)
_INLINE_RE = re.compile(r"(?<![\\$\w])\$(?=\S)([^$\n]+?)(?<=\S)\$(?![$\w])")


def math_image(tex: str, display: bool = False) -> str | None:
    """``<img>`` of a TeX formula drawn by matplotlib's mathtext (SVG data URI), or None.

    This replaces MathJax (a remote script) so pages render offline. mathtext
    covers the common subset (fractions, sums, sub/superscripts, Greek,
    ``\\mathcal``, ``\\mathbf``, ``\\left( \\right)``); a formula it cannot parse is
    left as TeX source. The SVG carries no date, so pages repeat byte for byte.
    """
    import io

    import matplotlib
    from matplotlib.figure import Figure
    from matplotlib.font_manager import FontProperties
    from matplotlib.mathtext import MathTextParser

    s = f"${' '.join(tex.split())}$"
    prop = FontProperties(size=15 if display else 13, math_fontfamily="cm")
    try:
        with matplotlib.rc_context({"svg.hashsalt": "cuebench", "svg.fonttype": "path"}):
            width, height, depth, _, _ = MathTextParser("path").parse(s, dpi=72, prop=prop)
            fig = Figure(figsize=(width / 72, height / 72))
            fig.text(0, depth / height, s, fontproperties=prop)
            buf = io.BytesIO()
            fig.savefig(buf, dpi=72, format="svg", transparent=True, metadata={"Date": None})
    except (ValueError, RuntimeError):
        return None
    import base64
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    style = "display:block;margin:0.6em auto" if display else f"vertical-align:{-depth:.2f}pt"
    return (f'<img class="cb-math" alt="{html.escape(tex.strip(), quote=True)}" style="{style}" '
            f'src="data:image/svg+xml;base64,{data}">')


def render_math(source: str, cache: dict | None = None) -> str:
    """Replace ``$$...$$`` and ``$...$`` outside code in markdown by :func:`math_image` images."""
    cache = {} if cache is None else cache

    def sub(display):
        def repl(m):
            key = (m.group(1), display)
            if key not in cache:
                cache[key] = math_image(m.group(1), display)
            return cache[key] or m.group(0)
        return repl

    parts = _CODE_RE.split(source)
    for i in range(0, len(parts), 2):  # even parts are outside code
        parts[i] = _INLINE_RE.sub(sub(False), _DISPLAY_RE.sub(sub(True), parts[i]))
    return "".join(parts)


def export_html(nb, path, info: dict, nb_dir=None) -> Path:
    """Write one study page (nbconvert lab template, self-contained) atomically.

    ``nb_dir`` is where relative image paths in markdown are looked up (they
    are embedded as data URIs).
    """
    import copy

    import jinja2
    from nbconvert import HTMLExporter

    nb = copy.deepcopy(nb)
    cache: dict = {}
    nb.metadata.pop("widgets", None)  # widget state needs the remote widget manager script
    for cell in nb.cells:
        if cell.cell_type == "markdown" and "$" in cell.source:
            cell.source = render_math(cell.source, cache)
        for output in cell.get("outputs", []):
            # progress bars and other widgets: keep their text/plain fallback only
            data = output.get("data", {})
            if WIDGET_MIME in data and len(data) > 1:
                del data[WIDGET_MIME]

    exporter = HTMLExporter(template_name="lab", embed_images=True,
                            extra_loaders=[jinja2.DictLoader({"cuebench_page.html.j2": PAGE_TEMPLATE})])
    exporter.template_file = "cuebench_page.html.j2"
    nb.metadata["title"] = f'{info["study"]}: {info["title"]}' if info.get("title") else info["study"]
    resources = {"cuebench": info, "metadata": {"name": info["study"], "path": str(nb_dir or ".")}}
    body, _ = exporter.from_notebook_node(nb, resources=resources)
    with atomic_path(path) as tmp:
        tmp.write_text(body, encoding="utf-8")
    return Path(path)


def run_study(path, out, *, timeout=900, progress=None, extra_env=None) -> StudyResult:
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
    """
    import jupytext
    from nbclient import NotebookClient

    path, out = Path(path), Path(out)
    stem = path.stem
    res = StudyResult(study=stem, started=utc_now())
    page = out / "studies" / f"{stem}.html"
    log = out / "logs" / f"{stem}.log"
    res.page, res.log = str(page.relative_to(out)), str(log.relative_to(out))
    # Stale results of an earlier run must not survive into this one.
    results = out / "studies" / f"{stem}.json"
    results.unlink(missing_ok=True)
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
        t0 = done["t"] = time.perf_counter()
        full = ""
        env = {**os.environ, "CUEBENCH_REPORT_DIR": str(out.resolve()), "CUEBENCH_STUDY": stem,
               "MPLBACKEND": "module://matplotlib_inline.backend_inline",
               "PYTHONHASHSEED": "0", "PYDEVD_DISABLE_FILE_VALIDATION": "1",
               **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                        "MKL_NUM_THREADS")},
               **(extra_env or {})}
        with open(log, "w") as kernel_log:
            try:
                # The kernel's own stdout/stderr (warnings, crashes) go to the log.
                # The environment goes to the kernel process only (studies may run concurrently).
                client.execute(stdout=kernel_log, stderr=kernel_log, env=env)
                res.status = "ok"
            except Exception as exc:
                res.status = "failed"
                res.error, full = _error_summary(exc)
                failed = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"
                          and any(o.get("output_type") == "error" for o in c.get("outputs", []))]
                if failed:
                    res.error_cell = code_idx.index(failed[0]) + 1
                elif done["n"] < len(code_idx):
                    res.error_cell = done["n"] + 1
        res.wall_s = round(time.perf_counter() - t0, 2)
    if res.status == "failed":
        with open(log, "a") as fh:
            fh.write(f"\n=== {stem} failed ===\n{full}\n")

    rec = studies.load_results(path=results)
    res.headlines, res.seeds = rec["headlines"], rec["seeds"]
    import nbformat

    if nb is None:
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(f"# {stem}")])
    info = {"study": stem, "title": res.title, "status": res.status, "wall_s": res.wall_s,
            "error": res.error, "error_cell": res.error_cell, "log": res.log}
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

INDEX_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { margin-bottom: 0.2em; } .sub { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.8em 0 1.6em; width: 100%; }
th, td { border-bottom: 1px solid #ddd; padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.ok { color: #1a7f37; font-weight: bold; } .failed { color: #b42318; font-weight: bold; }
.notrun { color: #888; } .banner { background: #fde2e1; color: #7a1410; padding: 8px 12px; }
code { background: #f6f6f6; padding: 0 3px; } .small { font-size: 0.9em; color: #444; }
"""


def _status_html(status: str) -> str:
    cls = {"ok": "ok", "failed": "failed"}.get(status, "notrun")
    return f'<span class="{cls}">{html.escape(status)}</span>'


def render_index(results: list[dict], meta: dict) -> str:
    """The ``index.html`` text: study links, summary table, run metadata."""
    e = html.escape
    failed = [r for r in results if r["status"] == "failed"]
    rows = []
    for r in results:
        link = (f'<a href="{e(r["page"])}">{e(r["study"])}</a>' if r.get("page_exists")
                else e(r["study"]))
        wall = f'{r["wall_s"]:.1f} s' if r.get("wall_s") is not None else "&ndash;"
        err = f'<br><span class="small">{e(r["error"])}</span>' if r.get("error") else ""
        rows.append(f'<tr><td>{link}</td><td>{e(r.get("title", ""))}{err}</td>'
                    f'<td>{_status_html(r["status"])}</td><td class="num">{wall}</td>'
                    f'<td class="small">{e(r.get("started", ""))}</td></tr>')
    heads = []
    for r in results:
        for key, entry in r.get("headlines", {}).items():
            try:
                text = studies.format_value(entry)
            except CuebenchError as exc:
                text = f"(unformattable: {exc})"
            mark = " (failed run)" if r["status"] == "failed" else ""
            name = (f'<a href="{e(r["page"])}">{e(r["study"])}</a>' if r.get("page_exists")
                    else e(r["study"]))
            heads.append(f'<tr><td>{name}{mark}</td><td><code>{e(key)}</code></td>'
                         f'<td class="num">{e(text)}</td><td>{e(entry.get("description", ""))}</td></tr>')
    seeds = []
    for r in results:
        for name, value in r.get("seeds", {}).items():
            seeds.append(f'<tr><td>{e(r["study"])}</td><td><code>{e(name)}</code></td>'
                         f'<td class="num">{value}</td></tr>')
    m = meta["machine"]
    machine = [("CPU", m["cpu"]), ("cores", f'{m["cores"]} ({m["usable_cores"]} usable)'),
               ("memory", f'{m["memory_gib"]} GiB'), ("platform", m["platform"]),
               ("Python", m["python"]), ("BLAS", f'{m["blas"]}; OPENBLAS_NUM_THREADS={m["blas_threads"]}'),
               ("git commit", meta["git_commit"]), ("generated", meta["generated"]),
               ("total wall time", f'{meta["total_wall_s"]:.1f} s of the {BUDGET_S:.0f} s budget'
                                   + (" (OVER BUDGET)" if meta["total_wall_s"] > BUDGET_S else "")),
               ("command", meta["command"])]
    banner = ""
    if failed:
        banner = (f'<p class="banner" id="failed">{len(failed)} of {len(results)} studies failed: '
                  + ", ".join(e(r["study"]) for r in failed) + "</p>")
    extra = ""
    if meta.get("benchmarks"):
        extra = f'<p>Benchmarks: <a href="{e(meta["benchmarks"])}">{e(meta["benchmarks"])}</a></p>'

    def table(head, body, empty):
        if not body:
            return f'<p class="notrun">{empty}</p>'
        return ("<table><thead><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"
                + "\n".join(body) + "</tbody></table>")

    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1.0">
<title>cuebench studies report</title><style>{INDEX_CSS}</style></head>
<body>
<h1>cuebench &mdash; studies report</h1>
<p class="sub">Reproducing Calinon &amp; Billard, &ldquo;A framework integrating statistical and social
cues to teach a humanoid robot new skills&rdquo;. Generated {e(meta["generated"])} at commit
<code>{e(meta["git_commit"])}</code>.</p>
{banner}
<h2 id="studies">Studies</h2>
{table(["study", "title", "status", "wall time", "started"], rows, "No study notebooks found.")}
<h2 id="summary">Headline numbers</h2>
{table(["study", "key", "value", "what it is"], heads, "No headline numbers recorded.")}
{extra}
<h2 id="metadata">Run metadata</h2>
<table><tbody>{"".join(f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>" for k, v in machine)}</tbody></table>
<h3>Seeds</h3>
{table(["study", "name", "seed"], seeds, "No seeds recorded.")}
<h3>Package versions</h3>
<table><tbody>{"".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in meta["packages"].items())}</tbody></table>
</body></html>
"""


def render_summary_md(results: list[dict], meta: dict) -> str:
    """The headline numbers as a Markdown table (``summary.md``, for notes and issues)."""
    def cell(x):
        return str(x).replace("|", "\\|").replace("\n", " ")

    lines = [f"Headline numbers, {meta['generated']}, commit `{meta['git_commit']}`, "
             f"{meta['machine']['cpu']} ({meta['machine']['usable_cores']} cores), "
             f"total {meta['total_wall_s']:.0f} s.", "",
             "| study | status | wall time | key | value | what it is |", "|---|---|---:|---|---:|---|"]
    for r in results:
        wall = f"{r['wall_s']:.1f} s" if r.get("wall_s") is not None else "–"
        heads = r.get("headlines") or {}
        if not heads:
            lines.append(f"| {r['study']} | {r['status']} | {wall} | – | – | {cell(r.get('error') or '')} |")
        for key, entry in heads.items():
            try:
                text = studies.format_value(entry)
            except CuebenchError:
                text = repr(entry.get("value"))
            lines.append(f"| {r['study']} | {r['status']} | {wall} | `{cell(key)}` | {cell(text)} | "
                         f"{cell(entry.get('description', ''))} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the whole report

#: ``make report`` must finish within this on 2 cores (issue 7); the index says how it fared.
BUDGET_S = 900.0


NEEDS_RE = re.compile(r"^# needs:([^(\n]*)", re.M)  # names up to an optional "(comment)"


def study_needs(path) -> set:
    """Derived data (:data:`sim.build_data.BUILDERS` names) a study reads, from its ``# needs: ...`` line.

    ``# needs: none`` or no such line: none (what a study uses without declaring it is built on
    first use by the ``ensure_*`` functions, only without the scheduling).
    """
    from sim.build_data import BUILDERS

    known = {b.name for b in BUILDERS}
    m = NEEDS_RE.search(Path(path).read_text(encoding="utf-8"))
    if m is None:
        return set()
    names = set(m.group(1).split()) - {"none"}
    if names - known:
        raise CuebenchError(f"{Path(path).name}: '# needs:' names unknown data {sorted(names - known)}; "
                            f"known: {', '.join(sorted(known))}")
    return names


RUNTIME_RE = re.compile(r"^# runtime: ~?([0-9]+(?:\.[0-9]+)?) s", re.M)


def study_runtime(path) -> float:
    """A study's expected wall time (s) from its ``# runtime: ~N s`` line (0 when absent): the
    scheduler starts long studies first."""
    m = RUNTIME_RE.search(Path(path).read_text(encoding="utf-8"))
    return float(m.group(1)) if m else 0.0


@dataclass
class _Task:
    name: str
    kind: str            # "data" | "study"
    needs: set
    path: Path | None = None
    cost: float = 0.0


def _build_data(name: str, extra_env=None) -> dict:
    """One derivative in a child process (``python -m sim.build_data NAME``); its last line and wall time."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "sim.build_data", name], capture_output=True, text=True,
                          cwd=ROOT, env={**os.environ, **(extra_env or {})})
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("data:")]
    return {"name": name, "status": "built" if proc.returncode == 0 else "failed",
            "message": lines[-1] if lines else proc.stderr.strip()[-300:], "wall_s": round(time.perf_counter() - t0, 2)}


def _run_tasks(selected, out, timeout, say, quiet, workers, extra_env, previous_s=None):
    """Build the missing data and run the studies, ``workers`` at a time, each study once its data exist.

    Data builds go first (they unblock studies), one at a time; among ready studies the longest
    expected (``previous_s``: last run's wall times, else the notebook's ``# runtime:``) starts first.

    Returns (study results in ``selected`` order, data build records).
    """
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    from sim.build_data import BUILDERS
    from tqdm.auto import tqdm

    previous_s = previous_s or {}
    tasks = [_Task(p.stem, "study", study_needs(p), p, previous_s.get(p.stem) or study_runtime(p))
             for p in selected]
    wanted = set().union(*(t.needs for t in tasks)) if tasks else set()
    ready_data = {b.name for b in BUILDERS if (ROOT / b.target).exists()}
    data_tasks = [_Task(b.name, "data", set()) for b in BUILDERS if b.name in wanted - ready_data]
    pending = data_tasks + sorted(tasks, key=lambda t: -t.cost)   # stable: ties keep the numeric order
    done = set(ready_data)
    n = len(tasks)
    index = {t.name: k for k, t in enumerate(tasks, 1)}
    results, data_log = {}, []

    def run(t: _Task):
        if t.kind == "data":
            say(f"data: {t.name}: building")
            return _build_data(t.name, extra_env)
        k = index[t.name]
        say(f"[{k}/{n}] {t.name}: running")
        bar = tqdm(total=None, desc=f"  {t.name}", unit="cell", leave=False, file=sys.stderr,
                   disable=True if (quiet or workers > 1) else None)

        def progress(d, total, bar=bar):
            bar.total = total
            bar.update(d - bar.n)

        try:
            return run_study(t.path, out, timeout=timeout, progress=progress, extra_env=extra_env)
        finally:
            bar.close()

    with ThreadPoolExecutor(max_workers=workers) as pool:
        running = {}
        while pending or running:
            while len(running) < workers:
                # one data build at a time (a NUTS build uses both cores); studies fill the other worker
                building = any(t.kind == "data" for t in running.values())
                nxt = next((t for t in pending if t.needs <= done and not (building and t.kind == "data")), None)
                if nxt is None:
                    break
                pending.remove(nxt)
                running[pool.submit(run, nxt)] = nxt
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                t = running.pop(fut)
                done.add(t.name)   # a failed build still unblocks: its studies fail with their own message
                r = fut.result()
                if t.kind == "data":
                    data_log.append(r)
                    say(r["message"] if r["status"] == "built" else f"data: {t.name}: FAILED ({r['message']})")
                    continue
                results[t.name] = r
                k = index[t.name]
                if r.status == "ok":
                    say(f"[{k}/{n}] {t.name}: ok in {r.wall_s:.1f} s, {len(r.headlines)} headline numbers")
                else:
                    say(f"[{k}/{n}] {t.name}: FAILED ({r.error}); details in {out / r.log}")
    return [results[t.name] for t in tasks], data_log


def build_report(out, notebooks_dir=None, only=None, timeout=900, quiet=False, workers: int = 2) -> list[StudyResult]:
    """Build the missing derived data, run the selected studies and (re)write the index; return this run's results.

    ``workers`` tasks (data builds, studies) run at once; a study starts when the data it declares
    (``# needs:``) exist. Studies not selected by ``only`` keep the page and numbers of their last
    run (listed from ``out/run.json``) so the index always covers every notebook.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CuebenchError(f"workers: expected a positive integer, got {workers!r}")
    out = Path(out)
    notebooks_dir = Path(notebooks_dir) if notebooks_dir is not None else ROOT / "notebooks"
    everything = discover(notebooks_dir)
    selected = discover(notebooks_dir, only) if only else everything
    previous = {}
    run_json = out / "run.json"
    if run_json.exists():
        with contextlib.suppress(ValueError, OSError):
            previous = {r["study"]: r for r in json.loads(run_json.read_text()).get("studies", [])}

    lock = threading.Lock()

    def say(msg):  # one write per line: two workers report at once
        if not quiet:
            with lock:
                sys.stderr.write(msg + "\n")
                sys.stderr.flush()

    t_all = time.perf_counter()
    # Sessions evaluated by several studies are computed once per run (sim.evaluate.evaluate);
    # a fresh directory each run, so a second run recomputes everything. GMM fits likewise.
    with tempfile.TemporaryDirectory(prefix="cuebench-run-") as cache:
        this_run, data_log = _run_tasks(
            selected, out, timeout, say, quiet, workers, extra_env={RUN_CACHE_ENV: cache},
            previous_s={k: r.get("wall_s") for k, r in previous.items() if r.get("status") == "ok"})
    ran = {r.study: asdict(r) for r in this_run}
    rows = []
    for path in everything:
        r = ran.get(path.stem) or previous.get(path.stem) or asdict(StudyResult(study=path.stem))
        if path.stem not in ran and r["status"] != "not run":
            # Numbers of a study not re-run this time come from its JSON as it stands.
            rec = studies.load_results(path=out / "studies" / f"{path.stem}.json")
            r["headlines"], r["seeds"] = rec["headlines"], rec["seeds"]
        r["page_exists"] = bool(r.get("page")) and (out / r["page"]).is_file()
        rows.append(r)
    meta = {
        "generated": utc_now(),
        "git_commit": git_commit(),
        "machine": machine_info(),
        "packages": package_versions(),
        "total_wall_s": round(time.perf_counter() - t_all, 2),
        "workers": workers,
        "data_builds": data_log,
        "command": "python -m sim.report " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("report.py")
                   else "sim.report.build_report",
        "benchmarks": "benchmarks.md" if (out / "benchmarks.md").is_file() else "",
    }
    write_json({"meta": meta, "studies": rows}, run_json)
    with atomic_path(out / "index.html") as tmp:
        tmp.write_text(render_index(rows, meta), encoding="utf-8")
    with atomic_path(out / "summary.md") as tmp:
        tmp.write_text(render_summary_md(rows, meta), encoding="utf-8")
    say(f"report: wrote {out / 'index.html'} ({len(rows)} studies, {meta['total_wall_s']:.1f} s)")
    if meta["total_wall_s"] > BUDGET_S:
        say(f"report: warning: took {meta['total_wall_s']:.0f} s, over the {BUDGET_S:.0f} s budget")
    return this_run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.report", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports", help="report directory (default: reports)")
    parser.add_argument("--notebooks", default=str(ROOT / "notebooks"),
                        help="directory of NN_name.py study scripts (default: <repo>/notebooks)")
    parser.add_argument("--only", nargs="+", metavar="NN", help="run only these studies (numbers or names)")
    parser.add_argument("--timeout", type=float, default=900, help="per-cell timeout in seconds (default 900)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--workers", type=int, default=2,
                        help="data builds and studies run at once (default 2: the two cores)")
    args = parser.parse_args(argv)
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
