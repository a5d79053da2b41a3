"""The runtime against an independent implementation, off the grid nodes.

The reference here shares no code with the runtime kernels (``wrenchtab.runtime.kernels``): the active array is the nearest of
the array centres computed from the stator's coil positions, the first-quadrant pose comes from
scipy's Rotation (S R re-expressed as intrinsic x-y-z angles), the interpolation is scipy's
RegularGridInterpolator over the node values read from the HDF5 file, the columns are remapped
by matching rotated coil positions, and K+ is numpy.linalg.pinv.
"""
import math

import h5py
import numpy as np
import pytest
from scipy.interpolate import interp1d, CubicSpline, RegularGridInterpolator
from scipy.spatial.transform import Rotation

from wrenchtab.analysis.verify import sample_poses
from wrenchtab.physics.mover import ROW_NAMES


class Reference:
    """Paper Steps 1-4 written plainly."""

    def __init__(self, tbl):
        with h5py.File(tbl.path, "r") as f:
            names = [n.decode() if isinstance(n, bytes) else n for n in f["axes"]]
            order = [a for a in ("x", "y", "z", "roll", "pitch", "yaw") if a in names]
            self.axes = [f["axes"][a][...] for a in order]
            K = f["K"][...].astype(float)
            valid = f["valid"][...].astype(bool)
            self.local = f["coil_centers"][...][:, :2]
        self.methods = list(tbl.interpolation)
        self.period = tbl.yaw_period if len(self.axes) == 6 else None
        # along a cubic axis the runtime's splines read the valid nodes only: the others are replaced
        # by the line's piecewise-linear continuation of its valid nodes (scipy's interp1d here)
        for a in [d for d, m in enumerate(self.methods) if m == "cubic"]:
            K, valid = self._continue(K, valid, a, bool(a == 5 and self.period))
        self.K = K
        self.rgi = (RegularGridInterpolator(self.axes, K, method="linear", bounds_error=True)
                    if set(self.methods) == {"linear"} else self.tensor_interpolate)
        st = tbl.stator.with_coil_positions(None)
        n = st.array_size
        grid = st.ideal_coil_centers()[:, :2].reshape(st.n_rows, st.n_columns, 2)
        # centre of every n x n block of coils: (block row, block column) -> (x, y)
        self.centers = np.array([[grid[r:r + n, c:c + n].reshape(-1, 2).mean(axis=0)
                                  for c in range(st.n_columns - n + 1)] for r in range(st.n_rows - n + 1)])
        self.n, self.ncol = n, st.n_columns
        self.rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]

    def _continue(self, K, valid, a, periodic):
        x = self.axes[a]
        Kl = np.moveaxis(K, a, -3).copy()  # (..., n, 6, coils)
        vl = np.moveaxis(valid, a, -1).copy()
        for idx in np.ndindex(vl.shape[:-1]):
            ok = vl[idx]
            if ok.all() or not ok.any():
                continue
            xs, ys = x[ok], Kl[idx][ok]
            if periodic:  # the line's valid nodes one period either side (the last node is the first)
                span = x[-1] - x[0]
                keep = xs < x[-1] - 1e-12
                xs = np.concatenate([xs[keep] - span, xs[keep], xs[keep] + span])
                ys = np.concatenate([ys[keep]] * 3)
            if len(xs) == 1:
                Kl[idx][~ok] = ys[0]
            else:
                Kl[idx][~ok] = interp1d(xs, ys, axis=0, fill_value="extrapolate", assume_sorted=True)(x[~ok])
            vl[idx] = True
        return np.moveaxis(Kl, -3, a), np.moveaxis(vl, -1, a)

    def tensor_interpolate(self, points):
        """The tensor product of 1-D interpolants at each of ``points`` (P, ndim): linear along a
        linear axis (its two bracketing nodes), scipy's CubicSpline along a cubic one
        (not-a-knot; periodic along yaw)."""
        out = []
        for q in points:
            v = self.K
            axes = list(range(len(self.axes)))
            for a in [d for d in axes if self.methods[d] == "linear"][::-1]:  # linear axes first, as slices
                x = self.axes[a]
                i = int(np.clip(np.searchsorted(x, q[a], side="right") - 1, 0, len(x) - 2))
                t = (q[a] - x[i]) / (x[i + 1] - x[i])
                v = (1 - t) * np.take(v, i, axis=a) + t * np.take(v, i + 1, axis=a)
            remaining = [d for d in axes if self.methods[d] != "linear"]
            for a in remaining[::-1]:
                periodic = a == 5 and self.period
                v = CubicSpline(self.axes[a], v, axis=remaining.index(a), bc_type="periodic" if periodic else "not-a-knot")(q[a])
            out.append(v)
        return np.array(out)

    def array(self, xy):
        """(block row, block column) of the nearest array centre."""
        cx, cy = self.centers[0, :, 0], self.centers[:, 0, 1]
        return int(np.argmin(np.abs(cy - xy[1]))), int(np.argmin(np.abs(cx - xy[0])))

    def coils(self, br, bc):
        return np.array([(br + m // self.n) * self.ncol + bc + m % self.n for m in range(self.n * self.n)])

    def q1(self, poses, centers):
        """(k, Q1 poses) of ``poses`` (P, 6) relative to ``centers`` (P, 2)."""
        d = poses[:, :2] - centers
        k = np.where((d[:, 0] >= 0) & (d[:, 1] >= 0), 0, np.where(d[:, 0] < 0, np.where(d[:, 1] >= 0, 1, 2), 3))
        S = Rotation.from_euler("z", (-k * math.pi / 2)[:, None])
        angles = (S * Rotation.from_euler("XYZ", poses[:, 3:6])).as_euler("XYZ")
        xy = np.einsum("pij,pj->pi", S.as_matrix()[:, :2, :2], d)
        q = np.column_stack([xy, poses[:, 2], angles[:, :2]])
        if self.period:
            q = np.column_stack([q, angles[:, 2] % self.period])
        return k, q

    def decouple_many(self, poses, offsets=None):
        """Per pose (coils, K, K+, quadrant k of the pose); with ``offsets`` (stator coils, 3) each
        column is the table's at the pose relative to its measured coil."""
        arrays = [self.array(p) for p in poses]
        coils = np.array([self.coils(*a) for a in arrays])              # (P, n)
        centers = np.array([self.centers[a] for a in arrays])           # (P, 2)
        P, n = coils.shape
        rel = np.repeat(poses[:, None, :], n, axis=1).copy()            # (P, n, 6): each column's pose
        if offsets is not None:
            rel[:, :, :3] -= offsets[coils]
        k, q = self.q1(rel.reshape(-1, 6), np.repeat(centers, n, axis=0))
        values = self.rgi(q).reshape(P, n, 6, n)                         # the table at each column's pose
        S = Rotation.from_euler("z", (-k * math.pi / 2)[:, None]).as_matrix()       # (P n, 3, 3)
        targets = np.einsum("qij,qj->qi", S[:, :2, :2], np.tile(self.local, (P, 1)))
        j = np.argmin(np.linalg.norm(self.local[None] - targets[:, None], axis=2), axis=1)
        assert np.abs(self.local[j] - targets).max() < 1e-9
        cols = values.reshape(P * n, 6, n)[np.arange(P * n), :, j]      # (P n, 6)
        St = np.transpose(S, (0, 2, 1))
        back = np.concatenate([np.einsum("qij,qj->qi", St, cols[:, :3]), np.einsum("qij,qj->qi", St, cols[:, 3:])], 1)
        K = back.reshape(P, n, 6).transpose(0, 2, 1)
        pinv = np.array([np.linalg.pinv(Kp[self.rows]) for Kp in K])
        k0, _ = self.q1(poses, centers)
        return coils, K, pinv, k0, arrays


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _check(tbl, poses, ref, offsets=None, min_arrays=4):
    """Runtime = reference on every pose, and every quadrant of at least ``min_arrays`` arrays seen."""
    many = tbl.decouple_many(poses)
    assert (many["status"] == 0).all()
    coils, K, Kp, k, arrays = ref.decouple_many(poses, offsets)
    np.testing.assert_array_equal(many["coils"], coils)
    worst_k = max(_rel(a, b) for a, b in zip(many["K"], K))
    worst_p = max(_rel(a, b) for a, b in zip(many["K_pinv"], Kp))
    assert worst_k <= 1e-12, worst_k
    assert worst_p <= 1e-10, worst_p
    quadrants = {}
    for a, kk in zip(arrays, k):
        quadrants.setdefault(a, set()).add(int(kk))
    full = [a for a, ks in quadrants.items() if len(ks) == 4]
    assert len(full) >= min_arrays, f"only {len(full)} arrays had poses in all four quadrants"


@pytest.mark.parametrize("mover", ["four_disc", "single_disc"])
def test_paper_tables_equal_scipy_off_grid(tables, mover):
    tbl = tables[mover]
    poses = sample_poses(tbl, 400, seed=21)
    _check(tbl, poses, Reference(tbl))


def test_six_by_six_halbach_table_equals_scipy_off_grid(halbach_table):
    tbl = halbach_table
    assert tbl.n_coils == 36 and tbl.stator.array_size == 6
    from wrenchtab.analysis.verify import workspace
    box = workspace(tbl)
    box["x"], box["y"] = (-0.12, 0.12), (-0.73, -0.6)  # a few arrays, up to the floor's last one
    poses = np.vstack([sample_poses(tbl, 150, seed=22, box=box), sample_poses(tbl, 100, seed=25)])
    _check(tbl, poses, Reference(tbl))
    d = tbl.decouple(poses[0])
    assert d.coils.shape == (36,) and d.K.shape == (6, 36) and d.K_pinv.shape == (36, 6)


@pytest.mark.parametrize("which", ["four_disc", "halbach"])
def test_measured_coil_path_equals_scipy_off_grid(tables, halbach_table, which):
    tbl = tables[which] if which in tables else halbach_table
    rng = np.random.default_rng(23)
    ideal = tbl.stator
    lim_xy, lim_z = tbl.coil_offset_limits()
    off = np.column_stack([rng.uniform(-0.8, 0.8, (ideal.n_coils, 2)) * lim_xy,
                           rng.uniform(-0.3, 0.3, ideal.n_coils) * lim_z])
    tbl.set_coil_positions(ideal.coil_centers() + off)
    try:
        from wrenchtab.analysis.verify import workspace
        box = workspace(tbl)
        z = tbl.axes["z"]
        box["z"] = (z[0] + lim_z * 0.35, z[-1] - lim_z * 0.35)  # every coil's relative z in range
        if tbl.stator.n_columns > 8:
            box["x"], box["y"] = (-0.12, 0.12), (-0.12, 0.12)
        poses = sample_poses(tbl, 250, seed=24, box=box)
        _check(tbl, poses, Reference(tbl), offsets=off)
    finally:
        tbl.set_coil_positions(None)


def test_odd_array_size_equals_scipy_off_grid_and_exports(tmp_path):
    """An odd n (3 x 3: the array centred on a coil centre) through build, runtime and C export."""
    import shutil

    import wrenchtab
    from wrenchtab.export.c_export import check_export, export_c
    from wrenchtab.tables.builder import build
    from wrenchtab.tables.spec import spec_from_dict
    ax = lambda a, b, st, u: dict(start=a, stop=b, step=st, units=u)
    spec = spec_from_dict({"name": "four_disc_3x3", "mover": "four_disc", "stator": "proto64", "array_size": 3,
                           "model": {"field": "exact", "quadrature_order": [2, 2, 2]},
                           "axes": {"x": ax(0.0, 40.0, 20.0, "mm"), "y": ax(0.0, 40.0, 20.0, "mm"),
                                    "z": ax(20.0, 30.0, 10.0, "mm"), "roll": ax(-10.0, 10.0, 20.0, "deg"),
                                    "pitch": ax(-10.0, 10.0, 20.0, "deg"), "yaw": ax(0.0, 90.0, 45.0, "deg")}})
    build(spec, tmp_path / "t.h5")
    tbl = wrenchtab.load(tmp_path / "t.h5")
    assert tbl.n_coils == 9
    xg, _ = tbl.stator.array_centers()
    cols = tbl.stator.column_x()
    assert all(np.isclose(cols, x, atol=1e-12).any() for x in xg)  # an odd array is centred on a coil
    poses = sample_poses(tbl, 300, seed=26)
    _check(tbl, poses, Reference(tbl))
    if shutil.which("gcc"):
        export_c(tbl.path, tmp_path / "c", table=tbl)
        res = check_export(tbl, tmp_path / "c", n=200)
        assert res["ok"] and res["K_rel_max"] == 0.0 and res["K_pinv_rel_max"] == 0.0
