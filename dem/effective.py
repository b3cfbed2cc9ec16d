"""The effective one-dimensional sliding model of eqs. (17)-(19)."""

from __future__ import annotations

import numpy as np

from dem.config import DEMConfig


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
