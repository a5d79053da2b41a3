"""Reference trajectories r(t): holds, steps and straight moves with trapezoidal speed profiles,
or user samples from a CSV file.

A move goes in a straight line in pose space from one pose to the next, over translation axes
only (speed in m/s, acceleration in m/s^2, along the 3-D path) or rotation axes only (rad/s,
rad/s^2): it accelerates at the given rate to the given speed, cruises, and decelerates to rest
(a triangle profile when the move is too short to reach the speed).
"""
import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from wrenchtab.errors import InputError

from .controller import AXES


@dataclass(frozen=True)
class Segment:
    """One piece of a trajectory: from ``start`` (6,) at ``t0`` to ``end`` (6,) at ``t1`` (s)."""

    kind: str        # "hold", "step" (the jump happens at t0) or "move"
    t0: float
    t1: float
    start: np.ndarray
    end: np.ndarray
    speed: float = 0.0
    accel: float = 0.0

    def describe(self):
        d = {"kind": self.kind, "t0_s": self.t0, "t1_s": self.t1, "from": self.start.tolist(),
             "to": self.end.tolist()}
        if self.kind == "move":
            unit = "m" if np.any(self.end[:3] != self.start[:3]) else "rad"
            d.update(speed=self.speed, accel=self.accel, units=f"{unit}/s, {unit}/s^2")
        return d


def _trapezoid(distance, speed, accel):
    """(duration, t_accel, v_peak) of a rest-to-rest move."""
    if distance * accel <= speed * speed:  # triangle
        ta = math.sqrt(distance / accel)
        return 2.0 * ta, ta, accel * ta
    ta = speed / accel
    return 2.0 * ta + (distance - speed * ta) / speed, ta, speed


def _progress(t, duration, ta, vp, accel, distance):
    """Distance covered (m or rad) at times t (array) since the start of a trapezoid move."""
    t = np.clip(t, 0.0, duration)
    s = np.where(t < ta, 0.5 * accel * t * t, 0.5 * accel * ta * ta + vp * (t - ta))
    td = duration - t
    return np.where(t > duration - ta, distance - 0.5 * accel * td * td, s)


