"""``cuebench experiment``: sessions from one seed, paired situations, bad input, Dask equals local, end to end."""
import json

import numpy as np
import pytest
import xarray as xr
from cuebench.models.bayesian.bayes_shape import ShapePrior
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop import experiment as exp
from cuebench.sim.loop.bayes_priors import DEFAULT_MODEL
from cuebench.sim.loop.protocol import (
    DEFAULT_BAYES_MODEL,
    DEVELOPMENT_SEEDS,
    EVALUATION_BASE_SEED,
    TUNED_ALPHA,
    condition,
    parse_conditions,
)
from cuebench.sim.teacher.sessions import new_situations, session_demos
from cuebench.sim.workbench.cli import main

TWO = [exp.Condition("none"), exp.Condition("alpha", "alpha", 0.5)]


def test_session_seeds_are_derived_distinct_and_not_development():
    s = exp.session_seeds(EVALUATION_BASE_SEED, 200)
    assert s == exp.session_seeds(EVALUATION_BASE_SEED, 200) and len(set(s)) == 200
    assert s[:3] == [exp.session_seed(EVALUATION_BASE_SEED, i) for i in range(3)]
    assert not set(s) & set(DEVELOPMENT_SEEDS)
    assert exp.session_seeds(EVALUATION_BASE_SEED + 1, 3) != s[:3]
    with pytest.raises(CuebenchError, match="seed"):
        exp.session_seed(-1, 0)
    with pytest.raises(CuebenchError, match="session index"):
        exp.session_seed(0, -2)


def test_forked_workers_give_the_single_process_numbers():
    # Workers are forked from this process (they inherit its modules); the outcomes and the
    # situations are those of one process, to the bit, in the same order.
    def run(jobs):
        ds = exp.run_experiment("naive", 2, TWO, exp.session_seeds(EVALUATION_BASE_SEED, 2), 2, jobs=jobs)
        ds.attrs = {k: v for k, v in ds.attrs.items() if not k.endswith("_s")}   # the timings
        return ds
    one, two = run(1), run(2)
    assert two.identical(one)
    assert one["success"].shape == (2, 2, 2)


def test_condition_names():
    assert DEFAULT_MODEL == DEFAULT_BAYES_MODEL   # `cuebench evaluate --priors bayes` uses the same default
    assert condition("alpha-tuned").alpha == TUNED_ALPHA and condition("alpha", 0.3).alpha == 0.3
    assert condition("bayes").bayes_model == DEFAULT_BAYES_MODEL and condition("bayes-b").bayes_model == "b"
    p, q = condition("bayes-point"), condition("bayes-placebo")
    assert p.point and not p.placebo and q.placebo and p.bayes_model == q.bayes_model == DEFAULT_BAYES_MODEL
    assert [c.name for c in parse_conditions("none, alpha,bayes")] == ["none", "alpha", "bayes"]
    for text, msg in (("none,wat", "unknown condition"), ("none,none", "each name once"), (",", "at least one")):
        with pytest.raises(CuebenchError, match=msg):
            parse_conditions(text)
    with pytest.raises(CuebenchError, match="alpha"):
        condition("alpha", 1.0)


@pytest.fixture(scope="module")
def naive2():
    return session_demos("naive", 2, 7, cues=True)


