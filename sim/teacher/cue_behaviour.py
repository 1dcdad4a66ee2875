"""The simulated teacher's social cues: where it looks and when it speaks, and how reliably (Sec. III, Fig. 7).

Gaze (:func:`gaze_points`): the teacher looks at the cylinder before grasping, at the cube before
releasing, then wanders over the table, sometimes back to the cylinder's initial place. Gaze
targets are the objects' footprints on the table plane (Table II intersects the gaze cone with
that plane). ``swap=True`` (the ``"swap-gaze"`` cue fault, :mod:`cuebench.sim.teacher.faults`)
looks at the wrong object each time; the motion is unchanged.

Speech (:func:`narration`): the times at which the teacher says "this" (grasp) and "there"
(release), the events ``this`` and ``there``.

Cue reliability (:class:`cuebench.sim.teacher.population.CueReliability`): wrong glances,
gaze timing and duration jitter (:func:`unreliable_glances`), speech timing jitter and words
said at unrelated times (:func:`unreliable_speech`), all drawn from the cue stream, so the
situations and the motion do not depend on the cue reliability.
"""
from __future__ import annotations

import numpy as np
from cuebench.sim.robot.kinematics import shoulder_position
from cuebench.sim.teacher.motion import minjerk
from cuebench.sim.world.situations import REGION_AZIMUTH, REGION_RADIUS, TABLE_Z, Situation


def narration(events: dict, t, rng, cue_rng, reliability) -> dict:
    """``events`` with the times the teacher says "this" and "there" added (in place; returned).

    Said about 0.15 s before the grasp and the release (motion stream), then made unreliable as
    ``reliability`` says (:func:`unreliable_speech`, cue stream).

    Parameters
    ----------
    events : dict
        ``grasp`` and ``release`` (s).
    t : ndarray of shape (n,)
    rng, cue_rng : numpy.random.Generator
        The motion stream and the cue stream.
    reliability : CueReliability

    Returns
    -------
    dict
    """
    events["this"] = float(np.clip(events["grasp"] + rng.normal(-0.15, 0.12), t[0], t[-1]))
    events["there"] = float(np.clip(events["release"] + rng.normal(-0.15, 0.12), t[0], t[-1]))
    unreliable_speech(events, t, cue_rng, reliability)
    return events


def unreliable_speech(ev, t, rng, rel) -> None:
    """Cue reliability of speech (in place): timing jitter, and words said at unrelated times.

    Parameters
    ----------
    ev : dict
        ``this`` and ``there`` (s), changed in place.
    t : ndarray of shape (n,)
    rng : numpy.random.Generator
        The cue stream.
    rel : CueReliability
    """
    if rel.stress_timing > 0:
        for k in ("this", "there"):
            ev[k] = float(np.clip(ev[k] + rng.normal(0, rel.stress_timing), t[0], t[-1]))
    if rel.stress < 1:
        for k in ("this", "there"):
            if rng.random() >= rel.stress:
                ev[k] = float(rng.uniform(t[0], t[-1]))
    if ev["this"] > ev["there"]:
        ev["this"], ev["there"] = ev["there"], ev["this"]
    if ev["there"] - ev["this"] < 1e-3:  # the narration needs "this" strictly before "there"
        ev["this"] = max(float(t[0]), ev["there"] - 1e-3)
        ev["there"] = ev["this"] + 1e-3


