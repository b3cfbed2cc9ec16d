"""The front end: ``solve(problem, t_end, method=...)`` and the backend registry.

A backend is a module with two functions::

    applies(problem) -> str | None      # None if it can solve this problem, else why not
    run(problem, grid, **options) -> (theta, stats)   # theta at grid.t_eval, (nt, nz+1)

and one line in ``METHODS`` below. The front end validates the arguments, builds the shared
:class:`~hydro.grid.Grid`, times the run and wraps the output in a :class:`Solution`.
"""

from __future__ import annotations

import importlib
import logging
import time

import numpy as np

from .grid import make_grid
from .problems import FractalProblem, FractionalProblem
from .result import Solution

log = logging.getLogger(__name__)

METHODS: dict[str, str] = {
    "analytic": "hydro.analytic",
    "abm": "hydro.abm",
    "fipy": "hydro.fipy_fv",
    "skfem": "hydro.skfem_fe",
    "caputo-abm": "hydro.caputo",
}


def _backend(method: str):
    if method not in METHODS:
        raise ValueError(f"method={method!r} is invalid: method must be one of {sorted(METHODS)}")
    return importlib.import_module(METHODS[method])


def methods(problem: FractalProblem | FractionalProblem) -> list[str]:
    """Names of the backends that can solve ``problem``."""
    return [m for m in METHODS if _backend(m).applies(problem) is None]


def solve(problem: FractalProblem | FractionalProblem, t_end: float, method: str = "abm",
          nz: int = 100, dt: float = 1e-3, t_eval=None, **options) -> Solution:
    """Solve eq. (1) or eq. (2) for one column up to ``t_end`` with the backend ``method``.

    ``options`` go to the backend (e.g. ``corrector=`` for ``"abm"``). Raises ``ValueError``
    naming the parameter for invalid input or a backend that does not apply.
    """
    if not isinstance(problem, (FractalProblem, FractionalProblem)):
        raise ValueError(f"problem={problem!r} is invalid: expected FractalProblem or "
                         "FractionalProblem")
    backend = _backend(method)
    why = backend.applies(problem)
    if why is not None:
        raise ValueError(f"method={method!r} does not apply to this problem: {why}; "
                         f"applicable methods: {methods(problem)}")
    grid = make_grid(problem, t_end, nz, dt, t_eval)
    t0 = time.perf_counter()
    theta, stats = backend.run(problem, grid, **options)
    wall = time.perf_counter() - t0
    theta = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(theta)):
        raise FloatingPointError(f"method={method!r} produced non-finite values "
                                 f"(nz={nz}, dt={dt}); this is a backend bug, please report it")
    stats = {"steps": grid.tstar.size - 1, **stats, "wall_time": wall}
    log.debug("solve %s nz=%d dt=%g: %.3fs", method, nz, dt, wall)
    return Solution(z=grid.z, t=grid.t_eval, theta=theta, method=method, stats=stats,
                    problem=problem)
