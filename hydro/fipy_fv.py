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
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np
from scipy.sparse.linalg import splu

from .grid import Grid, Recorder, to_t
from .problems import FractalProblem, FractionalProblem

log = logging.getLogger(__name__)

NAME = "fipy"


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


def run(problem: FractalProblem, grid: Grid, rannacher: int = 2, cache: bool = True,
        **options) -> tuple[np.ndarray, dict]:
    """Solve eq. (2) in the transformed variables (t*, z*) with FiPy finite volumes.

    Implements d theta/dt* = D(z) d^2 theta/dz*^2 + delta (eq. 2 after t* = t^alpha,
    z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface afterwards,
    theta(L, t) = d + d_rate t and theta(z, 0) = 0 (eq. 3 data). ``rannacher`` (int >= 0) is
    the number of steps, at the start and after the rain, done as two backward-Euler half
    steps. ``cache=True`` lets FiPy assemble the linear system once per step size and boundary
    set and reuses it (its LU factors too); ``cache=False`` calls ``eq.solve`` every step
    (same numbers, much slower). Returns theta at ``grid.t_eval`` on the nodes ``grid.z`` and
    a stats dict.
    """
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the fipy backend accepts "
                         "only rannacher= and cache=")
    if isinstance(rannacher, bool) or not isinstance(rannacher, (int, np.integer)) \
            or rannacher < 0:
        raise ValueError(f"rannacher={rannacher!r} is invalid: rannacher must be an "
                         "integer >= 0")
    if not isinstance(cache, (bool, np.bool_)):
        raise ValueError(f"cache={cache!r} is invalid: cache must be True or False")
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    fp = _import_fipy()

    zs = grid.zstar
    mesh = fp.Grid1D(dx=np.diff(zs))
    zc = np.power(mesh.cellCenters.value[0], 2.0 / problem.beta)  # physical depth, > 0
    inv_d = 1.0 / problem.diffusivity(zc)
    if not np.all(np.isfinite(inv_d)) or np.any(inv_d <= 0):
        raise ValueError(f"D={problem.D!r} is invalid: D must be finite and > 0 at the "
                         "cell centres")

    theta = fp.CellVariable(mesh=mesh, value=0.0, hasOld=True, name="theta")
    source = fp.CellVariable(mesh=mesh, value=0.0, name="delta/D")
    top = fp.Variable(value=problem.surface(0.0))
    bottom = fp.Variable(value=problem.bottom(0.0))
    theta.constrain(bottom, where=mesh.facesRight)
    top_constraint = fp.Constraint(top, where=mesh.facesLeft)
    theta.constrain(top_constraint)
    capacity = fp.CellVariable(mesh=mesh, value=inv_d, name="1/D")

    def equation():
        return fp.TransientTerm(coeff=capacity) == fp.DiffusionTerm(coeff=1.0) + source

    eq = equation()
    solver = fp.LinearLUSolver()
    noise = None if problem.deterministic else problem.noise

    def data(tstar: float) -> tuple[float, float, np.ndarray | float]:
        """Surface value, bottom value and delta/D at the cell centres at time t*."""
        t = float(to_t(problem, tstar))
        src = 0.0 if noise is None else inv_d * noise(zc, t, problem.L)
        return problem.surface(t), problem.bottom(t), src

    # --- plain FiPy stepping: eq.solve on the Variables every step -------------------------
    def be_fipy(state: np.ndarray, tstar_end: float, h: float, raining: bool) -> np.ndarray:
        g0, g1, src = data(tstar_end)
        if raining:
            top.value = g0
        bottom.value, source.value = g1, src
        theta.value = state
        theta.updateOld()
        eq.solve(var=theta, dt=h, solver=solver)
        return np.array(theta.value)

    # --- cached stepping: FiPy's assembled system, probed once per (h, boundary set) ----------
    systems: dict = {}

    def system(h: float, raining: bool):
        """LU of FiPy's matrix for one BE step of size h, and the affine parts of its RHS.

        FiPy builds L x = b with b linear in (old cell values, surface value, bottom value,
        cell source); both are read back with cacheMatrix/cacheRHSvector from builds with unit
        data, so the per-step work is one triangular solve.
        """
        key = (round(h, 14), raining)
        if key not in systems:
            eq.cacheMatrix()
            eq.cacheRHSvector()

            def rhs(old: float, g0: float, g1: float, src: float) -> np.ndarray:
                theta.value = old
                theta.updateOld()
                top.value, bottom.value, source.value = g0, g1, src
                eq.sweep(var=theta, dt=h, solver=solver)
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
            parts = (c_old, c_top, c_bot, c_src)
            systems[key] = (splu(L), *parts)
            log.debug("fipy: cached system h=%g raining=%s", h, raining)
        return systems[key]

    def be_cached(state: np.ndarray, tstar_end: float, h: float, raining: bool) -> np.ndarray:
        lu, c_old, c_top, c_bot, c_src = system(h, raining)
        g0, g1, src = data(tstar_end)
        b = c_old * state + c_bot * g1 + c_src * src
        if raining:
            b += c_top * g0
        return lu.solve(b)

    def nodes_cached(state: np.ndarray, tstar: float, raining: bool) -> np.ndarray:
        """Face values as FiPy's faceValue gives them on this uniform mesh: cell means inside,
        the Dirichlet value on a constrained face, the adjacent cell on the no-flux surface."""
        g0, g1, _ = data(tstar)
        out = np.empty(state.size + 1)
        out[1:-1] = 0.5 * (state[:-1] + state[1:])
        out[0] = g0 if raining else state[0]
        out[-1] = g1
        return out

    def nodes_fipy(state: np.ndarray, tstar: float, raining: bool) -> np.ndarray:
        g0, g1, _ = data(tstar)
        if raining:
            top.value = g0
        bottom.value = g1
        theta.value = state
        return np.array(theta.faceValue.value)

    be = be_cached if cache else be_fipy
    nodes = nodes_cached if cache else nodes_fipy

    ts = grid.tstar
    ts_rain = problem.rain_duration**problem.alpha if math.isfinite(problem.rain_duration) \
        else math.inf
    rec = Recorder(problem, grid)
    state = np.zeros(mesh.numberOfCells)
    rec.push(ts[0], nodes(state, ts[0], True))
    raining = True
    since_restart = 0
    n_be = n_mid = 0
    for n in range(ts.size - 1):
        if rec.done:
            break
        t0, t1 = float(ts[n]), float(ts[n + 1])
        h = t1 - t0
        step_raining = t1 <= ts_rain * (1 + 1e-12)
        if raining and not step_raining:
            theta.release(top_constraint)  # surface becomes no-flux (natural FV boundary)
            eq = equation()  # FiPy terms cache their constraint contributions per variable
            raining = False
            since_restart = 0
            log.debug("fipy: rain ended at t*=%g, surface switched to no-flux", t0)
        if since_restart < rannacher:
            state = be(be(state, t0 + 0.5 * h, 0.5 * h, raining), t1, 0.5 * h, raining)
            n_be += 2
        else:  # implicit midpoint = BE over h/2 with mid-step data, then extrapolate
            state = 2.0 * be(state, t0 + 0.5 * h, 0.5 * h, raining) - state
            n_mid += 1
        since_restart += 1
        rec.push(t1, nodes(state, t1, raining))
    stats = {"scheme": "implicit midpoint (CN type) in t*, Rannacher BE start",
             "space": "FiPy cell-centred FV, faces at grid.zstar, nodes = face values",
             "be_half_steps": n_be, "midpoint_steps": n_mid, "cached_systems": len(systems)}
    return rec.out, stats
