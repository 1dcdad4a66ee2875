"""Benchmarks of the Bayesian cue models.

Goal: the posterior of one session (5 demonstrations x 2 frames x T = 200 x 3 dims)
in <= 60 s on 2 cores, compilation included, with R-hat <= 1.01, bulk ESS >= 400
and no divergence. Rows: the chosen configuration (nutpie, low-rank mass matrix,
random walk on 20 knots) against PyMC's own NUTS on the same model, and the
alternatives tried (diagonal mass matrix, learned length scale, random walk);
whitened likelihood against a batched MvNormal (gradient evaluations); NIW
MAP-EM against scikit-learn's EM. Sampling rows run once (each is tens of
seconds); the cheap rows are best of several repeats. The first row also pays
nutpie's one-off numba warm-up in a fresh process, which the later rows do not.

The whitened likelihood is cheap because the GMR covariance is data: the whitening
is done once outside the graph. The last ``make bench``'s times and diagnostics are
in ``reports/benchmarks.md``.
"""
from __future__ import annotations

import time
import warnings

import numpy as np
from cuebench.sim.workbench.bench import best_of
from threadpoolctl import threadpool_limits


def _session():
    from cuebench.models.bayesian import bayes as B

    sim = B.simulate_session(np.random.default_rng(1), n_demos=5, n_frames=2, n_steps=200, b=-1.0)
    return sim, B.prepare(sim["x"], sim["mean"], sim["cov"], sim["cue"], sim["time"])


def _fit(data, spec, sampler="nutpie", low_rank=True):
    """End to end: model build, compile, sample (2 chains x 1000 + 1000), diagnostics."""
    from cuebench.models.bayesian import bayes as B

    t0 = time.perf_counter()
    model = B.build_model(data, spec)
    idata = B._sample(model, 1000, 1000, 2, 2, 0, 0.9, sampler, low_rank=low_rank)
    d = B.diagnostics(idata)
    secs = time.perf_counter() - t0
    key = "b" if "b" in idata.posterior else "alpha"
    b = idata.posterior[key].values
    note = (f"rhat_max={d['rhat_max']:.3f} ess_bulk_min={d['ess_bulk_min']:.0f} divergences={d['divergences']} "
            f"{key}={b.mean():.3f}+-{b.std():.3f}{' (true -1)' if key == 'b' else ''} "
            f"ess_bulk/s={d['ess_bulk_min'] / secs:.1f}")
    return secs, d, note


def _logp_grad_rows(data):
    """Whitened residuals vs a batched (T, 3, 3) Cholesky MvNormal: one logp+gradient."""
    import pymc as pm
    import pytensor.tensor as pt
    from cuebench.models.bayesian import bayes as B

    spec = B.EnvelopeSpec(smooth="hsgp", n_basis=16)
    ours = B.build_model(data, spec)
    f_ours = ours.compile_logp_dlogp() if hasattr(ours, "compile_logp_dlogp") else None
    if f_ours is None:
        lp, dlp = ours.compile_logp(), ours.compile_dlogp()
        f_ours = lambda p: (lp(p), dlp(p))  # noqa: E731
    p0 = ours.initial_point()
    n, J, T, D = data.x.shape
    chol = np.linalg.cholesky(data.cov)
    with pm.Model() as peer:
        a = pm.Normal("a", 0, 1, shape=J)
        b = pm.Normal("b", 0, 1)
        eta = pm.HalfNormal("eta", 1.0)
        beta = pm.Normal("beta_raw", 0, 1, shape=(J, spec.n_basis))
        phi, omega = B.hsgp_basis(data.tau, spec.n_basis)
        sq = eta * pt.sqrt(np.sqrt(2 * np.pi) * 0.2) * pt.exp(-0.25 * 0.2 ** 2 * omega ** 2)
        log_s = a[None, :, None] + b * data.cue + pt.dot(beta * sq, phi.T)[None]
        pm.MvNormal("x", mu=np.broadcast_to(data.mean, data.x.shape),
                    chol=pt.exp(log_s)[..., None, None] * chol[None], observed=data.x)
    lp2, dlp2 = peer.compile_logp(), peer.compile_dlogp()
    q0 = peer.initial_point()
    ours_s = best_of(lambda: f_ours(p0), repeat=5, number=20)
    peer_s = best_of(lambda: (lp2(q0), dlp2(q0)), repeat=3, number=5)
    return {"name": "envelope logp+grad, whitened vs batched MvNormal (5x2x200x3)", "ours_s": ours_s,
            "peer": "pm.MvNormal(chol=(demo,frame,T,3,3))", "peer_s": peer_s, "ratio": peer_s / ours_s,
            "goal": "whitening faster than batched MvNormal",
            "note": "one logp + gradient evaluation, PyTensor C backend"}


