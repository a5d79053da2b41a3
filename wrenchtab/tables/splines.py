"""Interpolating cubic B-splines on uniform grids: the coefficients the runtime interpolates.

Along a cubic axis the runtime evaluates s(t) = sum_j c_j B(t - j) with B the uniform cubic
B-spline (``wrenchtab.runtime.kernels.interpolate``); this module computes the c_j that make s pass
through the node values, by solving the spline system along that axis once (when a table is
loaded):

* bounded axis, n >= 4 nodes: c_-1 .. c_n (n + 2 values) from the n interpolation conditions
  (c_(i-1) + 4 c_i + c_(i+1)) / 6 = f_i and the *not-a-knot* end conditions (the third
  derivative is continuous at the second and the second-to-last node: the first two and the
  last two cells are one cubic each), the spline of ``scipy.interpolate.CubicSpline``'s default;
* bounded axis, n = 3 nodes: the parabola through the three values (both cells with a zero
  third derivative), as ``CubicSpline`` does for three points;
* periodic axis (yaw over one symmetry period; its last node is its first): c_0 .. c_(m-1) for
  the m = n - 1 distinct nodes, with the interpolation conditions taken cyclically.
"""
import numpy as np

from wrenchtab.errors import TableError


def coefficient_count(n, periodic):
    """Coefficients of a cubic axis of n nodes."""
    return n - 1 if periodic else n + 2


def spline_matrix(n, periodic):
    """M (coefficients, n) with c = M f for node values f of an axis of n nodes."""
    if periodic:
        m = n - 1
        if m < 3:
            raise TableError(f"a periodic cubic axis needs at least 3 distinct nodes; got {m}")
        A = np.zeros((m, m))
        for i in range(m):
            A[i, (i - 1) % m] += 1.0 / 6.0
            A[i, i] += 4.0 / 6.0
            A[i, (i + 1) % m] += 1.0 / 6.0
        sel = np.zeros((m, n))
        sel[:, :m] = np.eye(m)  # the last node is the first one again
        return np.linalg.solve(A, sel)
    if n < 3:
        raise TableError(f"a cubic axis needs at least 3 nodes; got {n}")
    A = np.zeros((n + 2, n + 2))  # unknowns c_-1 .. c_n at columns 0 .. n + 1
    rhs = np.zeros((n + 2, n))
    for i in range(n):
        A[i, i:i + 3] = (1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0)
        rhs[i, i] = 1.0
    if n == 3:  # zero third derivative on both cells: a parabola
        A[3, 0:4] = (-1.0, 3.0, -3.0, 1.0)
        A[4, 1:5] = (-1.0, 3.0, -3.0, 1.0)
    else:       # not-a-knot: no jump of the third derivative at the second and second-to-last node
        A[n, 0:5] = (1.0, -4.0, 6.0, -4.0, 1.0)
        A[n + 1, n - 3:n + 2] = (1.0, -4.0, 6.0, -4.0, 1.0)
    return np.linalg.solve(A, rhs)


def spline_coefficients(values, cubic_axes, periodic):
    """The coefficients of ``values`` (grid..., *trailing) with cubic splines along the axes
    ``cubic_axes`` (the others keep their node values); ``periodic[a]`` marks a periodic axis."""
    out = np.asarray(values, dtype=np.float64)
    for a in cubic_axes:
        M = spline_matrix(out.shape[a], bool(periodic[a]))
        out = np.moveaxis(np.tensordot(M, out, axes=([1], [a])), 0, a)
    return np.ascontiguousarray(out)


def fill_from_valid(values, valid, cubic_axes, periodic):
    """``values`` (grid..., *trailing) with every node marked invalid replaced, along each cubic axis
    in turn, by the piecewise-linear continuation of that line's valid nodes (interpolated between
    them, extended from the nearest two beyond them, circular on a periodic axis): what the cubic
    axes' spline solve then reads, so that a node where the mover cannot be (whose value is the
    model's continuation through the magnets) never spreads along a spline beyond its own cell.

    A node stays as it is when no line through it along a cubic axis has a valid node. Returns
    (values, number of nodes filled)."""
    out = np.array(values, dtype=np.float64, copy=True)
    ok = np.array(valid, dtype=bool, copy=True)
    grid = ok.shape
    filled = 0
    for a in cubic_axes:
        n = grid[a]
        v = np.moveaxis(out, a, len(grid) - 1)  # (other grid axes..., n, *trailing) view
        o = np.moveaxis(ok, a, -1)
        lines = np.argwhere(~o.all(axis=-1) & o.any(axis=-1))
        for line in map(tuple, lines):
            good = np.flatnonzero(o[line])
            bad = np.flatnonzero(~o[line])
            vals = v[line]  # (n, *trailing), a view into ``out``
            for i in bad:
                vals[i] = _continuation(vals, good, i, n, bool(periodic[a]))
            filled += len(bad)
            o[line] = True
    return out, filled


def _continuation(vals, good, i, n, periodic):
    """The value at node i of a line from its valid nodes ``good`` (sorted): linear between the
    nearest valid nodes on either side, or from the nearest two on one side (one: constant)."""
    m = n - 1 if periodic else n  # a periodic axis' last node is its first one again
    if periodic:
        cand = np.concatenate([good[good < m] - m, good[good < m], good[good < m] + m])
    else:
        cand = good
    lo = cand[cand < i]
    hi = cand[cand > i]
    def at(j):
        return vals[j % m] if periodic else vals[j]
    if len(lo) and len(hi):
        j0, j1 = lo[-1], hi[0]
    elif len(lo) >= 2:
        j0, j1 = lo[-2], lo[-1]
    elif len(hi) >= 2:
        j0, j1 = hi[0], hi[1]
    else:
        return at((lo if len(lo) else hi)[0])
    w = (i - j0) / (j1 - j0)
    return (1.0 - w) * at(j0) + w * at(j1)
