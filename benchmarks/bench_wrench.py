"""Field / wrench throughput.

* four_disc K (16 coils, default quadrature) for many poses; baseline, side by side in the same
  run: the same K computed with magpylib's vectorised Cylinder field at the very same quadrature
  points (numpy for the cross products), i.e. the same work done through the best pure-NumPy
  analytic field library.
* halbach K (36 coils of the MagFloor under the mover, one core): the field-map model at gaps
  0.5 - 8 mm, flat and tilted, against today's direct path (exact cuboid fields, (6, 4, 6)
  quadrature) in the same run; the maps' preparation (cold, in a fresh cache) on its own; the
  accuracy of both against the converged reference in tests/data.
"""
import json
import math
import os
from pathlib import Path
import tempfile
import time

import numpy as np

from wrenchtab import FieldModel, WrenchModel

from .common import median_time


FULL_TABLE_POSES = 222_264
REFERENCE = Path(__file__).resolve().parent.parent / "tests" / "data" / "halbach_fieldmap_reference.json"
DEG = math.pi / 180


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


def _four_disc_rows(quick):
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
    rows = [["four_disc, 16 coils", "wrenchtab direct (numba, 2 threads)", f"{per_fast * 1e3:.3f} ms",
             f"{1 / per_fast:,.0f}", f"{FULL_TABLE_POSES * per_fast:,.0f} s (222,264 poses)", "1.0"],
            ["four_disc, 16 coils", "magpylib Cylinder.getB + numpy", f"{per_base * 1e3:.1f} ms", f"{1 / per_base:,.1f}",
             f"{FULL_TABLE_POSES * per_base:,.0f} s (222,264 poses)", f"{per_base / per_fast:.1f} x slower"]]
    return rows, agree, per_base / per_fast


def _halbach_pose(coil, gap, roll, pitch, yaw, coils):
    """Mover pose over the 6 x 6 coils ``coils`` with the nearest coil-top point ``gap`` below the magnets."""
    from wrenchtab.physics.rotation import rotation_matrix
    p = np.array([0.003, -0.004, 0.0, roll, pitch, yaw])
    R = rotation_matrix(roll, pitch, yaw)
    a, ro = coil.straight_half_length, coil.outer_corner_radius
    sup = a * (abs(R[0, 2]) + abs(R[1, 2])) + ro * math.hypot(R[0, 2], R[1, 2])
    # depth of coil c's nearest top point = -0.0127 - (R^T (c - p))_z - sup, linear in p_z (coefficient R22)
    az0 = (coils - p[:3]) @ R[:, 2]
    p[2] = (gap + 0.0127 + az0.max() + sup) / R[2, 2]
    return p


