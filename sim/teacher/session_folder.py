"""Session folders: a person's recorded demonstrations as plain CSV, JSON and WAV files.

A session folder holds ``session.json``, one CSV file per demonstration and
optional WAV files of the teacher's speech (format in docs/session-folders.md).
:func:`read_session` checks every file and builds the
demonstration set of :mod:`cuebench.models.common.data` (each demonstration rescaled
to T as Table I says); :func:`write_session` writes a set back as such a folder.

Round trips: a folder written by :func:`write_session` reads back into the same
set (numbers are written with 12 significant digits, so equal to 1e-9 for
values below 1000) and writes again into byte-identical files. A folder
sampled otherwise reads into the rescaled set, which writes as ``n_steps`` rows
per demonstration.

Every problem is a :class:`CuebenchError` naming the file and the line.

Folders come from other people, so they are untrusted input: every file ``session.json``
names must resolve (symlinks followed) to a regular file inside the folder, sizes are bounded by
:class:`cuebench.models.common.limits.Limits` (CSV rows counted as they are read, WAV headers checked
before their samples), and messages quote only ``session.json`` and the folder's own files, cut
short.
"""
from __future__ import annotations

import csv
import difflib
import io
import itertools
import json
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from cuebench.models.common.data import (CUE_PREFIX, DEFAULT_DURATION, DEFAULT_STEPS, Recording, build_demo_set,
                                  is_cue_variable, object_names, validate_demo_set)
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.limits import DEFAULT as DEFAULT_LIMITS
from cuebench.models.common.limits import OPTIONS as LIMIT_OPTIONS
from cuebench.models.common.limits import Limits
from cuebench.models.cues.prosody import SR, read_wav

SESSION_FILE = "session.json"
FORMAT = "cuebench session folder"
VERSION = 1
REQUIRED = ("time", "hand_x", "hand_y", "hand_z", "gripper")
UNITS = {"time": {"s": 1.0, "ms": 1e-3}, "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
         "angle": {"rad": 1.0, "deg": float(np.pi / 180)}}
#: 3-D traces in length units: these and every ``<name>_position`` (others, e.g. directions, are unitless).
LENGTH_TRACES = ("hand", "head_position")
EVENT_VARS = {"grasp": "grasp_time", "release": "release_time", "this": "this_time", "there": "there_time"}
#: Set variables rebuilt on import rather than stored as traces.
AUDIO_VARS = ("audio", "audio_offset", "audio_length")
BUILT_ATTRS = ("objects", "n_steps", "duration")
DIGITS = 12
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
#: A per-object cue column, ``p_<cue>_<object>`` (e.g. ``p_gaze_cube``): the trace, the object.
_CUE_COLUMN = re.compile(rf"^({CUE_PREFIX}[a-z][a-z0-9]*)_(.+)$")
#: Longest line of a CSV file (characters): a row of a few hundred numbers needs some kilobytes.
MAX_LINE_CHARS = 2 ** 20
#: Deepest nesting of session.json (the format itself nests five levels).
MAX_JSON_DEPTH = 32
#: Bytes of session.json: a base plus a budget per demonstration of the --max-demos limit.
JSON_BASE_BYTES, JSON_BYTES_PER_DEMO = 2 ** 20, 2 ** 14
#: Longest value quoted in an error message (characters).
QUOTE_CHARS = 60


def _cut(value) -> str:
    """``value`` quoted for an error message: cut to :data:`QUOTE_CHARS`, printable in any encoding."""
    text = str(value)
    if len(text) > QUOTE_CHARS:
        text = text[:QUOTE_CHARS - 3] + "..."
    return repr(text).encode("ascii", "backslashreplace").decode("ascii")


def _fmt(v) -> str:
    return format(float(v), f".{DIGITS}g")


def _round(v) -> float:
    return float(_fmt(v))


# --------------------------------------------------------------------------- JSON with line numbers

