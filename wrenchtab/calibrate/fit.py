"""Fit a mover and stator description to wrench records: the machine's tolerances by least squares.

The parameters (groups, ``GROUPS``) are deviations from the description the fit starts from:

``remanence``       per magnet, the relative change of B_r (the wrench is linear in it);
``magnet-offset``   per magnet, its centre's x, y, z offset in the mover frame (m);
``coil-position``   per coil driven in the records, its top centre's x, y, z offset (m);
``coil-height``     the same, z only (m);
``coil-gain``       per coil driven, the relative change of the current it carries per ampere
                    commanded (linear);
``temperature-coefficient``  the magnets' relative change of B_r per kelvin (1/K), from records
                    with a temperature (``temperature_K``): K scales by 1 + a (T - T_ref).

The model is the direct one (exact magnet fields, the description's coil quadrature): a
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
After fitting, a parameter whose standard error exceeds ``LOOSE`` times its typical tolerance
(a coil driven in too few records or too weakly, say) is not fitted: it is held at its starting
value, the rest is fitted again, and the report lists it under ``not_fitted``.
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
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel

from .records import Observations

GROUPS = ("remanence", "magnet-offset", "coil-position", "coil-height", "coil-gain", "temperature-coefficient")
DEFAULT_GROUPS = ("remanence", "magnet-offset", "coil-position", "coil-gain")
SCALES = {"remanence": 0.01, "magnet-offset": 1e-4, "coil-position": 2e-4, "coil-height": 5e-4, "coil-gain": 0.01,
          "temperature-coefficient": 2e-4}
UNITS = {"remanence": "1", "magnet-offset": "m", "coil-position": "m", "coil-height": "m", "coil-gain": "1",
         "temperature-coefficient": "1/K"}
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
    def name(self):
        if self.group == "temperature-coefficient":
            return "temperature coefficient"
        what = "magnet" if self.group in ("remanence", "magnet-offset") else "coil"
        if self.axis < 0:
            return f"{what} {self.index} {'remanence' if self.group == 'remanence' else 'gain'}"
        return f"{what} {self.index} {'xyz'[self.axis]} offset"


def parse_groups(groups):
    if isinstance(groups, str):
        groups = [g.strip() for g in groups.split(",") if g.strip()]
    groups = tuple(groups)
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise CalibrationError(f"parameter groups {list(groups)}; expected some of {list(GROUPS)}")
    if "coil-position" in groups and "coil-height" in groups:
        raise CalibrationError("coil-position already fits each coil's height; give coil-position or coil-height")
    return tuple(g for g in GROUPS if g in groups)


class Problem:
    """The weighted least-squares problem of ``calibrate``: residuals and their Jacobian in the
    scaled parameters (one unit = ``SCALES`` of the group)."""

    def __init__(self, mover, stator, obs, groups=DEFAULT_GROUPS, model=None, fixed=()):
        if not isinstance(obs, Observations) or len(obs) == 0:
            raise CalibrationError("no records to fit; expected load-cell records or flight-log samples")
        self.mover, self.stator, self.obs = get_mover(mover), get_stator(stator), obs
        model = model if model is not None else FieldModel()
        self.model = model.resolve(self.mover)
        self.groups = parse_groups(groups)
        # with magnet parameters each magnet's columns are computed on their own, with the exact
        # fields (a field map is of the nominal magnets); without, the mover is one part, any model
        self.per_magnet = "remanence" in self.groups or "magnet-offset" in self.groups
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
            elif g == "coil-position":
                self.params += [Parameter(g, int(c), a, SCALES[g] * (2.5 if a == 2 else 1.0))
                                for c in self.coils for a in range(3)]
            elif g == "coil-height":
                self.params += [Parameter(g, int(c), 2, SCALES[g]) for c in self.coils]
            elif g == "coil-gain":
                self.params += [Parameter(g, int(c), -1, SCALES[g]) for c in self.coils]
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
        """(remanence scale (magnets,), magnet centres (magnets, 3), coil centres (coils, 3), gains (coils,))."""
        v = self.expand(x)
        rem = np.ones(len(self.mover.magnets))
        cen = np.array([m.center for m in self.mover.magnets])
        cc = self.centers0.copy()
        g = self.gains0.copy()
        for p, u in zip(self.params, v):
            d = u * p.scale
            if p.group == "remanence":
                rem[p.index] += d
            elif p.group == "magnet-offset":
                cen[p.index, p.axis] += d
            elif p.group in ("coil-position", "coil-height"):
                cc[p.index, p.axis] += d
            elif p.group == "coil-gain":
                g[p.index] *= 1.0 + d
        return rem, cen, cc, g

    def alpha(self, x):
        """The temperature coefficient (1/K) at ``x``, or None when neither known nor fitted."""
        a = self.alpha0
        for p, u in zip(self.params, self.expand(x)):
            if p.group == "temperature-coefficient":
                a = (a or 0.0) + u * p.scale
        return a

    def _factor(self, x):
        """(P,) 1 + a (T - T_ref) of each record (ones without temperatures or a coefficient)."""
        if self._dT is None:
            return np.ones(len(self.obs))
        return 1.0 + self.alpha(x) * self._dT

    def described(self, x):
        """The calibrated (Mover, Stator)."""
        rem, cen, cc, g = self.machine(x)
        mags = tuple(replace(m, remanence=float(m.remanence * r), center=c) for m, r, c in zip(self.mover.magnets, rem, cen))
        st = self.stator.with_coil_positions(cc).with_coil_gains(g)
        mv = replace(self.mover, magnets=mags)
        if self.fit_alpha:
            mv = replace(mv, temperature_coefficient=float(self.alpha(x)))
        return mv, st

    # ---- model -------------------------------------------------------------------------------

    def _magnet_columns(self, j, center, cc):
        """(P, S, 6): part j's wrench per ampere carried of each record's slots (part j: magnet j, or
        the whole mover when no magnet is fitted)."""
        wm = self._wms[j]
        m = self.mover.magnets[j]
        if self.per_magnet and not np.array_equal(center, m.center):
            wm = WrenchModel(replace(self.mover, magnets=(replace(m, center=center),)), self.stator, self.model,
                             progress=False)
        c = self.obs.coils
        xyz = cc[np.where(c >= 0, c, c[:, :1])]          # an empty slot repeats the record's first coil
        K = wm.compute(self.obs.poses, xyz)              # (P, 6, S)
        return np.transpose(K, (0, 2, 1))

    def _weights(self, cc, g):
        """(P, S): gain x current carried by each slot (0 for empty slots)."""
        return np.where(self.obs.coils >= 0, g[np.maximum(self.obs.coils, 0)], 0.0) * self.obs.currents

    def predict(self, x):
        """(P, 6) the wrench the model gives every record."""
        rem, cen, cc, g = self.machine(x)
        w = self._weights(cc, g)
        out = np.zeros((len(self.obs), 6))
        for j in range(self.n_parts):
            out += rem[j] * np.einsum("ps,psr->pr", w, self._magnet_columns(j, cen[j], cc))
        return out * self._factor(x)[:, None]

    def residuals(self, x):
        try:
            w = self.predict(x)
        except PoseError:   # a trial step put a coil where the model cannot serve it: the solver steps back
            return np.full(6 * len(self.obs), np.inf)
        return ((w - self.obs.wrench) / self.sigma).ravel()

    def jacobian(self, x):
        """(P * 6, n_free) d residuals / d scaled free variables."""
        rem, cen, cc, g = self.machine(x)
        obs = self.obs
        P, S = obs.coils.shape
        w = self._weights(cc, g)
        J = np.zeros((P, self.n, 6))
        cols = {p.key: k for k, p in enumerate(self.params)}
        coil_groups = [gr for gr in ("coil-position", "coil-height") if gr in self.groups]
        offsets = "magnet-offset" in self.groups
        # the coil-position derivatives of each magnet's columns, by central differences; the magnet
        # offsets' follow from them (the docstring of ``magnet_offset_derivative``)
        axes = (0, 1, 2) if offsets or "coil-position" in self.groups else ((2,) if coil_groups else ())
        R = rotation_matrices(obs.poses[:, 3:6]) if offsets else None
        total = np.zeros((P, S, 6))
        dq = {b: np.zeros((P, S, 6)) for b in axes}       # d(sum_j rem_j K_j)/d(coil position b)
        for j in range(self.n_parts):
            Kj = self._magnet_columns(j, cen[j], cc)
            total += rem[j] * Kj
            k = cols.get(("remanence", j, -1))
            if k is not None:
                J[:, k] = np.einsum("ps,psr->pr", w, Kj) * SCALES["remanence"]
            dj = {}
            for b in axes:
                c2 = cc.copy()
                c2[:, b] += STEP
                hi = self._magnet_columns(j, cen[j], c2)
                c2[:, b] -= 2 * STEP
                dj[b] = (hi - self._magnet_columns(j, cen[j], c2)) / (2 * STEP)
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
        for gr in coil_groups:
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
        res = prob.predict(x) - prob.obs.wrench
        passes.append({"parameters": prob.n_free, "evaluations": int(sol.nfev), "status": int(sol.status),
                       "message": sol.message})
        say(f"pass {len(passes)}: rms residual {np.sqrt(np.mean(res[:, :3] ** 2)):.4g} N (forces)")
        if reweight and k == 0:
            sig = np.sqrt(np.mean(res * res, axis=0))
            prob.sigma = np.maximum(sig, 1e-9 * max(sig.max(), 1e-30))
    return x, res


def _rms_rows(r):
    return {n: float(v) for n, v in zip(ROW_NAMES, np.sqrt(np.mean(r * r, axis=0)))}


def calibrate(mover, stator, observations, groups=DEFAULT_GROUPS, model=None, max_evaluations=50, progress=None):
    """Fit the parameter ``groups`` of ``mover`` and ``stator`` to ``observations``.

    Returns a ``Calibration``; raises ``CalibrationError`` when the records cannot identify what
    is asked (the message names the parameters) or the solver fails.
    """
    from scipy.optimize import least_squares
    t0 = time.perf_counter()
    say = progress if callable(progress) else (lambda msg: None)
    prob = Problem(mover, stator, observations, groups, model)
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
        not_fitted += [{"name": p.name, "group": p.group, "index": p.index,
                        "axis": "xyz"[p.axis] if p.axis >= 0 else None, "std_error_when_fitted": float(e * p.scale),
                        "typical_tolerance": p.scale, "units": UNITS[p.group]} for p, e in loose]
        held += [p.key for p, _ in loose]
        say(f"{len(loose)} parameters are not determined by the records (standard error above their typical tolerance); "
            "holding them at their starting values and fitting the rest")
        v = dict(zip((p.key for p in prob.params), prob.expand(x)))
        sigma = prob.sigma
        prob = Problem(prob.mover, prob.stator, observations, prob.groups, model, fixed=held)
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
    params = [{"name": p.name, "group": p.group, "index": p.index, "axis": "xyz"[p.axis] if p.axis >= 0 else None,
               "value": float(u * p.scale), "std_error": float(e * p.scale), "units": UNITS[p.group]}
              for p, u, e in zip(prob.params, v, sd)]
    mv, st = prob.described(x)
    report = {
        "groups": list(prob.groups), "records": observations.describe(),
        "parameters": params, "n_parameters": prob.n, "n_free": prob.n_free,
        "not_fitted": not_fitted,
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
