"""The packed table and the per-call buffers: where every parameter, section and scratch slot is.

The runtime holds a table in three flat arrays and each call's data in two more:

* ``floats`` float64: the float parameters (``F_*``), then sections placed by the int parameters
  (array-centre grids, magnets, measured coil offsets, a coil table's stator);
* ``ints`` int64: the int parameters (``I_*``): counts, axis sizes, strides and orders, the
  offsets of the sections of ``floats`` and of the blocks of ``buf``, then the column maps;
* ``coeffs`` float64 or float32: the interpolation coefficients, from ``I_KOFF`` (a 64-byte line);
* ``buf`` float64: the pose in, K and K+ out, then the scratch of one call;
* ``ibuf`` int64: the clamp flag in, the status and the active coils' stator indices out.

This module is the one description of that layout. The Numba kernels read the fixed slots as
compile-time constants and everything that depends on the table's shape from ``ints``;
``Layout`` computes those shape-dependent offsets; the exported C decoupler's constants are
generated from the same slot lists (``c_defines``). Offsets of the fixed slots are assigned in
the order the slots are declared below; nothing is numbered by hand.
"""
from dataclasses import dataclass

import numpy as np


MAX_AXES = 6
MAX_TAPS = 4     # interpolation taps per axis: 2 (linear), 4 (cubic B-spline)
ORDER_LINEAR = 1
ORDER_CUBIC = 3
TAPS = {ORDER_LINEAR: 2, ORDER_CUBIC: 4}
ORDER_CODES = {"linear": ORDER_LINEAR, "cubic": ORDER_CUBIC}  # a table file's interpolation names


class SlotList:
    """Named slots laid out one after the other; ``add`` returns the new slot's offset."""

    def __init__(self, kind):
        self.kind = kind
        self.entries = []  # (name, offset, count, description)
        self.size = 0

    def add(self, name, count, description):
        off = self.size
        self.entries.append((name, off, count, description))
        self.size += count
        return off


# ---- status codes (shared with the C decoupler) ----------------------------------------------
STATUS = SlotList("status")
OK = STATUS.add("OK", 1, "ok")
ERR_NONFINITE = STATUS.add("ERR_NONFINITE", 1, "the pose has a NaN or infinite value")
ERR_X_RANGE = STATUS.add("ERR_X_RANGE", 1, "x beyond the outermost active array")
ERR_Y_RANGE = STATUS.add("ERR_Y_RANGE", 1, "y beyond the outermost active array")
ERR_Z_RANGE = STATUS.add("ERR_Z_RANGE", 1, "z outside the table")
ERR_ROLL_RANGE = STATUS.add("ERR_ROLL_RANGE", 1, "first-quadrant roll outside the table")
ERR_PITCH_RANGE = STATUS.add("ERR_PITCH_RANGE", 1, "first-quadrant pitch outside the table")
ERR_IMPOSSIBLE = STATUS.add("ERR_IMPOSSIBLE", 1, "a magnet would cut through the coil top")
ERR_SINGULAR = STATUS.add("ERR_SINGULAR", 1, "K K^T is (numerically) singular on the controlled rows")
ERR_SLOTS = STATUS.add("ERR_SLOTS", 1, "coil table: more coils in the activation square than the table has slots")
ERR_OFF_STATOR = STATUS.add("ERR_OFF_STATOR", 1, "coil table: the mover centre is beyond the stator's coils")
ERR_OVERLAP = STATUS.add("ERR_OVERLAP", 1, "fleet: two movers' magnet footprints overlap")
ERR_CLEARANCE = STATUS.add("ERR_CLEARANCE", 1, "fleet: two movers closer than the fleet's clearance")
STATUS_CODES = {name: off for name, off, _, _ in STATUS.entries}

