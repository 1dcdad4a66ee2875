"""The stacking world of Fig. 3 in PyBullet: HOAP-3 right arm, a table, a red cylinder, a yellow cube.

The robot grasps the cylinder and drops it on the cube (Sec. II-B, Fig. 3).
Physics (PyBullet 3.2.7; Coumans & Bai, *PyBullet Quickstart Guide*): DIRECT
mode, joint position control, a fixed-constraint grasp made only if the hand
point is at the cylinder when the gripper closes (the constraint keeps the
cylinder upright, since the 4-DOF arm cannot orient the wrist), removed when the
gripper opens; friction 0.8, restitution 0, timestep 1/240 s (the guide's
default step). Success (Fig. 3: the cylinder dropped on top of the cube) is made
measurable as: cylinder-cube contact, no cylinder-table contact, cylinder
bottom within 5 mm of the cube top, horizontal offset under the cube half-width,
tilt under 10 deg, speed under 1 cm/s, all after 1.5 s of settling.

Modelling choices: the hand, finger and forearm never collide with the
cylinder (they wrap it in a grasp, which the constraint stands for); the
servos get position targets without velocity feed-forward; rolling friction
1e-3; the scene is rebuilt before each episode after the first, so an
episode's outcome depends only on its situation and commands; the table, floor
and cube are Bullet rigid bodies (its rigid-body solver), the cylinder a
multibody like the robot. The cylinder resting
untouched sleeps, and an episode ends once the released objects are at rest
and the arm clear of them (``run_episode``; ``reference=True`` simulates every
body at every step to the end). Where the commanded arm and the cylinder it
holds keep clear of everything, eight physics steps are taken as one.

Frame: robot base (waist), x forward, y left, z up (m). Object positions are
their centres resting on the table.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cuebench.models.common.checks import as_float_array, check_probability
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path
from cuebench.sim.robot import hoap3
from cuebench.sim.robot.arm import Arm
from cuebench.sim.robot.arms import get_arm
from cuebench.sim.world.situations import (
    CUBE_SIZE,
    CYL_HEIGHT,
    CYL_RADIUS,
    GRASP_TOL,
    NO_OVERLAP,
    TABLE_Z,
    Situation,
    check_situation,
    cube_z,
    cylinder_z,
)

__all__ = [
    "Outcome", "CYL_MASS", "CUBE_MASS", "FRICTION", "ROLLING_FRICTION", "TIMESTEP", "GRASP_FORCE",
    "SETTLE", "REST_SPEED", "REST_SPIN", "REST_TIME", "ARM_CLEARANCE", "StackingWorld", "FINGER_OPEN",
    "FINGER_CLOSED", "COARSE",
]

FINGER_OPEN, FINGER_CLOSED = np.radians(hoap3.FINGER_OPEN_DEG), np.radians(hoap3.FINGER_CLOSED_DEG)  # HOAP-3's

@dataclass
class Outcome:
    """Result of one episode.

    success : bool, the stacking check of the module docstring. grasped : whether the grasp took.
    grasp_error : hand point to cylinder centre at the grasp command (m, NaN if none).
    drop_error : horizontal cylinder-to-cube-centre distance at release (m, NaN if no release while holding).
    final_cylinder, final_cube : positions (3,); cylinder_tilt (deg); cylinder_speed (m/s).
    checks : the individual success conditions. tracking_error : largest joint deviation from the
    command during the trajectory (rad). wall_time (s), sim_time (s), frames (paths written).
    stopped : why the episode ended before the trajectory and settling were simulated ("" if it did not):
    "missed the grasp", or "at rest" (after the release, both objects at rest and the arm clear of them).
    """

    success: bool
    grasped: bool
    grasp_error: float
    drop_error: float
    final_cylinder: np.ndarray
    final_cylinder_yaw: float
    final_cube: np.ndarray
    cylinder_tilt: float
    cylinder_speed: float
    checks: dict
    tracking_error: float
    wall_time: float
    sim_time: float
    frames: list = field(default_factory=list)
    stopped: str = ""

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["final_cylinder"] = self.final_cylinder.tolist()
        d["final_cube"] = self.final_cube.tolist()
        d["frames"] = [str(f) for f in self.frames]
        return d

CYL_MASS = 0.03
CUBE_MASS = 0.05
FRICTION = 0.8
# Rolling/spinning friction: with 1e-4 a released cylinder could keep rolling on its rim on the cube
# for seconds (measured); 1e-3 damps that as wood on wood does.
ROLLING_FRICTION = 1e-3
TIMESTEP = 1.0 / 240.0
GRASP_FORCE = 20.0        # N, the grasp constraint's maxForce
_ORIGIN = [0.0, 0.0, 0.0]
SETTLE = 1.5              # s after the trajectory before the success check
# Ending an episode at rest (StackingWorld.run_episode): after the release, both objects slower than
# REST_SPEED and turning slower than REST_SPIN (rim speed under 1 mm/s) at every check (each REST_EVERY
# steps) for REST_TIME, and the arm either holding its last command with every joint slower than
# REST_SPIN, or, now and along the rest of its commanded path, at least its clearance
# (:attr:`cuebench.sim.robot.arm.Arm.clearance`; HOAP-3's is ARM_CLEARANCE) from the object centres.
REST_SPEED = 1e-3         # m/s, a tenth of the success check's speed limit
REST_SPIN = 0.05          # rad/s
REST_TIME = 0.25          # s
REST_EVERY = 4            # physics steps between rest checks
ARM_CLEARANCE = hoap3.CLEARANCE
# Coarse steps (the production episode, _ProductionEpisode): while the cylinder is held, COARSE physics
# steps merged into one where the commanded arm keeps its clearance from the cube and LAG (tracking
# lag) plus its radius above the table, and the held cylinder LAG above the table and clear of the
# cube; every step within FINE_AROUND steps of a gripper change is simulated.
COARSE = 8
# The objects are placed at their resting height and settle for a few steps (the cylinder moved by up
# to 10 um over its first 45 steps, and by under 0.01 um after them); they are simulated awake for
# SETTLE_STEPS steps, so that sleep freezes the cylinder where the full simulation leaves it resting.
SETTLE_STEPS = 96
FINE_AROUND = 24
LAG = 0.012               # m


def coarse_gain(kp: float) -> tuple[float, float]:
    """The coarse step's servo gain and command delay (steps) for an arm with position gain ``kp``.

    Position control closes kp of the error per step; a coarse step closes kc = 1 - (1 - kp)^COARSE
    of it, and its command is the path ``delay`` steps before the block's end, which gives the
    single steps' lag along a steady motion, (1 - kp) / kp steps behind.
    """
    kc = 1.0 - (1.0 - kp) ** COARSE
    return kc, (1.0 - kp) / kp - (1.0 - kc) * COARSE / kc


_KC, COARSE_DELAY = coarse_gain(hoap3.POSITION_GAIN)   # HOAP-3's



def _pybullet():
    """Import pybullet without its C-level 'pybullet build time' banner on stderr (the CLI's
    stderr is for one-line errors; workers would print it once each)."""
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    import os

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


class StackingWorld:
    """PyBullet scene: a fixed-base arm (HOAP-3's right arm by default), table, red cylinder, yellow cube.

    Parameters
    ----------
    situation : Situation, optional
        Initial object poses (can be changed with :meth:`reset`).
    gui : bool
        Open the PyBullet GUI instead of DIRECT mode (needs a display).
    timestep : float
        Physics step (s).
    robot : str
        The arm (one of :data:`cuebench.sim.robot.ROBOTS`; ``"hoap3"`` the paper's).
    """

    def __init__(self, situation: Situation | None = None, gui: bool = False, timestep: float = TIMESTEP,
                 robot: str = "hoap3"):
        self.arm_spec: Arm = get_arm(robot)
        p = _pybullet()
        self.p = p
        self.timestep = float(timestep)
        self.cid = p.connect(p.GUI if gui else p.DIRECT)
        self._build()
        self.situation = None
        if situation is not None:
            self.reset(situation)

    def _build(self):
        p = self.p
        c = dict(physicsClientId=self.cid)
        # Rigid objects: the table, the floor and the cube are Bullet rigid bodies (maximal
        # coordinates, its rigid-body solver); otherwise one-link multibodies like the robot, whose
        # contacts the Featherstone solver handles at two to three times the cost per step (objects
        # resting, awake or asleep). The cylinder stays a
        # multibody: the grasp constraint (a multibody fixed constraint) holds a rigid body looser.
        m = dict(useMaximalCoordinates=True, **c)
        p.setGravity(0, 0, -9.81, **c)
        p.setTimeStep(self.timestep, **c)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, **c)
        spec = self.arm_spec
        self.robot = p.loadURDF(str(spec.urdf()), list(spec.base_position), list(spec.base_orientation),
                                useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, **c)
        info = [p.getJointInfo(self.robot, j, **c) for j in range(p.getNumJoints(self.robot, **c))]
        jidx = {i[1].decode(): i[0] for i in info}
        lidx = {i[12].decode(): i[0] for i in info}
        self.arm = [jidx[n] for n in spec.joint_names]
        self.fingers = [jidx[n] for n in spec.finger_joints]
        self.hand = lidx[spec.hand_link]
        self.wraps = [lidx[n] for n in spec.wrap_links]
        self.links = list(lidx.values())
        gain = spec.position_gain
        n = spec.n_joints
        # Motor settings of single and coarse steps (_ProductionEpisode, _ReferenceEpisode).
        kc, self.coarse_delay = coarse_gain(gain)
        self.motor = dict(targetVelocities=[0.0] * n, forces=list(spec.effort), velocityGains=[spec.velocity_gain] * n)
        self.gains = {1: [gain] * n, COARSE: [kc] * n}
        for link in self.links:
            p.changeDynamics(self.robot, link, lateralFriction=FRICTION, restitution=0.0, **c)
        self._build_objects(m)

    def _build_objects(self, m: dict) -> None:
        """The table, floor, cylinder and cube (created after the robot, in this order)."""
        p = self.p
        c = dict(physicsClientId=self.cid)
        tbl_half = [0.2, 0.3, 0.01]
        self.table = p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_BOX, halfExtents=tbl_half, **c),
            p.createVisualShape(p.GEOM_BOX, halfExtents=tbl_half, rgbaColor=[0.55, 0.4, 0.28, 1], **c),
            basePosition=[0.22, -0.05, TABLE_Z - tbl_half[2]], **m)
        floor_half = [2, 2, 0.05]
        self.floor = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=floor_half, **c),
                                       basePosition=[0, 0, -0.6], **m)
        self.cylinder = p.createMultiBody(
            CYL_MASS, p.createCollisionShape(p.GEOM_CYLINDER, radius=CYL_RADIUS, height=CYL_HEIGHT, **c),
            p.createVisualShape(p.GEOM_CYLINDER, radius=CYL_RADIUS, length=CYL_HEIGHT, rgbaColor=[0.85, 0.1, 0.1, 1], **c),
            basePosition=[0.15, -0.1, cylinder_z()], **c)
        h = CUBE_SIZE / 2
        self.cube = p.createMultiBody(
            CUBE_MASS, p.createCollisionShape(p.GEOM_BOX, halfExtents=[h, h, h], **c),
            p.createVisualShape(p.GEOM_BOX, halfExtents=[h, h, h], rgbaColor=[0.95, 0.8, 0.1, 1], **c),
            basePosition=[0.15, -0.2, cube_z()], **m)
        for body in (self.table, self.cylinder, self.cube):
            p.changeDynamics(body, -1, lateralFriction=FRICTION, restitution=0.0, rollingFriction=ROLLING_FRICTION,
                             spinningFriction=ROLLING_FRICTION, **c)
        # Friction anchors (positional friction correction) on the rigid-body cube: without them a
        # cube resting on the level table crept at a constant speed of up to 0.08 mm/s in some poses
        # (Bullet's velocity-level friction lets the position drift), which no resting object does.
        p.changeDynamics(self.cube, -1, frictionAnchor=1, **c)
        # The hand, finger and forearm wrap the cylinder when grasping; their contact is the grasp constraint.
        for link in self.wraps:
            p.setCollisionFilterPair(self.robot, self.cylinder, link, -1, 0, **c)
        self._grasp = None
        self._dirty = False

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, situation: Situation, q0=None) -> None:
        """Place the objects for ``situation`` and the arm at ``q0`` (n_joints,) (default: its rest pose)."""
        p, c = self.p, dict(physicsClientId=self.cid)
        # Overlapping objects, or objects off the reachable table area, are errors; any layout that
        # leaves the task possible is allowed (a learner may be tested on unusual situations).
        check_situation(situation, min_distance=NO_OVERLAP)
        self._release()
        if self._dirty:
            # Rebuild the objects after an episode (the robot's joint states are reset below): their
            # contact manifolds go with them, the robot keeps none of its own (no self-collision),
            # and new bodies come after the robot in the same order, so an episode's outcome equals
            # a fresh client's to the bit (tested) without reloading the URDF (the slow part of a reset).
            for body in (self.cube, self.cylinder, self.floor, self.table):
                p.removeBody(body, **c)
            self._build_objects(dict(useMaximalCoordinates=True, **c))
        self.situation = situation
        spec = self.arm_spec
        q0 = np.array(spec.rest_pose) if q0 is None else q0
        for j, v in zip(self.arm, q0):
            p.resetJointState(self.robot, j, float(v), 0.0, **c)
        for j, v in zip(self.fingers, spec.finger_open):
            p.resetJointState(self.robot, j, float(v), 0.0, **c)
        self.set_gripper(closed=False)
        for body, pos, yaw in ((self.cylinder, situation.cylinder, situation.cylinder_yaw),
                               (self.cube, situation.cube, situation.cube_yaw)):
            p.resetBasePositionAndOrientation(body, pos.tolist(), p.getQuaternionFromEuler([0, 0, yaw]), **c)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], **c)

    def set_gripper(self, closed: bool) -> None:
        """Drive the fingers to their closed or open targets (position control, the arm's finger force)."""
        p, spec = self.p, self.arm_spec
        for j, v in zip(self.fingers, spec.finger_closed if closed else spec.finger_open):
            p.setJointMotorControl2(self.robot, j, p.POSITION_CONTROL, float(v), force=spec.finger_force,
                                    physicsClientId=self.cid)

    def hand_pose(self):
        """Hand link centre-of-mass frame: position (3,), quaternion (4,) (the constraint's parent frame)."""
        s = self.p.getLinkState(self.robot, self.hand, computeForwardKinematics=True, physicsClientId=self.cid)
        return s[0], s[1]

    def hand_point(self) -> np.ndarray:
        s = self.p.getLinkState(self.robot, self.hand, computeForwardKinematics=True, physicsClientId=self.cid)
        return np.array(s[4])

    def joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self.p.getJointStates(self.robot, self.arm, physicsClientId=self.cid)])

    def _try_grasp(self) -> float:
        p, c = self.p, dict(physicsClientId=self.cid)
        cyl_pos, cyl_orn = p.getBasePositionAndOrientation(self.cylinder, **c)
        err = float(np.linalg.norm(self.hand_point() - np.array(cyl_pos)))
        if err > GRASP_TOL:
            return err
        hp, ho = self.hand_pose()
        yaw = p.getEulerFromQuaternion(cyl_orn)[2]
        q_up = p.getQuaternionFromEuler([0, 0, yaw])
        r_local = p.multiplyTransforms(*p.invertTransform(hp, ho), cyl_pos, q_up)[0]  # cylinder centre, hand frame
        for link in self.links:
            p.setCollisionFilterPair(self.robot, self.cylinder, link, -1, 0, **c)
        cpos, corn = self._child_frame(hp, ho, r_local, q_up)
        cid = p.createConstraint(self.robot, self.hand, self.cylinder, -1, p.JOINT_FIXED, [0, 0, 0],
                                 parentFramePosition=[0, 0, 0], childFramePosition=cpos,
                                 parentFrameOrientation=[0, 0, 0, 1], childFrameOrientation=corn, **c)
        p.changeConstraint(cid, maxForce=GRASP_FORCE, **c)
        self._grasp = (cid, r_local, q_up)
        return err

    def _child_frame(self, hp, ho, r_local, q_up):
        # Cylinder kept upright at its grasp yaw, centre at the hand-fixed point r_local: child frame = T_cyl^-1 T_hand.
        p = self.p
        cyl_pos = p.multiplyTransforms(hp, ho, r_local, [0, 0, 0, 1])[0]
        return p.multiplyTransforms(*p.invertTransform(cyl_pos, q_up), hp, ho)

    def _update_grasp(self):
        cid, r_local, q_up = self._grasp
        cpos, corn = self._child_frame(*self.hand_pose(), r_local, q_up)
        self.p.changeConstraint(cid, jointChildPivot=cpos, jointChildFrameOrientation=corn, maxForce=GRASP_FORCE,
                                physicsClientId=self.cid)

    def _release(self):
        if self._grasp is not None:
            p, c = self.p, dict(physicsClientId=self.cid)
            p.removeConstraint(self._grasp[0], **c)
            for link in self.links:
                if link not in self.wraps:
                    p.setCollisionFilterPair(self.robot, self.cylinder, link, -1, 1, **c)
            self._grasp = None

    def run_episode(self, q, gripper, dt: float, situation: Situation | None = None, *, settle: float = SETTLE,
                    frames_dir=None, gif=None, frame_every: float = 0.1, size=(320, 240),
                    stop_on_miss: bool = True, reference: bool = False) -> Outcome:
        """Execute a joint trajectory with a gripper command, then check the stacking.

        Parameters
        ----------
        q : ndarray of shape (n, n_joints)
            Joint angles (rad) at times ``0, dt, ..., (n-1) dt``, inside the arm's ranges; the arm
            starts at ``q[0]``. Position control follows the linear interpolation at the physics rate.
        gripper : ndarray of shape (n,)
            Gripper command, 0 open .. 1 closed. Rising through 0.5 tries the grasp (it takes only if the
            hand point is within GRASP_TOL of the cylinder centre); falling through 0.5 releases.
        dt : float
            Sample period of ``q`` and ``gripper`` (s).
        situation : Situation, optional
            Reset the objects to it first (default: the current one).
        settle : float
            Seconds holding the last command before the success check.
        frames_dir, gif : path, optional
            Write PNG frames (every ``frame_every`` s) into ``frames_dir`` and/or an animated GIF.
        stop_on_miss : bool
            End the episode when the grasp attempt does not take (``stopped="missed the grasp"``):
            the gripper tries once, so the cylinder stays on the table and cannot end on the cube.
            The final poses, ``tracking_error`` and ``sim_time`` are then those at the miss. Ignored
            when rendering (the animation shows the whole motion). False simulates every episode
            to the end.
        reference : bool
            Simulate the reference episode (:class:`_ReferenceEpisode`: every body awake at every
            physics step, to the end of the trajectory and the settling), which the tests compare
            the production episode with. By default (False), the production episode
            (:class:`_ProductionEpisode`): after SETTLE_STEPS steps the cylinder sleeps while it
            rests untouched (Bullet's deactivation: not simulated; woken for good at the grasp, at
            the release, or the step anything moves it; the cube stays awake); holding the cylinder
            before the release, where the commanded arm keeps
            ARM_CLEARANCE from the cube and LAG above the table, and the held cylinder
            LAG above the table and clear of the cube, over a block of COARSE steps and
            FINE_AROUND steps after it, away from gripper changes and while the cube rests untouched,
            Bullet takes one step of COARSE timesteps, its servo gain and command matched to the
            single steps'; and after the release the episode ends once both objects have been at
            rest for ``REST_TIME`` while the rest of the commanded arm path passes at least the
            arm's clearance (HOAP-3's ``ARM_CLEARANCE``) from them (``stopped="at rest"``; the final poses are those at that
            moment, ``tracking_error`` covers the trajectory up to it). Rendering simulates to the
            end either way. Success agrees on >= 99% of a fixed set of situations (tested).

        Returns
        -------
        Outcome
        """
        t_wall = time.perf_counter()
        Qc, Gc, n_run = self._commands(q, gripper, dt, situation, settle)
        every = max(1, int(round(frame_every / self.timestep))) if (frames_dir or gif) else 0
        if reference:
            ep = _ReferenceEpisode(self, Qc, Gc, n_run)
        else:
            ep = _ProductionEpisode(self, Qc, Gc, n_run, stop_at_rest=not every)
        images = ep.simulate(stop_on_miss=stop_on_miss and not every, every=every, size=size)
        out = self._check()
        if ep.stopped == "missed the grasp":  # the cylinder was never lifted: the stacking check cannot pass
            out["success"] = False
        out.update(grasped=ep.grasped, grasp_error=ep.grasp_error, drop_error=ep.drop_error,
                   sim_time=ep.n_done * self.timestep, tracking_error=ep.track_err, stopped=ep.stopped)
        frames = self._write_frames(images, frames_dir) if frames_dir else []
        if gif:
            frames.append(self._write_gif(images, gif, frame_every))
        self._release()
        return Outcome(**out, frames=frames, wall_time=time.perf_counter() - t_wall)

    def _commands(self, q, gripper, dt, situation, settle):
        """Check an episode's commands, reset the scene and resample them at the physics rate.

        Returns the joint targets (n_all, n_joints), the gripper closed flags (n_all,) and the number of
        steps of the trajectory proper (the rest holds its last command while settling).
        """
        q = self.arm_spec.check_joints(q, "q")
        n = q.shape[0]
        if n < 2:
            raise CuebenchError("q: need at least 2 samples")
        g = check_probability(as_float_array(gripper, "gripper", shape=(n,)), "gripper")
        dt = float(as_float_array(dt, "dt", ndim=0))
        if not dt > 0:
            raise CuebenchError(f"dt: must be positive, got {dt}")
        speed = np.abs(np.diff(q, axis=0)).max() / dt
        if speed > self.arm_spec.velocity:
            raise CuebenchError(f"q: joint speed {speed:.2f} rad/s exceeds the servo limit {self.arm_spec.velocity} rad/s")
        if situation is None and self.situation is None:
            raise CuebenchError("situation: the world has no situation; pass one")
        self.reset(self.situation if situation is None else situation, q[0])
        self._dirty = True
        T = (n - 1) * dt
        n_run = int(np.ceil(T / self.timestep)) + 1
        n_all = n_run + int(np.ceil(settle / self.timestep))
        ts = np.minimum(np.arange(n_all) * self.timestep, T)
        src = np.arange(n) * dt
        Qc = np.stack([np.interp(ts, src, q[:, j]) for j in range(q.shape[1])], -1)
        return Qc, np.interp(ts, src, g) >= 0.5, n_run

    def _set_sleeping(self, body, asleep: bool) -> None:
        # Sleeping is enabled only to put a resting body to sleep; a woken body never falls asleep
        # again (Bullet would freeze a slowly sliding body after 2 s under 0.2 m/s).
        p = self.p
        state = (p.ACTIVATION_STATE_ENABLE_SLEEPING | p.ACTIVATION_STATE_SLEEP if asleep
                 else p.ACTIVATION_STATE_WAKE_UP | p.ACTIVATION_STATE_DISABLE_SLEEPING)
        p.changeDynamics(body, -1, activationState=state, physicsClientId=self.cid)

    def _check(self) -> dict:
        p, c = self.p, dict(physicsClientId=self.cid)
        cp, co = p.getBasePositionAndOrientation(self.cylinder, **c)
        bp, bo = p.getBasePositionAndOrientation(self.cube, **c)
        cp, bp = np.array(cp), np.array(bp)
        axis = np.array(p.getMatrixFromQuaternion(co)).reshape(3, 3)[:, 2]
        tilt = float(np.degrees(np.arccos(np.clip(abs(axis[2]), -1, 1))))
        v = float(np.linalg.norm(p.getBaseVelocity(self.cylinder, **c)[0]))
        # Offset in the cube's frame: inside the half-width along both of its horizontal axes.
        Rb = np.array(p.getMatrixFromQuaternion(bo)).reshape(3, 3)
        off = Rb.T @ (cp - bp)
        bottom = cp[2] - CYL_HEIGHT / 2
        top = bp[2] + CUBE_SIZE / 2
        checks = dict(
            cube_contact=len(p.getContactPoints(self.cylinder, self.cube, **c)) > 0,
            no_table_contact=len(p.getContactPoints(self.cylinder, self.table, **c)) == 0,
            on_top=abs(bottom - top) < 0.005,
            centred=bool(np.all(np.abs(off[:2]) < CUBE_SIZE / 2)),
            upright=tilt < 10.0,
            at_rest=v < 0.01,
        )
        yaw = p.getEulerFromQuaternion(co)[2]
        return dict(success=bool(all(checks.values())), final_cylinder=cp, final_cylinder_yaw=float(yaw),
                    final_cube=bp, cylinder_tilt=tilt, cylinder_speed=v, checks=checks)

    # -- rendering -------------------------------------------------------------------------------
    def render(self, size=(320, 240)) -> np.ndarray:
        """One RGB frame (h, w, 3) uint8 from a fixed camera in front of the robot, on its right (TinyRenderer, headless)."""
        p = self.p
        w, h = int(size[0]), int(size[1])
        view = p.computeViewMatrix(cameraEyePosition=[0.45, -0.5, 0.35], cameraTargetPosition=[0.08, -0.1, 0.03],
                                   cameraUpVector=[0, 0, 1])
        proj = p.computeProjectionMatrixFOV(fov=45, aspect=w / h, nearVal=0.05, farVal=3.0)
        img = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=self.cid)[2]
        return np.asarray(img, np.uint8).reshape(h, w, 4)[:, :, :3]

    @staticmethod
    def _write_frames(images, frames_dir) -> list:
        import imageio.v2 as imageio

        d = Path(frames_dir)
        d.mkdir(parents=True, exist_ok=True)
        paths = []
        for i, img in enumerate(images):
            path = d / f"frame_{i:04d}.png"
            with atomic_path(path, suffix=".png") as tmp:
                imageio.imwrite(tmp, img, format="png")
            paths.append(path)
        return paths

    @staticmethod
    def _write_gif(images, gif, frame_every) -> Path:
        import imageio.v2 as imageio

        with atomic_path(gif, suffix=".gif") as tmp:
            imageio.mimsave(tmp, images, format="gif", duration=frame_every, loop=0)
        return Path(gif)

    def close(self):
        if self.cid is not None:
            self.p.disconnect(self.cid)
            self.cid = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


