"""Measured coil locations: what ideal-array decoupling costs on a real (displaced) stator, what
the calibrated runtime recovers, and the latency of calibration.

The four_disc table on a proto64 stator whose coils are displaced at random by up to +-1 mm in
x, y and +-2 mm in z (seeded). For random valid poses over the workspace: K relative error
(Frobenius) and the hover wrench error in N against the direct model of the displaced stator,
for the plain (ideal-array) and the calibrated runtime, next to the table's own interpolation
error on the ideal stator. Latency of ``Table.decouple`` from Python, plain vs calibrated: two
tables in one process, timed on the same poses in alternating blocks, so that both see the same
host load (this machine's speed changes by 2x within minutes).
"""
import numpy as np

from wrenchtab import WrenchModel
from wrenchtab.analysis.verify import hover_wrench
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.runtime.table import load

from .bench_accuracy import _model
from .bench_decouple import _per_call, random_poses, trajectory
from .tables import get_table


def _errors(tbl, stator, poses, dec):
    wm = WrenchModel(tbl.mover, stator, _model(tbl))
    rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]
    w = hover_wrench(tbl.mover, tbl.controlled_rows)
    fr = [i for i, r in enumerate(tbl.controlled_rows) if r.startswith("F")]
    ek, ef = [], []
    for p, coils, K, P in zip(poses, dec["coils"], dec["K"], dec["K_pinv"]):
        Kd = wm.wrench_matrix(p, coils)
        ek.append(np.linalg.norm(K - Kd) / np.linalg.norm(Kd))
        ef.append(np.linalg.norm((Kd[rows] @ (P @ w) - w)[fr]))
    return np.array(ek), np.array(ef)


def _paired(tables, poses, block):
    """Per-call latency (us) of each table's ``decouple`` on the same poses: block by block,
    each table in turn (after 20 warm-up calls on the block), so load changes hit all alike."""
    out = [np.empty(len(poses)) for _ in tables]
    for s in range(0, len(poses), block):
        seg = poses[s:s + block]
        for t, o in zip(tables, out):
            _per_call(t.decouple, seg[:20])
            o[s:s + len(seg)] = _per_call(t.decouple, seg)
    return out


def run(quick=False):
    rng = np.random.default_rng(13)
    tbl, what = get_table("four_disc", quick)
    ideal = tbl.stator
    n = ideal.n_coils
    off = np.column_stack([rng.uniform(-1e-3, 1e-3, (n, 2)), rng.uniform(-2e-3, 2e-3, n)])
    moved = ideal.with_coil_positions(ideal.coil_centers() + off)
    ctbl = load(tbl.path)  # the calibrated one, beside the plain one
    ctbl.set_coil_positions(moved)
    poses = random_poses(ctbl, 60 if quick else 1000, rng)
    traj = trajectory(ctbl, 2000 if quick else 20000)
    traj = traj[ctbl.decouple_many(traj)["status"] == 0]
    cal = ctbl.decouple_many(poses)
    plain = tbl.decouple_many(poses)
    lat_plain, lat_cal = {}, {}
    for name, P, block in (("trajectory", traj, 1000), ("random", poses, 100)):
        lat_plain[name], lat_cal[name] = _paired([tbl, ctbl], P, block)
    del ctbl
    cases = [("ideal stator, ideal-array runtime (interpolation error)", _errors(tbl, ideal, poses, plain)),
             ("displaced stator, ideal-array runtime", _errors(tbl, moved, poses, plain)),
             ("displaced stator, calibrated runtime", _errors(tbl, moved, poses, cal))]
    rows = [[name, len(poses), f"{np.median(ek):.2e}", f"{ek.max():.2e}", f"{np.median(ef):.3f}", f"{ef.max():.3f}"]
            for name, (ek, ef) in cases]
    lat = "; ".join(f"{k}: plain {np.median(lat_plain[k]):.2f} / p99 {np.percentile(lat_plain[k], 99):.2f} us, "
                    f"calibrated {np.median(lat_cal[k]):.2f} / p99 {np.percentile(lat_cal[k], 99):.2f} us "
                    f"({np.median(lat_cal[k]) / np.median(lat_plain[k]):.2f}x)" for k in lat_plain)
    return {
        "section": "calibration",
        "title": "measured coil locations: four_disc, coils displaced by up to +-1 mm (x, y), +-2 mm (z)",
        "rows": rows,
        "header": ["case", "poses", "K rel. err. median", "max", "hover force error N median", "max"],
        "notes": f"{what}. Latency of `Table.decouple` from Python, per call (median / p99), plain and calibrated "
                 f"tables timed on the same poses in alternating blocks (1000 trajectory poses, 100 random): {lat}.",
    }
