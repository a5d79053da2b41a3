"""The table file, HDF5 format ``wrenchtab-table`` version 3 (documented in docs/table-format.md).

Writing is deterministic: the same spec gives the same bytes however the build was chunked or
run (set ``SOURCE_DATE_EPOCH`` to fix the creation time as well).

**Integrity.** Every dataset keeps the SHA-256 of its values (``sha256``), and the root attribute
``digest`` is a SHA-256 over everything a reader uses: every root attribute (but ``digest`` and
``complete``) and, for every dataset, its path, type, shape, attributes and values (K by its own
``sha256``; the dimension-scale bookkeeping HDF5 adds is left out). The runtime, the exporter and
``verify`` all read through ``read_table``, which recomputes both and refuses a file where one
byte they read has changed; a later read of K (``Table.K`` of a table with cubic axes) checks K's
``sha256`` again. Reading also verifies the format, the version and the completion mark, and says
what to do when a check fails.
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
FORMAT_VERSION = 3
READ_VERSIONS = (3,)      # 1 and 2 carried checksums of K and valid only: rebuild such files
ROW_UNITS = ("N/A", "N/A", "N/A", "N m/A", "N m/A", "N m/A")
INTERPOLATIONS = ("linear", "cubic")  # per axis: linear, or the interpolating cubic B-spline (``splines``)
_NOT_DIGESTED = ("digest", "complete")
_DATASETS = ("K", "valid", "clearance", "coil_centers")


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


def _attr_text(value):
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        return json.dumps(value.tolist())
    return json.dumps(value)


def _plain_attrs(obj):
    """(name, text) of an HDF5 object's own attributes, sorted, without the dimension-scale bookkeeping."""
    out = []
    for k in sorted(obj.attrs):
        if k in _NOT_DIGESTED or k in ("DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME"):
            continue
        out.append((k, _attr_text(obj.attrs[k])))
    return out


def file_digest(f, arrays):
    """The root digest of an open table file ``f``: its attributes and datasets as the module
    docstring says. ``arrays`` maps dataset paths to the values already read (K stands for itself
    through its ``sha256`` attribute); the others are read here."""
    h = hashlib.sha256()
    for k, v in _plain_attrs(f):
        h.update(f"attr {k}={v}\n".encode())
    paths = [f"axes/{a}" for a in sorted(f["axes"])] + [p for p in _DATASETS if p in f]
    for p in paths:
        d = f[p]
        h.update(f"dataset {p} {d.dtype.newbyteorder('<').str} {list(d.shape)}\n".encode())
        for k, v in _plain_attrs(d):
            h.update(f"  attr {k}={v}\n".encode())
        if p != "K":
            h.update(sha256_of(arrays[p] if p in arrays else d[...]).encode())
    return h.hexdigest()


def _fail(path, what):
    raise TableError(f"{str(path)!r} fails its integrity check ({what}): the file is corrupt or was changed "
                     "after it was written; rebuild it with `wrenchtab build --force`")


def write_table(path, spec, description, blocks, node_info, extra_attrs=None):
    """Write a complete table file at ``path``.

    ``blocks`` yields K for consecutive grid poses in flat C order over the grid axes, arrays of
    shape (poses, 6, n_coils), float64. K is a contiguous little-endian dataset: its storage is
    allocated up front and the blocks are written straight into it in order, one at a time, so
    memory stays bounded by the block size whatever the table's size. ``node_info(start, stop)``
    gives, for grid poses start..stop-1, the clearance (m; an array table: the mover's lowest
    magnet point above the coil top; a coil table: the depth of the coil's top face below the
    magnets' bottom plane) and ``valid`` (the configuration is physically possible), filled one
    first-axis slab at a time. ``extra_attrs`` are more root attributes (JSON-able values).
    """
    shape = spec.shape
    dtype = np.dtype(spec.dtype).newbyteorder("<")
    with h5py.File(path, "w", track_order=True) as f:
        cubic = any(o != "linear" for o in spec.interpolation)
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["wrenchtab_version"] = __version__
        f.attrs["created"] = creation_time()
        f.attrs["name"] = spec.name
        f.attrs["spec"] = spec.canonical()
        f.attrs["description"] = json.dumps(description, sort_keys=True)
        f.attrs["axes"] = json.dumps([a.name for a in spec.axes])
        f.attrs["array_size"] = spec.stator.array_size
        f.attrs["kind"] = spec.kind
        if spec.kind == "coil":
            f.attrs["activation"] = json.dumps({"half_side_m": spec.activation[0], "slots": spec.activation[1]})
            f.attrs["quarter_turn_sign"] = int(spec.quarter_sign)
        f.attrs["controlled_rows"] = json.dumps(list(spec.mover.controlled_rows))
        f.attrs["yaw_period_rad"] = json.dumps(spec.mover.yaw_period)
        f.attrs["interpolation"] = json.dumps(list(spec.interpolation))
        for k, v in (extra_attrs or {}).items():
            f.attrs[k] = json.dumps(v, sort_keys=True)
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
            v.attrs["description"] = ("1 where the configuration is physically possible, 0 where the coil's top "
                                      "face reaches into a magnet; K is the field model's there too (no pose "
                                      "reaches such a node; cells next to contact interpolate toward it)")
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
            cl, ok = node_info(i * inner, (i + 1) * inner)
            c[i] = np.asarray(cl).reshape(shape[1:])
            v[i] = np.asarray(ok).reshape(shape[1:]).astype(np.uint8)
            n_invalid += int((~np.asarray(ok, bool)).sum())
        for i, a in enumerate(spec.axes):
            K.dims[i].attach_scale(g[a.name])
            v.dims[i].attach_scale(g[a.name])
            c.dims[i].attach_scale(g[a.name])
        v.attrs["sha256"] = sha256_of(v)
        c.attrs["sha256"] = sha256_of(c)
        cc.attrs["sha256"] = sha256_of(cc)
        for a in spec.axes:
            g[a.name].attrs["sha256"] = sha256_of(g[a.name])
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
        f.attrs["digest"] = file_digest(f, {})
        f.attrs["complete"] = True  # written last


