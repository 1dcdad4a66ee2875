"""Replay the simulated teacher's demonstrations on the simulated robot and measure stacking success.

The physical check of the teacher: each observational demonstration's
recorded hand path (sensors -> joint angles -> FK, Fig. 4) is turned back into
joint angles by IK along the path (the paper's geometric IK with the recorded
elbow elevation, Sec. II-B, or the Jacobian/Lagrange tracker), the gripper
command is taken as demonstrated, and the episode runs in
:class:`cuebench.sim.world.stacking.StackingWorld`. Goal: at least 95% of 100 sampled situations
stacked.

Run ``python -m cuebench.sim.loop.replay --n 100 --seed 0`` (``--out FILE.json`` to keep the figures).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from cuebench.models.common.data import Recording, resample
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json
from cuebench.sim.robot import ik
from cuebench.sim.teacher.demonstrator import PROFILES, Teacher
from cuebench.sim.world.situations import sample_situations
from cuebench.sim.world.stacking import StackingWorld

IK_METHODS = ("geometric", "track")


def joints_for(rec: Recording, method: str = "geometric") -> tuple[np.ndarray, np.ndarray, float]:
    """Joint trajectory (n, 4), gripper (n,) and period (s) for replaying ``rec`` on a uniform time grid."""
    if method not in IK_METHODS:
        raise CuebenchError(f"ik: expected one of {', '.join(IK_METHODS)}, got {method!r}")
    dt = float(np.median(np.diff(rec.t)))
    tt = rec.t[0] + np.arange(int(np.floor(rec.duration / dt + 1e-9)) + 1) * dt
    hand, joints, grip = (resample(rec.t, v, tt) for v in (rec.hand, rec.joints, rec.gripper))
    if method == "geometric":
        q = ik.geometric(hand, ik.elevation_of(joints))
    else:
        q = ik.track(hand, q0=joints[0])
    return q, grip, dt


def replay(n: int = 100, seed: int = 0, teacher: str = "expert", ik_method: str = "geometric",
           sensor_noise: float = 1.0, progress: bool = False) -> dict:
    """Demonstrate and replay ``n`` sampled situations; return the success rate and per-episode figures."""
    if int(n) < 1:
        raise CuebenchError(f"n: need at least 1 situation, got {n}")
    rng = np.random.default_rng(seed)
    sits = sample_situations(int(n), rng)
    tch = Teacher(teacher, seed=int(seed) + 1, sensor_noise=sensor_noise)
    rows = []
    with StackingWorld() as world:
        for i, s in enumerate(sits):
            t0 = time.perf_counter()
            rec = tch.demonstrate(s)
            t_demo = time.perf_counter() - t0
            q, g, dt = joints_for(rec, ik_method)
            out = world.run_episode(q, g, dt, s)
            rows.append(dict(index=i, success=out.success, grasped=out.grasped, grasp_error=out.grasp_error,
                             drop_error=out.drop_error, tracking_error=out.tracking_error,
                             failed_checks=[k for k, v in out.checks.items() if not v],
                             episode_wall=out.wall_time, sim_time=out.sim_time, demo_wall=t_demo))
            if progress:
                print(f"{i + 1}/{n} {'ok' if out.success else 'FAIL ' + ','.join(rows[-1]['failed_checks'])}",
                      file=sys.stderr)
    ok = np.array([r["success"] for r in rows])
    wall = np.array([r["episode_wall"] for r in rows])
    sim_t = np.array([r["sim_time"] for r in rows])
    return dict(n=int(n), seed=int(seed), teacher=teacher, ik=ik_method, sensor_noise=float(sensor_noise),
                success_rate=float(ok.mean()), successes=int(ok.sum()),
                grasp_error_mean=float(np.nanmean([r["grasp_error"] for r in rows])),
                drop_error_mean=float(np.nanmean([r["drop_error"] for r in rows])),
                episode_wall_median=float(np.median(wall)), episode_wall_max=float(wall.max()),
                sim_time_median=float(np.median(sim_t)), failures=[r for r in rows if not r["success"]],
                episodes=rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cuebench.sim.loop.replay", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="number of sampled situations (default 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--teacher", choices=PROFILES, default="expert")
    ap.add_argument("--ik", choices=IK_METHODS, default="geometric")
    ap.add_argument("--sensor-noise", type=float, default=1.0, help="scale of the orientation-sensor errors")
    ap.add_argument("--out", help="write the figures as JSON here")
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    try:
        with threadpool_limits(limits=1, user_api="blas"):
            res = replay(args.n, args.seed, args.teacher, args.ik, args.sensor_noise, args.progress)
    except CuebenchError as exc:
        print(f"cuebench.sim.loop.replay: error: {exc}", file=sys.stderr)
        return 2
    if args.out:

        write_json(res, args.out)
    print(f"replay: {res['successes']}/{res['n']} stacked ({100 * res['success_rate']:.1f}%), "
          f"teacher {res['teacher']}, ik {res['ik']}, seed {res['seed']}; "
          f"grasp error {1000 * res['grasp_error_mean']:.1f} mm, drop error {1000 * res['drop_error_mean']:.1f} mm; "
          f"episode wall median {res['episode_wall_median']:.3f} s (max {res['episode_wall_max']:.3f} s) "
          f"for {res['sim_time_median']:.1f} s simulated")
    for f in res["failures"]:
        print(f"  failed situation {f['index']}: {', '.join(f['failed_checks']) or 'no grasp'}"
              f" (grasp error {1000 * f['grasp_error']:.1f} mm, drop error {1000 * f['drop_error']:.1f} mm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
