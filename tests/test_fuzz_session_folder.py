"""Fuzzing session folders (``cuebench import``): generated ``session.json`` files and CSVs.

Starting from a valid small folder (two demonstrations, one with a WAV), hypothesis replaces
values anywhere in ``session.json`` by values of the wrong type, huge or non-finite numbers,
unicode, deep nesting or paths leaving the folder, deletes and adds keys, corrupts the text; and
corrupts the CSVs (cells, header, rows, encoding) and sometimes lowers a ``--max-*`` limit. Every
case must end in exit 0 with a valid set, or exit 2 with exactly one line and nothing written;
never a traceback (an exception escaping ``main()`` fails the test), and never a word of the file
outside the folder that some entries point at. Fixed seed (``derandomize``), bounded examples;
the counts and outcomes are printed at the end and checked.
"""
from __future__ import annotations

import copy
import json
import os
import re
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from cuebench.models.common.data import load_demo_set
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from scipy.io import wavfile
from test_fuzz_cli import run_cli

EXAMPLES = {"json": 70, "csv": 50}
TRIED: Counter = Counter()
OUTCOMES: Counter = Counter()
ERRORS: Counter = Counter()
MARKER = "OUTSIDE-MARKER-41c9"

FUZZ = dict(derandomize=True, deadline=None, database=None, print_blob=True,
            phases=[Phase.explicit, Phase.generate],
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                   HealthCheck.data_too_large, HealthCheck.large_base_example])


