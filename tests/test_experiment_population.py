"""``cuebench experiment`` over the teacher population: presets, --spread, --cue-reliability, novelty from the file."""
import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import experiment as exp
from cuebench.sim.teacher.sessions import new_situations, session_demos
from cuebench.sim.workbench.cli import main
from cuebench.sim.world.situations import Situation, nearest_distance

NONE = [exp.Condition("none")]


@pytest.fixture(scope="module")
def near_copies(tmp_path_factory):
    """2 sessions x 2 situations of near-copies 1 cm apart with chance-level cues, through the CLI."""
    out = tmp_path_factory.mktemp("pop") / "e.nc"
    code = main(["experiment", "--teacher", "graded", "--spread", "0.01", "--cue-reliability", "0",
                 "--conditions", "none", "--demos", "2", "--sessions", "2", "--situations", "2", "--seed", "31",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    return xr.load_dataset(out)


def test_file_records_the_teacher_and_what_was_demonstrated(near_copies):
    ds = near_copies
    assert ds.attrs["teacher"] == "graded" and ds.attrs["spread"] == 0.01 and ds.attrs["cue_reliability"] == 0.0
    assert ds["demo_cylinder"].dims == ("session", "demo", "space") and ds["demo_cube_yaw"].dims == ("session", "demo")
    for k, s in enumerate(exp.session_seeds(31, 2)):
        shown = session_demos("graded", 2, s, cues=False, spread=0.01, cue_reliability=0.0)   # the same session again
        np.testing.assert_array_equal(ds["demo_cylinder"].values[k], shown["position_cylinder"].values)
        np.testing.assert_array_equal(ds["demo_cube"].values[k], shown["position_cube"].values)
        np.testing.assert_array_equal(ds["demo_cube_yaw"].values[k], shown["yaw_cube"].values)
    assert (ds["cue_gaze"] == 0).all() and (ds["cue_stress"] == 0).all() and (ds["cue_gaze_timing"] == 0).all()


def test_novelty_from_the_file_is_the_nearest_demonstrated_distance(near_copies):
    ds = near_copies
    nov = exp.novelty(ds)
    assert nov.dims == ("session", "situation") and (nov > 0).all()
    for k, s in enumerate(ds["session"].values):
        shown = [Situation(cylinder=ds["demo_cylinder"].values[k, d], cube=ds["demo_cube"].values[k, d],
                           cylinder_yaw=float(ds["demo_cylinder_yaw"].values[k, d]),
                           cube_yaw=float(ds["demo_cube_yaw"].values[k, d]))
                 for d in range(ds.sizes["demo"])]
        np.testing.assert_allclose(nov.values[k], nearest_distance(new_situations(2, int(s)), shown), atol=1e-12)
    with pytest.raises(CuebenchError, match="demo_cube"):
        exp.novelty(ds.drop_vars("demo_cube"))


def test_profile_population_is_drawn_per_session_and_recorded(monkeypatch):
    monkeypatch.setattr(exp, "run_episode", lambda model, sit, kw: {"success": False, "grasp_error": None,
                                                                    "drop_error": None})
    seeds = exp.session_seeds(32, 2)
    ds = exp.run_experiment("different", 2, NONE, seeds, 1)
    assert ds.attrs["spread"] == -1.0 and ds.attrs["cue_reliability"] == -1.0
    assert ds.attrs["preparation_cpu_s"] > 0 and ds.attrs["episodes_cpu_s"] >= 0
    for k, s in enumerate(seeds):
        attrs = session_demos("different", 2, s, cues=False).attrs
        assert ds["cue_gaze"].values[k] == attrs["cue_gaze"] and ds["cue_stress"].values[k] == attrs["cue_stress"]
    assert ds["cue_gaze"].values[0] != ds["cue_gaze"].values[1]     # sessions differ in cue quality


@pytest.mark.parametrize("args,msg", [
    (["--teacher", "wat"], "--teacher"),
    (["--spread", "-0.01"], "--spread"),
    (["--spread", "0.5"], "--spread"),
    (["--spread", "nan"], "--spread"),
    (["--cue-reliability", "1.5"], "--cue-reliability"),
    (["--cue-reliability", "-0.1"], "--cue-reliability"),
    (["--cue-reliability", "nan"], "--cue-reliability"),
])
def test_bad_teacher_settings_are_one_line_and_write_nothing(tmp_path, capsys, args, msg):
    code = main(["experiment", *args, "--sessions", "2", "--situations", "1", "--out", str(tmp_path / "o.nc")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and err[0].startswith("cuebench: error:") and msg in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_bad_teacher_settings_in_python_fail_before_any_work(monkeypatch):
    monkeypatch.setattr(exp, "session_demos", lambda *a, **k: pytest.fail("ran a session"))
    for kw, msg in (({"spread": 0.2}, "spread"), ({"cue_reliability": 2.0}, "cue_reliability"),
                    ({"cue_reliability": "high"}, "cue_reliability")):
        with pytest.raises(CuebenchError, match=msg):
            exp.run_experiment("naive", 2, NONE, [1, 2], 1, **kw)
    with pytest.raises(CuebenchError, match="teacher"):
        exp.run_experiment("novice", 2, NONE, [1, 2], 1)
