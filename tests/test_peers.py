"""Study 10: the verdict rule and tables on hand-made fits, the two sizes of its experiment, and its registration."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import peer_experiments as pe
from cuebench.sim.workbench import peers
from cuebench.sim.workbench.build_data import BUILDERS
from cuebench.sim.workbench.report import study_needs

ROOT = Path(__file__).resolve().parents[1]


def _fit(means, hdis, converged=True):
    """A stand-in fit_success result: population means per method and contrast HDIs per pair."""
    conditions = {m: {"success_rate": mu, "session_rates": [mu],
                      "population": {"mean": mu, "hdi94": [mu - 0.1, mu + 0.1]}} for m, mu in means.items()}
    contrasts = [{"a": a, "b": b, "mean": (lo + hi) / 2, "hdi94": [lo, hi], "p_a_better": 0.5}
                 for (a, b), (lo, hi) in hdis.items()]
    return {"conditions": conditions, "contrasts": contrasts, "diagnostics": {"converged": converged}}


def test_contrasts_are_paper_with_cues_against_every_peer_and_tpgmm_cues_never_the_oracle():
    pairs = peers.contrast_pairs()
    assert pairs == [("bayes", "none"), ("bayes", "tpgmm"), ("bayes", "tpgmm-bayes"), ("bayes", "promp"),
                     ("bayes", "promp-via"), ("bayes", "dmp"), ("tpgmm-bayes", "tpgmm")]
    assert all(peers.UPPER_BOUND not in p for p in pairs)
    assert peers.contrast_pairs(["bayes", "dmp"]) == [("bayes", "dmp")]
    with pytest.raises(CuebenchError, match="must include 'bayes'"):
        peers.contrast_pairs(["none", "tpgmm"])
    # the study's methods are the experiment's conditions
    assert set(peers.METHODS) == set(pe.CONDITIONS)


@pytest.mark.parametrize("hdi,converged,want", [
    ((0.05, 0.40), True, "helps"), ((-0.40, -0.01), True, "hurts"), ((-0.05, 0.30), True, "unclear"),
    ((0.0, 0.30), True, "unclear"), ((0.05, 0.40), False, "unconverged")])
def test_contrast_effect_is_the_hdi_rule(hdi, converged, want):
    assert peers.contrast_effect(hdi, converged) == want


def test_tables_carry_the_fit_and_an_unconverged_fit_gives_no_verdict():
    means = {"none": 0.1, "bayes": 0.6, "tpgmm": 0.2}
    hdis = {("bayes", "none"): (0.2, 0.7), ("bayes", "tpgmm"): (-0.1, 0.8)}
    rates, contrasts = peers.tables(_fit(means, hdis), "naive")
    assert rates.set_index("method")["mean"].to_dict() == means
    assert (rates["teacher"] == "naive").all() and rates.set_index("method").loc["bayes", "low"] == pytest.approx(0.5)
    assert contrasts["effect"].tolist() == ["helps", "unclear"]
    assert contrasts[["low", "high"]].values.tolist() == [[0.2, 0.7], [-0.1, 0.8]]
    _, unc = peers.tables(_fit(means, hdis, converged=False), "naive")
    assert set(unc["effect"]) == {"unconverged"}
    with pytest.raises(CuebenchError, match="no 'contrasts'"):
        peers.tables({"conditions": {}, "diagnostics": {}}, "naive")


def _contrasts(effects_by_teacher, width=0.4):
    """Contrast rows per teacher from {teacher: {(a, b): (low, high)}}; the effect by the rule."""
    rows = []
    for t, pairs in effects_by_teacher.items():
        for (a, b), (lo, hi) in pairs.items():
            rows.append({"teacher": t, "a": a, "b": b, "mean": (lo + hi) / 2, "low": lo, "high": hi,
                         "effect": peers.contrast_effect((lo, hi), True)})
    return pd.DataFrame(rows)


def test_effect_counts_and_verdict_flip_with_the_numbers():
    up, down, mixed = (0.1, 0.5), (-0.5, -0.1), (-0.2, 0.3)
    first = _contrasts({"naive": {("bayes", "tpgmm"): up, ("bayes", "dmp"): up, ("tpgmm-bayes", "tpgmm"): up},
                        "expert": {("bayes", "tpgmm"): mixed, ("bayes", "dmp"): down, ("tpgmm-bayes", "tpgmm"): mixed}})
    counts = peers.effect_counts(first).set_index(["a", "b"])
    assert counts.loc[("bayes", "tpgmm"), ["helps", "hurts", "unclear", "teachers"]].tolist() == [1, 0, 1, 2]
    assert counts.loc[("bayes", "dmp"), ["helps", "hurts", "unclear"]].tolist() == [1, 1, 0]
    s = peers.verdict_sentence(first, "small", 5, 4)
    assert s.startswith("Small size (5 sessions x 4 situations per cell; contrast HDIs median width 0.40")
    assert "of 2: tpgmm 1/0/1; dmp 1/1/0." in s and "Cues on TP-GMM help for 1, hurt for 0." in s
    assert s.endswith("Worse than dmp (expert).")
    other = _contrasts({"naive": {("bayes", "tpgmm"): down, ("bayes", "dmp"): mixed, ("tpgmm-bayes", "tpgmm"): down},
                        "expert": {("bayes", "tpgmm"): down, ("bayes", "dmp"): down, ("tpgmm-bayes", "tpgmm"): down}})
    s2 = peers.verdict_sentence(other, "full", 10, 10, not_run=["3 cm"])
    assert s2.startswith("10 sessions x 10 situations per cell.") and "Small size" not in s2
    assert "tpgmm 0/2/0; dmp 0/1/1." in s2 and "help for 0, hurt for 2." in s2 and "Not run: 3 cm." in s2
    assert "Worse than tpgmm (naive, expert), dmp (expert)." in s2
    with pytest.raises(CuebenchError, match="unknown verdicts"):
        peers.effect_counts(first.assign(effect="maybe"))


def test_verdict_names_unconverged_teachers_and_fits_the_report_at_the_study_size():
    wide = (-0.3, 0.3)
    teachers = list(pe.TEACHERS)
    table = _contrasts({t: dict.fromkeys(peers.contrast_pairs(), wide) for t in teachers})
    table.loc[table["teacher"] == "graded", "effect"] = "unconverged"
    s = peers.verdict_sentence(table, "small", 5, 4, not_run=["different"])
    assert "No verdict (unconverged): graded." in s and len(s) <= peers.SENTENCE_LIMIT
    assert f"of {len(teachers)}: tpgmm 0/0/6; tpgmm-bayes 0/0/6; promp 0/0/6; promp-via 0/0/6; dmp 0/0/6." in s


def test_rate_grids_are_method_by_teacher_in_study_order():
    rows = [{"teacher": t, "method": m, "mean": 0.1 * i + 0.01 * j, "low": 0.0, "high": 1.0}
            for j, t in enumerate(("naive", "expert")) for i, m in enumerate(reversed(peers.METHODS))]
    rates = pd.DataFrame(rows)
    grid = peers.rate_grid(rates)
    assert list(grid.index) == list(peers.METHODS) and list(grid.columns) == ["naive", "expert"]
    assert grid.loc["none", "expert"] == pytest.approx(0.7 + 0.01)
    assert peers.interval_grid(rates).loc["bayes", "naive"] == "0.60 [0.00, 1.00]"
    with pytest.raises(CuebenchError, match="need columns"):
        peers.rate_grid(rates.drop(columns="teacher"))


def test_size_switch_reads_the_environment_and_keys_each_size_apart():
    assert pe.size_name({}) == "small" and pe.size_name({"CUEBENCH_FULL": "0"}) == "small"
    assert pe.size_name({"CUEBENCH_FULL": "1"}) == "full"
    with pytest.raises(CuebenchError, match="CUEBENCH_FULL"):
        pe.size_name({"CUEBENCH_FULL": "yes"})
    full, small = pe.design("full"), pe.design("small")
    assert full["n_sessions"] >= 10 and full["n_situations"] >= 10
    assert small["n_sessions"] * small["n_situations"] < full["n_sessions"] * full["n_situations"]
    assert {k: v for k, v in full.items() if k not in ("n_sessions", "n_situations", "size")} == \
        {k: v for k, v in small.items() if k not in ("n_sessions", "n_situations", "size")}   # the same design
    a, b = pe.peer_derived("small"), pe.peer_derived("full")
    assert a.name == b.name == "experiment_peers" and a.filename != b.filename
    assert a.key()["sha256"] != b.key()["sha256"] and a.key()["inputs"]["design"]["size"] == "small"
    with pytest.raises(CuebenchError, match="size"):
        pe.design("medium")


def test_derived_build_is_registered_and_the_study_needs_it():
    assert pe.PEER_EXPERIMENT in BUILDERS
    assert pe.PEER_EXPERIMENT.filename == f"experiment_peers_{pe.size_name()}.nc"
    assert "experiment_peers" in study_needs(ROOT / "notebooks" / "10_peers.py")


def test_teacher_run_selects_one_teacher_and_the_check_refuses_other_files(tmp_path):
    succ = np.arange(2 * 3 * 2 * 2).reshape(2, 3, 2, 2) % 2
    ds = xr.Dataset({"success": (("teacher", "condition", "session", "situation"), succ.astype(np.int8))},
                    coords={"teacher": ["naive", "expert"], "condition": ["none", "bayes", "dmp"],
                            "session": [11, 12], "situation": [0, 1]},
                    attrs={"teachers_json": json.dumps({})})
    one = pe.teacher_run(ds, "expert")
    assert one["success"].dims == ("condition", "session", "situation")
    np.testing.assert_array_equal(one["success"].values, succ[1])
    with pytest.raises(CuebenchError, match="no teacher 'graded'"):
        pe.teacher_run(ds, "graded")
    good, bad = tmp_path / "good.nc", tmp_path / "bad.nc"
    ds.to_netcdf(good)
    pe._check(good)
    one.to_netcdf(bad)
    with pytest.raises(CuebenchError, match="not a peer experiment"):
        pe._check(bad)
