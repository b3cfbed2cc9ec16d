"""Error-controlled hydrology: ``hydro.solve(problem, t_end, method=..., rtol=..., atol=...)``.

The driver asks a tolerance of every registered backend the same way, through the registry
(SciPy's ``solve_ivp`` in spirit; here in space and time at once):

1. solve at a start resolution (``NZ_START`` cells, ``STEPS_PER_CELL`` x ``NZ_START`` steps);
2. refine: ``nz`` x 2 and the number of steps x 2 per level (x ``2**(p_space / p_time)`` with
   the backend's known orders, :data:`ORDERS`, once the measured ratio of the differences says
   that a lower time order leads: caputo-abm's 2 - alpha, richards' 1), up to ``NZ_MAX``
   cells, ``MAX_STEPS`` steps and ``WORK_MAX`` cell-steps;
3. estimate the error of the *kept* (finest) solution from the two finest levels on the fine
   nodes at every output time t > 0, the coarse one interpolated there
   (:meth:`hydro.Solution.at`, so the coarse solution's error between its nodes is part of
   the difference and the estimate holds between the fine nodes too)::

       est(z, t) = max(d_k(z, t), d_{k-1}(z, t) / rho(t)) / (rho(t) - 1)

   with ``d_k = |u_{k-1} - u_k|`` and ``rho(t)`` the ratio ``max_z d_{k-1} / max_z d_k`` at that
   output time, within [``RHO_MIN``, ``2**p_space``] (a pre-asymptotic or order-reduced time
   estimates larger, never smaller); the previous difference reduced by one level keeps an
   estimate where the two finest levels agree by chance. An output time fewer than
   ``RESOLVED_STEPS`` coarse steps after the end of the rain counts as order 1/2 (``RHO_MIN``):
   its error may still grow with the resolution there;
4. stop, from the third level on (so a ratio is measured before the estimate is trusted),
   when ``est <= atol + rtol |theta|`` at every fine node and output time; else refine again.
   Past the limits a :class:`ToleranceWarning` names the estimate reached and the
   resolution, and the finest solution is returned.

The step after the end of the rain is split geometrically (:func:`graded_grid`): the surface
switches from the rain value to no flux there and theta(0, t) departs like
sqrt(t - rain_duration). The initial state (t = 0) is data: exact at the nodes, left out of
the estimate (a bottom d > 0 jumps against theta = 0 there, which no interpolation between
nodes resolves).

``atol`` defaults to ``rtol`` x the solution's scale (max |theta| over the column and the
output times): water contents are bounded by the porosity and are 0 ahead of a front, where a
purely pointwise relative error could never be met. Exact backends (``EXACT``: ``analytic``,
``iverson``, ``srivastava-yeh``) have no stepping error: only ``nz`` is refined (the error of
:meth:`Solution.at` between the nodes; ``analytic`` evaluates its series there, so its estimate
is its own truncation, ``TOL`` x scale). ``richards`` runs with fixed sub-steps equal to the
driver's step (``adapt=False``) unless the caller passes its own ``adapt``/``dt_init``.

:attr:`Solution.stats` gains ``error_estimate`` (max est, absolute), ``error_ratio`` (max of
est / (atol + rtol |theta|): <= 1 when met), ``tolerance_met``, ``rtol``, ``atol``, ``nz``,
``dt``, ``refinements`` (one dict per level: nz, dt, steps, wall_time, difference) and
``wall_time`` (the cost: every level's solve together).
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import Any, NamedTuple

import numpy as np

from .grid import MAX_STEPS, Grid, to_t, to_tstar
from .problems import FractionalProblem
from .registry import backend
from .result import Solution

log = logging.getLogger(__name__)

#: the tolerance ``rtol`` the documentation and the tests call the default one (ask for it with
#: ``rtol=DEFAULT_RTOL``; ``rtol=None`` keeps the fixed resolution)
DEFAULT_RTOL = 1e-4
#: cells and steps per cell of the first level
NZ_START = 10
STEPS_PER_CELL = 2
#: the finest level allowed (cells); past it the tolerance is reported unreachable
NZ_MAX = 2560
#: the most cell-steps (cells x steps) of one level: 2560 cells with 5133 steps (abm: 1.5 s)
#: pass; caputo-abm's 1280 cells with 15 034 steps (79 s measured) do not
WORK_MAX = 14_000_000
#: the smallest error ratio per level the estimate assumes (order 1/2 at a doubling)
RHO_MIN = 2.0**0.5
#: the most the number of steps grows per level: a lower time order (caputo-abm's 2 - alpha,
#: richards' 1) is met by the measured ratio of the differences rather than by 3.6x the steps
#: per level (measured: 148 429 steps, 386 s, for a caputo-abm column whose time error was
#: never the larger part)
TIME_FACTOR_MAX = 2.0
#: a measured ratio below SLOW_RATE x 2**p_space means the time error leads (then the steps
#: grow by 2**(p_space / p_time) per level)
SLOW_RATE = 0.75
#: steps after the end of the rain before an output time's measured order is trusted
RESOLVED_STEPS = 4
#: levels solved before the estimate may stop the refinement (the third measures the order)
MIN_LEVELS = 3
#: number of output times when the caller gives none (t = 0, t_end/100, ..., t_end)
N_OUTPUTS = 101

#: (space, time) orders of each backend's error in the max norm *between* the nodes (linear
#: interpolation is second order: skfem-p2's fourth-order nodes count as 2); time None: exact
ORDERS: dict[str, tuple[float, float | None]] = {
    "analytic": (2.0, None),
    "abm": (2.0, 2.0),
    "fipy": (2.0, 2.0),
    "skfem": (2.0, 2.0),
    "skfem-p2": (2.0, 2.0),
    "richards": (2.0, 1.0),
    "iverson": (2.0, None),
    "srivastava-yeh": (2.0, None),
}


#: backends whose step lattice is their own (the Caputo history's step table): not graded
UNGRADED = frozenset({"caputo-abm"})


def singular_times(problem: Any, t_end: float) -> list[float]:
    """The physical times in (0, t_end) after which the solution is not smooth in time: the
    end of the rain (the surface switches from the rain value to no flux: theta(0, t) departs
    like sqrt(t - rain_duration)). Not t = 0 where a bottom d > 0 jumps against the initial
    theta = 0: measured, graded first steps there leave the node next to the bottom 4x further
    off (9e-4 against 2.5e-4 at nz = 640) than the backends' own damped start."""
    out = []
    rd = float(getattr(problem, "rain_duration", math.inf))
    if rd < t_end:
        out.append(rd)
    return out


