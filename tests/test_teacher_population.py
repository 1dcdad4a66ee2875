"""Teachers as a population: near-copies in every frame variable, --spread, presets, cue reliability."""
import numpy as np
import pytest
from cuebench.models.common.data import load_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.sim import world as W
from cuebench.sim.teacher.demonstrator import MAX_SPREAD, NAIVE_SPREAD, Teacher
from cuebench.sim.teacher.population import (
    CONSISTENT,
    INCONSISTENT,
    CuePopulation,
    CueReliability,
)
from cuebench.sim.world.situations import (
    YAW_LEVER,
    nearest_distance,
    sample_situations,
    situation_features,
)


@pytest.fixture(scope="module")
def situation():
    return W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)


def frame_variables(sits):
    """Every variable of the situations that enters a frame or the physics: (m, 6) in m and rad."""
    return np.array([np.r_[s.cylinder[:2], s.cube[:2], s.cylinder_yaw, s.cube_yaw] for s in sits])


# -- near-copies ---------------------------------------------------------------------------------------
def test_naive_is_a_near_copy_in_every_frame_variable():
    table = frame_variables(sample_situations(300, np.random.default_rng(0))).std(axis=0)  # over the table
    for seed in range(4):
        nv = frame_variables(Teacher("naive", seed=seed).situations(8))
        sd_n = nv.std(axis=0, ddof=1)
        assert np.all(sd_n[:4] < 2.5 * NAIVE_SPREAD)               # positions: mm
        assert np.all(sd_n[4:] < 2.5 * NAIVE_SPREAD / YAW_LEVER)   # yaws: about 2 degrees
        assert np.all(sd_n < 0.3 * table)


def test_naive_demo_set_frames_are_near_copies():
    ds = Teacher("naive", seed=7).demo_set(4, n_steps=30)
    for v in ("position_cylinder", "position_cube"):
        assert float(ds[v].sel(space=["x", "y"]).std("demo", ddof=1).max()) < 3 * NAIVE_SPREAD + 0.002  # + vision
    for v in [v for v in ds if str(v).startswith("yaw_")]:
        assert float(ds[v].std(ddof=1)) < 3 * NAIVE_SPREAD / YAW_LEVER
    assert ds.attrs["spread"] == -1.0 and ds.attrs["teacher"] == "naive"


@pytest.mark.parametrize("spread", [0.002, 0.01])
def test_spread_gives_the_asked_standard_deviation(spread):
    sits = Teacher("expert", seed=3, spread=spread).situations(40)
    f = frame_variables(sits)
    pos = np.sqrt(np.mean(f[:, :4].var(axis=0, ddof=1)))
    yaw = np.sqrt(np.mean(f[:, 4:].var(axis=0, ddof=1)))
    assert abs(pos / spread - 1) < 0.3
    assert abs(yaw / (spread / YAW_LEVER) - 1) < 0.3


def test_cli_demos_spread(tmp_path):
    from cuebench.sim.workbench.cli import main

    out = tmp_path / "s.nc"
    assert main(["demos", "--spread", "0.01", "--n", "3", "--seed", "5", "--steps", "20", "--out", str(out)]) == 0
    ds = load_demo_set(out)
    sits = Teacher("expert", seed=5, spread=0.01).situations(3)   # what the command's teacher demonstrated
    np.testing.assert_allclose(ds["position_cube"].sel(space=["x", "y"]).values,
                               [s.cube[:2] for s in sits], atol=0.005)  # vision noise 1 mm
    np.testing.assert_allclose(ds["yaw_cube"].values, [s.cube_yaw for s in sits], atol=1e-9)
    assert ds.attrs["spread"] == 0.01


# -- presets -------------------------------------------------------------------------------------------
def test_expert_covers_the_table_better_than_chance():
    """Test situations lie nearer the expert's demonstrations than to independent random ones (5 sessions)."""
    near = {"expert": [], "different": [], "graded": []}
    for seed in range(5):
        test = sample_situations(60, np.random.default_rng(1000 + seed))
        for p in near:
            near[p].append(nearest_distance(test, Teacher(p, seed=seed).situations(6)).mean())
    ex, rnd, gr = (np.array(near[p]) for p in ("expert", "different", "graded"))
    assert np.all(ex < rnd)
    assert ex.mean() < 0.85 * rnd.mean() and ex.mean() < gr.mean()


def test_different_teacher_is_inconsistent_but_precise(situation):
    stats = {}
    for p in ("expert", "different"):
        t = Teacher(p, seed=2, cue_reliability=1.0)
        plans = [t.plan(situation) for _ in range(10)]
        dur = [pl["t"][-1] for pl in plans]
        peak = [pl["hand"][:, 2].max() for pl in plans]
        grasp_err = [np.linalg.norm(pl["hand"][np.searchsorted(pl["t"], pl["events"]["grasp"]), :2]
                                    - situation.cylinder[:2]) for pl in plans]
        still = [np.mean(np.linalg.norm(np.diff(pl["hand"], axis=0), axis=1) < 1e-5) for pl in plans]
        stats[p] = dict(dur=np.std(dur), peak=np.std(peak), grasp=np.max(grasp_err), still=np.mean(still))
    assert stats["different"]["dur"] > 2 * stats["expert"]["dur"]
    assert stats["different"]["peak"] > 1.5 * stats["expert"]["peak"]
    assert stats["different"]["still"] > stats["expert"]["still"] + 0.02  # pauses and hesitations
    assert stats["different"]["grasp"] < 0.006 and stats["expert"]["grasp"] < 0.006
    assert Teacher("different").style is INCONSISTENT and Teacher("graded").style is CONSISTENT


