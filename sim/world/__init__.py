"""The world: situations of the stacking task and the PyBullet world that plays them out.

:mod:`.situations` is geometry and sampling (no physics); :mod:`.stacking`
is the PyBullet scene, the episode and its outcome. Both are re-exported
here, so ``from cuebench.sim import world`` gives the room's interface.
"""
from cuebench.sim.world.situations import *  # noqa: F401,F403
from cuebench.sim.world.situations import __all__ as _situations
from cuebench.sim.world.stacking import *  # noqa: F401,F403
from cuebench.sim.world.stacking import __all__ as _stacking

__all__ = [*_situations, *_stacking]
