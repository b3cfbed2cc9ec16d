"""The terrain in a run directory (issue 14): what a run on a height field writes beside
``particles.pvd`` and what ``rainslide analyze`` reads back.

::

    DIR/terrain.vtu          the height field as a surface ParaView reads (meshio): one quad per
                             2 x 2 block of cell centres with data, points at (x, y, z_b) in the
                             particles' frame (model units), point data height, nodata and, at
                             the end of the run, the runout maps (coupling.terrain.runout)
    DIR/terrain.npz          x0, y0, cellsize, z (ny, nx; NaN = NODATA), nodata, scale and the
                             terrain file's lower-left corner xll, yll (metres)
    DIR/terrain.prj          the terrain file's coordinate system (ESRI WKT), when it has one
    DIR/runout/*.asc         the runout maps on the terrain file's grid, in metres (+ .prj with
                             the terrain's CRS, + .tif GeoTIFF tagged with it, with rasterio)
    DIR/terrain_map.vtu      terrain.vtu in the map frame (below): height and the runout maps
                             in the units of the .asc maps
    DIR/particles_map.pvd    the snapshots in the map frame: snapshots_map/particles_NNNNNN.vtu,
                             written at the end of the run from snapshots/ (radius and velocity
                             x scale: metres, metres per model time unit; the rest as they are)

The particles' (model) frame is the terrain grid's: its origin at the grid's lower-left corner
(xll, yll) and every length / ``scale``. The map frame is the terrain file's own, where the
input rasters and ``runout/*`` lie (QGIS, rasterio): :func:`map_points`, X = x scale + xll,
Y = y scale + yll, Z = z scale (metres). The model-frame files keep their bytes; the map-frame
copies are separate files beside them.

The surface's points are the cell centres, where the bilinear interpolant of
``dem.terrain.HeightField`` equals the grid values, so the drawn surface is the base the
particles stand on. A NODATA point has z = the lowest height of the grid and ``nodata = 1``;
no quad touches it.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from coupling.io import readers as aio
from coupling.io.grids import Grid, read_prj, write_prj
from coupling.io.output import atomic_path, write_pvd, write_vtu
from coupling.terrain import runout

log = logging.getLogger(__name__)

__all__ = ["MAP_PVD", "MAP_SNAPSHOTS", "TERRAIN_MAP_VTU", "map_field", "map_points",
           "read_terrain", "runout_from_run", "surface_mesh", "write_particles_map",
           "write_terrain", "write_terrain_vtu"]

MAP_PVD = "particles_map.pvd"
"""The map-frame copy of ``particles.pvd`` (its files in :data:`MAP_SNAPSHOTS`)."""
MAP_SNAPSHOTS = "snapshots_map"
TERRAIN_MAP_VTU = "terrain_map.vtu"
"""The map-frame copy of ``terrain.vtu``."""
SCALED_POINT_DATA = ("radius", "velocity")
"""Snapshot point data that :func:`write_particles_map` turns into metres (x scale)."""


def surface_mesh(x0: float, y0: float, cellsize: float, z: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(points (ny nx, 3), quads (M, 4)) of the surface through the cell centres; point
    iy * nx + ix is cell (iy, ix); a quad (counter-clockwise seen from above) for each 2 x 2
    block of centres whose heights are all data."""
    z = np.asarray(z, dtype=float)
    ny, nx = z.shape
    gx, gy = np.meshgrid(x0 + cellsize * np.arange(nx), y0 + cellsize * np.arange(ny))
    zz = np.where(np.isnan(z), np.nanmin(z) if np.isfinite(z).any() else 0.0, z)
    pts = np.stack([gx.ravel(), gy.ravel(), zz.ravel()], axis=1)
    idx = np.arange(ny * nx).reshape(ny, nx)
    quads = np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(),
                      idx[1:, :-1].ravel()], axis=1)
    ok = np.isfinite(z.ravel())[quads].all(axis=1)
    return pts, quads[ok]


def write_terrain_vtu(path: str | Path, field, point_data: dict[str, np.ndarray] | None = None
                      ) -> Path:
    """``field`` (anything with x0, y0, cellsize, z: a ``dem.terrain.HeightField``) as a VTU
    surface with the point data ``height``, ``nodata`` and ``point_data`` ((ny, nx) arrays,
    NaN kept)."""
    import meshio

    z = np.asarray(field.z, dtype=float)
    pts, quads = surface_mesh(field.x0, field.y0, field.cellsize, z)
    cells = [("quad", quads)] if len(quads) else [
        ("vertex", np.arange(len(pts), dtype=np.int64).reshape(-1, 1))]
    data = {"height": z.ravel(), "nodata": np.isnan(z).ravel().astype(np.int32)}
    for k, v in (point_data or {}).items():
        v = np.asarray(v, dtype=float)
        if v.shape != z.shape:
            raise ValueError(f"point_data[{k!r}].shape={v.shape!r} is invalid: the terrain is "
                             f"{z.shape}")
        data[k] = v.ravel()
    mesh = meshio.Mesh(pts, cells, point_data=data)
    with atomic_path(Path(path)) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return Path(path)


def map_points(points: np.ndarray, terrain) -> np.ndarray:
    """Model-frame points (N, 3) in the terrain file's map frame (metres): X = x s + xll,
    Y = y s + yll, Z = z s, with ``terrain``'s ``scale`` s and corner ``xll, yll``
    (:func:`read_terrain`); the inverse of ``coupling.io.grids.height_field``'s transform."""
    p = np.asarray(points, dtype=float) * terrain.scale
    return p + np.array([terrain.xll, terrain.yll, 0.0])