def test_graded_moves_progressively():
    feat = lambda ss: situation_features(ss)[:, :4]  # noqa: E731
    gr = feat(Teacher("graded", seed=0).situations(8))
    steps = np.linalg.norm(np.diff(gr, axis=0), axis=1)
    assert steps.max() < 0.15 and steps.min() > 0.01


# -- cue reliability -----------------------------------------------------------------------------------
def test_reliability_one_reproduces_the_scripted_cues(situation):
    """Numbers recorded from the scripted teacher before cue reliability existed (same seed, same situation)."""
    for p in ("expert", "naive"):
        pl = Teacher(p, seed=11, cue_reliability=1.0).plan(situation)
        assert pl["t"].size == 849
        assert pl["events"]["this"] == pytest.approx(2.590274102103442, abs=1e-12)
        assert pl["events"]["there"] == pytest.approx(6.2925437831169235, abs=1e-12)
        assert float(pl["gaze_point"].sum()) == pytest.approx(6.938963051439767, abs=1e-9)
        assert float(pl["hand"].sum()) == pytest.approx(78.96874917286374, abs=1e-9)
    assert Teacher(seed=0, cue_reliability=1.0).cue_reliability.perfect


def _looked_at_cylinder_before(pl, situation, event):
    t, g = pl["t"], pl["gaze_point"]
    m = (t > pl["events"][event] - 0.5) & (t < pl["events"][event])
    d_cyl = np.linalg.norm(g[m, :2] - situation.cylinder[:2], axis=1)
    d_cube = np.linalg.norm(g[m, :2] - situation.cube[:2], axis=1)
    return np.median(d_cyl) < np.median(d_cube)


def test_reliability_zero_is_chance(situation):
    n = 30
    right = {}
    near_speech = {}
    for r in (1.0, 0.0):
        t = Teacher("expert", seed=4, cue_reliability=r)
        plans = [t.plan(situation) for _ in range(n)]
        right[r] = np.mean([_looked_at_cylinder_before(p, situation, "grasp") for p in plans]
                           + [not _looked_at_cylinder_before(p, situation, "release") for p in plans])
        near_speech[r] = np.mean([abs(p["events"]["this"] - p["events"]["grasp"]) < 0.5 for p in plans])
    assert right[1.0] == 1.0 and near_speech[1.0] > 0.95
    assert abs(right[0.0] - 0.5) < 0.15          # 60 glances: chance is 0.5 +- 0.065
    assert near_speech[0.0] < 0.35               # uniform over ~8 s: about 1 s of it is within 0.5 s


def test_cue_population_per_session():
    a, b = Teacher("expert", seed=1).cue_reliability, Teacher("expert", seed=2).cue_reliability
    assert a != b and a == Teacher("expert", seed=1).cue_reliability
    draws = {p: [Teacher(p, seed=s).cue_reliability for s in range(30)] for p in ("expert", "naive")}
    g = {p: np.mean([d.gaze for d in v]) for p, v in draws.items()}
    assert g["expert"] > 0.9 and 0.6 < g["naive"] < 0.85
    assert np.mean([d.gaze_timing for d in draws["naive"]]) > np.mean([d.gaze_timing for d in draws["expert"]])
    # the cue draw has a stream of its own: same situations and motion whatever the reliability
    s1 = frame_variables(Teacher("naive", seed=3).situations(3))
    s2 = frame_variables(Teacher("naive", seed=3, cue_reliability=0.2).situations(3))
    np.testing.assert_array_equal(s1, s2)


def test_jittered_cues_still_near_the_events(situation):
    rel = CueReliability(gaze=1.0, gaze_timing=0.2, gaze_duration=0.5, stress=1.0, stress_timing=0.2)
    t = Teacher("expert", seed=6, cue_reliability=rel)
    plans = [t.plan(situation) for _ in range(10)]
    for p in plans:
        assert p["events"]["this"] < p["events"]["there"]
        assert np.all(np.isfinite(p["gaze_point"]))
    off = [abs(p["events"]["this"] - p["events"]["grasp"]) for p in plans]
    assert 0.05 < np.mean(off) < 0.8


