"""The physics the analysis evaluates on a run: the effective velocity of eq. 18/19, trigger
intervals and energies, the segregation counter, triggering windows, the DEM constants of a
summary.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

log = logging.getLogger(__name__)




_TABLE1 = {"phi": math.radians(60.0), "gamma": 0.01, "g": 1.0}
EARLY_FRACTION = 0.10
END_FRACTION = 0.95
FAILURE_FRACTION = 0.50
MIN_EARLY_INCREMENTS = 100
LARGE_RADIUS = (0.62, 0.6667)  # paper: "range ~[0.62, 0.6666]"; 0.6667 keeps r = 2/3
N_LAYERS = 4


def effective_terminal_velocity(
    m: float, mu_D: float, phi: float, gamma: float, g: float = 1.0
) -> float:
    """Steady velocity of eq. 19, ``<m> g (sin phi - <mu_D> cos phi) / gamma``.

    ``phi`` in radians; ``gamma > 0`` (viscosity of eq. 12), ``m > 0``.
    """
    if not gamma > 0:
        raise ValueError(f"gamma={gamma} must be > 0")
    if not m > 0:
        raise ValueError(f"m={m} must be > 0")
    return m * g * (math.sin(phi) - mu_D * math.cos(phi)) / gamma


def effective_velocity(
    t: np.ndarray | float,
    v0: float,
    m: float,
    mu_D: float,
    phi: float,
    gamma: float,
    g: float = 1.0,
) -> np.ndarray:
    """Eq. 19: velocity of the effective 1D model of eq. 18.

    ``dv/dt = g sin phi - mu_D g cos phi - gamma v / m`` is solved by

    ``v(t) = (v0 - v_inf) exp(-gamma t / m) + v_inf`` with ``v_inf`` from
    :func:`effective_terminal_velocity`; ``t`` is measured from the failure instant (``v(0) = v0``),
    ``phi`` in radians, ``m`` = <m>, ``mu_D`` = <mu_D> (eqs. 17-18).
    """
    v_inf = effective_terminal_velocity(m, mu_D, phi, gamma, g)
    t = np.asarray(t, dtype=float)
    return (v0 - v_inf) * np.exp(-gamma * t / m) + v_inf


def integrate_eq18(t: np.ndarray, v0: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 18 with time-varying coefficients, ``dv/dt = a(t) - b(t) v``, ``v(t[0]) = v0``.

    ``a``, ``b`` are sampled at the (increasing) times ``t``; on each interval they are replaced
    by their trapezoid means and that constant-coefficient step is taken exactly
    (``v' = v exp(-b h) + a h (1 - exp(-b h)) / (b h)``, eq. 19 over one interval). So constant
    coefficients reproduce eq. 19 to round-off, and smooth ones converge at second order in
    the sampling interval (both tested). ``b >= 0`` (viscosity over a mass).
    """
    t = np.asarray(t, dtype=float)
    a = np.broadcast_to(np.asarray(a, dtype=float), t.shape)
    b = np.broadcast_to(np.asarray(b, dtype=float), t.shape)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t has shape {t.shape}; need a non-empty 1-D array")
    h = np.diff(t)
    if np.any(~(h > 0)):
        raise ValueError("t must be strictly increasing")
    if np.any(~np.isfinite(a)) or np.any(~(b >= 0)):
        raise ValueError("a must be finite and b finite and >= 0 at every sample")
    am = 0.5 * (a[1:] + a[:-1])
    x = 0.5 * (b[1:] + b[:-1]) * h
    decay = np.exp(-x)
    small = x < 1e-8
    phi1 = np.where(small, 1.0 - 0.5 * x, -np.expm1(-x) / np.where(small, 1.0, x))
    v = np.empty_like(t)
    v[0] = float(v0)
    for k in range(h.size):
        v[k + 1] = v[k] * decay[k] + am[k] * h[k] * phi1[k]
    return v


