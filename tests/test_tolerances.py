"""A machine as built (``wrenchtab.physics.tolerances``) and the simulator flying it."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from wrenchtab.cli.main import main
from wrenchtab.errors import InputError
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.tolerances import PRESETS, Tolerances, perturb
from wrenchtab.physics.wrench_model import wrench_matrix
from wrenchtab.sim import TrajectoryBuilder, simulate


def test_a_drawn_machine_has_the_stated_spread_and_is_reproducible():
    mv, st = get_mover("halbach"), get_stator("magfloor")
    a = perturb(mv, st, "typical+thesis", seed=3)
    b = perturb(mv, st, "typical+thesis", seed=3)
    c = perturb(mv, st, "typical+thesis", seed=4)
    br = np.array([m.remanence for m in a.mover.magnets]) / np.array([m.remanence for m in mv.magnets])
    assert np.array_equal(br, [m.remanence for m in b.mover.magnets] / np.array([m.remanence for m in mv.magnets]))
    assert not np.array_equal(a.coil_gain, c.coil_gain)
    assert 0.007 < np.std(br - 1) < 0.013                       # 120 magnets at 1 %
    off = np.array([m.center for m in a.mover.magnets]) - np.array([m.center for m in mv.magnets])
    assert 0.7e-4 < off.std() < 1.3e-4
    dz = a.stator.coil_centers()[:, 2]
    assert np.abs(dz).max() < 0.002 + 5 * 5e-4 and dz.std() > 1e-3   # uniform +-2 mm plus 0.5 mm sd: 768 coils
    assert 0.008 < np.std(a.coil_gain - 1) < 0.012


def test_tolerance_input_is_checked():
    with pytest.raises(InputError, match="plant tolerances = 'tight'; expected one of"):
        perturb(get_mover("four_disc"), get_stator("proto64"), "tight")
    with pytest.raises(InputError, match=r"tolerances have unknown fields \['turns'\]"):
        perturb(get_mover("four_disc"), get_stator("proto64"), {"turns": 0.01})
    with pytest.raises(InputError, match="tolerance coil_z = -0.001"):
        Tolerances(coil_z=-0.001)
    assert set(PRESETS) == {"typical", "thesis-coil-heights", "typical+thesis", "magnet-tilt"}


def test_magnet_tilts_are_drawn_on_their_own_and_leave_the_other_draws_as_they_were():
    from wrenchtab.physics.tolerances import get_tolerances
    mv, st = get_mover("halbach"), get_stator("magfloor")
    base = get_tolerances("typical+thesis")
    plain = perturb(mv, st, base, seed=5)
    tilted = perturb(mv, st, {**base.describe(), "magnet_tilt": np.radians(1.0) / np.sqrt(2)}, seed=5)
    assert np.array_equal(plain.stator.coil_centers(), tilted.stator.coil_centers())
    assert np.array_equal(plain.coil_gain, tilted.coil_gain)
    assert all(np.array_equal(a.center, b.center) and a.remanence == b.remanence
               for a, b in zip(plain.mover.magnets, tilted.mover.magnets))
    ang = np.array([np.arccos(np.clip(a.magnetization_axis @ b.magnetization_axis, -1, 1))
                    for a, b in zip(mv.magnets, tilted.mover.magnets)])
    assert 0.8 < np.degrees(np.sqrt(np.mean(ang ** 2))) < 1.2      # 120 magnets at 1 deg rms
    assert all(np.array_equal(a.magnetization_axis, b.magnetization_axis)
               for a, b in zip(mv.magnets, plain.mover.magnets))


def test_the_plant_flies_the_built_machine_and_the_controller_the_nominal_table(tables, tmp_path):
    t = tables["four_disc"]
    tr = TrajectoryBuilder([0.01, 0.0, 0.025, 0, 0, 0.1]).hold(0.15).build()
    kw = dict(trajectory=tr, mover="four_disc", table=t, progress=False)
    nominal = simulate(**kw)
    same = simulate(**kw, plant_tolerances=Tolerances())
    np.testing.assert_array_equal(same.actual, nominal.actual)       # no tolerance: the nominal machine
    built = simulate(**kw, plant_tolerances="typical", tolerance_seed=1)
    assert built.summary["plant"]["tolerances"]["seed"] == 1
    assert not built.lost
    # the hover currents differ by about the machine's error (a few percent of the K columns)
    i0, i1 = nominal.currents[-20:].mean(axis=0), built.currents[-20:].mean(axis=0)
    rel = np.abs(i1 - i0).max() / np.abs(i0).max()
    assert 1e-3 < rel < 0.2
    # and the built machine's K is off the nominal one by the tolerances' size
    m = perturb(t.mover, t.stator, "typical", 1)
    pose = [0.01, 0.0, 0.025, 0, 0, 0.1]
    K0, coils = wrench_matrix(t.mover, t.stator, pose, return_coils=True)
    K1 = wrench_matrix(m.mover, m.stator, pose, coils=coils)  # the built stator's coil gains included
    assert 2e-3 < np.abs(K1 - K0).max() / np.abs(K0).max() < 0.1
    r = CliRunner().invoke(main, ["simulate", "--mover", "four_disc", "--table", str(t.path), "--trajectory",
                                  str(_csv(tmp_path)), "--plant-tolerances", "typical", "--tolerance-seed", "2",
                                  "--json", "-q"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["plant"]["tolerances"]["coil_gain"] == 0.01


def _csv(tmp_path):
    p = tmp_path / "hover.csv"
    p.write_text("t_s,x_mm,y_mm,z_mm\n0,10,0,25\n0.1,10,0,25\n")
    return p
