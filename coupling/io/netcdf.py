"""The CF conventions of every ``columns.nc`` (a TRIGRS project's, :mod:`coupling.slope.outputs`,
and a run's, :mod:`coupling.run.columns_nc`), and its atomic writer.

One place for the variables' attributes (``units``, ``long_name``, ``standard_name``), the
depth axis (positive down), the global attributes (``Conventions = "CF-1.8"``) and the
encoding (zlib level 4 after HDF5's byte shuffle, NaN as the fill value), so the two files read
alike in xarray, ncview and QGIS.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupling.io.output import atomic_path

__all__ = ["COLUMNS_NC", "DEPTH_ATTRS", "VAR_ATTRS", "global_attrs", "time_attrs",
           "write_dataset"]

COLUMNS_NC = "columns.nc"

VAR_ATTRS = {
    "pressure_head": {"units": "m", "long_name": "pressure head"},
    "theta": {"units": "1", "long_name": "volumetric water content",
              "standard_name": "volume_fraction_of_condensed_water_in_soil"},
    "factor_of_safety": {"units": "1", "long_name": "infinite-slope factor of safety"},
}
"""The attributes of the profile variables (time, cell, depth)."""

DEPTH_ATTRS = {"units": "m", "long_name": "depth below the surface (vertical)",
               "standard_name": "depth", "positive": "down", "axis": "Z"}
"""The attributes of the depth coordinate (in metres; a run in model units overrides
``units`` and ``long_name``)."""


def time_attrs(units: str = "s") -> dict[str, str]:
    """The attributes of the time coordinate: ``units`` since the start of the run."""
    return {"units": units, "long_name": "time since the start of the run", "axis": "T"}


def global_attrs(source: str) -> dict[str, str]:
    """The global attributes every ``columns.nc`` starts from; ``source`` the writing module."""
    return {"Conventions": "CF-1.8", "title": "rainslide soil columns",
            "source": f"rainslide ({source})"}


def write_dataset(path: str | Path, ds) -> Path:
    """Write the :mod:`xarray` Dataset ``ds`` to ``path`` through xarray's h5netcdf engine,
    atomically (:func:`coupling.io.output.atomic_path`), NaN as the fill value, compressed
    (zlib level 4 after HDF5's byte shuffle: on a 500 x 500 TRIGRS grid 2.9 s and 66 MB per
    variable instead of 4.6 s and 79 MB without the shuffle)."""
    enc = {name: {"zlib": True, "complevel": 4, "shuffle": True, "_FillValue": np.nan}
           for name in ds.data_vars}
    path = Path(path)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf", encoding=enc)
    return path