def gaze_points(t, ev, s: Situation, rng, cue_rng, swap, rel):
    """Gaze points (n, 3) on the table plane: fixations joined by 0.2 s minimum-jerk shifts (Fig. 7).

    Parameters
    ----------
    t : ndarray of shape (n,)
    ev : dict
        ``grasp`` and ``release`` (s).
    s : Situation
    rng, cue_rng : numpy.random.Generator
        The motion stream (fixation times and places) and the cue stream (reliability).
    swap : bool
        Look at the cube before the grasp and at the cylinder before the release.
    rel : CueReliability

    Returns
    -------
    ndarray of shape (n, 3)
    """
    foot = lambda p: np.r_[p[:2], TABLE_Z]  # noqa: E731
    cyl, cube = foot(s.cylinder), foot(s.cube)
    first, second = (cube, cyl) if swap else (cyl, cube)

    def wander(g=rng):
        rr = g.uniform(*REGION_RADIUS)
        a = g.uniform(*REGION_AZIMUTH)
        return np.r_[shoulder_position()[:2] + rr * np.array([np.cos(a), np.sin(a)]), TABLE_Z]

    crng = cue_rng
    if rel.gaze < 1:  # each event glance: the right object with probability rel.gaze, else either at random
        right = [(first, second), (second, first)]
        first, second = (a if crng.random() < rel.gaze else (a, b)[int(crng.integers(0, 2))] for a, b in right)
    fix = [(0.0, wander())]
    t_look = rng.uniform(0.1, 0.5)
    fix.append((t_look, first))
    if rng.random() < 0.3 and ev["grasp"] - t_look > 1.5:  # a glance at the other object while reaching
        tgl = rng.uniform(t_look + 0.3, ev["grasp"] - 1.0)
        fix += [(tgl, second), (tgl + 0.3, first)]
    fix.append((ev["grasp"] + rng.uniform(0.1, 0.3), second))
    n_pre = len(fix)
    tk = ev["release"] + rng.uniform(0.1, 0.3)
    # Half the time one of the first two fixations after the release is the cylinder's initial place.
    k_back = int(rng.integers(0, 2)) if rng.random() < 0.5 else -1
    k = 0
    while tk < t[-1]:
        fix.append((tk, cyl if k == k_back else wander()))
        tk += rng.uniform(0.4, 1.0)
        k += 1
    noise = np.r_[rng.normal(0, 0.004, (len(fix), 2)).T, np.zeros((1, len(fix)))].T
    fix = [(tt, p + e) for (tt, p), e in zip(fix, noise)]
    # the cues' randomness after the motion's, from the cue stream
    t_leave = fix[n_pre][0] if len(fix) > n_pre else float(t[-1])
    fix = unreliable_glances(fix[:n_pre], t_leave, t, crng, wander, rel) + fix[n_pre:]
    fix.sort(key=lambda f: f[0])
    times = np.array([f[0] for f in fix])
    pts = np.array([f[1] for f in fix])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(fix) - 1)
    prev = pts[np.maximum(i - 1, 0)]
    w = minjerk((t - times[i]) / 0.2)[:, None]
    w[i == 0] = 1.0
    return prev + (pts[i] - prev) * w


def unreliable_glances(fix, t_leave, t, rng, wander, rel):
    """Gaze timing and duration jitter on the event glances (fixations 1 and the one at the grasp switch).

    Parameters
    ----------
    fix : list of (float, ndarray of shape (3,))
        [(0, wander), (t_look, first), (maybe the reaching glance pair), (switch, second)].
    t_leave : float
        When the gaze leaves ``second`` after the release (kept: the fixations after it come from
        the motion's stream).
    t : ndarray of shape (n,)
    rng : numpy.random.Generator
        The cue stream.
    wander : callable ``(rng) -> ndarray of shape (3,)``
        A random table point.
    rel : CueReliability

    Returns
    -------
    list of (float, ndarray of shape (3,))
        ``fix``, changed.
    """
    if rel.gaze_timing == 0 and rel.gaze_duration == 0:
        return fix
    fix = list(fix)
    t_look, switch = fix[1][0], fix[-1][0]
    if rel.gaze_timing > 0:
        switch = float(np.clip(switch + rng.normal(0, rel.gaze_timing), t_look + 0.1, min(t_leave - 0.1, t[-1] - 0.2)))
    # the reaching glance pair, if any, must stay inside the first glance
    fix = [fix[0], fix[1]] + [f for f in fix[2:-1] if f[0] < switch - 0.05] + [(switch, fix[-1][1])]
    if rel.gaze_duration > 0:
        short1, short2 = np.exp(-np.abs(rng.normal(0, rel.gaze_duration, 2)))
        start1 = switch - (switch - t_look) * short1
        fix = [fix[0], (t_look, wander(rng)), (start1, fix[1][1])] + [f for f in fix[2:] if f[0] > start1]
        start2 = switch + (t_leave - switch) * (1 - short2)  # the glance at ``second`` starts later
        fix = fix[:-1] + [(switch, wander(rng)), (start2, fix[-1][1])]
    return fix
