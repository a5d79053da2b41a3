"""Several movers on one stator: joint decoupling where their active coils meet.

Each mover is decoupled by its own table (``Table.decouple``). Two movers *interact* when a coil
pushes on both: a coil of one mover's active set lies within the other's reach. The reach of a
coil table is its x, y range in the coil's frame (``Table.reach``): the shipped Halbach table's is
its activation square rounded up to its grid (204 against 203.2 mm); a spec may give a wider range
for fleet use, and a mover's rows then also hold its columns of the other movers' coils between its
square and its reach (``kernels.coil_lookup.link_columns``). An array table's reach is its active
array. Beyond the reach a coil's column is zero (how much a coil just beyond it still pushes is
measured in ``docs/fleet.md``).

Movers that interact form a *group* (the connected components of "a coil pushes on both"). For a group,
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
from wrenchtab.physics.footprint import edge_clearance, footprint  # noqa: F401  (footprint: part of this module's API)
from wrenchtab.physics.mover import ROW_NAMES

from .allocation import allocate_stacked
from .kernels import coil_lookup as _fast_coil, fleet as _fast, interaction as _fast_inter, layout as L


DEFAULT_CLEARANCE = 0.010   # m, edge to edge
_F64 = np.dtype(np.float64)
INTERACTION_CUTOFF = 0.2     # m, edge to edge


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
    interaction : ndarray (N, 6)
        The wrench the other movers exert on each (N, N m; torque about its origin, system frame)
        from the fleet's interaction table; zero when the fleet has none.
    """

    coils: np.ndarray
    K: np.ndarray
    K_pinv: np.ndarray
    groups: tuple
    rows: tuple
    columns: tuple
    interaction: np.ndarray = None

    @property
    def n_movers(self):
        return len(self.rows)

    def _controlled(self, movers=None):
        """Indices into the 6 N rows of the controlled rows of ``movers`` (default all)."""
        movers = range(self.n_movers) if movers is None else movers
        return np.array([6 * k + ROW_NAMES.index(r) for k in movers for r in self.rows[k]], dtype=np.int64)

    def currents(self, wrenches, limit=None, method="pinv", interaction=True):
        """Coil currents (m,) in A giving each mover its wrench.

        ``wrenches`` (N, 6): the wrench each mover must receive in total (N, N m; rows a mover
        does not control are ignored). ``interaction``: the wrench the other movers already exert
        on each, which the coils then need not supply (fed forward: the coils give ``wrenches -
        interaction``): True (default) this decoupling's own (``interaction``, from the fleet's
        interaction table; zero without one), False none, or an (N, 6) array, e.g.
        ``Fleet.interaction(poses, model="exact")``. Without ``limit``: K_pinv @ w.
        With ``limit`` (A, a scalar or one per coil of ``coils``), each group is allocated within the limits by
        ``method`` ("pinv", "recalc", "optimal"; ``wrenchtab.allocate_currents``) on its stacked
        controlled rows.
        """
        if limit is not None:
            return self.allocate(wrenches, limit, method, interaction)[0]
        w = self._wrenches(wrenches, interaction)
        i = np.empty(self.coils.size)
        for g, sl in zip(self.groups, self.columns):
            rows = self._controlled(g)
            with np.errstate(over="ignore", invalid="ignore"):
                i[sl] = self.K_pinv[sl][:, rows] @ w[rows]
        if not np.all(np.isfinite(i)):
            raise InputError("wrenches are too large: their currents overflow")
        return i

    def allocate(self, wrenches, limit, method="optimal", interaction=True):
        """(currents (m,), [Allocation per group]): each group within ``limit`` by ``method``
        (``interaction`` fed forward as in ``currents``)."""
        w = self._wrenches(wrenches, interaction)
        lim = np.broadcast_to(np.asarray(limit, dtype=float), self.coils.shape) if np.ndim(limit) == 0 else \
            np.asarray(limit, dtype=float)
        if lim.shape != self.coils.shape:
            raise InputError(f"limit has shape {lim.shape}; expected a scalar or ({self.coils.size},) per coil in A")
        out = np.zeros(self.coils.size)
        allocs = []
        for g, sl in zip(self.groups, self.columns):
            rows = self._controlled(g)
            a = allocate_stacked(self.K[rows, sl], w[rows], np.ascontiguousarray(lim[sl]), method)
            out[sl] = a.currents
            allocs.append(a)
        return out, allocs

    def _wrenches(self, wrenches, interaction=None):
        w = self._per_mover(wrenches, "wrenches")
        if interaction is True:
            interaction = self.interaction
        if interaction is not None and interaction is not False:
            w = w - self._per_mover(interaction, "interaction")
        w = w.reshape(-1).copy()
        keep = np.zeros(w.size, dtype=bool)
        keep[self._controlled()] = True
        w[~keep] = 0.0
        return w

    def _per_mover(self, v, what):
        try:
            w = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{what} = {v!r:.60}; expected ({self.n_movers}, 6) numbers (N, N m)") from None
        if w.shape != (self.n_movers, 6):
            raise InputError(f"{what} have shape {w.shape}; expected ({self.n_movers}, 6): Fx, Fy, Fz (N), "
                             "Tx, Ty, Tz (N m) per mover")
        if not np.all(np.isfinite(w)):
            raise InputError(f"{what} are not finite; expected finite forces (N) and torques (N m)")
        return w


