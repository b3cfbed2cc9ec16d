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

import math
from dataclasses import dataclass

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

@dataclass(frozen=True)
class Parameter:
    """What is known about a parameter of the builders, in one place (its default is the
    builder's keyword default): its meaning ``doc``, its ``unit`` (a dimension such as
    "length", "dimensionless", or what a model-only quantity is), its valid ``range`` (checked
    by the builders: :data:`RANGES`) and ``scene`` = (lo, hi), the tighter bounds a scene may
    ask for (None: the range's ends)."""

    doc: str
    unit: str
    range: Range | None = None
    scene: tuple[float | None, float | None] | None = None


_MASS = "mass (model: a particle of diameter 1 weighs ~0.007)"

PARAMETERS: dict[str, Parameter] = {
    "spacing": Parameter("lattice spacing of the initial grid (>= min_fraction x the contact "
                         "distance)", "length", _POSITIVE, (1e-3, 100.0)),
    "m0": Parameter("mean particle mass (simulation1)", _MASS, _POSITIVE, (None, 1e3)),
    "radius": Parameter("particle radius (simulation1)", "length", _POSITIVE, (1e-3, 10.0)),
    "jitter": Parameter("position jitter, a fraction of the spacing (normal, 95 % within it)",
                        "dimensionless", Range(0, 0.5)),
    "mass_range": Parameter("mass variation, a fraction of m0 (normal, 95 % within it, clipped "
                            "at 3.5 sigma)", "dimensionless", Range(0, 1.0)),
    "min_fraction": Parameter("no pair starts closer than this fraction of its contact "
                              "distance", "dimensionless", Range(0, 0.95)),
    "density": Parameter("mass density, m = density 4/3 pi R^3 (simulation2)",
                         "mass / length^3 (model)", _POSITIVE, (None, 1e3)),
    "r_min": Parameter("smallest radius, R ~ U[r_min, r_max] (simulation2)", "length",
                       _POSITIVE, (1e-3, 10.0)),
    # no range of its own (it must be >= r_min, checked by simulation2): the scene's bounds
    "r_max": Parameter("largest radius (>= r_min; simulation2)", "length", None, (1e-3, 10.0)),
}
"""Every keyword parameter of :func:`simulation1` / :func:`simulation2` (and
:func:`on_terrain`'s lattice): read by the scene key table."""

RANGES: dict[str, Range] = {"nx": _COUNT, "ny": _COUNT, "nz": _COUNT,
                            **{n: p.range for n, p in PARAMETERS.items() if p.range is not None}}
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


#: the default of ``on_terrain``'s ``max_particles`` (~600 B per particle: ~1.2 GB)
MAX_PARTICLES = 2_000_000


