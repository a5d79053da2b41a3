"""Numba kernels of the physics layer: magnet fields, the direct quadrature wrench, rotations and
the coil-frame geometry.

Everything in the kernel packages trusts its inputs: C-contiguous float64 arrays in SI units,
already validated by the layer above. Kernels never validate, never do I/O, never draw random
numbers, and write into caller-allocated outputs. They import only numpy, numba, math, the jit
policy (``wrenchtab.base.jit``) and kernels of their own or a lower layer.
"""