class Trajectory:
    """A reference pose r(t) (6,: m, rad; yaw continuous, any number of turns).

    Build one with ``TrajectoryBuilder`` or ``Trajectory.from_samples``; call it with times (s).
    After its last segment it holds the final pose.
    """

    def __init__(self, segments=None, samples=None, description=""):
        self.segments = list(segments or [])
        self.samples = samples  # (t (m,), poses (m, 6)) for a sampled trajectory
        self.description = description

    @property
    def duration(self):
        if self.samples is not None:
            return float(self.samples[0][-1])
        return self.segments[-1].t1 if self.segments else 0.0

    @property
    def start(self):
        return (self.samples[1][0] if self.samples is not None else self.segments[0].start).copy()

    @classmethod
    def from_samples(cls, t, poses, description="user samples"):
        """Linear interpolation through samples ``t`` (m,) s from 0, strictly increasing, and
        ``poses`` (m, 6) (m, rad)."""
        t = np.asarray(t, dtype=float)
        poses = np.asarray(poses, dtype=float)
        if t.ndim != 1 or len(t) < 2 or poses.shape != (len(t), 6):
            raise InputError(f"trajectory samples: t has shape {t.shape}, poses {poses.shape}; expected (m,) "
                             "and (m, 6) with m >= 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(poses))):
            raise InputError("trajectory samples contain non-finite values; expected finite times and poses")
        if t[0] != 0.0:
            raise InputError(f"trajectory starts at t = {t[0]} s; expected the first sample at t = 0")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise InputError(f"trajectory time goes from {t[bad[0]]} s to {t[bad[0] + 1]} s (sample {bad[0] + 1}); "
                             "expected strictly increasing times")
        return cls(samples=(t, poses), description=description)

    def __call__(self, t):
        """Reference poses (m, 6) at times ``t`` (m,) s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.samples is not None:
            ts, ps = self.samples
            return np.column_stack([np.interp(t, ts, ps[:, k]) for k in range(6)])
        starts = np.array([s.t0 for s in self.segments])
        which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        out = np.empty((len(t), 6))
        for k in np.unique(which):
            s = self.segments[k]
            m = which == k
            if s.kind in ("hold", "step"):
                out[m] = s.end
            else:
                d = s.end - s.start
                dist = float(np.linalg.norm(d))
                dur, ta, vp = _trapezoid(dist, s.speed, s.accel)
                frac = _progress(t[m] - s.t0, dur, ta, vp, s.accel, dist) / dist
                out[m] = s.start + frac[:, None] * d
        return out

    def describe(self):
        if self.samples is not None:
            return {"description": self.description, "samples": int(len(self.samples[0])),
                    "duration_s": self.duration, "interpolation": "linear"}
        return {"description": self.description, "duration_s": self.duration,
                "segments": [s.describe() for s in self.segments]}


class TrajectoryBuilder:
    """Write a trajectory down piece by piece from a start pose (6,: m, rad).

    Examples
    --------
    >>> b = TrajectoryBuilder([0.0, 0.0, 0.02, 0.0, 0.0, 0.0])
    >>> traj = b.hold(0.2).move(x=0.1, speed=0.3, accel=2.5).hold(0.2).build("a 100 mm x move")
    >>> round(traj.duration, 4), traj([10.0])[0, 0]
    (0.8533, 0.1)
    """

    def __init__(self, start):
        self.pose = np.array(start, dtype=float)
        if self.pose.shape != (6,):
            raise InputError(f"start pose has shape {self.pose.shape}; expected 6 values (m, rad)")
        self.t = 0.0
        self.segments = []

    def _target(self, axes, relative):
        bad = set(axes) - set(AXES)
        if bad:
            raise InputError(f"unknown axes {sorted(bad)}; expected some of {list(AXES)}")
        end = self.pose.copy()
        for a, v in axes.items():
            k = AXES.index(a)
            end[k] = end[k] + v if relative else v
        return end

    def hold(self, duration):
        """Stay at the current pose for ``duration`` (s)."""
        self.segments.append(Segment("hold", self.t, self.t + duration, self.pose.copy(), self.pose.copy()))
        self.t += duration
        return self

    def step(self, hold, **delta):
        """Jump by ``delta`` (axis=value, m or rad) now, then hold the new pose for ``hold`` (s)."""
        end = self._target(delta, True)
        self.segments.append(Segment("step", self.t, self.t + hold, self.pose.copy(), end))
        self.pose = end
        self.t += hold
        return self

    def move(self, speed, accel, **target):
        """Go to ``target`` (axis=value, absolute; m or rad) in a straight line at ``speed`` with
        ``accel`` (m/s and m/s^2 for translations, rad/s and rad/s^2 for rotations)."""
        end = self._target(target, False)
        d = end - self.pose
        if np.any(d[:3] != 0) and np.any(d[3:] != 0):
            raise InputError("a move changes either translation or rotation axes, not both")
        dist = float(np.linalg.norm(d))
        if dist == 0.0:
            return self
        dur, _, _ = _trapezoid(dist, speed, accel)
        self.segments.append(Segment("move", self.t, self.t + dur, self.pose.copy(), end, speed, accel))
        self.pose = end
        self.t += dur
        return self

    def build(self, description=""):
        if not self.segments:
            self.hold(0.0)
        return Trajectory(self.segments, description=description)


_UNITS = {"m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180.0}


def read_trajectory_csv(path):
    """A Trajectory from a CSV file of samples, linearly interpolated.

    The header names the columns with their units: ``t_s`` and any of ``x_m`` / ``x_mm``,
    ``y_*``, ``z_*``, ``roll_rad`` / ``roll_deg``, ``pitch_*``, ``yaw_*`` (t, x, y and z
    required; missing angles are 0). Times start at 0 and increase strictly; yaw is continuous
    (write 360 deg, not 0, after a full turn).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"trajectory file {str(path)!r} does not exist; expected a CSV file")
    with open(p, newline="") as f:
        rows = list(csv.reader(f))
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 3:
        raise InputError(f"trajectory file {str(path)!r} has {max(len(rows) - 1, 0)} samples; expected a header "
                         "and at least 2 rows")
    header = [h.strip() for h in rows[0]]
    cols = {}
    for j, h in enumerate(header):
        name, _, unit = h.rpartition("_")
        if name not in ("t",) + AXES or (name == "t" and unit != "s") or (name != "t" and unit not in _UNITS) \
                or (name in AXES[:3] and unit not in ("m", "mm")) or (name in AXES[3:] and unit not in ("rad", "deg")):
            raise InputError(f"trajectory column {h!r} in {str(path)!r}; expected t_s, x_m or x_mm (also y, z), "
                             "roll_rad or roll_deg (also pitch, yaw)")
        if name in cols:
            raise InputError(f"trajectory column {name!r} appears twice in {str(path)!r}")
        cols[name] = (j, 1.0 if name == "t" else _UNITS[unit])
    missing = [a for a in ("t", "x", "y", "z") if a not in cols]
    if missing:
        raise InputError(f"trajectory file {str(path)!r} has no column for {missing}; expected t_s, x, y, z and "
                         "optionally roll, pitch, yaw")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]])
    except ValueError as exc:
        raise InputError(f"trajectory file {str(path)!r}: {exc}; expected numbers") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise InputError(f"trajectory file {str(path)!r}: rows have different numbers of values; expected "
                         f"{len(header)} per row")
    t = data[:, cols["t"][0]]
    poses = np.zeros((len(t), 6))
    for k, a in enumerate(AXES):
        if a in cols:
            j, scale = cols[a]
            poses[:, k] = data[:, j] * scale
    return Trajectory.from_samples(t, poses, description=f"samples from {p.name}")
