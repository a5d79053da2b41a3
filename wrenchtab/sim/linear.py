"""The linear model a controller is designed from: the mover at a pose, hovering on its currents.

Around a pose p0 with coil currents i0 (by default the minimum-norm currents that carry the
mover's weight, K+ (0, 0, m g, 0, 0, 0)), the wrench W(p, i) = K(p) i on the mover is, to first
order, W0 + S dp + K0 di, where K0 = K(p0) and S = dW/dp at constant currents is the
**magnetic stiffness** (6 x 6: N/m, N/rad, N m/m, N m/rad). The plant the controller sees is then

    d(dp)/dt = dv
    M d(dv)/dt = S dp + K0 di - D dv            (M: mass and the inertia turned by the yaw)
    d(di)/dt = (u - di) / tau                   (the amplifiers' small-signal lag)
    y = dp delayed by the measurement delay     (a Pade approximant, or a whole-sample shift)

with u the commanded coil currents. At a level pose the Euler-angle rates are the angular
velocity in the system frame, and the torque about the mover origin (its centre of mass) drives
them through the inertia in the system frame, R_z I R_z^T.

Two properties hold for any Lorentz-force mover and are checked by the tests: the translational
block of S is symmetric and has zero trace (the force is the gradient of the magnets' energy in
the coils' field, which is harmonic where the magnets are: Earnshaw's theorem for these forces).

``closed_loop_step`` closes the loop in discrete time exactly as the simulator's controller does
(1 kHz, the PIDs with the thesis' derivative and kick rule, K+ of the equilibrium), so its step
responses can be set beside ``simulate``'s.
"""
from dataclasses import dataclass, field
import math

import numpy as np

from wrenchtab.base.checks import number
from wrenchtab.errors import InputError
from wrenchtab.physics.mover import STANDARD_GRAVITY as G
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.rotation import rotation_matrix
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel

from .plant import Amplifier, damping_vector

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
STEPS = (2e-5, 2e-5, 2e-5, 2e-4, 2e-4, 2e-4)
"""Central-difference steps (m, rad) of the stiffness (halved once for the Richardson extrapolation)."""


def _wrench(wm, pose, xyz, currents):
    return wm.compute(np.asarray(pose, dtype=float)[None], xyz[None], strict=False)[0] @ currents


def magnetic_stiffness(wm, pose, coils, currents, steps=STEPS):
    """S = dW/dpose (6 x 6) at constant ``currents`` (A) in stator ``coils``: central differences of
    the model's W = K(pose) i at steps h and h/2, Richardson-extrapolated ((4 D(h/2) - D(h)) / 3,
    error O(h^4)). Column j is the derivative along pose axis j (x, y, z m; roll, pitch, yaw rad)."""
    xyz = wm.stator.coil_centers()[np.asarray(coils)]
    i = np.asarray(currents, dtype=float)
    p0 = np.asarray(pose, dtype=float)
    S = np.empty((6, 6))
    for j in range(6):
        d = []
        for h in (steps[j], 0.5 * steps[j]):
            e = np.zeros(6)
            e[j] = h
            d.append((_wrench(wm, p0 + e, xyz, i) - _wrench(wm, p0 - e, xyz, i)) / (2.0 * h))
        S[:, j] = (4.0 * d[1] - d[0]) / 3.0
    return S


def hover_currents(K, mover, rows):
    """Minimum-norm currents (A) giving (0, 0, m g, 0, 0, 0) on the controlled ``rows``."""
    w = np.zeros(6)
    w[2] = mover.mass * G
    Kr = K[list(rows)]
    return Kr.T @ np.linalg.solve(Kr @ Kr.T, w[list(rows)])


