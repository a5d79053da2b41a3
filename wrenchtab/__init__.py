"""wrenchtab: wrench lookup tables and real-time current decoupling for maglev planar motors."""
from .base.version import __version__
from .errors import (CoilIndexError, GeometryError, InputError, OutOfTableError, PoseError, PresetError, TableError,
                     WrenchtabError)
from .physics.coil import CoilGeometry, coil_quadrature_rule
from .physics.coil_positions import read_coil_positions
from .physics.mover import ROW_NAMES, Magnet, Mover
from .physics.presets import get_mover, get_stator
from .physics.stator import Stator
from .physics.wrench_model import FieldModel, WrenchModel, describe, wrench_matrix
from .runtime.allocation import Allocation, allocate_currents, allocate_many, met_fraction
from .runtime.table import Decoupling, Table, decouple, load
from .runtime.yaw_unwrap import YawUnwrapper, unwrap_yaw
from .sim import simulate


__all__ = [
    "CoilGeometry", "coil_quadrature_rule", "CoilIndexError", "GeometryError", "InputError", "OutOfTableError",
    "PoseError", "PresetError", "TableError", "WrenchtabError", "Magnet", "Mover", "ROW_NAMES",
    "get_mover", "get_stator", "Stator", "FieldModel", "WrenchModel", "describe", "wrench_matrix",
    "Decoupling", "Table", "decouple", "load", "__version__", "Allocation", "allocate_currents",
    "allocate_many", "met_fraction", "read_coil_positions", "YawUnwrapper", "unwrap_yaw", "simulate",
]
