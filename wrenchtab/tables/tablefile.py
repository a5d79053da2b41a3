"""The table file, HDF5 format ``wrenchtab-table`` version 1 (documented in docs/table-format.md).

Writing is deterministic: the same spec gives the same bytes however the build was chunked or
run (set ``SOURCE_DATE_EPOCH`` to fix the creation time as well). Reading verifies the format,
the version, the completion mark and the checksums, and says what to do when one fails.
"""
from dataclasses import dataclass
import datetime
import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

from wrenchtab.base.version import __version__
from wrenchtab.errors import TableError
from wrenchtab.physics.mover import ROW_NAMES


FORMAT = "wrenchtab-table"
FORMAT_VERSION = 2        # what this wrenchtab writes when an axis is not linear
READ_VERSIONS = (1, 2)    # 1: every axis linear (no ``interpolation`` attribute)
ROW_UNITS = ("N/A", "N/A", "N/A", "N m/A", "N m/A", "N m/A")


def creation_time():
    """ISO 8601 with zone; ``SOURCE_DATE_EPOCH`` (reproducible builds) overrides the clock."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is not None:
        t = datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc)
    else:
        t = datetime.datetime.now(datetime.timezone.utc)
    return t.isoformat(timespec="seconds")


def sha256_of(data):
    """sha256 of an array's values (an in-memory array, or an HDF5 dataset read one first-axis
    slab at a time) as little-endian C-order bytes: the checksum the file stores."""
    h = hashlib.sha256()
    le = data.dtype.newbyteorder("<")
    if isinstance(data, np.ndarray):
        h.update(memoryview(np.ascontiguousarray(data, dtype=le)).cast("B"))
    else:
        for i in range(data.shape[0]):
            h.update(np.ascontiguousarray(data[i], dtype=le).tobytes())
    return h.hexdigest()


def write_table(path, spec, description, blocks, clearance_of, min_clearance=0.0):
    """Write a complete table file at ``path``.

    ``blocks`` yields K for consecutive grid poses in flat C order over the grid axes, arrays of
    shape (poses, 6, n_coils), float64. K is a contiguous little-endian dataset: its storage is
    allocated up front and the blocks are written straight into it in order, one at a time, so
    memory stays bounded by the block size whatever the table's size. ``clearance_of(start,
    stop)`` gives the clearance (m) at grid poses start..stop-1 (an array table: the mover's; a
    coil table: the coil's face gap), ``valid`` is where it is at least ``min_clearance``; both are
    filled one first-axis slab at a time.
    """
    shape = spec.shape
    dtype = np.dtype(spec.dtype).newbyteorder("<")
    with h5py.File(path, "w", track_order=True) as f:
        cubic = any(o != "linear" for o in spec.interpolation)
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION if (cubic or spec.kind == "coil") else 1
        f.attrs["wrenchtab_version"] = __version__
        f.attrs["created"] = creation_time()
        f.attrs["name"] = spec.name
        f.attrs["spec"] = spec.canonical()
        f.attrs["description"] = json.dumps(description, sort_keys=True)
        f.attrs["axes"] = json.dumps([a.name for a in spec.axes])
        f.attrs["array_size"] = spec.stator.array_size
        if spec.kind == "coil":
            f.attrs["kind"] = "coil"
            f.attrs["activation"] = json.dumps({"half_side_m": spec.activation[0], "slots": spec.activation[1]})
            f.attrs["quarter_turn_sign"] = int(spec.quarter_sign)
        f.attrs["controlled_rows"] = json.dumps(list(spec.mover.controlled_rows))
        f.attrs["yaw_period_rad"] = json.dumps(spec.mover.yaw_period)
        if cubic:
            f.attrs["interpolation"] = json.dumps(list(spec.interpolation))
        f.attrs["complete"] = False
        g = f.create_group("axes", track_order=True)
        for a in spec.axes:
            d = g.create_dataset(a.name, data=a.values, track_times=False)
            d.attrs["units"] = a.units
            d.make_scale(a.name)
        cc = f.create_dataset("coil_centers", data=spec.local_coil_centers(), track_times=False)
        cc.attrs["units"] = "m"
        cc.attrs["description"] = ("coil top-centre positions relative to the active array centre, "
                                   "in the order of K's last axis" if spec.kind == "array" else
                                   "the coil of a coil table, at the origin of its own frame")
        K = f.create_dataset("K", shape=shape + (6, spec.n_coils), dtype=dtype, track_times=False,
                             fillvalue=0.0)
        K[(0,) * K.ndim] = 0.0  # allocate the contiguous storage now
        K.attrs["units"] = json.dumps(ROW_UNITS)
        K.attrs["row_names"] = json.dumps(ROW_NAMES)
        K.attrs["layout"] = ("C order [" + ", ".join(a.name for a in spec.axes) +
                             ", row, coil]: wrench per ampere of each active coil at each grid pose "
                             "(relative to the active array centre), system frame, torque about the "
                             "mover origin" if spec.kind == "array" else
                             "C order [" + ", ".join(a.name for a in spec.axes) + ", row, 1]: wrench per "
                             "ampere on the mover of one coil whose top centre is at (x, y, z) in the "
                             "mover frame with the orientation Rx(roll) Ry(pitch) Rz(yaw) there, in the "
                             "mover frame, torque about the mover origin")
        K.attrs["sha256"] = "0" * 64
        v = f.create_dataset("valid", shape=shape, dtype=np.uint8, track_times=False)
        c = f.create_dataset("clearance", shape=shape, dtype=np.float64, track_times=False)
        c.attrs["units"] = "m"
        if spec.kind == "coil":
            v.attrs["description"] = ("1 where K was computed by the field model, 0 where the coil's top face "
                                      "is shallower than the model serves and K is continued along z (the "
                                      "quadratic through the model at the shallowest covered depth and 1.5 "
                                      "and 3 mm below it)")
            c.attrs["description"] = ("depth of the highest point of the coil's top face below the magnets' "
                                      "bottom plane (negative: above it)")
        else:
            v.attrs["description"] = ("1 where the mover is physically possible (every magnet point at "
                                      "or above the coil top z = 0), 0 where a magnet would cut into "
                                      "the coils; K is computed there too (the field continues smoothly)")
            c.attrs["description"] = "height of the mover's lowest magnet point above the coil top"
        inner = int(np.prod(shape[1:]))
        n_invalid = 0
        for i in range(shape[0]):
            cl = np.asarray(clearance_of(i * inner, (i + 1) * inner)).reshape(shape[1:])
            c[i] = cl
            v[i] = (cl >= min_clearance).astype(np.uint8)
            n_invalid += int((cl < min_clearance).sum())
        for i, a in enumerate(spec.axes):
            K.dims[i].attach_scale(g[a.name])
            v.dims[i].attach_scale(g[a.name])
            c.dims[i].attach_scale(g[a.name])
        v.attrs["sha256"] = sha256_of(v)
        f.attrs["n_invalid"] = n_invalid
        src = spec.grid_sources
        f.attrs["computed_poses"] = json.dumps(src.n_computed)
        f.attrs["copied_poses"] = json.dumps({"yaw_period": src.n_yaw_copies, "mirror_x_y": src.n_mirrored})
        offset = K.id.get_offset()
    h = hashlib.sha256()
    with open(path, "r+b") as raw:
        raw.seek(offset)
        written = 0
        for b in blocks:
            written += len(b)
            block = np.ascontiguousarray(b, dtype=np.float64).astype(dtype).tobytes()
            h.update(block)
            raw.write(block)
        if written != spec.n_poses:
            raise TableError(f"internal error: {written} poses written for a grid of {spec.n_poses}")
        raw.flush()
        os.fsync(raw.fileno())
    with h5py.File(path, "r+") as f:
        f["K"].attrs["sha256"] = h.hexdigest()
        f.attrs["complete"] = True  # written last


def describe_file(path, verify=True):
    """Open ``path`` read-only, check it, and return its metadata as a dict (no K)."""
    p = Path(path)
    if not p.exists():
        raise TableError(f"table file {str(path)!r} does not exist; build one with `wrenchtab build`")
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise TableError(f"{str(path)!r} is not a readable HDF5 file ({exc}); it may be truncated or "
                         "corrupt: rebuild it with `wrenchtab build --force`") from None
    with f:
        fmt = f.attrs.get("format")
        if fmt != FORMAT:
            raise TableError(f"{str(path)!r} is not a wrenchtab table (format = {fmt!r}); expected "
                             f"{FORMAT!r}")
        ver = int(f.attrs.get("format_version", -1))
        if ver not in READ_VERSIONS:
            hint = ("upgrade wrenchtab" if ver > max(READ_VERSIONS) else "rebuild it with this wrenchtab")
            raise TableError(f"{str(path)!r} has table format version {ver}; this wrenchtab reads "
                             f"versions {', '.join(map(str, READ_VERSIONS))}: {hint}")
        if not bool(f.attrs.get("complete", False)):
            raise TableError(f"{str(path)!r} is incomplete (no completion mark); finish it with "
                             "`wrenchtab build --resume` or rebuild with --force")
        try:
            K = f["K"]
            info = {
                "path": str(p),
                "format": FORMAT,
                "format_version": ver,
                "wrenchtab_version": str(f.attrs["wrenchtab_version"]),
                "created": str(f.attrs["created"]),
                "name": str(f.attrs["name"]),
                "spec": json.loads(f.attrs["spec"]),
                "description": json.loads(f.attrs["description"]),
                "axes": {a: {"units": str(f["axes"][a].attrs["units"]), "size": int(f["axes"][a].size),
                             "min": float(f["axes"][a][0]), "max": float(f["axes"][a][-1])}
                         for a in json.loads(f.attrs["axes"])},
                "shape": list(K.shape),
                "dtype": str(K.dtype.newbyteorder("=")),
                "size_bytes": int(K.size * K.dtype.itemsize),
                "file_bytes": p.stat().st_size,
                "n_poses": int(np.prod(K.shape[:-2])),
                "n_invalid": int(f.attrs["n_invalid"]),
                "computed_poses": json.loads(f.attrs.get("computed_poses", "null")),
                "copied_poses": json.loads(f.attrs.get("copied_poses", "null")),
                "interpolation": json.loads(f.attrs.get("interpolation", "null")) or
                ["linear"] * len(json.loads(f.attrs["axes"])),
                "kind": str(f.attrs.get("kind", "array")),
                "activation": json.loads(f.attrs.get("activation", "null")),
                "quarter_turn_sign": int(f.attrs.get("quarter_turn_sign", 0)),
                "complete": True,
                "K_sha256": str(K.attrs["sha256"]),
            }
            if verify:
                ok = sha256_of(K) == info["K_sha256"] and sha256_of(f["valid"]) == str(f["valid"].attrs["sha256"])
                info["checksum"] = "ok" if ok else "MISMATCH"
                if not ok:
                    raise TableError(f"{str(path)!r} fails its checksum: the data are corrupt; rebuild it "
                                     "with `wrenchtab build --force`")
            else:
                info["checksum"] = "not checked"
        except (KeyError, OSError, ValueError) as exc:
            if isinstance(exc, TableError):
                raise
            raise TableError(f"{str(path)!r} is damaged ({exc}); rebuild it with `wrenchtab build --force`") from None
    return info


INTERPOLATIONS = ("linear", "cubic")  # per axis: linear, or the interpolating cubic B-spline (``splines``)


@dataclass(frozen=True, eq=False)
class TableData:
    """Everything the runtime needs from a table file (``read_table``)."""

    path: str
    info: dict              # describe_file's metadata
    mover: object           # Mover
    stator: object          # the ideal Stator, with the table's array size
    axes: dict              # axis name -> node values (SI), in table order
    K: np.ndarray           # node values (grid..., 6, n_coils), float64 or float32 as stored
    valid: np.ndarray       # (grid...) bool
    coil_centers: np.ndarray  # (n_coils, 3) m, relative to the active array centre
    controlled_rows: tuple
    yaw_period: object      # rad, or None
    interpolation: tuple    # per axis "linear" or "cubic"
    kind: str = "array"     # "array" or "coil"
    activation: tuple = None  # coil tables: (half side (m), slots)
    quarter_sign: int = 0   # coil tables: the mover's quarter-turn sign


def read_table(path, verify=True):
    """Read, check and return a table file as a TableData.

    The format checks are those of ``describe_file``; with ``verify`` the checksums of K and
    valid are checked on the arrays as read (K is read once).
    """
    from wrenchtab.physics.presets import mover_from_dict, stator_from_dict
    info = describe_file(path, verify=False)
    desc = info["description"]
    mover = mover_from_dict(desc["mover"], "table mover")
    sd = dict(desc["stator"])
    sd.pop("coil_centers_m", None)
    stator = stator_from_dict(sd, "table stator")
    with h5py.File(path, "r") as f:
        names = json.loads(f.attrs["axes"])
        axes = {a: f["axes"][a][...] for a in names}
        K = f["K"][...]
        valid_raw = f["valid"][...]
        coils = f["coil_centers"][...]
        rows = tuple(json.loads(f.attrs["controlled_rows"]))
        yaw_period = json.loads(f.attrs["yaw_period_rad"])
        interp = info["interpolation"]
        if verify:
            for name, arr in (("K", K), ("valid", valid_raw)):
                if sha256_of(arr) != str(f[name].attrs["sha256"]):
                    raise TableError(f"{str(path)!r} fails its checksum: the data are corrupt; rebuild it "
                                     "with `wrenchtab build --force`")
            info["checksum"] = "ok"
    bad = [o for o in interp if o not in INTERPOLATIONS]
    if len(interp) != len(names) or bad:
        raise TableError(f"{str(path)!r}: interpolation = {interp}; expected one of "
                         f"{sorted(INTERPOLATIONS)} per axis {names}")
    n = stator.array_size
    kind = info["kind"]
    if kind == "coil":
        act = info["activation"]
        K = K.astype(K.dtype.newbyteorder("="), copy=False)
        return TableData(str(path), info, mover, stator, axes, K, valid_raw.astype(bool), coils, rows, yaw_period,
                         tuple(interp), "coil", (float(act["half_side_m"]), int(act["slots"])),
                         info["quarter_turn_sign"])
    if coils.shape != (n * n, 3) or K.shape[-2:] != (6, n * n):
        raise TableError(f"{str(path)!r}: K has shape {K.shape} and coil_centers {coils.shape}; expected "
                         f"(..., 6, {n * n}) and ({n * n}, 3) for a {n} x {n} active array")
    for a, v in axes.items():
        if len(v) > 1 and not np.allclose(np.diff(v), v[1] - v[0], rtol=1e-9, atol=1e-15):
            raise TableError(f"{str(path)!r}: axis {a!r} is not evenly spaced; rebuild the table")
    K = K.astype(K.dtype.newbyteorder("="), copy=False)  # native byte order, the storage type kept
    return TableData(str(path), info, mover, stator, axes, K, valid_raw.astype(bool),
                     coils, rows, yaw_period, tuple(interp))
