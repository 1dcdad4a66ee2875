"""The simulated teacher: sensors, demonstrations, gaze, profiles, kinesthetic teaching, CLI, physical replay."""
import numpy as np
import pytest
from cuebench.models.common.data import load_demo_set, validate_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.sim import world as W
from cuebench.sim.loop.replay import joints_for
from cuebench.sim.robot import kinematics as k
from cuebench.sim.robot.urdf import VELOCITY
from cuebench.sim.teacher import sensors
from cuebench.sim.teacher.demonstrator import Teacher
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def situation():
    return W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)


def angle_to(rec, point):
    hp, hd = rec.traces["head_position"], rec.traces["head_direction"]
    d = np.r_[point[:2], W.TABLE_Z] - hp
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(d * hd, axis=1), -1, 1)))


# -- sensors -------------------------------------------------------------------------------------------
def test_orientation_pipeline_exact_without_noise():
    Q = np.random.default_rng(0).uniform(k.JOINT_LIMITS[:, 0] + 0.05, k.JOINT_LIMITS[:, 1] - 0.05, (500, 4))
    Q[:, 1] = np.clip(Q[:, 1], -1.5, 0.0)  # away from the roll branch past -90 deg
    f = k.arm_frames(Q)
    torso = Rotation.from_rotvec(np.random.default_rng(1).normal(0, 0.05, (500, 3))).as_matrix()
    qt = [sensors.measure(R, noise=None) for R in (torso, torso @ f["R3"], torso @ f["R4"])]
    np.testing.assert_allclose(sensors.joints_from_orientations(*qt), Q, atol=1e-9)


def test_orientation_noise_is_realistic():
    rng = np.random.default_rng(2)
    n = 6000
    R = np.broadcast_to(np.eye(3), (n, 3, 3))
    err = Rotation.from_quat(sensors.measure(R, noise=sensors.OrientationNoise(), rng=rng)).magnitude()
    rms = np.degrees(np.sqrt(np.mean(err ** 2)))
    assert 0.6 < rms < 2.5  # about 1.2 deg RMS, an X-Sens MTx's dynamic accuracy
    # Correlated (filter error and drift), not white: neighbouring samples nearly equal.
    v = sensors.error_rotvecs(n, 100.0, sensors.OrientationNoise(), rng)
    assert np.corrcoef(v[:-1, 0], v[1:, 0])[0, 1] > 0.9


def test_encoders_209_counts_per_degree():
    q = np.radians([10.0, -45.0, 0.0, -90.0])
    np.testing.assert_array_equal(sensors.encode(q), [2090, -9405, 0, -18810])
    qq = np.random.default_rng(0).uniform(-2, 2, 1000)
    assert np.abs(sensors.decode(sensors.encode(qq)) - qq).max() <= np.radians(0.5 / 209) + 1e-15


def test_sensor_bad_input():
    with pytest.raises(CuebenchError, match="unit quaternions"):
        sensors.matrices(np.ones((3, 4)))
    with pytest.raises(CuebenchError, match="same number"):
        q = np.tile([0, 0, 0, 1.0], (3, 1))
        sensors.joints_from_orientations(q, q, q[:2])


# -- demonstrations ------------------------------------------------------------------------------------
def test_demonstration_structure(situation):
    rec = Teacher("expert", seed=0).demonstrate(situation)
    assert np.allclose(np.diff(rec.t), 0.01)
    assert 6.0 < rec.duration < 11.0
    ev = rec.events
    assert rec.t[0] < ev["grasp"] < ev["release"] < rec.t[-1]
    assert abs(ev["this"] - ev["grasp"]) < 0.8 and abs(ev["there"] - ev["release"]) < 0.8
    # The hand path is FK of the recorded (sensor-derived) joints, inside the ranges.
    np.testing.assert_allclose(rec.hand, k.forward_batch(rec.joints), atol=1e-12)
    assert k.within_limits(rec.joints).all()
    np.testing.assert_allclose(np.linalg.norm(rec.traces["head_direction"], axis=1), 1.0, atol=1e-9)
    assert rec.traces["head_position"].shape == (rec.t.size, 3)
    # Gripper: closed around the grasp, open at the start and the end.
    g = rec.gripper
    i_g, i_r = int(ev["grasp"] * 100), int(ev["release"] * 100)
    assert g[0] == 0 and g[-1] == 0 and g[i_g + 20: i_r - 20].min() == 1.0
    # Vision noise on object positions: about a millimetre.
    assert np.linalg.norm(rec.objects["cylinder"][0] - situation.cylinder) < 0.006


