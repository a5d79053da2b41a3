"""Cubic B-spline axes: the spline coefficients against scipy's CubicSpline, a cubic table against
an independent tensor product of 1-D splines off the nodes, exactness at the nodes, periodic yaw
across the period boundary, the C decoupler bit for bit, and the file / spec contract."""
import json
import math
import shutil

import h5py
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from test_lookup_reference import Reference, _check

import wrenchtab
from wrenchtab.analysis.verify import sample_poses
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict
from wrenchtab.tables.splines import spline_coefficients, spline_matrix


DEG = math.pi / 180


def _bspline(c, t, periodic):
    """sum_j c_j B(t - j) at t (in node units), written from the B-spline's definition."""
    def B(x):
        x = abs(x)
        return (4 - 6 * x * x + 3 * x ** 3) / 6 if x < 1 else ((2 - x) ** 3) / 6 if x < 2 else 0.0
    if periodic:
        m = len(c)
        return sum(c[j % m] * B(t - j) for j in range(int(math.floor(t)) - 2, int(math.floor(t)) + 3))
    return sum(c[j + 1] * B(t - j) for j in range(-1, len(c) - 1))


@pytest.mark.parametrize("n, periodic", [(3, False), (4, False), (5, False), (9, False), (4, True), (5, True), (8, True)])
def test_spline_coefficients_equal_scipy_cubic_spline(n, periodic):
    rng = np.random.default_rng(n)
    x = np.arange(n, dtype=float)
    f = rng.standard_normal(n)
    if periodic:
        f[-1] = f[0]
    c = spline_matrix(n, periodic) @ f
    ref = CubicSpline(x, f, bc_type="periodic" if periodic else "not-a-knot")
    ts = np.concatenate([rng.uniform(0, n - 1, 40), x])
    got = np.array([_bspline(c, t, periodic) for t in ts])
    np.testing.assert_allclose(got, ref(ts), rtol=0, atol=1e-13 * np.abs(f).max())
    # several axes at once: the tensor product applies the 1-D matrix along each
    F = rng.standard_normal((n, 3, n))
    if periodic:
        F[-1] = F[0]
        F[:, :, -1] = F[:, :, 0]
    C = spline_coefficients(F, [0, 2], [periodic, False, periodic])
    M = spline_matrix(n, periodic)
    np.testing.assert_allclose(C, np.einsum("ai,ijk,bk->ajb", M, F, M), rtol=0, atol=1e-13)


def _ax(a, b, st, u, interp="linear"):
    return dict(start=a, stop=b, step=st, units=u, interpolation=interp)


@pytest.fixture(scope="module")
def cubic_table(tmp_path_factory):
    """four_disc with cubic z, roll, pitch and yaw (coarse quadrature: the runtime is under test)."""
    d = tmp_path_factory.mktemp("cubic")
    spec = spec_from_dict({"name": "cubic", "mover": "four_disc", "stator": "proto64",
                           "model": {"field": "exact", "quadrature_order": [2, 2, 2]},
                           "axes": {"x": _ax(0.0, 40.0, 10.0, "mm"), "y": _ax(0.0, 40.0, 10.0, "mm"),
                                    "z": _ax(20.0, 30.0, 2.5, "mm", "cubic"),
                                    "roll": _ax(-10.0, 10.0, 10.0, "deg", "cubic"),
                                    "pitch": _ax(-10.0, 10.0, 5.0, "deg", "cubic"),
                                    "yaw": _ax(0.0, 90.0, 22.5, "deg", "cubic")}})
    build(spec, d / "cubic.h5")
    return wrenchtab.load(d / "cubic.h5")


@pytest.fixture(scope="module")
def cubic_xy_table(tmp_path_factory):
    """single_disc with cubic x and y (and linear angles)."""
    d = tmp_path_factory.mktemp("cubic_xy")
    spec = spec_from_dict({"name": "cubic_xy", "mover": "single_disc", "stator": "proto64",
                           "model": {"field": "exact", "quadrature_order": [2, 2, 2]},
                           "axes": {"x": _ax(0.0, 40.0, 8.0, "mm", "cubic"), "y": _ax(0.0, 40.0, 8.0, "mm", "cubic"),
                                    "z": _ax(26.35, 36.35, 5.0, "mm"), "roll": _ax(-10.0, 10.0, 10.0, "deg"),
                                    "pitch": _ax(-10.0, 10.0, 10.0, "deg")}})
    build(spec, d / "cubic_xy.h5")
    return wrenchtab.load(d / "cubic_xy.h5")


@pytest.mark.parametrize("which", ["cubic_table", "cubic_xy_table"])
def test_cubic_table_equals_independent_splines_off_grid(request, which):
    tbl = request.getfixturevalue(which)
    assert "cubic" in tbl.interpolation and tbl.info["format_version"] == 3
    poses = sample_poses(tbl, 120, seed=31)
    _check(tbl, poses, Reference(tbl), min_arrays=3)


