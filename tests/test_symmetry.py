"""The exact grid symmetries a build uses to copy poses instead of computing them."""
from dataclasses import replace

import numpy as np
import pytest

import wrenchtab
from wrenchtab.physics.presets import get_mover
from wrenchtab.physics.symmetry import mover_is_mirror_symmetric
from wrenchtab.physics.wrench_model import FieldModel
from wrenchtab.tables.grid_symmetry import GridSources, coil_mirror, mirror_K
from wrenchtab.tables.spec import spec_from_dict


NODES = FieldModel(field="nodes", nodes_per_face=64)


def test_which_movers_are_mirror_symmetric():
    for name in ("single_disc", "four_disc", "halbach"):
        assert mover_is_mirror_symmetric(get_mover(name), FieldModel())
    # the paper's staircase discs are not symmetric about the diagonal; cuboid nodes are exact
    assert not mover_is_mirror_symmetric(get_mover("four_disc"), NODES)
    assert mover_is_mirror_symmetric(get_mover("halbach"), NODES)
    fd = get_mover("four_disc")
    moved = replace(fd.magnets[0], center=fd.magnets[0].center + [1e-3, 0.0, 0.0])
    assert not mover_is_mirror_symmetric(replace(fd, magnets=(moved,) + fd.magnets[1:]), FieldModel())
    # reversing the disc at 135 deg breaks it (its image at 315 deg is not reversed); reversing
    # the one at 45 deg, on the mirror plane, does not
    flip = lambda m: replace(m, magnetization_axis=[0.0, 0.0, -1.0])
    m = fd.magnets
    assert not mover_is_mirror_symmetric(replace(fd, magnets=(m[0], flip(m[1])) + m[2:]), FieldModel())
    assert mover_is_mirror_symmetric(replace(fd, magnets=(flip(m[0]),) + m[1:]), FieldModel())
    # a magnetisation tilted off the axis breaks both symmetries; the same tilt on every disc,
    # turned with it, keeps the quarter turn
    from wrenchtab.physics.symmetry import quarter_turn_sign
    e = np.array([0.02, 0.0, 1.0]) / np.linalg.norm([0.02, 0.0, 1.0])
    one = replace(fd, magnets=(replace(m[0], magnetization_axis=e),) + m[1:])
    assert not mover_is_mirror_symmetric(one, FieldModel()) and quarter_turn_sign(one) == 0
    turned = []
    for k, mg in enumerate(m):                    # disc k sits at 45 + 90 k deg
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        turned.append(replace(mg, magnetization_axis=[c * e[0], s * e[0], e[2]]))
    assert quarter_turn_sign(replace(fd, magnets=tuple(turned))) == 1
    assert not mover_is_mirror_symmetric(replace(fd, magnets=tuple(turned)), FieldModel())


@pytest.mark.parametrize("mover", ["four_disc", "single_disc", "halbach"])
def test_mirrored_wrench_equals_the_direct_one(mover):
    """Independent of the grid: at random poses with roll or pitch zero, K at the mirror image
    computed directly equals the mirrored K (the physics the build relies on), and a pose with
    both angles non-zero is not mirrored onto its naive image (the reason such nodes are computed)."""
    wm = wrenchtab.WrenchModel(mover, "proto64", FieldModel("exact"))  # the physics, not a field map's cover
    coils = wm.stator.active_coils(0.0, 0.0)
    sigma = coil_mirror(wm.stator.coil_centers()[coils] - wm.stator.coil_centers()[coils].mean(0))
    rng = np.random.default_rng(3)
    z = {"four_disc": 0.02, "single_disc": 0.03, "halbach": 0.06}[mover]
    amp = 0.05 if mover == "halbach" else 0.17  # rad (the 337 mm halbach mover must clear the coils)
    yaw_on = get_mover(mover).yaw_period is not None
    for k in range(4 if mover != "halbach" else 2):
        x, y = rng.uniform(-0.03, 0.03, 2)
        a = rng.uniform(-amp, amp)
        yaw = rng.uniform(-np.pi, np.pi) if yaw_on else 0.0
        roll, pitch = (a, 0.0) if k % 2 else (0.0, a)
        K = wm.wrench_matrix(np.array([x, y, z, roll, pitch, yaw]), coils)
        K_img = wm.wrench_matrix(np.array([y, x, z, -pitch, -roll, -yaw]), coils)
        np.testing.assert_allclose(mirror_K(K, sigma), K_img, rtol=0, atol=1e-13 * np.abs(K).max())
    b = 0.9 * amp
    K = wm.wrench_matrix(np.array([0.01, 0.02, z, b, b, 0.3]), coils)
    K_img = wm.wrench_matrix(np.array([0.02, 0.01, z, -b, -b, -0.3]), coils)
    assert np.abs(mirror_K(K, sigma) - K_img).max() > 1e-6 * np.abs(K).max()