# ---- int parameters (ints) -----------------------------------------------------------------------
INTS = SlotList("int")
I_NDIM = INTS.add("NDIM", 1, "number of table axes: 5 (x, y, z, roll, pitch) or 6 (+ yaw)")
I_NCOIL = INTS.add("NCOIL", 1, "n, active coils per decoupling (array size squared)")
I_ARRAY = INTS.add("ARRAY", 1, "side of the active coil array")
I_NCOLUMNS = INTS.add("NCOLUMNS", 1, "stator columns (coil index = row * columns + column)")
I_NXG = INTS.add("NXG", 1, "number of active-array centres along x")
I_NYG = INTS.add("NYG", 1, "number of active-array centres along y")
I_NROWS = INTS.add("NROWS", 1, "r, number of controlled wrench rows")
I_NMAG = INTS.add("NMAG", 1, "number of magnets (for the clearance check)")
I_SIZE = INTS.add("SIZE", MAX_AXES, "grid nodes on each axis (unused axes 0)")
I_NCOEF = INTS.add("NCOEF", MAX_AXES, "interpolation coefficients on each axis")
I_STRIDE = INTS.add("STRIDE", MAX_AXES, "stride of each axis in the coefficient grid, in poses")
I_ORDER = INTS.add("ORDER", MAX_AXES, "interpolation order of each axis: 1 linear, 3 cubic B-spline")
I_PERIODIC = INTS.add("PERIODIC", MAX_AXES, "1 for a periodic axis (its last node is its first)")
I_ROWS = INTS.add("ROWS", 6, "the controlled rows, 0-5 = Fx, Fy, Fz, Tx, Ty, Tz (first r used)")
I_NCORNER = INTS.add("NCORNER", 1, "corners of one interpolation: the product of the axes' taps")
I_NANGLE = INTS.add("NANGLE", 1, "corners of the angle axes (roll, pitch, yaw) alone")
I_GRIDS = INTS.add("GRIDS", 1, "offset in floats of the active-array centres: x (NXG values), then y")
I_MAGS = INTS.add("MAGS", 1, "offset in floats of the magnets, MAG_STRIDE values each")
I_KOFF = INTS.add("KOFF", 1, "offset in floats of the interpolation coefficients K")
I_CAL = INTS.add("CAL", 1, "offset in floats of measured coil offsets (stator coils, 3), 0 = ideal")
I_PERM = INTS.add("PERM", 1, "offset in ints of the column maps: per rotation k, per coil, its table column")
I_COILOFF = INTS.add("COILOFF", 1, "offset in ints of each active coil's stator index minus the array's first")
I_B_COILS = INTS.add("B_COILS", 1, "offset in buf of the active coils' stator indices (as floats)")
I_B_K = INTS.add("B_K", 1, "offset in buf of K (6, n) row-major")
I_B_KPT = INTS.add("B_KPT", 1, "offset in buf of K+ transposed (6, n) row-major")
I_B_ACC = INTS.add("B_ACC", 1, "offset in buf of the interpolated Q1 values (6 n)")
I_B_SCRATCH = INTS.add("B_SCRATCH", 1, "offset in buf of the Q1 pose and the array / rotation info")
I_B_TAPS = INTS.add("B_TAPS", 1, "offset in buf of the per-axis tap weights, then tap offsets")
I_B_PINV = INTS.add("B_PINV", 1, "offset in buf of the pseudoinverse scratch")
I_B_CORNERS = INTS.add("B_CORNERS", 1, "offset in buf of the corner weights, then corner offsets")
I_B_MEASURED = INTS.add("B_MEASURED", 1, "offset in buf of the measured-coil scratch")
I_BUF_SIZE = INTS.add("BUF_SIZE", 1, "length of buf")
I_KIND = INTS.add("KIND", 1, "table kind: 0 array (K of the active array), 1 coil (one coil's wrench in the mover frame)")
I_QSIGN = INTS.add("QSIGN", 1, "coil table: s with W(Rz90 c, Rz90 Q) = s Rz90 W(c, Q) (+1, -1), 0 = no quarter-turn reduction")
I_NSTATOR = INTS.add("NSTATOR", 1, "coil table: stator coils")
I_NROWS_ST = INTS.add("NROWS_ST", 1, "coil table: stator rows (coil index = row * NCOLUMNS + column)")
I_STATOR = INTS.add("STATOR", 1, "coil table: offset in floats of the stator coil top centres (NSTATOR, 3), m")
I_COIL_SCALE = INTS.add("COIL_SCALE", 1, "offset in floats of a factor per stator coil on its column of K (0: the coil is "
                        "disabled; else its gain, A carried per A commanded), 0 = none (a runtime setting: 0 in an "
                        "exported table)")
I_HEADER = INTS.size

