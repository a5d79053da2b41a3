"""The seeds' experiments as named, written-down trajectories, with the plant each one flew on.

Where a seed gives a number it is used; where it does not (the paper states no speeds or
accelerations), the choice is marked ASSUMED here, in this one place. Every run holds its start
pose for 0.2 s, and its end pose for 0.3 s (0.8 s after the thesis' step, 0.5 s after its ramp).
Speeds along a 3-D path, angles as continuous Euler angles (R = Rx Ry Rz); "in place" means the
position is held.

Paper (Trakarnchaiyo & Khamesee 2023, Section 5; 64-coil prototype ``proto64``; 9 A amplifiers;
no latency, noise or damping reported, so none by default):

``paper-single-translation``
    single_disc at z = 26.35 mm (20 mm air gap; ``z=0.03635`` for the 30 mm gap), stroke +-190 mm
    (Section 5.2.1): from (-190, -190) mm along x to (+190, -190), then along y to (+190, +190).
    ASSUMED: 300 mm/s, 2500 mm/s^2 (the thesis' square trajectory, Section 6.4). 3.27 s.
``paper-single-rollpitch``
    single_disc in place at (0, 0, 30 mm) (Section 5.2.2): roll 0 -> +10 -> -10 -> 0 deg, then
    pitch the same. ASSUMED: 40 deg/s, 400 deg/s^2. 3.1 s.
``paper-four-translation``
    four_disc at z = 20 mm, +-75 mm (Section 5.3.1; ``stroke=0.150`` for the +-150 mm path): the
    square (-75, -75) -> (+75, -75) -> (+75, +75) -> (-75, +75) -> (-75, -75) mm, the first leg
    along x from -75 to +75 mm. ASSUMED: 300 mm/s, 2500 mm/s^2. 2.98 s.
``paper-four-rollpitch``
    four_disc in place at (0, 0, 30 mm), yaw 0 (Section 5.3.2): roll 0 -> +10 -> -10 -> 0 deg,
    then pitch the same. ASSUMED: 40 deg/s, 400 deg/s^2. 3.1 s.
``paper-four-yaw``
    four_disc at (38.1, 0, 16) mm (Section 5.3.3): yaw 0 -> 360 deg at 180 deg/s.
    ASSUMED: 720 deg/s^2 (0.25 s to full speed). 2.75 s.

Thesis (Stuart, Section 6; the Halbach mover on the MagFloor, 10 A amplifiers with the code's 9 A
limit, Section 4.3.1; 7 ms latency, Section 6.2; MagFloor camera noise, Table 5.3; eddy-current
damping of the 1.3 mm aluminium cover sheet, see ``THESIS_DAMPING``). The mover origin is at the
magnets' centre plane, 12.7 mm above their bottom; z = 19.2 mm is a 6.5 mm levitation height
(supported: 4.5-7.5 mm, Section 6.4). These need a Halbach table of the MagFloor and a fast
Halbach field model (the direct model costs ~2 s per pose today, ~8000 poses per simulated
second): without a Halbach table they stop before the run with a message saying so.

``thesis-step-x``
    8 mm step in x at (0, 0, 19.2 mm) (Section 6.3, Fig. 6.7). 1.0 s.
``thesis-step-z``
    1 mm step up in z at (0, 0, 19.2 mm) (Section 6.3, Fig. 6.9). 1.0 s.
``thesis-step-yaw``
    1 deg step in yaw at (0, 0, 19.2 mm) (Section 6.3, Fig. 6.11). 1.0 s.
``thesis-ramp-x``
    x from -200 to +200 mm at 500 mm/s with 2500 mm/s^2 (Section 6.4, Fig. 6.16), y = 0,
    z = 19.2 mm. 1.7 s.
``thesis-yaw``
    yaw 0 -> 360 deg at 75 deg/s with 100 deg/s^2 (Section 6.4, Fig. 6.18) at (0, 38.1, 19.2) mm,
    between two coils. 6.05 s.

Calibration flights (what ``wrenchtab calibrate --flight-log`` fits to: hover at a grid of
positions plus slow moves; ``docs/calibration.md``):

``calibration-four``
    four_disc on ``proto64``: a serpentine over a 4 x 4 grid of stops (x, y in {-100, -33, +33,
    +100} mm, z = 20 mm) at 80 mm/s; at each stop a hold, a 30 deg yaw turn (so the discs sit
    at other places over the coils), a 5 mm rise and a +-4 deg roll. Paper plant (9 A). 59.9 s.
``calibration-magfloor``
    the Halbach mover on the MagFloor (thesis plant: cameras, latency, cover-sheet damping): a
    serpentine over a 3 x 3 grid of stops (x, y in {-76.2, 0, +76.2} mm, one coil pitch apart, at
    z = 19.2 mm) at 80 mm/s; at each stop a hold, a 25 deg yaw turn (alternately either way), a
    1.5 mm descent (a 5 mm levitation height) and back, a +-1 deg roll, and the turn back. 34.1 s.
"""
from dataclasses import dataclass, field
import math
from typing import Callable, Optional

