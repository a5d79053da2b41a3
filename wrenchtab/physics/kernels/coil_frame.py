"""A coil seen from the mover: the geometry the coil-table builder, its analysis and the runtime
share, written once.

All coils are the same part, axes along the system's, top centre c_j. At the mover pose (p, R)
the coil's top centre in the mover frame is c = R^T (c_j - p) and its orientation there R^T.
When the mover maps onto itself under a quarter turn, the coil is turned into the first quadrant
by S = Rz(-k 90 deg) (``rotation.quadrant``): the point S c and the orientation S R^T, whose x-y-z
angles have the yaw reduced modulo the coil's own symmetry period (a square coil: 90 deg).
A coil is *active* when its centre lies in the square |c_x|, |c_y| <= half side that is centred
on the mover and turns with it (thesis Section 4.3).
"""
import math

import numpy as np

from wrenchtab.base.jit import kernel, realtime_kernel
from wrenchtab.physics.kernels.rotation import euler_xyz, quadrant, rotate_xy, rotation_entries


@realtime_kernel
def mover_frame_point(r, dx, dy, dz):
    """R^T d for R's entries ``r`` (row-major) and d = (dx, dy, dz): a system-frame offset from the
    mover origin in the mover frame."""
    return (r[0] * dx + r[3] * dy + r[6] * dz,
            r[1] * dx + r[4] * dy + r[7] * dz,
            r[2] * dx + r[5] * dy + r[8] * dz)


@realtime_kernel
def coil_angles(r, k, period, out):
    """Roll, pitch, yaw (out[0:3]) of S R^T, S = Rz(-k 90 deg), R's entries ``r`` row-major: the
    orientation of a coil (axes along the system's) in the mover frame, turned into the first
    quadrant; yaw modulo the coil's ``period``."""
    if k == 0:
        q00, q01, q02, q12 = r[0], r[3], r[6], r[7]
    elif k == 1:   # rows (row 1, -row 0) of R^T
        q00, q01, q02, q12 = r[1], r[4], r[7], -r[6]
    elif k == 2:
        q00, q01, q02, q12 = -r[0], -r[3], -r[6], -r[7]
    else:          # rows (-row 1, row 0)
        q00, q01, q02, q12 = -r[1], -r[4], -r[7], r[6]
    roll, pitch, yaw = euler_xyz(q00, q01, q02, q12, r[8])
    out[0] = roll
    out[1] = pitch
    yaw = yaw % period
    if yaw >= period:  # rounding of the modulo
        yaw -= period
    out[2] = yaw


@realtime_kernel
def coil_face_rise(a, r_out, uz, vz):
    """How far (m) the highest point of a coil's top face rises above its centre, along the mover's
    z, when the coil's x and y axes have the z components ``uz``, ``vz`` in the mover frame: the
    rounded-square planform (straight half length ``a``, outer corner radius ``r_out``) rises
    a (|u_z| + |v_z|) + r sqrt(u_z^2 + v_z^2)."""
    return a * (abs(uz) + abs(vz)) + r_out * math.hypot(uz, vz)


@kernel
def coil_face_gaps(nodes, a, r_out, zb, out):
    """``out[p]``: depth (m) below the magnets' bottom plane (z = ``zb`` in the mover frame) of the
    highest point of the top face of a coil at coil-frame node ``nodes[p]`` = (top centre x, y, z
    in the mover frame, angles of its orientation Q = Rx Ry Rz there); negative above the plane."""
    for p in range(nodes.shape[0]):
        q = rotation_entries(nodes[p, 3], nodes[p, 4], nodes[p, 5])
        out[p] = zb - nodes[p, 2] - coil_face_rise(a, r_out, q[6], q[7])


@kernel
def active_coil_points(centers, pose, half, qsign, period, idx, cxyz, points):
    """The active coils of the mover at ``pose`` (6,) among the coils with top centres ``centers``
    (N, 3), in index order: their indices into ``idx``, their top centres in the mover frame into
    ``cxyz`` (rows), and their first-quadrant coil-frame poses (S c, angles of S R^T, ``qsign`` = 0:
    no turn, k = 0) into ``points`` (rows). Returns the number of active coils."""
    r = rotation_entries(pose[3], pose[4], pose[5])
    ang = np.empty(3)
    m = 0
    for j in range(centers.shape[0]):
        cx, cy, cz = mover_frame_point(r, centers[j, 0] - pose[0], centers[j, 1] - pose[1], centers[j, 2] - pose[2])
        if abs(cx) > half or abs(cy) > half:
            continue
        k = quadrant(cx, cy) if qsign != 0 else 0
        qx, qy = rotate_xy(cx, cy, k)
        coil_angles(r, k, period, ang)
        idx[m] = j
        cxyz[m, 0] = cx
        cxyz[m, 1] = cy
        cxyz[m, 2] = cz
        points[m, 0] = qx
        points[m, 1] = qy
        points[m, 2] = cz
        points[m, 3] = ang[0]
        points[m, 4] = ang[1]
        points[m, 5] = ang[2]
        m += 1
    return m


@realtime_kernel
def _clip(px, py, n, ax, ay, b, qx, qy):
    """Clip the convex polygon (px, py)[:n] by the half-plane ax x + ay y <= b into (qx, qy); returns
    the new vertex count (Sutherland-Hodgman)."""
    m = 0
    for i in range(n):
        j = (i + 1) % n
        di = ax * px[i] + ay * py[i] - b
        dj = ax * px[j] + ay * py[j] - b
        if di <= 0.0:
            qx[m] = px[i]
            qy[m] = py[i]
            m += 1
        if (di < 0.0 < dj) or (dj < 0.0 < di):
            t = di / (di - dj)
            qx[m] = px[i] + t * (px[j] - px[i])
            qy[m] = py[i] + t * (py[j] - py[i])
            m += 1
    return m


