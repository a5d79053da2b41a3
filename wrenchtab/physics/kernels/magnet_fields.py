"""Magnetic flux density of uniformly magnetised permanent magnets, in the magnet's own frame.

Every kernel magnet is magnetised along one axis of its own frame: +z for the axial kinds (the
layer above rotates cuboids magnetised along x or y, and flips discs magnetised along -z, so that
this holds), +x for the transverse disc. A magnet magnetised in any other direction is the sum of
such parts (superposition; ``wrenchtab.physics.mover.pack_mover``). Three kinds:

* ``KIND_DISC_EXACT`` -- axially magnetised cylinder, closed form with complete elliptic
  integrals (Derby & Olbert 2010), evaluated with Bulirsch's generalised integral ``cel``.
* ``KIND_PRISM_NODES`` -- a prism whose two faces are the same rectilinear polygon (a cuboid is
  the 4-vertex case, a disc approximated by a staircase the M-vertex case). The field of the
  face charges reduces to a signed sum over the polygon's vertices, the *magnetic nodes*
  (Bancel 1999; paper eq. 5).
* ``KIND_DISC_TRANSVERSE`` -- a cylinder magnetised across its axis (along +x): its charges
  sigma = M cos(phi) sit on the side surface only. Each vertical line of charge has a closed-form
  field; the lines are summed by the trapezoidal rule in phi, which converges geometrically for a
  periodic integrand, with as many angles as the point's distance from the rim asks for
  (``transverse_angles``).

All return B = mu0 * H of the magnet's surface charges, which is the flux density everywhere
outside the magnet (the only place a coil can be).

Two paths evaluate the exact disc: ``disc_field_exact`` point by point (the reference), and
``disc_field_block`` for the wrench kernel, which takes a block of points at once, uses the
disc's exterior multipole series (``disc_multipole_coefficients``; truncation < 1e-13) for the
points beyond ``MULTIPOLE_RADIUS`` enclosing-sphere radii and the closed form, written for
SIMD, for the others. Both agree with magpylib to ~1e-13 (tests/test_fields.py).
"""
import math

import numpy as np

from wrenchtab.base.jit import kernel


KIND_DISC_EXACT = 0
KIND_PRISM_NODES = 1
KIND_DISC_TRANSVERSE = 2

_CEL_TOL = 1e-8  # Bulirsch's CA: the relative error of cel is about CA**2
_HALF_PI = 0.5 * math.pi
_INV_4PI = 0.25 / math.pi


@kernel
def cel_pair(kc, p2, a2, b2):
    """Two generalised complete elliptic integrals sharing the modulus ``kc``.

    Returns ``C(kc, 1, 1, -1)`` and ``C(kc, p2, a2, b2)`` where
    ``C(kc, p, a, b) = int_0^{pi/2} (a cos^2 + b sin^2) / ((cos^2 + p sin^2) sqrt(cos^2 + kc^2 sin^2))``.
    Bulirsch's iteration for the modulus is shared; only the p-dependent terms are duplicated.
    """
    qc = abs(kc)
    e = qc
    em = 1.0
    # first integral: p = 1, a = 1, b = -1
    pa = 1.0
    aa = 1.0
    ba = -1.0
    # second integral
    a = a2
    b = b2
    if p2 > 0.0:
        pb = math.sqrt(p2)
        bb = b / pb
        ab = a
    else:
        f = qc * qc
        q = 1.0 - f
        g = 1.0 - p2
        f = f - p2
        q = q * (b - a * p2)
        pb = math.sqrt(f / g)
        ab = (a - b) / g
        bb = -q / (g * g * pb) + ab * pb
    for _ in range(64):
        f = aa
        aa = aa + ba / pa
        g = e / pa
        ba = 2.0 * (ba + f * g)
        pa = g + pa
        f = ab
        ab = ab + bb / pb
        g = e / pb
        bb = 2.0 * (bb + f * g)
        pb = g + pb
        g = em
        em = em + qc
        if abs(g - qc) <= g * _CEL_TOL:
            break
        qc = 2.0 * math.sqrt(e)
        e = qc * em
    c1 = _HALF_PI * (ba + aa * em) / (em * (em + pa))
    c2 = _HALF_PI * (bb + ab * em) / (em * (em + pb))
    return c1, c2


