"""The EM engine (compiled kernel) against scikit-learn's GaussianMixture (the algorithm it reproduces, the oracle)."""
import dataclasses
import warnings

import numpy as np
import pytest
from cuebench.models.kernels import em_kernels
from cuebench.models.mixtures.em import fit_mixture, precision_cholesky
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.gmm import GMM
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

TIGHT = dict(rtol=1e-8, atol=1e-12)


def sklearn_fit(X, k, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return GaussianMixture(k, covariance_type="full", init_params="kmeans", **kw).fit(X)


def assert_same_fit(ours, gm, X, bound_rtol=1e-10, same_start=True):
    np.testing.assert_allclose(ours.weights, gm.weights_, **TIGHT)
    np.testing.assert_allclose(ours.means, gm.means_, **TIGHT)
    np.testing.assert_allclose(ours.covariances, gm.covariances_, **TIGHT)
    # Rounding in a precision factor grows with the covariance's condition number (a component on a
    # few points in 5-D has cond ~1e7, where reassociated sums move an element by ~1e-9 of the
    # factor's scale): the allowance is 50 eps x cond x the factor's largest element, per component.
    for k, (U, V) in enumerate(zip(ours.precisions_cholesky, gm.precisions_cholesky_)):
        slack = 50 * np.finfo(float).eps * np.linalg.cond(gm.covariances_[k]) * np.abs(V).max()
        np.testing.assert_allclose(U, V, rtol=1e-8, atol=max(1e-10, slack), err_msg=f"component {k}")
    # The score and the lower bound are means of per-point log densities of order one, which can cancel
    # to near 0 (0.116 on 5 components of 20 points in 3-D): the allowance is relative to the terms' scale.
    assert ours.score == pytest.approx(gm.score(X), rel=bound_rtol, abs=bound_rtol)
    assert ours.lower_bound == pytest.approx(gm.lower_bound_, rel=bound_rtol, abs=bound_rtol)
    if same_start:   # a start chosen by a rounding-broken tie between starts may have stopped elsewhere
        assert ours.n_iter == gm.n_iter_ and ours.converged == gm.converged_


def matched_to(ours, gm):
    """``ours`` with its components in the order of ``gm``'s (nearest means, one to one)."""
    from scipy.optimize import linear_sum_assignment

    cost = np.linalg.norm(gm.means_[:, None, :] - ours.means[None, :, :], axis=2)
    order = linear_sum_assignment(cost)[1]
    return dataclasses.replace(ours, weights=ours.weights[order], means=ours.means[order],
                               covariances=ours.covariances[order],
                               precisions_cholesky=ours.precisions_cholesky[order])


def clustered(seed, n, d, k, collapse=0.0):
    """Points around k centres (random shapes); ``collapse`` of them put on a few repeated points,
    so that some component may sit on identical points and only reg_covar keeps it positive definite."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 3, size=(k, d))
    A = rng.normal(size=(k, d, d)) * rng.uniform(0.05, 1.0, size=(k, 1, 1))
    lab = rng.integers(0, k, n)
    X = centres[lab] + np.einsum("nij,nj->ni", A[lab], rng.standard_normal((n, d)))
    n_dup = int(collapse * n)
    if n_dup:
        X[:n_dup] = X[rng.integers(n_dup, n, size=3)][rng.integers(0, 3, n_dup)]
    return X


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 20), n=st.integers(20, 400), d=st.integers(1, 5), k=st.integers(1, 6),
       n_init=st.integers(1, 2), tol=st.sampled_from([1e-3, 1e-4, 1e-6]), reg=st.sampled_from([1e-6, 1e-3]),
       collapse=st.sampled_from([0.0, 0.0, 0.3]), max_iter=st.sampled_from([0, 1, 5, 100]))
@example(seed=16621, n=20, d=5, k=6, n_init=1, tol=1e-3, reg=1e-6, collapse=0.0, max_iter=1)   # cond 1.2e7
@example(seed=15213, n=169, d=5, k=3, n_init=2, tol=1e-3, reg=1e-6, collapse=0.0, max_iter=5)  # tied starts
@example(seed=3586, n=20, d=3, k=5, n_init=2, tol=1e-3, reg=1e-6, collapse=0.0, max_iter=1)    # score near 0
def test_fit_equals_sklearn(seed, n, d, k, n_init, tol, reg, collapse, max_iter):
    X = clustered(seed, n, d, k, collapse)
    kw = dict(reg_covar=reg, n_init=n_init, max_iter=max_iter, tol=tol, random_state=seed % 1000)
    gm = sklearn_fit(X, k, **kw)
    # Of n_init starts that reach the same mixture with the components in another order, the
    # rounding of the lower bounds (a tie for scikit-learn) may prefer another one: the same fit,
    # permuted. The compiled kernel rounds otherwise.
    ours = fit_mixture(X, k, **kw)
    assert_same_fit(matched_to(ours, gm) if n_init > 1 else ours, gm, X, same_start=n_init == 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_near_singular_data_equal_sklearn(seed):
    """A column almost a copy of another (1e-7 apart): covariances near singular, reg_covar matters.

    The parameters agree to 1e-8; the compiled kernel's other rounding moves the log-likelihood of
    these ill-conditioned fits by up to about 1e-9 relative."""
    rng = np.random.default_rng(seed)
    X = clustered(seed, 600, 3, 4)
    X = np.column_stack([X, X[:, 0] + 1e-7 * rng.standard_normal(len(X))])
    kw = dict(reg_covar=1e-6, max_iter=300, tol=1e-5, random_state=seed)
    for k in (2, 5):
        assert_same_fit(fit_mixture(X, k, **kw), sklearn_fit(X, k, **kw), X, bound_rtol=1e-8)


def test_given_start_equals_sklearn_init():
    X = clustered(3, 500, 4, 3)
    gm0 = sklearn_fit(X, 3, random_state=0, max_iter=50)
    start = (gm0.weights_, gm0.means_, gm0.precisions_)
    Y = X + 0.3
    for max_iter in (1, 40):
        gm = sklearn_fit(Y, 3, weights_init=start[0], means_init=start[1], precisions_init=start[2],
                         max_iter=max_iter, random_state=0, tol=1e-6)
        assert_same_fit(fit_mixture(Y, 3, max_iter=max_iter, tol=1e-6, random_state=0, start=start), gm, Y)
    # no iteration: the start itself (scikit-learn has no covariances then and fails)
    ours = fit_mixture(Y, 3, max_iter=0, start=start)
    np.testing.assert_allclose(np.linalg.inv(ours.covariances), start[2], rtol=1e-8)
    np.testing.assert_array_equal(ours.means, start[1])


def sklearn_sweep(X, ks, n_effective=None, **kw):
    """The BIC sweep as GMM did it with scikit-learn: (BIC by K, best GaussianMixture)."""
    bic, fits = {}, {}
    for k in ks:
        fits[k] = gm = sklearn_fit(X, k, **kw)
        if n_effective is None:
            bic[k] = gm.bic(X)
        else:
            m = min(n_effective, float(len(X)))
            p = (k - 1) + k * X.shape[1] + k * X.shape[1] * (X.shape[1] + 1) / 2
            bic[k] = -2.0 * m * gm.score(X) + p * np.log(m)
    return bic, fits[min(bic, key=bic.get)]


@pytest.fixture(scope="module")
def demo_data():
    """The frames the skill model encodes: two sessions of a naive and an expert teacher."""
    from cuebench.models.mixtures.skill import SkillModel, object_names
    from cuebench.sim.loop.reproduce import CHANNELS, with_elevation
    from cuebench.sim.teacher.sessions import session_demos

    out = []
    for teacher, seed in (("naive", 556), ("expert", 3)):
        ds = with_elevation(session_demos(teacher, 5, seed, cues=False))
        sm = SkillModel(channels=CHANNELS)
        sm.objects_ = object_names(ds)
        frames, chan = sm._data(ds)
        out += list(frames.values()) + [chan]
    return out


@pytest.fixture(scope="module")
def demo_sweeps(demo_data):
    """scikit-learn's BIC sweeps of the demonstration frames (every other one with an effective size)."""
    return [sklearn_sweep(X, range(2, 11), 50.0 if i % 2 else None, reg_covar=1e-6, max_iter=500, tol=1e-4,
                          random_state=7) for i, X in enumerate(demo_data)]


def test_bic_sweep_on_demonstrations_equals_sklearn(demo_data, demo_sweeps):
    """Same K, BIC curve and parameters as the scikit-learn sweep, on every frame of two sessions."""
    same_k = 0
    for i, (X, (bic, best)) in enumerate(zip(demo_data, demo_sweeps)):
        effective = 50.0 if i % 2 else None
        g = GMM(range(2, 11), random_state=7, n_effective=effective).fit(X)
        assert sorted(g.bic_) == sorted(bic)
        for k in bic:
            assert g.bic_[k] == pytest.approx(bic[k], rel=1e-9)
        same_k += g.n_components_ == best.n_components
        np.testing.assert_allclose(g.weights_, best.weights_ / best.weights_.sum(), **TIGHT)
        np.testing.assert_allclose(g.means_, best.means_, **TIGHT)
        np.testing.assert_allclose(g.covariances_, best.covariances_, **TIGHT)
    assert same_k == len(demo_data)


def test_refit_equals_sklearn_warm_start(demo_data):
    """GMM.refit (the generative incremental update's EM) is scikit-learn's EM from the given parameters."""
    X, Y = demo_data[0], demo_data[3]
    g = GMM(range(4, 5), random_state=0).fit(X)
    for max_iter in (None, 3):
        r = g.refit(Y, max_iter=max_iter)
        gm = sklearn_fit(Y, 4, weights_init=g.weights_, means_init=g.means_,
                         precisions_init=np.linalg.inv(g.covariances_), max_iter=max_iter or g.max_iter,
                         tol=g.tol, reg_covar=g.reg_covar, random_state=0)
        np.testing.assert_allclose(r.weights_, gm.weights_ / gm.weights_.sum(), **TIGHT)
        np.testing.assert_allclose(r.means_, gm.means_, **TIGHT)
        np.testing.assert_allclose(r.covariances_, gm.covariances_, **TIGHT)
        assert r.n_samples_ == len(Y) and r.bic_ == g.bic_


@pytest.mark.parametrize("kw,msg", [
    (dict(reg_covar=-1.0), "reg_covar"), (dict(reg_covar=np.nan), "reg_covar"), (dict(n_init=0), "n_init"),
    (dict(n_init=1.5), "n_init"), (dict(max_iter=-1), "max_iter"), (dict(tol=-1e-3), "tol"),
])
def test_bad_settings(kw, msg):
    X = clustered(0, 100, 2, 2)
    with pytest.raises(CuebenchError, match=msg):
        GMM(range(1, 3), **kw).fit(X)


def test_ill_defined_covariance_is_a_clear_error():
    """Without reg_covar a component on identical points has a singular covariance: scikit-learn's
    ValueError there, ours a CuebenchError (a ValueError) naming the cause."""
    X = np.vstack([np.tile([[0.0, 0.0]], (20, 1)), np.random.default_rng(0).normal(5, 1, (40, 2))])
    with pytest.raises(ValueError):
        sklearn_fit(X, 2, reg_covar=0.0, random_state=0)
    with pytest.raises(CuebenchError, match="ill-defined covariance"):
        fit_mixture(X, 2, reg_covar=0.0, random_state=0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 20), d=st.integers(1, 7), k=st.integers(1, 4), scale=st.sampled_from([1e-6, 1.0, 1e4]))
