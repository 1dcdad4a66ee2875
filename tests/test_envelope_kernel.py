"""The envelope model's compiled log density: PyMC's for cuebench.models.bayesian.bayes.build_model, by specification."""
import numpy as np
import pytest
from cuebench.models.bayesian import bayes as B
from cuebench.models.kernels.envelope_kernel import _interpolation, expand, log_density_of, supports, user_data
from cuebench.models.common.errors import CuebenchError
from hypothesis import given, settings
from hypothesis import strategies as st


def session(seed, n_demos, T=24):
    d = B.simulate_session(np.random.default_rng(seed), n_demos=n_demos, n_steps=T)
    return B.prepare(d["x"], d["mean"], d["cov"], d["cue"], d["time"])


SESSIONS = [session(1, 3), session(2, 4)]
PRIOR = B.CuePrior(0.2, 0.7)
CASES = {
    "model (a)": (B.MODEL_A, SESSIONS[:1]),
    "model (c), 2 sessions": (B.MODEL_A, SESSIONS),
    "alpha estimated": (B.ALPHA_ESTIMATED, SESSIONS[:1]),
    "alpha, intercept, walk": (B.EnvelopeSpec(link="alpha"), SESSIONS[:1]),
    "alpha 0.5 fixed, walk": (B.EnvelopeSpec(link="alpha", alpha=0.5), SESSIONS[:1]),
    "no intercept": (B.EnvelopeSpec(intercept=False), SESSIONS[:1]),
    "no smooth term, 2 sessions": (B.EnvelopeSpec(smooth=None), SESSIONS),
}
_PYMC: dict = {}