def _unresolved(problem: Any, t: np.ndarray, t_end: float, window_star: float) -> np.ndarray:
    """Mask of the output times ``t`` within ``window_star`` (in t*) after a singular time."""
    ts = to_tstar(problem, t)
    out = np.zeros(t.shape, dtype=bool)
    for s in singular_times(problem, t_end):
        s_star = float(to_tstar(problem, s))
        out |= (ts > s_star) & (ts - s_star < window_star)
    return out


def graded_grid(problem: Any, grid: Grid) -> Grid:
    """``grid`` with the step after each of :func:`singular_times` split geometrically: nodes
    at ``s + h 2**-k``, k = g..1, with ``g = ceil(log2(steps))`` (the first step is
    ``h / steps``, about h**2 / t_end*; the next one as long, then ratio 2, inside every backend's
    variable-step limit). The error after a switch of the boundary data then falls with the
    resolution like the rest of the run instead of erratically (measured: 0.0125 -> 5.8e-4
    at 640 steps, the first output after the rain end of a beta = 2.5 column)."""
    ts = np.array(grid.tstar, dtype=float)
    n = ts.size - 1
    g = int(math.ceil(math.log2(max(n, 2))))
    t_end = float(grid.t[-1])
    for s in singular_times(problem, t_end):
        s_star = float(to_tstar(problem, s))
        j = int(np.argmin(np.abs(ts - s_star)))
        if j >= ts.size - 1:
            continue
        h = ts[j + 1] - ts[j]
        ts = np.unique(np.concatenate([ts, ts[j] + h * 2.0 ** -np.arange(g, 0, -1)]))
    t = to_t(problem, ts)
    t[-1] = grid.t[-1]
    return replace(grid, tstar=ts, t=t)


