"""The field-map model: against a converged independent reference, physics checks, errors, the cache.

The Halbach map model is built once per machine (about a minute) into the default cache
(``$WRENCHTAB_CACHE`` or ``~/.cache/wrenchtab``); everything else uses small movers and a
temporary cache.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

import wrenchtab
from wrenchtab import FieldModel, WrenchModel
from wrenchtab.physics import fieldmap
from wrenchtab.physics.fieldmap import MapSettings
from wrenchtab.physics.fieldmap.kernels.column_integrals import column_map_values
from wrenchtab.physics.kernels.magnet_fields import mover_field
from wrenchtab.physics.mover import Magnet, Mover, pack_mover
from wrenchtab.physics.rotation import rotation_matrix


DATA = Path(__file__).parent / "data" / "halbach_fieldmap_reference.json"
DEG = math.pi / 180


def _rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def reference():
    return json.loads(DATA.read_text())


@pytest.fixture(scope="module")
def halbach():
    """The default model of the Halbach mover over MagFloor coils: field maps (built or loaded)."""
    return WrenchModel("halbach", "magfloor")


def _one_coil(wm, pose, coil):
    return wm.compute(np.asarray(pose, float)[None], np.asarray(coil, float)[None, None])[0, :, 0]


# --- the reference itself ------------------------------------------------------------------


def test_reference_covers_the_cases_and_is_converged(reference):
    cases = reference["cases"]
    assert {c["gap_m"] for c in cases} == {0.0005, 0.001, 0.002, 0.004, 0.008}
    assert {"centre", "edge", "corner"} <= {c["position"] for c in cases}
    tilts = {(round(c["pose"][3] / DEG, 6), round(c["pose"][4] / DEG, 6)) for c in cases}
    assert (0.0, 0.0) in tilts and max(max(abs(r), abs(p)) for r, p in tilts) == pytest.approx(2.0)
    assert len({round(c["pose"][5], 6) for c in cases}) >= 4
    assert max(c["refinement_difference"] for c in cases) <= 2e-5
    # the cases beside a tilted mover: the mover's lowest magnet point `gap` above the coil tops, and
    # part of the coil's top face above the magnets' bottom plane extended
    beside = [c for c in cases if c["orientation"] == "beside"]
    assert len(beside) == 12 and {c["gap_m"] for c in beside} == {0.0005, 0.001, 0.002}
    mover = wrenchtab.get_mover("halbach")
    above = 0
    for c in beside:
        p, C = np.array(c["pose"]), np.array(c["coil_xyz_m"])
        assert mover.lowest_points(p[None])[0] == pytest.approx(c["gap_m"], abs=1e-12) and C[2] == 0.0
        R = rotation_matrix(*p[3:])
        ac = R.T @ (C - p[:3])
        a, ro = 0.0075, 0.030
        sup = a * (abs(R[0, 2]) + abs(R[1, 2])) + ro * math.hypot(R[0, 2], R[1, 2])
        above += -0.0127 - ac[2] - sup < 0
        assert max(abs(ac[0]), abs(ac[1])) > 0.1651  # the coil's centre beyond the magnet footprint
    assert above >= 6  # every 0.5 mm case and most 1 mm ones rise above the bottom plane extended
    # every other case sits at its gap: the nearest point of the coil top is `gap` below the magnets
    for c in cases:
        if c["orientation"] == "beside":
            continue
        p, C = np.array(c["pose"]), np.array(c["coil_xyz_m"])
        R = rotation_matrix(*p[3:])
        ac = R.T @ (C - p[:3])
        a, ro = 0.0075, 0.030
        sup = a * (abs(R[0, 2]) + abs(R[1, 2])) + ro * math.hypot(R[0, 2], R[1, 2])
        assert -0.0127 - ac[2] - sup == pytest.approx(c["gap_m"], abs=1e-12)


# --- accuracy ----------------------------------------------------------------------------------


def test_halbach_default_is_the_map_model(halbach):
    assert halbach.model.field == "map"
    assert wrenchtab.describe("halbach", "magfloor")["model"]["field"] == "map"
    assert WrenchModel("halbach", "magfloor", FieldModel("exact")).model.field == "exact"


def test_map_model_within_2e4_of_the_converged_reference(halbach, reference):
    worst = {}
    for c in reference["cases"]:
        K = _one_coil(halbach, c["pose"], c["coil_xyz_m"])
        key = (c["gap_m"], c["position"], c["orientation"])
        worst[key] = _rel(K, c["K"])
    bad = {k: v for k, v in worst.items() if v > 2e-4}
    assert not bad, bad
    assert len(worst) == len(reference["cases"])


def test_direct_default_quadrature_is_far_off_at_half_a_millimetre(reference):
    """Why the map model exists: the direct path's default quadrature is off by a few 1e-3 at a
    0.5 mm gap (the reference is not an artefact of its own mesh either)."""
    wm = WrenchModel("halbach", "magfloor", FieldModel("exact"))
    cases = [c for c in reference["cases"] if c["gap_m"] == 0.0005 and c["orientation"] in ("flat_a", "flat_c")]
    assert max(_rel(_one_coil(wm, c["pose"], c["coil_xyz_m"]), c["K"]) for c in cases) > 2e-3


@pytest.mark.parametrize("mover", ["single_disc", "four_disc"])
def test_disc_movers_keep_the_exact_model(mover):
    """The default for discs is still the exact direct model, bit for bit (tests/test_wrench.py
    holds it within 5e-4 of the magpylib reference)."""
    wm = WrenchModel(mover, "proto64")
    assert wm.model.field == "exact" and wm.field_map is None
    assert wm.model.describe() == {"field": "exact", "nodes_per_face": None, "quadrature_order": [6, 4, 6]}
    pose = [0.01, -0.02, 0.03, 0.05, -0.03, 0.4]
    np.testing.assert_array_equal(wm.wrench_matrix(pose),
                                  WrenchModel(mover, "proto64", FieldModel("exact")).wrench_matrix(pose))


# --- physics -----------------------------------------------------------------------------------


def test_column_integrals_are_exact():
    """The closed-form column integrals against graded Gauss quadrature of the cuboid field, also on
    a vertex's own vertical line (where the closed forms have removable 0/0 terms)."""
    A = pack_mover(wrenchtab.get_mover("halbach"))
    x, w = np.polynomial.legendre.leggauss(12)
    for (px, py, s) in [(0.0127, 0.0127, 0.0005), (0.0127, 0.003, 0.001), (0.031, -0.077, 0.004)]:
        z2 = -0.0127 - s
        z1 = z2 - 0.0865
        edges = [0.0]
        step = s / 2
        while edges[-1] + step < z2 - z1:
            edges.append(edges[-1] + step)
            step *= 1.6
        edges.append(z2 - z1)
        zs = np.concatenate([z2 - (0.5 * (a + b) + 0.5 * (b - a) * x) for a, b in zip(edges[:-1], edges[1:])])
        ws = np.concatenate([0.5 * (b - a) * w for a, b in zip(edges[:-1], edges[1:])])
        # the quadrature steps 1e-12 m off the line (the pointwise field is 0/0 on a vertex's line)
        pts = np.column_stack([np.full_like(zs, px + 1e-12), np.full_like(zs, py + 1e-12), zs])
        B = np.empty_like(pts)
        mover_field(pts, *A, B)
        args = (A.center, A.rot, A.dims, A.remanence, A.verts, A.signs, A.nvert)
        top = np.array(column_map_values(px, py, z2, -300.0, *args))
        bot = np.array(column_map_values(px, py, z1, -300.0, *args))
        G = top[:3] - bot[:3]
        Mz = (z2 * top[2] + top[3]) - (z1 * bot[2] + bot[3])  # int z B_z dz = [z A_z + P4]
        np.testing.assert_allclose(G, ws @ B, rtol=0, atol=1e-9 * np.abs(G).max())
        assert abs(Mz - ws @ (zs * B[:, 2])) < 1e-9 * abs(Mz)