def _release_frame(field, release: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t1, t2, n): the frame of the least-squares plane through the release cells' heights:
    t1 down its steepest descent, n its upward normal, t2 = n x t1 (x, y, z of the plane
    frame); (e_x, e_y, e_z) for a horizontal plane."""
    xc, yc = field.centres()
    iy, ix = np.nonzero(release)
    a = np.stack([np.ones(len(ix)), xc[ix] - xc[ix].mean(), yc[iy] - yc[iy].mean()], axis=1)
    coef = np.linalg.lstsq(a, field.filled[iy, ix], rcond=None)[0]
    gx, gy = float(coef[1]), float(coef[2])
    grad = math.hypot(gx, gy)
    if grad < 1e-12:
        return np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    cos = 1.0 / math.sqrt(1.0 + grad * grad)
    sin = grad * cos
    dx, dy = -gx / grad, -gy / grad
    t1 = np.array([dx * cos, dy * cos, -sin])
    n = np.array([-gx * cos, -gy * cos, cos])
    return t1, np.cross(n, t1), n


def _foot(field, p: np.ndarray, nrm: np.ndarray, iterations: int = 8) -> np.ndarray:
    """The points of the surface reached from ``p`` along -``nrm`` (Newton on
    z - s n_z = z_b(x - s n_x, y - s n_y); one step on a plane)."""
    s = np.zeros(len(p))
    for _ in range(iterations):
        q = p - s[:, None] * nrm
        f = q[:, 2] - field.height(q[:, 0], q[:, 1])
        g = field.gradient(q[:, 0], q[:, 1])
        df = -nrm[2] + g[:, 0] * nrm[0] + g[:, 1] * nrm[1]
        df = np.where(np.abs(df) < 1e-6, -1e-6, df)
        s = s - f / df
    return p - s[:, None] * nrm


def _lattice_box(field, rel: np.ndarray, thk: np.ndarray, spacing: float):
    """(layer (ni * nj, 3), nrm, k_lo, k_hi): :func:`on_terrain`'s lattice in the release
    area's mean-plane frame, one layer of nodes and the range of layers it walks."""
    t1, t2, nrm = _release_frame(field, rel)
    h = field.cellsize
    xc, yc = field.centres()
    iy, ix = np.nonzero(rel)
    corners = np.array([(sx, sy) for sx in (-0.5, 0.5) for sy in (-0.5, 0.5)]) * h
    cx = (xc[ix][:, None] + corners[None, :, 0]).ravel()
    cy = (yc[iy][:, None] + corners[None, :, 1]).ravel()
    ref = np.array([xc[ix].mean(), yc[iy].mean(), 0.0])
    ref[2] = float(field.height(ref[0], ref[1]))
    pts = np.stack([cx, cy, field.height(cx, cy)], axis=1) - ref
    u, v, w = pts @ t1, pts @ t2, pts @ nrm
    origin = ref + u.min() * t1 + v.min() * t2
    ni = max(int(math.ceil((u.max() - u.min()) / spacing - 1e-9)), 1)
    nj = max(int(math.ceil((v.max() - v.min()) / spacing - 1e-9)), 1)
    w_lo = float(w.min()) - spacing
    w_hi = float(w.max()) + float(thk[rel].max()) + spacing
    k_lo = int(math.floor(w_lo / spacing))
    k_hi = int(math.ceil(w_hi / spacing))
    return (origin, t1, t2, ni, nj), nrm, k_lo, k_hi


def _lattice_layers(field, rel: np.ndarray, thk: np.ndarray, spacing: float, radius: float):
    """The kept nodes (M, 3) of each layer of :func:`on_terrain`'s lattice that keeps any,
    lowest layer first."""
    from dem.terrain import CELL_OUT

    (origin, t1, t2, ni, nj), nrm, k_lo, k_hi = _lattice_box(field, rel, thk, spacing)
    jj, ii = np.meshgrid(np.arange(nj), np.arange(ni), indexing="ij")
    layer = origin + ((ii.ravel() + 0.5) * spacing)[:, None] * t1 + (
        (jj.ravel() + 0.5) * spacing)[:, None] * t2
    tol = 1e-9 * spacing
    thk_max = float(thk[rel].max())
    for k in range(k_lo, k_hi + 1):
        p = layer + ((k + 0.5) * spacing) * nrm
        # the nodes that can lie in the layer (the test below, with the thickest cell's
        # thickness): only these need their foot, the costly part (each value is the same
        # on any subset, so the nodes kept are the same)
        nz = field.normal(p[:, 0], p[:, 1])[:, 2]
        above = p[:, 2] - field.height(p[:, 0], p[:, 1])
        maybe = (above * nz >= radius - tol) & (above <= thk_max - radius / nz + tol)
        if not maybe.any():
            continue
        p = p[maybe]
        foot = _foot(field, p, nrm)
        cix, ciy = field.cell_index(foot[:, 0], foot[:, 1])
        inside = (cix >= 0) & (cix < field.nx) & (ciy >= 0) & (ciy < field.ny)
        ok = np.zeros(len(p), dtype=bool)
        ok[inside] = rel[ciy[inside], cix[inside]]
        if not ok.any():
            continue
        p = p[ok]
        nz = field.normal(p[:, 0], p[:, 1])[:, 2]
        above = p[:, 2] - field.height(p[:, 0], p[:, 1])
        top = thk[ciy[ok], cix[ok]] - radius / nz
        sel = (above * nz >= radius - tol) & (above <= top + tol) & (
            field.code_at(p[:, 0], p[:, 1]) != CELL_OUT)
        if sel.any():
            yield p[sel]


