"""Generate the URDF of the HOAP-3 upper body's right arm from the manual's DH table.

Fujitsu HOAP-3 instruction manual, Table 6.1-2 (modified / Craig DH, from the
chest frame) and Table 6.4-1 (ranges), as gathered in FACTS.md. Zero posture:
arm straight forward. Each Craig row ``(a, alpha, d, theta0)`` becomes a URDF
joint with origin ``Rx(alpha) Tx(a) Rz(theta0) Tz(d)`` and axis ``z`` (``Rz(q)``
commutes with ``Tz(d)``), so URDF joint angles equal the manual's angles.

Run ``python -m cuebench.sim.robot.urdf`` to rewrite ``sim/robot/hoap3_right_arm.urdf``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from cuebench.models.io import atomic_path

# Link lengths (m), manual Table 6.1-2.
BODY_LINK1 = 0.125   # waist to chest, up
BODY_LINK2 = 0.035   # waist to chest, back
ARM_LINK1 = 0.111    # chest centre to shoulder, sideways
ARM_LINK2 = 0.111    # shoulder to elbow
ARM_LINK3 = 0.171    # elbow to hand point

D = math.radians
# Craig DH rows of the right arm from the chest frame: (name, a, alpha, d, theta offset).
DH_ROWS = (
    ("shoulder_base", 0.0, D(-90), -ARM_LINK1, 0.0),   # fixed J0
    ("shoulder_pitch", 0.0, 0.0, 0.0, 0.0),
    ("shoulder_roll", 0.0, D(90), 0.0, D(90)),
    ("shoulder_torsion", 0.0, D(90), ARM_LINK2, D(90)),
    ("elbow", 0.0, D(90), 0.0, 0.0),
)
HAND_POINT = (0.0, ARM_LINK3, 0.0)   # in the elbow (J4) frame
CHEST_OFFSET = (-BODY_LINK2, 0.0, BODY_LINK1)

ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_torsion", "elbow")
# Right-arm ranges (deg), manual Table 6.4-1.
LIMITS_DEG = {"shoulder_pitch": (-91.0, 151.0), "shoulder_roll": (-96.0, 1.0),
              "shoulder_torsion": (-91.0, 91.0), "elbow": (-115.0, 1.0),
              "gripper": (-60.0, 60.0)}
# Link masses (kg) of a public HOAP-3 URDF: three upper-arm segments, forearm.
MASSES = {"shoulder_pitch": 0.21, "shoulder_roll": 0.234, "shoulder_torsion": 0.1965, "elbow": 0.216}
HAND_MASS = 0.05
FINGER_MASS = 0.01
EFFORT = 4.0      # N m, generous for a 0.6 m humanoid's small servos
VELOCITY = 6.0    # rad/s

ARM_RADIUS = 0.014
HAND_LINK = "hand"
FINGER_JOINT = "gripper"


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dh_origin(a, alpha, d, theta0):
    """Rotation (3,3) and translation (3,) of ``Rx(alpha) Tx(a) Rz(theta0) Tz(d)``."""
    r = _rx(alpha) @ _rz(theta0)
    p = _rx(alpha) @ np.array([a, 0.0, 0.0]) + r @ np.array([0.0, 0.0, d])
    return r, p


def _rpy(r):
    """URDF fixed-axis roll-pitch-yaw of a rotation matrix (R = Rz(y) Ry(p) Rx(r))."""
    pitch = math.asin(-max(-1.0, min(1.0, r[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll, yaw = 0.0, math.atan2(-r[0, 1], r[1, 1])
    return roll, pitch, yaw


def _f(v):
    return " ".join(f"{x:.15g}" if abs(x) > 1e-12 else "0" for x in v)


def _origin(xyz, rpy=(0, 0, 0)):
    return f'<origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>'


def _capsule_between(p0, p1, radius):
    """Origin and length of a z-axis cylinder spanning p0..p1 (link frame)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    v = p1 - p0
    length = float(np.linalg.norm(v))
    z = v / length
    # Rotation taking z onto v (rows built from any perpendicular pair).
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.99 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.column_stack([x, y, z])
    return (p0 + p1) / 2, _rpy(r), length


def _inertial(mass, com, length, radius):
    # Solid cylinder along its axis; axis direction ignored (small, diagonal is enough for stability).
    ixx = mass * (3 * radius ** 2 + length ** 2) / 12
    izz = mass * radius ** 2 / 2
    return (f'<inertial>{_origin(com)}<mass value="{mass:.6g}"/>'
            f'<inertia ixx="{ixx:.6g}" iyy="{ixx:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>')


def _link(name, mass=None, com=(0, 0, 0), visuals=(), collisions=(), length=0.05, radius=0.02, material=None):
    parts = [f'<link name="{name}">']
    if mass is not None:
        parts.append(_inertial(mass, com, length, radius))
    for geom, xyz, rpy in visuals:
        mat = f'<material name="{material}"/>' if material else ""
        parts.append(f"<visual>{_origin(xyz, rpy)}<geometry>{geom}</geometry>{mat}</visual>")
    for geom, xyz, rpy in collisions:
        parts.append(f"<collision>{_origin(xyz, rpy)}<geometry>{geom}</geometry></collision>")
    parts.append("</link>")
    return "\n  ".join(parts)


