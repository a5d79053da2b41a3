"""Numba kernels of wrenchtab.

Everything in this package trusts its inputs: C-contiguous float64 arrays in SI units, already
validated by the layer above. Kernels never validate, never do I/O, never draw random numbers,
and write into caller-allocated outputs. They import only numpy, numba and math, and ``simd``
llvmlite (Numba's code generator) for the one vector loop written by hand.
"""
