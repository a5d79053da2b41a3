import numpy as np
import pytest

import wrenchtab
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def _axes(z, yaw):
    ax = {"x": dict(start=0.0, stop=40.0, step=10.0, units="mm"),
          "y": dict(start=0.0, stop=40.0, step=10.0, units="mm"),
          "z": dict(start=z[0], stop=z[1], step=z[2], units="mm"),
          "roll": dict(start=-10.0, stop=10.0, step=10.0, units="deg"),
          "pitch": dict(start=-10.0, stop=10.0, step=10.0, units="deg")}
    if yaw:
        ax["yaw"] = dict(start=0.0, stop=90.0, step=45.0, units="deg")
    return ax


@pytest.fixture(scope="session")
def tables(tmp_path_factory):
    """Small proto64 tables for both movers (coarse grids: the runtime tests check the algorithm)."""
    d = tmp_path_factory.mktemp("tables")
    out = {}
    for mover, z, yaw in (("four_disc", (20.0, 30.0, 5.0), True), ("single_disc", (26.35, 36.35, 5.0), False)):
        spec = spec_from_dict({"name": mover, "mover": mover, "stator": "proto64", "axes": _axes(z, yaw)})
        build(spec, d / f"{mover}.h5")
        out[mover] = wrenchtab.load(d / f"{mover}.h5")
    return out


@pytest.fixture(scope="session")
def halbach_table(tmp_path_factory):
    """A tiny 6 x 6 Halbach table on the MagFloor (36 active coils; a coarse quadrature, since the
    runtime tests check the algorithm, not the physics)."""
    d = tmp_path_factory.mktemp("halbach")
    ax = lambda a, b, st, u: dict(start=a, stop=b, step=st, units=u)
    spec = spec_from_dict({"name": "halbach_tiny", "mover": "halbach", "stator": "magfloor", "array_size": 6,
                           "model": {"field": "exact", "quadrature_order": [1, 1, 1]},
                           "axes": {"x": ax(0.0, 40.0, 20.0, "mm"), "y": ax(0.0, 40.0, 20.0, "mm"),
                                    "z": ax(20.0, 26.0, 6.0, "mm"), "roll": ax(-1.0, 1.0, 2.0, "deg"),
                                    "pitch": ax(-1.0, 1.0, 2.0, "deg"), "yaw": ax(0.0, 180.0, 90.0, "deg")}})
    build(spec, d / "halbach_tiny.h5")
    return wrenchtab.load(d / "halbach_tiny.h5")


def _tiny_halbach_coil_table(tmp_path_factory, name, xy_stop, xy_step):
    """A tiny coil-frame table of the Halbach mover on the MagFloor, x and y from 0 to ``xy_stop`` mm
    (the direct model with a coarse quadrature: its tests check the runtime, not the physics)."""
    d = tmp_path_factory.mktemp(name)
    ax = lambda a, b, st, u: dict(start=a, stop=b, step=st, units=u)
    spec = spec_from_dict({"name": name, "kind": "coil", "mover": "halbach", "stator": "magfloor",
                           "activation": {"side": 406.4, "units": "mm", "slots": 36},
                           "model": {"field": "exact", "quadrature_order": [1, 1, 1]},
                           "axes": {"x": ax(0.0, xy_stop, xy_step, "mm"), "y": ax(0.0, xy_stop, xy_step, "mm"),
                                    "z": ax(-31.0, -14.0, 8.5, "mm"), "roll": ax(-2.0, 2.0, 2.0, "deg"),
                                    "pitch": ax(-2.0, 2.0, 2.0, "deg"), "yaw": ax(0.0, 90.0, 45.0, "deg")}})
    build(spec, d / f"{name}.h5")
    return wrenchtab.load(d / f"{name}.h5")


@pytest.fixture(scope="session")
def halbach_coil_table(tmp_path_factory):
    """36 slots, x and y 0-210 mm: the tests that use it check the runtime and the export."""
    return _tiny_halbach_coil_table(tmp_path_factory, "coil_small", 210.0, 70.0)


@pytest.fixture(scope="session")
def wide_coil_table(tmp_path_factory):
    """x and y 0-300 mm: a reach beyond the 406.4 mm activation square (the fleet's links)."""
    return _tiny_halbach_coil_table(tmp_path_factory, "coil_wide", 300.0, 60.0)
