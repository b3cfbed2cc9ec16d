"""``ColumnBatch``: the name of the coupling layer's batch of "abm" columns in version 0.1.

Eq. (8) of the paper spreads the 1D solution over the slope as theta(x, y, z, t) =
k(x, y) theta(z, t); each column is one (x, y) cell with its multiplier k and, with noise, its
own forcing delta (``noise.for_column(i)``). The batch is :class:`hydro.stepper.Stepper` with
``method="abm"``: all columns share the z* grid, so the tridiagonal matrix of the implicit
corrector is factored once per step size and solved with all columns as right-hand sides;
without noise only one column is integrated.
"""

from __future__ import annotations

from .problems import FractalProblem, Noise
from .stepper import Stepper


def ColumnBatch(problem: FractalProblem, ncol: int, nz: int = 50, dt: float = 1e-3, k=None,  # noqa: N802 - the 0.1 class name
                noise: Noise | None = None, corrector: str = "solve") -> Stepper:
    """``ncol`` columns of eq. (2) advanced in lock-step: ``Stepper("abm", ...)``.

    ``dt`` is the nominal step in t* = t^alpha (see :class:`hydro.stepper.Stepper`).
    """
    if not isinstance(problem, FractalProblem):
        raise ValueError(f"problem={problem!r} is invalid: ColumnBatch needs a FractalProblem")
    return Stepper("abm", problem, ncol=ncol, nz=nz, dt=dt, k=k, noise=noise,
                   corrector=corrector)
