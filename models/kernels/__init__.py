"""Compiled kernels: numba functions, the on-disk compile cache they share, and what they evaluate.

:mod:`.jit` (lazy compilation with a cache), :mod:`.em_kernels` (EM's E and M steps),
:mod:`.window_forward` (the speech detector's windowed forward pass), :mod:`.nutpie_cfunc` with
:mod:`.envelope_kernel` and :mod:`.success_kernel` (log densities handed to nutpie), and
:mod:`.smooth_bases` (the envelope model's bases over time, read by the model and its kernel).
Imports only :mod:`cuebench.models.common`.
"""
