"""Code, comments, docstrings, notebooks and tests state what is, not when or how long it once took.

History goes stale: a commit hash, a date or a measured run time in a comment is true of one run
on one machine. Measured times live in the generated ``reports/run.json`` and
``reports/benchmarks.md``; the report scheduler reads its expected times from data
(:mod:`cuebench.sim.workbench.report.expected_times`), never from comments. Files outside the
repository are no source a reader can follow, so they are not cited either.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCANNED = ("models", "sim", "notebooks", "tests")
TEXT_SUFFIXES = {".py", ".md", ".txt", ".toml", ".cfg", ".urdf"}
THIS = Path(__file__).resolve()

# A hex token of 7-40 characters with a digit and a letter, after a word that introduces a revision
# ("at d98393d", "commit 0addee9") or opening a parenthesis ("(d98393d)"). Hex colours ("#1f77b4")
# and digests in test data follow neither. The lookahead keeps plain words and numbers out.
HASH = re.compile(r"(?:\b(?:at|commit|commits|revision|rev|report|since|before|after)\s+|\()"
                  r"(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])([0-9a-f]{7,40})\b", re.I)
DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
DURATION = re.compile(
    r"\btook\s+(?:about\s+)?~?\d"                                  # "took 336 s", "took ~20"
    r"|~\s?\d+(?:\.\d+)?\s?(?:s|sec|seconds|min|minutes)\b"        # "~64 s"
    # "64 s on one core", but not a budget "<= 60 s on 2 cores"
    r"|(?<![<>=])(?<![<>=]\s)\b\d+(?:\.\d+)?\s?s(?: of CPU)? on (?:one|two|\d+) cores?\b"
    r"|^\s*#\s*runtime:",                                          # the old scheduler's comment lines
    re.I | re.M)
# the outside files' names in pieces, so that the repository itself never names them
FOREIGN = re.compile("|".join(re.escape(name) for name in ("FAC" + "TS.md", "STY" + "LE.md", ".." + "/shared")))

PATTERNS = {"commit hash": HASH, "date": DATE, "run duration": DURATION, "file outside the repository": FOREIGN}

#: (path relative to the repository, pattern name, the matched text): why it is not history.
ALLOWED = {
    ("tests/test_readme.py", "date", "2026-12-16"):
        "a fabricated run.json's 'generated' field, the input the README renderer is tested on",
    ("tests/test_teacher_population.py", "run duration", "~8 s"):
        "the length of a simulated speech recording, a parameter of the test, not a run's duration",
    ("tests/bench/bench_sim.py", "run duration", "~8 s"):
        "the length of the simulated recording the benchmark processes, a parameter",
    ("sim/workbench/studies.py", "run duration", "took 2"):
        "quotes the format of PyMC's progress log record, which the code filters",
    ("tests/test_report.py", "run duration", "took 2"):
        "a PyMC-style progress log record, the input the log filter is tested on",
}


def scanned_files():
    for top in SCANNED:
        for path in sorted((REPO / top).rglob("*")):
            if (path.is_file() and path.suffix in TEXT_SUFFIXES and "__pycache__" not in path.parts
                    and path.resolve() != THIS):
                yield path


def findings(path: Path, text: str | None = None) -> list[tuple[str, int, str, str]]:
    """(pattern name, line number, matched text, line) for each history-like token in ``text``."""
    text = path.read_text(encoding="utf-8") if text is None else text
    rel = path.relative_to(REPO).as_posix() if path.is_absolute() else path.as_posix()
    out = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for name, pattern in PATTERNS.items():
            for m in pattern.finditer(line):
                token = (m.group(1) if name == "commit hash" else m.group(0)).strip()
                if (rel, name, token) not in ALLOWED:
                    out.append((name, lineno, token, line.strip()))
    return out


def test_no_history_in_code_comments_notebooks_or_tests():
    problems = [f"{p.relative_to(REPO)}:{n}: {name} {tok!r}: {line[:120]}"
                for p in scanned_files() for name, n, tok, line in findings(p)]
    assert not problems, "history or outside citations:\n" + "\n".join(problems)


def test_every_allowed_exception_is_still_needed():
    hits = set()
    for p in scanned_files():
        rel = p.relative_to(REPO).as_posix()
        for line in p.read_text(encoding="utf-8").splitlines():
            for name, pattern in PATTERNS.items():
                for m in pattern.finditer(line):
                    hits.add((rel, name, (m.group(1) if name == "commit hash" else m.group(0)).strip()))
    stale = [k for k in ALLOWED if k not in hits]
    assert not stale, f"allowed exceptions that match nothing any more: {stale}"


@pytest.mark.parametrize("line, kind", [
    ("# runtime: ~336 s on one core beside another task (fresh-clone report at d98393d)", "commit hash"),
    ("# (a full report at commit 0addee9 measured 1.61 s)", "commit hash"),
    ("see the fix (4be1f20a)", "commit hash"),
    ("Measured 2026-12-12 on the shared machine", "date"),
    ("with per-observation gathers took 336 s", "run duration"),
    ("~64 s of it", "run duration"),
    ("about 64 s on one core", "run duration"),
    ("# runtime: 12 s", "run duration"),
    # Spelled in pieces so that the repository itself never names the outside files.
    ("as gathered in " + "FAC" + "TS" + ".md", "file outside the repository"),
    ("see .." + "/shared/" + "STY" + "LE" + ".md", "file outside the repository"),
])
def test_patterns_flag_history(line, kind):
    assert kind in {name for name, *_ in findings(Path("x.py"), line)}


@pytest.mark.parametrize("line", [
    'color="#1f77b4"',                                   # a hex colour
    "digest = 'e3b0c44298fc1c149afbf4c8996fb924'",       # a digest in test data, after no revision word
    "window_s = 0.5   # a 0.5 s window",                 # a parameter
    'goal="<= 60 s on 2 cores"',                         # a budget, not a measurement
    "at 10 degrees the gaze cue",                        # words and numbers
    "(1000000)",                                         # digits only
    "(deadbeef)",                                        # letters only
])
def test_patterns_spare_what_is_not_history(line):
    assert findings(Path("x.py"), line) == []
