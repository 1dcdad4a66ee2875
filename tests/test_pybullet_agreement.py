"""The installed PyBullet plays recorded episodes exactly as the PyPI wheel of PyBullet 3.2.7 did.

PyBullet 3.2.7 has wheels up to CPython 3.11; Python 3.12 and later build it from its source
archive. ``data/pybullet_episodes.npz`` holds 40 joint trajectories with their gripper commands
(expert and naive teachers, 2 sessions each, 10 new situations per session, planned by this
project) and the outcomes the 3.11 wheel gave them. The test replays the trajectories in the
installed PyBullet and asserts every outcome equal to the bit: on 3.11 it checks the episode is
deterministic, on 3.12+ that the source build simulates what the wheel does.

Re-record (with the PyPI wheel, on Python 3.11) after a change to the world or the planner:
``.venv/bin/python tests/test_pybullet_agreement.py --record``.
"""
import sys
from pathlib import Path

import numpy as np

REF = Path(__file__).with_name("data") / "pybullet_episodes.npz"
TEACHERS, SEEDS, N_SITUATIONS = ("expert", "naive"), (0, 1), 10
FIELDS = ("success", "grasped", "grasp_error", "drop_error", "cylinder_tilt", "cylinder_speed", "tracking_error",
          "final_cylinder", "final_cube")


def _situation(row):
    from cuebench.sim.world.situations import Situation

    return Situation(row[:3], row[3], row[4:7], row[7])


def _outcomes(outs) -> dict:
    return {k: np.array([getattr(o, k) for o in outs], float) for k in FIELDS}


def record(path: Path = REF) -> None:
    """Plan the episodes, run them in the installed PyBullet, write plans and outcomes (NPZ)."""
    from cuebench.models.common.io import write_npz
    from cuebench.sim.loop.reproduce import learn, plan
    from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
    from cuebench.sim.world.stacking import StackingWorld

    plans, sits, labels = [], [], []
    for teacher in TEACHERS:
        for seed in SEEDS:
            model = learn(session_demos(teacher, 6, seed, cues=False), covariance="paper",
                          random_state=seeds(seed)["model"] % (2 ** 31))
            for i, s in enumerate(new_situations(N_SITUATIONS, seed)):
                plans.append(plan(model, s))
                sits.append(np.r_[s.cylinder, s.cylinder_yaw, s.cube, s.cube_yaw])
                labels.append(f"{teacher}/{seed}/{i}")
    n = np.array([len(p.q) for p in plans])
    q = np.full((len(plans), n.max(), 4), np.nan)
    grip = np.full((len(plans), n.max()), np.nan)
    for j, p in enumerate(plans):
        q[j, :n[j]], grip[j, :n[j]] = p.q, p.gripper
    world = StackingWorld()
    try:
        outs = [world.run_episode(p.q, p.gripper, p.dt, _situation(s)) for p, s in zip(plans, sits)]
    finally:
        world.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_npz(path, q=q, gripper=grip, n=n, dt=np.array([p.dt for p in plans]), situation=np.array(sits),
              label=np.array(labels), **_outcomes(outs))


def test_recorded_episodes_replay_to_the_bit():
    from cuebench.sim.world.stacking import StackingWorld

    ref = np.load(REF, allow_pickle=False)
    assert len(ref["n"]) == len(TEACHERS) * len(SEEDS) * N_SITUATIONS
    assert 0 < ref["success"].sum() < len(ref["n"])          # both outcomes occur, so both are checked
    world = StackingWorld()
    try:
        outs = [world.run_episode(ref["q"][j, :k], ref["gripper"][j, :k], float(ref["dt"][j]),
                                  _situation(ref["situation"][j])) for j, k in enumerate(ref["n"])]
    finally:
        world.close()
    got = _outcomes(outs)
    for name in FIELDS:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_pybullet_agreement.py --record")
    if sys.version_info[:2] != (3, 11):
        sys.exit("cuebench: error: record with the PyPI wheel of PyBullet, on Python 3.11")
    record()
    print(f"wrote {REF}")
