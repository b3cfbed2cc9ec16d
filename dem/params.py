"""The one registry of the particle kernels' parameters: each derived from :class:`DEMConfig`
(and the time step, the pair-sum reuse switch) in exactly one row.

Two typed tables: ``REALS`` (f64, the ``real`` array of the kernels' parameter pack) and
``SWITCHES`` (component switches as i32 0 / 1, the ``switch`` array; tested ``!= 0`` in the
kernels, never a float compared to 0.5).  The indices ``P.<NAME>`` and ``S.<NAME>`` are
generated from the row order, so adding a parameter is one row here and its use in
:mod:`dem.physics`.  Switches stay run-time values rather than ``ti.static`` ones: compile-time
switches were measured at ~3 % per step for a compiled kernel per component combination
(docs/model.md (dem), "Performance design and profile").  The one exception is the terrain:
plane or height field is the kernels' template argument ``terrain`` (one variant per scene;
the plane then pays nothing for the terrain code, docs/model/performance.md), ``S.TERRAIN``
is only tested inside the terrain's code (:mod:`dem.base`).

Plain NumPy: no Taichi import.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dem import forces
from dem.config import DEMConfig


@dataclass(frozen=True)
class Param:
    """One kernel parameter: its index name, how it follows from (config, dt, reuse), what it is."""

    name: str
    derive: Callable[[DEMConfig, float, bool], float]
    doc: str


def _lr(c: DEMConfig) -> float:
    return c.interaction_range if c.force == "eq10" else c.interaction_range / c.diameter


#: f64 parameters (``pm.real[P.<NAME>]``)
REALS: tuple[Param, ...] = (
    Param("DT", lambda c, dt, r: dt, "time step"),
    Param("GX", lambda c, dt, r: forces.gravity_acceleration(c)[0],
          "gravity acceleration vector (x, y, z) in the plane frame"),
    Param("GY", lambda c, dt, r: forces.gravity_acceleration(c)[1], "(y)"),
    Param("GZ", lambda c, dt, r: forces.gravity_acceleration(c)[2], "(z)"),
    Param("K1", lambda c, dt, r: c.k1, "repulsive coefficient (eqs. 10, 11)"),
    Param("K2", lambda c, dt, r: c.k2, "attractive coefficient (eqs. 10, 11)"),
    Param("D", lambda c, dt, r: c.diameter, "D of eq. (10)"),
    Param("LR", lambda c, dt, r: _lr(c), "eq10: L_r; eq11: L_r / D (scale of R_i + R_j)"),
    Param("GAMMA", lambda c, dt, r: c.gamma, "viscosity (eq. 12)"),
    Param("MUD0", lambda c, dt, r: c.mu_d0, "upper dynamic friction (eq. 13)"),
    Param("MUL0", lambda c, dt, r: c.mu_dlow0, "lower dynamic friction (eq. 13)"),
    Param("FVAR", lambda c, dt, r: c.friction_variation, "mu = mu0 (1 + FVAR rgn)"),
    Param("VD", lambda c, dt, r: c.v_d, "velocity threshold of eq. (9)"),
    Param("KW", lambda c, dt, r: c.wall_stiffness, "wall spring"),
    Param("LX", lambda c, dt, r: c.container_length, "container length L_x"),
    Param("W", lambda c, dt, r: c.container_width, "container width W"),
    Param("GAP", lambda c, dt, r: c.base_contact_gap, "base contact: z <= R + gap (eq. 13)"),
    Param("HALF_SKIN2", lambda c, dt, r: (0.5 * c.skin) ** 2, "(skin / 2)^2: rebuild trigger"),
    Param("GCLIP", lambda c, dt, r: c.gaussian_clip, "|rgn| clip"),
    Param("G", lambda c, dt, r: c.g, "g"),
    Param("GHX", lambda c, dt, r: forces.gravity_direction(c)[0],
          "unit gravity direction g_hat (x, y, z): cos of the local slope = -g_hat . n "
          "(eqs. 7, 13); (sin phi, 0, -cos phi) on the plane, (0, 0, -1) on a terrain"),
    Param("GHY", lambda c, dt, r: forces.gravity_direction(c)[1], "(y)"),
    Param("GHZ", lambda c, dt, r: forces.gravity_direction(c)[2], "(z)"),
    Param("TX0", lambda c, dt, r: c.terrain.x0 if c.terrain is not None else 0.0,
          "terrain: x of the centre of cell (0, 0)"),
    Param("TY0", lambda c, dt, r: c.terrain.y0 if c.terrain is not None else 0.0,
          "terrain: y of the centre of cell (0, 0)"),
    Param("TINV", lambda c, dt, r: 1.0 / c.terrain.cellsize if c.terrain is not None else 1.0,
          "terrain: 1 / cellsize"),
    Param("TNMIN", lambda c, dt, r: c.terrain.min_cos() if c.terrain is not None else 1.0,
          "terrain: the smallest n_z of the interpolant (who cannot touch the base)"),
    Param("TANF", lambda c, dt, r: math.tan(c.friction_angle), "tan(phi')"),
    Param("KP", lambda c, dt, r: c.k_p, "k_p of eq. (8)"),
    Param("KC", lambda c, dt, r: c.k_c, "k_c of C' = c_k exp(-k_c theta)"),
    Param("KTH", lambda c, dt, r: c.k_theta, "k_theta of eq. (13)"),
)

#: i32 0 / 1 switches (``pm.switch[S.<NAME>] != 0``)
SWITCHES: tuple[Param, ...] = (
    Param("BASE", lambda c, dt, r: c.base,
          "the base (spring, friction): z = 0 or the terrain's surface"),
    Param("WALLS", lambda c, dt, r: c.walls and c.terrain is None,
          "the up-slope and side walls (off with a terrain)"),
    Param("OPEN", lambda c, dt, r: c.open_front, "open front (no wall at x = L_x)"),
    Param("TRIG", lambda c, dt, r: c.triggering, "eq. (9) rest test"),
    Param("FRIC", lambda c, dt, r: c.friction, "dynamic friction (eq. 13)"),
    Param("REUSE", lambda c, dt, r: r,
          "reuse unchanged pair-force sums (bit-neutral); off: always recompute"),
    Param("WATER", lambda c, dt, r: c.water,
          "theta enters eqs. (7), (8), (13); off: dry (M = m, p = 0, C' = c_k, w = 1)"),
    Param("TERRAIN", lambda c, dt, r: c.terrain is not None,
          "the base is a height field (dem.base): local frame, extent, NODATA cells; the "
          "kernels' template argument ``terrain`` selects the code, this is tested inside it"),
)


class _Index:
    """Attribute per table row: its index (a Python int, a constant inside the kernels)."""

    def __init__(self, table: tuple[Param, ...]) -> None:
        names = [p.name for p in table]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate parameter names in {names}")
        for k, name in enumerate(names):
            setattr(self, name, k)
        self.count = len(names)


#: index of each real parameter
P = _Index(REALS)
#: index of each switch
S = _Index(SWITCHES)


def kernel_params(config: DEMConfig, dt: float, *, reuse_pair_sums: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(reals f64, switches i32) for the kernels' parameter pack, from the registry's rows.

    ``config`` must have its container size set (:class:`dem.Simulation` infers it).
    """
    reals = np.array([float(p.derive(config, dt, reuse_pair_sums)) for p in REALS],
                     dtype=np.float64)
    switches = np.array([1 if p.derive(config, dt, reuse_pair_sums) else 0 for p in SWITCHES],
                        dtype=np.int32)
    return reals, switches
