"""The coil quadrature rule integrates what has a closed form."""
import math

import numpy as np
import pytest

from wrenchtab.physics.coil import CoilGeometry, coil_quadrature_rule
from wrenchtab.physics.presets import COIL


def _closed_forms(c):
    """Volume, ampere-turn length (sum |J| dV per A) and moment (A m^2 per A) of the winding."""
    a = c.straight_half_length

    def area(rho):  # area enclosed by the rounded square through radius rho
        return (2 * a + 2 * rho) ** 2 - (4 - math.pi) * rho ** 2

    def perim(rho):
        return 8 * a + 2 * math.pi * rho

    r0, r1 = c.inner_corner_radius, c.outer_corner_radius
    # integrals over rho in [r0, r1] of polynomials of degree 2 and 1 (exact by Simpson)
    simpson = lambda f: (r1 - r0) / 6 * (f(r0) + 4 * f(0.5 * (r0 + r1)) + f(r1))
    volume = c.height * (area(r1) - area(r0))
    length = c.turns * simpson(perim) / c.winding_thickness
    moment = c.turns * simpson(area) / c.winding_thickness
    return volume, length, moment


COILS = [COIL, CoilGeometry(0.06, 0.02, 0.0, 0.03, 100), CoilGeometry(0.07, 0.04, 0.02, 0.05, 500)]


@pytest.mark.parametrize("coil", COILS)
@pytest.mark.parametrize("order", [(1, 1, 1), (2, 3, 1), (4, 4, 4), (6, 4, 6)])
def test_rule_integrates_volume_turns_and_moment(coil, order):
    pts, cur = coil_quadrature_rule(coil, order)
    volume, length, moment = _closed_forms(coil)
    jmag = coil.current_density_per_ampere
    weights = np.linalg.norm(cur, axis=1) / jmag
    assert math.isclose(weights.sum(), volume, rel_tol=1e-12)
    assert math.isclose(np.linalg.norm(cur, axis=1).sum(), length, rel_tol=1e-12)
    m = 0.5 * np.cross(pts, cur).sum(axis=0)
    # the moment integrand is quadratic in rho but has cos/sin along the corner arcs, so it
    # converges (fast) with the along order rather than being exact
    tol = {1: 0.2, 2: 1e-3, 4: 1e-7, 6: 1e-11}[order[0]]
    assert math.isclose(m[2], moment, rel_tol=tol)
    assert abs(m[0]) < 1e-12 * moment and abs(m[1]) < 1e-12 * moment
    assert np.all(pts[:, 2] < 0) and np.all(pts[:, 2] > -coil.height)


@pytest.mark.parametrize("coil", COILS)
def test_uniform_field_zero_force_and_torque_m_cross_b(coil, rng):
    pts, cur = coil_quadrature_rule(coil, (6, 4, 6))
    m = 0.5 * np.cross(pts, cur).sum(axis=0)
    for b in rng.normal(size=(5, 3)):
        force = np.cross(cur, b).sum(axis=0)  # force on the coil per ampere
        torque = np.cross(pts, np.cross(cur, b)).sum(axis=0)
        scale = np.linalg.norm(m) * np.linalg.norm(b)
        assert np.linalg.norm(force) < 1e-12 * scale / coil.outer_width
        np.testing.assert_allclose(torque, np.cross(m, b), atol=1e-12 * scale)


def test_rule_is_cached_and_read_only():
    a = coil_quadrature_rule(COIL, (4, 4, 4))
    assert coil_quadrature_rule(COIL, (4, 4, 4)) is a
    with pytest.raises(ValueError):
        a[0][0, 0] = 1.0
    assert a[0].shape == (8 * 64, 3)


@pytest.mark.parametrize("kw, match", [
    (dict(outer_width=0.02), "outer_width"),
    (dict(inner_corner_radius=0.02), "inner_corner_radius"),
    (dict(height=-1.0), "height"),
    (dict(turns=0), "turns"),
    (dict(outer_width=float("nan")), "outer_width"),
])
def test_bad_coil_dimensions_are_refused(kw, match):
    args = dict(outer_width=0.075, inner_width=0.025, inner_corner_radius=0.005, height=0.0865, turns=960)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        CoilGeometry(**args)
