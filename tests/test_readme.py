"""The README: its results section is generated from a report, between markers, never typed; it stays a
short tour whose links resolve and whose commands are real."""
from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench import readme
from cuebench.sim.workbench.cli import build_parser


def _report(tmp_path, value=0.42, sentence="cues help: 0.42 > 0.30"):
    rep = tmp_path / "reports"
    (rep / "studies").mkdir(parents=True)
    (rep / "run.json").write_text(json.dumps({
        "meta": {"git_commit": "abcdef1234567890", "generated": "2026-12-16 12:00:00 UTC",
                 "machine": {"cpu": "test cpu"}, "total_wall_s": 12.5},
        "studies": [{"study": "01_a", "status": "ok"}, {"study": "02_b", "status": "failed"}]}))
    (rep / "studies" / "01_a.json").write_text(json.dumps({
        "headlines": {"rate": {"value": value, "fmt": ".2f", "description": "success | rate", "unit": "",
                               "ci": [0.3, 0.5], "scope": "20 sessions"},
                      "k": {"value": 3, "fmt": "d", "description": "K", "unit": ""}},
        "verdict": {"sentence": sentence, "key_numbers": ["rate", "k"]}}))
    return rep


def test_section_is_written_between_markers_and_follows_the_numbers(tmp_path):
    rep = _report(tmp_path)
    md = tmp_path / "README.md"
    md.write_text(f"# T\n\nbefore\n{readme.START}\nold text\n{readme.END}\nafter\n")
    assert readme.update_readme(md, rep)
    text = md.read_text()
    assert text.startswith("# T\n\nbefore\n") and text.endswith(f"{readme.END}\nafter\n") and "old text" not in text
    assert "`abcdef123456`" in text and "2026-12-16 12:00:00 UTC" in text
    assert "| 01_a | cues help: 0.42 > 0.30 | success \\| rate: **0.42 [0.30, 0.50]** (20 sessions)<br>K: **3** |" in text
    assert "| 02_b | not available (failed) | |" in text
    assert not readme.update_readme(md, rep)                    # idempotent
    _report(tmp_path / "other", value=0.9, sentence="cues help: 0.90 > 0.30")
    readme.update_readme(md, tmp_path / "other" / "reports")
    assert "**0.90 [0.30, 0.50]**" in md.read_text() and "0.42" not in md.read_text()


def test_bad_input_is_one_line_and_leaves_the_readme(tmp_path, capsys):
    md = tmp_path / "README.md"
    md.write_text("no markers here\n")
    with pytest.raises(CuebenchError, match="no results markers"):
        readme.update_readme(md, _report(tmp_path))
    assert readme.main(["--readme", str(md), "--report", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("readme: error:")
    assert md.read_text() == "no markers here\n"


# --------------------------------------------------------------------------- the README itself

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def test_readme_is_a_short_tour_with_its_generated_section():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert text.count(readme.START) == 1 and text.count(readme.END) == 1
    assert text.index(readme.START) < text.index(readme.END)
    for target in ("make report", "make test", "docs/"):
        assert target in text


def test_readme_and_docs_links_resolve():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    assert len(pages) > 10
    for page in pages:
        for link in LINK.findall(page.read_text(encoding="utf-8")):
            if "://" in link:
                continue
            assert (page.parent / link).exists(), f"{page.relative_to(ROOT)} links to missing {link}"


def test_readme_tour_commands_parse():
    """The tour's commands are real commands with real options (their printed lines come from running them)."""

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    tour = [shlex.split(line[2:]) for line in text.splitlines() if line.startswith("$ cuebench ")]
    assert {argv[1] for argv in tour} >= {"demos", "cues", "evaluate", "experiment", "analyze", "import"}
    parser = build_parser()
    for argv in tour:
        parser.parse_args(argv[1:])