class _Located:
    """JSON parsed with the line of every value, so that errors can point at it."""

    def __init__(self, text: str, name: str):
        self.text, self.name = text, name
        self.lines = {}
        self._pos, self._line = 0, 1   # the parse moves forward: lines are counted once
        self._dec = json.JSONDecoder()
        try:
            self.value, end = self._parse(self._ws(0), ())
            if self._ws(end) != len(text):
                raise json.JSONDecodeError("extra data", text, self._ws(end))
        except CuebenchError:
            raise
        except json.JSONDecodeError as exc:
            raise CuebenchError(f"{name} line {exc.lineno}: not valid JSON ({exc.msg})") from None
        except (IndexError, ValueError):
            raise CuebenchError(f"{name}: not valid JSON (ends unexpectedly)") from None

    def _ws(self, i):
        while i < len(self.text) and self.text[i] in " \t\r\n":
            i += 1
        return i

    def _expect(self, i, ch):
        if i >= len(self.text) or self.text[i] != ch:
            raise json.JSONDecodeError(f"expected {ch!r}", self.text, min(i, len(self.text)))
        return i + 1

    def _parse(self, i, path):
        self._line += self.text.count("\n", self._pos, i)
        self._pos = max(self._pos, i)
        self.lines[path] = self._line
        if len(path) > MAX_JSON_DEPTH:   # before Python's own recursion limit would end the parse
            raise CuebenchError(f"{self.where(path)}: nested deeper than {MAX_JSON_DEPTH} levels")
        ch = self.text[i]
        if ch == "{":
            out, i = {}, self._ws(i + 1)
            if self.text[i] == "}":
                return out, i + 1
            while True:
                i = self._expect(i, '"')
                key, i = json.decoder.scanstring(self.text, i)
                i = self._ws(self._expect(self._ws(i), ":"))
                out[key], i = self._parse(i, path + (key,))
                i = self._ws(i)
                if self.text[i] == "}":
                    return out, i + 1
                i = self._ws(self._expect(i, ","))
        if ch == "[":
            out, i = [], self._ws(i + 1)
            if self.text[i] == "]":
                return out, i + 1
            while True:
                v, i = self._parse(i, path + (len(out),))
                out.append(v)
                i = self._ws(i)
                if self.text[i] == "]":
                    return out, i + 1
                i = self._ws(self._expect(i, ","))
        return self._dec.raw_decode(self.text, i)

    def where(self, path) -> str:
        path = tuple(path)
        while path not in self.lines and path:
            path = path[:-1]
        return f"{self.name} line {self.lines.get(path, 1)}"

    def get(self, path, kind=None, default=KeyError):
        """The value at ``path``; a clear error when absent (no default) or of the wrong kind."""
        v = self.value
        for k, key in enumerate(path):
            ok = isinstance(v, dict) and key in v if isinstance(key, str) else isinstance(v, list) and key < len(v)
            if not ok:
                if default is not KeyError:
                    return default
                raise CuebenchError(f"{self.where(path[:k])}: missing {_path_name(path)}")
            v = v[key]
        if kind is not None and not _is_kind(v, kind):
            raise CuebenchError(f"{self.where(path)}: {_path_name(path)} must be {kind}, got {json.dumps(v)[:40]}")
        return v

    def number(self, path, scale=1.0, default=KeyError) -> float:
        v = self.get(path, "a number", default=default)
        return v if v is None else float(v) * scale


def _finite(v) -> bool:
    try:
        return bool(np.isfinite(float(v)))
    except OverflowError:   # an integer beyond float's range
        return False


def _is_kind(v, kind):
    return {"a number": isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v),
            "a string": isinstance(v, str), "an object": isinstance(v, dict), "a list": isinstance(v, list)}[kind]


def _path_name(path) -> str:
    if not path:
        return "the top-level object"
    return _cut("".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(path)))


# --------------------------------------------------------------------------- CSV

def read_csv(path: Path, objects, units: dict, name: str | None = None, limits: Limits = DEFAULT_LIMITS,
             budget: list | None = None, stat_result=None) -> dict:
    """One demonstration's CSV: ``{"t", "hand", "gripper", "joints", "joint_names", "traces"}`` in SI units.

    Rows are counted as they are read and reading stops at ``limits.steps``; ``budget`` (a
    one-element list) counts the values read across a folder's files against ``limits.values``.
    ``name`` is how messages call the file (default its name); ``stat_result``, from
    :func:`_member`, makes the read refuse a file replaced since it was checked.
    """
    name = _cut(path.name if name is None else name)[1:-1]
    budget = [0] if budget is None else budget
    try:
        raw = open(path, "rb") if stat_result is None else _open_member(path, stat_result, name)
    except OSError as exc:
        raise CuebenchError(f"{name}: unreadable CSV ({exc.strerror})") from None
    with io.TextIOWrapper(raw, encoding="utf-8-sig", newline="") as fh:   # -sig: spreadsheets write a BOM
        try:
            reader = csv.reader(_bounded_lines(fh, name))
            first = next(reader, None)
            if first is None:
                raise CuebenchError(f"{name} line 1: empty file, expected a header row")
            header = [h.strip() for h in first]
            groups = _columns(header, objects, name)
            limits.check("joints", len(groups["joints"]), f"{name} line 1")
            rows, lines = [], []
            for row in reader:
                if not any(c.strip() for c in row):
                    continue
                if len(rows) == limits.steps:
                    limits.check("steps", len(rows) + 1, f"{name} line {reader.line_num}")
                budget[0] += len(row)
                limits.check("values", budget[0], f"{name} line {reader.line_num}: values read from the folder")
                rows.append(_row_values(row, header, name, reader.line_num))
                lines.append(reader.line_num)
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise CuebenchError(f"{name}: unreadable CSV ({_cut(exc)[1:-1]})") from None
    if len(rows) < 2:
        raise CuebenchError(f"{name}: {len(rows)} data row(s), need at least 2")
    return _split(np.array(rows), header, groups, objects, name, lines, units)


