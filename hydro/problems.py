"""Infiltration problems: the data of eq. (1) (fractional) and eq. (2) (fractal) in one column.

Depth ``z`` runs from the surface (z = 0) to the bottom (z = L). Boundary data follow Sec. 2.1:
``theta(0, t) = a t`` while it rains, ``theta(L, t) = d + d_rate t``, ``theta(z, 0) = 0``.
After the rain (t > rain_duration) the surface becomes a no-flux boundary
(``d theta / d z* = 0``): no water enters or leaves there and what infiltrated keeps
redistributing downwards (docs/model.md, "After the rain").

Two generalisations keep the paper's model as the default (both ``None``):

- ``rain``: a :class:`hydro.rain.Rainfall` series. a t is read as the cumulative rain of a
  constant intensity a, so the surface value is the cumulative rain R(t) of the series
  (``theta(0, t) = R(t)``) until the rain ends for good (``rain_duration = rain.end``). A series
  that is the paper's shorthand (one raining period from t = 0) is normalised to ``a`` and
  ``rain_duration`` (``rain`` becomes None), so both spellings are the same problem.
- ``soil``: a :class:`Soil` with the saturation bounds theta_r <= theta <= theta_s. The
  column's theta is the water content above the residual theta_r (theta(z, 0) = 0: a column
  at residual content), so it lies in [0, theta_s - theta_r] (:attr:`capacity`): the surface
  value is min(R(t), capacity), the bottom value min(d + d_rate t, capacity), and the backends
  clip theta to [0, capacity] after each step (:meth:`clip`: where the noise delta would drive
  it out; deterministic columns stay inside by the maximum principle). Without ``soil``
  (``capacity = inf``) nothing is clipped and every number is the paper's model's.

The surface condition while it rains (``surface_condition``):

- ``"value"`` (default, the paper's eq. 3): theta(0, t) = min(R(t), capacity).
- ``"flux"``: the rain intensity i(t) enters as the flux through the surface (a water depth
  per time unit), in the model's own time: dR/dt* = i(t) dt/dt* (:meth:`surface_flux_mean`),
  so the column receives exactly R(t) by time t (docs/model.md, "Flux surface and water
  balance"); where the surface would pass saturation it is held at theta(0) = capacity
  (ponding) and the excess runs off (:mod:`hydro.balance`). After the rain the flux is 0: the
  same no-flux surface as with ``"value"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .errors import ParameterError, Range
from .rain import Rainfall

_INF = math.inf


def _range_text(r: Range) -> str:
    """What ``r`` allows, as the messages say it: ``in (0, 1]``, ``a finite number > 0``,
    ``> 0 (inf allowed)``, ``an integer >= 1``."""
    op = ">" if r.lo_open else ">="
    if r.integer:
        return f"an integer {op} {r.lo}"
    if r.hi == _INF:
        return f"a finite number {op} {r.lo}" if r.hi_open else f"{op} {r.lo} (inf allowed)"
    return f"in {'(' if r.lo_open else '['}{r.lo}, {r.hi}{')' if r.hi_open else ']'}"


def _check(owner: str, name: str, value: object, ok: bool, allowed: str) -> None:
    """Raise the :class:`~hydro.errors.ParameterError` of ``owner.name`` unless ``ok``."""
    if not ok:
        raise ParameterError(f"{name}={value!r} is invalid: {name} must be {allowed}",
                             owner, name, value, allowed)


def _check_range(owner: str, name: str, value: object, r: Range, extra: str = "") -> None:
    """``value`` must be a real number (an integer if ``r.integer``) in ``r``; the refusal
    says ``_range_text(r)`` (plus ``extra``)."""
    ok = (_integer(value) if r.integer else _number(value)) and r.contains(value)
    _check(owner, name, value, ok, _range_text(r) + extra)


def _number(x: object) -> bool:
    """A real number: int, float or a NumPy scalar of those kinds; never a bool (numpy too)."""
    return (isinstance(x, (int, float, np.floating, np.integer))
            and not isinstance(x, (bool, np.bool_)))


def _integer(x: object) -> bool:
    """An int or NumPy integer, never a bool (a float such as 2.0 is not an integer here)."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


