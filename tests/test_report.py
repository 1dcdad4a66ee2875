"""The report machinery (cuebench.sim.workbench.report, cuebench.sim.workbench.studies) on tiny notebooks made in tmp_path."""
from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from cuebench.models.common import compat
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench import report, studies
from cuebench.sim.workbench.report import scheduling
from PIL import Image

GOOD = r'''# %% [markdown]
# # Alpha study
# The mean $\bar{x} = \frac{1}{n}\sum_i x_i$ of 100 standard normal draws (`$not math$`).

# %%
import sys
import matplotlib.pyplot as plt
from cuebench.sim.workbench import studies

studies.start("01_alpha")
g = studies.rng(3, name="main")
x = g.normal(size=100)
studies.headline("mean", x.mean(), fmt=".6f", description="sample mean", ci=(x.min(), x.max()))
studies.headline("kernel_python", sys.executable, description="kernel interpreter")
import os
studies.headline("eval_cache_dir", int(os.path.isdir(os.environ.get("CUEBENCH_RUN_CACHE", "/nonexistent"))), fmt="d")
studies.headline("kernel_blas_flags", int("blas__ldflags" in os.environ.get("PYTENSOR_FLAGS", "")), fmt="d")
print("a declared note", file=sys.stderr)  # stderr: expected (the test writes a note on purpose)

# %%
fig, ax = plt.subplots(figsize=(4, 3))
ax.plot(sorted(x))
studies.savefig(fig, "sorted")
plt.show()

# %%
studies.verdict(question="What is the mean of 100 standard normal draws?",
                sentence=f"The sample mean is {x.mean():.3f}, within [{x.min():.2f}, {x.max():.2f}].",
                key_figure="sorted", key_numbers=["mean", "kernel_blas_flags"])
'''

NOISY = '''\
# %% [markdown]
# # Noisy study

# %%
import warnings
from cuebench.sim.workbench import studies
studies.headline("fine", 1, fmt="d")
warnings.warn("something the page would show in red")
'''

BROKEN = '''\
# %% [markdown]
# # Broken study

# %%
from cuebench.sim.workbench import studies
studies.headline("before_error", 1, fmt="d")

# %%
1 / 0

# %%
studies.headline("after_error", 2, fmt="d")
'''


