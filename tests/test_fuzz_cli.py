"""Fuzzing the inputs users hand the CLI: corrupted WAVs (``cuebench speech``), detector NPZ files
(``--model``) and NetCDF demonstration sets (``cuebench cues``).

Every case must end in exit 0 with a valid output, or exit 2 with exactly one line on stderr
(``cuebench: error: ...``) and no output written; never a traceback (an exception escaping
``main()`` fails the test). Hypothesis draws the cases from a fixed seed (``derandomize``), a
bounded number per family; the counts tried and their outcomes are printed at the end of the
module and checked.
"""
from __future__ import annotations

import contextlib
import gc
import io
import itertools
import json
import os
import re
import sys
import warnings
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.data import load_demo_set
from cuebench.models.cues.prosody import SpeechDetector
from cuebench.sim.workbench.cli import main
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from scipy.io import wavfile

#: Examples per family (a fixed seed draws the same cases each run).
EXAMPLES = {"wav": 60, "detector": 40, "netcdf": 20}
TRIED: Counter = Counter()
OUTCOMES: Counter = Counter()
ERRORS: Counter = Counter()

# No shrinking: a failing case is reported as drawn (shrinking a corrupt NetCDF file takes minutes).
FUZZ = dict(derandomize=True, deadline=None, database=None, print_blob=True,
            phases=[Phase.explicit, Phase.generate],
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                   HealthCheck.data_too_large])


@pytest.fixture(scope="module", autouse=True)
def report_counts(request):
    yield
    line = "fuzz cases tried: " + ", ".join(f"{k} {TRIED[k]}" for k in EXAMPLES) + \
           f" (total {sum(TRIED.values())}); outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(OUTCOMES.items()))
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None:
        with capture.global_and_fixture_disabled():
            reporter.write_line(line)
            if os.environ.get("CUEBENCH_FUZZ_ERRORS"):   # what the exit-2 cases said, by message
                for k, v in sorted(ERRORS.items()):
                    reporter.write_line(f"  {v:4d}  {k}")
    else:
        print(line)


def run_cli(argv) -> tuple[int, str, str]:
    """``main(argv)`` with its stdout and stderr; finalisers that fail print there too, as in a
    real run (Python's own unraisable hook, not pytest's), so their tracebacks count; so do
    warnings, which would be extra lines."""
    out, err = io.StringIO(), io.StringIO()
    hook = sys.unraisablehook
    sys.unraisablehook = sys.__unraisablehook__
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.resetwarnings()
            warnings.simplefilter("always")   # shown on stderr as a user would see them, every time
            code = main([str(a) for a in argv])
            gc.collect()
    finally:
        sys.unraisablehook = hook
    return code, out.getvalue(), err.getvalue()


