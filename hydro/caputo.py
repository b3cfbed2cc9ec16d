"""Backend "caputo-abm": the first of eq. (1), Caputo in time, Riesz in space, on one column.

    D^alpha_t theta = D d^beta theta / d|z|^beta,   0 < alpha <= 1, 1 < beta <= 2,

with the boundary data of Sec. 2.1 (hydro.problems.FractionalProblem). Discretisation:

* space: the second-order fractional centred difference of :mod:`hydro.riesz` on the uniform
  nodes (constant extension by the Dirichlet values; even reflection at the surface once the
  rain has stopped, which is the no-flux condition for the non-local operator);
* time: the implicit L1 product-integration rule for the Caputo derivative on the (possibly
  non-uniform) step nodes t_0 < t_1 < ...,

      D^alpha u(t_n) ~ 1/Gamma(1-alpha) sum_{j=0}^{n-1} (u_{j+1}-u_j)/h_j
                        int_{t_j}^{t_{j+1}} (t_n - s)^{-alpha} ds,

  (Oldham-Spanier / Lin-Xu 2007; order 2 - alpha for solutions smooth in t, backward Euler at
  alpha = 1). The newest interval is kept exact; each step solves one linear system with the
  fixed matrix ``h_n^{-alpha}/Gamma(2-alpha) I - D A`` (inverted once per distinct step),
  so the scheme is unconditionally stable. Its coefficients make u_n a positive combination
  of past values and boundary data through an M-matrix: the discrete maximum principle
  0 <= theta <= max boundary value holds for every dt, nz, D (tested at the extremes).
* memory: ``history="fast"`` (default) replaces the kernel tau^{-alpha} on [min step, t_end]
  by a sum of exponentials sum_l w_l exp(-s_l tau) with relative error <= ``tol`` (Gauss-Jacobi
  on [0, 1/t_end] plus composite Gauss-Legendre in log s of the Laplace representation
  tau^{-alpha} = 1/Gamma(alpha) int_0^inf exp(-tau s) s^{alpha-1} ds), so the history is a fixed
  number of exponential modes updated in O(1) per step (Jiang, Zhang, Zhang & Zhang, Commun.
  Comput. Phys. 21 (2017) 650, "fast L1"). ``history="direct"`` sums the exact O(N^2) history
  for checking.

The name "caputo-abm" is the registry's; the corrector here is the implicit L1 rule (no
explicit predictor is needed because the stiff implicit system is linear and solved exactly).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from scipy.linalg import lu_factor, lu_solve
from scipy.special import gamma, rgamma, roots_jacobi, roots_legendre

from .grid import Grid, Recorder
from .problems import FractionalProblem
from .riesz import riesz_dirichlet, riesz_reflecting

log = logging.getLogger(__name__)

HISTORIES = ("fast", "direct")


def applies(problem) -> str | None:
    """None for a FractionalProblem (every alpha in (0, 1], beta in (1, 2]), else the reason."""
    if not isinstance(problem, FractionalProblem):
        return "caputo-abm solves the fractional problem (first of eq. (1)) only"
    return None


def soe_kernel(alpha: float, delta: float, T: float, tol: float = 1e-10,
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """SOE of the Caputo (eq. (1)) L1 kernel: tau^{-alpha} ~ sum_l w_l exp(-s_l tau) on [delta, T].

    From tau^{-alpha} = 1/Gamma(alpha) int_0^inf exp(-tau s) s^{alpha-1} ds: Gauss-Jacobi
    (weight s^{alpha-1}) on [0, 1/T] and Gauss-Legendre panels of unit width in x = ln s on
    [1/T, s_max], s_max delta = ln(1/tol) + 5. The point counts are raised until the relative
    error, measured on 4000 log-spaced tau in [delta, T], is <= tol. All w_l > 0, s_l > 0.
    Returns (s, w, measured max relative error).
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha={alpha!r} is invalid: the SOE kernel needs alpha in (0, 1)")
    if not (0 < delta < T and math.isfinite(T)):
        raise ValueError(f"delta={delta!r}, T={T!r} are invalid: need 0 < delta < T < inf")
    if not 1e-15 < tol < 1e-2:
        raise ValueError(f"tol={tol!r} is invalid: tol must be in (1e-15, 1e-2)")
    s0 = 1.0 / T
    x0 = math.log(s0)
    x1 = math.log((math.log(1.0 / tol) + 5.0) / delta)
    panels = max(1, math.ceil(x1 - x0))
    edges = np.linspace(x0, x1, panels + 1)
    tau = np.geomspace(delta, T, 4000)
    exact = tau**-alpha
    ga = gamma(alpha)
    for n in range(4, 41, 2):
        # [0, s0]: int_0^{s0} e^{-tau s} s^{alpha-1} ds, s = s0 (1+y)/2, weight (1+y)^{alpha-1}
        y, wy = roots_jacobi(n, 0.0, alpha - 1.0)
        s_j = s0 * (1.0 + y) / 2.0
        w_j = wy * (s0 / 2.0) ** alpha
        # [s0, s_max]: x = ln s, integrand e^{alpha x} e^{-tau e^x}
        xg, wg = roots_legendre(n)
        mid = (edges[:-1] + edges[1:]) / 2.0
        half = (edges[1:] - edges[:-1]) / 2.0
        x = (mid[:, None] + half[:, None] * xg[None, :]).ravel()
        w_l = (half[:, None] * wg[None, :]).ravel() * np.exp(alpha * x)
        s = np.concatenate([s_j, np.exp(x)])
        w = np.concatenate([w_j, w_l]) / ga
        approx = np.exp(-np.outer(tau, s)) @ w
        err = float(np.max(np.abs(approx / exact - 1.0)))
        if err <= tol:
            return s, w, err
    raise RuntimeError(f"soe_kernel did not reach tol={tol} (alpha={alpha}, T/delta={T/delta})")


