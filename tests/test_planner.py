"""The grid planner: its 1-D interpolants are the runtime's, its prediction holds on a built
table, and its CLI writes a spec that builds; bad budgets and unreachable targets are errors."""
import json

from click.testing import CliRunner
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

import wrenchtab
from wrenchtab.analysis import planner as PL
from wrenchtab.analysis.verify import evaluate
from wrenchtab.cli.main import main
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import load_spec, spec_from_dict


COUNTS = {("x", "y"): (5, 9), ("z",): (3, 5), ("roll", "pitch"): (3, 5)}


def _template(tmp_path):
    spec = load_spec("tables/single_disc.toml")
    d = json.loads(spec.canonical())
    d["model"]["quadrature_order"] = [2, 2, 2]  # fast; the planner's logic is under test, not the physics
    d["name"] = "template"
    p = tmp_path / "template.toml"
    p.write_text(PL.to_toml(d, ["test template"]))
    return load_spec(p)


@pytest.mark.parametrize("order, periodic", [("linear", False), ("cubic", False), ("cubic", True)])
def test_one_dimensional_interpolants_are_the_runtimes(order, periodic):
    rng = np.random.default_rng(1)
    nodes = np.linspace(0.0, 1.0, 7)
    values = rng.standard_normal((7, 3))
    if periodic:
        values[-1] = values[0]
    for v in rng.uniform(0, 1, 20):
        got = PL._interp_along(values, nodes, v, order, periodic)
        if order == "linear":
            want = [np.interp(v, nodes, values[:, k]) for k in range(3)]
        else:
            want = CubicSpline(nodes, values, bc_type="periodic" if periodic else "not-a-knot")(v)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def test_prediction_holds_on_the_built_table(tmp_path):
    spec = _template(tmp_path)
    m = PL.measure(spec, samples=60, seed=2, counts=COUNTS)
    assert {g: len(o) for g, o in m.options.items()} == {("x", "y"): 4, ("z",): 4, ("roll", "pitch"): 4}
    checked = 0
    for orders in (("linear",), ("linear", "cubic")):
        cand = PL.search(m, memory_bytes=2 ** 20, orders=orders)[0]
        d = PL.spec_dict(spec, cand, f"planned_{len(orders)}")
        planned = spec_from_dict(json.loads(json.dumps(d)), "planned")
        assert planned.interpolation == tuple(cand.choice[g].order for a in planned.axes
                                               for g in cand.choice if a.name in g)
        out = tmp_path / f"{planned.name}.h5"
        build(planned, out)
        tbl = wrenchtab.load(out)
        assert tbl.packed.coefficients.nbytes == cand.memory_bytes
        _, metrics, _ = evaluate(tbl, samples=300, seed=3)
        measured = float(np.median(metrics["error"]))
        assert 0.5 <= measured / cand.median <= 2.0, (orders, measured, cand.median)
        checked += 1
    assert checked == 2


def test_search_respects_budgets_and_orders(tmp_path):
    spec = _template(tmp_path)
    m = PL.measure(spec, samples=30, seed=4, counts=COUNTS)
    lin = PL.search(m, memory_bytes=2 ** 20, orders=("linear",))
    assert lin and all(o.order == "linear" for c in lin for o in c.choice.values())
    assert all(c.memory_bytes <= 2 ** 20 for c in lin)
    assert [c.median for c in lin] == sorted(c.median for c in lin)  # least error first
    few = PL.search(m, max_corners=32)
    assert few and all(c.corners <= 32 for c in few)
    target = PL.search(m, median_error=lin[0].median * 1.5)
    assert [c.memory_bytes for c in target] == sorted(c.memory_bytes for c in target)  # least memory first


