"""The mover-mover wrench from an interaction table (``wrenchtab.tables.interaction``) at run time.

V (n_c, n_theta, n_psi, 6) on s = sqrt((c - c_min) / (c_max - c_min)) uniform on [0, 1] and theta,
psi uniform over ``period`` (periodic): the table's wrench divided by its clearance envelope g (one
positive number per clearance node, ``wrenchtab.runtime.interaction.envelope``). g holds the steep
fall of the wrench with clearance (28x from 10 to 50 mm between two Halbach movers), so what is
interpolated varies slowly; log g is interpolated with the same weights and the result multiplied by
g. Interpolation is Catmull-Rom (cubic, C1) along each axis; along s the nodes beyond the ends are
extrapolated quadratically from the three nearest. With period = pi/2 the angles are first reduced
to one period with the quarter-turn signs s_s, s_t: W(theta, psi + 90 deg) = s_t W(theta, psi),
W(theta + 90 deg, psi) = s_s s_t R_z(90 deg) W(theta, psi), and the same relations give the
interpolation's neighbours beyond the period's ends. Along psi the interpolation stays within a
quarter turn (nodes beyond it are extrapolated from its own): the wrench at fixed clearance has a
kink wherever the footprints' edges turn parallel. Nothing is allocated.
"""
import math

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.physics.kernels.footprint import corners, gap, separated


@realtime_kernel
def _cr_weights(t, w):
    """Catmull-Rom weights of nodes i-1, i, i+1, i+2 at t in [0, 1) between i and i+1."""
    t2 = t * t
    t3 = t2 * t
    w[0] = 0.5 * (-t3 + 2.0 * t2 - t)
    w[1] = 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0)
    w[2] = 0.5 * (-3.0 * t3 + 4.0 * t2 + t)
    w[3] = 0.5 * (t3 - t2)


@realtime_kernel
def _fold(t, lo, hi, i, w, idx):
    """Catmull-Rom weights at t in [0, 1) of the cell from node i, on 4 nodes within [lo, hi]
    (hi - lo >= 3): a neighbour beyond lo or hi is the quadratic extrapolation of the three nearest
    nodes inside, folded into their weights. Writes the 4 node indices to idx and weights to w."""
    _cr_weights(t, w)
    if i - 1 < lo:                    # ghost lo - 1 = 3 n_lo - 3 n_lo+1 + n_lo+2
        g = w[0]
        w[0] = w[1] + 3.0 * g
        w[1] = w[2] - 3.0 * g
        w[2] = w[3] + g
        w[3] = 0.0
        for k in range(4):
            idx[k] = lo + k
    elif i + 2 > hi:                  # ghost hi + 1 = 3 n_hi - 3 n_hi-1 + n_hi-2
        g = w[3]
        w[3] = w[2] + 3.0 * g
        w[2] = w[1] - 3.0 * g
        w[1] = w[0] + g
        w[0] = 0.0
        for k in range(4):
            idx[k] = hi - 3 + k
    else:
        for k in range(4):
            idx[k] = i - 1 + k


