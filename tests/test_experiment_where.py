"""Study 08's rule and tables: the verdict flips with the numbers, curves are checked, the bootstrap brackets the rate."""
import numpy as np
import pandas as pd
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench import where_cues as wc


@pytest.mark.parametrize("hdi,converged,want", [
    ((0.05, 0.40), True, "helps"),
    ((-0.40, -0.01), True, "hurts"),
    ((-0.05, 0.30), True, "unclear"),
    ((0.0, 0.30), True, "unclear"),        # touching 0 does not exclude it
    ((0.05, 0.40), False, "unconverged"),  # an unconverged fit is never read
])
def test_cue_effect_follows_the_hdi(hdi, converged, want):
    assert wc.cue_effect(hdi, converged) == want


def test_band_lists_the_points_with_that_verdict_and_flips_with_other_numbers():
    points = ["2 mm", "10 mm", "expert"]
    first = [wc.cue_effect(h, True) for h in ((0.1, 0.5), (0.02, 0.3), (-0.1, 0.1))]
    other = [wc.cue_effect(h, True) for h in ((-0.2, 0.1), (-0.3, -0.05), (0.01, 0.2))]
    assert wc.band(points, first) == ["2 mm", "10 mm"] and wc.band(points, first, "hurts") == []
    assert wc.band(points, other) == ["expert"] and wc.band(points, other, "hurts") == ["10 mm"]
    with pytest.raises(CuebenchError, match="verdicts"):
        wc.band(points, first[:2])
    with pytest.raises(CuebenchError, match="which"):
        wc.band(points, first, "maybe")
    with pytest.raises(CuebenchError, match="hdi"):
        wc.cue_effect((0.3, 0.1), True)


def _run(success, sessions=(1, 2)):
    """A stand-in experiment dataset with outcomes (condition, session, situation)."""
    success = np.asarray(success, np.int8)
    return xr.Dataset({"success": (("condition", "session", "situation"), success)},
                      coords={"condition": ["none", "bayes"][:success.shape[0]], "session": list(sessions),
                              "situation": np.arange(success.shape[2])})


def test_curve_outcomes_stack_points_and_refuse_unpaired_runs():
    a, b = _run([[[0, 1]] * 2, [[1, 1]] * 2]), _run([[[0, 0]] * 2, [[1, 0]] * 2])
    y, names = wc.curve_outcomes({"p": a, "q": b}, ("none", "bayes"))
    assert names == ["p|none", "p|bayes", "q|none", "q|bayes"] and y.shape == (4, 2, 2)
    np.testing.assert_array_equal(y[3], b["success"].sel(condition="bayes").values)
    with pytest.raises(CuebenchError, match="other sessions"):
        wc.curve_outcomes({"p": a, "q": _run([[[0, 0]] * 2, [[1, 0]] * 2], sessions=(1, 3))}, ("none",))
    with pytest.raises(CuebenchError, match="no condition 'alpha'"):
        wc.curve_outcomes({"p": a}, ("none", "alpha"))


def _with_situations(ds, seed):
    """Test and demonstrated situations of the stand-in run (what ``novelty`` reads)."""
    rng = np.random.default_rng(seed)
    S, M, N = ds.sizes["session"], ds.sizes["situation"], 3
    return ds.assign(cylinder=(("session", "situation", "space"), rng.normal(0, 0.1, (S, M, 3))),
                     cube=(("session", "situation", "space"), rng.normal(0, 0.1, (S, M, 3))),
                     cube_yaw=(("session", "situation"), rng.normal(0, 0.3, (S, M))),
                     demo_cylinder=(("session", "demo", "space"), rng.normal(0, 0.1, (S, N, 3))),
                     demo_cube=(("session", "demo", "space"), rng.normal(0, 0.1, (S, N, 3))),
                     demo_cube_yaw=(("session", "demo"), rng.normal(0, 0.3, (S, N))))


def test_pooled_novelty_has_one_row_per_episode_with_its_run_novelty_and_outcome():
    from cuebench.sim.loop.experiment import novelty

    a = _with_situations(_run([[[0, 1, 1]] * 2, [[1, 1, 0]] * 2], sessions=(7, 9)), 0)
    b = _with_situations(_run([[[1, 0, 0]] * 2, [[0, 1, 1]] * 2], sessions=(7, 9)), 1)
    df = wc.pooled_novelty({"spread": {"2 mm": a}, "reliability": {"R=1": b}}, ("none", "bayes"))
    assert len(df) == 2 * 2 * 2 * 3
    for run, ds in (("spread:2 mm", a), ("reliability:R=1", b)):
        for m in ("none", "bayes"):
            got = df[(df["run"] == run) & (df["method"] == m)]
            np.testing.assert_array_equal(got["novelty"].values, novelty(ds).values.ravel())
            np.testing.assert_array_equal(got["success"].values, ds["success"].sel(condition=m).values.ravel())
            assert got["session"].tolist() == [7, 7, 7, 9, 9, 9]
    with pytest.raises(CuebenchError, match="no runs"):
        wc.pooled_novelty({}, ("none",))


