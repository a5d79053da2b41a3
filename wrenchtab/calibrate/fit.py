"""Fit a mover and stator description to wrench records: the machine's tolerances by least squares.

The parameters (groups, ``GROUPS``) are deviations from the description the fit starts from:

``remanence``       per magnet, the relative change of B_r (the wrench is linear in it);
``magnet-offset``   per magnet, its centre's x, y, z offset in the mover frame (m);
``magnet-tilt``     per magnet, the two components t of its magnetisation direction's tilt (rad)
                    along ``tilt_basis`` of its starting direction e: the magnetisation becomes
                    B_r (e + t1 u1 + t2 u2), in which the wrench is linear (each component's columns
                    are those of the magnet magnetised along u_k);
``coil-position``   per coil driven in the records, its top centre's x, y, z offset (m);
``coil-height``     the same, z only (m);
``floor-height``    the floor-height surface: its values (m) at the points of a coarse grid
                    (the stator's own ``floor_heights`` grid, else ``floor_grid`` lines over the
                    driven coils), every coil's height following it bilinearly -- a few
                    parameters for a warped floor in place of one height per coil;
``coil-gain``       per coil driven, the relative change of the current it carries per ampere
                    commanded (linear);
``temperature-coefficient``  the magnets' relative change of B_r per kelvin (1/K), from records
                    with a temperature (``temperature_K``): K scales by 1 + a (T - T_ref).
``mass``            the mover's relative change of mass, and ``center-of-mass`` its centre of mass's
                    x, y, z offset (m, mover frame): flight logs only (the load cell measures the
                    coils' wrench directly), through the rigid-body balance
                    (``records.rigid_body_wrench``, linear in both). A flight log alone scales the
                    wrench only against the weight, so mass and remanence (or gain) are found
                    together only with load-cell records as well -- without them the rank check
                    refuses; the same holds for the centre of mass against the magnets' common offset;
``damping``         the linear damping the moving mover feels (eddy currents in a cover sheet),
                    N s/m on x, y, z and N m s/rad on the system-frame angular velocity: in a
                    flight log the coils supply m (a + g e_z) + D v (linear; reported, not part of
                    a description). Fitted by default when the records include flight logs.

The model is the description's field model (``model``): with magnet groups the direct one (exact
magnet fields, the description's coil quadrature), else also the field maps, whose pairs of a
record's pose and a coil closer to a magnet than the maps serve take the exact fields (a fitted
coil height and a rolled record can bring a coil there; a trial step may even put it into a magnet,
where the exact columns continue smoothly, so the search is not fenced by contact). A
mover's K is the sum of its magnets' (superposition), so each magnet's columns are computed on
their own and the remanences enter linearly; the offsets enter through central differences of
those columns. ``scipy.optimize.least_squares`` minimises the residuals weighted per wrench row
by their noise, which a first pass estimates (the rms residual of each row).

**What the data cannot identify is refused, not guessed.** Before fitting, the singular values of
the weighted Jacobian (parameters in units of a typical tolerance, ``SCALES``) give its rank and
conditioning; a direction with a singular value below ``RCOND`` times the largest is a
combination the records do not determine, and the fit stops with the parameters it involves.
The search is bounded to ``BOUND`` typical tolerances per parameter; a determined parameter at
that bound means the records and the description disagree by more than tolerances (an error).
Before the search, the same test on the linearised problem (one Gauss-Newton step from the
start, its residual scatter and its standard errors) holds the parameters the records clearly do
not determine, one at a time, the loosest first, until every standard error left is within
``LOOSE`` times its typical tolerance: a coil's height and its gain seen from only a few poses
scale its column alike, and the search would otherwise spend its evaluations along such
directions. After fitting, a parameter whose standard error exceeds ``LOOSE`` times its typical
tolerance (a coil driven in too few records or too weakly, say) is not fitted: it is held at its
starting value, the rest is fitted again, and the report lists it under ``not_fitted`` (with
``"screened": true`` for those the linearised test held).
One such combination is known in advance: the remanences and the coil gains scale K only through
their product, so when both groups are fitted the gains' mean over the driven coils is held at
its starting value (a gauge, stated in the report) -- the wrench of every coil stays fully
determined. Parameter standard errors come from the Jacobian at the solution and the residuals'
scatter.
"""
from dataclasses import dataclass, replace
import json
import math
from pathlib import Path
import time

import numpy as np

from wrenchtab.base import toml_text
from wrenchtab.errors import InputError, PoseError
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.rotation import rotation_matrices
from wrenchtab.physics.tolerances import tilt_basis
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel

from .records import Observations, rigid_body_wrench

GROUPS = ("remanence", "magnet-offset", "magnet-tilt", "coil-position", "coil-height", "floor-height", "coil-gain",
          "temperature-coefficient", "mass", "center-of-mass", "damping")
DEFAULT_GROUPS = ("remanence", "magnet-offset", "coil-position", "coil-gain")
SCALES = {"remanence": 0.01, "magnet-offset": 1e-4, "magnet-tilt": math.radians(1.0) / math.sqrt(2.0),
          "coil-position": 2e-4, "coil-height": 5e-4, "floor-height": 5e-4,
          "coil-gain": 0.01, "temperature-coefficient": 2e-4, "mass": 0.01, "center-of-mass": 1e-3, "damping": 20.0}
