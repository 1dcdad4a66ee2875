"""BIC with an effective sample size (GMM n_effective, SkillModel bic_points) against the paper's BIC."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.mixtures.skill import SkillModel
from scipy.stats import multivariate_normal


def smooth_demos(n_demos=6, n_t=200, seed=0):
    """Densely sampled smooth paths (time, x, y): two phases, so few independent points per path."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_t)
    out = []
    for _ in range(n_demos):
        a, b = rng.normal(0, 0.05, 2)
        x = np.where(t < 0.5, a + t, a + 0.5) + 0.002 * np.sin(9 * t + rng.uniform(0, 6))
        y = np.where(t < 0.5, 0.0, b + (t - 0.5)) + 0.002 * np.cos(7 * t + rng.uniform(0, 6))
        out.append(np.column_stack([t, x, y]))
    return np.vstack(out)


def test_effective_bic_formula():
    X = smooth_demos()
    g = GMM(k_range=[3], n_effective=60.0).fit(X)
    ll = np.log(sum(w * multivariate_normal(m, c).pdf(X) for w, m, c in zip(g.weights_, g.means_, g.covariances_)))
    k, d = 3, 3
    p = (k - 1) + k * d + k * d * (d + 1) / 2
    assert g.bic_[3] == pytest.approx(-2 * 60.0 / len(X) * ll.sum() + p * np.log(60.0), rel=1e-6)
    # with every point counted, the paper's BIC
    a, b = GMM(k_range=[3], n_effective=len(X)).fit(X), GMM(k_range=[3]).fit(X)
    assert a.bic_[3] == pytest.approx(b.bic_[3], rel=1e-9)


def correlated_sample(seed=0, m=60, copies=20):
    """m independent draws of a 3-component mixture, each seen ``copies`` times with tiny jitter:
    m x copies points carrying about m points' worth of information (as samples along a demonstration)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    base = centres[rng.integers(0, 3, m)] + rng.normal(0, 0.7, (m, 2))
    return np.repeat(base, copies, axis=0) + rng.normal(0, 0.02, (m * copies, 2))


def test_effective_bic_selects_fewer_components_on_correlated_samples():
    X = correlated_sample(0)
    paper = GMM(k_range=range(1, 9)).fit(X)
    eff = GMM(k_range=range(1, 9), n_effective=60).fit(X)
    assert paper.n_components_ >= 7           # the paper's BIC takes every copy for new information
    assert 2 <= eff.n_components_ <= 4         # near the 3 of the mixture


def test_bic_points_on_the_skill_model_and_bad_values():
    m = SkillModel(bic_points=10)
    assert m._gmm(6).n_effective == 60.0 and SkillModel()._gmm(6).n_effective is None
    with pytest.raises(CuebenchError, match="n_effective"):
        GMM(n_effective=1)
    with pytest.raises(CuebenchError, match="n_effective"):
        GMM(n_effective=float("nan"))
    with pytest.raises(CuebenchError, match="bic_points"):
        SkillModel(bic_points=0)
    with pytest.raises(CuebenchError, match="bic_points"):
        SkillModel(bic_points="many")
    # the setting enters the fit's key, so a memo never mixes the two criteria
    X = smooth_demos(2, 50)
    assert GMM(k_range=[2]).settings_key(X) != GMM(k_range=[2], n_effective=20).settings_key(X)
