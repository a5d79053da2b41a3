"""wrenchtab: wrench lookup tables and real-time current decoupling for maglev planar motors."""
__version__ = "0.1.0"

from .allocation import Allocation, allocate_currents, allocate_many, met_fraction
from .calibration import read_coil_positions
from .coil import CoilGeometry, coil_quadrature_rule
from .errors import (CoilIndexError, GeometryError, InputError, OutOfTableError, PoseError, PresetError,
                     TableError, WrenchtabError)
from .mover import Magnet, Mover, ROW_NAMES
from .presets import get_mover, get_stator
from .runtime import Decoupling, Table, decouple, load
from .sim import simulate
from .stator import Stator
from .unwrap import YawUnwrapper, unwrap_yaw
from .wrench import FieldModel, WrenchModel, describe, wrench_matrix

__all__ = [
    "CoilGeometry", "coil_quadrature_rule", "CoilIndexError", "GeometryError", "InputError", "OutOfTableError",
    "PoseError", "PresetError", "TableError", "WrenchtabError", "Magnet", "Mover", "ROW_NAMES",
    "get_mover", "get_stator", "Stator", "FieldModel", "WrenchModel", "describe", "wrench_matrix",
    "Decoupling", "Table", "decouple", "load", "__version__", "Allocation", "allocate_currents",
    "allocate_many", "met_fraction", "read_coil_positions", "YawUnwrapper", "unwrap_yaw", "simulate",
]
