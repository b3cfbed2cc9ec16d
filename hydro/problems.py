"""Infiltration problems: the data of eq. (1) (fractional) and eq. (2) (fractal) in one column.

Depth ``z`` runs from the surface (z = 0) to the bottom (z = L). Boundary data follow Sec. 2.1:
``theta(0, t) = a t`` while it rains, ``theta(L, t) = d + d_rate t``, ``theta(z, 0) = 0``.
After the rain (t > rain_duration) the surface becomes a no-flux boundary
(``d theta / d z* = 0``): no water enters or leaves there and what infiltrated keeps
redistributing downwards (docs/model.md, "After the rain").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _check(name: str, value: float, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{name}={value!r} is invalid: {name} must be {allowed}")


def _number(x: object) -> bool:
    """A real number: int, float or a NumPy scalar of those kinds; never a bool (numpy too)."""
    return (isinstance(x, (int, float, np.floating, np.integer))
            and not isinstance(x, (bool, np.bool_)))


def _finite(x: float) -> bool:
    return _number(x) and math.isfinite(float(x))


def _integer(x: object) -> bool:
    """An int or NumPy integer, never a bool (a float such as 2.0 is not an integer here)."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


@dataclass(frozen=True)
class PowerLaw:
    """Depth-dependent diffusivity ``D(z) = D0 * z**(-gamma)`` (Sec. 2.1, Fig. 3)."""

    D0: float
    gamma: float

    def __post_init__(self) -> None:
        _check("D0", self.D0, _finite(self.D0) and self.D0 > 0, "a finite number > 0")
        _check("gamma", self.gamma, _finite(self.gamma) and 0 <= self.gamma < 2, "in [0, 2)")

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

    def __post_init__(self) -> None:
        _check("amplitude", self.amplitude, _finite(self.amplitude) and self.amplitude >= 0,
               "a finite number >= 0")
        _check("seed", self.seed, _integer(self.seed) and self.seed >= 0, "an integer >= 0")
        _check("modes", self.modes, _integer(self.modes) and self.modes >= 1, "an integer >= 1")
        _check("frequency", self.frequency, _finite(self.frequency) and self.frequency >= 0,
               "a finite number >= 0")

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

    _beta_range: tuple[float, float] = field(default=(0.0, math.inf), init=False, repr=False)
    _beta_text: str = field(default="> 0", init=False, repr=False)

    def _validate(self) -> None:
        _check("L", self.L, _finite(self.L) and self.L > 0, "a finite number > 0")
        if not isinstance(self.D, PowerLaw):
            _check("D", self.D, _finite(self.D) and self.D > 0, "a finite number > 0 or a PowerLaw")
        _check("alpha", self.alpha, _finite(self.alpha) and 0 < self.alpha <= 1, "in (0, 1]")
        lo, hi = self._beta_range
        _check("beta", self.beta, _finite(self.beta) and lo < self.beta <= hi, self._beta_text)
        for name in ("a", "d", "d_rate"):
            v = getattr(self, name)
            _check(name, v, _finite(v) and v >= 0, "a finite number >= 0")
        rd = self.rain_duration
        _check("rain_duration", rd,
               isinstance(rd, (int, float)) and not isinstance(rd, bool) and not math.isnan(rd)
               and rd > 0, "> 0 (inf allowed)")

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
            raise ValueError(f"noise={self.noise!r} is invalid: noise must be a Noise or None")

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

    _beta_range: tuple[float, float] = field(default=(1.0, 2.0), init=False, repr=False)
    _beta_text: str = field(default="in (1, 2]", init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.D, PowerLaw):
            raise ValueError("D=PowerLaw(...) is invalid for FractionalProblem: D must be a "
                             "finite number > 0 (depth-dependent D is offered for FractalProblem)")
        self._validate()

    noise = None
    deterministic = True


Problem = FractalProblem | FractionalProblem
