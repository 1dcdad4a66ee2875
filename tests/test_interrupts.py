"""Ctrl-C and ``kill -9`` in the middle of ``cuebench evaluate``, ``cuebench train-speech`` and the
report runner, two ``evaluate`` runs sharing one run cache, and the same bytes whatever ``--jobs``.

Each command runs in its own session (as a shell runs a job) and the signal goes to the whole
process group, as a terminal's Ctrl-C does. A child announces "mid-run" on stdout from inside the
computation (a wrapper around one of its functions) and pauses there, so the signal always lands
mid-run however busy the machine.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from cuebench.sim.loop import run_cache
from cuebench.sim.teacher import voice

EVALUATE = ["evaluate", "--situations", "3", "--demos", "2", "--seed", "3", "--no-progress"]

#: Keys of ``cuebench evaluate``'s JSON that are wall-clock measurements or say whether a result
#: came from the run cache; everything else must be byte-identical across runs and ``--jobs``.
NOT_COMPARED = ("timings", "cached")
NOT_COMPARED_PER_OUTCOME = ("wall_time",)

HOOKED = textwrap.dedent("""
    import importlib, sys, time
    from cuebench.sim.workbench.cli import main
    mod = importlib.import_module(sys.argv[1])
    original = getattr(mod, sys.argv[2])

    def announced(*args, **kwargs):
        sys.stdout.write("mid-run\\n")   # one write: workers announce at once
        sys.stdout.flush()             # the test sends its signal now, and it lands in this pause
        time.sleep(60)
        return original(*args, **kwargs)

    setattr(mod, sys.argv[2], announced)
    sys.exit(main(sys.argv[3:]))
""")


def _env(**extra):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop(run_cache.RUN_CACHE_ENV, None)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _default_sigint():
    # A shell starts background jobs with SIGINT ignored, and children inherit that; a terminal's
    # foreground command has the default, which is what these tests are about.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(argv, env, hook=None, cwd=None):
    """``cuebench ARGV`` in a new session; with ``hook=(module, function)`` it announces "mid-run"."""
    cmd = ([sys.executable, "-c", HOOKED, *hook, *argv] if hook
           else [sys.executable, "-m", "cuebench.sim.workbench.cli", *argv])
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_default_sigint)


def signal_mid_run(proc, sig):
    """Wait for the child's first "mid-run", signal its process group; (returncode, stdout, stderr)."""
    first = proc.stdout.readline()
    assert first == "mid-run\n", (first, proc.stderr.read())
    time.sleep(0.2)   # let the other workers reach the pause too
    os.killpg(proc.pid, sig)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


def comparable(path) -> str:
    """The JSON's bytes without wall-clock fields; checks the file is in canonical form first."""
    text = Path(path).read_text()
    obj = json.loads(text)
    assert json.dumps(obj, indent=2, sort_keys=True) + "\n" == text   # as write_json writes it
    for k in NOT_COMPARED:
        obj.pop(k, None)
    for o in obj["outcomes"]:
        for k in NOT_COMPARED_PER_OUTCOME:
            o.pop(k)
    return json.dumps(obj, indent=2, sort_keys=True)


def assert_cache_sound(cache: Path):
    """Every entry in a run cache reads back whole (temporaries of a killed write aside)."""
    entries = [p for p in cache.iterdir() if not p.name.startswith(".")]
    for p in entries:
        if p.suffix == ".npz":
            assert run_cache._read_entry(p) is not None, p
        else:
            assert "outcomes" in json.loads(p.read_text()), p
    return entries


@pytest.fixture(scope="module")
def evaluations(tmp_path_factory):
    """A reference run alone (``--jobs 1``, no cache), then two concurrent runs sharing one cache
    (``--jobs 1`` and ``--jobs 2``), then a third on that cache (a hit)."""
    d = tmp_path_factory.mktemp("evaluate")
    shared = d / "cache"
    ref = start([*EVALUATE, "--jobs", "1", "--json", str(d / "ref.json")], _env())
    assert ref.wait(timeout=600) == 0, ref.stderr.read()
    pair = [start([*EVALUATE, "--jobs", str(j), "--json", str(d / f"jobs{j}.json")],
                  _env(CUEBENCH_RUN_CACHE=shared)) for j in (1, 2)]
    for p in pair:
        assert p.wait(timeout=600) == 0, p.stderr.read()
    hit = start([*EVALUATE, "--jobs", "2", "--json", str(d / "hit.json")], _env(CUEBENCH_RUN_CACHE=shared))
    assert hit.wait(timeout=600) == 0, hit.stderr.read()
    return d


