"""The field-map model reaches every physically possible pose of the thesis' operating range: a
pose is refused only when a magnet cuts a coil or a coil comes closer to the magnets than the maps
serve (0.45 mm, below the range), never because of how the maps are laid out."""
import math

import numpy as np
import pytest

import wrenchtab
from wrenchtab.physics.contact import coil_frame_nodes
from wrenchtab.tables.coil_frame import active_coils, coil_face_gaps

DEG = math.pi / 180


@pytest.fixture(scope="module")
def halbach():
    return wrenchtab.WrenchModel("halbach", "magfloor")


def thesis_range_poses(n, seed):
    """Random poses of tables/halbach.toml's range, physically possible: anywhere over the floor, any
    yaw, roll and pitch within +-1.5 deg, the mover's lowest magnet point 0.5 to 7.5 mm above the coils."""
    rng = np.random.default_rng(seed)
    st = wrenchtab.get_stator("magfloor")
    mover = wrenchtab.get_mover("halbach")
    x, y = st.column_x(), st.row_y()
    poses = np.column_stack([rng.uniform(x[0], x[-1], n), rng.uniform(y[-1], y[0], n), np.zeros(n),
                             rng.uniform(-1.5 * DEG, 1.5 * DEG, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    poses[:, 2] = rng.uniform(0.0005, 0.0075, n) - mover.lowest_points(poses)
    return poses


def test_every_possible_pose_of_the_range_is_answered(halbach):
    st = halbach.stator
    centers = st.coil_centers()
    answered = beside = coils_above = 0
    for pose in thesis_range_poses(1000, seed=2026):
        idx = active_coils(centers, 0.2032, 0, pose)[0]
        K = halbach.wrench_matrix(pose, idx)  # raises PoseError on a refusal
        assert K.shape == (6, len(idx)) and np.all(np.isfinite(K))
        answered += 1
        gaps = coil_face_gaps(halbach.mover, st.coil, coil_frame_nodes(pose[None], centers[idx][None])[0])
        above = int((gaps < 0).sum())  # coils whose top face rises above the magnets' bottom plane extended
        beside += above > 0
        coils_above += above
    assert answered == 1000
    # the poses the maps used to refuse are a good part of the sample
    assert beside >= 50 and coils_above >= 100, (beside, coils_above)  # measured: 85 poses, 120 coils


def test_refusals_name_contact_and_the_maps_smallest_distance(halbach):
    mover = halbach.mover
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    pose[2] = 0.0003 - mover.lowest_points(pose[None])[0]  # 0.3 mm above the coils: possible, below the range
    with pytest.raises(wrenchtab.PoseError, match=r"comes within 0\.45 mm of a magnet, closer than the field maps serve"):
        halbach.wrench_matrix(pose, [400])
    K = wrenchtab.WrenchModel("halbach", "magfloor", wrenchtab.FieldModel("exact", quadrature_order=(2, 2, 2)))
    assert np.all(np.isfinite(K.wrench_matrix(pose, [400])))  # the direct model serves it
    pose[2] -= 0.0005  # 0.2 mm into the coils
    with pytest.raises(wrenchtab.PoseError, match="below the coil top"):
        halbach.wrench_matrix(pose, [400])


def test_near_exact_serves_coils_closer_than_the_maps_with_the_exact_fields(halbach):
    """``compute(..., near_exact=True)`` (the calibration's model): the pairs of a pose and a coil
    closer to a magnet than the maps serve take the exact fields, the others stay the maps' own."""
    st = halbach.stator
    pose = np.array([0.01, -0.02, 0.0, 0.4 * DEG, -0.3 * DEG, 0.3])
    pose[2] = 0.0003 - halbach.mover.lowest_points(pose[None])[0]   # lowest magnet point 0.3 mm above z = 0
    centers = st.coil_centers()
    idx = active_coils(centers, 0.2032, 0, pose)[0]
    xyz = centers[idx][None]
    gaps = coil_face_gaps(halbach.mover, st.coil, coil_frame_nodes(pose[None], xyz)[0])
    K = halbach.compute(pose[None], xyz, near_exact=True)[0]
    exact = wrenchtab.WrenchModel("halbach", "magfloor", wrenchtab.FieldModel(
        "exact", quadrature_order=halbach.model.quadrature_order)).compute(pose[None], xyz)[0]
    maps = halbach.compute(pose[None], xyz, strict=False)[0]
    near = np.flatnonzero(np.any(np.abs(K - maps) > 0, axis=0))
    assert 1 <= len(near) < len(idx) // 2, (len(near), len(idx))
    assert np.all(gaps[near] < 0.00045)               # only coils the maps do not serve changed
    np.testing.assert_allclose(K[:, near], exact[:, near], rtol=0, atol=1e-12 * np.abs(exact).max())
    far = np.setdiff1d(np.arange(len(idx)), near)
    # the maps elsewhere, which agree with the exact fields to their accuracy
    assert np.linalg.norm(K[:, far] - exact[:, far]) < 2e-3 * np.linalg.norm(exact[:, far])
    with pytest.raises(wrenchtab.PoseError, match="comes within 0.45 mm of a magnet"):
        halbach.compute(pose[None], xyz)               # the default still refuses
    # a fit's trial step into contact: the cutting coils' exact columns, the default refuses
    pose[2] -= 0.0006
    with pytest.raises(wrenchtab.PoseError, match="reaches into a magnet"):
        halbach.compute(pose[None], xyz)
    K = halbach.compute(pose[None], xyz, near_exact=True)[0]
    exact = wrenchtab.WrenchModel("halbach", "magfloor", wrenchtab.FieldModel(
        "exact", quadrature_order=halbach.model.quadrature_order)).compute(pose[None], xyz)[0]
    cut = np.any(np.abs(K - halbach.compute(pose[None], xyz, strict=False)[0]) > 0, axis=0)
    assert cut.any() and np.all(np.isfinite(K))
    np.testing.assert_allclose(K[:, cut], exact[:, cut], rtol=0, atol=1e-12 * np.abs(exact).max())
