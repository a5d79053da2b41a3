"""The field-map wrench model (``FieldModel("map")``): coils as columns summed from map lookups."""
import sys

import numpy as np

from wrenchtab.errors import PoseError
from wrenchtab.physics.contact import coil_cuts_magnets, coil_frame_nodes
from wrenchtab.physics.kernels import coil_frame as _geometry
from wrenchtab.physics.fieldmap.cache import _SETS, load_or_build
from wrenchtab.physics.fieldmap.column_rules import coil_column_rule
from wrenchtab.physics.fieldmap.kernels import map_coverage as _cover, map_wrench as _fast
from wrenchtab.physics.fieldmap.settings import DEG


def _pack_rules(coil, settings):
    rules = [coil_column_rule(coil, d) for _, d in settings.column_spacing]
    rules.append(coil_column_rule(coil, settings.bottom_column_spacing))
    rules += [coil_column_rule(coil, d) for d in settings.tilt_column_spacing]
    xy = np.ascontiguousarray(np.concatenate([r[0] for r in rules]))
    jv = np.ascontiguousarray(np.concatenate([r[1] for r in rules]))
    off = np.cumsum([0] + [len(r[0]) for r in rules]).astype(np.int64)
    edges = np.array([g for g, _ in settings.column_spacing])
    return (xy, jv, off, edges)