def run_cli(*args, cwd):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "cuebench.sim.workbench.report", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A two-study report (one good, one failing), run once, then 01 again with --only."""
    root = tmp_path_factory.mktemp("tiny")
    nbdir = root / "notebooks"
    nbdir.mkdir()
    (nbdir / "01_alpha.py").write_text(GOOD)
    (nbdir / "02_broken.py").write_text(BROKEN)
    (nbdir / "03_noisy.py").write_text(NOISY)
    (nbdir / "README.md").write_text("not a study")
    out = root / "reports"
    first = run_cli("--out", str(out), "--notebooks", str(nbdir), cwd=root)
    json1 = json.loads((out / "studies" / "01_alpha.json").read_text())
    png1 = (out / "studies" / "01_alpha" / "sorted.png").read_bytes()
    page1 = (out / "studies" / "01_alpha.html").read_text()
    second = run_cli("--out", str(out), "--notebooks", str(nbdir), "--only", "1", cwd=root)
    return {"root": root, "out": out, "first": first, "second": second, "json1": json1, "png1": png1,
            "page1": page1}


def test_cli_exit_status_and_console(tiny):
    first, second = tiny["first"], tiny["second"]
    assert first.returncode == 1, first.stderr
    assert "Traceback" not in first.stderr
    last = first.stderr.strip().splitlines()[-1]
    assert last.startswith("report: 2 of 3 studies failed: 02_broken (ZeroDivisionError: division by zero)")
    assert "03_noisy (code cell 1 wrote to stderr" in last and "something the page would show" in last
    # progress: one line per study
    assert "[1/3] 01_alpha: ok" in first.stderr and "[2/3] 02_broken: FAILED" in first.stderr
    assert [f"[1/3] 01_alpha: cell {k}/3 done" for k in (1, 2, 3)] == \
        [ln for ln in first.stderr.splitlines() if ln.startswith("[1/3] 01_alpha: cell")]   # and per cell
    assert second.returncode == 0, second.stderr
    assert "[1/1] 01_alpha: ok" in second.stderr and "02_broken: running" not in second.stderr


def test_headline_numbers_are_the_notebooks_and_repeat(tiny):
    rec = json.loads((tiny["out"] / "studies" / "01_alpha.json").read_text())
    x = np.random.default_rng(3).normal(size=100)
    assert rec["headlines"]["mean"]["value"] == float(x.mean())
    assert rec["headlines"]["mean"]["ci"] == [float(x.min()), float(x.max())]
    assert rec["seeds"] == {"main": 3}
    # the kernel ran this virtualenv's interpreter
    assert os.path.samefile(rec["headlines"]["kernel_python"]["value"], sys.executable)
    # second run: same numbers, same figure bytes
    assert rec == tiny["json1"]
    assert (tiny["out"] / "studies" / "01_alpha" / "sorted.png").read_bytes() == tiny["png1"]
    # and the same page, but for the wall time in its header
    page2 = (tiny["out"] / "studies" / "01_alpha.html").read_text()
    wall = re.compile(r"\u00b7 [0-9.]+ s(?= \u00b7 <a)")
    assert len(wall.findall(page2)) == 1
    assert wall.sub("", page2) == wall.sub("", tiny["page1"])


def _img_sources(page: str):
    return re.findall(r'<img[^>]*\ssrc="([^"]+)"', page)


def test_study_page_is_self_contained_with_embedded_figure(tiny):
    page = (tiny["out"] / "studies" / "01_alpha.html").read_text()
    srcs = _img_sources(page)
    png = [s for s in srcs if s.startswith("data:image/png;base64,")]
    svg = [s for s in srcs if s.startswith("data:image/svg+xml;base64,")]
    assert len(png) == 1 and len(svg) == 1 and len(srcs) == 2  # the figure and the formula
    assert "<code>$not math$</code>" in page
    img = Image.open(io.BytesIO(base64.b64decode(png[0].split(",", 1)[1])))
    w, h = img.size  # 4 x 3 in at 100 dpi, cropped tight by the inline backend
    assert 200 < w <= 400 and 150 < h <= 300
    assert np.asarray(img.convert("L")).std() > 1  # not a blank image
    # nothing fetched from elsewhere: no script, stylesheet, font or image from a URL
    assert not re.search(r'<script[^>]*\ssrc=', page)
    assert not re.search(r'<link[^>]*\shref="https?:', page)
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert not re.search(r'@import|url\(\s*["\']?https?:', page)
    assert "Alpha study" in page and "../index.html" in page


def test_failed_study_page_and_log(tiny):
    out = tiny["out"]
    page = (out / "studies" / "02_broken.html").read_text()
    assert 'id="cb-error"' in page and "ZeroDivisionError" in page and "code cell 2" in page
    log = (out / "logs" / "02_broken.log").read_text()
    assert "Traceback" in log and "1 / 0" in log and "\x1b[" not in log
    rec = json.loads((out / "studies" / "02_broken.json").read_text())
    assert set(rec["headlines"]) == {"before_error"}  # execution stopped at the error


def test_index_links_summary_and_metadata(tiny):
    out = tiny["out"]
    index = (out / "index.html").read_text()
    links = re.findall(r'<a href="([^"]+)"', index)
    assert "studies/01_alpha.html" in links and "studies/02_broken.html" in links
    assert all((out / link).is_file() for link in links)
    rec = json.loads((out / "studies" / "01_alpha.json").read_text())
    expected = studies.format_value(rec["headlines"]["mean"])
    summary = index.split('id="summary"')[1].split('id="metadata"')[0]
    assert f'<code>mean</code></td><td class="num">{expected}</td><td>sample mean' in summary
    assert "before_error" in summary and "(failed run)" in summary  # 02 kept from the first run
    assert '2 of 3 studies failed: 02_broken, 03_noisy' in index
    meta = json.loads((out / "run.json").read_text())["meta"]
    assert meta["packages"]["numpy"] == np.__version__ and f"numpy</th><td>{np.__version__}" in index
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?|unknown", meta["git_commit"])
    assert meta["machine"]["cores"] == os.cpu_count()
    rows = {r["study"]: r for r in json.loads((out / "run.json").read_text())["studies"]}
    assert rows["01_alpha"]["status"] == "ok" and rows["02_broken"]["status"] == "failed"
    assert rows["03_noisy"]["status"] == "failed" and rows["03_noisy"]["error_cell"] == 1
    assert rows["01_alpha"]["wall_s"] > 0 and rows["01_alpha"]["seeds"] == {"main": 3}
    cells = rows["01_alpha"]["cell_s"]          # per-cell wall times of the three code cells
    assert len(cells) == 3 and all(c >= 0 for c in cells) and sum(cells) <= rows["01_alpha"]["wall_s"] + 0.05
    assert meta["workers"] == 2 and meta["data_builds"] == []   # nothing declared: nothing built
    rec_env = json.loads((out / "studies" / "01_alpha.json").read_text())["headlines"]
    assert rec_env["eval_cache_dir"]["value"] == 1   # the run's evaluate() cache reached the kernel
    assert "<td><code>main</code></td><td class=\"num\">3</td>" in index  # seeds table
    md = (out / "summary.md").read_text()
    assert f"| 01_alpha | ok | {rows['01_alpha']['wall_s']:.1f} s | `mean` | {expected} | sample mean |" in md
    assert "| 02_broken | failed |" in md and "`before_error` | 1 |" in md
    assert f"- **01_alpha**: {rec['verdict']['sentence']}" in md


def test_study_needs(tmp_path):
    p = tmp_path / "05_x.py"
    p.write_text("# %%\n# needs: speech_detector shape_prior  (comment)\nx = 1\n")
    assert report.study_needs(p) == {"speech_detector", "shape_prior"}
    p.write_text("# %%\n# needs: none\n")
    assert report.study_needs(p) == set()
    p.write_text("# %%\nx = 1\n")
    assert report.study_needs(p) == set()
    p.write_text("# %%\n# needs: speech_detector pizza\n")
    with pytest.raises(CuebenchError, match="pizza"):
        report.study_needs(p)
    # the shipped studies declare what they read
    nb = studies.ROOT / "notebooks"
    assert report.study_needs(nb / "05_bayes.py") == {"speech_detector", "shape_prior", "cue_prior", "experiment_naive"}
    assert report.study_needs(nb / "06_reproduction.py") == {"experiment_naive", "experiment_expert",
                                                            "arm_comparison_panda", "experiment_voice"}
    assert report.study_needs(nb / "01_encoding.py") == set()
    with pytest.raises(CuebenchError, match="workers"):
        report.build_report(tmp_path / "r", nb, workers=0)


def test_bad_only_is_one_line_exit_2(tmp_path):
    (tmp_path / "nb").mkdir()
    (tmp_path / "nb" / "01_a.py").write_text("# %%\nx = 1\n")
    res = run_cli("--out", str(tmp_path / "r"), "--notebooks", str(tmp_path / "nb"), "--only", "07",
                  cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"report: error: no study notebook matches 07 in {tmp_path / 'nb'}"]
    res = run_cli("--out", str(tmp_path / "r"), "--notebooks", str(tmp_path / "missing"), cwd=tmp_path)
    assert res.returncode == 2 and "does not exist" in res.stderr and "Traceback" not in res.stderr


def test_discover_order_and_filter(tmp_path):
    for name in ["10_z.py", "02_b.py", "01_a.py", "1_bad.py", "03_c.txt", "00_smoke.py"]:
        (tmp_path / name).write_text("")
    assert [p.name for p in report.discover(tmp_path)] == ["00_smoke.py", "01_a.py", "02_b.py", "10_z.py"]
    assert [p.name for p in report.discover(tmp_path, ["2", "10_z"])] == ["02_b.py", "10_z.py"]
    with pytest.raises(CuebenchError, match="--only expects"):
        report.discover(tmp_path, ["../x"])


# ----------------------------------------------------------------- cuebench.sim.workbench.studies without a kernel

@pytest.fixture
def report_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CUEBENCH_REPORT_DIR", str(tmp_path))
    monkeypatch.delenv("CUEBENCH_STUDY", raising=False)
    return tmp_path


def test_headline_merge_and_replace(report_dir):
    studies.headline("a", np.float64(0.25), fmt=".1%", study="05_x")
    studies.headline("b", np.int64(7), fmt="d", unit="demos", study="05_x")
    studies.headline("a", 0.5, fmt=".1%", study="05_x")
    studies.seed(11, "sampler", study="05_x")
    rec = json.loads((report_dir / "studies" / "05_x.json").read_text())
    assert rec["headlines"]["a"]["value"] == 0.5 and rec["headlines"]["b"]["value"] == 7
    assert isinstance(rec["headlines"]["b"]["value"], int) and rec["seeds"] == {"sampler": 11}
    assert studies.format_value(rec["headlines"]["a"]) == "50.0%"
    assert studies.format_value(rec["headlines"]["b"]) == "7 demos"
    assert not list((report_dir / "studies").glob(".*"))  # no temporary files left


def test_start_names_the_study(report_dir, monkeypatch):
    monkeypatch.setattr(studies, "_current", None)
    studies.start("04_priors")
    studies.headline("k", 3, fmt="d")
    assert studies.load_results("04_priors")["headlines"]["k"]["value"] == 3
    monkeypatch.setenv("CUEBENCH_STUDY", "05_bayes")
    with pytest.raises(CuebenchError, match="calls itself '04_priors' but is the file 05_bayes.py"):
        studies.start("04_priors")
    with pytest.raises(CuebenchError, match="not of the form"):
        studies.start("priors")


def test_study_from_environment(report_dir, monkeypatch):
    monkeypatch.setattr(studies, "_current", None)
    monkeypatch.setenv("CUEBENCH_STUDY", "03_speech")
    g = studies.rng(5, name="noise")
    assert g.integers(1000) == np.random.default_rng(5).integers(1000)
    assert studies.load_results()["seeds"] == {"noise": 5}


def test_format_value_ci():
    entry = {"value": 0.8, "fmt": ".2f", "ci": [0.7, 0.9], "unit": ""}
    assert studies.format_value(entry) == "0.80 [0.70, 0.90]"


@pytest.mark.parametrize("kwargs, match", [
    (dict(key="x", value=math.nan), "not a finite number"),
    (dict(key="x", value=np.inf), "not a finite number"),
    (dict(key="x", value=[1, 2]), "must be a number"),
    (dict(key="", value=1), "non-empty string"),
    (dict(key="x", value=1.5, fmt="d"), "cannot format"),
    (dict(key="x", value=1, ci=(0, math.nan)), "interval bound"),
])
def test_headline_bad_input(report_dir, kwargs, match):
    with pytest.raises(CuebenchError, match=match):
        studies.headline(study="01_a", **kwargs)
    assert not (report_dir / "studies" / "01_a.json").exists()


def test_bad_study_seed_and_figure_names(report_dir, monkeypatch):
    monkeypatch.setattr(studies, "_current", None)
    with pytest.raises(CuebenchError, match="study name missing"):
        studies.headline("x", 1)
    with pytest.raises(CuebenchError, match="not of the form NN_name"):
        studies.headline("x", 1, study="encoding")
    with pytest.raises(CuebenchError, match="non-negative integer"):
        studies.seed(-1, study="01_a")
    with pytest.raises(CuebenchError, match="non-negative integer"):
        studies.seed(1.5, study="01_a")
    with pytest.raises(CuebenchError, match="plain file name"):
        studies.savefig(None, "../x", study="01_a")
    with pytest.raises(CuebenchError, match="unsupported image type"):
        studies.embed_image(report_dir / "x.bmp")
    with pytest.raises(CuebenchError, match="no such image"):
        studies.embed_image(report_dir / "x.gif")


def test_embed_image_gif_is_data_uri(tmp_path):
    frames = [Image.new("RGB", (8, 8), c) for c in ("red", "blue")]
    path = tmp_path / "anim.gif"
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=100, loop=0)
    html = studies.embed_image(path, alt="anim").data
    src = re.search(r'src="data:image/gif;base64,([^"]+)"', html).group(1)
    assert base64.b64decode(src) == path.read_bytes()


def test_render_index_escapes(tmp_path):
    rows = [{"study": "01_<x>", "title": "<b>t</b>", "status": "ok", "wall_s": 1.0, "page": "p.html",
             "page_exists": True, "headlines": {"k": {"value": "<i>", "fmt": "", "description": "&"}},
             "seeds": {}}]
    meta = {"generated": "now", "git_commit": "abc", "machine": report.machine_info(),
            "packages": {"numpy": "1"}, "total_wall_s": 1.0, "command": "c", "benchmarks": ""}
    text = report.render_index(rows, meta)
    assert "<b>t</b>" not in text and "&lt;b&gt;t&lt;/b&gt;" in text and "&lt;i&gt;" in text
    assert "No verdict recorded (the study did not call studies.verdict)." in text
    rows[0]["verdict"] = {"question": "<q>", "sentence": "<s>", "key_figure": 'x"y.png', "key_numbers": ["k"]}
    text = report.render_index(rows, meta)
    assert "&lt;q&gt;" in text and "&lt;s&gt;" in text and 'src="studies/x&quot;y.png"' in text
    assert "<q>" not in text and "<s>" not in text


def test_notebook_title():
    import jupytext
    nb = jupytext.reads(textwrap.dedent(GOOD), fmt="py:percent")
    assert report.notebook_title(nb) == "Alpha study"


# ----------------------------------------------------------------- cuebench.sim.workbench.bench

BENCH_OK = '''
def run():
    return [dict(name="fast | thing", ours_s=1e-4, peer="numpy", peer_s=2e-3, ratio=20.0,
                 goal=">= 10x", note="same to 1e-12"),
            dict(name="alone", ours_s=2.5, peer=None, peer_s=None, ratio=None, goal="< 5 s", note="")]
'''


def test_bench_page_rows_failures_and_exit(tmp_path, capsys):
    from cuebench.sim.workbench import bench

    d = tmp_path / "bench"
    d.mkdir()
    (d / "bench_a.py").write_text(BENCH_OK)
    (d / "bench_b.py").write_text("def run():\n    raise RuntimeError('boom')\n")
    (d / "bench_c.py").write_text("def run():\n    return [dict(name='x', ours_s=1.0)]\n")
    (d / "helper.py").write_text("raise SystemExit('not a benchmark, must not be imported')\n")
    out = tmp_path / "b.md"
    assert bench.main(["--out", str(out), "--dir", str(d)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"bench: 2 of 3 benchmark modules failed: bench_b.py, bench_c.py (details in {out})"
    page = out.read_text()
    assert "| fast \\| thing | `bench_a.py` | 100 µs | numpy | 2 ms | 20x | >= 10x | same to 1e-12 |" in page
    assert "| alone | `bench_a.py` | 2.5 s | – | – | – | < 5 s | – |" in page
    assert "| **FAILED** | `bench_b.py` |" in page and "RuntimeError: boom" in page
    assert "lacks keys ['peer', 'peer_s', 'ratio', 'goal', 'note']" in page
    assert "## Machine" in page and f"{os.cpu_count()} cores" in page and f"numpy {np.__version__}" in page
    assert bench.main(["--out", str(out), "--dir", str(d), "--only", "a"]) == 0
    assert "FAILED" not in out.read_text()
    assert bench.main(["--out", str(out), "--dir", str(d), "--only", "zz"]) == 2


def test_fmt_time():
    from cuebench.sim.workbench.bench import fmt_ratio, fmt_time
    assert [fmt_ratio(x) for x in (None, 1690.4, 2.714, 0.4512)] == ["–", "1,690x", "2.71x", "0.451x"]
    assert [fmt_time(x) for x in (None, 1.5, 0.00123, 4.5e-6, 3e-10)] == ["–", "1.5 s", "1.23 ms", "4.5 µs", "0.3 ns"]


# ----------------------------------------------------------------- cuebench.sim.workbench.build_data

def test_build_data_registry(tmp_path, monkeypatch):
    """build_all: builds what is missing, leaves current files alone, rebuilds on force, reports failures."""
    from cuebench.sim import paths
    from cuebench.sim.derived import Derived
    from cuebench.sim.workbench import build_data as bd

    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path))
    calls = []

    def make(path):
        calls.append(path.name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")

    def forgetful(path):
        pass

    def broken(path):
        raise ValueError("bad corpus\nsecond line")

    def check(path):
        if path.read_text() != "x":
            raise ValueError("not x")

    builders = (Derived("good", "good.txt", build=make, inputs=dict, check=check),
                Derived("forgetful", "f.txt", build=forgetful, inputs=dict, check=check),
                Derived("broken", "b.txt", build=broken, inputs=dict, check=check))
    lines = []
    res = bd.build_all(builders=builders, say=lines.append)
    assert [o.status for o in res] == ["built", "failed", "failed"]
    assert (tmp_path / "processed" / "good.txt").read_text() == "x"
    summary = [ln for ln in lines if " -> " in ln]       # one line per derivative (besides "building (why)")
    assert len(summary) == 3 and "data: good: building (missing)" in lines
    assert "FAILED (cannot build forgetful" in summary[1] and "FileNotFoundError" in summary[1]
    assert summary[2].endswith("ValueError: bad corpus)")
    assert calls == ["good.txt"]
    again = bd.build_all(["good"], builders=builders, say=lines.append)   # current: not rebuilt
    assert again[0].status == "present" and calls == ["good.txt"]
    bd.build_all(["good"], builders=builders, force=True, say=lines.append)
    assert calls == ["good.txt", "good.txt"]
    with pytest.raises(CuebenchError, match="unknown derivative 'nope'"):
        bd.build_all(["nope"], builders=builders)


def test_build_data_cli_unknown_name(capsys):
    from cuebench.sim.workbench import build_data as bd
    assert bd.main(["nope"]) == 2
    assert capsys.readouterr().err.strip().startswith("data: error: unknown derivative 'nope'")


def test_render_math():
    text = r"Cost $5 and $10; $\alpha_k$ and `$x$` and $$\frac{a}{b}$$ and $\begin{aligned}a\end{aligned}$"
    out = report.render_math(text)
    imgs = re.findall(r'<img class="cb-math" alt="([^"]*)" style="([^"]*)" src="data:image/svg\+xml;base64,([^"]+)">', out)
    assert [(alt, "display:block" in style) for alt, style, _ in imgs] == [("\\alpha_k", False), ("\\frac{a}{b}", True)]
    svg = base64.b64decode(imgs[0][2]).decode()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg and "<dc:date>" not in svg
    assert out.startswith("Cost $5 and $10; <img") and "`$x$`" in out
    # mathtext cannot draw it: its source as code, without the dollars
    assert out.endswith('<span class="cb-tex-unrendered" title="mathtext cannot draw this formula">'
                        r'<code>\begin{aligned}a\end{aligned}</code></span>')
    assert report.render_math(text) == out  # same bytes again


def test_export_strips_widgets_and_remote_scripts(tmp_path):
    import nbformat
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("bar()", outputs=[
        nbformat.v4.new_output("display_data", data={
            "application/vnd.jupyter.widget-view+json": {"model_id": "abc", "version_major": 2,
                                                         "version_minor": 0},
            "text/plain": "progress 100%"})])])
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    info = {"study": "01_w", "title": "", "status": "ok", "wall_s": 1.0, "error": "",
            "error_cell": None, "log": "logs/01_w.log"}
    page = report.export_html(nb, tmp_path / "p.html", info).read_text()
    assert "progress 100%" in page
    assert "<script" not in page and "widget-view+json" not in page and "widget-state" not in page


def test_scheduler_orders_data_and_studies(tmp_path, monkeypatch):
    """A study starts only after the data it declares, a derivative after those it needs (transitively
    added); independent builds run side by side; the task heading the longest chain starts first."""
    import threading
    import time as _time

    from cuebench.sim.workbench import build_data

    nb = tmp_path / "nb"
    nb.mkdir()
    (nb / "01_short.py").write_text("# %%\n# needs: none\n")
    (nb / "02_long.py").write_text("# %%\n# needs: none\n")
    (nb / "03_data.py").write_text("# %%\n# needs: shape_prior cue_prior\n")
    expected_s = {"01_short": 1.0, "02_long": 50.0, "03_data": 99.0}
    from cuebench.sim.derived import Derived

    def never(path):
        raise AssertionError("built in this process")

    fake = (Derived("base", "nonexistent/base.json", build=never, inputs=dict, check=never, expected_s=5),
            Derived("shape_prior", "nonexistent/shape_prior.json", build=never, inputs=dict, check=never,
                    needs=("base",), expected_s=5),
            Derived("cue_prior", "nonexistent/cue_prior.json", build=never, inputs=dict, check=never, expected_s=5),
            Derived("unused", "nonexistent/unused.json", build=never, inputs=dict, check=never))
    monkeypatch.setattr(build_data, "BUILDERS", fake)
    monkeypatch.setattr(scheduling, "BUILDERS", fake)   # the scheduler holds its own binding; real data may exist
    log, lock, active = [], threading.Lock(), {"data": 0, "max_data": 0}

    def fake_build(name, extra_env, stopped):
        assert extra_env["CUEBENCH_CORES"] == "3"
        with lock:
            active["data"] += 1
            active["max_data"] = max(active["max_data"], active["data"])
            log.append(("start", name))
        _time.sleep(0.1)
        with lock:
            active["data"] -= 1
            log.append(("end", name))
        return {"name": name, "status": "built", "message": f"data: {name}: built", "wall_s": 0.1}

    def fake_study(path, out, timeout=900, progress=None, extra_env=None, stopped=None):
        with lock:
            log.append(("start", path.stem))
        assert extra_env and "CUEBENCH_RUN_CACHE" in extra_env
        _time.sleep(0.02)
        return report.StudyResult(study=path.stem, status="ok", wall_s=0.02)

    monkeypatch.setattr(scheduling, "_build_data", fake_build)
    monkeypatch.setattr(scheduling, "run_study", fake_study)
    results, data_log = scheduling._run_tasks(report.discover(nb), tmp_path / "out", 10, lambda m: None, 2,
                                              {"CUEBENCH_RUN_CACHE": str(tmp_path), "CUEBENCH_CORES": "3"},
                                              expected_s)
    assert [r.study for r in results] == ["01_short", "02_long", "03_data"]      # selected order
    assert sorted(d["name"] for d in data_log) == ["base", "cue_prior", "shape_prior"]   # not "unused"
    assert active["max_data"] == 2                                               # base and cue_prior at once
    pos = {e: i for i, e in enumerate(log)}
    assert pos[("start", "shape_prior")] > pos[("end", "base")]
    assert pos[("start", "03_data")] > pos[("end", "shape_prior")]
    assert pos[("start", "03_data")] > pos[("end", "cue_prior")]
    # base heads base -> shape_prior -> 03 (5 + 5 + 99 s), so it and cue_prior (5 + 99) go before 02 (50)
    assert log[:2] == [("start", "base"), ("start", "cue_prior")]
    assert pos[("start", "02_long")] < pos[("start", "01_short")]                 # longest ready first


def test_critical_path_levels():
    t = [scheduling._Task("a", "data", set(), cost=1.0), scheduling._Task("b", "data", {"a"}, cost=2.0),
         scheduling._Task("c", "study", {"b"}, cost=10.0), scheduling._Task("d", "study", {"a"}, cost=3.0),
         scheduling._Task("e", "study", set(), cost=4.0)]
    assert scheduling._critical_path(t) == {"a": 13.0, "b": 12.0, "c": 10.0, "d": 3.0, "e": 4.0}


def test_cores_per_task(monkeypatch):
    from cuebench.models.common.compute import sampler_cores
    from cuebench.sim import cores

    monkeypatch.setenv(cores.CORES_ENV, "2")
    assert [scheduling.cores_per_task(w) for w in (1, 2, 3)] == [2, 1, 1]
    assert sampler_cores(4, 2) == 2 and sampler_cores(1, 2) == 1 and sampler_cores(4, 3) == 3
    assert sampler_cores(8) == min(8, os.cpu_count() or 1)      # the models read no environment
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(cores.CORES_ENV, bad)
        with pytest.raises(CuebenchError, match="CUEBENCH_CORES"):
            cores.available_cores()
    monkeypatch.delenv(cores.CORES_ENV)
    assert cores.available_cores() == max(1, os.cpu_count() or 1)


def test_registered_derivatives_need_registered_ones_without_cycles():
    from cuebench.sim.workbench.build_data import BUILDERS

    by_name = {b.name: b for b in BUILDERS}
    seen, order = set(), []

    def visit(name, path=()):
        assert name not in path, f"cycle {path + (name,)}"
        assert name in by_name, f"{path[-1]} needs unregistered {name}"
        if name not in seen:
            for m in by_name[name].needs:
                visit(m, path + (name,))
            seen.add(name)
            order.append(name)

    for b in BUILDERS:
        visit(b.name)
    assert set(order) == set(by_name)


# ----------------------------------------------------------------- issue 16: front page, stderr, files beside the pages

def test_front_page_verdicts(tiny):
    out = tiny["out"]
    index = (out / "index.html").read_text()
    front = index.split('id="verdicts"')[1].split('id="studies"')[0]
    rec = json.loads((out / "studies" / "01_alpha.json").read_text())
    x = np.random.default_rng(3).normal(size=100)
    v = rec["verdict"]
    assert v["sentence"] == f"The sample mean is {x.mean():.3f}, within [{x.min():.2f}, {x.max():.2f}]."
    assert v["key_figure"] == "01_alpha/sorted.png" and v["key_numbers"] == ["mean", "kernel_blas_flags"]
    alpha = front.split('id="study-01_alpha"')[1].split('id="study-02_broken"')[0]
    assert "What is the mean of 100 standard normal draws?" in alpha and v["sentence"] in alpha
    assert f'<strong class="num">{studies.format_value(rec["headlines"]["mean"])}</strong>' in alpha
    assert '<a href="studies/01_alpha.html"><img src="studies/01_alpha/sorted.png"' in alpha
    assert rec["headlines"]["kernel_blas_flags"]["value"] == 1   # the kernels got PyTensor's BLAS flags
    broken = front.split('id="study-02_broken"')[1]
    assert "No verdict recorded (this run failed: ZeroDivisionError: division by zero)" in broken
    assert front.index("study-01_alpha") < front.index("study-02_broken") < front.index("study-03_noisy")


def test_stderr_fails_a_study_unless_declared(tiny):
    out = tiny["out"]
    rows = {r["study"]: r for r in json.loads((out / "run.json").read_text())["studies"]}
    assert rows["01_alpha"]["status"] == "ok"
    assert rows["01_alpha"]["stderr"] == [{"cell": 1, "text": "a declared note\n",
                                           "expected": "the test writes a note on purpose"}]
    noisy = rows["03_noisy"]
    assert noisy["error"].startswith("code cell 1 wrote to stderr")
    assert [c["expected"] for c in noisy["stderr"]] == [""]
    assert json.loads((out / "studies" / "03_noisy.json").read_text())["headlines"]["fine"]["value"] == 1
    page = (out / "studies" / "01_alpha.html").read_text()
    assert "Code cell 1 writes to stderr:\nexpected, because the test writes a note on purpose." in page
    page = (out / "studies" / "03_noisy.html").read_text()
    assert "cb-stderr-unexpected" in page and 'id="cb-error"' in page


def test_notebook_and_json_beside_the_page(tiny):
    studies_dir = tiny["out"] / "studies"
    nb = json.loads((studies_dir / "01_alpha.ipynb").read_text())   # nbformat 4 JSON, as Jupyter Lab reads it
    assert nb["nbformat"] == 4 and nb["metadata"]["kernelspec"]["name"] == "python3"
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(code) == 3 and all(c["execution_count"] for c in code)
    assert any(o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
               for o in code[1]["outputs"])   # the figure, as in Jupyter Lab
    broken = json.loads((studies_dir / "02_broken.ipynb").read_text())
    assert any(o.get("ename") == "ZeroDivisionError" for c in broken["cells"] for o in c.get("outputs", []))
    page = (studies_dir / "01_alpha.html").read_text()
    assert 'href="01_alpha.ipynb"' in page and 'href="01_alpha.json"' in page
    assert 'href="../logs/01_alpha.log"' in page


def _local_refs(html_text: str) -> list[str]:
    refs = re.findall(r'(?:href|src)="([^"#]+)', html_text)
    return [r for r in refs if not r.startswith(("data:", "#"))]


def test_report_folder_is_self_contained(tiny, tmp_path):
    """Copied elsewhere, every link and image of every page points at a file inside the copy."""
    import shutil

    copy = tmp_path / "elsewhere" / "report"
    shutil.copytree(tiny["out"], copy)
    pages = [copy / "index.html", *sorted((copy / "studies").glob("*.html"))]
    assert len(pages) == 4
    for page in pages:
        for ref in _local_refs(page.read_text()):
            assert not re.match(r"[a-z]+:", ref) and not ref.startswith("/"), (page.name, ref)
            target = (page.parent / ref).resolve()
            assert target.is_file(), (page.name, ref)
            assert copy.resolve() in target.parents, (page.name, ref)


def test_verdict_bad_input(report_dir):
    studies.headline("a", 1, fmt="d", study="05_x")
    studies.headline("b", 2, fmt="d", study="05_x")
    ok = dict(question="Q?", sentence="S.", key_numbers=["a", "b"], study="05_x")
    for bad, match in [(dict(question=""), "question must be a non-empty"),
                       (dict(sentence="x" * 401), "keep it to one line"),
                       (dict(key_numbers=["a"]), "2 to 4 distinct"),
                       (dict(key_numbers="ab"), "list of headline keys"),
                       (dict(key_numbers=["a", "zz"]), r"\['zz'\] are not headline numbers"),
                       (dict(key_figure="missing"), "no figure of that name"),
                       (dict(key_figure=3), "matplotlib Figure or the name")]:
        with pytest.raises(CuebenchError, match=match):
            studies.verdict(**{**ok, **bad})
    assert studies.load_results("05_x")["verdict"] is None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, _ = plt.subplots()
    v = studies.verdict(**{**ok, "question": "Two\n lines?"}, key_figure=fig)
    assert v == {"question": "Two lines?", "sentence": "S.", "key_figure": "05_x/key_figure.png",
                 "key_numbers": ["a", "b"]}
    assert (report_dir / "studies" / "05_x" / "key_figure.png").is_file()
    assert studies.load_results("05_x")["verdict"] == v
    plt.close(fig)


def test_progress_logs_go_to_the_log_warnings_stay(monkeypatch):
    import logging

    log = logging.getLogger("pymc")
    saved = (log.handlers[:], log.level, log.propagate)
    page, kernel_log, root_out = io.StringIO(), io.StringIO(), io.StringIO()
    root_handler = logging.StreamHandler(root_out)   # a kernel's root logger may have one
    logging.root.addHandler(root_handler)
    try:
        log.handlers[:] = [logging.StreamHandler(page)]   # as PyMC makes it at import
        monkeypatch.setattr(sys, "stderr", page)
        studies.route_progress_logs(kernel_log)
        studies.route_progress_logs(kernel_log)            # idempotent
        log.info("Sampling 2 chains took 20 seconds")
        log.warning("There were 3 divergences")
        assert kernel_log.getvalue() == "Sampling 2 chains took 20 seconds\n"
        assert page.getvalue() == "There were 3 divergences\n"
        assert root_out.getvalue() == ""
    finally:
        logging.root.removeHandler(root_handler)
        log.handlers[:], log.propagate = saved[0], saved[2]
        log.setLevel(saved[1])


def test_pytensor_links_scipys_openblas():
    """The flags name scipy's OpenBLAS; PyTensor then compiles BLAS ops without its warning."""
    from cuebench.sim.workbench import pytensor_blas as pb

    lib = pb.scipy_openblas()
    assert lib is not None and lib.is_file()
    flags = pb.blas_ldflags()
    assert str(lib) in flags and "-Ddgemm_=scipy_dgemm_" in flags and "-Ddgemv_=scipy_dgemv_" in flags
    env = {"PYTENSOR_FLAGS": "floatX=float64"}
    pb.configure(env)
    assert env["PYTENSOR_FLAGS"] == f'floatX=float64,blas__ldflags="{flags}"'
    assert dict(pb._items(env["PYTENSOR_FLAGS"]))["blas__ldflags"] == flags
    mine = {"PYTENSOR_FLAGS": "blas__ldflags=-lmyblas"}
    pb.configure(mine)
    assert mine == {"PYTENSOR_FLAGS": "blas__ldflags=-lmyblas"}      # the user's choice stays
    assert pb.blas_ldflags(lib.parent / "no such lib.so") == ""
    code = ("import numpy as np, pytensor, pytensor.tensor as pt\n"
            "A, v = pt.matrix('A'), pt.vector('v')\n"
            "f = pytensor.function([A, v], [A @ A, A @ v])\n"
            "ops = {type(n.op).__name__ for n in f.maker.fgraph.apply_nodes}\n"
            "a = np.arange(9.0).reshape(3, 3); x = np.arange(3.0)\n"
            "r = f(a, x)\n"
            "assert np.allclose(r[0], a @ a) and np.allclose(r[1], a @ x)\n"
            "print(pytensor.config.blas__ldflags == " + repr(flags) + ", sorted(ops))\n")
    env = {**os.environ}
    pb.configure(env)
    res = subprocess.run([sys.executable, "-W", "error::UserWarning", "-c", code], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    # PyTensor 2 links C ops, and the product by a vector is then its BLAS op; PyTensor 3's default
    # Numba linker keeps the plain Dot, and calls BLAS through numba instead
    op = "CGemv" if compat.pytensor_links_c() else "Dot"
    assert res.stdout.startswith("True") and op in res.stdout, res.stdout
    assert "could not link to a BLAS" not in res.stderr


def test_every_study_markdown_renders_its_math(tmp_path):
    """Every $...$ and $$...$$ in the studies' markdown cells is drawn: none left in the page text."""
    import jupytext
    import nbformat

    for path in report.discover(studies.ROOT / "notebooks"):
        nb = jupytext.read(path)
        md = [c for c in nb.cells if c.cell_type == "markdown"]
        page = tmp_path / f"{path.stem}.html"
        info = {"study": path.stem, "title": "", "status": "ok", "wall_s": 0.0, "error": "",
                "error_cell": None, "log": "", "stderr": [], "notebook": "", "results": ""}
        text = report.export_html(nbformat.v4.new_notebook(cells=md), page, info).read_text()
        assert "cb-tex-unrendered" not in text, path.name
        for cell in re.findall(r'<div class="jp-Cell jp-MarkdownCell.*?(?=<div class="jp-Cell |</main>)', text, re.S):
            visible = re.sub(r"<code>.*?</code>|<pre>.*?</pre>", "", cell, flags=re.S)
            visible = re.sub(r'alt="[^"]*"', "", visible)
            assert not re.search(r"\$[^$]+\$", re.sub(r"<[^>]+>", "", visible)), (path.name, visible[:300])
        n_math = sum(c.source.count("$") for c in md)
        assert text.count('class="cb-math"') >= n_math // 4, path.name   # formulas became images


def _key_patterns(node) -> list[str]:
    """Regexes a headline key expression can produce (f-string fields match anything)."""
    import ast
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [re.escape(node.value)]
    if isinstance(node, ast.JoinedStr):
        return ["".join(re.escape(v.value) if isinstance(v, ast.Constant) else ".+" for v in node.values)]
    return []


def test_every_study_records_a_verdict_of_its_own_numbers():
    """Each shipped study ends with studies.verdict naming 2-4 keys it records with studies.headline."""
    import ast

    for path in report.discover(studies.ROOT / "notebooks"):
        tree = ast.parse(path.read_text())
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                 and isinstance(n.func.value, ast.Name) and n.func.value.id == "studies"]
        heads = [p for c in calls if c.func.attr == "headline" for p in _key_patterns(c.args[0])]
        verdicts = [c for c in calls if c.func.attr == "verdict"]
        assert len(verdicts) == 1, path.name
        kw = {k.arg: k.value for k in verdicts[0].keywords}
        assert {"question", "sentence", "key_figure", "key_numbers"} <= set(kw), path.name
        keys = kw["key_numbers"].elts
        assert 2 <= len(keys) <= 4, path.name
        for key in keys:
            (want,) = _key_patterns(key)
            literal = want.replace(".+", "x")
            assert any(re.fullmatch(h, re.sub(r"\\(.)", r"\1", literal)) or h == want for h in heads), \
                (path.name, want, heads)


def test_unreadable_notebook_fails_with_its_page(tmp_path):
    p = tmp_path / "01_bad.py"
    p.write_bytes(b"# %%\nx = '\xff'\n")   # not UTF-8
    res = report.run_study(p, tmp_path / "out")
    assert res.status == "failed" and res.error.startswith("cannot read notebook: UnicodeDecodeError"), res.error
    page = (tmp_path / "out" / res.page).read_text()
    assert 'id="cb-error"' in page and "cannot read notebook" in page
    assert (tmp_path / "out" / res.notebook).is_file() and "cannot read notebook" in (tmp_path / "out" / res.log).read_text()
