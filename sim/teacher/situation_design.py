"""Which situations the simulated teacher demonstrates, in teaching order (Sec. III, Fig. 5).

Per profile (:data:`cuebench.sim.teacher.profiles.PROFILES`):

* ``expert``: situations that cover the reachable table broadly: a space-filling design
  (:func:`coverage`: greedy k-medoids in :func:`cuebench.sim.world.situations.situation_features`,
  the variables that enter a frame, over a random reference cloud of situations), so test
  situations lie near some demonstrated one.
* ``graded``: the objects moved progressively between demonstrations, in moderate steps
  from a central situation (the paper's expert: "displaces progressively the objects after
  each demonstration"; :func:`graded`); for incremental teaching.
* ``naive``: near-copies of one random situation (Fig. 5's too-similar demonstrations):
  each object's x and y jittered with standard deviation ``NAIVE_SPREAD`` = 3 mm, each yaw
  with 3 mm / :data:`~cuebench.sim.world.situations.YAW_LEVER` = 0.03 rad (1.7 degrees).
* ``different``: situations drawn independently over the table.

``spread=S`` replaces any profile's situations by near-copies of one random situation with
standard deviation ``S`` (m) of each object's x and y and ``S / YAW_LEVER`` (rad) of each yaw;
the naive profile is ``spread=0.003``. A situation the teacher chose but cannot show is
replaced by a nearby one (:func:`nearby`).
"""
from __future__ import annotations

import numpy as np
from cuebench.sim.teacher.profiles import NAIVE_SPREAD
from cuebench.sim.world.situations import YAW_LEVER, Situation, sample_situations, situation_features

#: A teacher who cannot demonstrate a situation it chose moves the objects a little and tries again:
#: up to this many times, each time within this spread (m) of the situation it could not show.
REPLAN_TRIES, REPLAN_SPREAD = 5, 0.02


def design_situations(profile: str, spread: float | None, n: int, rng, pool: int = 300) -> list[Situation]:
    """Situations for ``n`` demonstrations of a teacher of ``profile`` (module docstring).

    Parameters
    ----------
    profile : str
        One of :data:`cuebench.sim.teacher.profiles.PROFILES` (checked by the caller).
    spread : float or None
        Near-copies of one situation with this standard deviation (m); ``None``: the profile's design.
    n : int
        >= 1 (checked by the caller).
    rng : numpy.random.Generator
        The teacher's motion stream.
    pool : int
        Candidates the expert and graded designs choose from.

    Returns
    -------
    list of Situation, in teaching order.
    """
    spread = NAIVE_SPREAD if spread is None and profile == "naive" else spread
    if spread is not None:
        base = sample_situations(1, rng)[0]
        return sample_situations(n, rng, center=base, spread=spread, yaw_spread=spread / YAW_LEVER)
    if profile == "expert":
        return coverage(n, pool, rng)
    if profile == "different":
        return sample_situations(n, rng)
    return graded(n, pool, rng)


def graded(n: int, pool: int, rng) -> list[Situation]:
    """From a central situation, each next one the pool candidate farthest from all shown so far
    among those within a moderate step of the previous one.

    Parameters
    ----------
    n, pool : int
    rng : numpy.random.Generator

    Returns
    -------
    list of Situation
    """
    cand = sample_situations(max(pool, n), rng)
    F = np.array([np.r_[s.cylinder[:2], s.cube[:2]] for s in cand])
    first = int(np.argmin(np.linalg.norm(F - F.mean(0), axis=1)))
    order, used = [first], np.zeros(len(cand), bool)
    used[first] = True
    while len(order) < n:
        dmin = np.min(np.linalg.norm(F[:, None] - F[order][None], axis=2), axis=1)
        near = np.linalg.norm(F - F[order[-1]], axis=1)
        step = 0.06  # moderate move of the objects (summed over both, m); widened only if nothing is that near
        while not np.any(ok := ~used & (near <= step)):
            step *= 1.5
        i = int(np.flatnonzero(ok)[np.argmax(dmin[ok])])
        order.append(i)
        used[i] = True
    return [cand[i] for i in order]


def coverage(n: int, pool: int, rng, reference: int = 400) -> list[Situation]:
    """``n`` pool situations minimizing the mean distance from a reference cloud to the nearest pick.

    Greedy k-medoids (facility location) in :func:`situation_features`, then swap passes until
    no single exchange improves it: a space-filling design over the reachable situations, so a
    new situation drawn like the test ones lies close to some demonstrated one.

    Parameters
    ----------
    n, pool : int
    rng : numpy.random.Generator
    reference : int
        Size of the reference cloud.

    Returns
    -------
    list of Situation
    """
    cand = sample_situations(max(pool, n), rng)
    ref = situation_features(sample_situations(reference, rng))
    D = np.linalg.norm(ref[:, None] - situation_features(cand)[None], axis=2)  # (reference, pool)
    chosen: list[int] = []
    for _ in range(n):
        best = D[:, chosen].min(axis=1, keepdims=True) if chosen else np.full((len(ref), 1), np.inf)
        cost = np.minimum(D, best).mean(axis=0)
        cost[chosen] = np.inf
        chosen.append(int(np.argmin(cost)))
    current = D[:, chosen].min(axis=1).mean()
    for _ in range(10):  # swap passes; usually converges in two or three
        improved = False
        for j in range(n):
            others = [c for i, c in enumerate(chosen) if i != j]
            rest = D[:, others].min(axis=1, keepdims=True) if others else np.full((len(ref), 1), np.inf)
            cost = np.minimum(D, rest).mean(axis=0)
            cost[others] = np.inf
            i = int(np.argmin(cost))
            if cost[i] < current - 1e-12:
                chosen[j], current, improved = i, float(cost[i]), True
        if not improved:
            break
    return [cand[i] for i in chosen]


def nearby(situation: Situation, rng) -> Situation:
    """The objects of ``situation`` moved a little (:data:`REPLAN_SPREAD`), as a teacher who cannot show it does.

    Parameters
    ----------
    situation : Situation
    rng : numpy.random.Generator

    Returns
    -------
    Situation
    """
    return sample_situations(1, rng, center=situation, spread=REPLAN_SPREAD)[0]
