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
3. reads the headline numbers and seeds the notebook recorded through
   :mod:`cuebench.sim.workbench.studies` (``<out>/studies/NN_name.json``).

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

import html
import re
from pathlib import Path

from cuebench.models.errors import CuebenchError
from cuebench.models.io import atomic_path
from cuebench.sim.workbench import studies

BUDGET_S = 900.0  # s: make report's budget on the 2-core machine

WIDGET_MIME = "application/vnd.jupyter.widget-view+json"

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

