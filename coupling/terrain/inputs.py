"""A scene's ``[terrain]`` read into what a run needs (issue 14): the grids, the particles'
height field, the soil thickness and the release area, checked key by key.

``[terrain]`` names an ESRI ASCII terrain (``terrain.file``, metres), a soil thickness (a number
in metres or a grid, ``terrain.thickness``), a release mask (``terrain.release``: nonzero = a
release cell; default: every data cell of the terrain), ``terrain.scale`` (metres per model
unit) and ``terrain.nodata`` ("wall" | "hole"). Paths are relative to the scene file.
:func:`load_terrain` reads and checks them and returns a :class:`TerrainInput` in model units:

- ``field``: the ``dem.terrain.HeightField`` (every length / scale, the model frame's origin
  at the grid's lower-left corner);
- ``thickness`` (ny, nx): the soil layer's vertical thickness, NaN outside the release area
  (a particle's depth below the soil surface is measured along the local normal, so the
  hydrology columns are :meth:`TerrainInput.column_length` long);
- ``release`` (ny, nx) bool and ``cells``: the flat indices iy * nx + ix of the release cells,
  in that order the hydrology columns (one column per release cell, eq. 8);
- ``n_estimate``: the particles the lattice will hold, sum(thickness x cell area) /
  spacing^3 (for the memory check before anything is built);
- ``crs``: the terrain file's coordinate system as WKT (its ``.prj`` sidecar, or a GeoTIFF's
  own; ``coupling.io.grids.read_crs``), None without one; the run's map-frame outputs carry it.

Beyond the grids' own checks (:mod:`coupling.io.grids`: regular files under a size bound, no
NODATA sentinel without NODATA_value), heights must lie within +-:data:`HEIGHT_MAX` m, the soil
at most :data:`LAYERS_MAX` particle layers thick, and the lattice ``dem.initial.on_terrain``
walks within :data:`LAYERS_MAX` layers and :data:`LATTICE_NODES_MAX` nodes;
:func:`check_holds_a_particle` (after the scene's memory check) refuses a release area that
would hold no particle. A refusal is a :class:`TerrainKeyError` (a ``ValueError``) with the
dotted key, the value and what is allowed; :mod:`coupling.scene.keys` turns it into its
``SceneError``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coupling.io.grids import Grid, GridError, check_same_grid, height_field, read_crs, read_grid

log = logging.getLogger(__name__)

__all__ = ["TerrainInput", "TerrainKeyError", "check_holds_a_particle", "load_terrain",
           "resolve_path"]

THICKNESS_MAX = 1e6
"""Largest soil thickness in metres (terrain.thickness)."""
HEIGHT_MAX = 1e5
"""Largest |height| of a terrain in metres (100 km: beyond any terrain on Earth; a grid in
other units, or a fill value such as 1e300, is refused naming terrain.file)."""
LAYERS_MAX = 2_000
"""Most lattice layers ``dem.initial.on_terrain`` walks (the soil's thickness plus the release
area's relief off its mean plane, in particle spacings): thicker is refused at load."""
LAYER_NODES_MAX = 5_000_000
"""Most nodes of one layer of that lattice (the release area's bounding box on its plane)."""
LATTICE_NODES_MAX = 20_000_000
"""Most nodes of the lattice box ``dem.initial.on_terrain`` walks (layers x nodes per layer)."""


class TerrainKeyError(ValueError):
    """A refused ``[terrain]`` value: ``key`` (dotted), ``value`` and ``allowed``."""

    def __init__(self, key: str, value: Any, allowed: str):
        super().__init__(f"{key}={value!r} is invalid: {key} must be {allowed}")
        self.key, self.value, self.allowed = key, value, allowed


@dataclass(frozen=True)
class TerrainInput:
    """The checked ``[terrain]`` of a scene, in model units (see the module docstring)."""

    grid: Grid  # the terrain file, metres
    field: Any  # dem.terrain.HeightField, model units
    thickness: np.ndarray  # (ny, nx) model units, NaN outside the release area
    release: np.ndarray  # (ny, nx) bool
    cells: np.ndarray  # flat indices of the release cells (the hydrology columns)
    scale: float
    n_estimate: int
    crs: str | None = None  # the terrain file's coordinate system (WKT), None: none given
    fill_every_cell: bool = False  # terrain.fill_every_cell (dem.initial.on_terrain)

    @property
    def ncol(self) -> int:
        return int(self.cells.size)

    def cell_centres(self) -> np.ndarray:
        """(ncol, 2) model-unit centres of the release cells (the columns' (x, y))."""
        ny, nx = self.release.shape
        iy, ix = np.divmod(self.cells, nx)
        return np.stack([self.field.x0 + ix * self.field.cellsize,
                         self.field.y0 + iy * self.field.cellsize], axis=1)

    def column_length(self) -> float:
        """The thickest soil layer of the release area measured along the local normal
        (thickness x n_z at the cell centres): the hydrology columns' length hydro.L."""
        xy = self.cell_centres()
        n_z = self.field.normal(xy[:, 0], xy[:, 1])[:, 2]
        return float(np.max(self.thickness.ravel()[self.cells] * n_z))

    def columns_and_depth(self, positions: np.ndarray, radii: np.ndarray, spacing: float
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Each particle's hydrology column and depth (eqs. 2, 8), from the positions (N, 3):

        the foot of a particle on the surface along the local normal, foot = x - d n (d its
        distance to the surface, ``HeightField.distance``), picks the release cell (the nearest
        one where the foot falls outside the release area); the depth is measured along the
        normal below the top of the grains above it, as ``dem.columns`` does on the plane: the
        highest d + R among the particles whose feet lie within half a lattice ``spacing`` of
        its own (its lattice column), less d. On a planar DEM this is the plane frame's column
        depth exactly (its bins hold one lattice column each). (``dem.initial.on_terrain``'s
        own column is the cell vertically below the centre, down-slope of the release area for
        the upper layers of a steep slope; its depth is vertical, from z_b + thickness.)"""
        from scipy.spatial import cKDTree

        f = self.field
        p = np.asarray(positions, dtype=float)
        r = np.asarray(radii, dtype=float)
        d = f.distance(p)
        n = f.normal(p[:, 0], p[:, 1])
        foot = p - d[:, None] * n
        ny, nx = self.release.shape
        ix = np.floor((foot[:, 0] - f.x0) / f.cellsize + 0.5).astype(np.int64)
        iy = np.floor((foot[:, 1] - f.y0) / f.cellsize + 0.5).astype(np.int64)
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        flat = np.where(ok, np.clip(iy, 0, ny - 1) * nx + np.clip(ix, 0, nx - 1), -1)
        order = np.full(self.release.size, -1, dtype=np.int64)
        order[self.cells] = np.arange(self.cells.size)
        col = np.where(flat >= 0, order[np.maximum(flat, 0)], -1)
        lost = col < 0
        if lost.any():
            _, near = cKDTree(self.cell_centres()).query(foot[lost, :2])
            col[lost] = near
        top_of = d + r
        top = top_of.copy()
        for i, js in enumerate(cKDTree(foot).query_ball_point(foot, 0.5 * spacing)):
            top[i] = top_of[js].max()
        return col, np.maximum(top - d, 0.0)

    def column_of(self, flat_cell: np.ndarray) -> np.ndarray:
        """The hydrology column (index into ``cells``) of flat cell indices; refuses a cell
        outside the release area."""
        order = np.full(self.release.size, -1, dtype=np.int64)
        order[self.cells] = np.arange(self.cells.size)
        col = order[np.asarray(flat_cell, dtype=np.int64)]
        if (col < 0).any():
            raise ValueError(f"flat_cell is invalid: {int((col < 0).sum())} particle(s) start "
                             "outside the release area")
        return col


def resolve_path(value: str, source: str) -> Path:
    """``value`` relative to the directory of the scene file ``source`` (as rain.file)."""
    p = Path(value)
    if not p.is_absolute() and source and Path(source).exists():
        p = Path(source).parent / p
    return p


def _read(key: str, value: str, source: str) -> Grid:
    try:
        return read_grid(resolve_path(value, source))
    except GridError as err:
        raise TerrainKeyError(key, value, f"a readable ESRI ASCII grid or GeoTIFF ({err})"
                              ) from None


def _where(grid: Grid, iy: int, ix: int) -> str:
    return f"row {grid.nrows - iy} (from the north), column {ix + 1}"


def _check_lattice(t: dict, field, thick: np.ndarray, release: np.ndarray, scale: float,
                   spacing: float) -> None:
    """The lattice ``dem.initial.on_terrain`` will walk is bounded (:data:`LAYERS_MAX`,
    :data:`LAYER_NODES_MAX`, :data:`LATTICE_NODES_MAX`; from the release cells' corners,
    nothing of the lattice's size is built); refused naming the key."""
    import dem.initial

    th = np.nan_to_num(thick, nan=0.0)
    per_layer, layers = dem.initial.terrain_lattice(field, th, release, spacing=spacing)
    if layers > LAYERS_MAX:
        raise TerrainKeyError("terrain.file", t["file"], f"a terrain whose release area lies "
                              f"within {LAYERS_MAX} particle layers of its mean plane (with the "
                              f"soil, the lattice spans {layers} layers of "
                              f"{spacing * scale:g} m; shrink terrain.release or raise "
                              "terrain.scale)")
    if per_layer > LAYER_NODES_MAX or per_layer * layers > LATTICE_NODES_MAX:
        raise TerrainKeyError("terrain.release", t["release"], f"a release area whose lattice "
                              f"box has at most {LAYER_NODES_MAX} nodes per layer and "
                              f"{LATTICE_NODES_MAX} in all (it has {per_layer} x {layers} "
                              "layers; shrink the release area or raise "
                              "terrain.scale)")


def check_holds_a_particle(tin: TerrainInput, t: dict, spacing: float, radius: float) -> None:
    """Refuse (naming terrain.thickness) a release area whose lattice holds no particle
    (``dem.initial.on_terrain`` would fail in the run); walks the lattice up to its first
    kept layer, so call it after the memory check."""
    import dem.initial

    th = np.nan_to_num(tin.thickness, nan=0.0)
    release = tin.release & tin.field.valid
    if dem.initial.terrain_holds_a_particle(tin.field, th, release, spacing=spacing,
                                            radius=radius):
        return
    field, scale = tin.field, tin.scale
    xy = np.argwhere(release)
    n_z = field.normal(field.x0 + xy[:, 1] * field.cellsize,
                       field.y0 + xy[:, 0] * field.cellsize)[:, 2]
    normal = float(np.max(th[release] * n_z)) * scale
    raise TerrainKeyError("terrain.thickness", t["thickness"], f"thick enough to hold a "
                          f"particle in the release area (it holds none: the soil is at most "
                          f"{normal:.3g} m thick normal to the slope, a particle "
                          f"{2 * radius * scale:.3g} m across: 2 x particles.radius x "
                          f"terrain.scale {scale:g} m; a thicker soil or a smaller "
                          "terrain.scale holds some)")


def load_terrain(t: dict, source: str, spacing: float) -> TerrainInput:
    """Read and check the resolved ``[terrain]`` table ``t`` (keys file, thickness, release,
    scale, nodata) of the scene file ``source``; ``spacing`` is the particle lattice's
    (model units, for :attr:`TerrainInput.n_estimate` and the check that the lattice
    ``dem.initial.on_terrain`` walks is bounded; :func:`check_holds_a_particle` checks that
    it holds a particle)."""
    terrain, data = _heights(t, source)
    scale = float(t["scale"])
    release = _release(t, source, terrain, data)
    thick = np.where(release, _thickness(t, source, terrain, release), np.nan) / scale
    _check_layers(t["thickness"], thick, scale, spacing)
    try:
        field = height_field(terrain, scale, t["nodata"])
    except ValueError as err:
        raise TerrainKeyError("terrain.file", t["file"], f"a usable terrain ({err})") from None
    _check_lattice(t, field, thick, release & field.valid, scale, spacing)
    volume = float(np.nansum(thick)) * field.cellsize ** 2
    n_est = int(math.ceil(volume / spacing ** 3))
    cells = np.flatnonzero(release.ravel())
    log.info("terrain %s: %d x %d cells of %g m, %d release cells, soil %g..%g m, about %d "
             "particles", terrain.name, terrain.nrows, terrain.ncols, terrain.cellsize,
             cells.size, float(np.nanmin(thick)) * scale, float(np.nanmax(thick)) * scale,
             n_est)
    return TerrainInput(terrain, field, thick, release, cells, scale, n_est,
                        _crs(t, resolve_path(t["file"], source)),
                        bool(t.get("fill_every_cell", False)))


def _crs(t: dict, path: Path) -> str | None:
    """The coordinate system of ``terrain.file`` (WKT or None), refused naming the key."""
    try:
        return read_crs(path)
    except GridError as err:
        raise TerrainKeyError("terrain.file", t["file"], f"a grid whose .prj is a coordinate "
                              f"system ({err})") from None


def _heights(t: dict, source: str) -> tuple[Grid, np.ndarray]:
    """The terrain grid ``terrain.file`` and its data cells: at least 2 x 2 cells, some data,
    every height within +-:data:`HEIGHT_MAX` m."""
    terrain = _read("terrain.file", t["file"], source)
    if terrain.nrows < 2 or terrain.ncols < 2:
        raise TerrainKeyError("terrain.file", t["file"], f"a grid of at least 2 x 2 cells (it "
                              f"has {terrain.nrows} x {terrain.ncols})")
    data = np.isfinite(terrain.values)
    if not data.any():
        raise TerrainKeyError("terrain.file", t["file"], "a grid with data (every cell is "
                              "NODATA)")
    high = data & ~(np.abs(np.nan_to_num(terrain.values)) <= HEIGHT_MAX)
    if high.any():
        iy, ix = (int(k) for k in np.argwhere(high)[0])
        raise TerrainKeyError("terrain.file", t["file"], f"a grid of heights in metres within "
                              f"+-{HEIGHT_MAX:.0e} ({int(high.sum())} are not, the first "
                              f"{float(terrain.values[iy, ix])!r} at {_where(terrain, iy, ix)})")
    return terrain, data


def _release(t: dict, source: str, terrain: Grid, data: np.ndarray) -> np.ndarray:
    """The release cells: the nonzero cells of the mask ``terrain.release`` (on the terrain's
    grid, on its data cells), every data cell without one; at least one."""
    if t["release"] is None:
        release = data.copy()
    else:
        mask = _read("terrain.release", t["release"], source)
        try:
            check_same_grid(terrain, mask, "release mask")
        except GridError as err:
            raise TerrainKeyError("terrain.release", t["release"], f"a mask on the terrain's "
                                  f"grid ({err})") from None
        release = np.nan_to_num(mask.values, nan=0.0) != 0
        off = release & ~data
        if off.any():
            iy, ix = (int(k) for k in np.argwhere(off)[0])
            raise TerrainKeyError("terrain.release", t["release"], f"a mask whose release cells "
                                  f"lie on data cells of the terrain ({int(off.sum())} lie on "
                                  f"NODATA, the first at {_where(terrain, iy, ix)})")
    if not release.any():
        raise TerrainKeyError("terrain.release", t["release"], "a mask with at least one "
                              "release cell (a nonzero value on a data cell of the terrain); "
                              "it has none")
    return release


def _thickness(t: dict, source: str, terrain: Grid, release: np.ndarray) -> np.ndarray:
    """The soil thickness per cell in metres: ``terrain.thickness`` a number, or a grid on
    the terrain's grid in (0, :data:`THICKNESS_MAX`] m on every release cell."""
    th = t["thickness"]
    if not isinstance(th, str):
        return np.full(terrain.shape, float(th))
    g = _read("terrain.thickness", th, source)
    try:
        check_same_grid(terrain, g, "thickness grid")
    except GridError as err:
        raise TerrainKeyError("terrain.thickness", th, f"a grid on the terrain's grid "
                              f"({err})") from None
    thick = g.values
    bad = release & ~((thick > 0) & (thick <= THICKNESS_MAX))
    if bad.any():
        iy, ix = (int(k) for k in np.argwhere(bad)[0])
        raise TerrainKeyError("terrain.thickness", th, f"a grid of thicknesses in (0, "
                              f"{THICKNESS_MAX:.0e}] m on every release cell ({int(bad.sum())}"
                              f" are not, the first {float(thick[iy, ix])!r} at "
                              f"{_where(terrain, iy, ix)})")
    return thick


def _check_layers(th, thick: np.ndarray, scale: float, spacing: float) -> None:
    """Refuse a soil (``thick``, model units) more than :data:`LAYERS_MAX` lattice spacings
    thick; ``th`` is the key's value, for the message."""
    thickest = float(np.nanmax(thick))  # model units
    if thickest / spacing > LAYERS_MAX:
        raise TerrainKeyError("terrain.thickness", th, f"at most {LAYERS_MAX} particle layers "
                              f"thick, {LAYERS_MAX * spacing * scale:g} m (the lattice spacing "
                              f"{spacing:g} x terrain.scale {scale:g} m per layer; the soil is "
                              f"{thickest / spacing:.3g} layers thick)")
