"""Benchmarks of the simulated HOAP-3 arm, its IK, the PyBullet world and the teacher.

Peers, timed in the same run:
* FK: pinocchio (``framesForwardKinematics`` per configuration) against the closed form batched in numpy.
* IK: position-only damped least squares on pinocchio's frame Jacobian (the pinocchio example's loop)
  against the closed-form geometric IK, and warm-started along a path against :func:`cuebench.sim.robot.ik.track`.
The episode, demonstration and replay rows have no peer; their goals come from the issue.
"""
from __future__ import annotations

import time

import numpy as np
from cuebench.sim.workbench.bench import best_of
from threadpoolctl import threadpool_limits


def _pin_dls(X, q0, warm=True, iters=200, eps=1e-9, damp=1e-6):
    """Pinocchio's inverse-kinematics example, position only: q += J^T (J J^T + damp I)^-1 e."""
    import pinocchio as pin
    from cuebench.sim.robot.kinematics import JOINT_LIMITS, _pin

    _, model, data, fid = _pin()
    q = np.zeros(model.nq)
    q[:4] = q0
    out = np.empty((len(X), 4))
    for t, x in enumerate(X):
        if not warm:
            q[:4] = q0
        for _ in range(iters):
            pin.framesForwardKinematics(model, data, q)
            e = x - data.oMf[fid].translation
            if e @ e < eps ** 2:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3, :4]
            q[:4] += J.T @ np.linalg.solve(J @ J.T + damp * np.eye(3), e)
            q[:4] = np.clip(q[:4], JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        out[t] = q[:4]
    return out


def _agreement(n=300, seed=0):
    """Largest hand-position differences: closed form vs pinocchio vs PyBullet (m)."""
    import pybullet as p
    from cuebench.sim.robot import kinematics as k
    from cuebench.sim.robot import urdf_path

    Q = np.random.default_rng(seed).uniform(k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1], (n, 4))
    pin_x = np.array([k.forward(q) for q in Q])
    cf_x = k.forward_batch(Q)
    cid = p.connect(p.DIRECT)
    try:
        rid = p.loadURDF(str(urdf_path()), useFixedBase=True, physicsClientId=cid)
        info = [p.getJointInfo(rid, j, physicsClientId=cid) for j in range(p.getNumJoints(rid, physicsClientId=cid))]
        jid = {i[1].decode(): i[0] for i in info}
        hand = {i[12].decode(): i[0] for i in info}["hand"]
        pb_x = np.empty_like(pin_x)
        for i, q in enumerate(Q):
            for name, v in zip(k.JOINT_NAMES, q):
                p.resetJointState(rid, jid[name], float(v), physicsClientId=cid)
            pb_x[i] = p.getLinkState(rid, hand, computeForwardKinematics=True, physicsClientId=cid)[4]
    finally:
        p.disconnect(cid)
    return (float(np.abs(cf_x - pin_x).max()), float(np.abs(pb_x - pin_x).max()), float(np.abs(pb_x - cf_x).max()))


