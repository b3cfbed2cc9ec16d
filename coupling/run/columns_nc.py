"""A run's ``columns.nc``: the arrays of its ``columns.npz`` as CF-1.8 NetCDF (issue 21).

Written beside ``columns.npz`` by every ``rainslide run`` that writes one (coupled,
first_trigger and hydro modes), from the same arrays (:meth:`coupling.io.output.ColumnsRecorder.
arrays`: nothing is computed twice), with the conventions of a TRIGRS project's file
(:mod:`coupling.io.netcdf`, :mod:`coupling.slope.outputs`)::

    theta            (time, cell, depth) [1]  the k-scaled water content of eq. (8) (npz theta)
    factor_of_safety (time, cell, depth) [1]  runs with particles: eq. (9) for a particle at
                                              rest (coupling.run.safety; npz fs)
    t_fs_below_1     (cell)  the first time FS < 1 in the column (NaN: never), time's units
    z_fs_min         (cell)  the depth of the least FS then (NaN: never), depth's units
    balance_<term>   (time, cell)  the water balance where the backend keeps one (npz
                                   balance_<term>; amounts per unit area in the backend's
                                   variables, coupling.run.balance; never scaled)
    k                (cell) [1]  the column's k(x, y) of eq. (8)
    time  (time)   seconds with scene.time_scale (t x time_scale), else model time units
    depth (depth)  the hydrology's physical depth z below the surface (not the fractal z*),
                   positive down: metres with scene.length_scale (or a terrain's scale), else
                   model length units; on a terrain measured along the local normal, else
                   along the particle frame's z (normal to the slope plane)
    x, y  (cell)   the column centres: map coordinates in metres on a terrain (the grid's
                   xllcorner, yllcorner + the release cells' centres), else the npz xy x
                   length_scale (metres) or model length units
    row, col (cell) a terrain run only: the release cell, row 0 = the grid's top row (as in a
                   TRIGRS project's file and ESRI ASCII)

    pressure_head    (time, cell, depth)  where the backend has one (richards; the infinite-slope
                                          methods): its head h per node, depth's units (npz
                                          pressure_head); else the global attribute
                                          ``pressure_head`` says why there is none
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupling.io.netcdf import (
    COLUMNS_NC,
    DEPTH_ATTRS,
    VAR_ATTRS,
    global_attrs,
    time_attrs,
    write_dataset,
)

__all__ = ["COLUMNS_NC", "MODEL_LENGTH", "MODEL_TIME", "columns_dataset", "write_columns_nc"]

MODEL_TIME = "model time unit"
"""The time's ``units`` attribute of a scene without scene.time_scale."""
MODEL_LENGTH = "model length unit"
"""The length's ``units`` attribute of a scene without scene.length_scale (nor a terrain)."""

NO_PRESSURE_HEAD = ("not written: the run's hydrology backend has no pressure head (the "
                    "fractal and fractional equations are in theta only)")


def _scales(scene) -> tuple[float | None, float | None]:
    """(seconds, metres) per model time and length unit, None where the scene gives none."""
    sc = scene.sections.scene
    length = sc.length_scale
    if length is None and scene.terrain is not None:
        length = float(scene.terrain.scale)
    return sc.time_scale, length


def _map_cells(terrain) -> dict[str, tuple]:
    """x, y [m] (the release cells' centres on the terrain grid) and row (0 = top), col."""
    g = terrain.grid
    iy, ix = np.divmod(np.asarray(terrain.cells), g.values.shape[1])
    along = {"units": "1"}
    return {
        "x": ("cell", g.xll + (ix + 0.5) * g.cellsize,
              {"units": "m", "long_name": "column centre, map x (easting)",
               "standard_name": "projection_x_coordinate", "axis": "X"}),
        "y": ("cell", g.yll + (iy + 0.5) * g.cellsize,
              {"units": "m", "long_name": "column centre, map y (northing)",
               "standard_name": "projection_y_coordinate", "axis": "Y"}),
        "row": ("cell", (g.values.shape[0] - 1 - iy).astype(np.int32),
                {**along, "long_name": "grid row, 0 = the top (northern) row"}),
        "col": ("cell", ix.astype(np.int32),
                {**along, "long_name": "grid column, 0 = the western column"}),
    }


