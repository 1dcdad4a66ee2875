"""Benchmarks of the statistical core: GMR against the `gmr` package, GMM+BIC sweep against scikit-learn
(EM's compiled kernel)."""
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


def _sklearn_sweep(X, ks):
    """The BIC sweep with scikit-learn's EM (GMM's settings): {K: BIC}."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return {k: GaussianMixture(k, covariance_type="full", reg_covar=1e-6, max_iter=500, tol=1e-4,
                                   random_state=0).fit(X).bic(X) for k in ks}


def _demonstration_frame() -> np.ndarray:
    """(time, hand in the first object's frame) of a naive session's 5 demonstrations, as the skill encodes it."""
    from cuebench.models.mixtures.skill import SkillModel, object_names
    from cuebench.sim.loop.reproduce import CHANNELS, with_elevation
    from cuebench.sim.teacher.sessions import session_demos

    ds = with_elevation(session_demos("naive", 5, 556, cues=False))
    model = SkillModel(channels=CHANNELS)
    model.objects_ = object_names(ds)
    return next(iter(model._data(ds)[0].values()))


def run() -> list[dict]:
    from cuebench.models.mixtures.gmm import GMM
    from cuebench.models.mixtures.gmr import regress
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
        GMM(range(2, 3)).fit(X)   # compile (or load) EM's kernels outside the timings
        sweep = best_of(lambda: GMM(range(1, 11)).fit(X), repeat=3)
        peer_sweep = best_of(lambda: _sklearn_sweep(X, range(1, 11)), repeat=3)
        out.append(dict(name="GMM+BIC sweep K=1..10, 5x200x7, 1 BLAS thread", ours_s=sweep,
                        peer="scikit-learn GaussianMixture", peer_s=peer_sweep, ratio=peer_sweep / sweep,
                        goal="< 1 s", note="same parameters and BIC (tests/test_em.py), n_init=1"))
        Xd = _demonstration_frame()
        ours_d = best_of(lambda: GMM(range(2, 11)).fit(Xd), repeat=3)
        peer_d = best_of(lambda: _sklearn_sweep(Xd, range(2, 11)), repeat=3)
        name = f"GMM+BIC sweep K=2..10, demonstration frame {Xd.shape[0]}x{Xd.shape[1]}"
        out.append(dict(name=name, ours_s=ours_d, peer="scikit-learn GaussianMixture", peer_s=peer_d,
                        ratio=peer_d / ours_d, goal="> 2x",
                        note="naive teacher, 5 demonstrations, cylinder frame; same K and BIC; compiled EM"))
    return out


if __name__ == "__main__":
    for row in run():
        print(row)
