"""Export a table for a real-time controller: a little-endian binary image of the runtime's
packed table and a C99 decoupler that mirrors ``wrenchtab.kernels.lookup`` step for step.

The binary (``wrenchtab_table.bin``, format version 1, documented in docs/c-export.md):

====== ======================= ===========================================================
offset type                    content
====== ======================= ===========================================================
0      8 bytes                 magic ``WRENCHTB``
8      uint32                  format version (1)
12     uint32                  bytes per K value: 8 (float64) or 4 (float32)
16     uint32                  n_int, the number of int32 parameters
20     uint32                  n_flt, the number of float64 parameters
24     uint64                  n_values, the number of K values
32     uint64                  file size in bytes (truncation check)
40     uint32                  header size (48); 44: uint32 reserved (0)
48     int32[n_int]            integer parameters (``lookup.I_*``; I_KOFF reserved = 0)
       (pad to 8)
...    float64[n_flt]          float parameters (``lookup.F_*``): axis origins and steps,
                               yaw period, tolerance, array-centre grids, magnet geometry
...    float64/32[n_values]    K, C order (x, y, z, roll, pitch, [yaw], row, coil)
end-4  uint32                  CRC-32 (IEEE, as ``zlib.crc32``) of all bytes before it
====== ======================= ===========================================================
"""
from pathlib import Path
import shutil
import struct
import subprocess
import zlib

import numpy as np

from .errors import TableError
from .kernels import lookup as _fast
from .runtime import load

MAGIC = b"WRENCHTB"
BINARY_VERSION = 1
HEADER_BYTES = 48
TABLE_FILE = "wrenchtab_table.bin"
EMBED_FILE = "wrenchtab_table_data.h"
SOURCES = ("wrenchtab.h", "wrenchtab.c", "example.c", "Makefile")
_CSRC = Path(__file__).resolve().parent / "csrc"


def table_image_parts(table, dtype):
    """(header, ints, floats, K) byte strings / arrays of the binary image of ``table``."""
    nc = table.n_coils
    if table.measured:
        raise TableError("the C decoupler does not support measured coil positions yet; export the table "
                         "without set_coil_positions")
    ti = table._ti[:_fast.I_PERM + 5 * nc].copy()  # the measured-position slots stay out
    koff = int(ti[_fast.I_KOFF])
    ti[_fast.I_KOFF] = 0
    if np.abs(ti).max() >= 2 ** 31:
        raise TableError(f"{table.path!r} is too large for the C export (an index exceeds 2^31)")
    ints = ti.astype("<i4")
    floats = np.ascontiguousarray(table._tf[:koff], dtype="<f8")
    K = np.ascontiguousarray(table.K.ravel(), dtype=np.dtype(dtype).newbyteorder("<"))
    flt_off = (HEADER_BYTES + 4 * len(ints) + 7) // 8 * 8
    size = flt_off + 8 * len(floats) + K.nbytes + 4
    header = MAGIC + struct.pack("<IIIIQQII", BINARY_VERSION, K.itemsize, len(ints), len(floats),
                                 K.size, size, HEADER_BYTES, 0)
    pad = b"\0" * (flt_off - HEADER_BYTES - 4 * len(ints))
    return [header, ints.tobytes() + pad, floats.tobytes(), memoryview(K).cast("B")]


def write_binary(table, path, dtype="float64"):
    """Write the binary image of a loaded ``Table`` to ``path``; returns its size in bytes."""
    parts = table_image_parts(table, dtype)
    crc = 0
    tmp = Path(str(path) + ".tmp")
    with open(tmp, "wb") as f:
        for p in parts:
            crc = zlib.crc32(p, crc)
            f.write(p)
        f.write(struct.pack("<I", crc))
    tmp.replace(path)
    return Path(path).stat().st_size


def write_embedded(binary_path, header_path):
    """The binary image as a C array ``wt_table_data`` (for targets without a file system)."""
    data = Path(binary_path).read_bytes()
    names = [f"{b}," for b in range(256)]
    with open(header_path, "w") as f:
        f.write("/* wrenchtab table image for wt_load_memory(wt_table_data, WT_TABLE_DATA_SIZE, &t);\n"
                f"   written by `wrenchtab export --embed` from {TABLE_FILE}. */\n"
                "#ifndef WRENCHTAB_TABLE_DATA_H\n#define WRENCHTAB_TABLE_DATA_H\n"
                f"#define WT_TABLE_DATA_SIZE {len(data)}u\n"
                f"static const unsigned char wt_table_data[{len(data)}] = {{\n")
        arr = np.frombuffer(data, dtype=np.uint8)
        for i in range(0, len(arr), 32):
            f.write("".join(names[b] for b in arr[i:i + 32].tolist()) + "\n")
        f.write("};\n#endif\n")


