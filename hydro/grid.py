"""The space and time grids every backend shares, and time interpolation of outputs.

Space: ``nz`` cells, ``nz + 1`` nodes uniform in the transformed depth z* = z^{beta/2}
(fractal) or in z (fractional, where z* = z). Time: steps uniform in t* = t^alpha with
``n = ceil(t_end / dt)`` steps (so ``dt`` is the physical step for alpha = 1 and sets the step
count otherwise), with the nearest node moved onto the end of the rain so the surface switch
is exact.
Outputs at ``t_eval`` are linear interpolations in physical t between the two bracketing
steps: second order in the step like the schemes themselves, exact for the boundary data (which
are linear in t), and a convex combination of two admissible states, so an output never leaves
the maximum-principle bound (interpolating in t* would overshoot it for alpha < 1, where a*t is
convex in t*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .problems import FractalProblem, FractionalProblem

MAX_STEPS = 50_000_000


@dataclass(frozen=True)
class Grid:
    zstar: np.ndarray  # (nz+1,) nodes in the transformed depth
    z: np.ndarray  # (nz+1,) the same nodes in physical depth
    tstar: np.ndarray  # (n+1,) step nodes in t* (t* = t for the fractional problem)
    t: np.ndarray  # (n+1,) the same nodes in physical time
    t_eval: np.ndarray  # (nt,) requested output times (physical)

    @property
    def nz(self) -> int:
        return self.zstar.size - 1

    @property
    def dzstar(self) -> float:
        return float(self.zstar[1] - self.zstar[0])


def _time_power(problem) -> float:
    """Exponent p with t* = t**p: alpha for the fractal problem, 1 for the fractional one."""
    return problem.alpha if isinstance(problem, FractalProblem) else 1.0


def _space_power(problem) -> float:
    return problem.beta / 2 if isinstance(problem, FractalProblem) else 1.0


def to_tstar(problem, t) -> np.ndarray:
    return np.power(np.asarray(t, dtype=float), _time_power(problem))


def to_t(problem, tstar) -> np.ndarray:
    return np.power(np.asarray(tstar, dtype=float), 1.0 / _time_power(problem))


def make_grid(problem: FractalProblem | FractionalProblem, t_end: float, nz: int, dt: float,
              t_eval=None) -> Grid:
    """Build the shared grid; raises ValueError naming any invalid argument."""
    if not (isinstance(t_end, (int, float, np.floating)) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end={t_end!r} is invalid: t_end must be a finite number > 0")
    if isinstance(nz, bool) or not isinstance(nz, (int, np.integer)) or nz < 2:
        raise ValueError(f"nz={nz!r} is invalid: nz must be an integer >= 2")
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} is invalid: dt must be a finite number > 0")
    n = math.ceil(t_end / dt - 1e-9)
    if n > MAX_STEPS:
        raise ValueError(f"dt={dt!r} is invalid: t_end/dt = {n} steps exceeds {MAX_STEPS}")
    p = _time_power(problem)
    ts_end = t_end**p
    tstar = np.linspace(0.0, ts_end, n + 1)
    if problem.rain_duration < t_end:
        # Move the nearest interior node onto the end of the rain (two neighbouring steps of
        # 0.5..1.5 dt*) rather than inserting a sliver step: a sliver spends a damping
        # (Rannacher) step of the implicit schemes on nothing, and then the switch of the
        # surface to no-flux overshoots the maximum principle (3.2 % measured).
        ts_rain = problem.rain_duration**p
        j = int(np.argmin(np.abs(tstar - ts_rain)))
        if 0 < j < n:
            tstar[j] = ts_rain
        elif abs(tstar[j] - ts_rain) > 1e-12 * ts_end:
            tstar = np.sort(np.append(tstar, ts_rain))
    zs_end = problem.L ** _space_power(problem)
    zstar = np.linspace(0.0, zs_end, nz + 1)
    z = np.power(zstar, 1.0 / _space_power(problem))
    z[-1] = problem.L
    if t_eval is None:
        t_eval = np.linspace(0.0, t_end, min(n, 100) + 1)
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    bad = t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0)
    if bad or t_eval[0] < 0 or t_eval[-1] > t_end * (1 + 1e-12):
        raise ValueError(f"t_eval={t_eval!r} is invalid: t_eval must be sorted within [0, t_end]")
    return Grid(zstar=zstar, z=z, tstar=tstar, t=to_t(problem, tstar), t_eval=t_eval)


class Recorder:
    """Collects theta at ``grid.t_eval`` while a backend steps through ``grid.tstar``.

    Call :meth:`push` with every step node in order (the initial state included); outputs
    falling inside (previous node, this node] are linearly interpolated in physical t.
    """

    def __init__(self, problem, grid: Grid, shape_tail: tuple[int, ...] | None = None):
        self._problem = problem
        self.targets = np.asarray(grid.t_eval, dtype=float)
        tail = shape_tail if shape_tail is not None else (grid.nz + 1,)
        self.out = np.full((self.targets.size, *tail), np.nan)
        self._next = 0
        self._prev: tuple[float, np.ndarray] | None = None

    def push(self, tstar: float, theta: np.ndarray) -> None:
        t = float(to_t(self._problem, tstar))
        k = self._next
        while k < self.targets.size and self.targets[k] <= t * (1 + 1e-13) + 1e-300:
            if self._prev is None or t == self._prev[0]:
                self.out[k] = theta
            else:
                t0, th0 = self._prev
                w = (self.targets[k] - t0) / (t - t0)
                self.out[k] = (1 - w) * th0 + w * theta
            k += 1
        self._next = k
        self._prev = (t, np.array(theta, copy=True))

    @property
    def done(self) -> bool:
        return self._next >= self.targets.size
