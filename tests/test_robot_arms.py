"""The robot interface and its second arm: the Franka Panda's FK, IK and a physical reproduction; HOAP-3 unchanged."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import panda
from cuebench.sim.robot import ROBOTS
from cuebench.sim.robot.arms import get_arm
from cuebench.sim.robot.kinematics import arm_frames, forward_batch
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def panda_world():
    from cuebench.sim.world.stacking import StackingWorld

    with StackingWorld(robot="panda") as w:
        yield w


def test_registry():
    assert ROBOTS[0] == "hoap3"
    assert {get_arm(n).name for n in ROBOTS} == set(ROBOTS)
    with pytest.raises(CuebenchError, match="robot: expected one of hoap3, panda, got 'kuka'"):
        get_arm("kuka")


def test_hoap3_behind_the_interface_is_its_kinematics():
    arm = get_arm("hoap3")
    Q = np.random.default_rng(0).uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (20, 4))
    f = arm_frames(Q)
    c = arm.capsules(Q)
    assert np.array_equal(arm.forward(Q), forward_batch(Q))
    assert np.array_equal(c.segments[0][1], f["elbow"]) and np.array_equal(c.hand_rot, f["R4"])
    assert c.wraps == (False, True)   # the upper arm touches the cylinder, the forearm and hand wrap it


def test_panda_fk_equals_pybullet_link_state(panda_world):
    """pinocchio on the URDF, placed at the mounting, against PyBullet's own forward kinematics."""
    w, arm = panda_world, get_arm("panda")
    rng = np.random.default_rng(1)
    Q = rng.uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (12, 7))
    f = panda.forward_frames(Q)
    p, c = w.p, w.cid
    for i, q in enumerate(Q):
        for j, v in zip(w.arm, q):
            p.resetJointState(w.robot, j, float(v), 0.0, physicsClientId=c)
        s = p.getLinkState(w.robot, w.hand, computeForwardKinematics=True, physicsClientId=c)
        assert np.allclose(s[4], f[panda.HAND_LINK][i], atol=1e-6)
        R = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        assert np.allclose(R, f["hand_rot"][i], atol=1e-6)


def _workspace_point():
    # The stacking area's box (world frame, m): the table region of the situations and up to 0.15 m above it.
    return st.tuples(st.floats(0.0, 0.26), st.floats(-0.3, 0.1), st.floats(-0.01, 0.15))


@settings(max_examples=25, deadline=None)
@given(_workspace_point(), _workspace_point())
def test_panda_ik_reaches_workspace_targets(a, b):
    """Along a straight path between two points of the stacking area: hand on target, fingers down, in range."""
    X = np.linspace(a, b, 6)
    q, err = panda.track(X)
    arm = get_arm("panda")
    assert np.all(err < 1e-4)
    assert np.allclose(arm.forward(q), X, atol=1e-4)
    assert np.all(panda.forward_frames(q)["hand_rot"][:, 2, 2] < -0.9999)   # finger axis straight down
    assert np.all((q >= arm.joint_limits[:, 0]) & (q <= arm.joint_limits[:, 1]))


def test_panda_redundancy_resolved_toward_the_ready_posture():
    """At convergence the posture cost |q - READY|^2 has no gradient left in the task's null space."""
    x = np.array([0.15, -0.12, 0.02])
    q = np.array(panda.READY)
    for _ in range(200):     # a long hold at one target: each step pulls the posture a little more
        q, err = panda._solve_step(q, x, panda.STEP_ITERS)
    assert err < 1e-4
    _, J = panda._task(q, x)
    null = np.eye(7) - np.linalg.pinv(J) @ J
    grad = q - np.array(panda.READY)
    assert np.linalg.norm(null @ grad) < 1e-4 * np.linalg.norm(grad)


def test_panda_bad_trajectory_names_its_ranges(panda_world):
    q = np.tile(panda.READY, (3, 1))
    q[1, 3] = 0.5   # joint 4 only bends one way
    with pytest.raises(CuebenchError, match="outside the Panda joint ranges"):
        panda_world.run_episode(q, np.zeros(3), 0.1)