def test_lattice_convolution_equals_the_direct_sum():
    layout = fieldmap.mover_layout(wrenchtab.get_mover("halbach"))
    assert layout.pitch == pytest.approx(0.0254) and layout.symmetry == -1.0 and len(layout.groups) == 12
    grid = fieldmap.Grid(-0.0127, 0.00635, 40)
    vals = fieldmap._Builder(layout).values(grid, 0.0007)
    A = layout.arrays
    args = (A.center, A.rot, A.dims, A.remanence, A.verts, A.signs, A.nvert)
    for i, j in [(0, 0), (3, 5), (11, 30), (39, 17)]:
        d = column_map_values(grid.x0 + i * grid.h, grid.x0 + j * grid.h, layout.zb - 0.0007,
                              layout.zb - fieldmap.ZFAR_DEPTH, *args)
        np.testing.assert_allclose(vals[i, j], d, rtol=0, atol=1e-7 * np.abs(vals[i, j]).max())


def test_halbach_quarter_turn_reverses_the_wrench(halbach):
    """Rz90 maps the array onto itself with the magnetisation reversed: K(yaw + 90 deg) = -K(yaw)
    for the same coils, at any pose, tilted or not; and turning the coil with the mover rotates
    the rows."""
    coils = np.array([[0.05, 0.02, 0.0], [0.13, -0.11, 0.0], [-0.2, 0.17, 0.0]])
    for pose in ([0.011, -0.004, 0.0145, 0.0, 0.0, 0.3], [0.0, 0.01, 0.0227, 1.5 * DEG, -1.0 * DEG, -1.1]):
        p = np.array(pose)
        q = p.copy()
        q[5] += math.pi / 2
        K = halbach.compute(p[None], coils[None])[0]
        K90 = halbach.compute(q[None], coils[None])[0]
        np.testing.assert_allclose(K90, -K, rtol=0, atol=1e-9 * np.abs(K).max())
    S = rotation_matrix(0, 0, math.pi / 2)
    p = np.array([0.0, 0.0, 0.0142, 0.0, 0.0, 0.2])
    K = halbach.compute(p[None], coils[None])[0]
    q = p.copy()
    q[5] += math.pi / 2
    K2 = halbach.compute(q[None], (coils @ S.T)[None])[0]   # mover and coils turned together
    T = np.zeros((6, 6))
    T[:3, :3] = T[3:, 3:] = S
    np.testing.assert_allclose(K2, T @ K, rtol=0, atol=1e-9 * np.abs(K).max())


