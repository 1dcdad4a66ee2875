"""The PyBullet stacking world: situations, the constraint grasp, the stacking success check, rendering."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim import world as W
from cuebench.sim.robot import kinematics as k
from cuebench.sim.teacher.demonstrator import Teacher


@pytest.fixture(scope="module")
def world():
    with W.StackingWorld() as w:
        yield w


@pytest.fixture(scope="module")
def scripted():
    """A noiseless teacher plan (true joints) for a fixed situation, replayed at 100 Hz."""
    s = W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)
    plan = Teacher("expert", seed=3, sensor_noise=0).plan(s)
    return s, plan


def test_situation_validation():
    s = W.Situation.on_table([0.15, -0.05], [0.15, -0.15], 0.0, 0.1)
    assert s.cylinder[2] == pytest.approx(W.TABLE_Z + W.CYL_HEIGHT / 2)
    assert s.cube[2] == pytest.approx(W.TABLE_Z + W.CUBE_SIZE / 2)
    assert set(s.objects()) == {"cylinder", "cube"}
    with pytest.raises(CuebenchError, match="resting on the table"):
        W.Situation([0.15, -0.05, 0.2], 0.0, s.cube, 0.0)
    with pytest.raises(CuebenchError, match="cube position"):
        W.Situation(s.cylinder, 0.0, [0.1, 0.2], 0.0)
    with pytest.raises(CuebenchError, match="NaN"):
        W.Situation(s.cylinder, np.nan, s.cube, 0.0)


def test_check_situation_rejects_bad_layouts():
    with pytest.raises(CuebenchError, match="apart"):
        W.check_situation(W.Situation.on_table([0.15, -0.05], [0.15, -0.08]))
    with pytest.raises(CuebenchError, match="reachable table area"):
        W.check_situation(W.Situation.on_table([0.40, -0.05], [0.15, -0.15]))
    with pytest.raises(CuebenchError, match="Situation"):
        W.check_situation("not a situation")


def test_check_situation_remembers_only_what_passed():
    from cuebench.sim.world import situations as S
    ok = W.sample_situations(1, np.random.default_rng(11))[0]
    W.check_situation(ok)
    key = (ok.cylinder.tobytes(), ok.cube.tobytes(), float(W.MIN_DISTANCE))
    assert key in S._PASSED
    # the same layout under a stricter distance is checked again, and refused every time
    strict = ok.distance() + 0.01
    for _ in range(2):
        with pytest.raises(CuebenchError, match="apart"):
            W.check_situation(ok, min_distance=strict)
    # a situation moved after a check is checked anew
    moved = W.Situation.on_table([0.40, -0.05], [0.15, -0.15])
    for _ in range(2):
        with pytest.raises(CuebenchError, match="reachable table area"):
            W.check_situation(moved)


def test_sample_situations_seeded_and_valid():
    a = W.sample_situations(40, np.random.default_rng(7))
    b = W.sample_situations(40, np.random.default_rng(7))
    np.testing.assert_array_equal([s.cylinder for s in a], [s.cylinder for s in b])
    for s in a:
        assert W.MIN_DISTANCE <= s.distance() <= W.MAX_DISTANCE
        W.check_situation(s)
        # Every key point of the task has a closed-form IK solution inside the ranges.
        assert W.reachable_elevations(W.key_points(s)).size >= 2
    # Broad: the samples spread over the annulus, not one spot.
    xy = np.array([s.cylinder[:2] for s in a])
    assert np.ptp(xy[:, 1]) > 0.15
    with pytest.raises(CuebenchError, match="at least 1"):
        W.sample_situations(0, 0)
    with pytest.raises(CuebenchError, match="min_distance"):
        W.sample_situations(3, 0, min_distance=0.2, max_distance=0.1)


def test_stacking_episode_succeeds(world, scripted):
    s, plan = scripted
    out = world.run_episode(plan["joints"], plan["gripper"], 0.01, s)
    assert out.grasped and out.success, out.checks
    assert out.grasp_error < 0.005 and out.drop_error < 0.005
    # The cylinder ends on the cube: bottom on the top face, centred.
    assert out.final_cylinder[2] - W.CYL_HEIGHT / 2 == pytest.approx(out.final_cube[2] + W.CUBE_SIZE / 2, abs=0.003)
    assert np.linalg.norm(out.final_cylinder[:2] - s.cube[:2]) < 0.01
    assert out.cylinder_tilt < 2.0 and out.tracking_error < np.radians(3)
    # The episode ended once the stack was at rest and the arm clear, before the trajectory's end.
    assert out.stopped == "at rest" and out.sim_time < plan["t"][-1]
    # Simulated to the end without the shortcuts, the stack ends where it came to rest.
    ref = world.run_episode(plan["joints"], plan["gripper"], 0.01, s, reference=True)
    assert ref.success and ref.stopped == "" and ref.sim_time > plan["t"][-1] + W.SETTLE - 0.05
    # (The rigid-body cube with the cylinder on it still creeps on the table under 1 mm/s after
    # the at-rest ending: the stack moved 1.1 mm more in the full simulation, measured.)
    np.testing.assert_allclose(out.final_cylinder, ref.final_cylinder, atol=2e-3)
    np.testing.assert_allclose(out.final_cube, ref.final_cube, atol=2e-3)
    np.testing.assert_allclose(out.final_cylinder - out.final_cube, ref.final_cylinder - ref.final_cube, atol=2e-4)
    assert abs(out.grasp_error - ref.grasp_error) < 1e-5 and abs(out.drop_error - ref.drop_error) < 1e-5


def test_grasp_fails_when_hand_is_not_at_cylinder(world, scripted):
    s, plan = scripted
    moved = W.Situation.on_table(s.cylinder[:2] + [0.0, 0.04], s.cube[:2], s.cylinder_yaw, s.cube_yaw)
    out = world.run_episode(plan["joints"], plan["gripper"], 0.01, moved)
    assert not out.grasped and not out.success
    assert out.grasp_error > W.GRASP_TOL
    # The cylinder stays on the table where it was.
    np.testing.assert_allclose(out.final_cylinder[:2], moved.cylinder[:2], atol=0.01)
    # The episode ended at the missed grasp; simulated to the end it fails the same way.
    assert out.stopped == "missed the grasp" and out.sim_time < plan["t"][-1]
    full = world.run_episode(plan["joints"], plan["gripper"], 0.01, moved, stop_on_miss=False)
    assert full.stopped == "" and full.sim_time > plan["t"][-1] + W.SETTLE - 0.05
    assert not full.grasped and not full.success and not full.checks["no_table_contact"]
    assert full.grasp_error == out.grasp_error
    np.testing.assert_allclose(full.final_cylinder[:2], moved.cylinder[:2], atol=0.01)


def test_drop_beside_cube_fails_check(world, scripted):
    s, plan = scripted
    moved = W.Situation.on_table(s.cylinder[:2], s.cube[:2] + [0.0, -0.06], s.cylinder_yaw, s.cube_yaw)
    out = world.run_episode(plan["joints"], plan["gripper"], 0.01, moved)
    assert out.grasped and not out.success
    assert not out.checks["on_top"] and not out.checks["cube_contact"]


@pytest.mark.parametrize("q, g, dt, msg", [
    (np.zeros((10, 3)), np.zeros(10), 0.01, "shape"),
    (np.zeros((10, 4)), np.zeros(10), 0.01, "outside the HOAP-3 joint ranges"),
    (None, np.full(10, 2.0), 0.01, r"\[0, 1\]"),
    (None, np.zeros(9), 0.01, "gripper"),
    (None, np.zeros(10), 0.0, "dt"),
    (None, np.zeros(10), np.nan, "NaN"),
])
def test_bad_trajectories(world, scripted, q, g, dt, msg):
    s, plan = scripted
    if q is None:
        q = plan["joints"][:10]
    else:
        q = q.copy()
        if q.shape[1] == 4:
            q[:, 3] = 0.5  # elbow beyond its +1 deg limit
    with pytest.raises(CuebenchError, match=msg):
        world.run_episode(q, g, dt, s)


def test_too_fast_trajectory_rejected(world, scripted):
    s, plan = scripted
    q = np.array([plan["joints"][0], plan["joints"][0] + [0.5, 0, 0, 0]])
    with pytest.raises(CuebenchError, match="joint speed"):
        world.run_episode(q, np.zeros(2), 0.01, s)


def test_world_without_situation_raises():
    with W.StackingWorld() as w:
        with pytest.raises(CuebenchError, match="no situation"):
            w.run_episode(np.tile([1.0, -0.2, 0.0, -1.2], (5, 1)), np.zeros(5), 0.01)


def test_fk_matches_world_hand_point(world, scripted):
    s, plan = scripted
    world.reset(s, plan["joints"][100])
    np.testing.assert_allclose(world.hand_point(), k.forward(plan["joints"][100]), atol=1e-6)


def test_render_frames_and_gif(world, scripted, tmp_path):
    s, plan = scripted
    n = 60
    out = world.run_episode(plan["joints"][:n], np.zeros(n), 0.01, s, settle=0.0, frames_dir=tmp_path / "f",
                            gif=tmp_path / "ep.gif", frame_every=0.2, size=(64, 48))
    pngs = sorted((tmp_path / "f").glob("*.png"))
    assert len(pngs) == 3 and (tmp_path / "ep.gif").stat().st_size > 100
    import imageio.v2 as imageio

    img = imageio.imread(pngs[0])
    assert img.shape == (48, 64, 3) and img.std() > 5  # not a blank frame
    assert len(out.frames) == 4


def test_world_rejects_overlapping_or_unreachable_situation(world):
    with pytest.raises(CuebenchError, match="apart"):
        world.reset(W.Situation.on_table([0.15, -0.05], [0.15, -0.08]))
    with pytest.raises(CuebenchError, match="reachable"):
        world.reset(W.Situation.on_table([0.35, -0.05], [0.15, -0.15]))


def test_reachable_elevations_equals_per_elevation_ik():
    """The one-call version against the definition: for each elevation, closed-form IK of every point."""
    from cuebench.sim.robot import ik
    from cuebench.sim.robot.kinematics import JOINT_LIMITS

    rng = np.random.default_rng(3)
    sets = [W.key_points(s) for s in W.sample_situations(20, rng)]
    sets += list(rng.uniform([-0.1, -0.3, -0.3], [0.35, 0.2, 0.1], (60, 5, 3)))  # many unreachable
    els = np.radians(np.arange(0.0, 61.0, 5.0))
    for pts in sets:
        for margin in (0.0, W.JOINT_MARGIN):
            want = []
            for psi in els:
                q, ok = ik.geometric(pts, np.full(len(pts), psi), strict=False)
                inside = (q > JOINT_LIMITS[:, 0] + margin) & (q < JOINT_LIMITS[:, 1] - margin)
                if ok.all() and inside.all():
                    want.append(psi)
            np.testing.assert_array_equal(W.reachable_elevations(pts, margin=margin), np.array(want))
