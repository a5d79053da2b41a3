"""``wrenchtab.wrench`` moved to ``wrenchtab.physics.wrench_model``; this name stays for old imports."""
from wrenchtab.physics.wrench_model import (DEFAULT_NODES, DEFAULT_QUADRATURE, FIELDS, FieldModel,  # noqa: F401
                                            WrenchModel, check_poses, describe, wrench_matrix)
