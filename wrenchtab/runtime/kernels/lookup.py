"""Real-time decoupling from a Q1 lookup table (paper Section 4.4, Steps 1-4, done exactly).

One call per control cycle: pose -> active array -> equivalent Q1 pose (``quadrant``) ->
interpolation (``interpolate``) -> rows rotated back and columns remapped -> K+ (``pinv``).
The table and the call's buffers are laid out as ``layout`` describes. Nothing is allocated and
problems are reported by the returned status code, so the kernels are ``realtime_kernel``s
(compiled without reference counting).
"""

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.physics.kernels.rotation import back_rotation, quadrant, rotate_xy

from .coil_lookup import coil_wrench_buf, pinv_buf
from .interpolate import KC_LANES, angle_corners, interpolate, interpolate_column, position_taps, table_taps
from .layout import (B_POSE, ERR_IMPOSSIBLE, ERR_NONFINITE, ERR_X_RANGE, ERR_Y_RANGE, I_B_ACC, I_B_COILS, I_B_CORNERS,
                     I_B_K, I_B_KPT, I_B_MEASURED, I_B_SCRATCH, I_B_TAPS, I_CAL, I_COILOFF, I_KIND, I_KOFF,
                     I_NANGLE, I_NCOIL, I_NCOLUMNS, I_NCORNER, I_NXG, I_PERM, IB_CLAMP, IB_CLAMPED, IB_COILS, IB_STATUS, M_ANG,
                     M_HAVE, M_NANG, M_POS, M_STATUS, OK, S_INFO, S_Q, TAP_CLAMPED, TAPS_SIZE)
from .pinv import scale_columns
from .quadrant import (active_array, array_center, boundary_alternative, boundary_eps, mover_clearance, pose_is_finite,
                       q1_angles, q1_pose, q1_pose_at, xy_reach)


@realtime_kernel
def column_back(Kout, nc, m, c_, s_, r0, r1, r2, r3, r4, r5):
    """Step 4 for one column: K[:, m] = the six Q1-frame rows with the force and torque rows
    rotated back by S^T = [[c, s], [-s, c]]."""
    Kout[m] = c_ * r0 + s_ * r1
    Kout[nc + m] = -s_ * r0 + c_ * r1
    Kout[2 * nc + m] = r2
    Kout[3 * nc + m] = c_ * r3 + s_ * r4
    Kout[4 * nc + m] = -s_ * r3 + c_ * r4
    Kout[5 * nc + m] = r5


@realtime_kernel
def _taps_with_alternative(floats, ints, pose, clamp, q, info, taps):
    """Step 3's taps at the Q1 pose ``q``; on a quadrant boundary, when the first rotation lands
    outside the table's angle box, the other one is tried. Returns a status."""
    first = OK
    for attempt in range(2):
        status = table_taps(floats, ints, q, clamp, taps)
        if status == OK:
            return OK
        if attempt == 1:
            return first
        if info[3] < 0.0:
            return status
        first = status
        q1_pose_at(pose, floats, ints, int(info[0]), int(info[1]), int(info[3]), clamp, q, info)
    return first


@realtime_kernel
def decouple_buf(floats, ints, coeffs, buf, clamp):
    """The whole control-cycle computation on ``buf`` (pose in, K and K+^T out); returns a status.
    Whether ``clamp`` moved a value into the table's range is left in the taps block's
    TAP_CLAMPED slot (``was_clamped``)."""
    status = wrench_buf(floats, ints, coeffs, buf, clamp)
    if status != OK:
        return status
    return pinv_buf(ints, buf)


