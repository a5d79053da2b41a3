"""Exceptions a user can act on. All subclass ``ValueError`` so ``except ValueError`` works.

Message template: what was wrong, the value received, what was expected.
"""


class WrenchtabError(ValueError):
    """Base class of every error wrenchtab raises for bad input."""


class PresetError(WrenchtabError):
    """Unknown preset name or a malformed mover / stator / spec file."""


class GeometryError(WrenchtabError):
    """A coil, magnet or stator dimension that cannot describe a real device."""


class PoseError(WrenchtabError):
    """A pose that is not finite, has the wrong shape, or is physically impossible."""


class InputError(WrenchtabError):
    """A bad argument that is not a pose: a method name, a current limit, a wrench, a region."""


class CoilIndexError(WrenchtabError):
    """Coil indices outside the stator."""


class TableError(WrenchtabError):
    """A table file or spec that is missing, incomplete, corrupt or of an unknown version."""


class OutOfTableError(PoseError):
    """A pose outside the range a table covers."""