def test_expert_reproduction_stacks_on_the_panda(panda_world):
    """The same demonstrations (HOAP-3's teacher, task space) reproduced through the Panda's IK stack the cylinder."""
    from cuebench.sim.loop.reproduce import learn, reproduce
    from cuebench.sim.teacher.demonstrator import Teacher
    from cuebench.sim.world.situations import sample_situations

    model = learn(Teacher("expert", seed=3).demo_set(5, n_steps=100, duration=8.0))
    s = sample_situations(1, np.random.default_rng(11))[0]
    r = reproduce(model, s, panda_world, robot="panda", ik_method="nullspace")
    assert r.success and r.failure == "" and r.reachable_fraction == 1.0
    with pytest.raises(CuebenchError, match="holds the panda arm"):
        reproduce(model, s, panda_world, robot="hoap3")
    with pytest.raises(CuebenchError, match="ik: must be one of"):
        reproduce(model, s, panda_world, robot="panda", ik_method="jacobian")


@pytest.mark.parametrize("args,msg", [
    (["evaluate", "--robot", "kuka", "--json", "x.json"], "--robot: invalid choice: 'kuka'"),
    (["experiment", "--robot", "kuka", "--out", "x.nc"], "--robot: invalid choice: 'kuka'"),
    (["demos", "--robot", "kuka", "--out", "x.nc"], "--robot: invalid choice: 'kuka'"),
    (["evaluate", "--robot", "panda", "--ik", "jacobian", "--json", "x.json"], "--ik: the panda arm has nullspace"),
])
def test_robot_option_errors_are_one_line(tmp_path, monkeypatch, capsys, args, msg):
    from cuebench.sim.workbench.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cuebench: error:") and msg in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_hoap3_jacobian_ik_weighs_task_and_joint_constraints_by_their_covariances():
    """The paper's [10]: a tight joint-space constraint wins over a loose task one, and the other way round."""
    arm = get_arm("hoap3")
    rng = np.random.default_rng(4)
    Q = np.linspace([0.9, -0.3, 0.1, -1.2], [1.1, -0.5, 0.2, -1.0], 15)
    X = forward_batch(Q)
    elev = {"elevation": np.zeros(15)}
    other = Q + rng.uniform(-0.05, 0.05, Q.shape)      # a joint target away from the path's configurations
    tight, loose = np.broadcast_to(1e-10 * np.eye(4), (15, 4, 4)), np.broadcast_to(1e2 * np.eye(4), (15, 4, 4))
    task_loose, task_tight = np.broadcast_to(1e2 * np.eye(3), (15, 3, 3)), np.broadcast_to(1e-10 * np.eye(3), (15, 3, 3))
    q, _ = arm.solve(X, elev, task_loose, "jacobian", joints=(other, tight))
    assert np.allclose(q, other, atol=1e-4)
    q, _ = arm.solve(X, elev, task_tight, "jacobian", joints=(other, loose))
    assert np.allclose(forward_batch(q), X, atol=1e-4)
    with pytest.raises(CuebenchError, match="joint-space constraint"):
        arm.solve(X, elev, task_tight, "jacobian")


def test_joint_prior_follows_the_demonstrated_joints():
    from cuebench.sim.loop.reproduce import learn_joint_prior
    from cuebench.sim.teacher.demonstrator import Teacher

    ds = Teacher("expert", seed=5).demo_set(4, n_steps=60, duration=8.0)
    prior = learn_joint_prior(ds)
    mean, cov = prior.at(ds["time"].values)
    q = ds["joints"].transpose("demo", "time", "joint").values
    assert mean.shape == (60, 4) and cov.shape == (60, 4, 4)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # the regression stays within the demonstrations' spread (plus a margin for the mixture's smoothing)
    lo, hi = q.min(axis=0), q.max(axis=0)
    assert np.all((mean > lo - 0.15) & (mean < hi + 0.15))


def test_evaluate_on_the_panda_uses_the_hoap3_session(tmp_path, monkeypatch):
    """The same seed gives the same demonstrations and situations whichever arm reproduces; only the arm differs."""
    from cuebench.sim.loop.evaluate import evaluate

    monkeypatch.delenv("CUEBENCH_RUN_CACHE", raising=False)
    h = evaluate("expert", 2, "none", 1, seed=7)
    p = evaluate("expert", 2, "none", 1, seed=7, robot="panda", ik_method="nullspace")
    assert (h["robot"], h["ik"], p["robot"], p["ik"]) == ("hoap3", "geometric", "panda", "nullspace")
    assert p["demonstrated"] == h["demonstrated"] and p["components"] == h["components"]
    assert [o["cylinder"] for o in p["outcomes"]] == [o["cylinder"] for o in h["outcomes"]]
    with pytest.raises(CuebenchError, match="ik: expected one of"):
        evaluate("expert", 2, "none", 1, seed=7, robot="panda")      # HOAP-3's geometric IK is not the Panda's
