"""The 1 kHz pose controller: six independent PIDs in the system frame (thesis Section 4.1).

Each axis (x, y, z, roll, pitch, yaw) runs a discrete PID on its error e = r - x, with the
thesis' derivative (Algorithm 4.1): the reference and the measurement are differentiated
separately, the reference's rate is ignored when a step is detected (|de/dt| > |dx/dt| and
|de/dt| >= a threshold: no derivative kick, but ramps keep their feed-forward rate), and the
derivative passes a first-order low-pass y_n = (1 - Ts/T) y_{n-1} + (Ts/T) x_n (thesis eq. 4.4;
T = 2 ms on the 64-coil prototype, 4 ms on the MagFloor, where it reads 0.75 / 0.25). The
integral is the running sum Ts sum e. The PIDs' outputs are the wrench (Fx, Fy, Fz, Tx, Ty, Tz)
in the system frame, torques about the mover origin -- the rows of K -- plus the gravity
feed-forward m g on Fz (thesis Section 4.1). Axes the mover does not control (the yaw of the
5-DOF single disc) get no gains.

Gains
-----
``design_gains`` derives the gains from the mover's mass and inertia: on each axis with mass
(or moment of inertia) M the PD pair places the closed loop M s^2 + kd s + kp at natural
frequency w_n = 2 pi f_n with damping ratio zeta, and the integral's zero sits at w_n / 7::

    kp = M w_n^2,    kd = 2 zeta M w_n,    ki = kp w_n / 7

The default f_n = 6 Hz, zeta = 0.8 reproduce the scale of both seeds' hand-tuned gains: for the
0.99 kg four-disc mover kp = 1407 N/m, kd = 59.7 N s/m, ki = 7577 N/(m s) against the paper's
1200, 60, 6000 (Table 2); for the 6.6 kg Halbach mover kp = 9380 N/m, kd = 398 N s/m against the
thesis' 10000 and 350 (Table 4.1). ``gains="paper"`` and ``gains="thesis"`` give those tables.
"""
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from wrenchtab.base.checks import vector
from wrenchtab.errors import InputError


AXES = ("x", "y", "z", "roll", "pitch", "yaw")
NATURAL_FREQUENCY = 6.0     # Hz
DAMPING_RATIO = 0.8
INTEGRAL_RATIO = 1.0 / 7.0  # integral zero / natural frequency
# Derivative-kick threshold on |de/dt| (m/s x3, rad/s x3): a reference change of more than 0.1 mm
# or 0.057 deg within one 1 ms cycle counts as a step (its kick, kd * 0.1 m/s, is a few N at the
# designed gains). Smooth references (the trapezoid profiles here) change de/dt far less per
# cycle, and during a ramp |de/dt| < |dx/dt|, so ramps keep the reference rate.
KICK_THRESHOLD = (0.1, 0.1, 0.1, 1.0, 1.0, 1.0)
# The poses a controller may take its model at (its decoupling, a fed-forward wrench): the measured
# ones, or those predicted from them over the prediction lead (``predicted_poses``).
DECOUPLE_POSES = ("measured", "predicted")
PREDICT_WINDOW = 5        # control periods over which a measured velocity is taken

# Paper Table 2 (our reading of its columns: P, I, D per DOF; N/m, N/(m s), N s/m for x, y, z and
# N m/rad, N m/(rad s), N m s/rad for roll, pitch, yaw).
PAPER_GAINS = {
    "single_disc": {"kp": (1200, 1200, 1200, 1.5, 1.5, 0.0), "ki": (6000, 6000, 6000, 8.0, 8.0, 0.0),
                    "kd": (55, 55, 55, 0.055, 0.055, 0.0)},
    "four_disc": {"kp": (1200, 1200, 1200, 1.5, 1.5, 2.0), "ki": (6000, 6000, 6000, 8.0, 8.0, 8.0),
                  "kd": (60, 60, 60, 0.07, 0.07, 0.07)},
}
# Thesis Table 4.1, camera feedback (the Halbach mover): 64-coil prototype and MagFloor.
THESIS_GAINS = {
    "proto64": {"kp": (10000, 10000, 11000, 180, 180, 200), "ki": (4800, 4800, 50000, 400, 400, 180),
                "kd": (350, 350, 325, 4, 4, 6.5)},
    "magfloor": {"kp": (9000, 9000, 11000, 180, 180, 220), "ki": (35000, 35000, 50000, 600, 600, 600),
                 "kd": (350, 350, 325, 6, 6, 6.5)},
}