def _open(path):
    p = Path(path)
    if not p.exists():
        raise TableError(f"table file {str(path)!r} does not exist; build one with `wrenchtab build`")
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise TableError(f"{str(path)!r} is not a readable HDF5 file ({exc}); it may be truncated or "
                         "corrupt: rebuild it with `wrenchtab build --force`") from None


def _check_header(f, path):
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise TableError(f"{str(path)!r} is not a wrenchtab table (format = {fmt!r}); expected {FORMAT!r}")
    try:
        ver = int(f.attrs.get("format_version", -1))
    except (TypeError, ValueError):
        ver = -1
    if ver not in READ_VERSIONS:
        hint = ("upgrade wrenchtab" if ver > max(READ_VERSIONS) else
                "rebuild it with this wrenchtab (`wrenchtab build --force`)")
        raise TableError(f"{str(path)!r} has table format version {ver}; this wrenchtab reads "
                         f"version{'s' if len(READ_VERSIONS) > 1 else ''} {', '.join(map(str, READ_VERSIONS))}: {hint}")
    if not bool(f.attrs.get("complete", False)):
        raise TableError(f"{str(path)!r} is incomplete (no completion mark); finish it with "
                         "`wrenchtab build --resume` or rebuild with --force")
    return ver


def _info(f, path, ver):
    p = Path(path)
    K = f["K"]
    names = json.loads(f.attrs["axes"])
    return {
        "path": str(p),
        "format": FORMAT,
        "format_version": ver,
        "wrenchtab_version": str(f.attrs["wrenchtab_version"]),
        "created": str(f.attrs["created"]),
        "name": str(f.attrs["name"]),
        "spec": json.loads(f.attrs["spec"]),
        "description": json.loads(f.attrs["description"]),
        "axes": {a: {"units": str(f["axes"][a].attrs["units"]), "size": int(f["axes"][a].size),
                     "min": float(f["axes"][a][0]), "max": float(f["axes"][a][-1])} for a in names},
        "shape": list(K.shape),
        "dtype": str(K.dtype.newbyteorder("=")),
        "size_bytes": int(K.size * K.dtype.itemsize),
        "file_bytes": p.stat().st_size,
        "n_poses": int(np.prod(K.shape[:-2])),
        "n_invalid": int(f.attrs["n_invalid"]),
        "computed_poses": json.loads(f.attrs["computed_poses"]),
        "copied_poses": json.loads(f.attrs["copied_poses"]),
        "interpolation": json.loads(f.attrs["interpolation"]),
        "kind": str(f.attrs["kind"]),
        "activation": json.loads(f.attrs.get("activation", "null")),
        "quarter_turn_sign": int(f.attrs.get("quarter_turn_sign", 0)),
        "field_map": json.loads(f.attrs.get("field_map", "null")),
        "complete": True,
        "K_sha256": str(K.attrs["sha256"]),
        "digest": str(f.attrs.get("digest", "")),
    }


def describe_file(path, verify=True):
    """Open ``path`` read-only, check it, and return its metadata as a dict. With ``verify`` the
    whole file is checked as ``read_table`` checks it (K is read for that, then dropped)."""
    if verify:
        return read_table(path, verify=True).info
    with _open(path) as f:
        ver = _check_header(f, path)
        try:
            info = _info(f, path, ver)
        except (KeyError, OSError, ValueError, TypeError) as exc:
            raise TableError(f"{str(path)!r} is damaged ({exc}); rebuild it with `wrenchtab build --force`") from None
    info["checksum"] = "not checked"
    return info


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


