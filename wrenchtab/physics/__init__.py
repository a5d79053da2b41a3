"""The physics layer: what the machine is and the wrench its coils put on the mover.

Movers and their magnets (``mover``), coils (``coil``), stators (``stator``), the seeds' presets
(``presets``), measured coil positions (``coil_positions``), the orientation convention
(``rotation``), the mover's symmetries (``symmetry``) and the wrench model K(pose) with its field
models (``wrench_model``: the direct quadrature; ``fieldmap``: field maps of cuboid movers). Its
Numba kernels are in ``kernels`` (and ``fieldmap.kernels``). It imports no other layer.
"""
