"""TRIGRS-grade outputs of a run on a grid (issue 20): ``columns.nc`` and the ``maps/`` rasters.

::

    DIR/columns.nc                 CF-1.8 NetCDF-4 (xarray, h5netcdf engine)
        pressure_head    (time, cell, depth)  [m]
        theta            (time, cell, depth)  [1]   volumetric water content
        factor_of_safety (time, cell, depth)  [1]   infinite slope (coupling.slope.infinite_slope)
        time  (time)   [s] since the start of the run
        depth (depth)  [m] vertical, positive down, below the surface (when every cell has
                       the same nodes; else the 2-D node_depth (cell, depth) only)
        node_depth (cell, depth) [m] the depth of every node of every cell (always)
        row, col (cell) 0-based, row 0 = the grid's top (northern) row as in ESRI ASCII
        global attributes: Conventions = "CF-1.8", title, source, history, and the grid's
                       ncols, nrows, xllcorner, yllcorner, cellsize where one is given
    DIR/maps/fs_min_<k>.asc        least FS over depth at output time k = 1, 2, ...
    DIR/maps/z_fs_min_<k>.asc      its depth [m]
    DIR/maps/psi_fs_min_<k>.asc    the pressure head there [m]
    DIR/maps/time_of_failure.asc   first output time with least FS < 1 [s]; NODATA where
                                   it never is (and outside the grid's data)
    DIR/maps/*.tif                 the same as GeoTIFF when rasterio is installed, with the
                                   input's CRS when one is given
    DIR/maps/*.prj                 that CRS (ESRI WKT, the input's .prj copied) beside each
                                   .asc map, when one is given

The maps lie on the input grid (its corner, cell size, NODATA value) and are written with
:func:`coupling.io.grids.write_asc`; every file is written atomically
(:func:`coupling.io.output.atomic_path`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coupling.io.grids import Grid, write_asc, write_geotiff, write_prj
from coupling.io.netcdf import (
    COLUMNS_NC,
    DEPTH_ATTRS,
    VAR_ATTRS,
    global_attrs,
    time_attrs,
    write_dataset,
)
from coupling.slope.infinite_slope import time_of_failure

log = logging.getLogger(__name__)

__all__ = ["COLUMNS_NC", "MAPS_DIR", "columns_dataset", "write_columns_nc", "cells_to_grid",
           "write_maps", "write_prj"]

MAPS_DIR = "maps"


def _lazy(v) -> bool:
    """A Dask array (written chunk by chunk, never loaded whole)."""
    return hasattr(v, "dask") and hasattr(v, "chunks")


def _profiles(name: str, values, shape: tuple[int, int, int] | None) -> np.ndarray:
    v = values if _lazy(values) and values.dtype == np.float64 else \
        np.asarray(values, dtype=np.float64)
    if v.ndim != 3 or (shape is not None and v.shape != shape):
        raise ValueError(f"{name}.shape={v.shape!r} is invalid: {name} must be (time, cell, "
                         f"depth)" + (f" = {shape!r} like pressure_head" if shape else ""))
    return v


def columns_dataset(*, time, depth, pressure_head, row, col, theta=None,
                    factor_of_safety=None, grid: Grid | None = None,
                    attrs: dict | None = None):
    """The :mod:`xarray` Dataset of ``columns.nc`` (see the module docstring).

    ``pressure_head``, ``theta``, ``factor_of_safety``: (nt, ncell, nz) (``theta`` and
    ``factor_of_safety`` may be None: left out); ``time`` (nt,) [s]; ``depth`` (nz,) or
    (ncell, nz) [m]; ``row``, ``col`` (ncell,) 0-based, row 0 the top row; ``grid`` the
    input grid (its geometry goes into the global attributes and bounds row and col);
    ``attrs`` more global attributes. The profiles and a 2-D ``depth`` may be Dask arrays
    (then kept lazy: written chunk by chunk; a lazy 2-D ``depth`` gives no ``depth``
    coordinate, so pass the nodes as 1-D where every cell has the same)."""
    import xarray as xr

    p = _profiles("pressure_head", pressure_head, None)
    nt, ncell, nz = p.shape
    t = np.asarray(time, dtype=np.float64)
    if t.shape != (nt,):
        raise ValueError(f"time.shape={t.shape!r} is invalid: one time per profile ({nt},)")
    z = depth if _lazy(depth) else np.asarray(depth, dtype=np.float64)
    if z.shape not in ((nz,), (ncell, nz)):
        raise ValueError(f"depth.shape={z.shape!r} is invalid: depth must be ({nz},) or "
                         f"({ncell}, {nz})")
    r, c = (np.asarray(a) for a in (row, col))
    for name, a in (("row", r), ("col", c)):
        if a.shape != (ncell,) or not np.issubdtype(a.dtype, np.integer) or (a < 0).any():
            raise ValueError(f"{name} is invalid: {name} must be {ncell} integers >= 0")
    if grid is not None and ((r >= grid.nrows).any() or (c >= grid.ncols).any()):
        raise ValueError(f"row/col is invalid: a cell lies outside the {grid.nrows} x "
                         f"{grid.ncols} grid")
    dims = ("time", "cell", "depth")
    data = {"pressure_head": (dims, p, VAR_ATTRS["pressure_head"])}
    for name, v in (("theta", theta), ("factor_of_safety", factor_of_safety)):
        if v is not None:
            data[name] = (dims, _profiles(name, v, p.shape), VAR_ATTRS[name])
    if _lazy(p) or _lazy(z):  # the chunked run (coupling.trigrs.chunks): kept lazy
        import dask.array as da

        node_depth = z if z.ndim == 2 else da.broadcast_to(
            z, (ncell, nz), chunks=(p.chunks[1] if _lazy(p) else ncell, nz))
        common = z if z.ndim == 1 else None
    else:
        node_depth = np.array(np.broadcast_to(z, (ncell, nz)))
        common = node_depth[0] if z.ndim == 1 or bool((z == z[:1]).all()) else None
    coords = {
        "time": ("time", t, time_attrs("s")),
        "row": ("cell", r.astype(np.int32),
                {"units": "1", "long_name": "grid row, 0 = the top (northern) row"}),
        "col": ("cell", c.astype(np.int32),
                {"units": "1", "long_name": "grid column, 0 = the western column"}),
        "node_depth": (("cell", "depth"), node_depth, DEPTH_ATTRS),
    }
    if common is not None:
        coords["depth"] = ("depth", np.array(common), DEPTH_ATTRS)
    gattrs = global_attrs("coupling.slope.outputs")
    if grid is not None:
        gattrs.update(ncols=grid.ncols, nrows=grid.nrows, xllcorner=grid.xll,
                      yllcorner=grid.yll, cellsize=grid.cellsize)
    gattrs.update(attrs or {})
    return xr.Dataset(data, coords=coords, attrs=gattrs)


def write_columns_nc(path: str | Path, **kwargs) -> Path:
    """Write :func:`columns_dataset` (same keywords) to ``path`` with the shared CF writer
    (:func:`coupling.io.netcdf.write_dataset`: atomic, compressed, NaN as the fill value)."""
    ds = columns_dataset(**kwargs)
    path = write_dataset(path, ds)
    log.info("wrote %s: %d times x %d cells x %d nodes", path, ds.sizes["time"],
             ds.sizes["cell"], ds.sizes["depth"])
    return path


def cells_to_grid(values, rows, cols, grid: Grid, source: str = "") -> Grid:
    """Per-cell ``values`` (ncell,) at ``rows`` (0 = the top row) and ``cols`` as a
    :class:`Grid` on ``grid``'s geometry (NaN elsewhere)."""
    v = np.asarray(values, dtype=np.float64)
    r, c = np.asarray(rows), np.asarray(cols)
    if v.shape != r.shape or v.shape != c.shape or v.ndim != 1:
        raise ValueError(f"values.shape={v.shape!r} is invalid: one value per cell "
                         f"({r.shape[0] if r.ndim else 0},) is expected")
    out = np.full(grid.shape, np.nan)
    out[grid.nrows - 1 - r, c] = v
    return Grid(out, grid.xll, grid.yll, grid.cellsize, grid.nodata, source=source)


