"""The command line: machine-readable output and clean errors."""
import json

from click.testing import CliRunner
import numpy as np

import wrenchtab
from wrenchtab.cli.main import main


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_describe_json_has_the_agreed_fields():
    r = run("describe", "--mover", "four_disc", "--stator", "proto64", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    m = d["mover"]
    assert set(m) >= {"name", "mass_kg", "inertia_kg_m2", "controlled_rows", "yaw_period_rad", "magnets"}
    assert m["mass_kg"] == 0.99 and abs(m["yaw_period_rad"] - np.pi / 2) < 1e-15
    assert len(m["magnets"]) == 4
    mag = m["magnets"][0]
    assert set(mag) == {"shape", "center_m", "rotation", "diameter_m", "height_m", "remanence_T",
                        "magnetization_axis"}
    assert abs(np.hypot(*mag["center_m"][:2]) - 0.040) < 1e-12 and mag["diameter_m"] == 0.0508
    s = d["stator"]
    assert set(s) >= {"name", "pitch_m", "coil_centers_m", "coil"}
    assert len(s["coil_centers_m"]) == 64
    np.testing.assert_allclose(s["coil_centers_m"][0], [-0.2667, 0.2667, 0.0], atol=1e-15)  # row 0: largest y
    assert set(s["coil"]) == {"outer_width_m", "inner_width_m", "inner_corner_radius_m",
                              "outer_corner_radius_m", "height_m", "turns"}
    assert d["model"] == {"field": "exact", "nodes_per_face": None, "quadrature_order": [6, 4, 6]}
    r = run("describe", "--mover", "single_disc", "--json")
    d = json.loads(r.output)
    assert d["mover"]["yaw_period_rad"] is None and d["mover"]["controlled_rows"] == ["Fx", "Fy", "Fz", "Tx", "Ty"]
    r = run("describe", "--mover", "halbach", "--json")
    assert {m["shape"] for m in json.loads(r.output)["mover"]["magnets"]} == {"cuboid"}


def test_describe_text():
    r = run("describe", "--mover", "single_disc")
    assert r.exit_code == 0 and "single_disc" in r.output and "76.2 mm pitch" in r.output


def test_wrench_json_matches_library():
    pose = "0.01,0.0,0.02,0.0,0.05,0.3"
    r = run("wrench", "--mover", "four_disc", "--pose", pose, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    K = wrenchtab.wrench_matrix("four_disc", "proto64", [float(v) for v in pose.split(",")])
    assert d["pose"] == [0.01, 0.0, 0.02, 0.0, 0.05, 0.3]
    assert d["coils"] == wrenchtab.get_stator("proto64").active_coils(0.01, 0.0).tolist()
    np.testing.assert_array_equal(np.array(d["K"]), K)
    r = run("wrench", "--mover", "four_disc", "--pose", pose, "--coils", "0,63", "--json")
    assert json.loads(r.output)["coils"] == [0, 63] and np.shape(json.loads(r.output)["K"]) == (6, 2)


def test_cli_errors_are_one_line_not_tracebacks():
    r = run("wrench", "--mover", "nope", "--pose", "0,0,0.02,0,0,0")
    assert r.exit_code == 2 and "unknown mover 'nope'" in r.output and "Traceback" not in r.output
    r = run("wrench", "--mover", "four_disc", "--pose", "0,0,0.02")
    assert r.exit_code == 2 and "expected 6" in r.output
    r = run("wrench", "--mover", "four_disc", "--pose", "0,0,0.02,0,0,0", "--coils", "99")
    assert r.exit_code == 2 and "coil index 99" in r.output
    r = run("wrench", "--mover", "four_disc", "--pose", "0,0,0.001,0,0,0")
    assert r.exit_code == 2 and "below the coil top" in r.output
