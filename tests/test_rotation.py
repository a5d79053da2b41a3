"""The one rotation convention and the one Euler extraction, against scipy's Rotation (an
independent implementation): R = Rx(roll) Ry(pitch) Rz(yaw) is scipy's intrinsic "XYZ"."""
import math

import numpy as np
from scipy.spatial.transform import Rotation

from wrenchtab.physics.kernels.rotation import back_rotation, quadrant, rotate_xy
from wrenchtab.physics.rotation import euler_angles, euler_xyz, rotation_matrices, rotation_matrix


def test_rotation_matrices_are_scipys_intrinsic_xyz(rng):
    ang = np.column_stack([rng.uniform(-math.pi, math.pi, 500), rng.uniform(-1.5, 1.5, 500),
                           rng.uniform(-math.pi, math.pi, 500)])
    ref = Rotation.from_euler("XYZ", ang).as_matrix()
    np.testing.assert_allclose(rotation_matrices(ang), ref, rtol=0, atol=2e-15)
    np.testing.assert_allclose(rotation_matrix(*ang[7]), ref[7], rtol=0, atol=2e-15)


def test_euler_extraction_inverts_the_convention_off_its_easy_points(rng):
    ang = np.column_stack([rng.uniform(-math.pi, math.pi, 500), rng.uniform(-1.5, 1.5, 500),
                           rng.uniform(-math.pi, math.pi, 500)])
    R = Rotation.from_euler("XYZ", ang).as_matrix()
    got = euler_angles(R)
    np.testing.assert_allclose(got, ang, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got, Rotation.from_matrix(R).as_euler("XYZ"), rtol=0, atol=1e-12)
    assert np.array_equal(np.array(euler_xyz(R[3])), got[3])  # the scalar and the batched face are one kernel


def test_quarter_turns_map_into_the_first_quadrant_and_back(rng):
    n = 0
    for dx, dy in rng.uniform(-1, 1, (200, 2)):
        k = quadrant(dx, dy)
        x, y = rotate_xy(dx, dy, k)
        S = Rotation.from_euler("z", -k * math.pi / 2).as_matrix()[:2, :2]
        np.testing.assert_allclose([x, y], S @ [dx, dy], atol=1e-15)
        assert x >= 0 and y >= 0
        c, s = back_rotation(k)
        np.testing.assert_allclose(np.array([[c, s], [-s, c]]), S.T, atol=1e-15)
        n += 1
    assert n == 200
