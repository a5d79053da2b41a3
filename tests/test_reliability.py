"""Nothing silently wrong: each defect of docs/reliability.md, held by a test that failed before
its fix (the table there names the test)."""
import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys
import types

from click.testing import CliRunner
import h5py
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict
from wrenchtab.tables.tablefile import file_digest

ROOT = Path(__file__).resolve().parent.parent
AX = lambda a, b, s, u: dict(start=a, stop=b, step=s, units=u)  # noqa: E731


def _spec(**extra):
    d = {"name": "r", "mover": "four_disc", "stator": "proto64",
         "axes": {"x": AX(0, 40, 20, "mm"), "y": AX(0, 40, 20, "mm"), "z": AX(20, 30, 10, "mm"),
                  "roll": AX(-10, 10, 10, "deg"), "pitch": AX(-10, 10, 10, "deg"), "yaw": AX(0, 90, 45, "deg")}}
    d.update(extra)
    return d


# --- the table file's integrity ------------------------------------------------------------------


def test_a_change_to_any_dataset_or_attribute_is_refused(tables, tmp_path):
    src = Path(tables["four_disc"].path)
    with h5py.File(src) as f:
        names = [f"axes/{a}" for a in f["axes"]] + ["K", "valid", "clearance", "coil_centers"]
        attrs = [k for k in f.attrs if k not in ("digest", "complete")]
    n = 0
    for name in names:  # one value of every dataset
        p = tmp_path / f"d_{n}.h5"
        shutil.copyfile(src, p)
        with h5py.File(p, "r+") as f:
            d = f[name]
            idx = (0,) * d.ndim
            d[idx] = d[idx] + (1 if d.dtype.kind in "ui" else 1e-9 * (1 + abs(float(d[idx]))))
        with pytest.raises(wrenchtab.TableError, match="fails its integrity check"):
            wrenchtab.load(p)
        n += 1
    for k in attrs:  # every root attribute
        p = tmp_path / f"a_{n}.h5"
        shutil.copyfile(src, p)
        with h5py.File(p, "r+") as f:
            v = f.attrs[k]
            f.attrs[k] = (v + 1) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else (str(v) + " ")
        with pytest.raises(wrenchtab.TableError, match="fails its integrity check|not a wrenchtab table|version"):
            wrenchtab.load(p)
        n += 1
    assert n == len(names) + len(attrs) >= 20


def test_a_later_read_of_K_is_checked(tmp_path):
    d = _spec()
    d["axes"]["yaw"] = dict(AX(0, 90, 22.5, "deg"), interpolation="cubic")
    p = tmp_path / "c.h5"
    build(spec_from_dict(d), p)
    tbl = wrenchtab.load(p)
    assert "cubic" in tbl.interpolation
    with h5py.File(p, "r+") as f:  # changed after the table was loaded
        f["K"][0, 0, 0, 0, 0, 0, 0, 0] += 1.0
    with pytest.raises(wrenchtab.TableError, match="K differs from the table that was loaded"):
        tbl.K


def test_a_table_records_its_field_maps_and_verify_refuses_other_maps(halbach_table):
    from wrenchtab.analysis import verify as V
    wm = wrenchtab.WrenchModel("halbach", "magfloor")
    mine = {"sha256": wm.field_map.meta["sha256"], "key": wm.field_map.meta["key"]}
    table = types.SimpleNamespace(info={"field_map": mine}, path="t.h5")
    V.check_field_map(table, wm)  # the same maps: fine
    table.info["field_map"] = dict(mine, sha256="0" * 64)
    with pytest.raises(wrenchtab.TableError, match="was built from field maps with digest 0000000000000000.*"
                                                   "--allow-other-map"):
        V.check_field_map(table, wm)
    V.check_field_map(table, wm, allow_other_map=True)


# --- caches and resumable parts ------------------------------------------------------------------


def test_field_map_cache_key_holds_the_code():
    from wrenchtab.physics.fieldmap import MapSettings, map_identity
    mover = wrenchtab.get_mover("halbach")
    ident = map_identity(mover, MapSettings(), 0.0865)
    assert ident["wrenchtab_version"] == wrenchtab.__version__ and len(ident["code"]) == 64