def test_grasp_and_release_precise_transport_variable(situation):
    t = Teacher("expert", seed=1, sensor_noise=0.0)
    plans = [t.plan(situation) for _ in range(8)]
    at = lambda p, tt: p["hand"][int(round(tt * 100))]  # noqa: E731
    grasp = np.array([at(p, p["events"]["grasp"]) for p in plans])
    release = np.array([at(p, p["events"]["release"]) for p in plans])
    mid = np.array([at(p, 0.5 * (p["events"]["grasp"] + p["events"]["release"])) for p in plans])
    assert np.linalg.norm(grasp - situation.cylinder, axis=1).max() < 0.006
    assert np.linalg.norm(release[:, :2] - situation.cube[:2], axis=1).max() < 0.006
    assert mid.std(0).sum() > 3 * grasp.std(0).sum()
    # Bell-shaped carry: the middle of the transport is well above the release point.
    assert np.all(mid[:, 2] > release[:, 2] + 0.02)
    # Random timing: durations differ between demonstrations.
    assert np.ptp([p["t"][-1] for p in plans]) > 0.3


def test_sensor_noise_reaches_hand_path(situation):
    clean = Teacher("expert", seed=4, sensor_noise=0.0).demonstrate(situation)
    noisy = Teacher("expert", seed=4, sensor_noise=1.0).demonstrate(situation)
    assert clean.t.size == noisy.t.size  # same plan, different sensors
    err = np.linalg.norm(noisy.hand - clean.hand, axis=1)
    assert 0.0005 < np.sqrt(np.mean(err ** 2)) < 0.015


def test_gaze_follows_fig7(situation):
    for seed in range(3):
        rec = Teacher("expert", seed=seed).demonstrate(situation)
        g, r = rec.events["grasp"], rec.events["release"]
        before_grasp = (rec.t > g - 0.6) & (rec.t < g)
        before_release = (rec.t > r - 0.6) & (rec.t < r)
        assert np.median(angle_to(rec, situation.cylinder)[before_grasp]) < 4.0
        assert np.median(angle_to(rec, situation.cube)[before_release]) < 4.0
        assert np.median(angle_to(rec, situation.cube)[before_grasp]) > 6.0


def test_cue_fault_swap_gaze_moves_the_head_not_the_hand(situation):
    rec = Teacher("expert", seed=0, cue_fault="swap-gaze").demonstrate(situation)
    g, r = rec.events["grasp"], rec.events["release"]
    assert np.median(angle_to(rec, situation.cube)[(rec.t > g - 0.6) & (rec.t < g)]) < 4.0
    assert np.median(angle_to(rec, situation.cylinder)[(rec.t > r - 0.6) & (rec.t < r)]) < 4.0
    plain = Teacher("expert", seed=0).demonstrate(situation)
    np.testing.assert_array_equal(rec.hand, plain.hand)
    np.testing.assert_array_equal(rec.t, plain.t)


def test_graded_covers_progressively_naive_repeats():
    feat = lambda ss: np.array([np.r_[s.cylinder[:2], s.cube[:2]] for s in ss])  # noqa: E731
    ex = feat(Teacher("graded", seed=0).situations(8))
    nv = feat(Teacher("naive", seed=0).situations(8))
    spread = lambda f: np.sqrt(np.mean(np.sum((f - f.mean(0)) ** 2, axis=1)))  # noqa: E731
    assert spread(ex) > 5 * spread(nv)
    assert spread(nv) < 0.015
    # Graded: each expert step is moderate, and it does not come back to where it has been.
    steps = np.linalg.norm(np.diff(ex, axis=0), axis=1)
    assert steps.max() < 0.15 and steps.min() > 0.01
    # Same seed, same situations.
    np.testing.assert_array_equal(ex, feat(Teacher("graded", seed=0).situations(8)))