# Measurement noise, thesis Table 5.3 (standard deviation per axis; mm and deg there, SI here).
NOISE_PRESETS = {
    "proto64-lasers": (0.00056e-3, 0.00060e-3, 0.00015e-3, 0.00036, 0.00053, 0.00048),
    "proto64-cameras": (0.00176e-3, 0.00209e-3, 0.00281e-3, 0.00074, 0.00076, 0.00045),
    "magfloor-cameras": (0.0114e-3, 0.0101e-3, 0.0121e-3, 0.00415, 0.00454, 0.00255),
}
for _k, _v in NOISE_PRESETS.items():
    NOISE_PRESETS[_k] = tuple(v if i < 3 else math.radians(v) for i, v in enumerate(_v))


@dataclass(frozen=True)
class Gains:
    """PID gains per axis x, y, z, roll, pitch, yaw.

    Parameters
    ----------
    kp : array-like, shape (6,)
        N/m (x, y, z), N m/rad (roll, pitch, yaw).
    ki : array-like, shape (6,)
        N/(m s), N m/(rad s).
    kd : array-like, shape (6,)
        N s/m, N m s/rad.
    source : str
        Where they come from.
    """

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    source: str = "user"

    def __post_init__(self):
        for name, unit in (("kp", "N/m, N m/rad"), ("ki", "N/(m s), N m/(rad s)"), ("kd", "N s/m, N m s/rad")):
            object.__setattr__(self, name, vector(getattr(self, name), 6, f"gains {name}", unit, nonnegative=True))

    def describe(self):
        return {"kp": self.kp.tolist(), "ki": self.ki.tolist(), "kd": self.kd.tolist(), "source": self.source,
                "units": {"kp": "N/m, N m/rad", "ki": "N/(m s), N m/(rad s)", "kd": "N s/m, N m s/rad"}}


def controlled_axes(mover):
    """(6,) bool: the pose axes the mover's controlled wrench rows act on (Fx..Tz <-> x..yaw)."""
    from wrenchtab.physics.mover import ROW_NAMES
    return np.array([r in mover.controlled_rows for r in ROW_NAMES])


def design_gains(mover, natural_frequency=NATURAL_FREQUENCY, damping_ratio=DAMPING_RATIO,
                 integral_ratio=INTEGRAL_RATIO):
    """PID gains from the mover's mass and inertia for a stated closed-loop natural frequency.

    Parameters
    ----------
    mover : Mover
    natural_frequency : float
        f_n (Hz) of each axis' PD pair M s^2 + kd s + kp (default 6 Hz).
    damping_ratio : float
        zeta of that pair (default 0.8).
    integral_ratio : float
        The integral's zero ki / kp as a fraction of w_n = 2 pi f_n (default 1/7); 0 for PD.

    Returns
    -------
    Gains
        Zero on axes the mover does not control.
    """
    for v, what in ((natural_frequency, "natural frequency (Hz)"), (damping_ratio, "damping ratio")):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{what} = {v!r}; expected a finite number > 0")
    if not (isinstance(integral_ratio, (int, float)) and math.isfinite(integral_ratio) and integral_ratio >= 0):
        raise InputError(f"integral ratio = {integral_ratio!r}; expected a finite number >= 0")
    M = np.array([mover.mass] * 3 + list(mover.inertia))
    wn = 2.0 * math.pi * natural_frequency
    on = controlled_axes(mover)
    kp = np.where(on, M * wn * wn, 0.0)
    kd = np.where(on, 2.0 * damping_ratio * M * wn, 0.0)
    ki = kp * wn * integral_ratio
    return Gains(kp, ki, kd, f"design: f_n = {natural_frequency:g} Hz, zeta = {damping_ratio:g}, "
                             f"ki/kp = {integral_ratio:.4g} w_n")


def resolve_gains(gains, mover, stator, **design):
    """Gains from None (``design_gains``), "paper", "thesis", a dict {kp, ki, kd} or a Gains."""
    if gains is None or (isinstance(gains, str) and gains == "design"):
        return design_gains(mover, **design)
    if isinstance(gains, Gains):
        return gains
    if isinstance(gains, (str, Path)) and str(gains).lower().endswith((".json", ".toml")):
        gains = _read_gains(gains)
    if isinstance(gains, dict):
        missing = {"kp", "ki", "kd"} - set(gains)
        if missing:
            raise InputError(f"gains has no {sorted(missing)}; expected a dict with kp, ki, kd (6 values each)")
        return Gains(gains["kp"], gains["ki"], gains["kd"], str(gains.get("source", "user")))
    if gains == "paper":
        if mover.name not in PAPER_GAINS:
            raise InputError(f"gains = 'paper' exist for the movers {sorted(PAPER_GAINS)}, not {mover.name!r}; "
                             "use the designed gains (gains=None) or give kp, ki, kd")
        g = PAPER_GAINS[mover.name]
        return Gains(g["kp"], g["ki"], g["kd"], f"paper Table 2 ({mover.name})")
    if gains == "thesis":
        if mover.name != "halbach" or stator.name not in THESIS_GAINS:
            raise InputError(f"gains = 'thesis' are the Halbach mover's on {sorted(THESIS_GAINS)}, not "
                             f"{mover.name!r} on {stator.name!r}; use the designed gains or give kp, ki, kd")
        g = THESIS_GAINS[stator.name]
        return Gains(g["kp"], g["ki"], g["kd"], f"thesis Table 4.1 ({stator.name}, cameras)")
    raise InputError(f"gains = {gains!r}; expected None / 'design', 'paper', 'thesis', a dict with kp, ki, kd, "
                     "a JSON / TOML file with them, or a wrenchtab.sim.Gains")


