"""Real-time decoupling from a Q1 lookup table (paper Section 4.4, Steps 1-4, done exactly).

One call per control cycle: pose -> active array -> equivalent Q1 pose (90-degree rotation of
position *and* orientation, Euler angles re-extracted, yaw reduced by the mover's period) ->
multilinear interpolation -> rows rotated back and columns remapped -> K+ = K^T (K K^T)^-1 by
Cholesky. Nothing is allocated; problems are reported by the returned status code. The kernels
are ``realtime_kernel``s: compiled without reference counting, which cost a library call per
array view and per call with array arguments, a large share of the measured-coil loop
(``benchmarks/RESULTS.md``, session 4).

The table travels in two arrays and each call's data in two more (few arguments keep the call
from Python cheap): ``tf`` float64 = parameters (``F_*`` offsets below) followed by K
(n_poses, 6 * n_coils) from offset ``ti[I_KOFF]`` -- coil-major (n_poses, n_coils, KC_LANES)
instead when the stator has measured coil positions; ``ti`` int64 parameters (``I_*``); ``buf``
float64 = pose in, then K and K+ out, then scratch (``B_*``); ``ibuf`` int64 = clamp flag in,
status and coil indices out. ``wrenchtab.runtime`` builds them.
"""
import math

import numpy as np

from .jit import realtime_kernel
from .simd import LANES, lane_sum8

# status codes (shared with the C decoupler)
OK = 0
ERR_NONFINITE = 1
ERR_X_RANGE = 2
ERR_Y_RANGE = 3
ERR_Z_RANGE = 4
ERR_ROLL_RANGE = 5
ERR_PITCH_RANGE = 6
ERR_IMPOSSIBLE = 7
ERR_SINGULAR = 8

# fp layout
F_ORIGIN = 0       # 6 axis start values (SI)
F_STEP = 6         # 6 axis steps (0 for a one-value axis)
F_YAW_PERIOD = 12  # <= 0: the table has no yaw axis
F_TOL = 13         # tolerance (fraction of a step) at the range ends and for snapping to nodes
F_GRIDS = 16       # x_grid (n_xg values) then y_grid (n_yg values), then per magnet 16 values
MAG_STRIDE = 16    # centre (3), kernel-frame axes (9, row-major), half sizes (3), is_disc (1)

# ip layout
I_NDIM = 0
I_NCOIL = 1
I_ARRAY = 2
I_NCOLUMNS = 3
I_NXG = 4
I_NYG = 5
I_NROWS = 6
I_NMAG = 7
I_SIZE = 8        # 6 axis sizes
I_STRIDE = 14     # 6 strides (in poses)
I_ROWS = 20       # 6 controlled row indices (first I_NROWS used)
I_KOFF = 26       # offset of K in tf
I_PERM = 27       # 4 * n_coils: table column of each active coil, per quadrant k, then
                  # n_coils stator index offsets of the active coils from the array's first coil,
                  # then the offset in tf of measured coil offsets (n_stator_coils, 3), 0 = none

KC_LANES = LANES  # values per (pose, coil) in the coil-major K of the measured-coil path: the six
                  # rows, then two zeros, so that one coil at one pose is one 64-byte cache line

# buf layout (n = n_coils), in rows of n so that a (rows, n) view shows K and K+^T as blocks:
# pose and coil indices (one (6, n) block), K out (6 n), K+^T out (6 n: row r = the K+ column of
# wrench row r, zero for uncontrolled rows), scratch
B_POSE = 0
M_SCRATCH = 80    # scratch of the measured-coil path (after the corner scratch)
# scratch ``w`` (after acc): q, info, idx, wts (24), pinv scratch (114 + 6 n), corner weights and
# offsets (2 x 64), measured-coil scratch (M_SCRATCH)
W_INFO = 6
W_PINV = 24


@realtime_kernel
def w_corners(n):
    """Offset in ``w`` of the corner scratch (64 weights, then 64 offsets)."""
    return W_PINV + 114 + 6 * n


@realtime_kernel
def w_measured(n):
    """Offset in ``w`` of the measured-coil scratch."""
    return w_corners(n) + 128


