"""``--robot``: the arm, defined once for ``demos``, ``evaluate`` and ``experiment``.

Not a command (the leading underscore keeps :mod:`cuebench.sim.workbench.cli` from listing it).
"""
from __future__ import annotations

from cuebench.sim.robot import ROBOTS


def add_robot_argument(parser, what: str) -> None:
    """Add ``--robot`` (one of :data:`cuebench.sim.robot.ROBOTS`, default the paper's HOAP-3); ``what`` ends its help."""
    parser.add_argument("--robot", choices=ROBOTS, default=ROBOTS[0],
                        help=f"the arm (default {ROBOTS[0]}, the paper's; panda: the Franka Panda of pybullet_data, "
                             f"with its own IK) {what}")
