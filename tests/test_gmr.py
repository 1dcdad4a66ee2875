"""GMR (Table I) against independent computations."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.gmr import regress
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal


def random_mixture(rng, K, D):
    w = rng.dirichlet(np.ones(K))
    mu = rng.normal(size=(K, D))
    A = rng.normal(size=(K, D, D))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(D)
    return w, mu, cov


def loop_reference(w, mu, cov, x, i, o):
    """Per-point, per-component loop straight from Table I (independent of the batched code)."""
    means, paper, total = [], [], []
    for xj in x:
        lik = np.array([w[k] * multivariate_normal(mu[k, i], cov[k][np.ix_(i, i)]).pdf(xj) for k in range(len(w))])
        beta = lik / lik.sum()
        mk, ck = [], []
        for k in range(len(w)):
            sii_inv = np.linalg.inv(cov[k][np.ix_(i, i)])
            soi = cov[k][np.ix_(o, i)]
            mk.append(mu[k, o] + soi @ sii_inv @ (xj - mu[k, i]))
            ck.append(cov[k][np.ix_(o, o)] - soi @ sii_inv @ soi.T)
        mk, ck = np.array(mk), np.array(ck)
        m = beta @ mk
        means.append(m)
        paper.append(np.einsum("k,kab->ab", beta ** 2, ck))
        total.append(np.einsum("k,kab->ab", beta, ck) + np.einsum("k,ka,kb->ab", beta, mk, mk) - np.outer(m, m))
    return np.array(means), np.array(paper), np.array(total)


def test_single_component_is_gaussian_conditioning():
    rng = np.random.default_rng(0)
    w, mu, cov = random_mixture(rng, 1, 4)
    x = rng.normal(size=(7, 1))
    m, c = regress(w, mu, cov, x, [0], [1, 2, 3])
    s = cov[0]
    gain = s[1:, :1] / s[0, 0]
    np.testing.assert_allclose(m, mu[0, 1:] + (x - mu[0, 0]) @ gain.T, atol=1e-12)
    np.testing.assert_allclose(c, np.broadcast_to(s[1:, 1:] - gain @ s[:1, 1:], (7, 3, 3)), atol=1e-12)
    # with K = 1 both covariance modes coincide
    np.testing.assert_allclose(regress(w, mu, cov, x, [0], [1, 2, 3], covariance="total")[1], c, atol=1e-12)


@pytest.mark.parametrize("in_dims,out_dims", [([0], [1, 2, 3]), ([1, 3], [0, 2]), ([2], [0])])
def test_paper_and_total_match_loop_reference(in_dims, out_dims):
    rng = np.random.default_rng(1)
    w, mu, cov = random_mixture(rng, 5, 4)
    x = rng.normal(size=(20, len(in_dims)))
    m_ref, p_ref, t_ref = loop_reference(w, mu, cov, x, in_dims, out_dims)
    m, c = regress(w, mu, cov, x, in_dims, out_dims, covariance="paper")
    np.testing.assert_allclose(m, m_ref, atol=1e-10)
    np.testing.assert_allclose(c, p_ref, atol=1e-10)
    _, ct = regress(w, mu, cov, x, in_dims, out_dims, covariance="total")
    np.testing.assert_allclose(ct, t_ref, atol=1e-10)


def test_matches_gmr_package():
    from gmr import GMM as PeerGMM

    rng = np.random.default_rng(2)
    w, mu, cov = random_mixture(rng, 4, 3)
    peer = PeerGMM(n_components=4, priors=w, means=mu, covariances=cov)
    x = rng.normal(size=(6, 1))
    m, c = regress(w, mu, cov, x, [0], [1, 2], covariance="total")
    np.testing.assert_allclose(m, peer.predict(np.array([0]), x), atol=1e-9)
    for j in range(6):
        mvn = peer.condition(np.array([0]), x[j]).to_mvn()
        np.testing.assert_allclose(c[j], mvn.covariance, atol=1e-9)


def test_total_covariance_matches_monte_carlo():
    rng = np.random.default_rng(3)
    w, mu, cov = random_mixture(rng, 3, 3)
    x = np.array([[0.2]])
    m, c, beta = regress(w, mu, cov, x, [0], [1, 2], covariance="total", return_beta=True)
    # sample the conditional mixture exactly
    n = 200_000
    k = rng.choice(3, size=n, p=beta[0])
    draws = np.empty((n, 2))
    for kk in range(3):
        s = cov[kk]
        g = s[1:, :1] / s[0, 0]
        mk = mu[kk, 1:] + (g @ (x[0] - mu[kk, :1]))
        ck = s[1:, 1:] - g @ s[:1, 1:]
        idx = k == kk
        draws[idx] = rng.multivariate_normal(mk, ck, size=idx.sum())
    np.testing.assert_allclose(draws.mean(0), m[0], atol=0.02)
    np.testing.assert_allclose(np.cov(draws.T), c[0], atol=0.03 * np.abs(c[0]).max())


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), K=st.integers(1, 6), n=st.integers(1, 30))
def test_outputs_spd_and_beta_normalised(seed, K, n):
    rng = np.random.default_rng(seed)
    w, mu, cov = random_mixture(rng, K, 4)
    x = rng.normal(scale=3.0, size=(n, 1))
    for mode in ("paper", "total"):
        m, c, beta = regress(w, mu, cov, x, [0], [1, 2, 3], covariance=mode, return_beta=True)
        assert m.shape == (n, 3) and c.shape == (n, 3, 3)
        np.testing.assert_allclose(beta.sum(1), 1.0, atol=1e-12)
        np.testing.assert_allclose(c, np.swapaxes(c, 1, 2), atol=0)
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_far_queries_do_not_underflow():
    """Responsibilities in log space: a query 1e3 sd away still gets finite, normalised beta."""
    rng = np.random.default_rng(4)
    w, mu, cov = random_mixture(rng, 3, 2)
    m, c, beta = regress(w, mu, cov, np.array([[1e3]]), [0], [1], return_beta=True)
    assert np.all(np.isfinite(m)) and np.all(np.isfinite(c)) and np.isclose(beta.sum(), 1.0)


@pytest.mark.parametrize("mutate,msg", [
    (lambda a: a.update(x_in=np.array([[np.nan]])), "NaN"),
    (lambda a: a.update(x_in=np.zeros((3, 2))), "input columns"),
    (lambda a: a.update(weights=np.array([0.5, 0.6])), "sum to 1"),
    (lambda a: a.update(in_dims=[0], out_dims=[0, 1]), "overlap"),
    (lambda a: a.update(out_dims=[5]), "indices"),
    (lambda a: a.update(covariance="bogus"), "covariance"),
    (lambda a: a.update(covariances=np.zeros((2, 2, 2))), "positive definite"),
])
def test_bad_input(mutate, msg):
    args = dict(weights=np.array([0.5, 0.5]), means=np.zeros((2, 2)),
                covariances=np.stack([np.eye(2)] * 2), x_in=np.zeros((3, 1)), in_dims=[0], out_dims=[1],
                covariance="paper")
    mutate(args)
    with pytest.raises(CuebenchError, match=msg):
        regress(**args)
