"""The base as a height field z_b(x, y) on a regular grid (issue #14), plain NumPy.

Deviations from the terrain contract (issue #14), for the coupling side:

* ``HeightField`` is a frozen dataclass with ``eq=False`` (two fields compare by identity: a
  value comparison of the height arrays would be ambiguous inside ``DEMConfig.__eq__``).
* ``HeightField.planar`` and ``HeightField.flat`` take ``z0`` (the height at the centre of
  cell (0, 0), default 0) and ``nodata`` as extra keywords; the grid needs nx, ny >= 2.
* ``dem.initial.on_terrain``'s ``max_particles`` defaults to
  :data:`dem.initial.MAX_PARTICLES`; it places its lattice in the frame of the release area's
  mean plane and keeps a node whose foot on the surface lies in a release cell (see its
  docstring): on a planar DEM that is Simulation 1's grid turned with the plane.
* ``DEMConfig.terrain`` is a dataclass field, so ``coupling.scene``'s ``[dem]`` key table
  (generated from DEMConfig's fields) lists a ``dem.terrain`` key unless it is excluded there;
  ``DEMConfig.to_dict`` describes a terrain by its grid (x0, y0, cellsize, nx, ny, nodata).

Grid: cell (iy, ix) is centred at (x0 + ix h, y0 + iy h), h = ``cellsize``, row 0 at the
lowest y; the cell covers [x - h/2, x + h/2] x [y - h/2, y + h/2], so the grid's extent is
[x0 - h/2, x0 + (nx - 1/2) h] x [y0 - h/2, y0 + (ny - 1/2) h] (an ESRI grid's xllcorner is
x0 - h/2).  NaN heights are NODATA.

Surface: the bilinear interpolant of the heights over the cell centres.  Patch (jy, jx) spans
the centres (jx, jy) .. (jx + 1, jy + 1); with the local coordinates fx = (x - x0)/h - jx,
fy = (y - y0)/h - jy,

    z_b = a + fx (b + d fy) + c fy,   a = z00, b = z10 - z00, c = z01 - z00,
                                      d = z11 - z10 - z01 + z00,
    dz_b/dx = (b + d fy) / h,  dz_b/dy = (c + d fx) / h,
    n = (-dz_b/dx, -dz_b/dy, 1) / sqrt(1 + |grad z_b|^2)   (the upward unit normal).

The half-cell strip between the outermost centres and the extent's edge continues the edge
patch (fx in [-1/2, 0) or (1, 3/2]), so a plane stays a plane up to the edge.  NODATA heights
are replaced, for the interpolation only, by the height of the nearest valid cell
(:attr:`HeightField.filled`); a particle never sits over a NODATA cell (a wall pushes it out,
a hole removes it).  The bilinear interpolant is exact for heights that are bilinear in
(x, y) (planes in particular) and continuous; its gradient jumps across the patch edges
(a kink of the normal, not of the height).

The particle kernels read the same surface from :meth:`HeightField.kernel_arrays` (the patch
coefficients (a, b, c, d) and a code per cell) and evaluate it with the same formulas
(:mod:`dem.base`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

NODATA_MODES = ("wall", "hole")

#: cell codes of :meth:`HeightField.cell_codes` / the kernels' cell array
CELL_OK = 0  # valid, no NODATA wall among its 8 neighbours
CELL_NEAR_WALL = 1  # valid, a NODATA wall cell among its 8 neighbours
CELL_OUT = 2  # NODATA (a hole, or the inside of a wall), or outside the grid's extent
#: a particle's base state in the kernels (``dem.base``): no frame cached; the cached frame is
#: that of its position and its cell code is CELL_OK / CELL_NEAR_WALL (= code + 1); left the
#: domain; B_SEEN + code: no frame cached, this step's cell code
B_NONE, B_OK, B_WALL, B_LEFT, B_SEEN = 0, CELL_OK + 1, CELL_NEAR_WALL + 1, CELL_OUT + 1, 4


def _finite_number(name: str, v: object, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"HeightField.{name}={v!r} is not a number (valid: a finite "
                         f"{'positive ' if positive else ''}number)")
    f = float(v)
    if not math.isfinite(f) or (positive and f <= 0):
        rng = "(0, inf)" if positive else "(-inf, inf)"
        raise ValueError(f"HeightField.{name}={v!r} is outside the valid range {rng}")
    return f


@dataclass(frozen=True, eq=False)
class HeightField:
    """A terrain surface z_b(x, y) (model units) on a regular grid of cell centres.

    ``x0, y0``: centre of cell (0, 0); ``cellsize`` > 0; ``z``: (ny, nx) heights, row 0 at the
    lowest y (south), NaN = NODATA, at least 2 x 2 cells; ``nodata``: ``"wall"`` (a NODATA cell
    is a vertical wall: particles bounce off its edges with the wall spring) or ``"hole"`` (a
    particle over it is removed as having left the domain).  Invalid input raises
    ``ValueError`` naming the field (and the row and column of a non-finite height).
    """

    x0: float
    y0: float
    cellsize: float
    z: np.ndarray
    nodata: str = "wall"
    _filled: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        x0 = _finite_number("x0", self.x0)
        y0 = _finite_number("y0", self.y0)
        h = _finite_number("cellsize", self.cellsize, positive=True)
        try:
            z = np.array(self.z, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"HeightField.z is not an array of numbers ({exc})") from None
        if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
            raise ValueError(f"HeightField.z has shape {z.shape}, expected (ny, nx) with "
                             "ny >= 2 and nx >= 2")
        bad = np.isinf(z)
        if bad.any():
            iy, ix = (int(k) for k in np.argwhere(bad)[0])
            raise ValueError(f"HeightField.z[{iy}, {ix}]={float(z[iy, ix])!r} is not finite "
                             "(valid: a finite height, or NaN for NODATA); "
                             f"{int(bad.sum())} such cells")
        valid = ~np.isnan(z)
        if not valid.any():
            raise ValueError(f"HeightField.z has no valid height (all {z.size} cells NODATA)")
        if not isinstance(self.nodata, str) or self.nodata not in NODATA_MODES:
            raise ValueError(f"HeightField.nodata={self.nodata!r} is not one of {NODATA_MODES}")
        z.flags.writeable = False
        filled = z
        if not valid.all():
            from scipy.ndimage import distance_transform_edt

            idx = distance_transform_edt(~valid, return_distances=False, return_indices=True)
            filled = z[idx[0], idx[1]]
            filled.flags.writeable = False
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "y0", y0)
        object.__setattr__(self, "cellsize", h)
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "_filled", filled)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def planar(cls, slope_deg: float, azimuth_deg: float, nx: int, ny: int, cellsize: float,
               x0: float = 0.0, y0: float = 0.0, *, z0: float = 0.0,
               nodata: str = "wall") -> HeightField:
        """A tilted plane z = z0 - tan(slope) ((x - x0) cos(az) + (y - y0) sin(az)): the
        down-slope direction is at ``azimuth_deg`` from +x (counter-clockwise)."""
        s = _finite_number("slope_deg", slope_deg)
        if not 0.0 <= s < 90.0:
            raise ValueError(f"slope_deg={slope_deg!r} is outside the valid range [0, 90)")
        a = math.radians(_finite_number("azimuth_deg", azimuth_deg))
        for name, v in (("nx", nx), ("ny", ny)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ValueError(f"{name}={v!r} is outside the valid range [2, inf) (an "
                                 "integer)")
        h = _finite_number("cellsize", cellsize, positive=True)
        t = math.tan(math.radians(s))
        ix = np.arange(nx) * h
        iy = np.arange(ny) * h
        z = z0 - t * (ix[None, :] * math.cos(a) + iy[:, None] * math.sin(a))
        return cls(x0, y0, h, z, nodata)

    @classmethod
    def flat(cls, nx: int, ny: int, cellsize: float, x0: float = 0.0, y0: float = 0.0, *,
             z0: float = 0.0, nodata: str = "wall") -> HeightField:
        """The horizontal plane z = z0 (0 by default)."""
        return cls.planar(0.0, 0.0, nx, ny, cellsize, x0, y0, z0=z0, nodata=nodata)

    # ------------------------------------------------------------------ grid
    @property
    def ny(self) -> int:
        return int(self.z.shape[0])

    @property
    def nx(self) -> int:
        return int(self.z.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)."""
        return self.ny, self.nx

    @property
    def valid(self) -> np.ndarray:
        """(ny, nx) bool: the cells with a height (not NODATA)."""
        return ~np.isnan(self.z)

    @property
    def filled(self) -> np.ndarray:
        """The heights with each NODATA cell given its nearest valid cell's height (what the
        interpolation reads; read-only)."""
        return self._filled

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the cells' union."""
        h = self.cellsize
        return (self.x0 - 0.5 * h, self.x0 + (self.nx - 0.5) * h,
                self.y0 - 0.5 * h, self.y0 + (self.ny - 0.5) * h)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(x (nx,), y (ny,)) of the cell centres."""
        h = self.cellsize
        return self.x0 + h * np.arange(self.nx), self.y0 + h * np.arange(self.ny)

    def cell_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ix, iy) of the cell each point lies in (may be outside [0, nx) x [0, ny))."""
        u, v = self._uv(x, y)
        return (np.floor(np.clip(u, -2.0, self.nx + 2.0) + 0.5).astype(np.int64),
                np.floor(np.clip(v, -2.0, self.ny + 2.0) + 0.5).astype(np.int64))

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True where (x, y) lies in the grid's extent."""
        ix, iy = self.cell_index(x, y)
        return (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)

    def cell_codes(self) -> np.ndarray:
        """(ny, nx) int32: CELL_OK, CELL_NEAR_WALL (valid, a NODATA wall cell among its 8
        neighbours) or CELL_OUT (NODATA: a hole, or the inside of a wall)."""
        valid = self.valid
        codes = np.where(valid, CELL_OK, CELL_OUT).astype(np.int32)
        if self.nodata == "wall" and not valid.all():
            pad = np.pad(~valid, 1, constant_values=False)
            near = np.zeros_like(valid)
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    near |= pad[1 + dy:1 + dy + self.ny, 1 + dx:1 + dx + self.nx]
            codes[valid & near] = CELL_NEAR_WALL
        return codes

    def code_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The cell code under each point, CELL_OUT outside the extent."""
        ix, iy = self.cell_index(x, y)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        out = np.full(np.shape(ix), CELL_OUT, dtype=np.int32)
        out[inside] = self.cell_codes()[iy[inside], ix[inside]]
        return out

    # ------------------------------------------------------------------ surface
    def _uv(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return (x - self.x0) / self.cellsize, (y - self.y0) / self.cellsize

    def coefficients(self) -> np.ndarray:
        """(ny - 1, nx - 1, 4) patch coefficients (a, b, c, d) of the bilinear interpolant (the
        module docstring), from :attr:`filled`."""
        z = self._filled
        z00, z10, z01, z11 = z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]
        return np.stack([z00, z10 - z00, z01 - z00, z11 - z10 - z01 + z00], axis=-1)

    def _patch(self, x: np.ndarray, y: np.ndarray):
        u, v = self._uv(x, y)
        jx = np.clip(np.floor(np.clip(u, -2.0, self.nx + 2.0)), 0, self.nx - 2).astype(np.int64)
        jy = np.clip(np.floor(np.clip(v, -2.0, self.ny + 2.0)), 0, self.ny - 2).astype(np.int64)
        c = self.coefficients()[jy, jx]
        return c, u - jx, v - jy

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """z_b(x, y), the bilinear interpolant (continued over the border half cells)."""
        c, fx, fy = self._patch(x, y)
        return c[..., 0] + fx * (c[..., 1] + c[..., 3] * fy) + c[..., 2] * fy

    def gradient(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(..., 2) = (dz_b/dx, dz_b/dy) of the bilinear interpolant (on a patch edge: the
        patch on its upper side)."""
        c, fx, fy = self._patch(x, y)
        inv = 1.0 / self.cellsize
        return np.stack([(c[..., 1] + c[..., 3] * fy) * inv,
                         (c[..., 2] + c[..., 3] * fx) * inv], axis=-1)

    def normal(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(..., 3) upward unit normal (-dz_b/dx, -dz_b/dy, 1) / sqrt(1 + |grad z_b|^2)."""
        g = self.gradient(x, y)
        inv = 1.0 / np.sqrt(1.0 + g[..., 0] ** 2 + g[..., 1] ** 2)
        return np.stack([-g[..., 0] * inv, -g[..., 1] * inv, inv], axis=-1)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of each point (..., 3) from the surface along its normal, as the
        kernels measure it: (z - z_b(x, y)) n_z(x, y), the distance from the tangent plane at
        the point of the surface vertically below (exact on a planar patch)."""
        p = np.asarray(points, dtype=np.float64)
        n = self.normal(p[..., 0], p[..., 1])
        return (p[..., 2] - self.height(p[..., 0], p[..., 1])) * n[..., 2]

    def min_cos(self) -> float:
        """The smallest n_z (cosine of the local slope angle under vertical gravity) of the
        interpolant over the grid: |grad z_b|^2 of a patch is convex in (fx, fy), so its
        largest value is at a corner of the patch (the border strips' extension reaches
        fx = -1/2 and 3/2, which are included)."""
        c = self.coefficients()
        worst = 0.0
        for f in (-0.5, 1.5):
            for e in (-0.5, 1.5):
                gx = c[..., 1] + c[..., 3] * e
                gy = c[..., 2] + c[..., 3] * f
                worst = max(worst, float(np.max(gx * gx + gy * gy)))
        return 1.0 / math.sqrt(1.0 + worst / self.cellsize**2)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(patch coefficients (ny - 1, nx - 1, 4) float64, cell codes (ny, nx) int32) for the
        particle kernels (C-contiguous)."""
        return (np.ascontiguousarray(self.coefficients(), dtype=np.float64),
                np.ascontiguousarray(self.cell_codes(), dtype=np.int32))

    @property
    def has_walls(self) -> bool:
        """True when some cell is NODATA and ``nodata == "wall"``."""
        return self.nodata == "wall" and not bool(self.valid.all())

    def memory_bytes(self) -> int:
        """Bytes of the heights, the filled copy and the kernel arrays."""
        n = self.nx * self.ny
        patches = (self.nx - 1) * (self.ny - 1)
        filled = 0 if self._filled is self.z else self._filled.nbytes
        return self.z.nbytes + filled + 32 * patches + 4 * n
