"""Cue faults (cuebench.sim.teacher.faults): each changes the cue traces as stated and nothing else."""
from __future__ import annotations

import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import cue_product
from cuebench.sim.loop.experiment import one_cue, run_experiment
from cuebench.sim.loop.protocol import condition
from cuebench.sim.teacher import cues
from cuebench.sim.teacher.faults import CUE_FAULTS, check_cue_fault, narration_stress
from cuebench.sim.teacher.sessions import session_demos

SEED = 11


@pytest.fixture(scope="module")
def correct():
    return session_demos("naive", 2, SEED, cue_reliability=1.0)


@pytest.fixture(scope="module")
def faulty():
    return {f: session_demos("naive", 2, SEED, cue_fault=f, cue_reliability=1.0) for f in CUE_FAULTS if f != "none"}


def _changed(a, b):
    return sorted(v for v in a.data_vars if not np.array_equal(a[v].values, b[v].values))


#: What each fault may change: the cue traces it acts on (and, for swap-gaze, where the head looks).
CHANGES = {"swap-gaze": ["head_direction", "p_gaze"], "swap-speech": ["p_speech"], "shift": ["p_gaze", "p_speech"],
           "gaze-off": ["p_gaze"], "speech-off": ["p_speech"]}


@pytest.mark.parametrize("fault", sorted(CHANGES))
def test_a_fault_changes_its_cue_traces_and_nothing_else(correct, faulty, fault):
    ds = faulty[fault]
    assert _changed(correct, ds) == CHANGES[fault]   # motion, objects, events, gaze flags, other cue identical
    assert ds.attrs["cue_fault"] == fault and correct.attrs["cue_fault"] == "none"


