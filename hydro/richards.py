"""Method ``"richards"``: the classical mixed-form Richards equation in one soil column.

The equation (:mod:`hydro.richards_problem`; z positive downwards, gravity included)::

    d theta(h)/dt = d/dz [ K(h) (dh/dz - 1) ] + delta(z, t),   q = K (1 - dh/dz) (downwards)

for a :class:`hydro.RichardsProblem` (van Genuchten-Mualem or Gardner soil), ``delta`` the
optional per-column :class:`hydro.Noise` source of the coupled runs (zero by default), taken
as the soil can hold it: a sink (delta < 0) times the effective saturation Se = (theta -
theta_r)/(theta_s - theta_r) at the start of each sub-step, a source times 1 - Se, so the
noise never drives theta out of [theta_r, theta_s] (with a sink of the raw delta on soil near
theta_r no head solves the step and the solver fails) -- the Richards analogue of the fractal
columns' clip to [0, capacity].

Discretisation (plain NumPy, no FE library):

* space: vertex-centred finite volumes on the nodes ``z`` of the shared grid (the output nodes,
  surface z = 0 to bottom z = L): control volumes of width w_j (half cells at both ends), the
  flux through the face between nodes j and j+1 ``q = K_{j+1/2} (1 - (h_{j+1} - h_j)/dz)``
  with the arithmetic mean ``K_{j+1/2} = (K_j + K_{j+1})/2`` (Celia et al. 1990's lumped
  P1 elements are the same scheme). Second order in space.
* time: backward Euler in the *mixed* form: the storage of node j is ``w_j (theta(h_j^{n+1}) -
  theta(h_j^n))``, never ``C(h) (h^{n+1} - h^n)``, so what leaves one volume enters its
  neighbour and the column's water balance closes to the iteration tolerance (Celia, Bouloutas
  & Zarba 1990, Water Resour. Res. 26(7), 1483). First order in time.
* the nonlinear system of each step: Newton's method on that residual (``iteration="newton"``,
  default, the Jacobian with dK/dh) or Celia's modified Picard (``iteration="picard"``: the same
  residual, the Jacobian without the dK/dh terms); each linear system is tridiagonal per column,
  all columns solved as one block-diagonal band (LAPACK ``dgtsv``). Converged when the residual
  of every volume, in water-content units, is below ``tol`` (default 1e-13).
* surface: the rain flux while the soil takes it; a column whose surface head would rise above
  ``ponding_depth`` is switched to the fixed head h(0) = ponding_depth (ponded; the excess runs
  off) and the step redone; a ponded column whose infiltration would exceed the rain switches
  back to the flux (the standard switching of e.g. HYDRUS-1D). Bottom: free drainage
  (q = K(h_N)) or a fixed head.

Time-step control (inside each ``core.step(t1)``: sub-steps, landing exactly on ``t1`` and on
every change of the rain intensity):

* after a converged sub-step of size dt with ``it`` iterations: ``dt_next = 1.25 dt`` if
  ``it <= 4``, ``0.7 dt`` if ``it >= 10``, else ``dt``; then at most ``dt * dtheta_max /
  max|dtheta|`` (the largest change of water content in a sub-step stays near ``dtheta_max``,
  default 0.02), clipped to [dt_min, dt_max]. A sub-step shortened to land on a time keeps the
  previous ``dt_next`` unless it converged with difficulty.
* a sub-step that does not converge within ``max_iter`` iterations (or leaves finite numbers)
  is rejected and retried with ``dt / 4``; below ``dt_min`` the core raises
  :class:`RichardsConvergenceError` naming the time, the column and the step. The state (and
  ``theta``) is only ever replaced by a converged sub-step, so no NaN reaches the particles.
* at the start of a rain period the next sub-step is at most ``dt_init``.
* ``adapt=False``: every sub-step is ``dt_init`` (convergence studies), failures still cut.

Stepper core (:mod:`hydro.stepper`): ``BATCHED = True``: one core holds ``ncol`` base columns
(one per noise, or one unforced column) that share each sub-step (a column that fails cuts the
step of all). Water balance per column, running totals (volume per unit area): rain offered,
infiltrated at the surface, runoff, drained at the bottom, source, storage change, and the
closure error ``storage change - (infiltrated - drained + source)``; in :meth:`Core.stats` and
in :meth:`Core.state` (they survive a checkpoint).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from scipy.linalg.lapack import dgtsv

from .balance import closure
from .errors import StepFailed
from .problems import Noise
from .richards_problem import RichardsProblem

log = logging.getLogger(__name__)

NAME = "richards"
BATCHED = True
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
ITERATIONS = ("newton", "picard")
ITER_EASY = 4  # at most this many iterations (to tol = 1e-13): the next step grows
ITER_HARD = 10  # at least this many: the next step shrinks
GROW, SHRINK, CUT = 1.25, 0.7, 0.25
MAX_SWITCHES = 4  # surface flux <-> ponded switches tried within one sub-step
_SNAP = 1e-12  # relative: rain switches this close to a time are taken as at it
_BALANCE_KEYS = ("offered", "infiltrated", "runoff", "drained", "source", "storage0")


class RichardsConvergenceError(StepFailed):
    """A sub-step of the Richards solver did not converge even at the minimum step (a
    :class:`hydro.StepFailed`, so a ``RuntimeError`` as before).

    ``time``: the start of the failed sub-step (the state is the last converged one, there);
    ``column``: the base column with the largest residual (with noise, the run's column; without,
    the one unforced column every column scales by k)."""

    def __init__(self, message: str, time: float = math.nan, column: int = -1,
                 method: str = NAME):
        super().__init__(message, time, column, method)


def applies(problem: object) -> str | None:
    """None for a :class:`hydro.RichardsProblem`, else the reason."""
    if not isinstance(problem, RichardsProblem):
        return ("the Richards solver solves a hydro.RichardsProblem only "
                f"(got {type(problem).__name__})")
    return None


def _positive(name: str, value: object, allow_inf: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)) and not math.isnan(float(value)) and float(value) > 0 and (
        allow_inf or math.isfinite(float(value)))
    if not ok:
        raise ValueError(f"{name}={value!r} is invalid: {name} must be a "
                         f"{'number' if allow_inf else 'finite number'} > 0")
    return float(value)


class Core:
    """The Richards stepping core for ``ncol`` base columns on the nodes ``z`` (module
    docstring: the scheme and the time-step rule).

    ``theta`` (nz+1, ncol) water content on the nodes, ``h`` the same shape in head,
    ``tstar`` the current time (t* = t here), ``ponded`` (ncol,) the surface state.
    """

    def __init__(self, problem: RichardsProblem, z: np.ndarray,
                 noises: list[Noise] | None = None, *, dt: float, dt_init: float | None = None,
                 dt_min: float | None = None, dt_max: float = math.inf,
                 dtheta_max: float = 0.02, max_iter: int = 25, tol: float = 1e-13,
                 iteration: str = "newton", adapt: bool = True):
        if not isinstance(adapt, (bool, np.bool_)):
            raise ValueError(f"adapt={adapt!r} is invalid: adapt must be True or False")
        self.adapt = bool(adapt)
        if iteration not in ITERATIONS:
            raise ValueError(f"iteration={iteration!r} is invalid: iteration must be one of "
                             f"{list(ITERATIONS)}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
                or max_iter < 1:
            raise ValueError(f"max_iter={max_iter!r} is invalid: max_iter must be an integer "
                             ">= 1")
        self.pb = problem
        self.soil = problem.soil
        self.z = np.asarray(z, dtype=float)
        n = self.z.size
        self.n = n
        dz = np.diff(self.z)
        if n < 3 or np.any(dz <= 0):
            raise ValueError("z is invalid: at least 3 strictly increasing nodes are needed")
        self.dz = dz
        w = np.zeros(n)
        w[:-1] += 0.5 * dz
        w[1:] += 0.5 * dz
        self.w = w
        self.ncol = len(noises) if noises else 1
        if noises:
            from .abm import NoiseBank

            self.noise = NoiseBank(list(noises), self.z, problem.L)
        else:
            self.noise = None
        self.dt_init = _positive("dt_init", dt if dt_init is None else dt_init)
        self.dt_min = _positive("dt_min", 1e-9 * self.dt_init if dt_min is None else dt_min)
        self.dt_max = _positive("dt_max", dt_max, allow_inf=True)
        self.dtheta_max = _positive("dtheta_max", dtheta_max, allow_inf=True)
        if self.dt_min > self.dt_init:
            raise ValueError(f"dt_min={dt_min!r} is invalid: dt_min must be <= dt_init "
                             f"({self.dt_init})")
        self.max_iter = int(max_iter)
        self.tol = _positive("tol", tol)
        self.newton = iteration == "newton"
        self.iteration = iteration
        self.hp = float(problem.ponding_depth)
        self.free = problem.free_drainage
        self.h_bottom = None if self.free else float(problem.bottom)
        self.switch_times = problem.switch_times()
        self.reset()

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: the initial head, empty balance, flux surface."""
        h0 = self.pb.initial_head(self.z)
        if self.h_bottom is not None:
            h0 = h0.copy()
            h0[-1] = self.h_bottom
        self._h = np.tile(h0, (self.ncol, 1))  # (ncol, n): columns contiguous
        self._set_theta()
        self.tstar = 0.0
        self.dt_next = min(self.dt_init, self.dt_max)
        self.ponded = np.zeros(self.ncol, dtype=bool)
        zero = np.zeros(self.ncol)
        self.bal = {k: zero.copy() for k in _BALANCE_KEYS}
        self.bal["storage0"] = self._storage()
        self.counts = {"substeps": 0, "iterations": 0, "rejected": 0, "switches": 0}
        self.dt_smallest = math.inf
        self.dt_largest = 0.0

    def _set_theta(self) -> None:
        self._theta = self.soil.evaluate(self._h, derivatives=False)[0]

    def _storage(self) -> np.ndarray:
        return self._theta @ self.w

    @property
    def theta(self) -> np.ndarray:
        """(nz+1, ncol) water content on the nodes (a view)."""
        return self._theta.T

    @property
    def h(self) -> np.ndarray:
        """(nz+1, ncol) pressure head on the nodes (a view)."""
        return self._h.T

    @property
    def psi(self) -> np.ndarray:
        """(nz+1, ncol) pressure head on the nodes, :attr:`h` (the name every core that has a
        pressure head gives it: :attr:`hydro.Stepper.pressure_head` reads it)."""
        return self._h.T

    @property
    def nodes(self) -> np.ndarray:
        """(ncol, nz+1) the depths of :attr:`psi` (the grid's z in every column; the
        :class:`hydro.contract.PressureHead` member)."""
        return np.broadcast_to(self.z, (self.ncol, self.z.size))

    def state(self) -> dict[str, Any]:
        """Head, time, next step, surface state, balance totals and counters (plain arrays)."""
        s: dict[str, Any] = {"h": self._h.copy(), "tstar": self.tstar, "dt_next": self.dt_next,
                             "ponded": self.ponded.copy(), "dt_smallest": self.dt_smallest,
                             "dt_largest": self.dt_largest}
        for k in _BALANCE_KEYS:
            s[f"balance_{k}"] = self.bal[k].copy()
        for k, v in self.counts.items():
            s[f"count_{k}"] = v
        return s

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state` of a core built with the same arguments (ValueError)."""
        h = np.array(s["h"], dtype=float)
        if h.shape != (self.ncol, self.n):
            raise ValueError(f"state h shape={h.shape} is invalid: expected "
                             f"{(self.ncol, self.n)}")
        self._h = h
        self._set_theta()
        self.tstar = float(s["tstar"])
        self.dt_next = float(s["dt_next"])
        self.ponded = np.array(s["ponded"], dtype=bool).reshape(self.ncol)
        self.dt_smallest = float(s["dt_smallest"])
        self.dt_largest = float(s["dt_largest"])
        for k in _BALANCE_KEYS:
            self.bal[k] = np.array(s[f"balance_{k}"], dtype=float).reshape(self.ncol)
        for k in self.counts:
            self.counts[k] = int(s[f"count_{k}"])

    def balance(self) -> dict[str, np.ndarray]:
        """Per column (ncol,) running totals since t = 0 (volume per unit area): ``offered``
        (rain), ``infiltrated`` (through the surface), ``runoff``, ``drained`` (out at the
        bottom), ``source`` (noise), ``storage_change`` and ``closure`` = storage change -
        (infiltrated - drained + source), with ``closure_relative`` over the largest term
        (:func:`hydro.balance.closure`, as for the other backends)."""
        b = {k: self.bal[k].copy() for k in _BALANCE_KEYS if k != "storage0"}
        b["storage_change"] = self._storage() - self.bal["storage0"]
        b["closure"], b["closure_relative"] = closure(b, b["storage_change"])
        return b

    def stats(self) -> dict[str, Any]:
        """The scheme, the sub-step / iteration / rejection / switch counts, the step range
        and the water balance of column 0 (with the worst relative closure of all)."""
        b = self.balance()
        return {"scheme": "mixed-form Richards, vertex-centred FV, backward Euler, "
                          f"{self.iteration} iteration, adaptive sub-steps",
                **self.counts, "dt_smallest": self.dt_smallest, "dt_largest": self.dt_largest,
                "ponded_columns": int(np.count_nonzero(self.ponded)),
                "balance": {k: float(v[0]) for k, v in b.items()},
                "closure_relative_max": float(np.max(b["closure_relative"]))}

    # --- the discrete equations --------------------------------------------------------------
    def _assemble(self, h: np.ndarray, th_old: np.ndarray, dt: float, r: float,
                  ponded: np.ndarray, src: np.ndarray | None, jac: bool):
        """Residual R (ncol, n) of the backward-Euler step in volume per area, the fluxes
        (q through the faces, the surface and bottom fluxes) and, if ``jac``, the tridiagonal
        Jacobian (lower, diag, upper)."""
        th, k, c, dk = self.soil.evaluate(h, derivatives=jac)
        w, dz = self.w, self.dz
        g = (h[:, 1:] - h[:, :-1]) / dz
        km = 0.5 * (k[:, 1:] + k[:, :-1])
        q = km * (1.0 - g)  # (ncol, n-1) downward flux through each face
        store = w * (th - th_old)
        R = store.copy()
        if src is not None:
            R -= dt * w * src
        R[:, :-1] += dt * q
        R[:, 1:] -= dt * q
        R[:, 0] -= dt * r
        q_bot = k[:, -1] if self.free else None
        if self.free:
            R[:, -1] += dt * k[:, -1]
        out = {"th": th, "q": q, "q_bot": q_bot, "store": store}
        if not jac:
            return R, out, None
        if self.newton:
            a = km / dz + 0.5 * dk[:, :-1] * (1.0 - g)  # dq/dh_j (upper node of the face)
            b = -km / dz + 0.5 * dk[:, 1:] * (1.0 - g)  # dq/dh_{j+1}
        else:
            a = km / dz
            b = -km / dz
        diag = w * c
        diag[:, :-1] += dt * a
        diag[:, 1:] -= dt * b
        if self.free and self.newton:
            diag[:, -1] += dt * dk[:, -1]
        upper = dt * b  # dR_j/dh_{j+1}, (ncol, n-1)
        lower = -dt * a  # dR_{j+1}/dh_j
        # Dirichlet rows: the ponded surface, a fixed-head bottom
        if np.any(ponded):
            R[ponded, 0] = h[ponded, 0] - self.hp
            diag[ponded, 0] = 1.0
            upper[ponded, 0] = 0.0
        if not self.free:
            R[:, -1] = h[:, -1] - self.h_bottom
            diag[:, -1] = 1.0
            lower[:, -1] = 0.0
        return R, out, (lower, diag, upper)

    def _solve(self, lower: np.ndarray, diag: np.ndarray, upper: np.ndarray,
               rhs: np.ndarray) -> np.ndarray | None:
        """Every column's tridiagonal system as one block-diagonal band (LAPACK dgtsv)."""
        ncol, n = diag.shape
        dl = np.zeros((ncol, n))
        du = np.zeros((ncol, n))
        dl[:, :-1] = lower
        du[:, :-1] = upper
        _, _, _, x, info = dgtsv(dl.ravel()[:-1], diag.ravel(), du.ravel()[:-1], rhs.ravel())
        if info != 0:
            return None
        return x.reshape(ncol, n)

    def _dirichlet_mask(self, ponded: np.ndarray) -> np.ndarray:
        m = np.zeros((self.ncol, self.n), dtype=bool)
        m[ponded, 0] = True
        if not self.free:
            m[:, -1] = True
        return m

    def _iterate(self, h: np.ndarray, th_old: np.ndarray, dt: float, r: float,
                 ponded: np.ndarray, src: np.ndarray | None):
        """Newton / modified Picard on one sub-step. Returns (h, out, iterations, residual,
        worst column); ``out`` is None when not converged."""
        h = h.copy()
        h[ponded, 0] = self.hp
        if not self.free:
            h[:, -1] = self.h_bottom
        free_rows = ~self._dirichlet_mask(ponded)
        res_col = np.full(self.ncol, math.inf)
        for it in range(self.max_iter + 1):
            R, out, J = self._assemble(h, th_old, dt, r, ponded, src, jac=it < self.max_iter)
            with np.errstate(invalid="ignore"):
                scaled = np.where(free_rows, np.abs(R) / self.w, 0.0)
                res_col = np.max(scaled, axis=1)
            if not np.all(np.isfinite(res_col)):
                break
            if np.max(res_col) <= self.tol:
                return h, out, it, float(np.max(res_col)), int(np.argmax(res_col))
            if J is None:
                break
            delta = self._solve(*J, -R)
            if delta is None or not np.all(np.isfinite(delta)):
                break
            h = h + delta
        res = np.where(np.isfinite(res_col), res_col, math.inf)
        return h, None, self.max_iter, float(np.max(res)), int(np.argmax(res))

    # --- one sub-step ------------------------------------------------------------------------
    def _substep(self, t0: float, dt: float, r: float) -> tuple[bool, int, float, int]:
        """Try the sub-step (t0, t0 + dt] with rain intensity r; on success update the state.

        Returns (converged, iterations, residual, worst column)."""
        t1 = t0 + dt
        th_old = self._theta
        src = self._bounded_source(self.noise(t1).T, th_old) if self.noise is not None \
            else None
        ponded = self.ponded.copy()
        h = self._h
        iters = 0
        saturated_retry = True
        for _ in range(MAX_SWITCHES + 1):
            h_new, out, it, res, col = self._iterate(h, th_old, dt, r, ponded, src)
            iters += it
            if out is None:
                # a flux surface on a saturated top node: with free drainage and no
                # compressibility the head is undetermined (singular Jacobian) once the whole
                # column saturates; pond those columns (fixed surface head) and retry once
                # (near-saturated: alpha |h(0)| <= 1e-3 at the start, or the failed iterate
                # above the ponding head)
                sat = ~ponded & (r > 0) & ((self.soil.alpha * (self.hp - self._h[:, 0]) <= 1e-3)
                                           | (h_new[:, 0] > self.hp))
                if not (saturated_retry and np.any(sat)):
                    return False, iters, res, col
                saturated_retry = False
                ponded = ponded.copy()
                ponded[sat] = True
                self.counts["switches"] += int(np.count_nonzero(sat))
                h = self._h
                continue
            q_top = self._surface_flux(out, dt, r, ponded, src)
            to_pond = ~ponded & (h_new[:, 0] > self.hp + 1e-12 * (1.0 + abs(self.hp)))
            to_flux = ponded & (q_top > r * (1.0 + 1e-12) + 1e-300)
            if not (np.any(to_pond) or np.any(to_flux)):
                break
            ponded = ponded.copy()
            ponded[to_pond] = True
            ponded[to_flux] = False
            self.counts["switches"] += int(np.count_nonzero(to_pond | to_flux))
            log.debug("richards: t=%g surface of %d column(s) ponded, %d back to flux", t1,
                      np.count_nonzero(to_pond), np.count_nonzero(to_flux))
            h = h_new
        else:
            return False, iters, res, col
        # accept: the balance of the step
        if self.free:
            q_bot = out["q_bot"]
        else:
            # the fixed-head bottom volume's own balance gives the flux out of the column
            s_n = 0.0 if src is None else self.w[-1] * src[:, -1]
            q_bot = out["q"][:, -1] - out["store"][:, -1] / dt + s_n
        self.bal["offered"] += r * dt
        self.bal["infiltrated"] += q_top * dt
        self.bal["runoff"] += (r - q_top) * dt
        self.bal["drained"] += q_bot * dt
        if src is not None:
            self.bal["source"] += dt * (src @ self.w)
        self._h = h_new
        self.ponded = ponded
        self._set_theta()
        self._last_dtheta = float(np.max(np.abs(self._theta - th_old)))
        return True, iters, res, col

    def _bounded_source(self, delta: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The noise source delta as the column can take it: a sink scaled by the effective
        saturation Se = (theta - theta_r)/(theta_s - theta_r) of the sub-step's start, a
        source by 1 - Se (module docstring). Without it a sink on soil near theta_r asks for
        water that is not there (no head solves the step: h -> -inf) and a source on saturated
        soil for storage that is not there."""
        soil = self.soil
        se = np.clip((theta - soil.theta_r) / (soil.theta_s - soil.theta_r), 0.0, 1.0)
        return np.where(delta < 0.0, delta * se, delta * (1.0 - se))

    def _surface_flux(self, out: dict, dt: float, r: float, ponded: np.ndarray,
                      src: np.ndarray | None) -> np.ndarray:
        """The infiltration of each column: r where the flux holds, else from the surface
        volume's balance (so that volume's residual is zero by construction)."""
        q_top = np.full(self.ncol, r)
        if np.any(ponded):
            qt = out["store"][:, 0] / dt + out["q"][:, 0]
            if src is not None:
                qt = qt - self.w[0] * src[:, 0]
            q_top[ponded] = qt[ponded]
        return q_top

    def _next_switch(self, t: float) -> float:
        # a switch within round-off of t counts as passed (no sliver sub-step onto it)
        later = self.switch_times[self.switch_times > t + _SNAP * (1.0 + abs(t))]
        return float(later[0]) if later.size else math.inf

    def step(self, t1s: float) -> None:
        """Advance every column from ``tstar`` to ``t1s`` in adaptive backward-Euler sub-steps
        (module docstring); raises :class:`RichardsConvergenceError` (state unchanged since
        the last converged sub-step) when a sub-step fails at ``dt_min``."""
        target = float(t1s)
        while self.tstar < target:
            t0 = self.tstar
            land = min(target, self._next_switch(t0))
            left = land - t0
            dt = min(self.dt_next, left)
            if left <= 1.2 * dt:  # land (stretching the step by up to 20 %)
                dt = left
            elif left < 2.0 * dt:  # no sliver before a landing: two halves instead
                dt = 0.5 * left
            clipped = dt < self.dt_next
            r = self.pb.intensity(t0 + _SNAP * (1.0 + abs(t0)))
            ok, it, res, col = self._substep(t0, dt, r)
            self.counts["iterations"] += it
            if not ok:
                self.counts["rejected"] += 1
                self.dt_next = CUT * dt
                log.debug("richards: sub-step t=%g dt=%g rejected (residual %.3g, column %d)",
                          t0, dt, res, col)
                if self.dt_next < self.dt_min:
                    raise RichardsConvergenceError(
                        f"richards: no convergence at t={t0:.10g} in base column {col} "
                        f"(ponded={bool(self.ponded[col])}): the sub-step was cut to "
                        f"dt={dt:.4g} and dt/4 is below dt_min={self.dt_min:.4g}; "
                        f"residual {res:.3g} > tol={self.tol:.3g} after max_iter="
                        f"{self.max_iter} iterations. theta is left at t={t0:.10g} (last "
                        "converged state); try a smaller dt_min, a larger max_iter or "
                        "iteration='picard'", time=t0, column=col)
                continue
            self.counts["substeps"] += 1
            self.dt_smallest = min(self.dt_smallest, dt)
            self.dt_largest = max(self.dt_largest, dt)
            self.tstar = land if dt == land - t0 else t0 + dt
            if it <= ITER_EASY:
                grow = GROW
            elif it >= ITER_HARD:
                grow = SHRINK
            else:
                grow = 1.0
            if clipped and grow >= 1.0:
                nxt = self.dt_next
            else:
                nxt = dt * grow
            if self._last_dtheta > 0:  # the rate of change of theta caps the next step
                nxt = min(nxt, dt * self.dtheta_max / self._last_dtheta)
            nxt = min(max(nxt, self.dt_min), self.dt_max)
            if not self.adapt:  # fixed sub-steps (convergence studies): back to dt_init
                nxt = min(self.dt_init, self.dt_max)
            if self.tstar == land and np.any(
                    np.abs(self.switch_times - land) <= _SNAP * (1.0 + abs(land))):
                nxt = min(nxt, self.dt_init)  # a new rain period: start carefully
            self.dt_next = nxt


def make_core(problem: RichardsProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              **options) -> Core:
    """The stepper core of the mixed-form Richards equation (see :mod:`hydro.stepper`; here
    z* = z and t* = t): d theta(h)/dt = d/dz [K(h) (dh/dz - 1)] + delta on the nodes ``z``.

    ``dt`` is the driver's nominal step (the first sub-step unless ``dt_init=``); ``options``:
    ``dt_init``, ``dt_min`` (default 1e-9 dt_init), ``dt_max`` (inf), ``dtheta_max`` (0.02),
    ``max_iter`` (25), ``tol`` (1e-13, in water content), ``iteration`` ("newton" or
    "picard"), ``adapt`` (True; False: every sub-step is dt_init unless a failure cuts it).
    Raises ValueError naming an invalid option or problem.
    """
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    known = {"dt_init", "dt_min", "dt_max", "dtheta_max", "max_iter", "tol", "iteration",
             "adapt"}
    bad = sorted(set(options) - known)
    if bad:
        raise ValueError(f"options={bad!r} are invalid: the richards backend accepts "
                         f"{sorted(known)}")
    if noises is not None and (not isinstance(noises, (list, tuple)) or not noises
                               or not all(isinstance(n, Noise) for n in noises)):
        raise ValueError(f"noises={noises!r} is invalid: noises must be None or a non-empty "
                         "list of hydro.Noise")
    return Core(problem, z, list(noises) if noises else None, dt=dt, **options)