def test_parts_of_a_build_by_other_code_are_not_mixed_in(tmp_path, monkeypatch):
    from wrenchtab.tables import builder as B
    spec = spec_from_dict(_spec())
    out = tmp_path / "t.h5"

    class Stop(Exception):
        pass

    def progress(total, initial):
        class Bar:
            def update(self, k):
                raise Stop

            def close(self):
                pass
        return Bar()
    with pytest.raises(Stop):
        build(spec, out, chunk_size=8, progress=progress(0, 0))
    monkeypatch.setattr(B, "code_digest", lambda *pk: "another" * 9)
    with pytest.raises(wrenchtab.TableError, match=r"made from a different code .*use --force"):
        build(spec, out, resume=True)


def test_a_second_build_of_the_same_output_fails_naming_the_first(tmp_path):
    from wrenchtab.base.files import exclusive_lock
    spec = spec_from_dict(_spec())
    out = tmp_path / "t.h5"
    with exclusive_lock(Path(str(out) + ".lock")):  # as a running build holds it
        with pytest.raises(wrenchtab.TableError, match=rf"another build of .*t\.h5' is running \(process "
                                                       rf"{os.getpid()} on .* since "):
            build(spec, out)
    res = build(spec, out)  # released: builds, and leaves no lock behind
    assert res["n_poses"] == spec.n_poses and not Path(str(out) + ".lock").exists()


def test_kernel_caches_follow_a_changed_layout_constant(tmp_path):
    """Numba invalidates a cached kernel only when its own file changes; wrenchtab keys the cache by
    all kernel sources, so shifting the packed layout's slots (in another file than the kernel) still
    gives right results from a warm cache."""
    shutil.copytree(ROOT / "wrenchtab", tmp_path / "wrenchtab", ignore=shutil.ignore_patterns("__pycache__"))
    script = r"""
import numpy as np
from wrenchtab.base import jit
from wrenchtab.runtime.kernels import layout as L
from wrenchtab.runtime.kernels.pinv import pinv_rows
rng = np.random.default_rng(1)
K = rng.standard_normal((6, 16))
ints = np.zeros(L.I_HEADER, dtype=np.int64)
ints[L.I_NROWS] = 5
ints[L.I_ROWS:L.I_ROWS + 6] = [0, 1, 2, 3, 4, 5]
Kp = np.zeros(6 * 16)
status = pinv_rows(np.ascontiguousarray(K.ravel()), 16, ints, Kp, np.zeros(48 + 6 * 16))
err = np.abs(Kp.reshape(6, 16)[:5].T - np.linalg.pinv(K[:5])).max()
print(status, err, jit.KERNEL_CACHE)
"""
    env = dict(os.environ, PYTHONPATH=str(tmp_path), WRENCHTAB_CACHE=str(tmp_path / "cache"))
    run = lambda: subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True,
                                 cwd=tmp_path).stdout.split()
    s0, e0, dir0 = run()
    s1, e1, dir1 = run()  # from the cache
    layout = tmp_path / "wrenchtab" / "runtime" / "kernels" / "layout.py"
    text = layout.read_text()
    shifted = text.replace('INTS = SlotList("int")\n', 'INTS = SlotList("int")\nI_SPARE = INTS.add("SPARE", 3, "unused")\n')
    assert shifted != text
    layout.write_text(shifted)  # every I_* offset moves by 3; pinv.py itself is unchanged
    s2, e2, dir2 = run()
    assert s0 == s1 == s2 == "0" and max(map(float, (e0, e1, e2))) < 1e-12
    assert dir0 == dir1 != dir2


# --- memory safety and clear errors at the public entries ----------------------------------------