@kernel
def disc_field_exact(x, y, z, radius, half_height, remanence):
    """B (T) at (x, y, z) (m) of a disc magnetised along +z, centred at the origin.

    Derby & Olbert (2010), ideal solenoid with B0 = Br / pi and alpha = radius / sqrt(z^2 + (rho + radius)^2).
    """
    rho = math.sqrt(x * x + y * y)
    rp = radius + rho
    rm = radius - rho
    gamma = rm / rp
    g2 = gamma * gamma
    b_rho = 0.0
    b_z = 0.0
    for face in range(2):
        if face == 0:
            zz = z + half_height
            sgn = 1.0
        else:
            zz = z - half_height
            sgn = -1.0
        den = zz * zz + rp * rp
        alpha = 1.0 / math.sqrt(den)
        kc = math.sqrt((zz * zz + rm * rm) / den)
        c1, c2 = cel_pair(kc, g2, 1.0, gamma)
        b_rho += sgn * alpha * c1
        b_z += sgn * zz * alpha * c2
    scale = remanence / math.pi
    b_z *= scale * radius / rp
    b_rho *= scale * radius
    if rho > 0.0:
        return b_rho * x / rho, b_rho * y / rho, b_z
    return 0.0, 0.0, b_z


@kernel
def prism_field_nodes(x, y, z, verts, signs, nvert, half_height, remanence):
    """B (T) at (x, y, z) (m) of a prism magnetised along +z with rectilinear polygon faces.

    ``verts[:nvert]`` are the face polygon's vertices (m) in order around the boundary, ``signs``
    their alternating +1/-1 weights (+1 at a vertex that is the lower-x, lower-y corner of a
    rectangle in a decomposition). Paper eq. 5, with the logarithms written as asinh so that the
    terms of a vertical / horizontal edge pair stay accurate.
    """
    bx = 0.0
    by = 0.0
    bz = 0.0
    for face in range(2):
        if face == 0:
            zz = z - half_height
            sigma = 1.0
        else:
            zz = z + half_height
            sigma = -1.0
        z2 = zz * zz
        for k in range(nvert):
            xx = x - verts[k, 0]
            yy = y - verts[k, 1]
            r = math.sqrt(xx * xx + yy * yy + z2)
            s = sigma * signs[k]
            bz += s * math.atan(xx * yy / (zz * r))
            bx -= s * math.asinh(yy / math.sqrt(xx * xx + z2))
            by -= s * math.asinh(xx / math.sqrt(yy * yy + z2))
    scale = remanence * _INV_4PI
    return bx * scale, by * scale, bz * scale


TRANSVERSE_DIGITS = 20.0   # trapezoid error ~ exp(-angles x strip width) ~ exp(-20) ~ 2e-9 of the part
TRANSVERSE_MIN_ANGLES = 8
TRANSVERSE_MAX_ANGLES = 4096


@kernel
def transverse_angles(x, y, z, radius, half_height):
    """Trapezoid angles for the transverse disc at (x, y, z): the line-charge integrand is analytic
    in the strip |Im phi| < w, w = acosh((rho^2 + a^2 + u^2) / (2 a rho)) with u the height beyond
    the nearer face (0 beside the disc), so the rule's error falls as exp(-n w)."""
    rho = math.sqrt(x * x + y * y)
    u = max(abs(z) - half_height, 0.0)
    if rho < 1e-9 * radius:
        return TRANSVERSE_MIN_ANGLES
    arg = (rho * rho + radius * radius + u * u) / (2.0 * radius * rho)
    w = math.acosh(max(arg, 1.0 + 1e-15))
    n = int(TRANSVERSE_DIGITS / max(w, 1e-6)) + 1
    n = max(TRANSVERSE_MIN_ANGLES, min(TRANSVERSE_MAX_ANGLES, n))
    return (n + 7) // 8 * 8