def pymc_of(case):
    """PyMC's model, its log density and gradient over a flat point in the order of ``model.value_vars``."""
    if case not in _PYMC:
        spec, ss = CASES[case]
        model = B.build_model(ss if len(ss) > 1 else ss[0], spec, PRIOR)
        names = [v.name for v in model.value_vars]
        shapes = [model.initial_point()[n].shape for n in names]
        logp, dlogp = model.compile_logp(), model.compile_dlogp()

        def point(x):
            out, o = {}, 0
            for n, sh in zip(names, shapes):
                k = int(np.prod(sh))
                out[n] = x[o:o + k].reshape(sh)
                o += k
            return out

        _PYMC[case] = (model, point, sum(int(np.prod(s)) for s in shapes),
                       lambda x: float(logp(point(x))), lambda x: np.asarray(dlogp(point(x))))
    return _PYMC[case]


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(CASES)), st.integers(0, 2 ** 31), st.sampled_from([0.3, 1.0]))
def test_log_density_and_gradient_are_pymcs(case, seed, scale):
    spec, ss = CASES[case]
    _, _, n, logp, dlogp = pymc_of(case)
    rng = np.random.default_rng(seed)
    x, x2 = rng.normal(0.0, scale, n), rng.normal(0.0, 0.3, n)
    lp, g = log_density_of(x, ss, spec, PRIOR)
    lp2, _ = log_density_of(x2, ss, spec, PRIOR)
    # equal up to PyMC's rounding: its Gamma and Beta densities carry float32 parameters (tau_b's rate 10 as
    # 1 / float32(0.1): 1.5e-8 relative in tau_b's term; Beta's constant 2e-8 off scipy's); the kernel's are exact
    offset = lp2 - logp(x2)
    assert abs(offset) < 1e-5
    assert lp == pytest.approx(logp(x) + offset, rel=1e-8)
    ref = dlogp(x)
    np.testing.assert_allclose(g, ref, rtol=1e-7, atol=1e-6 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("case", ["model (c), 2 sessions", "alpha, intercept, walk"])
def test_gradient_is_the_log_densitys_derivative(case):
    # central differences of the kernel's own log density: independent of PyMC
    spec, ss = CASES[case]
    n = pymc_of(case)[2]
    x = np.random.default_rng(4).normal(0.0, 0.3, n)
    _, g = log_density_of(x, ss, spec, PRIOR)
    h = 1e-6
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        fd = (log_density_of(x + e, ss, spec, PRIOR)[0] - log_density_of(x - e, ss, spec, PRIOR)[0]) / (2 * h)
        assert fd == pytest.approx(g[i], rel=1e-5, abs=1e-5), i


@pytest.mark.parametrize("case", sorted(CASES))
def test_expand_gives_the_models_variables(case):
    spec, ss = CASES[case]
    model, point, n, _, _ = pymc_of(case)
    x = np.random.default_rng(0).normal(0.0, 0.5, n)
    got = expand(x, ss, spec, PRIOR)
    values = {v.name: v for v in model.unobserved_value_vars}
    ref = model.compile_fn([values[k] for k in got], inputs=model.value_vars, on_unused_input="ignore")(point(x))
    for (name, v), r in zip(got.items(), ref):
        np.testing.assert_allclose(v, r, rtol=1e-12, atol=1e-15, err_msg=name)


def test_a_fit_through_the_kernel_recovers_the_cue_effect():
    d = B.simulate_session(np.random.default_rng(11), n_demos=5, n_steps=100, b=-1.0)
    data = B.prepare(d["x"], d["mean"], d["cov"], d["cue"], d["time"])
    assert supports(B.MODEL_A, [data])
    fit = B.fit_envelope(data, B.MODEL_A, seed=1, draws=1000, tune=1000, predictive=0, cores=1)
    assert B.diagnostics(fit.idata)["ok"]
    lo, hi = np.quantile(fit.draws("b"), [0.03, 0.97])
    assert lo < -1.0 < hi


def test_the_kernels_posterior_is_the_compiled_pymc_models():
    # Same model, same sampler, two implementations of the log density: posterior means agree within
    # Monte Carlo error (other rounding, so other draws); the same seed repeats the kernel's draws exactly.
    d = B.simulate_session(np.random.default_rng(5), n_demos=4, n_steps=60, b=-1.0)
    data = B.prepare(d["x"], d["mean"], d["cov"], d["cue"], d["time"])
    model = B.build_model(data, B.MODEL_A, PRIOR)
    kw = dict(draws=1000, tune=1000, chains=2, cores=1, seed=2, target_accept=0.95, sampler="nutpie")
    ours = B._sample(model, kernel=([data], B.MODEL_A, PRIOR), **kw)
    again = B._sample(model, kernel=([data], B.MODEL_A, PRIOR), **kw)
    ref = B._sample(model, key=("test", 1), **kw)
    B._COMPILED.pop(("test", 1), None)
    import arviz as az

    for name in ("a", "b", "sigma_rw"):
        np.testing.assert_array_equal(ours.posterior[name].values, again.posterior[name].values)
        a, r = ours.posterior[name].values, ref.posterior[name].values
        se = np.hypot(*(np.asarray(az.mcse(x.posterior, var_names=[name])[name].values) for x in (ours, ref)))
        assert np.all(np.abs(a.mean(axis=(0, 1)) - r.mean(axis=(0, 1))) < 4 * se), name


def test_specifications_it_does_not_cover_go_to_pymc():
    assert not supports(B.EnvelopeSpec(smooth="hsgp", n_basis=16), SESSIONS[:1])
    assert not supports(B.EnvelopeSpec(link="alpha", alpha=0.5, intercept=False, smooth=None), SESSIONS[:1])
    other_grid = session(3, 3, T=30)
    assert not supports(B.MODEL_A, [SESSIONS[0], other_grid])
    with pytest.raises(CuebenchError, match="not covered"):
        user_data(SESSIONS[:1], B.EnvelopeSpec(smooth="hsgp", n_basis=16), PRIOR)


def test_basis_that_is_not_an_interpolation_is_refused():
    phi = B.rw_basis(np.linspace(0, 1, 10), 4)
    assert np.array_equal(_interpolation(phi)[:, 0], np.minimum(np.floor(np.linspace(0, 1, 10) * 3), 3))
    bad = phi.copy()
    bad[5, 0] = 0.1
    with pytest.raises(CuebenchError, match="interpolation"):
        _interpolation(bad)


def test_bad_point_is_refused():
    with pytest.raises(CuebenchError, match="coordinates"):
        log_density_of(np.zeros(3), SESSIONS[:1], B.MODEL_A, PRIOR)
    with pytest.raises(CuebenchError, match="coordinates"):
        expand(np.zeros(3), SESSIONS[:1], B.MODEL_A, PRIOR)