UNITS = {"remanence": "1", "magnet-offset": "m", "magnet-tilt": "rad", "coil-position": "m", "coil-height": "m",
         "floor-height": "m", "coil-gain": "1", "temperature-coefficient": "1/K", "mass": "1", "center-of-mass": "m", "damping": "N s/m"}
FLOOR_GRID = (3, 3)     # floor-height grid lines along x and y when the stator has none
ROTARY_DAMPING_SCALE = 0.5      # N m s/rad: the damping group's unit on the three angular rows
RCOND = 1e-7          # singular values below RCOND x the largest: not identified by the records
STEP = 1e-5           # m: central-difference step of the offsets
TORQUE_ARM = 0.05     # m: first-pass weight of a torque row against a force row
LOOSE = 1.0           # a standard error above LOOSE x the group's typical tolerance: not determined
MAX_REFITS = 4
BOUND = 10.0          # no parameter moves more than BOUND x its typical tolerance


class CalibrationError(InputError):
    """Records that cannot determine the parameters asked for, or a fit that failed."""


@dataclass(frozen=True)
class Parameter:
    group: str
    index: int          # magnet or coil index
    axis: int           # 0, 1, 2 for x, y, z offsets; -1 for remanence and gain
    scale: float        # SI value of one unit of the fitted variable

    @property
    def key(self):
        return (self.group, self.index, self.axis)

    @property
    def axis_name(self):
        if self.axis < 0:
            return None
        if self.group == "magnet-tilt":
            return f"u{self.axis + 1}"
        return ROW_NAMES[self.axis] if self.group == "damping" else "xyz"[self.axis]

    @property
    def units(self):
        return "N m s/rad" if self.group == "damping" and self.axis >= 3 else UNITS[self.group]

    @property
    def name(self):
        if self.group == "temperature-coefficient":
            return "temperature coefficient"
        if self.group == "damping":
            return f"damping {ROW_NAMES[self.axis]}"
        if self.group == "floor-height":
            return f"floor height at point {self.index}"
        if self.group == "mass":
            return "mover mass"
        if self.group == "center-of-mass":
            return f"centre of mass {'xyz'[self.axis]}"
        what = "magnet" if self.group.startswith("magnet") or self.group == "remanence" else "coil"
        if self.group == "magnet-tilt":
            return f"magnet {self.index} tilt {self.axis + 1}"
        if self.axis < 0:
            return f"{what} {self.index} {'remanence' if self.group == 'remanence' else 'gain'}"
        return f"{what} {self.index} {'xyz'[self.axis]} offset"


def default_groups(obs):
    """The groups fitted when none are named: ``DEFAULT_GROUPS``, and ``damping`` when some records move."""
    moving = obs.velocity is not None and np.any(obs.velocity != 0)
    return DEFAULT_GROUPS + (("damping",) if moving else ())


def parse_groups(groups):
    if isinstance(groups, str):
        groups = [g.strip() for g in groups.split(",") if g.strip()]
    groups = tuple(groups)
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise CalibrationError(f"parameter groups {list(groups)}; expected some of {list(GROUPS)}")
    if "coil-position" in groups and "coil-height" in groups:
        raise CalibrationError("coil-position already fits each coil's height; give coil-position or coil-height")
    if "floor-height" in groups and ("coil-position" in groups or "coil-height" in groups):
        raise CalibrationError("floor-height sets every coil's height from the surface; give floor-height or one of "
                               "coil-position, coil-height")
    return tuple(g for g in GROUPS if g in groups)