def _bounded_lines(fh, name):
    """The file's lines, refusing one longer than :data:`MAX_LINE_CHARS` before it is held whole."""
    for k in itertools.count(1):
        line = fh.readline(MAX_LINE_CHARS + 1)
        if not line:
            return
        if len(line) > MAX_LINE_CHARS:
            raise CuebenchError(f"{name} line {k}: longer than {MAX_LINE_CHARS} characters")
        yield line


def _row_values(row, header, name, line) -> np.ndarray:
    if len(row) != len(header):
        raise CuebenchError(f"{name} line {line}: {len(row)} fields, the header has {len(header)}")
    values = np.empty(len(header))
    for j, cell in enumerate(row):
        try:
            v = float(cell)
        except ValueError:
            raise CuebenchError(f"{name} line {line}: column {_cut(header[j])}: {_cut(cell.strip())} "
                                f"is not a number") from None
        if not np.isfinite(v):
            raise CuebenchError(f"{name} line {line}: column {_cut(header[j])} is {_cut(cell.strip())[1:-1]} "
                                f"(need a finite number)")
        values[j] = v
    return values


def _columns(header, objects, name) -> dict:
    """Group header names: required, joints, per-object cue traces (``p_<cue>_<object>``, e.g. p_gaze),
    3-D traces (``<v>_x/_y/_z``), scalar traces."""
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise CuebenchError(f"{name} line 1: column {_cut(dup[0])} appears more than once")
    for h in header:
        if not _NAME.match(h):
            raise CuebenchError(f"{name} line 1: column name {_cut(h)} (letters, digits and '_', starting with a letter)")
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        near = difflib.get_close_matches(missing[0], [h for h in header if h not in REQUIRED], n=1)
        hint = f" (is {_cut(near[0])} a misspelling?)" if near else ""
        raise CuebenchError(f"{name} line 1: missing column {missing[0]!r}{hint}")
    rest = [h for h in header if h not in REQUIRED]
    joints = [h[len("joint_"):] for h in rest if h.startswith("joint_")]
    if "" in joints:
        raise CuebenchError(f"{name} line 1: column 'joint_' names no joint (joint_<name>)")
    cues = {}
    for h in rest:
        m = _CUE_COLUMN.match(h)
        if m:
            cues.setdefault(m.group(1), []).append(m.group(2))
    for var, columns in cues.items():
        if sorted(columns) != sorted(objects):
            raise CuebenchError(f"{name} line 1: {var} columns for {sorted(columns)}, the session's objects are "
                                f"{sorted(objects)}")
    rest = [h for h in rest if not h.startswith("joint_") and not _CUE_COLUMN.match(h)]
    triples, scalars = [], []
    for h in rest:
        base, _, axis = h.rpartition("_")
        if axis in ("x", "y", "z") and base:
            if base not in triples:
                for a in ("x", "y", "z"):
                    if f"{base}_{a}" not in header:
                        raise CuebenchError(f"{name} line 1: column {_cut(h)} without {_cut(base + '_' + a)} (3-D traces need "
                                            f"_x, _y and _z columns)")
                triples.append(base)
        else:
            scalars.append(h)
    taken = set(EVENT_VARS.values()) | {"duration", "joints", "time", "gripper", *AUDIO_VARS} | set(cues)
    for v in scalars + [t for t in triples if t != "hand"]:
        if v in taken or v in triples and v in scalars or v.startswith(("position_", "yaw_")) or v == "hand":
            raise CuebenchError(f"{name} line 1: column {_cut(v)} clashes with a demonstration-set variable")
    return dict(joints=joints, cues=list(cues), triples=[t for t in triples if t != "hand"], scalars=scalars)


