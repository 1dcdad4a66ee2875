"""The report's pages: study pages (nbconvert lab template, self-contained), TeX, the index and the summary.

TeX in markdown (``$...$``, ``$$...$$``) is drawn by matplotlib's mathtext as
embedded SVG, so pages need no MathJax and no network. The index is the front
page: per study its question, computed verdict, key figure and key numbers,
then the headline table and the run metadata. The whole report is described in
:mod:`cuebench.sim.workbench.report.scheduling`.
"""
from __future__ import annotations

import html
import re
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path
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
.cb-stderr { background: #fff6e0; color: #5c4300; padding: 6px 16px; font-family: sans-serif; }
</style>
{%- endblock extra_css -%}
{%- block body_header -%}
{{ super() }}
<div class="cb-header"><a href="../index.html">&larr; all studies</a> &middot;
{{ resources.cuebench.study | e }} &middot; {{ resources.cuebench.status | e }}
&middot; {{ resources.cuebench.wall_s }} s
{%- if resources.cuebench.notebook %} &middot; <a id="cb-notebook" href="{{ resources.cuebench.notebook | e }}" download>executed notebook (.ipynb)</a>{% endif %}
{%- if resources.cuebench.results %} &middot; <a id="cb-results" href="{{ resources.cuebench.results | e }}">headline numbers (JSON)</a>{% endif %}
{%- if resources.cuebench.log %} &middot; <a id="cb-log" href="../{{ resources.cuebench.log | e }}">kernel log</a>{% endif %}</div>
{%- if resources.cuebench.error %}
<div class="cb-failed" id="cb-error"><strong>This study failed</strong>
{%- if resources.cuebench.error_cell is not none %} at code cell {{ resources.cuebench.error_cell }}{% endif -%}:
<pre>{{ resources.cuebench.error | e }}</pre>
Full traceback: <a href="../{{ resources.cuebench.log | e }}"><code>{{ resources.cuebench.log | e }}</code></a></div>
{%- endif %}
{%- for c in resources.cuebench.stderr %}
<div class="cb-stderr cb-stderr-{{ 'expected' if c.expected else 'unexpected' }}">Code cell {{ c.cell }} writes to stderr:
{% if c.expected %}expected, because {{ c.expected | e }}.{% else %}<strong>not declared expected</strong> (this fails the study).{% endif %}</div>
{%- endfor %}
{%- endblock body_header -%}
"""


_CODE_RE = re.compile(r"(```.*?```|~~~.*?~~~|`[^`\n]*`)", re.S)
_DISPLAY_RE = re.compile(r"\$\$(.+?)\$\$", re.S)
# Inline math may wrap onto the next line of its paragraph (a soft line break), not past a blank line.
_INLINE_RE = re.compile(r"(?<![\\$\w])\$(?=\S)((?:[^$\n]|\n(?![ \t]*\n))+?)(?<=\S)\$(?![$\w])")

# LaTeX that matplotlib's mathtext does not parse, rewritten to what it does (same drawing).
_TEX_REWRITES = (
    (re.compile(r"\\(le|ge|ne)(?![A-Za-z])"), r"\\\1q"),                  # \le -> \leq
    (re.compile(r"\\[td]frac(?![A-Za-z])"), r"\\frac"),                   # \tfrac, \dfrac -> \frac
    (re.compile(r"\\boldsymbol(?![A-Za-z])"), r"\\mathbf"),
    (re.compile(r"\\(?:text|textrm|operatorname)(?![A-Za-z])"), r"\\mathrm"),
    # \mathcal N -> \mathcal{N}: font commands with an unbraced one-letter argument
    (re.compile(r"\\(mathcal|mathbf|mathrm|mathit|mathbb|mathsf|mathtt|mathfrak)\s*([A-Za-z0-9])"),
     r"\\\1{\2}"),
    # \frac12, \frac1n, \frac{a}2: one-character arguments braced
    (re.compile(r"\\frac\s*([A-Za-z0-9])\s*([A-Za-z0-9])"), r"\\frac{\1}{\2}"),
    (re.compile(r"\\frac\s*(\{[^{}]*\})\s*([A-Za-z0-9])"), r"\\frac\1{\2}"),
    (re.compile(r"\\frac\s*([A-Za-z0-9])\s*(\{)"), r"\\frac{\1}\2"),
)


def mathtext_tex(tex: str) -> str:
    """``tex`` with the LaTeX spellings mathtext lacks replaced by ones it has (``\\le`` by ``\\leq`` ...)."""
    for pattern, repl in _TEX_REWRITES:
        tex = pattern.sub(repl, tex)
    return tex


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

    s = f"${' '.join(mathtext_tex(tex).split())}$"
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


def math_fallback(tex: str, display: bool = False) -> str:
    """A formula mathtext cannot draw: its TeX source as code, marked, without the dollars."""
    tag = "div" if display else "span"
    return (f'<{tag} class="cb-tex-unrendered" title="mathtext cannot draw this formula">'
            f'<code>{html.escape(" ".join(tex.split()))}</code></{tag}>')


def render_math(source: str, cache: dict | None = None) -> str:
    """Replace ``$$...$$`` and ``$...$`` outside code in markdown by :func:`math_image` images.

    A formula mathtext cannot parse becomes :func:`math_fallback` (its source as
    code, class ``cb-tex-unrendered``), so no ``$...$`` is left in the text.
    """
    cache = {} if cache is None else cache

    def sub(display):
        def repl(m):
            key = (m.group(1), display)
            if key not in cache:
                cache[key] = math_image(m.group(1), display) or math_fallback(m.group(1), display)
            return cache[key]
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
.study { display: flex; gap: 1.2em; border: 1px solid #ddd; border-radius: 6px; padding: 0.8em 1em;
         margin: 0 0 1em; } .study .text { flex: 1; min-width: 0; }
.study h3 { margin: 0 0 0.3em; font-size: 1.1em; } .question { color: #444; margin: 0.2em 0; }
.verdict { font-size: 1.05em; margin: 0.4em 0; } .noverdict { color: #888; font-style: italic; }
.study ul.keynums { margin: 0.3em 0 0; padding-left: 1.2em; } .keynums .num { font-variant-numeric: tabular-nums; }
.thumb img { width: 280px; max-height: 220px; object-fit: contain; border: 1px solid #eee; background: #fff; }
"""


def _status_html(status: str) -> str:
    cls = {"ok": "ok", "failed": "failed"}.get(status, "notrun")
    return f'<span class="{cls}">{html.escape(status)}</span>'


def _key_number(r: dict, key: str) -> str:
    """One ``<li>`` of a study's key numbers: description, value with interval."""
    e = html.escape
    entry = r.get("headlines", {}).get(key)
    if entry is None:
        return f'<li><code>{e(key)}</code>: <span class="failed">not recorded</span></li>'
    try:
        text = studies.format_value(entry)
    except CuebenchError as exc:
        text = f"(unformattable: {exc})"
    what = entry.get("description") or key
    return f'<li>{e(what)}: <strong class="num">{e(text)}</strong></li>'


def render_verdicts(results: list[dict]) -> str:
    """Per study: title, question, verdict sentence, key figure (thumbnail), key numbers."""
    e = html.escape
    cards = []
    for r in results:
        page = r.get("page") if r.get("page_exists") else None
        title = e(f'{r["study"]}: {r.get("title") or ""}'.rstrip(": "))
        head = f'<a href="{e(page)}">{title}</a>' if page else title
        v = r.get("verdict")
        stale = " (failed run)" if r["status"] == "failed" else ""
        if v:
            body = (f'<p class="question"><strong>Question.</strong> {e(v["question"])}</p>'
                    f'<p class="verdict"><strong>Verdict{stale}.</strong> {e(v["sentence"])}</p>'
                    '<ul class="keynums">' + "".join(_key_number(r, k) for k in v.get("key_numbers", []))
                    + "</ul>")
        else:
            why = {"failed": f'this run failed: {r.get("error", "")}', "not run": "the study has not run"}.get(
                r["status"], "the study did not call studies.verdict")
            body = f'<p class="noverdict">No verdict recorded ({e(why)}).</p>'
        thumb = ""
        if v and v.get("key_figure"):
            src = e(f'studies/{v["key_figure"]}')
            img = f'<img src="{src}" alt="key figure of {e(r["study"])}" loading="eager">'
            thumb = f'<div class="thumb"><a href="{e(page)}">{img}</a></div>' if page else f'<div class="thumb">{img}</div>'
        cards.append(f'<div class="study" id="study-{e(r["study"])}"><div class="text"><h3>{head} '
                     f'{_status_html(r["status"])}</h3>{body}</div>{thumb}</div>')
    return "\n".join(cards) if cards else '<p class="notrun">No study notebooks found.</p>'


def render_index(results: list[dict], meta: dict) -> str:
    """The ``index.html`` text: each study's verdict, the study table, headline table, run metadata."""
    e = html.escape
    failed = [r for r in results if r["status"] == "failed"]
    rows = []
    for r in results:
        link = (f'<a href="{e(r["page"])}">{e(r["study"])}</a>' if r.get("page_exists")
                else e(r["study"]))
        wall = f'{r["wall_s"]:.1f} s' if r.get("wall_s") is not None else "&ndash;"
        err = f'<br><span class="small">{e(r["error"])}</span>' if r.get("error") else ""
        files = " &middot; ".join(f'<a href="{e(r[k])}">{label}</a>' for k, label in
                                  (("notebook", ".ipynb"), ("results", "JSON"), ("log", "log"))
                                  if r.get(f"{k}_exists"))
        rows.append(f'<tr><td>{link}</td><td>{e(r.get("title", ""))}{err}</td>'
                    f'<td>{_status_html(r["status"])}</td><td class="num">{wall}</td>'
                    f'<td class="small">{e(r.get("started", ""))}</td><td class="small">{files}</td></tr>')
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
<h2 id="verdicts">What each study found</h2>
{render_verdicts(results)}
<h2 id="studies">Studies</h2>
{table(["study", "title", "status", "wall time", "started", "files"], rows, "No study notebooks found.")}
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
    verdicts = [f"- **{r['study']}**{' (failed run)' if r['status'] == 'failed' else ''}: "
                f"{cell(r['verdict']['sentence'])}" for r in results if r.get("verdict")]
    if verdicts:
        lines[2:2] = ["Verdicts:", "", *verdicts, ""]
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