class Problem:
    """The weighted least-squares problem of ``calibrate``: residuals and their Jacobian in the
    scaled parameters (one unit = ``SCALES`` of the group)."""

    def __init__(self, mover, stator, obs, groups=None, model=None, fixed=(), floor_grid=FLOOR_GRID):
        if not isinstance(obs, Observations) or len(obs) == 0:
            raise CalibrationError("no records to fit; expected load-cell records or flight-log samples")
        self.mover, self.stator, self.obs = get_mover(mover), get_stator(stator), obs
        model = model if model is not None else FieldModel()
        self.model = model.resolve(self.mover)
        self.groups = parse_groups(default_groups(obs) if groups is None else groups)
        # with magnet parameters each magnet's columns are computed on their own, with the exact
        # fields (a field map is of the nominal magnets); without, the mover is one part, any model
        self.per_magnet = any(g in self.groups for g in ("remanence", "magnet-offset", "magnet-tilt"))
        if self.per_magnet and self.model.field == "map":
            self.model = replace(self.model, field="exact")
        self.coils = obs.used_coils
        wm = WrenchModel(self.mover, self.stator, self.model, progress=False)
        wm.check_over_stator(obs.poses)
        wm.check_clearance(obs.poses)
        self.params = []
        nm = len(self.mover.magnets)
        for g in self.groups:
            if g == "remanence":
                self.params += [Parameter(g, j, -1, SCALES[g]) for j in range(nm)]
            elif g == "magnet-offset":
                self.params += [Parameter(g, j, a, SCALES[g]) for j in range(nm) for a in range(3)]
            elif g == "magnet-tilt":
                self.params += [Parameter(g, j, a, SCALES[g]) for j in range(nm) for a in range(2)]
            elif g == "coil-position":
                self.params += [Parameter(g, int(c), a, SCALES[g] * (2.5 if a == 2 else 1.0))
                                for c in self.coils for a in range(3)]
            elif g == "coil-height":
                self.params += [Parameter(g, int(c), 2, SCALES[g]) for c in self.coils]
            elif g == "coil-gain":
                self.params += [Parameter(g, int(c), -1, SCALES[g]) for c in self.coils]
            elif g == "floor-height":
                self.floor = self.stator.floor or _floor_grid(self.stator, self.coils, floor_grid)
                self.params += [Parameter(g, k, 2, SCALES[g]) for k in range(self.floor.dz.size)]
            elif g in ("mass", "center-of-mass"):
                if obs.motion is None or not np.any(obs.motion[:, :3] != 0):
                    raise CalibrationError(f"fitting {g} needs flight-log records (the rigid-body balance); these "
                                           "records are load-cell ones")
                self.params += ([Parameter(g, 0, -1, SCALES[g])] if g == "mass" else
                                [Parameter(g, 0, a, SCALES[g]) for a in range(3)])
            elif g == "damping":
                if obs.velocity is None or not np.any(obs.velocity != 0):
                    raise CalibrationError("fitting damping needs records of a moving mover (flight logs); these "
                                           "records hold the mover still")
                self.params += [Parameter(g, 0, a, SCALES[g] if a < 3 else ROTARY_DAMPING_SCALE) for a in range(6)]
            else:
                if obs.temperature is None or np.isnan(obs.temperature).any():
                    raise CalibrationError("fitting temperature-coefficient needs a temperature for every record "
                                           "(a temperature_K column in the load-cell records and flight logs)")
                self.params.append(Parameter(g, 0, -1, SCALES[g]))
        fixed = set(fixed)   # (group, index, axis) of parameters held at their starting values
        self.params = [p for p in self.params if p.key not in fixed]
        self.n = len(self.params)
        # the gauge: with remanence and gain both free, the gains' mean stays put (module docstring)
        gain_cols = [k for k, p in enumerate(self.params) if p.group == "coil-gain"]
        self.gauge = "remanence" in self.groups and len(gain_cols) > 0
        self.n_free = self.n - 1 if self.gauge else self.n    # the gauge takes one gain combination
        # every parameter = T @ the free variables: the other parameters one to one, then the gains from
        # an orthonormal basis orthogonal to their common change (None: T is the identity)
        self._other = [k for k in range(self.n) if k not in set(gain_cols)] if self.gauge else list(range(self.n))
        self.T = None
        if self.gauge:
            ng = len(gain_cols)
            q, _ = np.linalg.qr(np.column_stack([np.ones(ng), np.eye(ng)[:, :ng - 1]]))
            no = len(self._other)
            self.T = np.zeros((self.n, self.n_free))
            self.T[self._other, np.arange(no)] = 1.0
            self.T[np.ix_(gain_cols, np.arange(no, self.n_free))] = q[:, 1:]
        # the magnets' temperature: K scales by 1 + a (T - T_ref) where the records have T and a is known or fitted
        self.alpha0 = self.mover.temperature_coefficient
        self.fit_alpha = any(p.group == "temperature-coefficient" for p in self.params)
        self._dT = None
        if obs.temperature is not None and (self.alpha0 is not None or self.fit_alpha):
            self._dT = np.nan_to_num(obs.temperature - self.mover.reference_temperature)
        self.tilt_u = [tilt_basis(m.magnetization_axis) for m in self.mover.magnets]
        self.fit_body = any(p.group in ("mass", "center-of-mass") for p in self.params)
        # two combinations known in advance: without load-cell records the wrench is measured only against
        # the mover's own inertia, so its mass and the field's scale, and its centre of mass and the
        # magnets' common offset, move together (exactly so at the solution)
        absolute = bool(np.any(obs.kind == "load-cell"))
        if not absolute and "mass" in self.groups and ("remanence" in self.groups or "coil-gain" in self.groups):
            raise CalibrationError("flight logs alone measure the coils' wrench only against the mover's weight and "
                                   "inertia: mass and remanence / coil-gain scale it together and are not determined "
                                   "together; add load-cell records, or fit mass or the field's scale, not both")
        if not absolute and "center-of-mass" in self.groups and "magnet-offset" in self.groups:
            raise CalibrationError("flight logs alone cannot tell the centre of mass from the magnets' common offset "
                                   "(both move the torque balance the same way): not determined together; add "
                                   "load-cell records, or fit one of center-of-mass, magnet-offset")
        self._R = rotation_matrices(obs.poses[:, 3:6]) if self.fit_body else None
        self.floor_grid = floor_grid
        if "floor-height" in self.groups:   # every coil's height offset = B @ the surface's values
            self.floor_B = self.floor.weights(self.stator.ideal_coil_centers()[:, :2])
        self.centers0 = self.stator.coil_centers()
        self.gains0 = self.stator.gains()
        self.sigma = np.array([1.0] * 3 + [TORQUE_ARM] * 3)
        P, S = obs.coils.shape
        self._pid = np.repeat(np.arange(P), S)
        self._slot_coil = obs.coils.ravel()
        self._on = (self._slot_coil >= 0) & (obs.currents.ravel() != 0)
        self._wms = ([WrenchModel(replace(self.mover, magnets=(m,)), self.stator, self.model, progress=False)
                      for m in self.mover.magnets] if self.per_magnet else [wm])
        self.n_parts = len(self._wms)

    # ---- parameters --------------------------------------------------------------------------

    def expand(self, x):
        """Scaled free variables (n_free,) -> every parameter's scaled value (n,)."""
        return np.array(x, dtype=float) if self.T is None else self.T @ x

    def contract(self, v):
        """Every parameter's scaled value (n,) -> the free variables nearest it (least squares)."""
        return np.array(v, dtype=float) if self.T is None else self.T.T @ v   # T has orthonormal columns

    def machine(self, x):
        """(remanence scale (magnets,), magnet centres (magnets, 3), coil centres (coils, 3), gains (coils,),
        magnetisation vectors (magnets, 3): e + t1 u1 + t2 u2 in each magnet's frame, not normalised)."""
        v = self.expand(x)
        rem = np.ones(len(self.mover.magnets))
        cen = np.array([m.center for m in self.mover.magnets])
        mag = np.array([m.magnetization_axis for m in self.mover.magnets])
        cc = self.centers0.copy()
        g = self.gains0.copy()
        for p, u in zip(self.params, v):
            d = u * p.scale
            if p.group == "remanence":
                rem[p.index] += d
            elif p.group == "magnet-offset":
                cen[p.index, p.axis] += d
            elif p.group == "magnet-tilt":
                mag[p.index] += d * self.tilt_u[p.index][p.axis]
            elif p.group in ("coil-position", "coil-height"):
                cc[p.index, p.axis] += d
            elif p.group == "floor-height":
                cc[:, 2] += d * self.floor_B[:, p.index]
            elif p.group == "coil-gain":
                g[p.index] *= 1.0 + d
        return rem, cen, cc, g, mag

    def alpha(self, x):
        """The temperature coefficient (1/K) at ``x``, or None when neither known nor fitted."""
        a = self.alpha0
        for p, u in zip(self.params, self.expand(x)):
            if p.group == "temperature-coefficient":
                a = (a or 0.0) + u * p.scale
        return a

    def damping(self, x):
        """(6,) the damping coefficients at ``x`` (N s/m x3, N m s/rad x3; zero where not fitted)."""
        d = np.zeros(6)
        for p, u in zip(self.params, self.expand(x)):
            if p.group == "damping":
                d[p.axis] = u * p.scale
        return d

    def body(self, x):
        """(mass (kg), centre of mass (3,) m, mover frame) at ``x``."""
        m, c = self.mover.mass, self.mover.center_of_mass.copy()
        for p, u in zip(self.params, self.expand(x)):
            if p.group == "mass":
                m = self.mover.mass * (1.0 + u * p.scale)
            elif p.group == "center-of-mass":
                c[p.axis] += u * p.scale
        return m, c

    def _balance(self, m, c):
        """(P, 6) the rigid-body wrench of the records' motion for mass m and centre of mass c."""
        mo = self.obs.motion
        F, T = rigid_body_wrench(m, self._R @ c, mo[:, 0:3], mo[:, 3:6], mo[:, 6:9], mo[:, 9:12])
        return np.column_stack([F, T])

    def target(self, x):
        """(P, 6) the wrench the coils must have produced: the records' (rigid body or load cell)
        with the fitted mass and centre of mass, plus the damping's D v."""
        t = self.obs.wrench
        if self.fit_body:
            m, c = self.body(x)
            t = t + self._balance(m, c) - self._balance(self.mover.mass, self.mover.center_of_mass)
        if self.obs.velocity is not None:
            t = t + self.obs.velocity * self.damping(x)
        return t

    def _factor(self, x):
        """(P,) 1 + a (T - T_ref) of each record (ones without temperatures or a coefficient)."""
        if self._dT is None:
            return np.ones(len(self.obs))
        return 1.0 + self.alpha(x) * self._dT

    def described(self, x):
        """The calibrated (Mover, Stator)."""
        rem, cen, cc, g, mag = self.machine(x)
        mags = tuple(replace(m, remanence=float(m.remanence * r * np.linalg.norm(e)), center=c,
                             magnetization_axis=e / np.linalg.norm(e))
                     for m, r, c, e in zip(self.mover.magnets, rem, cen, mag))
        st = self.stator.with_coil_positions(cc).with_coil_gains(g)
        if "floor-height" in self.groups:    # the positions include the surface; the stator keeps its record
            dz = np.zeros(self.floor.dz.size)
            for p, u in zip(self.params, self.expand(x)):
                if p.group == "floor-height":
                    dz[p.index] = u * p.scale
            st = replace(st, floor=self.floor.with_values(self.floor.dz.ravel() + dz))
        mv = replace(self.mover, magnets=mags)
        if self.fit_body:
            m, c = self.body(x)
            mv = replace(mv, mass=float(m), center_of_mass=c)
        if self.fit_alpha:
            mv = replace(mv, temperature_coefficient=float(self.alpha(x)))
        return mv, st

    # ---- model -------------------------------------------------------------------------------

    def _magnet_columns(self, j, center, cc, mag=None):
        """(P, S, 6): part j's wrench per ampere carried of each record's slots (part j: magnet j, or
        the whole mover when no magnet is fitted), magnet j magnetised along ``mag`` (its frame; the
        columns scale with |mag|; default its own direction)."""
        wm = self._wms[j]
        m = self.mover.magnets[j]
        if self.per_magnet and (not np.array_equal(center, m.center) or
                                (mag is not None and not np.array_equal(mag, m.magnetization_axis))):
            e = m.magnetization_axis if mag is None else mag
            size = float(np.linalg.norm(e))
            part = replace(m, center=center, magnetization_axis=e / size, remanence=m.remanence * size)
            wm = WrenchModel(replace(self.mover, magnets=(part,)), self.stator, self.model, progress=False)
        c = self.obs.coils
        xyz = cc[np.where(c >= 0, c, c[:, :1])]          # an empty slot repeats the record's first coil
        K = wm.compute(self.obs.poses, xyz, near_exact=True)   # (P, 6, S); exact fields where the maps stop
        return np.transpose(K, (0, 2, 1))

    def _coil_derivative(self, j, center, cc, mag, b, Kj):
        """d(part j's columns)/d(coil position b) by central differences; one-sided where a step would
        put a coil into a magnet at a record (a fit pressing a coil against contact)."""
        side = []
        for d in (STEP, -STEP):
            c2 = cc.copy()
            c2[:, b] += d
            try:
                side.append(self._magnet_columns(j, center, c2, mag))
            except PoseError:
                side.append(None)
        hi, lo = side
        if hi is not None and lo is not None:
            return (hi - lo) / (2 * STEP)
        if hi is None and lo is None:
            raise PoseError("the fit put a coil within a central-difference step of a magnet on both sides")
        return (hi - Kj) / STEP if lo is None else (Kj - lo) / STEP

    def _weights(self, cc, g):
        """(P, S): gain x current carried by each slot (0 for empty slots)."""
        return np.where(self.obs.coils >= 0, g[np.maximum(self.obs.coils, 0)], 0.0) * self.obs.currents

    def predict(self, x):
        """(P, 6) the wrench the model gives every record."""
        rem, cen, cc, g, mag = self.machine(x)
        w = self._weights(cc, g)
        out = np.zeros((len(self.obs), 6))
        for j in range(self.n_parts):
            out += rem[j] * np.einsum("ps,psr->pr", w, self._magnet_columns(j, cen[j], cc, mag[j]))
        return out * self._factor(x)[:, None]

    def residuals(self, x):
        try:
            w = self.predict(x)
        except PoseError:   # a trial step put a coil where the model cannot serve it: the solver steps back
            return np.full(6 * len(self.obs), np.inf)
        return ((w - self.target(x)) / self.sigma).ravel()

    def jacobian(self, x):
        """(P * 6, n_free) d residuals / d scaled free variables."""
        rem, cen, cc, g, mag = self.machine(x)
        obs = self.obs
        P, S = obs.coils.shape
        w = self._weights(cc, g)
        J = np.zeros((P, self.n, 6))
        cols = {p.key: k for k, p in enumerate(self.params)}
        coil_groups = [gr for gr in ("coil-position", "coil-height", "floor-height") if gr in self.groups]
        offsets = "magnet-offset" in self.groups
        # the coil-position derivatives of each magnet's columns, by central differences; the magnet
        # offsets' follow from them (the docstring of ``magnet_offset_derivative``)
        axes = (0, 1, 2) if offsets or "coil-position" in self.groups else ((2,) if coil_groups else ())
        R = rotation_matrices(obs.poses[:, 3:6]) if offsets else None
        total = np.zeros((P, S, 6))
        dq = {b: np.zeros((P, S, 6)) for b in axes}       # d(sum_j rem_j K_j)/d(coil position b)
        for j in range(self.n_parts):
            Kj = self._magnet_columns(j, cen[j], cc, mag[j])
            total += rem[j] * Kj
            k = cols.get(("remanence", j, -1))
            if k is not None:
                J[:, k] = np.einsum("ps,psr->pr", w, Kj) * SCALES["remanence"]
            for a in range(2):   # linear in the tilt: the columns of the magnet magnetised along u_a
                k = cols.get(("magnet-tilt", j, a))
                if k is not None:
                    Ku = self._magnet_columns(j, cen[j], cc, self.tilt_u[j][a])
                    J[:, k] = rem[j] * np.einsum("ps,psr->pr", w, Ku) * SCALES["magnet-tilt"]
            dj = {}
            for b in axes:
                dj[b] = self._coil_derivative(j, cen[j], cc, mag[j], b, Kj)
                dq[b] += rem[j] * dj[b]
            if offsets:
                for a in range(3):
                    k = cols.get(("magnet-offset", j, a))
                    if k is not None:
                        d = magnet_offset_derivative(Kj, dj, R, a)
                        J[:, k] = rem[j] * np.einsum("ps,psr->pr", w, d) * SCALES["magnet-offset"]
        on = self._on
        pid, sc = self._pid[on], self._slot_coil[on]
        if "coil-gain" in self.groups:
            kk = np.array([cols.get(("coil-gain", int(c), -1), -1) for c in sc], dtype=np.int64)
            fit = kk >= 0
            # d/d(relative gain change): the column of the coil at its starting gain
            base = (obs.currents * np.where(obs.coils >= 0, self.gains0[np.maximum(obs.coils, 0)], 0.0))[..., None] * total
            np.add.at(J, (pid[fit], kk[fit]), base.reshape(P * S, 6)[on][fit] * SCALES["coil-gain"])
        if "floor-height" in self.groups:   # d/d(surface value k) = sum over slots of B[coil, k] d/d(coil height)
            B = np.where((obs.coils >= 0)[..., None], self.floor_B[np.maximum(obs.coils, 0)], 0.0)   # (P, S, k)
            for p in self.params:
                if p.group == "floor-height":
                    J[:, cols[p.key]] += np.einsum("psr,ps->pr", w[..., None] * dq[2], B[..., p.index]) * p.scale
        for gr in coil_groups:
            if gr == "floor-height":
                continue
            for a in ((0, 1, 2) if gr == "coil-position" else (2,)):
                kk = np.array([cols.get((gr, int(c), a), -1) for c in sc], dtype=np.int64)
                fit = kk >= 0
                if not fit.any():
                    continue
                scale = self.params[kk[fit][0]].scale
                np.add.at(J, (pid[fit], kk[fit]), (w[..., None] * dq[a]).reshape(P * S, 6)[on][fit] * scale)
        J *= self._factor(x)[:, None, None]
        k = cols.get(("temperature-coefficient", 0, -1))
        if k is not None:
            J[:, k] = np.einsum("ps,psr->pr", w, total) * self._dT[:, None] * SCALES["temperature-coefficient"]
        for a in range(6):
            k = cols.get(("damping", 0, a))
            if k is not None:
                J[:, k, a] = -obs.velocity[:, a] * self.params[k].scale
        if self.fit_body:   # the target's derivatives (linear in m and in m c), with a minus: residual = model - target
            m, c = self.body(x)
            k = cols.get(("mass", 0, -1))
            if k is not None:
                J[:, k] = -self._balance(self.mover.mass, c) * self.params[k].scale
            mo = obs.motion
            for a in range(3):
                k = cols.get(("center-of-mass", 0, a))
                if k is not None:
                    e = self._R[:, :, a]
                    F = m * (np.cross(mo[:, 3:6], e) + np.cross(mo[:, 6:9], np.cross(mo[:, 6:9], e)))
                    J[:, k] = -np.column_stack([F, m * np.cross(e, mo[:, 0:3])]) * self.params[k].scale
        J = np.transpose(J, (0, 2, 1)) / self.sigma[None, :, None]     # (P, 6, n)
        J = J.reshape(P * 6, self.n)
        return self._reduce(J)

    def _reduce(self, J):
        """Columns of every parameter -> columns of the free variables (the gauge)."""
        return J if self.T is None else J @ self.T

    def _full_cov(self, cov):
        """Covariance of the free variables -> of every parameter (scaled units)."""
        return cov if self.T is None else self.T @ cov @ self.T.T

    def free_names(self):
        """A name for each free variable (the gauge's gain combinations get one each)."""
        return [self.params[k].name for k in self._other] + [f"gain combination {k}"
                                                             for k in range(self.n_free - len(self._other))]