class ToleranceWarning(UserWarning):
    """The tolerance asked was not reached at the finest resolution allowed."""


def check_tolerance(rtol: object, atol: object) -> tuple[float, float | None]:
    """``(rtol, atol)`` as floats (atol None: ``rtol`` x the solution's scale); ValueError
    naming the parameter for a value that is not a finite number (``0 <= rtol < 1``,
    ``atol >= 0``, not both zero)."""
    def number(x: object) -> bool:
        return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
            x, (bool, np.bool_)) and math.isfinite(float(x))

    if rtol is not None and not (number(rtol) and 0 <= float(rtol) < 1):  # type: ignore[arg-type]
        raise ValueError(f"rtol={rtol!r} is invalid: rtol must be a finite number in [0, 1)")
    if atol is not None and not (number(atol) and float(atol) >= 0):  # type: ignore[arg-type]
        raise ValueError(f"atol={atol!r} is invalid: atol must be a finite number >= 0")
    r = 0.0 if rtol is None else float(rtol)  # type: ignore[arg-type]
    a = None if atol is None else float(atol)  # type: ignore[arg-type]
    if r == 0 and not a:
        raise ValueError(f"rtol={rtol!r} is invalid with atol={atol!r}: rtol or atol must be "
                         "> 0")
    return r, a


def orders(method: str, problem: Any) -> tuple[float, float | None, bool]:
    """(space order, time order or None for an exact backend, known) of ``method`` on
    ``problem``: the module's own ``ORDERS`` (a tuple or a function of the problem) first,
    then :data:`ORDERS`; ``caputo-abm``: space 2 for beta = 2 (else beta/2, the Riesz boundary
    layer), time 2 - alpha (L1). Unknown: (2, 2, False), the order is then measured."""
    mod = backend(method)
    own = getattr(mod, "ORDERS", None)
    if callable(own):
        own = own(problem)
    if own is not None:
        return float(own[0]), None if own[1] is None else float(own[1]), True
    if method == "caputo-abm" and isinstance(problem, FractionalProblem):
        ps = 2.0 if problem.beta == 2 else problem.beta / 2
        return ps, 2.0 - problem.alpha, True
    if method in ORDERS:
        ps, pt = ORDERS[method]
        return ps, (None if mod.EXACT else pt), True
    return 2.0, (None if mod.EXACT else 2.0), False


def _scale(theta: np.ndarray) -> float:
    return float(np.max(np.abs(theta), initial=0.0))