# -- bad values ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, msg", [
    (dict(spread=-0.01), "spread"), (dict(spread=MAX_SPREAD * 2), "spread"), (dict(spread="1cm"), "spread"),
    (dict(cue_reliability=1.5), "probability"), (dict(cue_reliability="high"), "cue_reliability"),
    (dict(cue_reliability={"gaze": -0.1}), "gaze"), (dict(cue_reliability={"glance": 1}), "unknown"),
    (dict(cue_reliability={"stress_timing": -1}), "stress_timing"),
])
def test_bad_teacher_settings(kw, msg):
    with pytest.raises(CuebenchError, match=msg):
        Teacher("expert", seed=0, **kw)


def test_bad_population_and_style():
    with pytest.raises(CuebenchError, match="Beta"):
        CuePopulation(gaze=(0.0, 1.0))
    with pytest.raises(CuebenchError, match="range"):
        CuePopulation(gaze_timing=(0.2, 0.1))
    with pytest.raises(CuebenchError, match="hesitation"):
        type(CONSISTENT)(hesitation=2.0)


@pytest.mark.parametrize("cmd, args, msg", [
    ("demos", ["--spread", "-1"], "spread"), ("demos", ["--cue-reliability", "2"], "cue"),
    ("demos", ["--teacher", "lazy"], "--teacher"),
    ("evaluate", ["--spread", "0.5", "--json", "x.json"], "spread"),
    ("evaluate", ["--cue-reliability", "-0.5", "--json", "x.json"], "cue"),
    ("evaluate", ["--bic-points", "0", "--json", "x.json"], "--bic-points"),
])
def test_cli_bad_teacher_settings(tmp_path, capsys, cmd, args, msg):
    from cuebench.sim.workbench.cli import main

    argv = [cmd] + (["--out", str(tmp_path / "o.nc")] if cmd == "demos" else []) + args
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error:") and msg in err[0]
    assert not any(tmp_path.iterdir())


def test_evaluate_passes_the_teacher_settings_and_records_novelty():
    from cuebench.sim.loop.evaluate import evaluate
    from cuebench.sim.teacher.sessions import new_situations

    res = evaluate("naive", 2, "none", 1, seed=3, spread=0.01, cue_reliability=0.5)
    assert res["spread"] == 0.01 and res["cue_reliability"]["gaze"] == 0.5
    assert res["cue_reliability"]["gaze_timing"] == 0.0
    dem = np.array(res["demonstrated"])
    f = situation_features(new_situations(1, 3))
    assert res["outcomes"][0]["novelty"] == pytest.approx(np.min(np.linalg.norm(dem - f, axis=1)), abs=1e-12)
    with pytest.raises(CuebenchError, match="teacher"):
        evaluate("sloppy", 2, "none", 1, seed=3)


def test_cue_reliability_leaves_situations_and_motion_paired(situation):
    """Only the cues change with the reliability: same situations, hand paths and events of the motion."""
    a = Teacher("expert", seed=8, cue_reliability=1.0)
    b = Teacher("expert", seed=8, cue_reliability=CueReliability(gaze=0.0, gaze_timing=0.3, gaze_duration=1.0,
                                                                  stress=0.0, stress_timing=0.3))
    np.testing.assert_array_equal(frame_variables(a.situations(3)), frame_variables(b.situations(3)))
    for _ in range(3):
        pa, pb = a.plan(situation), b.plan(situation)
        np.testing.assert_array_equal(pa["hand"], pb["hand"])
        assert pa["events"]["grasp"] == pb["events"]["grasp"]
        assert not np.array_equal(pa["gaze_point"], pb["gaze_point"])


def test_a_situation_the_teacher_cannot_show_is_moved_a_little():
    """A chosen situation the arm cannot demonstrate is replaced by a nearby one; the others stay as chosen."""
    from cuebench.sim.teacher.demonstrator import Teacher
    from cuebench.sim.teacher.sessions import seeds, session_demos

    seed = 4006531922          # a graded session whose 4th situation the teacher cannot plan
    chosen = Teacher("graded", seed=seeds(seed)["teacher"]).situations(5)
    ds = session_demos("graded", 5, seed, cues=False)
    moved = np.linalg.norm(ds["position_cylinder"].values[:, :2] - np.array([s.cylinder[:2] for s in chosen]), axis=1)
    assert np.all(moved[[0, 1, 2, 4]] < 0.005) and 0.005 < moved[3] < 0.08


def test_given_situations_are_demonstrated_as_given(monkeypatch):
    from cuebench.sim.teacher import demonstrator as dm

    real, calls = dm.Teacher.plan, []

    def fails_first(self, situation, *a, **k):
        calls.append(situation)
        if len(calls) == 1:
            raise dm.UnplannableSituation("teacher: could not plan")
        return real(self, situation, *a, **k)

    monkeypatch.setattr(dm.Teacher, "plan", fails_first)
    t = dm.Teacher("different", seed=3)
    sits = t.situations(2)
    with pytest.raises(dm.UnplannableSituation):
        dm.Teacher("different", seed=3).demo_set(2, situations=sits)
    calls.clear()
    ds = dm.Teacher("different", seed=3).demo_set(2)
    assert ds.sizes["demo"] == 2 and calls[1] is not calls[0] and calls[1] != calls[0]