def test_cubic_table_is_exact_at_nodes(cubic_table):
    tbl = cubic_table
    with h5py.File(tbl.path) as f:
        K = f["K"][...]
    rng = np.random.default_rng(32)
    axes = [tbl.axes[a] for a in tbl.axes]
    checked = 0
    for _ in range(60):
        i = [int(rng.integers(len(a) - (1 if d == 5 else 0))) for d, a in enumerate(axes)]
        p = np.array([a[k] for a, k in zip(axes, i)])
        if p[0] > 0.0381 or p[1] > 0.0381 or tbl.mover.lowest_points(p[None])[0] < 0:
            continue
        d = tbl.decouple(p)
        np.testing.assert_allclose(d.K, K[tuple(i)], rtol=0, atol=1e-13 * np.abs(K[tuple(i)]).max())
        checked += 1
    assert checked >= 20


def test_periodic_yaw_is_continuous_across_the_period(cubic_table):
    tbl = cubic_table
    base = np.array([0.012, 0.021, 0.024, 3 * DEG, -4 * DEG, 0.0])
    period = tbl.yaw_period
    for eps in (1e-9, 1e-7):
        a = tbl.decouple(base + [0, 0, 0, 0, 0, eps]).K
        b = tbl.decouple(base + [0, 0, 0, 0, 0, period - eps]).K
        c = tbl.decouple(base).K
        scale = np.abs(c).max()
        assert np.abs(a - b).max() <= 1e-12 * scale + 10 * eps * scale  # continuous: differs by ~slope * 2 eps
        assert np.abs(a - c).max() <= 1e-12 * scale + 10 * eps * scale


def test_cubic_measured_coil_path_equals_independent_splines(cubic_table):
    tbl = cubic_table
    rng = np.random.default_rng(33)
    ideal = tbl.stator
    lim_xy, lim_z = tbl.coil_offset_limits()
    off = np.column_stack([rng.uniform(-0.8, 0.8, (ideal.n_coils, 2)) * lim_xy,
                           rng.uniform(-0.3, 0.3, ideal.n_coils) * lim_z])
    tbl.set_coil_positions(ideal.coil_centers() + off)
    try:
        from wrenchtab.analysis.verify import workspace
        box = workspace(tbl)
        z = tbl.axes["z"]
        box["z"] = (z[0] + lim_z * 0.35, z[-1] - lim_z * 0.35)
        poses = sample_poses(tbl, 80, seed=34, box=box)
        _check(tbl, poses, Reference(tbl), offsets=off, min_arrays=2)
    finally:
        tbl.set_coil_positions(None)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@pytest.mark.parametrize("which", ["cubic_table", "cubic_xy_table"])
def test_cubic_table_c_export_is_bit_identical(request, which, tmp_path):
    from wrenchtab.export.c_export import check_export, export_c
    tbl = request.getfixturevalue(which)
    export_c(tbl.path, tmp_path, table=tbl)
    res = check_export(tbl, tmp_path, n=300, seed=5)
    assert res["ok"] and res["K_rel_max"] == 0.0 and res["K_pinv_rel_max"] == 0.0


def test_tables_record_each_axis_interpolation_and_bad_cubic_specs_are_refused(tables, tmp_path):
    with h5py.File(tables["four_disc"].path) as f:
        assert int(f.attrs["format_version"]) == 3 and json.loads(f.attrs["interpolation"]) == ["linear"] * 6
    base = {"name": "t", "mover": "four_disc", "stator": "proto64",
            "axes": {"x": _ax(0.0, 40.0, 20.0, "mm"), "y": _ax(0.0, 40.0, 20.0, "mm"), "z": _ax(20.0, 30.0, 10.0, "mm"),
                     "roll": _ax(-10.0, 10.0, 20.0, "deg"), "pitch": _ax(-10.0, 10.0, 20.0, "deg"),
                     "yaw": _ax(0.0, 90.0, 45.0, "deg")}}
    cases = [({"z": _ax(20.0, 30.0, 10.0, "mm", "cubic")}, r"axis 'z' has 2 values; cubic interpolation needs at least 3"),
             ({"yaw": _ax(0.0, 90.0, 45.0, "deg", "cubic")}, r"axis 'yaw' has 3 values; cubic interpolation needs at least 4"),
             ({"x": _ax(0.0, 40.0, 20.0, "mm", "cubic")}, r"axes x and y must be identical, interpolation included"),
             ({"roll": _ax(-10.0, 10.0, 20.0, "deg", "quadratic")}, r"interpolation = 'quadratic'; expected one of"),
             ({"roll": dict(_ax(-10.0, 10.0, 20.0, "deg"), order=3)}, r"unknown fields \['order'\]")]
    for change, match in cases:
        d = json.loads(json.dumps(base))
        d["axes"].update(change)
        with pytest.raises(wrenchtab.TableError, match=match):
            spec_from_dict(d)
    p = tmp_path / "future.h5"
    shutil.copyfile(tables["four_disc"].path, p)
    with h5py.File(p, "r+") as f:
        f.attrs["format_version"] = 4
    with pytest.raises(wrenchtab.TableError, match="format version 4; this wrenchtab reads version 3: upgrade"):
        wrenchtab.load(p)