def read_K(path, sha256):
    """K of a table file again (``Table.K`` of a table with cubic axes), checked against ``sha256``
    (the value its verified load recorded)."""
    with _open(path) as f:
        K = f["K"][...]
    if sha256_of(K) != sha256:
        _fail(path, "K differs from the table that was loaded")
    return K.astype(K.dtype.newbyteorder("="), copy=False)


def read_table(path, verify=True):
    """Read, check and return a table file as a TableData.

    Checks the format, the version and the completion mark; with ``verify`` (the default) the
    checksums of every dataset and the file digest (module docstring) on the values as read."""
    from wrenchtab.physics.presets import mover_from_dict, stator_from_dict
    with _open(path) as f:
        ver = _check_header(f, path)
        try:
            info = _info(f, path, ver)
            names = json.loads(f.attrs["axes"])
            arrays = {f"axes/{a}": f["axes"][a][...] for a in names}
            for name in ("K", "valid", "clearance", "coil_centers"):
                arrays[name] = f[name][...]
            if verify:
                for name, arr in arrays.items():
                    if sha256_of(arr) != str(f[name].attrs["sha256"]):
                        _fail(path, f"dataset {name!r}")
                if file_digest(f, arrays) != info["digest"]:
                    _fail(path, "an attribute or the layout of a dataset")
            rows = tuple(json.loads(f.attrs["controlled_rows"]))
            yaw_period = json.loads(f.attrs["yaw_period_rad"])
        except (KeyError, OSError, ValueError, TypeError) as exc:
            if isinstance(exc, TableError):
                raise
            raise TableError(f"{str(path)!r} is damaged ({exc}); rebuild it with `wrenchtab build --force`") from None
    info["checksum"] = "ok" if verify else "not checked"
    desc = info["description"]
    mover = mover_from_dict(desc["mover"], "table mover")
    sd = dict(desc["stator"])
    sd.pop("coil_centers_m", None)
    stator = stator_from_dict(sd, "table stator")
    axes = {a: arrays[f"axes/{a}"] for a in names}
    K, valid_raw, coils = arrays["K"], arrays["valid"], arrays["coil_centers"]
    interp = info["interpolation"]
    bad = [o for o in interp if o not in INTERPOLATIONS]
    if len(interp) != len(names) or bad:
        raise TableError(f"{str(path)!r}: interpolation = {interp}; expected one of "
                         f"{sorted(INTERPOLATIONS)} per axis {names}")
    if K.shape[:-2] != tuple(len(axes[a]) for a in names) or valid_raw.shape != K.shape[:-2]:
        raise TableError(f"{str(path)!r}: K has shape {K.shape} and valid {valid_raw.shape} for axes of "
                         f"{[len(axes[a]) for a in names]} nodes; rebuild the table")
    for a, v in axes.items():
        if len(v) > 1 and not (np.all(np.diff(v) > 0) and np.allclose(np.diff(v), v[1] - v[0], rtol=1e-9, atol=1e-15)):
            raise TableError(f"{str(path)!r}: axis {a!r} is not evenly spaced and increasing; rebuild the table")
    kind = info["kind"]
    if kind not in ("array", "coil"):
        raise TableError(f"{str(path)!r}: kind = {kind!r}; expected 'array' or 'coil'")
    K = K.astype(K.dtype.newbyteorder("="), copy=False)  # native byte order, the storage type kept
    if kind == "coil":
        act = info["activation"]
        if coils.shape != (1, 3) or K.shape[-2:] != (6, 1):
            raise TableError(f"{str(path)!r}: a coil table's K has shape {K.shape} and coil_centers {coils.shape}; "
                             "expected (..., 6, 1) and (1, 3)")
        return TableData(str(path), info, mover, stator, axes, K, valid_raw.astype(bool), coils, rows, yaw_period,
                         tuple(interp), "coil", (float(act["half_side_m"]), int(act["slots"])),
                         info["quarter_turn_sign"])
    n = stator.array_size
    if coils.shape != (n * n, 3) or K.shape[-2:] != (6, n * n):
        raise TableError(f"{str(path)!r}: K has shape {K.shape} and coil_centers {coils.shape}; expected "
                         f"(..., 6, {n * n}) and ({n * n}, 3) for a {n} x {n} active array")
    return TableData(str(path), info, mover, stator, axes, K, valid_raw.astype(bool),
                     coils, rows, yaw_period, tuple(interp))
