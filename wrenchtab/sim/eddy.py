"""Eddy-current damping of a thin conducting cover sheet, per axis, from the mover's own field.

The stator's aluminium cover sheet damps the mover's motion. The thesis gives one number for it
(the lag of the 500 mm/s x ramp, which ``experiments.THESIS_DAMPING`` turns into a tangential
coefficient); this module carries that one number to the other five axes with the physics of a
thin sheet instead of guessing them.

Model (low speed, thin infinite sheet)
--------------------------------------
A sheet of conductance per square sigma d at height z_s sees the normal field B_z(x, y, t) of the
moving magnets. Its eddy currents are divergence-free, J = curl(psi z), and Faraday's law gives
laplacian(psi) = sigma d dB_z/dt. When the mover is slow against the sheet's reaction speed
2 / (mu_0 sigma d) (~40 m/s for 1.3 mm of aluminium) the currents' own field is negligible, and the
dissipated power is, by Parseval over the sheet's plane::

    P = sigma d sum_k |F[dB_z/dt](k)|^2 / |k|^2

For a velocity q_j along pose axis j, dB_z/dt = q_j dB_z/dq_j, so the damping coefficient of
axis j is c_j = P / q_j^2 = sigma d sum_k |F[dB_z/dq_j]|^2 / |k|^2. For a translation along x,
F[dB_z/dx] = -i k_x F[B_z]; moving up, the field below the mover falls as exp(-|k| h), so
|F[dB_z/dz]| = |k| |F[B_z]|. Hence, for any mover, c_z = c_x + c_y exactly, and the tilts and yaw
follow from the same sum with dB_z/dq_j taken by central differences of the exact field.
``cover_sheet_damping`` returns the six coefficients scaled to a given tangential one (the
ratios need no conductivity); ``thin_sheet_damping`` the absolute ones for a given sigma d.
Off-diagonal terms (e.g. x with pitch, about an origin above the sheet) are not kept: the plant's
damping is one coefficient per axis.

A closed form checks the sum: a vertical dipole m at height h over the sheet has
c_x = 3 mu_0^2 m^2 sigma d / (128 pi h^4) (and c_z = 2 c_x).
"""
import math

import numpy as np

from wrenchtab.base.checks import count, number
from wrenchtab.physics.mover import field_at


DEFAULT_POINTS = 256      # grid points per side of the sheet patch
STEP = (1e-5, 1e-5, 1e-5, 1e-4, 1e-4, 1e-4)   # central-difference steps (m x3, rad x3)


def thin_sheet_damping(mover, pose, sheet_z, conductance, n=DEFAULT_POINTS, span=None):
    """Damping coefficients (6,) of a thin sheet at height ``sheet_z`` under ``mover`` at ``pose``.

    Parameters
    ----------
    mover : Mover
    pose : array-like, shape (6,)
        Mover pose (m, rad); the sheet is the plane z = ``sheet_z`` below it.
    sheet_z : float
        Height (m) of the sheet's mid-plane in the system frame.
    conductance : float
        sigma d: conductivity times thickness (S, per square).
    n : int
        Grid points per side of the square patch of sheet the sum runs over.
    span : float, optional
        Side (m) of that patch, centred under the mover; default three times the magnets' extent
        (the field has decayed to nothing at its edge).

    Returns
    -------
    ndarray, shape (6,)
        N s/m (x, y, z), N m s/rad (roll, pitch, yaw), for rates of the pose's coordinates at
        zero tilt (roll, pitch and yaw rates are then the angular velocity's components).
    """
    p = np.asarray(pose, dtype=float).reshape(6)
    n = count(n, "sheet grid points per side", 16, 4096)
    conductance = number(conductance, "sheet conductance", "S", minimum=0.0)
    span = number(span if span is not None else 3.0 * max(map(abs, mover.xy_bounds())) * 2.0, "sheet patch side", "m", minimum=0.0,
                  strict=True)
    h = span / n
    c = (np.arange(n) - n / 2 + 0.5) * h
    X, Y = np.meshgrid(p[0] + c, p[1] + c, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, float(sheet_z))])
    k = 2 * math.pi * np.fft.fftfreq(n, d=h)
    K2 = k[:, None] ** 2 + k[None, :] ** 2
    K2[0, 0] = np.inf                       # the mean mode carries no current
    out = np.empty(6)
    for j in range(6):
        dp = np.zeros(6)
        dp[j] = STEP[j]
        dB = (field_at(mover, p + dp, pts)[:, 2] - field_at(mover, p - dp, pts)[:, 2]) / (2 * STEP[j])
        F = np.fft.fft2(dB.reshape(n, n)) * h * h       # continuous transform, T m^2 per unit of q_j
        out[j] = conductance * float(np.sum(np.abs(F) ** 2 / K2)) / span ** 2
    return out


def cover_sheet_damping(mover, pose, sheet_z, tangential, n=DEFAULT_POINTS, span=None):
    """The six damping coefficients of a thin sheet whose x, y coefficient is ``tangential``.

    ``tangential`` (N s/m) is the measured or estimated coefficient along x and y (their mean is
    scaled to it); the others follow from ``thin_sheet_damping``'s ratios. Returns (6,): N s/m
    x3, N m s/rad x3.
    """
    tangential = number(tangential, "tangential damping", "N s/m", minimum=0.0)
    d = thin_sheet_damping(mover, pose, sheet_z, 1.0, n=n, span=span)
    return tangential * d / (0.5 * (d[0] + d[1]))
