"""The table layer: what a lookup table holds and how it is built and stored.

Declarative specs (``spec``), the grid's exact symmetries (``grid_symmetry``), a coil table's
view of a pose (``coil_frame``), the parallel resumable builder (``builder``), the HDF5 file
format (``tablefile``) and the interpolating splines of cubic axes (``splines``). It uses the
physics layer and nothing above it.
"""
