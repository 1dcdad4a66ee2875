"""How many chains a sampler runs at once: the caller's ``cores``, else one per core of the machine.

The models read no environment: the workbench passes the cores a task may use
(:func:`cuebench.sim.cores.available_cores`, ``CUEBENCH_CORES``) where it calls them.
"""
from __future__ import annotations

import os

import numpy as np

from .errors import CuebenchError


def sampler_cores(chains: int, cores: int | None = None) -> int:
    """Threads or processes for ``chains`` MCMC chains: ``cores`` if given, else ``os.cpu_count()``,
    never more than the chains. The draws do not depend on it (each chain has its own seed).

    Parameters
    ----------
    chains : int
    cores : int, optional
        >= 1.

    Returns
    -------
    n : int
    """
    if cores is not None and (isinstance(cores, bool) or not isinstance(cores, (int, np.integer)) or cores < 1):
        raise CuebenchError(f"cores: a whole number >= 1 (or None: one per core), got {cores!r}")
    return max(1, min(int(chains), (os.cpu_count() or 1) if cores is None else int(cores)))
