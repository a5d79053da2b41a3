"""Table builds: specs, determinism across chunking/jobs/backends, resumption, file checks."""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from click.testing import CliRunner
import h5py
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import load_spec, spec_from_dict
from wrenchtab.tables.tablefile import describe_file


REPO = Path(__file__).resolve().parent.parent


def _axis(name, start, stop, step, units):
    return f'[axes.{name}]\nstart = {start}\nstop = {stop}\nstep = {step}\nunits = "{units}"\n'


def small_spec(tmp_path, name="small", mover="four_disc", z=(16.0, 20.0, 4.0), pitch=(0.0, 0.0, 1.0),
               xy_step=20.0, extra=""):
    axes = (_axis("x", 0.0, 40.0, xy_step, "mm") + _axis("y", 0.0, 40.0, xy_step, "mm")
            + _axis("z", *z, "mm") + _axis("roll", -10.0, 10.0, 10.0, "deg") + _axis("pitch", *pitch, "deg"))
    if mover == "four_disc":
        axes += _axis("yaw", 0.0, 90.0, 45.0, "deg")
    text = f'name = "{name}"\nmover = "{mover}"\nstator = "proto64"\n{extra}\n{axes}'
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


@pytest.fixture(autouse=True)
def fixed_clock(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1765000000")


def test_shipped_paper_specs_are_the_papers_table_3():
    s = load_spec(REPO / "tables" / "single_disc_paper.toml")
    f = load_spec(REPO / "tables" / "four_disc_paper.toml")
    assert s.n_poses == 23_814 and s.shape == (21, 21, 6, 3, 3)
    assert f.n_poses == 222_264 and f.shape == (21, 21, 8, 3, 3, 7)
    np.testing.assert_allclose(s.axes[2].values, np.arange(26.35, 36.36, 2.0) * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(f.axes[5].values, np.radians(np.arange(0, 91, 15)), rtol=1e-12)
    assert [a.units for a in f.axes] == ["m", "m", "m", "rad", "rad", "rad"]
    # the default specs reach one z step below the paper's lowest node, where its experiments fly
    s2, f2 = load_spec(REPO / "tables" / "single_disc.toml"), load_spec(REPO / "tables" / "four_disc.toml")
    assert f2.axes[2].values[0] == pytest.approx(0.014) and f2.shape == (21, 21, 9, 3, 3, 7)
    assert s2.axes[2].values[0] == pytest.approx(0.02435) and s2.shape == (21, 21, 7, 3, 3)


def test_the_shipped_fleet_spec_is_halbach_widened_on_the_same_grid():
    """tables/halbach_fleet.toml: halbach.toml with x, y out to 288 mm (docs/fleet.md, Reach) on the
    same nodes, so every node of the shipped table is a node of the fleet table."""
    h, f = load_spec(REPO / "tables" / "halbach.toml"), load_spec(REPO / "tables" / "halbach_fleet.toml")
    assert (f.kind, f.mover.name, f.stator.name, f.dtype, f.activation, f.model) == \
        (h.kind, h.mover.name, h.stator.name, h.dtype, h.activation, h.model)
    for a, b in zip(h.axes, f.axes):
        if a.name in ("x", "y"):
            assert b.values[-1] == pytest.approx(0.288) and b.size == 121
            np.testing.assert_allclose(b.values[:a.size], a.values, rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(a.values, b.values)


def test_entries_equal_wrench_matrix_at_grid_poses(tmp_path):
    spec = load_spec(small_spec(tmp_path, pitch=(-10.0, 10.0, 10.0)))  # roll = pitch axes: mirror
    src = spec.grid_sources
    assert src.mirror and src.n_mirrored > 0 and src.n_yaw_copies > 0
    out = tmp_path / "t.h5"
    build(spec, out)
    wm = wrenchtab.WrenchModel("four_disc", "proto64")
    with h5py.File(out, "r") as f:
        K = f["K"][...]
        valid = f["valid"][...]
        axes = [f["axes"][a][...] for a in json.loads(f.attrs["axes"])]
        assert json.loads(f.attrs["computed_poses"]) == spec.n_computed
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)
    Kf = K.reshape(-1, 6, 16)
    central = wm.stator.active_coils(0.0, 0.0)  # the table's columns: the array centred at the origin
    computed = src.computed
    checked = [0, 0]
    for i in range(len(grid)):
        pose = grid[i].copy()
        if not valid.ravel()[i]:  # the public function refuses impossible poses
            continue
        if computed[i]:
            if i % 3 == 0:
                np.testing.assert_array_equal(Kf[i], wm.wrench_matrix(pose, central))
                checked[0] += 1
        else:
            # copied from the yaw = 0 slice (yaw = one period) or from the x <-> y mirror image:
            # the same physical configuration, equal to the direct computation up to rounding
            np.testing.assert_allclose(Kf[i], wm.wrench_matrix(pose, central), rtol=0,
                                       atol=1e-13 * np.abs(Kf[i]).max())
            checked[1] += 1
    assert checked[0] > 30 and checked[1] > 100
    # impossible poses are computed (finite, no NaN) and marked
    assert 0 < (valid == 0).sum() < valid.size and np.all(np.isfinite(K))
    clear = wm.mover.lowest_points(grid)
    np.testing.assert_array_equal(valid.ravel(), clear >= 0)


def test_bitwise_identical_across_chunks_jobs_and_backends(tmp_path):
    spec = load_spec(small_spec(tmp_path))
    files = []
    for k, kw in enumerate([dict(chunk_size=256), dict(chunk_size=5), dict(jobs=2, chunk_size=7),
                            dict(jobs=2, backend="threads", chunk_size=11),
                            dict(jobs=2, backend="dask", chunk_size=13)]):
        out = tmp_path / f"t{k}.h5"
        build(spec, out, **kw)
        files.append(out.read_bytes())
    assert all(f == files[0] for f in files[1:])


def test_float32_tables(tmp_path):
    spec = load_spec(small_spec(tmp_path), dtype="float32")
    build(spec, tmp_path / "f32.h5")
    build(load_spec(small_spec(tmp_path)), tmp_path / "f64.h5")
    with h5py.File(tmp_path / "f32.h5") as a, h5py.File(tmp_path / "f64.h5") as b:
        assert a["K"].dtype == np.float32
        np.testing.assert_array_equal(a["K"][...], b["K"][...].astype(np.float32))


def _default_sigint():
    """A child that gets Ctrl-C as a terminal gives it: a harness that runs the tests in the
    background (a non-interactive shell's ``cmd &``) passes SIGINT on as *ignored*, and Python then
    installs no KeyboardInterrupt handler, so the build would run to the end (exit 0)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run_build(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "wrenchtab.cli.main", "build", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_default_sigint, **kw)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_build_resumes_to_the_same_file(tmp_path, sig):
    path = small_spec(tmp_path, z=(16.0, 28.0, 4.0), pitch=(-10.0, 10.0, 10.0))  # 1296 poses
    ref = tmp_path / "ref.h5"
    build(load_spec(path), ref)
    out = tmp_path / "int.h5"
    parts = Path(str(out) + ".parts")
    env = dict(os.environ, SOURCE_DATE_EPOCH="1765000000")
    proc = _run_build(["--spec", str(path), "--out", str(out), "--chunk-size", "16", "-q"], env=env)
    deadline = time.time() + 120
    while len(list(parts.glob("chunk_*.npy"))) < 5 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "build finished before it could be interrupted"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and b"--resume" in err
    assert not out.exists()  # never a half-written file at the output path
    n_before = len(list(parts.glob("chunk_*.npy")))
    n_chunks = -(-load_spec(path).n_computed // 16)
    assert 0 < n_before < n_chunks
    r = CliRunner().invoke(main, ["build", "--spec", str(path), "--out", str(out)])
    assert r.exit_code == 2 and "--resume" in r.output
    res = build(load_spec(path), out, resume=True)
    assert res["computed_poses"] <= load_spec(path).n_computed - 16 * (n_before - 1)
    assert out.read_bytes() == ref.read_bytes()
    assert not parts.exists()


def test_resume_recomputes_a_damaged_chunk(tmp_path):
    path = small_spec(tmp_path)
    spec = load_spec(path)
    ref = tmp_path / "ref.h5"
    build(spec, ref)
    out = tmp_path / "o.h5"
    parts = Path(str(out) + ".parts")

    class Stop(Exception):
        pass

    def progress(total, initial):
        class Bar:
            n = 0

            def update(self, k):
                Bar.n += 1
                if Bar.n == 3:
                    raise Stop

            def close(self):
                pass
        return Bar()

    with pytest.raises(Stop):
        build(spec, out, chunk_size=20, progress=progress(0, 0))
    chunks = sorted(parts.glob("chunk_*.npy"))
    assert len(chunks) == 3
    chunks[1].write_bytes(chunks[1].read_bytes()[:100])  # truncated part
    res = build(spec, out, resume=True)
    assert spec.n_computed == 108  # 162 grid poses, the yaw = 90 deg third copied from yaw = 0
    assert res["computed_poses"] == 108 - 40
    assert out.read_bytes() == ref.read_bytes()


def test_truncated_and_corrupted_files_are_refused(tmp_path):
    out = tmp_path / "t.h5"
    build(load_spec(small_spec(tmp_path)), out)
    data = out.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 2])
    for p, match in [(trunc, "truncated or corrupt"), (tmp_path / "none.h5", "does not exist")]:
        with pytest.raises(wrenchtab.TableError, match=match):
            describe_file(p)
        r = CliRunner().invoke(main, ["info", str(p)])
        assert r.exit_code == 2 and match in r.output
    bad = tmp_path / "bad.h5"
    with h5py.File(out) as f:
        off = f["K"].id.get_offset()
    b = bytearray(data)
    b[off + 800] ^= 0xFF
    bad.write_bytes(bytes(b))
    with pytest.raises(wrenchtab.TableError, match="fails its integrity check"):
        describe_file(bad)
    r = CliRunner().invoke(main, ["info", str(bad)])
    assert r.exit_code == 2 and "rebuild it" in r.output
    for attr, val, match in [("format_version", 4, "version 4.*upgrade wrenchtab"),
                             ("format_version", 2, "version 2.*rebuild it"),
                             ("complete", False, "incomplete"), ("format", "other", "not a wrenchtab table")]:
        p = tmp_path / f"{attr}.h5"
        p.write_bytes(data)
        with h5py.File(p, "r+") as f:
            f.attrs[attr] = val
        with pytest.raises(wrenchtab.TableError, match=match):
            describe_file(p)


def test_info_reports_what_the_file_is(tmp_path):
    out = tmp_path / "t.h5"
    build(load_spec(small_spec(tmp_path)), out)
    r = CliRunner().invoke(main, ["info", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["complete"] and d["checksum"] == "ok" and d["n_poses"] == 162
    assert d["shape"] == [3, 3, 2, 3, 1, 3, 6, 16] and d["axes"]["yaw"]["units"] == "rad"
    assert d["n_invalid"] == 18 and d["created"] == "2025-12-06T05:46:40+00:00"
    assert d["description"]["mover"]["name"] == "four_disc" and d["spec"]["name"] == "small"
    r = CliRunner().invoke(main, ["info", str(out)])
    assert "checksum ok" in r.output and "18 poses physically impossible" in r.output


def test_existing_output_is_kept_without_force(tmp_path):
    path = small_spec(tmp_path)
    out = tmp_path / "t.h5"
    r = CliRunner().invoke(main, ["build", "--spec", str(path), "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    before = out.read_bytes()
    r = CliRunner().invoke(main, ["build", "--spec", str(path), "--out", str(out)])
    assert r.exit_code == 2 and "exists; use --force" in r.output
    r = CliRunner().invoke(main, ["build", "--spec", str(path), "--out", str(out), "--resume"])
    assert r.exit_code == 0 and "already complete" in r.output
    r = CliRunner().invoke(main, ["build", "--spec", str(path), "--out", str(out), "--force", "-q"])
    assert r.exit_code == 0 and out.read_bytes() == before


def test_bad_specs_and_paths_fail_before_any_work(tmp_path):
    def err(*args):
        r = CliRunner().invoke(main, ["build", *args])
        assert r.exit_code == 2, r.output
        return r.output

    p = small_spec(tmp_path, name="badmover")
    p.write_text(p.read_text().replace('mover = "four_disc"', 'mover = "nope"'))
    assert "unknown mover 'nope'" in err("--spec", str(p))
    p = small_spec(tmp_path, name="noz")
    p.write_text(p.read_text().replace("[axes.z]", "[axes.zz]"))
    assert "missing axes ['z']" in err("--spec", str(p))
    p = small_spec(tmp_path, name="incons", z=(16.0, 21.0, 2.0))
    assert "not a whole number" in err("--spec", str(p))
    p = small_spec(tmp_path, name="units")
    p.write_text(p.read_text().replace('units = "deg"', 'units = "grad"', 1))
    assert "units = 'grad'" in err("--spec", str(p))
    p = small_spec(tmp_path, name="yaw")
    p.write_text(p.read_text().replace("stop = 90.0", "stop = 180.0"))
    assert "one symmetry period" in err("--spec", str(p))
    p = small_spec(tmp_path, name="sd", mover="single_disc", z=(26.35, 30.35, 2.0))
    p.write_text(p.read_text() + '[axes.yaw]\nstart = 0.0\nstop = 1.0\nstep = 1.0\nunits = "rad"\n')
    assert "has no yaw axis" in err("--spec", str(p))
    assert "does not exist" in err("--spec", str(tmp_path / "missing.toml"))
    assert "no shipped table spec for mover 'nope'" in err("--mover", "nope")
    assert "exactly one of" in err()
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if not os.access(ro, os.W_OK):  # root ignores permissions; use an impossible path then
            assert "cannot write" in err("--spec", str(small_spec(tmp_path)), "--out", str(ro / "t.h5"))
        (tmp_path / "afile").write_text("x")
        assert "cannot write" in err("--spec", str(small_spec(tmp_path)), "--out", str(tmp_path / "afile" / "t.h5"))
    finally:
        ro.chmod(0o700)


def test_spec_validation_in_python():
    with pytest.raises(wrenchtab.TableError, match="has no field 'axes'"):
        spec_from_dict({"name": "x", "mover": "four_disc", "stator": "proto64"})
