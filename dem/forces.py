"""NumPy forms of the particle laws (eqs. 7, 8, 10, 11, 13, 16).

These are the single source of the per-particle constants that :class:`dem.Simulation` hands to
its Taichi kernels (wet mass, Mohr-Coulomb threshold, mu_D weight) and the reference the tests
compare the kernels with (pair force, pair potential).
"""

from __future__ import annotations

import math

import numpy as np

from dem.config import DEMConfig


def contact_distance(config: DEMConfig, ri: np.ndarray | float,
                     rj: np.ndarray | float) -> np.ndarray:
    """Distance where eq. (10) / (11) switches from repulsion to attraction (D or R_i + R_j)."""
    if config.force == "eq10":
        return np.broadcast_to(np.float64(config.diameter), np.broadcast(ri, rj).shape).copy()
    return np.asarray(ri, dtype=np.float64) + np.asarray(rj, dtype=np.float64)


def cutoff(config: DEMConfig, ri: np.ndarray | float, rj: np.ndarray | float) -> np.ndarray:
    """Interaction radius of eq. (16): L_r for eq. (10), L_r (R_i + R_j) / D for eq. (11)."""
    return config.interaction_range / config.diameter * contact_distance(config, ri, rj) \
        if config.force == "eq11" else \
        np.broadcast_to(np.float64(config.interaction_range), np.broadcast(ri, rj).shape).copy()


def pair_force_magnitude(r: np.ndarray, config: DEMConfig, ri: np.ndarray | float = 0.5,
                         rj: np.ndarray | float = 0.5) -> np.ndarray:
    """Radial pair force of eqs. (10)/(11), positive = repulsive, zero beyond the cutoff (16).

    ``k1 (r/sigma)^-2`` for ``r < sigma`` and ``-k2 (r/sigma)^-2`` for ``sigma < r <= L_r``
    with ``sigma = D`` (eq. 10) or ``R_i + R_j`` (eq. 11); exactly 0 at ``r = sigma``.
    """
    r = np.asarray(r, dtype=np.float64)
    sigma = contact_distance(config, ri, rj)
    lr = cutoff(config, ri, rj)
    s2 = (sigma / r) ** 2
    f = np.where(r < sigma, config.k1 * s2, np.where(r > sigma, -config.k2 * s2, 0.0))
    # (the kernel compares r^2 with sigma^2; identical except for r within rounding of sigma)
    return np.where(r <= lr, f, 0.0)


def pair_potential(r: np.ndarray, config: DEMConfig, ri: np.ndarray | float = 0.5,
                   rj: np.ndarray | float = 0.5) -> np.ndarray:
    """Potential U(r) with -dU/dr = :func:`pair_force_magnitude` and U(L_r) = 0 (eqs. 10, 11)."""
    r = np.asarray(r, dtype=np.float64)
    sigma = contact_distance(config, ri, rj)
    lr = cutoff(config, ri, rj)
    u_sigma = -config.k2 * sigma**2 * (1.0 / sigma - 1.0 / lr)
    u_in = u_sigma + config.k1 * sigma**2 * (1.0 / r - 1.0 / sigma)
    u_out = -config.k2 * sigma**2 * (1.0 / r - 1.0 / lr)
    return np.where(r < sigma, u_in, np.where(r <= lr, u_out, 0.0))


def pair_forces_bruteforce(positions: np.ndarray, radii: np.ndarray,
                           config: DEMConfig) -> np.ndarray:
    """Sum over j of F_ij (eq. 10/11 within eq. 16) for every particle, O(N^2) reference."""
    x = np.asarray(positions, dtype=np.float64)
    d = x[None, :, :] - x[:, None, :]  # d[i, j] = x_j - x_i
    r = np.sqrt((d**2).sum(-1))
    np.fill_diagonal(r, np.inf)
    f = pair_force_magnitude(r, config, radii[:, None], radii[None, :])
    # F on i = -f * (x_j - x_i) / r   (positive f pushes i away from j)
    return -((f / r)[:, :, None] * d).sum(axis=1)


def wet_mass(masses: np.ndarray, theta: np.ndarray, config: DEMConfig) -> np.ndarray:
    """M_i = m_i (1 + theta_i), the dry mass plus absorbed water w_i = theta m_i (eq. 7)."""
    if not config.water:
        return np.asarray(masses, dtype=np.float64).copy()
    return np.asarray(masses, dtype=np.float64) * (1.0 + np.asarray(theta, dtype=np.float64))


def pore_pressure(masses: np.ndarray, theta: np.ndarray, depth: np.ndarray,
                  config: DEMConfig) -> np.ndarray:
    """p_i = k_p theta_i m_i g z_i with z the depth below the surface (eq. 8)."""
    if not config.water:
        return np.zeros_like(np.asarray(masses, dtype=np.float64))
    return config.k_p * np.asarray(theta) * np.asarray(masses) * config.g * np.asarray(depth)


