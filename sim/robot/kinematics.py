"""Forward kinematics and Jacobians of the HOAP-3 right arm (manual Table 6.1-2, Sec. II-B).

Frame: robot base = waist, x forward, y left, z up, metres. Joint angles
``q = (shoulder pitch, shoulder roll, shoulder torsion, elbow)`` in radians with
the manual's conventions (zero: arm straight forward) and ranges (Table 6.4-1).

Two independent implementations, tested against each other:

* :func:`forward`, :func:`jacobian`: pinocchio on the generated URDF
  (``sim/robot/hoap3_right_arm.urdf``).
* :func:`forward_batch`, :func:`jacobian_batch`, :func:`arm_frames`: closed form in
  numpy, vectorized over configurations. Multiplying out the DH rows gives the
  upper-arm direction ``u = (c1 c2, s2, -s1 c2)`` and the forearm direction
  ``f = R2 (s3 s4, -c4, -c3 s4)`` with ``R2`` the shoulder-roll frame, so
  ``hand = shoulder + ARM_LINK2 u + ARM_LINK3 f``.
"""
from __future__ import annotations

import functools

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import urdf_path
from cuebench.sim.robot.urdf import (
    ARM_JOINTS,
    ARM_LINK1,
    ARM_LINK2,
    ARM_LINK3,
    BODY_LINK1,
    BODY_LINK2,
    HAND_LINK,
    LIMITS_DEG,
)

JOINT_NAMES = ARM_JOINTS
#: Joint ranges (4, 2) in rad, manual Table 6.4-1 (right arm).
JOINT_LIMITS = np.radians(np.array([LIMITS_DEG[n] for n in ARM_JOINTS]))
GRIPPER_LIMITS = np.radians(np.array(LIMITS_DEG["gripper"]))
UPPER_ARM = ARM_LINK2
FOREARM = ARM_LINK3
REACH = ARM_LINK2 + ARM_LINK3


def shoulder_position() -> np.ndarray:
    """Shoulder centre (3,) in the base frame: waist -> chest (-BODY_LINK2, 0, BODY_LINK1), then ARM_LINK1 to the right."""
    return np.array([-BODY_LINK2, -ARM_LINK1, BODY_LINK1])


@functools.lru_cache(maxsize=1)
def _pin():
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path()))
    return pin, model, model.createData(), model.getFrameId(HAND_LINK)


def _q_full(q, model):
    qq = np.zeros(model.nq)
    qq[:4] = q
    return qq


def _check_q(q):
    return as_float_array(q, "q", shape=(4,))


def forward(q) -> np.ndarray:
    """Hand point position (3,) in metres (pinocchio) for joint angles ``q`` (4,) in rad."""
    q = _check_q(q)
    pin, model, data, fid = _pin()
    pin.framesForwardKinematics(model, data, _q_full(q, model))
    return data.oMf[fid].translation.copy()


