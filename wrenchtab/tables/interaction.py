"""Mover-mover interaction tables: the magnetic wrench of one mover on another over their relative pose.

Two movers flying level at the same height interact through three numbers: the clearance c between
their magnet footprints (m, edge to edge, as ``Fleet`` measures it), the bearing theta of the
target's centre seen from the source (rad, in the source's yaw frame) and the relative yaw
psi = yaw_target - yaw_source. The table holds the wrench (force on the target, torque about its
origin, in the source's yaw frame) on a grid of

- ``s`` = sqrt((c - c_min) / (c_max - c_min)) uniform on [0, 1] (nodes crowd where the wrench is
  steep: it falls by about 28x from 10 to 50 mm between two Halbach movers), beyond ``c_max`` the
  wrench counts as zero;
- theta and psi uniform over a period: a quarter turn when the movers' magnets map onto themselves
  (or onto themselves reversed) under a quarter turn about z (``quarter_turn_sign``), else a whole
  turn. With signs s_s, s_t of source and target, W(theta, psi + 90 deg) = s_t W(theta, psi) and
  W(theta + 90 deg, psi) = s_s s_t R_z(90 deg) W(theta, psi).

Height differences and tilts are not axes: the run-time error they cause is measured
(``python -m benchmarks fleet``). Each node is ``interaction_wrench`` (exact fields of the source
on the target's surface charges).
"""
import json
import math
import os
from pathlib import Path

import h5py
import numpy as np
from scipy.optimize import brentq

from wrenchtab.base.checks import count, number
from wrenchtab.base.progress import reporter
from wrenchtab.errors import InputError
from wrenchtab.physics.interaction import interaction_wrench
from wrenchtab.physics.footprint import edge_clearance, footprint
from wrenchtab.physics.presets import get_mover
from wrenchtab.physics.symmetry import quarter_turn_sign

from .tablefile import creation_time

FORMAT = "wrenchtab-interaction"
FORMAT_VERSION = 1
C_MIN = 0.005       # m: the smallest clearance tabulated
C_MAX = 0.2         # m: beyond it the wrench counts as zero (two Halbach movers: 0.02 N)
HEIGHT = 0.02       # m: both movers' z while tabulating (the wrench depends on their difference only)


def centre_distance(source, target, c, theta, psi):
    """Distance r (m) of the target's centre from the source's along bearing ``theta`` (source at the
    origin, yaw 0; target at yaw ``psi``) at which their footprints are ``c`` m apart."""
    fs = footprint(source, np.zeros(6))
    u = np.array([math.cos(theta), math.sin(theta)])

    def gap(r):
        return edge_clearance(fs, footprint(target, [r * u[0], r * u[1], 0.0, 0.0, 0.0, psi])) - c

    hi = float(np.abs(fs).max() * 1.5 + np.abs(footprint(target, np.zeros(6))).max() * 1.5 + c)
    return brentq(gap, 0.0, hi, xtol=1e-12, rtol=1e-14)


def _periods(source, target):
    s_s, s_t = quarter_turn_sign(source), quarter_turn_sign(target)
    if s_s and s_t:
        return 0.5 * math.pi, s_s, s_t
    return 2.0 * math.pi, 0, 0


def _node(source, target, c, theta, psi, order):
    r = centre_distance(source, target, c, theta, psi)
    return interaction_wrench(source, [0.0, 0.0, HEIGHT, 0.0, 0.0, 0.0], target,
                              [r * math.cos(theta), r * math.sin(theta), HEIGHT, 0.0, 0.0, psi], order)


def _chunk(source, target, jobs, order):
    return np.array([_node(source, target, *j, order) for j in jobs])


