"""Initial particle states of Simulations 1 and 2 (Section 3), reproducible from a seed.

Particles sit on a regular grid in the plane's frame (x down-slope, y across, z normal, base at
z = 0), node (i, j, k) at ((i + 1/2) s, (j + 1/2) s, (k + 1/2) s), so the grid fills the box
[0, nx s] x [0, ny s] x [0, nz s] (see :func:`container`).

"Varied in a range of r (normally distributed)" (Section 3) is read as a normal law whose
central 95 % (+-2 sigma) spans the range, i.e. sigma = r / 4, clipped at +-3.5 sigma.  For the
masses (r = 40 %) this gives m in [0.65, 1.35] m0 = [0.0046, 0.0095] for m0 = 0.007, the range
the paper quotes (~[0.0048, 0.0097]); for the positions (r = 20 % of the spacing) each
coordinate moves by N(0, (0.05 s)^2), clipped at +-0.175 s.  Centres are then clipped into the
container (z >= R, R <= x <= nx s - R, R <= y <= ny s - R).  No pair may end closer than
``min_fraction`` times its contact distance (D for eq. 10, R_i + R_j for eq. 11): offending
pairs get both jitters redrawn until none is left (the r^-2 repulsion explodes otherwise).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dem.errors import ParameterError, Range

CLIP_SIGMAS = 3.5


def container(nx: int, ny: int, spacing: float = 1.0) -> tuple[float, float]:
    """(container_length, container_width) of the box that holds an (nx, ny, nz) grid."""
    return nx * spacing, ny * spacing


_INF = float("inf")
_POSITIVE = Range(0, _INF, lo_open=True, hi_open=True)
_COUNT = Range(1, _INF, hi_open=True, integer=True)

RANGES: dict[str, Range] = {
    "nx": _COUNT, "ny": _COUNT, "nz": _COUNT,
    "spacing": _POSITIVE,  # and >= min_fraction x the contact distance
    "m0": _POSITIVE, "radius": _POSITIVE, "density": _POSITIVE, "r_min": _POSITIVE,
    "jitter": Range(0, 0.5), "mass_range": Range(0, 1.0), "min_fraction": Range(0, 0.95),
}
"""The range of each number of :func:`simulation1` / :func:`simulation2` (what they check;
``r_max`` has none of its own: it must be >= ``r_min``). The scene key reference reads it."""


def check_parameter(builder: str, name: str, value: object) -> None:
    """Check one parameter of ``builder`` ("simulation1" / "simulation2") against
    :data:`RANGES`; raises the :class:`~dem.errors.ParameterError` the builder would raise."""
    r = RANGES[name]
    kinds = (int, np.integer) if r.integer else (int, float)
    if not (isinstance(value, kinds) and not isinstance(value, (bool, np.bool_))
            and r.contains(value)):
        extra = " (an integer)" if r.integer else ""
        raise ParameterError(f"{name}={value!r} is outside the valid range {r.text()}{extra}",
                             builder, name, value, f"in {r.text()}{extra}")


def _below(builder: str, name: str, value: float, lo: str, why: str) -> ParameterError:
    """The refusal of a value below a bound set by another parameter."""
    allowed = f"in [{lo}, inf){why}"
    return ParameterError(f"{name}={value!r} is outside the valid range [{lo}, inf){why}",
                          builder, name, value, allowed)


def _clipped_normal(rng: np.random.Generator, sigma: float, size: tuple[int, ...]) -> np.ndarray:
    return np.clip(rng.normal(0.0, 1.0, size), -CLIP_SIGMAS, CLIP_SIGMAS) * sigma


def grid(nx: int, ny: int, nz: int, spacing: float = 1.0) -> np.ndarray:
    """Regular grid nodes ((i + 1/2) s, (j + 1/2) s, (k + 1/2) s), x fastest... z slowest."""
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return (np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) + 0.5) * spacing


def jittered(nodes: np.ndarray, radii: np.ndarray, box: tuple[float, float], spacing: float,
             jitter: float, rng: np.random.Generator, min_fraction: float,
             contact: str = "diameter", max_rounds: int = 200) -> np.ndarray:
    """Jitter grid nodes by N(0, (jitter s / 4)^2) per coordinate and enforce the minimum gap.

    ``contact="diameter"`` measures the gap against 2 max(R) (eq. 10), ``"sum"`` against
    R_i + R_j (eq. 11).  Raises RuntimeError if the minimum cannot be met in ``max_rounds``.
    """
    n = len(nodes)
    sigma = jitter * spacing / 4.0
    lx, wy = box

    def place(idx: np.ndarray, out: np.ndarray) -> None:
        p = nodes[idx] + _clipped_normal(rng, sigma, (len(idx), 3))
        r = radii[idx]
        p[:, 0] = np.clip(p[:, 0], r, lx - r)
        p[:, 1] = np.clip(p[:, 1], r, wy - r)
        p[:, 2] = np.maximum(p[:, 2], r)
        out[idx] = p

    pos = np.empty((n, 3))
    place(np.arange(n), pos)
    rmax = float(radii.max())
    for _ in range(max_rounds):
        pairs = cKDTree(pos).query_pairs(min_fraction * 2.0 * rmax, output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            sig = 2.0 * rmax if contact == "diameter" else radii[pairs[:, 0]] + radii[pairs[:, 1]]
            pairs = pairs[d < min_fraction * sig]
        if not len(pairs):
            return pos
        place(np.unique(pairs.ravel()), pos)  # both members: no particle stays boxed in
    raise RuntimeError(f"could not keep pairs >= {min_fraction} x contact apart in {max_rounds} "
                       "rounds; lower jitter or min_fraction")


def simulation1(nx: int, ny: int, nz: int, seed: int = 0, spacing: float = 1.0,
                m0: float = 0.007, *, radius: float = 0.5, jitter: float = 0.2,
                mass_range: float = 0.4, min_fraction: float = 0.7
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulation 1 (Section 3.1): equal radii, masses m0 (1 + N(0, (mass_range/4)^2)).

    Positions are the grid jittered by ``jitter`` (20 %) of the spacing (normal); masses are
    clipped at +-3.5 sigma (default [0.65, 1.35] m0).  No pair is closer than
    ``min_fraction`` D = 0.7 (D = 2 radius).  Returns (positions (N, 3), radii (N,), masses (N,)).
    """
    for name, v in (("nx", nx), ("ny", ny), ("nz", nz), ("spacing", spacing), ("m0", m0),
                    ("radius", radius), ("jitter", jitter), ("mass_range", mass_range),
                    ("min_fraction", min_fraction)):
        check_parameter("simulation1", name, v)
    if spacing < 2 * radius * min_fraction:
        raise _below("simulation1", "spacing", spacing, f"{2 * radius * min_fraction}",
                     " (min_fraction x diameter)")
    rng = np.random.default_rng(seed)
    nodes = grid(nx, ny, nz, spacing)
    n = len(nodes)
    radii = np.full(n, float(radius))
    masses = m0 * (1.0 + _clipped_normal(rng, mass_range / 4.0, (n,)))
    pos = jittered(nodes, radii, container(nx, ny, spacing), spacing, jitter, rng, min_fraction,
                   "diameter")
    return pos, radii, masses


