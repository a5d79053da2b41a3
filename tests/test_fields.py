"""Magnet fields against magpylib's analytic fields (an independent, well-kept library)."""
import math

import magpylib as magpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wrenchtab.physics.kernels import magnet_fields as F
from wrenchtab.physics.mover import Magnet, Mover, disc_staircase, pack_mover


R_DISC, H_DISC, BR = 0.0254, 0.0127, 1.48


def _shell_points(rng, half_extent, n=3000):
    """Points all around a magnet: near its surface and edges, on its axis, and far away."""
    pts = [rng.uniform(-4, 4, (n, 3)) * half_extent]
    pts.append(np.column_stack([np.zeros(20), np.zeros(20), np.linspace(1.02, 20, 20) * half_extent[2]]))
    pts.append(np.column_stack([np.zeros(20), np.zeros(20), -np.linspace(1.02, 20, 20) * half_extent[2]]))
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    pts.append(d * 50 * np.max(half_extent))
    return np.concatenate(pts)


def _outside_disc(pts, r, h, margin=1e-4):
    rho = np.hypot(pts[:, 0], pts[:, 1])
    return (rho > r + margin) | (np.abs(pts[:, 2]) > h / 2 + margin)


def _rel(b, ref):
    return np.linalg.norm(b - ref, axis=1) / np.linalg.norm(ref, axis=1)


def _disc_mover(**kw):
    return Mover("t", [Magnet("disc", [0, 0, 0], BR, diameter=2 * R_DISC, height=H_DISC, **kw)], 1.0, [1, 1, 1])


def _field(mover, pts, field="exact", m=None):
    out = np.empty_like(pts)
    F.mover_field(np.ascontiguousarray(pts), *pack_mover(mover, field, m), out)
    return out


def test_exact_disc_matches_magpylib(rng):
    pts = _shell_points(rng, np.array([R_DISC, R_DISC, H_DISC / 2]))
    pts = pts[_outside_disc(pts, R_DISC, H_DISC)]
    ref = magpy.magnet.Cylinder(polarization=(0, 0, BR), dimension=(2 * R_DISC, H_DISC)).getB(pts)
    assert _rel(_field(_disc_mover(), pts), ref).max() < 1e-9


def test_exact_disc_block_path_matches_magpylib(rng):
    """The SIMD block path (closed form near, multipole series far) used by the wrench kernel."""
    pts = _shell_points(rng, np.array([R_DISC, R_DISC, H_DISC / 2]), n=6000)
    pts = pts[_outside_disc(pts, R_DISC, H_DISC)]
    ref = magpy.magnet.Cylinder(polarization=(0, 0, BR), dimension=(2 * R_DISC, H_DISC)).getB(pts)
    coeffs = np.empty(F.MULTIPOLE_TERMS)
    F.disc_multipole_coefficients(R_DISC, H_DISC / 2, BR, coeffs)
    n = 128
    work = np.empty((F.DISC_SCRATCH_ROWS, n))
    idx = np.empty(n, dtype=np.int64)
    out = np.empty_like(pts)
    far = 0
    for s in range(0, len(pts), n):
        blk = np.ascontiguousarray(pts[s:s + n].T)
        k = blk.shape[1]
        x = np.zeros(n), np.zeros(n), np.zeros(n)
        for j in range(3):
            x[j][:k] = blk[j]
        b = np.zeros(n), np.zeros(n), np.zeros(n)
        F.disc_field_block(*x, k, R_DISC, H_DISC / 2, BR, coeffs, *b, work, idx)
        out[s:s + k] = np.column_stack(b)[:k]
    far = np.linalg.norm(pts, axis=1) > F.MULTIPOLE_RADIUS * math.hypot(R_DISC, H_DISC / 2)
    assert far.sum() > 1000 and (~far).sum() > 1000  # both branches exercised
    assert _rel(out, ref).max() < 1e-9


def test_disc_magnetised_down_flips_field(rng):
    pts = rng.uniform(0.05, 0.1, (50, 3))
    up = _field(_disc_mover(), pts)
    down = _field(_disc_mover(magnetization_axis=[0, 0, -1]), pts)
    np.testing.assert_allclose(down, -up, rtol=1e-13, atol=0)


