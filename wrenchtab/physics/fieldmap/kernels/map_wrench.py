"""Coil wrench from field maps: the winding as columns along the coil axis, each integrated exactly
in depth through the maps (paper eqs. 1-2 with the height integral done in closed form).

A column of the winding (in-plane point c, current per unit length j, both in the coil frame)
runs from its top point a down the coil axis e (mover frame) for the coil height H. With
G = int_0^H B(a - t e) dt and M = int_0^H t B(a - t e) dt the column pulls the mover with
F = -j x G and T = -(a x (j x G) - j (e . M)) about the mover origin (j . e = 0). Both come from
*rays* from the top point and from the bottom point a - H e down to infinite depth:
G = R0(top) - R0(bottom), e . M = e.R1(top) - e.R1(bottom) - H e . R0(bottom). A ray of slope
w = (e_x, e_y) / e_z is the vertical ray from the same start plus its lateral Taylor series
(``map_lookup.moment_terms_order1``/``23``, to third order in w for R0 and second for e.R1):

    R0   = [A - (w.grad) Q1 + (w.grad)^2 Q2 / 2 - (w.grad)^3 Q3 / 6] / e_z
    e.R1 = [-P4 + w . Q1_perp - (w.grad) Q2_z - w . (w.grad) Q2_perp + (w.grad)^2 Q3_z / 2] / e_z

with A, P4 from the field maps and Q_n = int_0^inf tau^n B(x, y, z - tau) d tau from the moment
maps. Each term is summed over its own in-plane column rule: the vertical (zeroth-order) term on
a rule chosen from the coil's effective gap, the tilt terms and the bottom rays on coarser rules.

Arguments shared by the kernels:
    geo     float64 (8,): straight half length a, outer corner radius, height H of the coil; z of the
            magnets' bottom plane (mover frame); magnet footprint x0, x1, y0, y1 (mover frame), m
    rules   (xy (N, 2) m, j (N, 2) A m / m per A, offsets int64 (n_rules + 1,), gap edges (n_top,) m):
            rules 0 .. n_top - 1 for the vertical top term (rule k where the effective gap >= edge k),
            then the bottom rule, the first-order rule, the second/third-order rule and the rule of
            the bottom rays' tilt terms
    maps    (top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23): map sets (``map_lookup``) of the field at the tops and the
            bottoms, first-order and higher-order moments at the tops, the same at the bottoms
"""
import math

from numba import prange

from wrenchtab.base.jit import parallel_kernel, realtime_kernel
from wrenchtab.physics.kernels.rotation import rotation_entries

from .map_lookup import depth_stencil, field_values, moment_terms_order1, moment_terms_order23


PART_FIELD = 0
PART_ORDER1 = 1
PART_ORDER23 = 2


@realtime_kernel
def _part(what, bottom, mapset, xy, jv, a, b, Rm, ac, tilted, s_flat, geo, out):
    """Add the contribution of columns a .. b of a rule (``what``: field term, first-order or
    second/third-order tilt terms; from the top or the bottom rays) to ``out`` (6,), mover frame."""
    r00, r01, r02, r10, r11, r12, ex, ey, ez = Rm
    acx, acy, acz = ac
    H = geo[2]
    zb = geo[3]
    iez = 1.0 / ez
    wx = ex * iez
    wy = ey * iez
    k0 = 0
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    if not tilted:
        k0, w0, w1, w2 = depth_stencil(s_flat, mapset[3])
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for i in range(a, b):
        cx = xy[i, 0]
        cy = xy[i, 1]
        # top point and current per unit length in the mover frame
        px = acx + cx * r00 + cy * r10
        py = acy + cx * r01 + cy * r11
        pz = acz + cx * r02 + cy * r12
        j0 = jv[i, 0]
        j1 = jv[i, 1]
        jx = j0 * r00 + j1 * r10
        jy = j0 * r01 + j1 * r11
        jz = j0 * r02 + j1 * r12
        sx = px
        sy = py
        sz = pz
        if bottom:
            sx -= H * ex
            sy -= H * ey
            sz -= H * ez
        if tilted:
            k0, w0, w1, w2 = depth_stencil(zb - sz, mapset[3])
        if what == PART_FIELD:
            g0, g1, g2, p4 = field_values(mapset, sx, sy, k0, w0, w1, w2)
            m1 = -p4
        elif what == PART_ORDER1:
            g0, g1, g2, m1 = moment_terms_order1(mapset, sx, sy, k0, w0, w1, w2, wx, wy)
        else:
            g0, g1, g2, m1 = moment_terms_order23(mapset, sx, sy, k0, w0, w1, w2, wx, wy)
        g0 *= iez
        g1 *= iez
        g2 *= iez
        m1 *= iez
        if bottom:
            m1 = -m1 - H * (ex * g0 + ey * g1 + ez * g2)
            g0 = -g0
            g1 = -g1
            g2 = -g2
        # c = j x G: the force on the coil element; the mover feels -c
        c0 = jy * g2 - jz * g1
        c1 = jz * g0 - jx * g2
        c2 = jx * g1 - jy * g0
        fx -= c0
        fy -= c1
        fz -= c2
        tx -= py * c2 - pz * c1 - jx * m1
        ty -= pz * c0 - px * c2 - jy * m1
        tz -= px * c1 - py * c0 - jz * m1
    out[0] += fx
    out[1] += fy
    out[2] += fz
    out[3] += tx
    out[4] += ty
    out[5] += tz