def _phi(x: np.ndarray) -> np.ndarray:
    """(1 - exp(-x)) / x, = 1 at x = 0, without cancellation."""
    out = np.ones_like(x)
    nz = x > 1e-12
    out[nz] = -np.expm1(-x[nz]) / x[nz]
    return out


class _FastHistory:
    """Exponential modes Z_l = int_0^{t_n} exp(-s_l (t_n - s)) u'(s) ds (u piecewise linear)."""

    def __init__(self, alpha: float, steps: np.ndarray, t_end: float, n_nodes: int, tol: float):
        delta = float(np.min(steps))
        self.s, self.w, self.err = soe_kernel(alpha, delta, max(float(t_end), 2 * delta), tol)
        self.Z = np.zeros((self.s.size, n_nodes))
        self._Y = self.Z
        self._factors: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _for_step(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if h not in self._factors:
            decay = np.exp(-self.s * h)
            self._factors[h] = (decay[:, None], _phi(self.s * h)[:, None], self.w * decay)
        return self._factors[h]

    def term(self, h_next: float) -> np.ndarray:
        """sum_j (u_{j+1}-u_j)/h_j int_{t_j}^{t_{j+1}} (t_{n+1}-s)^{-alpha} ds over j <= n-1."""
        decay, _, wdecay = self._for_step(h_next)
        self._Y = decay * self.Z
        return wdecay @ self.Z

    def push(self, du: np.ndarray, h_next: float) -> None:
        _, phi, _ = self._for_step(h_next)
        self._Y += phi * du[None, :]
        self.Z = self._Y

    @property
    def size(self) -> int:
        return int(self.Z.size)


class _DirectHistory:
    """The exact L1 history: all past increments kept, O(n) work at step n."""

    def __init__(self, alpha: float, t: np.ndarray, n_nodes: int):
        self.alpha = alpha
        self.t = t
        self.du = np.zeros((t.size - 1, n_nodes))
        self.n = 0  # increments stored (= steps taken)

    def term(self, h_next: float) -> np.ndarray:
        n = self.n
        if n < 1:
            return np.zeros(self.du.shape[1])
        t_new = self.t[n] + h_next
        a = 1.0 - self.alpha
        tj = self.t[: n + 1]
        hj = np.diff(tj)
        c = ((t_new - tj[:-1]) ** a - (t_new - tj[1:]) ** a) / (a * hj)
        return c @ self.du[:n]

    def push(self, du: np.ndarray, h_next: float) -> None:
        self.du[self.n] = du
        self.n += 1

    @property
    def size(self) -> int:
        return int(self.n * self.du.shape[1])


def run(problem: FractionalProblem, grid: Grid, history: str = "fast", tol: float = 1e-10,
        _source: Callable[[np.ndarray, float], np.ndarray] | None = None,
        ) -> tuple[np.ndarray, dict]:
    """Integrate the first of eq. (1) on ``grid``; theta at ``grid.t_eval``, shape (nt, nz+1).

    ``history``: "fast" (sum-of-exponentials memory, O(1) per step, relative kernel error
    ``tol``) or "direct" (exact O(N^2) memory, for checking). ``_source(z, t)`` adds a source
    term to the right-hand side (tests only: manufactured solutions). Stats: number of
    exponential modes, stored history floats (modes x nz for "fast": grows like log(t_end/dt),
    not with the step count; steps x nz for "direct"), distinct step matrices, SOE error.
    """
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    if history not in HISTORIES:
        raise ValueError(f"history={history!r} is invalid: history must be one of {HISTORIES}")
    if not (isinstance(tol, (int, float)) and 1e-14 <= tol <= 1e-4):
        raise ValueError(f"tol={tol!r} is invalid: tol must be in [1e-14, 1e-4]")
    alpha, beta, D = float(problem.alpha), float(problem.beta), float(problem.D)
    nz, h = grid.nz, grid.dzstar
    if history == "direct" and (grid.tstar.size - 1) * nz > 5e7:
        raise ValueError(f"history='direct' is invalid for {grid.tstar.size - 1} steps x {nz} "
                         "nodes: it stores every step (limit 5e7 numbers); use history='fast'")
    z, t = grid.z, grid.tstar
    steps = np.diff(t)
    A_d, c0, cL = riesz_dirichlet(nz, h, beta)
    A_r, cL_r = riesz_reflecting(nz, h, beta)
    memory = alpha < 1.0
    inv_g1 = float(rgamma(1.0 - alpha)) if memory else 0.0
    inv_g2 = float(rgamma(2.0 - alpha))
    if not memory:
        hist = None
    elif history == "fast":
        hist = _FastHistory(alpha, steps, t[-1], nz, tol)
    else:
        hist = _DirectHistory(alpha, t, nz)

    u = np.zeros(nz + 1)
    u[-1] = problem.bottom(0.0)
    rec = Recorder(problem, grid)
    rec.push(t[0], u)
    # distinct step sizes (uniform steps up to rounding, plus the two around the rain end):
    # each gets one step value, one factorised (here: inverted) matrix per surface condition
    uniq, which = np.unique(np.round(np.log(steps), 9), return_inverse=True)
    h_of = [float(np.mean(steps[which == i])) for i in range(uniq.size)]
    ops: dict[tuple[bool, int], tuple[float, np.ndarray]] = {}
    eye_d, eye_r = np.eye(nz - 1), np.eye(nz)
    rain_end = problem.rain_duration
    surf_a, bot_d, bot_r = float(problem.a), float(problem.d), float(problem.d_rate)
    for n in range(1, t.size):
        ik = int(which[n - 1])
        hn = h_of[ik]
        tn = float(t[n])
        rain = tn <= rain_end
        key = (rain, ik)
        if key not in ops:
            k = hn**-alpha * inv_g2
            M = k * (eye_d if rain else eye_r) - D * (A_d if rain else A_r)
            ops[key] = (k, lu_solve(lu_factor(M), eye_d if rain else eye_r))
        k, Minv = ops[key]
        rhs = k * u[:nz]
        if hist is not None:
            rhs -= inv_g1 * hist.term(hn)
        if _source is not None:
            rhs += np.asarray(_source(z[:nz], tn), dtype=float)
        u_old = u.copy()
        u[-1] = bot_d + bot_r * tn
        if rain:
            u[0] = surf_a * tn
            u[1:nz] = Minv @ (rhs[1:] + D * (c0 * u[0] + cL * u[-1]))
        else:
            u[:nz] = Minv @ (rhs + D * cL_r * u[-1])
        if hist is not None:
            hist.push(u[:nz] - u_old[:nz], hn)
        rec.push(tn, u)
    stats = {
        "history": history if memory else "none (alpha = 1)",
        "history_modes": int(hist.s.size) if isinstance(hist, _FastHistory) else 0,
        "history_size": hist.size if hist is not None else 0,
        "factorizations": len(ops),
        "soe_error": float(hist.err) if isinstance(hist, _FastHistory) else 0.0,
    }
    log.debug("caputo-abm: %d steps, %s", t.size - 1, stats)
    return rec.out, stats
