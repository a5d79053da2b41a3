"""C export: the exported decoupler, compiled with gcc -std=c99 -Wall -Wextra -Werror, gives the
same coils, K and K+ as the Python runtime; every status and load error is reachable."""
import json
import math
import shutil
import struct
import subprocess
import zlib

import wrenchtab

from click.testing import CliRunner
import numpy as np
import pytest

from wrenchtab.analysis.verify import sample_poses, workspace
from wrenchtab.cli.main import main
from wrenchtab.export.c_export import (HEADER_BYTES, TABLE_FILE, compile_check_tool, export_c, run_check_tool,
                                       table_image_parts)
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.runtime.kernels import layout


pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def exported(tables, tmp_path_factory):
    """Per mover: (table, export dir, compiled wt_check)."""
    out = {}
    for name, tbl in tables.items():
        d = tmp_path_factory.mktemp(f"c_{name}")
        export_c(tbl.path, d, table=tbl)
        out[name] = (tbl, d, compile_check_tool(d))
    return out


def _rel(a, b):
    return np.abs(a - b).max(axis=(1, 2)) / np.abs(b).max(axis=(1, 2))


def _wide_poses(tbl, rng, n):
    """Random poses over (and beyond) the workspace: valid ones and every kind of failure."""
    box = workspace(tbl)
    lo = np.array([box[a][0] for a in ("x", "y", "z", "roll", "pitch", "yaw")])
    hi = np.array([box[a][1] for a in ("x", "y", "z", "roll", "pitch", "yaw")])
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * np.array([1.15, 1.15, 1.3, 1.6, 1.6, 3.0])
    return rng.uniform(mid - half, mid + half, (n, 6))


@pytest.mark.parametrize("mover", ["four_disc", "single_disc"])
def test_c_equals_python_runtime(exported, rng, mover):
    tbl, d, exe = exported[mover]
    P = sample_poses(tbl, 1000, seed=7)  # valid poses over every array, quadrant and angle
    c = run_check_tool(exe, d / TABLE_FILE, P)
    py = tbl.decouple_many(P)
    assert (c["status"] == 0).all()
    np.testing.assert_array_equal(c["coils"], py["coils"])
    np.testing.assert_array_equal(c["K"], py["K"])  # bit for bit
    rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]
    np.testing.assert_array_equal(c["K_pinv"][:, :, rows], py["K_pinv"])
    others = [r for r in range(6) if r not in rows]
    assert not c["K_pinv"][:, :, others].any()  # Tz column zero for the 5-DOF mover
    # and the same status for poses anywhere, in range or not (clamped or not)
    W = _wide_poses(tbl, rng, 3000)
    for clamp in (False, True):
        c = run_check_tool(exe, d / TABLE_FILE, W, clamp=clamp)
        py = tbl.decouple_many(W, clamp=clamp)
        np.testing.assert_array_equal(c["status"] & 0xFF, py["status"])
        ok = py["status"] == 0
        # the clamp is visible: WT_CLAMPED in C, ``clamped`` in Python, exactly where a value was moved
        np.testing.assert_array_equal((c["status"][ok] & 0x100) != 0, py["clamped"][ok])
        assert py["clamped"][ok].any() == clamp
        np.testing.assert_array_equal(c["coils"][ok], py["coils"][ok])
        assert _rel(c["K"][ok], py["K"][ok]).max() <= 1e-12
        if not clamp:
            assert 0.2 < ok.mean() < 0.9 and set(np.unique(py["status"])) >= {0, 2, 3, 4, 5, 6}


def test_c_equals_python_on_nodes_and_quadrant_boundaries(exported):
    tbl, d, exe = exported["four_disc"]
    ax = tbl.axes
    xg, yg = tbl.stator.array_centers()
    poses = []
    for cx in xg[:2]:
        for x in (-ax["x"][2], -1e-12, 0.0, ax["x"][1], ax["x"][2]):
            for y in (-ax["y"][1], 0.0, ax["y"][2]):
                for roll in (-10.0, 0.0, 10.0):
                    for yaw in (-90.0, -45.0, 0.0, 45.0, 90.0, 360.0):
                        poses.append([cx + x, yg[1] + y, 0.025, math.radians(roll), math.radians(10.0),
                                      math.radians(yaw)])
    P = np.array(poses)
    c = run_check_tool(exe, d / TABLE_FILE, P)
    py = tbl.decouple_many(P)
    np.testing.assert_array_equal(c["status"], py["status"])
    ok = py["status"] == 0
    assert ok.mean() > 0.5
    np.testing.assert_array_equal(c["coils"][ok], py["coils"][ok])
    assert _rel(c["K"][ok], py["K"][ok]).max() <= 1e-12


