"""Thin-sheet eddy damping (``wrenchtab.sim.eddy``) against the closed form of a dipole."""
import math

import numpy as np
import pytest

from wrenchtab.physics.mover import Magnet, Mover
from wrenchtab.sim.eddy import cover_sheet_damping, thin_sheet_damping
from wrenchtab.sim.experiments import MAGFLOOR_SHEET, PROTO64_SHEET, THESIS_DAMPING, sheet_damping_of

MU0 = 4e-7 * math.pi


def _cube(offset=(0.0, 0.0), a=0.004, br=1.2):
    mag = Magnet("cuboid", [offset[0], offset[1], 0.0], br, size=[a, a, a])
    return Mover("cube", (mag,), 0.01, (1e-6, 1e-6, 1e-6)), br * a ** 3 / MU0


def test_dipole_over_a_thin_sheet_has_the_closed_form_damping():
    """c_x = c_y = 3 mu0^2 m^2 sigma d / (128 pi h^4), c_z = 2 c_x; a dipole at radius r0 from the
    yaw axis gives c_yaw = c_y r0^2 (the sheet sees a translation at r0 * yaw rate)."""
    h, sd = 0.03, 4.5e4            # 30 mm above the sheet (7.5 cube sides: a dipole to ~1e-3); S
    mover, m = _cube()
    d = thin_sheet_damping(mover, [0, 0, h, 0, 0, 0], 0.0, sd, n=128, span=0.6)
    cx = 3 * MU0 ** 2 * m ** 2 * sd / (128 * math.pi * h ** 4)
    assert d[0] == pytest.approx(cx, rel=5e-3) and d[1] == pytest.approx(cx, rel=5e-3)
    assert d[2] == pytest.approx(2 * cx, rel=5e-3)
    assert d[5] == pytest.approx(0.0, abs=1e-6 * cx * h * h)        # an axial dipole spinning on its axis
    r0 = 0.05
    off, _ = _cube((r0, 0.0))
    d = thin_sheet_damping(off, [0, 0, h, 0, 0, 0], 0.0, sd, n=128, span=0.6)
    assert d[5] == pytest.approx(cx * r0 ** 2, rel=1e-2)
    # scaling: the sum is linear in the conductance, and halving the grid step changes nothing
    d2 = thin_sheet_damping(off, [0, 0, h, 0, 0, 0], 0.0, 2 * sd, n=256, span=0.6)
    np.testing.assert_allclose(d2, 2 * d, rtol=2e-3, atol=1e-9 * cx)


def test_cover_sheet_damping_scales_to_the_tangential_coefficient_and_is_translation_invariant():
    mover, _ = _cube()
    a = cover_sheet_damping(mover, [0, 0, 0.02, 0, 0, 0], 0.0, 70.0, n=64, span=0.3)
    b = cover_sheet_damping(mover, [0.013, -0.04, 0.02, 0, 0, 0], 0.0, 70.0, n=64, span=0.3)
    assert 0.5 * (a[0] + a[1]) == pytest.approx(70.0)
    assert a[2] == pytest.approx(140.0, rel=1e-3)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_thesis_damping_has_z_twice_x_and_the_rotations_from_the_sheet_model():
    c = np.asarray(THESIS_DAMPING)
    assert c[0] == c[1] and c[2] == pytest.approx(c[0] + c[1], rel=1e-2)
    assert 0.5 < c[3] < 2.0 and 0.5 < c[5] < 2.0          # N m s/rad: x's 70 N s/m times ~(0.13 m)^2


@pytest.mark.slow
@pytest.mark.parametrize("sheet", [MAGFLOOR_SHEET, PROTO64_SHEET], ids=["magfloor", "proto64"])
def test_written_down_damping_is_what_the_sheet_model_gives(sheet):
    np.testing.assert_allclose(sheet_damping_of(sheet, n=256), sheet.damping, rtol=2e-3)
