"""Field maps of a cuboid mover: the wrench matrix for many magnets at small gaps, in milliseconds.

The direct model costs (quadrature points) x (magnets) per pose; for the 120-magnet Halbach
array that is seconds, and its default quadrature is not converged below a few millimetres of
gap. The map model instead

* integrates the field **exactly along the coil height**: for a vertical line of the mover frame,
  int B dz and int z B_z dz have closed forms per cuboid vertex (``kernels.column_integrals``);
* tabulates those integrals **once per mover** on lateral grids at a ladder of depths below the
  magnets (the *field maps*: A = int B dz and P4, see ``kernels.column_integrals``), built by a lattice
  convolution of per-vertex kernel grids, and, for tilted movers, the depth moments
  Q_n = int tau^n B (n = 1, 2, 3, the *moment maps*) by depth quadrature of A;
* sums the coil as **columns** of its planform on a rule chosen from the coil's effective gap
  (``column_rules``), each column from map lookups (bicubic in-plane, quadratic over
  three depth levels), with a lateral Taylor series in the tilt for tilted columns
  (``kernels.map_wrench``).

Every map set is cached on disk, keyed by a hash of the mover's magnets, the map settings and
the coil height (``$WRENCHTAB_CACHE`` or ``~/.cache/wrenchtab``, ``fieldmaps/``); a corrupt or
foreign file is rebuilt. Poses or coils the maps do not cover raise ``PoseError`` naming the
quantity, its value and the covered range. The physics, the rules and the error budget are in
docs/field-map.md.

The package, one job per module: ``settings`` (MapSettings), ``lattice`` (the mover as the maps
see it), ``plan`` (depth ladders and grids), ``build`` (the map sets), ``cache`` (the disk cache),
``column_rules`` (the coil's columns) and ``model`` (MapWrenchModel); the Numba kernels are in
``kernels``.
"""
from wrenchtab.physics.fieldmap.build import ZFAR_DEPTH, _Builder, build_map_set
from wrenchtab.physics.fieldmap.cache import (FORMAT, FORMAT_VERSION, cache_dir, cache_path, forget_loaded,
                                              load_or_build, map_identity, map_key)
from wrenchtab.physics.fieldmap.lattice import MoverLayout, map_support, mover_layout
from wrenchtab.physics.fieldmap.model import MapWrenchModel
from wrenchtab.physics.fieldmap.plan import Grid, MapPlan, depth_levels, plan_maps
from wrenchtab.physics.fieldmap.settings import DEFAULT_COLUMN_SPACING, MapSettings


__all__ = ["MapSettings", "MapWrenchModel", "map_support", "mover_layout", "plan_maps", "build_map_set",
           "cache_dir", "cache_path", "load_or_build", "forget_loaded", "map_identity", "map_key", "Grid",
           "MapPlan", "MoverLayout", "depth_levels", "DEFAULT_COLUMN_SPACING", "FORMAT", "FORMAT_VERSION",
           "ZFAR_DEPTH"]
