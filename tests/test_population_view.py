"""The report's population experiments as derived data, and the conclusion rule of their summaries."""
import json

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.derived import ensure, stale_reason
from cuebench.sim.loop import population_experiments as pe
from cuebench.sim.loop.experiment import session_seeds
from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS, EVALUATION_BASE_SEED
from cuebench.sim.workbench import population_view as pv


def _summary(mean, lo, hi, a_better=10, b_better=2, p=0.04, converged=True):
    return {"conditions": {"bayes": {"success_rate": 0.6, "session_rates": [0.5, 0.7],
                                     "population": {"mean": 0.6, "hdi94": [0.4, 0.8]}},
                           "none": {"success_rate": 0.2, "session_rates": [0.1, 0.3],
                                    "population": {"mean": 0.2, "hdi94": [0.1, 0.4]}}},
            "contrasts": [{"a": "bayes", "b": "none", "mean": mean, "hdi94": [lo, hi], "p_a_better": 0.9,
                           "sessions_a_better": a_better, "sessions_b_better": b_better, "exact_p": p}],
            "diagnostics": {"converged": converged}}


@pytest.mark.parametrize("numbers, expected", [
    ((0.3, 0.1, 0.5), "better"),
    ((-0.3, -0.5, -0.1), "worse"),
    ((0.05, -0.05, 0.15), "not distinguished"),
])
def test_the_finding_follows_the_interval(numbers, expected):
    s = _summary(*numbers, a_better=10 if numbers[0] > 0 else 2, b_better=2 if numbers[0] > 0 else 10)
    assert pv.finding(pv.contrast(s, "bayes", "none"), True) == expected
    assert pv.contrast_table(s)["finding"].iloc[0] == expected


def test_no_conclusion_without_convergence_and_disagreement_is_shown():
    s = _summary(0.3, 0.1, 0.5, converged=False)
    assert "not converged" in pv.sentence(s, "bayes", "none")
    # a significant sign test pointing against the posterior: neither is stated alone
    s = _summary(0.3, 0.1, 0.5, a_better=1, b_better=12, p=0.003)
    assert pv.finding(pv.contrast(s, "bayes", "none"), True) == "disagree"


def test_sentence_states_the_numbers_it_was_given():
    text = pv.sentence(_summary(0.31, 0.12, 0.47), "bayes", "none", "the Bayesian priors", "no priors")
    assert text.startswith("the Bayesian priors succeeds more often than no priors")
    assert "+0.31 [+0.12, +0.47]" in text and "10 vs 2 sessions" in text
    text = pv.sentence(_summary(0.02, -0.10, 0.12), "bayes", "none")
    assert "is not told apart from" in text


def test_tables_and_bad_summaries():
    s = _summary(0.3, 0.1, 0.5)
    t = pv.population_table(s)
    assert t.loc["bayes", "session min"] == 0.5 and t.loc["none", "94% HDI high"] == 0.4
    with pytest.raises(CuebenchError, match="contrast none-bayes is not in the summary"):
        pv.contrast(s, "none", "bayes")
    with pytest.raises(CuebenchError, match="expected the experiment summary"):
        pv.population_table({"conditions": {}})


def test_paired_lines_figure_draws_one_line_per_session():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    pv.plot_paired_sessions(ax, _summary(0.3, 0.1, 0.5), ["none", "bayes"])
    session_lines = [ln for ln in ax.get_lines() if ln.get_color() == "0.55" and len(ln.get_xdata()) == 2]
    assert len(session_lines) == 2
    assert np.allclose(session_lines[0].get_ydata(), [0.1, 0.5])
    with pytest.raises(CuebenchError, match="not in the summary"):
        pv.plot_paired_sessions(ax, _summary(0.3, 0.1, 0.5), ["none", "alpha"])
    plt.close(fig)


def test_designs_are_on_evaluation_sessions_at_the_stated_size():
    for name, d in pe.DESIGNS.items():
        assert d["base_seed"] == EVALUATION_BASE_SEED and d["base_seed"] not in DEVELOPMENT_SEEDS
        assert d["n_sessions"] >= 20, name
    assert pe.DESIGNS["naive"]["n_situations"] >= 20
    assert set(pe.DESIGNS["naive"]["conditions"].split(",")) >= {
        "none", "alpha", "alpha-tuned", "bayes", "bayes-point", "bayes-placebo"}
    assert pe.DESIGNS["expert"]["n_demos"] == 6 and {"none", "alpha"} <= set(pe.DESIGNS["expert"]["conditions"].split(","))
    with pytest.raises(CuebenchError, match="unknown experiment design"):
        pe.run_design("novice")