# ---- float parameters (floats) ---------------------------------------------------------------------
FLOATS = SlotList("float")
F_ORIGIN = FLOATS.add("ORIGIN", MAX_AXES, "first node of each axis (m, rad; x, y relative to an array centre)")
F_STEP = FLOATS.add("STEP", MAX_AXES, "step of each axis (0 for a one-node axis)")
F_YAW_PERIOD = FLOATS.add("YAW_PERIOD", 1, "the mover's yaw period (rad); <= 0: no yaw axis")
F_TOL = FLOATS.add("TOL", 1, "tolerance (fraction of a step) at the range ends and for snapping to nodes")
F_RESERVED = FLOATS.add("RESERVED", 2, "0")
F_HALF_SIDE = FLOATS.add("HALF_SIDE", 1, "coil table: half side of the activation square (m), centred on the mover, turning with it")
F_STATOR_X0 = FLOATS.add("STATOR_X0", 1, "coil table: x of the stator's column 0 (m)")
F_STATOR_Y0 = FLOATS.add("STATOR_Y0", 1, "coil table: y of the stator's row 0 (m, the largest y)")
F_PITCH = FLOATS.add("PITCH", 1, "coil table: coil pitch (m)")
F_MARGIN = FLOATS.add("MARGIN", 1, "coil table: largest distance (m) of a coil from its ideal place (candidate search)")
F_MOVER_YAW_PERIOD = FLOATS.add("MOVER_YAW_PERIOD", 1, "the mover's yaw period (rad), 0 without a yaw axis (a coil table's "
                                "YAW_PERIOD is the coil's)")
F_HEADER = FLOATS.size

# one magnet (for the clearance check)
MAGNET = SlotList("magnet")
MAG_CENTER = MAGNET.add("CENTER", 3, "centre in the mover frame (m)")
MAG_AXES = MAGNET.add("AXES", 9, "its rotation, row-major: column j is the magnet's axis j in the mover frame")
MAG_HALF = MAGNET.add("HALF", 3, "half sizes along its axes (radius, radius, half height for a disc)")
MAG_IS_DISC = MAGNET.add("IS_DISC", 1, "1 disc, 0 cuboid")
MAG_STRIDE = MAGNET.size

# ---- ibuf ----------------------------------------------------------------------------------------
IBUF = SlotList("ibuf")
IB_CLAMP = IBUF.add("CLAMP", 1, "in: 1 clamps x, y, z, roll, pitch into the table")
IB_STATUS = IBUF.add("STATUS", 1, "out: status code")
IB_CLAMPED = IBUF.add("CLAMPED", 1, "out: 1 when the clamp moved a value into the table's range")
IB_COILS = IBUF.add("COILS", 0, "out: stator indices of the n active coils")

# ---- scratch of one call (buf), fixed part ------------------------------------------------------
B_POSE = 0        # pose in (6 values), at the start of the first block
SCRATCH = SlotList("scratch")
S_Q = SCRATCH.add("Q", 6, "the equivalent Q1 pose")
S_INFO = SCRATCH.add("INFO", 4, "first column, first row, rotation k, alternative k")
SCRATCH_FIXED = SCRATCH.size
TAPS_BLOCK = SlotList("taps")    # the per-axis taps of one interpolation
TAP_W = TAPS_BLOCK.add("W", MAX_AXES * MAX_TAPS, "weights, axis d from MAX_TAPS d")
TAP_O = TAPS_BLOCK.add("O", MAX_AXES * MAX_TAPS, "coefficient offsets (index * stride, in poses)")
TAP_N = TAPS_BLOCK.add("N", MAX_AXES, "number of taps of each axis")
TAP_CLAMPED = TAPS_BLOCK.add("CLAMPED", 1, "1 once a value of this call was clamped into its axis' range")
TAPS_SIZE = TAPS_BLOCK.size
PINV_FIXED = 48   # pseudoinverse scratch: 6 inverse norms, 36 Gram / Cholesky, 6 inverse pivots, + 6 n


# measured-coil scratch: per rotation k (4) the weights (AW) and offsets (AO) of the A angle
# corners, then a tail of per-rotation counts, statuses and done flags and the three angles
MEASURED_TAIL = SlotList("measured tail")
M_NANG = MEASURED_TAIL.add("NANG", 4, "angle corners of rotation k")
M_STATUS = MEASURED_TAIL.add("STATUS", 4, "status of the angles under rotation k")
M_HAVE = MEASURED_TAIL.add("HAVE", 4, "1 once rotation k's angle corners are computed")
M_ANG = MEASURED_TAIL.add("ANG", 3, "roll, pitch, yaw of S R")
M_POS = MEASURED_TAIL.add("POS", 16, "a column's position corners, 8 at a time: weights, then offsets (values)")


