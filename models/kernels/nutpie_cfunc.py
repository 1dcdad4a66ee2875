"""What the hand-written log densities for nutpie share: cached numba compilation and nutpie's C signatures.

:mod:`cuebench.models.kernels.success_kernel` and :mod:`cuebench.models.kernels.envelope_kernel` hand nutpie a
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
    """``numba.njit`` with an on-disk cache where numba finds a writable place for it.

    Parameters
    ----------
    fn : callable

    Returns
    -------
    compiled : numba dispatcher
    """
    return njit_cached(fn)


def cfunc(signature):
    """Decorator: ``numba.cfunc`` with an on-disk cache where possible (no closures, so it can be cached).

    Parameters
    ----------
    signature : numba signature
        :data:`LOGP_SIGNATURE` or :data:`EXPAND_SIGNATURE`.

    Returns
    -------
    decorator : callable ``(fn) -> numba.cfunc``
    """
    def wrap(fn):
        try:
            return numba.cfunc(signature, cache=True)(fn)
        except RuntimeError:
            return numba.cfunc(signature)(fn)
    return wrap


@jit
def deliver(lp, g, grad, logp):
    """Write a log density and its gradient where nutpie reads them.

    Parameters
    ----------
    lp : float
    g : ndarray of shape (dim,)
        The gradient.
    grad : ndarray of shape (dim,)
        nutpie's gradient buffer, written.
    logp : ndarray of shape (1,)
        nutpie's log density buffer, written.

    Returns
    -------
    code : int
        nutpie's return code: 0 ok, 3 gradient not finite, 4 log density not finite.
    """
    if not math.isfinite(lp):
        return 4
    for i in range(g.shape[0]):
        if not math.isfinite(g[i]):
            return 3
        grad[i] = g[i]
    logp[0] = lp
    return 0