def check_outcome(family, code, err, outputs):
    """Exit 0 (outputs must then exist) or exit 2 with one error line and no outputs."""
    TRIED[family] += 1
    OUTCOMES[f"{family} exit {code}"] += 1
    if code == 2:
        m = re.search(r"(?:\.wav|\.npz|\.nc): ([^(0-9]*)", err)
        ERRORS[f"{family}: " + (m.group(1) if m else err[len("cuebench: error: "):])[:32].strip()] += 1
    assert "Traceback" not in err
    if code == 0:
        assert all(p.is_file() for p in outputs)
        assert err == "", err   # no warnings either
        return True
    assert code == 2, (code, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cuebench: error: "), err
    assert not any(p.exists() for p in outputs)
    assert not [p.name for p in outputs[0].parent.iterdir() if p.name.startswith(".")]  # no temporaries
    return False


_DIRS = itertools.count()


class Blob(bytes):
    """File contents that print as their size and how they were made (not 100 kB of bytes)."""

    def __new__(cls, data, how):
        obj = super().__new__(cls, data)
        obj.how = how
        return obj

    def __repr__(self):
        return f"<{len(self)} bytes: {self.how}>"


def fresh_dir(base: Path, family: str) -> Path:
    d = base / f"{family}-{next(_DIRS)}"
    d.mkdir()
    return d


# --------------------------------------------------------------------------- shared inputs

def tiny_detector_arrays(k: int = 2) -> dict:
    """A valid two-model, K-state detector: pitch/energy means apart, unit covariances."""
    means = np.zeros((2, k, 2))
    means[0, :, 1] = 1.0
    meta = {"method": "ac", "window": 0.5, "min_voiced": 3, "silent_p": 0.0,
            "labels": ["attentional", "neutral"], "format": "cuebench-speech-detector-1"}
    return {"startprob": np.full((2, k), 1 / k), "transmat": np.full((2, k, k), 1 / k), "means": means,
            "covars": np.tile(np.eye(2), (2, k, 1, 1)), "meta": np.array(json.dumps(meta))}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-base")
    det = d / "det.npz"
    np.savez(det, **tiny_detector_arrays())
    SpeechDetector.load(det)
    rng = np.random.default_rng(0)
    t = np.arange(12000) / 16000
    voiced = 0.3 * np.sin(2 * np.pi * 180 * t) * (1 + 0.5 * np.sin(2 * np.pi * 3 * t))
    speech = voiced + 0.01 * rng.standard_normal(t.size)
    good_wav = d / "good.wav"
    wavfile.write(good_wav, 16000, (speech * 32767).astype(np.int16))
    from cuebench.sim.teacher.demonstrator import Teacher
    # the variables cues reads (fewer variables: faster NetCDF reads and writes)
    demos = Teacher("expert", seed=0).demo_set(2, n_steps=20).drop_vars(
        ["joints", "joint", "this_time", "there_time", "yaw_cylinder", "yaw_cube"])
    return {"dir": d, "detector": det, "speech": speech, "wav": good_wav, "demos": demos}


# --------------------------------------------------------------------------- WAV files

RATES = st.sampled_from([16000] * 20 + [8000, 44100, 1, 0, 3999, 4000, 7919, 384000, 384001, 2 ** 32 - 1])
DTYPES = st.sampled_from(["int16", "int32", "uint8", "float32", "float64"])


@st.composite
def wav_bytes(draw, speech):
    n = draw(st.sampled_from([0, 1, 639, 640]) if draw(st.integers(0, 4)) == 0 else st.integers(641, 9000))
    channels = draw(st.integers(1, 3))
    dtype = np.dtype(draw(DTYPES))
    rate = draw(st.integers(0, 2 ** 32 - 1) if draw(st.integers(0, 7)) == 0 else RATES)
    scale = draw(st.sampled_from([1.0, 1.0, 1.0, 0.0, 1e-7, 10.0]))
    x = np.resize(speech, n) * scale
    x = np.repeat(x[:, None], channels, axis=1) if channels > 1 else x
    if dtype.kind == "f":
        x = x.astype(dtype)
        if n and draw(st.integers(0, 3)) == 0:
            x.flat[draw(st.integers(0, x.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e30]))
    else:
        info = np.iinfo(dtype)
        mid = (int(info.max) + int(info.min) + 1) // 2
        x = np.clip(np.rint(mid + x * (info.max - mid)), info.min, info.max).astype(dtype)
    buf = io.BytesIO()
    wavfile.write(buf, 16000, x)
    data = bytearray(buf.getvalue())
    block = int.from_bytes(data[32:34], "little")
    data[24:28] = int(rate).to_bytes(4, "little")   # the header's rate field (any 32-bit value) ...
    data[28:32] = (int(rate) * block % 2 ** 32).to_bytes(4, "little")   # ... and its byte rate
    how = draw(st.sampled_from(["none"] * 10 + ["header", "truncate", "body", "channels", "bits", "garbage", "text"]))
    if how == "header":
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, min(43, len(data) - 1)))] = draw(st.integers(0, 255))
    elif how == "truncate":
        data = data[:draw(st.integers(0, len(data)))]
    elif how == "body" and len(data) > 44:
        for _ in range(draw(st.integers(1, 50))):
            data[draw(st.integers(44, len(data) - 1))] = draw(st.integers(0, 255))
    elif how == "channels":
        data[22:24] = draw(st.sampled_from([0, 2, 7, 65535])).to_bytes(2, "little")
    elif how == "bits":
        data[34:36] = draw(st.sampled_from([0, 1, 12, 24, 33, 64])).to_bytes(2, "little")
    elif how == "garbage":
        data = bytearray(draw(st.binary(min_size=0, max_size=200)))
    elif how == "text":
        data = bytearray(b"RIFF....WAVE this is a text file, not a recording\n")
    return Blob(data, f"{n} samples x {channels} {dtype} at {rate} Hz, {how}")