def applied_coefficients(
    ts: dict[str, np.ndarray], n_particles: int, phi: float, gamma: float, g: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of eq. 18 for the mean v_x over *all* particles, as the particle model applies
    its forces, from the time-series columns of ``dem.effective.applied_terms``.

    Only mobile particles move, gravity gives each the acceleration g sin(phi) whatever its mass,
    mu_D acts only on those touching the base and viscosity is gamma v / M with the wet mass, so
    ``d<v_x>/dt = f_mob g (sin phi - f_base <mu_D>_base cos phi) - gamma <v_x> / <M>_mob`` up
    to the internal forces and walls, with ``f_mob = n_mobile / N``. Rows without a mobile
    particle have a = 0 and a wet mass interpolated from the rows that have one.
    """
    if n_particles <= 0:
        raise ValueError(f"n_particles={n_particles} must be > 0")
    f_mob = np.asarray(ts["n_mobile"], dtype=float) / n_particles
    f_base = np.nan_to_num(np.asarray(ts["base_fraction"], dtype=float), nan=0.0)
    mu = np.asarray(ts["mean_mu_D_base"], dtype=float)
    mu_eff = np.where(f_base > 0, f_base * np.nan_to_num(mu, nan=0.0), 0.0)
    a = np.where(f_mob > 0, f_mob * g * (math.sin(phi) - mu_eff * math.cos(phi)), 0.0)
    m = np.asarray(ts["mobile_wet_mass"], dtype=float)
    ok = np.isfinite(m) & (m > 0)
    if not ok.any():
        raise ValueError("mobile_wet_mass has no finite positive value")
    t = np.asarray(ts["time"], dtype=float)
    m = np.where(ok, m, np.interp(t, t[ok], m[ok]))
    return a, gamma / m


def trigger_intervals(trigger_times: np.ndarray) -> np.ndarray:
    """Intervals between successive trigger events (Figs. 8, 15): sorted finite times, diffs > 0.

    Simultaneous triggers (same step) form one event, hence only positive differences.
    """
    t = np.asarray(trigger_times, dtype=float)
    t = np.sort(t[np.isfinite(t) & (t >= 0)])
    d = np.diff(t)
    return d[d > 0]


def trigger_event_energies(
    time: np.ndarray, energy: np.ndarray, trigger_times: np.ndarray, tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, int]:
    """The mean kinetic energy sampled at successive trigger events (Sec. 3.1: "the mean
    energy in correspondence of the time of subsequent particle triggering"; Figs. 9-10, 16-17).

    A trigger event is a distinct finite trigger time (particles triggered in one step are one
    event); its energy is that of the first row at or after it (``time >= t_event - tol``).
    Events falling between the same two rows share that row and count once, so the sampling
    is exact only when the series has a row at every step (``output.timeseries_every = 1``).
    Returns (row times, energies, number of distinct events); the increments between
    consecutive trigger events are ``np.diff`` of the energies.
    """
    time = np.asarray(time, dtype=float)
    energy = np.asarray(energy, dtype=float)
    if time.shape != energy.shape:
        raise ValueError(f"time and energy shapes differ: {time.shape} vs {energy.shape}")
    if np.any(np.diff(time) < 0):
        raise ValueError("time must be sorted")
    tt = np.asarray(trigger_times, dtype=float)
    ev = np.unique(tt[np.isfinite(tt) & (tt >= 0)])
    rows = np.searchsorted(time, ev - tol, side="left")
    rows = np.unique(rows[rows < time.size])
    rows = rows[np.isfinite(energy[rows])]
    return time[rows], energy[rows], int(ev.size)


def count_large_by_layer(
    z: np.ndarray,
    radius: np.ndarray,
    n_layers: int = N_LAYERS,
    r_range: tuple[float, float] = LARGE_RADIUS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segregation statistic of Fig. 14: large particles in ``n_layers`` equal-thickness layers.

    The layers split ``[min z, max z]`` of the configuration (z normal to the slope) into equal
    slabs, layer 1 at the bottom; a particle is large when ``r_range[0] <= radius <= r_range[1]``.
    Returns (layer edges (n_layers + 1,), large count per layer, all particles per layer).
    """
    if n_layers < 1:
        raise ValueError(f"n_layers={n_layers} must be >= 1")
    z = np.asarray(z, dtype=float)
    r = np.asarray(radius, dtype=float)
    if z.shape != r.shape:
        raise ValueError(f"z and radius shapes differ: {z.shape} vs {r.shape}")
    if z.size == 0:
        raise ValueError("z is empty: no particles")
    lo, hi = float(np.min(z)), float(np.max(z))
    if hi <= lo:
        hi = lo + 1.0
    edges = np.linspace(lo, hi, n_layers + 1)
    layer = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, n_layers - 1)
    large = (r >= r_range[0]) & (r <= r_range[1])
    n_large = np.bincount(layer[large], minlength=n_layers)
    n_all = np.bincount(layer, minlength=n_layers)
    return edges, n_large, n_all


def segregation_test(
    n_large: np.ndarray,
    n_all: np.ndarray,
    low: str = "low (bottom layers)",
    high: str = "high (top layers)",
) -> tuple[float, str]:
    """Is the large fraction layer-dependent? Chi-square test of homogeneity (Fig. 14 check).

    Counts of large particles fall upwards whenever the mass thins upwards; segregation means the
    *fraction* of large particles changes with height. Returns (p, one-line verdict); p is NaN
    when fewer than two layers are populated or no layer holds both kinds.
    """
    from scipy.stats import chi2_contingency

    n_large = np.asarray(n_large, dtype=float)
    n_all = np.asarray(n_all, dtype=float)
    keep = n_all > 0
    table = np.vstack([n_large[keep], n_all[keep] - n_large[keep]])
    if keep.sum() < 2 or np.any(table.sum(axis=1) == 0):
        return float("nan"), "too few populated layers for a test of segregation."
    p = float(chi2_contingency(table)[1])
    frac = table[0] / n_all[keep]
    if p < 0.05:
        where = low if frac[0] > frac[-1] else high
        return (
            p,
            f"the large fraction is not uniform: large particles are over-represented {where}.",
        )
    return p, (
        "the large fraction is the same in every slab within noise: changing counts reflect how "
        "many particles each slab holds, not segregation."
    )


def first_time_fraction(
    time: np.ndarray, n_mobile: np.ndarray, n_particles: int, fraction: float
) -> float | None:
    """First time at which ``n_mobile / n_particles >= fraction`` (``None`` if never)."""
    if n_particles <= 0 or time.size == 0:
        return None
    hit = np.nonzero(np.asarray(n_mobile, dtype=float) >= fraction * n_particles - 1e-9)[0]
    return float(time[hit[0]]) if hit.size else None


@dataclass
class Windows:
    """Times that delimit the triggering phases (module docstring)."""

    t_first: float | None = None
    t_last: float | None = None
    t_10: float | None = None
    t_95: float | None = None
    t_end: float | None = None
    t_failure: float | None = None
    failure_rule: str = ""

    def as_dict(self) -> dict[str, Any]:
        """Plain dictionary."""
        return dict(self.__dict__)


def triggering_windows(
    ts: dict[str, np.ndarray] | None, trigger_times: np.ndarray | None, n_particles: int
) -> Windows:
    """The phase times: first/last trigger, 10 %, 50 % and 95 % mobile, end of triggering."""
    w = Windows()
    tt = np.asarray(trigger_times if trigger_times is not None else [], dtype=float)
    tt = tt[np.isfinite(tt) & (tt >= 0)]
    if tt.size:
        w.t_first, w.t_last = float(tt.min()), float(tt.max())
    t50 = None
    if ts is not None and ts["time"].size:
        t, nm = ts["time"], ts["n_mobile"]
        w.t_10 = first_time_fraction(t, nm, n_particles, EARLY_FRACTION)
        w.t_95 = first_time_fraction(t, nm, n_particles, END_FRACTION)
        t50 = first_time_fraction(t, nm, n_particles, FAILURE_FRACTION)
        if w.t_first is None:
            w.t_first = first_time_fraction(t, nm, n_particles, 1e-12 / max(n_particles, 1))
            if w.t_first is not None and not np.any(nm > 0):
                w.t_first = None
    ends = [x for x in (w.t_last, w.t_95) if x is not None]
    w.t_end = min(ends) if ends else None
    if t50 is not None:
        w.t_failure, w.failure_rule = t50, "first time 50 % of the particles are mobile"
    elif w.t_first is not None:
        w.t_failure, w.failure_rule = w.t_first, "first trigger (50 % mobile never reached)"
    return w


def _find_number(d: dict, names: tuple[str, ...]) -> tuple[str, float] | None:
    for n in names:
        v = d.get(n)
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, int | float) and math.isfinite(v):
            return n, float(v)
    return None


