"""Method ``"fipy"``: FiPy finite volumes for the transformed fractal equation (eq. 2).

With t* = t^alpha and z* = z^{beta/2}, eq. (2) reads d theta/dt* = D(z) d^2 theta/dz*^2 + delta.
Dividing by D gives the conservative form solved here,

    (1/D) d theta/dt* = d^2 theta/dz*^2 + delta/D,

a diffusion equation with unit flux coefficient and the "capacity" 1/D in the transient term
(``TransientTerm(coeff=1/D) == DiffusionTerm(1) + delta/D``).

Arrangement: a FiPy ``Grid1D`` whose *faces* sit at ``grid.zstar`` (cells are the intervals
between nodes, values live at cell centres). 1/D and delta are evaluated at the cell centres,
which lie strictly inside (0, L*), so a singular ``PowerLaw`` D is never evaluated at z = 0.
The node values returned are FiPy face values: the mean of the two neighbouring cells inside,
the Dirichlet value on a constrained boundary face, and the adjacent cell value on the no-flux
surface after the rain (an O(h^2) approximation there because the gradient vanishes).

Time scheme: the implicit midpoint rule in t*, written as one backward-Euler (BE) solve over
half the step with the data (boundary values, source) taken at the mid-step, followed by the
extrapolation theta^{n+1} = 2 theta^{n+1/2} - theta^n. For this linear problem it is the
Crank-Nicolson scheme with mid-step data: second order, A-stable. Rannacher start: the first
``rannacher`` steps after t = 0 and after the end of the rain (where the data are not smooth:
theta(L, 0) = d against theta(z, 0) = 0, and the switch from Dirichlet to no-flux) are each
done as two BE half steps, which damps the stiff modes CN would only flip in sign.

Stepper core (:mod:`hydro.stepper`): ``BATCHED = True``. With ``cache=True`` (default) FiPy is
only used to assemble the system of one BE half step per (step size, boundary set); the
per-step work is then numpy and one SuperLU solve, which takes the (nz, ncol) block of all
columns as right-hand sides, bit-identical per column to stepping the column alone (the forcing
through :class:`hydro.skfem_fe.NoiseColumns`, exact per column). So :class:`Core` steps every
base column as one array. Cost (measured on a shared 2-core machine, nz = 50, the column of
Simulation 1, ``OPENBLAS_NUM_THREADS=1``): 0.02-0.04 ms a step for one column; 300 noisy
columns 0.8-2 ms a step batched against 12-25 ms as 300 one-column cores (abm: ~0.8 ms).
With ``cache=False`` FiPy's own ``eq.solve`` path is one
column (one set of FiPy variables): the same core then loops over the columns, one
``eq.solve`` each (costly: it is the reference path the cache is checked against).
The phase, the Rannacher counter, the cell values and the step sizes the cached systems were
built with are :meth:`Core.state`; FiPy objects and factorisations are caches, rebuilt on
demand (after the rain with the surface constraint released, as in a straight run).
"""

from __future__ import annotations

import logging
import math
import os
from typing import Any

import numpy as np
from scipy.sparse.linalg import splu

from .grid import to_t
from .problems import FractalProblem, FractionalProblem, Noise
from .skfem_fe import NoiseColumns, check_noises

log = logging.getLogger(__name__)

NAME = "fipy"
BATCHED = True  # one Core steps every column as one (nz, ncol) block (module docstring)
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
MAX_CACHED_SYSTEMS = 16  # assembled (h, boundary set) systems kept; more: all are dropped


def applies(problem: FractalProblem | FractionalProblem) -> str | None:
    """None if this backend solves ``problem`` (the fractal eq. (2)), else the reason why not."""
    if not isinstance(problem, FractalProblem):
        return ("the FiPy finite-volume backend solves the fractal eq. (2) only "
                f"(got {type(problem).__name__})")
    return None


def _import_fipy():
    os.environ.setdefault("FIPY_SOLVERS", "scipy")
    import fipy  # slow import: only when the backend runs

    return fipy


def _check_options(rannacher: object, cache: object, options: dict) -> None:
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the fipy backend accepts "
                         "only rannacher= and cache=")
    if isinstance(rannacher, bool) or not isinstance(rannacher, (int, np.integer)) \
            or rannacher < 0:
        raise ValueError(f"rannacher={rannacher!r} is invalid: rannacher must be an "
                         "integer >= 0")
    if not isinstance(cache, (bool, np.bool_)):
        raise ValueError(f"cache={cache!r} is invalid: cache must be True or False")


