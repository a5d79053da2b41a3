"""A machine as built: the nominal mover and stator perturbed by manufacturing tolerances.

A real machine is not its nominal description. ``perturb`` draws one machine from a tolerance
description (seeded, reproducible): per magnet a remanence scale and a centre offset, per coil a
position offset (x, y, z), and per coil a gain (turns, amplifier gain: the current the coil
carries per ampere commanded). The simulator flies such a machine as its plant while the
controller keeps the nominal table (``wrenchtab.simulate(..., plant_tolerances=...)``).

Presets (standard deviations unless said otherwise):

``typical``
    magnets: remanence 1 %, centre 0.1 mm per axis; coils: x, y 0.2 mm, height 0.5 mm; coil gain 1 %.
``thesis-coil-heights``
    the MagFloor's measured spread of coil heights, +-2 mm (thesis Section 4.4.2), drawn uniform in
    [-2, +2] mm; nothing else.
``typical+thesis``
    both.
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
    uniform spread of coil heights (added to ``coil_z``'s); coil_gain : relative sd of each coil's gain.
    """

    remanence: float = 0.0
    magnet_offset: float = 0.0
    coil_xy: float = 0.0
    coil_z: float = 0.0
    coil_z_uniform: float = 0.0
    coil_gain: float = 0.0

    def __post_init__(self):
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise InputError(f"tolerance {k} = {v!r}; expected a finite number >= 0 (SI: relative, or m)")

    def describe(self):
        return dict(self.__dict__)


_TYPICAL = Tolerances(remanence=0.01, magnet_offset=1e-4, coil_xy=2e-4, coil_z=5e-4, coil_gain=0.01)
PRESETS = {
    "typical": _TYPICAL,
    "thesis-coil-heights": Tolerances(coil_z_uniform=0.002),
    "typical+thesis": replace(_TYPICAL, coil_z_uniform=0.002),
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
    mv = replace(mover, magnets=tuple(mags))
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
