"""GMM encoding with BIC, and incremental learning."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.mixtures.incremental import (
    sample_conditional,
    update_direct,
    update_generative,
)
from sklearn.mixture import GaussianMixture


def trajectories(n_demos=6, T=200, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 8, T)
    out = []
    for _ in range(n_demos):
        a = 1 + 0.1 * rng.standard_normal()
        out.append(np.column_stack([
            t, a * np.sin(t / 2) + 0.02 * rng.standard_normal(T),
            a * np.cos(t / 3) + 0.02 * rng.standard_normal(T),
            0.3 * t + 0.1 * rng.standard_normal() + 0.02 * rng.standard_normal(T)]))
    return out


def test_loglik_equals_sklearn_score():
    X = np.vstack(trajectories(3))
    g = GMM(range(4, 5)).fit(X)
    # scikit-learn's own scoring of the same parameters (independent implementation)
    sk = GaussianMixture(4, covariance_type="full")
    sk.weights_, sk.means_, sk.covariances_ = g.weights_, g.means_, g.covariances_
    sk.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(g.covariances_))
    np.testing.assert_allclose(g.score_samples(X), sk.score_samples(X), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(g.score(X), sk.score(X), rtol=1e-10)
    np.testing.assert_allclose(g.bic(X), sk.bic(X), rtol=1e-10)


def test_bic_picks_true_number_of_clusters():
    rng = np.random.default_rng(1)
    centres = np.array([[0, 0], [6, 0], [0, 6]])
    X = np.vstack([rng.normal(c, 0.5, size=(150, 2)) for c in centres])
    g = GMM(range(1, 7)).fit(X)
    assert g.n_components_ == 3
    assert min(g.bic_, key=g.bic_.get) == 3 and sorted(g.bic_) == list(range(1, 7))


def test_same_seed_same_model(tmp_path):
    X = np.vstack(trajectories(2))
    a, b = GMM(range(2, 6), random_state=3).fit(X), GMM(range(2, 6), random_state=3).fit(X)
    np.testing.assert_array_equal(a.means_, b.means_)
    a.save(tmp_path / "g.nc")
    c = GMM.load(tmp_path / "g.nc")
    np.testing.assert_array_equal(c.covariances_, a.covariances_)
    assert c.bic_ == a.bic_ and c.n_samples_ == a.n_samples_


def test_fit_memo_returns_what_em_returns(monkeypatch):
    """The loop's fit memo: a hit equals a fresh EM fit, is a copy, and any setting changes the key."""
    from collections import OrderedDict

    import cuebench.sim.loop.run_cache as M

    X = np.vstack(trajectories(2, seed=4))
    monkeypatch.delenv(M.RUN_CACHE_ENV, raising=False)
    monkeypatch.setattr(M, "_FITS", OrderedDict())
    first = M.memo_fit(GMM(range(2, 5), random_state=1), X)
    assert len(M._FITS) == 1
    hit = M.memo_fit(GMM(range(2, 5), random_state=1), X.copy())      # equal data, another array
    assert len(M._FITS) == 1
    fresh = GMM(range(2, 5), random_state=1).fit(X)                   # EM itself, no memo
    for g in (first, hit):
        np.testing.assert_array_equal(g.means_, fresh.means_)
        np.testing.assert_array_equal(g.covariances_, fresh.covariances_)
        np.testing.assert_array_equal(g.weights_, fresh.weights_)
        assert g.bic_ == fresh.bic_ and g.n_samples_ == fresh.n_samples_ == X.shape[0]
    hit.means_ += 1.0                                                  # callers cannot corrupt the memo
    again = M.memo_fit(GMM(range(2, 5), random_state=1), X)
    np.testing.assert_array_equal(again.means_, fresh.means_)
    for other in (GMM(range(2, 5), random_state=2), GMM(range(2, 6), random_state=1),
                  GMM(range(2, 5), random_state=1, tol=1e-3)):
        M.memo_fit(other, X)
    assert len(M._FITS) == 4
    X2 = X.copy()
    X2[0, 1] += 1e-9                                                   # one value changed: a new fit
    M.memo_fit(GMM(range(2, 5), random_state=1), X2)
    assert len(M._FITS) == 5
    M.memo_fit(GMM(range(2, 5), random_state=np.random.RandomState(0)), X)  # a generator: never memoized
    assert len(M._FITS) == 5