@kernel
def disc_field_transverse(x, y, z, radius, half_height, remanence):
    """B (T) at (x, y, z) (m) of a disc (axis z, centred at the origin) magnetised along +x.

    The side-surface charge Br cos(phi) / mu0 as vertical lines: a line at angle phi contributes
    (Br a dphi / 4 pi) cos(phi) ((dx, dy) f, 1/s1 - 1/s2) with d the horizontal distance,
    u1,2 = z -+ h, s1,2 = sqrt(d^2 + u1,2^2) and f = (u2/s2 - u1/s1) / d^2 (written without the
    cancellation above and below the disc).
    """
    n = transverse_angles(x, y, z, radius, half_height)
    dphi = 2.0 * math.pi / n
    cd = math.cos(dphi)
    sd = math.sin(dphi)
    c = math.cos(0.5 * dphi)
    s = math.sin(0.5 * dphi)
    u1 = z - half_height
    u2 = z + half_height
    bx = 0.0
    by = 0.0
    bz = 0.0
    same_side = u1 * u2 > 0.0
    for _ in range(n):
        dx = x - radius * c
        dy = y - radius * s
        d2 = dx * dx + dy * dy
        s1 = math.sqrt(d2 + u1 * u1)
        s2 = math.sqrt(d2 + u2 * u2)
        if same_side:
            f = (u2 * u2 - u1 * u1) / ((u2 * s1 + u1 * s2) * s1 * s2)
        else:
            f = (u2 / s2 - u1 / s1) / d2
        bx += c * f * dx
        by += c * f * dy
        bz += c * (1.0 / s1 - 1.0 / s2)
        c, s = c * cd - s * sd, s * cd + c * sd
    scale = remanence * radius * dphi * _INV_4PI
    return bx * scale, by * scale, bz * scale


@kernel
def magnet_field(m, x, y, z, kind, dims, remanence, verts, signs, nvert):
    """B of magnet ``m`` at a point of its own frame, dispatching on its kind."""
    if kind[m] == KIND_DISC_EXACT:
        return disc_field_exact(x, y, z, dims[m, 0], dims[m, 1], remanence[m])
    if kind[m] == KIND_DISC_TRANSVERSE:
        return disc_field_transverse(x, y, z, dims[m, 0], dims[m, 1], remanence[m])
    return prism_field_nodes(x, y, z, verts[m], signs[m], nvert[m], dims[m, 1], remanence[m])


@kernel
def mover_field(points, kind, center, rot, dims, remanence, verts, signs, nvert, mpole, out):
    """B (T) of all magnets at ``points`` (n, 3) given in the mover frame (m); writes ``out``.

    Point-by-point reference path (closed forms only; ``mpole`` is accepted and unused).
    """
    n_mag = kind.shape[0]
    for i in range(points.shape[0]):
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        for m in range(n_mag):
            dx = points[i, 0] - center[m, 0]
            dy = points[i, 1] - center[m, 1]
            dz = points[i, 2] - center[m, 2]
            r = rot[m]
            lx = r[0, 0] * dx + r[1, 0] * dy + r[2, 0] * dz
            ly = r[0, 1] * dx + r[1, 1] * dy + r[2, 1] * dz
            lz = r[0, 2] * dx + r[1, 2] * dy + r[2, 2] * dz
            fx, fy, fz = magnet_field(m, lx, ly, lz, kind, dims, remanence, verts, signs, nvert)
            b0 += r[0, 0] * fx + r[0, 1] * fy + r[0, 2] * fz
            b1 += r[1, 0] * fx + r[1, 1] * fy + r[1, 2] * fz
            b2 += r[2, 0] * fx + r[2, 1] * fy + r[2, 2] * fz
        out[i, 0] = b0
        out[i, 1] = b1
        out[i, 2] = b2


