"""Incremental teaching curve and kinesthetic scaffolding, on small cases."""
import numpy as np
import pytest
from cuebench.models.common.data import build_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop.reproduce import learn, plan
from cuebench.sim.loop.teaching import learning_curve, scaffolding, update
from cuebench.sim.teacher.demonstrator import Teacher
from cuebench.sim.teacher.sessions import new_situations, session_demos


def test_learning_curve_rows():
    rows = learning_curve("expert", n_max=2, n_situations=2, seed=3)
    assert [r["demos"] for r in rows] == [1, 2]
    for r in rows:
        assert 0 <= r["success_rate"] <= 1 and r["ci95"][0] <= r["success_rate"] <= r["ci95"][1]
        assert r["situations"] == 2


def test_kinesthetic_correction_updates_model_with_partial_demo():
    ds = session_demos("naive", 2, seed=4, cues=False)
    model = learn(ds)
    sit = new_situations(1, seed=4)[0]
    p = plan(model, sit)
    rec = Teacher("naive", seed=9).kinesthetic(sit, p.q, p.dt, joints=(0, 3))
    # uncorrected joints are the robot's own command (read back through the encoders: 1/209 deg)
    np.testing.assert_allclose(rec.joints[:, [1, 2]], p.q[:, [1, 2]], atol=np.radians(1 / 209))
    one = build_demo_set([rec], n_steps=model.times_.size, duration=float(model.times_[-1]))
    before = model.n_demos_
    update(model, one)
    assert model.n_demos_ == before + 1
    g = model.generalize(sit.objects())
    assert np.all(np.isfinite(g.mean)) and np.all(np.linalg.eigvalsh(g.cov) > 0)


def test_scaffolding_schedule_and_errors():
    rows = scaffolding("naive", 2, seed=1, schedule=((0, 1, 2, 3), ()), n_train=1, n_test=2)
    assert [r["attempt"] for r in rows] == [0, 1, 2]
    assert rows[1]["joints_corrected"] == [0, 1, 2, 3] and rows[2]["joints_corrected"] == []
    assert rows[2]["corrections"] == 0  # no scaffold: the robot acts alone
    for r in rows[1:]:
        assert 0 <= r["learned"] <= r["corrections"] <= 1 and r["train_successes"] + r["corrections"] <= 1
    # a correction with all four joints held is the teacher's own motion: no hand error
    if rows[1]["corrections"]:
        assert rows[1]["correction_hand_error_mm"] < 0.5
    with pytest.raises(CuebenchError, match="learn_from"):
        scaffolding("naive", 2, seed=1, learn_from="some")
    with pytest.raises(CuebenchError, match="guide"):
        scaffolding("naive", 2, seed=1, guide="elbow")
    with pytest.raises(CuebenchError, match="n_max"):
        learning_curve(n_max=0)