def terrain_lattice(field, thickness: np.ndarray, release: np.ndarray, *, spacing: float = 1.0
                    ) -> tuple[int, int]:
    """(nodes per layer, layers): the size of the lattice box :func:`on_terrain` walks for a
    bool ``release`` on valid cells and a finite ``thickness`` (ny, nx) >= 0 there (for a
    check before building)."""
    (_, _, _, ni, nj), _, k_lo, k_hi = _lattice_box(field, release, thickness, spacing)
    return ni * nj, k_hi - k_lo + 1


def terrain_holds_a_particle(field, thickness: np.ndarray, release: np.ndarray, *,
                             spacing: float = 1.0, radius: float = 0.5) -> bool:
    """True when :func:`on_terrain` would place at least one particle (same arguments as
    :func:`terrain_lattice`; walks the lattice up to the first layer that keeps a node)."""
    return next(_lattice_layers(field, release, thickness, spacing, radius), None) is not None


@dataclass(frozen=True)
class _TerrainParticles:
    """:func:`on_terrain`'s particle law: Simulation 1's lattice spacing, radius, masses and
    jitter, with the seed of its random draws (masses first, then the jitter)."""

    spacing: float
    jitter: float
    radius: float
    m0: float
    mass_range: float
    min_fraction: float
    seed: int

    def check(self) -> None:
        """Refuse (:class:`~dem.errors.ParameterError`) a number outside :data:`RANGES` or a
        spacing below ``min_fraction`` diameters."""
        for name in ("spacing", "m0", "radius", "jitter", "mass_range", "min_fraction"):
            check_parameter("on_terrain", name, getattr(self, name))
        if self.spacing < 2 * self.radius * self.min_fraction:
            raise _below("on_terrain", "spacing", self.spacing,
                         f"{2 * self.radius * self.min_fraction}", " (min_fraction x diameter)")


def _check_max_particles(max_particles: object) -> None:
    if isinstance(max_particles, bool) or not isinstance(max_particles, (int, np.integer)) \
            or max_particles < 1:
        raise ValueError(f"max_particles={max_particles!r} is outside the valid range [1, inf) "
                         "(an integer)")


def _release_mask(field, release) -> np.ndarray:
    """``release`` as an (ny, nx) bool mask of valid cells; refuses a wrong shape, values other
    than 0 / 1 and an empty area."""
    shape = field.shape
    rel = np.asarray(release)
    if rel.shape != shape:
        raise ValueError(f"release has shape {rel.shape}, expected the terrain's {shape} "
                         "(ny, nx)")
    if rel.dtype != bool:
        if not np.all((rel == 0) | (rel == 1)):
            raise ValueError("release must be a bool mask (or 0 / 1)")
        rel = rel.astype(bool)
    rel = rel & field.valid
    if not rel.any():
        raise ValueError("release has no cell on valid terrain (the release area is empty)")
    return rel


def _thickness_grid(field, thickness, rel: np.ndarray) -> np.ndarray:
    """``thickness`` (a number or an (ny, nx) array) as (ny, nx) float64; refuses a wrong shape
    and a non-finite or negative value in the release area ``rel``."""
    shape = field.shape
    thk = np.broadcast_to(np.asarray(thickness, dtype=np.float64), shape) \
        if np.ndim(thickness) == 0 else np.asarray(thickness, dtype=np.float64)
    if thk.shape != shape:
        raise ValueError(f"thickness has shape {thk.shape}, expected a number or the terrain's "
                         f"{shape} (ny, nx)")
    bad = rel & ~(np.isfinite(thk) & (thk >= 0))
    if bad.any():
        iy, ix = (int(k) for k in np.argwhere(bad)[0])
        raise ValueError(f"thickness[{iy}, {ix}]={float(thk[iy, ix])!r} in the release area "
                         "is outside the valid range [0, inf)")
    return thk