@pytest.mark.parametrize("pose, status", [
    ([0.0, float("nan"), 0.025, 0, 0, 0], layout.ERR_NONFINITE),
    ([0.0, 0.0, 0.025, 0, 0, float("-inf")], layout.ERR_NONFINITE),
    ([0.25, 0.0, 0.025, 0, 0, 0], layout.ERR_X_RANGE),
    ([0.0, -0.3, 0.025, 0, 0, 0], layout.ERR_Y_RANGE),
    ([0.0, 0.0, 0.035, 0, 0, 0], layout.ERR_Z_RANGE),
    ([0.0, 0.0, 0.025, 0.2, 0, 0], layout.ERR_ROLL_RANGE),
    ([0.01, 0.02, 0.025, 0, 0.2, 0], layout.ERR_PITCH_RANGE),
    ([0.0, 0.0, 0.021, 0.17, 0.17, 0.3], layout.ERR_IMPOSSIBLE),
])
def test_c_pose_statuses(exported, pose, status):
    tbl, d, exe = exported["four_disc"]
    assert run_check_tool(exe, d / TABLE_FILE, np.array([pose]))["status"][0] == status


def _load(exe, path, mode="load"):
    out = subprocess.run([str(exe), mode, str(path)], check=True, capture_output=True, text=True).stdout
    code, msg = out.split("\n")[0].split(" ", 1)
    return int(code), msg


def _image(tbl, dtype="float64", K=None, version=3):
    parts = table_image_parts(tbl, dtype)
    if K is not None:
        parts[3] = np.ascontiguousarray(K, dtype="<f8").tobytes()
    if version != 3:
        parts[0] = parts[0][:8] + struct.pack("<I", version) + parts[0][12:]
    data = b"".join(bytes(p) for p in parts)
    return data + struct.pack("<I", zlib.crc32(data))


