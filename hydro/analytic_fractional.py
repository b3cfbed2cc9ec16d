"""Mittag-Leffler eigen-expansion of the first of eq. (1) for beta = 2 during the rain.

    D^alpha_t theta = D theta_zz,  theta(0,t) = a t,  theta(L,t) = d + d_rate t,  theta(z,0) = 0.

Derivation (docs/model.md (fractional)): lift g = a t (1 - z/L) + (d + d_rate t) z/L, which is
linear in z; u = theta - g vanishes at z = 0, L and solves D^alpha u = D u_zz - D^alpha g with
u(z,0) = -d z/L. Since D^alpha t = t^{1-alpha}/Gamma(2-alpha) (and D^alpha of a constant is 0),
expanding u = sum_n b_n(t) sin(n pi z/L) gives, with lambda_n = D (n pi/L)^2,

    D^alpha b_n = -lambda_n b_n - f_n D^alpha[t],  f_n = 2 (a + (-1)^{n+1} d_rate) / (n pi),
    b_n(0) = -2 d (-1)^{n+1} / (n pi),

whose solution (Laplace transform: s^{alpha-beta}/(s^alpha + lambda) <-> t^{beta-1}
E_{alpha,beta}(-lambda t^alpha)) is

    b_n(t) = b_n(0) E_alpha(-lambda_n t^alpha) - f_n t E_{alpha,2}(-lambda_n t^alpha).

For alpha = 1, E_1(-x) = e^{-x} and t E_{1,2}(-lambda t) = (1 - e^{-lambda t})/lambda: the classical
heat-equation series. Convergence acceleration: for large lambda_n, b_n ~ q_n / lambda_n with
q_n = b_n(0) t^{-alpha}/Gamma(1-alpha) - f_n t^{1-alpha}/Gamma(2-alpha) (first asymptotic term of
E); sum_n q_n/lambda_n sin(n pi z/L) is the solution w of -D w'' = q(z) (q linear in z,
w(0) = w(L) = 0), a cubic in closed form. The code sums the remainders b_n - q_n/lambda_n
(O(n^{-5})) and adds w, whenever lambda_1 t^alpha >= 1e-3 (below that the subtraction would
cancel digits and the plain series is used).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.special import rgamma

from .grid import Grid
from .mittag_leffler import mittag_leffler
from .problems import FractionalProblem

log = logging.getLogger(__name__)

MAX_MODES = 20000


def applies(problem) -> str | None:
    """None for a FractionalProblem with beta = 2 (any alpha in (0, 1]), else the reason."""
    if not isinstance(problem, FractionalProblem):
        return "the Mittag-Leffler expansion is for the fractional problem (first of eq. (1))"
    if problem.beta != 2:
        return f"the Mittag-Leffler expansion needs beta = 2 (got beta={problem.beta})"
    return None


def _cubic(z: np.ndarray, L: float, D: float, q0: float, q1: float) -> np.ndarray:
    """w with -D w'' = q0 (1 - z/L) + q1 z/L, w(0) = w(L) = 0."""
    x = z / L
    return L**2 / D * (q0 * (x / 3 - x**2 / 2 + x**3 / 6) + q1 * (x - x**3) / 6)


def theta(problem: FractionalProblem, z: np.ndarray, t: float, modes: int | None = None,
          ) -> np.ndarray:
    """theta(z, t) of the first of eq. (1), beta = 2, 0 <= t <= rain_duration (series above)."""
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    if not (0 <= t <= problem.rain_duration):
        raise ValueError(f"t={t!r} is invalid: the expansion holds for 0 <= t <= rain_duration "
                         f"= {problem.rain_duration}")
    z = np.asarray(z, dtype=float)
    L, D, alpha = float(problem.L), float(problem.D), float(problem.alpha)
    a, d, dr = float(problem.a), float(problem.d), float(problem.d_rate)
    g = a * t * (1 - z / L) + (d + dr * t) * z / L
    if t == 0:
        return np.where(z >= L, d, 0.0) + 0.0 * z
    lam1t = D * (math.pi / L) ** 2 * t**alpha
    accelerate = lam1t >= 1e-3
    if modes is None:
        target = 1e3 if accelerate else 1e8
        modes = int(min(MAX_MODES, max(64, math.ceil(math.sqrt(target / lam1t)))))
    n = np.arange(1, modes + 1)
    sign = (-1.0) ** (n + 1)
    lam = D * (n * math.pi / L) ** 2
    b0 = -2 * d * sign / (n * math.pi)
    f = 2 * (a + sign * dr) / (n * math.pi)
    x = -lam * t**alpha
    b = b0 * mittag_leffler(x, alpha) - f * t * mittag_leffler(x, alpha, 2.0)
    u_extra = 0.0
    if accelerate:
        ig1 = float(rgamma(1 - alpha)) if alpha < 1 else 0.0
        c0 = t**-alpha * ig1
        c1 = t ** (1 - alpha) * float(rgamma(2 - alpha))
        b = b - (b0 * c0 - f * c1) / lam
        # sum b0 sin = -d z/L, sum f sin = a (1 - z/L) + d_rate z/L
        u_extra = _cubic(z, L, D, -a * c1, -d * c0 - dr * c1)
    S = np.sin(np.pi * np.multiply.outer(z / L, n))
    return g + S @ b + u_extra


def run(problem: FractionalProblem, grid: Grid, modes: int | None = None,
        ) -> tuple[np.ndarray, dict]:
    """Eq. (1) (first, beta = 2) at grid.t_eval on grid.z, (nt, nz+1); needs t_eval <= rain end."""
    if np.any(grid.t_eval > problem.rain_duration):
        raise ValueError(f"t_eval up to {grid.t_eval[-1]!r} is invalid: the Mittag-Leffler "
                         f"expansion holds only while it rains (t <= rain_duration = "
                         f"{problem.rain_duration}); use method='caputo-abm' after the rain")
    out = np.array([theta(problem, grid.z, float(t), modes) for t in grid.t_eval])
    out[:, 0] = [problem.surface(float(t)) for t in grid.t_eval]
    out[:, -1] = [problem.bottom(float(t)) for t in grid.t_eval]
    return out, {"modes": modes if modes is not None else "auto"}
