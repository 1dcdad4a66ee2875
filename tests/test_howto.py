"""The how-tos in docs/ work as written: each test follows one page's steps, reading its code blocks.

A block a test runs is fenced with a name after its language (```python study, ```json session), so
changing the page changes what is tested, and a step that stops working fails here.
"""
from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
from cuebench.models.bayesian import cue_models
from cuebench.models.common.data import load_demo_set
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher.session_folder import read_session
from cuebench.sim.workbench import report
from cuebench.sim.workbench.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```(\w+)(?: +(\w+))?\n(.*?)^```\n", re.M | re.S)


def blocks(page: str, lang: str, name: str | None = None) -> list[str]:
    """The code blocks of ``docs/page`` in language ``lang`` (and named ``name``), in order."""
    found = [body for lg, nm, body in FENCE.findall((DOCS / page).read_text(encoding="utf-8"))
             if lg == lang and (name is None or nm == name)]
    assert found, f"docs/{page}: no ```{lang} {name or ''} block"
    return found


def commands(page: str) -> list[list[str]]:
    """The shell commands of a page's ```sh blocks, one argv per line."""
    return [shlex.split(line) for body in blocks(page, "sh") for line in body.splitlines() if line.strip()]


# --------------------------------------------------------------------------- add a study

def test_add_a_study(tmp_path, capsys):
    page = "howto-add-a-study.md"
    (source,) = blocks(page, "python", "study")
    notebooks = tmp_path / "notebooks"
    shutil.copytree(ROOT / "notebooks", notebooks, ignore=shutil.ignore_patterns("*.ipynb", ".ipynb_*"))
    name = re.search(r'studies\.start\("(\d{2}_\w+)"\)', source).group(1)
    study = notebooks / f"{name}.py"
    study.write_text(source)
    # step 1: the new file is a study of its own, reading no derived data
    shipped = report.discover(ROOT / "notebooks")
    assert [p.name for p in report.discover(notebooks)] == [p.name for p in shipped] + [study.name]
    assert report.study_needs(study) == set()
    # step 2: the page's command selects only the new study; it is run here by the function the
    # report runs for each study (the whole command would also warm up every compiled kernel first)
    (run, check) = commands(page)
    assert run[:3] == ["python", "-m", "cuebench.sim.workbench.report"]
    assert report.discover(notebooks, run[run.index("--only") + 1:]) == [study]
    with pytest.raises(SystemExit):
        report.main(["--help"])
    assert "--only" in capsys.readouterr().out
    out = tmp_path / "reports"
    result = report.run_study(study, out)
    assert result.status == "ok", result.error
    rec = json.loads((out / "studies" / f"{name}.json").read_text())
    # its numbers are what the code computes
    hand = read_session(raw_dir("example_session"))["hand"].transpose("demo", "time", "space").values
    length = np.linalg.norm(np.diff(hand, axis=1), axis=2).sum(axis=1)
    heads = rec["headlines"]
    assert heads["mean_length"]["value"] == pytest.approx(length.mean(), rel=1e-12)
    assert heads["mean_length"]["ci"] == pytest.approx([length.min(), length.max()], rel=1e-12)
    assert heads["n_demos"]["value"] == 3
    assert f"travels {length.mean():.2f} m on average" in rec["verdict"]["sentence"]
    assert set(rec["verdict"]["key_numbers"]) <= set(heads)
    assert result.title == "Hand path length in the example session"
    assert (out / result.page).is_file() and (out / "studies" / name / "key_figure.png").is_file()
    # step 3: the checks it names exist
    assert check[:4] == [".venv/bin/python", "-m", "pytest", "-q"] and "tests/test_report.py" in check
    pattern = check[check.index("-k") + 1].strip('"')
    assert re.search(rf"^def test_\w*{pattern}\w*\(", (ROOT / "tests" / "test_report.py").read_text(), re.M)


# --------------------------------------------------------------------------- add a cue model

@pytest.fixture(scope="module")
def cue_model_run(tmp_path_factory):
    """The cue-model page's shell steps, then its Python blocks, run in one namespace."""
    page = "howto-add-a-cue-model.md"
    work = tmp_path_factory.mktemp("cue-model")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        for argv in commands(page):
            assert argv[0] == "cuebench" and main(argv[1:]) == 0, argv
        ns: dict = {}
        for name in ("model", "score", "reproduce"):
            (code,) = blocks(page, "python", name)
            exec(compile(code, f"docs/{page}:{name}", "exec"), ns)
    return ns


def test_cue_model_scores_like_the_librarys_eq3(cue_model_run):
    ns = cue_model_run
    rows = {r["model"]: r for r in ns["rows"]}
    # the page's toy model is Eq. 3, so its hand-made folds must give the library's alpha 0.5 row
    assert ns["lpd"] == pytest.approx(rows["alpha 0.5"]["lpd"], rel=1e-10, abs=1e-8)
    assert abs(rows["alpha 0.5"]["lpd"] - rows["no cues"]["lpd"]) > 1e-6   # the cues change the density
    assert len(rows["alpha 0.5"]["lpd_per_demo"]) == ns["x"].shape[0] == 4


