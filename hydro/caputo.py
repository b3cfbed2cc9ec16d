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
* memory: ``history="fast"`` (default) replaces the kernel tau^{-alpha} on [delta, t_end]
  by a sum of exponentials sum_l w_l exp(-s_l tau) with relative error <= ``tol`` (Gauss-Jacobi
  on [0, 1/t_end] plus composite Gauss-Legendre in log s of the Laplace representation
  tau^{-alpha} = 1/Gamma(alpha) int_0^inf exp(-tau s) s^{alpha-1} ds), so the history is a fixed
  number of exponential modes updated in O(1) per step (Jiang, Zhang, Zhang & Zhang, Commun.
  Comput. Phys. 21 (2017) 650, "fast L1"). ``history="direct"`` sums the exact O(N^2) history
  for checking.

Stepping (the contract of :mod:`hydro.stepper`): :func:`make_core` builds a :class:`Core` that
advances one base column (``BATCHED``: the problem has no noise, so the one column, scaled by
k, serves every column) by one L1 step per :meth:`Core.step`; :func:`hydro.solve` (through
the nodes of its grid) and :class:`hydro.Stepper` drive it.

* Step sizes. The *nominal lattice* is the step array :func:`hydro.grid.make_grid` builds for
  ``(t_end, dt)``. Steps are grouped by ``round(log h, 9)`` (relative 1e-9), each group stands
  for one step value (the mean of the lattice's steps in it, or the first step seen for a
  group the lattice lacks, e.g. a short step landing on an exchange time), and each (surface
  condition, step value) gets one inverted matrix. Driving the core over
  ``make_grid(...).tstar`` therefore repeats the former whole-run loop operation for
  operation (bit-identical); the step table is part of :meth:`Core.state`, the matrices are a
  cache rebuilt on demand.
* The SOE kernel is sized on [delta, T] with delta the shortest lattice step (about dt, or
  0.5 dt next to the rain end; a sliver where make_grid inserts the rain end next to 0 or
  t_end) and T = max(t_end, 2 delta). A step ending past T (to a relative
  1e-9) is refused (ValueError: build the core with the run's real ``t_end``). Steps shorter
  than delta are accepted and handled exactly: the SOE contributions of the recent intervals
  that end closer than delta (1 - 1e-6) to the new time are replaced by their exact L1
  integrals (those intervals, normally just the newest one, are kept in the state), so a
  short step keeps the memory's accuracy (tested against the direct history). ``t_end`` is
  required for ``history="fast"`` with alpha < 1.

The name "caputo-abm" is the registry's; the corrector here is the implicit L1 rule (no
explicit predictor is needed because the stiff implicit system is linear and solved exactly).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import lu_factor, lu_solve
from scipy.special import gamma, rgamma, roots_jacobi, roots_legendre

from .balance import trapezoid_weights
from .grid import make_grid
from .problems import FractionalProblem
from .riesz import riesz_dirichlet, riesz_reflecting

log = logging.getLogger(__name__)

HISTORIES = ("fast", "direct")
BATCHED = True  # one base column serves every column (no noise in eq. (1))
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = True  # the flux surface with ponding (surface_condition="flux")
# the scalar series of the water balance (Core._bx): the cumulative rain, the bottom value,
# then the amounts (the discrete I^alpha of their rates)
_B = {name: i for i, name in enumerate(("rain", "bottom", "infiltrated", "drained", "runoff",
                                         "source", "nonconservative"))}