class Fleet:
    """N movers on one stator, each with its table (the same table may serve several).

    Parameters
    ----------
    tables : sequence of Table
        One per mover, all of one stator.
    clearance : float
        Smallest edge-to-edge distance (m) between two movers' magnet footprints that
        ``decouple`` accepts (default 10 mm); closer or overlapping poses are refused.
    interaction : InteractionTable, path, or sequence of them, optional
        The mover-mover wrench at run time (``wrenchtab build-interaction``): one table for every
        ordered pair of the fleet's movers (one table serves all pairs of movers of one kind).
        ``decouple`` then gives each decoupling its ``interaction``, which ``currents`` feeds forward.

    Examples
    --------
    ``fleet = wrenchtab.Fleet([table, table]); d = fleet.decouple(poses); i = d.currents(w)``
    """

    def __init__(self, tables, clearance=DEFAULT_CLEARANCE, interaction=None):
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
        N = len(tables)
        n = max(t.n_coils for t in tables)
        # a coil table that reaches beyond its activation square gives its mover the columns of
        # other movers' coils there: up to all of theirs, in the slots after its own
        self._reach = [t.reach is not None and t.reach > t.activation[0] for t in tables]
        W = n + (N - 1) * n if N > 1 and any(self._reach) else n
        self._K = np.zeros((N, 6, W))
        self._KpT = np.zeros((N, 6, W))
        self._coils = np.full((N, W), -1, dtype=np.int64)
        self._col = np.zeros(7)
        self._n = n
        self._rows = np.array([[1 if r in t.controlled_rows else 0 for r in ROW_NAMES] for t in tables],
                              dtype=np.int64)
        self._owner = np.full(st.n_coils, -1, dtype=np.int64)
        self._colof = np.full(st.n_coils, -1, dtype=np.int64)
        self._parent = np.zeros(N, dtype=np.int64)
        self._out_coils = np.zeros(N * n, dtype=np.int64)
        self._out_K = np.zeros((6 * N, N * n))
        self._out_Kp = np.zeros((N * n, 6 * N))
        self._group = np.zeros(N, dtype=np.int64)
        self._work = np.zeros(_fast.work_size(N, n))
        # one table for every mover: the whole cycle in one kernel call, on stacked buffers;
        # else each table's decouple_into on its own buffers, then the join
        self._one = tables[0] if all(t is tables[0] for t in tables) else None
        if self._one is not None:
            buf, _ = tables[0].buffers()
            lay = tables[0].layout
            self._bufs_all = np.zeros((N, buf.size))
            self._k_off, self._kp_off = lay["K"].start, lay["K_pinv_T"].start
        else:
            self._bufs = [t.buffers() for t in tables]
        self._status = np.zeros(N, dtype=np.int64)
        self._shape = (N, 6)
        self._bounds = np.array([t.mover.xy_bounds() for t in tables])
        # circumscribed radius of each footprint about its mover's origin
        self._radius = np.hypot(np.abs(self._bounds[:, :2]).max(axis=1), np.abs(self._bounds[:, 2:]).max(axis=1))
        self._corners = np.zeros((2, 4, 2))
        self._found = np.zeros(3)
        self._inter = np.zeros((N, 6))
        self._setup_interaction(interaction)

    def _setup_interaction(self, interaction):
        """The interaction table of each ordered pair (source a, target b), or none at all."""
        from .interaction import InteractionTable
        self._pair_tables = None
        self._inter_one = None
        if interaction is None:
            return
        its = [interaction] if isinstance(interaction, (InteractionTable, str)) or hasattr(interaction, "__fspath__") \
            else list(interaction)
        its = [it if isinstance(it, InteractionTable) else InteractionTable.load(it) for it in its]
        N = self.n_movers
        pairs = [[None] * N for _ in range(N)]
        for a in range(N):
            for b in range(N):
                if a == b:
                    continue
                found = [it for it in its if it.serves(self.tables[a].mover, self.tables[b].mover)]
                if not found:
                    raise InputError(f"no interaction table serves mover {a} ({self.tables[a].mover.name}) acting on "
                                     f"mover {b} ({self.tables[b].mover.name}); expected one for every pair of the "
                                     "fleet's movers (wrenchtab build-interaction)")
                it = found[0]
                if it.c_min > self.clearance:
                    raise InputError(f"clearance = {self.clearance * 1e3:g} mm is below the smallest clearance of the "
                                     f"interaction table ({it.c_min * 1e3:g} mm{', ' + it.path if it.path else ''}); "
                                     "expected a fleet clearance the table serves")
                pairs[a][b] = it
        self._pair_tables = pairs
        used = {id(it) for row in pairs for it in row if it is not None}
        self._inter_one = pairs[0][1] if N > 1 and len(used) == 1 else None
        self._pair = np.zeros(6)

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
        return np.ascontiguousarray(P)

    def check_separation(self, poses):
        """Refuse (PoseError) two movers whose footprints overlap or come closer than the clearance."""
        P = self._poses(poses)
        code = _fast.check_separation(P, self._bounds, self._radius, self.clearance, self._corners, self._found)
        if code:
            raise self._separation_error(code, P)

    def _separation_error(self, code, P):
        a, b, d = int(self._found[0]), int(self._found[1]), float(self._found[2])
        if code == L.ERR_NONFINITE:
            return PoseError(f"mover {a}: pose {P[a].tolist()} is not finite; expected finite numbers (m, rad)")
        if code == L.ERR_OVERLAP:
            return PoseError(f"movers {a} and {b} overlap (centres {P[a, :2].round(4).tolist()} and "
                             f"{P[b, :2].round(4).tolist()} m); expected at least {self.clearance * 1e3:g} mm "
                             "between their magnets")
        return PoseError(f"movers {a} and {b} are {d * 1e3:.1f} mm apart edge to edge; expected at least "
                         f"{self.clearance * 1e3:g} mm (the fleet's clearance)")

    def interaction(self, poses, model=None, cutoff=INTERACTION_CUTOFF, order=6, reaction=False):
        """(N, 6) the magnetic wrench of all other movers on each (N, N m; torque about its origin,
        system frame). ``model``: "table" (the fleet's interaction table, the default when it has
        one; the separation is checked first) or "exact" (``wrenchtab.physics.interaction``, about
        a second per pair of Halbach movers: offline speed; pairs whose footprints are more than
        ``cutoff`` m apart, default 0.2 m where two Halbach movers pull with 0.02 N, count as zero).
        ``reaction`` (exact): each pair integrated once, on the later mover b, and the earlier mover
        a given the reaction by Newton's third law, F_a = -F_b, T_a = -T_b - (p_b - p_a) x F_b
        (half the cost; the two ways agree to the quadrature's error)."""
        from wrenchtab.physics.interaction import interaction_wrench
        P = self._poses(poses)
        model = ("table" if self._pair_tables is not None else "exact") if model is None else model
        if model == "table":
            if self._pair_tables is None:
                raise InputError("this fleet has no interaction table; expected Fleet(..., interaction=...) "
                                 "or model='exact'")
            self.check_separation(P)
            return self._table_interaction(P).copy()
        if model != "exact":
            raise InputError(f"model = {model!r}; expected 'table' or 'exact'")
        out = np.zeros((self.n_movers, 6))
        fp = [np.empty((4, 2)) for _ in range(self.n_movers)]
        for k in range(self.n_movers):
            _fast.corners(self._bounds, P, k, fp[k])
        for a in range(self.n_movers):
            for b in range(a + 1 if reaction else 0, self.n_movers):
                if a != b and edge_clearance(fp[a], fp[b]) <= cutoff:
                    w = interaction_wrench(self.tables[a].mover, P[a], self.tables[b].mover, P[b], order)
                    out[b] += w
                    if reaction:
                        out[a, :3] -= w[:3]
                        out[a, 3:] -= w[3:] + np.cross(P[b, :3] - P[a, :3], w[:3])
        return out

    def decouple_into(self, poses, clamp=False):
        """The joint decoupling into the fleet's own buffers, allocating no arrays: returns m,
        the number of columns. Read ``buffers()``'s coils[:m], K[:, :m], K_pinv[:m] and groups
        (per mover: the smallest mover of its group). Refused poses raise PoseError naming the
        mover. When one table serves every mover, the whole cycle is one kernel call."""
        P = poses if (type(poses) is np.ndarray and poses.dtype is _F64 and poses.shape == self._shape
                      and poses.flags.c_contiguous) else self._poses(poses)
        if self._one is not None:
            t = self._one
            floats, ints, coeffs = t.packed.arrays
            m = _fast.decouple_fleet(floats, ints, coeffs, P, 1 if clamp else 0, self._bounds, self._radius,
                                     self.clearance, self._corners, self._found, self._bufs_all,
                                     self._k_off, self._kp_off, self._K, self._KpT, self._coils, self._rows,
                                     self._owner, self._colof, self._parent, self._out_coils, self._out_K,
                                     self._out_Kp, self._group, self._work, self._status, self._col)
            if m <= -1000:
                raise self._separation_error(-1000 - m, P)
            if m <= -2:
                k = -2 - m
                exc = t.status_error(int(self._status[k]), P[k])
                raise type(exc)(f"mover {k}: {exc}")
        else:
            code = _fast.check_separation(P, self._bounds, self._radius, self.clearance, self._corners, self._found)
            if code:
                raise self._separation_error(code, P)
            for k, t in enumerate(self.tables):
                buf, ibuf = self._bufs[k]
                lay, n = t.layout, t.n_coils
                buf[lay["pose"]] = P[k]
                ibuf[lay["clamp"]] = 1 if clamp else 0
                code = t.decouple_into(buf, ibuf)
                if code != 0:
                    exc = t.status_error(code, P[k])
                    raise type(exc)(f"mover {k}: {exc}")
                self._K[k, :, :n] = buf[lay["K"]].reshape(6, n)
                self._KpT[k, :, :n] = buf[lay["K_pinv_T"]].reshape(6, n)
                self._coils[k, :n] = ibuf[lay["coils"]]
            for k, t in enumerate(self.tables):
                self._coils[k, t.n_coils:] = -1
                self._K[k, :, t.n_coils:] = 0.0
                if self._reach[k]:
                    floats, ints, coeffs = t.packed.arrays
                    links = _fast_coil.link_columns(floats, ints, coeffs, self._bufs[k][0], 1 if clamp else 0,
                                                    self._coils, k, self._n, self._colof, self._K, self._col)
                    if links < 0:
                        exc = t.status_error(-links, P[k])
                        raise type(exc)(f"mover {k}: {exc}")
            m = _fast.join_movers(self._K, self._KpT, self._coils, self._rows, self._owner, self._colof,
                                  self._parent, self._out_coils, self._out_K, self._out_Kp, self._group, self._work)
        if m < 0:
            raise PoseError(f"movers at {np.round(P[:, :3], 4).tolist()} m: a joint group's wrench matrix is singular "
                            "(the shared coils cannot give every mover every controlled row)")
        if self._pair_tables is not None:
            self._table_interaction(P)
        return m

    def _table_interaction(self, P):
        """The interaction tables' wrenches on each mover into the fleet's buffer (poses checked)."""
        if self._inter_one is not None:
            it = self._inter_one
            code = _fast_inter.all_pairs(it.V, it.log_g, it.c_min, it.c_max, it.period, it.signs[0], it.signs[1],
                                         self._bounds, P, it._scratch, it._weights, it._index, it._acc, self._pair,
                                         self._inter)
            if code >= 0:
                raise PoseError(f"movers {code // self.n_movers} and {code % self.n_movers}: closer than the "
                                "interaction table serves")
            return self._inter
        self._inter[:] = 0.0
        for a, row in enumerate(self._pair_tables):
            for b, it in enumerate(row):
                if it is not None:
                    c = it.into(self._bounds, P, a, b, self._pair)
                    it.check(c, a, b)
                    if c < it.c_max:
                        self._inter[b] += self._pair
        return self._inter

    def buffers(self):
        """The arrays ``decouple_into`` writes: dict of coils (M,), K (6 N, M), K_pinv (M, 6 N),
        groups (N,) and interaction (N, 6) (with an interaction table); the first m columns are the
        last decoupling's."""
        return {"coils": self._out_coils, "K": self._out_K, "K_pinv": self._out_Kp, "groups": self._group,
                "interaction": self._inter}

    def decouple(self, poses, clamp=False):
        """The joint decoupling (``FleetDecoupling``) at ``poses`` (N, 6): m, rad per mover."""
        m = self.decouple_into(poses, clamp)
        gid = self._group.tolist()
        groups = []
        for k, g in enumerate(gid):
            if g == k:
                groups.append(tuple(j for j in range(len(gid)) if gid[j] == k))
        columns, col = [], 0
        for g in groups:   # a group's columns: the distinct coils of its movers
            n = len(set(self._coils[list(g)].ravel().tolist()) - {-1})
            columns.append(slice(col, col + n))
            col += n
        return FleetDecoupling(self._out_coils[:m].copy(), self._out_K[:, :m].copy(), self._out_Kp[:m].copy(),
                               tuple(groups), tuple(t.controlled_rows for t in self.tables), tuple(columns),
                               self._inter.copy())
