"""Real-time decoupling from a coil-frame table: one coil's wrench as a function of its pose in
the mover frame, assembled into K for every active coil (thesis Section 4.3).

All coils are the same part, so the wrench on the mover of coil j (top centre c_j, axes along the
system's) at the mover pose (p, R) depends only on the coil's pose relative to the mover:
c = R^T (c_j - p) and Q = R^T. The table holds W(c, Q), the wrench per ampere in the mover frame
(torque about the mover origin), over c = (x, y, z) and the x-y-z Euler angles of Q. Per call:

1. the active coils: every stator coil whose centre lies inside the square of half side
   F_HALF_SIDE centred on the mover and turning with it (|c_x|, |c_y| <= half side), in stator
   index order, into the table's SLOTS columns (empty slots: coil -1, zero column);
2. per coil, when the mover maps onto s times itself under a quarter turn (I_QSIGN = s = +-1),
   the rotation S = Rz(-k 90 deg) that brings (c_x, c_y) into the first quadrant:
   W(c, Q) = s^k blkdiag(S^T, S^T) W(S c, S Q) (the angles of S Q are the same for every coil
   under one k, so they and their corners are computed once per k);
3. the coil's own four-fold symmetry: W(c, Q Rz(90 deg)) = W(c, Q), so the yaw of S Q is taken
   modulo 90 deg (F_YAW_PERIOD);
4. interpolation (``interpolate``'s taps; angle corners summed as 8-lane vectors per position
   corner, the table held as (nodes, KC_LANES): six values and two zeros per node);
5. K's column = blkdiag(R, R) W in the system frame; K+ as for any table (``pinv``).

Nothing is allocated; problems are reported by the returned status.
"""
import math

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.physics.kernels.coil_frame import coil_angles, mover_frame_point
from wrenchtab.physics.kernels.rotation import back_rotation, quadrant, rotate_xy, rotation_entries

from .interpolate import KC_LANES, angle_corners, interpolate_column, position_taps
from .layout import (B_POSE, ERR_IMPOSSIBLE, ERR_NONFINITE, ERR_OFF_STATOR, ERR_SLOTS, F_HALF_SIDE, F_MARGIN, F_ORIGIN,
                     F_PITCH, F_STEP, I_SIZE,
                     F_STATOR_X0, F_STATOR_Y0, F_YAW_PERIOD, I_B_COILS, I_B_CORNERS, I_B_K, I_B_KPT, I_B_MEASURED,
                     I_B_PINV, I_B_TAPS, I_KOFF, I_NANGLE, I_NCOIL, I_NCOLUMNS, I_NROWS_ST, I_QSIGN, I_STATOR, M_ANG,
                     M_HAVE, M_NANG, M_POS, M_STATUS, OK, TAPS_SIZE)
from .pinv import scale_columns, pinv_rows
from .quadrant import mover_clearance, pose_is_finite


@realtime_kernel
def _angle_corners(floats, ints, r, k, clamp, taps, scratch):
    """The angle part of every coil's cell under rotation k: the angles of S R^T and their corners
    (``interpolate.angle_corners``, offsets in the (nodes, KC_LANES) table)."""
    tail = 8 * ints[I_NANGLE]
    coil_angles(r, k, floats[F_YAW_PERIOD], scratch[tail + M_ANG:tail + M_ANG + 3])
    angle_corners(floats, ints, k, clamp, taps, scratch, KC_LANES)


@realtime_kernel
def candidate_range(p, lo, hi, first, step, n):
    """Indices i in [0, n) with first + i step within [p + lo, p + hi] (step may be negative)."""
    a = (p + lo - first) / step
    b = (p + hi - first) / step
    if a > b:
        a, b = b, a
    i0 = max(0, int(math.ceil(a)))
    i1 = min(n - 1, int(math.floor(b)))
    return i0, i1


