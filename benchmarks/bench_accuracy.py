"""Off-grid accuracy of the table runtime against the direct model over the whole workspace.

For random valid poses over the stator (all active arrays and quadrants, the table's full z,
roll, pitch and yaw ranges): relative error of K (Frobenius, per pose) and the decoupling error
||K_direct K+_table - I||_2 on the controlled rows.
"""
import numpy as np

from wrenchtab import WrenchModel
from wrenchtab.physics.mover import ROW_NAMES

from .bench_decouple import random_poses
from .tables import get_table


def accuracy(tbl, poses):
    wm = WrenchModel(tbl.mover, tbl.stator, _model(tbl))
    rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]
    many = tbl.decouple_many(poses)
    err_k, err_d, err_f, err_t = [], [], [], []
    from wrenchtab.analysis.verify import hover_wrench
    w = hover_wrench(tbl.mover, tbl.controlled_rows)
    fr = [i for i, r in enumerate(tbl.controlled_rows) if r.startswith("F")]
    tr = [i for i, r in enumerate(tbl.controlled_rows) if r.startswith("T")]
    for p, coils, K, P in zip(poses, many["coils"], many["K"], many["K_pinv"]):
        Kd = wm.wrench_matrix(p, coils)
        err_k.append(np.linalg.norm(K - Kd) / np.linalg.norm(Kd))
        err_d.append(np.linalg.norm(Kd[rows] @ P - np.eye(len(rows)), 2))
        e = Kd[rows] @ (P @ w) - w
        err_f.append(np.linalg.norm(e[fr]))
        err_t.append(np.linalg.norm(e[tr]))
    return np.array(err_k), np.array(err_d), np.array(err_f), np.array(err_t)


def _model(tbl):
    from wrenchtab.physics.wrench_model import FieldModel
    m = tbl.info["description"]["model"]
    return FieldModel(m["field"], m["nodes_per_face"], tuple(m["quadrature_order"]))


def run(quick=False):
    rng = np.random.default_rng(11)
    rows = []
    for mover in ("four_disc", "single_disc"):
        tbl, what = get_table(mover, quick)
        poses = random_poses(tbl, 60 if quick else 2000, rng)
        ek, ed, ef, et = accuracy(tbl, poses)
        rows.append([mover, what, len(poses), f"{np.median(ek):.2e}", f"{np.percentile(ek, 95):.2e}",
                     f"{ek.max():.2e}", f"{np.median(ed):.2e}", f"{ed.max():.2e}",
                     f"{np.median(ef):.3f} / {ef.max():.3f}", f"{np.median(et):.4f} / {et.max():.4f}"])
    return {
        "section": "accuracy",
        "title": "off-grid accuracy over the whole workspace (random valid poses, x, y over +-190 mm)",
        "rows": rows,
        "header": ["mover", "table", "poses", "K rel. err. median", "p95", "max",
                   "||K_direct K+ - I|| median", "max", "hover force error N (median / max)",
                   "hover torque error N m (median / max)"],
        "notes": "K relative error: ||K_table - K_direct||_F / ||K_direct||_F per pose. ||K_direct K+ - I||_2 is "
                 "in SI, so it mixes N and N m rows; the hover errors are what the mover feels when the "
                 "table's currents ask for its weight (0.99 / 0.90 kg), i.e. the decoupling error in N and N m.",
    }
