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

CLIP_SIGMAS = 3.5


def container(nx: int, ny: int, spacing: float = 1.0) -> tuple[float, float]:
    """(container_length, container_width) of the box that holds an (nx, ny, nz) grid."""
    return nx * spacing, ny * spacing


def _check_counts(nx: int, ny: int, nz: int) -> None:
    for name, v in (("nx", nx), ("ny", ny), ("nz", nz)):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name}={v!r} is outside the valid range [1, inf) (an integer)")


def _positive(name: str, v: float) -> None:
    if not (isinstance(v, (int, float)) and v > 0 and np.isfinite(v)):
        raise ValueError(f"{name}={v!r} is outside the valid range (0, inf)")


def _fraction(name: str, v: float, hi: float) -> None:
    if not (isinstance(v, (int, float)) and 0 <= v <= hi):
        raise ValueError(f"{name}={v!r} is outside the valid range [0, {hi}]")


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
    _check_counts(nx, ny, nz)
    _positive("spacing", spacing)
    _positive("m0", m0)
    _positive("radius", radius)
    _fraction("jitter", jitter, 0.5)
    _fraction("mass_range", mass_range, 1.0)
    _fraction("min_fraction", min_fraction, 0.95)
    if spacing < 2 * radius * min_fraction:
        raise ValueError(f"spacing={spacing!r} is outside the valid range "
                         f"[{2 * radius * min_fraction}, inf) (min_fraction x diameter)")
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
    _check_counts(nx, ny, nz)
    _positive("density", density)
    _positive("r_min", r_min)
    if not (isinstance(r_max, (int, float)) and r_max >= r_min):
        raise ValueError(f"r_max={r_max!r} is outside the valid range [r_min={r_min}, inf)")
    spacing = 2.0 * r_max if spacing is None else spacing
    _positive("spacing", spacing)
    _fraction("jitter", jitter, 0.5)
    _fraction("min_fraction", min_fraction, 0.95)
    if spacing < 2 * r_max * min_fraction:
        raise ValueError(f"spacing={spacing!r} is outside the valid range "
                         f"[{2 * r_max * min_fraction}, inf) (min_fraction x 2 r_max)")
    rng = np.random.default_rng(seed)
    nodes = grid(nx, ny, nz, spacing)
    n = len(nodes)
    radii = rng.uniform(r_min, r_max, n)
    masses = density * 4.0 / 3.0 * np.pi * radii**3
    pos = jittered(nodes, radii, container(nx, ny, spacing), spacing, jitter, rng, min_fraction,
                   "sum")
    return pos, radii, masses