@dataclass
class LinearPlant:
    """The linearised plant at a pose: dx/dt = A x + B u, y = C x + D u.

    States: the pose deviation (6: m, rad), its rate (6), the coil currents' deviation (n: A) and the
    delay's states; inputs: the n coils' current commands (A); outputs: the measured pose deviation
    (6). ``stiffness`` S (6 x 6), ``K`` (6 x n) and ``currents`` (the operating point, A) as above;
    ``K_pinv`` the controller's decoupling at the pose (6 rows; zero columns for uncontrolled rows);
    ``decoupling_gain`` G = d(K+(p) w_hover)/dp (n x 6, A/m, A/rad): how the hover currents move when
    the controller decouples at a moved pose. K0 G = -S for an exact decoupling (d(K K+)/dp = 0): a
    controller that re-decouples every cycle cancels the magnetic stiffness up to its table's error.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    pose: np.ndarray
    coils: np.ndarray
    currents: np.ndarray
    K: np.ndarray
    K_pinv: np.ndarray
    stiffness: np.ndarray
    decoupling_gain: np.ndarray
    mass_matrix: np.ndarray
    damping: np.ndarray
    tau: float
    delay: float
    pade_order: int
    rows: tuple
    states: list = field(default_factory=list)

    def replace(self, **changes):
        """This plant with some physical quantities changed and the matrices rebuilt: any of
        ``stiffness``, ``decoupling_gain``, ``K``, ``mass_matrix``, ``damping`` (6,), ``tau`` (s),
        ``delay`` (s), ``pade_order`` (for a sensitivity study; the operating point stays)."""
        bad = set(changes) - {"stiffness", "decoupling_gain", "K", "mass_matrix", "damping", "tau", "delay", "pade_order"}
        if bad:
            raise InputError(f"replace() got {sorted(bad)}; expected some of stiffness, decoupling_gain, K, "
                             "mass_matrix, damping, tau, delay, pade_order")
        v = {"stiffness": self.stiffness, "decoupling_gain": self.decoupling_gain, "K": self.K,
             "mass_matrix": self.mass_matrix, "damping": self.damping, "tau": self.tau, "delay": self.delay,
             "pade_order": self.pade_order, **changes}
        return _assemble(self.pose, self.coils, self.currents, np.asarray(v["K"]), self.K_pinv, np.asarray(v["stiffness"]),
                         np.asarray(v["decoupling_gain"]), np.asarray(v["mass_matrix"]),
                         damping_vector(v["damping"]), float(v["tau"]), float(v["delay"]), int(v["pade_order"]),
                         self.rows)

    def continuous_without_delay(self):
        """(A, B) of the plant without the delay states: [dp, dv, di]."""
        n = len(self.coils)
        m = 12 + n
        return self.A[:m, :m], self.B[:m]

    def to_dict(self):
        """Plain data (SI) for --json: matrices as nested lists, names of states, inputs and outputs."""
        return {"pose": self.pose.tolist(), "coils": self.coils.tolist(), "hover_currents_A": self.currents.tolist(),
                "stiffness": self.stiffness.tolist(),
                "stiffness_units": "rows Fx, Fy, Fz (N), Tx, Ty, Tz (N m) per column x, y, z (m), roll, pitch, yaw (rad)",
                "decoupling_gain": self.decoupling_gain.tolist(),
                "decoupling_gain_units": "A per m (x, y, z), A per rad (roll, pitch, yaw)",
                "K": self.K.tolist(), "K_pinv": self.K_pinv.tolist(), "mass_matrix": self.mass_matrix.tolist(),
                "damping": self.damping.tolist(), "amplifier_time_constant_s": self.tau, "delay_s": self.delay,
                "pade_order": self.pade_order, "controlled_rows": list(self.rows),
                "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
                "states": self.states, "inputs": [f"i{c}_cmd" for c in self.coils],
                "outputs": [f"{a}_measured" for a in AXES]}


def _decoupling_gain(tbl, wm, p0, coils, rows, mover):
    """d(K+(p) w_hover)/dp (n x 6) by central differences: the table's K+ (or the model's), the
    active coils held fixed."""
    w = np.zeros(6)
    w[2] = mover.mass * G
    xyz = wm.stator.coil_centers()[np.asarray(coils)]

    def hover(p):
        if tbl is not None:
            d = tbl.decouple(p, clamp=True)
            if not np.array_equal(d.coils[d.active], coils):
                raise InputError("the active coils change within a finite-difference step of the pose; "
                                 "linearize at a pose away from the activation rule's edges")
            return d.K_pinv[d.active] @ w[list(rows)]
        K = wm.compute(p[None], xyz[None], strict=False)[0][list(rows)]
        return K.T @ np.linalg.solve(K @ K.T, w[list(rows)])

    Gm = np.empty((len(coils), 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = STEPS[j]
        Gm[:, j] = (hover(p0 + e) - hover(p0 - e)) / (2.0 * STEPS[j])
    return Gm


def _pade(tau, order):
    """(a, b, c, d) of the Pade approximant of exp(-s tau) per channel (order 1 or 2)."""
    if tau == 0.0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    if order == 1:  # (1 - s tau/2) / (1 + s tau/2) = -1 + 2 / (1 + s tau/2)
        return np.array([[-2.0 / tau]]), np.array([[2.0 / tau]]), np.array([[2.0]]), np.array([[-1.0]])
    # (1 - s tau/2 + (s tau)^2/12) / (1 + s tau/2 + (s tau)^2/12) = 1 - (s tau) / (1 + s tau/2 + (s tau)^2/12)
    a0, a1 = 12.0 / tau ** 2, 6.0 / tau
    return (np.array([[0.0, 1.0], [-a0, -a1]]), np.array([[0.0], [1.0]]), np.array([[0.0, -2.0 * a1]]),
            np.array([[1.0]]))


def linearize(mover, pose, stator=None, table=None, model=None, amplifier=None, delay=0.0, damping=None,
              currents=None, pade_order=2, stiffness_model=None):
    """The linear plant (``LinearPlant``) of ``mover`` at ``pose`` (x, y, z m; roll, pitch, yaw rad).

    ``table`` (a path or Table, optional): its stator, its active coils at the pose and its K+ as the
    controller's decoupling; without it the stator's activation rule and the model's own K+. K comes
    from the physics model (``model``, default the mover's ``FieldModel()``), the stiffness from
    ``stiffness_model``, default the direct model (``FieldModel("exact")``: the field maps' K is within
    2e-4 of it, their height derivative only within ~2e-3; the direct model costs about a minute
    for the Halbach mover's 36 coils).
    ``currents`` (A, one per active coil): the operating point; default the hover currents.
    ``amplifier``: its small-signal lag (default ``Amplifier(10 A)``: 756 Hz); ``delay`` (s) the
    measurement delay, as a Pade approximant of ``pade_order`` 1 or 2 per axis; ``damping`` (6,: N s/m,
    N m s/rad).
    """
    from wrenchtab.runtime.table import Table, load
    mv = get_mover(mover)
    tbl = None
    if table is not None:
        tbl = table if isinstance(table, Table) else load(table)
        if tbl.mover.describe() != mv.describe():
            raise InputError(f"table {tbl.path!r} is for the mover {tbl.mover.name!r}; got mover {mv.name!r}")
        st = tbl.stator
    else:
        st = get_stator(stator if stator is not None else "proto64")
    p0 = np.asarray(pose, dtype=float)
    if p0.shape != (6,) or not np.all(np.isfinite(p0)):
        raise InputError(f"pose = {pose!r}; expected 6 finite numbers: x, y, z (m), roll, pitch, yaw (rad)")
    delay = number(delay, "delay", "s", minimum=0.0)
    if pade_order not in (1, 2):
        raise InputError(f"pade_order = {pade_order!r}; expected 1 or 2")
    amp = amplifier if amplifier is not None else Amplifier(10.0)
    wm = WrenchModel(mv, st, model if model is not None else FieldModel(), progress=False)
    rows = tuple(int(r) for r in mv.row_indices)
    if tbl is not None:
        d = tbl.decouple(p0)
        coils = d.coils[d.active]
        Kp = np.zeros((len(coils), 6))
        Kp[:, rows] = d.K_pinv[d.active]
    else:
        coils = st.active_coils_at(p0)
        Kp = None
    K0 = wm.wrench_matrix(p0, coils)
    if Kp is None:
        Kr = K0[list(rows)]
        Kp = np.zeros((len(coils), 6))
        Kp[:, rows] = Kr.T @ np.linalg.inv(Kr @ Kr.T)
    i0 = hover_currents(K0, mv, rows) if currents is None else np.asarray(currents, dtype=float)
    if i0.shape != (len(coils),):
        raise InputError(f"currents have shape {i0.shape}; expected one per active coil ({len(coils)})")
    ws = WrenchModel(mv, st, stiffness_model if stiffness_model is not None else FieldModel("exact"), progress=False)
    S = magnetic_stiffness(ws, p0, coils, i0)
    G = _decoupling_gain(tbl, wm, p0, coils, rows, mv)
    Rz = rotation_matrix(0.0, 0.0, p0[5])
    M = np.zeros((6, 6))
    M[:3, :3] = mv.mass * np.eye(3)
    M[3:, 3:] = Rz @ np.diag(mv.inertia) @ Rz.T
    D = damping_vector(damping if damping is not None else (0.0,) * 6)
    return _assemble(p0, np.asarray(coils), i0, K0, Kp, S, G, M, D, amp.tau, delay, pade_order, rows)


def _assemble(p0, coils, i0, K0, Kp, S, G, M, D, tau, delay, pade_order, rows):
    """The LinearPlant of these physical quantities (see the module docstring)."""
    n = len(coils)
    Minv = np.linalg.inv(M)
    A0 = np.zeros((12 + n, 12 + n))
    A0[:6, 6:12] = np.eye(6)
    A0[6:12, :6] = Minv @ S
    A0[6:12, 6:12] = -Minv @ np.diag(D)
    A0[6:12, 12:] = Minv @ K0
    A0[12:, 12:] = -np.eye(n) / tau
    B0 = np.zeros((12 + n, n))
    B0[12:] = np.eye(n) / tau
    a, b, c, dd = _pade(delay, pade_order)
    k = a.shape[0]
    A = np.zeros((12 + n + 6 * k, 12 + n + 6 * k))
    A[:12 + n, :12 + n] = A0
    C = np.zeros((6, A.shape[0]))
    for ax in range(6):  # each measured axis through its own delay
        s0 = 12 + n + k * ax
        if k:
            A[s0:s0 + k, s0:s0 + k] = a
            A[s0:s0 + k, ax] = b[:, 0]
            C[ax, s0:s0 + k] = c[0]
        C[ax, ax] = dd[0, 0]
    B = np.zeros((A.shape[0], n))
    B[:12 + n] = B0
    states = ([f"d{a_}" for a_ in AXES] + [f"d{a_}_rate" for a_ in AXES] + [f"di{c_}" for c_ in coils]
              + [f"delay_{a_}_{j}" for a_ in AXES for j in range(k)])
    return LinearPlant(A, B, C, np.zeros((6, n)), p0, coils, i0, K0, Kp, S, G, M, np.asarray(D, dtype=float), tau,
                       delay, pade_order, rows, states)


def closed_loop_step(lin, gains, step, duration=1.0, period=1e-3, derivative_time_constant=2e-3,
                     delay_samples=None, kick_threshold=(0.1,) * 3 + (1.0,) * 3):
    """The linear plant under the simulator's 1 kHz controller: the response (t, pose deviation)
    to a reference step ``step`` (6,: m, rad) at t = 0.

    The plant without its Pade states is discretised exactly (zero-order hold over one period: the
    commands are held, as the amplifiers are); the measurement is the pose ``delay_samples`` periods
    earlier (default: ``lin.delay`` rounded to periods); the PIDs, their derivative filter and the
    kick rule are ``sim.controller.PIDController``'s; the currents are K+ at the measured pose times the
    hover plus the PID wrench, to first order K+ w + G dp_measured (``LinearPlant.decoupling_gain``)."""
    from scipy.linalg import expm
    from .controller import PIDController
    A0, B0 = lin.continuous_without_delay()
    m, n = A0.shape[0], B0.shape[1]
    E = expm(np.block([[A0, B0], [np.zeros((n, m + n))]]) * period)
    Ad, Bd = E[:m, :m], E[:m, m:]
    d = int(round(lin.delay / period)) if delay_samples is None else int(delay_samples)
    N = int(round(duration / period))
    pid = PIDController(gains, period, derivative_time_constant, kick_threshold)
    ref = np.asarray(step, dtype=float)
    x = np.zeros(m)
    hist = np.zeros((N + d + 1, 6))
    out = np.zeros((N + 1, 6))
    r0 = np.zeros(6)
    pid(r0, np.zeros(6))  # the controller has run at the equilibrium before the step
    for k in range(N + 1):
        out[k] = x[:6]
        hist[k + d] = x[:6]
        meas = hist[k]  # d periods old (zero before the run: the equilibrium)
        w = pid(ref, meas)
        u = lin.K_pinv @ w + lin.decoupling_gain @ meas  # K+ at the measured pose times (hover + w)
        x = Ad @ x + Bd @ u
    return np.arange(N + 1) * period, out


def step_figures(t, y, final):
    """(rise 10-90 % s, 2 % settling s, overshoot %) of one axis' response to a step to ``final``
    (settling NaN when the response ends outside the 2 % band)."""
    y = np.asarray(y) / final
    try:
        t10 = t[np.argmax(y >= 0.1)]
        t90 = t[np.argmax(y >= 0.9)]
    except ValueError:
        return math.nan, math.nan, math.nan
    out = np.flatnonzero(np.abs(y - 1.0) > 0.02)
    if len(out) and out[-1] == len(t) - 1:
        settle = math.nan  # not settled within the response
    else:
        settle = t[out[-1] + 1] if len(out) else t[0]
    return float(t90 - t10), float(settle), float(max(0.0, 100.0 * (y.max() - 1.0)))
