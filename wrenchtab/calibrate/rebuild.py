"""A table rebuilt from a calibrated mover: the spec the user names, with its mover replaced.

An array table is built for the ideal coil array (the paper's quadrant symmetry needs it); the
calibrated stator's coil positions and gains are applied at decoupling time
(``Table.set_coil_positions``, ``Table.set_coil_gains``). So the rebuilt table differs from the
nominal one by the calibrated magnets only.
"""
from pathlib import Path
import tomllib

from wrenchtab.base import toml_text
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import find_shipped_spec, load_spec


def rebuild_table(spec, mover_file, out_dir, jobs=1, progress=True):
    """Write ``out_dir``/table.toml (``spec``, a shipped name or a file, with the mover
    ``mover_file``) and build ``out_dir``/table.h5; returns their paths."""
    src = Path(spec) if Path(str(spec)).suffix.lower() == ".toml" else find_shipped_spec(str(spec))
    d = tomllib.loads(Path(src).read_text())
    out = Path(out_dir)
    d["mover"] = str(Path(mover_file).resolve())
    d["name"] = f"{d.get('name', 'table')}_calibrated"
    spec_path = out / "table.toml"
    spec_path.write_text(toml_text.dumps(d, [f"{src.name} with the calibrated mover (wrenchtab calibrate)"]))
    res = build(load_spec(spec_path), out / "table.h5", jobs=jobs, force=True, progress=progress)
    return {"table_spec": str(spec_path), "table": str(res["path"])}
