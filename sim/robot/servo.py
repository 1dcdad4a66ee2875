"""The HOAP-3 servos' rate limit: joint trajectories slowed to what the servos can follow.

Used by reproduction (:mod:`cuebench.sim.loop.reproduce`) and by the teacher's
kinesthetic guidance (:mod:`cuebench.sim.teacher.demonstrator`).
"""
from __future__ import annotations

import numpy as np
from cuebench.sim.robot.urdf import VELOCITY


def rate_limit(q: np.ndarray, dt: float, vmax: float = 0.95 * VELOCITY) -> tuple[np.ndarray, float]:
    """Saturate joint velocities as the servos would: each step moves at most ``vmax * dt``.

    IK along a fused path can jump where the path leaves the workspace or passes near the
    shoulder-hand axis singularity; the servo then lags. Returns the commands and the
    fraction of steps that saturated. (A recursion over time: each step depends on the last.)
    """
    out = q.copy()
    lim = vmax * dt
    sat = 0
    for t in range(1, len(q)):
        step = q[t] - out[t - 1]
        if np.abs(step).max() > lim:
            sat += 1
            step = np.clip(step, -lim, lim)
        out[t] = out[t - 1] + step
    return out, sat / max(1, len(q) - 1)