class _FiPyTerms:
    """FiPy's variables and equation (a cache of :class:`Core`, rebuilt on demand)."""

    def __init__(self, fp, mesh, problem: FractalProblem, inv_d: np.ndarray):
        self._fp = fp
        self.theta = fp.CellVariable(mesh=mesh, value=0.0, hasOld=True, name="theta")
        self.source = fp.CellVariable(mesh=mesh, value=0.0, name="delta/D")
        self.top = fp.Variable(value=problem.surface(0.0))
        self.bottom = fp.Variable(value=problem.bottom(0.0))
        self.theta.constrain(self.bottom, where=mesh.facesRight)
        self.top_constraint = fp.Constraint(self.top, where=mesh.facesLeft)
        self.theta.constrain(self.top_constraint)
        self.capacity = fp.CellVariable(mesh=mesh, value=inv_d, name="1/D")
        self.eq = self.equation()
        self.solver = fp.LinearLUSolver()
        self.raining = True

    def equation(self):
        fp = self._fp
        return fp.TransientTerm(coeff=self.capacity) == fp.DiffusionTerm(coeff=1.0) + self.source

    def release_surface(self) -> None:
        """The surface becomes no-flux (natural FV boundary)."""
        self.theta.release(self.top_constraint)
        self.eq = self.equation()  # FiPy terms cache their constraint contributions per variable
        self.raining = False


