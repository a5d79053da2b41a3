"""Symmetries of a mover, checked magnet by magnet from its description.

* **x <-> y mirror** (``mover_is_mirror_symmetric``): every magnet has a partner of the same
  remanence at the mirrored centre, with the mirrored magnetisation direction and shape. The
  paper's magnetic-node discs (a staircase polygon, not symmetric about the diagonal) break it at
  the 1e-3 level, so a mover with node discs has none.
* **quarter turn** (``quarter_turn_sign``): a turn of 90 degrees about the mover's z axis maps
  the magnets onto themselves (+1), or onto themselves with every magnetisation reversed (-1: a
  2-D Halbach array of 6 x 6 poles).

The table layer copies grid nodes by these (``wrenchtab.tables.grid_symmetry``), the field maps
store one quadrant by the quarter turn, and coil tables fold their x, y range by it.
"""
import numpy as np


MIRROR = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
QUARTER_TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_TOL = 1e-12


def mover_is_mirror_symmetric(mover, model):
    """True when ``mover`` (with the field ``model``) is symmetric under the x <-> y mirror."""
    if model.field == "nodes" and any(m.shape == "disc" for m in mover.magnets):
        return False
    frames = [(m, *m.kernel_frame()) for m in mover.magnets]
    for m, rot, half in frames:
        c = MIRROR @ m.center
        axes = MIRROR @ rot  # mirrored kernel-frame axes; column 2 is the partner's magnetisation
        mag = MIRROR @ m.magnetization
        if not any(_same_magnet(m, c, axes, half, mag, p, prot, phalf) for p, prot, phalf in frames):
            return False
    return True


def _same_magnet(m, c, axes, half, mag, p, prot, phalf):
    if p.shape != m.shape or abs(p.remanence - m.remanence) > _TOL * m.remanence:
        return False
    if np.abs(p.magnetization - mag).max() > _TOL:    # the whole direction, tilt included
        return False
    if np.abs(p.center - c).max() > _TOL or np.abs(prot[:, 2] - axes[:, 2]).max() > _TOL:
        return False
    if abs(phalf[2] - half[2]) > _TOL:
        return False
    if m.shape == "disc":  # axisymmetric about its magnetisation axis
        return abs(phalf[0] - half[0]) <= _TOL
    for i in (0, 1):  # the two other box axes, each up to sign and order
        if not any(abs(abs(prot[:, j] @ axes[:, i]) - 1.0) <= _TOL and abs(phalf[j] - half[i]) <= _TOL
                   for j in (0, 1)):
            return False
    return True


def quarter_turn_sign(mover):
    """s = +1 when a quarter turn about the mover's z axis maps its magnets onto themselves, -1
    when onto themselves with every magnetisation reversed (a 2-D Halbach array of 6 x 6 poles),
    0 otherwise. Checked magnet by magnet (place, shape, size, remanence, magnetisation axis)."""
    frames = [(m, *m.kernel_frame()) for m in mover.magnets]
    signs = set()
    for m, rot, half in frames:
        c = QUARTER_TURN @ m.center
        axes = QUARTER_TURN @ rot
        found = None
        for sign in (1.0, -1.0):
            flipped = axes * np.array([1.0, sign, sign])  # the same box, magnetised the other way when -1
            mag = sign * (QUARTER_TURN @ m.magnetization)
            if any(_same_magnet(m, c, flipped, half, mag, p, prot, phalf) for p, prot, phalf in frames):
                found = sign
                break
        if found is None:
            return 0
        signs.add(found)
    return int(signs.pop()) if len(signs) == 1 else 0