from wrenchtab.errors import InputError

from .trajectory import TrajectoryBuilder


DEG = math.pi / 180.0
PAPER_SPEED, PAPER_ACCEL = 0.300, 2.5                   # m/s, m/s^2 (ASSUMED, thesis 6.4)
PAPER_TILT_SPEED, PAPER_TILT_ACCEL = 40 * DEG, 400 * DEG  # ASSUMED
PAPER_YAW_SPEED, PAPER_YAW_ACCEL = 180 * DEG, 720 * DEG   # speed: paper 5.3.3; accel ASSUMED
HALBACH_Z = 0.0127 + 0.0065                             # m: 6.5 mm levitation height


@dataclass(frozen=True)
class CoverSheet:
    """A stator's aluminium cover sheet and the damping it gives the Halbach mover.

    ``tangential`` (N s/m along x and y) is the one estimated number; ``damping`` (6,) carries it
    to all six axes with the thin-sheet model (``wrenchtab.sim.eddy.cover_sheet_damping``) for
    the mover at levitation height ``height`` over a sheet whose mid-plane is at ``mid_z``
    (both m above the coil windings, the system frame's z = 0). ``damping`` is written down here
    (the sum takes a minute); a slow test recomputes it.
    """

    name: str
    thickness: float        # m
    mid_z: float            # m
    height: float           # m: the magnets' bottom above the windings
    tangential: float       # N s/m
    damping: tuple          # N s/m x3, N m s/rad x3


def _sheet(name, thickness, height, tangential, ratios):
    return CoverSheet(name, thickness, 0.0015 + 0.5 * thickness, height, tangential,
                      tuple(round(tangential * r, 4) for r in ratios))


def sheet_damping_of(sheet, n=256):
    """Recompute ``sheet.damping`` from the sheet model (the Halbach mover at zero tilt)."""
    from wrenchtab.physics.presets import get_mover
    from .eddy import cover_sheet_damping
    return cover_sheet_damping(get_mover("halbach"), [0, 0, 0.0127 + sheet.height, 0, 0, 0], sheet.mid_z,
                               sheet.tangential, n=n)


# Eddy-current damping of the cover sheets (Section 6.3: 1.8 mm of aluminium on the 64 coils, 1.3 mm
# on the MagFloor, each 1.5 mm above the windings). The thesis gives no coefficient; one is
# estimated from one experiment: with the state estimator removing the latency's help, the
# 500 mm/s x ramp on the 64 coils lags by 4.851 mm on average at constant speed (Section 7.2), so
# c >= kp e / v = 10000 N/m * 4.851 mm / 0.5 m/s = 97 N s/m there (ASSUMED: the bound itself).
# The MagFloor's sheet is 1.3 instead of 1.8 mm thick, and a thin sheet damps in proportion to its
# thickness: 70 N s/m. The other axes follow from the thin-sheet model, not from a guess: z is
# exactly x + y, and the tilts and yaw are x's coefficient times the ratios of the sums for the
# mover's own field (grid 256^2 over 1 m, converged to 1e-3 against 384^2).
PROTO64_SHEET = _sheet("proto64", 0.0018, 0.0070, 97.0, (1.0, 1.0, 2.002806, 0.015894, 0.015894, 0.016307))
MAGFLOOR_SHEET = _sheet("magfloor", 0.0013, 0.0065, 70.0,
                        (1.0, 1.0, 2.004048, 0.015894, 0.015894, 0.016287))
THESIS_DAMPING = MAGFLOOR_SHEET.damping
THESIS_DELAY = 0.007      # s, Section 6.2: "about a 7 ms delay" with the cameras
START_HOLD, END_HOLD = 0.2, 0.3


@dataclass(frozen=True)
class Experiment:
    """A named experiment: mover, stator, trajectory and the plant and limits it ran with.

    ``build(**params)`` returns the Trajectory; ``params`` are its defaults (SI).
    """

    name: str
    mover: str
    stator: str
    source: str
    build: Callable
    amplifier_limit: float          # A
    controller_limit: float         # A
    damping: tuple = (0.0,) * 6     # N s/m, N m s/rad
    delay: float = 0.0              # s
    noise: Optional[str] = None     # a NOISE_PRESETS name
    needs_table: bool = False       # cannot run without a table of its mover
    params: dict = field(default_factory=dict)

    def trajectory(self, **params):
        allowed = self.params
        bad = set(params) - set(allowed)
        if bad and not allowed:
            raise InputError(f"experiment {self.name!r} takes no parameters (got {', '.join(sorted(bad))}); "
                             "leave out --param")
        if bad:
            raise InputError(f"experiment {self.name!r} has no parameter {', '.join(sorted(bad))}; its parameters: "
                             + ", ".join(f"{k} (m, default {v:g})" for k, v in sorted(allowed.items())))
        for k, v in params.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"experiment parameter {k} = {v!r}; expected a finite length (m)")
        return self.build(**{**allowed, **params})