def run() -> list[dict]:
    from cuebench.sim import world as W
    from cuebench.sim.loop.replay import replay
    from cuebench.sim.robot import ik
    from cuebench.sim.robot import kinematics as k
    from cuebench.sim.teacher.demonstrator import Teacher

    rows = []
    rng = np.random.default_rng(0)
    with threadpool_limits(limits=1, user_api="blas"):
        # -- FK ------------------------------------------------------------------------------------
        Q = rng.uniform(k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1], (1000, 4))
        ours = best_of(lambda: k.forward_batch(Q))
        peer = best_of(lambda: [k.forward(q) for q in Q], repeat=3)
        cf_pin, pb_pin, pb_cf = _agreement()
        rows.append(dict(name="FK, 1000 configurations", ours_s=ours, peer="pinocchio per configuration",
                         peer_s=peer, ratio=peer / ours, goal="agree to 1e-6 m",
                         note=f"max |closed form - pinocchio| {cf_pin:.1e} m, |PyBullet - pinocchio| {pb_pin:.1e} m, "
                              f"|PyBullet - closed form| {pb_cf:.1e} m over 300 random configurations"))
        # -- geometric IK ------------------------------------------------------------------------------
        Qr = rng.uniform(k.JOINT_LIMITS[:, 0], k.JOINT_LIMITS[:, 1], (1000, 4))
        Qr[:, 3] = np.minimum(Qr[:, 3], -0.05)
        X, psi = k.forward_batch(Qr), ik.elevation_of(Qr)
        ours = best_of(lambda: ik.geometric(X, psi))
        err_geo = float(np.linalg.norm(k.forward_batch(ik.geometric(X, psi)) - X, axis=1).max())
        Xs = X[:100]
        q0 = np.array([0.8, -0.3, 0.0, -1.2])
        peer100 = best_of(lambda: _pin_dls(Xs, q0, warm=False), repeat=2)
        q_peer = _pin_dls(Xs, q0, warm=False)
        solved = float(np.mean(np.linalg.norm(k.forward_batch(q_peer) - Xs, axis=1) < 1e-5))
        rows.append(dict(name="IK, 1000 random reachable targets", ours_s=ours, peer="pinocchio DLS, cold start",
                         peer_s=peer100 * 10, ratio=peer100 * 10 / ours, goal="FK(IK(x)) = x to 1e-6 m",
                         note=f"closed form: max error {err_geo:.1e} m, all in range; peer timed on 100 targets x 10, "
                              f"solved {100 * solved:.0f}% to 1e-5 m"))
        # -- track along a path ----------------------------------------------------------------------
        s = W.Situation.on_table([0.15, -0.04], [0.16, -0.15], 0.3, 0.2)
        plan = Teacher("expert", seed=0, sensor_noise=0).plan(s)
        path = plan["hand"][::4]
        ours = best_of(lambda: ik.track(path, q0=plan["joints"][0]), repeat=3)
        err_tr = float(np.linalg.norm(k.forward_batch(ik.track(path, q0=plan["joints"][0])) - path, axis=1).max())
        peer = best_of(lambda: _pin_dls(path, plan["joints"][0]), repeat=3)
        err_pd = float(np.linalg.norm(k.forward_batch(_pin_dls(path, plan["joints"][0])) - path, axis=1).max())
        rows.append(dict(name=f"Jacobian IK along a {len(path)}-step demonstration", ours_s=ours,
                         peer="pinocchio DLS, warm-started", peer_s=peer, ratio=peer / ours,
                         goal="FK(IK(x)) = x to 1e-6 m, limits kept",
                         note=f"max error ours {err_tr:.1e} m, peer {err_pd:.1e} m"))
        # -- one episode ---------------------------------------------------------------------------------
        with W.StackingWorld() as w:
            res = {}

            def ep():
                res["out"] = w.run_episode(plan["joints"], plan["gripper"], 0.01, s)

            ours = best_of(ep, repeat=5)
            out = res["out"]
        rows.append(dict(name=f"one episode, {plan['t'][-1]:.1f} s trajectory + {W.SETTLE} s settling", ours_s=ours,
                         peer=None, peer_s=None, ratio=None, goal="< 0.5 s wall",
                         note=f"{out.sim_time:.1f} s simulated at {1 / W.TIMESTEP:.0f} Hz, {W.COARSE} steps as one where "
                              f"nothing can touch (incl. scene rebuild); "
                              f"stacked: {out.success}"))
        # -- one observational demonstration ---------------------------------------------------------
        t = Teacher("expert", seed=1)
        ours = best_of(lambda: t.demonstrate(s), repeat=5)
        rows.append(dict(name="one observational demonstration (plan + 4 sensors + FK)", ours_s=ours, peer=None,
                         peer_s=None, ratio=None, goal="cheap next to an episode", note="100 Hz, ~8 s"))
        # -- replay success (small sample; the 100-situation figure: python -m cuebench.sim.loop.replay --n 100 --seed 0) --
        t0 = time.perf_counter()
        rep = replay(20, seed=0)
        wall = time.perf_counter() - t0
        rows.append(dict(name="replay of 20 teacher demonstrations", ours_s=wall, peer=None, peer_s=None, ratio=None,
                         goal=">= 95% stacked",
                         note=f"{rep['successes']}/20 stacked; grasp error {1000 * rep['grasp_error_mean']:.1f} mm, "
                              f"drop error {1000 * rep['drop_error_mean']:.1f} mm; 100 situations: cuebench.sim.loop.replay"))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