def _floor_grid(stator, coils, lines):
    """A FloorHeights of zeros with ``lines`` (nx, ny) grid lines over the ideal x, y extent of ``coils``."""
    from wrenchtab.physics.stator import FloorHeights
    xy = stator.ideal_coil_centers()[coils, :2]
    nx, ny = lines
    ax = [np.linspace(xy[:, k].min(), xy[:, k].max(), n) if n > 1 and np.ptp(xy[:, k]) > 0 else xy[:1, k]
          for k, n in ((0, nx), (1, ny))]
    return FloorHeights(ax[0], ax[1], np.zeros((len(ax[1]), len(ax[0]))))


def magnet_offset_derivative(K, dq, R, a):
    """dK/d(magnet centre offset a, mover frame) from the same magnet's K and its derivatives along
    the coil position ``dq[b]`` (system frame), all (P, S, 6); ``R`` (P, 3, 3) the mover rotations.

    The magnet's force depends on the coil position q and the magnet centre m = p + R c only
    through q - m (and R), so dF/dc_a = -sum_b R_ba dF/dq_b. Its torque about the mover origin is
    the torque about m plus (R c) x F; carried through, dT/dc_a = -sum_b R_ba dT/dq_b + (R e_a) x F.
    """
    d = -(R[:, 0, a, None, None] * dq[0] + R[:, 1, a, None, None] * dq[1] + R[:, 2, a, None, None] * dq[2])
    d[..., 3:] += np.cross(np.broadcast_to(R[:, None, :, a], K[..., :3].shape), K[..., :3])
    return d


