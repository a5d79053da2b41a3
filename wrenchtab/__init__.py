"""wrenchtab: wrench lookup tables and real-time current decoupling for maglev planar motors.

A Lorentz-force planar motor levitates a permanent-magnet mover over a floor of coils. Each coil's
current pushes on the mover with a wrench (force and torque) that depends on the mover's pose:
the columns of the wrench matrix K (6 x active coils). wrenchtab computes K from the physics,
tabulates it offline, and at run time looks it up and inverts it (K+ = K^T (K K^T)^-1) to turn
the wrench a controller wants into coil currents. Everything is in SI: m, rad, T, A, N, N m, kg.

Quick start
-----------
Build a table once (shell, a few minutes)::

    wrenchtab build --mover four_disc -j 2        # tables/four_disc.toml -> tables/four_disc.h5

Then, in Python::

    import wrenchtab
    table = wrenchtab.load("tables/four_disc.h5")
    d = table.decouple([0.01, 0.02, 0.025, 0.0, 0.0, 0.3])   # x, y, z (m), roll, pitch, yaw (rad)
    d.coils, d.K, d.K_pinv                                    # active coils, K (6 x 16), K+ (16 x 6)
    i = d.currents([0, 0, 9.71, 0, 0, 0])                    # currents (A) for a wrench (N, N m)
    i = d.currents([0, 0, 9.71, 0, 0, 0], limit=9.0)          # ... within the amplifiers' 9 A

    # straight from the physics (slow, the reference the tables are checked against)
    K, coils = wrenchtab.wrench_matrix("four_disc", "proto64", [0.01, 0.02, 0.025, 0, 0, 0], return_coils=True)

    # fly an experiment of the paper in closed loop
    r = wrenchtab.simulate("paper-four-yaw", table="tables/four_disc.h5")
    r.summary["tracking_error"]

A coil that fails is dropped from the allocation with ``table.set_disabled_coils([...])``; several
movers on one stator are decoupled jointly where their coils meet with ``wrenchtab.Fleet``.
The command line does the same (``wrenchtab --help``): ``describe``, ``wrench``, ``build``,
``plan``, ``verify``, ``decouple``, ``export`` (a C99 decoupler for a real-time target) and
``simulate``. The README walks through a first session; docs/ holds the physics, the file
formats and the architecture.
"""
from .base.version import __version__
from .errors import (CoilIndexError, GeometryError, InputError, OutOfTableError, PoseError, PresetError, TableError,
                     WrenchtabError)
from .physics.coil import CoilGeometry, coil_quadrature_rule
from .physics.coil_positions import read_coil_positions
from .physics.mover import ROW_NAMES, Magnet, Mover
from .physics.presets import get_mover, get_stator
from .physics.stator import Stator
from .physics.wrench_model import FieldModel, WrenchModel, describe, wrench_matrix
from .runtime.allocation import Allocation, allocate_currents, allocate_many, allocate_stacked, met_fraction
from .runtime.fleet import Fleet, FleetDecoupling
from .runtime.interaction import InteractionTable
from .runtime.table import Decoupling, Table, decouple, load
from .runtime.yaw_unwrap import YawUnwrapper, unwrap_yaw
from .sim import simulate


__all__ = [
    "Fleet", "FleetDecoupling", "InteractionTable", "allocate_stacked",
    "CoilGeometry", "coil_quadrature_rule", "CoilIndexError", "GeometryError", "InputError", "OutOfTableError",
    "PoseError", "PresetError", "TableError", "WrenchtabError", "Magnet", "Mover", "ROW_NAMES",
    "get_mover", "get_stator", "Stator", "FieldModel", "WrenchModel", "describe", "wrench_matrix",
    "Decoupling", "Table", "decouple", "load", "__version__", "Allocation", "allocate_currents",
    "allocate_many", "met_fraction", "read_coil_positions", "YawUnwrapper", "unwrap_yaw", "simulate",
]
