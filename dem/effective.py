"""The effective one-dimensional sliding model of eqs. (17)-(19).

:func:`velocity` / :func:`position` are eq. (19) with constant coefficients;
:func:`applied_terms` measures, on a particle state, the coefficients of eq. (18) as the step
kernel applies them (wet mass, friction only on the base, resting particles still), which the
run records in ``timeseries.csv`` and ``coupling.analysis.physics`` integrates with time-varying
coefficients.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from dem import forces
from dem.config import DEMConfig


class AppliedTerms(NamedTuple):
    """Means over the mobile particles of what eq. (18) needs (NaN when none is mobile)."""

    mean_vx_mobile: float  #: <v_x> over the mobile particles
    wet_mass: float  #: <M> = <m (1 + theta)> over the mobile particles (eq. 7)
    base_fraction: float  #: share of the mobile particles touching the base, z <= R + gap
    mu_base: float  #: <mu_D(theta)> (eq. 13) over the mobile particles touching the base


def applied_terms(positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                  masses: np.ndarray, theta: np.ndarray, mobile: np.ndarray,
                  config: DEMConfig) -> AppliedTerms:
    """The coefficients of eq. (18) that the particle model applies, at one state.

    The step kernel (``dem.step``, ``dem.physics``) moves only the mobile particles; gravity
    is M_i g (so its acceleration does not depend on the mass), viscosity -gamma v / M_i with
    the wet mass M_i = m_i (1 + theta_i) (eqs. 7, 12), and the friction of eq. (13) acts only on
    a particle touching the base (z <= R_i + ``base_contact_gap``; none without ``friction`` or
    ``base``).  Its coefficient mu_D(theta) is taken at the mean of the Section 3 Gaussian
    variations (zero).  On the inclined plane only (a terrain run gets NaN for the base share
    and mu_D).  So the mean acceleration along x of the mobile particles is
    g sin(phi) - base_fraction * mu_base * g cos(phi) - gamma <v_x / M> + internal forces.
    """
    mob = np.asarray(mobile, dtype=bool)
    if not mob.any():
        return AppliedTerms(math.nan, math.nan, math.nan, math.nan)
    x = np.asarray(positions, dtype=np.float64)[mob]
    r = np.asarray(radii, dtype=np.float64)[mob]
    th = np.asarray(theta, dtype=np.float64)[mob]
    vx = float(np.mean(np.asarray(velocities, dtype=np.float64)[mob, 0]))
    m_wet = float(np.mean(forces.wet_mass(np.asarray(masses, dtype=np.float64)[mob], th,
                                          config)))
    if getattr(config, "terrain", None) is not None:  # not the plane: no base share here
        return AppliedTerms(vx, m_wet, math.nan, math.nan)
    on = x[:, 2] <= r + config.base_contact_gap
    if not (config.friction and config.base):
        on = np.zeros_like(on)
    frac = float(on.mean())
    mu = float(np.mean(forces.mu_dynamic(th[on], config))) if on.any() else math.nan
    return AppliedTerms(vx, m_wet, frac, mu)


def acceleration_terms(m_mean: float, mu_mean: float, config: DEMConfig) -> tuple[float, float]:
    """(A, B) of eq. (18) written as dv/dt = A - B v: A = g (sin phi - <mu_D> cos phi),
    B = gamma / <m>."""
    if not m_mean > 0:
        raise ValueError(f"m_mean={m_mean!r} is outside the valid range (0, inf)")
    if not mu_mean >= 0:
        raise ValueError(f"mu_mean={mu_mean!r} is outside the valid range [0, inf)")
    phi = config.slope
    return config.g * (np.sin(phi) - mu_mean * np.cos(phi)), config.gamma / m_mean


def velocity(t: np.ndarray | float, v0: float, m_mean: float, mu_mean: float,
             config: DEMConfig) -> np.ndarray:
    """Down-slope velocity of eq. (19): v(t) = (v0 - v_inf) exp(-gamma t / <m>) + v_inf.

    ``v_inf = <m> g (sin phi - <mu_D> cos phi) / gamma``; for ``gamma = 0`` the limit
    ``v0 + g (sin phi - <mu_D> cos phi) t`` is returned.  Eq. (19) holds while v > 0 (friction
    opposes the motion); it is the solution of eq. (18) for the sliding phase.
    """
    t = np.asarray(t, dtype=np.float64)
    a, b = acceleration_terms(m_mean, mu_mean, config)
    if b == 0.0:
        return v0 + a * t
    v_inf = a / b
    return (v0 - v_inf) * np.exp(-b * t) + v_inf


def position(t: np.ndarray | float, x0: float, v0: float, m_mean: float, mu_mean: float,
             config: DEMConfig) -> np.ndarray:
    """Down-slope position, the time integral of eq. (19)."""
    t = np.asarray(t, dtype=np.float64)
    a, b = acceleration_terms(m_mean, mu_mean, config)
    if b == 0.0:
        return x0 + v0 * t + 0.5 * a * t**2
    v_inf = a / b
    return x0 + v_inf * t + (v0 - v_inf) * (1.0 - np.exp(-b * t)) / b