def identifiability(J, names):
    """Rank, condition number and the combinations the Jacobian ``J`` does not determine."""
    sv, vt = np.linalg.svd(J, full_matrices=False)[1:]
    rank = int(np.sum(sv > RCOND * sv[0])) if sv.size else 0
    null = []
    for k in range(rank, len(sv)):
        v = vt[k]
        top = np.argsort(-np.abs(v))[:4]
        null.append([names[i] for i in top if abs(v[i]) > 0.1 * abs(v[top[0]])])
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    return rank, cond, null


@dataclass
class Calibration:
    """A fitted machine: ``mover`` and ``stator`` (ordinary descriptions), and the ``report`` dict."""

    mover: object
    stator: object
    report: dict

    def write(self, outdir):
        """Write mover.toml, stator.toml and report.json into ``outdir``; returns their paths."""
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        head = [f"calibrated by wrenchtab calibrate from {self.report['records']['records']} records "
                f"({', '.join(self.report['groups'])}); see report.json"]
        paths = {"mover": out / "mover.toml", "stator": out / "stator.toml", "report": out / "report.json"}
        paths["mover"].write_text(toml_text.dumps(self.mover.describe(), head))
        paths["stator"].write_text(toml_text.dumps(self.stator.describe(), head))
        paths["report"].write_text(json.dumps(self.report, indent=2))
        return {k: str(v) for k, v in paths.items()}


