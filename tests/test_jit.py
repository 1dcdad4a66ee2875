"""models/kernels/jit.py's lazy kernels: stubs compiled together on the first call of any, with the options given."""
import math

import numpy as np
from cuebench.models.kernels.jit import LazyKernels

_SOURCE = '''
import math
import numpy as np

@kernel
def norm_of(x):
    return math.sqrt(dot(x, x))

@kernel(fastmath={"reassoc"})
def dot(a, b):
    s = 0.0
    for i in range(a.size):
        s += a[i] * b[i]
    return s
'''


def test_first_call_compiles_every_kernel_and_replaces_the_stubs():
    # A kernel module's namespace: the kernels call each other by their global names.
    namespace = {}
    kernel = namespace["kernel"] = LazyKernels(namespace)
    exec(_SOURCE, namespace)
    stubs = {name: namespace[name] for name in ("norm_of", "dot")}
    assert all(getattr(stub, "signatures", None) is None for stub in stubs.values())   # nothing compiled yet
    x = np.array([3.0, 4.0])
    assert namespace["norm_of"](x) == 5.0 == math.hypot(*x)
    for name, stub in stubs.items():   # the stubs replaced by numba dispatchers, each with its options
        compiled = namespace[name]
        assert compiled is stub.dispatcher and compiled.py_func is stub.__wrapped__
        assert compiled.targetoptions.get("fastmath", False) == ({"reassoc"} if name == "dot" else False)
    assert namespace["dot"].signatures and namespace["norm_of"].signatures
    assert stubs["dot"](x, x) == 25.0    # a stub kept by a caller calls the compiled kernel
    kernel.compile_all()                  # compiling again keeps the dispatchers
    assert namespace["dot"] is stubs["dot"].dispatcher
