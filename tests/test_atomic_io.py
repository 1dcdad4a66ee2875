"""Atomic writes (cuebench.models.common.io): the umask's file mode for every kind of output, and what a
failure or ``kill -9`` in the middle of a write leaves at the destination."""
from __future__ import annotations

import contextlib
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common import io
from cuebench.models.cues.prosody import SpeechDetector

UMASKS = (0o022, 0o077)


@contextlib.contextmanager
def umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [1, 0])
    return fig, plt


def _write_every_kind(d):
    """One file per writer the project uses (JSON, text/HTML, NPZ, NetCDF, CSV, PNG, GIF, WAV)."""
    import imageio.v2 as imageio
    from cuebench.sim.teacher import voice
    from cuebench.sim.workbench import studies
    from cuebench.sim.workbench.commands import speech

    io.write_json({"a": 1}, d / "r.json")
    io.write_text(d / "index.html", "<html></html>")
    io.write_npz(d / "a.npz", x=np.arange(3))
    io.write_netcdf(xr.Dataset({"v": ("t", np.arange(4.0))}), d / "s.nc")
    speech.write_csv(d / "p.csv", *np.zeros((4, 3)))
    fig, plt = _figure()
    with atomic_env(CUEBENCH_REPORT_DIR=str(d), CUEBENCH_STUDY="01_x"):
        png = studies.savefig(fig, "f")
    plt.close(fig)
    with io.atomic_path(d / "a.gif") as tmp:
        imageio.mimsave(tmp, [np.zeros((4, 4, 3), np.uint8)] * 2, format="gif")
    voice._write_wav(d / "v.wav", np.zeros(160))
    det = SpeechDetector(np.full((2, 2), 0.5), np.full((2, 2, 2), 0.5), np.zeros((2, 2, 2)),
                         np.tile(np.eye(2), (2, 2, 1, 1)))
    det.save(d / "det.npz")
    return [d / n for n in ("r.json", "index.html", "a.npz", "s.nc", "p.csv", "a.gif", "v.wav", "det.npz")] + [png]


@contextlib.contextmanager
def atomic_env(**env):
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.mark.parametrize("mask", UMASKS)
def test_every_writer_gets_the_umask_mode(tmp_path, mask):
    with umask(mask):
        files = _write_every_kind(tmp_path)
        with open(tmp_path / "plain.txt", "w") as fh:   # what a normal open() gives
            fh.write("x")
    assert mode(tmp_path / "plain.txt") == 0o666 & ~mask
    assert {f.name: oct(mode(f)) for f in files} == {f.name: oct(0o666 & ~mask) for f in files}
    assert not [p.name for p in tmp_path.rglob(".*")]   # no temporaries left


def test_a_rewrite_takes_the_umask_mode(tmp_path):
    """A file left private (0600), e.g. by another program, becomes readable when rewritten."""
    path = tmp_path / "run.json"
    path.write_text("{}")
    path.chmod(0o600)
    with umask(0o022):
        io.write_json({"b": 2}, path)
    assert mode(path) == 0o644


def test_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.json"
    io.write_json({"v": 1}, path)
    for exc in (ValueError, KeyboardInterrupt):
        with pytest.raises(exc), io.atomic_path(path) as tmp:
            tmp.write_text("half")
            raise exc()
    assert path.read_text() == io.write_json({"v": 1}, tmp_path / "ref.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json", "ref.json"]


SLOW_WRITER = textwrap.dedent("""
    import sys, time
    from cuebench.models.common.io import atomic_path
    with atomic_path(sys.argv[1]) as tmp:
        with open(tmp, "w") as fh:
            for i in range(int(sys.argv[2])):
                fh.write("new line %d\\n" % i)
                fh.flush()
                if i == 10:
                    print("writing", flush=True)
                time.sleep(0.01)
""")


@pytest.mark.parametrize("old", ["old content\n", None])
def test_kill_9_mid_write_leaves_the_old_file_or_none(tmp_path, old):
    dest = tmp_path / "out.txt"
    if old is not None:
        dest.write_text(old)
    child = subprocess.Popen([sys.executable, "-c", SLOW_WRITER, str(dest), "100000"],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline() == "writing\n"
    time.sleep(0.1)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    if old is None:
        assert not dest.exists()
    else:
        assert dest.read_text() == old
    # the killed write's temporary stays (nothing can remove it), hidden, beside the destination
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".out.txt.")]
    assert len(leftovers) == 1 and leftovers[0].stat().st_size > 0
    # a rerun completes normally
    subprocess.run([sys.executable, "-c", SLOW_WRITER, str(dest), "20"], check=True, capture_output=True)
    assert dest.read_text().splitlines() == [f"new line {i}" for i in range(20)]