def simulation2(nx: int, ny: int, nz: int, seed: int = 0, density: float = 8e-3, *,
                r_min: float = 0.5, r_max: float = 0.6666, spacing: float | None = None,
                jitter: float = 0.2, min_fraction: float = 0.7
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulation 2 (Section 3.2): radii ~ U[r_min, r_max], masses density 4/3 pi R^3.

    With the defaults the masses lie in [0.0042, 0.0099] as printed.  The grid spacing defaults
    to 2 r_max (largest particles just touch); positions are jittered as in
    :func:`simulation1` and no pair is closer than ``min_fraction`` (R_i + R_j).
    """
    for name, v in (("nx", nx), ("ny", ny), ("nz", nz), ("density", density),
                    ("r_min", r_min)):
        check_parameter("simulation2", name, v)
    if not (isinstance(r_max, (int, float)) and not isinstance(r_max, bool) and r_max >= r_min):
        raise _below("simulation2", "r_max", r_max, f"r_min={r_min}", "")
    spacing = 2.0 * r_max if spacing is None else spacing
    for name, v in (("spacing", spacing), ("jitter", jitter), ("min_fraction", min_fraction)):
        check_parameter("simulation2", name, v)
    if spacing < 2 * r_max * min_fraction:
        raise _below("simulation2", "spacing", spacing, f"{2 * r_max * min_fraction}",
                     " (min_fraction x 2 r_max)")
    rng = np.random.default_rng(seed)
    nodes = grid(nx, ny, nz, spacing)
    n = len(nodes)
    radii = rng.uniform(r_min, r_max, n)
    masses = density * 4.0 / 3.0 * np.pi * radii**3
    pos = jittered(nodes, radii, container(nx, ny, spacing), spacing, jitter, rng, min_fraction,
                   "sum")
    return pos, radii, masses
