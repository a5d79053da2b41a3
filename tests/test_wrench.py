"""The direct wrench matrix: against an independent magpylib reference, invariants, errors."""
import json
import math

import numpy as np
import pytest
from reference import reference_wrench

import wrenchtab
from wrenchtab import FieldModel, WrenchModel
from wrenchtab.physics.rotation import euler_xyz, rotation_matrix


DEG = math.pi / 180
# poses inside each table's z range, roll/pitch up to 10 degrees, arbitrary yaw, all valid
POSES = {
    "single_disc": [[0.0, 0.0, 0.02635, 0, 0, 0], [0.031, -0.012, 0.03635, 10 * DEG, -10 * DEG, 2.1],
                    [-0.02, 0.035, 0.030, -7 * DEG, 4 * DEG, -0.4]],
    "four_disc": [[0.0, 0.0, 0.016, 0, 0, 0], [0.012, -0.02, 0.020, 5.7 * DEG, -6.9 * DEG, 0.7],
                  [0.038, 0.03, 0.030, -10 * DEG, 10 * DEG, -2.5]],
}


def _column_errors(K, ref):
    ef = np.linalg.norm(K[:3] - ref[:3], axis=0) / np.linalg.norm(ref[:3], axis=0)
    et = np.linalg.norm(K[3:] - ref[3:], axis=0) / np.linalg.norm(ref[3:], axis=0)
    return ef.max(), et.max()


@pytest.fixture(scope="module")
def references():
    out = {}
    for mover, poses in POSES.items():
        desc = wrenchtab.describe(mover, "proto64")
        st = wrenchtab.get_stator("proto64")
        out[mover] = [(p, st.active_coils(p[0], p[1]), reference_wrench(desc, p, st.active_coils(p[0], p[1])))
                      for p in poses]
    return out


def test_reference_is_converged():
    desc = wrenchtab.describe("four_disc", "proto64")
    p = POSES["four_disc"][1]
    coils = wrenchtab.get_stator("proto64").active_coils(p[0], p[1])
    a = reference_wrench(desc, p, coils)
    b = reference_wrench(desc, p, coils, n_sub=(3, 6, 3), n_gauss=5)
    assert max(_column_errors(a, b)) < 1e-5


@pytest.mark.parametrize("mover", sorted(POSES))
def test_default_model_within_0p05_percent_of_reference(mover, references):
    wm = WrenchModel(mover, "proto64")
    assert min(wm.mover.lowest_points(np.array(POSES[mover]))) > 0.003
    for pose, coils, ref in references[mover]:
        K = wm.wrench_matrix(pose, coils)
        ef, et = _column_errors(K, ref)
        assert ef < 5e-4 and et < 5e-4, (pose, ef, et)


@pytest.mark.parametrize("mover", sorted(POSES))
def test_error_falls_with_quadrature_order(mover, references):
    pose, coils, ref = references[mover][1]
    errs = [max(_column_errors(WrenchModel(mover, "proto64", FieldModel(quadrature_order=o))
                               .wrench_matrix(pose, coils), ref))
            for o in [(2, 2, 2), (4, 4, 4), (6, 4, 6), (10, 6, 12)]]
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[3] < 2e-5


def test_node_model_approaches_exact():
    pose = POSES["four_disc"][1]
    exact = wrenchtab.wrench_matrix("four_disc", "proto64", pose)
    e = [max(_column_errors(wrenchtab.wrench_matrix("four_disc", "proto64", pose,
                                                    model=FieldModel("nodes", m)), exact)) for m in (20, 60)]
    assert e[1] < e[0] / 4 and e[1] < 2e-3


def test_quadrant_rotation_permutes_columns_and_rotates_rows(rng):
    """Rotating a four_disc pose by 90 degrees about the array centre: K' = blkdiag(S, S) K[:, perm]."""
    st = wrenchtab.get_stator("proto64")
    wm = WrenchModel("four_disc", st)
    centers = st.coil_centers()
    S = rotation_matrix(0, 0, math.pi / 2)
    for _ in range(3):
        pose = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), 0.024,
                         *rng.uniform(-10, 10, 2) * DEG, rng.uniform(-math.pi, math.pi)])
        coils = st.active_coils(pose[0], pose[1])
        rot = S @ rotation_matrix(*pose[3:])
        pose2 = np.array([*(S @ pose[:3]), *euler_xyz(rot)])
        rotated = centers[coils] @ S.T
        coils2 = np.array([np.flatnonzero(np.all(np.isclose(centers, c, atol=1e-12), axis=1))[0] for c in rotated])
        K = wm.wrench_matrix(pose, coils)
        K2 = wm.wrench_matrix(pose2, coils2)
        T = np.zeros((6, 6))
        T[:3, :3] = S
        T[3:, 3:] = S
        np.testing.assert_allclose(K2, T @ K, rtol=0, atol=1e-12 * np.abs(K).max())