def test_translation_moves_nothing(halbach):
    """Shifting the mover and a coil together (in x, y and z) leaves that coil's wrench unchanged."""
    pose = np.array([0.0123, -0.0071, 0.0139, 1.2 * DEG, 0.7 * DEG, 0.9])
    coil = np.array([0.09, 0.05, 0.0])
    K = _one_coil(halbach, pose, coil)
    for shift in ([0.1, -0.2, 0.0], [-0.31, 0.07, 0.004]):
        s = np.array(shift)
        K2 = _one_coil(halbach, pose + np.r_[s, 0, 0, 0], coil + s)
        np.testing.assert_allclose(K2, K, rtol=0, atol=1e-9 * np.abs(K).max())


def test_far_coils_feel_little_and_tilt_is_continuous(halbach):
    near = _one_coil(halbach, [0, 0, 0.0147, 0, 0, 0.2], [0.03, 0.01, 0.0])
    far = _one_coil(halbach, [0, 0, 0.0147, 0, 0, 0.2], [0.0, 0.32, 0.0])
    assert np.linalg.norm(far) < 0.05 * np.linalg.norm(near)
    # the tilted path at a tiny tilt joins the untilted one (away from a gap where the rule changes)
    K0 = _one_coil(halbach, [0, 0, 0.0149, 0, 0, 0.2], [0.03, 0.01, 0.0])
    K1 = _one_coil(halbach, [0, 0, 0.0149, 1e-7, -1e-7, 0.2], [0.03, 0.01, 0.0])
    assert _rel(K1, K0) < 1e-6


def test_call_paths_agree_bit_for_bit(halbach, rng):
    poses = np.column_stack([rng.uniform(-0.05, 0.05, (4, 2)), rng.uniform(0.018, 0.022, 4),
                             rng.uniform(-0.01, 0.01, (4, 2)), rng.uniform(-3, 3, 4)])
    coils = rng.uniform(-0.15, 0.15, (4, 5, 3)) * [1, 1, 0]
    K = halbach.compute(poses, coils)
    np.testing.assert_array_equal(halbach.compute(poses, coils, serial=True), K)
    for p in range(4):
        np.testing.assert_array_equal(halbach.compute(poses[p:p + 1], coils[p:p + 1]), K[p:p + 1])
    shared = halbach.compute(poses, coils[:1])
    np.testing.assert_array_equal(shared[2], halbach.compute(poses[2:3], coils[:1])[0])


