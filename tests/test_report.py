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
from cuebench.models.errors import CuebenchError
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

# %%
fig, ax = plt.subplots(figsize=(4, 3))
ax.plot(sorted(x))
studies.savefig(fig, "sorted")
plt.show()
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
    assert last.startswith("report: 1 of 2 studies failed: 02_broken (ZeroDivisionError: division by zero)")
    # progress: one line per study
    assert "[1/2] 01_alpha: ok" in first.stderr and "[2/2] 02_broken: FAILED" in first.stderr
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
    wall = re.compile(r"\u00b7 [0-9.]+ s</div>")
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
    assert '1 of 2 studies failed: 02_broken' in index
    meta = json.loads((out / "run.json").read_text())["meta"]
    assert meta["packages"]["numpy"] == np.__version__ and f"numpy</th><td>{np.__version__}" in index
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?|unknown", meta["git_commit"])
    assert meta["machine"]["cores"] == os.cpu_count()
    rows = {r["study"]: r for r in json.loads((out / "run.json").read_text())["studies"]}
    assert rows["01_alpha"]["status"] == "ok" and rows["02_broken"]["status"] == "failed"
    assert rows["01_alpha"]["wall_s"] > 0 and rows["01_alpha"]["seeds"] == {"main": 3}
    cells = rows["01_alpha"]["cell_s"]          # per-cell wall times of the two code cells
    assert len(cells) == 2 and all(c >= 0 for c in cells) and sum(cells) <= rows["01_alpha"]["wall_s"] + 0.05
    assert meta["workers"] == 2 and meta["data_builds"] == []   # nothing declared: nothing built
    rec_env = json.loads((out / "studies" / "01_alpha.json").read_text())["headlines"]
    assert rec_env["eval_cache_dir"]["value"] == 1   # the run's evaluate() cache reached the kernel
    assert "<td><code>main</code></td><td class=\"num\">3</td>" in index  # seeds table
    md = (out / "summary.md").read_text()
    assert f"| 01_alpha | ok | {rows['01_alpha']['wall_s']:.1f} s | `mean` | {expected} | sample mean |" in md
    assert "| 02_broken | failed |" in md and "`before_error` | 1 |" in md