_CEL_MAX_ITER = 10  # Bulirsch iterations in the block kernel (converged for kc > ~1e-9)
BLOCK_SCRATCH_ROWS = 15


@kernel
def disc_field_exact_block(x, y, z, n, radius, half_height, remanence, bx, by, bz, work):
    """``disc_field_exact`` for the first ``n`` points of x, y, z (m) into bx, by, bz (T).

    Same closed form, arranged for SIMD: every step is a branch-free loop over the points, and
    the Bulirsch iteration runs until the slowest point of the block has converged (at most
    ``_CEL_MAX_ITER``; a point still not converged then -- closer than ~1e-9 radius to the rim --
    is recomputed with the adaptive scalar kernel). ``work`` is scratch of shape (BLOCK_SCRATCH_ROWS, >= n).
    """
    scale = remanence / math.pi
    rp = work[0]
    rm = work[1]
    pb0 = work[2]
    bb0 = work[3]
    aa = work[4]
    ba = work[5]
    pa = work[6]
    ab = work[7]
    bb = work[8]
    pb = work[9]
    e = work[10]
    em = work[11]
    qc = work[12]
    bad = work[13]
    rhos = work[14]
    for i in range(n):
        rho = math.sqrt(x[i] * x[i] + y[i] * y[i])
        rhos[i] = rho
        bad[i] = 0.0
        rp[i] = radius + rho
        rm[i] = radius - rho
        gamma = rm[i] / rp[i]
        gamma = gamma if abs(gamma) > 1e-15 else 1e-15
        pb0[i] = abs(gamma)
        bb0[i] = gamma / pb0[i]
        bx[i] = 0.0
        bz[i] = 0.0
    for face in range(2):
        dz = half_height if face == 0 else -half_height
        sgn = 1.0 if face == 0 else -1.0
        for i in range(n):
            zz = z[i] + dz
            den = zz * zz + rp[i] * rp[i]
            qc[i] = math.sqrt((zz * zz + rm[i] * rm[i]) / den)
            e[i] = qc[i]
            em[i] = 1.0
            pa[i] = 1.0
            aa[i] = 1.0
            ba[i] = -1.0
            pb[i] = pb0[i]
            ab[i] = 1.0
            bb[i] = bb0[i]
        for _ in range(_CEL_MAX_ITER - 1):
            gap = 0.0
            for i in range(n):  # block convergence: largest relative AGM gap
                gap = max(gap, abs(em[i] - qc[i]) - em[i] * _CEL_TOL)
            if gap <= 0.0:
                break
            for i in range(n):
                inv = 1.0 / pa[i]
                f = aa[i]
                aa[i] = f + ba[i] * inv
                g = e[i] * inv
                ba[i] = 2.0 * (ba[i] + f * g)
                pa[i] = g + pa[i]
                inv = 1.0 / pb[i]
                f = ab[i]
                ab[i] = f + bb[i] * inv
                g = e[i] * inv
                bb[i] = 2.0 * (bb[i] + f * g)
                pb[i] = g + pb[i]
                em_old = em[i]
                em[i] = em_old + qc[i]
                qc[i] = 2.0 * math.sqrt(e[i])
                e[i] = qc[i] * em[i]
        for i in range(n):  # last iteration, with the convergence test, and the sums
            inv = 1.0 / pa[i]
            f = aa[i]
            a1 = f + ba[i] * inv
            g = e[i] * inv
            b1 = 2.0 * (ba[i] + f * g)
            p1 = g + pa[i]
            inv = 1.0 / pb[i]
            f = ab[i]
            a2 = f + bb[i] * inv
            g = e[i] * inv
            b2 = 2.0 * (bb[i] + f * g)
            p2 = g + pb[i]
            em_old = em[i]
            em1 = em_old + qc[i]
            bad[i] += abs(em_old - qc[i]) > em_old * _CEL_TOL  # not converged
            c1 = _HALF_PI * (b1 + a1 * em1) / (em1 * (em1 + p1))
            c2 = _HALF_PI * (b2 + a2 * em1) / (em1 * (em1 + p2))
            zz = z[i] + dz
            alpha = 1.0 / math.sqrt(zz * zz + rp[i] * rp[i])
            bx[i] += sgn * alpha * c1
            bz[i] += sgn * zz * alpha * c2
    for i in range(n):
        br = bx[i] * scale * radius / max(rhos[i], 1e-300)
        bx[i] = br * x[i]
        by[i] = br * y[i]
        bz[i] = bz[i] * scale * radius / rp[i]
    for i in range(n):
        if bad[i] != 0.0:
            bx[i], by[i], bz[i] = disc_field_exact(x[i], y[i], z[i], radius, half_height, remanence)