def map_field(terrain) -> SimpleNamespace:
    """``terrain`` (:func:`read_terrain`) as a height field in the map frame: x0, y0 (the
    centre of cell (0, 0), :func:`map_points`'s), cellsize and z in metres."""
    (x0, y0, _), = map_points([[terrain.x0, terrain.y0, 0.0]], terrain)
    return SimpleNamespace(x0=float(x0), y0=float(y0),
                           cellsize=terrain.cellsize * terrain.scale,
                           z=np.asarray(terrain.z, dtype=float) * terrain.scale)


def write_terrain(run_dir: str | Path, field, scale: float = 1.0, xll: float = 0.0,
                  yll: float = 0.0, crs: str | None = None) -> list[Path]:
    """``terrain.vtu``, ``terrain.npz`` of a run, ``terrain_map.vtu`` and, with ``crs`` (the
    terrain file's WKT), ``terrain.prj`` (see the module docstring)."""
    run_dir = Path(run_dir)
    npz = run_dir / "terrain.npz"
    with atomic_path(npz) as tmp:
        np.savez(tmp, x0=float(field.x0), y0=float(field.y0), cellsize=float(field.cellsize),
                 z=np.asarray(field.z, dtype=float), nodata=str(field.nodata),
                 scale=float(scale), xll=float(xll), yll=float(yll))
    paths = [write_terrain_vtu(run_dir / "terrain.vtu", field), npz]
    if crs is not None:
        paths.append(write_prj(run_dir / "terrain.prj", crs))
    t = read_terrain(run_dir)
    return paths + [write_terrain_vtu(run_dir / TERRAIN_MAP_VTU, map_field(t))]


def read_terrain(run_dir: str | Path) -> SimpleNamespace | None:
    """The terrain of a run directory (x0, y0, cellsize, z, nodata, scale, xll, yll and crs,
    the text of ``terrain.prj`` or None), or ``None`` for a run on the plane."""
    path = Path(run_dir) / "terrain.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as f:
        return SimpleNamespace(x0=float(f["x0"]), y0=float(f["y0"]),
                               cellsize=float(f["cellsize"]), z=np.array(f["z"]),
                               nodata=str(f["nodata"]), scale=float(f["scale"]),
                               xll=float(f["xll"]), yll=float(f["yll"]), crs=read_prj(path))


def write_particles_map(run_dir: str | Path, terrain=None) -> Path | None:
    """``particles_map.pvd`` and ``snapshots_map/``: each snapshot of ``particles.pvd`` with
    its points in the map frame (:func:`map_points`) and :data:`SCALED_POINT_DATA` x scale;
    files of an earlier run not listed now are removed. None without a terrain or
    snapshots."""
    import meshio

    run_dir = Path(run_dir)
    t = terrain if terrain is not None else read_terrain(run_dir)
    snaps = aio.list_snapshots(run_dir)
    if t is None or not snaps:
        return None
    out = run_dir / MAP_SNAPSHOTS
    out.mkdir(exist_ok=True)
    entries = []
    for time, path in snaps:
        mesh = meshio.read(path)
        data = {k: np.asarray(v) * t.scale if k in SCALED_POINT_DATA else np.asarray(v)
                for k, v in mesh.point_data.items()}
        write_vtu(out / path.name, map_points(mesh.points, t), data)
        entries.append((time, f"{MAP_SNAPSHOTS}/{path.name}"))
    keep = {Path(f).name for _, f in entries}
    for f in out.glob("particles_*.vtu"):
        if f.name not in keep:
            f.unlink()
    write_pvd(run_dir / MAP_PVD, entries)
    return run_dir / MAP_PVD


def mean_fall_line(terrain: SimpleNamespace) -> tuple[np.ndarray, float]:
    """The down-slope unit vector and slope angle of the terrain's least-squares mean plane
    z = a x + b y + c over its data cells: ``e = (-grad / |grad|, -|grad|) / sqrt(1 + |grad|^2)``
    and ``phi = atan |grad|``; on a planar DEM the fall line and the angle of eq. (19)'s plane.
    """
    z = np.asarray(terrain.z, dtype=float)
    iy, ix = np.nonzero(np.isfinite(z))
    if iy.size < 3:
        raise ValueError("terrain.z has fewer than 3 data cells: no mean plane")
    x = terrain.x0 + ix * terrain.cellsize
    y = terrain.y0 + iy * terrain.cellsize
    a, b, _ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), z[iy, ix],
                              rcond=None)[0]
    grad = math.hypot(a, b)
    if grad == 0.0:
        return np.array([1.0, 0.0, 0.0]), 0.0
    e = np.array([-a / grad, -b / grad, -grad]) / math.sqrt(1.0 + grad * grad)
    return e, math.atan(grad)


def runout_from_run(run_dir: str | Path, v_min: float = 1e-3, write: bool = True):
    """The runout maps of a terrain run from its snapshots (``None`` without a terrain);
    ``write``: also ``runout/*`` (.asc, .prj with the terrain's CRS, .tif with rasterio), the
    maps as point data of ``terrain.vtu`` and (in metres) of ``terrain_map.vtu``, and the
    snapshots in the map frame (:func:`write_particles_map`)."""

    run_dir = Path(run_dir)
    t = read_terrain(run_dir)
    if t is None:
        return None
    maps = runout.runout_maps(runout.CellGrid.of(t), runout.snapshot_frames(run_dir), v_min)
    if write:
        grid_m = Grid(np.zeros(t.z.shape), t.xll, t.yll, t.cellsize * t.scale)
        runout.write_maps(maps, run_dir / "runout", grid_m, t.scale, crs=t.crs)
        write_terrain_vtu(run_dir / "terrain.vtu", t, maps.as_dict())
        write_terrain_vtu(run_dir / TERRAIN_MAP_VTU, map_field(t), maps.in_metres(t.scale))
        write_particles_map(run_dir, t)
    return maps