def test_fuzz_speech_wav(base, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wav")

    @settings(max_examples=EXAMPLES["wav"], **FUZZ)
    @given(data=wav_bytes(base["speech"]))
    def case(data):
        d = fresh_dir(tmp, "wav")
        wav = d / "in.wav"
        wav.write_bytes(data)
        out = d / "out" / "p.csv"
        out.parent.mkdir()
        code, stdout, err = run_cli(["speech", wav, "--model", base["detector"], "--csv", out])
        if check_outcome("wav", code, err, [out]):
            table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
            assert out.read_text().startswith("time,f0,energy,p_attention\n")
            assert table.shape[1] == 4 and np.isfinite(table).all()
            assert ((table[:, 3] >= 0) & (table[:, 3] <= 1)).all()
            assert "max p_attention" in stdout

    case()
    assert TRIED["wav"] == EXAMPLES["wav"]


# --------------------------------------------------------------------------- detector files

ODD_ARRAYS = st.sampled_from(["shape", "dtype", "nan", "inf", "negative", "scalar", "empty", "string"])
ODD_META = st.sampled_from([
    "not json", "[1, 2]", "3", "null", '"text"',
    '{"method": "magic"}', '{"window": "long"}', '{"window": NaN}', '{"window": 1e300}', '{"window": -1}',
    '{"min_voiced": "x"}', '{"min_voiced": 1e30}', '{"min_voiced": NaN}', '{"silent_p": 2}',
    '{"silent_p": "half"}', '{"method": ["ac"]}', '{"method": null}', "{}",
])


def _odd_array(kind, arr, draw):
    if kind == "shape":
        return np.zeros(draw(st.lists(st.integers(0, 3), min_size=0, max_size=4)))
    if kind == "dtype":
        return arr.astype(draw(st.sampled_from([np.complex128, np.int8, np.bool_, np.float16])))
    if kind in ("nan", "inf", "negative") and arr.size:
        arr = arr.copy()
        arr.flat[draw(st.integers(0, arr.size - 1))] = {"nan": np.nan, "inf": np.inf, "negative": -1.0}[kind]
        return arr
    if kind == "scalar":
        return np.array(1.0)
    if kind == "string":
        return np.array(["a", "b"])
    return np.zeros((0,))


@st.composite
def detector_bytes(draw, tmp):
    arrays = tiny_detector_arrays(draw(st.integers(1, 3)))
    how = draw(st.sampled_from(["none"] * 3 + ["drop", "array", "meta", "truncate", "flip", "random", "empty"]))
    if how == "drop":
        arrays.pop(draw(st.sampled_from(sorted(arrays))))
    elif how == "array":
        key = draw(st.sampled_from(["startprob", "transmat", "means", "covars"]))
        arrays[key] = _odd_array(draw(ODD_ARRAYS), arrays[key], draw)
    elif how == "meta":
        arrays["meta"] = np.array(draw(ODD_META))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = bytearray(buf.getvalue())
    if how == "truncate":
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "flip":
        for _ in range(draw(st.integers(1, 20))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    elif how == "random":
        data = bytearray(b"PK\x03\x04" + draw(st.binary(max_size=300)))
    elif how == "empty":
        data = bytearray()
    return Blob(data, how)


def test_fuzz_detector_npz(base, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("det")

    @settings(max_examples=EXAMPLES["detector"], **FUZZ)
    @given(data=detector_bytes(tmp))
    def case(data):
        d = fresh_dir(tmp, "detector")
        model = d / "det.npz"
        model.write_bytes(data)
        out = d / "out" / "p.csv"
        out.parent.mkdir()
        code, _, err = run_cli(["speech", base["wav"], "--model", model, "--csv", out])
        if check_outcome("detector", code, err, [out]):
            table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
            assert np.isfinite(table).all() and ((table[:, 3] >= 0) & (table[:, 3] <= 1)).all()

    case()
    assert TRIED["detector"] == EXAMPLES["detector"]


# --------------------------------------------------------------------------- demonstration sets

def _mutate_set(ds: xr.Dataset, draw, log: list) -> xr.Dataset:
    how = draw(st.sampled_from(["none", "drop", "extra", "rename_dim", "dtype", "nonfinite", "time_len",
                                "demo_len", "reverse_time", "duplicate_time", "transpose", "attrs"]))
    log.append(how)
    names = sorted(ds.data_vars)
    if how == "drop":
        return ds.drop_vars(draw(st.sampled_from(names)))
    if how == "extra":
        dims = draw(st.sampled_from([("demo",), ("demo", "time"), ("other",), ("time", "space")]))
        shape = [ds.sizes.get(d, 3) for d in dims]
        value = draw(st.sampled_from([np.zeros(shape), np.full(shape, np.nan), np.ones(shape, np.int8)]))
        return ds.assign({draw(st.sampled_from(["extra", "position_ghost", "p_gaze", "hand_extra"])): (dims, value)})
    if how == "rename_dim":
        dim = draw(st.sampled_from(sorted(ds.dims)))
        return ds.rename_dims({dim: f"renamed_{dim}"})
    if how == "dtype":
        name = draw(st.sampled_from(names))
        return ds.assign({name: ds[name].astype(draw(st.sampled_from(["float32", "int32", "int8", "bool"])))})
    if how == "nonfinite":
        name = draw(st.sampled_from(names + ["time"]))
        values = np.array(ds[name].values, dtype=float)
        if values.size:
            values.flat[draw(st.integers(0, values.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return ds.assign({name: (ds[name].dims, values)}) if name != "time" else ds.assign_coords(time=values)
    if how == "time_len":
        return ds.isel(time=slice(0, draw(st.integers(0, 3))))
    if how == "demo_len":
        return ds.isel(demo=slice(0, draw(st.integers(0, 1))))
    if how == "reverse_time":
        return ds.isel(time=slice(None, None, -1))
    if how == "duplicate_time":
        t = ds["time"].values.copy()
        t[1] = t[0]
        return ds.assign_coords(time=t)
    if how == "transpose":
        name = draw(st.sampled_from([n for n in names if ds[n].ndim > 1] or names))
        return ds.assign({name: ds[name].transpose(*reversed(ds[name].dims))})
    if how == "attrs":
        return ds.assign_attrs(objects=draw(st.sampled_from(["", "ghost", "cube cube", "cylinder"])),
                               table_z=draw(st.sampled_from([np.nan, 1e9, -1.0, 0.0])))
    return ds


@st.composite
def netcdf_bytes(draw, demos, tmp):
    ds, log = demos, []
    for _ in range(draw(st.integers(0, 2))):
        ds = _mutate_set(ds, draw, log)
    path = tmp / "scratch.nc"
    try:
        ds.to_netcdf(path, engine="h5netcdf")
    except (ValueError, TypeError):   # a set NetCDF itself cannot hold: not a file a user could give
        path.unlink(missing_ok=True)
        log.append("(unwritable: unmutated)")
        demos.to_netcdf(path, engine="h5netcdf")
    data = bytearray(path.read_bytes())
    how = draw(st.sampled_from(["none"] * 6 + ["truncate", "flip", "random"]))
    if how == "truncate":
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "flip":
        for _ in range(draw(st.integers(1, 30))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    elif how == "random":
        data = bytearray(b"\x89HDF\r\n\x1a\n" + draw(st.binary(max_size=300)))
    return Blob(data, " + ".join(log + [how])), draw(st.sampled_from([False, False, False, True]))


def test_fuzz_cues_netcdf(base, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("nc")

    @settings(max_examples=EXAMPLES["netcdf"], **FUZZ)
    @given(case=netcdf_bytes(base["demos"], tmp))
    def case(case):
        data, with_speech = case
        d = fresh_dir(tmp, "netcdf")
        demos = d / "in.nc"
        demos.write_bytes(data)
        out = d / "out" / "cues.nc"
        out.parent.mkdir()
        speech = ["--model", base["detector"]] if with_speech else ["--no-speech"]
        code, _, err = run_cli(["cues", demos, "--out", out, *speech])
        if check_outcome("netcdf", code, err, [out]):
            ds = load_demo_set(out)
            p = ds["p_gaze"].values
            assert np.isfinite(p).all() and (p >= 0).all() and (p <= 1 + 1e-9).all()
            if with_speech:
                assert np.isfinite(ds["p_speech"].values).all()

    case()
    assert TRIED["netcdf"] == EXAMPLES["netcdf"]


def test_zip_of_a_detector_is_plain_arrays(base):
    """The base detector file holds plain arrays only (no pickles), so fuzzing it is meaningful."""
    with zipfile.ZipFile(base["detector"]) as z:
        assert sorted(z.namelist()) == sorted(f"{k}.npy" for k in tiny_detector_arrays())