def _solve(prob, x, least_squares, max_evaluations, passes, say, reweight):
    """Minimise prob's residuals from x: with ``reweight``, first with the assumed row weights, then
    again with each row weighted by its own residual scatter. Appends each pass to ``passes``."""
    for k in range(2 if reweight else 1):
        sol = least_squares(prob.residuals, np.clip(x, -BOUND, BOUND), jac=prob.jacobian, method="trf", x_scale=1.0,
                            bounds=(-BOUND, BOUND), max_nfev=max_evaluations, xtol=1e-8, ftol=1e-10, gtol=1e-10)
        x = sol.x
        res = prob.predict(x) - prob.target(x)
        passes.append({"parameters": prob.n_free, "evaluations": int(sol.nfev), "status": int(sol.status),
                       "message": sol.message})
        say(f"pass {len(passes)}: rms residual {np.sqrt(np.mean(res[:, :3] ** 2)):.4g} N (forces)")
        if reweight and k == 0:
            sig = np.sqrt(np.mean(res * res, axis=0))
            prob.sigma = np.maximum(sig, 1e-9 * max(sig.max(), 1e-30))
    return x, res


def _not_fitted(p, e):
    return {"name": p.name, "group": p.group, "index": p.index, "axis": p.axis_name,
            "std_error_when_fitted": float(e * p.scale), "typical_tolerance": p.scale, "units": p.units}


