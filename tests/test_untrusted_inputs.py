"""Files from other people: a session folder's entries stay inside it, sizes are checked from
headers (NetCDF, WAV) or counted while reading (CSV) against the limits of
:mod:`cuebench.models.common.limits`, and Ctrl-C ends a long import or annotation cleanly.

Every refusal is one line naming the entry or the limit and its option, exit status 2, nothing
written, and never a word of a file outside the folder (each outside file holds a marker that
must not appear in any output).
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import stat
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.data import load_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.limits import DEFAULT, OPTIONS, Limits
from cuebench.sim.paths import raw_dir
from cuebench.sim.workbench.cli import main
from scipy.io import wavfile

EXAMPLE = raw_dir("example_session")
MARKER = "SECRET-MARKER-7f3a"
_SOCKETS: list = []


@pytest.fixture
def setup(tmp_path):
    """A session folder inside ``tmp_path`` and, next to it, files it must never read."""
    folder = tmp_path / "session"
    shutil.copytree(EXAMPLE, folder)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.csv").write_text(f"{MARKER},time,hand_x\n1,2,3\n")
    wav = outside / "secret.wav"
    shutil.copy(folder / "demo_000.wav", wav)
    (outside / "note.wav").write_text(f"{MARKER} not audio\n")
    return folder, outside


def run(capsys, args):
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def refused(capsys, args, out: Path) -> str:
    code, stdout, err = run(capsys, args)
    lines = err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("cuebench: error: "), (code, err)
    assert MARKER not in err + stdout
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.startswith(".")]
    return lines[0]


def set_entry(folder, key, value, k=0):
    doc = json.loads((folder / "session.json").read_text())
    if key == "csv":
        doc["demonstrations"][k]["csv"] = value
    else:
        doc["demonstrations"][k]["audio"]["file"] = value
    (folder / "session.json").write_text(json.dumps(doc, indent=2) + "\n")


# --------------------------------------------------------------------------- entries stay inside

def _case(name, folder: Path, outside: Path):
    """Make case ``name`` in ``folder``; returns the entry value and what the message must say."""
    if name == "dotdot":
        return "../outside/secret.csv", "lies outside the session folder"
    if name == "dotdot_deep":
        return "../" * 12 + "etc/passwd", "lies outside the session folder"
    if name == "dotdot_via_subfolder":
        (folder / "sub").mkdir()
        return "sub/../../outside/secret.csv", "lies outside the session folder"
    if name == "absolute":
        return str(outside / "secret.csv"), "is an absolute path"
    if name == "absolute_passwd":
        return "/etc/passwd", "is an absolute path"
    if name == "symlink_out":
        (folder / "link.csv").symlink_to(outside / "secret.csv")
        return "link.csv", "lies outside the session folder"
    if name == "relative_symlink_out":
        (folder / "link.csv").symlink_to(Path("..") / "outside" / "secret.csv")
        return "link.csv", "lies outside the session folder"
    if name == "symlinked_folder_out":
        (folder / "linkdir").symlink_to(outside, target_is_directory=True)
        return "linkdir/secret.csv", "lies outside the session folder"
    if name == "symlink_loop_self":
        (folder / "loop.csv").symlink_to("loop.csv")
        return "loop.csv", "a symlink loop"
    if name == "symlink_loop_pair":
        (folder / "a.csv").symlink_to("b.csv")
        (folder / "b.csv").symlink_to("a.csv")
        return "a.csv", "a symlink loop"
    if name == "dangling_symlink":
        (folder / "gone.csv").symlink_to(outside / "missing.csv")
        return "gone.csv", "no such file"
    if name == "device_null":
        (folder / "null.csv").symlink_to("/dev/null")
        return "null.csv", "lies outside the session folder"
    if name == "device_zero":
        (folder / "zero.csv").symlink_to("/dev/zero")
        return "zero.csv", "lies outside the session folder"
    if name == "device_inside":   # a character device (as /dev/null) made inside the folder
        try:
            os.mknod(folder / "dev.csv", stat.S_IFCHR | 0o600, os.makedev(1, 3))
        except PermissionError:
            pytest.skip("making a device file needs CAP_MKNOD")
        return "dev.csv", "is a device, not a regular file"
    if name == "socket_inside":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(folder / "sock.csv"))
        _SOCKETS.append(sock)   # bound until the test ends
        return "sock.csv", "is a socket, not a regular file"
    if name == "fifo":
        os.mkfifo(folder / "fifo.csv")
        return "fifo.csv", "is a FIFO, not a regular file"
    if name == "directory":
        (folder / "sub").mkdir()
        return "sub", "is a folder, not a regular file"
    if name == "folder_itself":
        return ".", "is a folder, not a regular file"
    if name == "empty":
        return "", "is not a file name"
    if name == "nul_byte":
        return "demo_000.csv\x00.txt", "is not a file name"
    if name == "very_long":
        return "x" * 5000 + ".csv", "File name too long"
    raise AssertionError(name)


CASES = ["dotdot", "dotdot_deep", "dotdot_via_subfolder", "absolute", "absolute_passwd", "symlink_out",
         "relative_symlink_out", "symlinked_folder_out", "symlink_loop_self", "symlink_loop_pair",
         "dangling_symlink", "device_null", "device_zero", "device_inside", "socket_inside", "fifo", "directory", "folder_itself", "empty",
         "nul_byte", "very_long"]


def _unblock_fifo_later(path: Path):
    """Should the reader ever open the FIFO, a writer appears after a while, so the test fails
    (with another message) instead of hanging."""
    def writer():
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        except OSError:
            pass   # no reader: the FIFO was never opened, as it must be
    t = threading.Timer(20.0, writer)
    t.daemon = True
    t.start()
    return t


@pytest.mark.parametrize("entry", ["csv", "audio"])
@pytest.mark.parametrize("case", CASES)
def test_entries_outside_the_folder_are_refused(capsys, setup, case, entry):
    folder, outside = setup
    value, expect = _case(case, folder, outside)
    if entry == "audio":
        value = value.replace("secret.csv", "secret.wav")
    set_entry(folder, entry, value)
    timer = _unblock_fifo_later(folder / "fifo.csv") if case == "fifo" else None
    out = folder.parent / "set.nc"
    msg = refused(capsys, ["import", folder, "--out", out], out)
    if timer:
        timer.cancel()
    while _SOCKETS:
        _SOCKETS.pop().close()
    key = "demonstrations[0].csv" if entry == "csv" else "demonstrations[0].audio.file"
    assert f": {key} " in msg and expect in msg, msg
    assert len(msg) < 300, msg   # long names are cut


def test_session_json_itself_must_be_inside(capsys, setup):
    folder, outside = setup
    (outside / "session.json").write_text(f'{{"{MARKER}": 1}}\n')
    (folder / "session.json").unlink()
    (folder / "session.json").symlink_to(outside / "session.json")
    out = folder.parent / "set.nc"
    assert "session.json" in refused(capsys, ["import", folder, "--out", out], out)


def test_a_wav_outside_is_not_imported_and_a_non_wav_not_quoted(capsys, setup):
    folder, outside = setup
    for value in ("../outside/secret.wav", "../outside/note.wav", str(outside / "note.wav")):
        set_entry(folder, "audio", value)
        out = folder.parent / "set.nc"
        refused(capsys, ["import", folder, "--out", out], out)


def test_files_inside_the_folder_by_any_path_are_read(capsys, setup, tmp_path):
    """Subfolders and symlinks that stay inside the folder are fine."""
    folder, _ = setup
    (folder / "sub").mkdir()
    shutil.move(folder / "demo_001.csv", folder / "sub" / "demo_001.csv")
    set_entry(folder, "csv", "sub/demo_001.csv", k=1)
    (folder / "alias.wav").symlink_to("demo_000.wav")
    set_entry(folder, "audio", "./sub/../alias.wav")
    out = tmp_path / "set.nc"
    code, _, err = run(capsys, ["import", folder, "--out", out])
    assert code == 0, err
    ref = tmp_path / "ref.nc"
    assert main(["import", str(EXAMPLE), "--out", str(ref)]) == 0
    a, b = load_demo_set(out), load_demo_set(ref)
    np.testing.assert_array_equal(a["hand"].values, b["hand"].values)
    np.testing.assert_array_equal(a["audio"].values, b["audio"].values)


def test_long_and_odd_values_are_cut_in_messages(capsys, setup):
    folder, _ = setup
    doc = json.loads((folder / "session.json").read_text())
    doc["objects"][0] = "\udc80" + "y" * 10_000          # a lone surrogate and a long tail
    (folder / "session.json").write_text(json.dumps(doc), encoding="utf-8")
    out = folder.parent / "set.nc"
    msg = refused(capsys, ["import", folder, "--out", out], out)
    assert "object name" in msg and "..." in msg and len(msg) < 200
    msg.encode("ascii")   # printable whatever the terminal's encoding
    lines = (folder / "demo_000.csv").read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[1], "z" * 3000, 1)
    (folder / "demo_000.csv").write_text("\n".join(lines) + "\n")
    doc["objects"][0] = "cylinder"
    (folder / "session.json").write_text(json.dumps(doc), encoding="utf-8")
    msg = refused(capsys, ["import", folder, "--out", out], out)
    assert "demo_000.csv line 6" in msg and "is not a number" in msg and len(msg) < 200


# --------------------------------------------------------------------------- progress

def test_import_shows_progress_on_a_terminal(capsys, tmp_path, monkeypatch):
    """A bar over the demonstrations on stderr when it is a terminal; none otherwise (scripts, logs)."""
    out = tmp_path / "set.nc"
    code, _, err = run(capsys, ["import", EXAMPLE, "--out", out])
    assert code == 0 and err == ""
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    out.unlink()
    code, _, err = run(capsys, ["import", EXAMPLE, "--out", out])
    assert code == 0 and "demonstrations:   0%" in err and "0/3" in err, err


class _Flat:
    """A detector hearing p = 0.5 everywhere, and a narrator of one second of noise (for the bar only)."""

    def attention(self, audio, sr):
        t = np.arange(0, audio.size / sr, 0.01)
        return t, np.full(t.size, 0.5)

    @staticmethod
    def narrate(grasp, release, duration, voice=None, rng=None):
        return rng.standard_normal(16000) * 0.1, 16000


def test_speech_traces_show_progress(capsys, small_set):
    from cuebench.sim.teacher.cues import speech_traces

    ds = load_demo_set(small_set)
    p = speech_traces(ds, detector=_Flat(), narrate=_Flat.narrate, use_audio=False, progress=True)
    assert np.allclose(p, 0.5) and "speech:   0%" in capsys.readouterr().err
    speech_traces(ds, detector=_Flat(), narrate=_Flat.narrate, use_audio=False)
    assert capsys.readouterr().err == ""



# --------------------------------------------------------------------------- limits: session folders

@pytest.mark.parametrize("option, value, expect", [
    ("--max-demos", 2, "3 demonstrations, more than the limit of 2 demonstrations (--max-demos raises it)"),
    ("--max-objects", 1, "2 objects, more than the limit of 1 objects (--max-objects raises it)"),
    ("--max-joints", 3, "demo_000.csv line 1: 4 joints, more than the limit of 3 joints (--max-joints raises it)"),
    ("--max-steps", 50, "session.json line 18: rescale.n_steps: 200 time steps, more than the limit of 50 time steps"),
    ("--max-values", 1000, "values read from the folder: 1005 values, more than the limit of 1000 values (--max-values"),
    ("--max-audio-s", 1.0, "demonstrations[0].audio.file 'demo_000.wav': {seconds:g} s of audio, more than the "
                           "limit of 1 s of audio (--max-audio-s raises it)"),
    ("--max-sample-rate", 8000, "16000 Hz, more than the limit of 8000 Hz (--max-sample-rate raises it)"),
])
def test_folder_limits_name_their_option(capsys, tmp_path, option, value, expect):
    out = tmp_path / "set.nc"
    msg = refused(capsys, ["import", EXAMPLE, "--out", out, option, value], out)
    assert expect.format(seconds=EXAMPLE_AUDIO_S) in msg, msg


def _seconds(path) -> float:
    rate, data = wavfile.read(path)
    return data.shape[0] / rate


#: Length of the example session's recording (s), as scipy reads it.
EXAMPLE_AUDIO_S = _seconds(EXAMPLE / "demo_000.wav")


def test_csv_rows_limit_their_option(capsys, tmp_path):
    out = tmp_path / "set.nc"
    msg = refused(capsys, ["import", EXAMPLE, "--out", out, "--max-steps", 50, "--steps", 20], out)
    assert "demo_000.csv line 52: 51 time steps, more than the limit of 50 time steps (--max-steps raises it)" in msg


def test_audio_counts_towards_the_values_limit(capsys, tmp_path):
    columns = len((EXAMPLE / "demo_000.csv").read_text().splitlines()[0].split(","))
    limit = 3 * 200 * columns + 100   # every CSV fits; the first CSV and its WAV together do not
    out = tmp_path / "set.nc"
    msg = refused(capsys, ["import", EXAMPLE, "--out", out, "--max-values", limit], out)
    frames = wavfile.read(EXAMPLE / "demo_000.wav")[1].shape[0]
    assert f"values read from the folder: {200 * columns + frames} values, more than the limit of {limit}" in msg


def test_rescaled_steps_are_limited(capsys, tmp_path):
    out = tmp_path / "set.nc"
    assert "--steps: 300 time steps, more than the limit of 250" in refused(
        capsys, ["import", EXAMPLE, "--out", out, "--steps", 300, "--max-steps", 250], out)


def test_csv_rows_are_counted_and_reading_stops_at_the_limit(capsys, setup):
    """Rows past the limit are never parsed: garbage there does not change the message."""
    folder, _ = setup
    with open(folder / "demo_000.csv", "a") as fh:
        fh.write("not,a,row\n" + "\xff" * 10 + "\n")
    out = folder.parent / "set.nc"
    msg = refused(capsys, ["import", folder, "--out", out, "--max-steps", 150, "--steps", 20], out)
    assert "demo_000.csv line 152: 151 time steps" in msg
    assert "line 202" in refused(capsys, ["import", folder, "--out", out], out)   # without the limit: the garbage


def test_a_line_longer_than_a_mebibyte_is_refused_unread(capsys, setup):
    folder, _ = setup
    with open(folder / "demo_000.csv", "a") as fh:
        fh.write("1" * (2 ** 20 + 10) + "\n")
    out = folder.parent / "set.nc"
    assert "demo_000.csv line 202: longer than 1048576 characters" in refused(
        capsys, ["import", folder, "--out", out], out)


def test_session_json_size_and_nesting(capsys, setup):
    folder, _ = setup
    out = folder.parent / "set.nc"
    text = (folder / "session.json").read_text()
    (folder / "session.json").write_text(text + " " * (2 ** 20 + 2 ** 14 * 2))
    assert "session.json: " in (msg := refused(capsys, ["import", folder, "--out", out, "--max-demos", 1], out)) \
        and "--max-demos raises it" in msg
    deep = text.replace('"attrs": {', '"attrs": {"deep": ' + "[" * 5000 + "]" * 5000 + ",", 1)
    (folder / "session.json").write_text(deep)
    assert "nested deeper than 32 levels" in refused(capsys, ["import", folder, "--out", out], out)


def test_bad_limit_values(capsys, tmp_path):
    out = tmp_path / "set.nc"
    assert "--max-demos: must be a positive number, got 0" in refused(
        capsys, ["import", EXAMPLE, "--out", out, "--max-demos", 0], out)
    with pytest.raises(CuebenchError, match="--max-audio-s"):
        Limits(audio_s=float("nan"))


def test_defaults_are_generous():
    """Thousands of demonstrations and an hour of audio pass; every limit has an option."""
    assert DEFAULT.demos >= 5000 and DEFAULT.audio_s >= 3600 and DEFAULT.sample_rate >= 192_000
    assert DEFAULT.steps >= 60 * 1000   # a minute at 1 kHz
    DEFAULT.check("demos", 5000, "x")
    DEFAULT.check("audio_s", 3600.0, "x")
    assert set(OPTIONS) == {f for f in Limits.__dataclass_fields__}


# --------------------------------------------------------------------------- limits: NetCDF sets

def _big_compressed_set(path: Path, n_demos: int, n_steps: int = 20):
    """A set of zeros: tiny on disk (compressed), large once loaded."""
    zeros = np.zeros((n_demos, n_steps, 3))
    ds = xr.Dataset({"hand": (("demo", "time", "space"), zeros),
                     "gripper": (("demo", "time"), zeros[..., 0]),
                     "position_cube": (("demo", "space"), zeros[:, 0])},
                    coords={"demo": np.arange(n_demos), "time": np.linspace(0, 8, n_steps), "space": list("xyz")},
                    attrs={"objects": "cube"})
    ds.to_netcdf(path, engine="h5netcdf", encoding={v: {"zlib": True, "complevel": 9} for v in ds.data_vars})


def test_set_sizes_are_checked_from_the_header_before_loading(capsys, tmp_path, monkeypatch):
    path = tmp_path / "big.nc"
    _big_compressed_set(path, DEFAULT.demos + 1)
    assert path.stat().st_size < 2 ** 20
    def never(self, *a, **k):
        raise AssertionError("values loaded before the sizes were checked")
    monkeypatch.setattr(xr.Dataset, "load", never)
    out = tmp_path / "cues.nc"
    msg = refused(capsys, ["cues", path, "--out", out, "--no-speech"], out)
    assert f"big.nc: {DEFAULT.demos + 1} demonstrations, more than the limit of {DEFAULT.demos} " \
           "demonstrations (--max-demos raises it)" in msg


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("set")
    assert main(["import", str(EXAMPLE), "--out", str(d / "set.nc")]) == 0
    return d / "set.nc"


@pytest.mark.parametrize("command", ["cues", "analyze", "export"])
@pytest.mark.parametrize("option, value, expect", [
    ("--max-demos", 2, "3 demonstrations, more than the limit of 2"),
    ("--max-steps", 100, "200 time steps, more than the limit of 100"),
    ("--max-joints", 2, "4 joints, more than the limit of 2"),
    ("--max-objects", 1, "2 objects, more than the limit of 1"),
    ("--max-audio-s", 2.0, "set.nc: audio of one demonstration: {seconds:g} s of audio, more than the limit of 2 s"),
    ("--max-values", 10_000, "values, more than the limit of 10000 values (--max-values raises it)"),
])
def test_set_limits_name_their_option(capsys, small_set, tmp_path, command, option, value, expect):
    out = tmp_path / "out"
    args = {"cues": ["--out", out, "--no-speech"], "analyze": ["--out", out], "export": ["--out", out]}[command]
    msg = refused(capsys, [command, small_set, *args, option, value], out)
    assert expect.format(seconds=EXAMPLE_AUDIO_S) in msg and f"({option} raises it)" in msg, msg


# --------------------------------------------------------------------------- limits: WAV files

def _wav(path: Path, rate: int = 16000, seconds: float = 0.5, claim_bytes: int | None = None):
    t = np.arange(int(rate * seconds)) / rate
    wavfile.write(path, rate, (0.3 * np.sin(2 * np.pi * 180 * t) * 32767).astype(np.int16))
    if claim_bytes is not None:   # the data chunk's size field says more than the file holds
        data = bytearray(path.read_bytes())
        at = data.index(b"data") + 4
        data[at:at + 4] = claim_bytes.to_bytes(4, "little")
        path.write_bytes(bytes(data))
    return path


def test_wav_length_from_the_header_before_reading(capsys, tmp_path):
    """A header claiming 18 hours of 16 kHz int16 audio (in a 16 kB file) is refused from the header."""
    wav = _wav(tmp_path / "claims.wav", claim_bytes=2 ** 31)
    out = tmp_path / "p.csv"
    msg = refused(capsys, ["speech", wav, "--csv", out], out)
    assert "claims.wav: 67108.9 s of audio, more than the limit of 3600 s of audio (--max-audio-s raises it)" in msg


@pytest.mark.parametrize("command", ["speech", "train-speech"])
def test_wav_limits_name_their_option(capsys, tmp_path, command):
    (tmp_path / "att").mkdir()
    (tmp_path / "neu").mkdir()
    wav = _wav(tmp_path / "att" / "a.wav", rate=44100)
    _wav(tmp_path / "neu" / "b.wav")
    out = tmp_path / ("p.csv" if command == "speech" else "det.npz")
    args = ["speech", wav, "--csv", out] if command == "speech" else \
        ["train-speech", tmp_path / "att", tmp_path / "neu", "--out", out]
    assert "44100 Hz, more than the limit of 22050 Hz (--max-sample-rate raises it)" in refused(
        capsys, [*args, "--max-sample-rate", 22050], out)
    assert "0.5 s of audio, more than the limit of 0.25 s of audio (--max-audio-s raises it)" in refused(
        capsys, [*args, "--max-audio-s", 0.25], out)


def test_wav_rate_above_the_limit_in_the_header(capsys, tmp_path):
    wav = _wav(tmp_path / "fast.wav", rate=16000)
    data = bytearray(wav.read_bytes())
    data[24:28] = (500_000).to_bytes(4, "little")
    wav.write_bytes(bytes(data))
    out = tmp_path / "p.csv"
    assert "500000 Hz, more than the limit of 384000 Hz (--max-sample-rate raises it)" in refused(
        capsys, ["speech", wav, "--csv", out], out)
