"""The simulated teacher's own motion: the stacking path, its joints, and kinesthetic guidance (Sec. II-C, Fig. 3).

A demonstration of Fig. 3's skill: reach the red cylinder, close the hand, carry it on a
bell-shaped path over the yellow cube (clear of it), open just above the cube, withdraw.
Minimum-jerk segments with random durations (speed changes per demonstration and per segment);
variability large where the task leaves the hand free (start, approach height, transport bulge
and height, withdrawal) and millimetric at the grasp and release points. The joints come from
the closed-form IK with a smooth elbow elevation inside the joint ranges (:func:`arm_joints`).
A motion style (:class:`cuebench.sim.teacher.population.MotionStyle`) sets how consistent the
teacher is from one demonstration to the next.

:func:`kinesthetic` is the partial demonstration on the robot: the robot replays a joint
trajectory while the teacher moves a chosen subset of joints, read back through the encoders.
"""
from __future__ import annotations

import numpy as np
from cuebench.models.common.checks import as_float_array, check_probability
from cuebench.models.common.data import resample, rescale_time
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import ik
from cuebench.sim.robot.kinematics import JOINT_LIMITS, check_joint_trajectory, forward_batch, shoulder_position
from cuebench.sim.robot.servo import rate_limit
from cuebench.sim.teacher import sensors
from cuebench.sim.teacher.population import CONSISTENT
from cuebench.sim.world.situations import (
    CUBE_SIZE,
    CYL_HEIGHT,
    CYL_RADIUS,
    JOINT_MARGIN,
    TABLE_Z,
    Situation,
    grasp_height,
    release_height,
)

REST_DIR = np.array([0.8, -0.35, -0.3]) / np.linalg.norm([0.8, -0.35, -0.3])  # hand ~9 cm over the table
# Nominal segment durations (s): idle, reach, approach, grasp hold, transport, release hold, lift, back.
DURATIONS = np.array([0.3, 1.6, 0.7, 0.6, 2.5, 0.5, 0.6, 1.2])
GUIDES = ("hand", "joints")


class UnplannableSituation(CuebenchError):
    """The teacher finds no motion within the arm's joint ranges for a situation."""