def _niw_row():
    from cuebench.models.bayesian.bayes_niw import CueNIWGMM
    from sklearn.mixture import GaussianMixture

    rng = np.random.default_rng(0)
    t = np.tile(np.linspace(0, 8, 200), 5)
    X = np.column_stack([t, np.sin(t)[:, None] * [0.1, 0.05, 0.02] + 0.01 * rng.standard_normal((1000, 3))])
    cue = np.exp(-0.5 * ((t - 4) / 0.5) ** 2)
    gm = GaussianMixture(5, random_state=0).fit(X)
    init = {"weights": gm.weights_, "means": gm.means_, "covariances": gm.covariances_}
    ours = best_of(lambda: CueNIWGMM(5, init=init, max_iter=100, tol=0).fit(X, cue), repeat=3)
    peer = best_of(lambda: GaussianMixture(5, weights_init=gm.weights_, means_init=gm.means_,
                                         precisions_init=np.linalg.inv(gm.covariances_), max_iter=100,
                                         tol=0).fit(X), repeat=3)
    return {"name": "NIW MAP-EM, 100 iterations, N=1000, K=5, d=4", "ours_s": ours, "peer": "sklearn EM (100 it)",
            "peer_s": peer, "ratio": peer / ours, "goal": "closed form, same order as plain EM",
            "note": "model (b): no sampler"}


def run() -> list[dict]:
    from cuebench.models.bayesian import bayes as B

    warnings.simplefilter("ignore")
    sim, data = _session()
    out = []
    with threadpool_limits(limits=1, user_api="blas"):
        chosen = B.EnvelopeSpec()                        # random walk on 20 knots
        ours_s, d_ours, note = _fit(data, chosen)
        peer_s, _, peer_note = _fit(data, chosen, sampler="pymc")
        out.append({"name": "envelope (a) posterior, one session 5x2x200x3, incl. compile", "ours_s": ours_s,
                    "peer": "PyMC NUTS (C backend, diag mass matrix)", "peer_s": peer_s, "ratio": peer_s / ours_s,
                    "goal": "<= 60 s on 2 cores; rhat <= 1.01, ess_bulk >= 400, 0 divergences",
                    "note": f"nutpie low-rank: {note} | PyMC: {peer_note}"})
        for name, spec, kw in [
            ("nutpie diagonal mass matrix", chosen, {"low_rank": False}),
            ("HSGP, length scale 0.2 fixed", B.EnvelopeSpec(smooth="hsgp", n_basis=16), {}),
            ("HSGP with learned length scale", B.EnvelopeSpec(smooth="hsgp", n_basis=16, ell=None), {}),
            ("alpha estimated (Eq. 3 family)", B.ALPHA_ESTIMATED, {}),
        ]:
            s, _, nt = _fit(data, spec, **kw)
            out.append({"name": f"alternative: {name}", "ours_s": s, "peer": None, "peer_s": None, "ratio": None,
                        "goal": "alternatives tried for (a)", "note": nt})
        out.append(_logp_grad_rows(data))
        out.append(_niw_row())
    return out


if __name__ == "__main__":
    for row in run():
        print(row)