def write_maps(out_dir: str | Path, grid: Grid, rows, cols, times: Sequence[float], fs_min,
               z_fs_min, psi_fs_min, *, crs=None, geotiff: bool | None = None,
               prj: str | None = None) -> list[Path]:
    """Write ``DIR/maps/`` (see the module docstring): ``fs_min``, ``z_fs_min``,
    ``psi_fs_min`` are (nt, ncell) at ``times`` (nt,) [s]; ``rows``/``cols`` place the
    cells on ``grid`` (the input grid). ``geotiff``: None writes .tif files too when rasterio
    is importable, True requires it, False never; ``crs`` (anything rasterio takes: "EPSG:32610",
    WKT) tags them; ``prj`` (the input's .prj text) is written beside every .asc map as
    ``<name>.prj``. Returns the files written."""
    fields = {"fs_min": fs_min, "z_fs_min": z_fs_min, "psi_fs_min": psi_fs_min}
    t = np.asarray(times, dtype=np.float64)
    arrays = {}
    for name, v in fields.items():
        a = np.asarray(v, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != t.shape[0]:
            raise ValueError(f"{name}.shape={a.shape!r} is invalid: {name} must be (nt, ncell) "
                             f"with nt = len(times) = {t.shape[0]}")
        arrays[name] = a
    if geotiff is None:
        try:
            import rasterio  # noqa: F401
        except ImportError:
            geotiff = False
        else:
            geotiff = True
    maps = Path(out_dir) / MAPS_DIR
    maps.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def put(stem: str, values: np.ndarray) -> None:
        g = cells_to_grid(values, rows, cols, grid, source=stem)
        written.append(write_asc(maps / f"{stem}.asc", g))
        if prj is not None:
            written.append(write_prj(maps / f"{stem}.prj", prj))
        if geotiff:
            written.append(write_geotiff(maps / f"{stem}.tif", g, crs=crs))

    for k in range(t.shape[0]):
        for name, a in arrays.items():
            put(f"{name}_{k + 1}", a[k])
    put("time_of_failure", time_of_failure(arrays["fs_min"], t))
    log.info("wrote %d maps in %s", len(written), maps)
    return written

