"""Field / wrench throughput: four_disc K (16 coils, default quadrature) for many poses.

Baseline, side by side in the same run: the same K computed with magpylib's vectorised
Cylinder field at the very same quadrature points (numpy for the cross products), i.e. the same
work done through the best pure-NumPy analytic field library.
"""
import numpy as np

from wrenchtab import WrenchModel

from .common import median_time

FULL_TABLE_POSES = 222_264


def _poses(n, seed=1):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 0.04, n), rng.uniform(0, 0.04, n), rng.uniform(0.022, 0.030, n),
                            rng.uniform(-0.0873, 0.0873, (n, 2)), rng.uniform(0, np.pi / 2, n)])


def _magpylib_wrench(wm, poses, coil_xyz):
    import magpylib as magpy
    from scipy.spatial.transform import Rotation
    pts, cur = wm.rule
    out = np.empty((len(poses), 6, len(coil_xyz)))
    allp = (coil_xyz[:, None, :] + pts[None]).reshape(-1, 3)
    for k, p in enumerate(poses):
        rot = Rotation.from_euler("XYZ", p[3:])
        coll = magpy.Collection(*[
            magpy.magnet.Cylinder(polarization=(0, 0, m.remanence), dimension=(m.diameter, m.height),
                                  position=rot.apply(m.center) + p[:3], orientation=rot)
            for m in wm.mover.magnets])
        b = coll.getB(allp).reshape(len(coil_xyz), -1, 3)
        f = np.cross(cur[None], b)
        arm = allp.reshape(len(coil_xyz), -1, 3) - p[:3]
        out[k, :3] = -f.sum(axis=1).T
        out[k, 3:] = -np.cross(arm, f).sum(axis=1).T
    return out


def run(quick=False):
    wm = WrenchModel("four_disc", "proto64")
    coil_xyz = wm.stator.coil_centers()[wm.stator.active_coils(0.0, 0.0)]
    n_fast = 40 if quick else 400
    n_base = 2 if quick else 8
    poses = _poses(n_fast)
    K = wm.compute(poses[:2], coil_xyz[None])  # compile / load the cache
    t_fast, _ = median_time(lambda: wm.compute(poses, coil_xyz[None]), 3 if quick else 5)
    t_base, _ = median_time(lambda: _magpylib_wrench(wm, poses[:n_base], coil_xyz), 1 if quick else 3)
    ref = _magpylib_wrench(wm, poses[:2], coil_xyz)
    agree = float(np.abs(K - ref).max() / np.abs(ref).max())
    per_fast = t_fast / n_fast
    per_base = t_base / n_base
    n_pts = len(wm.rule[0]) * len(coil_xyz) * len(wm.mover.magnets)
    return {
        "section": "wrench",
        "title": "four_disc wrench matrix K (16 coils, quadrature %s, %d field evaluations per pose)"
                 % (list(wm.model.quadrature_order), n_pts),
        "rows": [
            ["wrenchtab wrench_batch (numba, 2 threads)", f"{per_fast * 1e3:.3f} ms", f"{1 / per_fast:,.0f}",
             f"{FULL_TABLE_POSES * per_fast:,.0f} s", "1.0"],
            ["magpylib Cylinder.getB + numpy", f"{per_base * 1e3:.1f} ms", f"{1 / per_base:,.1f}",
             f"{FULL_TABLE_POSES * per_base:,.0f} s", f"{per_base / per_fast:.1f}"],
        ],
        "header": ["method", "median per pose", "poses/s", "222,264 poses (extrapolated)", "slower by"],
        "notes": f"max |K_wrenchtab - K_magpylib| / max |K| = {agree:.1e} (same quadrature points)",
        "ratio": per_base / per_fast,
    }