def test_fit_memo_on_disk_for_other_processes(tmp_path, monkeypatch):
    """With $CUEBENCH_RUN_CACHE set, a fit is stored as NPZ and another process's lookup returns it."""
    from collections import OrderedDict

    import cuebench.sim.loop.run_cache as M

    X = np.vstack(trajectories(2, seed=5))
    fresh = GMM(range(2, 5), random_state=1).fit(X)
    monkeypatch.setenv(M.RUN_CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(M, "_FITS", OrderedDict())
    M.memo_fit(GMM(range(2, 5), random_state=1), X)
    files = list(tmp_path.glob("gmm-*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(M, "_FITS", OrderedDict())                    # as a new process: memory empty
    monkeypatch.setattr(GMM, "_fit", lambda self, X, ks: pytest.fail("refit instead of the disk entry"))
    back = M.memo_fit(GMM(range(2, 5), random_state=1), X)
    np.testing.assert_array_equal(back.means_, fresh.means_)
    np.testing.assert_array_equal(back.covariances_, fresh.covariances_)
    np.testing.assert_array_equal(back.weights_, fresh.weights_)
    assert back.bic_ == fresh.bic_ and back.n_components_ == fresh.n_components_
    files[0].write_bytes(files[0].read_bytes()[:40])                  # a truncated entry is refitted
    monkeypatch.undo()
    monkeypatch.setenv(M.RUN_CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(M, "_FITS", OrderedDict())
    again = M.memo_fit(GMM(range(2, 5), random_state=1), X)
    np.testing.assert_array_equal(again.means_, fresh.means_)


def test_skill_model_fits_the_same_with_the_memo(monkeypatch):
    """SkillModel(gmm_fit=memo_fit) encodes exactly what plain EM encodes."""
    from collections import OrderedDict

    import cuebench.sim.loop.run_cache as M
    from cuebench.models.mixtures.skill import SkillModel

    monkeypatch.setattr(M, "_FITS", OrderedDict())
    monkeypatch.delenv(M.RUN_CACHE_ENV, raising=False)
    from cuebench.sim.teacher.sessions import session_demos

    ds = session_demos("expert", 3, 5, cues=False)
    plain = SkillModel(k_range=range(2, 5)).fit(ds)
    memo = SkillModel(k_range=range(2, 5), gmm_fit=M.memo_fit).fit(ds)
    again = SkillModel(k_range=range(2, 5), gmm_fit=M.memo_fit).fit(ds)    # every fit a memo hit
    assert len(M._FITS) == len(plain.frame_gmms_) + 1
    for m in (memo, again):
        for o in plain.objects_:
            np.testing.assert_array_equal(m.frame_gmms_[o].means_, plain.frame_gmms_[o].means_)
            np.testing.assert_array_equal(m.frame_gmms_[o].covariances_, plain.frame_gmms_[o].covariances_)
        np.testing.assert_array_equal(m.local()[1], plain.local()[1])


@pytest.mark.parametrize("X,kr,msg", [
    (np.array([[0.0, np.nan], [1, 2], [2, 3]]), range(1, 2), "NaN"),
    (np.array([[0.0, np.inf], [1, 2], [2, 3]]), range(1, 2), "inf"),
    (np.zeros(10), range(1, 2), "2-D"),
    (np.random.default_rng(0).normal(size=(5, 2)), range(1, 8), "too few points"),
    (np.random.default_rng(0).normal(size=(50, 2)), range(0), "empty"),
    (np.column_stack([np.arange(50.0), np.ones(50)]), range(1, 3), "constant"),
    (np.column_stack([np.arange(50.0), 2 * np.arange(50.0) + 1]), range(1, 3), "linearly dependent"),
])
def test_bad_input(X, kr, msg):
    with pytest.raises(CuebenchError, match=msg):
        GMM(kr).fit(X)


def test_unreadable_model_file(tmp_path):
    p = tmp_path / "bad.nc"
    p.write_text("not netcdf")
    with pytest.raises(CuebenchError, match="unreadable"):
        GMM.load(p)
    with pytest.raises(CuebenchError, match="no such file"):
        GMM.load(tmp_path / "missing.nc")


@pytest.mark.parametrize("method", ["direct", "generative"])
def test_incremental_close_to_batch_without_old_data(method):
    demos = trajectories(6, seed=2)
    g = GMM(range(6, 7)).fit(np.vstack(demos[:2]))
    for i, d in enumerate(demos[2:]):
        if method == "direct":
            g = update_direct(g, d)
        else:
            g = update_generative(g, d, np.random.default_rng(i))
    # The model summarises all points but stores only K Gaussians (no data arrays).
    assert g.n_samples_ == 6 * 200
    assert all(np.asarray(v).size <= 6 * 4 * 4 for v in vars(g).values() if isinstance(v, np.ndarray))
    all_X = np.vstack(demos)
    batch = GMM(range(6, 7)).fit(all_X)
    gap = batch.score(all_X) - g.score(all_X)
    # Stated tolerance: within 0.25 nats per point of a batch refit (EM local optima included;
    # measured 0.01-0.2 for direct and ~0.15 for generative over seeds and K = 4..8).
    assert gap < 0.25
    # and clearly better than the model that never saw the new data
    first = GMM(range(6, 7)).fit(np.vstack(demos[:2]))
    assert g.score(all_X) > first.score(all_X)


def test_direct_update_with_identical_data_keeps_model():
    """Adding data that the model already explains exactly leaves the moments unchanged in expectation:
    a duplicate of the old data set moves the fit very little."""
    X = np.vstack(trajectories(2, seed=4))
    g = GMM(range(5, 6)).fit(X)
    h = update_direct(g, X)
    assert h.n_samples_ == 2 * X.shape[0]
    np.testing.assert_allclose(h.weights_, g.weights_, atol=0.05)
    assert abs(h.score(X) - g.score(X)) < 0.05


def test_conditional_samples_follow_gmr():
    X = np.vstack(trajectories(4, seed=5))
    g = GMM(range(5, 6)).fit(X)
    t = np.full((4000, 1), 3.0)
    pts = sample_conditional(g, np.column_stack([t, np.zeros((4000, 3))]), [0], 4000, np.random.default_rng(0))
    m, c = g.regress(np.array([3.0]), [0], [1, 2, 3], covariance="total")
    np.testing.assert_allclose(pts[:, 1:].mean(0), m[0], atol=4 * np.sqrt(np.diag(c[0]) / 4000).max())
    np.testing.assert_allclose(np.cov(pts[:, 1:].T), c[0], atol=0.15 * np.abs(c[0]).max())


def test_update_checks_input():
    g = GMM(range(2, 3)).fit(np.vstack(trajectories(1)))
    with pytest.raises(CuebenchError, match="columns"):
        update_direct(g, np.zeros((10, 2)) + np.arange(10)[:, None] * [1, 2.5] + np.random.default_rng(0).normal(size=(10, 2)))
    with pytest.raises(CuebenchError, match="not fitted"):
        update_direct(GMM(), np.ones((3, 4)))


def test_set_fitted_takes_parameters_bit_for_bit():
    """A memo hit reproduces a fit exactly: weights are not renormalised (that moves them by an ulp)."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        w = rng.dirichlet(np.ones(5))
        if not np.array_equal(w / w.sum(), w):
            break
    else:
        pytest.skip("no weight vector that renormalisation changes")
    means, covs = rng.normal(size=(5, 2)), np.tile(np.eye(2), (5, 1, 1))
    g = GMM(range(5, 6)).set_fitted(w, means, covs, n_samples=10.0, bic={5: 1.0})
    np.testing.assert_array_equal(g.weights_, w)
    assert g.n_components_ == 5 and g.n_samples_ == 10.0
