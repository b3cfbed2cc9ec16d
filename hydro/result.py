"""The one result object every backend returns (like SciPy's ``OdeResult``).

:meth:`Solution.at` reads theta between the stored nodes and output times:

* method ``"analytic"`` (with its ``problem``): the series evaluated exactly at each (z, t) asked,
  where it can be (:func:`hydro.analytic.refuses` accepts that time), else as below;
* otherwise linear in the transformed depth z* = z^{beta/2} of eq. (2) (z for eq. (1) or without
  a problem), where the nodes are uniform and the solution is smooth: linear in physical z,
  the first cell alone costs O(h^{beta/2}) near the surface (d z*/d z is singular at z = 0 for
  beta != 2), 1e-4..1e-3 at nz = 100;
* and linear in physical t between output times. Like the time interpolation of
  :mod:`hydro.grid` it is exact for the boundary data (linear in t) and a convex combination of
  two admissible states, so it keeps the maximum principle; interpolating in t* = t^alpha
  would not and, measured, doubles the error for alpha = 0.75.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

_REL_BOUND = 1e-12  # relative slack on the bounds of z and t (rounding of the nodes)


def _space_power(problem: object) -> float:
    """p with z* = z**p: beta/2 for eq. (2) (FractalProblem), else 1."""
    from .problems import FractalProblem

    return problem.beta / 2 if isinstance(problem, FractalProblem) else 1.0


@dataclass
class Solution:
    """theta(z, t) of one column.

    ``z`` (nz+1,) physical depths, ``t`` (nt,) output times, ``theta`` (nt, nz+1),
    ``method`` the backend name, ``stats`` at least ``{"steps": int, "wall_time": float}``,
    ``problem`` the problem solved (sets the interpolation variable of :meth:`at`),
    ``pressure_head`` (nt, nz+1) the pressure head [m] where the backend computes one (the
    infinite-slope methods ``"iverson"`` and ``"srivastava-yeh"``), else None.
    """

    z: np.ndarray
    t: np.ndarray
    theta: np.ndarray
    method: str
    stats: dict = field(default_factory=dict)
    problem: object = None
    pressure_head: np.ndarray | None = None

    def at(self, z, t) -> np.ndarray:
        """theta at depths ``z`` and times ``t`` (broadcast together), see the module docstring.

        Raises ValueError for a depth outside [z[0], z[-1]] or a time outside [t[0], t[-1]].
        """
        z, t = np.broadcast_arrays(np.asarray(z, float), np.asarray(t, float))
        self._check_bounds(z, t)
        zc = np.clip(z, self.z[0], self.z[-1])
        tc = np.clip(t, self.t[0], self.t[-1])
        out = self._interpolate(zc, tc)
        if self.method == "analytic" and self.problem is not None:
            out = self._exact(zc, tc, out)
        return out

    # --- pieces --------------------------------------------------------------------------------
    def _check_bounds(self, z: np.ndarray, t: np.ndarray) -> None:
        zlo, zhi = float(self.z[0]), float(self.z[-1])
        tlo, thi = float(self.t[0]), float(self.t[-1])
        zs = _REL_BOUND * max(abs(zlo), abs(zhi), 1e-300)
        ts = _REL_BOUND * max(abs(tlo), abs(thi), 1e-300)
        if z.size and not (np.all(np.isfinite(z)) and z.min() >= zlo - zs
                           and z.max() <= zhi + zs):
            raise ValueError(f"z={z!r} is invalid: depths must lie in [{zlo}, {zhi}]")
        if t.size and not (np.all(np.isfinite(t)) and t.min() >= tlo - ts
                           and t.max() <= thi + ts):
            raise ValueError(f"t={t!r} is invalid: times must lie in [{tlo}, {thi}] "
                             "(the output times)")

    def _interpolate(self, z: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Bilinear: linear in z* between the nodes, linear in t between the output times."""
        p = _space_power(self.problem)
        nodes = np.power(np.asarray(self.z, float), p)
        zs = np.power(z, p)
        nz = nodes.size - 1
        j = np.clip(np.searchsorted(nodes, zs, side="right") - 1, 0, nz - 1)
        wz = np.clip((zs - nodes[j]) / (nodes[j + 1] - nodes[j]), 0.0, 1.0)
        th = np.asarray(self.theta, float)
        if self.t.size == 1:
            return (1.0 - wz) * th[0, j] + wz * th[0, j + 1]
        tt = np.asarray(self.t, float)
        k = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 2)
        span = tt[k + 1] - tt[k]
        with np.errstate(invalid="ignore", divide="ignore"):
            wt = np.where(span > 0, (t - tt[k]) / np.where(span > 0, span, 1.0), 1.0)
        wt = np.clip(wt, 0.0, 1.0)
        lo = (1.0 - wz) * th[k, j] + wz * th[k, j + 1]
        hi = (1.0 - wz) * th[k + 1, j] + wz * th[k + 1, j + 1]
        return (1.0 - wt) * lo + wt * hi

    def _exact(self, z: np.ndarray, t: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out`` replaced by the analytic series at each (z, t), one evaluation per
        distinct time; a time the series refuses (too many terms, e.g. t -> 0) or cannot
        reach (the fractional expansion after the rain) keeps the interpolated value."""
        from . import analytic
        from .problems import FractalProblem, FractionalProblem

        pb = self.problem
        if analytic.applies(pb) is not None:
            return out
        flat_t = t.ravel()
        flat_z = z.ravel()
        res = np.array(out, dtype=float).reshape(-1)
        times, inverse = np.unique(flat_t, return_inverse=True)
        skipped = 0
        for i, ti in enumerate(times):
            ti = float(ti)
            sel = inverse == i
            if isinstance(pb, FractalProblem):
                if analytic.refuses(pb, [ti]) is not None:
                    skipped += 1
                    continue
                res[sel] = analytic.theta(pb, flat_z[sel], ti)
            elif isinstance(pb, FractionalProblem):
                if not ti <= pb.rain_duration:
                    skipped += 1
                    continue
                from . import analytic_fractional

                val = analytic_fractional.theta(pb, flat_z[sel], ti)
                # the nodes' boundary values exactly, as the backend stores them
                val = np.where(flat_z[sel] <= 0.0, pb.surface(ti), val)
                res[sel] = np.where(flat_z[sel] >= pb.L, pb.bottom(ti), val)
        if skipped:
            log.debug("Solution.at: the series refused %d of %d times; interpolated there",
                      skipped, times.size)
        if not math.isfinite(float(np.max(np.abs(res), initial=0.0))):
            raise FloatingPointError("Solution.at: the analytic series gave non-finite values")
        return res.reshape(out.shape)