@realtime_kernel
def wrench_buf(floats, ints, coeffs, buf, clamp):
    """``decouple_buf`` without K+: the pose's K and active coils on ``buf``; returns a status. A
    coil table (I_KIND 1) goes to ``coil_lookup.coil_wrench_buf``."""
    buf[ints[I_B_TAPS] + TAP_CLAMPED] = 0.0
    if ints[I_KIND] == 1:
        return coil_wrench_buf(floats, ints, coeffs, buf, clamp)
    nc = ints[I_NCOIL]
    pose = buf[B_POSE:B_POSE + 6]
    s = ints[I_B_SCRATCH]
    q = buf[s + S_Q:s + S_Q + 6]
    info = buf[s + S_INFO:s + S_INFO + 4]
    coils = buf[ints[I_B_COILS]:ints[I_B_COILS] + nc]
    Kout = buf[ints[I_B_K]:ints[I_B_K] + 6 * nc]
    taps = buf[ints[I_B_TAPS]:ints[I_B_TAPS] + TAPS_SIZE]
    if ints[I_CAL] > 0:  # measured coils: each column at its own coil-relative pose
        if not pose_is_finite(pose):
            return ERR_NONFINITE
        ix, iy = active_array(pose, floats, ints)
        info[0] = ix
        info[1] = iy
        scratch = buf[ints[I_B_MEASURED]:]
        status = _measured_columns(floats, ints, coeffs, pose, clamp, ix, iy, coils, Kout, taps, scratch)
        if status != OK:
            return status
        scale_columns(floats, ints, coils, Kout, nc)
        return OK
    status = q1_pose(pose, floats, ints, clamp, q, info)
    if status != OK:
        return status
    status = _taps_with_alternative(floats, ints, pose, clamp, q, info, taps)
    if status != OK:
        return status
    if mover_clearance(pose, floats, ints) < 0.0:
        return ERR_IMPOSSIBLE
    ncorner = ints[I_NCORNER]
    cb = ints[I_B_CORNERS]
    acc = buf[ints[I_B_ACC]:ints[I_B_ACC] + 6 * nc]
    interpolate(coeffs, ints, taps, buf[cb:cb + ncorner], buf[cb + ncorner:cb + 2 * ncorner], acc)
    # Step 4: rows back by S^T, columns remapped (paper eqs. 25-26)
    k = int(info[2])
    c_, s_ = back_rotation(k)
    perm = ints[I_PERM] + k * nc
    first = int(info[1]) * ints[I_NCOLUMNS] + int(info[0])
    for m in range(nc):
        j = ints[perm + m]
        coils[m] = first + ints[ints[I_COILOFF] + m]
        column_back(Kout, nc, m, c_, s_, acc[j], acc[nc + j], acc[2 * nc + j], acc[3 * nc + j],
                    acc[4 * nc + j], acc[5 * nc + j])
    scale_columns(floats, ints, coils, Kout, nc)
    return OK


@realtime_kernel
def decouple_packed(floats, ints, coeffs, buf, ibuf):
    """``decouple_buf`` with the clamp flag from ibuf[IB_CLAMP]; the status goes to
    ibuf[IB_STATUS] (and is returned), the active coils' stator indices to ibuf[IB_COILS:]."""
    status = decouple_buf(floats, ints, coeffs, buf, ibuf[IB_CLAMP] != 0)
    if status == OK:
        b = ints[I_B_COILS]
        for m in range(ints[I_NCOIL]):
            ibuf[IB_COILS + m] = int(buf[b + m])
    ibuf[IB_STATUS] = status
    ibuf[IB_CLAMPED] = was_clamped(ints, buf) if status == OK else 0
    return status


@realtime_kernel
def was_clamped(ints, buf):
    """1 when the last call on ``buf`` moved a value into the table's range (``clamp``), else 0."""
    return 1 if buf[ints[I_B_TAPS] + TAP_CLAMPED] != 0.0 else 0


@realtime_kernel
def decouple_pose(floats, ints, coeffs, buf3, x, y, z, roll, pitch, yaw, clamp):
    """``decouple_buf`` with the pose and clamp flag as arguments and ``buf`` as its (blocks, 6,
    n) view: the cheapest call from Python (no pose copy, no index buffer). Returns the status
    (bits 0-3); when it is OK, 16 when ``clamp`` moved a value into the table's range, plus, for an
    array table, 32 * the active array's number (iy * n_x_centres + ix): its coils are the same for
    every pose, so the caller looks them up."""
    buf = buf3.reshape(buf3.size)
    buf[B_POSE] = x
    buf[B_POSE + 1] = y
    buf[B_POSE + 2] = z
    buf[B_POSE + 3] = roll
    buf[B_POSE + 4] = pitch
    buf[B_POSE + 5] = yaw
    status = decouple_buf(floats, ints, coeffs, buf, clamp)
    if status != OK:
        return status
    flag = 16 * was_clamped(ints, buf)
    if ints[I_KIND] == 1:  # a coil table's coils change with the pose: the caller reads them
        return flag
    s = ints[I_B_SCRATCH] + S_INFO
    return flag + 32 * (int(buf[s + 1]) * ints[I_NXG] + int(buf[s]))


@realtime_kernel
def decouple_batch(poses, clamp, floats, ints, coeffs, buf, ibuf, coils, K_out, Kp_out, status, clamped):
    """``decouple_packed`` for many poses (offline analysis): coils (P, n), K_out (P, 6, n),
    Kp_out (P, n, 6), status (P,), clamped (P,) (1 where ``clamp`` moved a value into the range)."""
    nc = ints[I_NCOIL]
    bk = ints[I_B_K]
    bp = ints[I_B_KPT]
    ibuf[IB_CLAMP] = 1 if clamp else 0
    for p in range(poses.shape[0]):
        for k in range(6):
            buf[B_POSE + k] = poses[p, k]
        status[p] = decouple_packed(floats, ints, coeffs, buf, ibuf)
        clamped[p] = ibuf[IB_CLAMPED]
        for m in range(nc):
            coils[p, m] = ibuf[IB_COILS + m]
            for r in range(6):
                K_out[p, r, m] = buf[bk + r * nc + m]
                Kp_out[p, m, r] = buf[bp + r * nc + m]


