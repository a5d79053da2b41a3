"""Several movers on one stator: joint decoupling where their active coils meet.

Each mover is decoupled by its own table (``Table.decouple``). Two movers *interact* when a coil
pushes on both: a coil of one mover's active set lies within the other's reach. The reach of a
table is its x, y range in the coil's frame, which for the shipped tables is the activation
itself (the rotating square of a coil table, the active array of an array table): a coil within
reach is then an active coil, and two movers interact exactly when their active sets share a coil.
Beyond the reach a coil's column is zero (how much a coil just beyond it still pushes is measured in
``docs/fleet.md``).

Movers that interact form a *group* (the connected components of "shares a coil"). For a group,
the stacked system has one block of six rows per mover (its wrench, about its origin, system
frame) and one column per coil of the union of the group's active sets; the currents are the
minimum-norm solution of the controlled rows, K_c+ = K_c^T (K_c K_c^T)^-1, on rows scaled to unit
norm. A group of one mover is that mover's own ``Decoupling``, bit for bit: movers far apart cost
what they cost alone.
"""
from dataclasses import dataclass
import math

import numpy as np

from wrenchtab.errors import InputError, PoseError
from wrenchtab.physics.mover import ROW_NAMES

from .allocation import allocate_stacked


DEFAULT_CLEARANCE = 0.010   # m, edge to edge


@dataclass
class FleetDecoupling:
    """The joint decoupling of N movers.

    Attributes
    ----------
    coils : ndarray (m,) int
        Stator indices of the union of the movers' active coils, one column each (a group's
        coils together; a lone mover's in its own table's order, empty slots dropped).
    K : ndarray (6 N, m)
        Mover k's wrench (Fx, Fy, Fz in N/A; Tx, Ty, Tz in N m/A, about its origin, system frame)
        in rows 6k .. 6k+5; zero for coils beyond its table's reach.
    K_pinv : ndarray (m, 6 N)
        The joint minimum-norm inverse on the controlled rows, block by group (zero columns for
        uncontrolled rows and between groups): currents = K_pinv @ wrenches.ravel().
    groups : tuple of tuple of int
        The movers decoupled together (a mover alone is a group of one).
    rows : tuple of tuple of str
        Each mover's controlled rows.
    columns : tuple of slice
        Each group's columns of ``coils`` and ``K``.
    singles : tuple of Decoupling or None
        Per mover: its own Decoupling when it is alone in its group, else None (overwritten by
        the fleet's next ``decouple``).
    """

    coils: np.ndarray
    K: np.ndarray
    K_pinv: np.ndarray
    groups: tuple
    rows: tuple
    columns: tuple
    singles: tuple

    @property
    def n_movers(self):
        return len(self.rows)

    def _controlled(self):
        """Indices into the 6 N rows of every mover's controlled rows."""
        return np.array([6 * k + ROW_NAMES.index(r) for k, rs in enumerate(self.rows) for r in rs], dtype=np.int64)

    def currents(self, wrenches, limit=None, method="pinv"):
        """Coil currents (m,) in A giving each mover its wrench.

        ``wrenches`` (N, 6): the wrench each mover must receive from the coils (N, N m; rows a
        mover does not control are ignored). Without ``limit``: K_pinv @ wrenches. With ``limit``
        (A, a scalar or one per coil of ``coils``), each group is allocated within the limits by
        ``method`` ("pinv", "recalc", "optimal"; ``wrenchtab.allocate_currents``) on its stacked
        controlled rows.
        """
        if limit is not None:
            return self.allocate(wrenches, limit, method)[0]
        w = self._wrenches(wrenches)
        i = np.empty(self.coils.size)
        for g, sl, d in zip(self.groups, self.columns, (self.singles[g[0]] for g in self.groups)):
            if d is not None:   # a mover alone: its own Decoupling's currents, bit for bit
                i[sl] = d.currents(w[6 * g[0]:6 * g[0] + 6])[d.coils >= 0]
                continue
            rows = np.array([6 * k + ROW_NAMES.index(r) for k in g for r in self.rows[k]], dtype=np.int64)
            with np.errstate(over="ignore", invalid="ignore"):
                i[sl] = self.K_pinv[sl][:, rows] @ w[rows]
        if not np.all(np.isfinite(i)):
            raise InputError("wrenches are too large: their currents overflow")
        return i

    def allocate(self, wrenches, limit, method="optimal"):
        """(currents (m,), [Allocation per group]): each group within ``limit`` by ``method``."""
        w = self._wrenches(wrenches)
        lim = np.broadcast_to(np.asarray(limit, dtype=float), self.coils.shape) if np.ndim(limit) == 0 else \
            np.asarray(limit, dtype=float)
        if lim.shape != self.coils.shape:
            raise InputError(f"limit has shape {lim.shape}; expected a scalar or ({self.coils.size},) per coil in A")
        out = np.zeros(self.coils.size)
        allocs = []
        for g, sl in zip(self.groups, self.columns):
            rows = np.array([6 * k + ROW_NAMES.index(r) for k in g for r in self.rows[k]], dtype=np.int64)
            a = allocate_stacked(self.K[rows, sl], w[rows], np.ascontiguousarray(lim[sl]), method)
            out[sl] = a.currents
            allocs.append(a)
        return out, allocs

    def _wrenches(self, wrenches):
        try:
            w = np.asarray(wrenches, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"wrenches = {wrenches!r:.60}; expected ({self.n_movers}, 6) numbers (N, N m)") from None
        if w.shape != (self.n_movers, 6):
            raise InputError(f"wrenches have shape {w.shape}; expected ({self.n_movers}, 6): Fx, Fy, Fz (N), "
                             "Tx, Ty, Tz (N m) per mover")
        if not np.all(np.isfinite(w)):
            raise InputError("wrenches are not finite; expected finite forces (N) and torques (N m)")
        w = w.reshape(-1).copy()
        keep = np.zeros(w.size, dtype=bool)
        keep[self._controlled()] = True
        w[~keep] = 0.0
        return w