@pytest.mark.parametrize("poses, coils, match", [
    (np.zeros((0, 6)), np.zeros((1, 1, 3)), r"poses have shape \(0, 6\); expected \(n, 6\) with n >= 1"),
    (np.zeros((2, 5)), np.zeros((1, 1, 3)), r"poses have shape \(2, 5\)"),
    (np.zeros((3, 6)), np.zeros((2, 4, 3)), r"coil_xyz has shape \(2, 4, 3\); expected \(3 or 1"),
    (np.zeros((1, 6)), np.zeros((1, 0, 3)), r"coils >= 1"),
    (np.full((1, 6), np.nan), np.zeros((1, 1, 3)), r"pose 0 x = nan is not finite"),
    (np.zeros((1, 6)), np.full((1, 1, 3), np.inf), "NaN or infinite"),
    ("abc", np.zeros((1, 1, 3)), "expected an \\(n, 6\\) array of numbers"),
])
def test_compute_checks_its_arrays_before_the_kernel(poses, coils, match):
    wm = wrenchtab.WrenchModel("four_disc", "proto64")
    with pytest.raises(wrenchtab.WrenchtabError, match=match):
        wm.compute(poses, coils)


def test_decouple_into_refuses_buffers_the_kernel_would_overrun(tables):
    tbl = tables["four_disc"]
    buf, ibuf = tbl.buffers()
    buf[:6] = [0.0, 0.0, 0.025, 0, 0, 0]
    assert tbl.decouple_into(buf, ibuf) == 0
    for b, i in [(buf[:10], ibuf), (buf, ibuf[:3]), (buf.astype(np.float32), ibuf), (buf, ibuf.astype(np.int32)),
                 (buf[::2], ibuf), (list(buf), ibuf)]:
        with pytest.raises(wrenchtab.InputError, match=r"decouple_into\(buf, ibuf\) got .* expected writable"):
            tbl.decouple_into(b, i)


def test_the_functional_api_keeps_its_model():
    from wrenchtab.physics.wrench_model import cached_model
    a = cached_model("four_disc", "proto64")
    assert cached_model("four_disc", "proto64") is a
    assert cached_model("four_disc", "proto64", wrenchtab.FieldModel("nodes")) is not a


# --- visible behaviour ---------------------------------------------------------------------------


def test_clamping_is_visible(tables):
    tbl = tables["four_disc"]
    inside = tbl.decouple([0.0, 0.0, 0.025, 0.0, 0.0, 0.0], clamp=True)
    outside = tbl.decouple([0.0, 0.0, 0.040, 0.0, 0.0, 0.0], clamp=True)
    assert not inside.clamped and outside.clamped
    many = tbl.decouple_many(np.array([[0.0, 0.0, 0.025, 0, 0, 0], [0.0, 0.0, 0.04, 0, 0, 0]]), clamp=True)
    assert list(many["clamped"]) == [False, True]
    buf, ibuf = tbl.buffers()
    buf[:6] = [0.0, 0.0, 0.040, 0, 0, 0]
    ibuf[tbl.layout["clamp"]] = 1
    assert tbl.decouple_into(buf, ibuf) == 0 and ibuf[tbl.layout["clamped"]] == 1


def test_empty_slots_are_marked_and_never_land_on_the_last_coil(halbach_coil_table):
    tbl = halbach_coil_table
    d = tbl.decouple([0.0, 0.0381, 0.0192, 0.0, 0.0, 0.0])  # near the floor's middle row: fewer than 36 coils
    assert (~d.active).any() and np.all(d.coils[~d.active] == -1) and np.all(d.K[:, ~d.active] == 0)
    n = tbl.stator.n_coils
    i = d.stator_currents([0, 0, 64.7, 0, 0, 0], n)
    assert i.shape == (n,) and i[n - 1] == 0.0 and np.count_nonzero(i) <= d.active.sum()
    np.testing.assert_allclose(i[d.coils[d.active]], d.currents([0, 0, 64.7, 0, 0, 0])[d.active])


def test_poses_exactly_at_the_tables_edges_are_answered(tables):
    tbl = tables["four_disc"]
    z, r = tbl.axes["z"], tbl.axes["roll"]
    for zz in (z[0], z[-1], float(f"{z[0]:.6g}"), float(f"{z[-1]:.6g}")):
        for roll in (r[0], r[-1], math.radians(10.0), -math.radians(10.0)):
            tbl.decouple([0.01, 0.02, zz, roll, 0.0, 0.3])


