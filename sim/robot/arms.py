"""The arms by name (``--robot``): :data:`cuebench.sim.robot.ROBOTS`, each behind :class:`cuebench.sim.robot.arm.Arm`."""
from __future__ import annotations

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import ROBOTS
from cuebench.sim.robot.arm import Arm
from cuebench.sim.robot.hoap3_arm import Hoap3
from cuebench.sim.robot.panda import Panda

_CLASSES = {"hoap3": Hoap3, "panda": Panda}
_ARMS: dict = {}


def check_robot(name: str) -> str:
    """``name`` if it is one of :data:`cuebench.sim.robot.ROBOTS`, else a :class:`CuebenchError` naming the choices."""
    if name not in ROBOTS:
        raise CuebenchError(f"robot: expected one of {', '.join(ROBOTS)}, got {name!r}")
    return name


def get_arm(name: str = "hoap3") -> Arm:
    """The arm named ``name`` (one of :data:`cuebench.sim.robot.ROBOTS`), one instance per process."""
    check_robot(name)
    if name not in _ARMS:
        _ARMS[name] = _CLASSES[name]()
    return _ARMS[name]