def footprint(mover, pose):
    """Corners (4, 2) of ``mover``'s magnet footprint at ``pose`` (m, rad), system frame, counter-
    clockwise (tilt ignored: the movers fly level)."""
    x0, x1, y0, y1 = mover.xy_bounds()
    c, s = math.cos(pose[5]), math.sin(pose[5])
    local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2], dtype=float)


def _overlap(a, b):
    """True when convex polygons a, b (k, 2) overlap (separating-axis test)."""
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def _point_segment(p, a, b):
    ab = b - a
    t = min(1.0, max(0.0, float((p - a) @ ab) / float(ab @ ab)))
    return float(np.hypot(*(p - a - t * ab)))


def edge_clearance(a, b):
    """Smallest distance (m) between convex polygons a, b (k, 2); 0 when they overlap."""
    if _overlap(a, b):
        return 0.0
    d = math.inf
    for P, Q in ((a, b), (b, a)):
        for p in P:
            for i in range(len(Q)):
                d = min(d, _point_segment(p, Q[i], Q[(i + 1) % len(Q)]))
    return d


class Fleet:
    """N movers on one stator, each with its table (the same table may serve several).

    Parameters
    ----------
    tables : sequence of Table
        One per mover, all of one stator.
    clearance : float
        Smallest edge-to-edge distance (m) between two movers' magnet footprints that
        ``decouple`` accepts (default 10 mm); closer or overlapping poses are refused.

    Examples
    --------
    ``fleet = wrenchtab.Fleet([table, table]); d = fleet.decouple(poses); i = d.currents(w)``
    """

    def __init__(self, tables, clearance=DEFAULT_CLEARANCE):
        from .table import Table
        tables = list(tables)
        if not tables or not all(isinstance(t, Table) for t in tables):
            raise InputError(f"tables = {tables!r:.80}; expected a non-empty sequence of wrenchtab Tables "
                             "(wrenchtab.load(path)), one per mover")
        st = tables[0].stator
        for k, t in enumerate(tables):
            if t.stator.name != st.name or t.stator.n_coils != st.n_coils:
                raise InputError(f"table {k} ({t.path}) is for stator {t.stator.name!r}, table 0 for {st.name!r}; "
                                 "expected the movers of one fleet on one stator")
        if not (isinstance(clearance, (int, float)) and math.isfinite(clearance) and clearance >= 0):
            raise InputError(f"clearance = {clearance!r} m; expected a finite distance >= 0")
        self.tables = tables
        self.clearance = float(clearance)
        self.stator = st
        self._outs = [None] * len(tables)

    @property
    def n_movers(self):
        return len(self.tables)

    def _poses(self, poses):
        try:
            P = np.asarray(poses, dtype=float)
        except (TypeError, ValueError):
            raise PoseError(f"poses = {poses!r:.60}; expected ({self.n_movers}, 6) numbers: x, y, z (m), "
                            "roll, pitch, yaw (rad) per mover") from None
        if P.shape != (self.n_movers, 6):
            raise PoseError(f"poses have shape {P.shape}; expected ({self.n_movers}, 6): one pose per mover")
        return P

    def check_separation(self, poses):
        """Refuse (PoseError) two movers whose footprints overlap or come closer than the clearance."""
        P = self._poses(poses)
        fp = [footprint(t.mover, p) for t, p in zip(self.tables, P)]
        for a in range(len(fp)):
            for b in range(a + 1, len(fp)):
                if np.max(np.abs(P[a, :2] - P[b, :2])) > 2 * (np.abs(fp[a] - P[a, :2]).max()
                                                            + np.abs(fp[b] - P[b, :2]).max()) + self.clearance:
                    continue
                d = edge_clearance(fp[a], fp[b])
                if d == 0.0:
                    raise PoseError(f"movers {a} and {b} overlap (centres {P[a, :2].round(4).tolist()} and "
                                    f"{P[b, :2].round(4).tolist()} m); expected at least {self.clearance * 1e3:g} mm "
                                    "between their magnets")
                if d < self.clearance:
                    raise PoseError(f"movers {a} and {b} are {d * 1e3:.1f} mm apart edge to edge; expected at least "
                                    f"{self.clearance * 1e3:g} mm (the fleet's clearance)")

    def decouple(self, poses, clamp=False):
        """The joint decoupling (``FleetDecoupling``) at ``poses`` (N, 6): m, rad per mover."""
        P = self._poses(poses)
        self.check_separation(P)
        singles = []
        for k, t in enumerate(self.tables):
            try:
                d = t.decouple(P[k], clamp=clamp, out=self._outs[k])
            except PoseError as exc:
                raise type(exc)(f"mover {k}: {exc}") from None
            self._outs[k] = d
            singles.append(d)
        sets = [d.coils[d.coils >= 0] for d in singles]
        groups = _groups(sets)
        blocks, columns, coils_all = [], [], []
        for g in groups:
            if len(g) == 1:
                d = singles[g[0]]
                use = d.coils >= 0
                blocks.append((g, d.coils[use], d.K[:, use], d.K_pinv[use]))
            else:
                blocks.append((g,) + _joint(g, singles, sets))
        m = sum(b[1].size for b in blocks)
        N = self.n_movers
        K = np.zeros((6 * N, m))
        Kp = np.zeros((m, 6 * N))
        col = 0
        for g, coils, Kg, Kpg in blocks:
            n = coils.size
            if len(g) == 1:
                k = g[0]
                K[6 * k:6 * k + 6, col:col + n] = Kg
                rows = [6 * k + ROW_NAMES.index(r) for r in singles[k].rows]
                Kp[col:col + n, rows] = Kpg
            else:
                rows = [6 * k + i for k in g for i in range(6)]
                K[np.ix_(rows, range(col, col + n))] = Kg
                crow = [6 * k + ROW_NAMES.index(r) for k in g for r in singles[k].rows]
                Kp[np.ix_(range(col, col + n), crow)] = Kpg
            coils_all.append(coils)
            columns.append(slice(col, col + n))
            col += n
        alone = [None] * N
        for g in groups:
            if len(g) == 1:
                alone[g[0]] = singles[g[0]]
        return FleetDecoupling(np.concatenate(coils_all).astype(np.int64), K, Kp, tuple(groups),
                               tuple(d.rows for d in singles), tuple(columns), tuple(alone))


