"""HOAP-3 constants in one place: link lengths, DH table, joint ranges, masses, servo and encoder limits.

From the HOAP-3 manual (tables cited per constant) and a public HOAP-3 URDF
for the link masses. The URDF (:mod:`.urdf`), the kinematics, the PyBullet
world and the teacher's sensors all read these.
"""
from __future__ import annotations

import math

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

# Servos driven by position control in the PyBullet world (:mod:`cuebench.sim.world.stacking`).
POSITION_GAIN = 0.3
# Encoders: counts per degree of joint rotation (kinesthetic teaching reads these).
COUNTS_PER_DEGREE = 209
# Head: the neck joint above the chest centre (m), where the teacher's gaze is measured from.
NECK = (0.0, 0.0, 0.12)

# The gripper in the PyBullet world: the finger's open and closed targets (deg) and its force (N m).
FINGER_OPEN_DEG = 40.0
FINGER_CLOSED_DEG = -5.0
FINGER_FORCE = 0.5
# Servo velocity gain (PyBullet position control) alongside POSITION_GAIN.
VELOCITY_GAIN = 1.0
# The arm's pose before an episode's trajectory is known (rad): raised forward, elbow bent.
REST_POSE = (1.2, -0.25, 0.0, -1.4)
# Clearance (m) from an object centre for a step to count as touching nothing: the arm's collision
# shapes lie within 0.013 m of its shoulder-elbow and elbow-hand segments, each object within
# 0.035 m of its centre, plus 0.012 m for tracking lag.
CLEARANCE = 0.06
# Where the Jacobian IK starts when its first target is out of the closed form's reach (rad).
TRACK_START = (0.3, -0.3, 0.0, -1.2)
