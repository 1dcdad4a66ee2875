"""The HOAP-3 servos' rate limit: joint trajectories slowed to what the servos can follow.

Used by reproduction (:mod:`cuebench.sim.loop.reproduce`) and by the teacher's
kinesthetic guidance (:mod:`cuebench.sim.teacher.motion`).
"""
from __future__ import annotations

from operator import add, sub

import numpy as np
from cuebench.sim.robot.urdf import VELOCITY


def rate_limit(q: np.ndarray, dt: float, vmax: float = 0.95 * VELOCITY) -> tuple[np.ndarray, float]:
    """Saturate joint velocities as the servos would: each step moves at most ``vmax * dt``.

    IK along a fused path can jump where the path leaves the workspace or passes near the
    shoulder-hand axis singularity; the servo then lags. Returns the commands and the
    fraction of steps that saturated. (A recursion over time: each step depends on the last.)
    """
    rows = np.asarray(q, dtype=float).tolist()
    if not rows:
        return np.array(q, dtype=float), 0.0
    lim = float(vmax * dt)
    sat = 0
    last = rows[0]
    out = [last]
    # Python floats over the few joints: the same IEEE operations as the array version (out[t] =
    # out[t-1] + clip(q[t] - out[t-1])), bit for bit (tested), without numpy's per-call cost per step.
    for row in rows[1:]:
        step = list(map(sub, row, last))
        if max(map(abs, step)) > lim:
            sat += 1
            step = [min(max(v, -lim), lim) for v in step]
        last = list(map(add, last, step))
        out.append(last)
    return np.array(out, dtype=float).reshape(np.shape(q)), sat / max(1, len(rows) - 1)
