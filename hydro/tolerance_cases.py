"""Generated problems with exact solutions, and the true error of a solution against them.

What ``tests/test_tolerance.py`` and ``benchmarks/hydro_tradeoff.py`` check the tolerance
driver (:mod:`hydro.tolerance`) on: problems drawn at random (not picked) from the ranges the
issue names, each with an exact solution independent of every numeric backend:

* ``"fractal"``: eq. (2) with constant D, no noise, beta in [1.6, 2.6], alpha in [0.4, 1],
  L in [0.5, 2], D in [0.3, 3], a in [0.2, 2], a bottom d + d_rate t (each 0 half the time),
  t_end in [0.3, 2] and, half the time (``rain_end=True``), the rain ending inside the run:
  exact solution the series :func:`hydro.analytic.theta` (eq. 5 corrected, after the rain
  too);
* ``"fractional"``: the first of eq. (1) with beta = 2 (the Mittag-Leffler expansion
  :func:`hydro.analytic_fractional.theta` is exact for it while it rains), alpha in [0.4, 1],
  the same ranges otherwise, raining to the end.

:func:`true_error` measures a solution against the exact one at its output times t > 0 on
``N_REF + 1`` depths uniform in z* = z^{beta/2} (between the nodes of the solution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import analytic, analytic_fractional
from .problems import FractalProblem, FractionalProblem
from .result import Solution

#: the parameter ranges of the generated problems (module docstring)
ALPHA = (0.4, 1.0)
BETA = (1.6, 2.6)
L_RANGE = (0.5, 2.0)
D_RANGE = (0.3, 3.0)
A_RANGE = (0.2, 2.0)
BOTTOM_MAX = 0.5
T_END = (0.3, 2.0)
#: depths per axis (uniform in z, uniform in z*) of :func:`depths`
N_DEPTHS = 241
#: cells (uniform in z*) of the exact reference :func:`true_error` compares at: between the
#: nodes of every solution up to nz = 512, and 4 of them in every cell of nz = 256
N_REF = 1024


@dataclass(frozen=True)
class Case:
    """One generated problem and the end of its run."""

    problem: FractalProblem | FractionalProblem
    t_end: float


def generate(kind: str, n: int, seed: int = 0, rain_end: bool = True,
             bottom_jump: bool = True) -> list[Case]:
    """``n`` problems of ``kind`` (``"fractal"`` or ``"fractional"``) drawn from
    ``numpy.random.default_rng(seed)`` (module docstring); ``rain_end=False``: the rain never
    ends (the fractional problems never have a rain end); ``bottom_jump=False``: d = 0 (the
    bottom starts at the initial theta = 0; the same draws otherwise)."""
    if kind not in ("fractal", "fractional"):
        raise ValueError(f"kind={kind!r} is invalid: kind must be 'fractal' or 'fractional'")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        alpha = float(rng.uniform(*ALPHA))
        beta = float(rng.uniform(*BETA))
        L = float(rng.uniform(*L_RANGE))
        D = float(rng.uniform(*D_RANGE))
        a = float(rng.uniform(*A_RANGE))
        d = float(rng.uniform(0.0, BOTTOM_MAX)) if rng.uniform() < 0.5 else 0.0
        d_rate = float(rng.uniform(0.0, BOTTOM_MAX)) if rng.uniform() < 0.5 else 0.0
        t_end = float(rng.uniform(*T_END))
        ends = rng.uniform() < 0.5
        rain = float(rng.uniform(0.1, 0.95)) * t_end if ends else math.inf
        if kind == "fractal":
            pb: FractalProblem | FractionalProblem = FractalProblem(
                L=L, D=D, alpha=alpha, beta=beta, a=a, d=d if bottom_jump else 0.0, d_rate=d_rate,
                rain_duration=rain if rain_end else math.inf)
        else:
            pb = FractionalProblem(L=L, D=D, alpha=alpha, beta=2.0, a=a,
                                   d=d if bottom_jump else 0.0, d_rate=d_rate)
        out.append(Case(pb, t_end))
    return out


def exact(problem: FractalProblem | FractionalProblem, z: np.ndarray, t: float) -> np.ndarray:
    """The exact theta at depths ``z``, one time ``t`` (the series of the module docstring)."""
    z = np.asarray(z, dtype=float)
    if isinstance(problem, FractionalProblem):
        val = analytic_fractional.theta(problem, z, t)
        return np.where(z <= 0.0, problem.surface(t), np.where(z >= problem.L,
                                                               problem.bottom(t), val))
    return analytic.theta(problem, z, t)


def depths(problem: FractalProblem | FractionalProblem, n: int = N_DEPTHS) -> np.ndarray:
    """``n`` depths uniform in z and ``n`` uniform in z* (sorted, in [0, L])."""
    p = problem.beta / 2 if isinstance(problem, FractalProblem) else 1.0
    zs = np.linspace(0.0, 1.0, n) * problem.L**p
    z = np.concatenate([zs ** (1.0 / p), np.linspace(0.0, problem.L, n)])
    return np.unique(np.clip(z, 0.0, problem.L))


@dataclass(frozen=True)
class TrueError:
    """A solution against the exact one: ``ratio`` max |error| / (atol + rtol |exact|) (<= 1:
    within the tolerance), ``absolute`` max |error|, ``relative`` max |error| / max |exact|
    (over the depths and output times t > 0)."""

    ratio: float
    absolute: float
    relative: float


def reference(problem: FractalProblem | FractionalProblem, t_end: float, t: np.ndarray,
              nz: int = N_REF) -> Solution:
    """The exact solution at the output times ``t`` on ``nz`` cells uniform in z* (the series
    of the module docstring, summed by the ``"analytic"`` backend: an FFT over uniform nodes,
    not one sum per depth)."""
    from .solve import solve

    return solve(problem, t_end, method="analytic", nz=nz, dt=t_end, t_eval=t)


def true_error(sol: Solution, problem: FractalProblem | FractionalProblem, rtol: float,
               atol: float, ref: Solution | None = None) -> TrueError:
    """``sol`` against the exact solution (:func:`reference`, or ``ref``) at its ``N_REF + 1``
    depths and each output time t > 0 of ``sol``."""
    if ref is None:
        ref = reference(problem, float(sol.t[-1]), sol.t)
    live = sol.t > 0
    zz, tt = np.meshgrid(ref.z, sol.t[live])
    exact_values = ref.theta[live]
    e = np.abs(sol.at(zz, tt) - exact_values)
    ratio = float(np.max(e / (atol + rtol * np.abs(exact_values)), initial=0.0))
    err = float(np.max(e, initial=0.0))
    scale = float(np.max(np.abs(exact_values), initial=0.0))
    return TrueError(ratio, err, err / scale if scale > 0 else err)