def test_cue_model_enters_reproduction_as_eq3(cue_model_run):
    ns = cue_model_run
    skill, model, situation = ns["skill"], ns["model"], ns["situation"]
    assert model.scale.shape == (len(skill.objects_), ns["t"].size) and np.all((model.scale > 0) & (model.scale <= 1))
    by_scale = skill.generalize(situation.objects(), priors="scale", cov_scale=model.scale)
    by_alpha = skill.generalize(situation.objects(), priors="alpha", alpha=0.5)
    np.testing.assert_allclose(by_scale.cov, by_alpha.cov, rtol=1e-12, atol=0)
    assert isinstance(ns["outcome"].success, bool)


def test_cue_model_registry_places_the_page_names():
    """Step 5 lists where a letter must go; those places hold exactly the registry's letters."""
    from cuebench.models.bayesian.bayes_compare import MODELS
    from cuebench.sim.loop.protocol import CONDITIONS

    evaluate = build_parser()._subparsers._group_actions[0].choices["evaluate"]
    (choice,) = [a.choices for a in evaluate._actions if a.dest == "bayes_model"]
    assert set(choice) == set(cue_models.CUE_MODELS)
    assert {c[len("bayes-"):] for c in CONDITIONS if len(c) == len("bayes-a")} == set(cue_models.CUE_MODELS)
    assert set(cue_models.CUE_MODELS.values()) <= set(MODELS)


# --------------------------------------------------------------------------- bring your own recordings

def test_bring_your_own_recordings(tmp_path, monkeypatch, capsys):
    page = "howto-bring-your-own-recordings.md"
    spec = json.loads(blocks(page, "json", "session")[0])
    csv_example = _csv_block(page)
    header = csv_example.splitlines()[0].split(",")
    example = raw_dir("example_session")
    folder = tmp_path / "mysession"
    folder.mkdir()
    (folder / "session.json").write_text(json.dumps(spec))
    for demo in spec["demonstrations"]:   # the example's recordings, cut to the page's columns
        lines = (example / demo["csv"]).read_text().splitlines()
        full = lines[0].split(",")
        assert set(header) <= set(full)
        keep = [full.index(c) for c in header]
        (folder / demo["csv"]).write_text("\n".join(",".join(row.split(",")[i] for i in keep) for row in lines) + "\n")
        if "audio" in demo:
            shutil.copy(example / demo["audio"]["file"], folder / demo["audio"]["file"])
    # the page's sample rows are the example's first rows, to the digits shown
    first = (folder / "demo_000.csv").read_text().splitlines()[1:3]
    for shown, real in zip(csv_example.splitlines()[1:], first):
        np.testing.assert_allclose([float(v) for v in shown.split(",")], [float(v) for v in real.split(",")],
                                   atol=6e-5)
    monkeypatch.chdir(tmp_path)
    for argv in commands(page):
        assert argv[0] == "cuebench"
        if argv[1] == "analyze":   # tests/test_analyze.py runs it on the same example; here its flags must parse
            assert build_parser().parse_args(argv[1:]).no_nuts
            continue
        assert main(argv[1:]) == 0, argv
    ds = load_demo_set(tmp_path / "mysession.nc")
    assert ds.sizes["demo"] == 3 and ds.sizes["time"] == 200 and float(ds.attrs["duration"]) == 8.0
    for k, demo in enumerate(spec["demonstrations"]):
        for obj, pose in demo["objects"].items():
            np.testing.assert_allclose(ds[f"position_{obj}"].values[k], pose["position"], rtol=0, atol=1e-12)
            assert float(ds[f"yaw_{obj}"].values[k]) == pytest.approx(pose["yaw"], abs=1e-12)
    assert list(ds["audio_length"].values > 0) == [True, False, False]
    cued = load_demo_set(tmp_path / "mysession_cued.nc")
    assert cued.attrs["speech_source"] == "recorded audio for demos 0, synthesized narration for the others"
    p = cued["p_speech"].values
    assert p.shape == (3, 200) and np.all((p >= 0) & (p <= 1)) and np.allclose(cued["p_gaze"].sum("object"), 1)
    speech = (tmp_path / "demo_000_speech.csv").read_text().splitlines()
    assert len(speech) > 10 and "p" in speech[0]


def _csv_block(page: str) -> str:
    """The page's sample CSV: the unnamed code block whose first line starts with ``time,``."""
    text = (DOCS / page).read_text(encoding="utf-8")
    (body,) = [b for lg, nm, b in re.findall(r"^```(\w*)(?: +(\w+))?\n(.*?)^```\n", text, re.M | re.S)
               if b.startswith("time,")]
    return body
