"""What the hand-written log densities for nutpie share: cached numba compilation and nutpie's C signatures.

:mod:`cuebench.models.success_kernel` and :mod:`cuebench.models.envelope_kernel` hand nutpie a
``numba.cfunc`` for the log density with its gradient and one for the expansion of a point into
the model's variables, with the signatures nutpie's own PyMC path compiles
(``nutpie.compile_pymc``): ``logp(dim, x, grad, logp, data)`` and
``expand(dim, n_expanded, x, out, data)``, ``data`` the model's numbers packed into one float64
array. Return codes as nutpie's: 0 ok, 3 gradient and 4 log density not finite, negative for a
size mismatch.
"""
from __future__ import annotations

import math

import numba
from numba import types

from .jit import njit_cached

LOGP_SIGNATURE = types.int64(types.uint64, types.CPointer(types.double), types.CPointer(types.double),
                             types.CPointer(types.double), types.CPointer(types.double))
EXPAND_SIGNATURE = types.int64(types.uint64, types.uint64, types.CPointer(types.double),
                               types.CPointer(types.double), types.CPointer(types.double))


def jit(fn):
    """``numba.njit`` with an on-disk cache where numba finds a writable place for it."""
    return njit_cached(fn)


def cfunc(signature):
    """``numba.cfunc`` with an on-disk cache where possible (no closures, so it can be cached)."""
    def wrap(fn):
        try:
            return numba.cfunc(signature, cache=True)(fn)
        except RuntimeError:
            return numba.cfunc(signature)(fn)
    return wrap


@jit
def deliver(lp, g, grad, logp):
    """Write a log density and its gradient where nutpie reads them; nutpie's return code (0, 3 or 4)."""
    if not math.isfinite(lp):
        return 4
    for i in range(g.shape[0]):
        if not math.isfinite(g[i]):
            return 3
        grad[i] = g[i]
    logp[0] = lp
    return 0
