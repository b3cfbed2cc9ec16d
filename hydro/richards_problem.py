"""The data of a classical Richards column: soil models, rain, initial head, boundaries.

Depth ``z`` runs from the surface (z = 0) down to the bottom (z = L), as for the paper's
problems (:mod:`hydro.problems`). The pressure head ``h`` (negative in unsaturated soil) obeys
the mixed form of the Richards equation with gravity, z positive downwards::

    d theta(h)/dt = d/dz [ K(h) (dh/dz - 1) ]          (downward Darcy flux q = K (1 - dh/dz))

with the soil model giving theta(h) and K(h) (:class:`VanGenuchten` -- van Genuchten 1980 with
Mualem's conductivity -- or :class:`Gardner`, the exponential model of Gardner 1958 with theta
linear in K, as in Srivastava & Yeh 1991). Units are the user's, consistent (e.g. m and days:
``Ks`` in m/day, ``alpha`` in 1/m, rain intensities in m/day, times in days).

Surface: the rain flux ``q(0, t) = r(t)`` (piecewise constant, :attr:`RichardsProblem.rain`)
while the soil takes it; where the head at the surface would rise above ``ponding_depth`` the
surface becomes a fixed head ``h(0) = ponding_depth`` (ponded; the excess ``r - q(0)`` runs
off, nothing is stored on the surface) until the soil could take more than the rain (then back
to the flux). After the last rain (r = 0) the surface is no-flux. Bottom: free drainage (unit
gradient, ``q(L) = K(h(L))``) or a fixed head.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError


def _number(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_))


def _finite(x: object) -> bool:
    return _number(x) and math.isfinite(float(x))


def _check(name: str, value: object, ok: bool, allowed: str,
           owner: str = "RichardsProblem") -> None:
    """Raise the typed :class:`hydro.errors.ParameterError` of ``owner.name`` unless ``ok``
    (the scene loader re-addresses it to its dotted key by ``owner`` and ``name``)."""
    if not ok:
        raise ParameterError(f"{name}={value!r} is invalid: {name} must be {allowed}", owner,
                             name, value, allowed)


def _check_theta(theta_r: float, theta_s: float, owner: str) -> None:
    _check("theta_r", theta_r, _finite(theta_r) and theta_r >= 0, "a finite number >= 0", owner)
    _check("theta_s", theta_s, _finite(theta_s) and theta_r < theta_s <= 1,
           f"a finite number in (theta_r={theta_r!r}, 1]", owner)


_AH_FLOOR = 1e-12  # alpha |h| floor of the van Genuchten derivatives (n < 2: infinite at 0-)


@dataclass(frozen=True)
class VanGenuchten:
    """van Genuchten (1980) retention with Mualem's (1976) conductivity, h < 0 unsaturated::

        Se = (1 + (alpha |h|)^n)^(-m),  m = 1 - 1/n,   theta = theta_r + (theta_s - theta_r) Se
        K = Ks Se^l [1 - (1 - Se^(1/m))^m]^2;          h >= 0: Se = 1, K = Ks.
    """

    theta_r: float
    theta_s: float
    alpha: float
    n: float
    Ks: float
    l: float = 0.5  # noqa: E741 (the model's own name for the pore-connectivity exponent)

    def __post_init__(self) -> None:
        o = "VanGenuchten"
        _check_theta(self.theta_r, self.theta_s, o)
        _check("alpha", self.alpha, _finite(self.alpha) and self.alpha > 0, "a finite number > 0",
               o)
        _check("n", self.n, _finite(self.n) and self.n > 1, "a finite number > 1", o)
        _check("Ks", self.Ks, _finite(self.Ks) and self.Ks > 0, "a finite number > 0", o)
        _check("l", self.l, _finite(self.l), "a finite number", o)

    def evaluate(self, h: np.ndarray, derivatives: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(theta, K, C = dtheta/dh, dK/dh) at the heads ``h`` (the last two None unless
        ``derivatives``)."""
        h = np.asarray(h, dtype=float)
        n, m, a, lc = float(self.n), 1.0 - 1.0 / float(self.n), float(self.alpha), float(self.l)
        # the powers through logs (exp / log cost a quarter of np.power; the column solver
        # evaluates this in every iteration): x = (alpha|h|)^n, Se = exp(-m log1p(x)) and, with
        # s = 1 - Se^(1/m) = x / (1 + x), B = 1 - s^m = -expm1(-m log1p(1/x)): exact also
        # where s is within round-off of 1 (very dry soil, K ~ Ks Se^l (m/x)^2)
        ah = np.maximum(-a * h, 0.0)  # alpha |h| (0 where saturated)
        with np.errstate(divide="ignore", over="ignore"):
            lah = np.log(ah)  # -inf where saturated: x = 0, Se = 1, B = 1, K = Ks
            x = np.exp(n * lah)  # inf for absurd heads of a Newton iterate: Se = K = 0
            l1x = np.log1p(x)
            b = -np.expm1(-m * np.log1p(1.0 / x))
        se = np.exp(-m * l1x)
        sel = np.sqrt(se) if lc == 0.5 else np.exp(-m * lc * l1x)  # Se^l
        k = self.Ks * sel * b * b
        theta = self.theta_r + (self.theta_s - self.theta_r) * se
        if not derivatives:
            return theta, k, None, None
        # dSe/dh = m n alpha (alpha|h|)^(n-1) Se / (1 + x); dB/dh = m n alpha (alpha|h|)^(n-2)
        # Se / (1 + x) (infinite at h -> 0- for n < 2: |h| is floored there, the Jacobian only)
        # g = dln(Se)/dh = m n alpha (alpha|h|)^(n-1) / (1 + x) = m n alpha s / (alpha|h|) with
        # s = x / (1 + x) = 1 / (1 + 1/x) (finite for x = inf)
        g = np.where(h < 0, (m * n * a) / (1.0 + 1.0 / np.maximum(x, _AH_FLOOR**n))
                     / np.maximum(ah, _AH_FLOOR), 0.0)
        dse = g * se
        db = dse / np.maximum(ah, _AH_FLOOR)
        c = (self.theta_s - self.theta_r) * dse
        dk = self.Ks * sel * b * (lc * b * g + 2.0 * db)
        return theta, k, c, dk

    def head(self, theta: np.ndarray) -> np.ndarray:
        """The head h(theta) (inverse retention; theta_s and above give 0)."""
        se = np.clip((np.asarray(theta, float) - self.theta_r) / (self.theta_s - self.theta_r),
                     1e-300, 1.0)
        m = 1.0 - 1.0 / self.n
        return -np.power(np.power(se, -1.0 / m) - 1.0, 1.0 / self.n) / self.alpha


