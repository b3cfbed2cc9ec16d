"""Infiltration problems: the data of eq. (1) (fractional) and eq. (2) (fractal) in one column.

Depth ``z`` runs from the surface (z = 0) to the bottom (z = L). Boundary data follow Sec. 2.1:
``theta(0, t) = a t`` while it rains, ``theta(L, t) = d + d_rate t``, ``theta(z, 0) = 0``.
After the rain (t > rain_duration) the surface becomes a no-flux boundary
(``d theta / d z* = 0``): no water enters or leaves there and what infiltrated keeps
redistributing downwards (docs/model.md, "After the rain").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import ParameterError, Range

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
class _Problem:
    L: float
    D: float | PowerLaw
    alpha: float
    beta: float
    a: float
    d: float = 0.0
    d_rate: float = 0.0
    rain_duration: float = math.inf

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
        for name in self.RANGES:
            v = getattr(self, name)
            if not (name == "D" and isinstance(v, PowerLaw)):
                check_parameter(owner, name, v)

    # --- boundary data (physical time t) -------------------------------------------------
    def raining(self, t: float) -> bool:
        """True while the surface carries the Dirichlet rain condition theta(0, t) = a t."""
        return t <= self.rain_duration

    def surface(self, t: float) -> float:
        """Surface value a*t during the rain (only meaningful while ``raining(t)``)."""
        return self.a * min(t, self.rain_duration)

    def bottom(self, t: float) -> float:
        """Bottom value theta(L, t) = d + d_rate t."""
        return self.d + self.d_rate * t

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

OWNERS: dict[str, type] = {"FractalProblem": FractalProblem,
                           "FractionalProblem": FractionalProblem, "PowerLaw": PowerLaw,
                           "Noise": Noise}
"""The classes that raise :class:`~hydro.errors.ParameterError`, by the ``owner`` it names."""


def check_parameter(owner: str, name: str, value: object) -> None:
    """Check one number as class ``owner`` checks its parameter ``name`` (against
    ``OWNERS[owner].RANGES[name]``); raises the :class:`~hydro.errors.ParameterError` the class
    would raise (``check_parameter("FractalProblem", "alpha", 1.5)``)."""
    r = OWNERS[owner].RANGES[name]  # type: ignore[attr-defined]
    _check_range(owner, name, value, r, " or a PowerLaw" if name == "D" and owner != "PowerLaw"
                 else "")