def _held(prob, observations, model, held, floor_grid):
    """``prob``'s problem with the parameters ``held`` (keys) at their starting values."""
    new = Problem(prob.mover, prob.stator, observations, prob.groups, model, fixed=held, floor_grid=floor_grid)
    if new.n_free == 0:
        raise CalibrationError(f"the records determine none of the {len(held)} parameters asked for (each one's "
                               "standard error is above its typical tolerance): give records that drive the coils "
                               "more strongly, at more poses, or with less noise")
    return new


def _screen(prob, J, r):
    """The linearised test (module docstring): [(Parameter, standard error in its units)] of the
    parameters to hold before the search, the loosest first; J and r (weighted) at the start. Empty
    with the gauge (its free variables are not single parameters: the test after the fit remains)."""
    if prob.T is not None:
        return []
    keep = np.ones(prob.n, dtype=bool)
    out = []
    while keep.sum() > 1:
        Jk = J[:, keep]
        dx = np.linalg.lstsq(Jk, -r, rcond=None)[0]
        res = r + Jk @ dx
        s2 = float(res @ res / max(1, J.shape[0] - int(keep.sum())))
        sd = np.sqrt(np.maximum(np.diag(np.linalg.pinv(Jk.T @ Jk)) * s2, 0.0))
        worst = int(np.argmax(sd))
        if not sd[worst] > LOOSE:
            break
        k = int(np.flatnonzero(keep)[worst])
        keep[k] = False
        out.append((prob.params[k], float(sd[worst])))
    return out


def _rms_rows(r):
    return {n: float(v) for n, v in zip(ROW_NAMES, np.sqrt(np.mean(r * r, axis=0)))}