def _split(values, header, groups, objects, name, body_lines, units):
    col = {h: values[:, j] for j, h in enumerate(header)}
    t = col["time"] * UNITS["time"][units["time"]]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = bad[0] + 1
        raise CuebenchError(f"{name} line {body_lines[k]}: time {col['time'][k]:g} does not follow "
                            f"{col['time'][k - 1]:g} (time must increase strictly)")
    g = col["gripper"]
    out_of = np.flatnonzero((g < 0) | (g > 1))
    if out_of.size:
        k = out_of[0]
        raise CuebenchError(f"{name} line {body_lines[k]}: gripper {g[k]:g} outside 0..1")
    length = UNITS["length"][units["length"]]
    tri = lambda b: np.column_stack([col[f"{b}_{a}"] for a in "xyz"])
    traces = {b: tri(b) * (length if b in LENGTH_TRACES or b.endswith("_position") else 1.0) for b in groups["triples"]}
    traces.update({s: col[s] for s in groups["scalars"]})
    for var in groups["cues"]:
        traces[var] = np.column_stack([col[f"{var}_{o}"] for o in objects])
    joints = None
    if groups["joints"]:
        q = np.column_stack([col[f"joint_{j}"] for j in groups["joints"]]) * UNITS["angle"][units["angle"]]
        if np.abs(q).max() > 4 * np.pi:
            j = int(np.argmax(np.abs(q).max(axis=0)))
            raise CuebenchError(f"{name}: column 'joint_{groups['joints'][j]}' reaches {np.abs(q[:, j]).max():.4g} rad "
                                f"(units.angle = {units['angle']!r}: are the angles in degrees?)")
        joints = q
    return dict(t=t, hand=tri("hand") * length, gripper=g, joints=joints, joint_names=tuple(groups["joints"]),
                traces=traces, header=header)


# --------------------------------------------------------------------------- reading a folder

#: The simulator's coordinate frame; a folder naming another one keeps it as ``attrs["frame"]``.
DEFAULT_FRAME = "robot base: x forward, y left, z up"