@pytest.mark.parametrize("axis", [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
def test_cuboid_nodes_match_magpylib(rng, axis):
    size = np.array([0.02, 0.03, 0.025])
    center = np.array([0.01, -0.02, 0.005])
    rot = Rotation.from_euler("xyz", [0.3, -0.2, 0.7])
    mover = Mover("t", [Magnet("cuboid", center, 1.3, size=size, rotation=rot.as_matrix(),
                               magnetization_axis=axis)], 1.0, [1, 1, 1])
    local = _shell_points(rng, size / 2)
    inside = np.all(np.abs(local) < size / 2 + 1e-4, axis=1)
    local = local[~inside]
    pts = rot.apply(local) + center
    ref = magpy.magnet.Cuboid(polarization=1.3 * np.array(axis, float), dimension=size,
                              position=center, orientation=rot).getB(pts)
    assert _rel(_field(mover, pts), ref).max() < 1e-9


def test_node_disc_converges_as_inverse_square(rng):
    """Staircase faces that keep the disc's area: error ~ 1/M^2 (points 15-100 mm from the rim)."""
    pts = rng.uniform(-0.12, 0.12, (4000, 3))
    rim = np.hypot(np.hypot(pts[:, 0], pts[:, 1]) - R_DISC, np.maximum(np.abs(pts[:, 2]) - H_DISC / 2, 0))
    pts = pts[(rim > 0.015) & (rim < 0.1) & _outside_disc(pts, R_DISC, H_DISC)]
    exact = _field(_disc_mover(), pts)
    errs = {m: np.median(_rel(_field(_disc_mover(), pts, "nodes", m), exact)) for m in (20, 60, 124)}
    # (60/20)^2 = 9 and (124/60)^2 = 4.3: allow 30 % slack on each ratio
    assert errs[20] / errs[60] > 0.7 * 9
    assert errs[60] / errs[124] > 0.7 * (124 / 60) ** 2
    assert errs[60] < 5e-4


def test_staircase_keeps_area_and_symmetry():
    v, s = disc_staircase(0.03, 28)
    x, y = v.T
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert math.isclose(area, math.pi * 0.03 ** 2, rel_tol=1e-13)
    assert len(v) == 28 and set(s) == {-1.0, 1.0}
    rot = v @ np.array([[0, 1], [-1, 0]])  # rotate by 90 degrees: same vertex set
    assert np.allclose(np.sort(rot, axis=0), np.sort(v, axis=0), atol=1e-15)
    # every edge is axis-aligned
    d = np.roll(v, -1, axis=0) - v
    assert np.all(np.isclose(d[:, 0], 0, atol=1e-15) ^ np.isclose(d[:, 1], 0, atol=1e-15))


@pytest.mark.parametrize("m", [8, 16, 10, 64, 4])
def test_staircase_rejects_bad_node_count(m):
    with pytest.raises(ValueError, match="nodes_per_face"):
        disc_staircase(0.03, m)


def test_far_field_is_a_dipole(rng):
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    r = 5.0  # m: 200 disc radii away
    pts = d * r
    b = _field(_disc_mover(), pts)
    m = BR * math.pi * R_DISC ** 2 * H_DISC * np.array([0, 0, 1.0])  # mu0 * moment (T m^3)
    dip = (3 * d * (d @ m)[:, None] - m) / (4 * math.pi * r ** 3)
    assert _rel(b, dip).max() < 1e-4


def test_field_scales_with_size(rng):
    """B(Br, d, x) = B(Br, a d, a x): the field depends only on shape, not size."""
    pts = rng.uniform(0.04, 0.1, (100, 3))
    a = 3.7
    big = Mover("t", [Magnet("disc", [0, 0, 0], BR, diameter=2 * R_DISC * a, height=H_DISC * a)], 1.0, [1, 1, 1])
    np.testing.assert_allclose(_field(big, pts * a), _field(_disc_mover(), pts), rtol=1e-12)


def test_disc_magnetised_across_its_axis_matches_magpylib(rng):
    """The side-charge kernel (trapezoid in angle, as many angles as the distance to the rim asks):
    near the surface, near the rim, on the axis and far away."""
    pts = _shell_points(rng, np.array([R_DISC, R_DISC, H_DISC / 2]))
    pts = pts[_outside_disc(pts, R_DISC, H_DISC, margin=3e-4)]
    ref = magpy.magnet.Cylinder(polarization=(BR, 0, 0), dimension=(2 * R_DISC, H_DISC)).getB(pts)
    ours = np.array([F.disc_field_transverse(*p, R_DISC, H_DISC / 2, BR) for p in pts])
    assert len(pts) > 2000
    assert _rel(ours, ref).max() < 1e-6 and np.median(_rel(ours, ref)) < 1e-8


@pytest.mark.parametrize("shape", ["disc", "cuboid"])
def test_a_tilted_magnetisation_is_the_field_of_its_direction(rng, shape):
    """Any magnetisation direction (a disc's tilted off its axis, a cuboid's off its box axes), as
    the sum of its parts, against magpylib's magnet of that polarisation vector."""
    rot = Rotation.from_euler("xyz", [0.2, -0.4, 1.1])
    center = np.array([0.004, -0.01, 0.002])
    for _ in range(3):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if shape == "disc":
            m = Magnet("disc", center, BR, diameter=2 * R_DISC, height=H_DISC, rotation=rot.as_matrix(),
                       magnetization_axis=axis)
            src = magpy.magnet.Cylinder(polarization=BR * axis, dimension=(2 * R_DISC, H_DISC), position=center,
                                        orientation=rot)
            half = np.array([R_DISC, R_DISC, H_DISC / 2])
        else:
            size = np.array([0.02, 0.03, 0.025])
            m = Magnet("cuboid", center, BR, size=size, rotation=rot.as_matrix(), magnetization_axis=axis)
            src = magpy.magnet.Cuboid(polarization=BR * axis, dimension=size, position=center, orientation=rot)
            half = size / 2
        local = _shell_points(rng, half, n=1000)
        if shape == "disc":
            local = local[_outside_disc(local, R_DISC, H_DISC, margin=3e-4)]
        else:
            local = local[~np.all(np.abs(local) < half + 3e-4, axis=1)]
        pts = rot.apply(local) + center
        mover = Mover("t", [m], 1.0, [1, 1, 1])
        assert len(m.magnetization_parts()) == (2 if shape == "disc" else 3)
        assert _rel(_field(mover, pts), src.getB(pts)).max() < 1e-6