MULTIPOLE_TERMS = 18      # at most: odd multipoles n = 1, 3, ..., 35
MULTIPOLE_RADIUS = 2.5    # used beyond this many enclosing-sphere radii (error < 1e-13)
DISC_SCRATCH_ROWS = BLOCK_SCRATCH_ROWS + 6
_LEG_A = np.array([(2.0 * m + 1.0) / (m + 1.0) for m in range(2 * MULTIPOLE_TERMS + 2)])
_LEG_B = np.array([m / (m + 1.0) for m in range(2 * MULTIPOLE_TERMS + 2)])
_LOG_MP_TOL = math.log(1e-13)


@kernel
def disc_multipole_coefficients(radius, half_height, remanence, out):
    """Exterior axial multipole coefficients of an axially magnetised disc into ``out`` (terms,).

    The field beyond the enclosing sphere is B = -grad psi with
    psi = sum_n out[(n - 1) / 2] P_n(cos theta) / r^(n + 1), n odd: the moments of the face charges
    +-Br at z = +-half_height, i.e. (1 / 4 pi) * 2 Br int_disc r'^n P_n(cos theta') dA.
    """
    for j in range(out.shape[0]):
        n = 2 * j + 1
        s = 0.0
        # r^n P_n(cos t) = sum_k (-1)^k n! / (4^k k!^2 (n - 2k)!) z^(n-2k) rho^(2k)
        coef = 1.0
        for k in range(n // 2 + 1):
            if k > 0:
                coef *= -(n - 2 * k + 2) * (n - 2 * k + 1) / (4.0 * k * k)
            s += coef * half_height ** (n - 2 * k) * 2.0 * math.pi * radius ** (2 * k + 2) / (2 * k + 2)
        out[j] = 2.0 * remanence * s / (4.0 * math.pi)


@kernel
def disc_field_multipole_block(x, y, z, n, coeffs, n_terms, bx, by, bz, st):
    """Disc field by its exterior multipole series for points beyond the enclosing sphere.

    B_z = sum c_n (n + 1) P_(n+1)(u) / r^(n+2), B_rho = sum c_n sin(theta) P'_(n+1)(u) / r^(n+2),
    u = cos(theta), n = 1, 3, ..., 2 n_terms - 1, with the Legendre recurrences for P and P'.
    The state lives in one 2-D scratch array ``st`` (>= 9 rows, >= n) indexed directly, so the
    point loops vectorise.
    """
    for i in range(n):
        ir = 1.0 / math.sqrt(x[i] * x[i] + y[i] * y[i] + z[i] * z[i])
        st[0, i] = ir * ir          # 1 / r^2
        st[1, i] = z[i] * ir        # u
        st[2, i] = 1.0              # P_(m-1)
        st[3, i] = z[i] * ir        # P_m
        st[4, i] = 0.0              # P'_(m-1)
        st[5, i] = 1.0              # P'_m
        st[6, i] = ir * ir * ir     # 1 / r^(m+2)
        st[7, i] = 0.0              # B_z
        st[8, i] = 0.0              # B_rho / sin(theta)
    for j in range(n_terms):
        m = 2 * j + 1  # odd m: step P_m -> P_(m+1) (accumulate), then P_(m+1) -> P_(m+2)
        a1 = _LEG_A[m]
        b1 = _LEG_B[m]
        c1 = 2.0 * m + 1.0
        a2 = _LEG_A[m + 1]
        b2 = _LEG_B[m + 1]
        c2 = 2.0 * m + 3.0
        cz = coeffs[j] * (m + 1.0)
        cr = coeffs[j]
        for i in range(n):
            u = st[1, i]
            pc = st[3, i]
            pw = st[6, i]
            pn = a1 * u * pc - b1 * st[2, i]
            dn = st[4, i] + c1 * pc
            st[7, i] += cz * pn * pw
            st[8, i] += cr * dn * pw
            st[6, i] = pw * st[0, i]
            st[3, i] = a2 * u * pn - b2 * pc
            st[2, i] = pn
            st[5, i] = st[5, i] + c2 * pn
            st[4, i] = dn
            # after the swap: st[4] = P'_(m+1), st[5] = P'_(m+2)
    for i in range(n):
        s = st[8, i] * math.sqrt(st[0, i])  # (B_rho / sin theta) / r = B_rho / rho
        bx[i] = s * x[i]
        by[i] = s * y[i]
        bz[i] = st[7, i]


@kernel
def disc_field_block(x, y, z, n, radius, half_height, remanence, coeffs, bx, by, bz, work, idx):
    """Exact disc field at n points: multipole series far away, elliptic closed form near.

    Points beyond MULTIPOLE_RADIUS enclosing-sphere radii use the series (truncation < 1e-13
    relative), the others the closed form, so the result is the closed form to rounding.
    ``coeffs`` from ``disc_multipole_coefficients``; ``work`` (DISC_SCRATCH_ROWS, >= n) and
    ``idx`` (>= n,) int64 are scratch.
    """
    a2 = radius * radius + half_height * half_height  # enclosing sphere radius^2
    r_far2 = MULTIPOLE_RADIUS * MULTIPOLE_RADIUS * a2
    n_near = 0
    r2_min = np.inf
    for i in range(n):  # branch-free compaction of the near points' indices
        r2 = x[i] * x[i] + y[i] * y[i] + z[i] * z[i]
        near = r2 < r_far2
        idx[n_near] = i
        n_near += near
        r2_min = min(r2_min, r2 if not near else np.inf)
    if n_near < n:
        # terms for a truncation error below ~1e-13 at the nearest far point: (a/r)^(2N) < 1e-13
        n_terms = min(MULTIPOLE_TERMS, int(math.ceil(_LOG_MP_TOL / math.log(a2 / r2_min))))
        disc_field_multipole_block(x, y, z, n, coeffs, n_terms, bx, by, bz, work)
    if n_near == 0:
        return
    gx = work[BLOCK_SCRATCH_ROWS]
    gy = work[BLOCK_SCRATCH_ROWS + 1]
    gz = work[BLOCK_SCRATCH_ROWS + 2]
    hx = work[BLOCK_SCRATCH_ROWS + 3]
    hy = work[BLOCK_SCRATCH_ROWS + 4]
    hz = work[BLOCK_SCRATCH_ROWS + 5]
    for k in range(n_near):
        i = idx[k]
        gx[k] = x[i]
        gy[k] = y[i]
        gz[k] = z[i]
    disc_field_exact_block(gx, gy, gz, n_near, radius, half_height, remanence, hx, hy, hz, work)
    for k in range(n_near):
        i = idx[k]
        bx[i] = hx[k]
        by[i] = hy[k]
        bz[i] = hz[k]
