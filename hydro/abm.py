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

from .balance import ROW as _ROW
from .balance import TERMS, Balance, trapezoid_weights
from .errors import StepFailed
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


class ABMStepFailed(StepFailed, FloatingPointError):
    """A step of the ABM core failed (the corrector did not converge, or a tridiagonal solve
    failed): a :class:`hydro.StepFailed`, and a ``FloatingPointError`` as it was before."""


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
        self.flux = problem.flux_surface
        self.cap = problem.capacity
        self._bounded = problem.bounded  # pb.clip does something (a finite saturation)
        self.w = trapezoid_weights(self.zstar)  # the balance's storage weights (z*)
        self.w_phys = trapezoid_weights(self.z)  # the same integral in physical depth
        # the balance's face diffusivities (rows 1, nz-1) and end weights (rows 0, nz)
        self._face_D = np.array([[self.Dn[1]], [self.Dn[-2]]])
        self._w_ends = np.array([[self.w[0]], [self.w[-1]]])
        self._face_one = (float(self.Dn[1]), float(self.Dn[-2]))  # the same, Python floats
        self._w_one = (float(self.w[0]), float(self.w[-1]))
        self._coef_in = self.coef[1:-1, None]  # D_j / h^2 of the interior rows
        self._qbar = 0.0  # the flux surface's flux of the stage being stepped
        self._lu: dict[tuple, tuple] = {}
        self.reset()

    # --- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        self.theta = np.zeros((self.n, self.ncol))
        self.theta[-1] = self.pb.bottom(0.0)
        self._src_cache: dict[float, np.ndarray] = {}  # delta at the last two times
        self.tstar = 0.0
        self.f_prev: np.ndarray | None = None
        self.dt_prev = 0.0
        self.startup = RANNACHER_STEPS
        self.iterations = 0
        self.max_dt = 0.0
        self.ponded = np.zeros(self.ncol, dtype=bool)  # flux surface held at saturation
        self.switches = 0
        self.bal = Balance(self.w, self.theta)
        self.storage_phys0 = self.w_phys @ self.theta

    def balance(self) -> dict[str, np.ndarray]:
        """The running water balance of every column (hydro.balance.REPORTED, in z* and t*)
        with ``storage_physical_change`` (of the integral of theta dz) and
        ``physical_departure`` (its difference from ``storage_change``)."""
        b = self.bal.report(self.theta)
        b["storage_physical_change"] = self.w_phys @ self.theta - self.storage_phys0
        b["physical_departure"] = b["storage_physical_change"] - b["storage_change"]
        return b

    def stats(self) -> dict:
        """The corrector, its fixed-point iterations, r = max D dt*/dz*^2 of the longest
        step taken, the surface condition (ponded columns, switches) and the worst relative
        closure of the water balance."""
        b = self.bal.report(self.theta)
        return {"corrector": self.corrector, "iterations": self.iterations,
                "r": float(np.max(self.coef) * self.max_dt),
                "surface": self.pb.surface_condition,
                "ponded_columns": int(np.count_nonzero(self.ponded)),
                "switches": self.switches,
                "closure_relative_max": float(np.max(b["closure_relative"]))}

    def state(self) -> dict:
        return {"theta": self.theta.copy(), "tstar": self.tstar,
                "f_prev": (np.zeros((0, self.ncol)) if self.f_prev is None
                           else self.f_prev.copy()),
                "dt_prev": self.dt_prev, "startup": self.startup,
                "iterations": self.iterations, "ponded": self.ponded.astype(np.int8),
                "switches": self.switches, "storage_phys0": self.storage_phys0.copy(),
                **self.bal.state()}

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
        if "ponded" not in s:
            raise ValueError("state is invalid: it lacks 'ponded' (the surface state; a "
                             "checkpoint of another version?)")
        self.ponded = np.array(s["ponded"], dtype=bool).reshape(self.ncol)
        self.switches = int(s["switches"])
        self.storage_phys0 = np.array(s["storage_phys0"], dtype=float).reshape(self.ncol)
        self.bal.load_state(s)

    # --- the semi-discrete operator ----------------------------------------------------------
    def _time(self, tstar: float) -> float:
        return tstar ** (1.0 / self.p)

    def _source(self, tstar: float) -> np.ndarray | float:
        if self.noise is None:
            return 0.0
        cache = self._src_cache
        val = cache.get(tstar)
        if val is None:
            # a step reads delta at its two ends, the water balance too: keep both
            if len(cache) >= 2:
                del cache[next(iter(cache))]
            val = cache[tstar] = self.noise(self._time(tstar))
        return val

    def _apply(self, theta: np.ndarray, raining: bool) -> np.ndarray:
        """A theta: central differences, zero rows for the Dirichlet nodes (the surface row
        is Dirichlet if ``raining``: the value surface, or a ponded flux surface)."""
        out = np.zeros_like(theta)  # theta's memory order: the balance's wA @ theta sums in it
        lap = theta[:-2] - 2 * theta[1:-1]
        lap += theta[2:]
        np.multiply(self._coef_in, lap, out=out[1:-1])
        if not raining:
            out[0] = 2 * self.coef[0] * (theta[1] - theta[0])
        return out

    def rhs(self, theta: np.ndarray, tstar: float, raining: bool,
            cols=slice(None)) -> np.ndarray:
        """f(t*, theta) = A theta + delta, eq. (2) semi-discretised (0 on Dirichlet rows), for
        the columns ``cols``; on a flux surface row 0 adds the current flux 2 q / h."""
        f = self._apply(theta, raining)
        src = self._source(tstar)
        if not np.isscalar(src):
            first = 0 if not raining else 1
            f[first:-1] += src[first:-1, cols]
        if self._qbar != 0.0 and not raining:
            f[0] += 2.0 * self._qbar / self.h
        return f

    def _dirichlet(self, theta: np.ndarray, tstar: float, raining: bool) -> None:
        t = self._time(tstar)
        theta[-1] = self.pb.bottom(t)
        if raining:
            # the value surface min(R(t), capacity), or a ponded flux surface at capacity
            theta[0] = self.cap if self.flux else self.pb.surface(t)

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
                raise ABMStepFailed(f"tridiagonal solve failed (info={info})", method="abm")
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

    def _set_flux(self, ta: float, tb: float, top: bool) -> float:
        """The flux surface's flux for the stage (ta*, tb*]: the exact mean dR/dt* over it
        (:meth:`hydro.problems.FractalProblem.surface_flux_mean`), 0 on a Dirichlet row."""
        q = 0.0
        if self.flux and not top:
            q = self.pb.surface_flux_mean(self._time(ta), self._time(tb), ta, tb)
        self._qbar = q
        return q

    def _try(self, theta: np.ndarray, t0s: float, t1s: float, top: bool, cols,
             startup: int, f_prev: np.ndarray | None):
        """One step of the columns ``cols`` from ``theta`` (their (nz+1, m) block), the surface
        row Dirichlet if ``top`` else flux / no-flux. Changes no state but the iteration count.

        Returns (theta at t1*, the stages [(dt*, theta the operator saw, sum_j w_j delta_j,
        flux)]
        the water balance integrates, f0 for the AB2 history or None, startup left).
        """
        dt = t1s - t0s
        stages = []
        f0 = None
        if self.corrector == "solve":
            if startup > 0:
                th = theta
                tm = t0s + 0.5 * dt
                for ta, tb in ((t0s, tm), (tm, t1s)):
                    q = self._set_flux(ta, tb, top)
                    b = th + (tb - ta) * self._src_rows(tb, top, cols)
                    self._dirichlet(b, tb, top)
                    th = self._implicit(b, tb - ta, top)
                    stages.append((tb - ta, th, self._noise_sum(tb, top, cols), q))
                new = th
                startup -= 1
            else:
                q = self._set_flux(t0s, t1s, top)
                # b = theta + 0.5 dt (f0 + src) and thb = 0.5 (theta + new), in place
                b = self.rhs(theta, t0s, top, cols)
                b += self._src_rows(t1s, top, cols)
                b *= 0.5 * dt
                np.add(theta, b, out=b)
                self._dirichlet(b, t1s, top)
                new = self._implicit(b, 0.5 * dt, top)
                thb = theta + new
                thb *= 0.5
                stages.append((dt, thb, self._noise_mean(t0s, t1s, top, cols), q))
        else:
            q = self._set_flux(t0s, t1s, top)
            f0 = self.rhs(theta, t0s, top, cols)
            w = dt / self.dt_prev if self.dt_prev > 0 else math.inf
            if f_prev is None or startup > 0 or w > AB2_MAX_RATIO:
                # no usable history (start, surface switch, or a step after a much shorter
                # one, where AB2 would extrapolate f by a factor w/2): Euler predictor (Heun)
                pred = theta + dt * f0
            else:
                pred = theta + dt * ((1 + 0.5 * w) * f0 - 0.5 * w * f_prev)
            self._dirichlet(pred, t1s, top)
            seen = pred
            new = theta + 0.5 * dt * (f0 + self.rhs(pred, t1s, top, cols))
            self._dirichlet(new, t1s, top)
            if self.corrector == "iterate":
                scale = max(float(np.max(np.abs(new))), 1e-300)
                for _ in range(ITER_MAX):
                    seen = new
                    nxt = theta + 0.5 * dt * (f0 + self.rhs(new, t1s, top, cols))
                    self._dirichlet(nxt, t1s, top)
                    self.iterations += 1
                    diff = float(np.max(np.abs(nxt - new)))
                    new = nxt
                    if diff <= ITER_TOL * scale:
                        break
                else:
                    raise ABMStepFailed(
                        f"corrector='iterate' did not converge in {ITER_MAX} iterations at "
                        f"dt*={dt:.4g}; use corrector='solve'", time=t0s, method="abm")
            stages.append((dt, 0.5 * (theta + seen), self._noise_mean(t0s, t1s, top, cols), q))
            startup = 0
        return new, stages, f0, startup

    def _weighted_rows(self, top: bool) -> np.ndarray:
        """w^T A of the surface row kind (``top``: Dirichlet): sum_j w_j (A theta)_j =
        (w^T A) theta, one product per stage for the water balance."""
        cache = self.__dict__.setdefault("_wA", {})
        if top not in cache:
            cache[top] = self.w @ self._apply(np.eye(self.n), top)
        return cache[top]

    def _amounts(self, old: np.ndarray, new: np.ndarray, stages: list, top: bool,
                 offered: float) -> np.ndarray:
        """The water balance of one step of a block of columns (hydro.balance.TERMS, in
        their order, as rows of a (len(TERMS), m) array; ``clipped`` 0), from the scheme's
        own stages: eq. (2) in z*, t*. The surface and bottom face fluxes are the ones rows 1
        and nz-1 see; a Dirichlet node's own half cell is balanced by its face flux (the
        reaction flux).

        Few numpy calls on the small block: the two face fluxes of a stage are one (2, m)
        difference of rows (0, nz-1) and (1, nz), the two end storages one (2, m) product;
        each term is computed as ``sum_stages`` of the same products as a term-by-term
        evaluation would, so the totals are the same bits."""
        if old.shape[1] == 1:
            return self._amounts_one(old, new, stages, top, offered)
        return self._amounts_block(old, new, stages, top, offered)

    def _amounts_block(self, old: np.ndarray, new: np.ndarray, stages: list, top: bool,
                       offered: float) -> np.ndarray:
        """:meth:`_amounts` of a block of columns in numpy rows."""
        n, h = self.n, self.h
        wA = self._weighted_rows(top)
        transport = faces = noise = None
        flux_in = 0.0
        for dts, thb, src, q in stages:
            tr = dts * (wA @ thb)
            # rows (0, n-2) less rows (1, n-1): (theta_0 - theta_1, theta_{nz-1} - theta_nz)
            fc = (dts * self._face_D) * (thb[0:n - 1:n - 2] - thb[1::n - 2]) / h
            if transport is None:
                transport, faces = tr, fc
            else:
                transport = transport + tr
                faces = faces + fc
            if src is not None:
                noise = dts * src if noise is None else noise + dts * src
            flux_in += dts * q
        ftop, fbot = faces
        ends = self._w_ends * (new[0:n:n - 1] - old[0:n:n - 1])  # w_0 dth_0, w_nz dth_nz
        out = np.zeros((len(TERMS), old.shape[1]))
        inf, nc = out[_ROW["infiltrated"]], out[_ROW["nonconservative"]]
        if top:
            np.add(ends[0], ftop, out=inf)
            np.subtract(transport, ftop, out=nc)
            nc += fbot
        else:
            inf[:] = flux_in
            np.add(transport, fbot, out=nc)
        np.subtract(fbot, ends[1], out=out[_ROW["drained"]])
        if noise is not None:
            out[_ROW["source"]] = noise
        if self.flux:
            out[_ROW["offered"]] = offered
            if top:
                np.subtract(offered, inf, out=out[_ROW["runoff"]])
        else:
            out[_ROW["offered"]] = inf  # the value surface takes what its value draws
        return out

    def _amounts_one(self, old: np.ndarray, new: np.ndarray, stages: list, top: bool,
                     offered: float) -> np.ndarray:
        """:meth:`_amounts` of one column (the unforced column of a scene): the same
        operations in Python floats (IEEE double like numpy's), the storage integral of each
        stage still numpy's ``wA @ theta``, so the same bits at a fraction of the calls."""
        n, h = self.n, self.h
        wA = self._weighted_rows(top)
        d1, dm = self._face_one
        transport = ftop = fbot = noise = None
        flux_in = 0.0
        for dts, thb, src, q in stages:
            tr = dts * (wA @ thb).item()
            t0, t1 = thb[0:2, 0].tolist()
            tm, tn = thb[n - 2:, 0].tolist()
            ft = dts * d1 * (t0 - t1) / h
            fb = dts * dm * (tm - tn) / h
            if transport is None:
                transport, ftop, fbot = tr, ft, fb
            else:
                transport, ftop, fbot = transport + tr, ftop + ft, fbot + fb
            if src is not None:
                ns = dts * src.item()
                noise = ns if noise is None else noise + ns
            flux_in += dts * q
        n0, nn = new[0:n:n - 1, 0].tolist()
        o0, on = old[0:n:n - 1, 0].tolist()
        w0, wn = self._w_one
        if top:
            infiltrated = w0 * (n0 - o0) + ftop
            nonconservative = transport - ftop + fbot
        else:
            infiltrated = flux_in
            nonconservative = transport + fbot
        drained = fbot - wn * (nn - on)
        runoff = 0.0
        if self.flux:
            if top:
                runoff = offered - infiltrated
        else:
            offered = infiltrated  # the value surface takes what its value draws
        row = [0.0] * len(TERMS)
        row[_ROW["offered"]], row[_ROW["infiltrated"]] = offered, infiltrated
        row[_ROW["runoff"]], row[_ROW["drained"]] = runoff, drained
        row[_ROW["source"]] = 0.0 if noise is None else noise
        row[_ROW["nonconservative"]] = nonconservative
        return np.array(row)[:, None]

    def step(self, t1s: float) -> None:
        """Advance from self.tstar to t1s (t* units)."""
        t0s = self.tstar
        dt = t1s - t0s
        raining = self.raining_step(t0s)
        old = self.theta
        offered = 0.0
        if self.flux and raining:
            offered = self.pb.cumulative_rain(self._time(t1s)) - \
                self.pb.cumulative_rain(self._time(t0s))
        switched = False
        if not (self.flux and raining):
            top = raining and not self.flux
            new, stages, f0, startup = self._try(old, t0s, t1s, top, slice(None),
                                                 self.startup, self.f_prev)
            self.bal.add_rows(self._amounts(old, new, stages, top, offered))
        else:
            new, f0, startup, switched = self._flux_step(old, t0s, t1s, offered)
        clipped = self.pb.clip(new) if self._bounded else new  # saturation bounds, if any
        if clipped is not new:
            self.bal.add({"clipped": self.w @ (clipped - new)})
        self.theta = clipped
        if self.corrector != "solve":
            self.f_prev = f0
        self.startup = startup
        self.dt_prev = dt
        self.max_dt = max(self.max_dt, dt)
        self.tstar = t1s
        # the first step after the rain restarts the multistep history (the surface row changes)
        if (raining and not self.raining_step(t1s)) or switched:
            self.f_prev = None
            self.startup = RANNACHER_STEPS if self.corrector == "solve" else 1
        if raining and not self.raining_step(t1s):
            self.ponded[:] = False

    def _flux_step(self, old: np.ndarray, t0s: float, t1s: float, offered: float):
        """A raining step of the flux surface with ponding: each column steps with the rain
        flux, or held at saturation (ponded) where it cannot take it; a flux column whose
        surface would pass saturation is redone ponded, a ponded column that would take more
        than the rain is redone with the flux (kept ponded if that again passes saturation).
        Returns (theta at t1*, f0 of every column or None, startup left, any switch)."""
        cap = self.cap
        new = np.empty_like(old)
        f0_all = None if self.corrector == "solve" else np.empty_like(old)
        startup_left = self.startup
        ponded = self.ponded.copy()
        results = {}
        for mode in (False, True):
            cols = np.flatnonzero(ponded == mode)
            if cols.size:
                results[mode] = self._try_cols(old, t0s, t1s, mode, cols, offered)
        to_pond = to_flux = np.zeros(0, dtype=np.intp)
        if False in results:
            cols, th, _, _, _ = results[False]
            to_pond = cols[th[0] > cap * (1.0 + 1e-12)]
        if True in results:
            cols, _, am, _, _ = results[True]
            to_flux = cols[am[_ROW["infiltrated"]] > offered * (1.0 + 1e-12) + 1e-300]
        redo = {}
        if to_pond.size:
            redo[True] = self._try_cols(old, t0s, t1s, True, to_pond, offered)
        if to_flux.size:
            cols, th, am, f0, su = self._try_cols(old, t0s, t1s, False, to_flux, offered)
            ok = th[0] <= cap * (1.0 + 1e-12)
            if np.any(ok):
                redo[False] = (cols[ok], th[:, ok], am[:, ok],
                               None if f0 is None else f0[:, ok], su)
        for mode, block in list(results.items()) + list(redo.items()):
            cols, th, am, f0, su = block
            new[:, cols] = th
            if f0_all is not None:
                f0_all[:, cols] = f0
            startup_left = su
            ponded[cols] = mode
        # the kept results' amounts: a redone column counts only its redo
        done = np.zeros(self.ncol, dtype=bool)
        for cols, _, am, _, _ in list(redo.values()) + list(results.values()):
            keep = ~done[cols]
            self.bal.add_rows(am[:, keep], cols[keep])
            done[cols] = True
        switched = bool(np.any(ponded != self.ponded))
        self.switches += int(np.count_nonzero(ponded != self.ponded))
        if switched:
            log.debug("abm: t*=%g surface of %d column(s) ponded, %d back to flux", t1s,
                      np.count_nonzero(ponded & ~self.ponded),
                      np.count_nonzero(~ponded & self.ponded))
        self.ponded = ponded
        return new, f0_all, startup_left, switched

    def _try_cols(self, old, t0s, t1s, top, cols, offered):
        """:meth:`_try` of the columns ``cols`` and its balance amounts."""
        f_prev = None if self.f_prev is None else self.f_prev[:, cols]
        th, stages, f0, su = self._try(old[:, cols], t0s, t1s, top, cols, self.startup, f_prev)
        return cols, th, self._amounts(old[:, cols], th, stages, top, offered), f0, su

    def _noise_rows(self, tstar: float, top: bool, cols) -> np.ndarray | None:
        """delta on the unknown rows (0 on the Dirichlet rows) of ``cols``, or None."""
        if self.noise is None:
            return None
        src = self._source(tstar)
        if np.isscalar(src):
            return None
        out = np.array(src[:, cols], copy=True)
        out[-1] = 0.0
        if top:
            out[0] = 0.0
        return out

    def _noise_sum(self, tstar: float, top: bool, cols) -> np.ndarray | None:
        """sum_j w_j delta_j over the unknown rows of ``cols`` (the noise the step adds to
        the storage, per unit t*), or None without noise."""
        if self.noise is None:
            return None
        src = self._source(tstar)
        if np.isscalar(src):
            return None
        wf = self._free_weights(top)
        return wf @ src[:, cols]

    def _noise_mean(self, t0s: float, t1s: float, top: bool, cols) -> np.ndarray | None:
        """The trapezoid mean of :meth:`_noise_sum` over a step (what the corrector uses)."""
        if self.noise is None:
            return None
        a = self._noise_sum(t0s, top, cols)
        if a is None:
            return None
        return 0.5 * (a + self._noise_sum(t1s, top, cols))

    def _free_weights(self, top: bool) -> np.ndarray:
        """The storage weights of the unknown rows (0 on the Dirichlet rows)."""
        cache = self.__dict__.setdefault("_wfree", {})
        if top not in cache:
            wf = self.w.copy()
            wf[-1] = 0.0
            if top:
                wf[0] = 0.0
            cache[top] = wf
        return cache[top]

    def _src_rows(self, tstar: float, top: bool, cols=slice(None)) -> np.ndarray | float:
        """The source rows of the implicit solve: delta (0 on the Dirichlet rows), and the
        surface flux 2 q / h on row 0 of the flux surface (ghost node theta_-1 = theta_1 +
        2 h q / D_0: -D_0 d theta/dz* = q)."""
        out = self._noise_rows(tstar, top, cols)
        if self._qbar != 0.0:
            if out is None:
                n = self.ncol if isinstance(cols, slice) else len(cols)
                out = np.zeros((self.n, n))
            out[0] += 2.0 * self._qbar / self.h
        return 0.0 if out is None else out


# ------------------------------------------------------------------------------------------
# backend entry points
# ------------------------------------------------------------------------------------------
def applies(problem) -> str | None:
    """None for every FractalProblem (eq. (2), any D, any noise), else the reason."""
    if not isinstance(problem, FractalProblem):
        return "the ABM scheme integrates the fractal eq. (2) (FractalProblem) only"
    return None


BATCHED = True  # one Core steps every column as one (nz+1, ncol) array
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = True  # the flux surface with ponding (surface_condition="flux")


def make_core(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              corrector: str = "solve") -> Core:
    """The stepper core of eq. (2) (see :mod:`hydro.stepper`): ``len(noises)`` forced columns,
    or one unforced column; ``dt`` and ``t_end`` are not needed by the scheme."""
    return Core(problem, zstar, z, corrector, noises)