@realtime_kernel
def pose_rows(n):
    """Rows of n taken by the block at the start of ``buf``: a whole (6, n) block (more for n = 1),
    holding the pose (6 values) and then the active coils' stator indices (n values, as floats)."""
    return 6 * ((6 + n + 6 * n - 1) // (6 * n))


def buf_rows(n):
    """Rows of n in ``buf``: a multiple of 6, so that ``buf`` is (blocks, 6, n) with K in block 1
    and K+^T in block 2."""
    rows = pose_rows(n) + 18 + (w_measured(n) + M_SCRATCH + n - 1) // n
    return 6 * ((rows + 5) // 6)


def buf_size(n):
    """Length of ``buf`` for n coils."""
    return buf_rows(n) * n


def ibuf_size(n):
    return 2 + n


@realtime_kernel
def _nearest(grid, n, v):
    best = 0
    dist = abs(grid[0] - v)
    for i in range(1, n):
        d = abs(grid[i] - v)
        if d < dist:
            dist = d
            best = i
    return best


@realtime_kernel
def mover_clearance(pose, fp, ip):
    """Height (m) of the mover's lowest magnet point above the coil top at ``pose``."""
    cr = math.cos(pose[3])
    sr = math.sin(pose[3])
    cp = math.cos(pose[4])
    sp = math.sin(pose[4])
    cy = math.cos(pose[5])
    sy = math.sin(pose[5])
    r20 = -cr * sp * cy + sr * sy  # third row of R = Rx Ry Rz
    r21 = cr * sp * sy + sr * cy
    r22 = cr * cp
    base = F_GRIDS + ip[I_NXG] + ip[I_NYG]
    low = np.inf
    for m in range(ip[I_NMAG]):
        o = base + m * MAG_STRIDE
        cz = r20 * fp[o] + r21 * fp[o + 1] + r22 * fp[o + 2]
        a0 = r20 * fp[o + 3] + r21 * fp[o + 6] + r22 * fp[o + 9]    # z of the magnet's x axis
        a1 = r20 * fp[o + 4] + r21 * fp[o + 7] + r22 * fp[o + 10]   # ... y axis
        a2 = r20 * fp[o + 5] + r21 * fp[o + 8] + r22 * fp[o + 11]   # ... z axis
        if fp[o + 15] > 0.5:  # disc: radius fp[o+12], half height fp[o+14]
            depth = fp[o + 14] * abs(a2) + fp[o + 12] * math.sqrt(max(0.0, 1.0 - a2 * a2))
        else:
            depth = fp[o + 12] * abs(a0) + fp[o + 13] * abs(a1) + fp[o + 14] * abs(a2)
        low = min(low, pose[2] + cz - depth)
    return low


@realtime_kernel
def boundary_alternative(dx, dy, k, eps):
    """On a quadrant boundary (|dx| or |dy| <= eps) two rotations map the pose into Q1; the
    other one than k, or -1 when there is none."""
    if abs(dx) <= eps:
        pair0, pair1 = (0, 1) if dy >= 0.0 else (3, 2)
    elif abs(dy) <= eps:
        pair0, pair1 = (0, 3) if dx >= 0.0 else (1, 2)
    else:
        return -1
    if k == pair0:
        return pair1
    if k == pair1:
        return pair0
    return -1


@realtime_kernel
def _quadrant(dx, dy):
    """k such that S = Rz(-k 90 deg) maps (dx, dy) into x >= 0, y >= 0."""
    if dx >= 0.0 and dy >= 0.0:
        return 0
    if dx < 0.0 and dy >= 0.0:
        return 1
    if dx < 0.0:
        return 2
    return 3


@realtime_kernel
def _rotate_xy(dx, dy, k):
    """S (dx, dy) for S = Rz(-k 90 deg)."""
    if k == 0:
        return dx, dy
    if k == 1:
        return dy, -dx
    if k == 2:
        return -dx, -dy
    return -dy, dx


@realtime_kernel
def q1_pose(pose, fp, ip, q, info, k_want=-1, clamp=True):
    """Step 1-2: active array and the exact equivalent pose in Q1.

    Writes q[0:6] = Q1 pose (x, y relative to the array centre), info[0] = first column,
    info[1] = first row, info[2] = quadrant rotation k (S = Rz(-k * 90 deg)), info[3] = the
    other valid k on a quadrant boundary or -1. ``k_want`` >= 0 forces k. Unless ``clamp``,
    a pose farther from the nearest array centre than the table reaches (beyond the outermost
    array) gives ERR_X_RANGE / ERR_Y_RANGE. Returns a status.
    """
    for k in range(6):
        if not math.isfinite(pose[k]):
            return ERR_NONFINITE
    ix = _nearest(fp[F_GRIDS:], ip[I_NXG], pose[0])
    iy = _nearest(fp[F_GRIDS + ip[I_NXG]:], ip[I_NYG], pose[1])
    return q1_pose_at(pose, fp, ip, ix, iy, q, info, k_want, clamp)


@realtime_kernel
def q1_pose_at(pose, fp, ip, ix, iy, q, info, k_want, clamp):
    """``q1_pose`` relative to the given active array (first column ix, first row iy)."""
    n_xg = ip[I_NXG]
    dx = pose[0] - fp[F_GRIDS + ix]
    dy = pose[1] - fp[F_GRIDS + n_xg + iy]
    if not clamp:  # x and y axes are identical (the rotations swap them)
        reach = fp[F_ORIGIN] + (ip[I_SIZE] - 1) * fp[F_STEP] * (1.0 + fp[F_TOL])
        if abs(dx) > reach:
            return ERR_X_RANGE
        if abs(dy) > reach:
            return ERR_Y_RANGE
    k = _quadrant(dx, dy)
    alt = boundary_alternative(dx, dy, k, fp[F_TOL] * max(fp[F_STEP], fp[F_STEP + 1]))
    if k_want >= 0:
        alt = k if k_want == alt else alt
        k = k_want
    q[0], q[1] = _rotate_xy(dx, dy, k)
    q[2] = pose[2]
    q1_angles(pose, fp, k, q[3:6])
    info[0] = ix
    info[1] = iy
    info[2] = k
    info[3] = alt
    return OK


@realtime_kernel
def q1_angles(pose, fp, k, out):
    """Roll, pitch, yaw (out[0:3]) of the orientation S R in the first quadrant, S = Rz(-k 90 deg):
    x-y-z Euler angles re-extracted (exact), yaw reduced modulo the mover's period."""
    cr = math.cos(pose[3])
    sr = math.sin(pose[3])
    cp = math.cos(pose[4])
    sp = math.sin(pose[4])
    cy = math.cos(pose[5])
    sy = math.sin(pose[5])
    r00 = cp * cy
    r01 = -cp * sy
    r02 = sp
    r10 = sr * sp * cy + cr * sy
    r11 = -sr * sp * sy + cr * cy
    r12 = -sr * cp
    r22 = cr * cp
    if k == 0:
        s00, s01, s02, s12 = r00, r01, r02, r12
    elif k == 1:   # S = [[0, 1], [-1, 0]]: rows (r1, -r0)
        s00, s01, s02, s12 = r10, r11, r12, -r02
    elif k == 2:   # S = -I in xy
        s00, s01, s02, s12 = -r00, -r01, -r02, -r12
    else:          # S = [[0, -1], [1, 0]]: rows (-r1, r0)
        s00, s01, s02, s12 = -r10, -r11, -r12, r02
    out[0] = math.atan2(-s12, r22)
    out[1] = math.asin(min(1.0, max(-1.0, s02)))
    yaw = math.atan2(-s01, s00)
    period = fp[F_YAW_PERIOD]
    if period > 0.0:
        yaw = yaw % period
        if yaw >= period:  # rounding of the modulo
            yaw -= period
    else:
        yaw = 0.0
    out[2] = yaw


@realtime_kernel
def _axis_index(fp, ip, d, v, clamp):
    """Lower index and weight of value v on axis d; index -1 when out of range."""
    n = ip[I_SIZE + d]
    v0 = fp[F_ORIGIN + d]
    if n == 1:
        if abs(v - v0) <= 1e-12 or clamp:
            return 0, 0.0
        return -1, 0.0
    t = (v - v0) / fp[F_STEP + d]
    tol = fp[F_TOL]
    if t < 0.0:
        if t < -tol and not clamp:
            return -1, 0.0
        t = 0.0
    top = n - 1.0
    if t > top:
        if t > top + tol and not clamp:
            return -1, 0.0
        t = top
    r = math.floor(t + 0.5)
    if abs(t - r) <= tol:  # on a node up to the rounding of the Euler round trip: snap to it
        t = r
    i = int(math.floor(t))
    if i > n - 2:
        i = n - 2
    return i, t - i


@realtime_kernel
def decouple_packed(tf, ti, buf, ibuf):
    """The whole control-cycle computation; returns (and stores in ibuf[1]) a status code.

    In: buf[0:6] pose (m, rad), ibuf[0] clamp (0/1). Out, with n coils and b = n *
    pose_rows(n): ibuf[2:2+n] stator indices of the active coils; buf[b:b+6n] K (6, n)
    row-major; buf[b+6n:b+12n] K+ transposed (6, n) row-major, zero rows for uncontrolled rows.
    """
    status = _decouple_buf(tf, ti, buf, ibuf[0] != 0)
    if status == OK:
        for m in range(ti[I_NCOIL]):
            ibuf[2 + m] = int(buf[6 + m])
    ibuf[1] = status
    return status


@realtime_kernel
def _decouple_buf(tf, ti, buf, clamp):
    nc = ti[I_NCOIL]
    bk = pose_rows(nc) * nc
    return _decouple(tf, ti, buf[0:6], clamp, buf[6:6 + nc], buf[bk:bk + 6 * nc], buf[bk + 6 * nc:bk + 12 * nc],
                     buf[bk + 12 * nc:bk + 18 * nc], buf[bk + 18 * nc:])


@realtime_kernel
def decouple_pose(tf, ti, buf3, x, y, z, roll, pitch, yaw, clamp):
    """``decouple_packed`` with the pose and clamp flag as arguments and ``buf`` as its
    (buf_rows(n) / 6, 6, n) view: the cheapest call from Python (no pose copy, no index buffer).
    Returns the status, plus 16 * the active array's number (iy * n_x_centres + ix) when it is
    OK: its coils are the same for every pose, so the caller looks them up."""
    buf = buf3.reshape(buf3.size)
    buf[0] = x
    buf[1] = y
    buf[2] = z
    buf[3] = roll
    buf[4] = pitch
    buf[5] = yaw
    status = _decouple_buf(tf, ti, buf, clamp)
    if status != OK:
        return status
    nc = ti[I_NCOIL]
    info = buf[(pose_rows(nc) + 18) * nc + W_INFO:]  # w[W_INFO:], as _decouple_buf cuts w
    return 16 * (int(info[1]) * ti[I_NXG] + int(info[0]))


@realtime_kernel
def _corners(ti, idx, wts, cw, co):
    """Weights ``cw`` and pose offsets ``co`` of the 2^ndim cell corners at lower indices
    ``idx`` and weights ``wts``, built by doubling one axis at a time; returns 2^ndim."""
    return _corner_block(ti, idx, wts, 0, ti[I_NDIM], cw, co)


@realtime_kernel
def _corner_block(ti, idx, wts, d0, d1, cw, co):
    """``_corners`` over the axes d0 .. d1-1 only; returns 2^(d1 - d0)."""
    cw[0] = 1.0
    co[0] = 0.0
    n = 1
    for d in range(d0, d1):
        t = wts[d]
        stride = ti[I_STRIDE + d]
        base = int(idx[d]) * stride
        for c in range(n):
            w = cw[c]
            o = co[c] + base
            cw[c] = w * (1.0 - t)
            co[c] = o
            cw[n + c] = w * t
            co[n + c] = o + stride
        n *= 2
    return n


@realtime_kernel
def _back_rotation(k):
    """(c, s) of S^T = [[c, s], [-s, c]] for S = Rz(-k 90 deg): Step 4 rotates rows back by it."""
    if k == 0:
        return 1.0, 0.0
    if k == 1:
        return 0.0, -1.0
    if k == 2:
        return -1.0, 0.0
    return 0.0, 1.0


@realtime_kernel
def _column_back(Kout, nc, m, c_, s_, src, o, stride):
    """Step 4 for one column: K[:, m] = the six rows src[o + r * stride] (Q1 frame) with the
    force and torque rows rotated back by S^T = [[c, s], [-s, c]]."""
    a = src[o]
    b = src[o + stride]
    Kout[m] = c_ * a + s_ * b
    Kout[nc + m] = -s_ * a + c_ * b
    Kout[2 * nc + m] = src[o + 2 * stride]
    a = src[o + 3 * stride]
    b = src[o + 4 * stride]
    Kout[3 * nc + m] = c_ * a + s_ * b
    Kout[4 * nc + m] = -s_ * a + c_ * b
    Kout[5 * nc + m] = src[o + 5 * stride]


@realtime_kernel
def interpolate(tf, ti, idx, wts, acc, cw, co):
    """Step 3: multilinear interpolation of the table at lower indices ``idx`` and weights
    ``wts`` (per axis) into ``acc`` (6 n_coils).

    Corner weights and offsets are built by doubling, one axis at a time (``cw``, ``co``:
    scratch of 2^ndim); corners of zero weight are skipped, so a grid node returns its table
    entry exactly.
    """
    m96 = 6 * ti[I_NCOIL]
    n = _corners(ti, idx, wts, cw, co)
    # keep the corners that carry weight, then accumulate eight at a time (eight loads per
    # accumulator update instead of one; the C decoupler sums in the same order)
    koff = ti[I_KOFF]
    m = 0
    for c in range(n):
        if cw[c] != 0.0:
            cw[m] = cw[c]
            co[m] = koff + co[c] * m96
            m += 1
    for j in range(m96):
        acc[j] = 0.0
    c = 0
    while c + 8 <= m:
        w0 = cw[c]
        w1 = cw[c + 1]
        w2 = cw[c + 2]
        w3 = cw[c + 3]
        w4 = cw[c + 4]
        w5 = cw[c + 5]
        w6 = cw[c + 6]
        w7 = cw[c + 7]
        s0 = tf[int(co[c]):int(co[c]) + m96]
        s1 = tf[int(co[c + 1]):int(co[c + 1]) + m96]
        s2 = tf[int(co[c + 2]):int(co[c + 2]) + m96]
        s3 = tf[int(co[c + 3]):int(co[c + 3]) + m96]
        s4 = tf[int(co[c + 4]):int(co[c + 4]) + m96]
        s5 = tf[int(co[c + 5]):int(co[c + 5]) + m96]
        s6 = tf[int(co[c + 6]):int(co[c + 6]) + m96]
        s7 = tf[int(co[c + 7]):int(co[c + 7]) + m96]
        for j in range(m96):
            acc[j] += (((w0 * s0[j] + w1 * s1[j]) + (w2 * s2[j] + w3 * s3[j]))
                       + ((w4 * s4[j] + w5 * s5[j]) + (w6 * s6[j] + w7 * s7[j])))
        c += 8
    while c < m:
        w0 = cw[c]
        s0 = tf[int(co[c]):int(co[c]) + m96]
        for j in range(m96):
            acc[j] += w0 * s0[j]
        c += 1


@realtime_kernel
def _cell_axes(tf, ti, v, d0, d1, clamp, idx, wts):
    """Lower indices and weights on axes d0 .. d1-1 of the values v[0 : d1 - d0] into
    ``idx``/``wts``; returns a status naming the first axis out of range (table order)."""
    for d in range(d0, d1):
        i, wd = _axis_index(tf, ti, d, v[d - d0], clamp)
        if i < 0:
            return ERR_X_RANGE + d
        idx[d] = i
        wts[d] = wd
    return OK


@realtime_kernel
def _indices(tf, ti, pose, clamp, q, info, idx, wts):
    """Step 3's lower indices ``idx`` and weights ``wts`` per axis for the Q1 pose ``q`` (from
    ``q1_pose``, with ``info``); on a quadrant boundary, when the first rotation lands outside
    the table's angle box, the other one is tried. Returns a status."""
    nd = ti[I_NDIM]
    first = OK
    for attempt in range(2):
        status = _cell_axes(tf, ti, q, 0, nd, clamp, idx, wts)
        if status == OK:
            return OK
        if attempt == 1:
            return first
        if info[3] < 0.0:
            return status
        first = status
        q1_pose_at(pose, tf, ti, int(info[0]), int(info[1]), q, info, int(info[3]), clamp)
    return first


@realtime_kernel
def _decouple(tf, ti, pose, clamp, coils, Kout, Kp, acc, w):
    q = w[0:6]
    info = w[W_INFO:W_INFO + 4]
    idx = w[10:16]
    wts = w[16:22]
    nc = ti[I_NCOIL]
    if ti[I_PERM + 5 * nc] > 0:  # measured coils: only the active array here, the rest per column
        for d in range(6):
            if not math.isfinite(pose[d]):
                return ERR_NONFINITE
        info[0] = _nearest(tf[F_GRIDS:], ti[I_NXG], pose[0])
        info[1] = _nearest(tf[F_GRIDS + ti[I_NXG]:], ti[I_NYG], pose[1])
        return _decouple_measured(tf, ti, pose, clamp, coils, Kout, Kp, acc, w)
    status = q1_pose(pose, tf, ti, q, info, -1, clamp)
    if status != OK:
        return status
    status = _indices(tf, ti, pose, clamp, q, info, idx, wts)
    if status != OK:
        return status
    ix = int(info[0])
    iy = int(info[1])
    k = int(info[2])
    if mover_clearance(pose, tf, ti) < 0.0:
        return ERR_IMPOSSIBLE
    interpolate(tf, ti, idx, wts, acc, w[w_corners(nc):], w[w_corners(nc) + 64:])
    # Step 4: rows back by S^T, columns remapped (paper eqs. 25-26)
    c_, s_ = _back_rotation(k)
    pbase = I_PERM + k * nc
    obase = I_PERM + 4 * nc
    first = iy * ti[I_NCOLUMNS] + ix
    for m in range(nc):
        j = ti[pbase + m]
        coils[m] = first + ti[obase + m]
        _column_back(Kout, nc, m, c_, s_, acc, j, nc)
    return pinv_rows(Kout, nc, ti, Kp, w[W_PINV:])


@realtime_kernel
def interpolate_column(tf, at, ms, k, tx, ty, tz, sx, sy, sz):
    """Step 3 for one table column: its interpolated (Fx .. Tz). ``tf`` holds K coil-major,
    (poses, n, KC_LANES): the six rows of one coil at one pose in one 64-byte line (two zero
    lanes of padding); ``at`` is the flat index in ``tf`` of the column's first value at the
    cell's lowest corner. The corners are the 8 position corners (weights tx, ty, tz along x, y,
    z; strides sx, sy, sz in values) times the angle corners of rotation k (``_angle_corners``).
    Per position corner the angle corners are summed as 8-lane vectors, then weighted. Position
    corners of zero weight are skipped; angle corners of zero weight add exact zeros (every
    corner is inside the table)."""
    nac = int(ms[M_NANG + k])
    a0 = a1 = a2 = a3 = a4 = a5 = 0.0  # in registers: six independent chains
    for c in range(8):
        wp = ((tx if c & 1 else 1.0 - tx) * (ty if c & 2 else 1.0 - ty)) * (tz if c & 4 else 1.0 - tz)
        if wp == 0.0:
            continue
        o = at + (sx if c & 1 else 0) + (sy if c & 2 else 0) + (sz if c & 4 else 0)
        s = lane_sum8(tf, o, ms, M_AW + 8 * k, M_AO + 8 * k, nac)
        a0 += wp * s[0]
        a1 += wp * s[1]
        a2 += wp * s[2]
        a3 += wp * s[3]
        a4 += wp * s[4]
        a5 += wp * s[5]
    return a0, a1, a2, a3, a4, a5


@realtime_kernel
def _angle_corners(tf, ti, pose, k, clamp, idx, wts, ms):
    """The angle part of the cell under rotation k, the same for every coil: angles of S R,
    their lower indices and weights, and the 2^(ndim - 3) angle corners (weights at ms[M_AW + 8 k],
    offsets in the coil-major K at ms[M_AO + 8 k], count at ms[M_NANG + k]). The status goes to
    ms[M_STATUS + k] (axes checked in table order); ms[M_HAVE + k] marks k done."""
    ang = ms[M_ANG:M_ANG + 3]
    q1_angles(pose, tf, k, ang)
    st = _cell_axes(tf, ti, ang, 3, ti[I_NDIM], clamp, idx, wts)
    if st == OK:
        ao = ms[M_AO + 8 * k:M_AO + 8 * k + 8]
        nang = _corner_block(ti, idx, wts, 3, ti[I_NDIM], ms[M_AW + 8 * k:M_AW + 8 * k + 8], ao)
        for c in range(nang):  # pose offsets -> offsets in the coil-major K
            ao[c] *= ti[I_NCOIL] * KC_LANES
        ms[M_NANG + k] = nang
    ms[M_STATUS + k] = st
    ms[M_HAVE + k] = 1.0


@realtime_kernel
def _position_cell(tf, ti, dx, dy, z, k, clamp, idx, wts, ms):
    """Lower indices and weights of one coil-relative pose under rotation k: position axes
    into ``idx``/``wts`` (the angle part is ``_angle_corners``', done before). Returns a status
    (axes checked in table order)."""
    x, y = _rotate_xy(dx, dy, k)
    i, wd = _axis_index(tf, ti, 0, x, clamp)
    if i < 0:
        return ERR_X_RANGE
    idx[0] = i
    wts[0] = wd
    i, wd = _axis_index(tf, ti, 1, y, clamp)
    if i < 0:
        return ERR_Y_RANGE
    idx[1] = i
    wts[1] = wd
    i, wd = _axis_index(tf, ti, 2, z, clamp)
    if i < 0:
        return ERR_Z_RANGE
    idx[2] = i
    wts[2] = wd
    return int(ms[M_STATUS + k])


# measured-coil scratch layout (offsets in ``ms``)
M_AW = 0       # 4 x 8 angle-corner weights per rotation k
M_AO = 32      # 4 x 8 angle-corner offsets (in values of the coil-major K)
M_NANG = 64    # 4 angle-corner counts
M_STATUS = 68  # 4 angle statuses
M_HAVE = 72    # 4 flags: angle data of k computed
M_ANG = 76     # 3 angles


@realtime_kernel
def _decouple_measured(tf, ti, pose, clamp, coils, Kout, Kp, acc, w):
    """Steps 2-4 for a stator with measured coil positions: column m is the ideal table's
    column of coil m at the pose relative to that coil, i.e. at the pose shifted by minus the
    coil's offset from its ideal place (the wrench of a coil on the mover only depends on
    their relative placement). Each column gets its own quadrant rotation and interpolation;
    the angles (the same for every coil under one rotation) and their cell corners are computed
    once per rotation. K sits in tf coil-major, (poses, n, KC_LANES), so that each corner of a
    column is one cache line, summed as one vector; the offsets (n_stator_coils, 3) sit in tf
    from ti[I_PERM + 5 n]."""
    info = w[W_INFO:W_INFO + 4]
    idx = w[10:16]
    wts = w[16:22]
    nc = ti[I_NCOIL]
    ix = int(info[0])
    iy = int(info[1])
    if mover_clearance(pose, tf, ti) < 0.0:
        return ERR_IMPOSSIBLE
    ms = w[w_measured(nc):w_measured(nc) + M_SCRATCH]
    for k in range(4):
        ms[M_HAVE + k] = 0.0
    cal = ti[I_PERM + 5 * nc]
    koff = ti[I_KOFF]
    first = iy * ti[I_NCOLUMNS] + ix
    n_xg = ti[I_NXG]
    xc = tf[F_GRIDS + ix]
    yc = tf[F_GRIDS + n_xg + iy]
    reach = tf[F_ORIGIN] + (ti[I_SIZE] - 1) * tf[F_STEP] * (1.0 + tf[F_TOL])
    eps = tf[F_TOL] * max(tf[F_STEP], tf[F_STEP + 1])
    sx = ti[I_STRIDE] * nc * KC_LANES  # position strides in values of the coil-major K
    sy = ti[I_STRIDE + 1] * nc * KC_LANES
    sz = ti[I_STRIDE + 2] * nc * KC_LANES
    for m in range(nc):
        s = first + ti[I_PERM + 4 * nc + m]
        coils[m] = s
        o = cal + 3 * s
        dx = pose[0] - tf[o] - xc
        dy = pose[1] - tf[o + 1] - yc
        z = pose[2] - tf[o + 2]
        if not clamp:
            if abs(dx) > reach:
                return ERR_X_RANGE
            if abs(dy) > reach:
                return ERR_Y_RANGE
        k = _quadrant(dx, dy)
        if ms[M_HAVE + k] == 0.0:
            _angle_corners(tf, ti, pose, k, clamp, idx, wts, ms)
        status = _position_cell(tf, ti, dx, dy, z, k, clamp, idx, wts, ms)
        if status != OK:  # on a quadrant boundary the other rotation may land inside the table
            alt = boundary_alternative(dx, dy, k, eps)
            if alt < 0:
                return status
            if ms[M_HAVE + alt] == 0.0:
                _angle_corners(tf, ti, pose, alt, clamp, idx, wts, ms)
            if _position_cell(tf, ti, dx, dy, z, alt, clamp, idx, wts, ms) != OK:
                return status
            k = alt
        at = koff + ti[I_PERM + k * nc + m] * KC_LANES + (int(idx[0]) * sx + int(idx[1]) * sy + int(idx[2]) * sz)
        r0, r1, r2, r3, r4, r5 = interpolate_column(tf, at, ms, k, wts[0], wts[1], wts[2], sx, sy, sz)
        c_, s_ = _back_rotation(k)  # Step 4: rows back by S^T
        Kout[m] = c_ * r0 + s_ * r1
        Kout[nc + m] = -s_ * r0 + c_ * r1
        Kout[2 * nc + m] = r2
        Kout[3 * nc + m] = c_ * r3 + s_ * r4
        Kout[4 * nc + m] = -s_ * r3 + c_ * r4
        Kout[5 * nc + m] = r5
    return pinv_rows(Kout, nc, ti, Kp, w[W_PINV:])


@realtime_kernel
def _gram6(K, nc, ti, G):
    """G (6 x 6, lower triangle in G[a * 6 + b]) = A A^T of the controlled rows, in one pass over
    the coils with 21 scalar accumulators; rows beyond the r controlled ones are zero."""
    r = ti[I_NROWS]
    o0 = ti[I_ROWS] * nc
    o1 = ti[I_ROWS + 1] * nc if r > 1 else -1
    o2 = ti[I_ROWS + 2] * nc if r > 2 else -1
    o3 = ti[I_ROWS + 3] * nc if r > 3 else -1
    o4 = ti[I_ROWS + 4] * nc if r > 4 else -1
    o5 = ti[I_ROWS + 5] * nc if r > 5 else -1
    g00 = g10 = g11 = g20 = g21 = g22 = g30 = g31 = g32 = g33 = 0.0
    g40 = g41 = g42 = g43 = g44 = g50 = g51 = g52 = g53 = g54 = g55 = 0.0
    for c in range(nc):
        a0 = K[o0 + c]
        a1 = K[o1 + c] if o1 >= 0 else 0.0
        a2 = K[o2 + c] if o2 >= 0 else 0.0
        a3 = K[o3 + c] if o3 >= 0 else 0.0
        a4 = K[o4 + c] if o4 >= 0 else 0.0
        a5 = K[o5 + c] if o5 >= 0 else 0.0
        g00 += a0 * a0
        g10 += a1 * a0
        g11 += a1 * a1
        g20 += a2 * a0
        g21 += a2 * a1
        g22 += a2 * a2
        g30 += a3 * a0
        g31 += a3 * a1
        g32 += a3 * a2
        g33 += a3 * a3
        g40 += a4 * a0
        g41 += a4 * a1
        g42 += a4 * a2
        g43 += a4 * a3
        g44 += a4 * a4
        g50 += a5 * a0
        g51 += a5 * a1
        g52 += a5 * a2
        g53 += a5 * a3
        g54 += a5 * a4
        g55 += a5 * a5
    G[0] = g00
    G[6] = g10
    G[7] = g11
    G[12] = g20
    G[13] = g21
    G[14] = g22
    G[18] = g30
    G[19] = g31
    G[20] = g32
    G[21] = g33
    G[24] = g40
    G[25] = g41
    G[26] = g42
    G[27] = g43
    G[28] = g44
    G[30] = g50
    G[31] = g51
    G[32] = g52
    G[33] = g53
    G[34] = g54
    G[35] = g55


@realtime_kernel
def pinv_rows(K, nc, ti, Kp, g):
    """Kp (6, n) = (A^T (A A^T)^-1)^T for A = the r controlled rows of K (6, n row-major).

    The rows are first scaled to unit norm (forces in N/A and torques in N m/A differ by ~30x,
    which would square into the Gram matrix's conditioning): with D = diag(1 / row norms) and
    A~ = D A, G~ = A~ A~^T = L L^T (Cholesky) and K+^T = D G~^-1 A~, computed as two triangular
    solves on whole rows. Rows of Kp for uncontrolled wrench rows are zero. ``g`` scratch (>= 42 + 12 n).
    Returns OK or ERR_SINGULAR.
    """
    r = ti[I_NROWS]
    inv = g[0:6]          # 1 / row norms, then 1 / diag(L)
    G = g[6:42]           # Gram matrix, then its Cholesky factor L (lower)
    Y = g[42:42 + 6 * nc]  # A~, then L^-1 A~, then G~^-1 A~ (rows of n)
    _gram6(K, nc, ti, G)
    for a in range(r):
        if not G[a * 7] > 0.0:
            return ERR_SINGULAR
        inv[a] = 1.0 / math.sqrt(G[a * 7])
    for a in range(r):
        for b in range(a + 1):
            G[a * 6 + b] *= inv[a] * inv[b]
        ka = K[ti[I_ROWS + a] * nc:ti[I_ROWS + a] * nc + nc]
        ya = Y[a * nc:a * nc + nc]  # rows as slices: their indices are provably >= 0 (no wraparound)
        sa = inv[a]
        for c in range(nc):
            ya[c] = ka[c] * sa
    d_inv = g[42 + 6 * nc:48 + 6 * nc]
    for a in range(r):  # Cholesky, in place
        s = G[a * 6 + a]
        for t in range(a):
            s -= G[a * 6 + t] * G[a * 6 + t]
        if not s > 1e-300:
            return ERR_SINGULAR
        dd = math.sqrt(s)
        G[a * 6 + a] = dd
        d_inv[a] = 1.0 / dd
        for b in range(a + 1, r):
            s = G[b * 6 + a]
            for t in range(a):
                s -= G[b * 6 + t] * G[a * 6 + t]
            G[b * 6 + a] = s * d_inv[a]
    for a in range(r):  # forward: Y <- L^-1 Y, row by row
        ya = Y[a * nc:a * nc + nc]
        for t in range(a):
            l = G[a * 6 + t]
            yt = Y[t * nc:t * nc + nc]
            for c in range(nc):
                ya[c] -= l * yt[c]
        da = d_inv[a]
        for c in range(nc):
            ya[c] *= da
    for aa in range(r):  # backward: Y <- L^-T Y (a counted up: a reversed range costs 3x here)
        a = r - 1 - aa
        ya = Y[a * nc:a * nc + nc]
        for t in range(a + 1, r):
            l = G[t * 6 + a]
            yt = Y[t * nc:t * nc + nc]
            for c in range(nc):
                ya[c] -= l * yt[c]
        da = d_inv[a]
        for c in range(nc):
            ya[c] *= da
    for j in range(6 * nc):
        Kp[j] = 0.0
    for a in range(r):  # K+[:, row a] = D Y[a], stored as row ``row a`` of K+^T
        ko = Kp[ti[I_ROWS + a] * nc:ti[I_ROWS + a] * nc + nc]
        ya = Y[a * nc:a * nc + nc]
        sa = inv[a]
        for c in range(nc):
            ko[c] = ya[c] * sa
    return OK


@realtime_kernel
def decouple_batch(poses, clamp, tf, ti, buf, ibuf, coils, K_out, Kp_out, status):
    """``decouple_packed`` for many poses (offline analysis): coils (P, n), K_out (P, 6, n),
    Kp_out (P, n, 6), status (P,)."""
    nc = ti[I_NCOIL]
    bk = pose_rows(nc) * nc
    ibuf[0] = 1 if clamp else 0
    for p in range(poses.shape[0]):
        for k in range(6):
            buf[k] = poses[p, k]
        status[p] = decouple_packed(tf, ti, buf, ibuf)
        for m in range(nc):
            coils[p, m] = ibuf[2 + m]
            for r in range(6):
                K_out[p, r, m] = buf[bk + r * nc + m]
                Kp_out[p, m, r] = buf[bk + 6 * nc + r * nc + m]
