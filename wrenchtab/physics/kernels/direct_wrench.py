"""Batched Lorentz wrench of coils on a magnet mover (paper eqs. 1-2, 8-14).

For every pose and coil the kernel sums, over the coil's quadrature points a with current
element vectors j (A*m per ampere, i.e. weight * J), the force ``F = -sum j x B(a)`` and the torque
about the mover origin ``T = -sum (a - p) x (j x B(a))``. The work is done in the mover frame
(points and current elements rotated once per point, not once per magnet) and the results are
rotated back to the system frame.
"""

from numba import prange
import numpy as np

from wrenchtab.base.jit import kernel, parallel_kernel

from .magnet_fields import (DISC_SCRATCH_ROWS, KIND_DISC_EXACT, KIND_DISC_TRANSVERSE, disc_field_block,
                            disc_field_transverse, prism_field_nodes)
from .rotation import rotation_entries


@kernel
def rotation_xyz(roll, pitch, yaw, out):
    """R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4) into ``out`` (3, 3)."""
    e = rotation_entries(roll, pitch, yaw)
    for k in range(9):
        out[k // 3, k % 3] = e[k]


BLOCK = 192  # quadrature points processed together: one depth layer of the default rule
SCRATCH_ROWS = 15 + DISC_SCRATCH_ROWS


@kernel
def coil_wrench(pose, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                verts, signs, nvert, mpole, R, work, idx, out6):
    """Wrench per ampere of one coil (top centre ``coil_xyz``) at one ``pose``; writes ``out6``.

    ``R`` is the pose's rotation; ``work`` (SCRATCH_ROWS, BLOCK) and ``idx`` (BLOCK,) int64 are
    scratch.
    """
    px = pose[0]
    py = pose[1]
    pz = pose[2]
    n_mag = kind.shape[0]
    ax = work[0]
    ay = work[1]
    az = work[2]
    jx = work[3]
    jy = work[4]
    jz = work[5]
    lx = work[6]
    ly = work[7]
    lz = work[8]
    gx = work[9]
    gy = work[10]
    gz = work[11]
    bx = work[12]
    by = work[13]
    bz = work[14]
    fwork = work[15:]
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    n_q = rule_pts.shape[0]
    for q0 in range(0, n_q, BLOCK):
        nb = min(BLOCK, n_q - q0)
        for i in range(nb):
            q = q0 + i
            dx = coil_xyz[0] + rule_pts[q, 0] - px
            dy = coil_xyz[1] + rule_pts[q, 1] - py
            dz = coil_xyz[2] + rule_pts[q, 2] - pz
            # point and current element in the mover frame: R^T d, R^T j
            ax[i] = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
            ay[i] = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
            az[i] = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
            j0 = rule_j[q, 0]
            j1 = rule_j[q, 1]
            j2 = rule_j[q, 2]
            jx[i] = R[0, 0] * j0 + R[1, 0] * j1 + R[2, 0] * j2
            jy[i] = R[0, 1] * j0 + R[1, 1] * j1 + R[2, 1] * j2
            jz[i] = R[0, 2] * j0 + R[1, 2] * j1 + R[2, 2] * j2
            bx[i] = 0.0
            by[i] = 0.0
            bz[i] = 0.0
        for m in range(n_mag):
            r = rot[m]
            for i in range(nb):
                ex = ax[i] - center[m, 0]
                ey = ay[i] - center[m, 1]
                ez = az[i] - center[m, 2]
                lx[i] = r[0, 0] * ex + r[1, 0] * ey + r[2, 0] * ez
                ly[i] = r[0, 1] * ex + r[1, 1] * ey + r[2, 1] * ez
                lz[i] = r[0, 2] * ex + r[1, 2] * ey + r[2, 2] * ez
            if kind[m] == KIND_DISC_EXACT:
                disc_field_block(lx, ly, lz, nb, dims[m, 0], dims[m, 1], remanence[m], mpole[m],
                                 gx, gy, gz, fwork, idx)
            elif kind[m] == KIND_DISC_TRANSVERSE:
                for i in range(nb):
                    gx[i], gy[i], gz[i] = disc_field_transverse(lx[i], ly[i], lz[i], dims[m, 0], dims[m, 1],
                                                                remanence[m])
            else:
                for i in range(nb):
                    gx[i], gy[i], gz[i] = prism_field_nodes(
                        lx[i], ly[i], lz[i], verts[m], signs[m], nvert[m], dims[m, 1], remanence[m])
            for i in range(nb):
                bx[i] += r[0, 0] * gx[i] + r[0, 1] * gy[i] + r[0, 2] * gz[i]
                by[i] += r[1, 0] * gx[i] + r[1, 1] * gy[i] + r[1, 2] * gz[i]
                bz[i] += r[2, 0] * gx[i] + r[2, 1] * gy[i] + r[2, 2] * gz[i]
        for i in range(nb):
            # c = j x B is the force on the coil element; the mover feels -c
            cx = jy[i] * bz[i] - jz[i] * by[i]
            cy = jz[i] * bx[i] - jx[i] * bz[i]
            cz = jx[i] * by[i] - jy[i] * bx[i]
            fx -= cx
            fy -= cy
            fz -= cz
            tx -= ay[i] * cz - az[i] * cy
            ty -= az[i] * cx - ax[i] * cz
            tz -= ax[i] * cy - ay[i] * cx
    out6[0] = R[0, 0] * fx + R[0, 1] * fy + R[0, 2] * fz
    out6[1] = R[1, 0] * fx + R[1, 1] * fy + R[1, 2] * fz
    out6[2] = R[2, 0] * fx + R[2, 1] * fy + R[2, 2] * fz
    out6[3] = R[0, 0] * tx + R[0, 1] * ty + R[0, 2] * tz
    out6[4] = R[1, 0] * tx + R[1, 1] * ty + R[1, 2] * tz
    out6[5] = R[2, 0] * tx + R[2, 1] * ty + R[2, 2] * tz


@kernel
def pose_wrench(p, poses, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                verts, signs, nvert, mpole, out):
    """``out[p]`` = K at ``poses[p]`` (see ``wrench_batch``); allocates its own scratch."""
    R = np.empty((3, 3))
    work = np.empty((SCRATCH_ROWS, BLOCK))
    idx = np.empty(BLOCK, dtype=np.int64)
    w = np.empty(6)
    i = np.int64(p)  # prange hands out unsigned indices
    rotation_xyz(poses[i, 3], poses[i, 4], poses[i, 5], R)
    cp = i * np.int64(coil_xyz.shape[0] != 1)
    for c in range(coil_xyz.shape[1]):
        coil_wrench(poses[i], coil_xyz[cp, c], rule_pts, rule_j, kind, center, rot, dims,
                    remanence, verts, signs, nvert, mpole, R, work, idx, w)
        for k in range(6):
            out[i, k, c] = w[k]


@parallel_kernel
def wrench_batch(poses, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                 verts, signs, nvert, mpole, out):
    """K for many poses: ``out[p, :, c]`` is coil ``c``'s wrench per ampere at ``poses[p]``.

    poses (P, 6) m/rad; coil_xyz (P, C, 3) or (1, C, 3) coil top-centre positions (m) per pose
    (a leading 1 broadcasts one coil set to every pose); out (P, 6, C). Parallel over poses;
    each pose's result depends only on that pose, never on how the batch was cut or run.
    """
    for p in prange(poses.shape[0]):
        pose_wrench(p, poses, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                    verts, signs, nvert, mpole, out)


@kernel
def wrench_batch_serial(poses, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                        verts, signs, nvert, mpole, out):
    """``wrench_batch`` on the calling thread only (for callers that are threads themselves)."""
    for p in range(poses.shape[0]):
        pose_wrench(p, poses, coil_xyz, rule_pts, rule_j, kind, center, rot, dims, remanence,
                    verts, signs, nvert, mpole, out)
