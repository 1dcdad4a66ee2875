"""The trust condition's wiring and the fault study's helpers (no teacher session is run here)."""
import numpy as np
import pytest
import xarray as xr

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import bayes_priors
from cuebench.sim.loop.experiment import Condition
from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS, EVALUATION_BASE_SEED, condition, parse_conditions
from cuebench.sim.loop.trust_study import FAULTS, combine_cells, faulty_session


def test_bayes_trust_is_a_condition_of_model_t():
    c = condition("bayes-trust")
    assert (c.priors, c.bayes_model, c.point, c.placebo, c.method) == ("bayes", "trust", False, False, "paper")
    assert [x.name for x in parse_conditions("none,bayes,bayes-trust")] == ["none", "bayes", "bayes-trust"]
    with pytest.raises(CuebenchError, match="bayes model must be one of"):
        Condition("x", "bayes", bayes_model="trusty")
    with pytest.raises(CuebenchError, match="takes cue priors only from"):
        Condition("x", "bayes", bayes_model="trust", method="tpgmm")


def test_trust_population_is_neither_development_nor_evaluation():
    seeds = set(bayes_priors.TRUST_SEEDS)
    assert len(seeds) == len(bayes_priors.TRUST_POPULATION) >= 4
    assert not seeds & set(DEVELOPMENT_SEEDS) and EVALUATION_BASE_SEED not in seeds
    faults = [f for _, f in bayes_priors.TRUST_POPULATION]
    assert set(faults) <= set(FAULTS) and 0 < faults.count("none") < len(faults)   # reliable and faulty teachers


def test_unknown_fault_is_an_error():
    with pytest.raises(CuebenchError, match="cue fault: expected one of"):
        faulty_session("naive", 3, 1, "swap-smell")


def _cell(conditions, fault="none", sessions=(1, 2), shift=0.0):
    C, S, M = len(conditions), len(sessions), 3
    rng = np.random.default_rng(0)
    ds = xr.Dataset({"success": (("condition", "session", "situation"), rng.integers(0, 2, (C, S, M))),
                     "grasp_error": (("condition", "session", "situation"), rng.random((C, S, M))),
                     "drop_error": (("condition", "session", "situation"), rng.random((C, S, M))),
                     "cylinder": (("session", "situation", "space"), np.ones((S, M, 3)) + shift),
                     "cube": (("session", "situation", "space"), np.zeros((S, M, 3)))},
                    coords={"condition": list(conditions), "session": list(sessions)},
                    attrs={"teacher": "naive", "cue_fault": fault, "demos": 5})
    if "bayes-trust" in conditions:
        ds["trust_w_mean"] = ("session", np.array([0.1, 0.9]))
    return ds


def test_combine_cells_pairs_runs_and_refuses_unpaired_ones():
    a, b = _cell(["none", "bayes"]), _cell(["bayes-trust"])
    out = combine_cells([a, b])
    assert list(out["condition"].values) == ["none", "bayes", "bayes-trust"]
    np.testing.assert_array_equal(out["success"].sel(condition="bayes-trust"), b["success"].sel(condition="bayes-trust"))
    np.testing.assert_array_equal(out["trust_w_mean"], [0.1, 0.9])
    with pytest.raises(CuebenchError, match="cue_fault"):
        combine_cells([a, _cell(["bayes-trust"], fault="shift")])
    with pytest.raises(CuebenchError, match="not paired"):
        combine_cells([a, _cell(["bayes-trust"], shift=0.1)])
    with pytest.raises(CuebenchError, match="two runs"):
        combine_cells([a, _cell(["bayes"])])
    with pytest.raises(CuebenchError, match="no runs"):
        combine_cells([])
