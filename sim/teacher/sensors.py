"""Simulated sensors of the two demonstration modalities (Sec. II-C, Fig. 4).

* Observational: four X-Sens-like orientation sensors (torso, right upper arm,
  right lower arm, back of the head) give absolute orientations as unit
  quaternions (scalar last, x y z w, as scipy and PyBullet) at 100 Hz. Each
  reading is the true segment orientation times a small error rotation in the
  sensor frame: white noise (resolution), a smooth error of the fusion filter
  during motion, and a slowly drifting bias (both stationary, bounded as a
  magnetometer-aided filter keeps them).
  :func:`joints_from_orientations` decomposes the relative orientations into the
  HOAP-3 joint angles (the paper's "decompose the 3D absolute orientation of
  each segment into a set of joint angles"); FK then gives the hand path.
* Kinesthetic: the robot's motor encoders, 209 counts per degree (HOAP-3
  manual); :func:`encode` / :func:`decode` quantise joint angles.

Segment frames follow :func:`cuebench.sim.robot.kinematics.arm_frames`: the upper-arm sensor
turns with the torsion link (frame R3), the lower-arm sensor with the forearm
(R4), the head sensor's x axis is the gaze direction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot.hoap3 import COUNTS_PER_DEGREE  # noqa: F401  (re-exported)
from cuebench.sim.robot.kinematics import JOINT_LIMITS
from scipy.spatial.transform import Rotation

RATE = 100.0                 # Hz, orientation sensors
SEGMENTS = ("torso", "upper_arm", "lower_arm", "head")


@dataclass(frozen=True)
class OrientationNoise:
    """Error model of one orientation sensor (degrees, seconds).

    white_deg : std of the per-sample white noise per axis (the output resolution).
    dynamic_deg, dynamic_tau : std and correlation time (s) of the filter's error during motion.
    drift_deg, drift_tau : stationary std and correlation time (s) of the slowly drifting bias.

    Defaults follow an X-Sens MTx data sheet's order of magnitude: resolution 0.05 deg, static
    accuracy about 0.5 deg, dynamic accuracy about 1-2 deg RMS (here 0.5 deg per axis of fast error
    plus 0.5 deg of drift, so about 1.2 deg RMS in all).
    """

    white_deg: float = 0.05
    dynamic_deg: float = 0.5
    dynamic_tau: float = 0.3
    drift_deg: float = 0.5
    drift_tau: float = 10.0

    def scaled(self, k: float) -> "OrientationNoise":
        return OrientationNoise(self.white_deg * k, self.dynamic_deg * k, self.dynamic_tau, self.drift_deg * k,
                                self.drift_tau)


def _smooth_ou(n, rate, sd_deg, tau, rng):
    """Smooth correlated errors (n, 3) in rad: white noise through two first-order low-passes (time constant
    ``tau``), scaled to stationary std ``sd_deg``. Two poles give the error a finite rate of change, as a fusion
    filter's output has (a single-pole Ornstein-Uhlenbeck path is rough and would shake the hand path).
    """
    from scipy.signal import lfilter

    a = np.exp(-1.0 / (rate * tau))
    burn = int(np.ceil(8 * tau * rate))  # start in the stationary regime
    # Stationary variance of the double AR(1) filter driven by unit white noise: (1 + a^2) / (1 - a^2)^3.
    scale = np.radians(sd_deg) / np.sqrt((1 + a ** 2) / (1 - a ** 2) ** 3)
    e = rng.normal(0.0, 1.0, (n + burn, 3))
    y = lfilter([1.0], [1.0, -a], lfilter([1.0], [1.0, -a], e, axis=0), axis=0)
    return scale * y[burn:]


def error_rotvecs(n: int, rate: float, noise: OrientationNoise, rng) -> np.ndarray:
    """Error rotation vectors (n, 3) in rad: a smooth fast error, a slow drift, and white noise."""
    rng = np.random.default_rng(rng)
    return (_smooth_ou(n, rate, noise.dynamic_deg, noise.dynamic_tau, rng)
            + _smooth_ou(n, rate, noise.drift_deg, noise.drift_tau, rng)
            + rng.normal(0.0, np.radians(noise.white_deg), (n, 3)))


def measure(R_true, rate: float = RATE, noise: OrientationNoise | None = OrientationNoise(), rng=None) -> np.ndarray:
    """Sensor readings: quaternions (n, 4) of ``R_true (n, 3, 3)`` times an error rotation (none if ``noise`` is None)."""
    R_true = as_float_array(R_true, "R_true", shape=(None, 3, 3))
    rot = Rotation.from_matrix(R_true)
    if noise is not None:
        rot = rot * Rotation.from_rotvec(error_rotvecs(len(R_true), rate, noise, rng))
    return rot.as_quat()


def matrices(quats) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4), scalar last."""
    quats = as_float_array(quats, "quaternions", shape=(None, 4))
    norm = np.linalg.norm(quats, axis=1)
    if np.any(np.abs(norm - 1) > 1e-3):
        raise CuebenchError("quaternions: expected unit quaternions (x, y, z, w)")
    return Rotation.from_quat(quats).as_matrix()


