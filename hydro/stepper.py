"""The stepper contract: every hydrology backend steps; :func:`drive` is the one loop that
steps a core, for :func:`hydro.solve` and for :class:`Stepper` (SciPy's ``OdeSolver`` in
spirit: the solver steps, one driver loops).

Adding a backend is one module plus one line in ``hydro.registry.METHODS``. The module
satisfies :class:`hydro.contract.Backend` (the types; ``tests/test_hydro_contract.py`` checks
every registered one)::

    applies(problem) -> str | None          # None if it can solve this problem, else why not
    refuses(problem, t_eval) -> str | None  # optional: too costly / inaccurate at these times
    BATCHED = True                          # its core steps every column as one array
    FLUX_SURFACE: bool                      # it takes the flux surface
                                            #   (surface_condition="flux")
    EXACT: bool                             # no stepping error, the core may jump to any
                                            #   time in one step
    make_core(problem, zstar, z, noises, *, dt, t_end, **options) -> core

``zstar`` (nz+1,) are the uniform nodes in the backend's transformed depth (z* = z^{beta/2}
for eq. 2, z for eq. 1), ``z`` the same nodes in physical depth, ``noises`` one
:class:`hydro.Noise` per base column or ``None`` (no forcing: one base column serves every
column, scaled by k), ``dt`` the nominal step in t* (t* = t^alpha for eq. 2, t for eq. 1; the
shortest step is dt/2, next to the end of the rain), ``t_end`` the last time a run will ask for
(caputo-abm sizes its memory kernel with it; others ignore it), ``options`` the backend's own
keywords (``corrector=`` for abm, ...).

The core (:class:`hydro.contract.Core`): ``tstar`` (float, current t*), ``theta`` ((nz+1,
nbase) array, the base columns), ``step(t1s)`` (advance from ``tstar`` to ``t1s`` in one step;
:class:`hydro.StepFailed` if it cannot), ``state()`` / ``load_state(s)`` (a dict of numpy
arrays and Python scalars, no pickle: what a checkpoint holds to continue bit-identically; the
keys ``time``, ``steps`` and ``k`` are the driver's), ``stats()`` (a dict for
:attr:`hydro.Solution.stats`); optionally ``check_stability(dtstar, dt)`` (raise ValueError
past a stability limit), ``theta_at(z)`` (theta of its single column at any physical depths:
an exact core's, used by :meth:`Stepper.at_depth`), ``balance()`` (the running water balance
of its columns, a dict of (ncol,) arrays with the keys of :data:`hydro.balance.REPORTED`;
:meth:`Stepper.balance`) and ``psi`` / ``nodes`` (the pressure head and its depths).

:class:`Stepper` is the driver: ``ncol`` columns with their multipliers k of eq. (8), stepped on
the lattice of multiples of ``dt`` in t* (the node nearest the end of the rain moved onto it, as
:func:`hydro.grid.make_grid` does) and landing exactly on every time passed to :meth:`advance`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from .problems import FractalProblem, FractionalProblem, Noise
from .registry import backend, why_not

if TYPE_CHECKING:
    from .contract import Core

_EPS_STEP = 1e-9  # a step node closer than this fraction of dt* to the current time is merged


def drive(core: Core, nodes: Iterable[float], *, after: Callable[[float], None] | None = None,
          done: Callable[[], bool] | None = None) -> int:
    """The one loop: ``core`` stepped to each of ``nodes`` in turn (an iterable that may read
    ``core.tstar`` as it goes: :meth:`Stepper._nodes`), ``after(t1s)`` called after each step,
    stopping early once ``done()`` is true. Returns the number of steps taken.
    :func:`hydro.solve` and :class:`Stepper` both drive their core here."""
    n = 0
    for t1s in nodes:
        if done is not None and done():
            break
        core.step(t1s)
        n += 1
        if after is not None:
            after(t1s)
    return n


def space_power(problem: FractalProblem | FractionalProblem) -> float:
    """p with z* = z**p: beta/2 for the fractal eq. (2), 1 for the fractional eq. (1)."""
    return problem.beta / 2 if isinstance(problem, FractalProblem) else 1.0


def time_power(problem: FractalProblem | FractionalProblem) -> float:
    """p with t* = t**p: alpha for the fractal eq. (2), 1 for the fractional eq. (1)."""
    return problem.alpha if isinstance(problem, FractalProblem) else 1.0


def column_nodes(problem: FractalProblem | FractionalProblem,
                 nz: int) -> tuple[np.ndarray, np.ndarray]:
    """(zstar, z): nz + 1 nodes uniform in the transformed depth, and in physical depth."""
    p = space_power(problem)
    zstar = np.linspace(0.0, problem.L ** p, int(nz) + 1)
    z = np.power(zstar, 1.0 / p)
    z[-1] = problem.L
    return zstar, z


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


class Stepper:
    """``ncol`` columns of one backend advanced together to exact physical times.

    ``noise``: a :class:`hydro.Noise` (column i forced by ``noise.for_column(i)``), a list of
    ``ncol`` noises used as they are, or ``None`` (the problem's own noise, if any, spawned per
    column the same way). Without noise one base column is stepped and scaled by k.
    """

    def __init__(self, method: str, problem: FractalProblem | FractionalProblem, *,
                 ncol: int = 1, nz: int = 50, dt: float = 1e-3, k=None,
                 noise: Noise | list[Noise] | None = None, t_end: float | None = None,
                 **options):
        mod = backend(method)
        why = why_not(mod, problem)
        if why is not None:
            raise ValueError(f"method={method!r} does not apply to this problem: {why}")
        if not _is_int(ncol) or ncol < 1:
            raise ValueError(f"ncol={ncol!r} is invalid: ncol must be an integer >= 1")
        if not _is_int(nz) or nz < 2:
            raise ValueError(f"nz={nz!r} is invalid: nz must be an integer >= 2")
        if isinstance(dt, (bool, np.bool_)) or not (
                isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt={dt!r} is invalid: dt must be a finite number > 0")
        if t_end is not None and not (isinstance(t_end, (int, float, np.floating))
                                      and not isinstance(t_end, bool)
                                      and math.isfinite(t_end) and t_end > 0):
            raise ValueError(f"t_end={t_end!r} is invalid: t_end must be a finite number > 0")
        self.method = method
        self.problem = problem
        self.ncol = int(ncol)
        self.dt = float(dt)
        self.exact = bool(mod.EXACT)
        if k is None:
            self.k = np.ones(self.ncol)
        else:
            self.k = np.asarray(k, dtype=float).reshape(-1)
            if self.k.shape != (self.ncol,) or not np.all(np.isfinite(self.k)) or \
                    np.any(self.k < 0):
                raise ValueError(f"k with shape {np.shape(k)} is invalid: k must be {self.ncol} "
                                 "finite multipliers >= 0")
        noises = self._noises(noise)
        self.noisy = noises is not None
        self.power = space_power(problem)
        self._p_time = time_power(problem)
        zstar, self._z = column_nodes(problem, nz)
        self._h = float(zstar[1] - zstar[0])
        t_end = float(t_end) if t_end is not None else None
        # one core steps every column (BATCHED: the contract, hydro.contract)
        self._core = mod.make_core(problem, zstar, self._z, noises, dt=self.dt, t_end=t_end,
                                   **options)
        check = getattr(self._core, "check_stability", None)
        if check is not None:
            check(self.dt, self.dt)
        rd = problem.rain_duration
        self.ts_rain = rd ** self._p_time if math.isfinite(rd) else math.inf
        self._time = 0.0
        self._steps = 0

    def _noises(self, noise) -> list[Noise] | None:
        if noise is None:
            noise = getattr(self.problem, "noise", None)
        if isinstance(noise, (list, tuple)):
            if len(noise) != self.ncol or not all(isinstance(n, Noise) for n in noise):
                raise ValueError(f"noise is invalid: a list of noises must hold {self.ncol} "
                                 "hydro.Noise")
            return list(noise) if any(n.amplitude > 0 for n in noise) else None
        if noise is not None and not isinstance(noise, Noise):
            raise ValueError(f"noise={noise!r} is invalid: noise must be a hydro.Noise, a list "
                             "of them, or None")
        if noise is None or noise.amplitude == 0:
            return None
        return [noise.for_column(i) for i in range(self.ncol)]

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
    def base_theta(self) -> np.ndarray:
        """(nz+1, nbase) the stepped columns, before the k of eq. (8)."""
        return self._core.theta

    @property
    def theta(self) -> np.ndarray:
        """(ncol, nz+1) current water content k * theta (eq. (8))."""
        return self.problem.clip(self.k[:, None] * self.base_theta.T)  # <= soil capacity

    @property
    def pressure_head(self) -> np.ndarray | None:
        """(ncol, nz+1) current pressure head [m] where the backend computes one (its core's
        ``psi``, one column per cell: the infinite-slope methods), else None."""
        psi = getattr(self._core, "psi", None)
        if psi is None:
            return None
        return np.array(psi.T if psi.shape[1] == self.ncol else
                        np.repeat(psi[:, :1], self.ncol, axis=1).T)

    def stats(self) -> dict:
        """The backend's own statistics and the step count."""
        return {**self._core.stats(), "steps": self._steps}

    def balance(self) -> dict[str, np.ndarray] | None:
        """The running water balance of every column ((ncol,) arrays, the keys of
        :data:`hydro.balance.REPORTED` and the backend's own), each column's stepped balance
        times its k of eq. (8); None if the backend keeps none. The fractal eq. (2) keeps it in
        z* and t* (docs/model.md, "Flux surface and water balance")."""
        from .balance import scaled

        own = getattr(self._core, "balance", None)
        if own is None:
            return None
        b = own()
        if not self.noisy:  # one base column serves every column
            b = {key: np.repeat(v[:1], self.ncol) for key, v in b.items()}
        return scaled(b, self.k)

    # --- stepping ----------------------------------------------------------------------------
    def advance(self, t: float) -> None:
        """Step every column until physical time ``t`` exactly (never backwards)."""
        if isinstance(t, (bool, np.bool_)) or not (
                isinstance(t, (int, float, np.floating)) and math.isfinite(t)):
            raise ValueError(f"t={t!r} is invalid: t must be a finite number >= time "
                             f"({self._time})")
        if t < self._time:
            raise ValueError(f"t={t!r} is invalid: t must be >= the current time {self._time}")
        if t == self._time:
            return
        self._advance_star(float(t) ** self._p_time)
        self._time = float(t)

    def _advance_star(self, target: float) -> None:
        self._steps += drive(self._core, self._nodes(target))

    def _nodes(self, target: float) -> Iterator[float]:
        """The step nodes in t* from the core's time to ``target``, each computed from the
        core's ``tstar`` after the step before (a generator for :func:`drive`)."""
        core = self._core
        dts = self.dt
        eps = _EPS_STEP * dts
        if self.exact:
            # no stepping error: one step to the target (the rain end stays a node)
            if core.tstar < self.ts_rain < target - eps:
                yield self.ts_rain
            yield target
            return
        # As in hydro.grid.make_grid, the lattice node nearest to the end of the rain is moved
        # onto it (no sliver step); a rain end within dt*/2 of t* = 0 is inserted instead.
        j_rain = round(self.ts_rain / dts) if math.isfinite(self.ts_rain) else 0
        while core.tstar < target:
            now = core.tstar
            k_next = math.floor(now / dts + _EPS_STEP) + 1
            if j_rain >= 1 and k_next == j_rain and now >= self.ts_rain - eps:
                k_next += 1  # that node now sits on the rain end, already passed
            nxt = k_next * dts
            raining = now < self.ts_rain * (1 - 1e-10)
            if raining and (self.ts_rain < nxt - eps or k_next == j_rain):
                nxt = self.ts_rain
            if nxt >= target - eps:
                nxt = target
            yield nxt

    def at_depth(self, depth: np.ndarray, column: np.ndarray) -> np.ndarray:
        """theta (k * theta) at each depth in its column (eq. (8)): linear in z* between the
        nodes, or exact where the core can evaluate anywhere (``theta_at``, analytic).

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
        exact_at = getattr(self._core, "theta_at", None)
        th = self.base_theta
        per_column = self.noisy or th.shape[1] > 1  # one stepped column per column
        if exact_at is not None and not per_column:
            # an exact backend sums its series at the depths asked: no interpolation error
            return self.problem.clip(self.k[column] * exact_at(depth))
        zs = np.power(np.clip(depth, 0.0, pb.L), self.power)
        nz = self._z.size - 1
        pos = np.clip(zs / self._h, 0.0, nz)
        j = np.minimum(pos.astype(np.intp), nz - 1)
        w = pos - j
        c = column if per_column else np.zeros_like(column)
        val = (1.0 - w) * th[j, c] + w * th[j + 1, c]
        return self.problem.clip(self.k[column] * val)  # k theta <= soil capacity (eq. 8)

    # --- checkpointing -----------------------------------------------------------------------
    def state(self) -> dict:
        """Everything needed to continue bit-identically (numpy arrays and Python scalars)."""
        s: dict[str, Any] = {"time": self._time, "steps": self._steps, "k": self.k.copy()}
        s.update(self._core.state())
        return s

    def load_state(self, state: dict) -> None:
        """Restore a :meth:`state` of a stepper built with the same arguments."""
        self._core.load_state(state)
        self._time = float(state["time"])
        self._steps = int(state["steps"])
        self.k = np.array(state["k"], dtype=float)
