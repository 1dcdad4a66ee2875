"""Benchmarks of the teaching loop: one reproduction episode, a 100-situation evaluation."""
from __future__ import annotations

import time

import numpy as np


def run() -> list[dict]:
    from cuebench.sim.loop.evaluate import evaluate
    from cuebench.sim.loop.reproduce import learn, reproduce
    from cuebench.sim.teacher.sessions import new_situations, session_demos

    ds = session_demos("expert", 6, 0, cues=False)
    t0 = time.perf_counter()
    model = learn(ds)
    t_learn = time.perf_counter() - t0
    sits = new_situations(5, 1)
    times, ok = [], 0
    for s in sits:
        t0 = time.perf_counter()
        r = reproduce(model, s)
        times.append(time.perf_counter() - t0)
        ok += r.success
    t0 = time.perf_counter()
    res = evaluate("expert", 6, "none", 100, 0, demos=ds, jobs=2)
    t_eval = time.perf_counter() - t0
    return [
        dict(name="learn: 2 frames + channels, GMM K by BIC (2..10), 6 demos x 200 steps", ours_s=t_learn, peer=None,
             peer_s=None, ratio=None, goal="-", note="scikit-learn EM, one thread"),
        dict(name="one reproduction: fuse frames, geometric IK, PyBullet episode", ours_s=float(np.min(times)),
             peer=None, peer_s=None, ratio=None, goal="< 1 s wall",
             note=f"median {np.median(times):.2f} s over 5 new situations, {ok}/5 stacked"),
        dict(name="cuebench evaluate: 100 new situations, 2 jobs (demos given)", ours_s=t_eval, peer=None,
             peer_s=None, ratio=None, goal="< 120 s on 2 cores",
             note=f"success {res['success_rate']:.2f} (95% CI {res['ci95'][0]:.2f}-{res['ci95'][1]:.2f})"),
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
