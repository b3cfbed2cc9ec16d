"""coupling.slope.outputs: columns.nc (CF-NetCDF through xarray) and the maps/ rasters."""

import sys

import numpy as np
import pytest
import xarray as xr

from coupling.io.grids import Grid, GridError, read_asc, read_geotiff
from coupling.slope import outputs as so

# a 3 x 4 grid, cell (row 0 from the top, col 3) NODATA: 11 data cells
GRID = Grid(np.where(np.arange(12).reshape(3, 4) == 11, np.nan, 1.0), xll=500000.0,
            yll=4100000.0, cellsize=10.0, nodata=-9999.0)
ROWS = np.array([0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2])  # from the top; (0, 3) missing
COLS = np.array([0, 1, 2, 0, 1, 2, 3, 0, 1, 2, 3])


def _profiles(nt=3, ncell=11, nz=5):
    rng = np.random.default_rng(7)
    p = rng.normal(size=(nt, ncell, nz))
    p[1, ncell // 2, 2] = np.nan  # a missing value is kept
    return p, rng.uniform(0.05, 0.4, size=p.shape), rng.uniform(0.5, 10.0, size=p.shape)


def test_columns_nc_reads_back_with_xarray(tmp_path):
    p, th, fs = _profiles()
    t = np.array([0.0, 1800.0, 3600.0])
    z = np.linspace(0.0, 2.0, 5)
    path = so.write_columns_nc(tmp_path / "columns.nc", time=t, depth=z, pressure_head=p,
                               theta=th, factor_of_safety=fs, row=ROWS, col=COLS, grid=GRID)
    assert [f.name for f in tmp_path.iterdir()] == ["columns.nc"]  # no temporary left
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        for name, want in (("pressure_head", p), ("theta", th), ("factor_of_safety", fs)):
            assert ds[name].dims == ("time", "cell", "depth")
            np.testing.assert_array_equal(ds[name].values, want)  # NaN where NaN
        assert ds["pressure_head"].attrs["units"] == "m"
        assert ds["theta"].attrs["standard_name"] == "volume_fraction_of_condensed_water_in_soil"
        assert ds["factor_of_safety"].attrs["units"] == "1"
        assert ds["time"].dtype == np.float64  # seconds, not decoded to timedeltas
        np.testing.assert_array_equal(ds["time"].values, t)
        assert ds["time"].attrs["units"] == "s"
        np.testing.assert_array_equal(ds["depth"].values, z)
        assert (ds["depth"].attrs["units"], ds["depth"].attrs["positive"],
                ds["depth"].attrs["standard_name"]) == ("m", "down", "depth")
        np.testing.assert_array_equal(ds["node_depth"].values, np.tile(z, (11, 1)))
        np.testing.assert_array_equal(ds["row"].values, ROWS)
        np.testing.assert_array_equal(ds["col"].values, COLS)
        assert ds["row"].dims == ("cell",)
        assert ds.attrs["Conventions"] == "CF-1.8"
        assert (ds.attrs["nrows"], ds.attrs["ncols"], ds.attrs["cellsize"]) == (3, 4, 10.0)
        assert ds.attrs["xllcorner"] == 500000.0


def test_columns_nc_per_cell_depths_and_refusals(tmp_path):
    p, th, _ = _profiles(nt=2, ncell=3, nz=4)
    z = np.array([np.linspace(0, 1, 4), np.linspace(0, 2, 4), np.linspace(0, 1.5, 4)])
    path = so.write_columns_nc(tmp_path / "c.nc", time=[0.0, 60.0], depth=z, pressure_head=p,
                               row=[0, 1, 2], col=[0, 0, 0])
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert "depth" not in ds.coords and "theta" not in ds
        np.testing.assert_array_equal(ds["node_depth"].values, z)
    kw = dict(time=[0.0, 60.0], depth=z, pressure_head=p, row=[0, 1, 2], col=[0, 0, 0])
    with pytest.raises(ValueError, match=r"theta.shape=\(2, 3, 3\) is invalid"):
        so.columns_dataset(**kw, theta=th[..., :3])
    with pytest.raises(ValueError, match=r"time.shape=\(1,\) is invalid"):
        so.columns_dataset(**{**kw, "time": [0.0]})
    with pytest.raises(ValueError, match="depth.shape"):
        so.columns_dataset(**{**kw, "depth": z[:2]})
    with pytest.raises(ValueError, match="row/col is invalid: a cell lies outside"):
        so.columns_dataset(**kw, grid=GRID.__class__(np.ones((2, 2)), 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="col is invalid"):
        so.columns_dataset(**{**kw, "col": [0.5, 0, 0]})


def _min_fields():
    nt = 2
    fs = np.array([np.linspace(0.5, 3.0, 11), np.linspace(0.4, 2.0, 11)])
    fs[0, 3] = 1.0  # exactly 1: not failed
    z = np.full((nt, 11), 1.25)
    psi = np.arange(22, dtype=float).reshape(nt, 11) / 10 - 1.0
    return np.array([3600.0, 7200.0]), fs, z, psi


def test_maps_read_back_equal_the_arrays_with_nodata_kept(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rasterio", None)  # no GeoTIFF without rasterio
    t, fs, z, psi = _min_fields()
    files = so.write_maps(tmp_path, GRID, ROWS, COLS, t, fs, z, psi)
    names = sorted(f.name for f in files)
    assert names == sorted([f"{n}_{k}.asc" for n in ("fs_min", "z_fs_min", "psi_fs_min")
                            for k in (1, 2)] + ["time_of_failure.asc"])
    assert sorted(f.name for f in (tmp_path / "maps").iterdir()) == names
    for k in (1, 2):
        for name, a in (("fs_min", fs), ("z_fs_min", z), ("psi_fs_min", psi)):
            g = read_asc(tmp_path / "maps" / f"{name}_{k}.asc")
            assert (g.xll, g.yll, g.cellsize, g.nodata) == (500000.0, 4100000.0, 10.0, -9999.0)
            # row 0 of read_asc is the south: the top row is values[-1]
            np.testing.assert_array_equal(g.values[GRID.nrows - 1 - ROWS, COLS], a[k - 1])
            assert np.isnan(g.values[2, 3])  # the NODATA cell (top row, last column)
    tf = read_asc(tmp_path / "maps" / "time_of_failure.asc").values[GRID.nrows - 1 - ROWS, COLS]
    want = np.where(fs[0] < 1, 3600.0, np.where(fs[1] < 1, 7200.0, np.nan))
    np.testing.assert_array_equal(tf, want)
    assert tf[3] == 7200.0 and tf[0] == 3600.0 and np.isnan(tf[4:]).all()  # FS = 1 holds
    text = (tmp_path / "maps" / "time_of_failure.asc").read_text()
    assert "NODATA_value -9999.0" in text and text.count("-9999.0") >= 2


def test_maps_geotiff_needs_rasterio_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rasterio", None)
    t, fs, z, psi = _min_fields()
    with pytest.raises(GridError, match=r"fs_min_1\.tif: writing GeoTIFF needs rasterio") as e:
        so.write_maps(tmp_path, GRID, ROWS, COLS, t, fs, z, psi, geotiff=True)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=r"z_fs_min.shape=\(1, 11\) is invalid"):
        so.write_maps(tmp_path, GRID, ROWS, COLS, t, fs, z[:1], psi)


def test_maps_geotiff_with_crs(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    t, fs, z, psi = _min_fields()
    so.write_maps(tmp_path, GRID, ROWS, COLS, t, fs, z, psi, crs="EPSG:32610", geotiff=True)
    for stem, a in (("fs_min_2", fs[1]), ("psi_fs_min_1", psi[0])):
        g = read_geotiff(tmp_path / "maps" / f"{stem}.tif")
        a_asc = read_asc(tmp_path / "maps" / f"{stem}.asc")
        np.testing.assert_array_equal(g.values, a_asc.values)
        np.testing.assert_array_equal(g.values[GRID.nrows - 1 - ROWS, COLS], a)
        assert (g.xll, g.yll, g.cellsize) == (500000.0, 4100000.0, 10.0)
        with rasterio.open(tmp_path / "maps" / f"{stem}.tif") as src:
            assert src.crs.to_epsg() == 32610
