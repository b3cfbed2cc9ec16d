"""Method "abm": the paper's implicit Adams-Bashforth-Moulton scheme for eq. (2).

Method of lines in the transformed variables (t* = t^alpha, z* = z^{beta/2}), where eq. (2) is
theta_t* = D(z) theta_z*z* + delta(z, t):

* space: second-order central differences on nodes uniform in z*; D is evaluated at each
  node's physical depth z_j > 0. The surface node z = 0 is a Dirichlet node while it rains,
  so D(0) (infinite for D0 z^-gamma) is never needed; after the rain it is a no-flux node
  (ghost node theta_{-1} = theta_1) and uses D at the physical depth of the first half-cell
  midpoint z*(h/2), the value a finite-volume half-cell sees, so the answer stays bounded.
* time (steps of variable size in t*): AB2 predictor (variable-step form) and AM2
  (trapezoidal) corrector. ``corrector=`` picks how the corrector is used:

  - ``"pece"``: applied once (explicit; stable for r = max D dt*/dz*^2 <= 1/2),
  - ``"iterate"``: fixed-point iteration to a tolerance (explicit sweeps; converges for
    r < 1/2, accepted up to r = 0.4),
  - ``"solve"`` (default): the corrector's tridiagonal system solved directly (LAPACK
    gttrf/gttrs), i.e. the converged AM2 corrector; unconditionally stable. Rannacher
    start-up: the first two steps after t = 0 and after the end of the rain (where the data
    are not smooth) are each replaced by two backward-Euler half steps.

  The first step (and the first after the rain, where the surface row changes) has no
  previous derivative for AB2, so it uses an Euler predictor (AB1 + AM2 = Heun).

The stepping core :class:`Core` works on a block of columns, shape (nz+1, ncol): the stepper
core of :mod:`hydro.stepper` that :func:`hydro.solve` and :class:`hydro.stepper.Stepper` drive.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.linalg.lapack import dgttrf, dgttrs

from .problems import FractalProblem, Noise

log = logging.getLogger(__name__)

CORRECTORS = ("pece", "iterate", "solve")
# Largest r = max_j D_j dt* / dz*^2 accepted (measured, docs/model.md (ABM)): pece is
# bounded up to r = 0.5/cos^2(pi/(2 nz)) (real stability interval z in [-2, 0] of PECE
# AB2-AM2); the fixed-point iteration contracts by 2 r cos^2(.) per sweep, so it converges for
# r < 1/2 but needs > ITER_MAX sweeps beyond r ~ 0.43; 0.4 keeps it under ~140 sweeps.
STABILITY_LIMIT = {"pece": 0.5, "iterate": 0.4}
RANNACHER_STEPS = 2  # steps replaced by two backward-Euler half steps each
ITER_TOL = 1e-13  # relative tolerance of the "iterate" corrector
ITER_MAX = 200
AB2_MAX_RATIO = 2.0  # largest step ratio dt_n/dt_{n-1} for which AB2 is used as predictor
_THOMAS_MIN_COLUMNS = 8  # from this many columns the vectorised Thomas sweep beats gttrs


class NoiseBank:
    """delta(z_j, t) of several columns at once: (nz+1, ncol); exactly Noise.__call__ per column."""

    def __init__(self, noises: list[Noise], z: np.ndarray, L: float):
        modes = {n.modes for n in noises}
        if len(modes) != 1:
            raise ValueError(f"noise modes={sorted(modes)!r} are invalid: all columns must share "
                             "one number of modes")
        k = np.arange(1, modes.pop() + 1)
        self.sin = np.sin(np.pi * np.multiply.outer(np.asarray(z, float) / L, k))  # (nz+1, K)
        coeffs = [n.coefficients() for n in noises]
        scale = np.array([n.amplitude * math.sqrt(2.0 / n.modes) for n in noises])
        # (K, ncol) so that sin @ amp is a contiguous (nz+1, K) x (K, ncol) product
        self.c = np.ascontiguousarray((np.stack([c for c, _, _ in coeffs]) * scale[:, None]).T)
        self.f = np.ascontiguousarray(np.stack([f for _, f, _ in coeffs]).T)
        self.phi = np.ascontiguousarray(np.stack([ph for _, _, ph in coeffs]).T)

    def __call__(self, t: float) -> np.ndarray:
        amp = self.c * np.cos(2 * np.pi * self.f * t + self.phi)  # (K, ncol)
        # K is small (modes): K outer-product updates avoid BLAS threading overhead
        out = self.sin[:, :1] * amp[0]
        for k in range(1, amp.shape[0]):
            out += self.sin[:, k:k + 1] * amp[k]
        return out


def node_diffusivity(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray) -> np.ndarray:
    """D at the nodes (eq. (2)); node 0 gets D at the first half-cell midpoint z*(h/2)."""
    h = float(zstar[1] - zstar[0])
    zeval = np.array(z, dtype=float)
    zeval[0] = (0.5 * h) ** (2.0 / problem.beta)
    return problem.diffusivity(zeval)


class Core:
    """One stepping core for ``ncol`` columns of eq. (2) on a shared z* grid.

    State: ``theta`` (nz+1, ncol), ``tstar``, the derivative ``f_prev`` at the previous node
    and the previous step ``dt_prev`` (for variable-step AB2), and ``startup`` (remaining
    Rannacher / Euler-start steps of the current phase).
    """

    def __init__(self, problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
                 corrector: str = "solve", noises: list[Noise] | None = None):
        if corrector not in CORRECTORS:
            raise ValueError(f"corrector={corrector!r} is invalid: corrector must be one of "
                             f"{list(CORRECTORS)}")
        self.pb = problem
        self.corrector = corrector
        self.zstar = np.asarray(zstar, float)
        self.z = np.asarray(z, float)
        self.n = self.zstar.size
        self.h = float(self.zstar[1] - self.zstar[0])
        self.Dn = node_diffusivity(problem, self.zstar, self.z)
        self.coef = self.Dn / self.h**2  # D_j / h^2
        self.p = problem.alpha
        self.ts_rain = problem.rain_duration**problem.alpha if math.isfinite(
            problem.rain_duration) else math.inf
        self.noise = NoiseBank(noises, self.z, problem.L) if noises else None
        self.ncol = len(noises) if noises else 1
        self._lu: dict[tuple, tuple] = {}
        self.reset()

    # --- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        self.theta = np.zeros((self.n, self.ncol))
        self.theta[-1] = self.pb.bottom(0.0)
        self._src_cache: tuple[float, np.ndarray] | None = None
        self.tstar = 0.0
        self.f_prev: np.ndarray | None = None
        self.dt_prev = 0.0
        self.startup = RANNACHER_STEPS
        self.iterations = 0
        self.max_dt = 0.0

    def stats(self) -> dict:
        """The corrector, its fixed-point iterations and r = max D dt*/dz*^2 of the longest
        step taken."""
        return {"corrector": self.corrector, "iterations": self.iterations,
                "r": float(np.max(self.coef) * self.max_dt)}

    def state(self) -> dict:
        return {"theta": self.theta.copy(), "tstar": self.tstar,
                "f_prev": (np.zeros((0, self.ncol)) if self.f_prev is None
                           else self.f_prev.copy()),
                "dt_prev": self.dt_prev, "startup": self.startup,
                "iterations": self.iterations}

    def load_state(self, s: dict) -> None:
        theta = np.array(s["theta"], dtype=float)
        if theta.shape != (self.n, self.ncol):
            raise ValueError(f"state theta shape={theta.shape} is invalid: expected "
                             f"{(self.n, self.ncol)}")
        self.theta = theta
        self.tstar = float(s["tstar"])
        f_prev = np.array(s["f_prev"], dtype=float)
        self.f_prev = None if f_prev.size == 0 else f_prev
        self.dt_prev = float(s["dt_prev"])
        self.startup = int(s["startup"])
        self.iterations = int(s["iterations"])

    # --- the semi-discrete operator ----------------------------------------------------------
    def _time(self, tstar: float) -> float:
        return tstar ** (1.0 / self.p)

    def _source(self, tstar: float) -> np.ndarray | float:
        if self.noise is None:
            return 0.0
        cache = self._src_cache
        if cache is None or cache[0] != tstar:
            cache = (tstar, self.noise(self._time(tstar)))
            self._src_cache = cache
        return cache[1]

    def _apply(self, theta: np.ndarray, raining: bool) -> np.ndarray:
        """A theta: central differences, zero rows for the Dirichlet nodes."""
        out = np.zeros_like(theta)
        c = self.coef[1:-1, None]
        out[1:-1] = c * (theta[:-2] - 2 * theta[1:-1] + theta[2:])
        if not raining:
            out[0] = 2 * self.coef[0] * (theta[1] - theta[0])
        return out

    def rhs(self, theta: np.ndarray, tstar: float, raining: bool) -> np.ndarray:
        """f(t*, theta) = A theta + delta, eq. (2) semi-discretised (0 on Dirichlet rows)."""
        f = self._apply(theta, raining)
        src = self._source(tstar)
        if not np.isscalar(src):
            first = 0 if not raining else 1
            f[first:-1] += src[first:-1]
        return f

    def _dirichlet(self, theta: np.ndarray, tstar: float, raining: bool) -> None:
        t = self._time(tstar)
        theta[-1] = self.pb.bottom(t)
        if raining:
            theta[0] = self.pb.surface(t)

    def _factor(self, c: float, raining: bool):
        """Factors of (I - c A), identity rows on the Dirichlet nodes (cached per c and phase).

        The matrix is strictly diagonally dominant (diagonal 1 + 2 c D_j/h^2 against 2 c D_j/h^2
        off it), so elimination without pivoting is stable: one column uses LAPACK gttrf/gttrs,
        many columns a vectorised Thomas sweep (rows of the (nz+1, ncol) block at a time).
        """
        key = (c, raining)
        lu = self._lu.get(key)
        if lu is None:
            n = self.n
            d = np.ones(n)
            dl = np.zeros(n - 1)
            du = np.zeros(n - 1)
            k = self.coef
            d[1:-1] = 1 + 2 * c * k[1:-1]
            dl[:-1] = -c * k[1:-1]  # row j, column j-1 (j = 1..n-2)
            du[1:] = -c * k[1:-1]  # row j, column j+1
            if not raining:
                d[0] = 1 + 2 * c * k[0]
                du[0] = -2 * c * k[0]
            if self.ncol < _THOMAS_MIN_COLUMNS:
                lu = ("lapack", dgttrf(dl, d, du)[:5])
            else:
                piv = np.empty(n)
                mult = np.zeros(n)
                piv[0] = d[0]
                for i in range(1, n):
                    mult[i] = dl[i - 1] / piv[i - 1]
                    piv[i] = d[i] - mult[i] * du[i - 1]
                lu = ("thomas", (mult, piv, np.append(du, 0.0)))
            if len(self._lu) > 16:
                self._lu.clear()
            self._lu[key] = lu
        return lu

    def _implicit(self, b: np.ndarray, c: float, raining: bool) -> np.ndarray:
        kind, f = self._factor(c, raining)
        if kind == "lapack":
            x, info = dgttrs(*f, b)
            if info != 0:
                raise FloatingPointError(f"tridiagonal solve failed (info={info})")
            return x
        mult, piv, up = f
        y = np.array(b, dtype=float, copy=True)
        for i in range(1, self.n):
            y[i] -= mult[i] * y[i - 1]
        y[-1] /= piv[-1]
        for i in range(self.n - 2, -1, -1):
            y[i] = (y[i] - up[i] * y[i + 1]) / piv[i]
        return y

    # --- one step ----------------------------------------------------------------------------
    def raining_step(self, t0s: float) -> bool:
        """The step starting at t0* belongs to the rain (the rain end is always a node)."""
        return t0s < self.ts_rain * (1 - 1e-10)

    def check_stability(self, dtstar: float, dt: float | None = None) -> None:
        """Refuse an explicit corrector beyond its measured stability limit (ValueError).

        ``dtstar`` is the largest step in t*; ``dt`` the user's step to name in the message.
        """
        if self.corrector == "solve":
            return
        r = float(np.max(self.coef) * dtstar)
        lim = STABILITY_LIMIT[self.corrector]
        if r > lim:
            dmax = lim / float(np.max(self.coef))
            name = f"dt={dt:.6g} (dt*={dtstar:.6g})" if dt is not None else f"dt*={dtstar:.6g}"
            raise ValueError(
                f"{name} is invalid for corrector={self.corrector!r}: "
                f"r = max D dt*/dz*^2 = {r:.4g} exceeds the stability limit {lim} "
                f"(dt* <= {dmax:.4g} at this nz); use corrector='solve' (unconditionally stable)")

    def step(self, t1s: float) -> None:
        """Advance from self.tstar to t1s (t* units)."""
        t0s = self.tstar
        dt = t1s - t0s
        raining = self.raining_step(t0s)
        if self.corrector == "solve":
            if self.startup > 0:
                th = self.theta
                tm = t0s + 0.5 * dt
                for ta, tb in ((t0s, tm), (tm, t1s)):
                    b = th + (tb - ta) * self._src_rows(tb, raining)
                    self._dirichlet(b, tb, raining)
                    th = self._implicit(b, tb - ta, raining)
                self.theta = th
                self.startup -= 1
            else:
                f0 = self.rhs(self.theta, t0s, raining)
                b = self.theta + 0.5 * dt * (f0 + self._src_rows(t1s, raining))
                self._dirichlet(b, t1s, raining)
                self.theta = self._implicit(b, 0.5 * dt, raining)
        else:
            f0 = self.rhs(self.theta, t0s, raining)
            w = dt / self.dt_prev if self.dt_prev > 0 else math.inf
            if self.f_prev is None or self.startup > 0 or w > AB2_MAX_RATIO:
                # no usable history (start, surface switch, or a step after a much shorter
                # one, where AB2 would extrapolate f by a factor w/2): Euler predictor (Heun)
                pred = self.theta + dt * f0
            else:
                pred = self.theta + dt * ((1 + 0.5 * w) * f0 - 0.5 * w * self.f_prev)
            self._dirichlet(pred, t1s, raining)
            new = self.theta + 0.5 * dt * (f0 + self.rhs(pred, t1s, raining))
            self._dirichlet(new, t1s, raining)
            if self.corrector == "iterate":
                scale = max(float(np.max(np.abs(new))), 1e-300)
                for _ in range(ITER_MAX):
                    nxt = self.theta + 0.5 * dt * (f0 + self.rhs(new, t1s, raining))
                    self._dirichlet(nxt, t1s, raining)
                    self.iterations += 1
                    diff = float(np.max(np.abs(nxt - new)))
                    new = nxt
                    if diff <= ITER_TOL * scale:
                        break
                else:
                    raise FloatingPointError(
                        f"corrector='iterate' did not converge in {ITER_MAX} iterations at "
                        f"dt*={dt:.4g}; use corrector='solve'")
            self.theta = new
            self.f_prev = f0
            self.startup = 0
        self.theta = self.pb.clip(self.theta)  # saturation bounds (problems.Soil), if any
        self.dt_prev = dt
        self.max_dt = max(self.max_dt, dt)
        self.tstar = t1s
        # the first step after the rain restarts the multistep history (the surface row changes)
        if raining and not self.raining_step(t1s):
            self.f_prev = None
            self.startup = RANNACHER_STEPS if self.corrector == "solve" else 1

    def _src_rows(self, tstar: float, raining: bool) -> np.ndarray | float:
        src = self._source(tstar)
        if np.isscalar(src):
            return 0.0
        out = np.array(src, copy=True)
        out[-1] = 0.0
        if raining:
            out[0] = 0.0
        return out


# ------------------------------------------------------------------------------------------
# backend entry points
# ------------------------------------------------------------------------------------------
def applies(problem) -> str | None:
    """None for every FractalProblem (eq. (2), any D, any noise), else the reason."""
    if not isinstance(problem, FractalProblem):
        return "the ABM scheme integrates the fractal eq. (2) (FractalProblem) only"
    return None


BATCHED = True  # one Core steps every column as one (nz+1, ncol) array


def make_core(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              corrector: str = "solve") -> Core:
    """The stepper core of eq. (2) (see :mod:`hydro.stepper`): ``len(noises)`` forced columns,
    or one unforced column; ``dt`` and ``t_end`` are not needed by the scheme."""
    return Core(problem, zstar, z, corrector, noises)
