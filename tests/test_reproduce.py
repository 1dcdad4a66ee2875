"""The teaching loop on small cases: learn, reproduce in new situations, evaluate."""
import json

import numpy as np
import pytest
from cuebench.models.common.data import select_demos
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop.evaluate import evaluate, run_situations, wilson
from cuebench.sim.loop.reproduce import learn, plan, reproduce, with_elevation
from cuebench.sim.robot.servo import rate_limit
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos
from cuebench.sim.world.situations import Situation, grasp_height
from cuebench.sim.world.stacking import StackingWorld
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.fixture(scope="module")
def expert():
    ds = session_demos("expert", 6, seed=0, cues=False)
    return ds, learn(ds, random_state=0)


def test_expert_reproduces_in_new_situations(expert):
    ds, model = expert
    sits = new_situations(3, seed=11)
    with StackingWorld() as world:
        results = [reproduce(model, s, world, keep_plan=True) for s in sits]
    assert sum(r.success for r in results) >= 2
    for r, s in zip(results, sits):
        p = r.plan
        i = int(np.argmax(p.gripper > 0.5))
        # the fused path reaches the cylinder when the gripper closes (the cylinder frame dominates)
        assert np.linalg.norm(p.generalization.mean[i] - np.r_[s.cylinder[:2], grasp_height()]) < 0.03
        if r.success:
            assert r.grasp_error < 0.02 and r.drop_error < 0.02


def test_elevation_channel_matches_demonstrations(expert):
    ds, model = expert
    e = with_elevation(ds)["elevation"].values
    g = model.generalize(new_situations(1, seed=3)[0].objects())
    # GMR of the elevation channel stays within the demonstrated range
    assert e.min() - 0.05 <= g.channels["elevation"].min() and g.channels["elevation"].max() <= e.max() + 0.05


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.01, 3.0))
def test_rate_limit_bounds_speed_and_keeps_slow_paths(seed, scale):
    rng = np.random.default_rng(seed)
    q = np.cumsum(rng.normal(0, scale, (50, 4)), axis=0)
    out, frac = rate_limit(q, dt=0.04, vmax=6.0)
    assert np.all(np.abs(np.diff(out, axis=0)) <= 6.0 * 0.04 + 1e-12)
    if frac == 0:
        np.testing.assert_allclose(out, q)
    slow = q * 1e-3
    np.testing.assert_allclose(rate_limit(slow, 0.04, 6.0)[0], slow)


def _rate_limit_arrays(q, dt, vmax):
    """The recursion written with arrays (the previous implementation)."""
    out, lim, sat = q.copy(), vmax * dt, 0
    for t in range(1, len(q)):
        step = q[t] - out[t - 1]
        if np.abs(step).max() > lim:
            sat += 1
            step = np.clip(step, -lim, lim)
        out[t] = out[t - 1] + step
    return out, sat / max(1, len(q) - 1)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(1e-4, 3.0), n=st.integers(1, 120))