def _read_gains(path):
    """{kp, ki, kd, source} from a JSON or TOML file with kp, ki, kd (6 values each, SI)."""
    import json
    import tomllib
    p = Path(path)
    if not p.is_file():
        raise InputError(f"gains file {str(path)!r} does not exist; expected a JSON or TOML file with kp, ki, kd")
    try:
        d = json.loads(p.read_text()) if p.suffix.lower() == ".json" else tomllib.loads(p.read_text())
    except ValueError as exc:
        raise InputError(f"gains file {str(path)!r} is not valid {p.suffix[1:].upper()}: {exc}") from None
    if not isinstance(d, dict):
        raise InputError(f"gains file {str(path)!r} holds {type(d).__name__}; expected a table with kp, ki, kd")
    return {**d, "source": f"file {p.name}"}


def derivative_time_constant_for(stator):
    """The thesis' derivative filter time constant (s): 4 ms on the MagFloor, 2 ms otherwise."""
    return 0.004 if stator.name == "magfloor" else 0.002


class PIDController:
    """Six discrete PIDs with the thesis' derivative (Algorithm 4.1) and gravity feed-forward.

    Parameters
    ----------
    gains : Gains
    period : float
        Sample time Ts (s), 1 ms at 1 kHz.
    derivative_time_constant : float or None
        T (s) of the derivative low-pass; None or <= Ts: no filter.
    kick_threshold : array-like, shape (6,)
        |de/dt| (m/s, rad/s) from which a reference change counts as a step.
    feedforward : array-like, shape (6,)
        Constant wrench (N, N m) added to the PID output (the gravity feed-forward m g on Fz).
    """

    def __init__(self, gains, period, derivative_time_constant, kick_threshold=KICK_THRESHOLD,
                 feedforward=(0.0,) * 6):
        self.gains = gains
        self.period = float(period)
        T = derivative_time_constant
        self.alpha = 0.0 if (T is None or T <= self.period) else 1.0 - self.period / T
        self.kick_threshold = vector(kick_threshold, 6, "kick threshold", "m/s, rad/s", nonnegative=True)
        self.feedforward = np.array(feedforward, dtype=float)
        self.integral = np.zeros(6)
        self.de_f = np.zeros(6)
        self._r = None
        self._x = None
        self.kicks = 0

    def __call__(self, r, x):
        """Wrench command (6,: N, N m, system frame) for reference ``r`` and measurement ``x``
        (6,: m, rad, yaw unwrapped)."""
        if self._r is None:
            self._r = r.copy()
            self._x = x.copy()
        Ts = self.period
        e = r - x
        rdot = (r - self._r) / Ts
        xdot = (x - self._x) / Ts
        self._r[:] = r
        self._x[:] = x
        de = rdot - xdot
        kick = (np.abs(de) > np.abs(xdot)) & (np.abs(de) >= self.kick_threshold)
        if kick.any():
            de = np.where(kick, -xdot, de)
            self.kicks += 1
        self.de_f = self.alpha * self.de_f + (1.0 - self.alpha) * de
        self.integral += e * Ts
        g = self.gains
        return g.kp * e + g.ki * self.integral + g.kd * self.de_f + self.feedforward


def prediction_lead(delay, Ts, amplifier_tau):
    """(s) How far ahead of its measurement a controller takes its model: the measurement's ``delay``,
    half the control period ``Ts`` (the currents act over the whole period: the middle is their
    average to second order) and the amplifiers' time constant (their currents lag the command)."""
    return delay + 0.5 * Ts + amplifier_tau


def predicted_poses(measured, k, lead, Ts, window=PREDICT_WINDOW):
    """(..., 6) the poses ``lead`` (s) after the latest measurement ``measured[k]``, predicted at the
    velocity of the last ``window`` periods (fewer at the start): with the measurement's age as the
    lead, the poses now; with ``prediction_lead``, where the model is taken. ``measured`` (T, ..., 6)
    m and rad (yaw unwrapped), one per control period ``Ts`` (s); at constant acceleration a the
    prediction falls short by a lead (lead + window Ts) / 2."""
    w = min(window, k)
    if w == 0:
        return measured[k].copy()
    return measured[k] + (measured[k] - measured[k - w]) * (lead / (w * Ts))
