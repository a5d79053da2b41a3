"""Where a coil meets the magnets: the coils' top faces against the magnets' boxes.

A coil is the prism of its rounded-square planform below its top face; the magnets sit above the
coils, so a coil cuts a magnet exactly when its top face reaches into one
(``kernels.coil_frame.coil_cuts_magnets``). The same test with every magnet's box reaching a depth
``below`` further down says whether a face comes that close to the magnets (the field maps'
smallest served distance).
"""
import numpy as np

from wrenchtab.physics.kernels import coil_frame as _fast
from wrenchtab.physics.rotation import euler_angles, rotation_matrices


def magnet_boxes(mover, below=0.0):
    """(centres (M, 3), axes (M, 3, 3), half sizes (M, 3)) of the mover's magnets as boxes in the mover
    frame, each reaching ``below`` (m) further down along the mover's z (a disc as its bounding box, so
    that a coil near a disc's rim may be counted as touching it)."""
    c = np.array([m.center for m in mover.magnets], dtype=float)
    frames = [m.kernel_frame() for m in mover.magnets]
    ax = np.array([f[0] for f in frames], dtype=float)
    half = np.array([f[1] for f in frames], dtype=float)
    if below:
        for m in range(len(c)):  # grow the box along the axis nearest the mover's z, downward
            k = int(np.argmax(np.abs(ax[m, 2])))
            half[m, k] += 0.5 * below
            c[m] -= 0.5 * below * np.sign(ax[m, 2, k]) * ax[m, :, k]
    return np.ascontiguousarray(c), np.ascontiguousarray(ax), np.ascontiguousarray(half)


def coil_cuts_magnets(mover, coil, nodes, below=0.0):
    """True where the top face of a coil at a coil-frame node (P, 6) (top centre in the mover frame;
    angles of its orientation there) reaches into a magnet grown ``below`` (m) downward."""
    nodes = np.ascontiguousarray(np.atleast_2d(nodes), dtype=float)
    out = np.zeros(len(nodes), dtype=np.int64)
    _fast.coil_cuts_magnets(nodes, coil.straight_half_length, coil.outer_corner_radius,
                            *magnet_boxes(mover, below), out)
    return out.astype(bool)


def coil_frame_nodes(poses, coil_xyz):
    """Coil-frame nodes (P, C, 6) of coils with top centres ``coil_xyz`` (P or 1, C, 3) (system frame)
    at mover ``poses`` (P, 6): R^T (c - p) and the x-y-z angles of R^T."""
    R = rotation_matrices(poses[:, 3:6])
    d = np.asarray(coil_xyz, dtype=float) - poses[:, None, :3]
    out = np.empty(d.shape[:2] + (6,))
    out[..., :3] = np.einsum("pji,pcj->pci", R, d)
    out[..., 3:] = euler_angles(np.ascontiguousarray(np.transpose(R, (0, 2, 1))))[:, None, :]
    return out