def test_the_second_arm_is_a_stated_size_comparison_on_the_expert_sessions():
    # Not a population design (too few sessions for one): its own name, file and loader, and the
    # expert design's first sessions, demonstrations and conditions, reproduced by another arm.
    c, expert = pe.ARM_COMPARISON, pe.DESIGNS["expert"]
    assert c not in pe.DESIGNS.values() and pe.PANDA_COMPARISON not in pe.EXPERIMENTS.values()
    assert c["robot"] != expert.get("robot", "hoap3")
    assert {k: c[k] for k in ("teacher", "n_demos", "alpha", "base_seed")} == {
        k: expert[k] for k in ("teacher", "n_demos", "alpha", "base_seed")}
    assert set(c["conditions"].split(",")) <= set(expert["conditions"].split(","))
    assert 2 <= c["n_sessions"] <= expert["n_sessions"]
    assert session_seeds(c["base_seed"], c["n_sessions"]) == session_seeds(expert["base_seed"], expert["n_sessions"])[
        :c["n_sessions"]]
    d = pe.PANDA_COMPARISON
    assert "population" not in d.name and not d.companions    # no population (hierarchical) summary
    assert f"{c['n_sessions']} sessions x {c['n_situations']} situations" in d.description
    with pytest.raises(CuebenchError, match="unknown experiment design"):
        pe.load("panda")


def _rates_only(ds, draws, seed):
    """Stands in for the success model (tested in test_success.py): the per-session rates it reports."""
    return {"conditions": {str(c): {"session_rates": ds["success"].sel(condition=c).mean("situation").values.tolist()}
                           for c in ds["condition"].values}, "draws": draws}


def test_a_built_experiment_is_the_experiment_and_is_keyed(tmp_path, monkeypatch):
    import shutil

    from cuebench.sim.paths import processed_dir
    for name in ("speech_detector.npz", "speech_detector.npz.key.json"):   # the detector the cues need, as built
        (tmp_path / "processed").mkdir(exist_ok=True)
        shutil.copy(processed_dir(name), tmp_path / "processed" / name)
    monkeypatch.setenv("CUEBENCH_DATA", str(tmp_path))
    monkeypatch.setattr(pe, "summarize", _rates_only)
    tiny = {"teacher": "expert", "n_demos": 2, "n_sessions": 2, "n_situations": 1, "conditions": "none,alpha",
            "alpha": 0.5, "base_seed": 7}
    monkeypatch.setitem(pe.DESIGNS, "expert", tiny)
    monkeypatch.setattr(pe, "DRAWS", 100)
    monkeypatch.setenv(pe.JOBS_ENV, "1")
    assert stale_reason(pe.EXPERT_EXPERIMENT) == "missing"
    ds, summary = pe.load("expert")
    direct = pe.run_design("expert")
    np.testing.assert_array_equal(ds["success"].values, direct["success"].values)
    assert list(ds["condition"].values) == ["none", "alpha"] and ds.sizes["session"] == 2
    assert summary["conditions"]["alpha"]["session_rates"] == direct["success"].sel(condition="alpha").mean(
        "situation").values.tolist()
    assert stale_reason(pe.EXPERT_EXPERIMENT) is None
    monkeypatch.setitem(pe.DESIGNS, "expert", {**tiny, "n_situations": 2})
    assert stale_reason(pe.EXPERT_EXPERIMENT) is not None   # another design is another file
    monkeypatch.setenv(pe.JOBS_ENV, "none")
    with pytest.raises(CuebenchError, match="CUEBENCH_EXPERIMENT_JOBS"):
        ensure(pe.EXPERT_EXPERIMENT)
    with xr.open_dataset(pe.EXPERT_EXPERIMENT.path) as kept:   # the failed rebuild left the old file whole
        assert kept.sizes["situation"] == 1
    json.loads(pe.summary_path(pe.EXPERT_EXPERIMENT.path).read_text())


def test_an_unconverged_summary_is_refitted_once_with_more_draws(monkeypatch):
    from cuebench.sim.loop import experiment

    calls = []

    def fake_fit(y, names, pairs=None, draws=1000, tune=1000, seed=0, target_accept=0.9, cores=None):
        calls.append((draws, tune, target_accept))
        ok = len(calls) > 1 and draws >= 200
        return {"conditions": {}, "contrasts": [], "diagnostics": {"converged": ok, "r_hat_max": 1.0 if ok else 1.02}}

    ds = xr.Dataset({"success": (("condition", "session", "situation"), np.ones((2, 2, 1), np.int8))},
                    coords={"condition": ["none", "alpha"], "session": [1, 2], "situation": [0]})
    monkeypatch.setattr(experiment, "fit_success", fake_fit)
    out = experiment.summarize(ds, draws=100)
    assert calls == [(100, 100, 0.9), (200, 200, 0.95)]
    assert out["diagnostics"]["converged"] and [a["converged"] for a in out["diagnostics"]["attempts"]] == [False, True]
    calls.clear()
    monkeypatch.setattr(experiment, "fit_success", lambda *a, **k: {**fake_fit(*a, **k), "diagnostics": {
        "converged": False, "r_hat_max": 1.02}})
    out = experiment.summarize(ds, draws=100)
    assert len(calls) == 2 and out["diagnostics"]["converged"] is False   # a second failure is reported, not hidden