_AMOUNTS = ("infiltrated", "drained", "runoff", "source", "nonconservative")
DIRECT_LIMIT = 5e7  # numbers the direct history may store (steps x nodes)
_NEAR = 1e-6  # an interval ending closer than delta (1 - _NEAR) to the new time is summed exactly
_T_SLACK = 1e-9  # relative slack on the end of the SOE range
_MAX_OPS = 64  # cached inverted step matrices before the cache is emptied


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
    """Exponential modes Z_l = int_0^{t_n} exp(-s_l (t_n - s)) u'(s) ds (u piecewise linear).

    ``steps``: the shortest step (a number, or an array of steps whose minimum is taken) is the
    lower end delta of the SOE range [delta, max(t_end, 2 delta)]. The intervals ending within
    delta of the current time are kept in ``recent`` (start, end, step value, increment): a
    later step shorter than delta sums their part of the memory exactly (:meth:`term`).
    """

    def __init__(self, alpha: float, steps, t_end: float, n_nodes: int, tol: float):
        delta = float(np.min(steps))
        self.alpha = float(alpha)
        self.delta = delta
        self.t_max = max(float(t_end), 2 * delta)
        self.s, self.w, self.err = soe_kernel(alpha, delta, self.t_max, tol)
        self.Z = np.zeros((self.s.size, n_nodes))
        self._Y = self.Z
        self._factors: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.recent: list[tuple[float, float, float, np.ndarray]] = []

    def like(self, n_nodes: int) -> _FastHistory:
        """An empty history of ``n_nodes`` series on the same kernel (shared SOE modes)."""
        other = object.__new__(_FastHistory)
        other.alpha, other.delta, other.t_max = self.alpha, self.delta, self.t_max
        other.s, other.w, other.err = self.s, self.w, self.err
        other.Z = np.zeros((self.s.size, n_nodes))
        other._Y = other.Z
        other._factors = {}
        other.recent = []
        return other

    def _for_step(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if h not in self._factors:
            if len(self._factors) >= _MAX_OPS:
                self._factors.clear()
            decay = np.exp(-self.s * h)
            self._factors[h] = (decay[:, None], _phi(self.s * h)[:, None], self.w * decay)
        return self._factors[h]

    def _exact_minus_soe(self, interval: tuple[float, float, float, np.ndarray],
                         t_next: float) -> np.ndarray:
        """Exact L1 memory of one recent interval at t_next, less its SOE part in Z."""
        a, b, h, du = interval
        tau0, tau1 = t_next - b, t_next - a
        c = 1.0 - self.alpha
        exact = (tau1**c - tau0**c) / (c * (b - a))
        soe = float(self.w @ (np.exp(-self.s * tau0) * _phi(self.s * h)))
        return (exact - soe) * du

    def term(self, h_next: float, t_next: float | None = None) -> np.ndarray:
        """sum_j (u_{j+1}-u_j)/h_j int_{t_j}^{t_{j+1}} (t_{n+1}-s)^{-alpha} ds over j <= n-1.

        With ``t_next`` (= t_{n+1}), the intervals ending closer than delta (1 - 1e-6) to it,
        where the SOE is not accurate, are summed exactly instead.
        """
        decay, _, wdecay = self._for_step(h_next)
        self._Y = decay * self.Z
        out = wdecay @ self.Z
        if t_next is not None:
            near = self.delta * (1.0 - _NEAR)
            for iv in self.recent:
                if t_next - iv[1] < near:
                    out = out + self._exact_minus_soe(iv, t_next)
        return out

    def push(self, du: np.ndarray, h_next: float, t0: float | None = None,
             t1: float | None = None) -> None:
        """Add the increment du over the step just taken (from t0 to t1, step value h_next)."""
        _, phi, _ = self._for_step(h_next)
        self._Y += phi * du[None, :]
        self.Z = self._Y
        if t1 is not None:
            self.recent = [iv for iv in self.recent if t1 - iv[1] < self.delta]
            self.recent.append((float(t0), float(t1), float(h_next), du))

    @property
    def size(self) -> int:
        return int(self.Z.size)

    def state(self) -> dict[str, Any]:
        m, nn = len(self.recent), self.Z.shape[1]
        return {"soe_Z": self.Z.copy(),
                "recent_t": np.array([iv[:3] for iv in self.recent], dtype=float).reshape(m, 3),
                "recent_du": np.array([iv[3] for iv in self.recent], dtype=float).reshape(m, nn)}

    def load_state(self, s: dict[str, Any]) -> None:
        Z = _array(s, "soe_Z", self.Z.shape)
        rt = np.array(s["recent_t"], dtype=float) if "recent_t" in s else None
        if rt is None or rt.ndim != 2 or rt.shape[1] != 3:
            raise ValueError("state recent_t is invalid: expected an (m, 3) array")
        du = _array(s, "recent_du", (rt.shape[0], self.Z.shape[1]))
        self.Z = Z
        self._Y = Z
        self.recent = [(float(a), float(b), float(h), du[i].copy())
                       for i, (a, b, h) in enumerate(rt)]


class _DirectHistory:
    """The exact L1 history: all past increments kept, O(n) work at step n."""

    def __init__(self, alpha: float, n_nodes: int, capacity: int = 64):
        self.alpha = alpha
        self.t = np.zeros(capacity + 1)  # the step nodes t_0 = 0, t_1, ..., t_n
        self.du = np.zeros((capacity, n_nodes))
        self.n = 0  # increments stored (= steps taken)

    def term(self, h_next: float, t_next: float | None = None) -> np.ndarray:
        n = self.n
        if n < 1:
            return np.zeros(self.du.shape[1])
        t_new = self.t[n] + h_next
        a = 1.0 - self.alpha
        tj = self.t[: n + 1]
        hj = np.diff(tj)
        c = ((t_new - tj[:-1]) ** a - (t_new - tj[1:]) ** a) / (a * hj)
        return c @ self.du[:n]

    def push(self, du: np.ndarray, h_next: float, t0: float | None = None,
             t1: float | None = None) -> None:
        n, nn = self.n, self.du.shape[1]
        if (n + 1) * nn > DIRECT_LIMIT:
            raise ValueError(f"history='direct' is invalid for {n + 1} steps x {nn} nodes: it "
                             f"stores every step (limit {DIRECT_LIMIT:.0e} numbers); use "
                             "history='fast'")
        if n == self.du.shape[0]:
            cap = 2 * n
            self.du = np.concatenate([self.du, np.zeros((cap - n, nn))])
            self.t = np.concatenate([self.t, np.zeros(cap - n)])
        self.du[n] = du
        self.t[n + 1] = self.t[n] + h_next if t1 is None else t1
        self.n = n + 1

    @property
    def size(self) -> int:
        return int(self.n * self.du.shape[1])

    def state(self) -> dict[str, Any]:
        return {"direct_t": self.t[: self.n + 1].copy(), "direct_du": self.du[: self.n].copy()}

    def load_state(self, s: dict[str, Any]) -> None:
        t = np.array(s["direct_t"], dtype=float) if "direct_t" in s else None
        if t is None or t.ndim != 1 or t.size < 1:
            raise ValueError("state direct_t is invalid: expected a 1-D array of step nodes")
        n = t.size - 1
        du = _array(s, "direct_du", (n, self.du.shape[1]))
        cap = max(n, 64)
        self.t = np.zeros(cap + 1)
        self.t[: n + 1] = t
        self.du = np.zeros((cap, du.shape[1]))
        self.du[:n] = du
        self.n = n


def _array(s: dict[str, Any], name: str, shape: tuple[int, ...]) -> np.ndarray:
    """s[name] as a float array of the given shape (a copy), else ValueError naming it."""
    if name not in s:
        raise ValueError(f"state is invalid: it lacks {name!r} (not a caputo-abm core state, "
                         "or one of another history)")
    a = np.array(s[name], dtype=float)
    if a.shape != tuple(shape):
        raise ValueError(f"state {name} shape={a.shape} is invalid: expected {tuple(shape)}")
    return a


def _step_key(h: float) -> float:
    """The group of a step size: its log rounded to 9 decimals (relative 1e-9)."""
    return float(np.round(np.log(np.array([h], dtype=float)), 9)[0])


def _is_positive(x: object) -> bool:
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)) and math.isfinite(float(x)) and x > 0)