def test_placebo_rolls_cues_by_half_the_duration(naive2):
    ds = naive2
    r = exp.rolled_cues(ds)
    T = ds.sizes["time"]
    np.testing.assert_array_equal(r["p_speech"].values, np.roll(ds["p_speech"].values, T // 2, axis=1))
    np.testing.assert_array_equal(r["p_gaze"].isel(time=slice(T // 2, None)).values,
                                  ds["p_gaze"].isel(time=slice(0, T - T // 2)).values)
    np.testing.assert_array_equal(r["hand"].values, ds["hand"].values)   # trajectories unchanged
    with pytest.raises(CuebenchError, match="no cue traces"):
        exp.rolled_cues(ds.drop_vars(["p_gaze", "p_speech"]))


def test_point_factor_is_the_relation_at_the_posterior_mean():
    b = np.random.default_rng(0).normal(-1.5, 0.5, 4000)
    prior, c = ShapePrior(b), np.linspace(0, 1, 11)
    np.testing.assert_allclose(prior.point_factor(c), np.exp(2 * b.mean() * c))
    assert np.all(prior.point_factor(c) <= prior.factor(c) + 1e-12)   # Jensen: no uncertainty, less variance


def test_every_condition_sees_the_same_demonstrations_and_situations(monkeypatch, naive2):
    seen, asked = [], []

    def fake_demos(teacher, n_demos, seed, cues=True, **teacher_settings):   # one real session for each seed
        asked.append((teacher, n_demos, seed, cues))
        return naive2

    def fake_episode(model, situation, kwargs):
        seen.append((id(model), kwargs["priors"], situation.cylinder.tolist(), situation.cube.tolist()))
        return {"success": True, "grasp_error": 0.0, "drop_error": None}

    monkeypatch.setattr(exp, "run_episode", fake_episode)
    monkeypatch.setattr(exp, "session_demos", fake_demos)
    seeds = exp.session_seeds(5, 2)
    ds = exp.run_experiment("naive", 2, TWO, seeds, 3)
    assert asked == [("naive", 2, s, True) for s in seeds]     # one demonstration set per session
    assert ds["success"].dims == ("condition", "session", "situation") and ds["success"].shape == (2, 2, 3)
    assert list(ds["session"].values) == seeds and list(ds["condition"].values) == ["none", "alpha"]
    assert np.isnan(ds["drop_error"]).all() and (ds["grasp_error"] == 0).all()
    per_session = [seen[i * 6:(i + 1) * 6] for i in range(2)]
    for s, rows in zip(seeds, per_session):
        want = [(x.cylinder.tolist(), x.cube.tolist()) for x in new_situations(3, s)]
        none, alpha = rows[:3], rows[3:]
        assert [r[2:] for r in none] == [r[2:] for r in alpha] == want
        assert {r[0] for r in none} == {r[0] for r in alpha}    # the same learned model, other priors
        np.testing.assert_allclose(ds["cylinder"].sel(session=s).values, [w[0] for w in want])


def test_design_errors():
    with pytest.raises(CuebenchError, match="sessions"):
        exp.run_experiment("naive", 3, TWO, [1], 2)
    with pytest.raises(CuebenchError, match="situations"):
        exp.run_experiment("naive", 3, TWO, [1, 2], 0)
    with pytest.raises(CuebenchError, match="needs cue traces"):
        exp.run_experiment("naive", 3, TWO, [1, 2], 1, cues=False)
    with pytest.raises(CuebenchError, match="distinct"):
        exp.run_experiment("naive", 3, [TWO[0], TWO[0]], [1, 2], 1)
    with pytest.raises(CuebenchError, match="jobs"):
        exp.run_experiment("naive", 3, TWO, [1, 2], 1, jobs=0)


@pytest.mark.parametrize("args,msg", [
    (["--conditions", "none,nope"], "unknown condition 'nope'"),
    (["--sessions", "1"], "--sessions"),
    (["--situations", "0"], "--situations"),
    (["--alpha", "1.0"], "alpha"),
    (["--alpha", "-0.1"], "alpha"),
    (["--no-cues", "--conditions", "none,bayes"], "needs cue traces"),
    (["--seed", "-3"], "--seed"),
    (["--demos", "1"], "demos"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, msg):
    code = main(["experiment", *args, "--out", str(tmp_path / "o.nc"), "--json", str(tmp_path / "s.json")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and err[0].startswith("cuebench: error:") and msg in err[0], err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_end_to_end_and_dask_equals_local(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    out, summ = tmp_path / "e.nc", tmp_path / "e.json"
    assert main(["experiment", "--conditions", "none,alpha", "--demos", "3", "--sessions", "2", "--situations", "2",
                 "--seed", "11", "--draws", "200", "--out", str(out), "--json", str(summ), "--no-progress"]) == 0
    ds = xr.open_dataset(out)
    assert dict(ds.sizes) == {"condition": 2, "session": 2, "situation": 2, "space": 3, "demo": 3}
    assert list(ds["session"].values) == exp.session_seeds(11, 2)
    assert ds.attrs["teacher"] == "naive" and ds.attrs["demos"] == 3 and ds.attrs["base_seed"] == 11
    reached = np.isfinite(ds["drop_error"].values)
    assert np.all(ds["success"].values[~reached] == 0)     # no success without a release
    s = json.loads(summ.read_text())
    assert set(s) >= {"conditions", "contrasts", "diagnostics"}
    for c in ("none", "alpha"):
        rates = ds["success"].sel(condition=c).values.mean(axis=1)
        assert s["conditions"][c]["session_rates"] == rates.tolist()
        assert s["conditions"][c]["success_rate"] == float(rates.mean())
        lo, hi = s["conditions"][c]["population"]["hdi94"]
        assert 0 <= lo <= s["conditions"][c]["population"]["mean"] <= hi <= 1
    (con,) = s["contrasts"]
    assert (con["a"], con["b"]) == ("alpha", "none") and set(con) >= {"mean", "hdi94", "p_a_better", "exact_p",
                                                                       "sessions_a_better", "sessions_b_better"}
    assert set(s["diagnostics"]) >= {"r_hat_max", "ess_bulk_min", "divergences", "converged"}
    assert [a["converged"] for a in s["diagnostics"]["attempts"]][-1] == s["diagnostics"]["converged"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        remote = exp.run_experiment("naive", 3, TWO, exp.session_seeds(11, 2), 2, scheduler=cluster.scheduler_address)
    for v in ("success", "grasp_error", "drop_error", "cylinder", "cube"):
        xr.testing.assert_equal(ds[v].load(), remote[v])