def test_compiled_precision_factor_equals_lapack(seed, d, k, scale):
    """The compiled Cholesky and triangular inverse give LAPACK's factors; a non-positive-definite
    matrix (one eigenvalue turned negative) is refused as potrf refuses it."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, d, d))
    cov = scale * (A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d))
    out = np.empty_like(cov)
    assert all(em_kernels.precision_factor(c, o) for c, o in zip(cov, out))
    np.testing.assert_allclose(out, precision_cholesky(cov), rtol=1e-9, atol=1e-12 * np.abs(out).max())
    w, v = np.linalg.eigh(cov[0])
    w[0] = -abs(w[0])
    assert not em_kernels.precision_factor((v * w) @ v.T, out[0])


def test_refit_checks_input():
    g = GMM(range(2, 3)).fit(clustered(1, 200, 3, 2))
    with pytest.raises(CuebenchError, match="columns"):
        g.refit(clustered(1, 200, 2, 2))
    with pytest.raises(CuebenchError, match="too few points"):
        GMM(range(5, 6)).fit(clustered(1, 200, 3, 2)).refit(clustered(2, 4, 3, 1))
    with pytest.raises(CuebenchError, match="not fitted"):
        GMM().refit(clustered(1, 50, 3, 2))
    with pytest.raises(CuebenchError, match="weights_init"):
        fit_mixture(clustered(1, 50, 3, 2), 2, start=([0.7, 0.7], np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1))))
    with pytest.raises(CuebenchError, match="precisions_init"):
        fit_mixture(clustered(1, 50, 3, 2), 2, start=([0.5, 0.5], np.zeros((2, 3)), -np.tile(np.eye(3), (2, 1, 1))))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 20), k=st.integers(1, 9), n=st.integers(1, 50), ties=st.booleans())
def test_compiled_normalisation_equals_scipy_logsumexp(seed, k, n, ties):
    """Per point log-sum-exp (scikit-learn's, scipy's formula) and responsibilities exp(a - norm),
    with ties at the maximum, -inf terms, points whose terms are all -inf (NaN responsibilities, as
    scikit-learn's) and +inf terms."""
    from scipy.special import logsumexp

    rng = np.random.default_rng(seed)
    a = rng.normal(0, 30, size=(k, n))
    if ties:
        a[:, ::3] = np.round(a[:, ::3] / 40)
    a[rng.random((k, n)) < 0.2] = -np.inf
    a[:, ::7] = -np.inf
    if n > 4:
        a[0, 4] = np.inf
    norm = logsumexp(a, axis=0)
    with np.errstate(invalid="ignore"):
        expected, norm_sum = np.exp(a - norm), norm.sum()
    got = a.copy()
    total = em_kernels._normalise(got)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-300)
    assert total == pytest.approx(norm_sum, rel=1e-12) or (np.isnan(total) and np.isnan(norm_sum))


def test_warm_up_leaves_the_kernels_compiled():
    from cuebench.models.mixtures import em
    from cuebench.models.kernels import em_kernels

    em.warm_up()
    for name in ("run_em", "e_step_resp"):   # what fit_mixture calls: the iterations, then the final score
        assert getattr(em_kernels, name).signatures, name   # a numba dispatcher holding a compiled signature
