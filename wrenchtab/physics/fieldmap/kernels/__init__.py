"""Numba kernels of the field-map model: the exact column integrals of cuboid fields, the map
build, the map lookups, the coverage check and the map wrench. They trust their inputs (see
``wrenchtab.physics.kernels``)."""