def _joint(name, kind, parent, child, r, p, limits=None):
    s = [f'<joint name="{name}" type="{kind}">', f'<parent link="{parent}"/>', f'<child link="{child}"/>',
         _origin(p, _rpy(r))]
    if kind == "revolute":
        lo, hi = (math.radians(v) for v in limits)
        s.append('<axis xyz="0 0 1"/>')
        s.append(f'<limit lower="{lo:.12g}" upper="{hi:.12g}" effort="{EFFORT}" velocity="{VELOCITY}"/>')
        s.append('<dynamics damping="0.02" friction="0.0"/>')
    s.append("</joint>")
    return "\n  ".join(s)


def build_urdf() -> str:
    """The URDF text: waist (base) -> torso/chest -> right arm (4 DOF) -> hand -> 1-DOF finger."""
    cyl = lambda r, l: f'<cylinder radius="{r:.6g}" length="{l:.6g}"/>'  # noqa: E731
    box = lambda x, y, z: f'<box size="{x:.6g} {y:.6g} {z:.6g}"/>'  # noqa: E731
    sph = lambda r: f'<sphere radius="{r:.6g}"/>'  # noqa: E731
    out = ['<?xml version="1.0"?>',
           "<!-- Generated by sim/robot/urdf.py from the HOAP-3 manual's DH table; do not edit. -->",
           '<robot name="hoap3_right_arm">',
           '<material name="body"><color rgba="0.85 0.85 0.88 1"/></material>',
           '<material name="arm"><color rgba="0.25 0.35 0.75 1"/></material>',
           '<material name="hand"><color rgba="0.2 0.2 0.2 1"/></material>']
    # Waist frame = robot base frame (x forward, y left, z up). Torso box between waist and shoulders.
    torso = (box(0.09, 0.16, 0.17), (-BODY_LINK2, 0, 0.085), (0, 0, 0))
    pelvis = (box(0.08, 0.12, 0.05), (-BODY_LINK2, 0, -0.02), (0, 0, 0))
    out.append(_link("waist", 2.0, (-BODY_LINK2, 0, 0.06), [torso, pelvis], [torso], 0.17, 0.08, "body"))
    head = (sph(0.055), (0, 0, 0.12), (0, 0, 0))
    neck = (cyl(0.02, 0.06), (0, 0, 0.04), (0, 0, 0))
    out.append(_link("chest", 0.5, (0, 0, 0.1), [neck, head], [], 0.1, 0.05, "body"))
    out.append(_joint("waist_to_chest", "fixed", "waist", "chest", np.eye(3), np.array(CHEST_OFFSET)))

    parent = "chest"
    frames = [dh_origin(*row[1:]) for row in DH_ROWS]
    names = [row[0] for row in DH_ROWS]
    # Fixed shoulder base link (J0 frame), a small shoulder ball.
    out.append(_link("shoulder_base", 0.05, (0, 0, 0), [(sph(0.022), (0, 0, 0), (0, 0, 0))], [], 0.02, 0.02, "arm"))
    out.append(_joint("chest_to_shoulder", "fixed", parent, "shoulder_base", *frames[0]))
    parent = "shoulder_base"
    for i in range(1, 5):
        name = names[i]
        r, p = frames[i]
        # The segment drawn in this link spans its origin to the next joint's origin (or the hand point).
        nxt = frames[i + 1][1] if i < 4 else np.array(HAND_POINT)
        vis, col = [], []
        if np.linalg.norm(nxt) > 1e-9:
            end = nxt if i < 4 else np.array(HAND_POINT) * 0.72  # forearm stops before the hand
            c, rpy, length = _capsule_between(np.zeros(3), end, ARM_RADIUS)
            vis.append((cyl(ARM_RADIUS, length), c, rpy))
            col.append((cyl(ARM_RADIUS * 0.9, length * 0.8), c, rpy))
            vis.append((sph(ARM_RADIUS * 1.2), (0, 0, 0), (0, 0, 0)))
            com = c
        else:
            vis.append((sph(ARM_RADIUS * 1.1), (0, 0, 0), (0, 0, 0)))
            com, length = (0, 0, 0), 0.03
        out.append(_link(name, MASSES[name], com, vis, col, max(length, 0.03), ARM_RADIUS, "arm"))
        out.append(_joint(name, "revolute", parent, name, r, p, LIMITS_DEG[name]))
        parent = name
    # Hand: a fixed frame at the hand point, y along the forearm. Palm box behind the point, collision off
    # against the cylinder in the world (the grasp is a constraint, see sim/world.py).
    palm = (box(0.03, 0.05, 0.02), (0, -0.015, 0), (0, 0, 0))
    out.append(_link(HAND_LINK, HAND_MASS, (0, -0.015, 0), [palm], [(sph(0.012), (0, -0.02, 0), (0, 0, 0))],
                     0.05, 0.015, "hand"))
    out.append(_joint("elbow_to_hand", "fixed", "elbow", HAND_LINK, np.eye(3), np.array(HAND_POINT)))
    # One finger (1-DOF gripper), hinged at the palm's front edge about the palm's x axis.
    finger = (box(0.012, 0.035, 0.006), (0, 0.0175, 0), (0, 0, 0))
    out.append(_link("finger", FINGER_MASS, (0, 0.0175, 0), [finger], [], 0.035, 0.006, "hand"))
    rf = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)  # z axis of the hinge = palm x axis
    out.append(_joint(FINGER_JOINT, "revolute", HAND_LINK, "finger", rf, np.array([0.0, 0.01, -0.01]),
                      LIMITS_DEG["gripper"]))
    out.append("</robot>")
    return "\n".join(out) + "\n"


def write(path=None) -> Path:

    path = Path(path) if path else Path(__file__).with_name("hoap3_right_arm.urdf")
    with atomic_path(path) as tmp:
        tmp.write_text(build_urdf())
    return path


if __name__ == "__main__":
    print(write())