@dataclass(frozen=True)
class PowerLaw:
    """Depth-dependent diffusivity ``D(z) = D0 * z**(-gamma)`` (Sec. 2.1, Fig. 3)."""

    D0: float
    gamma: float

    RANGES: ClassVar[dict[str, Range]] = {"D0": Range(0, _INF, lo_open=True, hi_open=True),
                                          "gamma": Range(0, 2, hi_open=True)}
    """The range of each parameter (what ``__post_init__`` checks)."""

    def __post_init__(self) -> None:
        for name in self.RANGES:
            check_parameter("PowerLaw", name, getattr(self, name))

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """D(z); infinite at z = 0 when gamma > 0 (the singular surface of the extremes study)."""
        z = np.asarray(z, dtype=float)
        with np.errstate(divide="ignore"):
            return self.D0 * np.power(z, -self.gamma)


@dataclass(frozen=True)
class Noise:
    """Stochastic forcing delta(z, t) of eq. (2), reproducible from its seed.

    delta(z, t) = amplitude * sqrt(2/K) * sum_k c_k sin(k pi z / L) cos(2 pi f_k t + phi_k),
    k = 1..K, with c_k ~ N(0, 1), f_k ~ U(0, frequency), phi_k ~ U(0, 2 pi) drawn from
    ``numpy.random.default_rng(seed)``. The field is smooth and independent of the grid and
    the time step, so refinement studies and independent backends see the same forcing; the
    sine basis vanishes on both boundaries, so it never fights the Dirichlet data.
    """

    amplitude: float
    seed: int = 0
    modes: int = 8
    frequency: float = 1.0

    RANGES: ClassVar[dict[str, Range]] = {
        "amplitude": Range(0, _INF, hi_open=True), "seed": Range(0, integer=True),
        "modes": Range(1, integer=True), "frequency": Range(0, _INF, hi_open=True)}
    """The range of each parameter (what ``__post_init__`` checks)."""

    def __post_init__(self) -> None:
        for name in self.RANGES:
            check_parameter("Noise", name, getattr(self, name))

    def coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(c_k, f_k, phi_k) for k = 1..modes."""
        rng = np.random.default_rng(self.seed)
        c = rng.standard_normal(self.modes)
        f = rng.uniform(0.0, self.frequency, self.modes)
        phi = rng.uniform(0.0, 2 * np.pi, self.modes)
        return c, f, phi

    def for_column(self, index: int) -> Noise:
        """An independent noise for column ``index`` (seed spawned from this one)."""
        seq = np.random.SeedSequence([int(self.seed), int(index)])
        return Noise(self.amplitude, int(seq.generate_state(1)[0]), self.modes, self.frequency)

    def __call__(self, z: np.ndarray, t: float, L: float) -> np.ndarray:
        """delta(z, t) on physical depth z in [0, L]."""
        z = np.asarray(z, dtype=float)
        if self.amplitude == 0:
            return np.zeros_like(z)
        c, f, phi = self.coefficients()
        k = np.arange(1, self.modes + 1)
        amp = self.amplitude * math.sqrt(2.0 / self.modes) * c * np.cos(2 * np.pi * f * t + phi)
        return np.sin(np.pi * np.multiply.outer(z / L, k)) @ amp


@dataclass(frozen=True)
class Soil:
    """Saturation bounds of the water content: theta_r <= theta <= theta_s (volume fractions).

    ``theta_r``: residual water content, in [0, 1); ``theta_s``: saturated water content, in
    (0, 1] or inf (no bound), > theta_r. The problems' theta is measured from theta_r, so it
    lies in [0, :attr:`capacity`] with capacity = theta_s - theta_r.
    """

    theta_r: float = 0.0
    theta_s: float = _INF

    RANGES: ClassVar[dict[str, Range]] = {"theta_r": Range(0, 1, hi_open=True),
                                          "theta_s": Range(0, 1, lo_open=True)}
    """The range of each parameter (theta_s: inf is allowed too, meaning no bound)."""

    def __post_init__(self) -> None:
        for name in self.RANGES:
            check_parameter("Soil", name, getattr(self, name))
        if not self.theta_r < self.theta_s:
            allowed = f"< theta_s = {self.theta_s!r}"
            raise ParameterError(f"theta_r={self.theta_r!r} is invalid: theta_r must be "
                                 f"{allowed}", "Soil", "theta_r", self.theta_r, allowed)

    @property
    def capacity(self) -> float:
        """theta_s - theta_r: the largest water content above the residual (inf: unbounded)."""
        return self.theta_s - self.theta_r


@dataclass(frozen=True)
class _Problem:
    L: float
    D: float | PowerLaw
    alpha: float
    beta: float
    a: float = 0.0  # 0: no rain (or a rain series given as ``rain``)
    d: float = 0.0
    d_rate: float = 0.0
    rain_duration: float = math.inf
    rain: Rainfall | None = field(default=None, kw_only=True)
    soil: Soil | None = field(default=None, kw_only=True)
    surface_condition: str = field(default="value", kw_only=True)

    RANGES: ClassVar[dict[str, Range]] = {
        "L": Range(0, _INF, lo_open=True, hi_open=True),
        "D": Range(0, _INF, lo_open=True, hi_open=True),  # (or a PowerLaw: FractalProblem)
        "alpha": Range(0, 1, lo_open=True),
        "beta": Range(0, _INF, lo_open=True, hi_open=True),
        "a": Range(0, _INF, hi_open=True),
        "d": Range(0, _INF, hi_open=True),
        "d_rate": Range(0, _INF, hi_open=True),
        "rain_duration": Range(0, _INF, lo_open=True),  # inf: it never stops raining
    }
    """The range of each number (what ``__post_init__`` checks; the scene key reference reads
    it from here)."""

    def _validate(self) -> None:
        owner = type(self).__name__
        self._normalise_rain(owner)
        if self.surface_condition not in SURFACE_CONDITIONS:
            _check(owner, "surface_condition", self.surface_condition, False,
                   f"one of {list(SURFACE_CONDITIONS)}")
        if self.soil is not None and not isinstance(self.soil, Soil):
            _check(owner, "soil", self.soil, False, "a hydro.problems.Soil or None")
        for name in self.RANGES:
            v = getattr(self, name)
            if not (name == "D" and isinstance(v, PowerLaw)):
                check_parameter(owner, name, v)

    def _normalise_rain(self, owner: str) -> None:
        """A rain series replaces ``a`` and ``rain_duration``: the shorthand series becomes
        them (rain=None), any other sets ``rain_duration`` to its end."""
        rain = self.rain
        if rain is None:
            return
        if not isinstance(rain, Rainfall):
            _check(owner, "rain", rain, False, "a hydro.rain.Rainfall or None")
        # (rain_duration = rain.end is what this sets: dataclasses.replace passes it back)
        if self.a != 0 or self.rain_duration not in (math.inf, rain.end):
            allowed = "None when a or rain_duration is given (give a and rain_duration, or rain)"
            raise ParameterError(f"rain={rain!r} is invalid: rain must be {allowed}", owner,
                                 "rain", rain, allowed)
        const = rain.as_constant()
        if const is not None:
            object.__setattr__(self, "a", const[0])
            object.__setattr__(self, "rain_duration", const[1])
            object.__setattr__(self, "rain", None)
        else:
            object.__setattr__(self, "rain_duration", rain.end)

    # --- saturation bounds ---------------------------------------------------------------
    @property
    def capacity(self) -> float:
        """theta_s - theta_r of the soil, the upper bound of theta (inf without ``soil``)."""
        return _INF if self.soil is None else self.soil.capacity

    @property
    def bounded(self) -> bool:
        """True if theta is bounded by a finite saturation (``soil.theta_s < inf``)."""
        return math.isfinite(self.capacity)

    def clip(self, theta: np.ndarray) -> np.ndarray:
        """theta clipped to [0, capacity] (theta_r <= theta_r + theta <= theta_s); ``theta``
        itself, untouched, when the problem is not :attr:`bounded`."""
        if not self.bounded:
            return theta
        return np.clip(theta, 0.0, self.capacity)

    # --- boundary data (physical time t) -------------------------------------------------
    def raining(self, t: float) -> bool:
        """True while the surface carries the Dirichlet rain condition theta(0, t) = R(t)."""
        return t <= self.rain_duration

    def cumulative_rain(self, t: float) -> float:
        """R(t): a min(t, rain_duration) (the paper's eq. 3), or the series' cumulative rain."""
        if self.rain is None:
            return self.a * min(t, self.rain_duration)
        return self.rain.cumulative(min(t, self.rain_duration))

    def surface(self, t: float) -> float:
        """Surface value min(R(t), capacity) during the rain: a t for the paper's constant
        rain (eq. 3), only meaningful while ``raining(t)``."""
        return min(self.cumulative_rain(t), self.capacity)

    @property
    def flux_surface(self) -> bool:
        """True if the rain enters as a flux (``surface_condition == "flux"``)."""
        return self.surface_condition == "flux"

    def intensity(self, t: float) -> float:
        """i(t): a while it rains (the paper's constant rain), or the series' intensity."""
        if self.rain is None:
            return self.a if t < self.rain_duration else 0.0
        return self.rain.intensity(t)

    def surface_flux_mean(self, t0: float, t1: float, tstar0: float, tstar1: float) -> float:
        """The flux surface's mean flux over a step: (R(t1) - R(t0)) / (t1* - t0*).

        The intensity i(t) in the model's time t* is dR/dt* = i(t) dt/dt* (= i t^(1-alpha) /
        alpha for eq. 2's t* = t^alpha); its exact mean over the step is the cumulative rain
        of the step over the step's length in t*, so a scheme that takes it as the step's
        flux receives exactly R(t) (docs/model.md, "Flux surface and water balance")."""
        return (self.cumulative_rain(t1) - self.cumulative_rain(t0)) / (tstar1 - tstar0)

    def bottom(self, t: float) -> float:
        """Bottom value theta(L, t) = min(d + d_rate t, capacity)."""
        return min(self.d + self.d_rate * t, self.capacity)

    def diffusivity(self, z: np.ndarray) -> np.ndarray:
        """D(z) on physical depth z (constant D broadcast)."""
        if isinstance(self.D, PowerLaw):
            return self.D(z)
        return np.full(np.shape(z), float(self.D))

    @property
    def constant_D(self) -> bool:
        return not isinstance(self.D, PowerLaw)

    def theta_max(self, t_end: float) -> float:
        """The largest boundary value up to t_end: the maximum-principle bound when delta = 0."""
        return max(self.surface(t_end), self.bottom(t_end), 0.0)


@dataclass(frozen=True)
class FractalProblem(_Problem):
    """Eq. (2): d theta/d t^alpha = D(z) d/dz^{beta/2}(d theta/dz^{beta/2}) + delta(z, t).

    Hausdorff derivatives; with t* = t^alpha and z* = z^{beta/2} it is the classical diffusion
    equation d theta/dt* = D d^2 theta/dz*^2 + delta on 0 <= z* <= L^{beta/2}.
    """

    noise: Noise | None = None

    def __post_init__(self) -> None:
        self._validate()
        if self.noise is not None and not isinstance(self.noise, Noise):
            _check("FractalProblem", "noise", self.noise, False, "a Noise or None")

    @property
    def L_star(self) -> float:
        """Column length in the transformed variable z* = z^{beta/2}."""
        return self.L ** (self.beta / 2)

    @property
    def deterministic(self) -> bool:
        return self.noise is None or self.noise.amplitude == 0


@dataclass(frozen=True)
class FractionalProblem(_Problem):
    """First of eq. (1): Caputo d^alpha theta/dt^alpha = D d^beta theta / d|z|^beta (Riesz).

    alpha in (0, 1], beta in (1, 2]; D is a constant here.
    """

    RANGES: ClassVar[dict[str, Range]] = {**_Problem.RANGES, "beta": Range(1, 2, lo_open=True)}
    """The range of each number (beta in (1, 2] here)."""

    def __post_init__(self) -> None:
        if isinstance(self.D, PowerLaw):
            allowed = ("a finite number > 0 (depth-dependent D is offered for "
                       "FractalProblem)")
            raise ParameterError(f"D=PowerLaw(...) is invalid for FractionalProblem: D must be "
                                 f"{allowed}", "FractionalProblem", "D", self.D, allowed)
        self._validate()

    noise = None
    deterministic = True


Problem = FractalProblem | FractionalProblem

SURFACE_CONDITIONS = ("value", "flux")
"""The surface conditions while it rains: the paper's value min(R(t), capacity), or the rain
flux with ponding (module docstring)."""

OWNERS: dict[str, type] = {"FractalProblem": FractalProblem,
                           "FractionalProblem": FractionalProblem, "PowerLaw": PowerLaw,
                           "Noise": Noise, "Soil": Soil}
"""The classes that raise :class:`~hydro.errors.ParameterError`, by the ``owner`` it names."""


def check_parameter(owner: str, name: str, value: object) -> None:
    """Check one number as class ``owner`` checks its parameter ``name`` (against
    ``OWNERS[owner].RANGES[name]``); raises the :class:`~hydro.errors.ParameterError` the class
    would raise (``check_parameter("FractalProblem", "alpha", 1.5)``)."""
    r = OWNERS[owner].RANGES[name]  # type: ignore[attr-defined]
    if owner == "Soil" and name == "theta_s":  # inf: no saturation bound
        if not (_number(value) and value == _INF):
            _check_range(owner, name, value, r, " or inf")
        return
    _check_range(owner, name, value, r, " or a PowerLaw" if name == "D" and owner != "PowerLaw"
                 else "")