def test_shift_is_both_traces_late_by_half_the_demonstration(correct, faulty):
    T = correct.sizes["time"]
    for v in ("p_gaze", "p_speech"):
        np.testing.assert_array_equal(faulty["shift"][v].values, np.roll(correct[v].values, T // 2, axis=1))


def test_gaze_off_is_uniform_saliency(correct, faulty):
    p = faulty["gaze-off"]["p_gaze"].values
    np.testing.assert_array_equal(p, np.full_like(p, 1.0 / correct.sizes["object"]))


def test_swap_gaze_marks_the_other_object_before_each_event(correct, faulty):
    t = correct["time"].values
    for k in range(correct.sizes["demo"]):
        for event, right, wrong in (("grasp_time", "cylinder", "cube"), ("release_time", "cube", "cylinder")):
            te = float(correct[event].values[k])
            before = (t > te - 0.5) & (t <= te)
            for ds, looked in ((correct, right), (faulty["swap-gaze"], wrong)):
                p = ds["p_gaze"].isel(demo=k)
                assert float(p.sel(object=looked)[before].mean()) > 0.8


def test_speech_faults_take_the_stress_off_the_events(correct, faulty):
    t = correct["time"].values
    for k in range(correct.sizes["demo"]):
        near = np.zeros(t.size, bool)
        for event in ("this_time", "there_time"):
            near |= (t >= float(correct[event].values[k])) & (t <= float(correct[event].values[k]) + 0.5)
        heard = correct["p_speech"].values[k, near].mean()
        for fault in ("swap-speech", "speech-off"):
            # the detector trained on many real voices hears espeak's stress less sharply than one
            # trained on a few, so the fault lowers p^S near the events by about a third, not a half
            assert faulty[fault]["p_speech"].values[k, near].mean() < 0.7 * heard


def test_the_fault_is_the_sessions_so_reannotating_keeps_it(faulty):
    again = cues.annotate(faulty["gaze-off"], seed=0, cues=("gaze",))
    assert again.attrs["cue_fault"] == "gaze-off"
    np.testing.assert_array_equal(again["p_gaze"].values, faulty["gaze-off"]["p_gaze"].values)
    with pytest.raises(CuebenchError, match="swap-gaze lives in the teacher's head"):
        cues.annotate(faulty["gaze-off"], cue_fault="swap-gaze", cues=("gaze",))
    with pytest.raises(CuebenchError, match="swap-gaze lives in the teacher's head"):
        cues.annotate(faulty["swap-gaze"], cue_fault="none", cues=("gaze",))


def test_bad_fault_values():
    for bad in ("swap", "", None.__class__.__name__, 3):
        with pytest.raises(CuebenchError, match="cue fault: expected one of none, swap-gaze"):
            check_cue_fault(bad)
    assert check_cue_fault(None) == "none"
    assert [narration_stress(f) for f in CUE_FAULTS] == ["correct", "correct", "swap", "correct", "correct", "none"]
    with pytest.raises(CuebenchError, match="cue fault"):
        session_demos("naive", 2, SEED, cue_fault="gaze")


@pytest.mark.parametrize("argv", [
    ["demos", "--cue-fault", "wander", "--out", "{tmp}/o.nc"],
    ["cues", "{tmp}/missing.nc", "--cue-fault", "swap", "--out", "{tmp}/o.nc"],
    ["evaluate", "--cue-fault", "late", "--json", "{tmp}/o.json"],
    ["experiment", "--cue-fault", "shifted", "--out", "{tmp}/o.nc"],
])
def test_cli_bad_cue_fault_is_one_line_exit_2(tmp_path, capsys, argv):
    from cuebench.sim.workbench.cli import main

    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error: --cue-fault: expected one of none, swap-gaze")
    assert list(tmp_path.iterdir()) == []


def test_one_cue_leaves_that_cue_as_the_joint_cue(correct):
    gaze = correct["p_gaze"].transpose("demo", "time", "object").values
    speech = correct["p_speech"].transpose("demo", "time").values
    for name, other, alone in (("gaze", "p_speech", gaze), ("speech", "p_gaze", np.repeat(speech[..., None], 2, -1))):
        ds = one_cue(correct, name)
        assert np.all(ds[other].values == 1.0)
        np.testing.assert_array_equal(ds[f"p_{name}"].values, correct[f"p_{name}"].values)
        w = cue_product({"gaze": ds["p_gaze"].transpose("demo", "time", "object").values,
                         "speech": ds["p_speech"].transpose("demo", "time").values})   # (demo, object, time)
        np.testing.assert_array_equal(w, alone.transpose(0, 2, 1))
    with pytest.raises(CuebenchError, match="no p_pointing"):
        one_cue(correct, "pointing")
    assert condition("bayes-gaze").only_cue == "gaze" and condition("bayes-speech").only_cue == "speech"
    assert condition("bayes").only_cue is None


def test_the_experiment_records_its_sessions_fault():
    ds = run_experiment("naive", 2, [condition("none")], [SEED, SEED + 1], 1, cue_fault="speech-off")
    assert ds.attrs["cue_fault"] == "speech-off" and ds.attrs["sensor_noise"] == 1.0
    with pytest.raises(CuebenchError, match="cue fault"):
        run_experiment("naive", 2, [condition("none")], [SEED, SEED + 1], 1, cue_fault="off")


def test_cli_demos_then_cues_keep_the_sessions_fault(tmp_path, capsys):
    from cuebench.models.common.data import load_demo_set
    from cuebench.sim.workbench.cli import main

    raw, cued = tmp_path / "set.nc", tmp_path / "cued.nc"
    assert main(["demos", "--teacher", "naive", "--n", "2", "--seed", "3", "--steps", "40", "--cue-fault", "swap-gaze",
                 "--out", str(raw)]) == 0
    assert load_demo_set(raw).attrs["cue_fault"] == "swap-gaze"
    assert main(["cues", str(raw), "--no-speech", "--out", str(cued)]) == 0
    assert load_demo_set(cued).attrs["cue_fault"] == "swap-gaze"
    capsys.readouterr()
    assert main(["cues", str(raw), "--no-speech", "--cue-fault", "gaze-off", "--out", str(tmp_path / "x.nc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "swap-gaze lives in the teacher's head traces" in err[0]
