"""Run-time mover-mover wrench: an interaction table (``wrenchtab.tables.interaction``) served by a kernel."""
import json

import numpy as np

from wrenchtab.errors import InputError, PoseError
from wrenchtab.physics.presets import get_mover, mover_from_dict

from .kernels import interaction as _fast


def envelope(W):
    """(n_c,) the clearance envelope of an interaction table W (n_c, n_theta, n_psi, 6): the rms of the
    force components over each clearance's nodes (a slice without force: the smallest positive rms of
    the others, 1 when there is none). Smooth in clearance, positive, in the force's units."""
    g = np.sqrt(np.mean(np.asarray(W, dtype=np.float64)[..., :3] ** 2, axis=(1, 2, 3)))
    positive = g[np.isfinite(g) & (g > 0.0)]
    floor = positive.min() if positive.size else 1.0
    return np.where(np.isfinite(g) & (g > 0.0), g, floor)


def _same(a, b):
    return json.dumps(a.describe(), sort_keys=True) == json.dumps(b.describe(), sort_keys=True)


class InteractionTable:
    """The magnetic wrench of a source mover on a target mover over clearance, bearing and relative
    yaw (level flight at one height; see ``wrenchtab.tables.interaction``).

    ``InteractionTable.load(path)`` or ``InteractionTable(table_dict)``; ``wrench(source_pose,
    target_pose)`` (6,) N, N m (force on the target, torque about its origin, system frame)."""

    def __init__(self, table, path=None):
        self.path = path
        self.W = np.ascontiguousarray(table["W"], dtype=np.float64)
        if self.W.ndim != 4 or self.W.shape[3] != 6 or self.W.shape[0] < 3:
            raise InputError(f"interaction table W has shape {self.W.shape}; expected (n_c >= 3, n_bearing, n_yaw, 6)")
        if not np.all(np.isfinite(self.W)):
            raise InputError("interaction table W holds values that are not finite")
        g = envelope(self.W)
        self.V = np.ascontiguousarray(self.W / g[:, None, None, None])    # what the kernel interpolates
        self.log_g = np.log(g)
        self.c_min = float(table["c_min_m"])
        self.c_max = float(table["c_max_m"])
        self.period = float(table["period_rad"])
        self.signs = tuple(int(s) for s in table["quarter_turn_signs"])
        self.source = table["source"] if hasattr(table["source"], "magnets") else mover_from_dict(table["source"])
        self.target = table["target"] if hasattr(table["target"], "magnets") else mover_from_dict(table["target"])
        self._bounds = np.array([self.source.xy_bounds(), self.target.xy_bounds()])
        self._scratch = np.zeros((2, 4, 2))
        self._weights = np.zeros((3, 4))
        self._index = np.zeros((3, 4), dtype=np.int64)
        self._acc = np.zeros((3, 6))
        self._poses = np.zeros((2, 6))

    @classmethod
    def load(cls, path):
        from wrenchtab.tables.interaction import read_interaction_table
        return cls(read_interaction_table(path), path=str(path))

    def serves(self, source, target):
        """True when this table is for ``source``'s magnets acting on ``target``'s."""
        return _same(self.source, get_mover(source)) and _same(self.target, get_mover(target))

    def wrench(self, source_pose, target_pose):
        """(6,) the source's wrench on the target at these poses (m, rad; system frame)."""
        try:
            self._poses[0] = source_pose
            self._poses[1] = target_pose
        except (TypeError, ValueError):
            raise PoseError(f"poses {source_pose!r:.40}, {target_pose!r:.40}; expected 6 numbers each "
                            "(m, rad)") from None
        if not np.all(np.isfinite(self._poses)):
            raise PoseError("poses are not finite; expected finite numbers (m, rad)")
        out = np.zeros(6)
        c = self.into(self._bounds, self._poses, 0, 1, out)
        self.check(c, 0, 1)
        return out

    def into(self, bounds, poses, a, b, out):
        """Kernel call: the wrench of mover a on mover b (rows of ``bounds`` (N, 4), ``poses`` (N, 6))
        into ``out`` (6,); returns the clearance or a negative code (``check``)."""
        s_s, s_t = self.signs
        return _fast.pair_wrench(self.V, self.log_g, self.c_min, self.c_max, self.period, s_s, s_t, bounds, poses,
                                 a, b, self._scratch, self._weights, self._index, self._acc, out)

    def check(self, code, a, b):
        if code == -1.0:
            raise PoseError(f"movers {a} and {b} overlap; the interaction table serves separated movers")
        if code <= -2.0:
            raise PoseError(f"movers {a} and {b} are {(-2.0 - code) * 1e3:.2f} mm apart edge to edge, closer than "
                            f"the interaction table's {self.c_min * 1e3:g} mm"
                            + (f" ({self.path})" if self.path else ""))
