"""The data of infinite-slope soil columns in SI units: the problem of methods ``"iverson"`` and
``"srivastava-yeh"`` (TRIGRS 2.1's physics, Baum et al. 2008, 2010).

One :class:`SlopeProblem` holds ``ncell`` columns (grid cells) at once: every per-cell field is
a number (the same in every cell) or a 1-D array of length ``ncell``. Depths ``Z`` are vertical,
measured down from the ground surface (as TRIGRS measures them), the slope angle ``delta`` of
each cell is in radians. Units: metres, seconds (``Ks``, rain and the background flux in m/s,
``D0`` in m^2/s, Gardner's ``alpha`` in 1/m); water contents are volume fractions.

Rain: ``(start_time [s], intensity [m/s])`` periods, each lasting until the next start (zero
before the first, the last one forever; end a storm with a ``(t_end, 0.0)`` period); an
intensity is a number or an (ncell,) array. The surface takes at most ``Ks``: the infiltration
of period n is ``I_n = min(rain_n, Ks)`` (the excess runs off, as TRIGRS's ``rnoff`` does
without routing; :func:`hydro.routing.route_runoff` computes the infiltration with run-on from
upslope cells, which then is the rain given here).

The steady background infiltration ``Iz`` (TRIGRS's ``rizero``, I_ZLT of Iverson 2000) sets
the initial pressure head ``psi0 = beta (Z - d)`` below the water table at depth ``d``, with
Iverson's ``beta = cos^2(delta) - Iz/Ks`` (``flow="gener"``; ``"slope"``: cos^2(delta), flow
parallel to the slope; ``"hydro"``: 1, hydrostatic). As TRIGRS's ``steady`` does, a background
ratio ``Iz/Ks >= cos^2(delta)`` (an inverted water table) is replaced by ``cos(delta)``, which
sets beta = 0 (pressure heads of such a cell are zero at most).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError

FLOWS = ("gener", "slope", "hydro")
BASES = ("infinite", "finite")
_OWNER = "SlopeProblem"


def _number(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_))


def _fail(name: str, value: object, allowed: str) -> None:
    raise ParameterError(f"{name}={value!r} is invalid: {name} must be {allowed}", _OWNER,
                         name, value, allowed)


def _cells(name: str, value: object, allowed: str, ok) -> np.ndarray:
    """``value`` as a float array (0-D or 1-D) whose every entry passes ``ok`` (else
    ParameterError naming ``name``)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim > 1 or arr.size == 0 or isinstance(value, (bool, np.bool_)) \
            or (arr.ndim == 0 and not _number(value)) or not bool(np.all(ok(arr))):
        _fail(name, value, f"{allowed} (a number or a 1-D array, one per cell)")
    return arr