def test_rate_limit_equals_the_array_recursion_to_the_bit(seed, scale, n):
    q = np.cumsum(np.random.default_rng(seed).normal(0, scale, (n, 4)), axis=0)
    out, frac = rate_limit(q, dt=0.05)
    ref, ref_frac = _rate_limit_arrays(q, 0.05, rate_limit.__defaults__[0])
    assert out.shape == q.shape and out.dtype == np.float64
    assert np.array_equal(out, ref) and frac == ref_frac


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (10, 10), (57, 100)])
def test_wilson_matches_the_closed_form(k, n):
    """Wilson's score interval written out: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    z, p = 1.959963984540054, k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    np.testing.assert_allclose(wilson(k, n), (max(0.0, c - h), min(1.0, c + h)), atol=1e-9)


def test_evaluate_is_deterministic_and_parallel_equal(tmp_path):
    ds = session_demos("expert", 3, seed=5, cues=False)
    a = evaluate("expert", 3, "none", 2, seed=5, demos=ds, jobs=1)
    b = evaluate("expert", 3, "none", 2, seed=5, demos=ds, jobs=2)
    strip = lambda r: [{k: v for k, v in o.items() if k not in ("wall_time", "max_ik_error")} for o in r["outcomes"]]
    assert strip(a) == strip(b)
    # |FK(q) - target| differs in the last bits between processes (1e-16 m: BLAS kernels on other alignments)
    np.testing.assert_allclose([o["max_ik_error"] for o in a["outcomes"]], [o["max_ik_error"] for o in b["outcomes"]],
                               rtol=1e-9, atol=1e-12)
    assert a["success_rate"] == b["success_rate"] and len(a["outcomes"]) == 2
    assert a["ci95"][0] <= a["success_rate"] <= a["ci95"][1]
    json.dumps(a)  # JSON-ready


def test_dask_cluster_gives_local_results():
    distributed = pytest.importorskip("distributed")
    ds = session_demos("expert", 3, seed=6, cues=False)
    model = learn(ds)
    sits = new_situations(2, seed=6)
    local = run_situations(model, sits, dict(priors="none"), jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True) as cluster:
        remote = run_situations(model, sits, dict(priors="none"), scheduler=cluster.scheduler_address)
    strip = lambda rows: [{k: v for k, v in o.items() if k != "wall_time"} for o in rows]
    assert strip(local) == strip(remote)


def test_bad_inputs(expert):
    ds, model = expert
    with pytest.raises(CuebenchError, match="at least 2"):
        learn(select_demos(ds, [0]))
    with pytest.raises(CuebenchError, match="no cue traces"):
        plan(model, new_situations(1, seed=1)[0], priors="alpha")
    far = Situation.on_table([0.5, -0.3], [0.5, 0.3])
    with pytest.raises(CuebenchError, match="reachable"):
        plan(model, far)
    with pytest.raises(CuebenchError, match="ik"):
        plan(model, new_situations(1, seed=1)[0], ik_method="magic")
    with pytest.raises(CuebenchError, match="at least 2 demonstrations"):
        session_demos("expert", 1, seed=0)
    with pytest.raises(CuebenchError, match="seed"):
        seeds(-1)
    with pytest.raises(CuebenchError, match="priors"):
        evaluate(priors="strong", demos=ds)


def test_evaluate_memoizes_within_a_run(tmp_path, monkeypatch):
    """With $CUEBENCH_RUN_CACHE set, equal sessions are computed once; results equal a fresh computation."""
    from cuebench.sim.loop.evaluate import CACHE_ENV

    fresh = evaluate("expert", 2, "none", 2, seed=6)
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    first = evaluate("expert", 2, "none", 2, seed=6, jobs=2)
    again = evaluate("expert", 2, "none", 2, seed=6, alpha=0.3)   # alpha does not matter without priors
    assert "cached" not in first and again["cached"] is True
    assert len(list((tmp_path / "cache").glob("evaluate-*.json"))) == 1
    for r in (first, again):
        assert [o["success"] for o in r["outcomes"]] == [o["success"] for o in fresh["outcomes"]]
        assert r["success_rate"] == fresh["success_rate"] and r["components"] == fresh["components"]
    other = evaluate("expert", 2, "none", 2, seed=7)                 # another seed: its own entry
    assert "cached" not in other and len(list((tmp_path / "cache").glob("evaluate-*.json"))) == 2
    # bad input fails with its own message before it can form a cache key
    for kwargs, msg in ((dict(seed="a"), "seed"), (dict(seed=-1), "seed"), (dict(n_situations=0), "situations"),
                        (dict(n_situations=2.5), "situations"), (dict(n_demos="six"), "demos"),
                        (dict(priors="alpha", alpha=1.5), "alpha"), (dict(priors="strong"), "priors")):
        with pytest.raises(CuebenchError, match=msg):
            evaluate(**{"teacher": "expert", "n_demos": 2, "n_situations": 2, "seed": 6, **kwargs})
    assert len(list((tmp_path / "cache").glob("evaluate-*.json"))) == 2