def _halbach_rows(quick):
    """Halbach 36-coil K on one core: map model vs the direct path, preparation, accuracy."""
    from wrenchtab.physics import fieldmap
    from wrenchtab.physics.fieldmap import MapSettings
    st = "magfloor"
    coils = np.array([[(i - 2.5) * 0.0762, (j - 2.5) * 0.0762, 0.0] for i in range(6) for j in range(6)])
    rows, notes = [], []
    if quick:  # a small map (one gap, no tilt), built cold: seconds
        settings = MapSettings(min_gap=1.8e-3, max_gap=2.6e-3, max_tilt=0.0)
        cases = [(0.002, 0.0, 0.0)]
    else:
        settings = MapSettings()
        cases = [(g, 0.0, 0.0) for g in (0.0005, 0.001, 0.002, 0.004, 0.008)]
        cases += [(g, 1.5 * DEG, -1.0 * DEG) for g in (0.0005, 0.001, 0.002, 0.004, 0.008)]
    # preparation: cold, in a fresh cache
    old = os.environ.get("WRENCHTAB_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WRENCHTAB_CACHE"] = tmp
        fieldmap.forget_loaded()
        t0 = time.perf_counter()
        wm = WrenchModel("halbach", st, FieldModel("map", map=settings))
        t_prep = time.perf_counter() - t0
        meta = wm.field_map.meta
        size = meta["bytes"]
        if old is None:
            del os.environ["WRENCHTAB_CACHE"]
        else:
            os.environ["WRENCHTAB_CACHE"] = old
    import numba
    threads = numba.get_num_threads()
    notes.append(f"map preparation (cold, empty cache, {threads} threads, compilation included): {t_prep:.1f} s, "
                 f"{size / 1e6:.0f} MB ({meta['plan']['top_levels']} top / {meta['plan']['bottom_levels']} bottom "
                 f"field levels{', moment maps' if settings.max_tilt > 0 else ''}); later runs load it from the "
                 "cache in well under a second")
    direct = WrenchModel("halbach", st, FieldModel("exact"))
    coil = direct.stator.coil
    # direct path, one core, at the first case (its cost does not depend on the gap)
    p0 = _halbach_pose(coil, *cases[0][:1], 0.0, 0.0, 0.3, coils)
    n_direct = 2 if quick else 36
    direct.compute(p0[None], coils[None, :1], serial=True)
    t_dir, _ = median_time(lambda: direct.compute(p0[None], coils[None, :n_direct], serial=True), 1 if quick else 2)
    t_dir *= 36 / n_direct
    rows.append(["halbach, 36 coils", "direct: exact cuboids, (6, 4, 6) quadrature, 1 core"
                 + ("" if n_direct == 36 else f" ({n_direct} coils x 18)"), f"{t_dir * 1e3:,.0f} ms",
                 f"{1 / t_dir:.2f}", "", "1.0"])
    for gap, roll, pitch in cases:
        p = _halbach_pose(coil, gap, roll, pitch, 0.3, coils)
        wm.compute(p[None], coils[None], serial=True)
        t, _ = median_time(lambda: wm.compute(p[None], coils[None], serial=True), 5 if quick else 21)
        tilt = "flat" if roll == 0 and pitch == 0 else f"roll {roll / DEG:g}, pitch {pitch / DEG:g} deg"
        rows.append([f"halbach, 36 coils, gap {gap * 1e3:g} mm, {tilt}", "field maps, 1 core", f"{t * 1e3:.2f} ms",
                     f"{1 / t:,.0f}", f"{t / 36 * 1e6:.0f} us per coil", f"{t_dir / t:,.0f} x faster"])
    # accuracy against the converged reference (one coil each)
    if REFERENCE.exists() and not quick:
        ref = json.loads(REFERENCE.read_text())
        worst = {}
        for c in ref["cases"]:
            K = wm.compute(np.array([c["pose"]]), np.array([[c["coil_xyz_m"]]]))[0, :, 0]
            e = float(np.linalg.norm(K - c["K"]) / np.linalg.norm(c["K"]))
            key = (c["gap_m"], "flat" if c["orientation"].startswith("flat") else "tilted")
            worst[key] = max(worst.get(key, 0.0), e)
        gaps = sorted({g for g, _ in worst})
        notes.append("map model vs the converged reference (tests/data, max relative Frobenius error per gap over "
                     "centre / edge / corner / outside coils and yaws; flat | tilted up to 2 deg): "
                     + ", ".join(f"{g * 1e3:g} mm {worst[(g, 'flat')]:.1e} | {worst.get((g, 'tilted'), 0):.1e}"
                                 for g in gaps))
        c = next(c for c in ref["cases"] if c["gap_m"] == 0.0005 and c["position"] == "centre"
                 and c["orientation"] == "flat_a")
        K = direct.compute(np.array([c["pose"]]), np.array([[c["coil_xyz_m"]]]))[0, :, 0]
        notes.append(f"direct path at 0.5 mm (centre coil): {np.linalg.norm(K - c['K']) / np.linalg.norm(c['K']):.1e}")
    return rows, notes


def run(quick=False):
    rows, agree, ratio = _four_disc_rows(quick)
    hrows, hnotes = _halbach_rows(quick)
    return {
        "section": "wrench",
        "title": "wrench matrix K: four_disc (16 coils, quadrature [6, 4, 6]) and halbach (36 MagFloor coils, "
                 "direct path vs field maps, one core)",
        "rows": rows + hrows,
        "header": ["case", "method", "median per pose", "poses/s", "extrapolated / per coil", "vs baseline"],
        "notes": "; ".join([f"four_disc: max |K_wrenchtab - K_magpylib| / max |K| = {agree:.1e} (same quadrature "
                            "points)"] + hnotes),
        "ratio": ratio,
    }