class MapWrenchModel:
    """Field-map wrench of a cuboid mover over a stator's coils (the ``field="map"`` model)."""

    def __init__(self, mover, coil, settings, progress=True, log=None):
        self.mover = mover
        self.coil = coil
        self.settings = settings
        log = log if log is not None else (lambda m: print(m, file=sys.stderr))
        maps = load_or_build(mover, settings, coil.height, progress=progress, log=log)
        self.meta = maps["meta"]
        self.maps = tuple(maps[n] for n in _SETS)
        plan = self.meta["plan"]
        fp = np.asarray(self.meta["footprint_m"])
        a = coil.straight_half_length
        self.geo = np.array([a, coil.outer_corner_radius, coil.height, self.meta["zb_m"], *fp])
        self.rules = _pack_rules(coil, settings)
        self.top_range = tuple(plan["top_depth_m"])
        self.bottom_range = tuple(plan["bottom_depth_m"])
        self.limits = np.array([settings.max_tilt, *self.top_range, *self.bottom_range, settings.extent])

    def describe(self):
        """What was built: ranges, levels, size, where it is cached (not part of the model's identity)."""
        m = self.meta
        return {"cache_path": m.get("cache_path"), "bytes": m.get("bytes"), "build_seconds": m.get("build_seconds"),
                "plan": m.get("plan"), "symmetry": m.get("symmetry"), "lattice_pitch_m": m.get("lattice_pitch_m"),
                "columns": [int(v) for v in np.diff(self.rules[2])]}

    def check_coverage(self, poses, coil_xyz):
        """Raise PoseError when a coil at a pose is outside what the maps cover."""
        s = self.settings
        info = np.zeros(4)
        code = _cover.coverage_status(poses, coil_xyz, self.geo, self.limits, info)
        if code == _cover.COVERED:
            return
        p, c, v, v2 = int(info[0]), int(info[1]), info[2], info[3]
        q = poses[p]
        where = (f"at pose {p} (x, y, z) = ({q[0]:.6g}, {q[1]:.6g}, {q[2]:.6g}) m, (roll, pitch, yaw) = "
                 f"({q[3]:.6g}, {q[4]:.6g}, {q[5]:.6g}) rad")
        if code == _cover.TILT:
            if s.max_tilt == 0:
                raise PoseError(f"{where}: the mover is tilted by {v / DEG:.4g} deg, and this field map was built "
                                "without tilt maps (max_tilt = 0); expected roll = pitch = 0, a map with "
                                "max_tilt > 0, or FieldModel('exact')")
            raise PoseError(f"{where}: mover tilt (angle between its z axis and the coils' axis) = {v / DEG:.4g} deg "
                            f"is beyond the field map's {s.max_tilt / DEG:.4g} deg (the tilt series is validated for "
                            "roll and pitch within +-2 deg); expected a smaller tilt, or FieldModel('exact')")
        cc = coil_xyz[p if coil_xyz.shape[0] != 1 else 0, c]
        where += f", coil of K column {c} (top centre ({cc[0]:.6g}, {cc[1]:.6g}, {cc[2]:.6g}) m)"
        lo, hi = self.top_range
        if code == _cover.TOP_SHALLOW:
            raise PoseError(f"{where}: the coil top reaches {-v * 1e3:.4g} mm above the magnets' bottom plane "
                            f"(extended beside the mover), beyond the field map's reach of {-lo * 1e3:.4g} mm above "
                            "it; expected a smaller tilt, a map with a larger max_height, or FieldModel('exact')")
        if code == _cover.TOP_DEEP:
            raise PoseError(f"{where}: the coil top reaches {v * 1e3:.4g} mm below the magnets' bottom plane, "
                            f"beyond the field map's range [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm; expected a smaller "
                            "gap, a map with a larger max_gap, or FieldModel('exact')")
        if code == _cover.BOTTOM:
            blo, bhi = self.bottom_range
            raise PoseError(f"{where}: the coil bottom spans depths [{v * 1e3:.4g}, {v2 * 1e3:.4g}] mm below the "
                            f"magnets, outside the field map's [{blo * 1e3:.4g}, {bhi * 1e3:.4g}] mm; expected a "
                            "coil of the height the map was built for")
        raise PoseError(f"{where}: the coil reaches |x| or |y| = {v:.4g} m in the mover frame, outside the field "
                        f"map's extent |x|, |y| <= {s.extent:.4g} m; expected a coil nearer the mover, or a map "
                        "with a larger extent")

    def near_magnets(self, poses, coil_xyz):
        """Flat indices p * C + c of the (pose, coil) pairs whose coil top face comes closer to a magnet
        than the maps' smallest depth (``min_gap``: below it, between the magnets and the maps' first
        level, they are not accurate), and of those the pairs whose coil cuts a magnet."""
        lo = self.settings.min_gap
        nodes = coil_frame_nodes(poses, coil_xyz).reshape(-1, 6)
        near = np.flatnonzero(coil_face_gaps_kernel(nodes, self.coil, self.meta["zb_m"]) < lo)
        if len(near):
            near = near[coil_cuts_magnets(self.mover, self.coil, nodes[near], below=lo)]
        cut = near[coil_cuts_magnets(self.mover, self.coil, nodes[near])] if len(near) else near
        return near, cut

    def check_near_magnets(self, poses, coil_xyz):
        """Raise PoseError when a coil cuts a magnet or comes closer to one than the maps serve
        (``near_magnets``)."""
        near, cut = self.near_magnets(poses, coil_xyz)
        if not len(near):
            return near
        i = int(cut[0] if len(cut) else near[0])
        nc = np.shape(coil_xyz)[1]
        p, c = divmod(i, nc)
        q = poses[p]
        cc = np.asarray(coil_xyz)[p if np.shape(coil_xyz)[0] != 1 else 0, c]
        where = (f"at pose {p} (x, y, z) = ({q[0]:.6g}, {q[1]:.6g}, {q[2]:.6g}) m, (roll, pitch, yaw) = "
                 f"({q[3]:.6g}, {q[4]:.6g}, {q[5]:.6g}) rad, coil of K column {c} (top centre ({cc[0]:.6g}, "
                 f"{cc[1]:.6g}, {cc[2]:.6g}) m)")
        if len(cut):
            raise PoseError(f"{where}: the coil's top face reaches into a magnet: the mover cannot be there")
        lo = self.settings.min_gap
        raise PoseError(f"{where}: the coil's top face comes within {lo * 1e3:.4g} mm of a magnet, closer than the "
                        f"field maps serve ({lo * 1e3:.4g} mm, their smallest depth below the magnets); expected a "
                        "larger gap, or FieldModel('exact')")

    def compute(self, poses, coil_xyz, serial=False, strict=True, near=None):
        """K (P, 6, C) for poses (P, 6) and coil top centres (P or 1, C, 3), system frame. With
        ``strict`` a coil closer to the magnets than the maps serve, or cutting one, is an error;
        without (a table's nodes next to contact) the maps' continuation there is returned. With
        ``near`` (a function of the near pairs' poses (n, 6) and coil top centres (n, 1, 3) giving
        their K (n, 6, 1)) the pairs closer than the maps serve take its K, a coil cutting a magnet too
        (a fit's trial step may put one there: its K continues smoothly)."""
        poses = np.ascontiguousarray(poses, dtype=float)
        coil_xyz = np.ascontiguousarray(coil_xyz, dtype=float)
        self.check_coverage(poses, coil_xyz)
        if near is not None:
            close = self.near_magnets(poses, coil_xyz)[0]
        else:
            close = self.check_near_magnets(poses, coil_xyz) if strict else ()
        out = np.empty((poses.shape[0], 6, coil_xyz.shape[1]))
        fn = _fast.map_wrench_batch_serial if serial else _fast.map_wrench_batch
        fn(poses, coil_xyz, self.geo, self.rules, *self.maps, out)
        if len(close):
            p, c = np.divmod(close, coil_xyz.shape[1])
            xyz = coil_xyz[p if coil_xyz.shape[0] != 1 else np.zeros_like(p), c]
            out[p, :, c] = near(np.ascontiguousarray(poses[p]), np.ascontiguousarray(xyz[:, None, :]))[:, :, 0]
        return out



def coil_face_gaps_kernel(nodes, coil, zb):
    """Depth (m) below the magnets' bottom plane z = ``zb`` of each coil-frame node's top face."""
    out = np.empty(len(nodes))
    _geometry.coil_face_gaps(np.ascontiguousarray(nodes), coil.straight_half_length, coil.outer_corner_radius, zb, out)
    return out
