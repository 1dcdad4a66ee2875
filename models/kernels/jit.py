"""numba compilation with an on-disk cache, shared by the compiled kernels of :mod:`cuebench.models`.

Each kernel module compiles its functions on first use (importing numba is not free, and a process
that never calls them should not pay for it) and asks numba to cache the machine code
beside the source, so later processes load it instead of compiling. Where numba finds no writable
place for the cache (a read-only install), the function is compiled per process instead.
"""
from __future__ import annotations


def njit_cached(fn, **options):
    """``numba.njit(cache=True, nogil=True, **options)(fn)``, uncached when no cache location exists.

    Parameters
    ----------
    fn : callable
        A numba-compilable Python function.
    **options
        Further ``numba.njit`` options.

    Returns
    -------
    compiled : numba dispatcher
    """
    import numba   # here, not at module level: see the module docstring

    try:
        return numba.njit(cache=True, nogil=True, **options)(fn)
    except RuntimeError:   # no cache locator (read-only install and cache directory)
        return numba.njit(nogil=True, **options)(fn)


class LazyKernels:
    """Decorator for the kernels of one module: each becomes a module-level stub, and the first call
    of any stub compiles all of them together (with :func:`njit_cached`), replaces every stub in
    ``namespace`` by its numba dispatcher (compiled kernels call each other by their global names)
    and makes the call.

    Usage in a kernel module: ``kernel = LazyKernels(globals())``, then ``@kernel`` or
    ``@kernel(fastmath={"reassoc"})`` (numba's ``fastmath``; ``{"reassoc"}`` lets sums be
    vectorised, other rounding only) on each function.

    Parameters
    ----------
    namespace : dict
        The kernel module's ``globals()``, where the stubs are replaced by the compiled kernels.
    """

    def __init__(self, namespace: dict):
        self.namespace = namespace
        self.stubs: list = []

    def __call__(self, py_func=None, *, fastmath=False):
        if py_func is None:
            return lambda f: self(f, fastmath=fastmath)
        namespace, name = self.namespace, py_func.__name__

        def first_call(*args):
            self.compile_all()
            return namespace[name](*args)

        first_call.__name__, first_call.__doc__, first_call.__wrapped__ = name, py_func.__doc__, py_func
        first_call.py_func, first_call.dispatcher, first_call.fastmath = py_func, None, fastmath
        self.stubs.append(first_call)
        return first_call

    def compile_all(self) -> None:
        """Replace every stub in the namespace by its numba dispatcher."""
        for fn in self.stubs:
            if self.namespace[fn.__name__] is not fn.dispatcher:
                self.namespace[fn.__name__] = fn.dispatcher = njit_cached(fn.py_func, fastmath=fn.fastmath)
