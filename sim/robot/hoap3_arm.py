"""HOAP-3's right arm behind the robot interface (:class:`cuebench.sim.robot.arm.Arm`): the paper's robot.

Its constants are in :mod:`cuebench.sim.robot.hoap3`, its kinematics in
:mod:`cuebench.sim.robot.kinematics` and its two IKs (geometric with the elbow
elevation, Jacobian/Lagrange) in :mod:`cuebench.sim.robot.ik`. The world frame is
the robot's own base frame (the waist).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import hoap3, ik, urdf_path
from cuebench.sim.robot.arm import Arm, Capsules
from cuebench.sim.robot.kinematics import JOINT_LIMITS, arm_frames, forward_batch


class Hoap3(Arm):
    """The 4-DOF HOAP-3 right arm with its one-finger gripper."""

    name = "hoap3"
    title = "HOAP-3"
    joint_names = hoap3.ARM_JOINTS
    joint_limits = JOINT_LIMITS
    velocity = hoap3.VELOCITY
    position_gain = hoap3.POSITION_GAIN
    velocity_gain = hoap3.VELOCITY_GAIN
    effort = (hoap3.EFFORT,) * 4
    hand_link = hoap3.HAND_LINK
    finger_joints = (hoap3.FINGER_JOINT,)
    finger_open = (float(np.radians(hoap3.FINGER_OPEN_DEG)),)
    finger_closed = (float(np.radians(hoap3.FINGER_CLOSED_DEG)),)
    finger_force = hoap3.FINGER_FORCE
    wrap_links = (hoap3.HAND_LINK, "finger", "elbow")   # hand, finger, forearm
    base_position = (0.0, 0.0, 0.0)
    base_orientation = (0.0, 0.0, 0.0, 1.0)
    rest_pose = hoap3.REST_POSE
    clearance = hoap3.CLEARANCE
    ik_methods = ("geometric", "jacobian")

    def urdf(self) -> Path:
        return urdf_path()

    def forward(self, Q) -> np.ndarray:
        return forward_batch(Q)

    def capsules(self, Q) -> Capsules:
        f = arm_frames(Q)
        r = hoap3.ARM_RADIUS
        return Capsules(segments=((f["shoulder"], f["elbow"]), (f["elbow"], f["hand"])), radii=(r, r),
                        wraps=(False, True), hand=f["hand"], hand_rot=f["R4"])

    def solve(self, target, channels: dict, cov=None, ik_method: str = "geometric", joints=None):
        """``geometric``: the closed form with the skill's elbow elevation channel. ``jacobian`` (the
        paper's [10]): :func:`cuebench.sim.robot.ik.track` with the task constraint weighted by the inverse
        fused covariance ``cov`` and the joint-space constraint ``joints`` (the GMR of the demonstrated
        joint angles, means and covariances) by the inverse of its covariance, started from the
        closed form's first configuration."""
        if ik_method not in self.ik_methods:
            raise CuebenchError(f"ik: must be one of {self.ik_methods}, got {ik_method!r}")
        q, ok = ik.geometric(target, channels["elevation"], strict=False)
        if ik_method == "jacobian":
            if joints is None:
                raise CuebenchError("ik: the Jacobian IK needs a joint-space constraint (joints)")
            q_mean, q_cov = joints
            q = ik.track(target, cov, q_targets=q_mean, q_weights=np.linalg.inv(q_cov), q0=q[0])
        return np.clip(q, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]), ok