def jacobian(q) -> np.ndarray:
    """Position Jacobian (3, 4) of the hand point, base-frame axes (pinocchio LOCAL_WORLD_ALIGNED)."""
    q = _check_q(q)
    pin, model, data, fid = _pin()
    J = pin.computeFrameJacobian(model, data, _q_full(q, model), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return J[:3, :4].copy()


def _trig(Q):
    Q = np.asarray(Q, float)
    return np.cos(Q).T, np.sin(Q).T


def _r2(c1, s1, c2, s2):
    """Rotation (n, 3, 3) of the shoulder-roll frame (product of the first three DH rows)."""
    z = np.zeros_like(c1)
    return np.stack([np.stack([-c1 * s2, -c1 * c2, s1], -1),
                     np.stack([c2, -s2, z], -1),
                     np.stack([s1 * s2, s1 * c2, c1], -1)], -2)


def arm_frames(Q) -> dict:
    """Closed-form segment frames for configurations ``Q`` (n, 4).

    Returns
    -------
    dict with ``shoulder`` (3,), ``elbow`` (n, 3), ``hand`` (n, 3), ``upper_dir`` (n, 3) and
    ``fore_dir`` (n, 3) unit vectors, ``R2`` (n, 3, 3) shoulder-roll frame, ``R3`` (n, 3, 3)
    upper-arm (torsion) frame, ``R4`` (n, 3, 3) forearm (elbow) frame, base-frame axes.
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    (c1, c2, c3, c4), (s1, s2, s3, s4) = _trig(Q)
    R2 = _r2(c1, s1, c2, s2)
    # R3 = R2 Rx(90) Rz(q3 + 90); R4 = R3 Rx(90) Rz(q4).
    z = np.zeros_like(c1)
    o = np.ones_like(c1)
    A3 = np.stack([np.stack([-s3, -c3, z], -1), np.stack([z, z, -o], -1), np.stack([c3, -s3, z], -1)], -2)
    A4 = np.stack([np.stack([c4, -s4, z], -1), np.stack([z, z, -o], -1), np.stack([s4, c4, z], -1)], -2)
    R3 = R2 @ A3
    R4 = R3 @ A4
    upper = np.stack([c1 * c2, s2, -s1 * c2], -1)
    fore = np.einsum("nij,nj->ni", R2, np.stack([s3 * s4, -c4, -c3 * s4], -1))
    sh = shoulder_position()
    elbow = sh + UPPER_ARM * upper
    return dict(shoulder=sh, elbow=elbow, hand=elbow + FOREARM * fore, upper_dir=upper, fore_dir=fore,
                R2=R2, R3=R3, R4=R4)


def forward_batch(Q) -> np.ndarray:
    """Hand positions (n, 3) for configurations ``Q`` (n, 4), closed form (no pinocchio)."""
    Q = as_float_array(Q, "Q", shape=(None, 4))
    (c1, c2, c3, c4), (s1, s2, s3, s4) = _trig(Q)
    upper = np.stack([c1 * c2, s2, -s1 * c2], -1)
    fore = np.stack([c1 * c2 * c4 - c1 * s2 * s3 * s4 - s1 * c3 * s4,
                     s2 * c4 + c2 * s3 * s4,
                     s1 * s2 * s3 * s4 - s1 * c2 * c4 - c1 * c3 * s4], -1)
    return shoulder_position() + UPPER_ARM * upper + FOREARM * fore


def jacobian_batch(Q) -> np.ndarray:
    """Position Jacobians (n, 3, 4), closed form: column i = z_i x (hand - p_i) for revolute joint axes z_i."""
    Q = as_float_array(Q, "Q", shape=(None, 4))
    f = arm_frames(Q)
    n = Q.shape[0]
    # Joint axes: J1 = chest y (left); J2 = R1 z; J3 = R3 z (upper arm); J4 = R4 z; origins shoulder, shoulder, elbow, elbow.
    c1, s1 = np.cos(Q[:, 0]), np.sin(Q[:, 0])
    z1 = np.broadcast_to([0.0, 1.0, 0.0], (n, 3))
    z2 = np.stack([s1, np.zeros(n), c1], -1)  # R0 Rz(q1) Rx(90) ez
    z3 = f["R3"][:, :, 2]
    z4 = f["R4"][:, :, 2]
    rs = f["hand"] - f["shoulder"]
    re = f["hand"] - f["elbow"]
    return np.stack([np.cross(z1, rs), np.cross(z2, rs), np.cross(z3, re), np.cross(z4, re)], -1)


def within_limits(Q, tol: float = 1e-9) -> np.ndarray:
    """Boolean (n,) : every joint of each configuration inside :data:`JOINT_LIMITS`."""
    Q = np.atleast_2d(np.asarray(Q, float))
    return np.all((Q >= JOINT_LIMITS[:, 0] - tol) & (Q <= JOINT_LIMITS[:, 1] + tol), axis=1)


def check_joint_trajectory(Q, name: str = "q") -> np.ndarray:
    """Validate a joint trajectory (n, 4): finite, inside the manual's ranges (1e-6 rad tolerance)."""
    Q = as_float_array(Q, name, shape=(None, 4), min_rows=1)
    bad = ~within_limits(Q, tol=1e-6)
    if bad.any():
        i = int(np.argmax(bad))
        raise CuebenchError(f"{name}: configuration {i} {np.degrees(Q[i]).round(1).tolist()} deg is outside the "
                            f"HOAP-3 joint ranges {np.degrees(JOINT_LIMITS).round(0).tolist()}")
    return Q



def fk_jac_one(q):
    """Hand position (3,) and position Jacobian (3, 4) of one configuration, closed form on scalars.

    The per-step kernel of :func:`cuebench.sim.robot.ik.track` (much cheaper than the batched forms for n = 1).
    Joint axes: z1 = (0, 1, 0), z2 = (s1, 0, c1), z3 = upper-arm direction u, z4 = c3 R2 e_x + s3 R2 e_z;
    column i = z_i x (hand - joint origin).
    """
    c1, c2, c3, c4 = np.cos(q).tolist()
    s1, s2, s3, s4 = np.sin(q).tolist()
    ux, uy, uz = c1 * c2, s2, -s1 * c2
    fx = c1 * c2 * c4 - c1 * s2 * s3 * s4 - s1 * c3 * s4
    fy = s2 * c4 + c2 * s3 * s4
    fz = s1 * s2 * s3 * s4 - s1 * c2 * c4 - c1 * c3 * s4
    bx, by, bz = FOREARM * fx, FOREARM * fy, FOREARM * fz          # elbow -> hand
    ax, ay, az = UPPER_ARM * ux + bx, UPPER_ARM * uy + by, UPPER_ARM * uz + bz  # shoulder -> hand
    vx, vy, vz = -c3 * c1 * s2 + s3 * s1, c3 * c2, c3 * s1 * s2 + s3 * c1
    J = np.array([
        [az, -c1 * ay, uy * bz - uz * by, vy * bz - vz * by],
        [0.0, c1 * ax - s1 * az, uz * bx - ux * bz, vz * bx - vx * bz],
        [-ax, s1 * ay, ux * by - uy * bx, vx * by - vy * bx],
    ])
    return np.array([-BODY_LINK2 + ax, -ARM_LINK1 + ay, BODY_LINK1 + az]), J
