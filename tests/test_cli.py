"""The cuebench command line: help, version, one-line errors, nothing partial written."""
import subprocess
import sys

import pytest
from cuebench.sim.workbench.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "cuebench.sim.workbench.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_and_version():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in ("demos", "cues", "evaluate", "experiment", "speech", "train-speech"):
        assert cmd in r.stdout
    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("cuebench ")


@pytest.mark.parametrize("args,msg", [
    (["evaluate", "--demos", "1", "--situations", "2"], "at least 2 demonstrations"),
    (["evaluate", "--situations", "0"], "--situations"),
    (["evaluate", "--alpha", "1.5", "--priors", "alpha", "--situations", "1", "--demos", "2"], "alpha"),
    (["cues", "MISSING.nc"], "no such file"),
    (["cues", "MISSING.nc", "--cues", "gaze,smell"],
     "--cues: cue: unknown 'smell'; registered cues are gaze, speech, pointing"),
    (["cues", "MISSING.nc", "--cues", ","], "--cues: cues: name at least one cue"),
    (["experiment", "--cues", "gaze,smell"], "--cues: cue: unknown 'smell'"),
    (["experiment", "--cues", "pointing,pointing"], "--cues: cues: pointing, pointing names a cue twice"),
    (["experiment", "--cues", "gaze,speech,pointing", "--no-cues"], "--cues: the sessions have no cue traces"),
    (["experiment", "--conditions", "none,bayes-c", "--cues", "gaze,speech,pointing"],
     "model (c)'s calibrated prior is for the cues gaze, speech only"),
    (["cues", "MISSING.nc", "--cues", "speech", "--no-speech"], "--cues: no cue left"),
])
def test_errors_are_one_line_and_write_nothing(tmp_path, args, msg):
    out = tmp_path / "out.json" if args[0] == "evaluate" else tmp_path / "out.nc"
    flag = "--json" if args[0] == "evaluate" else "--out"
    r = run_cli(*args, flag, str(out))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cuebench: error:") and msg in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_cues_command_annotates(tmp_path):
    demos, out = tmp_path / "d.nc", tmp_path / "c.nc"
    assert main(["demos", "--teacher", "naive", "--n", "2", "--seed", "3", "--out", str(demos)]) == 0
    assert main(["cues", str(demos), "--out", str(out), "--no-speech"]) == 0
    from cuebench.models.common.data import load_demo_set
    ds = load_demo_set(out)
    assert "p_gaze" in ds and "p_speech" not in ds
    assert abs(float(ds["p_gaze"].sum("object").mean()) - 1.0) < 1e-9
    again = tmp_path / "g.nc"
    assert main(["cues", str(demos), "--out", str(again), "--cues", "gaze"]) == 0
    assert load_demo_set(again)["p_gaze"].equals(ds["p_gaze"]) and "p_speech" not in load_demo_set(again)