def _spec(mover="four_disc", pitch=(-10.0, 10.0, 10.0), field="exact"):
    ax = lambda a, b, s, u: {"start": a, "stop": b, "step": s, "units": u}
    d = {"name": "t", "mover": mover, "stator": "proto64",
         "model": {"field": field, **({"nodes_per_face": 16} if field == "nodes" else {})},
         "axes": {"x": ax(0.0, 40.0, 10.0, "mm"), "y": ax(0.0, 40.0, 10.0, "mm"),
                  "z": ax(16.0, 20.0, 4.0, "mm") if mover == "four_disc" else ax(26.35, 30.35, 4.0, "mm"),
                  "roll": ax(-10.0, 10.0, 10.0, "deg"), "pitch": ax(*pitch, "deg")}}
    if mover == "four_disc":
        d["axes"]["yaw"] = ax(0.0, 90.0, 15.0, "deg")
    return spec_from_dict(d)


def test_grid_sources_pair_every_copied_node_with_a_computed_one():
    spec = _spec()
    src = GridSources(spec)
    assert src.mirror
    n = spec.n_poses
    rank, mirrored = src.sources(0, n)
    computed = np.flatnonzero(src.computed)
    assert src.n_computed + src.n_mirrored + src.n_yaw_copies == n
    assert mirrored.sum() == src.n_mirrored and len(computed) == src.n_computed
    assert np.array_equal(rank[computed], np.arange(src.n_computed))  # computed nodes: themselves
    poses = spec.poses(0, n)
    deg = np.degrees(poses[:, 3:])
    # a mirrored node's source is its image: (x, y) swapped, (roll, pitch) -> (-pitch, -roll), -yaw
    s = spec.poses(0, n)[computed[rank[mirrored]]]
    m = poses[mirrored]
    np.testing.assert_array_equal(s[:, [1, 0, 2]], m[:, :3])
    np.testing.assert_allclose(s[:, 3:5], -m[:, [4, 3]], atol=1e-15)
    np.testing.assert_allclose((-s[:, 5] - m[:, 5] + 4 * np.pi) % (np.pi / 2), 0.0, atol=1e-12)
    # only nodes with roll or pitch zero are mirrored; both non-zero are all computed
    assert np.all((np.abs(deg[mirrored, 0]) < 1e-9) | (np.abs(deg[mirrored, 1]) < 1e-9))
    both = (np.abs(deg[:, 0]) > 1 ) & (np.abs(deg[:, 1]) > 1) & (deg[:, 2] < 89)
    assert np.all(src.computed[both])
    # yaw copies come from yaw = 0
    assert np.all(np.abs(poses[computed[rank[~src.computed & ~mirrored]], 5]) < 1e-12)
    assert 0.25 < src.n_mirrored / n < 0.3


def test_no_mirror_when_the_grid_or_the_field_is_not_symmetric():
    assert not GridSources(_spec(pitch=(-10.0, 0.0, 10.0))).mirror   # pitch axis != roll axis
    assert not GridSources(_spec(field="nodes")).mirror              # staircase discs
    assert GridSources(_spec(mover="single_disc")).mirror
    s = _spec(pitch=(-10.0, 0.0, 10.0))
    assert s.n_computed == s.n_poses * 6 // 7                       # the yaw period only