def columns_dataset(arrays: dict[str, np.ndarray], scene, *, balance_variables: str = ""):
    """The :mod:`xarray` Dataset of a run's ``columns.nc`` (see the module docstring) from the
    ``columns.npz`` ``arrays`` of ``scene``; ``balance_variables`` says in which variables the
    balance terms are kept (:func:`coupling.run.balance.variables`).

    Scaled to SI by the scene's scales: time = t x scene.time_scale [s], depth = z x
    length_scale [m], x, y = xy x length_scale [m] (a terrain: the grid's map coordinates)."""
    import xarray as xr

    ts, ls = _scales(scene)
    tu, lu = ("s" if ts else MODEL_TIME), ("m" if ls else MODEL_LENGTH)
    to_t = (lambda a: np.asarray(a, float) * ts) if ts else (lambda a: np.asarray(a, float))
    to_l = (lambda a: np.asarray(a, float) * ls) if ls else (lambda a: np.asarray(a, float))
    on_terrain = scene.terrain is not None
    depth = {**DEPTH_ATTRS, "units": lu,
             "long_name": "depth below the soil surface"
             + (" (along the local normal)" if on_terrain else
                " (along the particle frame's z, normal to the slope plane)"),
             "comment": "the hydrology's physical depth z (not the fractal z*)"}
    dims = ("time", "cell", "depth")
    data = {"theta": (dims, arrays["theta"], VAR_ATTRS["theta"])}
    if "fs" in arrays:
        data["factor_of_safety"] = (dims, arrays["fs"], {
            **VAR_ATTRS["factor_of_safety"],
            "long_name": "factor of safety of eq. (9) for a particle at rest "
                         "(coupling.run.safety)"})
        data["t_fs_below_1"] = ("cell", to_t(arrays["t_fs_below_1"]), {
            "units": tu, "long_name": "first time the factor of safety < 1 in the column "
                                      "(NaN: never)"})
        data["z_fs_min"] = ("cell", to_l(arrays["z_fs_min"]), {
            **{k: depth[k] for k in ("units", "positive")},
            "long_name": "depth of the least factor of safety at t_fs_below_1 (NaN: never)"})
    if "pressure_head" in arrays:
        data["pressure_head"] = (dims, to_l(arrays["pressure_head"]), {
            **VAR_ATTRS["pressure_head"], "units": lu,
            "comment": "the backend's pressure head h (hydro.Stepper.pressure_head), one per "
                       "node; not k-scaled"})
    for name in (n for n in arrays if n.startswith("balance_")):
        data[name] = (("time", "cell"), arrays[name], {
            "units": MODEL_LENGTH,
            "long_name": f"water balance: {name.removeprefix('balance_')} per unit area of "
                         "the column since the start (not scaled)",
            "comment": f"in the backend's variables: {balance_variables}"})
    data["k"] = ("cell", arrays["k"], {"units": "1", "long_name": "k(x, y) of eq. (8)"})
    coords = {"time": ("time", to_t(arrays["t"]), time_attrs(tu)),
              "depth": ("depth", to_l(arrays["z"]), depth)}
    if on_terrain:
        coords.update(_map_cells(scene.terrain))
    else:
        xy = to_l(arrays["xy"])
        coords["x"] = ("cell", xy[:, 0], {"units": lu, "long_name": "column centre x"})
        coords["y"] = ("cell", xy[:, 1], {"units": lu, "long_name": "column centre y"})
    attrs = global_attrs("coupling.run.columns_nc")
    attrs.update(mode=scene.mode, scene=str(scene.name))
    if "pressure_head" not in arrays:
        attrs["pressure_head"] = NO_PRESSURE_HEAD
    if on_terrain:
        g = scene.terrain.grid
        attrs.update(ncols=g.values.shape[1], nrows=g.values.shape[0], xllcorner=g.xll,
                     yllcorner=g.yll, cellsize=g.cellsize)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_columns_nc(run_dir: str | Path, arrays: dict[str, np.ndarray], scene, *,
                     balance_variables: str = "") -> Path:
    """Write ``run_dir/columns.nc`` (:func:`columns_dataset`) atomically; returns its path."""
    ds = columns_dataset(arrays, scene, balance_variables=balance_variables)
    return write_dataset(Path(run_dir) / COLUMNS_NC, ds)