def test_wrench_matrix_and_cli_use_the_map_model(halbach):
    pose = [0.01, 0.02, 0.015, 0.0, 0.0, 0.3]
    K = wrenchtab.wrench_matrix("halbach", "magfloor", pose)
    st = wrenchtab.get_stator("magfloor")
    idx = st.active_coils_at(np.array(pose))  # the MagFloor's rule: the thesis' rotating square
    assert 24 <= len(idx) <= 36
    np.testing.assert_array_equal(K, halbach.compute(np.array(pose)[None], st.coil_centers()[idx][None])[0])
    from click.testing import CliRunner

    from wrenchtab.cli.main import main
    r = CliRunner().invoke(main, ["wrench", "--mover", "halbach", "--stator", "magfloor", "--pose",
                                  ",".join(map(str, pose)), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["model"]["field"] == "map"
    np.testing.assert_allclose(d["K"], K, rtol=1e-12)
    r = CliRunner().invoke(main, ["describe", "--mover", "halbach", "--stator", "magfloor"])
    assert r.exit_code == 0 and "field map" in r.output and "map cache" in r.output


def test_a_table_can_be_built_and_verified_with_the_map_model(tmp_path, halbach):
    from wrenchtab.tables.builder import build
    from wrenchtab.tables.spec import spec_from_dict
    ax = lambda a, b, st, u: dict(start=a, stop=b, step=st, units=u)  # noqa: E731
    spec = spec_from_dict({"name": "hb_map", "mover": "halbach", "stator": "magfloor", "array_size": 3,
                           "model": {"field": "map"},
                           "axes": {"x": ax(0.0, 40.0, 40.0, "mm"), "y": ax(0.0, 40.0, 40.0, "mm"),
                                    "z": ax(20.0, 21.0, 1.0, "mm"), "roll": ax(-1.0, 1.0, 2.0, "deg"),
                                    "pitch": ax(-1.0, 1.0, 2.0, "deg"), "yaw": ax(0.0, 180.0, 90.0, "deg")}})
    build(spec, tmp_path / "t.h5")
    tbl = wrenchtab.load(tmp_path / "t.h5")
    assert tbl.info["description"]["model"]["field"] == "map"
    assert tbl.info["description"]["model"]["map"] == MapSettings().describe()
    pose = np.array([0.0381, 0.0381, 0.020, -1.0 * DEG, 1.0 * DEG, math.pi / 2])  # a grid node (array centre)
    d = tbl.decouple(pose)
    direct = halbach.compute(pose[None], wrenchtab.get_stator("magfloor").coil_centers()[d.coils][None])[0]
    np.testing.assert_allclose(d.K, direct, rtol=0, atol=1e-9 * np.abs(direct).max())


# --- errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize("pose, coil, match", [
    ([0, 0, 0.0129, 0, 0, 0], [0, 0, 0], r"top face comes within 0\.45 mm of a magnet, closer than the field maps serve"),
    ([0, 0, 0.0120, 0, 0, 0], [0, 0, 0], r"the coil's top face reaches into a magnet: the mover cannot be there"),
    ([0.01, 0, 0.0185, 0, 3 * DEG, 0], [0.31, 0.0, 0], r"top reaches 11\.89 mm above the magnets' bottom plane .*beyond "
                                                      r"the field map's reach of 8\.55 mm"),
    ([0, 0, 0.0500, 0, 0, 0], [0, 0, 0], r"reaches 37\.3 mm below the magnets' bottom plane, beyond"),
    ([0, 0, 0.0200, 4 * DEG, 0, 0], [0, 0, 0], r"mover tilt .* = 4 deg is beyond the field map's 3 deg"),
    ([0, 0, 0.0200, 0, 0, 0], [0.35, 0.0, 0], r"reaches \|x\| or \|y\| = 0\.3875 m .* extent \|x\|, \|y\| <= 0\.37 m"),
])
def test_out_of_range_is_refused_with_the_quantity(halbach, pose, coil, match):
    with pytest.raises(wrenchtab.PoseError, match=match):
        _one_coil(halbach, pose, coil)


def test_wrench_matrix_names_the_coil(halbach):
    with pytest.raises(wrenchtab.PoseError, match=r"coil of K column 0 \(top centre \("):
        wrenchtab.wrench_matrix("halbach", "magfloor", [0, 0, 0.0128, 0, 0, 0], coils=[400])