@pytest.fixture(scope="module", autouse=True)
def report_counts(request):
    yield
    line = "session-folder fuzz cases tried: " + ", ".join(f"{k} {TRIED[k]}" for k in EXAMPLES) + \
           "; outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(OUTCOMES.items()))
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():
            reporter.write_line(line)
            if os.environ.get("CUEBENCH_FUZZ_ERRORS"):   # what the exit-2 cases said, by kind of message
                for k, v in sorted(ERRORS.items(), key=lambda kv: -kv[1]):
                    reporter.write_line(f"  {v:4d}  {k}")
    else:
        print(line)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A valid folder of two demonstrations (12 rows each, the first with 0.5 s of speech-like audio)
    and, beside it, a file the folder must never reveal."""
    from cuebench.sim.teacher.demonstrator import Teacher
    from cuebench.sim.teacher.session_folder import write_session

    root = tmp_path_factory.mktemp("fuzz-folder")
    folder = write_session(Teacher("expert", seed=0).demo_set(2, n_steps=12), root / "base")
    t = np.arange(8000) / 16000
    wavfile.write(folder / "demo_000.wav", 16000, (0.3 * np.sin(2 * np.pi * 180 * t) * 32767).astype(np.int16))
    doc = json.loads((folder / "session.json").read_text())
    doc["demonstrations"][0]["audio"] = {"file": "demo_000.wav", "offset": 0.0}
    (folder / "session.json").write_text(json.dumps(doc, indent=2))
    (root / "secret.csv").write_text(f"{MARKER},time\n1,2\n")
    code, _, err = run_cli(["import", folder, "--out", root / "check.nc"])
    assert code == 0, err
    return {"root": root, "folder": folder, "doc": doc}


_COUNT = iter(range(10 ** 6))


def fresh_folder(base) -> Path:
    d = base["root"] / f"case-{next(_COUNT)}"
    shutil.copytree(base["folder"], d / "session")
    return d


# --------------------------------------------------------------------------- odd values

def _nested(depth: int):
    v = 1
    for _ in range(depth):
        v = [v]
    return v


ODD_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 2, 10 ** 400, -10 ** 400, 1e308, -1e308, 5e-324, 1e9, 2 ** 63, float("nan"),
                     float("inf"), "NaN", "1e999", "", ".", "..", "../secret.csv", "/etc/passwd", "demo_000.csv",
                     "demo_000.wav", "session.json", "\ud800", "cube", "cylinder", "s", "mm", "deg",
                     "x" * 5000, "\u00e9\u4e2d\U0001F600", "a\x00b", "cuebench session folder"]),
    st.text(max_size=30),
)
ODD_VALUES = st.one_of(
    ODD_SCALARS,
    st.lists(ODD_SCALARS, max_size=4),
    st.dictionaries(st.text(max_size=8), ODD_SCALARS, max_size=3),
    st.integers(1, 200).map(_nested),
)


def _paths(doc, here=()):
    """Every path in the JSON tree (keys and list indices)."""
    yield here
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, here + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, here + (i,))


def _at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


@st.composite
def session_text(draw, doc):
    doc = copy.deepcopy(doc)
    log = []
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        how = draw(st.sampled_from(["replace"] * 5 + ["delete", "add", "whole", "duplicate_demo"]))
        log.append(f"{how} {path!r}"[:80])
        if how == "replace" and path:
            _at(doc, path[:-1])[path[-1]] = draw(ODD_VALUES)
        elif how == "delete" and path:
            parent = _at(doc, path[:-1])
            del parent[path[-1]]
        elif how == "add" and isinstance(_at(doc, path), dict):
            _at(doc, path)[draw(st.text(max_size=10))] = draw(ODD_VALUES)
        elif how == "whole":
            doc = draw(ODD_VALUES)
        elif how == "duplicate_demo" and isinstance(doc, dict) and isinstance(doc.get("demonstrations"), list):
            doc["demonstrations"] = doc["demonstrations"] * draw(st.integers(2, 3))
    text = json.dumps(doc, indent=draw(st.sampled_from([None, 2])), ensure_ascii=draw(st.booleans()))
    raw = text.encode("utf-8", "surrogatepass")
    corrupt = draw(st.sampled_from(["none"] * 8 + ["truncate", "bom", "utf16", "garbage", "insert"]))
    log.append(corrupt)
    if corrupt == "truncate":
        raw = raw[:draw(st.integers(0, len(raw)))]
    elif corrupt == "bom":
        raw = b"\xef\xbb\xbf" + raw
    elif corrupt == "utf16":
        raw = text.encode("utf-16", "surrogatepass")
    elif corrupt == "garbage":
        raw = draw(st.binary(max_size=200))
    elif corrupt == "insert":
        at = draw(st.integers(0, len(raw)))
        raw = raw[:at] + draw(st.sampled_from([b"{", b"]", b",", b'"', b"\\", b"\x00", b"NaN", b"\xff"])) + raw[at:]
    return raw, " + ".join(log)


OPTIONS = st.sampled_from([[]] * 6 + [["--max-demos", "1"], ["--max-steps", "5"], ["--max-steps", "11", "--steps", "8"],
                                      ["--max-values", "300"], ["--max-audio-s", "0.1"], ["--max-joints", "2"],
                                      ["--max-objects", "1"], ["--steps", "1000000000"], ["--duration", "nan"],
                                      ["--steps", "2"], ["--max-sample-rate", "8000"]])


def check(family, code, out, err, outputs):
    TRIED[family] += 1
    OUTCOMES[f"{family} exit {code}"] += 1
    assert "Traceback" not in err and MARKER not in err + out
    if code == 0:
        assert all(p.is_file() for p in outputs) and err == "", err
        ds = load_demo_set(outputs[0])
        assert ds.sizes["demo"] >= 1 and np.isfinite(ds["hand"].values).all()
        return
    lines = err.splitlines()
    kind = re.sub(r"line \d+|'[^']*'|\"[^\"]*\"|-?[\d.]+(e[-+]?\d+)?", "_", err[len("cuebench: error: "):])
    ERRORS[f"{family}: {kind.strip()[:70]}"] += 1
    assert code == 2 and len(lines) == 1 and lines[0].startswith("cuebench: error: "), (code, err)
    assert len(lines[0]) < 600, lines[0]   # values quoted are cut
    assert not any(p.exists() for p in outputs)
    assert not [p.name for p in outputs[0].parent.iterdir() if p.name.startswith(".")]


def test_fuzz_session_json(base):
    @settings(max_examples=EXAMPLES["json"], **FUZZ)
    @given(case=session_text(base["doc"]), options=OPTIONS)
    def case(case, options):
        raw, _how = case
        d = fresh_folder(base)
        (d / "session" / "session.json").write_bytes(raw)
        out = d / "set.nc"
        code, stdout, err = run_cli(["import", d / "session", "--out", out, *options])
        check("json", code, stdout, err, [out])

    case()
    assert TRIED["json"] == EXAMPLES["json"]


# --------------------------------------------------------------------------- CSV files

ODD_CELLS = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "-1e999", "", " ", "abc", "1,2", '"', '"1"', "0x10",
                     "1_000", "\u0661\u0662", "9" * 5000, "1e-400", "1e308", "-0", "+1", "\u00e9", "\x00"]),
    st.text(max_size=12),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@st.composite
def csv_bytes(draw, text):
    lines = text.splitlines()
    log = []
    for _ in range(draw(st.integers(1, 2))):
        how = draw(st.sampled_from(["none"] * 2 + ["cell"] * 4 + ["header", "drop_column", "duplicate_column", "extra_column",
                                                   "truncate", "reverse", "duplicate_row", "blank_lines",
                                                   "extra_field", "crlf", "bom", "empty", "binary", "latin1",
                                                   "quote"]))
        log.append(how)
        if not lines:
            break
        if how == "cell" and len(lines) > 1:
            r = draw(st.integers(1, len(lines) - 1))
            cells = lines[r].split(",")
            cells[draw(st.integers(0, len(cells) - 1))] = draw(ODD_CELLS)
            lines[r] = ",".join(cells)
        elif how == "header":
            cells = lines[0].split(",")
            cells[draw(st.integers(0, len(cells) - 1))] = draw(st.one_of(
                st.sampled_from(["joint_", "p_gaze_ghost", "x_x", "time", "Time", "hand", "duration", "p_gaze_cube",
                                 "head_position_w", "position_cube", "9lives", "", "gr\u00eeper", "gripper "]),
                st.text(max_size=10)))
            lines[0] = ",".join(cells)
        elif how in ("drop_column", "duplicate_column", "extra_column"):
            j = draw(st.integers(0, len(lines[0].split(",")) - 1))
            rows = [ln.split(",") for ln in lines]
            for i, cells in enumerate(rows):
                if how == "drop_column":
                    cells.pop(j)
                elif how == "duplicate_column":
                    cells.insert(j, cells[j])
                else:
                    cells.append("extra" if i == 0 else "0.5")
            lines = [",".join(c) for c in rows]
        elif how == "truncate":
            lines = lines[:draw(st.integers(0, len(lines)))]
        elif how == "reverse":
            lines = lines[:1] + lines[1:][::-1]
        elif how == "duplicate_row" and len(lines) > 1:
            r = draw(st.integers(1, len(lines) - 1))
            lines.insert(r, lines[r])
        elif how == "blank_lines":
            lines = [x for ln in lines for x in (ln, "")]
        elif how == "extra_field" and len(lines) > 1:
            lines[-1] += ",1"
        elif how == "quote" and len(lines) > 1:
            lines[1] = '"' + lines[1]
    sep = "\r\n" if "crlf" in log else "\n"
    data = (sep.join(lines) + sep).encode("utf-8", "surrogatepass") if lines else b""
    if "bom" in log:
        data = b"\xef\xbb\xbf" + data
    if "empty" in log:
        data = b""
    if "binary" in log:
        data = draw(st.binary(max_size=300))
    if "latin1" in log:
        data = data.replace(b"time", "t\u00efme".encode("latin-1"), 1)
    return data, " + ".join(log)


def test_fuzz_session_csv(base):
    texts = {k: (base["folder"] / f"demo_00{k}.csv").read_text() for k in (0, 1)}

    @settings(max_examples=EXAMPLES["csv"], **FUZZ)
    @given(k=st.sampled_from([0, 1]), data=st.data(), options=OPTIONS)
    def case(k, data, options):
        raw, _how = data.draw(csv_bytes(texts[k]))
        d = fresh_folder(base)
        (d / "session" / f"demo_00{k}.csv").write_bytes(raw)
        out = d / "set.nc"
        code, stdout, err = run_cli(["import", d / "session", "--out", out, *options])
        check("csv", code, stdout, err, [out])

    case()
    assert TRIED["csv"] == EXAMPLES["csv"]


def test_both_outcomes_occur():
    """The generators reach valid sets as well as refusals (else the suite tests one branch)."""
    for family in EXAMPLES:
        assert OUTCOMES[f"{family} exit 0"] > 0 and OUTCOMES[f"{family} exit 2"] > 0, OUTCOMES
