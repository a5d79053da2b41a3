"""Mover-mover wrench (``wrenchtab.physics.interaction``) against magpylib's force and torque
(a different method: the target cut into dipole cells in the finite-differenced field) and against
physical laws (Newton's third law, convergence of the face rule)."""
import math

import numpy as np
import pytest

from wrenchtab.physics.interaction import interaction_wrench
from wrenchtab.physics.mover import Magnet, Mover
from wrenchtab.physics.rotation import rotation_matrix

magpylib = pytest.importorskip("magpylib")
from scipy.spatial.transform import Rotation  # noqa: E402


def _mover(rng, n=4):
    axes = ([0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [0, 1, 0], [-1, 0, 0])
    mags = []
    for k in range(n):
        size = rng.uniform(0.008, 0.02, 3)
        c = [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.004, 0.004)]
        rot = Rotation.from_euler("z", rng.uniform(0, 2 * math.pi)).as_matrix()
        mags.append(Magnet("cuboid", c, rng.uniform(1.1, 1.45), size=size, rotation=rot,
                           magnetization_axis=axes[k % len(axes)]))
    return Mover("m", tuple(mags), 0.5, (1e-4, 1e-4, 1e-4))


def _magpy(mover, pose):
    R = rotation_matrix(*pose[3:6])
    parts = []
    for m in mover.magnets:
        rot, half = m.kernel_frame()
        parts.append(magpylib.magnet.Cuboid(dimension=2 * half, polarization=(0, 0, m.remanence),
                                            position=R @ m.center + pose[:3],
                                            orientation=Rotation.from_matrix(R @ rot)))
    return magpylib.Collection(*parts)


def test_force_and_torque_match_magpylib(rng):
    cases = 0
    for _ in range(3):
        a, b = _mover(rng), _mover(rng)
        pa = np.array([0.0, 0.0, 0.0, 0.02, -0.01, 0.3])
        pb = np.array([0.11 + rng.uniform(0, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01),
                       0.0, 0.03, rng.uniform(0, 2 * math.pi)])
        ours = interaction_wrench(a, pa, b, pb, order=8)
        F, T = magpylib.getFT(_magpy(a, pa), _magpy(b, pb), pivot=pb[:3], meshing=4000)
        ref = np.concatenate([F, T])
        # magpylib's dipole cells converge to ours (1e-4, 5e-6, 3e-7 of the force at 500, 4000, 20000
        # cells per target; 2e-4, 5e-5, 4e-6 of the torque): 2e-4 leaves room for its cell error
        np.testing.assert_allclose(ours[:3], ref[:3], atol=2e-4 * np.abs(ref[:3]).max())
        np.testing.assert_allclose(ours[3:], ref[3:], atol=2e-4 * np.abs(ref[3:]).max())
        cases += 1
    assert cases == 3


def test_newtons_third_law_and_face_rule_convergence(rng):
    a, b = _mover(rng), _mover(rng)
    pa = np.array([0.01, -0.02, 0.0, 0.0, 0.0, 0.4])
    pb = np.array([0.13, 0.01, 0.005, 0.01, 0.0, -0.2])
    wab = interaction_wrench(a, pa, b, pb, order=10)
    wba = interaction_wrench(b, pb, a, pa, order=10)
    np.testing.assert_allclose(wab[:3], -wba[:3], atol=1e-6 * np.abs(wab[:3]).max())
    # torques about the two origins: T_ab + T_ba + (o_b - o_a) x F_ab = 0
    np.testing.assert_allclose(wab[3:] + wba[3:] + np.cross(pb[:3] - pa[:3], wab[:3]), 0.0,
                               atol=1e-6 * np.abs(wab[3:]).max())
    w6 = interaction_wrench(a, pa, b, pb, order=6)
    assert np.abs(w6 - wab).max() <= 1e-5 * np.abs(wab).max()


def test_tilted_magnetisations_match_magpylib():
    """Magnets magnetised off their axes (a disc across its axis in part, cuboids off their box
    axes): the side charges of the transverse disc part and every cuboid part against magpylib."""
    from dataclasses import replace
    rng = np.random.default_rng(11)

    def tilt(m):
        e = m.magnetization_axis + rng.normal(0, 0.3, 3)
        return replace(m, magnetization_axis=e / np.linalg.norm(e))
    a = _mover(rng, 3)
    a = replace(a, magnets=tuple(tilt(m) for m in a.magnets))
    e = np.array([0.5, 0.2, 0.84])
    disc = Magnet("disc", [0.0, 0.0, 0.0], 1.3, diameter=0.03, height=0.01, magnetization_axis=e / np.linalg.norm(e))
    b = Mover("d", (disc,), 0.2, (1e-5, 1e-5, 1e-5))
    pa = np.array([0.0, 0.0, 0.0, 0.02, -0.01, 0.3])
    pb = np.array([0.07, 0.01, 0.004, 0.1, 0.05, 0.4])

    def coll(mover, pose):
        R = rotation_matrix(*pose[3:6])
        parts = []
        for m in mover.magnets:
            orient = Rotation.from_matrix(R @ m.rotation)
            pol = m.remanence * m.magnetization_axis
            pos = R @ m.center + pose[:3]
            if m.shape == "disc":
                parts.append(magpylib.magnet.Cylinder(dimension=(m.diameter, m.height), polarization=pol,
                                                      position=pos, orientation=orient))
            else:
                parts.append(magpylib.magnet.Cuboid(dimension=m.size, polarization=pol, position=pos,
                                                    orientation=orient))
        return magpylib.Collection(*parts)
    for src, ps, tgt, pt in ((a, pa, b, pb), (b, pb, a, pa)):
        ours = interaction_wrench(src, ps, tgt, pt, order=8)
        F, T = magpylib.getFT(coll(src, ps), coll(tgt, pt), pivot=pt[:3], meshing=4000)
        np.testing.assert_allclose(ours[:3], F, atol=1e-3 * np.abs(F).max())
        np.testing.assert_allclose(ours[3:], T, atol=1e-3 * np.abs(T).max())