class Core:
    """The FiPy stepping core of eq. (2) for ``ncol`` base columns (:mod:`hydro.stepper`).

    ``cells`` (nz, ncol) the FiPy cell values (the state the scheme steps), ``theta``
    (nz+1, ncol) the node (face) values, ``tstar`` the current t*. :meth:`step` is one implicit
    midpoint step in t*, or two backward-Euler half steps during the first ``rannacher`` steps
    after t = 0 and after the end of the rain (``since_restart`` counts them; the surface
    constraint is released at the first step ending after the rain).
    """

    def __init__(self, problem: FractalProblem, zstar: np.ndarray,
                 noises: list[Noise] | None = None, rannacher: int = 2, cache: bool = True):
        fp = _import_fipy()
        self._fp = fp
        self.pb = problem
        self.rannacher = int(rannacher)
        self.cache = bool(cache)
        self.mesh = fp.Grid1D(dx=np.diff(np.asarray(zstar, dtype=float)))
        self.zc = np.power(self.mesh.cellCenters.value[0], 2.0 / problem.beta)  # physical, > 0
        self.inv_d = 1.0 / problem.diffusivity(self.zc)
        if not np.all(np.isfinite(self.inv_d)) or np.any(self.inv_d <= 0):
            raise ValueError(f"D={problem.D!r} is invalid: D must be finite and > 0 at the "
                             "cell centres")
        self.nc = int(self.mesh.numberOfCells)
        self.ncol = len(noises) if noises else 1
        self._noise = NoiseColumns(noises, self.zc, problem.L) if noises else None
        self.ts_rain = problem.rain_duration**problem.alpha \
            if math.isfinite(problem.rain_duration) else math.inf
        self._terms: _FiPyTerms | None = None
        self._systems: dict = {}
        self.reset()

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: theta = 0 in the cells, the Dirichlet data on both end faces."""
        self.cells = np.zeros((self.nc, self.ncol))
        self.tstar = 0.0
        self.raining = True
        self.since_restart = 0
        self.n_be = self.n_mid = 0
        self._built: dict[tuple, float] = {}  # system key -> the step size it was built with
        self._systems.clear()
        self._terms = None
        self.theta = self._nodes(self.cells, 0.0, True)

    def state(self) -> dict[str, Any]:
        """Cells, node values, t*, phase, Rannacher counter, step counts, cached step sizes."""
        keys = list(self._built)
        return {"cells": self.cells.copy(), "theta": self.theta.copy(), "tstar": self.tstar,
                "raining": self.raining, "since_restart": self.since_restart,
                "be_half_steps": self.n_be, "midpoint_steps": self.n_mid,
                "cache_h": np.array([self._built[k] for k in keys], dtype=float),
                "cache_raining": np.array([k[1] for k in keys], dtype=bool)}

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state` of a core built with the same arguments (ValueError)."""
        cells = np.array(s["cells"], dtype=float)
        theta = np.array(s["theta"], dtype=float)
        if cells.shape != (self.nc, self.ncol) or theta.shape != (self.nc + 1, self.ncol):
            raise ValueError(f"state cells shape={cells.shape} / theta shape={theta.shape} is "
                             f"invalid: expected {(self.nc, self.ncol)} / "
                             f"{(self.nc + 1, self.ncol)}")
        cache_h = np.array(s["cache_h"], dtype=float).reshape(-1)
        cache_raining = np.array(s["cache_raining"], dtype=bool).reshape(-1)
        if cache_h.shape != cache_raining.shape:
            raise ValueError("state cache_h / cache_raining are invalid: lengths differ")
        self.cells, self.theta = cells, theta
        self.tstar = float(s["tstar"])
        self.raining = bool(s["raining"])
        self.since_restart = int(s["since_restart"])
        self.n_be, self.n_mid = int(s["be_half_steps"]), int(s["midpoint_steps"])
        self._systems.clear()
        self._terms = None
        self._built = {(round(float(h), 14), bool(r)): float(h)
                       for h, r in zip(cache_h, cache_raining, strict=True)}

    def stats(self) -> dict[str, Any]:
        """The scheme, the space discretisation and the step / cached-system counts."""
        return {"scheme": "implicit midpoint (CN type) in t*, Rannacher BE start",
                "space": "FiPy cell-centred FV, faces at grid.zstar, nodes = face values",
                "be_half_steps": self.n_be, "midpoint_steps": self.n_mid,
                "cached_systems": len(self._built)}

    # --- data --------------------------------------------------------------------------------
    def _fipy(self) -> _FiPyTerms:
        """FiPy's variables and equation in the current phase (built as a straight run has them)."""
        terms = self._terms
        if terms is None:
            terms = _FiPyTerms(self._fp, self.mesh, self.pb, self.inv_d)
            self._terms = terms
        if terms.raining and not self.raining:
            terms.release_surface()
        return terms

    def _data(self, tstar: float, source: bool = True) -> tuple[float, float, np.ndarray | float]:
        """Surface value, bottom value and delta/D at the cell centres (nz, ncol) at t*
        (0.0 for the last without noise or with ``source=False``)."""
        t = float(to_t(self.pb, tstar))
        src = 0.0 if self._noise is None or not source else \
            self.inv_d[:, None] * self._noise(t)
        return self.pb.surface(t), self.pb.bottom(t), src

    def _system(self, h: float, raining: bool):
        """LU of FiPy's matrix for one BE step of size h, and the affine parts of its RHS.

        FiPy builds L x = b with b linear in (old cell values, surface value, bottom value,
        cell source); both are read back with cacheMatrix/cacheRHSvector from builds with unit
        data, so the per-step work is one triangular solve. Built with the first step size
        seen for its key (kept in the state, so a restored core rebuilds the same factors);
        past MAX_CACHED_SYSTEMS keys all are dropped.
        """
        key = (round(h, 14), raining)
        sys_ = self._systems.get(key)
        if sys_ is None:
            if key not in self._built:
                if len(self._built) >= MAX_CACHED_SYSTEMS:
                    self._built.clear()
                    self._systems.clear()
                self._built[key] = h
            hb = self._built[key]
            fv = self._fipy()
            eq = fv.eq
            eq.cacheMatrix()
            eq.cacheRHSvector()

            def rhs(old: float, g0: float, g1: float, src: float) -> np.ndarray:
                fv.theta.value = old
                fv.theta.updateOld()
                fv.top.value, fv.bottom.value, fv.source.value = g0, g1, src
                eq.sweep(var=fv.theta, dt=hb, solver=fv.solver)
                return np.array(eq.RHSvector, dtype=float)

            c_old = rhs(1.0, 0.0, 0.0, 0.0)
            L = eq.matrix.matrix.tocsc()
            c_src = rhs(0.0, 0.0, 0.0, 1.0)
            # the two boundary values act on different cells: one build gives both parts
            both = rhs(0.0, 1.0, 1.0, 0.0)
            c_top, c_bot = np.zeros_like(both), np.zeros_like(both)
            c_top[0], c_bot[-1] = both[0], both[-1]
            if np.abs(both[1:-1]).max(initial=0.0) > 0:
                raise RuntimeError("fipy: boundary data reach beyond the boundary cells")
            sys_ = (splu(L), c_old[:, None], c_top[:, None], c_bot[:, None], c_src[:, None])
            self._systems[key] = sys_
            log.debug("fipy: cached system h=%g raining=%s", hb, raining)
        return sys_

    def _be(self, state: np.ndarray, tstar_end: float, h: float, raining: bool) -> np.ndarray:
        """One backward-Euler step of size h ending at t*, every column."""
        g0, g1, src = self._data(tstar_end)
        if self.cache:
            lu, c_old, c_top, c_bot, c_src = self._system(h, raining)
            b = c_old * state + c_bot * g1 + c_src * src
            if raining:
                b += c_top * g0
            return lu.solve(b)
        # plain FiPy: eq.solve on the Variables, one column at a time
        fv = self._fipy()
        out = np.empty_like(state)
        for i in range(self.ncol):
            if raining:
                fv.top.value = g0
            fv.bottom.value = g1
            fv.source.value = src if np.isscalar(src) else src[:, i]
            fv.theta.value = state[:, i]
            fv.theta.updateOld()
            fv.eq.solve(var=fv.theta, dt=h, solver=fv.solver)
            out[:, i] = fv.theta.value
        return out

    def _nodes(self, state: np.ndarray, tstar: float, raining: bool) -> np.ndarray:
        """Face values as FiPy's faceValue gives them on this uniform mesh: cell means inside,
        the Dirichlet value on a constrained face, the adjacent cell on the no-flux surface."""
        g0, g1, _ = self._data(tstar, source=False)
        out = np.empty((state.shape[0] + 1, state.shape[1]))
        if self.cache:
            out[1:-1] = 0.5 * (state[:-1] + state[1:])
            out[0] = g0 if raining else state[0]
            out[-1] = g1
            return out
        fv = self._fipy()
        for i in range(self.ncol):
            if raining:
                fv.top.value = g0
            fv.bottom.value = g1
            fv.theta.value = state[:, i]
            out[:, i] = fv.theta.faceValue.value
        return out

    # --- one step ----------------------------------------------------------------------------
    def step(self, t1s: float) -> None:
        """Advance every column from ``tstar`` to ``t1s`` (t* units) in one step."""
        t0, t1 = self.tstar, float(t1s)
        h = t1 - t0
        step_raining = t1 <= self.ts_rain * (1 + 1e-12)
        if self.raining and not step_raining:
            self.raining = False
            self.since_restart = 0
            if self._terms is not None:
                self._terms.release_surface()
            log.debug("fipy: rain ended at t*=%g, surface switched to no-flux", t0)
        raining = self.raining
        state = self.cells
        if self.since_restart < self.rannacher:
            state = self._be(self._be(state, t0 + 0.5 * h, 0.5 * h, raining), t1, 0.5 * h,
                             raining)
            self.n_be += 2
        else:  # implicit midpoint = BE over h/2 with mid-step data, then extrapolate
            state = 2.0 * self._be(state, t0 + 0.5 * h, 0.5 * h, raining) - state
            self.n_mid += 1
        self.since_restart += 1
        self.cells = state = self.pb.clip(state)  # saturation bounds (problems.Soil), if any
        self.tstar = t1
        self.theta = self._nodes(state, t1, raining)


def make_core(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              rannacher: int = 2, cache: bool = True, **options) -> Core:
    """The stepper core of eq. (2) (see :mod:`hydro.stepper`) with FiPy finite volumes.

    Implements d theta/dt* = D(z) d^2 theta/dz*^2 + delta (eq. 2 after t* = t^alpha,
    z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface afterwards,
    theta(L, t) = d + d_rate t and theta(z, 0) = 0 (eq. 3 data); the faces of the FiPy mesh are
    ``zstar`` (``z``, ``dt``, ``t_end`` are not needed). ``noises``: one :class:`hydro.Noise`
    per base column, used as given, or None (one unforced column). ``rannacher`` (int >= 0) is
    the number of steps, at the start and after the rain, done as two backward-Euler half
    steps. ``cache=True`` lets FiPy assemble the linear system once per step size and boundary
    set and reuses it (its LU factors too); ``cache=False`` calls ``eq.solve`` every step and
    column (same numbers, much slower). Raises ValueError naming an invalid option or problem.
    """
    _check_options(rannacher, cache, options)
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    return Core(problem, zstar, check_noises(noises), rannacher=rannacher, cache=cache)
