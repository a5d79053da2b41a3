"""wrenchtab verify: its numbers against an independent re-computation, plots, errors."""
import json

from click.testing import CliRunner
import h5py
import numpy as np
import pytest

import wrenchtab
from wrenchtab.analysis import verify as V
from wrenchtab.cli.main import main
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    d = tmp_path_factory.mktemp("verify")
    ax = lambda a, b, s, u: dict(start=a, stop=b, step=s, units=u)
    spec = spec_from_dict({"name": "v", "mover": "four_disc", "stator": "proto64", "axes": {
        "x": ax(0.0, 40.0, 10.0, "mm"), "y": ax(0.0, 40.0, 10.0, "mm"), "z": ax(16.0, 30.0, 7.0, "mm"),
        "roll": ax(-10.0, 10.0, 10.0, "deg"), "pitch": ax(-10.0, 10.0, 10.0, "deg"),
        "yaw": ax(0.0, 90.0, 45.0, "deg")}})
    build(spec, d / "v.h5")
    return wrenchtab.load(d / "v.h5")


def test_report_agrees_with_an_independent_recomputation(table):
    rep = V.verify_table(table, samples=40, seed=3)
    assert rep == V.verify_table(table, samples=40, seed=3)  # same seed -> same report
    poses = V.sample_poses(table, 40, seed=3)
    wm = wrenchtab.WrenchModel("four_disc", "proto64")
    err, dec, cond, imax = [], [], [], []
    for p in poses:
        d = table.decouple(p)
        Kd = wm.wrench_matrix(p, d.coils)
        err.append(np.linalg.norm(d.K - Kd) / np.linalg.norm(Kd))
        dec.append(np.linalg.svd(Kd @ d.K_pinv - np.eye(6), compute_uv=False)[0])
        s = np.linalg.svd(Kd, compute_uv=False)
        cond.append(s[0] / s[-1])
        imax.append(np.abs(np.linalg.pinv(d.K) @ [0, 0, 0.99 * 9.80665, 0, 0, 0]).max())
    for key, ref in (("K_relative_error", err), ("decoupling_error", dec), ("condition_number", cond)):
        got = rep[key]["overall"] if key == "K_relative_error" else rep[key]
        assert got["median"] == pytest.approx(np.median(ref), rel=1e-9)
        assert got["max"] == pytest.approx(np.max(ref), rel=1e-9)
    assert rep["hover"]["max_abs_current_A"]["max"] == pytest.approx(max(imax), rel=1e-6)
    assert 1e-5 < rep["K_relative_error"]["overall"]["median"] < 0.2
    assert set(rep["K_relative_error"]["rows"]) == {"Fx", "Fy", "Fz", "Tx", "Ty", "Tz"}


def test_samples_cover_the_workspace_and_respect_the_region(table):
    poses = V.sample_poses(table, 300, seed=1)
    assert poses[:, 0].min() < -0.15 and poses[:, 0].max() > 0.15
    assert np.all(table.decouple_many(poses)["status"] == 0)
    box = V.parse_region("x=-0.05:0.05,z=0.025:0.03", table)
    p = V.sample_poses(table, 50, seed=1, box=box)
    assert p[:, 0].min() >= -0.05 and p[:, 0].max() <= 0.05 and p[:, 2].min() >= 0.025


def test_cli_verify_json_plots_and_gate(table, tmp_path):
    out = tmp_path / "plots"
    r = CliRunner().invoke(main, ["verify", table.path, "--samples", "30", "--seed", "2", "--json", "-q",
                                  "--plots", str(out), "--at", "0.025,0,0,0.3"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["passed"] and rep["samples"] == 30
    names = sorted(p.name for p in out.iterdir())
    assert names == ["four_disc_cond_map.png", "four_disc_error_histogram.png", "four_disc_error_map.png",
                     "four_disc_hover_max_A_map.png"]
    assert all((out / n).stat().st_size > 10_000 for n in names)
    r = CliRunner().invoke(main, ["verify", table.path, "--samples", "30", "--seed", "2", "-q",
                                  "--max-error", "1e-9"])
    assert r.exit_code == 1 and "FAILED: max K relative error" in r.output
    r = CliRunner().invoke(main, ["verify", table.path, "--samples", "20", "-q"])
    assert r.exit_code == 0 and "decoupling error K K+ - I, 2-norm of each block" in r.output
    assert "force from torque" in r.output and "N/(N m)" in r.output


@pytest.mark.parametrize("args, match", [
    (["--region", "x=1:2"], "outside the table's workspace"),
    (["--region", "q=0:1"], "region axis 'q'"),
    (["--region", "x0.1"], "expected AXIS=LO:HI"),
    (["--region", "x=0.1:-0.1"], "expected LO < HI"),
    (["--max-error", "-1"], "--max-error"),
])
def test_cli_verify_bad_input(table, args, match):
    r = CliRunner().invoke(main, ["verify", table.path, "--samples", "5", "-q", *args])
    assert r.exit_code == 2 and match in r.output and "Traceback" not in r.output


def test_verify_refuses_bad_files(table, tmp_path):
    r = CliRunner().invoke(main, ["verify", str(tmp_path / "nope.h5")])
    assert r.exit_code == 2 and "does not exist" in r.output
    bad = tmp_path / "nomover.h5"
    bad.write_bytes(open(table.path, "rb").read())
    with h5py.File(bad, "r+") as f:
        d = json.loads(f.attrs["description"])
        d["mover"]["magnets"] = []
        f.attrs["description"] = json.dumps(d)
    r = CliRunner().invoke(main, ["verify", str(bad), "--samples", "5"])
    assert r.exit_code == 2 and "fails its integrity check" in r.output  # the description is digested
    from wrenchtab.tables.tablefile import file_digest
    with h5py.File(bad, "r+") as f:  # a consistent file that describes an impossible mover
        f.attrs["digest"] = file_digest(f, {})
    r = CliRunner().invoke(main, ["verify", str(bad), "--samples", "5"])
    assert r.exit_code == 2 and "table mover" in r.output and "no magnets" in r.output