def test_bad_settings_and_models_are_refused():
    with pytest.raises(wrenchtab.GeometryError, match=r"map min_gap = -0\.001 m; expected a number > 0"):
        MapSettings(min_gap=-0.001)
    with pytest.raises(wrenchtab.GeometryError, match="gaps ascending from 0"):
        MapSettings(column_spacing=((0.001, 0.002),))
    with pytest.raises(wrenchtab.GeometryError, match="unknown fields"):
        MapSettings.from_dict({"min_gap": 0.001})
    with pytest.raises(wrenchtab.GeometryError, match="expected one of 'auto', 'exact', 'nodes', 'map'"):
        FieldModel("fast")
    with pytest.raises(wrenchtab.GeometryError, match="only used with field = 'map'"):
        FieldModel("exact", map=MapSettings())
    with pytest.raises(wrenchtab.GeometryError, match="field = 'map' cannot serve mover 'four_disc'"):
        WrenchModel("four_disc", "proto64", FieldModel("map"))


def test_model_description_round_trips():
    m = FieldModel("map", map=MapSettings(max_gap=0.02, column_spacing=((0.0, 1.2e-3), (3e-3, 2e-3))))
    d = json.loads(json.dumps(m.describe()))
    assert FieldModel.from_description(d) == m
    assert FieldModel.from_description({"field": "exact", "nodes_per_face": None,
                                        "quadrature_order": [6, 4, 6]}) == FieldModel("exact")


# --- small movers: the cache and the direct builder ---------------------------------------------

SMALL = MapSettings(min_gap=2e-3, max_gap=8e-3, max_spacing=2.5e-3, spacing_factor=1.0, extent=0.07,
                    near_margin=0.01, far_spacing=5e-3, moment_spacing=2.5e-3)


def _two_cubes(x=0.01, size=0.01):
    return Mover("two_cubes", (Magnet("cuboid", [-x, 0, 0], 1.3, size=[size] * 3),
                               Magnet("cuboid", [x, 0, 0], 1.3, size=[size] * 3, magnetization_axis=[1, 0, 0])),
                 0.1, [1e-4, 1e-4, 1e-4])


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WRENCHTAB_CACHE", str(tmp_path))
    fieldmap.forget_loaded()
    yield tmp_path / "fieldmaps"
    fieldmap.forget_loaded()


def test_cache_is_reused_and_a_damaged_or_foreign_file_is_rebuilt(tmp_cache, monkeypatch):
    mover, coil = _two_cubes(), wrenchtab.get_stator("proto64").coil
    m1 = fieldmap.MapWrenchModel(mover, coil, SMALL)
    files = list(tmp_cache.glob("*.npz"))
    assert len(files) == 1 and m1.meta["cache_path"] == str(files[0])
    pose, xyz = np.array([[0.002, 0.001, 0.0105, 0.01, -0.02, 0.3]]), np.array([[[0.01, 0.0, 0.0]]])
    K = m1.compute(pose, xyz)

    calls = []
    real = fieldmap.build_map_set
    monkeypatch.setattr(fieldmap.cache, "build_map_set", lambda *a, **k: calls.append(1) or real(*a, **k))
    fieldmap.forget_loaded()
    m2 = fieldmap.MapWrenchModel(mover, coil, SMALL)           # from disk, not rebuilt
    assert calls == [] and m2.meta["sha256"] == m1.meta["sha256"]
    np.testing.assert_array_equal(m2.compute(pose, xyz), K)

    raw = bytearray(files[0].read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 64] = b"\xff" * 64          # damage the data
    files[0].write_bytes(bytes(raw))
    fieldmap.forget_loaded()
    logs = []
    m3 = fieldmap.MapWrenchModel(mover, coil, SMALL, log=logs.append)
    assert calls == [1] and logs and "rebuilding" in logs[0]
    np.testing.assert_array_equal(m3.compute(pose, xyz), K)

    other = fieldmap.MapWrenchModel(_two_cubes(x=0.02), coil, SMALL)  # a foreign file in our place
    Path(other.meta["cache_path"]).replace(files[0])
    fieldmap.forget_loaded()
    m4 = fieldmap.MapWrenchModel(mover, coil, SMALL, log=logs.append)
    assert len(calls) == 3 and "another mover" in logs[-1]
    np.testing.assert_array_equal(m4.compute(pose, xyz), K)


