"""Method ``"fipy"``: FiPy finite volumes for the transformed fractal equation (eq. 2).

With t* = t^alpha and z* = z^{beta/2}, eq. (2) reads d theta/dt* = D(z) d^2 theta/dz*^2 + delta.
Dividing by D gives the conservative form solved here,

    (1/D) d theta/dt* = d^2 theta/dz*^2 + delta/D,

a diffusion equation with unit flux coefficient and the "capacity" 1/D in the transient term
(``TransientTerm(coeff=1/D) == DiffusionTerm(1) + delta/D``).

Arrangement: a FiPy ``Grid1D`` whose *faces* sit at ``grid.zstar`` (cells are the intervals
between nodes, values live at cell centres). 1/D and delta are evaluated at the cell centres,
which lie strictly inside (0, L), so a singular ``PowerLaw`` D is never evaluated at z = 0.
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

from .grid import Grid, Recorder, to_t
from .problems import FractalProblem

log = logging.getLogger(__name__)

NAME = "fipy"


def applies(problem) -> str | None:
    """None if this backend solves ``problem`` (the fractal eq. (2)), else the reason why not."""
    if not isinstance(problem, FractalProblem):
        return ("the FiPy finite-volume backend solves the fractal eq. (2) only "
                f"(got {type(problem).__name__})")
    return None


def _import_fipy():
    os.environ.setdefault("FIPY_SOLVERS", "scipy")
    import fipy  # slow import: only when the backend runs

    return fipy


def run(problem: FractalProblem, grid: Grid, rannacher: int = 2,
        **options) -> tuple[np.ndarray, dict]:
    """Solve eq. (2) in the transformed variables (t*, z*) with FiPy finite volumes.

    Implements d theta/dt* = D(z) d^2 theta/dz*^2 + delta (eq. 2 after t* = t^alpha,
    z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface afterwards,
    theta(L, t) = d + d_rate t and theta(z, 0) = 0 (eq. 3 data). ``rannacher`` (int >= 0) is
    the number of steps, at the start and after the rain, done as two backward-Euler half
    steps. Returns theta at ``grid.t_eval`` on the nodes ``grid.z`` and a stats dict.
    """
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the fipy backend accepts "
                         "only rannacher=")
    if isinstance(rannacher, bool) or not isinstance(rannacher, (int, np.integer)) \
            or rannacher < 0:
        raise ValueError(f"rannacher={rannacher!r} is invalid: rannacher must be an "
                         "integer >= 0")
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
    eq = fp.TransientTerm(coeff=capacity) == fp.DiffusionTerm(coeff=1.0) + source
    solver = fp.LinearLUSolver()

    noise = None if problem.deterministic else problem.noise

    def set_data(tstar: float, raining: bool) -> None:
        t = float(to_t(problem, tstar))
        if raining:
            top.value = problem.surface(t)
        bottom.value = problem.bottom(t)
        if noise is not None:
            source.value = inv_d * noise(zc, t, problem.L)

    def be(tstar_end: float, h: float, raining: bool) -> None:
        set_data(tstar_end, raining)
        theta.updateOld()
        eq.solve(var=theta, dt=h, solver=solver)

    def midpoint(tstar0: float, h: float, raining: bool) -> None:
        set_data(tstar0 + 0.5 * h, raining)
        theta.updateOld()
        eq.solve(var=theta, dt=0.5 * h, solver=solver)
        theta.value = 2.0 * theta.value - theta.old.value

    ts = grid.tstar
    ts_rain = problem.rain_duration**problem.alpha if math.isfinite(problem.rain_duration) \
        else math.inf
    rec = Recorder(problem, grid)
    rec.push(ts[0], np.array(theta.faceValue.value))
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
            raining = False
            since_restart = 0
            log.debug("fipy: rain ended at t*=%g, surface switched to no-flux", t0)
        if since_restart < rannacher:
            be(t0 + 0.5 * h, 0.5 * h, raining)
            be(t1, 0.5 * h, raining)
            n_be += 2
        else:
            midpoint(t0, h, raining)
            n_mid += 1
        since_restart += 1
        set_data(t1, raining)  # face values report the boundary data at the step end
        rec.push(t1, np.array(theta.faceValue.value))
    stats = {"scheme": "implicit midpoint (CN type) in t*, Rannacher BE start",
             "space": "FiPy cell-centred FV, faces at grid.zstar, nodes = face values",
             "be_half_steps": n_be, "midpoint_steps": n_mid}
    return rec.out, stats