def _exchange_interval(summary: dict[str, Any]) -> int | None:
    scene = summary.get("scene") if isinstance(summary.get("scene"), dict) else {}
    cpl = scene.get("coupling") if isinstance(scene.get("coupling"), dict) else {}
    v = cpl.get("exchange_interval")
    return int(v) if isinstance(v, int | float) and not isinstance(v, bool) and v > 0 else None


def dem_constants(summary: dict[str, Any]) -> dict[str, Any]:
    """Slope angle phi (radians), viscosity gamma, gravity g and dt from summary.json.

    Looked up in ``dem_config`` and then in ``scene["dem"]`` under the usual names; an angle whose
    key ends in ``_rad`` is radians, one ending in ``_deg`` (or larger than pi/2) degrees. A value
    not found falls back to Table 1 and is listed under ``"defaults"``.
    """
    sources = []
    cfg = summary.get("dem_config") if isinstance(summary.get("dem_config"), dict) else {}
    scene = summary.get("scene") if isinstance(summary.get("scene"), dict) else {}
    sdem = scene.get("dem") if isinstance(scene.get("dem"), dict) else {}
    if isinstance(cfg, dict):
        sources.append(("dem_config", cfg))
    sources.append(("scene.dem", sdem))
    wanted = {
        "phi": (
            "slope_deg",
            "slope_angle_deg",
            "slope",
            "slope_angle",
            "phi_deg",
            "phi",
            "slope_rad",
            "phi_rad",
            "varphi",
        ),
        "gamma": ("gamma", "viscosity", "gamma_visc", "viscosity_gamma"),
        "g": ("g", "gravity_acceleration", "gravity_acc", "gravity"),
        "dt": ("dt", "time_step", "timestep"),
    }
    out: dict[str, Any] = {"defaults": [], "keys": {}}
    for q, names in wanted.items():
        found = None
        for sname, d in sources:
            hit = _find_number(d, names)
            if hit:
                found = (f"{sname}.{hit[0]}", hit[1], hit[0])
                break
        if found is None:
            if q in _TABLE1:
                out[q] = _TABLE1[q]
                out["defaults"].append(q)
            else:
                out[q] = None
            continue
        key, val, name = found
        if q == "phi":
            deg = name.endswith("_deg") or (not name.endswith("_rad") and val > math.pi / 2)
            val = math.radians(val) if deg else val
        out[q] = val
        out["keys"][q] = key
    return out