def _readme(table, dtype, embed):
    axes = "\n".join(f"- {a}: {v[0]:.6g} .. {v[-1]:.6g} {'m' if a in ('x', 'y', 'z') else 'rad'}, "
                     f"{len(v)} values" for a, v in table.axes.items())
    rows = ", ".join(table.controlled_rows)
    text = (_CSRC / "README.in.md").read_text()
    return text.format(source=table.path, mover=table.mover.name, dtype=dtype, axes=axes, rows=rows,
                       n_coils=table.n_coils, n_rows=len(table.controlled_rows),
                       yaw=(f"{table.yaw_period:.6g} rad" if "yaw" in table.axes else "none (no yaw axis)"),
                       embed=("`wrenchtab_table_data.h` holds the same image as a C array; "
                              "`make embedded` builds the demo with it." if embed else
                              "Export with `--embed` to get the image as a C array for targets "
                              "without a file system."))


def export_c(path, out_dir, dtype=None, embed=False, table=None):
    """Write the C decoupler for table file ``path`` into ``out_dir``.

    ``dtype`` (``"float64"`` or ``"float32"``) is the type of the K values in the binary; by
    default the table file's own. Returns a dict of the written files and the binary's size.
    """
    table = table or load(path)
    if dtype is None:
        dtype = str(table.info.get("dtype") or "float64")
    if dtype not in ("float64", "float32"):
        raise TableError(f"dtype = {dtype!r}; expected 'float64' or 'float32'")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TableError(f"cannot create the output directory {str(out)!r}: {e.strerror}") from None
    files = []
    for name in SOURCES:
        shutil.copyfile(_CSRC / name, out / name)
        files.append(out / name)
    size = write_binary(table, out / TABLE_FILE, dtype)
    files.append(out / TABLE_FILE)
    if embed:
        write_embedded(out / TABLE_FILE, out / EMBED_FILE)
        files.append(out / EMBED_FILE)
    (out / "README.md").write_text(_readme(table, dtype, embed))
    files.append(out / "README.md")
    return {"files": [str(f) for f in files], "binary_bytes": size, "dtype": dtype}


def compile_check_tool(export_dir, cc="gcc", flags=("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror")):
    """Compile ``wt_check`` (a driver that runs the exported decoupler over a file of poses, used
    by the tests and benchmarks) against the sources in ``export_dir``; returns its path."""
    d = Path(export_dir)
    exe = d / "wt_check"
    cmd = [cc, *flags, "-D_POSIX_C_SOURCE=199309L", "-o", str(exe), str(_CSRC / "wt_check.c"),
           str(d / "wrenchtab.c"), "-I", str(d), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def run_check_tool(exe, binary, poses, clamp=False):
    """Run the C decoupler on ``poses`` (P, 6): dict of ``status`` (P,), ``coils`` (P, n),
    ``K`` (P, 6, n), ``K_pinv`` (P, n, 6)."""
    P = np.ascontiguousarray(poses, dtype="<f8")
    d = Path(exe).parent
    pin, pout = d / "poses.f64", d / "out.bin"
    pin.write_bytes(P.tobytes())
    subprocess.run([str(exe), "run", str(binary), str(pin), str(pout), "1" if clamp else "0"],
                   check=True, capture_output=True, text=True)
    n = 16
    rec = np.dtype([("status", "<i4"), ("coils", "<i4", n), ("K", "<f8", (6, n)), ("K_pinv", "<f8", (n, 6))])
    r = np.fromfile(pout, dtype=rec)
    return {k: r[k] for k in rec.names}


def _rel_max(a, b):
    """Per pose max |a - b| / max |b|, then the max over poses."""
    scale = np.abs(b).max(axis=(1, 2))
    return float((np.abs(a - b).max(axis=(1, 2)) / np.where(scale > 0, scale, 1.0)).max()) if len(a) else 0.0


def check_export(table, export_dir, n=1000, seed=0, cc="gcc", dtype="float64"):
    """Compile the exported decoupler in ``export_dir`` and compare it with the Python runtime on
    ``n`` seeded random valid poses over the workspace.

    For a float32 export the Python side uses the same float32-rounded K values, so both compute
    from identical data. Returns a dict: poses, status / coil mismatches, the max relative
    difference of K and K+ (per pose max abs difference over max abs value) and ``ok``
    (everything equal, K and K+ within 1e-12).
    """
    import copy
    from .verify import sample_poses
    exe = compile_check_tool(export_dir, cc=cc)
    ref = table
    if np.dtype(dtype) == np.float32:
        ref = copy.copy(table)
        koff = int(table._ti[_fast.I_KOFF])
        ref._tf = table._tf.copy()
        ref._tf[koff:koff + table.K.size] = table.K.ravel().astype(np.float32)
    P = sample_poses(table, n, seed=seed)
    c = run_check_tool(exe, Path(export_dir) / TABLE_FILE, P)
    py = ref.decouple_many(P)
    rows = [int(r) for r in ref._rows]
    res = {"poses": int(len(P)), "status_mismatch": int((c["status"] != py["status"]).sum()),
           "coil_mismatch": int((c["coils"][:, :table.n_coils] != py["coils"]).any(axis=1).sum()),
           "K_rel_max": _rel_max(c["K"][:, :, :table.n_coils], py["K"]),
           "K_pinv_rel_max": _rel_max(c["K_pinv"][:, :table.n_coils, rows], py["K_pinv"])}
    res["ok"] = (res["status_mismatch"] == 0 and res["coil_mismatch"] == 0 and res["K_rel_max"] <= 1e-12
                 and res["K_pinv_rel_max"] <= 1e-12)
    return res