@realtime_kernel
def coil_column(floats, ints, coeffs, r, cx, cy, cz, clamp, taps, scratch, Kout, stride, slot):
    """Steps 2-5 for one coil at (cx, cy, cz) in the mover frame (rotation entries ``r``): its column
    of K (system frame, before the coil's factor) into Kout[row * stride + slot]; returns a status.
    ``scratch`` holds the pose's angle corners per quarter turn (computed on first use)."""
    a = ints[I_NANGLE]
    tail = 8 * a
    qsign = ints[I_QSIGN]
    k = quadrant(cx, cy) if qsign != 0 else 0
    qx, qy = rotate_xy(cx, cy, k)
    if scratch[tail + M_HAVE + k] == 0.0:
        _angle_corners(floats, ints, r, k, clamp, taps, scratch)
    status = position_taps(floats, ints, qx, qy, cz, clamp, taps)
    if status == OK:
        status = int(scratch[tail + M_STATUS + k])
    if status != OK:
        return status
    w0, w1, w2, w3, w4, w5 = interpolate_column(coeffs, ints[I_KOFF], scratch, a * k, 4 * a + a * k,
                                                int(scratch[tail + M_NANG + k]), taps, KC_LANES, tail + M_POS)
    c_, s_ = back_rotation(k)  # S^T = [[c, s], [-s, c]]
    sign = 1.0 if (qsign >= 0 or k % 2 == 0) else -1.0
    f0 = sign * (c_ * w0 + s_ * w1)
    f1 = sign * (-s_ * w0 + c_ * w1)
    f2 = sign * w2
    t0 = sign * (c_ * w3 + s_ * w4)
    t1 = sign * (-s_ * w3 + c_ * w4)
    t2 = sign * w5
    Kout[slot] = r[0] * f0 + r[1] * f1 + r[2] * f2                  # blkdiag(R, R) W
    Kout[stride + slot] = r[3] * f0 + r[4] * f1 + r[5] * f2
    Kout[2 * stride + slot] = r[6] * f0 + r[7] * f1 + r[8] * f2
    Kout[3 * stride + slot] = r[0] * t0 + r[1] * t1 + r[2] * t2
    Kout[4 * stride + slot] = r[3] * t0 + r[4] * t1 + r[5] * t2
    Kout[5 * stride + slot] = r[6] * t0 + r[7] * t1 + r[8] * t2
    return OK


@realtime_kernel
def coil_columns(floats, ints, coeffs, pose, clamp, coils, Kout, taps, scratch):
    """Steps 1-4 and the columns of K (system frame) for the active coils; returns a status."""
    slots = ints[I_NCOIL]
    r = rotation_entries(pose[3], pose[4], pose[5])
    a = ints[I_NANGLE]
    tail = 8 * a
    for k in range(4):
        scratch[tail + M_HAVE + k] = 0.0
    half = floats[F_HALF_SIDE]
    pitch = floats[F_PITCH]
    ncol = ints[I_NCOLUMNS]
    nrow = ints[I_NROWS_ST]
    x0 = floats[F_STATOR_X0]
    y0 = floats[F_STATOR_Y0]
    # the mover centre must be over the stator's coils (within half a pitch of the outermost ones)
    if pose[0] < x0 - 0.5 * pitch or pose[0] > x0 + (ncol - 0.5) * pitch:
        return ERR_OFF_STATOR
    if pose[1] > y0 + 0.5 * pitch or pose[1] < y0 - (nrow - 0.5) * pitch:
        return ERR_OFF_STATOR
    reach = half * math.sqrt(2.0) + floats[F_MARGIN] + 0.05 * pitch
    c0, c1 = candidate_range(pose[0], -reach, reach, x0, pitch, ncol)
    r0, r1 = candidate_range(pose[1], -reach, reach, y0, -pitch, nrow)
    st_at = ints[I_STATOR]
    slot = 0
    for row in range(r0, r1 + 1):
        for col in range(c0, c1 + 1):
            j = row * ncol + col
            o = st_at + 3 * j
            dx = floats[o] - pose[0]
            dy = floats[o + 1] - pose[1]
            dz = floats[o + 2] - pose[2]
            cx, cy, cz = mover_frame_point(r, dx, dy, dz)   # c = R^T (c_j - p)
            if abs(cx) > half or abs(cy) > half:
                continue
            if slot == slots:
                return ERR_SLOTS
            coils[slot] = j
            status = coil_column(floats, ints, coeffs, r, cx, cy, cz, clamp, taps, scratch, Kout, slots, slot)
            if status != OK:
                return status
            slot += 1
    for m in range(slot, slots):
        coils[m] = -1.0
        for row6 in range(6):
            Kout[row6 * slots + m] = 0.0
    return OK