@pytest.fixture(scope="module")
def float32_tables(tmp_path_factory):
    """four_disc stored as float32: one linear, one with a cubic yaw (the runtime keeps float32)."""
    d = tmp_path_factory.mktemp("f32")
    out = {}
    for name, yaw in (("linear", "linear"), ("cubic", "cubic")):
        spec = spec_from_dict({"name": f"f32_{name}", "mover": "four_disc", "stator": "proto64", "dtype": "float32",
                               "model": {"field": "exact", "quadrature_order": [2, 2, 2]},
                               "axes": {"x": _ax(0.0, 40.0, 10.0, "mm"), "y": _ax(0.0, 40.0, 10.0, "mm"),
                                        "z": _ax(20.0, 30.0, 5.0, "mm"), "roll": _ax(-10.0, 10.0, 10.0, "deg"),
                                        "pitch": _ax(-10.0, 10.0, 10.0, "deg"),
                                        "yaw": _ax(0.0, 90.0, 22.5, "deg", yaw)}})
        build(spec, d / f"{name}.h5")
        out[name] = wrenchtab.load(d / f"{name}.h5")
    return out


def test_float32_tables_run_in_float32(float32_tables):
    """The runtime holds a float32 table as float32 (half the memory) and widens each value to
    float64 before its product: a linear one equals scipy over the same float32 node values to
    1e-12 (also with measured coils, whose vector sums load float32 lanes); a cubic one differs
    from the exact spline of those nodes only by the float32 rounding of its coefficients."""
    lin, cub = float32_tables["linear"], float32_tables["cubic"]
    assert lin.packed.coeffs.dtype == np.float32 and cub.packed.coeffs.dtype == np.float32
    poses = sample_poses(lin, 150, seed=35)
    _check(lin, poses, Reference(lin), min_arrays=3)
    rng = np.random.default_rng(36)
    ideal = lin.stator
    lim_xy, lim_z = lin.coil_offset_limits()
    off = np.column_stack([rng.uniform(-0.8, 0.8, (ideal.n_coils, 2)) * lim_xy,
                           rng.uniform(-0.3, 0.3, ideal.n_coils) * lim_z])
    lin.set_coil_positions(ideal.coil_centers() + off)
    try:
        from wrenchtab.analysis.verify import workspace
        box = workspace(lin)
        z = lin.axes["z"]
        box["z"] = (z[0] + lim_z * 0.35, z[-1] - lim_z * 0.35)
        _check(lin, sample_poses(lin, 80, seed=37, box=box), Reference(lin), offsets=off, min_arrays=2)
    finally:
        lin.set_coil_positions(None)
    ref = Reference(cub)
    P = sample_poses(cub, 100, seed=38)
    many = cub.decouple_many(P)
    worst = max(np.abs(K - Kr).max() / np.abs(Kr).max() for K, Kr in zip(many["K"], ref.decouple_many(P)[1]))
    assert 1e-10 < worst < 1e-6, worst  # float32 rounding of the spline coefficients, nothing more


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_float32_cubic_table_c_export_is_bit_identical(float32_tables, tmp_path):
    from wrenchtab.export.c_export import check_export, export_c
    tbl = float32_tables["cubic"]
    res = export_c(tbl.path, tmp_path, table=tbl)
    assert res["dtype"] == "float32"
    check = check_export(tbl, tmp_path, n=300, seed=6, dtype="float32")
    assert check["ok"] and check["K_rel_max"] == 0.0 and check["K_pinv_rel_max"] == 0.0


def test_splines_never_read_the_nodes_where_the_mover_cannot_be(cubic_table):
    """A cubic axis's spline is solved through the valid nodes and a continuation of them: whatever a
    node where the mover cannot be holds, the coefficients are the same bit for bit."""
    from dataclasses import replace as dc_replace
    from wrenchtab.runtime.packed_table import pack
    from wrenchtab.tables.splines import fill_from_valid
    from wrenchtab.tables.tablefile import read_table
    data = read_table(cubic_table.path)
    assert 0 < (~data.valid).sum() < data.valid.size  # the fixture has both kinds of node
    garbage = np.array(data.K, copy=True)
    garbage[~data.valid] = 1e6 * np.random.default_rng(5).standard_normal(garbage[~data.valid].shape)
    a = pack(data).coefficients
    b = pack(dc_replace(data, K=garbage)).coefficients
    np.testing.assert_array_equal(a, b)
    # the continuation: linear between valid neighbours along the cubic axis, valid nodes untouched
    cubic = [d for d, o in enumerate(data.interpolation) if o == "cubic"]
    filled, n = fill_from_valid(garbage, data.valid, cubic, [name == "yaw" for name in data.axes])
    np.testing.assert_array_equal(filled[data.valid], data.K[data.valid])
    assert n >= (~data.valid).sum() * 0.5 and np.abs(filled).max() < 10 * np.abs(data.K[data.valid]).max()
