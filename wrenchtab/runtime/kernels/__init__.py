"""Numba kernels of the runtime: the real-time lookup pipeline (quadrant, interpolation, coil
tables, pseudoinverse), current allocation, and the packed layout they read. Compiled without
reference counting (``realtime_kernel``), allocation-free; they trust their inputs (see
``wrenchtab.physics.kernels``)."""
