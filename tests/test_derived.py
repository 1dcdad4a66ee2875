"""Derived data keyed by inputs: stale keys and unreadable files are rebuilt; a failed build is one clear error."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json
from cuebench.sim import derived, paths
from cuebench.sim.derived import Derived, ensure, stale_reason


def _json_derivative(calls, params=None):
    params = params if params is not None else {"x": 1}

    def build(path):
        calls.append(path)
        write_json({"value": len(calls)}, path)

    def check(path):
        if "value" not in json.loads(path.read_text()):
            raise ValueError("no value")

    return Derived("toy", "toy.json", build=build, inputs=lambda: dict(params), check=check)


@pytest.fixture
def data_root(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.DATA_ENV, str(tmp_path))
    return tmp_path


def test_built_once_then_current(data_root):
    calls = []
    d = _json_derivative(calls)
    assert stale_reason(d) == "missing"
    path = ensure(d, say=lambda m: None)
    assert path == data_root / "processed" / "toy.json" and len(calls) == 1
    assert stale_reason(d) is None
    ensure(d, say=lambda m: None)
    assert len(calls) == 1                                   # current: not rebuilt
    key = json.loads(d.key_path().read_text())
    assert key["sha256"] == d.key()["sha256"] and key["inputs"]["x"] == 1


def test_another_numerical_stack_rebuilds(data_root, monkeypatch):
    """A file built under one Python / PyMC / PyBullet is stale under another (they share data/processed)."""
    calls = []
    d = _json_derivative(calls)
    ensure(d, say=lambda m: None)
    from importlib.metadata import version
    assert d.key()["inputs"]["stack"]["pymc"] == version("pymc")
    other = {**derived.stack(), "pymc": "0.0.1"}
    monkeypatch.setattr(derived, "stack", lambda: other)
    assert stale_reason(d) is not None
    ensure(d, say=lambda m: None)
    assert len(calls) == 2


@pytest.mark.parametrize("damage, why", [
    (lambda p, k: p.write_text("{not json"), "unreadable"),          # invalid JSON
    (lambda p, k: p.write_text("{}"), "unreadable"),                 # readable, but not what check wants
    (lambda p, k: k.unlink(), "no record of its inputs"),
    (lambda p, k: k.write_text("garbage"), "unreadable"),
    (lambda p, k: write_json({"sha256": "0" * 64}, k), "its inputs changed"),  # a stale key
])
def test_damaged_or_stale_files_are_rebuilt_with_a_reason(data_root, damage, why):
    calls, said = [], []
    d = _json_derivative(calls)
    path = ensure(d, say=said.append)
    damage(path, d.key_path())
    assert why in stale_reason(d)
    ensure(d, say=said.append)
    assert len(calls) == 2 and stale_reason(d) is None
    assert said[-1].startswith("data: toy: building (") and why in said[-1]


def _ensure_slow_toy(root: str, log: str) -> None:
    """In a child process: ensure a toy derivative whose build takes a second and logs each run."""
    import os
    import time

    os.environ[paths.DATA_ENV] = root

    def build(path):
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        time.sleep(1.0)
        write_json({"value": 1}, path)

    d = Derived("toy", "toy.json", build=build, inputs=lambda: {"x": 1},
                check=lambda p: json.loads(p.read_text())["value"])
    ensure(d, say=lambda m: None)


def test_processes_needing_it_at_once_build_it_once(data_root):
    """Two processes ensure the same missing derivative at the same time: one builds it, the other
    waits for the lock and finds it current."""
    import multiprocessing

    log = data_root / "builds.log"
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_ensure_slow_toy, args=(str(data_root), str(log))) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0]
    assert len(log.read_text().splitlines()) == 1
    d = Derived("toy", "toy.json", build=None, inputs=lambda: {"x": 1}, check=lambda p: None)
    assert stale_reason(d) is None


def test_changed_parameters_change_the_key(data_root):
    calls = []
    ensure(_json_derivative(calls, {"x": 1}), say=lambda m: None)
    assert stale_reason(_json_derivative(calls, {"x": 2})) == "its inputs changed"


def test_a_failing_build_is_one_clear_error(data_root):
    def build(path):
        raise RuntimeError("no corpus")

    d = Derived("broken", "broken.json", build=build, inputs=dict, check=lambda p: None)
    with pytest.raises(CuebenchError, match=r"cannot build broken .*RuntimeError: no corpus"):
        ensure(d, say=lambda m: None)
    assert not d.path.exists() and not d.key_path().exists()


def test_source_digest_follows_the_code(tmp_path):
    a = derived.source_digest(["models/mixtures/gmm.py"])
    assert a == derived.source_digest(["models/mixtures/gmm.py"]) and a != derived.source_digest(["models/mixtures/gmr.py"])
    with pytest.raises(CuebenchError, match="models/gmm.py"):         # a stale name, not a silent empty digest
        derived.source_digest(["models/gmm.py"])


def _speech(args, env):
    return subprocess.run([sys.executable, "-m", "cuebench.sim.workbench.cli", "speech", *args],
                          capture_output=True, text=True, env=env, timeout=300)


def test_cli_rebuilds_a_truncated_detector_and_errors_cleanly_when_it_cannot(data_root, tmp_path):
    """`cuebench speech` with the default detector: a truncated NPZ is rebuilt (one line saying why);
    with no corpus to rebuild from, one line `cuebench: error: ...` and exit 2, no traceback."""
    import os
    import shutil

    from cuebench.sim.teacher.detector import DETECTOR

    shutil.copytree(paths.REPO / "data" / "raw", data_root / "raw")
    env = {**os.environ, paths.DATA_ENV: str(data_root)}
    wav = data_root / "raw" / "speech" / "heldout" / "neutral" / "n01.wav"
    ok = _speech([str(wav)], env)
    assert ok.returncode == 0, ok.stderr
    npz = data_root / "processed" / DETECTOR.filename
    npz.write_bytes(npz.read_bytes()[:100])                 # truncated
    again = _speech([str(wav)], env)
    assert again.returncode == 0, again.stderr
    assert "data: speech_detector: building (unreadable" in again.stderr
    with np.load(npz, allow_pickle=False) as z:              # a whole NPZ again
        assert len(z.files) > 0
    npz.write_bytes(b"PK\x03\x04 truncated")
    shutil.rmtree(data_root / "raw" / "speech" / "train")  # nothing to rebuild from
    bad = _speech([str(wav)], env)
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert lines[-1].startswith("cuebench: error: cannot build speech_detector") and "Traceback" not in bad.stderr


def test_a_refused_build_is_recorded_and_not_refitted(data_root):
    """A build refused for its result (a calibration that did not converge) is refused again for the same
    inputs without building; new inputs or force build again."""
    from cuebench.sim.derived import RefusedBuild

    calls = []

    def build(path):
        calls.append(1)
        raise RefusedBuild("toy: did not converge")

    params = {"x": 1}
    d = Derived("toy", "toy.json", build=build, inputs=lambda: dict(params), check=lambda p: None)
    for _ in range(2):
        with pytest.raises(RefusedBuild, match="did not converge"):
            ensure(d, say=lambda m: None)
    assert len(calls) == 1 and not d.path.exists()
    with pytest.raises(RefusedBuild, match="recorded for these inputs"):
        ensure(d, say=lambda m: None)
    with pytest.raises(RefusedBuild):
        ensure(d, force=True, say=lambda m: None)
    params["x"] = 2
    with pytest.raises(RefusedBuild):
        ensure(d, say=lambda m: None)
    assert len(calls) == 3
