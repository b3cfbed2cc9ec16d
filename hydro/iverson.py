"""Method ``"iverson"``: the saturated transient pressure head of Iverson (2000), linearized, as
TRIGRS 2.1 computes it (Baum et al. 2008, eqs. 3-7; 2010; corrections Baum & Godt 2013), for
the columns of a :class:`hydro.SlopeProblem`. SI units: depths Z [m] vertical below the
ground surface, times [s], pressure heads psi [m of water].

Derivation. Below a water table at depth d the steady background infiltration Iz gives the
head ``psi0 = beta (Z - d)`` (:attr:`hydro.SlopeProblem.beta`). Rain adds the transient head
psi1 of the linear diffusion (Iverson's long-time/thin-soil limit, slope-normal flow written in
the vertical depth Z = z / cos(delta))::

    d psi1/dt = D1 d^2 psi1/dZ^2,   D1 = D0 / cos^2(delta),
    -d psi1/dZ (0, t) = I(t)/Ks,    psi1(Z, 0) = 0,
    psi1 bounded as Z -> inf ("infinite")  or  d psi1/dZ (Z_max, t) = 0 ("finite").

(Iverson 2000 prints D-hat = 4 D0 cos^2(delta); TRIGRS computes with 4 D0 / cos^2(delta),
the corrected form noted by Baum et al. 2008, which is the D1 above.) The response to a unit
flux ratio switched on at t = 0 is (Carslaw & Jaeger 1959, 2.9(7) and 3.8(4); x = Z_max - Z
the height above the base)::

    u(Z, t) = 2 sqrt(D1 t) ierfc(Z / (2 sqrt(D1 t)))                               infinite
    u(Z, t) = 2 sqrt(D1 t) sum_m [ierfc(((2m-1) Z_max - x) / (2 sqrt(D1 t)))
                                  + ierfc(((2m-1) Z_max + x) / (2 sqrt(D1 t)))]     finite, early
            = D1 t / Z_max + (3 x^2 - Z_max^2) / (6 Z_max)
              - (2 Z_max / pi^2) sum_m ((-1)^m / m^2) exp(-m^2 pi^2 D1 t / Z_max^2)
                                     cos(m pi x / Z_max)                             finite, late

with ierfc(x) = exp(-x^2)/sqrt(pi) - x erfc(x) (u(0, t) = 2 sqrt(D1 t / pi)); the finite
forms are the same function, each summed to round-off: by images while D1 t / Z_max^2 <= 0.15
(``MODES_FROM``) and by Fourier modes after (TRIGRS switches at 5, ``LATE_TIME``, which
decides only its kept steady term below). Rain periods superpose (Iverson eq. 27)::

    psi1 = sum_n (I_n / Ks) [u(Z, t - t_n) H(t - t_n) - u(Z, t - t_{n+1}) H(t - t_{n+1})]

and the head is ``psi = min(beta (Z - d) + psi1, beta Z)``: the beta line of a water table at
the ground surface caps it (Iverson 2000, sec. 5; TRIGRS's ``bline``). Where the background
flux is upward (Iz < 0) TRIGRS moves the water table to the deepest node with psi < 0 and
redraws the heads below it (``newdep``), node by node: :func:`upward_seepage`.

TRIGRS's finite-depth Fourier branch keeps the time-independent term (3 x^2 - Z_max^2)/(6
Z_max) of every rain period it sums by modes, also of the periods that have ended (its
``riksum`` adds I_n/Ks times that term for each such period and never subtracts it), so after a
period ends its steady-flux profile stays; ``trigrs_quirks=True`` adds that term as TRIGRS does
(:func:`transient_head`). The exact solution is the default.

Stepper core (:mod:`hydro.stepper`): ``BATCHED`` (every cell a column of one core) and
``EXACT`` (a step to any time evaluates the series there). Column i's nodes are
:meth:`hydro.SlopeProblem.nodes` (``zmin + j (z_max_i - zmin)/nz``; the driver's uniform nodes
in [0, L] when every cell has z_max = L and zmin = 0). ``theta`` is theta_s (TRIGRS's saturated
model reports no other water content) and ``psi`` the pressure head, both (nz+1, ncell).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.special import erfc

from .slope_problem import SlopeProblem

NAME = "iverson"
BATCHED = True
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
EXACT = True
LATE_TIME = 5.0  # TRIGRS's switch to Fourier modes (D1 t / Z_max^2), for its kept steady term
MODES_FROM = 0.15  # D1 t / Z_max^2 above which unit_response sums by modes (fewer, cheaper terms)
_SQRT_PI = math.sqrt(math.pi)


def ierfc(x: np.ndarray) -> np.ndarray:
    """The integrated complementary error function, ierfc(x) = exp(-x^2)/sqrt(pi) - x erfc(x)
    (Carslaw & Jaeger 1959, appendix II)."""
    x = np.asarray(x, dtype=float)
    return np.exp(-x * x) / _SQRT_PI - x * erfc(x)


def unit_response(Z: np.ndarray, s: float, D1: np.ndarray, z_max: np.ndarray | None = None,
                  form: str | None = None) -> np.ndarray:
    """u(Z, s) [m]: the transient head at depths ``Z`` (ncell, nz) a time ``s`` [s] after a
    unit flux ratio I/Ks = 1 was switched on (module docstring), for diffusivities ``D1``
    (ncell,) [m^2/s]; ``z_max`` (ncell,) the impermeable base (None: infinite depth). Zero for
    s <= 0. ``form`` (finite base): ``"images"`` or ``"modes"`` forces one series (both sum
    the same function to round-off; None: per cell images while D1 s / z_max^2 <=
    MODES_FROM, modes after: from there the modes need fewer terms, each an exp per cell and
    a cosine recurrence per node, where each image term costs an exp and an erfc per
    node)."""
    Z = np.asarray(Z, dtype=float)
    if not s > 0:
        return np.zeros(Z.shape)
    D1 = np.asarray(D1, dtype=float)[:, None]
    w = 2.0 * np.sqrt(D1 * s)  # (ncell, 1)
    if z_max is None:
        return w * ierfc(Z / w)
    L = np.asarray(z_max, dtype=float)[:, None]
    x = L - Z
    tau = (D1 * s) / (L * L)  # (ncell, 1)
    out = np.empty(np.broadcast_shapes(Z.shape, tau.shape))
    if form not in (None, "images", "modes"):
        raise ValueError(f"form={form!r} is invalid: form must be None, 'images' or 'modes'")
    lt = tau > MODES_FROM if form is None else np.full(tau.shape, form == "modes")
    late = np.broadcast_to(lt, out.shape)
    early = ~late
    if np.any(early):
        e = np.any(early, axis=1)
        tau_e, w_e, L_e, x_e = tau[e], w[e], L[e], x[e]
        # term m decays like exp(-((m-1)/sqrt(tau))^2): 6.5 sqrt(tau) + 2 terms reach 1e-18
        terms = int(math.ceil(6.5 * math.sqrt(float(np.max(tau_e))))) + 2
        acc = np.zeros(x_e.shape)
        for m in range(1, terms + 1):
            acc += ierfc(((2 * m - 1) * L_e - x_e) / w_e) + ierfc(((2 * m - 1) * L_e + x_e)
                                                                  / w_e)
        out[e] = w_e * acc
    if np.any(late):
        g = np.any(late, axis=1)
        tau_l, L_l, x_l = tau[g], L[g], x[g]
        terms = int(math.ceil(2.0 / math.sqrt(float(np.min(tau_l))))) + 1
        acc = np.zeros(x_l.shape)
        # cos(m a) by the recurrence c_m = 2 cos(a) c_{m-1} - c_{m-2} (Chebyshev)
        c1 = np.cos(math.pi * x_l / L_l)
        two_c1 = 2.0 * c1
        c_prev, c_m = np.ones(c1.shape), c1
        for m in range(1, terms + 1):
            if m > 1:
                c_prev, c_m = c_m, two_c1 * c_m - c_prev
            acc += (((-1.0) ** m / (m * m)) * np.exp(-(m * m * math.pi ** 2) * tau_l)) * c_m
        out[g] = (L_l * tau_l + (3.0 * x_l ** 2 - L_l ** 2) / (6.0 * L_l)
                  - (2.0 * L_l / math.pi ** 2) * acc)
    return out


def _cells_z(problem: SlopeProblem, z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    if z.ndim == 1:
        z = np.broadcast_to(z, (problem.ncell, z.size))
    if z.ndim != 2 or z.shape[0] != problem.ncell:
        raise ValueError(f"z with shape {z.shape} is invalid: z must be (nz,) depths or "
                         f"({problem.ncell}, nz), one row per cell")
    return z


def diffusivity(problem: SlopeProblem) -> np.ndarray:
    """(ncell,) D1 = D0 / cos^2(delta) [m^2/s] (module docstring)."""
    c = np.cos(problem.cells("slope"))
    return problem.cells("D0") / (c * c)


def transient_head(problem: SlopeProblem, z: np.ndarray, t: float, *,
                   trigrs_quirks: bool = False) -> np.ndarray:
    """psi1(Z, t) [m] (ncell, nz): the rain's transient head, Iverson's eq. (27) with the
    infiltration ratios I_n/Ks of :attr:`hydro.SlopeProblem.infiltration`, at depths ``z``
    ((nz,) for every cell or (ncell, nz)) and time ``t`` [s] (module docstring).

    ``trigrs_quirks``: add TRIGRS's kept steady-flux term of the ended periods summed by
    Fourier modes (finite base only; module docstring)."""
    Z = _cells_z(problem, z)
    D1 = diffusivity(problem)
    L = problem.cells("z_max") if problem.base == "finite" else None
    rik = problem.infiltration / problem.cells("Ks")  # (nper, ncell)
    out = np.zeros(Z.shape)
    for n, (t0, t1) in enumerate(zip(problem.starts, problem.ends, strict=True)):
        if t <= t0:
            break
        r = rik[n][:, None]
        if not np.any(r):
            continue
        du = unit_response(Z, t - t0, D1, L)
        if t > t1:
            du = du - unit_response(Z, t - t1, D1, L)
            if trigrs_quirks and L is not None:
                late = (D1 * (t - t0) / (L * L) > LATE_TIME)[:, None]
                Lc = L[:, None]
                du = du + np.where(late, (3.0 * (Lc - Z) ** 2 - Lc ** 2) / (6.0 * Lc), 0.0)
        out += r * du
    return out


def upward_seepage(psi: np.ndarray, z: np.ndarray, beta: np.ndarray,
                   cells: np.ndarray) -> np.ndarray:
    """TRIGRS's rising water table under upward background seepage, on the nodes: in each of
    the ``cells`` (bool, (ncell,)) the water table moves to the deepest node with psi < 0
    (the surface if none), positive heads above it become 0 and heads >= 0 at and below it
    beta (Z - newdep). ``psi`` and ``z`` (ncell, nz); returns the new heads."""
    psi = np.array(psi, dtype=float)
    if not np.any(cells):
        return psi
    neg = psi < 0.0
    nz = psi.shape[1]
    last = nz - 1 - np.argmax(neg[:, ::-1], axis=1)
    newdep = np.where(np.any(neg, axis=1), np.take_along_axis(z, last[:, None], axis=1)[:, 0],
                      0.0)[:, None]
    b = np.asarray(beta, dtype=float)[:, None]
    sel = cells[:, None]
    above = sel & (z < newdep) & (psi > 0.0)
    below = sel & (z >= newdep) & (psi >= 0.0)
    psi[above] = 0.0
    psi = np.where(below, b * (z - newdep), psi)
    return psi


def pressure_head(problem: SlopeProblem, z: np.ndarray, t: float, *,
                  trigrs_quirks: bool = False) -> np.ndarray:
    """psi(Z, t) [m] (ncell, nz): ``min(beta (Z - d) + psi1, beta Z)`` with TRIGRS's rising
    water table where Iz < 0 (:func:`upward_seepage`, on the depths given, which should be a
    column's nodes from the surface down); module docstring."""
    Z = _cells_z(problem, z)
    beta = problem.beta[:, None]
    psi = beta * (Z - problem.cells("water_table")[:, None]) + transient_head(
        problem, Z, t, trigrs_quirks=trigrs_quirks)
    psi = np.minimum(psi, beta * Z)
    return upward_seepage(psi, Z, problem.beta, problem.cells("Iz") < 0)


# --------------------------------------------------------------------------------------------
# the stepper core
# --------------------------------------------------------------------------------------------
def applies(problem: object) -> str | None:
    """None for a :class:`hydro.SlopeProblem`, else the reason."""
    if not isinstance(problem, SlopeProblem):
        return ("Iverson's solution solves a hydro.SlopeProblem only "
                f"(got {type(problem).__name__})")
    return None


class TimeCore:
    """A core whose state is the time alone (the heads are a function of it): :meth:`step`
    jumps, :meth:`state` / :meth:`load_state` carry the time and the evaluation count; a
    subclass sets ``psi`` and ``theta`` in ``_set(t)``. Methods ``"iverson"`` and
    ``"srivastava-yeh"``."""

    tstar: float
    evaluations: int

    def _set(self, t: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, t1s: float) -> None:
        """Jump to time ``t1s`` [s] (t* = t here)."""
        t1s = float(t1s)
        if not (math.isfinite(t1s) and t1s >= self.tstar):
            raise ValueError(f"t1s={t1s!r} is invalid: t1s must be a finite number >= the "
                             f"current time {self.tstar!r}")
        self._set(t1s)
        self.evaluations += 1

    def state(self) -> dict[str, Any]:
        """The time and the evaluation count (the heads are a function of the time)."""
        return {"tstar": self.tstar, "evaluations": self.evaluations}

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state`."""
        t = float(s["tstar"])
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"state tstar={t!r} is invalid: tstar must be a finite number >= 0")
        self._set(t)
        self.evaluations = int(s["evaluations"])


class Core(TimeCore):
    """The stepper core of method ``"iverson"`` (module docstring). The state is the time:
    the heads are a function of it."""

    def __init__(self, problem: SlopeProblem, nz: int, trigrs_quirks: bool = False):
        self.pb = problem
        self.quirks = bool(trigrs_quirks)
        self.nodes = problem.nodes(nz)  # (ncell, nz+1)
        self.evaluations = 0
        self._set(0.0)

    def _set(self, t: float) -> None:
        self.tstar = float(t)
        self.psi = pressure_head(self.pb, self.nodes, self.tstar,
                                 trigrs_quirks=self.quirks).T.copy()
        self.theta = np.broadcast_to(self.pb.cells("theta_s"), self.psi.shape).copy()

    def stats(self) -> dict[str, Any]:
        """The model and the number of evaluations."""
        return {"scheme": f"Iverson (2000) linearized, {self.pb.base} depth, exact series",
                "trigrs_quirks": self.quirks, "evaluations": self.evaluations}


def make_core(problem: SlopeProblem, zstar: np.ndarray, z: np.ndarray, noises: list | None, *,
              dt: float, t_end: float | None = None, **options) -> Core:
    """The stepper core of Iverson's solution (module docstring) on ``len(z) - 1`` cells per
    column; ``dt`` and ``t_end`` are not needed (exact at any time). Option:
    ``trigrs_quirks`` (False)."""
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    if noises is not None:
        raise ValueError("noises is invalid: Iverson's solution has no noise forcing (noises "
                         "must be None)")
    bad = sorted(set(options) - {"trigrs_quirks"})
    if bad:
        raise ValueError(f"options={bad!r} are invalid: method 'iverson' accepts "
                         "['trigrs_quirks']")
    q = options.get("trigrs_quirks", False)
    if not isinstance(q, (bool, np.bool_)):
        raise ValueError(f"trigrs_quirks={q!r} is invalid: trigrs_quirks must be True or False")
    return Core(problem, np.asarray(z).size - 1, bool(q))