def joints_from_orientations(torso, upper_arm, lower_arm) -> np.ndarray:
    """HOAP-3 joint angles (n, 4) from segment orientations, each quaternions (n, 4).

    The upper arm relative to the torso is ``R0 Rz(q1) Rx(90) Rz(q2+90) Rx(90) Rz(q3+90)``; its z axis is the
    upper-arm direction ``(c1 c2, s2, -s1 c2)`` (pitch and roll), the x axis in the shoulder-roll frame is
    ``(cos(q3+90), 0, sin(q3+90))`` (torsion). The lower arm relative to the upper arm is ``Rx(90) Rz(q4)``,
    whose x axis is ``(c4, 0, s4)`` (elbow). Noisy rotations are not exactly of these forms; the
    decomposition reads the stated axes, and the result is clipped to the joint ranges.
    """
    Rt, Ru, Rl = matrices(torso), matrices(upper_arm), matrices(lower_arm)
    if not (len(Rt) == len(Ru) == len(Rl)):
        raise CuebenchError("orientations: the three sensors need the same number of samples")
    R3 = np.swapaxes(Rt, 1, 2) @ Ru
    R34 = np.swapaxes(Ru, 1, 2) @ Rl
    d = R3[:, :, 2]
    q1 = np.arctan2(-d[:, 2], d[:, 0])
    q2 = np.arcsin(np.clip(d[:, 1], -1, 1))
    c1, s1, c2, s2 = np.cos(q1), np.sin(q1), np.cos(q2), np.sin(q2)
    R2 = np.stack([np.stack([-c1 * s2, -c1 * c2, s1], -1), np.stack([c2, -s2, np.zeros_like(c1)], -1),
                   np.stack([s1 * s2, s1 * c2, c1], -1)], -2)
    x3 = np.einsum("nji,nj->ni", R2, R3[:, :, 0])
    q3 = np.arctan2(x3[:, 2], x3[:, 0]) - np.pi / 2
    q3 = (q3 + np.pi) % (2 * np.pi) - np.pi
    q4 = np.arctan2(R34[:, 2, 0], R34[:, 0, 0])
    q = np.stack([q1, q2, q3, q4], -1)
    return np.clip(q, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])


def gaze_direction(head) -> np.ndarray:
    """Gaze directions (n, 3), unit, in the world frame: the head sensor's x axis."""
    d = matrices(head)[:, :, 0]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def look_rotation(direction) -> np.ndarray:
    """Head orientations (n, 3, 3) with x along ``direction`` (n, 3) and no roll (y horizontal)."""
    x = as_float_array(direction, "direction", shape=(None, 3))
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross([0.0, 0.0, 1.0], x)
    ny = np.linalg.norm(y, axis=1, keepdims=True)
    if np.any(ny < 1e-9):
        raise CuebenchError("direction: looking straight up or down has no defined head roll")
    y /= ny
    return np.stack([x, y, np.cross(x, y)], -1)


def encode(q) -> np.ndarray:
    """Encoder counts (int64, same shape) of joint angles in rad, 209 counts per degree."""
    q = as_float_array(q, "q")
    return np.rint(np.degrees(q) * COUNTS_PER_DEGREE).astype(np.int64)


def decode(counts) -> np.ndarray:
    """Joint angles (rad) from encoder counts."""
    return np.radians(np.asarray(counts, dtype=float) / COUNTS_PER_DEGREE)