@realtime_kernel
def _segment_distance(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between the segments ab and cd (0 when they cross)."""
    def side(px, py, qx, qy, rx, ry):
        return (qx - px) * (ry - py) - (qy - py) * (rx - px)
    s1 = side(ax, ay, bx, by, cx, cy)
    s2 = side(ax, ay, bx, by, dx, dy)
    s3 = side(cx, cy, dx, dy, ax, ay)
    s4 = side(cx, cy, dx, dy, bx, by)
    if ((s1 > 0.0 > s2) or (s1 < 0.0 < s2)) and ((s3 > 0.0 > s4) or (s3 < 0.0 < s4)):
        return 0.0
    best = math.inf
    for (px, py, qx, qy, rx, ry) in ((cx, cy, ax, ay, bx, by), (dx, dy, ax, ay, bx, by),
                                     (ax, ay, cx, cy, dx, dy), (bx, by, cx, cy, dx, dy)):
        ux = rx - qx
        uy = ry - qy
        L = ux * ux + uy * uy
        t = 0.0 if L == 0.0 else max(0.0, min(1.0, ((px - qx) * ux + (py - qy) * uy) / L))
        best = min(best, math.hypot(px - qx - t * ux, py - qy - t * uy))
    return best


@kernel
def coil_cuts_magnets(nodes, a, r_out, centers, axes, halves, out):
    """``out[p]`` = 1 where the top face of a coil at coil-frame node ``nodes[p]`` (top centre x, y, z
    in the mover frame; angles of its orientation Q = Rx Ry Rz) reaches into one of the cuboids
    (``centers`` (M, 3), ``axes`` (M, 3, 3) columns = the box's axes, ``halves`` (M, 3), mover frame, m),
    else 0. The face is the rounded square of straight half length ``a`` and corner radius ``r_out``
    (every point within ``r_out`` of the square |alpha|, |beta| <= a of the coil's own x, y); the box
    constraints cut a convex polygon out of the face's (alpha, beta) plane, and the face reaches the
    box when that polygon comes within ``r_out`` of the square. Touching is not cutting."""
    L = a + r_out + 1.0
    px = np.empty(16)
    py = np.empty(16)
    qx = np.empty(16)
    qy = np.empty(16)
    sq = ((-a, -a), (a, -a), (a, a), (-a, a))
    for p in range(nodes.shape[0]):
        q = rotation_entries(nodes[p, 3], nodes[p, 4], nodes[p, 5])
        u = (q[0], q[3], q[6])
        v = (q[1], q[4], q[7])
        cut = 0
        reach = a * math.sqrt(2.0) + r_out
        for m in range(centers.shape[0]):
            d = (nodes[p, 0] - centers[m, 0], nodes[p, 1] - centers[m, 1], nodes[p, 2] - centers[m, 2])
            # quick rejection: the face lies within ``reach`` of its centre
            far = False
            for k in range(3):
                ek = (axes[m, 0, k], axes[m, 1, k], axes[m, 2, k])
                if abs(ek[0] * d[0] + ek[1] * d[1] + ek[2] * d[2]) > halves[m, k] + reach:
                    far = True
            if far:
                continue
            n = 4
            px[0], py[0], px[1], py[1], px[2], py[2], px[3], py[3] = -L, -L, L, -L, L, L, -L, L
            for k in range(3):
                ek = (axes[m, 0, k], axes[m, 1, k], axes[m, 2, k])
                eu = ek[0] * u[0] + ek[1] * u[1] + ek[2] * u[2]
                ev = ek[0] * v[0] + ek[1] * v[1] + ek[2] * v[2]
                e0 = ek[0] * d[0] + ek[1] * d[1] + ek[2] * d[2]
                # |e0 + eu alpha + ev beta| <= half, as two half-planes
                for sgn in (1.0, -1.0):
                    if n == 0:
                        break
                    if eu == 0.0 and ev == 0.0:
                        if sgn * e0 > halves[m, k]:
                            n = 0
                        continue
                    n = _clip(px, py, n, sgn * eu, sgn * ev, halves[m, k] - sgn * e0, qx, qy)
                    for i in range(n):
                        px[i] = qx[i]
                        py[i] = qy[i]
            if n == 0:
                continue
            inside = False
            for i in range(n):  # a polygon vertex in the square
                if abs(px[i]) <= a and abs(py[i]) <= a:
                    inside = True
            dist = math.inf
            if not inside:
                for s in range(4):
                    sx0, sy0 = sq[s]
                    sx1, sy1 = sq[(s + 1) % 4]
                    for i in range(n):
                        j = (i + 1) % n
                        dist = min(dist, _segment_distance(px[i], py[i], px[j], py[j], sx0, sy0, sx1, sy1))
                # the square inside the polygon: its centre inside every edge's half-plane
                if n >= 3:
                    all_in = True
                    for i in range(n):
                        j = (i + 1) % n
                        if (px[j] - px[i]) * (0.0 - py[i]) - (py[j] - py[i]) * (0.0 - px[i]) < 0.0:
                            all_in = False
                    if all_in:
                        inside = True
            if inside or dist < r_out - 1e-12:
                cut = 1
                break
        out[p] = cut