def test_same_json_across_runs_jobs_and_a_shared_cache(evaluations):
    d = evaluations
    ref = comparable(d / "ref.json")
    for name in ("jobs1.json", "jobs2.json", "hit.json"):
        assert comparable(d / name) == ref, name
    assert json.loads((d / "hit.json").read_text())["cached"] is True
    entries = assert_cache_sound(d / "cache")
    assert len([p for p in entries if p.name.startswith("evaluate-")]) == 1
    assert not [p.name for p in (d / "cache").iterdir() if p.name.startswith(".")]


def test_ctrl_c_then_kill_9_then_a_rerun(evaluations, tmp_path):
    cache, out = tmp_path / "cache", tmp_path / "e.json"
    env = _env(CUEBENCH_RUN_CACHE=cache)
    argv = [*EVALUATE, "--jobs", "2", "--json", str(out)]
    # Ctrl-C while the forked workers reproduce
    rc, stdout, stderr = signal_mid_run(start(argv, env, hook=("cuebench.sim.loop.evaluate", "run_episode")),
                                        signal.SIGINT)
    assert (rc, stderr, stdout.replace("mid-run\n", "")) == (130, "cuebench: interrupted\n", "")
    assert not out.exists()
    entries = assert_cache_sound(cache)
    assert entries and not [p for p in entries if p.name.startswith("evaluate-")]   # GMM fits only
    assert not [p.name for p in cache.iterdir() if p.name.startswith(".")]       # temporaries removed
    # kill -9 while learning (the GMM fits come from the cache now)
    rc, _, _ = signal_mid_run(start(argv, env, hook=("cuebench.sim.loop.evaluate", "learn")), signal.SIGKILL)
    assert rc == -signal.SIGKILL and not out.exists()
    assert not [p for p in assert_cache_sound(cache) if p.name.startswith("evaluate-")]
    # a rerun completes normally, with the numbers of a run alone
    rerun = start(argv, env)
    assert rerun.wait(timeout=600) == 0, rerun.stderr.read()
    assert comparable(out) == comparable(evaluations / "ref.json")
    assert len(list(tmp_path.iterdir())) == 2   # e.json and the cache: no temporaries beside the output


def test_train_speech_ctrl_c_leaves_no_detector(tmp_path):
    out = tmp_path / "det.npz"
    argv = ["train-speech", str(voice.CORPUS / "train" / "attentional"), str(voice.CORPUS / "train" / "neutral"),
            "--out", str(out)]
    rc, stdout, stderr = signal_mid_run(start(argv, _env(), hook=("cuebench.models.cues.prosody", "extract")),
                                        signal.SIGINT)
    assert (rc, stderr) == (130, "cuebench: interrupted\n") and "wrote" not in stdout
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command, hook", [
    ("import", ("cuebench.sim.teacher.session_folder", "read_csv")),     # reading a session folder's CSVs
    ("cues", ("cuebench.sim.teacher.cue_sources.gaze", "gaze_traces")),   # annotating a set
])
def test_import_and_cues_ctrl_c_write_nothing(tmp_path, command, hook):
    from cuebench.sim.paths import raw_dir

    example = raw_dir("example_session")
    if command == "import":
        argv = ["import", str(example), "--out", str(tmp_path / "set.nc")]
    else:
        src = tmp_path / "in" / "set.nc"
        src.parent.mkdir()
        done = start(["import", str(example), "--out", str(src)], _env())
        assert done.wait(timeout=600) == 0, done.stderr.read()
        argv = ["cues", str(src), "--no-speech", "--out", str(tmp_path / "cues.nc")]
    rc, stdout, stderr = signal_mid_run(start(argv, _env(), hook=hook), signal.SIGINT)
    assert (rc, stderr, stdout) == (130, "cuebench: interrupted\n", "")   # "mid-run" read by signal_mid_run
    assert [p.name for p in tmp_path.iterdir()] == ([] if command == "import" else ["in"])


