"""Runout maps on the terrain's grid (issue 14), as r.avaflow and similar tools hand them back.

From a sequence of particle frames (time, positions, radii, velocities, left_domain) this module
builds four (ny, nx) maps on the cells of the terrain's grid (a particle belongs to the cell
that holds its centre; a particle that left the domain belongs to none):

- **deposit thickness** h = (sum of the volumes 4/3 pi R^3 of the particles in the cell) / cell
  area: the thickness of the solid grains spread evenly over the cell (no pore space; a bulk
  thickness is h / (1 - porosity)). So sum(h x cell area) = the volume of the particles inside
  the grid's extent, exactly (tested). With ``volumes`` each particle counts the volume it
  stands for instead (the runout chain's bulk soil, coupling.trigrs.runout: a bulk thickness
  then; a particle of volume 0 counts in no map);
- **maximum deposit thickness**: the largest h of each cell over the frames;
- **final deposit thickness**: h of the last frame;
- **maximum particle speed**: the largest |v| of a particle in the cell over the frames (NaN
  where no particle ever was);
- **arrival time**: the first frame time at which the cell holds a *moving* particle (|v| >
  ``v_min``, by default the triggering threshold v_d of eq. 9; NaN: never). In the release
  area this is the first trigger there; below it, the time the flow front reaches the cell.

The maps are sampled at the frames given: the run's snapshots (``output.snapshot_interval``),
so a map is as fine in time as the snapshots are. Everything here is NumPy; the grid is in model
units (the particles' frame); :func:`write_maps` writes ``.asc`` files in the terrain file's
units (metres: lengths x ``scale``; speeds in metres per model time unit, times in model time
units) on the terrain's own grid, so they overlay it in a GIS: with the terrain's ``.prj``
beside each and, with rasterio, as GeoTIFF tagged with its CRS too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupling.io import readers as aio
from coupling.io.grids import Grid, write_asc, write_geotiff, write_prj

log = logging.getLogger(__name__)

__all__ = ["MAPS", "CellGrid", "Frame", "RunoutMaps", "deposit_thickness", "runout_maps",
           "snapshot_frames", "write_maps"]

MAPS = {
    "max_thickness": ("maximum deposit thickness", "m"),
    "final_thickness": ("final deposit thickness", "m"),
    "max_speed": ("maximum particle speed", "m per model time unit"),
    "arrival_time": ("arrival time", "model time units"),
}
"""The maps: name -> (title, unit of the .asc file)."""


@dataclass(frozen=True)
class CellGrid:
    """The cells of a terrain grid in model units: centre of cell (0, 0) at (x0, y0), row iy
    along +y, column ix along +x; cell (iy, ix) covers [x0 + (ix - 1/2) c, x0 + (ix + 1/2) c)
    x [y0 + (iy - 1/2) c, ...)."""

    x0: float
    y0: float
    cellsize: float
    ny: int
    nx: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cellsize) and self.cellsize > 0):
            raise ValueError(f"cellsize={self.cellsize!r} is invalid: cellsize must be a "
                             "finite number > 0")
        for name in ("ny", "nx"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}={v!r} is invalid: {name} must be an integer >= 1")

    @classmethod
    def of(cls, field) -> CellGrid:
        """The grid of anything with ``x0, y0, cellsize`` and a (ny, nx) ``z`` (a
        ``dem.terrain.HeightField``)."""
        ny, nx = np.shape(field.z)
        return cls(float(field.x0), float(field.y0), float(field.cellsize), int(ny), int(nx))

    @property
    def shape(self) -> tuple[int, int]:
        return self.ny, self.nx

    @property
    def cell_area(self) -> float:
        return self.cellsize * self.cellsize

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Flat index iy * nx + ix of the cell that holds each point (N, 2); -1 outside."""
        xy = np.asarray(xy, dtype=float)
        fx = np.floor((xy[:, 0] - self.x0) / self.cellsize + 0.5)
        fy = np.floor((xy[:, 1] - self.y0) / self.cellsize + 0.5)
        ok = (fx >= 0) & (fx < self.nx) & (fy >= 0) & (fy < self.ny) & np.isfinite(fx + fy)
        out = np.full(xy.shape[0], -1, dtype=np.int64)
        out[ok] = fy[ok].astype(np.int64) * self.nx + fx[ok].astype(np.int64)
        return out


@dataclass(frozen=True)
class Frame:
    """One particle frame: time, positions (N, 3), radii (N,), velocities (N, 3) and
    ``left_domain`` (N,) bool (``None``: none left)."""

    time: float
    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    left_domain: np.ndarray | None = None


@dataclass
class RunoutMaps:
    """The four maps (ny, nx) in model units, the frame times they were sampled at and the
    grid."""

    grid: CellGrid
    max_thickness: np.ndarray
    final_thickness: np.ndarray
    max_speed: np.ndarray
    arrival_time: np.ndarray
    times: np.ndarray
    v_min: float

    def as_dict(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in MAPS}

    def in_metres(self, scale: float) -> dict[str, np.ndarray]:
        """The maps in the units of :data:`MAPS` (the ``.asc`` files'): thicknesses and
        speeds x ``scale`` (metres per model unit), arrival times as they are."""
        return {name: v if name == "arrival_time" else v * scale
                for name, v in self.as_dict().items()}


def _inside(grid: CellGrid, positions: np.ndarray,
            left: np.ndarray | None) -> np.ndarray:
    cell = grid.cell_of(np.asarray(positions, dtype=float)[:, :2])
    if left is not None:
        cell[np.asarray(left, dtype=bool)] = -1
    return cell