def _estimate(sols: list[Solution], levels: list[dict[str, Any]],
              row_diffs: list[np.ndarray], problem: Any, t_end: float, rho: float,
              known: bool, mod: Any, method: str, scale: float, tol: np.ndarray
              ) -> tuple[np.ndarray, float, float, bool]:
    """The error estimate of the finest of ``sols`` (module docstring): (est at its nodes
    and output times, max est / tol, the convergence ratio used, whether the column converges
    slower than its space order, SLOW_RATE). Records the level's difference, ratio and
    estimate in ``levels[-1]`` and its per-output-time difference in ``row_diffs``."""
    sol, level = sols[-1], levels[-1]
    zz, tt = np.meshgrid(sol.z, sol.t)
    live = sol.t > 0.0  # the initial state is data (exact at the nodes)
    coarse_here = sols[-2].at(zz, tt)
    diff = np.abs(coarse_here - sol.theta)
    diff[~live] = 0.0
    level["difference"] = float(np.max(diff))
    rows = np.max(diff, axis=1)  # the difference at each output time
    rows_before = row_diffs[-1] if row_diffs else None
    row_diffs.append(rows)
    # the ratio of the last two differences at each output time: where a time's convergence
    # is pre-asymptotic (just after the rain ends, where the error first grows with the
    # resolution) its own ratio, not the column's, sets its estimate
    if rows_before is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            rho_rows = np.where(rows > 0, rows_before / np.where(rows > 0, rows, 1.0), rho)
    else:
        rho_rows = np.full(rows.shape, rho if known else min(rho, 2.0))
    rho_rows = np.clip(rho_rows, RHO_MIN, rho)
    # an output time fewer than RESOLVED_STEPS coarse steps after a singular time is not yet
    # resolved (its error may still grow with the resolution): order 1/2 assumed
    h_coarse = float(to_tstar(problem, t_end)) / levels[-2]["steps"]
    rho_rows[_unresolved(problem, sol.t, t_end, RESOLVED_STEPS * h_coarse)] = RHO_MIN
    rho_eff = float(np.min(rho_rows[live])) if np.any(live) else rho
    level["rho"] = rho_eff
    prev = levels[-2]["difference"]
    slow = len(sols) >= 3 and level["difference"] > 0 and math.isfinite(prev) and \
        prev / level["difference"] < SLOW_RATE * rho
    if len(sols) >= 3:
        # the previous difference, reduced by one level, at every point: where the two finest
        # levels agree by chance (an error that changes sign between levels) the estimate
        # keeps what the level before measured there
        before = np.abs(sols[-3].at(zz, tt) - coarse_here)
        before[~live] = 0.0
        diff = np.maximum(diff, before / rho_rows[:, None])
    est = diff / (rho_rows[:, None] - 1.0)
    truncation = getattr(mod, "TOL", 0.0) * scale if method == "analytic" else 0.0
    est = est + truncation
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(tol > 0, est / np.where(tol > 0, tol, 1.0),
                     np.where(est > 0, math.inf, 0.0))
    level["estimate"] = float(np.max(est))
    return est, float(np.max(r)), rho_eff, bool(slow)


