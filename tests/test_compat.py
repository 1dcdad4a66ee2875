"""cuebench.models.common.compat gives the same answers on PyMC 5 / ArviZ 0.x (Python 3.11) and on PyMC 6 /
ArviZ 1 (Python 3.12+): each test runs on whichever stack is installed and checks against numbers
computed here without ArviZ (or known in closed form), so both stacks are held to the same values."""
import numpy as np
import pytest
import xarray as xr
from cuebench.models.common import compat
from scipy.special import logsumexp
from scipy.stats import genpareto


def _result():
    rng = np.random.default_rng(0)
    return compat.from_dict({"posterior": {"mu": rng.normal(size=(2, 50)), "beta": rng.normal(size=(2, 50, 3))},
                             "sample_stats": {"diverging": np.zeros((2, 50), bool)}},
                            coords={"condition": ["a", "b", "c"]}, dims={"beta": ["condition"]})


def test_groups_and_group_are_the_arrays_given():
    idata = _result()
    assert set(compat.groups(idata)) == {"posterior", "sample_stats"}
    post = compat.group(idata, "posterior")
    assert isinstance(post, xr.Dataset)
    assert post["beta"].dims == ("chain", "draw", "condition") and list(post["condition"].values) == ["a", "b", "c"]
    np.testing.assert_array_equal(post["mu"].values, np.random.default_rng(0).normal(size=(2, 50)))
    with pytest.raises(KeyError, match="no 'prior' group"):
        compat.group(idata, "prior")


def test_add_group_and_extend():
    idata = _result()
    ll = xr.Dataset({"z": (("chain", "draw", "demo"), np.ones((2, 50, 4)))})
    compat.add_group(idata, "log_likelihood", ll)
    compat.add_group(idata, "log_likelihood", ll * 2)          # replaces, does not duplicate
    np.testing.assert_array_equal(compat.group(idata, "log_likelihood")["z"].values, 2.0)
    other = compat.from_dict({"prior": {"mu": np.zeros((1, 10))}, "posterior": {"mu": np.ones((1, 10))}})
    compat.extend(idata, other)
    assert set(compat.groups(idata)) == {"posterior", "sample_stats", "log_likelihood", "prior"}
    assert compat.group(idata, "posterior")["mu"].shape == (2, 50)     # kept its own posterior
    with pytest.raises(TypeError, match="xarray Dataset"):
        compat.add_group(idata, "bad", np.zeros(3))


def test_observed_data_without_sample_dims():
    ds = compat.dict_to_dataset({"y": np.arange(6.0).reshape(2, 3)}, coords={"demo": [10, 11]},
                                dims={"y": ["demo", "t"]}, sample_dims=())
    assert ds["y"].dims == ("demo", "t") and list(ds["demo"].values) == [10, 11]


def _shortest_interval(x, prob):
    """The shortest window spanning floor(prob * n) steps of the sorted draws."""
    s = np.sort(x)
    k = int(np.floor(prob * len(s)))
    widths = s[k:] - s[:len(s) - k]
    i = int(np.argmin(widths))
    return s[i], s[i + k]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hdi_is_the_shortest_interval(seed):
    x = np.random.default_rng(seed).gamma(2.0, size=3000)       # skewed: the HDI is not the central interval
    assert compat.hdi(x, 0.94) == pytest.approx(_shortest_interval(x, 0.94))
    with pytest.raises(ValueError, match="prob"):
        compat.hdi(x, 1.5)
    with pytest.raises(ValueError, match="1-D"):
        compat.hdi(np.array([1.0, np.nan, 2.0]), 0.9)


def test_psislw_normalises_and_fits_the_tail():
    # Importance ratios with generalised-Pareto tails: PSIS fits the M = 3 sqrt(S) largest ratios
    # (Vehtari et al. 2024, "Pareto smoothed importance sampling", JMLR 25); its k is the tail shape
    # that scipy's maximum-likelihood fit of the same excesses finds.
    rng = np.random.default_rng(3)
    S = 4000
    ratios = genpareto.rvs(np.array([0.2, 0.5, 0.9])[:, None], size=(3, S), random_state=rng) + 1.0
    lw = np.log(ratios)
    lw_before = lw.copy()
    smoothed, k = compat.psislw(lw)
    np.testing.assert_array_equal(lw, lw_before)                 # input untouched
    np.testing.assert_allclose(logsumexp(smoothed, axis=-1), 0.0, atol=1e-9)
    M = int(3 * np.sqrt(S))
    for row, k_row in zip(ratios, k):
        tail = np.sort(row)[-M - 1:]
        assert k_row == pytest.approx(genpareto.fit(tail[1:] - tail[0], floc=0)[0], abs=0.05)
    for row, srow in zip(lw, smoothed):                          # smoothing keeps the order of the weights
        order = np.argsort(row, kind="stable")
        assert np.all(np.diff(srow[order]) >= -1e-12)