def measured_offsets(a):
    """Offsets in the measured-coil scratch for ``a`` angle corners per rotation."""
    tail = 8 * a
    return {"AW": 0, "AO": 4 * a, **{name: tail + off for name, off, _, _ in MEASURED_TAIL.entries}}


@dataclass(frozen=True)
class Layout:
    """Offsets of a table of ``n_coils`` active coils, axes of ``orders`` (one per table axis,
    ORDER_LINEAR or ORDER_CUBIC) and a ``n_grid`` + ``n_mag`` magnets parameter section.

    ``buffer_offsets`` are what the int slots ``I_B_*`` hold; ``buf`` is a multiple of 6 n long
    so that it can be viewed as (blocks, 6, n) with K in block ``k_block`` and K+ transposed in
    the next one.
    """

    n_coils: int
    orders: tuple

    @property
    def taps(self):
        return tuple(TAPS[o] for o in self.orders)

    @property
    def n_corners(self):
        return int(np.prod(self.taps))

    @property
    def n_angle_corners(self):
        return int(np.prod(self.taps[3:]))

    @property
    def pose_rows(self):
        """Rows of n at the start of buf: a whole (6, n) block (more for tiny n), holding the pose
        (6 values) and the active coils' stator indices (n values)."""
        n = self.n_coils
        return 6 * ((6 + n + 6 * n - 1) // (6 * n))

    @property
    def k_block(self):
        return self.pose_rows // 6

    def buffer_offsets(self):
        """{slot name: offset} of the blocks of buf (the I_B_* slots) and its length."""
        n = self.n_coils
        o = {"B_COILS": 6, "B_K": self.pose_rows * n}
        o["B_KPT"] = o["B_K"] + 6 * n
        o["B_ACC"] = o["B_KPT"] + 6 * n
        o["B_SCRATCH"] = o["B_ACC"] + 6 * n  # Q, INFO (S_*)
        o["B_TAPS"] = o["B_SCRATCH"] + SCRATCH_FIXED
        o["B_PINV"] = o["B_TAPS"] + TAPS_SIZE
        o["B_CORNERS"] = o["B_PINV"] + PINV_FIXED + 6 * n
        o["B_MEASURED"] = o["B_CORNERS"] + 2 * self.n_corners
        end = o["B_MEASURED"] + self.measured_size
        o["BUF_SIZE"] = 6 * n * (-(-end // (6 * n)))
        return o

    @property
    def measured_size(self):
        """Length of the measured-coil scratch (``measured_offsets``)."""
        return 8 * self.n_angle_corners + MEASURED_TAIL.size

    def measured_offsets(self):
        """Offsets within the measured-coil scratch: per rotation k (4) the weights (AW) and
        offsets (AO) of its A angle corners, their count, the angle status and a done flag, then
        the three angles."""
        return measured_offsets(self.n_angle_corners)

    @property
    def buf_size(self):
        return self.buffer_offsets()["BUF_SIZE"]

    @property
    def ibuf_size(self):
        return IB_COILS + self.n_coils


def c_defines():
    """The C preprocessor lines of the private layout header of the exported decoupler."""
    lines = []
    for block, prefix in ((INTS, "I_"), (FLOATS, "F_"), (MAGNET, "MAG_")):
        for name, off, count, doc in block.entries:
            lines.append(f"#define {prefix}{name} {off}  /* {doc}{'' if count == 1 else f' [{count}]'} */")
        lines.append(f"#define {prefix}{'HEADER' if prefix != 'MAG_' else 'STRIDE'} {block.size}")
    from .interpolate import KC_LANES
    from .pinv import PIVOT_RTOL
    from .fleet import PIVOT_RTOL as FLEET_PIVOT_RTOL
    for name, value in (("MAX_AXES", MAX_AXES), ("MAX_TAPS", MAX_TAPS), ("ORDER_LINEAR", ORDER_LINEAR),
                        ("ORDER_CUBIC", ORDER_CUBIC), ("PIVOT_RTOL", repr(float(PIVOT_RTOL))),
                        ("COIL_LANES", KC_LANES), ("FLEET_PIVOT_RTOL", repr(float(FLEET_PIVOT_RTOL)))):
        lines.append(f"#define {name} {value}")
    return lines


def c_status_enum():
    """The enumerators of the C status codes (public header): WT_OK, WT_ERR_NONFINITE, ..."""
    return [f"    WT_{name} = {off},  /* {doc} */" for name, off, _, doc in STATUS.entries]
