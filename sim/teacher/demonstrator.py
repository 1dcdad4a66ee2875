"""The simulated teacher: stacking demonstrations as a person gives them (Sec. II-C, III, Figs. 3-5, 7).

:class:`Teacher` composes the teacher room's parts: which situations it shows
(:mod:`cuebench.sim.teacher.situation_design`), its own motion and kinesthetic guidance
(:mod:`cuebench.sim.teacher.motion`), and its gaze and speech (:mod:`cuebench.sim.teacher.cue_behaviour`).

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
frame, unit) following Fig. 7's gaze, and the times at which the teacher says "this" (grasp)
and "there" (release), the events ``this`` and ``there`` (and ``this_time`` / ``there_time``
in a demo set). The free hand points at the cylinder before the grasp and at the cube before the
release (traces ``pointing_position``, ``pointing_direction``;
:mod:`cuebench.sim.teacher.pointing_motion`, a random stream of its own).

Profiles (Sec. III), :data:`PROFILES`: ``expert``, ``graded``, ``naive`` and ``different``
choose their situations as :mod:`cuebench.sim.teacher.situation_design` says; ``different`` also
moves inconsistently (:data:`cuebench.sim.teacher.population.INCONSISTENT`: approach side and
height, reach and transport paths, speed, pauses and hesitations change from one demonstration
to the next). ``spread=S`` replaces any profile's situations by near-copies of one random
situation (the naive profile is ``spread=0.003``). Cue quality
(:class:`cuebench.sim.teacher.population.CueReliability`) is drawn per session from the
profile's population (expert and graded: reliable; naive and different: less so) unless
``cue_reliability`` fixes it.

Robustness options: ``cue_fault`` (:mod:`cuebench.sim.teacher.faults`) is recorded in the set's
attrs; of the faults only ``"swap-gaze"`` acts here: the teacher looks at the cube before
grasping and at the cylinder before releasing (the wrong object each time), the hand's motion
unchanged. ``sensor_noise`` scales the orientation-sensor errors (0 = perfect sensors).
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.common.data import Recording, build_demo_set, rescale_time
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import hoap3
from cuebench.sim.robot.kinematics import arm_frames, forward_batch
from cuebench.sim.teacher import cue_behaviour, motion, sensors, situation_design
from cuebench.sim.teacher.motion import UnplannableSituation, minjerk
from cuebench.sim.teacher.pointing_motion import POINTING_STREAM, FreeHand, pointing_traces
from cuebench.sim.teacher.population import (
    CONSISTENT,
    CUE_POPULATIONS,
    INCONSISTENT,
    CueReliability,
    check_cue_reliability,
)
from cuebench.sim.teacher.faults import check_cue_fault
from cuebench.sim.teacher.profiles import MAX_SPREAD, NAIVE_SPREAD, PROFILES
from cuebench.sim.world.situations import MAX_DISTANCE, MIN_DISTANCE, TABLE_Z, Situation, check_situation

RATE = sensors.RATE
#: Teacher's head in the robot frame: above the chest (the teacher's body is mapped onto the robot's).
NECK = np.array(hoap3.NECK)           # the teacher's head is measured on the robot's body model
CHEST = np.array(hoap3.CHEST_OFFSET)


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
        # The free hand that points (its quality too) draws from a third stream: nothing else changes with it.
        self.free_hand = FreeHand(profile, np.random.default_rng(np.random.SeedSequence([int(seed), POINTING_STREAM]))
                                  if self.seed is not None else self.rng.spawn(1)[0])

    def situations(self, n: int, pool: int = 300) -> list[Situation]:
        """Situations for ``n`` demonstrations in teaching order.

        With ``spread`` (or the naive profile, ``spread = NAIVE_SPREAD``): ``n`` near-copies of one
        random situation. expert: a space-filling design; graded: moderate steps from a central
        situation; different: independent random situations
        (:func:`cuebench.sim.teacher.situation_design.design_situations`).
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise CuebenchError(f"n: need at least 1 demonstration, got {n!r}")
        return situation_design.design_situations(self.profile, self.spread, int(n), self.rng, pool)

    def plan(self, situation: Situation, rate: float = RATE, max_tries: int = 20) -> dict:
        """The teacher's true motion in ``situation`` (no sensors), with its gaze and narration.

        Returns
        -------
        dict with ``t`` (n,), ``hand`` (n, 3), ``joints`` (n, 4), ``elevation`` (n,), ``gripper`` (n,),
        ``gaze_point`` (n, 3) on the table plane, ``pointing_fingertip`` (n, 3) the free hand's fingertip
        relative to its shoulder (:mod:`cuebench.sim.teacher.pointing_motion`), ``events`` {grasp, release,
        this, there} (s).
        """
        check_situation(situation)
        for _ in range(max_tries):
            m = motion.try_motion(situation, rate, self.rng, self.style)
            if m is not None:
                ev = cue_behaviour.narration(m["events"], m["t"], self.rng, self.cue_rng, self.cue_reliability)
                gaze = cue_behaviour.gaze_points(m["t"], ev, situation, self.rng, self.cue_rng,
                                                 self.cue_fault == "swap-gaze", self.cue_reliability)
                return dict(t=m["t"], hand=m["hand"], joints=m["joints"], elevation=m["elevation"],
                            gripper=m["gripper"], gaze_point=gaze,
                            pointing_fingertip=self.free_hand.fingertip(m["t"], ev, situation), events=ev)
        raise UnplannableSituation("teacher: could not plan a demonstration within the arm's joint ranges for "
                                   "this situation")

    def demonstrate(self, situation: Situation, raw_sensors: bool = False) -> Recording:
        """An observational demonstration recorded through the orientation sensors.

        Parameters
        ----------
        situation : Situation
        raw_sensors : bool
            Also keep the four sensors' quaternions as traces ``quat_<segment>`` (n, 4).

        Returns
        -------
        cuebench.models.common.data.Recording at 100 Hz: hand = FK(joints from sensors), joints, gripper, objects
        (vision estimates), events grasp/release/this/there, traces head_position (n, 3), head_direction (n, 3),
        pointing_position (n, 3), pointing_direction (n, 3).
        """
        plan = self.plan(situation)
        t, q = plan["t"], plan["joints"]
        rng = self.rng
        noise = sensors.OrientationNoise().scaled(self.sensor_noise) if self.sensor_noise > 0 else None
        # Torso sway: slow small rotations (deg) about each axis.
        sway = np.radians(rng.uniform(0.3, 1.5, 3)) * np.sin(2 * np.pi * t[:, None] / rng.uniform(3, 8, 3)
                                                                 + rng.uniform(0, 2 * np.pi, 3))
        from scipy.spatial.transform import Rotation

        R_torso = Rotation.from_rotvec(sway).as_matrix()
        f = arm_frames(q)
        head_pos_true = CHEST + np.einsum("nij,j->ni", R_torso, NECK)
        R_head = sensors.look_rotation(plan["gaze_point"] - head_pos_true)
        quats = {seg: sensors.measure(R, RATE, noise, rng) for seg, R in
                 (("torso", R_torso), ("upper_arm", R_torso @ f["R3"]), ("lower_arm", R_torso @ f["R4"]),
                  ("head", R_head))}
        q_meas = sensors.joints_from_orientations(quats["torso"], quats["upper_arm"], quats["lower_arm"])
        R_t_meas = sensors.matrices(quats["torso"])
        # Head: position from the measured torso orientation and the neck offset, direction = the head
        # sensor's x axis, both in the robot (world) frame.
        traces = dict(head_position=CHEST + np.einsum("nij,j->ni", R_t_meas, NECK),
                      head_direction=sensors.gaze_direction(quats["head"]),
                      **pointing_traces(plan["pointing_fingertip"], R_t_meas))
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
        degree), the hand through FK (:func:`cuebench.sim.teacher.motion.kinesthetic`).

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
        q_robot, dt, joints = motion.check_guidance(q_robot, dt, joints, guide)
        k = motion.kinesthetic(self.plan(situation), q_robot, dt, joints, gripper, guide)
        head = np.broadcast_to(CHEST + NECK, (len(k["t"]), 3)).copy()
        d = k["gaze_point"] - head
        traces = dict(head_position=head, head_direction=d / np.linalg.norm(d, axis=1, keepdims=True),
                      **pointing_traces(k["pointing_fingertip"]))
        return Recording(t=k["t"], hand=forward_batch(k["joints"]), joints=k["joints"], gripper=k["gripper"],
                         objects=self._seen(situation), events=k["events"], traces=traces)

    def _demonstrate_chosen(self, situation: Situation) -> Recording:
        """:meth:`demonstrate` a situation the teacher chose; one it cannot show is replaced by a nearby one.

        A person setting up their own demonstration moves the objects a little when the arm cannot do it
        (up to :data:`~cuebench.sim.teacher.situation_design.REPLAN_TRIES` times within
        :data:`~cuebench.sim.teacher.situation_design.REPLAN_SPREAD` m); the rng is only drawn on such a
        failure, so every session whose situations can all be shown is unchanged. Situations the caller
        gives are demonstrated as given (an error if impossible).
        """
        for _ in range(situation_design.REPLAN_TRIES):
            try:
                return self.demonstrate(situation)
            except UnplannableSituation:
                situation = situation_design.nearby(situation, self.rng)
        return self.demonstrate(situation)

    def demo_set(self, n: int, situations=None, n_steps: int = 200, duration: float = 8.0) -> xr.Dataset:
        """``n`` observational demonstrations as a :func:`cuebench.models.common.data.build_demo_set` Dataset.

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
            **{f"pointing_{k}": v for k, v in self.free_hand.reliability.as_dict().items()},
            source="cuebench.sim.teacher.demonstrator"))
        add_speech_times(ds, recs)
        ds["head_direction"].attrs["long_name"] = "teacher's gaze direction (unit, robot frame)"
        ds["head_position"].attrs["long_name"] = "teacher's head position (m, robot frame)"
        ds["pointing_position"].attrs["long_name"] = "teacher's pointing shoulder (m, robot frame)"
        ds["pointing_direction"].attrs["long_name"] = "teacher's pointing ray, shoulder to fingertip (unit, robot frame)"
        return ds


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
