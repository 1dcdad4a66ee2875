"""Benchmarks of the teaching loop: one reproduction episode (today's against the first version, in
the same run), a 100-situation evaluation."""
from __future__ import annotations

import time

import numpy as np


def first_episode(world, q, gripper, dt, situation, settle=None):
    """The episode as first written (kept here only, for this benchmark): a fresh PyBullet client per
    episode, every body awake at every step, the motor command sent every step, the trajectory and
    the settling simulated to the end. Returns (success, grasped, grasp_error, drop_error)."""
    from cuebench.sim.robot.hoap3 import EFFORT, POSITION_GAIN
    from cuebench.sim.world.stacking import FINGER_CLOSED, FINGER_OPEN, SETTLE

    settle = SETTLE if settle is None else settle
    world.reset(situation, q[0])
    p, c = world.p, dict(physicsClientId=world.cid)
    world._dirty = True
    n = q.shape[0]
    T = (n - 1) * dt
    n_run = int(np.ceil(T / world.timestep)) + 1
    n_all = n_run + int(np.ceil(settle / world.timestep))
    ts = np.minimum(np.arange(n_all) * world.timestep, T)
    src = np.arange(n) * dt
    Qc = np.stack([np.interp(ts, src, q[:, j]) for j in range(4)], -1)
    Gc = np.interp(ts, src, gripper) >= 0.5
    finger = np.where(Gc, FINGER_CLOSED, FINGER_OPEN)
    forces, zero_v = [EFFORT] * 4, [0.0] * 4
    grasp_error, drop_error, grasped, closed, track_err, stopped = np.nan, np.nan, False, False, 0.0, ""
    for i in range(n_all):
        p.setJointMotorControlArray(world.robot, world.arm, p.POSITION_CONTROL, targetPositions=Qc[i],
                                    targetVelocities=zero_v, forces=forces, positionGains=[POSITION_GAIN] * 4,
                                    velocityGains=[1.0] * 4, **c)
        if Gc[i] != closed:
            closed = bool(Gc[i])
            p.setJointMotorControl2(world.robot, world.finger, p.POSITION_CONTROL, float(finger[i]), force=0.5, **c)
            if closed and world._grasp is None and np.isnan(grasp_error):
                grasp_error = world._try_grasp()
                grasped = grasped or world._grasp is not None
                if not grasped:
                    stopped = "missed the grasp"
                    break
            elif not closed and world._grasp is not None:
                cp = np.array(p.getBasePositionAndOrientation(world.cylinder, **c)[0])
                bp = np.array(p.getBasePositionAndOrientation(world.cube, **c)[0])
                drop_error = float(np.linalg.norm(cp[:2] - bp[:2]))
                world._release()
        if world._grasp is not None:
            world._update_grasp()
        p.stepSimulation(**c)
        if i % 8 == 0 and i < n_run:
            track_err = max(track_err, float(np.abs(world.joint_positions() - Qc[i]).max()))
    success = world._check()["success"] and not stopped
    world._release()
    return bool(success), grasped, grasp_error, drop_error


def _first_reproduction(model, situation):
    """Today's reproduction with the first episode: plan, a fresh client, the full simulation."""
    from cuebench.sim.loop.reproduce import plan
    from cuebench.sim.world.stacking import StackingWorld

    pl = plan(model, situation)
    with StackingWorld() as world:
        return first_episode(world, pl.q, pl.gripper, pl.dt, situation)


def episode_rows(n_situations: int = 100, seed: int = 11) -> list[dict]:
    """Old and new episode, interleaved per situation (alternating which runs first), for an expert's
    and a naive teacher's model: wall-time medians, their ratio, and the outcome agreement."""
    from cuebench.sim.loop.evaluate import run_episode
    from cuebench.sim.loop.reproduce import learn
    from cuebench.sim.teacher.sessions import new_situations, session_demos

    sits = new_situations(n_situations, seed)
    rows = []
    for teacher, n in (("expert", 6), ("naive", 5)):
        model = learn(session_demos(teacher, n, 0, cues=False))
        run_episode(model, sits[0], {})          # this process's world exists before the timing
        t_old, t_new, same, diff_ge, diff_de, ok_old, ok_new = [], [], 0, [], [], 0, 0
        for k, s in enumerate(sits):
            for which in (("old", "new") if k % 2 == 0 else ("new", "old")):
                t0 = time.perf_counter()
                if which == "old":
                    old = _first_reproduction(model, s)
                    t_old.append(time.perf_counter() - t0)
                else:
                    new = run_episode(model, s, {})
                    t_new.append(time.perf_counter() - t0)
            same += old[0] == new["success"]
            ok_old, ok_new = ok_old + old[0], ok_new + new["success"]
            if np.isfinite(old[2]) and new["grasp_error"] is not None:
                diff_ge.append(abs(old[2] - new["grasp_error"]))
            if np.isfinite(old[3]) and new["drop_error"] is not None:
                diff_de.append(abs(old[3] - new["drop_error"]))
        mo, mn = float(np.median(t_old)), float(np.median(t_new))
        rows.append(dict(
            name=f"one reproduction ({teacher} model, {n} demos): plan + PyBullet episode, median of {n_situations}",
            ours_s=mn, peer="first version: fresh client, full simulation", peer_s=mo, ratio=mo / mn,
            goal="<= 0.1 s median; success identical on >= 99%",
            note=(f"success identical in {same}/{n_situations} (stacked: first {ok_old}, now {ok_new}); "
                  f"|grasp error diff| max {max(diff_ge, default=0):.1e} m, "
                  f"|drop error diff| max {max(diff_de, default=0):.1e} m; interleaved, wall time")))
    return rows


def run() -> list[dict]:
    from cuebench.sim.loop.evaluate import evaluate
    from cuebench.sim.loop.reproduce import learn
    from cuebench.sim.teacher.sessions import session_demos

    ds = session_demos("expert", 6, 0, cues=False)
    t0 = time.perf_counter()
    learn(ds)
    t_learn = time.perf_counter() - t0
    rows = [dict(name="learn: 2 frames + channels, GMM K by BIC (2..10), 6 demos x 200 steps", ours_s=t_learn,
                 peer=None, peer_s=None, ratio=None, goal="-", note="scikit-learn EM, one thread")]
    rows += episode_rows()
    t0 = time.perf_counter()
    res = evaluate("expert", 6, "none", 100, 0, demos=ds, jobs=2)
    t_eval = time.perf_counter() - t0
    rows.append(dict(name="cuebench evaluate: 100 new situations, 2 jobs (demos given)", ours_s=t_eval, peer=None,
                     peer_s=None, ratio=None, goal="< 120 s on 2 cores",
                     note=f"success {res['success_rate']:.2f} (95% CI {res['ci95'][0]:.2f}-{res['ci95'][1]:.2f})"))
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