def _groups(sets):
    """Connected components of movers whose coil sets intersect, each sorted, ordered by first mover."""
    n = len(sets)
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    owner = {}
    for k, s in enumerate(sets):
        for c in s.tolist():
            if c in owner:
                ra, rb = find(owner[c]), find(k)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
            else:
                owner[c] = k
    comp = {}
    for k in range(n):
        comp.setdefault(find(k), []).append(k)
    return [tuple(v) for _, v in sorted(comp.items())]


def _joint(g, singles, sets):
    """(coils, K (6 |g|, m), K_c+ (m, r_total)) of a group: the union of its coils in stator order."""
    coils = np.unique(np.concatenate([sets[k] for k in g]))
    pos = {c: i for i, c in enumerate(coils.tolist())}
    K = np.zeros((6 * len(g), coils.size))
    for b, k in enumerate(g):
        d = singles[k]
        use = np.flatnonzero(d.coils >= 0)
        K[6 * b:6 * b + 6, [pos[c] for c in d.coils[use].tolist()]] = d.K[:, use]
    rows = [6 * b + ROW_NAMES.index(r) for b, k in enumerate(g) for r in singles[k].rows]
    A = K[rows]
    scale = 1.0 / np.linalg.norm(A, axis=1)
    As = A * scale[:, None]
    G = As @ As.T
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        raise PoseError(f"movers {list(g)}: their joint wrench matrix is singular (the shared coils cannot give "
                        "every mover every controlled row)") from None
    Y = np.linalg.solve(L.T, np.linalg.solve(L, As))     # (As As^T)^-1 As
    return coils, K, (Y * scale[:, None]).T
