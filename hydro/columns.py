"""Many infiltration columns stepped together: the hydrology the coupling layer advances.

Eq. (8) of the paper spreads the 1D solution over the slope as theta(x, y, z, t) =
k(x, y) theta(z, t); each column here is one (x, y) cell with its multiplier k and, with noise,
its own forcing delta (``noise.for_column(i)``). All columns share the z* grid, so the
tridiagonal matrix of the implicit corrector is factored once per step size and solved with
all columns as right-hand sides. Without noise the columns are identical up to k, and only one
is integrated. The stepping is :class:`hydro.abm.Core`, the same code the "abm" backend runs.
"""

from __future__ import annotations

import math

import numpy as np

from .abm import Core
from .problems import FractalProblem, Noise

_EPS_STEP = 1e-9  # a step node closer than this fraction of dt* to the current time is merged


class ColumnBatch:
    """``ncol`` columns of eq. (2) advanced in lock-step (ABM scheme, shared grid).

    ``dt`` is the nominal step in t* = t^alpha (the physical step for alpha = 1; equal to the
    step of ``hydro.solve(..., method="abm")`` when t_end = 1): steps land on the multiples of
    ``dt`` in t* (the one nearest to the end of the rain moved onto it, as in
    :func:`hydro.grid.make_grid`) and on every time passed to :meth:`advance`.
    Column i is forced by ``noise.for_column(i)``; with ``noise=None`` the problem's own noise
    (if any) is spawned per column the same way. Without noise a single column is integrated
    and scaled by k.
    """

    def __init__(self, problem: FractalProblem, ncol: int, nz: int = 50, dt: float = 1e-3,
                 k=None, noise: Noise | None = None, corrector: str = "solve"):
        if not isinstance(problem, FractalProblem):
            raise ValueError(f"problem={problem!r} is invalid: ColumnBatch needs a FractalProblem")
        if isinstance(ncol, bool) or not isinstance(ncol, (int, np.integer)) or ncol < 1:
            raise ValueError(f"ncol={ncol!r} is invalid: ncol must be an integer >= 1")
        if isinstance(nz, bool) or not isinstance(nz, (int, np.integer)) or nz < 2:
            raise ValueError(f"nz={nz!r} is invalid: nz must be an integer >= 2")
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt={dt!r} is invalid: dt must be a finite number > 0")
        if noise is not None and not isinstance(noise, Noise):
            raise ValueError(f"noise={noise!r} is invalid: noise must be a hydro.Noise or None")
        self.problem = problem
        self.ncol = int(ncol)
        self.dt = float(dt)
        if k is None:
            self.k = np.ones(self.ncol)
        else:
            self.k = np.asarray(k, dtype=float).reshape(-1)
            if self.k.shape != (self.ncol,) or not np.all(np.isfinite(self.k)) or \
                    np.any(self.k < 0):
                raise ValueError(f"k with shape {np.shape(k)} is invalid: k must be {self.ncol} "
                                 "finite multipliers >= 0")
        # a noise of amplitude 0 (or a problem without noise) makes the columns identical
        if noise is None and not problem.deterministic:
            noise = problem.noise
        self.noisy = noise is not None and noise.amplitude > 0
        noises = [noise.for_column(i) for i in range(self.ncol)] if self.noisy else None
        zstar = np.linspace(0.0, problem.L_star, int(nz) + 1)
        z = np.power(zstar, 2.0 / problem.beta)
        z[-1] = problem.L
        self._z = z
        self._core = Core(problem, zstar, z, corrector, noises)
        self._core.check_stability(self.dt, self.dt)
        self._time = 0.0
        self._steps = 0

    # --- read-only views ---------------------------------------------------------------------
    @property
    def z(self) -> np.ndarray:
        """(nz+1,) physical depths of the nodes."""
        return self._z

    @property
    def time(self) -> float:
        """Current physical time."""
        return self._time

    @property
    def steps(self) -> int:
        """Steps taken so far."""
        return self._steps

    @property
    def theta(self) -> np.ndarray:
        """(ncol, nz+1) current water content k * theta (eq. (8))."""
        th = self._core.theta.T  # (ncol or 1, nz+1)
        return self.k[:, None] * th

    # --- stepping ----------------------------------------------------------------------------
    def advance(self, t: float) -> None:
        """Step eq. (2) until physical time ``t`` exactly (the last step shortened to land)."""
        if not (isinstance(t, (int, float, np.floating)) and math.isfinite(t)):
            raise ValueError(f"t={t!r} is invalid: t must be a finite number >= time "
                             f"({self._time})")
        if t < self._time:
            raise ValueError(f"t={t!r} is invalid: t must be >= the current time {self._time}")
        if t == self._time:
            return
        core = self._core
        target = float(t) ** self.problem.alpha
        dts = self.dt
        eps = _EPS_STEP * dts
        # As in hydro.grid.make_grid, the lattice node nearest to the end of the rain is moved
        # onto it (no sliver step); a rain end within dt*/2 of t* = 0 is inserted instead.
        j_rain = round(core.ts_rain / dts) if math.isfinite(core.ts_rain) else 0
        while core.tstar < target:
            now = core.tstar
            k_next = math.floor(now / dts + _EPS_STEP) + 1
            if j_rain >= 1 and k_next == j_rain and now >= core.ts_rain - eps:
                k_next += 1  # that node now sits on the rain end, already passed
            nxt = k_next * dts
            if core.raining_step(now) and (core.ts_rain < nxt - eps or k_next == j_rain):
                nxt = core.ts_rain
            if nxt >= target - eps:
                nxt = target
            core.step(nxt)
            self._steps += 1
        self._time = float(t)

    def at_depth(self, depth: np.ndarray, column: np.ndarray) -> np.ndarray:
        """theta (k * theta) at each particle's depth in its column, linear in z* (eq. (8)).

        ``depth`` (m,) is clipped to [0, L]; ``column`` (m,) integer column indices.
        """
        depth = np.asarray(depth, dtype=float)
        column = np.asarray(column)
        if depth.shape != column.shape:
            raise ValueError(f"column with shape {column.shape} is invalid: it must match "
                             f"depth's shape {depth.shape}")
        if column.size and (not np.issubdtype(column.dtype, np.integer) or column.min() < 0
                            or column.max() >= self.ncol):
            raise ValueError(f"column={column!r} is invalid: indices must be integers in "
                             f"[0, {self.ncol - 1}]")
        pb = self.problem
        zs = np.power(np.clip(depth, 0.0, pb.L), pb.beta / 2)
        h = self._core.h
        nz = self._z.size - 1
        pos = np.clip(zs / h, 0.0, nz)
        j = np.minimum(pos.astype(np.intp), nz - 1)
        w = pos - j
        th = self._core.theta
        c = column if self.noisy else np.zeros_like(column)
        val = (1.0 - w) * th[j, c] + w * th[j + 1, c]
        return self.k[column] * val

    # --- checkpointing -----------------------------------------------------------------------
    def state(self) -> dict:
        """Everything needed to continue bit-identically (numpy arrays and python scalars)."""
        s = self._core.state()
        s.update(time=self._time, steps=self._steps, k=self.k.copy())
        return s

    def load_state(self, state: dict) -> None:
        """Restore a :meth:`state` of a batch built with the same arguments."""
        self._core.load_state(state)
        self._time = float(state["time"])
        self._steps = int(state["steps"])
        self.k = np.array(state["k"], dtype=float)