def read_session(folder, n_steps: int | None = None, duration: float | None = None,
                 limits: Limits = DEFAULT_LIMITS, progress: bool = False) -> xr.Dataset:
    """Build a demonstration set from a session folder (docs/session-folders.md).

    Parameters
    ----------
    folder : path of the folder holding ``session.json``.
    n_steps, duration : rescaling of Table I; default the folder's ``rescale`` entry, else 200 steps over 8 s.
    limits : sizes accepted (:mod:`cuebench.models.common.limits`); CSV rows are counted as they are read.
    progress : show a bar over the demonstrations on stderr.

    Every file ``session.json`` names must be, symlinks followed, a regular file inside ``folder``;
    messages quote only ``session.json`` and the files inside the folder it names, cut short.

    Raises
    ------
    CuebenchError
        Naming the file and line of the first problem found.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CuebenchError(f"{folder}: no such folder")
    doc = _Located(_session_text(folder, limits), SESSION_FILE)
    if not isinstance(doc.value, dict):
        raise CuebenchError(f"{SESSION_FILE} line 1: expected a JSON object")
    fmt = doc.get(("format",), "a string", default=FORMAT)
    if fmt != FORMAT or doc.get(("version",), "a number", default=VERSION) != VERSION:
        raise CuebenchError(f"{doc.where(('format',))}: expected format {FORMAT!r} version {VERSION}")
    units = _units(doc)
    objects = _objects(doc, limits)
    if n_steps is None:
        n_steps = doc.number(("rescale", "n_steps"), default=DEFAULT_STEPS)
        limits.check("steps", n_steps, f"{doc.where(('rescale', 'n_steps'))}: rescale.n_steps")
    limits.check("steps", n_steps, "--steps")
    n_steps = int(n_steps)
    duration = doc.number(("rescale", "duration"), default=DEFAULT_DURATION) if duration is None else float(duration)
    demos = doc.get(("demonstrations",), "a list")
    if not demos:
        raise CuebenchError(f"{doc.where(('demonstrations',))}: no demonstrations")
    limits.check("demos", len(demos), doc.where(("demonstrations",)))
    budget = [0]   # values read from the folder's CSV files, against limits.values
    parts = [_demo(doc, folder, k, objects, units, limits, budget)
             for k in _progress(range(len(demos)), progress, "demonstrations")]
    _same_columns(doc, parts)
    attrs = _attrs(doc, units)
    limits.check("values", len(parts) * n_steps * len(parts[0]["header"]), "the rescaled set")
    ds = build_demo_set([p["rec"] for p in parts], n_steps=n_steps, duration=duration, attrs=attrs)
    _speech_times(ds, doc, parts)
    _add_audio(ds, parts, limits)
    _variable_attrs(ds, doc)
    return validate_demo_set(ds)


def _progress(items, show: bool, desc: str):
    if not show:
        return items
    from tqdm import tqdm   # plain text bar on stderr, as evaluate's

    return tqdm(items, desc=desc, leave=False)


def _session_text(folder: Path, limits: Limits) -> str:
    """session.json's text: a regular file inside the folder, no larger than the demonstrations limit allows."""
    path, st = _member(folder, SESSION_FILE, SESSION_FILE, "the session description")
    cap = JSON_BASE_BYTES + JSON_BYTES_PER_DEMO * limits.demos
    if st.st_size > cap:
        raise CuebenchError(f"{SESSION_FILE}: {st.st_size} bytes, more than the {cap} a session of at most "
                            f"{limits.demos} demonstrations may use ({LIMIT_OPTIONS['demos']} raises it)")
    try:
        with _open_member(path, st, SESSION_FILE) as fh:
            return fh.read(cap + 1).decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CuebenchError(f"{SESSION_FILE}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _member(folder: Path, name, where: str, what: str):
    """``(resolved path, stat)`` of file ``name`` of the folder; refused unless, symlinks followed, it is a
    regular file inside the folder. Messages name the entry ``where`` and quote ``name`` only (never
    anything of a target outside the folder)."""
    shown = _cut(name)
    if not name or "\x00" in name:
        raise CuebenchError(f"{where}: {what} {shown} is not a file name")
    if Path(name).is_absolute():
        raise CuebenchError(f"{where}: {what} {shown} is an absolute path (files of a session lie inside its folder)")
    root = folder.resolve()
    try:
        real = (root / name).resolve(strict=True)
    except FileNotFoundError:
        raise CuebenchError(f"{where}: {what} {shown}: no such file") from None
    except (OSError, RuntimeError) as exc:   # RuntimeError: a symlink loop; OSError: ELOOP, ENAMETOOLONG, ...
        reason = "a symlink loop" if isinstance(exc, RuntimeError) or getattr(exc, "errno", None) == 40 \
            else (getattr(exc, "strerror", None) or "unreadable")
        raise CuebenchError(f"{where}: {what} {shown}: {reason}") from None
    if not real.is_relative_to(root):
        raise CuebenchError(f"{where}: {what} {shown} lies outside the session folder (refused)")
    try:
        st = real.stat()
    except OSError as exc:
        raise CuebenchError(f"{where}: {what} {shown}: {exc.strerror or 'unreadable'}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else \
            "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a socket" \
            if stat.S_ISSOCK(st.st_mode) else "not a regular file"
        raise CuebenchError(f"{where}: {what} {shown} is {kind}, not a regular file")
    return real, st


def _open_member(real: Path, st, name: str):
    """Open a file :func:`_member` accepted, refusing it if it was replaced since (another inode)."""
    try:
        fd = os.open(real, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        raise CuebenchError(f"{_cut(name)[1:-1]}: unreadable ({exc.strerror})") from None
    now = os.fstat(fd)
    if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino) or not stat.S_ISREG(now.st_mode):
        os.close(fd)
        raise CuebenchError(f"{_cut(name)[1:-1]}: changed while being read (refused)")
    return os.fdopen(fd, "rb")


def _units(doc) -> dict:
    units = {}
    for q, table in UNITS.items():
        u = doc.get(("units", q), "a string", default=next(iter(table)))
        if u not in table:
            raise CuebenchError(f"{doc.where(('units', q))}: unknown {q} unit {_cut(u)} (one of {', '.join(table)})")
        units[q] = u
    extra = set(doc.get(("units",), "an object", default={})) - set(UNITS)
    if extra:
        raise CuebenchError(f"{doc.where(('units',))}: unknown unit kind {_cut(sorted(extra)[0])} (time, length, angle)")
    return units


def _objects(doc, limits: Limits) -> list:
    objects = doc.get(("objects",), "a list")
    if not objects:
        raise CuebenchError(f"{doc.where(('objects',))}: no objects (the skill is learned in their frames)")
    limits.check("objects", len(objects), doc.where(("objects",)))
    for i, o in enumerate(objects):
        if not isinstance(o, str) or not _NAME.match(o):
            raise CuebenchError(f"{doc.where(('objects', i))}: object name {_cut(o)} (letters, digits, '_')")
    if len(set(objects)) != len(objects):
        raise CuebenchError(f"{doc.where(('objects',))}: object names must be distinct")
    return list(objects)


def _demo(doc, folder, k, objects, units, limits, budget) -> dict:
    """One demonstration: its CSV, object poses, events and audio, checked against each other."""
    base = ("demonstrations", k)
    doc.get(base, "an object")
    csv_name = doc.get(base + ("csv",), "a string")
    path, st = _member(folder, csv_name, doc.where(base + ("csv",)), _path_name(base + ("csv",))[1:-1])
    data = read_csv(path, objects, units, name=csv_name, limits=limits, budget=budget, stat_result=st)
    csv_name = _cut(csv_name)[1:-1]
    t0, t1 = data["t"][0], data["t"][-1]
    length, angle, sec = (UNITS[q][units[q]] for q in ("length", "angle", "time"))
    poses = doc.get(base + ("objects",), "an object")
    for o in poses:
        if o not in objects:
            raise CuebenchError(f"{doc.where(base + ('objects', o))}: object {_cut(o)} is not in the session's objects {_cut(' '.join(objects))}")
    poses_si = {}
    for o in objects:
        if o not in poses:
            raise CuebenchError(f"{doc.where(base + ('objects',))}: demonstration {k} ({csv_name}) has no pose of object {o!r}")
        pos = doc.get(base + ("objects", o, "position"), "a list")
        if len(pos) != 3 or not all(_is_kind(v, "a number") for v in pos):
            raise CuebenchError(f"{doc.where(base + ('objects', o, 'position'))}: position of {o!r} must be 3 numbers")
        poses_si[o] = (np.array(pos, float) * length, doc.number(base + ("objects", o, "yaw"), angle, default=0.0))
    _check_length_units(doc, base, csv_name, data["hand"], poses_si, units)
    events = {}
    for ev in EVENT_VARS:
        v = doc.number(base + ("events", ev), sec, default=None if ev in ("this", "there") else KeyError)
        if v is None:
            continue
        if not t0 <= v <= t1:
            raise CuebenchError(f"{doc.where(base + ('events', ev))}: {ev} time {v:g} s lies outside the recording "
                                f"{csv_name} ({t0:g}..{t1:g} s)")
        events[ev] = v
    audio = _audio(doc, folder, base, t0, t1, sec, limits, budget)
    try:
        rec = Recording(t=data["t"], hand=data["hand"], joints=data["joints"], gripper=data["gripper"],
                        objects=poses_si, events=events, traces=data["traces"], joint_names=data["joint_names"] or None)
    except CuebenchError as exc:
        raise CuebenchError(f"{csv_name}: {exc}") from None
    return dict(rec=rec, csv=csv_name, header=data["header"], audio=audio, base=base)


def _check_length_units(doc, base, csv_name, hand, poses, units):
    """Hand path and object positions in the same units: typical magnitudes within a factor of 100."""
    pos = np.stack([p for p, _ in poses.values()])
    h, o = float(np.median(np.linalg.norm(hand, axis=1))), float(np.median(np.linalg.norm(pos, axis=1)))
    if min(h, o) > 0 and max(h / o, o / h) > 100:
        raise CuebenchError(f"{doc.where(base + ('objects',))}: inconsistent units: the hand path in {csv_name} lies "
                            f"about {h:.3g} {units['length']} from the origin, the objects {o:.3g} (one is in mm, "
                            f"the other in m?)")


def _audio(doc, folder, base, t0, t1, sec, limits, budget):
    entry = doc.get(base + ("audio",), default=None)
    if entry is None:
        return None
    doc.get(base + ("audio",), "an object")
    name = doc.get(base + ("audio", "file"), "a string")
    offset = doc.number(base + ("audio", "offset"), sec, default=0.0)
    where = doc.where(base + ("audio", "file"))
    path, _ = _member(folder, name, where, _path_name(base + ("audio", "file"))[1:-1])
    try:
        samples, sr = read_wav(path, limits)
    except CuebenchError as exc:
        raise CuebenchError(f"{where}: {_path_name(base + ('audio', 'file'))[1:-1]} {_cut(name)}: "
                            f"{str(exc).split(': ', 1)[-1][:200]}") from None
    budget[0] += samples.size   # one recording is bounded by limits.audio_s; many by limits.values
    limits.check("values", budget[0], f"{where}: values read from the folder")
    a0, a1 = offset, offset + samples.size / sr
    if min(a1, t1) - max(a0, t0) <= 0:
        raise CuebenchError(f"{doc.where(base + ('audio',))}: audio file {_cut(name)} plays at {a0:g}..{a1:g} s, which does "
                            f"not overlap the recording ({t0:g}..{t1:g} s); check its offset")
    return dict(samples=samples.astype(np.float32), offset=offset - t0)


def _same_columns(doc, parts):
    first = parts[0]
    for p in parts[1:]:
        if sorted(p["header"]) != sorted(first["header"]):
            gone = sorted(set(first["header"]) - set(p["header"]))
            new = sorted(set(p["header"]) - set(first["header"]))
            raise CuebenchError(f"{p['csv']} line 1: columns differ from {first['csv']}"
                                + (f"; missing {_cut(' '.join(gone))}" if gone else "")
                                + (f"; extra {_cut(' '.join(new))}" if new else ""))


def _attrs(doc, units) -> dict:
    attrs = doc.get(("attrs",), "an object", default={})
    for key, v in attrs.items():
        if key in BUILT_ATTRS:
            raise CuebenchError(f"{doc.where(('attrs', key))}: attrs.{_cut(key)[1:-1]} is set by the import itself")
        ok = isinstance(v, (str, int, float)) or (isinstance(v, list) and all(_is_kind(x, "a number") for x in v))
        if not ok or isinstance(v, bool):
            raise CuebenchError(f"{doc.where(('attrs', key))}: attrs.{_cut(key)[1:-1]} must be a string, a number or a list of numbers")
    attrs = dict(attrs)
    frame = doc.get(("frame",), "a string", default=DEFAULT_FRAME)
    if frame != DEFAULT_FRAME:
        attrs["frame"] = frame
    if doc.get(("table",), default=None) is not None:
        h = doc.number(("table", "height"), UNITS["length"][units["length"]])
        for key in ("table_height", "table_z"):
            if key in attrs and abs(float(attrs[key]) - h) > 1e-9:
                raise CuebenchError(f"{doc.where(('table', 'height'))}: table height {h:g} m differs from "
                                    f"attrs.{key} = {_cut(attrs[key])}")
        if "table_height" not in attrs and "table_z" not in attrs:
            attrs["table_height"] = h
    return attrs


def _speech_times(ds, doc, parts):
    """``this_time``/``there_time`` (rescaled axis) when every demonstration names them, as the simulator writes."""
    duration = float(ds.attrs["duration"])
    for ev in ("this", "there"):
        have = [ev in p["rec"].events for p in parts]
        if any(have) and not all(have):
            k = have.index(False)
            raise CuebenchError(f"{doc.where(parts[k]['base'] + ('events',))}: event {ev!r} is given for some "
                                f"demonstrations but not for demonstration {k} ({parts[k]['csv']})")
        if all(have):
            recs = [p["rec"] for p in parts]
            ds[EVENT_VARS[ev]] = ("demo", np.array([(r.events[ev] - r.t[0]) * duration / r.duration for r in recs]))


def _add_audio(ds, parts, limits):
    if all(p["audio"] is None for p in parts):
        return
    n = max(p["audio"]["samples"].size for p in parts if p["audio"] is not None)
    limits.check("values", len(parts) * n, "the set's audio (each demonstration padded to the longest)")
    audio = np.zeros((len(parts), n), np.float32)
    for k, p in enumerate(parts):
        if p["audio"] is not None:
            audio[k, :p["audio"]["samples"].size] = p["audio"]["samples"]
    ds["audio"] = (("demo", "audio_sample"), audio)
    ds["audio"].attrs.update(long_name="teacher's speech, mono", rate=SR)
    ds["audio_length"] = ("demo", np.array([0 if p["audio"] is None else p["audio"]["samples"].size for p in parts]))
    ds["audio_length"].attrs["long_name"] = "audio samples per demonstration (0 = none)"
    ds["audio_offset"] = ("demo", np.array([0.0 if p["audio"] is None else p["audio"]["offset"] for p in parts]))
    ds["audio_offset"].attrs["long_name"] = "own-clock time of the first audio sample (s)"


def _variable_attrs(ds, doc):
    for name, attrs in doc.get(("variable_attrs",), "an object", default={}).items():
        if name not in ds.variables:
            raise CuebenchError(f"{doc.where(('variable_attrs', name))}: no variable {_cut(name)} in the set")
        ds[name].attrs.update(doc.get(("variable_attrs", name), "an object"))
    for name, dtype in doc.get(("dtypes",), "an object", default={}).items():
        where = doc.where(("dtypes", name))
        if name not in ds or dtype not in ("int8", "int16", "int32", "int64"):
            raise CuebenchError(f"{where}: dtypes.{_cut(name)[1:-1]} = {_cut(dtype)} (an integer type of a variable in the set)")
        v = ds[name].values
        if np.abs(v - np.round(v)).max(initial=0.0) > 1e-6:
            raise CuebenchError(f"{where}: variable {name!r} holds non-integer values, not {dtype}")
        ds[name] = ds[name].copy(data=np.round(v).astype(dtype))


# --------------------------------------------------------------------------- writing a folder

def write_session(ds: xr.Dataset, out) -> Path:
    """Write a demonstration set as a session folder ``out`` (new or empty), atomically.

    Each demonstration becomes ``demo_NNN.csv`` on its own clock (``n_steps`` rows from 0 to its
    ``duration``), audio ``demo_NNN.wav`` (16 kHz mono; 16-bit PCM when the samples are exactly
    16-bit values, else 32-bit float), the rest ``session.json``.
    """
    ds = validate_demo_set(ds)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CuebenchError(f"{out}: exists and is not an empty folder")
    layout = _layout(ds)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        doc = _session_doc(ds, layout)
        for k in range(ds.sizes["demo"]):
            entry = doc["demonstrations"][k]
            (tmp / entry["csv"]).write_text(_csv_text(ds, k, layout), encoding="utf-8")
            if "audio" in entry:
                _write_wav(tmp / entry["audio"]["file"], ds, k)
        (tmp / SESSION_FILE).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _layout(ds) -> dict:
    """Which set variables go to which CSV columns; refuses variables a folder cannot hold."""
    names = object_names(ds)
    per_demo = {"duration", *EVENT_VARS.values(), "audio_offset", "audio_length"} | \
        {f"position_{o}" for o in names} | {f"yaw_{o}" for o in names}
    triples, scalars, cues = [], [], []
    for v, var in ds.data_vars.items():
        dims = tuple(var.dims)
        if v in per_demo or v in ("hand", "gripper", "joints", "audio"):
            continue
        if is_cue_variable(v) and "object" in dims:
            cues.append(v)
            continue
        if dims == ("demo", "time", "space"):
            triples.append(v)
        elif dims == ("demo", "time"):
            scalars.append(v)
        else:
            raise CuebenchError(f"demonstration set: variable {v!r} with dims {dims} has no place in a session folder "
                                f"(per-sample traces are (demo, time) or (demo, time, space))")
    joints = [str(j) for j in ds["joint"].values] if "joints" in ds else []
    header = ["time", "hand_x", "hand_y", "hand_z", "gripper"] + [f"joint_{j}" for j in joints] \
        + [f"{v}_{a}" for v in triples for a in "xyz"] + [f"{v}_{o}" for v in cues for o in names] + scalars
    return dict(names=names, joints=joints, triples=triples, cues=cues, scalars=scalars, header=header)


def _csv_text(ds, k, layout) -> str:
    d = ds.isel(demo=k)
    own = ds["time"].values * float(d["duration"]) / float(ds.attrs.get("duration", ds["time"].values[-1]))
    cols = [own[:, None], d["hand"].transpose("time", "space").values, d["gripper"].values[:, None]]
    if layout["joints"]:
        cols.append(d["joints"].transpose("time", "joint").values)
    cols += [d[v].transpose("time", "space").values for v in layout["triples"]]
    cols += [d[v].transpose("time", "object").sel(object=layout["names"]).values for v in layout["cues"]]
    cols += [d[v].values[:, None] for v in layout["scalars"]]
    table = np.hstack([np.asarray(c, float) for c in cols])
    lines = [",".join(layout["header"])] + [",".join(_fmt(v) for v in row) for row in table]
    return "\n".join(lines) + "\n"


def _session_doc(ds, layout) -> dict:
    names, T = layout["names"], float(ds.attrs.get("duration", ds["time"].values[-1]))
    attrs = {k: _plain(v) for k, v in ds.attrs.items() if k not in BUILT_ATTRS and k != "frame"}
    doc = {"format": FORMAT, "version": VERSION, "frame": str(ds.attrs.get("frame", DEFAULT_FRAME)),
           "units": {"time": "s", "length": "m", "angle": "rad"}, "objects": names}
    for key in ("table_height", "table_z"):
        if key in ds.attrs:
            doc["table"] = {"height": _round(ds.attrs[key])}
            break
    doc["rescale"] = {"n_steps": int(ds.sizes["time"]), "duration": T}
    doc["attrs"] = attrs
    skip = {"audio", "audio_offset", "audio_length", "time"}
    doc["variable_attrs"] = {v: {a: _plain(x) for a, x in ds[v].attrs.items()}
                             for v in ds.variables if ds[v].attrs and v not in skip and v not in ds.coords}
    doc["dtypes"] = {v: str(ds[v].dtype) for v in ds.data_vars
                     if np.issubdtype(ds[v].dtype, np.integer) and v not in skip}
    doc["demonstrations"] = [_demo_entry(ds, k, names, T) for k in range(ds.sizes["demo"])]
    return doc


def _demo_entry(ds, k, names, T) -> dict:
    d = ds.isel(demo=k)
    scale = float(d["duration"]) / T
    entry = {"csv": f"demo_{k:03d}.csv",
             "objects": {o: {"position": [_round(v) for v in d[f"position_{o}"].values],
                             "yaw": _round(d[f"yaw_{o}"]) if f"yaw_{o}" in ds else 0.0} for o in names},
             "events": {ev: _round(float(d[var]) * scale) for ev, var in EVENT_VARS.items() if var in ds}}
    if "audio" in ds and int(d["audio_length"]) > 0:
        entry["audio"] = {"file": f"demo_{k:03d}.wav", "offset": _round(d["audio_offset"])}
    return entry


def _write_wav(path, ds, k):
    from scipy.io import wavfile

    n = int(ds["audio_length"].values[k])
    x = np.asarray(ds["audio"].values[k, :n], np.float64)
    pcm = x * 32768.0
    if np.all(pcm == np.round(pcm)) and pcm.min() >= -32768 and pcm.max() <= 32767:
        wavfile.write(path, SR, pcm.astype(np.int16))
    else:
        wavfile.write(path, SR, x.astype(np.float32))


def _plain(v):
    """An attribute value as JSON: numpy scalars and arrays to Python numbers and lists."""
    if isinstance(v, np.ndarray):
        return [x.item() for x in v.ravel()]
    if isinstance(v, np.generic):
        return v.item()
    return v