def minjerk(s):
    """Minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def _hesitate(u, at, frac):
    """Progress u in [0, 1] with a pause: minimum-jerk to ``at`` of the way, still for ``frac`` of the time, then on.

    Zero velocity at both ends of the pause, so the segment stays smooth; ``_seg`` applies its own
    minimum-jerk profile on top.
    """
    a = at * (1 - frac)
    b = a + frac
    out = np.where(u < a, at * minjerk(u / max(a, 1e-9)), at)
    return np.where(u >= b, at + (1 - at) * minjerk((u - b) / max(1 - b, 1e-9)), out)


def _seg(p0, p1, s, bulge=None):
    """Points (m, 3) from p0 to p1 along minimum-jerk progress s (m,), plus an optional sin-shaped bulge (3,)."""
    out = p0 + (p1 - p0) * minjerk(s)[:, None]
    if bulge is not None:
        out = out + np.sin(np.pi * np.clip(s, 0, 1))[:, None] * bulge
    return out


def _timing(rate, rng, st):
    """Sample times ``t``, segment ``phase`` and progress ``u`` within it, segment ends ``edges``, durations ``dur``."""
    speed = np.exp(rng.normal(0, st.speed_sd))
    dur = DURATIONS * speed * np.exp(rng.normal(0, st.segment_sd, DURATIONS.size))
    pauses = {}
    if st.hesitation > 0:  # a pause in the reach (1) and in the transport (4), each with this probability
        for k in (1, 4):
            if rng.random() < st.hesitation:
                length, at = rng.uniform(*st.pause), rng.uniform(0.3, 0.7)
                dur[k] += length
                pauses[k] = (at, length / dur[k])
    edges = np.r_[0.0, np.cumsum(dur)]
    t = np.arange(0.0, edges[-1], 1.0 / rate)
    phase = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(dur) - 1)
    u = (t - edges[phase]) / dur[phase]
    for k, (at, frac) in pauses.items():
        u[phase == k] = _hesitate(u[phase == k], at, frac)
    return t, phase, u, edges, dur


def try_motion(s: Situation, rate, rng, st=CONSISTENT):
    """One attempt at the teacher's true motion in ``s``, or None if it leaves the joint ranges or hits the cube.

    Parameters
    ----------
    s : Situation
    rate : float
        Samples per second.
    rng : numpy.random.Generator
        The teacher's motion stream.
    st : MotionStyle
        How consistent the teacher is (:data:`cuebench.sim.teacher.population.CONSISTENT` or ``INCONSISTENT``).

    Returns
    -------
    dict or None
        ``t`` (n,), ``hand`` (n, 3), ``joints`` (n, 4), ``elevation`` (n,), ``gripper`` (n,) in [0, 1],
        ``events`` {grasp, release} (s).
    """
    t, phase, u, edges, dur = _timing(rate, rng, st)
    sh = shoulder_position()
    rest = sh + 0.19 * REST_DIR + rng.normal(0, 0.008, 3)
    back = sh + 0.19 * REST_DIR + rng.normal(0, 0.012, 3)
    g = np.r_[s.cylinder[:2], grasp_height()] + rng.normal(0, 0.0015, 3)
    r = np.r_[s.cube[:2] + rng.normal(0, 0.0015, 2), release_height() + rng.uniform(0, 0.003)]
    pre = g + np.r_[rng.normal(0, st.approach_side, 2), rng.uniform(*st.approach_height)]
    up = r + np.r_[rng.normal(0, 0.004, 2), rng.uniform(0.03, 0.05)]
    X = np.empty((t.size, 3))
    X[phase == 0] = rest
    m = phase == 1
    X[m] = _seg(rest, pre, u[m], np.r_[rng.normal(0, st.reach_bulge, 2), rng.uniform(*st.reach_lift)])
    m = phase == 2
    X[m] = _seg(pre, g, u[m])
    X[phase == 3] = g
    m = phase == 4
    X[m] = transport(g, r, u[m], rng, st)
    if X[m].size and not clears_cube(X[m], g, s):
        return None
    X[phase == 5] = r
    m = phase == 6
    X[m] = _seg(r, up, u[m])
    m = phase == 7
    X[m] = _seg(up, back, u[m])
    # Gripper: close during the grasp hold, open during the release hold (minimum-jerk ramps).
    tg = edges[3] + rng.uniform(0.05, 0.15) * dur[3] / 0.6
    tr = edges[5] + rng.uniform(0.1, 0.2) * dur[5] / 0.5
    grip = minjerk((t - tg) / 0.25) - minjerk((t - tr) / 0.2)
    q, psi = arm_joints(X, t, rng)
    if q is None:
        return None
    return dict(t=t, hand=X, joints=q, elevation=psi, gripper=np.clip(grip, 0, 1),
                events=dict(grasp=tg + 0.125, release=tr + 0.1))


def transport(g, r, u, rng, style=CONSISTENT):
    """Bell-shaped carry from ``g`` to ``r`` (3,) over progress ``u`` (m,): lift first, move over, descend last.

    Random peak height and sideways bulge (``style``'s ranges).

    Parameters
    ----------
    g, r : ndarray of shape (3,)
    u : ndarray of shape (m,)
    rng : numpy.random.Generator
    style : MotionStyle

    Returns
    -------
    ndarray of shape (m, 3)
    """
    a, b = rng.uniform(0.08, 0.15), rng.uniform(0.15, 0.22)
    sh = minjerk((u - a) / (1 - a - b))
    xy = g[:2] + (r[:2] - g[:2]) * sh[:, None]
    d = r[:2] - g[:2]
    side = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
    xy = xy + side * rng.normal(0, style.transport_bulge) * np.sin(np.pi * sh)[:, None]
    peak = rng.uniform(*style.transport_peak)
    z = g[2] + (r[2] - g[2]) * minjerk(u) + peak * np.sin(np.pi * u) ** 0.8
    return np.column_stack([xy, z])


def clears_cube(X, g, s) -> bool:
    """Whether the carried cylinder's bottom stays 4 mm above the cube top wherever it overlaps the cube.

    Parameters
    ----------
    X : ndarray of shape (m, 3)
        Hand path while carrying.
    g : ndarray of shape (3,)
        Hand at the grasp.
    s : Situation

    Returns
    -------
    bool
    """
    off = s.cylinder - g  # cylinder centre relative to the hand at the grasp
    cyl = X + off
    near = np.linalg.norm(cyl[:, :2] - s.cube[:2], axis=1) < CUBE_SIZE / np.sqrt(2) + CYL_RADIUS + 0.005
    bottom = cyl[:, 2] - CYL_HEIGHT / 2
    return bool(np.all(bottom[near] >= TABLE_Z + CUBE_SIZE + 0.004))


def arm_joints(X, t, rng):
    """Closed-form IK with a smooth elbow-elevation profile inside the joint ranges (with margin).

    Parameters
    ----------
    X : ndarray of shape (n, 3)
        Hand path.
    t : ndarray of shape (n,)
    rng : numpy.random.Generator

    Returns
    -------
    q : ndarray of shape (n, 4) or None
    psi : ndarray of shape (n,) or None
        Elbow elevation (rad); both None when no elevation keeps the joints in range.
    """
    cand = np.radians(np.arange(0.0, 61.0, 2.5))
    Xs = X[::5]   # every candidate elevation in one call (row by row the same arithmetic as one call each)
    q_all = ik.geometric(np.tile(Xs, (len(cand), 1)), np.repeat(cand, len(Xs)), strict=False)[0]
    q_all = q_all.reshape(len(cand), len(Xs), 4)
    okc = [c for c, qq in zip(cand, q_all) if np.all((qq > JOINT_LIMITS[:, 0] + JOINT_MARGIN)
                                                      & (qq < JOINT_LIMITS[:, 1] - JOINT_MARGIN))]
    if not okc:
        return None, None
    pref = np.radians(rng.normal(32.0, 8.0))
    okc = sorted(okc, key=lambda c: abs(c - pref))
    amp, period, ph = np.radians(rng.uniform(2.0, 6.0)), rng.uniform(4.0, 9.0), rng.uniform(0, 2 * np.pi)
    for c in okc[:4]:
        for a in (amp, 0.0):
            psi = c + a * np.sin(2 * np.pi * t / period + ph)
            q, ok = ik.geometric(X, psi, strict=False)
            inside = np.all((q >= JOINT_LIMITS[:, 0] + 0.5 * JOINT_MARGIN)
                            & (q <= JOINT_LIMITS[:, 1] - 0.5 * JOINT_MARGIN), axis=1)
            if ok.all() and inside.all():
                return q, psi
    return None, None


def check_guidance(q_robot, dt, joints, guide):
    """Checked arguments of :func:`kinesthetic`: ``(q_robot (n, 4), dt, sorted joints)``.

    Parameters
    ----------
    q_robot : array-like of shape (n, 4)
    dt : float
    joints : sequence of int in 0..3
    guide : {"hand", "joints"}

    Returns
    -------
    q_robot : ndarray of shape (n, 4)
    dt : float
    joints : list of int
    """
    q_robot = check_joint_trajectory(q_robot, "q_robot")
    n = q_robot.shape[0]
    if n < 2:
        raise CuebenchError("q_robot: need at least 2 samples")
    if not (np.isfinite(dt) and dt > 0):
        raise CuebenchError(f"dt: must be positive, got {dt}")
    joints = sorted({int(j) for j in joints})
    if any(j < 0 or j > 3 for j in joints):
        raise CuebenchError(f"joints: indices must be in 0..3, got {joints}")
    if guide not in GUIDES:
        raise CuebenchError(f"guide: expected 'hand' or 'joints', got {guide!r}")
    return q_robot, dt, joints


def kinesthetic(plan: dict, q_robot, dt: float, joints, gripper=None, guide: str = "hand") -> dict:
    """The robot replays ``q_robot`` while the teacher, following ``plan``, moves ``joints``.

    The teacher's motion is time-scaled to the robot's trajectory. ``guide="hand"``: the moved
    joints make the hand follow the teacher's hand path as closely as they allow (:func:`guide_hand`);
    ``guide="joints"``: they copy the teacher's angles. Read back through the encoders.

    Parameters
    ----------
    plan : dict
        The teacher's motion (:meth:`cuebench.sim.teacher.demonstrator.Teacher.plan`).
    q_robot : ndarray of shape (n, 4)
        Checked by :func:`check_guidance`.
    dt : float
    joints : list of int
        Sorted joint indices in 0..3.
    gripper : ndarray of shape (n,), optional
        The robot's gripper command; default the teacher's own (time-scaled).
    guide : {"hand", "joints"}

    Returns
    -------
    dict with ``t`` (n,), ``joints`` (n, 4), ``gripper`` (n,), ``events`` {grasp, release, this, there},
    ``gaze_point`` (n, 3), ``pointing_fingertip`` (n, 3).
    """
    n = q_robot.shape[0]
    t = np.arange(n) * float(dt)
    tp = rescale_time(plan["t"], plan["t"][0], plan["t"][-1] - plan["t"][0], t[-1])
    q = q_robot.copy()
    if joints:
        q_teacher = resample(tp, plan["joints"], t)
        q[:, joints] = q_teacher[:, joints]
        if guide == "hand" and len(joints) < 4:
            q = guide_hand(q, forward_batch(q_teacher), joints, float(dt))
    q = sensors.decode(sensors.encode(q))
    if gripper is None:
        g = resample(tp, plan["gripper"], t)
    else:
        g = check_probability(as_float_array(gripper, "gripper", shape=(n,)), "gripper")
    up = np.flatnonzero((g[:-1] < 0.5) & (g[1:] >= 0.5))
    down = np.flatnonzero((g[:-1] >= 0.5) & (g[1:] < 0.5))
    if not up.size or not down.size:
        raise CuebenchError("gripper: the command never closes and reopens, so there is no grasp and release")
    ev = dict(grasp=float(t[up[0] + 1]), release=float(t[down[-1] + 1]))
    for k in ("this", "there"):
        ev[k] = float(np.clip(plan["events"][k] * t[-1] / plan["t"][-1], t[0], t[-1]))
    return dict(t=t, joints=q, gripper=g, events=ev, gaze_point=resample(tp, plan["gaze_point"], t),
                pointing_fingertip=resample(tp, plan["pointing_fingertip"], t))


def guide_hand(q_start, x_teacher, joints, dt):
    """Moved ``joints`` of ``q_start`` re-solved so that FK tracks ``x_teacher``; the other joints stay put.

    :func:`cuebench.sim.robot.ik.track` with the hand weighted at (1 mm)^-2, the moved joints pulled to their
    starting (teacher's) angles with unit weight, the fixed joints weighted 1e8 (then reset exactly).
    Where the solution would jump (another IK branch), the moved joints are rate-limited to the
    servo speed, so the recorded motion stays one the robot can replay.

    Parameters
    ----------
    q_start : ndarray of shape (n, 4)
    x_teacher : ndarray of shape (n, 3)
    joints : list of int
    dt : float

    Returns
    -------
    ndarray of shape (n, 4)
    """
    fixed = np.setdiff1d(np.arange(4), joints)
    w = np.ones(4)
    w[fixed] = 1e8
    q = ik.track(x_teacher, x_covs=np.broadcast_to(1e-6 * np.eye(3), (len(q_start), 3, 3)),
              q_targets=q_start, q_weights=w, q0=q_start[0], iters=20, tol=1e-8)
    q[:, fixed] = q_start[:, fixed]
    q, _ = rate_limit(q, dt)
    return q
