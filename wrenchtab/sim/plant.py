"""The simulated plant: current amplifiers, the rigid mover and the exact wrench on it.

The plant never uses a lookup table: the wrench on the mover is K_true(pose) i, with K_true from
the direct physics model (``WrenchModel``: exact disc fields, Gauss-Legendre coil quadrature) at
the mover's true pose, for every coil that carries current.

Amplifier model (thesis Section 3.3)
------------------------------------
Each coil's current follows its command (held constant over a control period) as a first-order
lag whose -3 dB bandwidth is the thesis' ideal closed-loop amplifier bandwidth, 756 Hz
(tau = 1 / (2 pi 756 Hz) = 0.21 ms), while the amplifier's output voltage stays within its
saturation V_max = 73 V (measured on the 3 A and 5 A steps, Section 3.3.1). The coil is the
thesis' R = 2.6 Ohm, L = 17 mH, so when the lag asks for more than the voltage can give, the
current rises as L di/dt = +-V_max - R i::

    di/dt = clip((i_cmd - i) / tau, (-V_max - R i) / L, (V_max - R i) / L)

Over one control period this has a closed-form solution (an exponential toward +-V_max / R until
the lag takes over, then the lag's exponential), which is what the plant uses: no stiff
integration. The model reproduces the thesis' measured amplitude-dependent bandwidths
(Section 3.3.2: 659 Hz at 2 A, 432 Hz at 3 A, 236 Hz at 5 A) as 564, 392 and 240 Hz, and its
10-90 % step rise times at 3 A and 5 A (Section 3.3.1: 0.6 ms, 1.2 ms) as 0.67 and 1.04 ms; small
steps rise in 0.46 ms (measured: 0.2 ms), so the small-signal lag is on the slow, conservative
side. The current is also clipped
at the amplifier's current limit (9 A paper, 10 A thesis). The back-EMF of the moving magnets
is not modelled (the current loop rejects it well inside the voltage margin at these speeds).
"""
from dataclasses import dataclass, field
import math
from typing import Optional

import numpy as np

from wrenchtab.base.checks import number
from wrenchtab.errors import InputError
from wrenchtab.physics.mover import STANDARD_GRAVITY as G
from wrenchtab.physics.wrench_model import WrenchModel

from .kernels import rigid_body as _fast


AMPLIFIER_BANDWIDTH = 756.0   # Hz, thesis Section 3.3.2, ideal closed-loop amplifier
AMPLIFIER_VOLTAGE = 73.0      # V, thesis Section 3.3.1, output saturation
COIL_RESISTANCE = 2.6         # Ohm, thesis Section 3.3.2
COIL_INDUCTANCE = 0.017       # H, thesis Section 3.3.2


