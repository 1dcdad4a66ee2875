"""The simulated teacher: stacking demonstrations as a person gives them (Sec. II-C, III, Figs. 3-5, 7).

A demonstration of Fig. 3's skill: reach the red cylinder, close the hand,
carry it on a bell-shaped path over the yellow cube (clear of it), open just
above the cube, withdraw. Minimum-jerk segments with random durations (speed
changes per demonstration and per segment); variability large where the task
leaves the hand free (start, approach height, transport bulge and height,
withdrawal) and millimetric at the grasp and release points.

Modalities (Fig. 4):

* :meth:`Teacher.demonstrate` -- observational: the teacher's motion goes
  through the simulated orientation sensors of :mod:`cuebench.sim.teacher.sensors` (torso,
  upper arm, lower arm, head) into joint angles, then through FK into the hand
  path, so sensor noise and drift reach the data as for a real teacher. Object
  positions come from the robot's vision with ~1 mm noise.
* :meth:`Teacher.kinesthetic` -- partial demonstrations on the robot: the robot
  replays a joint trajectory while the teacher moves a chosen subset of joints;
  recorded through the encoders (209 counts per degree).

Social cues for Sec. III: traces ``head_position`` and ``head_direction`` (robot
frame, unit) following Fig. 7's gaze: the teacher looks at the cylinder before
grasping, at the cube before releasing, then wanders over the table, sometimes
back to the cylinder's initial place. Gaze targets are the objects' footprints
on the table plane (Table II intersects the gaze cone with that plane). The
times at which the teacher says "this" (grasp) and "there" (release) are the
events ``this`` and ``there`` (and ``this_time`` / ``there_time`` in a demo set).

Profiles (Sec. III), :data:`PROFILES`:

* ``expert``: situations that cover the reachable table broadly: a space-filling design
  (greedy k-medoids in :func:`cuebench.sim.world.situations.situation_features`, the
  variables that enter a frame, over a random reference cloud of situations), so test
  situations lie near some demonstrated one.
* ``graded``: the objects moved progressively between demonstrations, in moderate steps
  from a central situation (the paper's expert: "displaces progressively the objects after
  each demonstration"); for incremental teaching.
* ``naive``: near-copies of one random situation (Fig. 5's too-similar demonstrations):
  each object's x and y jittered with standard deviation :data:`NAIVE_SPREAD` = 3 mm,
  each yaw with 3 mm / :data:`~cuebench.sim.world.situations.YAW_LEVER` = 0.03 rad
  (1.7 degrees), around that situation.
* ``different``: the paper's "too different" teacher: situations drawn independently over the
  table and an inconsistent motion (:data:`cuebench.sim.teacher.population.INCONSISTENT`:
  approach side and height, reach and transport paths, speed, pauses and hesitations change
  from one demonstration to the next).

``spread=S`` replaces any profile's situations by near-copies of one random situation with
standard deviation ``S`` (m) of each object's x and y and ``S / YAW_LEVER`` (rad) of each yaw;
the naive profile is ``spread=0.003``. Cue quality (:class:`cuebench.sim.teacher.population.CueReliability`)
is drawn per session from the profile's population (expert and graded: reliable; naive and
different: less so) unless ``cue_reliability`` fixes it.

Robustness options: ``cue_fault`` (:mod:`cuebench.sim.teacher.faults`) is recorded in the set's
attrs; of the faults only ``"swap-gaze"`` acts here: the teacher looks at the cube before
grasping and at the cylinder before releasing (the wrong object each time), the hand's motion
unchanged. ``sensor_noise`` scales the orientation-sensor errors (0 = perfect sensors).
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.checks import as_float_array, check_probability
from cuebench.models.data import Recording, build_demo_set, resample, rescale_time
from cuebench.models.errors import CuebenchError
from cuebench.sim.robot import hoap3, ik
from cuebench.sim.robot.kinematics import (
    JOINT_LIMITS,
    arm_frames,
    check_joint_trajectory,
    forward_batch,
    shoulder_position,
)
from cuebench.sim.robot.servo import rate_limit
from cuebench.sim.teacher import sensors
from cuebench.sim.teacher.population import (
    CONSISTENT,
    CUE_POPULATIONS,
    INCONSISTENT,
    CueReliability,
    check_cue_reliability,
)
from cuebench.sim.teacher.faults import check_cue_fault
from cuebench.sim.teacher.profiles import MAX_SPREAD, NAIVE_SPREAD, PROFILES
from cuebench.sim.world.situations import (
    CUBE_SIZE,
    CYL_HEIGHT,
    CYL_RADIUS,
    JOINT_MARGIN,
    MAX_DISTANCE,
    MIN_DISTANCE,
    REGION_AZIMUTH,
    REGION_RADIUS,
    TABLE_Z,
    YAW_LEVER,
    Situation,
    check_situation,
    grasp_height,
    release_height,
    sample_situations,
    situation_features,
)

RATE = sensors.RATE
#: Teacher's head in the robot frame: above the chest (the teacher's body is mapped onto the robot's).
NECK = np.array(hoap3.NECK)           # the teacher's head is measured on the robot's body model
CHEST = np.array(hoap3.CHEST_OFFSET)
REST_DIR = np.array([0.8, -0.35, -0.3]) / np.linalg.norm([0.8, -0.35, -0.3])  # hand ~9 cm over the table
# Nominal segment durations (s): idle, reach, approach, grasp hold, transport, release hold, lift, back.
DURATIONS = np.array([0.3, 1.6, 0.7, 0.6, 2.5, 0.5, 0.6, 1.2])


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


class UnplannableSituation(CuebenchError):
    """The teacher finds no motion within the arm's joint ranges for a situation."""