def test_far_away_wrench_vanishes():
    wm = wrenchtab.WrenchModel("four_disc", "proto64")
    coils = wm.stator.coil_centers()[:16][None]
    near = wm.compute(np.array([[-0.2, 0.2, 0.02, 0, 0, 0]]), coils)
    far = wm.compute(np.array([[20.0, 20.0, 0.02, 0, 0, 0]]), coils)
    assert np.abs(far).max() < 1e-9 * np.abs(near).max()
    # the functional API refuses a mover off the stator instead of a near-zero K (a unit slip, most often)
    with pytest.raises(wrenchtab.PoseError, match=r"off stator 'proto64'.*positions are in metres"):
        wrenchtab.wrench_matrix("four_disc", "proto64", [20.0, 20.0, 0.02, 0, 0, 0], np.arange(16))


@pytest.mark.parametrize("mover", ["single_disc", "four_disc"])
def test_upside_down_mover_flips_signs(mover):
    """Roll by pi maps each of these layouts onto itself with the magnetisation reversed."""
    K = wrenchtab.wrench_matrix(mover, "proto64", [0.01, 0.02, 0.03, 0, 0, 0])
    Kf = wrenchtab.wrench_matrix(mover, "proto64", [0.01, 0.02, 0.03, math.pi, 0, 0])
    np.testing.assert_allclose(Kf, -K, rtol=0, atol=1e-12 * np.abs(K).max())


def test_batched_equals_scalar_along_every_call_path(rng):
    wm = WrenchModel("four_disc", "proto64")
    poses = np.column_stack([rng.uniform(-0.2, 0.2, (5, 2)), rng.uniform(0.022, 0.03, 5),
                             rng.uniform(-0.1, 0.1, (5, 2)), rng.uniform(-3, 3, 5)])
    batch = wm.wrench_matrix(poses)
    for p, Kb in zip(poses, batch):
        np.testing.assert_array_equal(wm.wrench_matrix(p), Kb)
    ro = np.asfortranarray(poses)
    ro.flags.writeable = False
    np.testing.assert_array_equal(wm.wrench_matrix(ro), batch)
    np.testing.assert_array_equal(wrenchtab.wrench_matrix("four_disc", "proto64", poses.tolist()), batch)


def test_default_coils_are_the_active_array():
    st = wrenchtab.get_stator("proto64")
    pose = [0.1, -0.05, 0.025, 0, 0, 0]
    assert st.active_coils(0.1, -0.05).tolist() == [27, 28, 29, 30, 35, 36, 37, 38, 43, 44, 45, 46, 51, 52, 53, 54]
    np.testing.assert_array_equal(wrenchtab.wrench_matrix("four_disc", st, pose),
                                  wrenchtab.wrench_matrix("four_disc", st, pose, st.active_coils(0.1, -0.05)))


def test_halbach_strong_side_faces_the_coils():
    from wrenchtab.physics.kernels.magnet_fields import mover_field
    from wrenchtab.physics.mover import pack_mover
    hb = wrenchtab.get_mover("halbach")
    assert len(hb.magnets) == 120
    assert sum(abs(m.magnetization_axis[2]) > 0.5 for m in hb.magnets) == 36
    grid = np.array([[x, y, 0.0] for x in np.linspace(-0.1, 0.1, 9) for y in np.linspace(-0.1, 0.1, 9)])
    below, above = grid - [0, 0, 0.025], grid + [0, 0, 0.025]
    b = {}
    for name, pts in (("below", below), ("above", above)):
        out = np.empty_like(pts)
        mover_field(pts, *pack_mover(hb), out)
        b[name] = np.linalg.norm(out, axis=1).mean()
    assert b["below"] > 3 * b["above"]
    K, coils = wrenchtab.wrench_matrix(hb, "magfloor", [0.0, 0.0, 0.035, 0.0, 0.0, 0.3], return_coils=True)
    assert 24 <= K.shape[1] <= 36 and coils.shape == (K.shape[1],)  # the MagFloor's rotating square
    assert np.all(np.isfinite(K)) and np.abs(K[2]).max() > 0.1