@realtime_kernel
def coil_wrench_buf(floats, ints, coeffs, buf, clamp):
    """K and the active coils of a coil table on ``buf`` (``decouple_coil_buf`` without K+); returns a status."""
    slots = ints[I_NCOIL]
    pose = buf[B_POSE:B_POSE + 6]
    if not pose_is_finite(pose):
        return ERR_NONFINITE
    if mover_clearance(pose, floats, ints) < 0.0:
        return ERR_IMPOSSIBLE
    coils = buf[ints[I_B_COILS]:ints[I_B_COILS] + slots]
    Kout = buf[ints[I_B_K]:ints[I_B_K] + 6 * slots]
    taps = buf[ints[I_B_TAPS]:ints[I_B_TAPS] + TAPS_SIZE]
    status = coil_columns(floats, ints, coeffs, pose, clamp, coils, Kout, taps, buf[ints[I_B_MEASURED]:])
    if status != OK:
        return status
    scale_columns(floats, ints, coils, Kout, slots)
    return OK


@realtime_kernel
def pinv_buf(ints, buf):
    """K+ (transposed) of the K on ``buf``, into its place on ``buf`` (any table); returns a status."""
    nc = ints[I_NCOIL]
    return pinv_rows(buf[ints[I_B_K]:ints[I_B_K] + 6 * nc], nc, ints, buf[ints[I_B_KPT]:ints[I_B_KPT] + 6 * nc],
                     buf[ints[I_B_PINV]:ints[I_B_CORNERS]])


@realtime_kernel
def decouple_coil_buf(floats, ints, coeffs, buf, clamp):
    """The control-cycle computation of a coil table on ``buf``; returns a status."""
    status = coil_wrench_buf(floats, ints, coeffs, buf, clamp)
    if status != OK:
        return status
    return pinv_buf(ints, buf)


@realtime_kernel
def table_reach(floats, ints):
    """A coil table's reach (m): the half side of the square in the mover frame within which its x, y
    range gives any coil's column (both quadrant ends when it has no quarter-turn reduction)."""
    reach = math.inf
    for d in range(2):
        lo = floats[F_ORIGIN + d]
        hi = lo + (ints[I_SIZE + d] - 1) * floats[F_STEP + d]
        reach = min(reach, hi if ints[I_QSIGN] != 0 else min(-lo, hi))
    return reach


@realtime_kernel
def link_columns(floats, ints, coeffs, buf, clamp, coils, k, n, mark, K, col):
    """Mover k's columns of the coils of the other movers' active sets that lie within its table's
    reach (``table_reach``, a square turning with the mover) but
    outside its own activation square, after ``coil_wrench_buf`` on ``buf`` (mover k's pose and
    angle corners): into K[k, :, n + l] and coils[k, n + l] (l = 0, 1, ...), each scaled by its
    coil's factor. ``coils`` (N, W): slots 0 .. n - 1 the active sets (padded with -1), the rest the
    links (reset here); ``mark`` stator-wide int
    scratch holding -1 on entry and on return; ``col`` (7,) scratch. Returns the number of links,
    or -status when a column is refused."""
    N = coils.shape[0]
    W = coils.shape[1]
    for s in range(n, W):
        coils[k, s] = -1
        for q in range(6):
            K[k, q, s] = 0.0
    half = floats[F_HALF_SIDE]
    reach = table_reach(floats, ints)
    if reach <= half:
        return 0
    for s in range(n):
        c = coils[k, s]
        if c >= 0:
            mark[c] = k
    pose = buf[B_POSE:B_POSE + 6]
    r = rotation_entries(pose[3], pose[4], pose[5])
    taps = buf[ints[I_B_TAPS]:ints[I_B_TAPS] + TAPS_SIZE]
    scratch = buf[ints[I_B_MEASURED]:]
    st_at = ints[I_STATOR]
    links = 0
    status = OK
    for other in range(N):
        if other == k:
            continue
        for s in range(n):
            if status != OK:
                break
            c = coils[other, s]
            if c < 0 or mark[c] >= 0:
                continue
            o = st_at + 3 * c
            cx, cy, cz = mover_frame_point(r, floats[o] - pose[0], floats[o + 1] - pose[1], floats[o + 2] - pose[2])
            if abs(cx) > reach or abs(cy) > reach or (abs(cx) <= half and abs(cy) <= half):
                continue
            status = coil_column(floats, ints, coeffs, r, cx, cy, cz, clamp, taps, scratch, col, 1, 0)
            if status != OK:
                continue
            col[6] = c
            scale_columns(floats, ints, col[6:7], col[0:6], 1)
            mark[c] = k
            coils[k, n + links] = c
            for q in range(6):
                K[k, q, n + links] = col[q]
            links += 1
    for s in range(n + links):
        c = coils[k, s]
        if c >= 0:
            mark[c] = -1
    return links if status == OK else -status
