"""Tables the runtime benchmarks use: the built full tables, or small ones for --quick."""
from pathlib import Path
import tempfile

from wrenchtab.runtime.table import load
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict


REPO = Path(__file__).resolve().parent.parent


def _small_spec(mover):
    ax = lambda a, b, s, u: dict(start=a, stop=b, step=s, units=u)
    axes = {"x": ax(0.0, 40.0, 10.0, "mm"), "y": ax(0.0, 40.0, 10.0, "mm"),
            "roll": ax(-10.0, 10.0, 10.0, "deg"), "pitch": ax(-10.0, 10.0, 10.0, "deg")}
    if mover == "four_disc":
        axes["z"] = ax(16.0, 30.0, 7.0, "mm")
        axes["yaw"] = ax(0.0, 90.0, 45.0, "deg")
    else:
        axes["z"] = ax(26.35, 36.35, 5.0, "mm")
    return spec_from_dict({"name": f"{mover}_small", "mover": mover, "stator": "proto64", "axes": axes})


def get_table(mover, quick):
    """(Table, description) -- the full built table unless quick (then a small one is built)."""
    if not quick:
        path = REPO / "tables" / f"{mover}.h5"
        if not path.exists():
            raise SystemExit(f"{path} is missing: build it first with `wrenchtab build --mover {mover}`")
        return load(path), f"{path.name} (full table)"
    tmp = Path(tempfile.mkdtemp(prefix="wrenchtab-bench-"))
    out = tmp / f"{mover}_small.h5"
    build(_small_spec(mover), out)
    return load(out), "small test table (--quick)"


def tiny_coil_table():
    """A tiny coil-frame table of the Halbach mover on the MagFloor (36 slots, the direct model at a
    coarse quadrature), built in a temporary folder: for --quick runs of the coil-table sections."""
    ax = lambda a, b, st, u: dict(start=a, stop=b, step=st, units=u)  # noqa: E731
    spec = spec_from_dict({"name": "coil_tiny", "kind": "coil", "mover": "halbach", "stator": "magfloor",
                           "activation": {"side": 406.4, "units": "mm", "slots": 36},
                           "model": {"field": "exact", "quadrature_order": [1, 1, 1]},
                           "axes": {"x": ax(0.0, 210.0, 70.0, "mm"), "y": ax(0.0, 210.0, 70.0, "mm"),
                                    "z": ax(-31.0, -14.0, 8.5, "mm"), "roll": ax(-2.0, 2.0, 2.0, "deg"),
                                    "pitch": ax(-2.0, 2.0, 2.0, "deg"), "yaw": ax(0.0, 90.0, 45.0, "deg")}})
    out = Path(tempfile.mkdtemp(prefix="wrenchtab-bench-")) / "coil_tiny.h5"
    build(spec, out, progress=False)
    return load(out)