@realtime_kernel
def coil_rule_index(Rm, ac, geo, edges):
    """Top rule of a coil from its effective gap: the smallest depth of its top face below the
    magnets' bottom plane, combined with its lateral distance from the magnet footprint."""
    r00, r01, r02, r10, r11, r12, ex, ey, ez = Rm
    a = geo[0]
    ro = geo[1]
    gap = geo[3] - ac[2] - (a * (abs(r02) + abs(r12)) + ro * math.sqrt(r02 * r02 + r12 * r12))
    ext_x = a * (abs(r00) + abs(r10)) + ro * math.sqrt(r00 * r00 + r10 * r10)
    ext_y = a * (abs(r01) + abs(r11)) + ro * math.sqrt(r01 * r01 + r11 * r11)
    dx = max(0.0, geo[4] - (ac[0] + ext_x), (ac[0] - ext_x) - geo[5])
    dy = max(0.0, geo[6] - (ac[1] + ext_y), (ac[1] - ext_y) - geo[7])
    g = math.sqrt(max(gap, 0.0) ** 2 + dx * dx + dy * dy)
    r = 0
    for k in range(1, edges.shape[0]):
        if g >= edges[k]:
            r = k
    return r


@realtime_kernel
def coil_wrench_map(R, pose, coil, geo, rules, maps, out6):
    """Wrench per ampere (6,) of one coil with top centre ``coil`` (3,) (system frame, m) at ``pose``
    (6,); ``R`` the pose's rotation as 9 row-major entries. System frame, torque about the mover origin."""
    xy, jv, off, edges = rules
    top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23 = maps
    n_top = edges.shape[0]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    dx = coil[0] - pose[0]
    dy = coil[1] - pose[1]
    dz = coil[2] - pose[2]
    ac = (r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz, r02 * dx + r12 * dy + r22 * dz)
    Rm = (r00, r01, r02, r10, r11, r12, r20, r21, r22)  # rows: coil x, coil y, coil axis, mover frame
    tilted = r02 != 0.0 or r12 != 0.0
    s_top = geo[3] - ac[2]
    s_bot = s_top + geo[2]
    for k in range(6):
        out6[k] = 0.0
    r = coil_rule_index(Rm, ac, geo, edges)
    _part(PART_FIELD, False, top_field, xy, jv, off[r], off[r + 1], Rm, ac, tilted, s_top, geo, out6)
    rb = n_top
    _part(PART_FIELD, True, bottom_field, xy, jv, off[rb], off[rb + 1], Rm, ac, tilted, s_bot, geo, out6)
    if tilted:
        r1 = n_top + 1
        r2 = n_top + 2
        r3 = n_top + 3
        _part(PART_ORDER1, False, top_m1, xy, jv, off[r1], off[r1 + 1], Rm, ac, tilted, s_top, geo, out6)
        _part(PART_ORDER23, False, top_m23, xy, jv, off[r2], off[r2 + 1], Rm, ac, tilted, s_top, geo, out6)
        _part(PART_ORDER1, True, bottom_m1, xy, jv, off[r3], off[r3 + 1], Rm, ac, tilted, s_bot, geo, out6)
        _part(PART_ORDER23, True, bottom_m23, xy, jv, off[r3], off[r3 + 1], Rm, ac, tilted, s_bot, geo, out6)
    f0 = out6[0]
    f1 = out6[1]
    f2 = out6[2]
    q0 = out6[3]
    q1 = out6[4]
    q2 = out6[5]
    out6[0] = r00 * f0 + r01 * f1 + r02 * f2
    out6[1] = r10 * f0 + r11 * f1 + r12 * f2
    out6[2] = r20 * f0 + r21 * f1 + r22 * f2
    out6[3] = r00 * q0 + r01 * q1 + r02 * q2
    out6[4] = r10 * q0 + r11 * q1 + r12 * q2
    out6[5] = r20 * q0 + r21 * q1 + r22 * q2


@realtime_kernel
def _pose_coil(t, poses, coil_xyz, geo, rules, top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23, out):
    nc = coil_xyz.shape[1]
    p = t // nc
    c = t - p * nc
    cp = p if coil_xyz.shape[0] != 1 else 0
    R = rotation_entries(poses[p, 3], poses[p, 4], poses[p, 5])
    coil_wrench_map(R, poses[p], coil_xyz[cp, c], geo, rules, (top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23), out[p, :, c])


@parallel_kernel
def map_wrench_batch(poses, coil_xyz, geo, rules, top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23, out):
    """K for many poses from field maps: ``out[p, :, c]`` is coil ``c``'s wrench per ampere at
    ``poses[p]``. poses (P, 6) m/rad; coil_xyz (P, C, 3) or (1, C, 3) coil top centres (m); out
    (P, 6, C); the six map sets as ``maps`` of ``coil_wrench_map``. Parallel over (pose, coil) pairs;
    every pair's result is independent of the batch."""
    n = poses.shape[0] * coil_xyz.shape[1]
    for t in prange(n):
        _pose_coil(t, poses, coil_xyz, geo, rules, top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23, out)


@realtime_kernel
def map_wrench_batch_serial(poses, coil_xyz, geo, rules, top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23, out):
    """``map_wrench_batch`` on the calling thread only; the same result bit for bit."""
    for t in range(poses.shape[0] * coil_xyz.shape[1]):
        _pose_coil(t, poses, coil_xyz, geo, rules, top_field, bottom_field, top_m1, top_m23, bottom_m1, bottom_m23, out)
