"""Reproduction of a learned skill in a new situation (Sec. II-B, Figs. 2-3).

From a demonstration set: encode, in each object's frame, (time, hand position
relative to the object) with a GMM (K by BIC), and the robot channels (time,
gripper command, elbow elevation) with another; generalize with GMR; for a new
situation map each frame to the world, fuse by the product of Gaussians, take
the gripper command and the elbow elevation from their GMR, solve IK (the
paper's geometric method with the elevation, or the Jacobian/Lagrange method
weighting hand targets by the inverse of the fused covariance) and execute in
PyBullet. Priors on the covariances: ``"none"``, ``"alpha"`` (Eq. 3) or
``"scale"``/``"bayes"`` (a Bayesian model's posterior covariance scale).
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


