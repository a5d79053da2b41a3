"""Building field-map levels: the column map quantities on a lateral grid at one depth.

Lattice convolution (magnets whose vertices lie on a common lattice of pitch ``n * h``): every
term of the closed forms is a function of (node - vertex) for one magnet orientation and one
vertex height, so a level is a sum over such *groups* of one kernel grid (the per-vertex
contribution at every node - vertex offset, ``vertex_kernel_grid``) convolved with the group's
sparse vertex weights (``scatter_vertex_weights``). Direct evaluation (``map_grid_direct``) sums
over the magnets at every node instead, for movers without a lattice.

Moments (for the tilt expansion) are depth integrals of A: ``moment_step`` moves the moment state
(Q1, Q2, Q3 at depth s') up to a shallower depth s, ``moment_add`` adds one quadrature node's A.
"""
import math

from numba import prange

from wrenchtab.base.jit import kernel, parallel_kernel

from .column_integrals import column_map_values, corner_column_antiderivatives


@parallel_kernel
def vertex_kernel_grid(rot, d, sd, c, dz, dx0, dy0, h, out):
    """Per unit vertex weight, the closed-form antiderivatives (A0, A1, A2, P4) of one group's
    vertex at the offsets (dx0 + i h, dy0 + j h, dz) from it (mover frame), into ``out`` (nx, ny, 4).
    ``rot`` (3, 3): the group's kernel frame; the mover's z is ``sd`` times its local axis ``d``;
    ``c`` = B_r / (4 pi). The caller subtracts the same at the far end."""
    nx = out.shape[0]
    ny = out.shape[1]
    for i in prange(nx):
        dx = dx0 + i * h
        for j in range(ny):
            dy = dy0 + j * h
            X = rot[0, 0] * dx + rot[1, 0] * dy + rot[2, 0] * dz
            Y = rot[0, 1] * dx + rot[1, 1] * dy + rot[2, 1] * dz
            Z = rot[0, 2] * dx + rot[1, 2] * dy + rot[2, 2] * dz
            W0, W1, W2, F, I = corner_column_antiderivatives(d, X, Y, Z)
            b0 = -c * sd * W0
            b1 = -c * sd * W1
            b2 = -c * sd * W2
            out[i, j, 0] = rot[0, 0] * b0 + rot[0, 1] * b1 + rot[0, 2] * b2
            out[i, j, 1] = rot[1, 0] * b0 + rot[1, 1] * b1 + rot[1, 2] * b2
            out[i, j, 2] = rot[2, 0] * b0 + rot[2, 1] * b1 + rot[2, 2] * b2
            out[i, j, 3] = c * sd * I


@parallel_kernel
def scatter_vertex_weights(kgrid, ci, cj, w, n, kx0, ky0, nq, out):
    """``out[i, j, :nq] += sum_v w[v] * kgrid[i - ci[v] n + kx0, j - cj[v] n + ky0, :nq]``: the
    group's vertices (lattice indices ci, cj, weights w) convolved with its kernel grid."""
    nx = out.shape[0]
    ny = out.shape[1]
    for i in prange(nx):
        for v in range(w.shape[0]):
            ki = i - ci[v] * n + kx0
            kj0 = -cj[v] * n + ky0
            wv = w[v]
            for j in range(ny):
                for q in range(nq):
                    out[i, j, q] += wv * kgrid[ki, j + kj0, q]


@parallel_kernel
def map_grid_direct(x0, y0, h, z, zfar, center, rot, dims, remanence, verts, signs, nvert, out):
    """``out[i, j]`` = (A0, A1, A2, P4) at (x0 + i h, y0 + j h, z), summed over all magnets."""
    for i in prange(out.shape[0]):
        x = x0 + i * h
        for j in range(out.shape[1]):
            a0, a1, a2, p4 = column_map_values(x, y0 + j * h, z, zfar, center, rot, dims, remanence,
                                               verts, signs, nvert)
            out[i, j, 0] = a0
            out[i, j, 1] = a1
            out[i, j, 2] = a2
            out[i, j, 3] = p4


@parallel_kernel
def moment_step(q, ds):
    """Moment state ``q`` (nx, ny, 9) = (Q1, Q2, Q3) at depth s' -> the part of the moments at
    s = s' - ds that comes from below s': Q1 += 0, Q2 += 2 ds Q1, Q3 += 3 ds Q2 + 3 ds^2 Q1
    (binomial shift of int (sigma - s)^n A d sigma)."""
    for i in prange(q.shape[0]):
        for j in range(q.shape[1]):
            for c in range(3):
                q1 = q[i, j, c]
                q2 = q[i, j, 3 + c]
                q[i, j, 6 + c] += 3.0 * ds * q2 + 3.0 * ds * ds * q1
                q[i, j, 3 + c] += 2.0 * ds * q1


@parallel_kernel
def moment_add(q, a, weight, tau):
    """Add one depth-quadrature node: Q_n += weight * n * tau^(n-1) * A for n = 1, 2, 3;
    ``a`` (nx, ny, >= 3) holds A at the node, ``tau`` its depth below the state's depth."""
    for i in prange(q.shape[0]):
        for j in range(q.shape[1]):
            for c in range(3):
                v = weight * a[i, j, c]
                q[i, j, c] += v
                q[i, j, 3 + c] += 2.0 * tau * v
                q[i, j, 6 + c] += 3.0 * tau * tau * v


@kernel
def _lagrange4(t):
    return (-t * (t - 1.0) * (t - 2.0) * (1.0 / 6.0), (t + 1.0) * (t - 1.0) * (t - 2.0) * 0.5,
            -(t + 1.0) * t * (t - 2.0) * 0.5, (t + 1.0) * t * (t - 1.0) * (1.0 / 6.0))


@parallel_kernel
def regrid_bicubic(src, sx0, sh, dst, dx0, dh):
    """``dst[i, j, :]`` = bicubic Lagrange interpolation of ``src`` (grid sx0 + k sh in x and y) at
    (dx0 + i dh, dx0 + j dh). The caller makes sure every 4 x 4 stencil lies inside ``src``."""
    nq = dst.shape[2]
    for i in prange(dst.shape[0]):
        fx = (dx0 + i * dh - sx0) / sh
        ix = int(math.floor(fx))
        wx = _lagrange4(fx - ix)
        for j in range(dst.shape[1]):
            fy = (dx0 + j * dh - sx0) / sh
            iy = int(math.floor(fy))
            wy = _lagrange4(fy - iy)
            for q in range(nq):
                acc = 0.0
                for a in range(4):
                    row = 0.0
                    for b in range(4):
                        row += wy[b] * src[ix - 1 + a, iy - 1 + b, q]
                    acc += wx[a] * row
                dst[i, j, q] = acc