@dataclass(frozen=True)
class SlopeProblem:
    """``ncell`` infinite-slope columns (module docstring: units, rain, background flux).

    ``slope``: delta [rad], in [0, pi/2); ``z_max``: the column depth Z_max [m] > 0 (the
    impermeable base of ``base="finite"``, the deepest node otherwise); ``water_table``: the
    initial water-table depth d [m] >= 0; ``Ks`` [m/s] > 0; ``D0``: the saturated hydraulic
    diffusivity [m^2/s] > 0 (TRIGRS's ``diffus``); ``theta_s``: saturated water content;
    ``rain``: ``(start, intensity)`` periods; ``Iz``: steady background infiltration [m/s]
    (negative: exfiltration); ``base``: ``"infinite"`` or ``"finite"`` (impermeable at
    ``z_max``); ``flow``: ``"gener"``, ``"slope"`` or ``"hydro"`` (beta); ``theta_r`` and
    ``alpha`` (Gardner's alpha [1/m] > 0; 0 in a cell without one): the unsaturated soil of
    method ``"srivastava-yeh"`` (None: saturated model only); ``zmin``: depth of the first
    node [m] (TRIGRS's ``zmin``; node j of cell i lies at ``zmin + j (z_max_i - zmin) /
    nz``). Raises :class:`hydro.errors.ParameterError` naming an invalid field.
    """

    slope: float | np.ndarray
    z_max: float | np.ndarray
    water_table: float | np.ndarray
    Ks: float | np.ndarray
    D0: float | np.ndarray
    theta_s: float | np.ndarray
    rain: Sequence[tuple[float, float | np.ndarray]] = ((0.0, 0.0),)
    Iz: float | np.ndarray = 0.0
    base: str = "infinite"
    flow: str = "gener"
    theta_r: float | np.ndarray | None = None
    alpha: float | np.ndarray | None = None
    zmin: float = 0.0
    _a: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a: dict[str, np.ndarray] = {}
        a["slope"] = _cells("slope", self.slope, "finite angles in [0, pi/2) radians",
                            lambda v: np.isfinite(v) & (v >= 0) & (v < math.pi / 2))
        a["z_max"] = _cells("z_max", self.z_max, "finite depths > 0 [m]",
                            lambda v: np.isfinite(v) & (v > 0))
        a["water_table"] = _cells("water_table", self.water_table, "finite depths >= 0 [m]",
                                  lambda v: np.isfinite(v) & (v >= 0))
        a["Ks"] = _cells("Ks", self.Ks, "finite conductivities > 0 [m/s]",
                         lambda v: np.isfinite(v) & (v > 0))
        a["D0"] = _cells("D0", self.D0, "finite diffusivities > 0 [m^2/s]",
                         lambda v: np.isfinite(v) & (v > 0))
        a["theta_s"] = _cells("theta_s", self.theta_s, "finite water contents in (0, 1]",
                              lambda v: np.isfinite(v) & (v > 0) & (v <= 1))
        a["Iz"] = _cells("Iz", self.Iz, "finite fluxes [m/s]", np.isfinite)
        if (self.theta_r is None) != (self.alpha is None):
            _fail("alpha" if self.alpha is None else "theta_r",
                  self.alpha if self.alpha is None else self.theta_r,
                  "given together with theta_r / alpha (the Gardner soil) or both None")
        if self.theta_r is not None:
            a["theta_r"] = _cells("theta_r", self.theta_r, "finite water contents >= 0",
                                  lambda v: np.isfinite(v) & (v >= 0))
            a["alpha"] = _cells("alpha", self.alpha, "finite numbers >= 0 [1/m] (0: a cell "
                                "without an unsaturated zone)",
                                lambda v: np.isfinite(v) & (v >= 0))
        if self.base not in BASES:
            _fail("base", self.base, f"one of {list(BASES)}")
        if self.flow not in FLOWS:
            _fail("flow", self.flow, f"one of {list(FLOWS)}")
        if not (_number(self.zmin) and math.isfinite(self.zmin) and self.zmin >= 0):
            _fail("zmin", self.zmin, "a finite depth >= 0 [m]")
        starts, rates = self._periods(self.rain)
        sizes = {v.size for v in a.values() if v.ndim == 1} | {r.size for r in rates
                                                              if np.ndim(r) == 1}
        if len(sizes) > 1:
            _fail("slope", self.slope, f"arrays of one length (got lengths {sorted(sizes)})")
        n = sizes.pop() if sizes else 1
        cells = {k: np.broadcast_to(v, (n,)).astype(float) for k, v in a.items()}
        if "theta_r" in cells and np.any((cells["theta_r"] >= cells["theta_s"])
                                         & (cells["alpha"] > 0)):
            _fail("theta_r", self.theta_r, "below theta_s in every cell with alpha > 0")
        if np.any(self.zmin >= cells["z_max"]):
            _fail("zmin", self.zmin, "shallower than z_max in every cell")
        cells["starts"] = starts
        cells["rain"] = np.stack([np.broadcast_to(r, (n,)).astype(float) for r in rates])
        object.__setattr__(self, "_a", cells)

    @staticmethod
    def _periods(rain: object) -> tuple[np.ndarray, list]:
        allowed = ("a non-empty list of (start_time [s], intensity [m/s]) pairs, start times "
                   "finite, >= 0 and strictly increasing, intensities finite numbers >= 0 or "
                   "1-D arrays of them (one per cell)")
        try:
            pairs = [(p[0], p[1]) for p in rain]  # type: ignore[union-attr]
            ok = len(pairs) > 0 and all(len(p) == 2 for p in rain)  # type: ignore[union-attr]
        except (TypeError, IndexError, KeyError):
            pairs, ok = [], False
        rates = []
        if ok:
            for s, r in pairs:
                try:
                    rv = np.asarray(r, dtype=float)
                except (TypeError, ValueError):
                    ok = False
                    break
                ok = ok and _number(s) and math.isfinite(float(s)) and s >= 0 and \
                    rv.ndim <= 1 and rv.size > 0 and bool(np.all(np.isfinite(rv) & (rv >= 0)))
                rates.append(rv)
        starts = np.array([float(s) for s, _ in pairs]) if ok else np.zeros(0)
        if not ok or np.any(np.diff(starts) <= 0):
            _fail("rain", rain, allowed)
        return starts, rates

    # --- cells ---------------------------------------------------------------------------------
    @property
    def ncell(self) -> int:
        """The number of columns."""
        return int(self._a["slope"].size)

    def cells(self, name: str) -> np.ndarray:
        """The (ncell,) array of a per-cell field (``"slope"``, ``"Ks"``, ...)."""
        return self._a[name]

    @property
    def unsaturated(self) -> np.ndarray:
        """(ncell,) bool: the cells with a Gardner soil (``theta_r`` and ``alpha > 0``)."""
        if "alpha" not in self._a:
            return np.zeros(self.ncell, dtype=bool)
        return self._a["alpha"] > 0

    @property
    def L(self) -> float:  # noqa: N802 - the stepper contract's column length
        """The deepest column's depth [m] (the driver's node set spans [0, L])."""
        return float(np.max(self._a["z_max"]))

    def nodes(self, nz: int) -> np.ndarray:
        """(ncell, nz+1) node depths [m]: ``zmin + j (z_max - zmin)/nz`` (TRIGRS's grid)."""
        zm = self._a["z_max"][:, None]
        return self.zmin + (zm - self.zmin) * (np.arange(nz + 1) / nz)

    # --- rain ----------------------------------------------------------------------------------
    @property
    def starts(self) -> np.ndarray:
        """(nper,) start times t_n of the rain periods [s]."""
        return self._a["starts"]

    @property
    def ends(self) -> np.ndarray:
        """(nper,) end times t_{n+1} (the next start; inf for the last period)."""
        return np.append(self._a["starts"][1:], math.inf)

    @property
    def rain_rates(self) -> np.ndarray:
        """(nper, ncell) rain intensities [m/s]."""
        return self._a["rain"]

    @property
    def infiltration(self) -> np.ndarray:
        """(nper, ncell) infiltration I_n = min(rain_n, Ks) [m/s] (module docstring)."""
        return np.minimum(self._a["rain"], self._a["Ks"])

    @property
    def rain_duration(self) -> float:
        """The time after which it never rains again in any cell (inf if the last period
        rains; 0 if it never rains)."""
        wet = np.any(self._a["rain"] > 0, axis=1)
        if wet[-1]:
            return math.inf
        idx = np.flatnonzero(wet)
        return float(self.ends[idx[-1]]) if idx.size else 0.0

    # --- the steady state ----------------------------------------------------------------------
    @property
    def background_ratio(self) -> np.ndarray:
        """(ncell,) Iz/Ks, replaced by cos(delta) where it reaches cos^2(delta) (TRIGRS's
        ``steady``: no inverted water table)."""
        c = np.cos(self._a["slope"])
        r = self._a["Iz"] / self._a["Ks"]
        return np.where(r >= c * c, c, r)

    @property
    def beta(self) -> np.ndarray:
        """(ncell,) Iverson's beta: cos^2(delta) - Iz/Ks ("gener"), cos^2(delta) ("slope") or
        1 ("hydro"); 0 where the background ratio was replaced (TRIGRS: where
        |cos(delta) - Iz/Ks| < 1e-6)."""
        c = np.cos(self._a["slope"])
        r = self.background_ratio
        b = {"gener": c * c - r, "slope": c * c, "hydro": np.ones_like(c)}[self.flow]
        return np.where(np.abs(c - r) < 1e-6, 0.0, b)

    # --- what the stepper contract reads -------------------------------------------------------
    @property
    def capacity(self) -> float:
        """The largest water content (the largest theta_s)."""
        return float(np.max(self._a["theta_s"]))

    bounded = True  # theta never exceeds theta_s

    def clip(self, theta: np.ndarray) -> np.ndarray:
        """theta clipped to [0, max theta_s] (the identity on this problem's solutions)."""
        return np.clip(theta, 0.0, self.capacity)
