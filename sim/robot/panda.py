"""The Franka Emika Panda of ``pybullet_data`` (``franka_panda/panda.urdf``, with its gripper) behind the robot interface.

A second arm that proves the robot room: the skill is learned in task space, so the
Panda reproduces the HOAP-3 demonstrations through its own IK. Mounting: the base
stands on its own pedestal at the table's height, behind the table edge and facing
+x, so that the situations' stacking area (kept at its HOAP-3 size, see
:mod:`cuebench.sim.world.situations`) lies 0.46-0.53 m from its axis, where a
top-down grasp is comfortable. The hand point is ``panda_grasptarget`` (between the
fingertips). IK (:func:`track`): per time step, damped Gauss-Newton on the task
"hand point at the target, fingers pointing down" (position and the two tilt angles,
five rows), warm-started from the previous step; the two redundant degrees of freedom
(the hand's yaw and the elbow's self-motion) are resolved in the task's null space
toward the comfortable ready posture :data:`READY`. Kinematics: pinocchio on the URDF.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot.arm import Arm, Capsules

JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Joint ranges (rad) and speed limits (rad/s) of the URDF.
LIMITS = np.array([[-2.9671, 2.9671], [-1.8326, 1.8326], [-2.9671, 2.9671], [-3.1416, 0.0],
                   [-2.9671, 2.9671], [-0.0873, 3.8223], [-2.9671, 2.9671]])
VELOCITY = 2.175          # the slowest joints' limit (joints 1-4)
EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: Franka's "ready" posture: hand 0.31 m in front of the base, 0.59 m up, fingers down.
READY = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)
BASE_POSITION = (-0.35, -0.11, -0.03)   # m, world frame (HOAP-3's base); z = the table top
HAND_LINK = "panda_grasptarget"
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
# Open only as wide as the cylinder needs (its radius 0.015 m plus 1 cm): fully open (0.04 m per
# finger) the pads sweep 5 cm from the hand point and push a cube standing beside the cylinder.
FINGER_OPEN, FINGER_CLOSED = 0.025, 0.01   # m per finger (travel 0 .. 0.04)
FINGER_FORCE = 10.0       # N
# Collision envelope (m): links 2-6 lie within 0.07 m of the shoulder-elbow-wrist-flange chain, the
# hand and fingers within 0.11 m of the flange-grasp point segment; objects within 0.035 m of their
# centres, plus 0.012 m for tracking lag.
LINK_RADIUS, HAND_RADIUS = 0.07, 0.11
CLEARANCE = HAND_RADIUS + 0.035 + 0.012
# IK: damping (m) of the least-squares steps, null-space gain toward READY, iterations.
DAMPING = 1e-3
POSTURE_GAIN = 0.2
FIRST_ITERS, STEP_ITERS, MIN_ITERS = 300, 30, 2
TOL = 1e-5                # m (and rad of tilt); the damped posture pull leaves about 1e-6
MAX_STEP = 0.2            # rad, largest joint change per iteration


def urdf_path() -> Path:
    """``franka_panda/panda.urdf`` in the ``pybullet_data`` package (installed with PyBullet)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


@functools.lru_cache(maxsize=1)
def _pin():
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path()))
    frames = {n: model.getFrameId(n) for n in ("panda_link2", "panda_link4", "panda_link6", "panda_link8", HAND_LINK)}
    return pin, model, model.createData(), frames


def _full(q, model) -> np.ndarray:
    qq = np.zeros(model.nq)
    qq[:7] = q
    qq[7:] = FINGER_OPEN
    return qq


def _base() -> np.ndarray:
    return np.asarray(BASE_POSITION, float)


def forward_frames(Q) -> dict:
    """World positions (n, 3) of the shoulder, elbow, wrist and flange origins and the hand point, and the hand rotation (n, 3, 3)."""
    Q = as_float_array(Q, "Q", shape=(None, 7))
    pin, model, data, frames = _pin()
    out = {k: np.empty((len(Q), 3)) for k in frames}
    rot = np.empty((len(Q), 3, 3))
    for i, q in enumerate(Q):
        pin.framesForwardKinematics(model, data, _full(q, model))
        for k, fid in frames.items():
            out[k][i] = data.oMf[fid].translation + _base()
        rot[i] = data.oMf[frames[HAND_LINK]].rotation
    out["hand_rot"] = rot
    return out