def test_small_movers_match_the_direct_model_with_or_without_a_lattice(tmp_cache):
    """Field maps of two cubes (lattice convolution) and of cubes off any lattice (direct build)
    against the direct model with a fine quadrature, at a moderate gap, flat and tilted."""
    coil = wrenchtab.get_stator("proto64").coil
    for mover in (_two_cubes(), _two_cubes(x=0.0123457, size=0.0101)):
        layout = fieldmap.mover_layout(mover)
        assert (layout.pitch > 0) == (mover.magnets[1].center[0] == 0.01) and layout.symmetry == 0.0
        mm = WrenchModel(mover, "proto64", FieldModel("map", map=SMALL))
        ex = WrenchModel(mover, "proto64", FieldModel("exact", quadrature_order=(12, 10, 24)))
        for pose in ([0.004, -0.003, 0.011, 0.0, 0.0, 0.4], [0.004, -0.003, 0.0115, 1.5 * DEG, -1 * DEG, 0.4]):
            xyz = np.array([[[0.0, 0.0, 0.0]]])
            a = mm.compute(np.array([pose]), xyz)[0, :, 0]
            b = ex.compute(np.array([pose]), xyz)[0, :, 0]
            assert _rel(a, b) < 2e-4, (pose, _rel(a, b))


def test_scattered_remanences_and_tilted_magnetisations_keep_the_lattice(tmp_cache):
    """Magnets that differ in remanence, or whose magnetisation is tilted off their box axes (the
    sum of axis parts), share the lattice groups (the remanence is in the vertex weights); their
    maps against the direct model as above."""
    from dataclasses import replace
    coil = wrenchtab.get_stator("proto64").coil
    base = _two_cubes()
    e = np.array([0.05, -0.03, 1.0])
    mags = (replace(base.magnets[0], remanence=1.27, magnetization_axis=e / np.linalg.norm(e)),
            replace(base.magnets[1], remanence=1.34))
    mover = replace(base, magnets=mags)
    assert len(fieldmap.mover_layout(mover).groups) == len(fieldmap.mover_layout(base).groups) + 2   # x and y parts
    mm = WrenchModel(mover, "proto64", FieldModel("map", map=SMALL))
    ex = WrenchModel(mover, "proto64", FieldModel("exact", quadrature_order=(12, 10, 24)))
    nominal = WrenchModel(base, "proto64", FieldModel("exact", quadrature_order=(12, 10, 24)))
    for pose in ([0.004, -0.003, 0.011, 0.0, 0.0, 0.4], [0.004, -0.003, 0.0115, 1.5 * DEG, -1 * DEG, 0.4]):
        xyz = np.array([[[0.0, 0.0, 0.0]]])
        a = mm.compute(np.array([pose]), xyz)[0, :, 0]
        b = ex.compute(np.array([pose]), xyz)[0, :, 0]
        assert _rel(a, b) < 2e-4 and _rel(nominal.compute(np.array([pose]), xyz)[0, :, 0], b) > 0.02


def test_maps_without_tilt_refuse_tilted_poses(tmp_cache):
    s = MapSettings(**{**SMALL.__dict__, "max_tilt": 0.0})
    m = fieldmap.MapWrenchModel(_two_cubes(), wrenchtab.get_stator("proto64").coil, s)
    xyz = np.array([[[0.0, 0.0, 0.0]]])
    m.compute(np.array([[0.0, 0.0, 0.010, 0, 0, 1.0]]), xyz)
    with pytest.raises(wrenchtab.PoseError, match=r"built without tilt maps \(max_tilt = 0\)"):
        m.compute(np.array([[0.0, 0.0, 0.010, 0.01, 0, 1.0]]), xyz)


# --- the reference generator --------------------------------------------------------------------


@pytest.mark.slow
def test_reference_regenerates_and_agrees_with_magpylib(reference, tmp_path):
    """Regenerate a subset of the stored reference: the closed-form field and magpylib's Cuboid
    give the same numbers (to ~1e-9), both converged under refinement, and equal to the file."""
    import sys
    sys.path.insert(0, str(Path(__file__).parent))
    import make_fieldmap_reference as gen
    for field in ("closed-form", "magpylib"):
        doc = gen.main(["--gaps", "0.0005", "--cases", "corner:tilt_b", "--field", field,
                        "--out", str(tmp_path / f"{field}.json")])
        (c,) = doc["cases"]
        stored = next(s for s in reference["cases"] if s["gap_m"] == 0.0005 and s["position"] == "corner"
                      and s["orientation"] == "tilt_b")
        assert c["refinement_difference"] <= 2e-5
        assert _rel(c["K"], stored["K"]) < 1e-8
