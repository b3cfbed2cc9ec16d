"""The terrain in a run directory (issue 14): what a run on a height field writes beside
``particles.pvd`` and what ``rainslide analyze`` reads back.

::

    DIR/terrain.vtu          the height field as a surface ParaView reads (meshio): one quad per
                             2 x 2 block of cell centres with data, points at (x, y, z_b) in the
                             particles' frame (model units), point data height, nodata and, at
                             the end of the run, the runout maps (coupling.terrain.runout)
    DIR/terrain.npz          x0, y0, cellsize, z (ny, nx; NaN = NODATA), nodata, scale and the
                             terrain file's lower-left corner xll, yll (metres)
    DIR/runout/*.asc         the runout maps on the terrain file's grid, in metres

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

from coupling.io.grids import Grid
from coupling.io.output import atomic_path
from coupling.terrain import runout

log = logging.getLogger(__name__)

__all__ = ["read_terrain", "runout_from_run", "surface_mesh", "write_terrain",
           "write_terrain_vtu"]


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


def write_terrain(run_dir: str | Path, field, scale: float = 1.0, xll: float = 0.0,
                  yll: float = 0.0) -> list[Path]:
    """``terrain.vtu`` and ``terrain.npz`` of a run (see the module docstring)."""
    run_dir = Path(run_dir)
    npz = run_dir / "terrain.npz"
    with atomic_path(npz) as tmp:
        np.savez(tmp, x0=float(field.x0), y0=float(field.y0), cellsize=float(field.cellsize),
                 z=np.asarray(field.z, dtype=float), nodata=str(field.nodata),
                 scale=float(scale), xll=float(xll), yll=float(yll))
    return [write_terrain_vtu(run_dir / "terrain.vtu", field), npz]


def read_terrain(run_dir: str | Path) -> SimpleNamespace | None:
    """The terrain of a run directory (x0, y0, cellsize, z, nodata, scale, xll, yll), or
    ``None`` for a run on the plane."""
    path = Path(run_dir) / "terrain.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as f:
        return SimpleNamespace(x0=float(f["x0"]), y0=float(f["y0"]),
                               cellsize=float(f["cellsize"]), z=np.array(f["z"]),
                               nodata=str(f["nodata"]), scale=float(f["scale"]),
                               xll=float(f["xll"]), yll=float(f["yll"]))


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
    ``write``: also ``runout/*.asc`` and the maps as point data of ``terrain.vtu``."""

    run_dir = Path(run_dir)
    t = read_terrain(run_dir)
    if t is None:
        return None
    maps = runout.runout_maps(runout.CellGrid.of(t), runout.snapshot_frames(run_dir), v_min)
    if write:
        grid_m = Grid(np.zeros(t.z.shape), t.xll, t.yll, t.cellsize * t.scale)
        runout.write_maps(maps, run_dir / "runout", grid_m, t.scale)
        write_terrain_vtu(run_dir / "terrain.vtu", t, maps.as_dict())
    return maps
