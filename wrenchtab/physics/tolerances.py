"""A machine as built: the nominal mover and stator perturbed by manufacturing tolerances.

A real machine is not its nominal description. ``perturb`` draws one machine from a tolerance
description (seeded, reproducible): per magnet a remanence scale, a centre offset and a tilt of
its magnetisation direction, per coil a position offset (x, y, z), per coil a gain (turns,
amplifier gain: the current the coil carries per ampere commanded), and the mover's mass and
centre of mass. The simulator flies such a machine as its plant while the
controller keeps the nominal table (``wrenchtab.simulate(..., plant_tolerances=...)``).

Presets (standard deviations unless said otherwise):

``typical``
    magnets: remanence 1 %, centre 0.1 mm per axis; coils: x, y 0.2 mm, height 0.5 mm; coil gain 1 %.
``thesis-coil-heights``
    the MagFloor's measured spread of coil heights, +-2 mm (thesis Section 4.4.2), drawn uniform in
    [-2, +2] mm; nothing else.
``typical+thesis``
    both.
``magnet-tilt``
    each magnet's magnetisation direction tilted by about a degree (1 deg rms: 0.71 deg per
    component); nothing else. Combine with the others through a dict or a JSON file of the fields
    (``{"remanence": 0.01, ..., "magnet_tilt": 0.0123}``).

The tilts, and the mass and centre of mass, are drawn from their own random streams, so adding
them leaves every other draw of a seed as it was.
"""
from dataclasses import dataclass, replace
import json
import math
from pathlib import Path

import numpy as np

from wrenchtab.errors import InputError

from .mover import Mover


@dataclass(frozen=True)
class Tolerances:
    """Manufacturing tolerances (SI): standard deviations, except ``coil_z_uniform`` (a half width).

    remanence : relative sd of each magnet's B_r; magnet_offset : sd (m) of each magnet's centre per
    axis; coil_xy, coil_z : sd (m) of each coil's position; coil_z_uniform : half width (m) of a
    uniform spread of coil heights (added to ``coil_z``'s); coil_gain : relative sd of each coil's gain;
    magnet_tilt : sd (rad) of each of the two components of a magnet's magnetisation-direction tilt;
    mass : relative sd of the mover's mass; center_of_mass : sd (m) of its centre of mass per axis.
    """

    remanence: float = 0.0
    magnet_offset: float = 0.0
    coil_xy: float = 0.0
    coil_z: float = 0.0
    coil_z_uniform: float = 0.0
    coil_gain: float = 0.0
    magnet_tilt: float = 0.0
    mass: float = 0.0
    center_of_mass: float = 0.0

    def __post_init__(self):
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise InputError(f"tolerance {k} = {v!r}; expected a finite number >= 0 (SI: relative, or m)")

    def describe(self):
        return dict(self.__dict__)

    def magnetization_tilt_draw(self, rng):
        """(2,) one magnet's tilt components (rad)."""
        return self.magnet_tilt * rng.standard_normal(2)


def tilt_basis(axis):
    """(2, 3) two unit vectors perpendicular to the unit ``axis`` (and to each other): the
    directions a magnetisation tilts along (for a z axis: x, y)."""
    a = np.asarray(axis, dtype=float)
    k = int(np.argmin(np.abs(a)))
    u = np.zeros(3)
    u[k] = 1.0
    u -= a * (a @ u)
    u /= np.linalg.norm(u)
    return np.array([u, np.cross(a, u)])


def tilted(axis, t):
    """The unit ``axis`` turned by the small tilt ``t`` (2,) rad along ``tilt_basis(axis)``: a
    rotation by |t| about axis x (t1 u1 + t2 u2) / |t|."""
    a = np.asarray(axis, dtype=float)
    t = np.asarray(t, dtype=float)
    ang = float(np.hypot(t[0], t[1]))
    if ang == 0.0:
        return a
    d = (tilt_basis(a).T @ t) / ang
    return a * math.cos(ang) + d * math.sin(ang)


