"""The robot room: the arm interface (:mod:`.arm`), the simulated HOAP-3 right arm (the paper's; a URDF
generated from the manual's DH table, see :mod:`.urdf`, behind the interface in :mod:`.hoap3_arm`) and
the Franka Panda of ``pybullet_data`` (:mod:`.panda`)."""
from __future__ import annotations

from pathlib import Path

URDF_NAME = "hoap3_right_arm.urdf"
#: The arms, by the name the commands take (``--robot``); the first (the paper's) is the default.
ROBOTS = ("hoap3", "panda")


def urdf_path() -> Path:
    """Path of the committed URDF ``sim/robot/hoap3_right_arm.urdf``."""
    return Path(__file__).with_name(URDF_NAME)