def test_study_needs(tmp_path):
    p = tmp_path / "05_x.py"
    p.write_text("# %%\n# needs: speech_detector shape_prior  (comment)\nx = 1\n")
    assert report.study_needs(p) == {"speech_detector", "shape_prior"}
    p.write_text("# %%\n# needs: none\n")
    assert report.study_needs(p) == set()
    p.write_text("# %%\nx = 1\n")
    assert report.study_needs(p) == set()
    assert report.study_runtime(p) == 0.0
    p.write_text("# %%\n# needs: none\n# runtime: ~42.5 s on 2 cores\n")
    assert report.study_runtime(p) == 42.5
    p.write_text("# %%\n# needs: speech_detector pizza\n")
    with pytest.raises(CuebenchError, match="pizza"):
        report.study_needs(p)
    # the shipped studies declare what they read
    nb = studies.ROOT / "notebooks"
    assert report.study_needs(nb / "05_bayes.py") == {"speech_detector", "shape_prior", "cue_prior"}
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
    from cuebench.sim.workbench import build_data as bd

    pkg = tmp_path / "mods"
    pkg.mkdir()
    (pkg / "cb_builders.py").write_text(textwrap.dedent('''
        from pathlib import Path
        CALLS = []
        def make(path, force=False):
            CALLS.append(force)
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text("x")
        def forgetful():
            pass
        def broken(path):
            raise ValueError("bad corpus\\nsecond line")
    '''))
    monkeypatch.syspath_prepend(str(pkg))
    builders = (
        bd.Builder("good", "data/processed/good.txt", "cb_builders:make"),
        bd.Builder("later", "data/processed/later.npz", "cb_not_written_yet:build"),
        bd.Builder("nofunc", "data/processed/nofunc.npz", "cb_builders:absent"),
        bd.Builder("forgetful", "data/processed/f.npz", "cb_builders:forgetful"),
        bd.Builder("broken", "data/processed/b.npz", "cb_builders:broken"),
    )
    lines = []
    res = bd.build_all(root=tmp_path, builders=builders, say=lines.append)
    assert [o.status for o in res] == ["built", "skipped", "skipped", "failed", "failed"]
    assert (tmp_path / "data/processed/good.txt").read_text() == "x"
    assert "module cb_not_written_yet does not exist yet" in lines[1]
    assert "has no function absent()" in lines[2]
    assert "returned without creating data/processed/f.npz" in lines[3]
    assert lines[4].endswith("FAILED (ValueError: bad corpus)")
    import cb_builders
    assert cb_builders.CALLS == [False]
    # second run: present, builder not called; --force rebuilds through force=True
    again = bd.build_all(["good"], root=tmp_path, builders=builders, say=lines.append)
    assert again[0].status == "present" and cb_builders.CALLS == [False]
    bd.build_all(["good"], root=tmp_path, builders=builders, force=True, say=lines.append)
    assert cb_builders.CALLS == [False, True]
    with pytest.raises(CuebenchError, match="unknown derivative 'nope'"):
        bd.build_all(["nope"], root=tmp_path, builders=builders)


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
    assert out.endswith(r"$\begin{aligned}a\end{aligned}$")  # mathtext cannot: left as TeX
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
    """A study starts only after the data it declares; one build at a time; longest ready study first."""
    import threading
    import time as _time

    from cuebench.sim.workbench import build_data

    nb = tmp_path / "nb"
    nb.mkdir()
    (nb / "01_short.py").write_text("# %%\n# needs: none\n# runtime: ~1 s\n")
    (nb / "02_long.py").write_text("# %%\n# needs: none\n# runtime: ~50 s\n")
    (nb / "03_data.py").write_text("# %%\n# needs: shape_prior cue_prior\n# runtime: ~99 s\n")
    from cuebench.sim.derived import Derived

    def never(path):
        raise AssertionError("built in this process")

    fake = tuple(Derived(n, f"nonexistent/{n}.json", build=never, inputs=dict, check=never)
                 for n in ("shape_prior", "cue_prior"))
    monkeypatch.setattr(build_data, "BUILDERS", fake)
    log, lock, active = [], threading.Lock(), {"data": 0, "max_data": 0}

    def fake_build(name, extra_env=None, stopper=None):
        with lock:
            active["data"] += 1
            active["max_data"] = max(active["max_data"], active["data"])
            log.append(("start", name))
        _time.sleep(0.05)
        with lock:
            active["data"] -= 1
            log.append(("end", name))
        return {"name": name, "status": "built", "message": f"data: {name}: built", "wall_s": 0.05}

    def fake_study(path, out, timeout=900, progress=None, extra_env=None, stopper=None):
        with lock:
            log.append(("start", path.stem))
        assert extra_env and "CUEBENCH_RUN_CACHE" in extra_env
        _time.sleep(0.02)
        return report.StudyResult(study=path.stem, status="ok", wall_s=0.02)

    monkeypatch.setattr(scheduling, "_build_data", fake_build)
    monkeypatch.setattr(scheduling, "run_study", fake_study)
    results, data_log = scheduling._run_tasks(report.discover(nb), tmp_path / "out", 10, lambda m: None, True, 2,
                                          {"CUEBENCH_RUN_CACHE": str(tmp_path)})
    assert [r.study for r in results] == ["01_short", "02_long", "03_data"]      # selected order
    assert [d["name"] for d in data_log] == ["shape_prior", "cue_prior"] and active["max_data"] == 1
    pos = {e: i for i, e in enumerate(log)}
    assert pos[("start", "03_data")] > pos[("end", "shape_prior")]
    assert pos[("start", "03_data")] > pos[("end", "cue_prior")]
    assert pos[("start", "02_long")] < pos[("start", "01_short")]                 # longest ready first
