"""The success model's compiled log density: equal to PyMC's for the model of cuebench.models.success_analysis.success."""
import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.models.success_analysis.success import BETA_SD, SIGMA_SD, build_model
from cuebench.models.kernels.success_kernel import expand, log_density_of, user_data, zero_sum
from hypothesis import given, settings
from hypothesis import strategies as st

ORDER = ("sigma_session_log__", "sigma_situation_log__", "gamma", "w_session_zerosum__", "z_situation")
_REF: dict = {}


def pymc_functions(y):
    """PyMC's log density and gradient of build_model(y) over a flat point in the kernel's coordinate order."""
    key = (y.shape, y.tobytes())
    if key not in _REF:
        model = build_model(y)
        assert [v.name for v in model.value_vars] == list(ORDER)   # then dlogp's order is the kernel's
        logp, dlogp = model.compile_logp(), model.compile_dlogp()
        C, S, M = y.shape
        sizes = np.cumsum([0, 1, 1, C, S - 1, S * M])

        def point(x):
            return {n: (x[a] if b - a == 1 and n.startswith("sigma") else x[a:b].reshape(-1, M) if n == "z_situation"
                        else x[a:b]) for n, a, b in zip(ORDER, sizes[:-1], sizes[1:])}

        _REF[key] = (lambda x: float(logp(point(x))), lambda x: np.asarray(dlogp(point(x))), model)
    return _REF[key]


def outcomes(C, S, M, seed, p=0.4):
    return (np.random.default_rng(seed).random((C, S, M)) < p).astype(np.int8)


def halfnormal_constant_offset():
    """PyMC's HalfNormal log density minus scipy's (a constant of PyMC's rounding, 1.2e-8); the kernel is scipy's."""
    import pymc as pm
    from scipy.stats import halfnorm

    v = 0.7
    return float(pm.logp(pm.HalfNormal.dist(SIGMA_SD), v).eval()) - halfnorm(scale=SIGMA_SD).logpdf(v)


SHAPES = ((2, 2, 1), (3, 4, 2), (6, 5, 3))


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(SHAPES), st.integers(0, 2 ** 31), st.sampled_from([0.5, 2.0, 6.0]))
def test_log_density_and_gradient_are_pymcs(shape, seed, scale):
    y = outcomes(*shape, seed=sum(shape))   # a few outcome arrays: PyMC compiles its functions per array
    C, S, M = shape
    logp, dlogp, _ = pymc_functions(y)
    x = np.random.default_rng(seed).normal(0.0, scale, 2 + C + S - 1 + S * M)
    lp, g = log_density_of(x, y, BETA_SD, SIGMA_SD)
    assert lp == pytest.approx(logp(x) - 2 * halfnormal_constant_offset(), rel=1e-12, abs=1e-9)
    np.testing.assert_allclose(g, dlogp(x), rtol=1e-9, atol=1e-9 * (1 + np.abs(g).max()))


def test_logits_beyond_the_fast_paths_range_are_exact():
    # Logits of several hundred (the stable per-episode path) and moderate ones (the product path)
    # in one evaluation, against PyMC.
    y = outcomes(3, 4, 2, seed=9)
    logp, dlogp, _ = pymc_functions(y)
    x = np.random.default_rng(3).normal(0.0, 0.5, 2 + 3 + 3 + 8)
    x[2:5] = [250.0, -1.0, 0.3]        # a condition whose logits overflow the product of (1 + e^eta)
    lp, g = log_density_of(x, y, BETA_SD, SIGMA_SD)
    assert np.isfinite(lp) and lp == pytest.approx(logp(x) - 2 * halfnormal_constant_offset(), rel=1e-12)
    np.testing.assert_allclose(g, dlogp(x), rtol=1e-9, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2 ** 31))
def test_zero_sum_is_pymcs_transform(S, seed):
    import pytensor.tensor as pt
    from pymc.distributions.transforms import ZeroSumTransform

    f = np.random.default_rng(seed).normal(size=S - 1)
    ref = ZeroSumTransform([-1]).backward(pt.as_tensor_variable(f)).eval()
    got = zero_sum(f)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    assert abs(got.sum()) < 1e-12 and np.isclose(got @ got, f @ f)   # orthonormal onto the zero-sum plane


def test_expand_gives_the_models_variables():
    y = outcomes(3, 4, 2, seed=9)
    _, _, model = pymc_functions(y)
    x = np.random.default_rng(0).normal(size=2 + 3 + 3 + 8)
    got = expand(x, y)
    sizes = np.cumsum([0, 1, 1, 3, 3, 8])
    point = {n: x[a:b].reshape(-1, 2) if n == "z_situation" else (x[a] if n.startswith("sigma") else x[a:b])
             for n, a, b in zip(ORDER, sizes[:-1], sizes[1:])}
    values = {v.name: v for v in model.unobserved_value_vars}    # each variable as a function of the point
    ref = model.compile_fn([values[n] for n in got], inputs=model.value_vars, on_unused_input="ignore")(point)
    for (name, v), r in zip(got.items(), ref):
        np.testing.assert_allclose(v, r, rtol=1e-12, err_msg=name)


@pytest.mark.parametrize("y, msg", [(np.zeros((2, 1, 3)), "session >= 2"), (np.zeros((2, 3)), "expected")])
def test_bad_outcomes_are_refused(y, msg):
    with pytest.raises(CuebenchError, match=msg):
        user_data(y, BETA_SD, SIGMA_SD)


def test_bad_point_is_refused():
    with pytest.raises(CuebenchError, match="coordinates"):
        log_density_of(np.zeros(3), outcomes(2, 3, 2, seed=0), BETA_SD, SIGMA_SD)
    with pytest.raises(CuebenchError, match="coordinates"):
        expand(np.zeros(3), outcomes(2, 3, 2, seed=0))