def _single_translation(z):
    return (TrajectoryBuilder([-0.19, -0.19, z, 0, 0, 0]).hold(START_HOLD)
            .move(PAPER_SPEED, PAPER_ACCEL, x=0.19).move(PAPER_SPEED, PAPER_ACCEL, y=0.19)
            .hold(END_HOLD).build(f"single disc: +-190 mm, x then y, at z = {z * 1e3:g} mm"))


def _tilts(x, y, z, what):
    b = TrajectoryBuilder([x, y, z, 0, 0, 0]).hold(START_HOLD)
    for axis in ("roll", "pitch"):
        for target in (10 * DEG, -10 * DEG, 0.0):
            b.move(PAPER_TILT_SPEED, PAPER_TILT_ACCEL, **{axis: target})
    return b.hold(END_HOLD).build(f"{what}: roll then pitch 0 -> +10 -> -10 -> 0 deg in place at "
                                  f"({x * 1e3:g}, {y * 1e3:g}, {z * 1e3:g}) mm")


def _four_translation(stroke):
    s, v, a = stroke, PAPER_SPEED, PAPER_ACCEL
    return (TrajectoryBuilder([-s, -s, 0.020, 0, 0, 0]).hold(START_HOLD)
            .move(v, a, x=s).move(v, a, y=s).move(v, a, x=-s).move(v, a, y=-s)
            .hold(END_HOLD).build(f"four disc: +-{s * 1e3:g} mm square at z = 20 mm"))


def _four_yaw():
    return (TrajectoryBuilder([0.0381, 0.0, 0.016, 0, 0, 0]).hold(START_HOLD)
            .move(PAPER_YAW_SPEED, PAPER_YAW_ACCEL, yaw=2 * math.pi).hold(END_HOLD)
            .build("four disc: yaw 0 -> 360 deg at 180 deg/s at (38.1, 0, 16) mm"))


def _thesis_step(z):
    return (TrajectoryBuilder([0.0, 0.0, z, 0, 0, 0]).hold(START_HOLD).step(0.8, x=0.008)
            .build("Halbach: 8 mm x step"))


def _thesis_step_z(z):
    return (TrajectoryBuilder([0.0, 0.0, z, 0, 0, 0]).hold(START_HOLD).step(0.8, z=0.001)
            .build("Halbach: 1 mm z step"))


def _thesis_step_yaw(z):
    return (TrajectoryBuilder([0.0, 0.0, z, 0, 0, 0]).hold(START_HOLD).step(0.8, yaw=1.0 * DEG)
            .build("Halbach: 1 deg yaw step"))


def _thesis_ramp(z):
    return (TrajectoryBuilder([-0.2, 0.0, z, 0, 0, 0]).hold(START_HOLD).move(0.5, 2.5, x=0.2).hold(0.5)
            .build("Halbach: x ramp -200 -> +200 mm at 500 mm/s, 2500 mm/s^2"))


def _thesis_yaw(z):
    return (TrajectoryBuilder([0.0, 0.0381, z, 0, 0, 0]).hold(START_HOLD)
            .move(75 * DEG, 100 * DEG, yaw=2 * math.pi).hold(END_HOLD)
            .build("Halbach: yaw 0 -> 360 deg at 75 deg/s, 100 deg/s^2"))


CALIBRATION_SPEED, CALIBRATION_ACCEL = 0.08, 0.5          # m/s, m/s^2: slow moves
CALIBRATION_TURN, CALIBRATION_TURN_ACCEL = 60 * DEG, 240 * DEG


def _calibration_four():
    grid = (-0.1, -0.1 / 3, 0.1 / 3, 0.1)
    v, a, w, aw = CALIBRATION_SPEED, CALIBRATION_ACCEL, CALIBRATION_TURN, CALIBRATION_TURN_ACCEL
    b = TrajectoryBuilder([grid[0], grid[0], 0.020, 0, 0, 0]).hold(START_HOLD)
    yaw = 0.0
    for row, y in enumerate(grid):
        for x in (grid if row % 2 == 0 else grid[::-1]):
            b.move(v, a, x=x, y=y).hold(0.25)
            yaw += 30 * DEG
            b.move(w, aw, yaw=yaw).hold(0.2)
            b.move(v, a, z=0.025).hold(0.2).move(v, a, z=0.020)
            b.move(w, aw, roll=4 * DEG).move(w, aw, roll=-4 * DEG).move(w, aw, roll=0.0).hold(0.1)
    return b.hold(END_HOLD).build("four disc calibration flight: 4 x 4 stops over +-100 mm, yaw, z and roll at each")