@pytest.mark.parametrize("S", [2, 20, 24])
def test_psislw_of_too_few_draws_is_infinite_k_and_normalised_weights(S):
    # under 25 draws the tail (S / 5 draws) is too short for the Pareto fit, on either stack
    lw = np.random.default_rng(S).normal(size=(3, S))
    smoothed, k = compat.psislw(lw)
    assert k.shape == (3,) and np.all(np.isinf(k))
    np.testing.assert_allclose(smoothed, lw - logsumexp(lw, axis=-1, keepdims=True), rtol=0, atol=1e-12)


def test_a_sampled_result_reads_the_same_on_either_stack():
    """PyMC's own NUTS on a conjugate normal model: the posterior through compat is the closed form."""
    import pymc as pm

    y = np.random.default_rng(4).normal(1.0, 1.0, 20)
    with pm.Model():
        mu = pm.Normal("mu", 0.0, 10.0)
        pm.Normal("y", mu, 1.0, observed=y)
        idata = pm.sample(draws=400, tune=300, chains=2, cores=1, random_seed=5, nuts_sampler="pymc",
                          progressbar=False, compute_convergence_checks=False)
        pred = pm.sample_posterior_predictive(compat.group(idata, "posterior").sel(draw=slice(None, None, 40)),
                                              random_seed=6, progressbar=False)
    assert {"posterior", "sample_stats", "observed_data"} <= set(compat.groups(idata))
    prec = 1 / 10.0 ** 2 + len(y)
    mean, sd = y.sum() / prec, prec ** -0.5
    draws = compat.group(idata, "posterior")["mu"].values.ravel()
    assert abs(draws.mean() - mean) < 4 * sd / np.sqrt(200)      # 200: a floor for the ESS of 800 draws
    lo, hi = compat.hdi(draws, 0.94)
    assert lo < mean < hi and hi - lo == pytest.approx(2 * 1.881 * sd, rel=0.2)
    assert compat.group(pred, "posterior_predictive")["y"].shape == (2, 10, len(y))


def test_pytensor_links_c_says_which_linker_compiles():
    import pytensor
    import pytensor.tensor as pt

    A, v = pt.matrix("A"), pt.vector("v")
    f = pytensor.function([A, v], A @ v)
    linker = type(f.maker.linker).__name__
    assert compat.pytensor_links_c() == (linker == "VMLinker")
    a, x = np.arange(9.0).reshape(3, 3), np.arange(3.0)
    np.testing.assert_allclose(f(a, x), a @ x)


def test_nutpie_mass_matrix_is_a_keyword_nutpie_takes():
    import inspect

    import nutpie

    params = inspect.signature(nutpie.sample).parameters
    for low_rank in (True, False):
        (name, value), = compat.nutpie_mass_matrix(low_rank).items()
        assert name in params
        assert value in ({"low_rank", True} if low_rank else {"diag", False})
        if "adaptation" in params:          # nutpie 0.16.11 warns on the old name
            assert name == "adaptation"


def test_posterior_predictive_keeps_the_posterior_of_data_dependent_variables():
    """With the sampling's pm.Data as constant data, only the observed variable is redrawn: the
    replicated z sits at the posterior of b (5), not at b's prior (0), as it would from a bare posterior."""
    import pymc as pm

    with pm.Model() as model:
        b_prior = pm.Data("b_prior", np.array([0.0, 1.0]))
        b = pm.Normal("b", b_prior[0], b_prior[1])
        pm.Normal("z", b, 0.1, observed=np.full(20, 5.0))
        idata = pm.sample(100, tune=100, chains=1, progressbar=False, random_seed=0,
                          compute_convergence_checks=False)
        post = compat.group(idata, "posterior")
        trace = compat.with_constant_data(post, {v.name: v.get_value() for v in model.data_vars})
        rep = pm.sample_posterior_predictive(trace, random_seed=1, progressbar=False)
    z = compat.group(rep, "posterior_predictive")["z"].values
    assert abs(z.mean() - float(post["b"].mean())) < 0.05 and z.std() < 0.2
