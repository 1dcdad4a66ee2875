"""How many cores this process may use for its own parallel work (sampler chains, episode workers).

The workbench passes it to the models' ``cores`` arguments and to its own episode workers.

``CUEBENCH_CORES`` when set, else the machine's cores. The report sets it for every task it runs
side by side, so that together they start no more busy processes than the machine has cores:
an oversubscribed core costs more CPU per reproduction episode, so oversubscribing makes the
whole report slower, not only each task.
"""
from __future__ import annotations

import os

from cuebench.models.common.errors import CuebenchError

CORES_ENV = "CUEBENCH_CORES"


def count_from_env(name: str, default: int, what: str) -> int:
    """The whole number >= 1 in the environment variable ``name`` (``default`` when unset or empty); a clear
    error naming the variable otherwise. ``what`` names the unit in the message (``"cores"``)."""
    text = os.environ.get(name, "").strip()
    if not text:
        return int(default)
    try:
        n = int(text)
    except ValueError:
        raise CuebenchError(f"{name}: expected a whole number of {what}, got {text!r}") from None
    if n < 1:
        raise CuebenchError(f"{name}: must be >= 1, got {n}")
    return n


def available_cores() -> int:
    """``CUEBENCH_CORES`` (a whole number >= 1) when set, else ``os.cpu_count()``."""
    return count_from_env(CORES_ENV, max(1, os.cpu_count() or 1), "cores")