def test_concurrent_writers_and_readers_of_one_entry(tmp_path):
    """A reader of a run-cache entry rewritten over and over by another process never sees it
    half-written: every read is whole and self-consistent (all arrays from one write)."""
    entry = tmp_path / "gmm-entry.npz"
    code = textwrap.dedent(f"""
        import sys
        import numpy as np
        from cuebench.models.common.io import write_npz
        for i in range(int(sys.argv[1]), int(sys.argv[2])):
            write_npz({str(entry)!r}, weights=np.full(8, 1 / 8), means=np.full((8, 4), float(i)),
                      covariances=np.tile(np.eye(4), (8, 1, 1)) * (1 + i), bic_k=np.arange(1, 9),
                      bic_v=np.full(8, float(i)), pad=np.zeros(50000))
    """)
    subprocess.run([sys.executable, "-c", code, "0", "1"], check=True)
    writer = subprocess.Popen([sys.executable, "-c", code, "1", "300"])
    seen = []
    while writer.poll() is None:
        hit = run_cache._read_entry(entry)
        assert hit is not None
        _, m, c, bic = hit
        i = m[0, 0]
        assert (m == i).all() and np.array_equal(c, np.tile(np.eye(4), (8, 1, 1)) * (1 + i))
        assert set(bic.values()) == {i}
        seen.append(i)
    assert writer.returncode == 0
    assert len(set(seen)) > 10, "the reads did not overlap the writes"
    assert run_cache._read_entry(entry)[1][0, 0] == 299
    assert [p.name for p in tmp_path.iterdir()] == ["gmm-entry.npz"]


SLOW_STUDY = '''# %% [markdown]
# # Slow study

# %%
import os, time
from pathlib import Path
from cuebench.sim.workbench import studies
studies.start("01_slow")
studies.headline("first", 1, fmt="d")
flag = Path(os.environ["CUEBENCH_TEST_FLAG"])
if flag.exists():
    (flag.parent / "mid-run").touch()
    time.sleep(600)
studies.headline("second", 2, fmt="d")
'''


def test_report_ctrl_c_then_a_rerun(tmp_path):
    nb, out = tmp_path / "notebooks", tmp_path / "reports"
    nb.mkdir()
    (nb / "01_slow.py").write_text(SLOW_STUDY)
    flag = tmp_path / "slow"
    flag.touch()
    env = _env(CUEBENCH_TEST_FLAG=flag)
    cmd = [sys.executable, "-m", "cuebench.sim.workbench.report", "--out", str(out), "--notebooks", str(nb), "--quiet"]
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_default_sigint)
    t0 = time.monotonic()
    while not (tmp_path / "mid-run").exists():
        assert proc.poll() is None and time.monotonic() - t0 < 300, proc.stderr.read()
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert (proc.returncode, err) == (130, "report: interrupted\n")
    # nothing of the interrupted study or the run: no page, results, figures, index or temporaries
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == ["logs/01_slow.log"]
    flag.unlink()
    old = os.umask(0o022)
    try:
        rerun = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    finally:
        os.umask(old)
    assert rerun.returncode == 0, rerun.stderr
    assert json.loads((out / "studies" / "01_slow.json").read_text())["headlines"]["second"]["value"] == 2
    files = [p for p in out.rglob("*") if p.is_file()]
    assert {"index.html", "run.json", "summary.md", "01_slow.html"} <= {p.name for p in files}
    assert {str(p.relative_to(out)): oct(p.stat().st_mode & 0o777) for p in files} == \
        {str(p.relative_to(out)): "0o644" for p in files}   # readable by a web server under umask 022


def test_demos_netcdf_is_byte_identical_across_processes(tmp_path, monkeypatch):
    """``cuebench demos`` in a subprocess and in this process (another hash seed, other state)
    write the same bytes: h5py records no times and the attributes hold no date."""
    from cuebench.sim.workbench.cli import main

    argv = ["demos", "--n", "2", "--steps", "20", "--seed", "4"]
    child = subprocess.run([sys.executable, "-m", "cuebench.sim.workbench.cli", *argv, "--out", str(tmp_path / "a.nc")],
                           env=_env(PYTHONHASHSEED="123"), capture_output=True, text=True, timeout=600)
    assert child.returncode == 0, child.stderr
    assert main([*argv, "--out", str(tmp_path / "b.nc")]) == 0
    assert (tmp_path / "a.nc").read_bytes() == (tmp_path / "b.nc").read_bytes()
    # and the cue annotation of it, twice
    for name in ("c1.nc", "c2.nc"):
        assert main(["cues", str(tmp_path / "a.nc"), "--out", str(tmp_path / name), "--no-speech"]) == 0
    assert (tmp_path / "c1.nc").read_bytes() == (tmp_path / "c2.nc").read_bytes()