def _release_nodes(field, rel: np.ndarray, thk: np.ndarray, spacing: float, radius: float,
                   max_particles: int) -> np.ndarray:
    """The lattice nodes (N, 3) kept in the soil layer of the release area, lowest layer
    first; refuses more than ``max_particles`` of them and none."""
    kept: list[np.ndarray] = []
    count = 0
    for p in _lattice_layers(field, rel, thk, spacing, radius):
        kept.append(p)
        count += len(p)
        if count > max_particles:
            raise ValueError(f"the release area would hold more than max_particles="
                             f"{max_particles} particles (at least {count}); raise "
                             "max_particles or the spacing, or shrink the release area")
    if not count:
        raise ValueError("the release area holds no particle: thickness below a diameter "
                         f"(2 radius = {2 * radius}) everywhere in it")
    return np.concatenate(kept)


def _jittered_on_terrain(field, nodes: np.ndarray, frame: np.ndarray, law: _TerrainParticles,
                         rng: np.random.Generator) -> np.ndarray:
    """The nodes jittered by N(0, (jitter s / 4)^2) per lattice axis (the rows of ``frame``),
    lifted vertically to R above the surface where closer, a node kept where its jitter
    leaves the domain; pairs closer than ``min_fraction`` D are redrawn (both members) until
    none is left. Raises RuntimeError after 200 rounds."""
    from dem.terrain import CELL_OUT

    radius, min_fraction = law.radius, law.min_fraction
    sigma = law.jitter * law.spacing / 4.0

    def place(idx: np.ndarray, out: np.ndarray) -> None:
        p = nodes[idx] + _clipped_normal(rng, sigma, (len(idx), 3)) @ frame
        nz = field.normal(p[:, 0], p[:, 1])[:, 2]
        dist = (p[:, 2] - field.height(p[:, 0], p[:, 1])) * nz
        low = dist < radius
        p[low, 2] += (radius - dist[low]) / nz[low]
        out_ = field.code_at(p[:, 0], p[:, 1]) == CELL_OUT
        p[out_] = nodes[idx][out_]
        out[idx] = p

    n = len(nodes)
    pos = np.empty((n, 3))
    place(np.arange(n), pos)
    for _ in range(200):
        pairs = cKDTree(pos).query_pairs(min_fraction * 2.0 * radius, output_type="ndarray")
        if not len(pairs):
            return pos
        place(np.unique(pairs.ravel()), pos)
    raise RuntimeError(f"could not keep pairs >= {min_fraction} x contact apart in 200 "
                       "rounds; lower jitter or min_fraction")