def _task(q, x_t):
    """Task error (5,) and Jacobian (5, 7) at ``q``: hand position, then the tilt of the finger axis from straight down."""
    pin, model, data, frames = _pin()
    fid = frames[HAND_LINK]
    qq = _full(q, model)
    J = pin.computeFrameJacobian(model, data, qq, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, :7]
    pin.updateFramePlacements(model, data)
    m = data.oMf[fid]
    z = m.rotation[:, 2]                       # finger axis (the hand frame's z), wanted (0, 0, -1)
    # z x (0, 0, -1) = (-z_y, z_x, 0): the (small-angle) rotation taking z onto straight down.
    e = np.concatenate([x_t - (m.translation + _base()), [-z[1], z[0]]])
    return e, J[:5]


def _solve_step(q, x_t, iters: int):
    """Iterations at one time step from the warm start ``q``: until the task is met (after at least
    MIN_ITERS, so that the posture pull acts at every step) or ``iters``; returns q and the hand error (m)."""
    lo, hi = LIMITS[:, 0], LIMITS[:, 1]
    ready = np.asarray(READY)
    eye5, eye7 = np.eye(5), np.eye(7)
    for it in range(iters):
        e, J = _task(q, x_t)
        if it >= MIN_ITERS and float(np.abs(e).max()) < TOL:
            break
        J_pinv = J.T @ np.linalg.solve(J @ J.T + DAMPING ** 2 * eye5, eye5)
        # Task step, then the posture pull projected into the task's null space.
        dq = J_pinv @ e + (eye7 - J_pinv @ J) @ (POSTURE_GAIN * (ready - q))
        step = float(np.abs(dq).max())
        if step > MAX_STEP:
            dq *= MAX_STEP / step
        q = np.clip(q + dq, lo, hi)
    else:
        e = _task(q, x_t)[0]
    return q, float(np.linalg.norm(e[:3]))


def track(x_targets, q0=None):
    """IK along a hand path: joint angles (n, 7) and the remaining hand-position error (n,) (m).

    Parameters
    ----------
    x_targets : ndarray of shape (n, 3)
        Hand-point targets in the world frame (m).
    q0 : ndarray of shape (7,) or None
        Start of the first step's iterations; None: :data:`READY`.
    """
    X = as_float_array(x_targets, "x_targets", shape=(None, 3), min_rows=1)
    q = np.array(READY if q0 is None else as_float_array(q0, "q0", shape=(7,)), float)
    out, err = np.empty((len(X), 7)), np.empty(len(X))
    for t, x in enumerate(X):
        q, err[t] = _solve_step(q, x, FIRST_ITERS if t == 0 else STEP_ITERS)
        out[t] = q
    return out, err


class Panda(Arm):
    """The 7-DOF Panda with its two-finger gripper (both fingers driven alike)."""

    name = "panda"
    title = "Panda"
    joint_names = JOINTS
    joint_limits = LIMITS
    velocity = VELOCITY
    position_gain = 0.3
    velocity_gain = 1.0
    effort = EFFORT
    hand_link = HAND_LINK
    finger_joints = FINGERS
    finger_open = (FINGER_OPEN, FINGER_OPEN)
    finger_closed = (FINGER_CLOSED, FINGER_CLOSED)
    finger_force = FINGER_FORCE
    wrap_links = ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7")
    base_position = BASE_POSITION
    base_orientation = (0.0, 0.0, 0.0, 1.0)
    rest_pose = READY
    clearance = CLEARANCE
    ik_methods = ("nullspace",)

    def urdf(self) -> Path:
        return urdf_path()

    def forward(self, Q) -> np.ndarray:
        return forward_frames(Q)["panda_grasptarget"]

    def capsules(self, Q) -> Capsules:
        f = forward_frames(Q)
        chain = [f["panda_link2"], f["panda_link4"], f["panda_link6"], f["panda_link8"], f[HAND_LINK]]
        segments = tuple(zip(chain[:-1], chain[1:]))
        return Capsules(segments=segments, radii=(LINK_RADIUS,) * 3 + (HAND_RADIUS,),
                        wraps=(False, False, False, True), hand=f[HAND_LINK], hand_rot=f["hand_rot"])

    def solve(self, target, channels: dict, cov=None, ik_method: str = "nullspace", joints=None):
        if ik_method not in self.ik_methods:
            raise CuebenchError(f"ik: must be one of {self.ik_methods} for the Panda, got {ik_method!r}")
        q, err = track(target)
        return q, err < 1e-3