def calibrate(mover, stator, observations, groups=None, model=None, max_evaluations=50, progress=None,
              floor_grid=FLOOR_GRID):
    """Fit the parameter ``groups`` of ``mover`` and ``stator`` to ``observations`` (None: ``default_groups``);
    ``floor_grid`` (nx, ny): the floor-height surface's grid lines when the stator has no surface.

    Returns a ``Calibration``; raises ``CalibrationError`` when the records cannot identify what
    is asked (the message names the parameters) or the solver fails.
    """
    from scipy.optimize import least_squares
    t0 = time.perf_counter()
    say = progress if callable(progress) else (lambda msg: None)
    prob = Problem(mover, stator, observations, groups, model, floor_grid=floor_grid)
    x = np.zeros(prob.n_free)
    r0 = prob.predict(x) - observations.wrench
    if len(observations) * 6 < prob.n_free:
        raise CalibrationError(f"{len(observations)} records give {6 * len(observations)} equations for "
                               f"{prob.n_free} parameters; expected at least as many equations as parameters")
    say(f"{prob.n_free} parameters, {len(observations)} records: checking what the records identify")
    J = prob.jacobian(x)
    rank, cond, null = identifiability(J, prob.free_names())
    if rank < prob.n_free:
        combos = "; ".join(" + ".join(c) for c in null[:5])
        raise CalibrationError(
            f"the records identify {rank} of the {prob.n_free} parameters (Jacobian rank {rank}, condition "
            f"{cond:.3g}); not determined: {combos}{' ...' if len(null) > 5 else ''}. Give records that drive "
            "those coils / move those magnets at more poses, or fit fewer groups (now: "
            f"{', '.join(prob.groups)})")
    passes, not_fitted, held = [], [], []
    loose = _screen(prob, J, prob.residuals(x))
    if loose:
        not_fitted += [dict(_not_fitted(p, e), screened=True) for p, e in loose]
        held += [p.key for p, _ in loose]
        say(f"{len(loose)} parameters are not determined by the records (linearised standard error above their "
            "typical tolerance); holding them at their starting values")
        prob = _held(prob, observations, model, held, floor_grid)
        x = np.zeros(prob.n_free)
    x, res = _solve(prob, x, least_squares, max_evaluations, passes, say, reweight=True)
    for _ in range(MAX_REFITS):
        J = prob.jacobian(x)
        dof = max(1, J.shape[0] - prob.n_free)
        s2 = float(np.sum(prob.residuals(x) ** 2) / dof)
        sd = np.sqrt(np.maximum(np.diag(prob._full_cov(np.linalg.pinv(J.T @ J) * s2)), 0.0))
        loose = [(p, e) for p, e in zip(prob.params, sd) if e > LOOSE]
        if not loose:
            break
        # the records do not determine these: hold them at their starting values, refit the rest
        not_fitted += [_not_fitted(p, e) for p, e in loose]
        held += [p.key for p, _ in loose]
        say(f"{len(loose)} parameters are not determined by the records (standard error above their typical tolerance); "
            "holding them at their starting values and fitting the rest")
        v = dict(zip((p.key for p in prob.params), prob.expand(x)))
        sigma = prob.sigma
        prob = _held(prob, observations, model, held, floor_grid)
        prob.sigma = sigma
        x = prob.contract(np.array([v[p.key] for p in prob.params]))
        x, res = _solve(prob, x, least_squares, max_evaluations, passes, say, reweight=False)
    else:
        raise CalibrationError(f"after {MAX_REFITS} refits some parameters are still not determined by the records; give "
                               "records that drive the coils at more poses, or fit fewer groups")
    v = prob.expand(x)
    edge = [p for p, u in zip(prob.params, v) if abs(u) > 0.999 * BOUND]
    if edge:
        raise CalibrationError(
            f"the fit puts {', '.join(p.name for p in edge[:5])} at {BOUND:g} x its typical tolerance (the limit of the "
            "search): the records and the starting description disagree by more than a tolerance can explain; "
            "check --mover and --stator, the records' units and frame")
    if not passes[-1]["status"] > 0:
        raise CalibrationError(f"the fit did not converge in {max_evaluations} evaluations ({passes[-1]['message']}); "
                               "give more records, or fit fewer groups")
    rank, cond, null = identifiability(J, prob.free_names())
    v = prob.expand(x)
    params = [{"name": p.name, "group": p.group, "index": p.index, "axis": p.axis_name,
               "value": float(u * p.scale), "std_error": float(e * p.scale), "units": p.units}
              for p, u, e in zip(prob.params, v, sd)]
    mv, st = prob.described(x)
    report = {
        "groups": list(prob.groups), "records": observations.describe(),
        "parameters": params, "n_parameters": prob.n, "n_free": prob.n_free,
        "not_fitted": not_fitted,
        "damping": ({n: float(v) for n, v in zip(("x_N_s_per_m", "y_N_s_per_m", "z_N_s_per_m", "roll_N_m_s_per_rad",
                                                  "pitch_N_m_s_per_rad", "yaw_N_m_s_per_rad"), prob.damping(x))}
                    if "damping" in prob.groups else None),
        "gauge": ("the coil gains' mean over the driven coils is held at its starting value: the records scale K "
                  "only through remanence x gain") if prob.gauge else None,
        "identifiability": {"rank": rank, "condition_number": cond, "rcond": RCOND},
        "residual_rms_before": _rms_rows(r0), "residual_rms_after": _rms_rows(res),
        "noise_estimate": {n: float(s) for n, s in zip(ROW_NAMES, prob.sigma)},
        "reduced_chi2": s2, "passes": passes,
        "model": prob.model.describe(), "elapsed_s": time.perf_counter() - t0,
        "units": "SI: N, N m; values are deviations from the starting description (relative for remanence and "
                 "gain, m for offsets)",
    }
    return Calibration(mv, st, report)