def _calibration_magfloor(z, grid=(-0.0762, 0.0, 0.0762), descent=0.0015, rise=0.0, pitch=0.0):
    """The stops ``grid`` (x = y values, m) in a serpentine; at each a 25 deg turn, a descent by
    ``descent`` (and a rise by ``rise``), a +-1 deg roll (and a +-``pitch`` deg pitch)."""
    v, a, w, aw = CALIBRATION_SPEED, CALIBRATION_ACCEL, CALIBRATION_TURN, CALIBRATION_TURN_ACCEL
    b = TrajectoryBuilder([grid[0], grid[0], z, 0, 0, 0]).hold(START_HOLD)
    k = 0
    for row, y in enumerate(grid):
        for x in (grid if row % 2 == 0 else grid[::-1]):
            b.move(v, a, x=x, y=y).hold(0.25)
            # turns stay within 25 deg of the grid: at a coil corner near 45 deg the 36 coils cannot hold
            # the mover within 9 A (K's condition number 31, the hover needs 10-11 A)
            b.move(w, aw, yaw=(25 if k % 2 == 0 else -25) * DEG).hold(0.2)
            b.move(v, a, z=z - descent).hold(0.2)
            if rise:
                b.move(v, a, z=z + rise).hold(0.2)
            b.move(v, a, z=z)
            b.move(w, aw, roll=1 * DEG).move(w, aw, roll=-1 * DEG).move(w, aw, roll=0.0)
            if pitch:
                b.move(w, aw, pitch=pitch * DEG).move(w, aw, pitch=-pitch * DEG).move(w, aw, pitch=0.0)
            b.move(w, aw, yaw=0.0).hold(0.1)
            k += 1
    n = len(grid)
    return b.hold(END_HOLD).build(f"Halbach calibration flight: {n} x {n} stops over +-{1e3 * max(grid):.1f} mm, "
                                  "yaw, z and roll at each")


_PAPER = dict(stator="proto64", amplifier_limit=9.0, controller_limit=9.0)
_THESIS = dict(mover="halbach", stator="magfloor", amplifier_limit=10.0, controller_limit=9.0,
               damping=THESIS_DAMPING, delay=THESIS_DELAY, noise="magfloor-cameras", needs_table=True)

EXPERIMENTS = {e.name: e for e in (
    Experiment("paper-single-translation", "single_disc", source="paper 5.2.1", build=_single_translation,
               params={"z": 0.02635}, **_PAPER),
    Experiment("paper-single-rollpitch", "single_disc", source="paper 5.2.2",
               build=lambda: _tilts(0.0, 0.0, 0.030, "single disc"), **_PAPER),
    Experiment("paper-four-translation", "four_disc", source="paper 5.3.1", build=_four_translation,
               params={"stroke": 0.075}, **_PAPER),
    Experiment("paper-four-rollpitch", "four_disc", source="paper 5.3.2",
               build=lambda: _tilts(0.0, 0.0, 0.030, "four disc"), **_PAPER),
    Experiment("paper-four-yaw", "four_disc", source="paper 5.3.3", build=_four_yaw, **_PAPER),
    Experiment("calibration-four", "four_disc", source="calibration flight", build=_calibration_four, **_PAPER),
    Experiment("calibration-magfloor", source="calibration flight", build=_calibration_magfloor,
               params={"z": HALBACH_Z}, **_THESIS),
    Experiment("thesis-step-x", source="thesis 6.3", build=_thesis_step, params={"z": HALBACH_Z}, **_THESIS),
    Experiment("thesis-step-z", source="thesis 6.3", build=_thesis_step_z, params={"z": HALBACH_Z}, **_THESIS),
    Experiment("thesis-step-yaw", source="thesis 6.3", build=_thesis_step_yaw, params={"z": HALBACH_Z}, **_THESIS),
    Experiment("thesis-ramp-x", source="thesis 6.4", build=_thesis_ramp, params={"z": HALBACH_Z}, **_THESIS),
    Experiment("thesis-yaw", source="thesis 6.4", build=_thesis_yaw, params={"z": HALBACH_Z}, **_THESIS),
)}
PAPER_EXPERIMENTS = tuple(n for n in EXPERIMENTS if n.startswith("paper-"))


def get_experiment(name):
    """The Experiment called ``name`` (see the module docstring)."""
    if isinstance(name, Experiment):
        return name
    exp = EXPERIMENTS.get(name) if isinstance(name, str) else None
    if exp is None:
        raise InputError(f"unknown experiment {name!r}; expected one of {list(EXPERIMENTS)} "
                         "(or a trajectory CSV file)")
    return exp