def test_demo_set_format(tmp_path):
    ds = Teacher("naive", seed=2).demo_set(3, n_steps=50)
    validate_demo_set(ds)
    assert ds.sizes["demo"] == 3 and ds.sizes["time"] == 50
    for v in ("hand", "joints", "gripper", "position_cylinder", "position_cube", "yaw_cube", "grasp_time",
              "release_time", "head_position", "head_direction", "this_time", "there_time"):
        assert v in ds
    assert ds["head_direction"].dims == ("demo", "time", "space")
    assert np.all(ds["grasp_time"] < ds["release_time"]) and float(ds["release_time"].max()) < 8.0
    assert ds.attrs["teacher"] == "naive"
    from cuebench.models.common.data import save_demo_set

    path = save_demo_set(ds, tmp_path / "d.nc")
    back = load_demo_set(path)
    np.testing.assert_allclose(back["hand"].values, ds["hand"].values)


def test_kinesthetic_partial_demonstration(situation):
    t = Teacher("expert", seed=5)
    plan = Teacher("expert", seed=5).plan(situation)  # same rng stream: the teacher's own motion
    q_robot = np.tile(plan["joints"][0], (len(plan["t"]), 1))  # a robot that does not move
    rec = t.kinesthetic(situation, q_robot, 0.01, joints=(0, 3), gripper=plan["gripper"], guide="joints")
    res = np.radians(0.5 / 209) + 1e-12
    assert np.abs(rec.joints[:, 0] - plan["joints"][:, 0]).max() <= res + 1e-3
    assert np.abs(rec.joints[:, [1, 2]] - q_robot[:, [1, 2]]).max() <= res
    # Encoder readings: multiples of one count.
    counts = np.degrees(rec.joints) * 209
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
    np.testing.assert_allclose(rec.hand, k.forward_batch(rec.joints), atol=1e-12)
    assert rec.events["grasp"] < rec.events["release"]


def test_kinesthetic_hand_guidance(situation):
    """guide="hand": the held joints steer the hand toward the teacher's own hand path."""
    plan = Teacher("naive", seed=5).plan(situation)
    x_own = k.forward_batch(plan["joints"])
    n = len(plan["t"])
    # a robot whose shoulder roll and torsion are off by 0.15 rad: 3 held joints (0, 1, 3) can undo it
    q_robot = plan["joints"] + np.r_[0.0, 0.15, 0.15, 0.0]
    q_robot = np.clip(q_robot, k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1])
    err = {}
    for guide in ("joints", "hand"):
        rec = Teacher("naive", seed=5).kinesthetic(situation, q_robot, 0.01, joints=(0, 1, 3), gripper=plan["gripper"],
                                                   guide=guide)
        res = np.radians(0.5 / 209) + 1e-12
        assert np.abs(rec.joints[:, 2] - q_robot[:, 2]).max() <= res  # the robot's joint stays the robot's
        err[guide] = np.linalg.norm(rec.hand - x_own, axis=1)
        # replayable by the servos
        assert np.abs(np.diff(rec.joints, axis=0)).max() / 0.01 <= VELOCITY
    assert err["joints"].mean() > 0.01             # copying angles leaves the hand centimetres off
    assert err["hand"].mean() < 0.2 * err["joints"].mean()
    assert np.median(err["hand"]) < 2e-3
    # all four joints held: the teacher's own motion, whatever the guide
    a = Teacher("naive", seed=5).kinesthetic(situation, q_robot, 0.01, joints=(0, 1, 2, 3), gripper=plan["gripper"])
    np.testing.assert_allclose(a.hand, x_own, atol=2e-4)
    assert n == len(a.t)
    with pytest.raises(CuebenchError, match="guide"):
        Teacher("naive", seed=5).kinesthetic(situation, q_robot, 0.01, guide="elbow")


def test_teacher_bad_input(situation):
    with pytest.raises(CuebenchError, match="profile"):
        Teacher("sloppy")
    with pytest.raises(CuebenchError, match="cue fault"):
        Teacher(cue_fault="left")
    with pytest.raises(CuebenchError, match="sensor_noise"):
        Teacher(sensor_noise=-1)
    t = Teacher(seed=0)
    with pytest.raises(CuebenchError, match="at least 1"):
        t.situations(0)
    q = np.tile([1.0, -0.2, 0.0, -1.2], (50, 1))
    with pytest.raises(CuebenchError, match="joints"):
        t.kinesthetic(situation, q, 0.01, joints=(4,))
    with pytest.raises(CuebenchError, match="never closes"):
        t.kinesthetic(situation, q, 0.01, joints=(), gripper=np.zeros(50))
    with pytest.raises(CuebenchError, match="apart"):
        t.demonstrate(W.Situation.on_table([0.15, -0.05], [0.15, -0.07]))


