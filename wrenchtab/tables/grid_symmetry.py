"""Exact symmetries of a table grid: which grid poses a build copies instead of computing.

Which symmetries a mover has is physics (``wrenchtab.physics.symmetry``); this module uses them.

A build computes each physical configuration once. Two symmetries are used; both are exact, so
a copied entry equals the direct computation up to rounding (a few 1e-16 relative):

* **yaw period**: when the yaw axis spans one symmetry period of the mover, its last slice is the
  first one again (the same physical poses).
* **diagonal mirror** x <-> y: the reflection M in the vertical plane x = y maps the square
  active array onto itself (coil at (a, b) <-> coil at (b, a)) and, for a mover that is mirror
  symmetric, the pose (x, y, z, roll, 0, yaw) onto (y, x, z, 0, -roll, -yaw) and (x, y, z, 0,
  pitch, yaw) onto (y, x, z, -pitch, 0, -yaw): M Rx(a) M = Ry(-a), M Ry(a) M = Rx(-a),
  M Rz(a) M = Rz(-a), so both images are grid nodes when the roll and pitch axes are the same
  symmetric set (a pose with both roll and pitch non-zero has no node as its image). A reflection
  reverses both the magnets' magnetisation (a pseudovector) and the coil's sense of current, so
  the wrench per ampere of the mirrored coil on the mirrored mover is the mirrored wrench: force
  M F, torque -M T (a pseudovector again). With K's rows (Fx, Fy, Fz, Tx, Ty, Tz) that is
  K'[:, sigma(j)] = (Fy, Fx, Fz, -Ty, -Tx, -Tz) of K[:, j].

Of a node and its mirror image, the one earlier in flat C order is computed and the other copied.
"""
import numpy as np

from wrenchtab.physics.symmetry import mover_is_mirror_symmetric


ROW_MAP = np.array([1, 0, 2, 4, 3, 5])            # K' row r = sign[r] * K row ROW_MAP[r]
ROW_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
_BLOCK = 1 << 16


def _zero_index(values):
    hit = np.flatnonzero(np.abs(values) <= 1e-15)
    return int(hit[0]) if len(hit) else -1


def mirror_applies(spec):
    """True when a build of ``spec`` may copy mirror images (see the module docstring)."""
    x, y, roll, pitch = (spec.axes[i].values for i in (0, 1, 3, 4))
    if not (np.array_equal(x, y) and np.array_equal(roll, pitch)):
        return False
    if not np.allclose(roll, -roll[::-1], rtol=0, atol=1e-12) or _zero_index(roll) < 0:
        return False
    if len(spec.axes) == 6 and spec.axes[5].size > 1 and not spec.yaw_wraps:
        return False
    if len(spec.axes) == 6 and spec.axes[5].size == 1 and _zero_index(spec.axes[5].values) < 0:
        return False
    return mover_is_mirror_symmetric(spec.mover, spec.model)


def coil_mirror(centers):
    """Permutation sigma of the active coils under x <-> y: coil sigma[j] sits at the mirror image
    of coil j (``centers`` (n, 3), relative to the array centre)."""
    c = np.asarray(centers)
    sigma = np.empty(len(c), dtype=np.int64)
    for j in range(len(c)):
        d = np.abs(c[:, 0] - c[j, 1]) + np.abs(c[:, 1] - c[j, 0])
        sigma[j] = int(np.argmin(d))
        if d[sigma[j]] > 1e-9:
            raise ValueError("the active array is not symmetric about x = y")
    return sigma


def mirror_K(K, sigma):
    """K (..., 6, n) of the mirror images: K'[..., :, sigma[j]] = ROW_SIGN * K[..., ROW_MAP, j]."""
    out = np.empty_like(K)
    out[..., :, sigma] = ROW_SIGN[:, None] * K[..., ROW_MAP, :]
    return out


class GridSources:
    """Which grid nodes a build of ``spec`` computes, and where every node's K comes from.

    ``computed`` (bool, over the full grid in flat C order) marks the computed nodes; the
    computed data are stored in that order (``n_computed`` of them).
    """

    def __init__(self, spec):
        self.shape = spec.shape
        self.n_poses = spec.n_poses
        self.yaw_wraps = spec.yaw_wraps
        self.mirror = mirror_applies(spec)
        self.sigma = coil_mirror(spec.local_coil_centers()) if self.mirror else None
        if self.mirror:
            roll = spec.axes[3].values
            self._zero = _zero_index(roll)
            # index of -v for each value v of the (shared) roll / pitch axis
            self._neg = np.array([int(np.argmin(np.abs(roll + v))) for v in roll])
        # in blocks, so that only the mask, the ranks and the computed list (<= 17 bytes per pose)
        # span the whole grid
        self.computed = np.empty(self.n_poses, dtype=bool)
        self.n_mirrored = 0
        for start in range(0, self.n_poses, _BLOCK):
            flat = np.arange(start, min(self.n_poses, start + _BLOCK))
            src, mirrored = self._image(flat)
            self.computed[start:start + len(flat)] = (src == flat) & ~mirrored
            self.n_mirrored += int(mirrored.sum())
        self._rank = np.cumsum(self.computed, dtype=np.int64) - 1
        self._computed_flat = np.flatnonzero(self.computed)
        self.n_computed = int(self._rank[-1] + 1)
        self.n_yaw_copies = self.n_poses - self.n_computed - self.n_mirrored

    def _image(self, flat):
        """Full-grid flat index of the node each node's K is copied from (itself when computed),
        and whether it is mirrored."""
        idx = list(np.unravel_index(flat, self.shape))
        if self.yaw_wraps:
            idx[5] = np.where(idx[5] == self.shape[5] - 1, 0, idx[5])
        same = np.ravel_multi_index(idx, self.shape)
        mirrored = np.zeros(len(flat), dtype=bool)
        if not self.mirror:
            return same, mirrored
        ok = (idx[3] == self._zero) | (idx[4] == self._zero)
        img = [idx[1], idx[0], idx[2], self._neg[idx[4]], self._neg[idx[3]]]
        if len(self.shape) == 6:
            nw = self.shape[5] - 1 if self.yaw_wraps else 1  # yaw -> -yaw modulo the period
            img.append(np.where(idx[5] == 0, 0, nw - idx[5]))
        other = np.ravel_multi_index(img, self.shape)
        mirrored = ok & (other < same)
        return np.where(mirrored, other, same), mirrored

    def computed_nodes(self, start, stop):
        """Full-grid flat indices of computed nodes start .. stop-1 (in computed order)."""
        return self._computed_flat[start:stop]

    def sources(self, start, stop):
        """For full-grid nodes start .. stop-1: the computed index their K comes from, and
        whether it is mirrored."""
        src, mirrored = self._image(np.arange(start, stop))
        return self._rank[src], mirrored