class Core:
    """The L1 stepping core of eq. (1) for one base column (built by :func:`make_core`).

    State: ``u`` (nz+1,) the column (``theta`` is its (nz+1, 1) view), ``tstar`` (= t), the step
    count, the step table (step group -> step value, see the module docstring) and the memory
    (SOE modes and the recent intervals for "fast", every increment for "direct"). The
    inverted step matrices and the SOE decay factors are caches rebuilt on demand.
    """

    def __init__(self, problem: FractionalProblem, zstar: np.ndarray, z: np.ndarray, *,
                 plan: np.ndarray | None, t_end: float | None, history: str, tol: float,
                 source: Callable[[np.ndarray, float], np.ndarray] | None):
        self.problem = problem
        self.history = history
        self.zstar = np.asarray(zstar, dtype=float)
        self.z = np.asarray(z, dtype=float)
        nz = self.zstar.size - 1
        self.nz = nz
        h = float(self.zstar[1] - self.zstar[0])
        self.alpha, self.beta, self.D = float(problem.alpha), float(problem.beta), float(problem.D)
        self._A_d, self._c0, self._cL = riesz_dirichlet(nz, h, self.beta)
        self._A_r, self._cL_r = riesz_reflecting(nz, h, self.beta)
        self._eye_d, self._eye_r = np.eye(nz - 1), np.eye(nz)
        self.memory = self.alpha < 1.0
        self._inv_g1 = float(rgamma(1.0 - self.alpha)) if self.memory else 0.0
        self._inv_g2 = float(rgamma(2.0 - self.alpha))
        self._source = source
        self._rain_end = problem.rain_duration
        self._surf_a = float(problem.a)
        self._bot_d, self._bot_r = float(problem.d), float(problem.d_rate)
        # the step table: group of the nominal lattice's steps -> their mean (as the former
        # whole-run loop had it), extended by every new step size met while stepping
        table: dict[float, float] = {}
        if plan is not None:
            uniq, which = np.unique(np.round(np.log(plan), 9), return_inverse=True)
            for i in range(uniq.size):
                table[float(uniq[i])] = float(np.mean(plan[which == i]))
        self.hist: _FastHistory | _DirectHistory | None
        if not self.memory:
            self.hist = None
        elif history == "fast":
            self.hist = _FastHistory(self.alpha, plan, t_end, nz, tol)
        else:
            cap = min(plan.size, int(DIRECT_LIMIT // nz)) if plan is not None else 64
            self.hist = _DirectHistory(self.alpha, nz, max(cap, 1))
        self._ops: dict[tuple[bool, float], tuple[float, np.ndarray]] = {}
        self.factorizations = 0
        self._table = table
        self._seen: dict[float, float] = {}
        self.u = np.zeros(nz + 1)
        self.u[-1] = problem.bottom(0.0)
        self.tstar = 0.0
        self.n_steps = 0
        # the water balance: storage weights (trapezoid in z), the weighted operator rows,
        # the amounts with their own L1 memory (same kernel and steps as the column's)
        self.flux = problem.flux_surface
        self.cap = problem.capacity
        self.ponded = False
        self.switches = 0
        w = trapezoid_weights(self.zstar)
        self._w = w
        wi = w[1:nz]
        self._wA_d, self._wc0, self._wcL = wi @ self._A_d, float(wi @ self._c0), \
            float(wi @ self._cL)
        self._w_c0, self._w_cL = wi * self._c0, wi * self._cL
        wr = w[:nz]
        self._wA_r, self._wcL_r = wr @ self._A_r, float(wr @ self._cL_r)
        self._w_cL_r = wr * self._cL_r
        self._bx = np.zeros(len(_B))
        self._bx[_B["bottom"]] = self.u[-1]
        self._s0 = float(w @ self.u)
        self._bal_hist: _FastHistory | _DirectHistory | None
        if not self.memory:
            self._bal_hist = None
        elif history == "fast":
            self._bal_hist = self.hist.like(len(_B))
        else:
            self._bal_hist = _DirectHistory(self.alpha, len(_B), max(cap, 1))

    @property
    def theta(self) -> np.ndarray:
        """(nz+1, 1) the base column."""
        return self.u[:, None]

    def _step_value(self, h: float) -> float:
        v = self._seen.get(h)  # the exact step sizes met so far (a few ulp variants of each)
        if v is None:
            key = _step_key(h)
            v = self._table.get(key)
            if v is None:
                v = float(h)
                self._table[key] = v
            if len(self._seen) >= 4096:
                self._seen.clear()
            self._seen[h] = v
        return v

    def _operator(self, rain: bool, hn: float) -> tuple[float, np.ndarray]:
        key = (rain, hn)
        op = self._ops.get(key)
        if op is None:
            if len(self._ops) >= _MAX_OPS:
                self._ops.clear()
            k = hn**-self.alpha * self._inv_g2
            eye = self._eye_d if rain else self._eye_r
            M = k * eye - self.D * (self._A_d if rain else self._A_r)
            op = (k, lu_solve(lu_factor(M), eye))
            self._ops[key] = op
            self.factorizations += 1
        return op

    def step(self, t1s: float) -> None:
        """One implicit L1 step from ``tstar`` to ``t1s`` (t* = t for eq. (1))."""
        t0 = self.tstar
        tn = float(t1s)
        if not (math.isfinite(tn) and tn > t0):
            raise ValueError(f"t1s={t1s!r} is invalid: the step must end after tstar={t0!r}")
        hist = self.hist
        if isinstance(hist, _FastHistory) and tn > hist.t_max * (1.0 + _T_SLACK):
            raise ValueError(f"t1s={t1s!r} is invalid: it is past the end {hist.t_max!r} of the "
                             "memory kernel (history='fast' is sized by t_end); build the core "
                             "with the run's real t_end")
        hn = self._step_value(tn - t0)
        nz = self.nz
        rain = tn <= self._rain_end
        k, Minv = self._operator(rain, hn)
        u = self.u
        rhs = k * u[:nz]
        ht = None
        if hist is not None:
            ht = hist.term(hn, tn)
            rhs -= self._inv_g1 * ht
        src = None
        if self._source is not None:
            src = np.asarray(self._source(self.z[:nz], tn), dtype=float)
            rhs += src
        hs = self._bal_hist.term(hn, tn) if self._bal_hist is not None else self._bx * 0.0
        if not self.flux:
            new = u.copy()
            new[-1] = self.problem.bottom(tn)
            if rain:
                new[0] = self.problem.surface(tn)
                new[1:nz] = Minv @ (rhs[1:] + self.D * (self._c0 * new[0] + self._cL * new[-1]))
            else:
                new[:nz] = Minv @ (rhs + self.D * self._cL_r * new[-1])
            rates = self._rates(u, new, rain, k, ht, hs, src, None)
        else:
            new, rates = self._flux_step(u, tn, hn, k, rhs, ht, hs, src)
        if hist is not None:
            hist.push(new[:nz] - u[:nz], hn, t0, tn)
        self._book(rates, new, k, hs, hn, t0, tn)
        self.u = new
        self.tstar = tn
        self.n_steps += 1

    # --- flux surface and water balance ---------------------------------------------------------
    def _l1(self, x_new: float, x_old: float, k: float, hterm: float) -> float:
        """The L1 Caputo derivative of a scalar series at the new node (k = h^-alpha /
        Gamma(2 - alpha), ``hterm`` its history term)."""
        return k * (x_new - x_old) + self._inv_g1 * hterm

    def _rates(self, u: np.ndarray, new: np.ndarray, top: bool, k: float,
               ht: np.ndarray | None, hs: np.ndarray, src: np.ndarray | None,
               q: float | None) -> dict[str, float]:
        """The balance rates of the step (the Caputo derivatives the L1 rule balances): the
        exchange of the free rows with the surface and bottom reservoirs of the Riesz operator
        (``D h sum_i c_i (u_boundary - u_i)``, the classical face fluxes for beta = 2), the
        Dirichlet half cells' own L1 storage rates, the flux ``q`` of a flux surface."""
        nz, w, D = self.nz, self._w, self.D
        h0 = 0.0 if ht is None else float(ht[0])
        bot_store = w[-1] * self._l1(new[-1], u[-1], k, float(hs[_B["bottom"]]))
        if top:
            ui = new[1:nz]
            transport = D * (self._wA_d @ ui + self._wc0 * new[0] + self._wcL * new[-1])
            ftop = D * (self._wc0 * new[0] - self._w_c0 @ ui)
            fbot = D * (self._wcL * new[-1] - self._w_cL @ ui)
            infiltrated = w[0] * self._l1(new[0], u[0], k, h0) + ftop
            nonconservative = transport - ftop - fbot
            source = 0.0 if src is None else float(w[1:nz] @ src[1:])
        else:
            ui = new[:nz]
            transport = D * (self._wA_r @ ui + self._wcL_r * new[-1])
            fbot = D * (self._wcL_r * new[-1] - self._w_cL_r @ ui)
            infiltrated = 0.0 if q is None else q
            nonconservative = transport - fbot
            source = 0.0 if src is None else float(w[:nz] @ src)
        r = {"infiltrated": infiltrated, "drained": -(fbot + bot_store), "source": source,
             "nonconservative": nonconservative, "runoff": 0.0}
        if q is not None and top:  # ponded
            r["runoff"] = q - infiltrated
        return r

    def _flux_step(self, u, tn, hn, k, rhs, ht, hs, src):
        """The flux surface: the rain's Caputo flux q = D^alpha R (L1 of the cumulative rain,
        so the column's L1 storage receives exactly R(t)) into the surface half cell, or, where
        the surface would pass saturation, held at capacity (ponded) with the excess as
        runoff; back to the flux when the ponded surface would take more than q."""
        nz, cap = self.nz, self.cap
        R = self.problem.cumulative_rain(tn)
        q = self._l1(R, float(self._bx[_B["rain"]]), k, float(hs[_B["rain"]]))

        def flux_try():
            _, Mr = self._operator(False, hn)
            new = u.copy()
            new[-1] = self.problem.bottom(tn)
            b = rhs + self.D * self._cL_r * new[-1]
            b[0] += q / self._w[0]
            new[:nz] = Mr @ b
            return new, self._rates(u, new, False, k, ht, hs, src, q)

        def ponded_try():
            _, Md = self._operator(True, hn)
            new = u.copy()
            new[-1] = self.problem.bottom(tn)
            new[0] = cap
            new[1:nz] = Md @ (rhs[1:] + self.D * (self._c0 * new[0] + self._cL * new[-1]))
            return new, self._rates(u, new, True, k, ht, hs, src, q)

        was = self.ponded
        new, rates = ponded_try() if was else flux_try()
        if not was and new[0] > cap * (1.0 + 1e-12):
            new, rates = ponded_try()
            self.ponded = True
        elif was and rates["infiltrated"] > q * (1.0 + 1e-12) + 1e-300:
            new_f, rates_f = flux_try()
            if new_f[0] <= cap * (1.0 + 1e-12):
                new, rates, self.ponded = new_f, rates_f, False
        if self.ponded != was:
            self.switches += 1
            log.debug("caputo-abm: t=%g surface %s", tn, "ponded" if self.ponded else
                      "back to the flux")
        rates["offered_rate"] = q
        return new, rates

    def _book(self, rates: dict[str, float], new: np.ndarray, k: float, hs: np.ndarray,
              hn: float, t0: float, tn: float) -> None:
        """Advance the balance amounts: each is the discrete inverse of the L1 rule applied
        to its rate (X_n = X_{n-1} + (rate_n - history) / k), so they add up to the storage
        change S_n - S_0 to round-off (docs/model.md, "Flux surface and water balance")."""
        old = self._bx.copy()
        x = old.copy()
        x[_B["rain"]] = self.problem.cumulative_rain(tn)
        x[_B["bottom"]] = new[-1]
        for name in _AMOUNTS:
            j = _B[name]
            x[j] = old[j] + (rates[name] - self._inv_g1 * hs[j]) / k
        if self._bal_hist is not None:
            self._bal_hist.push(x - old, hn, t0, tn)
        self._bx = x

    def balance(self) -> dict[str, np.ndarray]:
        """The running water balance of the column (hydro.balance.REPORTED; ncol = 1), in the
        L1 (Caputo) sense: each amount is the discrete fractional integral I^alpha of its rate,
        so storage_change = infiltrated - drained + source + nonconservative to round-off."""
        from .balance import closure

        b = {name: np.array([self._bx[_B[name]]]) for name in _AMOUNTS}
        b["offered"] = (np.array([self._bx[_B["rain"]]]) if self.flux
                        else b["infiltrated"].copy())
        b["clipped"] = np.zeros(1)
        s = float(self._w @ self.u)
        b["storage"] = np.array([s])
        b["storage_change"] = np.array([s - self._s0])
        b["closure"], b["closure_relative"] = closure(b, b["storage_change"])
        return b

    # --- checkpointing -------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The column, time, step count, step table and memory: arrays and Python scalars."""
        s: dict[str, Any] = {"u": self.u.copy(), "tstar": self.tstar, "n_steps": self.n_steps,
                             "step_keys": np.array(list(self._table), dtype=float),
                             "step_values": np.array(list(self._table.values()), dtype=float)}
        if self.hist is not None:
            s.update(self.hist.state())
        s.update({"ponded": int(self.ponded), "switches": self.switches,
                  "balance_series": self._bx.copy()})
        if self._bal_hist is not None:
            s.update({f"balance_{k}": v for k, v in self._bal_hist.state().items()})
        return s

    def load_state(self, s: dict[str, Any]) -> None:
        """Restore a :meth:`state` of a core built with the same arguments (ValueError if not)."""
        u = _array(s, "u", self.u.shape)
        keys = np.array(s.get("step_keys", []), dtype=float).reshape(-1)
        vals = np.array(s.get("step_values", []), dtype=float).reshape(-1)
        if "step_keys" not in s or keys.shape != vals.shape:
            raise ValueError("state step_keys/step_values are invalid: two arrays of one length")
        tstar = float(s["tstar"]) if "tstar" in s else math.nan
        if not (math.isfinite(tstar) and tstar >= 0):
            raise ValueError(f"state tstar={s.get('tstar')!r} is invalid: a finite time >= 0")
        if self.hist is not None:
            self.hist.load_state(s)
        bx = _array(s, "balance_series", self._bx.shape)
        if self._bal_hist is not None:
            self._bal_hist.load_state({k[len("balance_"):]: v for k, v in s.items()
                                       if k.startswith("balance_")})
        self._bx = bx
        self.ponded = bool(s["ponded"])
        self.switches = int(s["switches"])
        self.u = u
        self.tstar = tstar
        self.n_steps = int(s.get("n_steps", 0))
        self._table = {float(a): float(b) for a, b in zip(keys, vals, strict=True)}
        self._seen = {}

    def stats(self) -> dict[str, Any]:
        """History kind, modes, stored history floats, matrices inverted, SOE error."""
        hist = self.hist
        return {
            "history": self.history if self.memory else "none (alpha = 1)",
            "history_modes": int(hist.s.size) if isinstance(hist, _FastHistory) else 0,
            "history_size": hist.size if hist is not None else 0,
            "factorizations": self.factorizations,
            "soe_error": float(hist.err) if isinstance(hist, _FastHistory) else 0.0,
            "surface": self.problem.surface_condition, "ponded": self.ponded,
            "switches": self.switches,
            "closure_relative_max": float(self.balance()["closure_relative"][0]),
        }


def plan_steps(problem: FractionalProblem, dt: float, horizon: float) -> np.ndarray:
    """The steps of the nominal lattice that fix a core's step table and SOE range when it is
    built for a ``horizon`` rather than a run's ``t_end``: :func:`hydro.grid.make_grid`'s
    steps up to two steps past the end of the rain (the moved node and its neighbours; four
    nominal steps when the rain does not end before the horizon). They depend on the problem
    and ``dt`` only, so a run of any length up to the horizon (one resumed with more steps)
    does the same arithmetic as the straight run, step for step."""
    rd = float(problem.rain_duration)
    n = math.ceil(rd / dt - 1e-9) + 2 if math.isfinite(rd) and rd < horizon else 4
    return np.diff(make_grid(problem, n * float(dt), 2, float(dt)).tstar)


def make_core(problem: FractionalProblem, zstar: np.ndarray, z: np.ndarray, noises=None, *,
              dt: float, t_end: float | None = None, history: str = "fast", tol: float = 1e-10,
              horizon: float | None = None,
              _source: Callable[[np.ndarray, float], np.ndarray] | None = None) -> Core:
    """The stepping core of eq. (1) on the nodes ``zstar`` (= ``z``), see :mod:`hydro.stepper`.

    ``dt`` the nominal step and ``t_end`` the last time a run will ask for: together they give
    the nominal lattice (:func:`hydro.grid.make_grid`) that fixes the step values and the SOE
    range; ``t_end`` is required for ``history="fast"`` with alpha < 1 (a step ending past it
    is refused). ``horizon`` (>= t_end) instead sizes the SOE range on [delta, horizon] and
    takes the step values from :func:`plan_steps`: nothing of the core then depends on
    ``t_end``, so a run continued to a later end (a checkpoint resumed with more steps) is
    bit-identical to one run straight to it (the coupled runs pass the longest run a scene
    allows; a wider SOE range costs a few more modes: 208 instead of 104 for [5e-4, 1e6]
    instead of [5e-4, 1.5] at tol 1e-10). ``noises`` must be None (eq. (1) has no noise).
    ``history``: "fast" (sum-of-exponentials memory, O(1) per step, relative kernel error
    ``tol``) or "direct" (exact O(N^2) memory, for checking). ``_source(z, t)`` adds a source
    term to the right-hand side (tests only: manufactured solutions; ``hydro.solve(...,
    _source=f)`` passes it).
    """
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    if noises is not None:
        raise ValueError(f"noises={noises!r} is invalid: the fractional problem has no noise "
                         "(noises must be None)")
    if history not in HISTORIES:
        raise ValueError(f"history={history!r} is invalid: history must be one of {HISTORIES}")
    if not (isinstance(tol, (int, float)) and 1e-14 <= tol <= 1e-4):
        raise ValueError(f"tol={tol!r} is invalid: tol must be in [1e-14, 1e-4]")
    if not _is_positive(dt):
        raise ValueError(f"dt={dt!r} is invalid: dt must be a finite number > 0")
    if t_end is not None and not _is_positive(t_end):
        raise ValueError(f"t_end={t_end!r} is invalid: t_end must be a finite number > 0")
    zstar = np.asarray(zstar, dtype=float)
    if zstar.ndim != 1 or zstar.size < 3 or np.shape(z) != zstar.shape:
        raise ValueError(f"zstar with shape {zstar.shape} is invalid: zstar and z must be "
                         "(nz+1,) nodes with nz >= 2")
    nz = zstar.size - 1
    if horizon is not None:
        if not _is_positive(horizon) or (t_end is not None and horizon < t_end):
            raise ValueError(f"horizon={horizon!r} is invalid: horizon must be a finite number "
                             f">= t_end={t_end!r}")
        plan = plan_steps(problem, float(dt), float(horizon))
        t_end = float(horizon)
    elif t_end is not None:
        plan = np.diff(make_grid(problem, float(t_end), 2, float(dt)).tstar)
    else:
        plan = None
    memory = float(problem.alpha) < 1.0
    if memory and history == "fast" and plan is None:
        raise ValueError("t_end=None is invalid: t_end is required for history='fast' (it "
                         "sizes the memory kernel)")
    if memory and history == "direct" and plan is not None and plan.size * nz > DIRECT_LIMIT:
        raise ValueError(f"history='direct' is invalid for {plan.size} steps x {nz} "
                         f"nodes: it stores every step (limit {DIRECT_LIMIT:.0e} numbers); use "
                         "history='fast'")
    return Core(problem, zstar, z, plan=plan, t_end=None if t_end is None else float(t_end),
                history=history, tol=tol, source=_source)