# -- CLI -----------------------------------------------------------------------------------------------
def test_cli_demos(tmp_path, capsys):
    from cuebench.sim.workbench.cli import main

    out = tmp_path / "set.nc"
    assert main(["demos", "--teacher", "naive", "--n", "2", "--seed", "3", "--steps", "40", "--out", str(out)]) == 0
    ds = load_demo_set(out)
    assert ds.sizes["demo"] == 2 and ds.attrs["teacher"] == "naive"
    assert list(tmp_path.iterdir()) == [out]  # atomic write, no temporary left


@pytest.mark.parametrize("args, msg", [
    (["--teacher", "lazy"], "--teacher"), (["--n", "0"], "--n"), (["--out", "x.txt"], "--out"),
    (["--cue-fault", "up"], "--cue-fault"), (["--steps", "1"], "--steps"),
])
def test_cli_demos_bad_args(tmp_path, capsys, args, msg):
    from cuebench.sim.workbench.cli import main

    argv = ["demos", "--out", str(tmp_path / "o.nc")] + args
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cuebench: error:") and msg in err[0]


# -- physics: the teacher's demonstrations stack the cylinder when replayed --------------------------------
@pytest.mark.slow
def test_replayed_demonstrations_stack():
    sits = W.sample_situations(3, np.random.default_rng(11))
    t = Teacher("expert", seed=12)
    with W.StackingWorld() as w:
        for s in sits:
            rec = t.demonstrate(s)
            q, g, dt = joints_for(rec)
            out = w.run_episode(q, g, dt, s)
            assert out.success, out.checks
    # The Jacobian/Lagrange tracker gives the same hand path.
    q2, _, _ = joints_for(rec, "track")
    assert np.abs(k.forward_batch(q2) - k.forward_batch(q)).max() < 1e-5


def test_kinesthetic_set_concatenates_with_observational(situation):
    from cuebench.models.common.data import build_demo_set, concat_demo_sets
    from cuebench.sim.teacher.demonstrator import add_speech_times

    t = Teacher("expert", seed=6)
    obs = t.demo_set(2, n_steps=40)
    plan = t.plan(situation)
    rec = t.kinesthetic(situation, plan["joints"], 0.01, joints=(1,))
    kin = add_speech_times(build_demo_set([rec], n_steps=40), [rec])
    both = concat_demo_sets([obs.drop_attrs(), kin])
    assert both.sizes["demo"] == 3 and float(both["this_time"][2]) < float(both["release_time"][2])
    with pytest.raises(CuebenchError, match="recordings"):
        add_speech_times(kin, [rec, rec])


@pytest.mark.parametrize("profile, expected", [
    ("expert", (9.319340014521922, -94.87283933735551, 0.022524016345373973, 11.552611974449006, 18.277229316297408)),
    ("graded", (6.731337939422616, -96.56433134815762, -0.17305350803560898, 11.24926580330158, 18.70782465644521)),
    ("naive", (11.7997254250405, -83.2520266505961, 0.23948381215427483, 11.0881029004365, 18.31213901770868)),
    ("different", (10.356663383466215, -87.44257654263563, 0.041780261816910774, 11.173003522472854,
                   18.90470203893086)),
])
def test_demo_sets_keep_their_numbers(profile, expected):
    """Same seed, same numbers: pinned sums of a seeded teacher's sets. A change in the order or number of any
    draw of the situation design, the motion or the cue behaviour moves them far beyond the tolerance."""
    ds = Teacher(profile, seed=21).demo_set(3, n_steps=50)
    got = tuple(float(ds[k].sum()) for k in ("hand", "head_direction", "position_cylinder", "this_time", "there_time"))
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_kinesthetic_keeps_its_numbers():
    t = Teacher("naive", seed=21)
    s = t.situations(1)[0]
    k = t.kinesthetic(s, t.plan(s)["joints"][::4], 0.04, joints=(0, 1))
    got = (float(k.hand.sum()), float(k.joints.sum()), k.events["this"], float(k.traces["head_direction"].sum()))
    assert got == pytest.approx((17.704879103866634, -226.8674161519611, 2.9830916751861407, -123.95196381268613),
                                rel=1e-9, abs=1e-9)