# --- specs ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("extra, match", [
    ({"nmae": "x"}, r"unknown fields \['nmae'\]; expected some of \['name', 'kind'"),
    ({"model": {"field": "exact", "quadrature": [4, 4, 4]}}, r"\[model\] has unknown fields \['quadrature'\]"),
    ({"model": "map"}, r"model = 'map'; expected a table such as \[model\]"),
    ({"model": {"field": "map", "map": {"min_gap_m": 1e-3, "spacing": 1}}}, "map settings have unknown fields"),
    ({"name": "../outside"}, r"name = '\.\./outside'; expected letters, digits"),
    ({"array_size": True}, r"array_size = True; expected an integer"),
    ({"activation": {"side": 400}}, r"\[activation\] is a coil table's"),
])
def test_specs_refuse_what_they_do_not_read(extra, match):
    with pytest.raises(wrenchtab.TableError, match=match):
        spec_from_dict(_spec(**extra))


def test_a_spec_without_a_model_takes_the_librarys_default_and_reads_model_map():
    yaw = {"yaw": AX(0, 180, 90, "deg")}
    s = spec_from_dict(_spec(mover="halbach", stator="magfloor", array_size=6, axes={**_spec()["axes"], **yaw}))
    assert s.model.field == "auto" and s.model.resolve(s.mover).field == "map"
    m = spec_from_dict(_spec(mover="halbach", stator="magfloor", array_size=6, axes={**_spec()["axes"], **yaw},
                             model={"field": "map", "map": {"max_height_m": 0.004}}))
    assert m.model.map.max_height == 0.004


# --- the command line ----------------------------------------------------------------------------


@pytest.mark.parametrize("args, match", [
    (["verify", "{four_disc}", "--seed", "-1"], "-1 is not in the range x>=0"),
    (["plan", "--mover", "four_disc", "--seed", "-3", "--max-error", "0.01"], "-3 is not in the range x>=0"),
    (["simulate", "--experiment", "paper-four-yaw", "--mover", "four_disc", "--exact", "--seed", "-2"],
     "-2 is not in the range x>=0"),
    (["plan", "--mover", "four_disc", "--memory", "-5MiB"], "memory = '-5MiB'; expected a size of at least 1 byte"),
    (["plan", "--mover", "four_disc", "--memory", "0"], "memory = '0'; expected a size of at least 1 byte"),
    (["plan", "--mover", "four_disc", "--memory", "infMiB"], "memory = 'infMiB'; expected a size"),
    (["plan", "--mover", "four_disc", "--max-error", "0.01", "--latency-budget", "-1us"], "latency budget = '-1us'"),
    (["plan", "--mover", "four_disc", "--max-error", "0.01", "--latency-budget", "nanus"], "latency budget = 'nanus'"),
    (["simulate", "--experiment", "paper-four-translation", "--mover", "four_disc", "--exact", "--param", "stroke=nan"],
     "--param stroke = 'nan'; expected a finite number"),
    (["verify", "{four_disc}", "--plots", "{tmp}", "--at", "0.5,0,0,0"], r"--at z = 0\.5 m is outside the table's workspace"),
])
def test_cli_refuses_bad_values_with_a_message(tables, tmp_path, args, match):
    args = [a.format(four_disc=tables["four_disc"].path, tmp=tmp_path) for a in args]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and __import__("re").search(match, r.output), r.output


def test_verify_plots_a_coil_table_at_a_height_it_serves(halbach_coil_table, tmp_path):
    r = CliRunner().invoke(main, ["verify", halbach_coil_table.path, "--samples", "4", "--plots", str(tmp_path),
                                  "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output[r.output.index("{"):])
    assert len(rep["plots"]) == 4 and all(Path(p).stat().st_size > 1000 for p in rep["plots"])


def test_currents_name_what_they_expect_and_refuse_overflow(tables):
    d = tables["four_disc"].decouple([0.01, 0.02, 0.025, 0.0, 0.0, 0.3])
    with pytest.raises(wrenchtab.InputError, match=r"has 3 values; expected 6 finite values \(Fx, Fy, Fz, Tx, Ty, Tz; N, N m\)"):
        d.currents([0, 0, 9.71])
    with pytest.raises(wrenchtab.InputError, match="too large: its currents overflow"):
        d.currents([1e300, 0, 1e300, 0, 2e307, 1e300])  # found by the long property run