@dataclass(frozen=True)
class Gardner:
    """Gardner's (1958) exponential model with theta linear in K (Srivastava & Yeh 1991)::

        K = Ks exp(alpha h),   theta = theta_r + (theta_s - theta_r) exp(alpha h)   (h < 0);
        h >= 0: K = Ks, theta = theta_s.

    With it the Kirchhoff transform makes the Richards equation linear in K (advection-
    diffusion with D = Ks / (alpha (theta_s - theta_r)), v = Ks / (theta_s - theta_r)).
    """

    theta_r: float
    theta_s: float
    alpha: float
    Ks: float

    def __post_init__(self) -> None:
        o = "Gardner"
        _check_theta(self.theta_r, self.theta_s, o)
        _check("alpha", self.alpha, _finite(self.alpha) and self.alpha > 0, "a finite number > 0",
               o)
        _check("Ks", self.Ks, _finite(self.Ks) and self.Ks > 0, "a finite number > 0", o)

    def evaluate(self, h: np.ndarray, derivatives: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(theta, K, C = dtheta/dh, dK/dh) at the heads ``h``."""
        h = np.asarray(h, dtype=float)
        e = np.exp(self.alpha * np.minimum(h, 0.0))
        k = self.Ks * e
        theta = self.theta_r + (self.theta_s - self.theta_r) * e
        if not derivatives:
            return theta, k, None, None
        unsat = h < 0
        c = np.where(unsat, self.alpha * (self.theta_s - self.theta_r) * e, 0.0)
        dk = np.where(unsat, self.alpha * k, 0.0)
        return theta, k, c, dk

    def head(self, theta: np.ndarray) -> np.ndarray:
        """The head h(theta) (inverse retention; theta_s and above give 0)."""
        se = np.clip((np.asarray(theta, float) - self.theta_r) / (self.theta_s - self.theta_r),
                     1e-300, 1.0)
        return np.log(se) / self.alpha


Soil = VanGenuchten | Gardner


def _rain_periods(rain: object) -> tuple[tuple[float, float], ...]:
    allowed = ("a non-empty list of (start_time, intensity) pairs with finite start times "
               ">= 0, strictly increasing, and finite intensities >= 0")
    try:
        pairs = tuple((p[0], p[1]) for p in rain)  # type: ignore[union-attr]
    except (TypeError, IndexError, KeyError):
        pairs = ()
    ok = len(pairs) > 0 and all(_finite(s) and s >= 0 and _finite(r) and r >= 0
                                for s, r in pairs)
    ok = ok and all(float(pairs[i + 1][0]) > float(pairs[i][0]) for i in range(len(pairs) - 1))
    if not ok or any(len(p) != 2 for p in rain):  # type: ignore[union-attr]
        raise ValueError(f"rain={rain!r} is invalid: rain must be {allowed}")
    return tuple((float(s), float(r)) for s, r in pairs)


@dataclass(frozen=True)
class RichardsProblem:
    """One soil column for method ``"richards"`` (module docstring: the equation and the
    boundary conditions).

    ``L``: column length; ``soil``: :class:`VanGenuchten` or :class:`Gardner`; ``h0``: the
    initial head, a number (uniform), a callable ``h0(z)`` of physical depth, or a table of
    ``(depth, head)`` pairs (linear in between, constant beyond the ends); ``rain``: the
    surface flux as ``(start_time, intensity)`` periods, each lasting until the next start
    (zero before the first, the last one forever); ``ponding_depth``: the surface head while
    ponded (>= 0); ``bottom``: ``"free"`` (free drainage, unit gradient) or a number (a fixed
    head there). Raises ValueError naming an invalid field.
    """

    L: float
    soil: Soil
    h0: float | Callable[[np.ndarray], np.ndarray] | Sequence[tuple[float, float]]
    rain: Sequence[tuple[float, float]] = ((0.0, 0.0),)
    ponding_depth: float = 0.0
    bottom: str | float = "free"
    _periods: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check("L", self.L, _finite(self.L) and self.L > 0, "a finite number > 0")
        _check("soil", self.soil, isinstance(self.soil, (VanGenuchten, Gardner)),
               "a hydro.VanGenuchten or hydro.Gardner")
        h0 = self.h0
        if _number(h0):
            _check("h0", h0, math.isfinite(float(h0)), "a finite number, a callable h0(z) or "
                   "(depth, head) pairs")
        elif not callable(h0):
            try:
                tab = np.asarray(h0, dtype=float)
            except (TypeError, ValueError):
                tab = np.zeros((0,))
            _check("h0", h0, tab.ndim == 2 and tab.shape[0] >= 1 and tab.shape[1] == 2
                   and bool(np.all(np.isfinite(tab))) and bool(np.all(np.diff(tab[:, 0]) > 0)),
                   "a finite number, a callable h0(z) or (depth, head) pairs with strictly "
                   "increasing depths")
        object.__setattr__(self, "_periods", _rain_periods(self.rain))
        _check("ponding_depth", self.ponding_depth,
               _finite(self.ponding_depth) and self.ponding_depth >= 0, "a finite number >= 0")
        b = self.bottom
        _check("bottom", b, b == "free" or _finite(b), '"free" (free drainage) or a finite '
               "number (fixed head)")

    # --- data --------------------------------------------------------------------------------
    @property
    def free_drainage(self) -> bool:
        """True for a unit-gradient bottom, False for a fixed head there."""
        return isinstance(self.bottom, str)

    @property
    def periods(self) -> tuple[tuple[float, float], ...]:
        """The validated rain periods ((start, intensity), ...)."""
        return self._periods

    @property
    def rain_duration(self) -> float:
        """The time after which it never rains again (inf if the last period rains)."""
        p = self._periods
        if p[-1][1] > 0:
            return math.inf
        j = len(p) - 1
        while j > 0 and p[j - 1][1] == 0:
            j -= 1
        # the start of the trailing dry periods (0.0 if it never rains)
        return p[j][0] if j > 0 else 0.0

    @property
    def capacity(self) -> float:
        """The largest water content: the soil's theta_s (theta here is the total volumetric
        water content, theta_r <= theta <= theta_s, not the increment over theta_r)."""
        return float(self.soil.theta_s)

    bounded = True  # theta never exceeds theta_s

    def clip(self, theta: np.ndarray) -> np.ndarray:
        """theta (times the stepper's k) clipped to [0, theta_s] (the identity for k = 1: the
        Richards theta already lies in [theta_r, theta_s])."""
        return np.clip(theta, 0.0, self.capacity)

    def intensity(self, t: float) -> float:
        """The rain intensity r(t) of the period holding t (periods are closed on the left)."""
        r = 0.0
        for s, v in self._periods:
            if t >= s:
                r = v
            else:
                break
        return r

    def switch_times(self) -> np.ndarray:
        """The start times of the periods (where r(t) may jump)."""
        return np.array([s for s, _ in self._periods], dtype=float)

    def initial_head(self, z: np.ndarray) -> np.ndarray:
        """h(z, 0) at physical depths ``z``."""
        z = np.asarray(z, dtype=float)
        h0 = self.h0
        if _number(h0):
            return np.full(z.shape, float(h0))
        if callable(h0):
            out = np.asarray(h0(z), dtype=float)
            if out.shape != z.shape or not np.all(np.isfinite(out)):
                raise ValueError(f"h0={h0!r} is invalid: h0(z) must return {z.shape} finite "
                                 f"heads (got shape {out.shape})")
            return out
        tab = np.asarray(h0, dtype=float)
        return np.interp(z, tab[:, 0], tab[:, 1])