@dataclass(frozen=True)
class Amplifier:
    """Current amplifier + coil: a first-order lag under a voltage limit, and a current limit.

    Parameters
    ----------
    current_limit : float
        |i| <= current_limit (A); commands beyond it are clipped.
    bandwidth : float
        Small-signal -3 dB bandwidth (Hz) of the first-order lag; default 756 Hz (thesis 3.3.2).
    voltage : float or None
        Output voltage saturation (V); default 73 V (thesis 3.3.1). None: a pure lag.
    resistance, inductance : float
        Coil R (Ohm) and L (H); default 2.6 Ohm, 17 mH (thesis 3.3.2).
    """

    current_limit: float
    bandwidth: float = AMPLIFIER_BANDWIDTH
    voltage: Optional[float] = AMPLIFIER_VOLTAGE
    resistance: float = COIL_RESISTANCE
    inductance: float = COIL_INDUCTANCE

    def __post_init__(self):
        object.__setattr__(self, "current_limit", number(self.current_limit, "amplifier current limit", "A", minimum=0.0, strict=True))
        object.__setattr__(self, "bandwidth", number(self.bandwidth, "amplifier bandwidth", "Hz", minimum=0.0, strict=True))
        object.__setattr__(self, "voltage", number(self.voltage, "amplifier voltage", "V", minimum=0.0, strict=True, allow_none=True))
        object.__setattr__(self, "resistance", number(self.resistance, "coil resistance", "Ohm", minimum=0.0, strict=True))
        object.__setattr__(self, "inductance", number(self.inductance, "coil inductance", "H", minimum=0.0, strict=True))
        if self.voltage is not None and self.current_limit * self.resistance >= self.voltage:
            raise InputError(
                f"amplifier current limit {self.current_limit} A needs {self.current_limit * self.resistance:.4g} V "
                f"across {self.resistance} Ohm, more than its voltage {self.voltage} V; expected a limit "
                f"below {self.voltage / self.resistance:.4g} A")

    @property
    def tau(self):
        """Time constant (s) of the lag: 1 / (2 pi bandwidth)."""
        return 1.0 / (2.0 * math.pi * self.bandwidth)

    def describe(self):
        return {"current_limit_A": self.current_limit, "bandwidth_Hz": self.bandwidth,
                "time_constant_s": self.tau, "voltage_V": self.voltage,
                "coil_resistance_Ohm": self.resistance, "coil_inductance_H": self.inductance}

    def currents(self, i0, command, times):
        """Coil currents at ``times`` after the command was applied.

        Parameters
        ----------
        i0 : ndarray, shape (n,)
            Currents (A) when the command is applied.
        command : ndarray, shape (n,)
            Current commands (A), held constant; clipped at ``current_limit`` here.
        times : ndarray, shape (m,)
            Times (s) >= 0 since the command was applied.

        Returns
        -------
        ndarray, shape (m, n)
            Currents (A).
        """
        i0 = np.asarray(i0, dtype=float)
        c = np.clip(np.asarray(command, dtype=float), -self.current_limit, self.current_limit)
        t = np.asarray(times, dtype=float)[:, None]
        tau = self.tau
        if self.voltage is None:
            return c + (i0 - c) * np.exp(-t / tau)
        s = np.where(c >= i0, 1.0, -1.0)        # solve in the frame where the current rises
        a = s * i0
        b = s * c
        R, L, V = self.resistance, self.inductance, self.voltage
        i_inf = V / R
        # the voltage limit binds while (b - i) / tau > (V - R i) / L, i.e. below i_star
        i_star = (b / tau - V / L) / (1.0 / tau - R / L)
        sat = a < i_star
        t_star = np.where(sat, (L / R) * np.log((i_inf - a) / np.where(sat, i_inf - i_star, 1.0)), 0.0)
        start = np.where(sat, i_star, a)
        rising = i_inf + (a - i_inf) * np.exp(-t * (R / L))
        lag = b + (start - b) * np.exp(-np.maximum(t - t_star, 0.0) / tau)
        out = np.where(sat & (t < t_star), rising, lag)
        return s * out