def cohesion_coefficient(rn1: np.ndarray, depth: np.ndarray, config: DEMConfig) -> np.ndarray:
    """c_k = c_k0 (1 + 0.05 rn1(x, y)) (1 + grad * depth) (Section 3; linear in depth, Sec. 2.3)."""
    return config.c_k0 * (1.0 + config.cohesion_variation * np.asarray(rn1)) * (
        1.0 + config.cohesion_depth_gradient * np.asarray(depth))


def cohesion(c_k: np.ndarray, theta: np.ndarray, config: DEMConfig) -> np.ndarray:
    """C' = c_k exp(-k_c theta) (Section 2.3, below eq. 7)."""
    th = np.asarray(theta, dtype=np.float64) if config.water else 0.0
    return np.asarray(c_k, dtype=np.float64) * np.exp(-config.k_c * th)


def mohr_coulomb_threshold(masses: np.ndarray, theta: np.ndarray, depth: np.ndarray,
                           c_k: np.ndarray, config: DEMConfig,
                           cos_slope: np.ndarray | float | None = None,
                           p0: np.ndarray | float = 0.0) -> np.ndarray:
    """tau_f,i = F_s,i + C' with F_s,i = (M_i g cos(phi) - p - p0_i) tan(phi') (eqs. 7, 9).

    F_s is clipped at 0: a pore pressure above the normal load leaves no frictional resistance
    (it cannot pull the particle down-slope).  ``cos_slope``: the cosine of the local slope
    under each particle (a terrain, -g_hat . n); None: cos(phi) of the plane.  ``p0``: a fixed
    pore-pressure force per particle (:meth:`dem.Simulation.set_pore_pressure`).
    """
    m_wet = wet_mass(masses, theta, config)
    p = pore_pressure(masses, theta, depth, config)
    cos = np.cos(config.slope) if cos_slope is None else np.asarray(cos_slope)
    fs = np.maximum(m_wet * config.g * cos - p - p0, 0.0) * np.tan(config.friction_angle)
    return fs + cohesion(c_k, theta, config)


def friction_weight(theta: np.ndarray, config: DEMConfig) -> np.ndarray:
    """w = exp(-k_theta theta), so that mu_D = mu_d w + mu_dlow (1 - w) (eq. 13)."""
    th = np.asarray(theta, dtype=np.float64) if config.water else np.zeros(np.shape(theta))
    return np.exp(-config.k_theta * th)


def mu_dynamic(theta: np.ndarray, config: DEMConfig, rgn1: np.ndarray | float = 0.0,
               rgn2: np.ndarray | float = 0.0) -> np.ndarray:
    """mu_D of eq. (13) with mu_d = mu_d0 (1 + 0.1 rgn1), mu_dlow = mu_dlow0 (1 + 0.1 rgn2)."""
    w = friction_weight(theta, config)
    mu_d = config.mu_d0 * (1.0 + config.friction_variation * np.asarray(rgn1))
    mu_l = config.mu_dlow0 * (1.0 + config.friction_variation * np.asarray(rgn2))
    return mu_d * w + mu_l * (1.0 - w)


def gravity_direction(config: DEMConfig) -> tuple[float, float, float]:
    """The unit vector g_hat of gravity: (sin phi, 0, -cos phi) in the plane's frame,
    (0, 0, -1) with a terrain (whatever ``config.gravity``: it sets the local slope)."""
    if config.terrain is not None:
        return (0.0, 0.0, -1.0)
    return (math.sin(config.slope), 0.0, -math.cos(config.slope))


def gravity_acceleration(config: DEMConfig) -> np.ndarray:
    """g (sin phi, 0, -cos phi) in the plane's frame, (0, 0, -g) with a terrain (force = M_i
    times this)."""
    if not config.gravity:
        return np.zeros(3)
    if config.terrain is not None:
        return np.array([0.0, 0.0, -config.g])
    return config.g * np.array([np.sin(config.slope), 0.0, -np.cos(config.slope)])


def interpolated_theta(theta: np.ndarray, rate: np.ndarray | float, elapsed: float,
                       config: DEMConfig | None = None) -> np.ndarray:
    """theta_i(t) = max(theta_i + rate_i (t - t_set), 0), ``elapsed = t - t_set``: the water
    content of eqs. (7), (8), (13) between two exchanges, linear in time (0 if ``water`` is off).
    """
    th = np.maximum(np.asarray(theta, dtype=np.float64)
                    + np.asarray(rate, dtype=np.float64) * float(elapsed), 0.0)
    if config is not None and not config.water:
        return np.zeros_like(th)
    return th
