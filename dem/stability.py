"""The largest stable time step of the explicit particle integrators (eqs. 10-15).

Every force of the model that depends on a position is a spring for small displacements:

* the pair force of eq. (10) / (11), ``F = k1 (r/sigma)^-2`` inside contact and
  ``-k2 (r/sigma)^-2`` outside (``sigma = D`` for eq. 10, ``R_i + R_j`` for eq. 11), has the
  stiffness ``|dF/dr| = 2 k sigma^2 / r^3``, i.e. ``2 k / sigma`` at contact ``r = sigma``
  (``k = k1`` on the repulsive side, ``k2`` on the attractive side);
* the base and the walls are linear springs ``k_w`` (``DEMConfig.wall_stiffness``) per unit
  penetration (``dem.kernels.wall_force``).  On the plane the base (normal e_z) and the
  container walls (e_x, e_y) push along orthogonal directions, so their stiffnesses never add
  along one direction: ``k_w``.  On a terrain (``DEMConfig.terrain``) the base pushes along
  the local normal n and a NODATA wall along a horizontal e; the two springs together have
  the stiffness matrix ``k_w (n n^T + e e^T)``, whose largest eigenvalue is
  ``k_w (1 + |n . e|) <= 2 k_w`` (:func:`wall_stiffness`; two walls of a concave corner are
  orthogonal to each other).

A pair oscillates with its reduced mass ``m_i m_j / (m_i + m_j) >= m_min / 2``, so for the
lightest particle of mass ``m_min`` the stiffest contact has the angular frequency
``omega^2 = k_max / m_min`` with ``k_max = max(2 * 2 k / sigma_min, k_w)``.  For this linear
oscillator the central-difference (velocity Verlet) scheme is stable for
``omega dt <= 2``, i.e. ``dt <= 2 sqrt(m_min / k_max)`` (the classical critical DEM step).
:func:`max_stable_dt` takes :data:`SAFETY` = 0.1 of it (``omega dt <= 0.2``, more than 30 steps
per contact period): Euler (eq. 14) and Heun (eq. 15) are not stable on the undamped
oscillator at any step (their amplification per step is ``sqrt(1 + (omega dt)^2)`` and
``sqrt(1 + (omega dt)^4 / 4)``), a particle touches many springs at once (up to about twelve
neighbours and the base, whose stiffnesses add) and the repulsion stiffens as ``r^-3`` below
contact; a tenth of the critical step is the customary DEM margin for that.

Two more bounds come from the viscosity ``-gamma v`` of eq. (12):

* the explicit update of ``dv/dt = -gamma v / M`` is stable for ``dt < 2 M / gamma``;
* forward Euler (eq. 14) on the damped contact ``x'' = -(k/m) x - (gamma/m) x'`` has the
  amplification ``|1 + lambda dt|`` with ``lambda = -gamma/(2m) +- i sqrt(k/m - gamma^2/4m^2)``,
  which is below 1 iff ``dt < gamma / k``: the viscosity must remove per step the energy Euler
  injects.  (Without viscosity Euler has no stable step; only the oscillator bound applies.)

``max_stable_dt`` is the smallest of these; :func:`lightest_mass` and :func:`smallest_contact`
give ``m_min`` and ``sigma_min`` of the initial states of :mod:`dem.initial` without building
them (the bound must not depend on the seed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from dem.config import DEMConfig
from dem.initial import CLIP_SIGMAS

SAFETY = 0.1
"""Fraction of the critical oscillator step ``2 sqrt(m_min / k_max)`` that is accepted."""


@dataclass(frozen=True)
class StepBound:
    """The largest accepted time step and what sets it."""

    dt_max: float  # the smallest of the bounds below (inf if none applies)
    oscillator: float  # SAFETY * 2 sqrt(m_min / k_max)
    viscous: float  # 2 m_min / gamma
    euler_damping: float  # gamma / k_max (integrator "euler" only, else inf)
    m_min: float  # lightest (dry) particle mass
    k_max: float  # stiffest contact seen by it: max(2 * pair stiffness, wall stiffness)
    limit: str  # "oscillator", "viscous", "euler_damping" or "none"

    def describe(self) -> str:
        """One line naming the binding bound and its inputs (for error messages)."""
        if self.limit == "none":
            return "no stability bound applies (no springs, no viscosity)"
        text = {
            "oscillator": f"{SAFETY:g} x the critical step 2 sqrt(m_min/k_max)",
            "viscous": "the viscous bound 2 m_min/gamma",
            "euler_damping": "the Euler (eq. 14) damped-contact bound gamma/k_max",
        }[self.limit]
        return (f"{text} = {self.dt_max:.6g} (m_min = {self.m_min:.6g}, k_max = "
                f"{self.k_max:.6g}; see dem.stability)")


def pair_stiffness(config: DEMConfig, sigma: float) -> float:
    """|dF/dr| of eq. (10)/(11) at contact r = sigma: 2 max(k1, k2) / sigma."""
    if not sigma > 0:
        raise ValueError(f"sigma={sigma!r} is outside the valid range (0, inf)")
    return 2.0 * max(config.k1, config.k2) / sigma


def wall_stiffness(config: DEMConfig) -> float:
    """The stiffest combination of base and wall springs one particle can touch: ``k_w`` on
    the plane (orthogonal springs), ``2 k_w`` on a terrain with NODATA walls (base along the
    tilted normal + a vertical wall), ``k_w`` on a terrain without (module docstring)."""
    t = config.terrain
    if t is None:
        return config.wall_stiffness if (config.walls or config.base) else 0.0
    walls = t.has_walls
    if walls and config.base:
        return 2.0 * config.wall_stiffness
    return config.wall_stiffness if (walls or config.base) else 0.0


def max_stable_dt(config: DEMConfig, m_min: float, sigma_min: float,
                  integrator: str = "euler", safety: float = SAFETY) -> StepBound:
    """The largest stable step for particles of mass >= ``m_min`` and contact distance
    >= ``sigma_min`` (see the module docstring for the derivation)."""
    if not (m_min > 0 and math.isfinite(m_min)):
        raise ValueError(f"m_min={m_min!r} is outside the valid range (0, inf)")
    # a pair oscillates with its reduced mass >= m_min / 2: twice the stiffness on m_min
    k_pair = 2.0 * pair_stiffness(config, sigma_min)
    k_wall = wall_stiffness(config)
    k_max = max(k_pair, k_wall)
    inf = math.inf
    osc = safety * 2.0 * math.sqrt(m_min / k_max) if k_max > 0 else inf
    visc = 2.0 * m_min / config.gamma if config.gamma > 0 else inf
    eul = config.gamma / k_max if (integrator == "euler" and config.gamma > 0 and k_max > 0) \
        else inf
    bounds = {"oscillator": osc, "viscous": visc, "euler_damping": eul}
    limit = min(bounds, key=lambda k: bounds[k])
    dt_max = bounds[limit]
    return StepBound(dt_max=dt_max, oscillator=osc, viscous=visc, euler_damping=eul,
                     m_min=float(m_min), k_max=float(k_max),
                     limit=limit if math.isfinite(dt_max) else "none")


def lightest_mass(kind: str, params: Mapping[str, object]) -> float:
    """The smallest mass :mod:`dem.initial` can draw for ``kind`` with these keyword params.

    ``simulation1``: ``m0 (1 - CLIP_SIGMAS mass_range / 4)`` (normal law clipped at
    +-3.5 sigma, sigma = mass_range / 4); ``simulation2``: ``density 4/3 pi r_min^3``.
    """
    if kind == "simulation1":
        m0 = float(params.get("m0", 0.007))  # type: ignore[arg-type]
        mass_range = float(params.get("mass_range", 0.4))  # type: ignore[arg-type]
        return m0 * (1.0 - CLIP_SIGMAS * mass_range / 4.0)
    if kind == "simulation2":
        density = float(params.get("density", 8e-3))  # type: ignore[arg-type]
        r_min = float(params.get("r_min", 0.5))  # type: ignore[arg-type]
        return density * 4.0 / 3.0 * math.pi * r_min**3
    raise ValueError(f"kind={kind!r} is not one of ['simulation1', 'simulation2']")


def smallest_contact(config: DEMConfig, kind: str, params: Mapping[str, object]) -> float:
    """The smallest contact distance sigma of eq. (10)/(11): D, or 2 R_min for eq. (11)."""
    if config.force == "eq10":
        return float(config.diameter)
    if kind == "simulation1":
        return 2.0 * float(params.get("radius", 0.5))  # type: ignore[arg-type]
    if kind == "simulation2":
        return 2.0 * float(params.get("r_min", 0.5))  # type: ignore[arg-type]
    raise ValueError(f"kind={kind!r} is not one of ['simulation1', 'simulation2']")