def build_interaction_table(source, target=None, path=None, n_clearance=16, n_bearing=96, n_yaw=12,
                            c_min=C_MIN, c_max=C_MAX, order=4, n_jobs=1, progress=True):
    """Tabulate the wrench of ``source``'s magnets on ``target``'s (default: a second mover of the same
    kind) over clearance, bearing and relative yaw (module docstring) and write it to ``path``
    (HDF5; ``None``: return the arrays only). ``n_bearing`` and ``n_yaw`` nodes span one period;
    ``order`` is the face quadrature of ``interaction_wrench`` (4: 1e-5 of the force at 10 mm between
    Halbach movers). ``n_jobs`` processes (joblib). Finished chunks are kept in ``path``.parts until the
    table is written, so the same call after an interruption computes only what is missing. Returns
    the table as a dict of arrays and attributes."""
    source = get_mover(source)
    target = source if target is None else get_mover(target)
    n_clearance = count(n_clearance, "clearance nodes", 4, 200)
    n_bearing = count(n_bearing, "bearing nodes", 4, 720)
    n_yaw = count(n_yaw, "yaw nodes", 4, 720)
    c_min = number(c_min, "smallest clearance", "m", minimum=0.0, strict=True)
    c_max = number(c_max, "largest clearance", "m", minimum=c_min, strict=True)
    order = count(order, "face quadrature order", 1, 64)
    n_jobs = count(n_jobs, "jobs", 1, os.cpu_count() or 1) if n_jobs != -1 else os.cpu_count() or 1
    period, s_s, s_t = _periods(source, target)
    quarters = round(period / (0.5 * math.pi))
    if n_yaw % quarters or n_yaw // quarters < 3:
        raise InputError(f"yaw nodes = {n_yaw}; expected a multiple of {quarters} with at least 3 per quarter turn "
                         "(the relative yaw's interpolation stays within a quarter turn)")
    s = np.linspace(0.0, 1.0, n_clearance)
    c = c_min + (c_max - c_min) * s ** 2
    theta = period * np.arange(n_bearing) / n_bearing
    psi = period * np.arange(n_yaw) / n_yaw
    jobs = [(ci, ti, pi) for ci in c for ti in theta for pi in psi]
    size = max(1, min(64, len(jobs) // (8 * n_jobs)))
    chunks = [jobs[k:k + size] for k in range(0, len(jobs), size)]
    table = {"c_min_m": c_min, "c_max_m": c_max, "period_rad": period, "quarter_turn_signs": [s_s, s_t],
             "source": source.describe(), "target": target.describe(), "order": order}
    # finished chunks are kept beside the output until it is written: an interrupted build resumes
    parts = None if path is None else Path(path).with_name(Path(path).name + ".parts")
    key = json.dumps({**table, "n": [n_clearance, n_bearing, n_yaw], "chunk": size}, sort_keys=True)
    done = {}
    if parts is not None:
        if parts.is_dir() and (parts / "build.json").is_file() and (parts / "build.json").read_text() == key:
            for f in parts.glob("chunk_*.npy"):
                if ".partial" not in f.name:
                    done[int(f.stem.split("_")[1])] = np.load(f)
        else:
            if parts.is_dir():
                for f in parts.iterdir():
                    f.unlink()
            parts.mkdir(parents=True, exist_ok=True)
            (parts / "build.json").write_text(key)
    todo = [k for k in range(len(chunks)) if k not in done]
    bar = reporter(progress, "interaction table", "node", total=len(jobs),
                   initial=sum(len(chunks[k]) for k in done))
    if n_jobs == 1:
        results = (_chunk(source, target, chunks[k], order) for k in todo)
    else:
        from joblib import Parallel, delayed
        results = Parallel(n_jobs=n_jobs, return_as="generator")(
            delayed(_chunk)(source, target, chunks[k], order) for k in todo)
    try:
        for k, w in zip(todo, results):
            done[k] = w
            if parts is not None:
                np.save(parts / f"chunk_{k}.partial.npy", w)
                os.replace(parts / f"chunk_{k}.partial.npy", parts / f"chunk_{k}.npy")
            bar.update(len(chunks[k]))
    finally:
        bar.close()
    table["W"] = np.concatenate([done[k] for k in range(len(chunks))]).reshape(n_clearance, n_bearing, n_yaw, 6)
    if path is not None:
        write_interaction_table(path, table)
        for f in parts.iterdir():
            f.unlink()
        parts.rmdir()
    return table


def write_interaction_table(path, table):
    """Write ``table`` (``build_interaction_table``'s dict) atomically to ``path``."""
    path = Path(path)
    part = path.with_name(path.name + ".partial")
    with h5py.File(part, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["created"] = creation_time()
        f.attrs["units"] = json.dumps({"W": "N (Fx, Fy, Fz), N m (Tx, Ty, Tz about the target's origin), "
                                            "source yaw frame",
                                       "clearance": "m", "angles": "rad"})
        f.attrs["axes"] = json.dumps(["s = sqrt((c - c_min) / (c_max - c_min))", "bearing", "relative yaw", "row"])
        for k in ("c_min_m", "c_max_m", "period_rad", "order"):
            f.attrs[k] = table[k]
        f.attrs["quarter_turn_signs"] = json.dumps(table["quarter_turn_signs"])
        f.attrs["source"] = json.dumps(table["source"], sort_keys=True)
        f.attrs["target"] = json.dumps(table["target"], sort_keys=True)
        f.create_dataset("W", data=np.ascontiguousarray(table["W"], dtype="<f8"))
    os.replace(part, path)


def read_interaction_table(path):
    """The dict ``build_interaction_table`` returns, from a file it wrote."""
    try:
        f = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as exc:
        raise InputError(f"cannot open interaction table {str(path)!r}: {exc}") from None
    with f:
        if f.attrs.get("format") != FORMAT:
            raise InputError(f"{str(path)!r} is not a wrenchtab interaction table (format {f.attrs.get('format')!r})")
        if int(f.attrs["format_version"]) > FORMAT_VERSION:
            raise InputError(f"{str(path)!r} has interaction-table format {int(f.attrs['format_version'])}; this "
                             f"wrenchtab reads up to {FORMAT_VERSION}")
        return {"W": f["W"][()], "c_min_m": float(f.attrs["c_min_m"]), "c_max_m": float(f.attrs["c_max_m"]),
                "period_rad": float(f.attrs["period_rad"]), "order": int(f.attrs["order"]),
                "quarter_turn_signs": json.loads(f.attrs["quarter_turn_signs"]),
                "source": json.loads(f.attrs["source"]), "target": json.loads(f.attrs["target"])}