#: A teacher who cannot demonstrate a situation it chose moves the objects a little and tries again:
#: up to this many times, each time within this spread (m) of the situation it could not show.
REPLAN_TRIES, REPLAN_SPREAD = 5, 0.02


class Teacher:
    """A simulated human teacher of the stacking skill.

    Parameters
    ----------
    profile : {"expert", "naive", "graded", "different"}
        See the module docstring.
    seed : int, numpy.random.Generator or None
    cue_fault : str
        One of :data:`cuebench.sim.teacher.faults.CUE_FAULTS` (default ``"none"``); the session's
        cue fault, kept as ``cue_fault`` (module docstring).
    sensor_noise : float
        Scale of the orientation-sensor errors (1 = default X-Sens-like model, 0 = none).
    vision_noise : float
        Std (m) of the robot vision's object position estimates (x, y).
    spread : float, optional
        Near-copies of one situation with this standard deviation (m) of each object's x and y
        (yaws ``spread / YAW_LEVER`` rad), 0 to :data:`MAX_SPREAD`, whatever the profile.
    cue_reliability : None, float, dict or CueReliability
        ``None``: drawn for the session from the profile's population
        (:data:`cuebench.sim.teacher.population.CUE_POPULATIONS`), from a stream of ``seed`` of
        its own (a Generator seed is spawned), so the demonstrations do not depend on it;
        a number ``r``: gaze and stress probabilities ``r`` without jitter (1 = Fig. 7's scripted
        cues); else the settings themselves. Kept as ``cue_reliability``.
    """

    def __init__(self, profile: str = "expert", seed=None, *, cue_fault: str = "none",
                 sensor_noise: float = 1.0, vision_noise: float = 0.001, spread: float | None = None,
                 cue_reliability=None):
        if profile not in PROFILES:
            raise CuebenchError(f"profile: expected one of {', '.join(PROFILES)}, got {profile!r}")
        if not (np.isfinite(sensor_noise) and sensor_noise >= 0):
            raise CuebenchError(f"sensor_noise: must be a non-negative number, got {sensor_noise}")
        if not (np.isfinite(vision_noise) and vision_noise >= 0):
            raise CuebenchError(f"vision_noise: must be a non-negative number, got {vision_noise}")
        self.profile = profile
        self.cue_fault = check_cue_fault(cue_fault)
        self.sensor_noise = float(sensor_noise)
        self.vision_noise = float(vision_noise)
        if spread is not None:
            if isinstance(spread, bool) or not isinstance(spread, (int, float, np.integer, np.floating)) \
                    or not (np.isfinite(spread) and 0 <= spread <= MAX_SPREAD):
                raise CuebenchError(f"spread: a standard deviation in [0, {MAX_SPREAD}] m, got {spread!r}")
            spread = float(spread)
        self.spread = spread
        self.seed = seed if isinstance(seed, (int, np.integer)) else None
        self.rng = np.random.default_rng(seed)
        self.style = INCONSISTENT if profile == "different" else CONSISTENT
        rel = check_cue_reliability(cue_reliability)
        if rel is None:
            pop_rng = (np.random.default_rng(np.random.SeedSequence([int(seed), 0xC0E5])) if self.seed is not None
                       else self.rng.spawn(1)[0])
            rel = CUE_POPULATIONS[profile].draw(pop_rng)
        self.cue_reliability: CueReliability = rel
        # The cues' own randomness (wrong glances, jitter) has a stream of its own, so the situations and the
        # motion do not depend on the cue reliability: sessions differing only in it are paired.
        self.cue_rng = (np.random.default_rng(np.random.SeedSequence([int(seed), 0xC0E6])) if self.seed is not None
                        else self.rng.spawn(1)[0])

    # -- situations ------------------------------------------------------------------------------
    def situations(self, n: int, pool: int = 300) -> list[Situation]:
        """Situations for ``n`` demonstrations in teaching order.

        With ``spread`` (or the naive profile, ``spread = NAIVE_SPREAD``): ``n`` near-copies of one
        random situation (:func:`sample_situations` with ``center``; x, y jittered by ``spread`` m,
        yaws by ``spread / YAW_LEVER`` rad). expert: a space-filling design (:meth:`_coverage`).
        graded: from a central situation, each next one is the pool candidate farthest from all
        situations shown so far among those within a moderate step of the previous one.
        different: independent random situations.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise CuebenchError(f"n: need at least 1 demonstration, got {n!r}")
        n = int(n)
        spread = NAIVE_SPREAD if self.spread is None and self.profile == "naive" else self.spread
        if spread is not None:
            base = sample_situations(1, self.rng)[0]
            return sample_situations(n, self.rng, center=base, spread=spread, yaw_spread=spread / YAW_LEVER)
        if self.profile == "expert":
            return self._coverage(n, pool)
        if self.profile == "different":
            return sample_situations(n, self.rng)
        cand = sample_situations(max(pool, n), self.rng)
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

    def _coverage(self, n: int, pool: int, reference: int = 400) -> list[Situation]:
        """``n`` pool situations minimizing the mean distance from a reference cloud to the nearest pick.

        Greedy k-medoids (facility location) in :func:`situation_features`, then swap passes until
        no single exchange improves it: a space-filling design over the reachable situations, so a
        new situation drawn like the test ones lies close to some demonstrated one.
        """
        cand = sample_situations(max(pool, n), self.rng)
        ref = situation_features(sample_situations(reference, self.rng))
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

    # -- the teacher's own motion ------------------------------------------------------------------
    def plan(self, situation: Situation, rate: float = RATE, max_tries: int = 20) -> dict:
        """The teacher's true motion in ``situation`` (no sensors).

        Returns
        -------
        dict with ``t`` (n,), ``hand`` (n, 3), ``joints`` (n, 4), ``elevation`` (n,), ``gripper`` (n,),
        ``gaze_point`` (n, 3) on the table plane, ``events`` {grasp, release, this, there} (s).
        """
        check_situation(situation)
        rng = self.rng
        for _ in range(max_tries):
            out = self._try_plan(situation, rate, rng)
            if out is not None:
                return out
        raise UnplannableSituation("teacher: could not plan a demonstration within the arm's joint ranges for "
                                   "this situation")

    def _try_plan(self, s: Situation, rate, rng):
        st = self.style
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
        X[m] = self._transport(g, r, u[m], rng, st)
        if X[m].size and not self._clears_cube(X[m], g, s):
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
        ev = dict(grasp=tg + 0.125, release=tr + 0.1)
        q, psi = self._joints(X, t, rng)
        if q is None:
            return None
        ev["this"] = float(np.clip(ev["grasp"] + rng.normal(-0.15, 0.12), t[0], t[-1]))
        ev["there"] = float(np.clip(ev["release"] + rng.normal(-0.15, 0.12), t[0], t[-1]))
        self._unreliable_speech(ev, t, self.cue_rng)
        gaze = self._gaze(t, ev, s, rng)
        return dict(t=t, hand=X, joints=q, elevation=psi, gripper=np.clip(grip, 0, 1), gaze_point=gaze, events=ev)

    def _unreliable_speech(self, ev, t, rng):
        """Cue reliability of speech (in place): timing jitter, and words said at unrelated times."""
        rel = self.cue_reliability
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

    @staticmethod
    def _transport(g, r, u, rng, style=CONSISTENT):
        """Bell-shaped carry: lift first, move over, descend last; random peak height and sideways bulge."""
        a, b = rng.uniform(0.08, 0.15), rng.uniform(0.15, 0.22)
        sh = minjerk((u - a) / (1 - a - b))
        xy = g[:2] + (r[:2] - g[:2]) * sh[:, None]
        d = r[:2] - g[:2]
        side = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
        xy = xy + side * rng.normal(0, style.transport_bulge) * np.sin(np.pi * sh)[:, None]
        peak = rng.uniform(*style.transport_peak)
        z = g[2] + (r[2] - g[2]) * minjerk(u) + peak * np.sin(np.pi * u) ** 0.8
        return np.column_stack([xy, z])

    @staticmethod
    def _clears_cube(X, g, s):
        """The carried cylinder's bottom stays 4 mm above the cube top wherever it overlaps the cube horizontally."""
        off = s.cylinder - g  # cylinder centre relative to the hand at the grasp
        cyl = X + off
        near = np.linalg.norm(cyl[:, :2] - s.cube[:2], axis=1) < CUBE_SIZE / np.sqrt(2) + CYL_RADIUS + 0.005
        bottom = cyl[:, 2] - CYL_HEIGHT / 2
        return bool(np.all(bottom[near] >= TABLE_Z + CUBE_SIZE + 0.004))

    @staticmethod
    def _joints(X, t, rng):
        """Closed-form IK with a smooth elbow-elevation profile inside the joint ranges (with margin)."""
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

    def _gaze(self, t, ev, s, rng):
        """Gaze points (n, 3) on the table plane: fixations joined by 0.2 s minimum-jerk shifts (Fig. 7)."""
        foot = lambda p: np.r_[p[:2], TABLE_Z]  # noqa: E731
        cyl, cube = foot(s.cylinder), foot(s.cube)
        first, second = (cube, cyl) if self.cue_fault == "swap-gaze" else (cyl, cube)

        def wander(g=rng):
            rr = g.uniform(*REGION_RADIUS)
            a = g.uniform(*REGION_AZIMUTH)
            return np.r_[shoulder_position()[:2] + rr * np.array([np.cos(a), np.sin(a)]), TABLE_Z]

        rel, crng = self.cue_reliability, self.cue_rng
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
        fix = self._unreliable_glances(fix[:n_pre], t_leave, t, crng, wander) + fix[n_pre:]
        fix.sort(key=lambda f: f[0])
        times = np.array([f[0] for f in fix])
        pts = np.array([f[1] for f in fix])
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(fix) - 1)
        prev = pts[np.maximum(i - 1, 0)]
        w = minjerk((t - times[i]) / 0.2)[:, None]
        w[i == 0] = 1.0
        return prev + (pts[i] - prev) * w

    def _unreliable_glances(self, fix, t_leave, t, rng, wander):
        """Gaze timing and duration jitter on the event glances (fixations 1 and the one at the grasp switch).

        ``fix``: [(0, wander), (t_look, first), (maybe the reaching glance pair), (switch, second)];
        ``t_leave``: when the gaze leaves ``second`` after the release (kept: the fixations after it
        come from the motion's stream). ``rng`` is the cue stream. Returns ``fix``, changed.
        """
        rel = self.cue_reliability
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

    # -- modalities ----------------------------------------------------------------------------------
    def demonstrate(self, situation: Situation, raw_sensors: bool = False) -> Recording:
        """An observational demonstration recorded through the orientation sensors.

        Parameters
        ----------
        situation : Situation
        raw_sensors : bool
            Also keep the four sensors' quaternions as traces ``quat_<segment>`` (n, 4).

        Returns
        -------
        cuebench.models.data.Recording at 100 Hz: hand = FK(joints from sensors), joints, gripper, objects (vision
        estimates), events grasp/release/this/there, traces head_position (n, 3), head_direction (n, 3).
        """
        plan = self.plan(situation)
        t, q = plan["t"], plan["joints"]
        n = t.size
        rng = self.rng
        noise = sensors.OrientationNoise().scaled(self.sensor_noise) if self.sensor_noise > 0 else None
        # Torso sway: slow small rotations (deg) about each axis.
        sway = np.radians(rng.uniform(0.3, 1.5, 3)) * np.sin(2 * np.pi * t[:, None] / rng.uniform(3, 8, 3)
                                                                 + rng.uniform(0, 2 * np.pi, 3))
        from scipy.spatial.transform import Rotation

        R_torso = Rotation.from_rotvec(sway).as_matrix()
        f = arm_frames(q)
        head_pos_true = CHEST + np.einsum("nij,j->ni", R_torso, NECK)
        d_true = plan["gaze_point"] - head_pos_true
        R_head = sensors.look_rotation(d_true)
        quats = {seg: sensors.measure(R, RATE, noise, rng) for seg, R in
                 (("torso", R_torso), ("upper_arm", R_torso @ f["R3"]), ("lower_arm", R_torso @ f["R4"]),
                  ("head", R_head))}
        q_meas = sensors.joints_from_orientations(quats["torso"], quats["upper_arm"], quats["lower_arm"])
        R_t_meas = sensors.matrices(quats["torso"])
        # Head: position from the measured torso orientation and the neck offset, direction = the head
        # sensor's x axis, both in the robot (world) frame.
        traces = dict(head_position=CHEST + np.einsum("nij,j->ni", R_t_meas, NECK),
                      head_direction=sensors.gaze_direction(quats["head"]))
        if raw_sensors:
            traces.update({f"quat_{k}": v for k, v in quats.items()})
        return Recording(t=t, hand=forward_batch(q_meas), joints=q_meas, gripper=plan["gripper"],
                         objects=self._seen(situation), events=dict(plan["events"]), traces=traces)

    def _seen(self, s: Situation) -> dict:
        objs = s.objects()
        return {k: (p + np.r_[self.rng.normal(0, self.vision_noise, 2), 0.0], yaw) for k, (p, yaw) in objs.items()}

    def kinesthetic(self, situation: Situation, q_robot, dt: float, joints=(0, 1), gripper=None,
                    guide: str = "hand") -> Recording:
        """A partial demonstration: the robot replays ``q_robot`` while the teacher moves ``joints``.

        The teacher's own motion for ``situation`` is time-scaled to the robot's trajectory. With
        ``guide="hand"`` (default) the teacher moves the passive joints so that the hand follows the
        teacher's hand path as closely as those joints allow, given where the robot puts the others
        (a person guiding an arm watches the hand, not the joint angles): per time step,
        ``min |x_teacher - FK(q)|^2 / (1 mm)^2 + |q_moved - q_teacher_moved|^2`` over the moved joints
        (:func:`cuebench.sim.robot.ik.track`, joint limits respected). With all four joints moved this is the
        teacher's own motion. ``guide="joints"`` copies the teacher's angles of the moved joints
        regardless of the others; the hand then goes wherever the mix takes it. The joints not moved
        are the robot's command. Everything is read back through the encoders (209 counts per
        degree), the hand through FK.

        Parameters
        ----------
        situation : Situation
        q_robot : ndarray of shape (n, 4)
            The robot's commanded joint trajectory (rad), sampled every ``dt`` s.
        dt : float
        joints : sequence of int in 0..3
            Joints set passive and moved by the teacher (0 pitch, 1 roll, 2 torsion, 3 elbow).
        gripper : ndarray of shape (n,), optional
            The robot's gripper command; default the teacher's own (time-scaled).
        guide : {"hand", "joints"}
            What the teacher makes the moved joints follow (see above).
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
        if guide not in ("hand", "joints"):
            raise CuebenchError(f"guide: expected 'hand' or 'joints', got {guide!r}")
        plan = self.plan(situation)
        t = np.arange(n) * float(dt)
        tp = rescale_time(plan["t"], plan["t"][0], plan["t"][-1] - plan["t"][0], t[-1])
        q = q_robot.copy()
        if joints:
            q_teacher = resample(tp, plan["joints"], t)
            q[:, joints] = q_teacher[:, joints]
            if guide == "hand" and len(joints) < 4:
                q = _guide_hand(q, forward_batch(q_teacher), joints, float(dt))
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
        gaze = resample(tp, plan["gaze_point"], t)
        head = np.broadcast_to(CHEST + NECK, (n, 3)).copy()
        d = gaze - head
        traces = dict(head_position=head, head_direction=d / np.linalg.norm(d, axis=1, keepdims=True))
        return Recording(t=t, hand=forward_batch(q), joints=q, gripper=g, objects=self._seen(situation),
                         events=ev, traces=traces)

    # -- sets ----------------------------------------------------------------------------------------
    def _demonstrate_chosen(self, situation: Situation) -> Recording:
        """:meth:`demonstrate` a situation the teacher chose; one it cannot show is replaced by a nearby one.

        A person setting up their own demonstration moves the objects a little when the arm cannot do it
        (up to :data:`REPLAN_TRIES` times within :data:`REPLAN_SPREAD` m); the rng is only drawn on such a
        failure, so every session whose situations can all be shown is unchanged. Situations the caller
        gives are demonstrated as given (an error if impossible).
        """
        for _ in range(REPLAN_TRIES):
            try:
                return self.demonstrate(situation)
            except UnplannableSituation:
                situation = sample_situations(1, self.rng, center=situation, spread=REPLAN_SPREAD)[0]
        return self.demonstrate(situation)

    def demo_set(self, n: int, situations=None, n_steps: int = 200, duration: float = 8.0) -> xr.Dataset:
        """``n`` observational demonstrations as a :func:`cuebench.models.data.build_demo_set` Dataset.

        Adds ``this_time`` and ``there_time`` (demo,) on the rescaled axis, and attrs naming the teacher.
        """
        chosen = situations is None
        sits = self.situations(n) if chosen else list(situations)
        if len(sits) != int(n):
            raise CuebenchError(f"situations: got {len(sits)} for n = {n}")
        recs = [self._demonstrate_chosen(s) if chosen else self.demonstrate(s) for s in sits]
        ds = build_demo_set(recs, n_steps=n_steps, duration=duration, attrs=dict(
            teacher=self.profile, cue_fault=self.cue_fault, modality="observational",
            seed=-1 if self.seed is None else int(self.seed), table_z=TABLE_Z, sensor_noise=self.sensor_noise,
            spread=-1.0 if self.spread is None else self.spread,
            **{f"cue_{k}": v for k, v in self.cue_reliability.as_dict().items()},
            source="cuebench.sim.teacher.demonstrator"))
        add_speech_times(ds, recs)
        ds["head_direction"].attrs["long_name"] = "teacher's gaze direction (unit, robot frame)"
        ds["head_position"].attrs["long_name"] = "teacher's head position (m, robot frame)"
        return ds


def _guide_hand(q_start, x_teacher, joints, dt):
    """Moved ``joints`` of ``q_start`` re-solved so that FK tracks ``x_teacher``; the other joints stay put.

    :func:`cuebench.sim.robot.ik.track` with the hand weighted at (1 mm)^-2, the moved joints pulled to their
    starting (teacher's) angles with unit weight, the fixed joints weighted 1e8 (then reset exactly).
    Where the solution would jump (another IK branch), the moved joints are rate-limited to the
    servo speed, so the recorded motion stays one the robot can replay.
    """

    fixed = np.setdiff1d(np.arange(4), joints)
    w = np.ones(4)
    w[fixed] = 1e8
    q = ik.track(x_teacher, x_covs=np.broadcast_to(1e-6 * np.eye(3), (len(q_start), 3, 3)),
              q_targets=q_start, q_weights=w, q0=q_start[0], iters=20, tol=1e-8)
    q[:, fixed] = q_start[:, fixed]
    q, _ = rate_limit(q, dt)
    return q


def add_speech_times(ds: xr.Dataset, recordings) -> xr.Dataset:
    """Add ``this_time`` and ``there_time`` (demo,) to a set built from ``recordings`` (in place; returned).

    The times the teacher says "this" and "there" (events of each :class:`Recording`), on the set's rescaled
    axis. :meth:`Teacher.demo_set` calls it; use it for sets built from :meth:`Teacher.kinesthetic` recordings
    so that they concatenate with observational ones.
    """
    recs = list(recordings)
    if len(recs) != ds.sizes["demo"]:
        raise CuebenchError(f"recordings: {len(recs)} for a set of {ds.sizes['demo']} demonstrations")
    duration = float(ds.attrs.get("duration", ds["time"].values[-1]))
    for k in ("this", "there"):
        if any(k not in r.events for r in recs):
            raise CuebenchError(f"recordings: an event '{k}' is missing")
        ds[f"{k}_time"] = ("demo", np.array([rescale_time(r.events[k], r.t[0], r.duration, duration) for r in recs]))
        ds[f"{k}_time"].attrs["long_name"] = f'time the teacher says "{k}" (rescaled axis, s)'
    return ds


__all__ = ["add_speech_times", "Teacher", "PROFILES", "NAIVE_SPREAD", "MAX_SPREAD", "MIN_DISTANCE", "MAX_DISTANCE", "minjerk"]