def deposit_thickness(grid: CellGrid, positions: np.ndarray, radii: np.ndarray,
                      left_domain: np.ndarray | None = None,
                      volumes: np.ndarray | None = None) -> np.ndarray:
    """(ny, nx) solid thickness: sum of 4/3 pi R^3 of the particles whose centre is in the
    cell, over the cell area (particles that left the domain or lie outside the grid are not
    counted); ``volumes`` (N,): the volume each particle stands for instead of its own (the
    runout chain's bulk soil volumes; 0: a particle not counted)."""
    cell = _inside(grid, positions, left_domain)
    vol = 4.0 / 3.0 * math.pi * np.asarray(radii, dtype=float) ** 3 if volumes is None \
        else np.asarray(volumes, dtype=float)
    ok = cell >= 0
    h = np.bincount(cell[ok], weights=vol[ok], minlength=grid.nx * grid.ny)
    return (h / grid.cell_area).reshape(grid.shape)


def runout_maps(grid: CellGrid, frames: Iterable[Frame], v_min: float = 1e-3,
                volumes: np.ndarray | None = None) -> RunoutMaps:
    """The maps of the module docstring over ``frames`` (in time order); ``volumes``: as
    :func:`deposit_thickness`'s (the speed and arrival maps then count only particles whose
    volume is > 0)."""
    if not (math.isfinite(v_min) and v_min >= 0):
        raise ValueError(f"v_min={v_min!r} is invalid: v_min must be a finite number >= 0")
    n = grid.nx * grid.ny
    h_max = np.zeros(n)
    h_last = np.zeros(n)
    v_max = np.full(n, -np.inf)
    t_arr = np.full(n, np.inf)
    times = []
    last_t = -math.inf
    for f in frames:
        if not f.time >= last_t:
            raise ValueError(f"frames is invalid: frame time {f.time!r} after {last_t!r} "
                             "(frames must be in time order)")
        last_t = f.time
        times.append(float(f.time))
        h_last = deposit_thickness(grid, f.positions, f.radii, f.left_domain,
                                   volumes).ravel()
        np.maximum(h_max, h_last, out=h_max)
        cell = _inside(grid, f.positions, f.left_domain)
        ok = cell >= 0 if volumes is None else (cell >= 0) & (np.asarray(volumes) > 0)
        speed = np.linalg.norm(np.asarray(f.velocities, dtype=float), axis=1)
        np.maximum.at(v_max, cell[ok], speed[ok])
        moving = ok & (speed > v_min)
        np.minimum.at(t_arr, cell[moving], float(f.time))
    if not times:
        raise ValueError("frames is invalid: no frames (the run wrote no snapshots)")
    v_max[np.isinf(v_max)] = np.nan
    t_arr[np.isinf(t_arr)] = np.nan
    sh = grid.shape
    return RunoutMaps(grid, h_max.reshape(sh), h_last.reshape(sh), v_max.reshape(sh),
                      t_arr.reshape(sh), np.asarray(times), float(v_min))


def snapshot_frames(run_dir: str | Path) -> Iterator[Frame]:
    """The frames of a run directory's snapshots (``particles.pvd``), in time order; a
    snapshot without ``left_domain`` (a plane-frame run) has none left."""

    for t, path in aio.list_snapshots(Path(run_dir)):
        s = aio.read_snapshot(t, path)
        vel, rad = s.get("velocity"), s.get("radius")
        if vel is None or rad is None:
            raise ValueError(f"{path}: a snapshot needs the point data 'velocity' and 'radius'")
        left = s.get("left_domain")
        yield Frame(t, s.points, np.asarray(rad, float), np.asarray(vel, float),
                    None if left is None else np.asarray(left).astype(bool))


def write_maps(maps: RunoutMaps, out_dir: str | Path, terrain, scale: float = 1.0, *,
               crs: str | None = None, geotiff: bool | None = None) -> list[Path]:
    """``max_thickness.asc``, ``final_thickness.asc``, ``max_speed.asc``, ``arrival_time.asc``
    in ``out_dir`` on the grid of ``terrain`` (a :class:`coupling.io.grids.Grid` in metres, the
    terrain file's): :meth:`RunoutMaps.in_metres`; NaN (never reached) as NODATA. ``crs`` (the
    terrain's coordinate system as WKT, None: unknown) is written beside each ``.asc`` as its
    ``.prj`` and tags the GeoTIFF copies ``<name>.tif``, written when ``geotiff`` is True, or
    None and rasterio is importable (as ``coupling.slope.outputs.write_maps`` does)."""

    if terrain.shape != maps.grid.shape:
        raise ValueError(f"terrain.shape={terrain.shape!r} is invalid: the maps are on a "
                         f"{maps.grid.shape} grid")
    if geotiff is None:
        geotiff = _has_rasterio()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, v in maps.in_metres(scale).items():
        g = Grid(v, terrain.xll, terrain.yll, terrain.cellsize, None, name)
        paths.append(write_asc(out / f"{name}.asc", g, nodata=-9999.0))
        if crs is not None:
            paths.append(write_prj(out / f"{name}.prj", crs))
        if geotiff:
            paths.append(write_geotiff(out / f"{name}.tif", g, crs=crs, nodata=-9999.0))
    log.info("wrote the runout maps (%d frames, t = %g..%g) to %s", maps.times.size,
             maps.times[0], maps.times[-1], out)
    return paths


def _has_rasterio() -> bool:
    try:
        import rasterio  # noqa: F401
    except ImportError:
        return False
    return True