class RigidBody:
    """Newton-Euler motion of a rigid mover (principal axes of its inertia about the origin along
    the mover axes; its centre of mass at the origin, or at ``center_of_mass``) under a wrench,
    gravity and linear damping, by classic fourth-order Runge-Kutta with the attitude as a unit
    quaternion.

    Parameters
    ----------
    mass : float
        kg.
    inertia : array-like, shape (3,)
        Principal moments about the mover axes (kg m^2).
    gravity : float
        m/s^2 along -z (default standard gravity 9.80665).
    damping : array-like, shape (6,)
        Linear damping: N s/m on the velocity (x, y, z), N m s/rad on the system-frame angular
        velocity; default none.
    center_of_mass : array-like, shape (3,)
        m, mover frame; default the origin.
    """

    def __init__(self, mass, inertia, gravity=G, damping=(0.0,) * 6, center_of_mass=(0.0, 0.0, 0.0)):
        self.mass = number(mass, "mass", "kg", minimum=0.0, strict=True)
        self.inertia = np.ascontiguousarray(inertia, dtype=float)
        if self.inertia.shape != (3,) or not np.all(self.inertia > 0):
            raise InputError(f"inertia = {inertia!r}; expected 3 principal moments > 0 (kg m^2)")
        self.gravity = float(gravity)
        self.damping = damping_vector(damping)
        self.com = np.ascontiguousarray(center_of_mass, dtype=float)
        if self.com.shape != (3,) or not np.all(np.isfinite(self.com)):
            raise InputError(f"center_of_mass = {center_of_mass!r}; expected 3 finite numbers (m, mover frame)")
        c = self.com
        ic = np.diag(self.inertia) - self.mass * (c @ c * np.eye(3) - np.outer(c, c))   # about the centre of mass
        if np.any(np.linalg.eigvalsh(ic) <= 0):
            raise InputError(f"center_of_mass = {c.tolist()} m leaves no positive inertia about it with the moments "
                             f"{self.inertia.tolist()} kg m^2 about the origin; expected a centre of mass nearer "
                             "the origin")
        self._ic_inv = np.ascontiguousarray(np.linalg.inv(ic))
        self._R = np.empty((3, 3))
        self._k = np.empty((4, _fast.STATE_SIZE))
        self._ys = np.empty(_fast.STATE_SIZE)

    @staticmethod
    def state(pose, velocity=(0.0,) * 3, angular_velocity=(0.0,) * 3):
        """State vector (13,) at ``pose`` (6,: m, rad), ``velocity`` (3,: m/s, system frame) and
        ``angular_velocity`` (3,: rad/s, body frame)."""
        y = np.zeros(_fast.STATE_SIZE)
        y[0:3] = pose[0:3]
        y[3:6] = velocity
        _fast.euler_quaternion(float(pose[3]), float(pose[4]), float(pose[5]), y[6:10])
        y[10:13] = angular_velocity
        return y

    def pose(self, y, out=None):
        """Pose (6,) of state ``y``: x, y, z (m), roll, pitch, yaw (rad, yaw in (-pi, pi])."""
        out = np.empty(6) if out is None else out
        _fast.state_pose(y, self._R, out)
        return out

    def rotation(self, y):
        """R (3, 3) of state ``y`` (mover frame to system frame)."""
        R = np.empty((3, 3))
        _fast.quaternion_matrix(y[6:10], R)
        return R

    def derivative(self, y, wrench, out=None):
        """dy/dt (13,) under ``wrench`` (6,: N, N m about the mover origin, system frame)."""
        out = np.empty(_fast.STATE_SIZE) if out is None else out
        if self.com.any():
            _fast.rigid_body_derivative_com(y, np.asarray(wrench, dtype=float), self.mass, self.inertia, self.com,
                                            self._ic_inv, self.gravity, self.damping, self._R, out)
        else:
            _fast.rigid_body_derivative(y, np.asarray(wrench, dtype=float), self.mass, self.inertia,
                                        self.gravity, self.damping, self._R, out)
        return out

    def rk4_step(self, y, h, wrench_at, out=None):
        """One RK4 step of length ``h`` (s) from state ``y``.

        ``wrench_at(stage, pose)`` returns the wrench (6,) at stage 0 (start), 1 and 2 (middle,
        the two midpoint estimates) or 3 (end), given the stage state's pose (6,).
        """
        out = np.empty(_fast.STATE_SIZE) if out is None else out
        k = self._k
        ys = self._ys
        pose = np.empty(6)
        for stage, (a, src) in enumerate(((0.0, None), (0.5 * h, 0), (0.5 * h, 1), (h, 2))):
            if src is None:
                ys[:] = y
            else:
                _fast.rk4_stage(y, k[src], a, ys)
            _fast.state_pose(ys, self._R, pose)
            self.derivative(ys, wrench_at(stage, pose), k[stage])
        _fast.rk4_combine(y, k[0], k[1], k[2], k[3], h, out)
        return out


