"""When the posterior pays: the factor ratio, the calibrations by size, the rule and the summary's wiring
(no teacher session is run here)."""
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import posterior_value as pv
from cuebench.sim.loop.bayes_priors import SHAPE_PRIOR, SHAPE_SEEDS


def test_log_ratio_is_the_lognormal_moment():
    # b ~ N(mu, sd): E[exp(2 b c)] / exp(2 mu c) = exp(2 sd^2 c^2), so the mean log ratio over c is 2 sd^2 E[c^2]
    rng = np.random.default_rng(0)
    mu, sd = -3.0, 0.4
    prior = ShapePrior(rng.normal(mu, sd, 400_000))
    joint = np.array([[0.2, 0.6, 0.8], [1.0, 0.55, 0.1]])
    cued = joint[joint > 0.5]
    expected = np.mean(2 * sd ** 2 * cued ** 2)
    assert pv.posterior_ratio(prior, joint) == pytest.approx(expected, rel=0.02)
    assert pv.posterior_ratio(prior, np.full((2, 3), 0.3)) == 0.0     # no cued point


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-6, 2), min_size=1, max_size=30), st.floats(0.51, 1.0))
def test_posterior_factor_is_never_tighter_than_the_point_factor(draws, c):
    # Jensen: E[exp(2 b c)] >= exp(2 E[b] c); equality when every draw is the same
    prior = ShapePrior(np.asarray(draws, float))
    r = pv.posterior_ratio(prior, np.array([[c]]))
    assert r >= -1e-9
    if np.ptp(draws) == 0:
        assert r == pytest.approx(0.0, abs=1e-9)


def test_calibration_sizes_are_prefixes_of_the_expert_sessions():
    assert pv.calibration_derived(len(SHAPE_SEEDS)) is SHAPE_PRIOR
    for n in (1, 2, 3):
        d = pv.calibration_derived(n)
        assert d.inputs()["seeds"] == list(SHAPE_SEEDS[:n]) and d.name == f"shape_prior_n{n}"
        assert d.path.name != SHAPE_PRIOR.path.name and d.companions != SHAPE_PRIOR.companions
    for bad in (0, len(SHAPE_SEEDS) + 1, True, 1.5):
        with pytest.raises(CuebenchError, match="calibration sessions"):
            pv.calibration_derived(bad)


def test_bad_cells_are_errors():
    with pytest.raises(CuebenchError, match="cue fault"):
        pv.run_cell("naive", "swap-smell", [1, 2], 1, {6: ShapePrior(np.zeros(3))})
    with pytest.raises(CuebenchError, match="at least one calibration size"):
        pv.run_cell("naive", "none", [1, 2], 1, {})
    with pytest.raises(CuebenchError, match="size"):
        pv.design("huge")
    with pytest.raises(CuebenchError, match="'none' must be among"):
        pv.run_posterior_value("small", design_override={"faults": ["swap-gaze"]})


def _fit(contrasts, converged=True):
    conds = {}
    for a, b, *_ in contrasts:
        conds[a] = {"population": {"mean": 0.5}}
        conds[b] = {"population": {"mean": 0.4}}
    return {"diagnostics": {"converged": converged}, "conditions": conds,
            "contrasts": [{"a": a, "b": b, "mean": m, "hdi94": list(h)} for a, b, m, h in contrasts]}


def test_the_rule_reads_where_the_hdi_lies():
    ds = xr.Dataset({"log_ratio": (("teacher", "fault", "n_expert", "session"), np.full((2, 2, 2, 2), 0.3))},
                    coords={"teacher": ["naive", "graded"], "fault": ["none", "shift"], "n_expert": [1, 6]})
    summary = {
        "naive": _fit([("none | bayes n=1", "none | bayes-point n=1", 0.1, (0.02, 0.2)),
                       ("none | bayes n=6", "none | bayes-point n=6", -0.1, (-0.2, -0.01)),
                       ("shift | bayes n=1", "shift | bayes-point n=1", 0.0, (-0.1, 0.1)),
                       ("none | bayes n=1", "none | none", 0.3, (0.1, 0.5))]),    # a contrast to none: not a row
        "graded": _fit([("none | bayes n=1", "none | bayes-point n=1", 0.1, (0.02, 0.2)),
                        ("none | bayes n=6", "none | bayes-point n=6", 0.0, (-0.1, 0.1))], converged=False)}
    out = pv.verdicts(summary, ds).set_index(["teacher", "fault", "n_expert"])
    assert len(out) == 5
    assert out.loc[("naive", "shift", 1), "finding"] == "no measurable difference"
    out = out.xs("none", level="fault")
    assert out.loc[("naive", 1), "finding"] == "the posterior pays"
    assert out.loc[("naive", 6), "finding"] == "the posterior costs"
    assert set(out.loc["graded", "finding"]) == {"not converged"}       # an unconverged fit concludes nothing
    assert out.loc[("naive", 1), "log_ratio"] == pytest.approx(0.3)


def test_summary_contrasts_each_size_with_its_point_and_none():
    rng = np.random.default_rng(1)
    conds = ["none", "bayes n=1", "bayes-point n=1"]
    y = rng.integers(0, 2, (1, 2, len(conds), 4, 3))
    y[0, :, 1] = 1                                   # bayes always succeeds
    ds = xr.Dataset({"success": (("teacher", "fault", "condition", "session", "situation"), y),
                     "log_ratio": (("teacher", "fault", "n_expert", "session"), np.zeros((1, 2, 1, 4)))},
                    coords={"teacher": ["naive"], "fault": ["none", "shift"], "condition": conds, "n_expert": [1]})
    fit = pv.summarize_posterior_value(ds, draws=300)["naive"]
    pairs = {(c["a"], c["b"]) for c in fit["contrasts"]}
    assert ("shift | bayes n=1", "shift | bayes-point n=1") in pairs and ("none | bayes-point n=1", "none | none") in pairs
    rates = {k: v["success_rate"] for k, v in fit["conditions"].items()}
    assert rates["shift | bayes n=1"] == 1.0
    assert rates["none | none"] == pytest.approx(y[0, 0, 0].mean())