def test_cli_plan_writes_a_spec_and_refuses_what_it_cannot_meet(tmp_path):
    _template(tmp_path)
    out = tmp_path / "planned.toml"
    r = CliRunner().invoke(main, ["plan", "--spec", str(tmp_path / "template.toml"), "--memory", "1MiB",
                                  "--samples", "20", "--out", str(out), "--json"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output[r.output.index("{"):])
    planned = load_spec(out)
    assert planned.name == "single_disc_planned" and planned.source["model"]["quadrature_order"] == [2, 2, 2]
    assert rep["memory_bytes"] <= 2 ** 20 and rep["predicted_K_relative_error"]["median"] > 0
    bad = CliRunner().invoke(main, ["plan", "--spec", str(tmp_path / "template.toml"), "--memory", "lots"])
    assert bad.exit_code == 2 and "memory = 'lots'; expected a size of at least 1 byte such as 160MiB" in bad.output
    bad = CliRunner().invoke(main, ["plan", "--spec", str(tmp_path / "template.toml"), "--max-error", "1e-12",
                                    "--memory", "1MiB", "--samples", "20"])
    assert bad.exit_code == 2 and "no grid meets" in bad.output and "the best is median" in bad.output
    bad = CliRunner().invoke(main, ["plan", "--spec", str(tmp_path / "template.toml")])
    assert bad.exit_code == 2 and "give an error target" in bad.output


def test_coil_table_samples_are_the_active_coils_wrenches():
    """For a coil table the planner measures each active coil at its own first-quadrant
    coil-frame pose. The quarter turn and the sign it undoes leave each coil's force and torque
    magnitudes alone, so these equal, slot by slot, those of the direct model's K for the same
    mover poses over the stator (an independent route: the world-frame model, coils at their
    stator positions)."""
    spec = spec_from_dict({"name": "plan_coil", "kind": "coil", "mover": "halbach", "stator": "magfloor",
                           "activation": {"side": 406.4, "units": "mm", "slots": 36},
                           "model": {"field": "exact", "quadrature_order": [1, 1, 1]},
                           "axes": {"x": _ax(0.0, 210.0, 30.0), "y": _ax(0.0, 210.0, 30.0),
                                    "z": _ax(-31.0, -14.0, 8.5), "roll": _ax(-2.2, 2.2, 2.2, "deg"),
                                    "pitch": _ax(-2.2, 2.2, 2.2, "deg"), "yaw": _ax(0.0, 90.0, 30.0, "deg")}})
    rng = np.random.default_rng(5)
    poses, points, owner, slot = PL.coil_samples(spec, 3, rng)
    wm = wrenchtab.WrenchModel(spec.mover, spec.stator, spec.model)
    m = PL.measure(spec, samples=3, seed=5, counts={("x", "y"): (8,), ("z",): (3,), ("roll", "pitch"): (3,),
                                                    ("yaw",): (4,)})
    np.testing.assert_array_equal(m.poses, poses)
    centers = spec.stator.ideal_coil_centers()
    checked = 0
    for p, pose in enumerate(poses):
        R = Rotation.from_euler("XYZ", pose[3:6]).as_matrix()
        c = (centers - pose[:3]) @ R
        act = np.flatnonzero((np.abs(c[:, 0]) <= 0.2032) & (np.abs(c[:, 1]) <= 0.2032))
        want = wm.compute(pose[None], centers[act][None])[0]  # (6, n active)
        got = m.K[p].reshape(-1, 6)
        assert len(act) == np.count_nonzero(owner == p) and np.all(got[len(act):] == 0)
        for s in range(len(act)):
            for rows in (slice(0, 3), slice(3, 6)):
                assert np.linalg.norm(got[s, rows]) == pytest.approx(np.linalg.norm(want[rows, s]), rel=1e-9, abs=1e-15)
                checked += 1
    assert checked >= 3 * 2 * 9
    c = PL.search(m, memory_bytes=2 ** 30)[0]
    planned = spec_from_dict(json.loads(json.dumps(PL.spec_dict(spec, c, "planned_coil"))), "planned")
    assert planned.kind == "coil" and planned.activation == spec.activation


def _ax(a, b, st, units="mm"):
    return dict(start=a, stop=b, step=st, units=units)


def test_a_planned_coil_spec_is_written_whole():
    """A coil table's spec (kind, the activation square, a field-map model with its nested settings)
    written by the planner's TOML writer loads back to the same canonical spec."""
    spec = load_spec("tables/halbach.toml")
    d = json.loads(spec.canonical())
    back = spec_from_dict(__import__("tomllib").loads(PL.to_toml(d, ["round trip"])), "written")
    assert back.kind == "coil"
    assert back.canonical() == spec.canonical()