_TYPICAL = Tolerances(remanence=0.01, magnet_offset=1e-4, coil_xy=2e-4, coil_z=5e-4, coil_gain=0.01)
PRESETS = {
    "typical": _TYPICAL,
    "thesis-coil-heights": Tolerances(coil_z_uniform=0.002),
    "typical+thesis": replace(_TYPICAL, coil_z_uniform=0.002),
    "magnet-tilt": Tolerances(magnet_tilt=math.radians(1.0) / math.sqrt(2.0)),
}


def get_tolerances(spec):
    """A Tolerances from a preset name, a dict of its fields, a JSON file of them, or itself."""
    if isinstance(spec, Tolerances):
        return spec
    if isinstance(spec, dict):
        bad = set(spec) - set(Tolerances.__dataclass_fields__)
        if bad:
            raise InputError(f"tolerances have unknown fields {sorted(bad)}; expected some of "
                             f"{sorted(Tolerances.__dataclass_fields__)}")
        return Tolerances(**spec)
    if isinstance(spec, (str, Path)):
        if str(spec) in PRESETS:
            return PRESETS[str(spec)]
        p = Path(spec)
        if p.is_file():
            try:
                return get_tolerances(json.loads(p.read_text()))
            except json.JSONDecodeError as exc:
                raise InputError(f"tolerance file {str(p)!r} is not JSON: {exc}") from None
    raise InputError(f"plant tolerances = {spec!r}; expected one of {sorted(PRESETS)}, a dict or a JSON file of "
                     f"{sorted(Tolerances.__dataclass_fields__)}")


@dataclass(frozen=True)
class BuiltMachine:
    """One machine drawn from tolerances: its mover and stator (which carries each coil's gain)."""

    mover: Mover
    stator: object
    tolerances: Tolerances
    seed: int

    @property
    def coil_gain(self):
        """(n_coils,) A carried per A commanded."""
        return self.stator.gains()


def perturb(mover, stator, tolerances, seed=0):
    """The machine as built (``BuiltMachine``) for nominal ``mover`` and ``stator``."""
    tol = get_tolerances(tolerances)
    rng = np.random.default_rng(seed)
    mags = []
    for m in mover.magnets:
        scale = 1.0 + tol.remanence * rng.standard_normal()
        if scale <= 0:
            raise InputError(f"remanence tolerance {tol.remanence} drew a non-positive remanence; expected a "
                             "relative spread well below 1")
        mags.append(replace(m, remanence=m.remanence * scale,
                            center=m.center + tol.magnet_offset * rng.standard_normal(3)))
    if tol.magnet_tilt:
        tilt_rng = np.random.default_rng([int(seed), 1])
        mags = [replace(m, magnetization_axis=tilted(m.magnetization_axis, tol.magnetization_tilt_draw(tilt_rng)))
                for m in mags]
    mv = replace(mover, magnets=tuple(mags))
    if tol.mass or tol.center_of_mass:
        body_rng = np.random.default_rng([int(seed), 2])
        scale = 1.0 + tol.mass * body_rng.standard_normal()
        if scale <= 0:
            raise InputError(f"mass tolerance {tol.mass} drew a non-positive mass; expected a relative spread well "
                             "below 1")
        mv = replace(mv, mass=mover.mass * scale,
                     center_of_mass=mover.center_of_mass + tol.center_of_mass * body_rng.standard_normal(3))
    c = stator.coil_centers().copy()
    n = len(c)
    c[:, :2] += tol.coil_xy * rng.standard_normal((n, 2))
    c[:, 2] += tol.coil_z * rng.standard_normal(n) + tol.coil_z_uniform * rng.uniform(-1.0, 1.0, n)
    st = stator.with_coil_positions(c) if (tol.coil_xy or tol.coil_z or tol.coil_z_uniform) else stator
    gain = 1.0 + tol.coil_gain * rng.standard_normal(n)
    if np.any(gain <= 0):
        raise InputError(f"coil gain tolerance {tol.coil_gain} drew a non-positive gain; expected a relative spread "
                         "well below 1")
    return BuiltMachine(mv, st.with_coil_gains(gain), tol, int(seed))
