"""The robot interface: what the stacking world and reproduction need from an arm.

Every arm (:mod:`cuebench.sim.robot.hoap3_arm`, the paper's HOAP-3 and the default;
:mod:`cuebench.sim.robot.panda`, the Franka Panda of ``pybullet_data``; by name in
:mod:`cuebench.sim.robot.arms`) implements :class:`Arm`: its URDF and where it stands in the world frame (robot base of HOAP-3's
waist, x forward, y left, z up, m), its joints and their ranges, forward kinematics of
the hand point, IK along a fused hand path, the gripper, the servo gains, and the
capsules the world checks for clearance. The skill is learned in task space (object
frames), so any arm reproduces it through its own IK.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError


@dataclass(frozen=True)
class Capsules:
    """An arm's collision envelope along configurations (n of them), for the world's clearance checks.

    ``segments``: pairs (a, b) of segment ends, each (n, 3) or (3,) for a fixed point; ``radii``:
    the envelope's radius about each segment (m); ``wraps``: whether the segment is part of the
    hand that wraps the grasped cylinder (never collides with it); ``hand`` (n, 3) hand points;
    ``hand_rot`` (n, 3, 3) the frame the held cylinder is fixed in.
    """

    segments: tuple
    radii: tuple
    wraps: tuple
    hand: np.ndarray
    hand_rot: np.ndarray


class Arm(ABC):
    """One arm of the stacking world. Attributes are class constants; methods take radians and metres."""

    name: str
    #: The arm's name in messages ("HOAP-3").
    title: str
    #: Joint names (n_joints,) in the URDF, in the order of every joint vector.
    joint_names: tuple
    #: Joint ranges (n_joints, 2), rad.
    joint_limits: np.ndarray
    #: Largest joint speed a trajectory may command (rad/s) and the servos' rate limit.
    velocity: float
    #: Position-control gain kp (fraction of the error closed per physics step), velocity gain, force (N m).
    position_gain: float
    velocity_gain: float
    effort: tuple
    #: Link whose URDF frame is the hand point; finger joints, their open/closed targets and force (N).
    hand_link: str
    finger_joints: tuple
    finger_open: tuple
    finger_closed: tuple
    finger_force: float
    #: Links that wrap the grasped cylinder (their contacts with it are the grasp constraint).
    wrap_links: tuple
    #: Base pose in the world: position (3,) and quaternion (4,), scalar last.
    base_position: tuple
    base_orientation: tuple
    #: Configuration the arm rests in before an episode's trajectory is known.
    rest_pose: tuple
    #: Distance (m) from an object centre the envelope keeps for a step to count as clear.
    clearance: float

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @abstractmethod
    def urdf(self) -> Path:
        """Path of the arm's URDF."""

    @abstractmethod
    def forward(self, Q) -> np.ndarray:
        """Hand points (n, 3) in the world frame of configurations ``Q`` (n, n_joints)."""

    @abstractmethod
    def capsules(self, Q) -> Capsules:
        """The collision envelope of configurations ``Q`` (n, n_joints) (:class:`Capsules`)."""

    @abstractmethod
    def solve(self, target, channels: dict, cov=None, ik_method: str = "geometric", joints=None):
        """IK along a fused hand path.

        Parameters
        ----------
        target : ndarray of shape (T, 3)
            Hand targets in the world frame (m).
        channels : dict
            The skill's robot channels (``"elevation"`` (T,) rad among them).
        cov : ndarray of shape (T, 3, 3) or None
            The fused covariance of the targets (used by ``ik_method="jacobian"``).
        ik_method : str
            One of the arm's :attr:`ik_methods`.
        joints : tuple of ndarray (T, n_joints) and (T, n_joints, n_joints), or None
            A joint-space constraint: means and covariances (the GMR of demonstrated joint angles).

        Returns
        -------
        q : ndarray of shape (T, n_joints), inside :attr:`joint_limits`.
        reachable : bool ndarray of shape (T,)
        """

    ik_methods: tuple = ("geometric",)

    def check_joints(self, Q, name: str = "q") -> np.ndarray:
        """A joint trajectory (n, n_joints) checked: finite, inside the ranges (1e-6 rad tolerance)."""
        Q = as_float_array(Q, name, shape=(None, self.n_joints), min_rows=1)
        lo, hi = self.joint_limits[:, 0] - 1e-6, self.joint_limits[:, 1] + 1e-6
        bad = ~np.all((Q >= lo) & (Q <= hi), axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise CuebenchError(f"{name}: configuration {i} {np.degrees(Q[i]).round(1).tolist()} deg is outside the "
                                f"{self.title} joint ranges {np.degrees(self.joint_limits).round(0).tolist()}")
        return Q