def _moving(lin, ang) -> bool:
    """Whether a body's velocity (lin, ang: 3-tuples) exceeds REST_SPEED or REST_SPIN."""
    return (lin[0] * lin[0] + lin[1] * lin[1] + lin[2] * lin[2] >= REST_SPEED * REST_SPEED
            or ang[0] * ang[0] + ang[1] * ang[1] + ang[2] * ang[2] >= REST_SPIN * REST_SPIN)


def _segment_distance(point, a, b) -> np.ndarray:
    """Distance from ``point`` (3,) to the segments ``a``-``b`` (rows of (m, 3); ``a`` may be one (3,))."""
    ab = b - a
    t = np.clip(((point - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - point, axis=-1)


class _Episode:
    """The running record of one episode and the steps its two physics loops share
    (:meth:`StackingWorld.run_episode`): :class:`_ProductionEpisode` and :class:`_ReferenceEpisode`."""

    def __init__(self, world: StackingWorld, Qc, Gc, n_run: int, *, stop_at_rest: bool):
        self.w, self.Qc, self.Gc, self.n_run = world, Qc, Gc, n_run
        self.stop_at_rest = stop_at_rest
        self.grasp_error = self.drop_error = np.nan
        self.grasped, self.track_err, self.stopped, self.n_done = False, 0.0, "", len(Qc)
        self.resting: list = []   # objects resting untouched since the settling steps (the cylinder asleep)
        self.released = None      # step of the release
        self.rest_since = None    # first step of the current run of at-rest checks after the release
        self._path = None         # commanded elbow and hand positions from the release on

    def _gripper(self, i: int, closed: bool) -> bool:
        """Move the finger; try the grasp at the first closing, release at an opening. True if the grasp missed."""
        w, p = self.w, self.w.p
        c = dict(physicsClientId=w.cid)
        w.set_gripper(closed)
        if closed and w._grasp is None and np.isnan(self.grasp_error):
            self.grasp_error = w._try_grasp()
            self.grasped = self.grasped or w._grasp is not None
            if self.grasped and w.cylinder in self.resting:
                self._wake(w.cylinder)
            return not self.grasped
        if not closed and w._grasp is not None:
            cp = np.array(p.getBasePositionAndOrientation(w.cylinder, **c)[0])
            bp = np.array(p.getBasePositionAndOrientation(w.cube, **c)[0])
            self.drop_error = float(np.linalg.norm(cp[:2] - bp[:2]))
            w._release()
            self.released = i
            for body in list(self.resting):
                self._wake(body)
        return False

    def _wake(self, body) -> None:
        """``body`` no longer rests untouched: awake for good (only the cylinder sleeps)."""
        if body == self.w.cylinder:
            self.w._set_sleeping(body, False)
        self.resting.remove(body)

    def _wake_moved(self) -> None:
        # A sleeping body is solved whenever a moving body's bounding box overlaps its own (one
        # island), and freezes again once they part: a body pushed faster than the rest speeds
        # stays awake from then on, so it can slide or fall on as it would have (and the resting
        # cube, awake, is no longer untouched: the coarse steps end).
        p, cid = self.w.p, self.w.cid
        for body in list(self.resting):
            lin, ang = p.getBaseVelocity(body, physicsClientId=cid)
            if _moving(lin, ang):
                self._wake(body)

    def _at_rest(self, i: int) -> bool:
        """Both objects at rest for REST_TIME, and the arm either at rest holding its last command or
        passing clear of them for the rest of its path: nothing can move them any more."""
        w, p = self.w, self.w.p
        for body in (w.cylinder, w.cube):
            lin, ang = p.getBaseVelocity(body, physicsClientId=w.cid)
            if _moving(lin, ang):
                self.rest_since = None
                return False
        if self.rest_since is None:
            self.rest_since = i
        if (i - self.rest_since) * w.timestep < REST_TIME:
            return False
        if i >= self.n_run:
            speeds = [s[1] for s in p.getJointStates(w.robot, w.arm, physicsClientId=w.cid)]
            if max(abs(v) for v in speeds) < REST_SPIN:
                return True
        return self._arm_clear(i)

    def _arm_clear(self, i: int) -> bool:
        """Whether the arm keeps ARM_CLEARANCE from both object centres, at its measured pose now and
        along its commanded path from step ``i`` to the end. Only the upper arm can touch the
        released cylinder (the hand, finger and forearm never collide with it); anything can touch
        the cube."""
        w, spec = self.w, self.w.arm_spec
        if self._path is None:
            self._path = spec.capsules(self.Qc[self.released:self.n_run])
        path = self._path
        k = min(i - self.released, len(path.hand) - 1)
        now = spec.capsules(w.joint_positions()[None])
        # Each moving segment end: the measured one, then the commanded path from step i on.
        segments = [tuple(e if np.ndim(e) == 1 else np.vstack([n, e[k:]]) for e, n in zip(seg, seg_now))
                    for seg, seg_now in zip(path.segments, now.segments)]
        pos = {b: np.array(w.p.getBasePositionAndOrientation(b, physicsClientId=w.cid)[0]) for b in (w.cylinder, w.cube)}
        if min(_segment_distance(pos[w.cylinder], a, b).min()
               for (a, b), wraps in zip(segments, path.wraps) if not wraps) < spec.clearance:
            return False
        return min(_segment_distance(pos[w.cube], a, b).min() for a, b in segments) >= spec.clearance

    def _hold(self, grasp) -> None:
        """Move the grasp constraint with the hand: :meth:`StackingWorld._update_grasp` in fewer calls.

        Child frame T_cyl^-1 T_hand with T_cyl = (hand + R_hand r_local, q_up): position
        -R_up^-1 R_hand r_local, orientation q_up^-1 q_hand (``grasp`` = constraint, r_local, q_up^-1).
        """
        w, p = self.w, self.w.p
        ho = p.getLinkState(w.robot, w.hand, computeForwardKinematics=True, physicsClientId=w.cid)[1]
        r = p.multiplyTransforms(_ORIGIN, ho, grasp[1], (0.0, 0.0, 0.0, 1.0))[0]
        cpos, corn = p.multiplyTransforms(_ORIGIN, grasp[2], (-r[0], -r[1], -r[2]), ho)
        p.changeConstraint(grasp[0], jointChildPivot=cpos, jointChildFrameOrientation=corn, maxForce=GRASP_FORCE,
                           physicsClientId=w.cid)

class _ReferenceEpisode(_Episode):
    """The reference episode (``run_episode(reference=True)``): every body awake and every
    physics step simulated, each with its command sent and the grasp frame updated (:meth:`_hold`,
    as in production), to the end of the trajectory and the settling.

    It is the episode the physics specifies, without the production path's shortcuts (sleep,
    coarse steps, the end at rest, commands sent only when they change); it remains so that the tests can
    hold the production episode to it (``tests/test_episode_shortcuts.py``, ``tests/test_world.py``).
    """

    def __init__(self, world: StackingWorld, Qc, Gc, n_run: int):
        super().__init__(world, Qc, Gc, n_run, stop_at_rest=False)

    def simulate(self, *, stop_on_miss: bool, every: int, size) -> list:
        """Run the steps; returns the rendered images (every ``every`` steps, none if 0)."""
        w, p, Qc = self.w, self.w.p, self.Qc
        c = dict(physicsClientId=w.cid)
        targets = Qc.tolist()
        motor = dict(positionGains=w.gains[1], **w.motor, **c)
        closed, images, grasp = False, [], None
        for i in range(len(Qc)):
            p.setJointMotorControlArray(w.robot, w.arm, p.POSITION_CONTROL, targetPositions=targets[i], **motor)
            if self.Gc[i] != closed:
                closed = bool(self.Gc[i])
                if self._gripper(i, closed) and stop_on_miss:
                    self.stopped, self.n_done = "missed the grasp", i
                    break
                grasp = None if w._grasp is None else (w._grasp[0], w._grasp[1], _conjugate(w._grasp[2]))
            if grasp is not None:
                self._hold(grasp)
            p.stepSimulation(**c)
            if i % 8 == 0 and i < self.n_run:
                self.track_err = max(self.track_err, float(np.abs(w.joint_positions() - Qc[i]).max()))
            if every and i % every == 0:
                images.append(w.render(size))
        return images


def _clear_steps(f, clearance: float, cube, offset) -> np.ndarray:
    """Per physics step, whether the commanded arm, and the cylinder it holds, touch nothing.

    ``f``: the arm's :class:`cuebench.sim.robot.arm.Capsules` along the commanded joints (n
    steps): every segment at least ``clearance`` from the ``cube`` centre, every segment's
    moving ends above the table by its radius plus LAG, and the held cylinder, upright at
    ``offset`` (3,) from the hand point in the hand frame (``hand_rot``), with its bottom LAG
    above the table and either LAG above the cube top or horizontally clear of the cube by LAG.
    """
    ok = np.ones(len(f.hand), bool)
    for (a, b), radius in zip(f.segments, f.radii):
        ok &= _segment_distance(cube, a, b) >= clearance
        ok &= np.min([e[:, 2] for e in (a, b) if np.ndim(e) == 2], axis=0) >= TABLE_Z + radius + LAG
    hand = f.hand
    centre = hand + np.einsum("nij,j->ni", f.hand_rot, offset)
    bottom = centre[:, 2] - CYL_HEIGHT / 2
    above_cube = bottom >= cube[2] + CUBE_SIZE / 2 + LAG
    beside_cube = np.linalg.norm(centre[:, :2] - cube[:2], axis=1) >= CYL_RADIUS + CUBE_SIZE / np.sqrt(2) + LAG
    return ok & (bottom >= TABLE_Z + LAG) & (above_cube | beside_cube)


class _ProductionEpisode(_Episode):
    """The production episode (:meth:`StackingWorld.run_episode`'s default).

    After SETTLE_STEPS steps the resting cylinder sleeps until something moves it (the objects'
    velocities polled every ``REST_EVERY`` steps: a body moved by the arm is solved by Bullet from
    the first step anyway, the poll only decides when it may no longer fall asleep). The cube stays
    awake: a sleeping cube joined the island of the arm or the held cylinder whenever their
    bounding boxes overlapped, and each such wake-up (a step without gravity's velocity) moved it
    by about 1 um, which a push later turned into drops several mm (up to 25 mm) off the full
    simulation's. A command equal to the previous one
    is not sent again; with ``stop_at_rest``, the episode ends once, after the release, nothing can
    move the objects any more (:meth:`_Episode._at_rest`).

    Holding the cylinder before the release, where the commanded arm and the held cylinder keep
    clear of the cube and the table (:func:`_clear_steps`) over a block of COARSE steps and
    FINE_AROUND steps after it, no gripper change lies within FINE_AROUND steps and the cube still
    rests untouched,
    Bullet takes one step of COARSE timesteps, with the servo gain that closes the fraction of the
    tracking error COARSE single steps close (``_KC``) and the command COARSE_DELAY steps before
    the block's end. Grasp, release, contacts and settling run at the physics rate.
    """

    def _coarse_starts(self, offset) -> list:
        """Per step, whether a coarse block may start there (only at multiples of COARSE): over its
        COARSE steps the arm and the cylinder it holds at ``offset`` touch nothing, all from the
        grasp to the next gripper change, none within FINE_AROUND steps of a change."""
        K, n, g = COARSE, len(self.Qc), self.Gc
        w, c = self.w, dict(physicsClientId=self.w.cid)
        changes = [int(x) for x in np.flatnonzero(np.diff(np.r_[False, g].astype(np.int8)))]
        lo, hi = changes[0] + FINE_AROUND, (changes[1] if len(changes) > 1 else n)
        hi = min(hi - FINE_AROUND, self.n_run)
        lo = -(-lo // K) * K                          # blocks start at multiples of K
        starts = [None] * n
        if hi - lo < K:
            return starts
        cube = np.array(w.p.getBasePositionAndOrientation(w.cube, **c)[0])
        # Clear over the block and FINE_AROUND steps after it: the arm's small lead or lag after
        # coarse steps dies out (by (1 - kp)^FINE_AROUND) before anything can touch.
        ahead = min(hi + FINE_AROUND, n)
        clear = _clear_steps(w.arm_spec.capsules(self.Qc[lo:ahead]), w.arm_spec.clearance, cube, offset)
        clear = np.r_[clear, np.ones(hi + FINE_AROUND - ahead, bool)]
        m = (hi - lo) // K
        window = np.lib.stride_tricks.sliding_window_view(clear, K + FINE_AROUND)[:m * K:K]
        first = lo + K * np.flatnonzero(window.all(axis=1))
        # The command aimed at: the path COARSE_DELAY steps before the block's last step, so that
        # along a steady motion the arm lags its command as much as with single steps.
        t = first + K - 1 - w.coarse_delay
        a = (t - np.floor(t))[:, None]
        aim = (1 - a) * self.Qc[np.floor(t).astype(int)] + a * self.Qc[np.floor(t).astype(int) + 1]
        for i, q in zip(first.tolist(), aim.tolist()):
            starts[i] = q
        return starts

    def simulate(self, *, stop_on_miss: bool, every: int, size) -> list:
        w = self.w
        try:
            return self._steps(stop_on_miss, every, size)
        finally:   # the world's timestep as it was, whatever happened
            w.p.setTimeStep(w.timestep, physicsClientId=w.cid)

    def _steps(self, stop_on_miss: bool, every: int, size) -> list:
        w, p, Qc, K = self.w, self.w.p, self.Qc, COARSE
        cid, robot, arm = w.cid, w.robot, w.arm
        targets, gc = Qc.tolist(), self.Gc.tolist()
        # No coarse steps before the grasp: the resting cube, awake, takes them too, and a cube
        # integrated over COARSE timesteps rests a little differently; before the grasp, where the
        # blocks are longest, that moved drops by up to 10 mm. While holding, the blocks are fewer
        # and the agreement holds (tests/test_episode_shortcuts.py).
        starts = [None] * len(targets)
        control, step, joint_states = p.setJointMotorControlArray, p.stepSimulation, p.getJointStates
        mode, motor, gains = p.POSITION_CONTROL, w.motor, w.gains
        closed, images, grasp, k_now, sent = False, [], None, 1, None
        stop_at_rest, n_run, n, i = self.stop_at_rest, self.n_run, len(targets), 0
        # The clearance assumes the objects where they rest: an object woken by a touch (or a
        # cube woken before the grasp) ends the coarse blocks.
        quiet = [w.cylinder, w.cube]
        while i < n:
            if i == SETTLE_STEPS:
                self._fall_asleep()
            k = K if starts[i] is not None and all(b in self.resting for b in quiet) else 1
            j = i + k - 1                              # the block's last step
            if k != k_now:
                p.setTimeStep(k * w.timestep, physicsClientId=cid)
                k_now, sent = k, None
            aim = starts[i] if k > 1 else targets[i]
            if sent != aim:
                control(robot, arm, mode, targetPositions=aim, positionGains=gains[k], **motor, physicsClientId=cid)
                sent = aim
            if gc[i] != closed:
                closed = gc[i]
                if self._gripper(i, closed) and stop_on_miss:
                    self.stopped, self.n_done = "missed the grasp", i
                    break
                grasp = None if w._grasp is None else (w._grasp[0], w._grasp[1], _conjugate(w._grasp[2]))
                # From here: coarse blocks while holding (the cylinder's offset now known), or none.
                starts = self._coarse_starts(self._held_offset()) if grasp is not None else [None] * n
                quiet = [w.cube]
            if grasp is not None:
                self._hold(grasp)
            step(physicsClientId=cid)
            if self.resting and (k > 1 or j % REST_EVERY == 0 and j >= 1):
                self._wake_moved()
            if j < n_run and (j // 8 != (i - 1) // 8 or i == 0):
                now, target = joint_states(robot, arm, physicsClientId=cid), targets[j]
                self.track_err = max(self.track_err, *(abs(s[0] - v) for s, v in zip(now, target)))
            if every and (j // every != (i - 1) // every or i == 0):
                images.append(w.render(size))
            if self.released is not None and stop_at_rest and j % REST_EVERY == 0 and self._at_rest(j):
                self.stopped, self.n_done = "at rest", j + 1
                break
            i = j + 1
        return images

    def _fall_asleep(self) -> None:
        """After the settling steps, mark the objects resting untouched (neither held, nor released,
        nor moving; one that moves is simulated to the end) and put the resting cylinder to sleep."""
        w = self.w
        if self.released is not None:
            return
        for body in (w.cylinder, w.cube):
            if body == w.cylinder and w._grasp is not None:
                continue
            if not _moving(*w.p.getBaseVelocity(body, physicsClientId=w.cid)):
                if body == w.cylinder:
                    w._set_sleeping(body, True)
                self.resting.append(body)

    def _held_offset(self) -> np.ndarray:
        """The held cylinder's centre from the hand point in the hand frame (3,), as measured now."""
        w = self.w
        f = w.arm_spec.capsules(w.joint_positions()[None])
        cyl = np.array(w.p.getBasePositionAndOrientation(w.cylinder, physicsClientId=w.cid)[0])
        return f.hand_rot[0].T @ (cyl - f.hand[0])


def _conjugate(q) -> tuple:
    return (-q[0], -q[1], -q[2], q[3])
