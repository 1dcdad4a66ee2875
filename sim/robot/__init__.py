"""The simulated HOAP-3 right arm: a URDF generated from the manual's DH table (see :mod:`cuebench.sim.robot.urdf`)."""
from __future__ import annotations

from pathlib import Path

URDF_NAME = "hoap3_right_arm.urdf"


def urdf_path() -> Path:
    """Path of the committed URDF ``sim/robot/hoap3_right_arm.urdf``."""
    return Path(__file__).with_name(URDF_NAME)
