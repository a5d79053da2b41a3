"""Magnet footprints of movers flying level: the rotated x-y bounding box of a mover's magnets, and
the separating-axis test and distance of two such boxes (convex quadrilaterals)."""
import math

from wrenchtab.base.jit import realtime_kernel


@realtime_kernel
def corners(bounds, pose, k, out):
    """Footprint corners (4 x 2, counter-clockwise) of mover k at pose[k] into out."""
    c = math.cos(pose[k, 5])
    s = math.sin(pose[k, 5])
    for i in range(4):
        x = bounds[k, 0] if i == 0 or i == 3 else bounds[k, 1]
        y = bounds[k, 2] if i < 2 else bounds[k, 3]
        out[i, 0] = c * x - s * y + pose[k, 0]
        out[i, 1] = s * x + c * y + pose[k, 1]


@realtime_kernel
def separated(a, b):
    """True when an edge normal of a or b separates the two quadrilaterals."""
    for q in range(2):
        p = a if q == 0 else b
        for i in range(4):
            j = (i + 1) % 4
            nx = p[i, 1] - p[j, 1]
            ny = p[j, 0] - p[i, 0]
            amin = 1e300
            amax = -1e300
            bmin = 1e300
            bmax = -1e300
            for v in range(4):
                pa = a[v, 0] * nx + a[v, 1] * ny
                pb = b[v, 0] * nx + b[v, 1] * ny
                amin = min(amin, pa)
                amax = max(amax, pa)
                bmin = min(bmin, pb)
                bmax = max(bmax, pb)
            if amax <= bmin or bmax <= amin:
                return True
    return False


@realtime_kernel
def gap(a, b):
    """Distance between two separated quadrilaterals: the nearest vertex-edge pair."""
    d = 1e300
    for q in range(2):
        p = a if q == 0 else b
        e = b if q == 0 else a
        for v in range(4):
            for i in range(4):
                j = (i + 1) % 4
                ex = e[j, 0] - e[i, 0]
                ey = e[j, 1] - e[i, 1]
                t = ((p[v, 0] - e[i, 0]) * ex + (p[v, 1] - e[i, 1]) * ey) / (ex * ex + ey * ey)
                t = min(1.0, max(0.0, t))
                dx = p[v, 0] - e[i, 0] - t * ex
                dy = p[v, 1] - e[i, 1] - t * ey
                d = min(d, math.sqrt(dx * dx + dy * dy))
    return d
