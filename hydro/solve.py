"""The front end: ``solve(problem, t_end, method=...)`` and ``methods(problem)``.

A backend is a module implementing the backend contract (:class:`hydro.contract.Backend`) and
one line in :data:`hydro.registry.METHODS`. The front end validates the arguments, builds the
shared :class:`~hydro.grid.Grid`, steps the backend's core through its nodes (the one loop),
records theta at ``t_eval`` and wraps the output in a :class:`Solution`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TypeGuard

import numpy as np

from .grid import MAX_STEPS, Grid, Recorder, make_grid, to_tstar
from .problems import FractalProblem, FractionalProblem
from .registry import METHODS, backend, refuses, why_not
from .result import Solution
from .stepper import drive
from .tolerance import MethodCost, check_tolerance, rank_methods, solve_to_tolerance

log = logging.getLogger(__name__)

__all__ = ["METHODS", "methods", "solve"]  # METHODS: hydro.registry's, kept importable here

#: output times on which :func:`methods` judges a backend's cost when no t_end is given
#: (``solve``'s default outputs for t_end = 1, the model's time unit)
REFERENCE_T_END = 1.0


def methods(problem: FractalProblem | FractionalProblem, t_end: float | None = None,
            t_eval=None, *, rtol: float | None = None, atol: float | None = None
            ) -> list[str] | list[MethodCost]:
    """Names of the backends that can solve ``problem`` (up to ``t_end`` at ``t_eval``).

    A backend is listed when it applies to the problem and its cost at the output times is
    acceptable (the analytic series refuses problems needing too many Fourier terms). Without
    ``t_end`` the output times are ``solve``'s defaults for ``t_end = REFERENCE_T_END``
    (t = 0, 0.01, ..., 1); with ``t_end`` and no ``t_eval``, 101 times in [0, t_end].

    With ``rtol`` and/or ``atol``: every such backend solves the problem to that tolerance
    (``solve(..., rtol=, atol=)``, measured here) and the result is a list of
    :class:`hydro.tolerance.MethodCost` ``(name, wall_time, nz, dt, error_estimate,
    tolerance_met)``, those that reach the tolerance cheapest first, then the others.
    """
    if t_eval is None:
        t_end_ref = REFERENCE_T_END if t_end is None else _check_t_end(t_end)
        times = np.linspace(0.0, t_end_ref, 101)
    else:
        t_end_ref = _check_t_end(t_end) if t_end is not None else REFERENCE_T_END
        times = _check_t_eval(t_eval, _check_t_end(t_end) if t_end is not None else math.inf)
    out = []
    for m in METHODS:
        mod = backend(m)
        if why_not(mod, problem) is None and refuses(mod, problem, times) is None:
            out.append(m)
    if rtol is None and atol is None:
        return out
    check_tolerance(rtol, atol)
    t_end_ref = max(t_end_ref, float(times[-1]))
    return rank_methods(solve, problem, out, t_end_ref, rtol, atol, times)


def _is_number(x: object) -> TypeGuard[int | float | np.integer | np.floating]:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_))


def _check_t_end(t_end: object) -> float:
    if not (_is_number(t_end) and math.isfinite(float(t_end)) and t_end > 0):
        raise ValueError(f"t_end={t_end!r} is invalid: t_end must be a finite number > 0")
    return float(t_end)


def _check_t_eval(t_eval: object, t_end: float) -> np.ndarray:
    """t_eval as solve uses it: 1-D (a scalar is one time), non-empty, finite, sorted
    non-decreasing, within [0, t_end] (t_end to a relative 1e-12, as the grid allows)."""
    allowed = ("a non-empty 1-D sequence of finite numbers, sorted non-decreasing, within "
               f"[0, t_end={t_end!r}]")
    try:
        raw = np.asarray(t_eval)
        # numpy turns [1, True] into integers: look at the elements of a plain sequence
        items = raw.ravel() if isinstance(t_eval, np.ndarray) else np.asarray(
            t_eval, dtype=object).ravel()
    except (TypeError, ValueError):
        raw = items = np.asarray([], dtype=object)
    if raw.dtype.kind not in "iuf" or not all(_is_number(v) for v in items):
        raise ValueError(f"t_eval={t_eval!r} is invalid: t_eval must be {allowed}")
    arr = np.atleast_1d(raw.astype(float))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or arr[0] < 0 \
            or np.any(np.diff(arr) < 0) or arr[-1] > t_end * (1 + 1e-12):
        raise ValueError(f"t_eval={t_eval!r} is invalid: t_eval must be {allowed}")
    return arr


def _check_arguments(t_end: object, nz: object, dt: object, t_eval: object) -> None:
    """Refuse, naming the argument, what the grid and every backend cannot use."""
    t_end = _check_t_end(t_end)
    if not (isinstance(nz, (int, np.integer)) and not isinstance(nz, (bool, np.bool_))
            and nz >= 2):
        raise ValueError(f"nz={nz!r} is invalid: nz must be an integer >= 2")
    if not (_is_number(dt) and math.isfinite(float(dt)) and dt > 0):
        raise ValueError(f"dt={dt!r} is invalid: dt must be a finite number > 0")
    if dt > t_end:
        raise ValueError(f"dt={dt!r} is invalid: dt must be <= t_end={t_end!r} (at least one "
                         "step)")
    steps = t_end / float(dt)
    if not steps <= MAX_STEPS:
        raise ValueError(f"dt={dt!r} is invalid: dt must be >= t_end/{MAX_STEPS} = "
                         f"{t_end / MAX_STEPS:.3g} (at most {MAX_STEPS} steps; t_end/dt = "
                         f"{steps:.3g})")
    if t_eval is not None:
        _check_t_eval(t_eval, t_end)


def _drive(mod, problem, grid, t_end: float, dt: float, options: dict):
    """The backend's core built and stepped by :func:`hydro.stepper.drive` through every node
    of ``grid``. Returns theta at the output times, the backend's stats, the pressure head at
    the output times (None unless the core has ``psi``) and the core's own node depths of its
    first column (None unless it has ``nodes``)."""
    noise = getattr(problem, "noise", None)
    noises = [noise] if noise is not None and noise.amplitude > 0 else None
    steps = np.diff(grid.tstar)
    # the nominal step in t* (two steps next to the rain end are 0.5..1.5 of it)
    core = mod.make_core(problem, grid.zstar, grid.z, noises, dt=float(np.median(steps)),
                         t_end=t_end, **options)
    check = getattr(core, "check_stability", None)
    if check is not None:
        # the user's dt: make_grid takes n = ceil(t_end/dt) steps (one more if the rain end
        # is added)
        n_uniform = steps.size - (1 if grid.t[-1] > problem.rain_duration else 0)
        check(float(np.max(steps)), float(grid.t[-1]) / max(n_uniform, 1))
    rec = Recorder(problem, grid)
    rec.push(0.0, core.theta[:, 0])
    psi = getattr(core, "psi", None)
    rec_psi = Recorder(problem, grid) if psi is not None else None
    if rec_psi is not None:
        rec_psi.push(0.0, core.psi[:, 0])
    nodes = grid.tstar[1:]
    if mod.EXACT:
        # no stepping error: step straight to every output time (the rain end kept as a node,
        # as Stepper does), so the Recorder stores the exact values instead of interpolating
        # between grid nodes, and the core evaluates only where asked
        ts = to_tstar(problem, grid.t_eval)
        ts_rain = to_tstar(problem, problem.rain_duration) if math.isfinite(
            problem.rain_duration) else math.inf
        if ts_rain < ts[-1]:
            ts = np.append(ts, ts_rain)
        nodes = np.unique(ts[ts > 0])

    def record(t1s: float) -> None:
        rec.push(t1s, core.theta[:, 0])
        if rec_psi is not None:
            rec_psi.push(t1s, core.psi[:, 0])

    drive(core, (float(t1s) for t1s in nodes), after=record, done=lambda: rec.done)
    own_nodes = getattr(core, "nodes", None)
    return (rec.out, core.stats(), None if rec_psi is None else rec_psi.out,
            None if own_nodes is None else np.array(own_nodes[0]))


def solve(problem: FractalProblem | FractionalProblem, t_end: float, method: str = "abm",
          nz: int | None = None, dt: float | None = None, t_eval=None, *,
          rtol: float | None = None, atol: float | None = None, **options) -> Solution:
    """Solve eq. (1) or eq. (2) for one column up to ``t_end`` with the backend ``method``.

    Fixed resolution (``rtol`` and ``atol`` None): ``nz`` cells (default 100) and steps of
    ``dt`` (default 1e-3). Error-controlled (``rtol`` and/or ``atol`` given, ``nz`` and ``dt``
    not): the backend's resolution is refined until the error estimate is within
    ``atol + rtol |theta|`` at every node and output time (:mod:`hydro.tolerance`; atol
    defaults to rtol x max |theta|, the default tolerance is ``rtol=1e-4``); ``stats`` then
    reports ``error_estimate``, ``nz``, ``dt``, ``refinements`` and the total ``wall_time``,
    and a :class:`hydro.tolerance.ToleranceWarning` says when the finest resolution allowed
    did not reach it. Without ``t_eval`` the outputs are 101 times in [0, t_end] then.

    ``options`` go to the backend (e.g. ``corrector=`` for ``"abm"``). Raises ``ValueError``
    naming the parameter for invalid input (``t_end``, ``nz``, ``dt`` with
    ``0 < dt <= t_end`` and ``t_end/dt <= MAX_STEPS``, ``t_eval``, ``rtol``, ``atol``, a
    tolerance together with ``nz`` or ``dt``) or a backend that does not apply or would be
    too costly at these output times (``refuses``).
    """
    if rtol is not None or atol is not None:
        r, a = check_tolerance(rtol, atol)
        if nz is not None or dt is not None:
            raise ValueError(f"nz={nz!r}, dt={dt!r} are invalid with rtol={rtol!r}, "
                             f"atol={atol!r}: give a tolerance or a resolution, not both")
        _check_t_end(t_end)
        if t_eval is not None:
            _check_t_eval(t_eval, float(t_end))
        return solve_to_tolerance(
            _solve_fixed,
            problem, float(t_end), method, r, a, t_eval, options)
    return _solve_fixed(problem, t_end, method, 100 if nz is None else nz,
                        1e-3 if dt is None else dt, t_eval, options)


def _solve_fixed(problem: FractalProblem | FractionalProblem, t_end: float, method: str,
                 nz: int, dt: float, t_eval, options: dict,
                 grade: Callable[[Grid], Grid] | None = None) -> Solution:
    """:func:`solve` at the fixed resolution ``nz``, ``dt``; ``grade`` (the error-controlled
    path only) a function of the grid returning it with graded steps."""
    from .richards_problem import RichardsProblem
    from .slope_problem import SlopeProblem

    if not isinstance(problem, (FractalProblem, FractionalProblem, RichardsProblem,
                                SlopeProblem)):
        raise ValueError(f"problem={problem!r} is invalid: expected FractalProblem, "
                         "FractionalProblem, RichardsProblem or SlopeProblem")
    if isinstance(problem, SlopeProblem) and problem.ncell != 1:
        raise ValueError(f"problem with ncell={problem.ncell} is invalid: solve() solves one "
                         "column; step many with hydro.Stepper(method, problem, "
                         "ncol=problem.ncell)")
    mod = backend(method)
    _check_arguments(t_end, nz, dt, t_eval)
    why = why_not(mod, problem)
    if why is not None:
        raise ValueError(f"method={method!r} does not apply to this problem: {why}; "
                         f"applicable methods: {methods(problem, t_end, t_eval)}")
    grid = make_grid(problem, t_end, nz, dt, t_eval)
    if grade is not None:
        grid = grade(grid)
    why = refuses(mod, problem, grid.t_eval)
    if why is not None:
        raise ValueError(f"method={method!r} is invalid for this problem: {why}; "
                         f"applicable methods: {methods(problem, t_end, grid.t_eval)}")
    t0 = time.perf_counter()
    theta, stats, psi, nodes = _drive(mod, problem, grid, t_end, dt, options)
    wall = time.perf_counter() - t0
    theta = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(theta)):
        raise FloatingPointError(f"method={method!r} produced non-finite values "
                                 f"(nz={nz}, dt={dt}); this is a backend bug, please report it")
    stats = {"steps": grid.tstar.size - 1, **stats, "wall_time": wall}
    log.debug("solve %s nz=%d dt=%g: %.3fs", method, nz, dt, wall)
    return Solution(z=grid.z if nodes is None else nodes, t=grid.t_eval, theta=theta,
                    method=method, stats=stats, problem=problem,
                    pressure_head=None if psi is None else np.asarray(psi, dtype=float))
