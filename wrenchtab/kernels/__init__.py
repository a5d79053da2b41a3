"""Numba kernels of wrenchtab.

Everything in this package trusts its inputs: C-contiguous float64 arrays in SI units, already
validated by the layer above. Kernels never validate, never do I/O, never draw random numbers,
and write into caller-allocated outputs.
"""
