"""Benchmarks of the gaze cue (Table II, Eq. 1) and the Eq. 3 fusion.

Peer: the same Table II done one time step at a time (``np.linalg.eigh`` per
step, ``scipy.stats.multivariate_normal.logpdf`` per object), the way a direct
transcription of the table would run inside a recording loop.
"""
from __future__ import annotations

import numpy as np
from cuebench.sim.workbench.bench import best_of
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from threadpoolctl import threadpool_limits


def _recording(n, rng):
    apex = np.c_[0.85 + rng.normal(0, 0.01, n), rng.normal(0, 0.01, n), 0.45 + rng.normal(0, 0.01, n)]
    target = np.c_[rng.uniform(0.15, 0.4, n), rng.uniform(-0.2, 0.2, n), np.zeros(n)]
    objs = np.array([[0.25, -0.12, 0.03], [0.28, 0.12, 0.02]])
    return apex, target - apex, objs


def _per_step(apex, d, theta, t2, axes, objs):
    """Table II and Eq. 1 one step at a time (the peer)."""
    x = (objs - t2) @ axes.T
    out = np.empty((apex.shape[0], objs.shape[0]))
    for j in range(apex.shape[0]):
        u = d[j] / np.linalg.norm(d[j])
        M = np.outer(u, u) - np.cos(theta) ** 2 * np.eye(3)
        t12 = t2 - apex[j]
        C_R = axes @ M @ axes.T
        C_t = axes @ M @ t12
        lam, R = np.linalg.eigh(C_R)
        t = -R @ ((R.T @ C_t) / lam)
        c3 = t12 @ M @ t12 + C_t @ t
        cov = R @ np.diag(-c3 / lam) @ R.T
        ll = np.array([multivariate_normal.logpdf(xi, t, cov) for xi in x])
        out[j] = np.exp(ll - logsumexp(ll))
    return out


def run() -> list[dict]:
    from cuebench.models.cues import fusion, gaze

    rng = np.random.default_rng(0)
    theta = np.deg2rad(5.0)
    t2, axes = gaze.table_plane(0.0)
    out = []
    with threadpool_limits(limits=1, user_api="blas"):
        apex, d, objs = _recording(2000, rng)
        ours = best_of(lambda: gaze.saliency(apex, d, theta, t2, axes, objs), number=5)
        peer = best_of(lambda: _per_step(apex, d, theta, t2, axes, objs), repeat=2)
        same = np.allclose(gaze.saliency(apex, d, theta, t2, axes, objs), _per_step(apex, d, theta, t2, axes, objs))
        out.append(dict(name="gaze saliency, 2000 steps x 2 objects", ours_s=ours,
                        peer="per-step Table II + scipy multivariate_normal", peer_s=peer, ratio=peer / ours,
                        goal=">= 100x", note=f"same p to 1e-8: {same}; ours {2000 / ours:,.0f} steps/s"))
        big = 200_000
        apex, d, objs = _recording(big, rng)
        ours_big = best_of(lambda: gaze.saliency(apex, d, theta, t2, axes, objs), repeat=3)
        out.append(dict(name=f"gaze saliency, {big:,} steps x 2 objects", ours_s=ours_big, peer=None, peer_s=None,
                        ratio=None, goal=">= 1e5 steps/s (1000x real time at 100 Hz)",
                        note=f"{big / ours_big:,.0f} steps/s (vectorized over time)"))
        pg = rng.uniform(0, 1, (10, 200, 2))
        ps = rng.uniform(0, 1, (10, 200))
        A = rng.normal(size=(2, 200, 3, 3))
        covs = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(3)
        eq3 = best_of(lambda: fusion.apply_alpha(covs, fusion.joint_cue(pg, ps), 0.5), number=20)
        out.append(dict(name="Eq. 3 joint cue + alpha, 10 demos x 200 steps x 2 objects, 3x3", ours_s=eq3,
                        peer=None, peer_s=None, ratio=None, goal="< 10 ms", note="includes SPD check (Cholesky)"))
    return out


if __name__ == "__main__":
    for row in run():
        print(row)