def test_novelty_table_rates_and_bootstrap_bracket_them():
    rng = np.random.default_rng(0)
    n = 400
    nov = rng.uniform(0, 0.1, n)
    df = pd.DataFrame({"run": rng.integers(0, 3, n), "session": rng.integers(0, 8, n), "method": "none",
                       "novelty": nov, "success": (nov < 0.05).astype(int)})   # success only when near
    t = wc.novelty_table(df, (0.0, 0.05, np.inf), n_boot=200)
    near, far = t.iloc[0], t.iloc[1]
    assert near["rate"] == 1.0 and far["rate"] == 0.0 and near["episodes"] + far["episodes"] == n
    assert near["episodes"] == int(np.sum(nov < 0.05))
    assert (t["low"] <= t["rate"]).all() and (t["rate"] <= t["high"]).all()
    with pytest.raises(CuebenchError, match="columns"):
        wc.novelty_table(df.drop(columns="run"), (0.0, 1.0))
    with pytest.raises(CuebenchError, match="increasing"):
        wc.novelty_table(df, (0.05, 0.0))


def test_fit_curve_recovers_a_known_effect_and_its_absence():
    rng = np.random.default_rng(3)
    shape = (10, 4)   # sessions x situations, as in the study
    helped = _run([rng.random(shape) < 0.15, rng.random(shape) < 0.9], sessions=range(10))
    same = _run([rng.random(shape) < 0.5, rng.random(shape) < 0.5], sessions=range(10))
    fit = wc.fit_curve({"helped": helped, "same": same}, ("none", "bayes"), draws=1000, seed=1)
    assert fit["diagnostics"]["converged"], fit["diagnostics"]
    c = fit["contrasts"].set_index("point")
    assert list(c["method"]) == ["bayes", "bayes"]
    assert c.loc["helped", "effect"] == "helps" and c.loc["same", "effect"] == "unclear"
    r = fit["rates"].set_index(["point", "method"])
    for p, ds in (("helped", helped), ("same", same)):
        for m in ("none", "bayes"):
            assert r.loc[(p, m), "rate"] == float(ds["success"].sel(condition=m).mean())
            assert r.loc[(p, m), "low"] <= r.loc[(p, m), "mean"] <= r.loc[(p, m), "high"]


def _fake_fits(converged_at, calls):
    """A stand-in for ``fit_success`` whose fit converges at attempt ``converged_at`` (None: never)."""
    def fit_success(y, names, pairs, draws, tune, seed, cores):
        calls.append((draws, tune, seed))
        ok = converged_at is not None and len(calls) >= converged_at
        pop = {"mean": 0.5, "hdi94": [0.4, 0.6]}
        return {"conditions": {n: {"success_rate": float(y[i].mean()), "population": pop} for i, n in enumerate(names)},
                "contrasts": [{"a": a, "b": b, "mean": 0.3, "hdi94": [0.1, 0.5], "p_a_better": 0.99, "exact_p": 0.01}
                              for a, b in pairs],
                "diagnostics": {"r_hat_max": 1.005 if ok else 1.02, "ess_bulk_min": 900.0, "divergences": 0,
                                "converged": ok}}
    return fit_success


@pytest.mark.parametrize("converged_at,attempts,effect", [(1, 1, "helps"), (3, 3, "helps"), (None, 3, "unconverged")])
def test_fit_curve_refits_longer_until_the_diagnostics_pass(monkeypatch, converged_at, attempts, effect):
    from cuebench.models.success_analysis import success

    calls = []
    monkeypatch.setattr(success, "fit_success", _fake_fits(converged_at, calls))
    run = _run([[[0, 1]] * 2, [[1, 1]] * 2])
    fit = wc.fit_curve({"p": run}, ("none", "bayes"), draws=300, seed=7)
    assert calls == [(f * 300, f * 300, 7 + i) for i, f in enumerate(wc.ATTEMPTS[:attempts])]
    assert fit["diagnostics"]["attempts"] == attempts
    assert fit["diagnostics"]["converged"] == (converged_at is not None)
    assert list(fit["contrasts"]["effect"]) == [effect]