def test_c_load_errors(exported, tmp_path):
    tbl, d, exe = exported["four_disc"]
    good = (d / TABLE_FILE).read_bytes()
    assert good == _image(tbl)
    assert _load(exe, d / TABLE_FILE) == (0, "ok")
    assert _load(exe, d / TABLE_FILE, "loadmem") == (0, "ok")
    cases = {
        "missing": (None, 21, "cannot be opened"),
        "empty": (b"", 24, "truncated"),
        "magic": (b"WRENCHTX" + good[8:], 22, "wrong magic"),
        "not_a_table": (b"\x89HDF\r\n\x1a\n" + good[8:], 22, "wrong magic"),
        "version": (_image(tbl, version=2), 23, "format version"),
        "short_header": (good[:30], 24, "truncated"),
        "truncated": (good[:len(good) // 2], 24, "truncated"),
        "trailing": (good + b"\0\0\0\0", 26, "inconsistent"),
        "corrupt": (good[:5000] + bytes([good[5000] ^ 0x10]) + good[5001:], 25, "checksum"),
        "crc": (good[:-1] + bytes([good[-1] ^ 1]), 25, "checksum"),
    }
    # a consistent file whose parameters are not (n_int one too small, sizes fixed up, CRC fixed)
    hdr = bytearray(good[:HEADER_BYTES])
    bad_ints = bytearray(good[HEADER_BYTES:])
    struct.pack_into("<i", bad_ints, 4 * layout.I_NDIM, 4)
    body = bytes(hdr) + bytes(bad_ints[:-4])
    cases["params"] = (body + struct.pack("<I", zlib.crc32(body)), 26, "inconsistent")
    for name, (data, code, msg) in cases.items():
        p = tmp_path / f"{name}.bin"
        if data is not None:
            p.write_bytes(data)
        got = _load(exe, p)
        assert got[0] == code and msg in got[1], (name, got)
        if data is not None:
            assert _load(exe, p, "loadmem")[0] == code, name


def _near_singular_K(tbl, eps):
    """The table's K with row Fy replaced by Fx (1 + eps noise): rank deficient up to eps."""
    K = tbl.K.copy()
    noise = np.random.default_rng(5).standard_normal(K[:, 0].shape)
    K[:, 1] = K[:, 0] * (1.0 + eps * noise)
    return K


def test_c_singular_status(exported, tmp_path):
    """Exact and numerical rank loss give the singular status in C and in Python alike; a pose
    that is merely ill-conditioned (rows 1e-3 apart) still decouples."""
    from dataclasses import replace

    from wrenchtab.runtime.kernels.layout import I_KOFF
    from wrenchtab.runtime.packed_table import aligned
    tbl, d, exe = exported["four_disc"]
    pose = np.array([[0.01, 0.01, 0.025, 0, 0, 0]])
    for name, K, want in (("zero", np.zeros(tbl.K.shape), layout.ERR_SINGULAR),
                          ("near", _near_singular_K(tbl, 1e-9), layout.ERR_SINGULAR),
                          ("ill", _near_singular_K(tbl, 1e-3), layout.OK)):
        p = tmp_path / f"{name}.bin"
        p.write_bytes(_image(tbl, K=K.ravel()))
        assert run_check_tool(exe, p, pose)["status"][0] == want, name
        coeffs, koff = aligned(K, np.float64)
        ints = tbl.packed.ints.copy()
        ints[I_KOFF] = koff
        assert replace(tbl.packed, coeffs=coeffs, ints=ints).decouple_many(pose)["status"][0] == want, name


def test_float32_export(exported, tables, tmp_path):
    tbl = tables["single_disc"]
    d = tmp_path / "f32"
    export_c(tbl.path, d, dtype="float32", table=tbl)
    assert (d / TABLE_FILE).stat().st_size < 0.55 * (exported["single_disc"][1] / TABLE_FILE).stat().st_size
    exe = compile_check_tool(d)
    P = sample_poses(tbl, 300, seed=3)
    c = run_check_tool(exe, d / TABLE_FILE, P)
    py = tbl.decouple_many(P)
    assert (c["status"] == 0).all()
    np.testing.assert_array_equal(c["coils"], py["coils"])
    err = _rel(c["K"], py["K"])
    assert 1e-9 < err.max() < 1e-6  # float32 rounding of the values, nothing more


def test_no_mutable_state_in_the_decoupler(exported):
    """Reentrancy: wrenchtab.c has no writable static data (nm shows no .data / .bss symbols)."""
    _, d, _ = exported["four_disc"]
    obj = d / "wrenchtab.o"
    subprocess.run(["gcc", "-std=c99", "-O2", "-c", str(d / "wrenchtab.c"), "-o", str(obj)], check=True)
    syms = subprocess.run(["nm", str(obj)], check=True, capture_output=True, text=True).stdout.split("\n")
    kinds = {line.split()[-2] for line in syms if len(line.split()) >= 2}
    assert not kinds & {"b", "B", "d", "D", "C"}, syms


def test_makefile_demo_and_embedded_table(tables, tmp_path):
    tbl = tables["single_disc"]
    r = CliRunner().invoke(main, ["export", tbl.path, "--target", "c", "--out", str(tmp_path / "c"), "--embed",
                                  "--check", "200", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["check"]["ok"] and res["check"]["poses"] == 200
    fl = res["check"]
    assert fl["fleet_cases"] >= 50 and fl["fleet_mismatch"] == 0 and fl["fleet_joint"] >= 10, fl
    names = {p.split("/")[-1] for p in res["files"]}
    assert names >= {"wrenchtab.h", "wrenchtab.c", "example.c", "Makefile", "README.md", TABLE_FILE,
                     "wrenchtab_table_data.h"}
    env = {"CFLAGS": "-std=c99 -O2 -Wall -Wextra -Werror", "PATH": "/usr/bin:/bin"}
    for target in ("run", "embedded"):
        out = subprocess.run(["make", "-s", target], cwd=tmp_path / "c", env=env, check=True,
                             capture_output=True, text=True).stdout
        assert "active coils:" in out and "status 4" in out, out
    # the demo's coils and K are the Python runtime's (the pose example.c uses: mid table height)
    lines = out.split("\n")
    coils = [int(v) for v in next(ln for ln in lines if ln.startswith("active coils:")).split(":")[1].split()]
    z = tbl.axes["z"]
    dec = tbl.decouple([0.010, 0.005, 0.5 * (z[0] + z[-1]), 0.02, -0.01, 0.3])
    assert coils == dec.coils.tolist()
    i = lines.index("K (columns in the order above):")
    K = np.array([[float(v) for v in ln.split()[2:]] for ln in lines[i + 1:i + 7]])
    np.testing.assert_allclose(K, dec.K, atol=5.1e-5)


def test_cli_export_errors(tables, tmp_path):
    r = CliRunner().invoke(main, ["export", str(tmp_path / "nope.h5"), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "does not exist" in r.output
    r = CliRunner().invoke(main, ["export", tables["four_disc"].path, "--target", "plc"])
    assert r.exit_code == 2 and "Invalid value for '--target': 'plc'" in r.output


def test_six_by_six_table_exports_bit_identical(halbach_table, tmp_path):
    """A 6 x 6 active array (36 coils) through the C export: same coils, statuses, K and K+, bit for bit."""
    from wrenchtab.export.c_export import check_export
    tbl = halbach_table
    export_c(tbl.path, tmp_path, table=tbl)
    res = check_export(tbl, tmp_path, n=300, seed=4)
    assert res["ok"] and res["poses"] == 300
    assert res["status_mismatch"] == 0 and res["coil_mismatch"] == 0
    assert res["K_rel_max"] == 0.0 and res["K_pinv_rel_max"] == 0.0
    hdr = (tmp_path / "wt_layout.h").read_text()
    defines = dict(line.split()[1:3] for line in hdr.splitlines() if line.startswith("#define") and len(line.split()) > 2)
    for block, prefix in ((layout.INTS, "I_"), (layout.FLOATS, "F_"), (layout.MAGNET, "MAG_")):
        for name, off, _, _ in block.entries:
            assert int(defines[prefix + name]) == off == getattr(layout, prefix + name)
    status = (tmp_path / "wt_status.h").read_text()
    for name, code in layout.STATUS_CODES.items():
        assert f"WT_{name} = {code}," in status and getattr(layout, name) == code


def test_the_c_loader_rejects_a_changed_byte_in_every_region(exported, tmp_path):
    """Flip one byte in each region of the binary (header, int parameters, padding, float
    parameters, K, the CRC itself): the loader refuses every one (CRC-32 catches any single-byte
    change; the header checks name the worse ones first)."""
    tbl, d, exe = exported["four_disc"]
    good = (d / TABLE_FILE).read_bytes()
    header, ints, floats, K = (bytes(p) for p in table_image_parts(tbl, "float64"))
    starts = {"header": 12, "ints": len(header) + 4, "padding_or_last_int": len(header) + len(ints) - 1,
              "floats": len(header) + len(ints) + 8, "K": len(header) + len(ints) + len(floats) + len(K) // 2,
              "crc": len(good) - 2}
    assert len(good) == len(header) + len(ints) + len(floats) + len(K) + 4
    for name, at in starts.items():
        bad = bytearray(good)
        bad[at] ^= 0x5A
        p = tmp_path / f"{name}.bin"
        p.write_bytes(bytes(bad))
        code, msg = _load(exe, p)
        assert code in (22, 23, 24, 25, 26, 27), (name, code, msg)


def test_yaw_period_is_the_movers_in_both_languages(exported, coil_export):
    for tbl, d, exe in [exported["four_disc"], exported["single_disc"], coil_export]:
        out = subprocess.run([str(exe), "load", str(d / TABLE_FILE)], check=True, capture_output=True,
                             text=True).stdout.split("\n")[1]
        c_period = float(out.split("yaw_period ")[1])
        assert c_period == pytest.approx(tbl.yaw_period or 0.0, abs=0, rel=1e-15), (tbl.path, c_period)


@pytest.fixture(scope="module")
def coil_export(halbach_coil_table, tmp_path_factory):
    d = tmp_path_factory.mktemp("c_coil")
    export_c(halbach_coil_table.path, d, table=halbach_coil_table)
    return halbach_coil_table, d, compile_check_tool(d)


@pytest.fixture(scope="module")
def wide_export(wide_coil_table, tmp_path_factory):
    d = tmp_path_factory.mktemp("c_wide")
    export_c(wide_coil_table.path, d, table=wide_coil_table)
    return wide_coil_table, d, compile_check_tool(d)


def test_export_refuses_to_overwrite_files_it_did_not_write_and_checks_in_a_scratch_folder(exported, tmp_path):
    tbl = exported["four_disc"][0]
    (tmp_path / "README.md").write_text("the project's own readme")
    with pytest.raises(wrenchtab.TableError, match=r"already holds README\.md, which this export did not write"):
        export_c(tbl.path, tmp_path, table=tbl)
    assert (tmp_path / "README.md").read_text() == "the project's own readme"
    r = CliRunner().invoke(main, ["export", tbl.path, "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--force" in r.output
    r = CliRunner().invoke(main, ["export", tbl.path, "--out", str(tmp_path), "--force", "--check", "50"])
    assert r.exit_code == 0, r.output
    assert "refused poses" in r.output and "clamp mismatches 0" in r.output
    assert "fleet path on" in r.output and ": 0 not bit-identical" in r.output, r.output
    export_c(tbl.path, tmp_path, table=tbl)  # its own files again: fine
    left = {p.name for p in tmp_path.iterdir()}
    assert not left & {"wt_check", "poses.f64", "out.bin", "fleet.f64", "fleet.bin"}, left  # --check left nothing
    (tmp_path / "Makefile").write_text("edited by hand\n")
    with pytest.raises(wrenchtab.TableError, match="Makefile"):
        export_c(tbl.path, tmp_path, table=tbl)


def test_check_without_a_compiler_is_a_clear_error(exported, tmp_path, monkeypatch):
    tbl = exported["four_disc"][0]
    monkeypatch.setenv("CC", "no-such-cc-here")
    r = CliRunner().invoke(main, ["export", tbl.path, "--out", str(tmp_path / "c"), "--check", "5"])
    assert r.exit_code == 2 and "the C compiler 'no-such-cc-here' is not on this machine" in r.output
    assert (tmp_path / "c" / TABLE_FILE).exists()


def test_coil_table_with_measured_coil_positions_is_bit_identical_in_c(halbach_coil_table, tmp_path):
    """A coil table looks every coil up at its own pose, so measured positions travel in the
    exported image: C and Python agree bit for bit, and the positions really change K."""
    from wrenchtab.export.c_export import check_export
    tbl = halbach_coil_table
    st = tbl.stator
    rng = np.random.default_rng(23)
    off = np.column_stack([rng.uniform(-1e-3, 1e-3, (st.n_coils, 2)), rng.uniform(-2e-3, 2e-3, st.n_coils)])
    P = sample_poses(tbl, 300, seed=3)
    ideal = tbl.decouple_many(P)
    try:
        tbl.set_coil_positions(st.coil_centers() + off)
        assert tbl.measured
        export_c(tbl.path, tmp_path, table=tbl)
        exe = compile_check_tool(tmp_path)
        py = tbl.decouple_many(P)
        c = run_check_tool(exe, tmp_path / TABLE_FILE, P)
        rep = check_export(tbl, tmp_path, n=300)
    finally:
        tbl.set_coil_positions(None)
    ok = py["status"] == 0
    assert ok.sum() >= 200
    np.testing.assert_array_equal(c["status"], py["status"])
    np.testing.assert_array_equal(c["coils"][ok], py["coils"][ok])
    np.testing.assert_array_equal(c["K"][ok], py["K"][ok])
    np.testing.assert_array_equal(c["K_pinv"][ok], py["K_pinv"][ok])
    both = ok & (ideal["status"] == 0)
    assert both.sum() >= 150 and np.abs(py["K"][both] - ideal["K"][both]).max() > 1e-3 * np.abs(ideal["K"]).max()
    assert rep["ok"] and rep["K_rel_max"] == 0.0 and rep["K_pinv_rel_max"] == 0.0, rep  # export --check: 0.0


@pytest.mark.parametrize("which", ["four_disc", "coil"])
def test_single_precision_build_is_float_and_close_to_the_double_build(which, tables, halbach_coil_table, tmp_path):
    """-DWT_SINGLE: float arithmetic (-Wdouble-promotion -Werror proves no double operation is left),
    the same statuses and coils as the double build, K within a few float roundings of it; a float64
    table is refused."""
    from benchmarks.bench_c_single import compare
    tbl = tables["four_disc"] if which == "four_disc" else halbach_coil_table
    err, lat = compare(tbl, tmp_path, n_err=300, n_time=50, rounds=1, seed=4)
    assert err["both_ok"] >= 250 and err["status_mismatch"] == 0 and err["coil_mismatch"] == 0
    # (the tiny test tables' coarse grids amplify float rounding of the pose into K: up to ~1e-4 at a
    # few poses; the shipped tables measure in python -m benchmarks c-single)
    assert err["K"].max() <= 2e-4 and np.median(err["K"]) <= 2e-6, (err["K"].max(), np.median(err["K"]))
    assert np.median(err["K_pinv"]) <= 1e-4
    assert err["K"].max() > 0  # it really computed in float
    assert set(lat) == {("motion", "double"), ("motion", "single"), ("random", "double"), ("random", "single")}
    # a float64 table needs the double build
    d = tmp_path / "f64"
    export_c(tbl.path, d, dtype="float64", table=tbl)
    from benchmarks.bench_c_single import _compile
    exe = _compile(d, True, tmp_path)
    code, msg = _load(exe, d / TABLE_FILE)
    assert code == 27, (code, msg)


@pytest.mark.parametrize("which", ["coil", "wide", "four_disc"])
def test_fleet_path_is_bit_identical_in_c(which, coil_export, wide_export, exported, rng):
    """wt_fleet_decouple against wrenchtab.Fleet with one table: random groups of three movers,
    some sharing coils, some apart, some too close or refused; every output bit for bit. With the
    wider coil table (300 mm reach) movers also join through coils of one within the other's reach."""
    from wrenchtab import Fleet
    from wrenchtab.errors import PoseError
    from wrenchtab.export.c_export import run_fleet_check_tool
    tbl, d, exe = {"coil": coil_export, "wide": wide_export}[which] if which != "four_disc" else exported[which]
    x0, x1, _, _ = tbl.mover.xy_bounds()
    w = x1 - x0
    if which != "four_disc":
        z, lo, hi, apart = 0.0192, (-0.7, -0.35), (0.4, 0.35), w + 0.08
    else:
        z, lo, hi, apart = 0.025, (-0.1, -0.06), (-0.02, 0.06), w + 0.03
    widest = 0.16 if which == "wide" else 0.06
    cases = []
    for _ in range(60):
        c = rng.uniform(lo, hi)
        gap = rng.uniform(-0.01, widest)          # edge to edge: overlapping, too close, sharing, apart
        lead = [c[0], c[1], z, rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), rng.uniform(0, 0.03)]
        side = [c[0] + w + gap, c[1] + rng.uniform(-0.03, 0.03), z, 0.0, 0.0, rng.uniform(-0.03, 0.03)]
        third = [c[0], c[1] - apart if c[1] > 0 else c[1] + apart, z, 0.0, 0.0, rng.uniform(0, 2 * np.pi)]
        cases.append([lead, side, third])
    cases = np.array(cases)
    fleet = Fleet([tbl] * 3, clearance=0.01)
    c = run_fleet_check_tool(exe, d / TABLE_FILE, cases, tbl.mover.xy_bounds(), 0.01)
    ok = joint = refused = linked = 0
    reasons = []
    for k, P in enumerate(cases):
        try:
            m = fleet.decouple_into(P)
        except PoseError as exc:
            assert c["status"][k] != 0, exc
            refused += 1
            reasons.append(int(c["status"][k]))
            continue
        assert c["status"][k] == 0 and c["m"][k] == m
        b = fleet.buffers()
        assert np.array_equal(c["coils"][k][:m], b["coils"][:m])
        assert np.array_equal(c["groups"][k], b["groups"])
        assert np.array_equal(c["K"][k][:, :m], b["K"][:, :m])
        assert np.array_equal(c["K_pinv"][k][:m], b["K_pinv"][:m])
        ok += 1
        joint += len(set(b["groups"].tolist())) < 3
        if which == "wide":     # a joint group without a shared active coil: joined by a link
            own = [set(tbl.decouple(p).coils.tolist()) - {-1} for p in P]
            linked += b["groups"][1] == 0 and not own[0] & own[1]
    assert ok >= 20 and joint >= 10 and refused >= 3, (ok, joint, refused, reasons)
    assert which != "wide" or linked >= 5, linked