def _column_and_depth(field, thk: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(column = iy * nx + ix of the cell under each centre, depth = z_b + thickness - z
    clipped at 0)."""
    cix, ciy = field.cell_index(pos[:, 0], pos[:, 1])
    column = ciy * field.nx + cix
    depth = np.maximum(field.height(pos[:, 0], pos[:, 1]) + thk[ciy, cix] - pos[:, 2], 0.0)
    return column.astype(np.int64), depth


def on_terrain(field, thickness, release, *, spacing: float = 1.0, jitter: float = 0.2,
               radius: float = 0.5, m0: float = 0.007, mass_range: float = 0.4,
               min_fraction: float = 0.7, seed: int = 0, max_particles: int = MAX_PARTICLES,
               fill_every_cell: bool = False
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fill the soil layer between a terrain's surface z_b(x, y) and z_b + ``thickness`` in
    the cells where ``release`` is True with Simulation 1's particles (issue #14).

    ``field``: a :class:`dem.terrain.HeightField`; ``thickness``: the layer's vertical
    thickness, a number or an (ny, nx) array (model units; read per cell); ``release``: (ny, nx)
    bool (NODATA cells are never filled).  The lattice is Simulation 1's (spacing s, equal
    radii, masses m0 (1 + N(0, (mass_range/4)^2)) clipped at 3.5 sigma, jitter N(0,
    (jitter s/4)^2) per coordinate, no pair closer than ``min_fraction`` D) in the frame of the
    least-squares plane through the release cells' heights (x down its steepest descent, y
    across, z its normal), nodes at ((i + 1/2) s, (j + 1/2) s, (k + 1/2) s) from the up-slope
    corner of the release area on that plane; a node is kept when its foot on the surface
    (along that plane's normal) lies in a release cell, its distance from the surface along
    the local normal is >= R and its vertical height above the surface is at most the foot
    cell's thickness minus R / n_z (the particle lies in the layer).  On a planar DEM this
    is :func:`simulation1`'s grid turned with the plane
    (same node order, same masses and jitter for the same seed; only the container clip is
    gone).  Jittered centres closer than R to the surface are lifted vertically to R; one that
    jitters out of the domain keeps its node.  With ``fill_every_cell``, a release cell the
    lattice leaves empty (a thin layer on a slope the release plane does not follow) gets one
    particle at its centre,
    mid-way up its layer, where the layer can hold one (:func:`_fill_empty_cells`; after the
    lattice's particles, so those are unchanged).

    Returns (positions (N, 3), radii (N,), masses (N,), column (N,) = iy * nx + ix of the cell
    each particle starts in, depth (N,) = z_b + thickness - z, the vertical distance below the
    local soil surface, >= 0).  Refuses (``ValueError`` naming what) a release area without a
    valid cell, shape mismatches, a non-finite or negative thickness in the release area and
    more than ``max_particles`` particles.
    """
    from dem.terrain import HeightField

    if not isinstance(field, HeightField):
        raise ValueError(f"field={field!r} is not a dem.terrain.HeightField")
    law = _TerrainParticles(spacing, jitter, radius, m0, mass_range, min_fraction, seed)
    law.check()
    _check_max_particles(max_particles)
    rel = _release_mask(field, release)
    thk = _thickness_grid(field, thickness, rel)
    frame = np.stack(_release_frame(field, rel))  # rows: the lattice axes t1, t2, n
    nodes = _release_nodes(field, rel, thk, spacing, radius, max_particles)
    n = len(nodes)
    rng = np.random.default_rng(seed)
    radii = np.full(n, float(radius))
    masses = m0 * (1.0 + _clipped_normal(rng, mass_range / 4.0, (n,)))
    pos = _jittered_on_terrain(field, nodes, frame, law, rng)
    extra = _fill_empty_cells(field, rel, thk, pos, radius, min_fraction) \
        if fill_every_cell else np.empty((0, 3))
    if len(extra):
        if n + len(extra) > max_particles:
            raise ValueError(f"the release area would hold more than max_particles="
                             f"{max_particles} particles ({n + len(extra)})")
        pos = np.concatenate([pos, extra])
        radii = np.full(len(pos), float(radius))
        masses = np.concatenate([masses, m0 * (1.0 + _clipped_normal(
            rng, mass_range / 4.0, (len(extra),)))])
    column, depth = _column_and_depth(field, thk, pos)
    return pos, radii, masses, column, depth


def _fill_empty_cells(field, rel: np.ndarray, thk: np.ndarray, pos: np.ndarray, radius: float,
                      min_fraction: float) -> np.ndarray:
    """One particle (M, 3) at the centre of each release cell the lattice left empty whose
    soil can hold one (vertical thickness >= 2 R / n_z, n_z the normal's z there: a sphere
    between the surface and the layer's top), mid-way up the layer, where no particle is
    closer than ``min_fraction`` D: a tilted lattice can miss a thin cell that holds a
    particle, and every release cell should release soil."""
    cix, ciy = field.cell_index(pos[:, 0], pos[:, 1])
    has = np.zeros(rel.shape, dtype=bool)
    inside = (cix >= 0) & (cix < field.nx) & (ciy >= 0) & (ciy < field.ny)
    has[ciy[inside], cix[inside]] = True
    iy, ix = np.nonzero(rel & ~has)
    if not len(iy):
        return np.empty((0, 3))
    xc, yc = field.centres()
    x, y = np.asarray(xc)[ix], np.asarray(yc)[iy]
    nz = field.normal(x, y)[:, 2]
    t = thk[iy, ix]
    lo, hi = radius / nz, t - radius / nz
    ok = hi >= lo
    p = np.column_stack([x, y, field.height(x, y) + 0.5 * (lo + hi)])[ok]
    if len(p) and len(pos):
        near, _ = cKDTree(pos).query(p)
        p = p[near >= min_fraction * 2.0 * radius]
    return p