@realtime_kernel
def pair_wrench(V, log_g, c_min, c_max, period, s_s, s_t, bounds, poses, a, b, scratch, weights, index, acc, out):
    """Wrench (6,) of mover a on mover b (force on b, torque about b's origin, system frame) into out.

    V (n_c, n_theta, n_psi, 6) the table over its envelope and log_g (n_c,) the envelope's log
    (module docstring); bounds (N, 4) footprints (x_min, x_max, y_min, y_max) and poses (N, 6);
    scratch (2, 4, 2), weights (3, 4), index (3, 4) int and acc (3, 6) scratch. Returns the clearance c (m); -1.0 when
    the footprints overlap and -2.0 - c when c < c_min (out untouched in both). Beyond c_max out is
    zero."""
    corners(bounds, poses, a, scratch[0])
    corners(bounds, poses, b, scratch[1])
    if not separated(scratch[0], scratch[1]):
        return -1.0
    c = gap(scratch[0], scratch[1])
    if c < c_min:
        return -2.0 - c
    for r in range(6):
        out[r] = 0.0
    if c >= c_max:
        return c
    ys = poses[a, 5]
    cy = math.cos(ys)
    sy = math.sin(ys)
    dx = poses[b, 0] - poses[a, 0]
    dy = poses[b, 1] - poses[a, 1]
    theta = math.atan2(-sy * dx + cy * dy, cy * dx + sy * dy)
    psi = poses[b, 5] - ys
    kt = math.floor(theta / period)
    kp = math.floor(psi / period)
    theta -= kt * period
    psi -= kp * period
    quarter = period < 3.0
    sign = 1.0
    turns = 0
    if quarter:                       # a quarter-turn period: the reductions' signs and rotation
        kti = int(kt) % 4
        kpi = int(kp) % 4
        if (kti * (1 if s_s * s_t < 0 else 0) + kpi * (1 if s_t < 0 else 0)) % 2 == 1:
            sign = -1.0
        turns = kti
    nc, nt, npsi = V.shape[0], V.shape[1], V.shape[2]
    u = math.sqrt((c - c_min) / (c_max - c_min)) * (nc - 1)
    v = theta / period * nt
    w = psi / period * npsi
    iu = min(int(math.floor(u)), nc - 2)
    iv = min(int(math.floor(v)), nt - 1)
    iw = min(int(math.floor(w)), npsi - 1)
    _fold(u - iu, 0, nc - 1, iu, weights[0], index[0])
    _cr_weights(v - iv, weights[1])
    per_quarter = npsi if quarter else npsi // 4
    lo = (iw // per_quarter) * per_quarter
    _fold(w - iw, lo, lo + per_quarter, iw, weights[2], index[2])
    flip = quarter and s_t < 0
    for e in range(4):                # yaw node npsi is node 0 of the next period
        if index[2, e] >= npsi:
            index[2, e] -= npsi
            if flip:
                weights[2, e] = -weights[2, e]
    for t in range(3):
        for r in range(6):
            acc[t, r] = 0.0
    flip_turn = quarter and s_s * s_t < 0
    for q in range(4):                # bearing: periodic, a node of the next period turned by 90 deg
        jq = iv - 1 + q
        t = 1
        if quarter and jq >= nt:
            t = 2
        elif quarter and jq < 0:
            t = 0
        bq = jq % nt
        wq = weights[1, q]
        if t != 1 and flip_turn:
            wq = -wq
        for e in range(4):
            de = index[2, e]
            we = wq * weights[2, e]
            for p in range(4):
                f = we * weights[0, p]
                if f != 0.0:
                    i = index[0, p]
                    for r in range(6):
                        acc[t, r] += f * V[i, bq, de, r]
    for k in (0, 3):                  # R_z(-90 deg), 1, R_z(+90 deg) on the three accumulators
        out[k] = acc[1, k] + acc[0, k + 1] - acc[2, k + 1]
        out[k + 1] = acc[1, k + 1] - acc[0, k] + acc[2, k]
        out[k + 2] = acc[0, k + 2] + acc[1, k + 2] + acc[2, k + 2]
    lg = 0.0                          # the envelope at c
    for p in range(4):
        lg += weights[0, p] * log_g[index[0, p]]
    scale = sign * math.exp(lg)
    # source yaw frame (turned by the bearing's quarter turns) -> system frame
    ang = ys + turns * 0.5 * math.pi
    ca = math.cos(ang)
    sa = math.sin(ang)
    for k in (0, 3):
        x = out[k]
        y = out[k + 1]
        out[k] = scale * (ca * x - sa * y)
        out[k + 1] = scale * (sa * x + ca * y)
        out[k + 2] = scale * out[k + 2]
    return c


@realtime_kernel
def all_pairs(V, log_g, c_min, c_max, period, s_s, s_t, bounds, poses, scratch, weights, index, acc, pair, out):
    """out (N, 6): the sum of every other mover's wrench on each (one table serving every pair); pair
    (6,) scratch. Returns -1 on success, else a * N + b of the first pair closer than c_min (or
    overlapping) -- the separation check comes first in the fleet, so this only happens when the
    fleet's clearance is below the table's."""
    n = poses.shape[0]
    for b in range(n):
        for r in range(6):
            out[b, r] = 0.0
    for a in range(n):
        for b in range(n):
            if a == b:
                continue
            c = pair_wrench(V, log_g, c_min, c_max, period, s_s, s_t, bounds, poses, a, b, scratch, weights, index, acc,
                            pair)
            if c < 0.0:
                return a * n + b
            if c < c_max:
                for r in range(6):
                    out[b, r] += pair[r]
    return -1