@realtime_kernel
def q1_pose_of(pose, floats, ints, q, info):
    """The Q1 pose of ``pose`` relative to its nearest active array, without range checks (for
    error messages and analysis); returns a status (ERR_NONFINITE or OK)."""
    return q1_pose(pose, floats, ints, True, q, info)


# ---- measured coil positions ------------------------------------------------------------------


@realtime_kernel
def _angle_corners(floats, ints, pose, k, clamp, taps, scratch):
    """The angle part of the cell under rotation k, the same for every coil: the angles of S R and
    their corners (``interpolate.angle_corners``, offsets in the coil-major K)."""
    tail = 8 * ints[I_NANGLE]
    q1_angles(pose, floats, k, scratch[tail + M_ANG:tail + M_ANG + 3])
    angle_corners(floats, ints, k, clamp, taps, scratch, ints[I_NCOIL] * KC_LANES)


@realtime_kernel
def _position_taps(floats, ints, dx, dy, z, k, clamp, taps, scratch):
    """Taps of one coil-relative position under rotation k (axes x, y, z into ``taps``; the angle
    part is ``_angle_corners``', done before). Returns a status (axes in table order)."""
    x, y = rotate_xy(dx, dy, k)
    status = position_taps(floats, ints, x, y, z, clamp, taps)
    if status != OK:
        return status
    return int(scratch[8 * ints[I_NANGLE] + M_STATUS + k])


@realtime_kernel
def _measured_columns(floats, ints, coeffs, pose, clamp, ix, iy, coils, Kout, taps, scratch):
    """Steps 2-4 for a stator with measured coil positions: column m is the ideal table's
    column of coil m at the pose relative to that coil, i.e. at the pose shifted by minus the
    coil's offset from its ideal place (the wrench of a coil on the mover depends only on their
    relative placement). Each column gets its own quadrant rotation and interpolation; the
    angles (the same for every coil under one rotation) and their corners are computed once per
    rotation. K sits in coeffs coil-major, (poses, n, KC_LANES), so that each corner of a column is
    one cache line (half of one in float32), summed as one vector; the offsets (stator coils, 3)
    sit in floats from ints[I_CAL]."""
    nc = ints[I_NCOIL]
    if mover_clearance(pose, floats, ints) < 0.0:
        return ERR_IMPOSSIBLE
    a = ints[I_NANGLE]
    tail = 8 * a
    for k in range(4):
        scratch[tail + M_HAVE + k] = 0.0
    cal = ints[I_CAL]
    koff = ints[I_KOFF]
    perm = ints[I_PERM]
    coff = ints[I_COILOFF]
    first = iy * ints[I_NCOLUMNS] + ix
    xc, yc = array_center(floats, ints, ix, iy)
    reach = xy_reach(floats, ints)
    eps = boundary_eps(floats)
    scale = nc * KC_LANES
    for m in range(nc):
        s = first + ints[coff + m]
        coils[m] = s
        o = cal + 3 * s
        dx = pose[0] - floats[o] - xc
        dy = pose[1] - floats[o + 1] - yc
        z = pose[2] - floats[o + 2]
        if not clamp:
            if abs(dx) > reach:
                return ERR_X_RANGE
            if abs(dy) > reach:
                return ERR_Y_RANGE
        k = quadrant(dx, dy)
        if scratch[tail + M_HAVE + k] == 0.0:
            _angle_corners(floats, ints, pose, k, clamp, taps, scratch)
        status = _position_taps(floats, ints, dx, dy, z, k, clamp, taps, scratch)
        if status != OK:  # on a quadrant boundary the other rotation may land inside the table
            alt = boundary_alternative(dx, dy, k, eps)
            if alt < 0:
                return status
            if scratch[tail + M_HAVE + alt] == 0.0:
                _angle_corners(floats, ints, pose, alt, clamp, taps, scratch)
            if _position_taps(floats, ints, dx, dy, z, alt, clamp, taps, scratch) != OK:
                return status
            k = alt
        at = koff + ints[perm + k * nc + m] * KC_LANES
        r0, r1, r2, r3, r4, r5 = interpolate_column(coeffs, at, scratch, a * k, 4 * a + a * k,
                                                    int(scratch[tail + M_NANG + k]), taps, scale, tail + M_POS)
        c_, s_ = back_rotation(k)  # Step 4: rows back by S^T
        column_back(Kout, nc, m, c_, s_, r0, r1, r2, r3, r4, r5)
    return OK