def damping_vector(damping):
    """(6,) float64 damping coefficients, checked: N s/m (x, y, z), N m s/rad (roll, pitch, yaw)."""
    try:
        d = np.array(damping, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"damping = {damping!r}; expected 6 numbers >= 0 (N s/m x3, N m s/rad x3)") from None
    if d.shape == (1,):
        d = np.concatenate([np.repeat(d, 3), np.zeros(3)])
    if d.shape != (6,) or not np.all(np.isfinite(d)) or np.any(d < 0):
        raise InputError(f"damping = {np.asarray(damping).tolist()}; expected 6 finite numbers >= 0 "
                         "(N s/m on x, y, z; N m s/rad on roll, pitch, yaw)")
    return np.ascontiguousarray(d)


@dataclass
class Plant:
    """The mover on the stator: rigid body, amplifiers, and the exact wrench K_true(pose) i.

    Parameters
    ----------
    mover, stator : Mover, Stator (or preset names)
    amplifier : Amplifier
    damping : array-like, shape (6,)
        Linear damping standing in for the eddy currents of a conducting cover sheet
        (N s/m, N m s/rad); default none.
    model : FieldModel, optional
        Field model of K_true; default the library's default (exact discs, (6, 4, 6) quadrature).
    """

    mover: object
    stator: object
    amplifier: Amplifier
    damping: object = field(default_factory=lambda: np.zeros(6))
    model: object = None
    gravity: float = G

    def __post_init__(self):
        self.wm = WrenchModel(self.mover, self.stator, self.model)
        self.mover = self.wm.mover
        self.stator = self.wm.stator
        self.body = RigidBody(self.mover.mass, self.mover.inertia, self.gravity, self.damping,
                              self.mover.center_of_mass)
        self.damping = self.body.damping
        self.centers = np.ascontiguousarray(self.wm.stator.coil_centers())
        self.gains = self.wm.stator.gains()   # current each winding carries per ampere of its amplifier
        self.k_evaluations = 0

    def K(self, pose, coils):
        """K_true (6, n) at ``pose`` (6,) for stator coil indices ``coils`` (n,), direct model, per ampere
        commanded (the stator's coil gains included)."""
        self.k_evaluations += 1
        return self.wm.compute(np.asarray(pose, dtype=float)[None], self.centers[coils][None], serial=True,
                               strict=False)[0] * self.gains[coils]

    def advance(self, y, i0, command, coils, period, substeps, body=None, external=None):
        """Advance the plant by one control period under a held current command.

        Parameters
        ----------
        y : ndarray, shape (13,)
            Rigid-body state at the start of the period.
        i0, command : ndarray, shape (n,)
            Currents (A) at the start and their commands (A) for the stator coils ``coils``.
        coils : ndarray of int, shape (n,)
        period : float
            Control period (s).
        substeps : int
            RK4 steps per period (step h = period / substeps).
        body : RigidBody, optional
            The mover to advance (default the plant's own; another mover of a fleet on the same stator).
        external : array-like, shape (6,), optional
            A wrench (N, N m, about the mover origin, system frame) held over the period on top of
            the coils' (another mover's magnetic pull).

        Returns
        -------
        states : ndarray, shape (substeps, 13)
            State at the end of each step.
        currents : ndarray, shape (n,)
            Currents (A) at the end of the period.
        """
        h = period / substeps
        offsets = np.arange(2 * substeps + 1) * (0.5 * h)
        cur = self.amplifier.currents(i0, command, offsets)   # (2 substeps + 1, n)
        xyz = self.centers[coils][None]
        carried = cur * self.gains[coils]   # what the windings carry
        states = np.empty((substeps, _fast.STATE_SIZE))
        y0 = y
        wm = self.wm
        body = self.body if body is None else body
        ext = np.zeros(6) if external is None else np.asarray(external, dtype=float)
        for j in range(substeps):
            base = 2 * j

            def wrench_at(stage, pose, base=base):
                self.k_evaluations += 1
                K = wm.compute(pose[None], xyz, serial=True, strict=False)[0]
                return K @ carried[base + (0, 1, 1, 2)[stage]] + ext
            y0 = body.rk4_step(y0, h, wrench_at, states[j])
        return states, cur[-1]