def test_custom_files_round_trip(tmp_path):
    desc = wrenchtab.describe("four_disc", "proto64")
    (tmp_path / "m.json").write_text(json.dumps({"mover": desc["mover"]}))
    st = desc["stator"]
    toml = ["[stator]", f'name = "{st["name"]}"', f"pitch_m = {st['pitch_m']}",
            f"n_columns = {st['n_columns']}", f"n_rows = {st['n_rows']}", "[stator.coil]"]
    toml += [f"{k} = {v}" for k, v in st["coil"].items()]
    (tmp_path / "s.toml").write_text("\n".join(toml))
    pose = [0.01, 0.0, 0.02, 0.05, 0.0, 0.3]
    np.testing.assert_array_equal(
        wrenchtab.wrench_matrix(str(tmp_path / "m.json"), str(tmp_path / "s.toml"), pose),
        wrenchtab.wrench_matrix("four_disc", "proto64", pose))


@pytest.mark.parametrize("pose, match", [
    ([0, 0, float("nan"), 0, 0, 0], "pose z = nan is not finite"),
    ([0, 0, 0.02, 0, float("inf"), 0], "pose pitch = inf"),
    ([0, 0, 0.02, 0, 0], r"shape \(5,\)"),
    ([0, 0, 0.005, 0, 0, 0], "below the coil top"),
    ([0, 0, 0.016, 0.1745, 0.1745, 0], "below the coil top"),
    ("abc", "expected 6 numbers"),
])
def test_bad_poses_are_refused(pose, match):
    with pytest.raises(wrenchtab.PoseError, match=match):
        wrenchtab.wrench_matrix("four_disc", "proto64", pose)


def test_bad_presets_files_and_coils_are_refused(tmp_path):
    with pytest.raises(wrenchtab.PresetError, match="unknown mover 'quad_disc'"):
        wrenchtab.wrench_matrix("quad_disc", "proto64", [0, 0, 0.02, 0, 0, 0])
    with pytest.raises(wrenchtab.PresetError, match="unknown stator"):
        wrenchtab.wrench_matrix("four_disc", "proto65", [0, 0, 0.02, 0, 0, 0])
    bad = tmp_path / "bad.toml"
    bad.write_text("[mover\nname = 1")
    with pytest.raises(wrenchtab.PresetError, match="not valid TOML"):
        wrenchtab.get_mover(str(bad))
    bad.write_text('[mover]\nname = "x"\nmass_kg = 1.0\ninertia_kg_m2 = [1, 1, 1]\n'
                   '[[mover.magnets]]\nshape = "disc"\ncenter_m = [0, 0, 0]\nremanence_T = 1.4\ndiameter_m = 0.05\n')
    with pytest.raises(wrenchtab.PresetError, match=r"magnets\[0\] has no field 'height_m'"):
        wrenchtab.get_mover(str(bad))
    bad.write_text('[mover]\nname = "x"\nmass_kg = -1.0\ninertia_kg_m2 = [1, 1, 1]\nmagnets = []\n')
    with pytest.raises(wrenchtab.PresetError, match="no magnets"):
        wrenchtab.get_mover(str(bad))
    with pytest.raises(wrenchtab.PresetError, match="does not exist"):
        wrenchtab.get_mover(str(tmp_path / "missing.json"))
    with pytest.raises(wrenchtab.CoilIndexError, match="coil index 64 is outside stator 'proto64'"):
        wrenchtab.wrench_matrix("four_disc", "proto64", [0, 0, 0.02, 0, 0, 0], coils=[0, 64])
    with pytest.raises(wrenchtab.CoilIndexError, match="expected a non-empty 1-D list of integers"):
        wrenchtab.wrench_matrix("four_disc", "proto64", [0, 0, 0.02, 0, 0, 0], coils=[0.5])
    with pytest.raises(ValueError, match="quadrature_order"):
        FieldModel(quadrature_order=(0, 4, 4))


def test_tilted_magnetisations_match_the_reference():
    """A four-disc mover whose magnets' magnetisation is tilted by a few degrees (the wrench
    kernel's transverse-disc path) against the magpylib reference, and the tilt is not small
    against the model's error."""
    from dataclasses import replace
    mv = wrenchtab.get_mover("four_disc")
    rng = np.random.default_rng(5)
    mags = []
    for m in mv.magnets:
        e = np.array([*rng.normal(0, 0.05, 2), 1.0])
        mags.append(replace(m, magnetization_axis=e / np.linalg.norm(e)))
    tilted = replace(mv, magnets=tuple(mags))
    st = wrenchtab.get_stator("proto64")
    desc = {"mover": tilted.describe(), "stator": st.describe()}
    wm, w0 = WrenchModel(tilted, st), WrenchModel(mv, st)
    for pose in POSES["four_disc"][1:]:
        coils = st.active_coils(pose[0], pose[1])
        ref = reference_wrench(desc, pose, coils)
        K = wm.wrench_matrix(pose, coils)
        assert max(_column_errors(K, ref)) < 5e-4
        assert np.linalg.norm(w0.wrench_matrix(pose, coils) - ref) > 20 * np.linalg.norm(K - ref)