def solve_to_tolerance(solve_fixed: Callable[..., Solution], problem: Any, t_end: float,
                       method: str, rtol: float, atol: float | None, t_eval: Any,
                       options: dict[str, Any], nz_max: int = NZ_MAX) -> Solution:
    """The finest of a sequence of ``solve_fixed(problem, t_end, method, nz, dt, t_eval,
    options)`` runs refined until the error estimate meets ``atol + rtol |theta|`` (module
    docstring). ``solve_fixed`` is :func:`hydro.solve`'s fixed-resolution path."""
    mod = backend(method)
    exact = bool(mod.EXACT)
    ps, pt, known = orders(method, problem)
    if t_eval is None:
        t_eval = np.linspace(0.0, t_end, N_OUTPUTS)
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    opts = dict(options)
    # richards: fixed sub-steps equal to the driver's step, refined as for the others (a
    # step-doubling controller was tried: on the Gardner column at nz = 40 its 179 and 703
    # sub-steps left time errors of 8.0e-4 and 3.4e-4 where as many uniform steps leave 4.0e-4
    # and 1.0e-4; not kept). A caller's own adapt or dt_init is kept.
    if method == "richards" and not ({"adapt", "dt_init"} & set(opts)):
        opts["adapt"] = False
    rho = 2.0**ps
    t_factor_known = 1.0 if pt is None else 2.0 ** (ps / pt)
    t_factor = min(t_factor_known, TIME_FACTOR_MAX)
    nz = NZ_START
    steps = 1 if exact else STEPS_PER_CELL * NZ_START
    levels: list[dict[str, Any]] = []
    sols: list[Solution] = []
    row_diffs: list[np.ndarray] = []
    total = 0.0
    met = False
    est = np.zeros(0)
    ratio = math.inf
    rho_eff = rho
    tol = np.zeros(0)
    grade = None if exact or method in UNGRADED else partial(graded_grid, problem)
    while True:
        dt = t_end / steps
        t0 = time.perf_counter()
        sol = solve_fixed(problem, t_end, method, nz, dt, t_eval, opts, grade)
        wall = time.perf_counter() - t0
        total += wall
        level: dict[str, Any] = {"nz": nz, "dt": dt, "steps": int(sol.stats.get("steps", steps)),
                                 "wall_time": wall, "difference": math.nan}
        sols.append(sol)
        levels.append(level)
        scale = _scale(sol.theta)
        a = rtol * scale if atol is None else atol
        tol = a + rtol * np.abs(sol.theta)
        if len(sols) >= 2:
            est, ratio, rho_eff, slow = _estimate(sols, levels, row_diffs, problem, t_end,
                                                  rho, known, mod, method, scale, tol)
            if slow:
                # the column converges slower than its space order: the time error leads,
                # refine the steps by the known orders from here on
                t_factor = t_factor_known
            log.debug("tolerance %s nz=%d steps=%d: est %.3g (ratio %.3g, rho %.3g)", method,
                      nz, steps, level["estimate"], ratio, rho_eff)
            if len(sols) >= MIN_LEVELS and ratio <= 1.0:
                met = True
                break
            if exact and level["difference"] == 0.0:  # exact between the nodes too
                met = ratio <= 1.0
                break
        nz_next = 2 * nz
        steps_next = steps if exact else int(math.ceil(steps * t_factor - 1e-9))
        if nz_next > nz_max or steps_next > MAX_STEPS or nz_next * steps_next > WORK_MAX:
            break
        nz, steps = nz_next, steps_next
    out = sols[-1]
    err = float(np.max(est)) if est.size else math.nan
    if not met:
        warnings.warn(
            f"method={method!r}: the tolerance rtol={rtol:g}, atol={atol!r} was not reached "
            f"within nz <= {nz_max}, {WORK_MAX:.3g} cell-steps: the error estimate is "
            f"{err:.3g} ({ratio:.3g} x the tolerance) at nz={levels[-1]['nz']}, "
            f"dt={levels[-1]['dt']:.3g}",
            ToleranceWarning, stacklevel=3)
    stats = dict(out.stats)
    stats.update({"error_estimate": err, "error_ratio": ratio, "tolerance_met": met,
                  "rtol": rtol, "atol": rtol * _scale(out.theta) if atol is None else atol,
                  "nz": levels[-1]["nz"], "dt": levels[-1]["dt"], "refinements": levels,
                  "order_space": ps, "order_time": pt, "rho": rho_eff,
                  "wall_time": total, "wall_time_kept": levels[-1]["wall_time"]})
    out.stats = stats
    log.info("tolerance %s rtol=%g: nz=%d dt=%.3g est %.3g in %.3fs (%d levels)", method, rtol,
             stats["nz"], stats["dt"], err, total, len(levels))
    return out


class MethodCost(NamedTuple):
    """One backend solving a problem to a tolerance (:func:`hydro.methods` with ``rtol``):
    ``wall_time`` the cost [s] (every refinement level together), ``nz``/``dt`` the resolution
    it chose, ``error_estimate`` its estimate (absolute), ``tolerance_met`` whether it reached
    the tolerance within the limits."""

    name: str
    wall_time: float
    nz: int
    dt: float
    error_estimate: float
    tolerance_met: bool


def rank_methods(solve: Callable[..., Solution], problem: Any, names: list[str],
                 t_end: float, rtol: float | None, atol: float | None, t_eval: Any
                 ) -> list[MethodCost]:
    """Each of ``names`` solving ``problem`` to the tolerance with ``solve`` (:func:`hydro.
    solve`), measured: those that reach it cheapest first, then those that do not (cheapest
    first). A backend that refuses the problem at these output times is left out."""
    out = []
    for m in names:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ToleranceWarning)
            try:
                s = solve(problem, t_end, method=m, t_eval=t_eval, rtol=rtol, atol=atol)
            except ValueError as err:
                log.info("methods: %s refused at rtol=%s: %s", m, rtol, err)
                continue
        st = s.stats
        out.append(MethodCost(m, float(st["wall_time"]), int(st["nz"]), float(st["dt"]),
                              float(st["error_estimate"]), bool(st["tolerance_met"])))
    out.sort(key=lambda r: (not r.tolerance_met, r.wall_time))
    return out
