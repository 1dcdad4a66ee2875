"""Benchmarks of the statistical core: GMR against the `gmr` package, GMM+BIC sweep."""
from __future__ import annotations

import numpy as np
from cuebench.sim.workbench.bench import best_of
from threadpoolctl import threadpool_limits


def _mixture(rng, K=8, D=7):
    w = rng.dirichlet(np.ones(K))
    mu = rng.normal(size=(K, D))
    mu[:, 0] = np.linspace(0, 8, K)
    A = rng.normal(size=(K, D, D))
    return w, mu, A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(D)


def run() -> list[dict]:
    from cuebench.models.gmm import GMM
    from cuebench.models.gmr import regress
    from gmr import GMM as PeerGMM

    rng = np.random.default_rng(0)
    w, mu, cov = _mixture(rng)
    x = np.linspace(0, 8, 1000)[:, None]
    peer = PeerGMM(n_components=8, priors=w, means=mu, covariances=cov, random_state=0)
    out = []
    with threadpool_limits(limits=1, user_api="blas"):
        ours_full = best_of(lambda: regress(w, mu, cov, x, [0], list(range(1, 7))), number=20)
        peer_full = best_of(lambda: [peer.condition(np.array([0]), xi).to_mvn() for xi in x], repeat=2)
        peer_mean = best_of(lambda: peer.predict(np.array([0]), x), number=10)
        out.append(dict(name="GMR mean+cov, 1000 pts, K=8, 1->6", ours_s=ours_full, peer="gmr condition().to_mvn()",
                        peer_s=peer_full, ratio=peer_full / ours_full, goal=">= 200x",
                        note="paper covariance; flops < 1 M"))
        out.append(dict(name="GMR mean+cov vs means only", ours_s=ours_full, peer="gmr predict (means only)",
                        peer_s=peer_mean, ratio=peer_mean / ours_full, goal="> 1x",
                        note="ours computes covariances too"))
        t = np.tile(np.linspace(0, 8, 200), 5)
        X = np.column_stack([t] + [np.sin(t * (i + 1) / 3) + 0.05 * rng.standard_normal(t.size) for i in range(6)])
        sweep = best_of(lambda: GMM(range(1, 11)).fit(X), repeat=3)
        out.append(dict(name="GMM+BIC sweep K=1..10, 5x200x7, 1 BLAS thread", ours_s=sweep, peer=None,
                        peer_s=None, ratio=None, goal="< 1 s", note="scikit-learn EM, n_init=1"))
    return out


if __name__ == "__main__":
    for row in run():
        print(row)
