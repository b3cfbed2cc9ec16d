"""A run's columns.nc (issue 21): CF-1.8 NetCDF beside columns.npz from the same arrays, in
seconds and metres where the scene has scales, in map coordinates on a terrain; a resumed run
writes the straight run's content."""

from __future__ import annotations

import dataclasses
import math
import signal

import numpy as np
import pytest
from helpers.scenes import HYDRO, TINY, with_keys

import dem.config
from coupling.io.grids import Grid, write_asc
from coupling.run.columns_nc import MODEL_LENGTH, MODEL_TIME
from coupling.run.driver import run
from coupling.scene.files import load_scene, loads_scene

xr = pytest.importorskip("xarray")

COUPLED = with_keys(TINY, dem="steps = 200")
HYDRO_ONLY = with_keys(HYDRO, hydro="columns = [2, 1]", output="columns_every = 10")
RICHARDS = """
[scene]
mode = "hydro"
[rain]
periods = [[0.0, 5.0], [0.1, 0.0]]
[soil]
model = "van_genuchten"
theta_r = 0.05
theta_s = 0.45
alpha = 1.0
n = 2.0
K_s = 10.0
h0 = -20.0
[hydro]
method = "richards"
bottom = "free"
L = 1.0
nz = 10
dt = 0.01
t_end = 0.2
[output]
columns_every = 5
"""


def _read(out):
    with xr.open_dataset(out / "columns.nc", engine="h5netcdf") as ds:
        return ds.load()


def _npz(out):
    with np.load(out / "columns.npz") as f:
        return {k: f[k] for k in f.files}


def _same_as_npz(ds, c, time_scale=1.0, length_scale=1.0):
    """Every array of columns.npz is in columns.nc (scaled to SI by the scene's scales)."""
    assert ds["theta"].dims == ("time", "cell", "depth")
    np.testing.assert_array_equal(ds["theta"].values, c["theta"])
    np.testing.assert_array_equal(ds["time"].values, c["t"] * time_scale)
    np.testing.assert_array_equal(ds["depth"].values, c["z"] * length_scale)
    np.testing.assert_array_equal(ds["k"].values, c["k"])
    balance = sorted(k for k in c if k.startswith("balance_"))
    assert balance and sorted(k for k in ds.data_vars if k.startswith("balance_")) == balance
    for k in balance:
        assert ds[k].dims == ("time", "cell") and ds[k].attrs["units"] == MODEL_LENGTH
        np.testing.assert_array_equal(ds[k].values, c[k], err_msg=k)
    if "fs" in c:
        assert ds["factor_of_safety"].dims == ("time", "cell", "depth")
        np.testing.assert_array_equal(ds["factor_of_safety"].values, c["fs"])
        np.testing.assert_array_equal(ds["t_fs_below_1"].values, c["t_fs_below_1"] * time_scale)
        np.testing.assert_array_equal(ds["z_fs_min"].values, c["z_fs_min"] * length_scale)
    else:
        assert "factor_of_safety" not in ds
    if "pressure_head" in c:  # the backend's head, in the depth's units
        assert ds["pressure_head"].dims == ("time", "cell", "depth")
        np.testing.assert_array_equal(ds["pressure_head"].values, c["pressure_head"]
                                      * length_scale)
        assert ds["pressure_head"].attrs["units"] == ds["depth"].attrs["units"]
        assert "pressure_head" not in ds.attrs
    else:  # none recorded, and the file says why
        assert "pressure_head" not in ds.data_vars and "theta only" in ds.attrs["pressure_head"]
    assert ds.attrs["Conventions"] == "CF-1.8"
    assert ds["depth"].attrs["positive"] == "down" and ds["time"].attrs["axis"] == "T"


def test_coupled_run_writes_columns_nc_in_model_units(tmp_path):
    out = tmp_path / "r"
    assert run(loads_scene(COUPLED, "tiny.toml"), out)["status"] == "completed"
    ds, c = _read(out), _npz(out)
    _same_as_npz(ds, c)
    assert "fs" in c
    np.testing.assert_array_equal(ds["x"].values, c["xy"][:, 0])
    np.testing.assert_array_equal(ds["y"].values, c["xy"][:, 1])
    assert ds["time"].attrs["units"] == MODEL_TIME and ds["depth"].attrs["units"] == MODEL_LENGTH
    assert ds["x"].attrs["units"] == MODEL_LENGTH and ds.attrs["mode"] == "coupled"


def test_scales_give_seconds_and_metres(tmp_path):
    scene = loads_scene(with_keys(COUPLED, scene="length_scale = 0.01\ntime_scale = 0.5"),
                        "tiny.toml")
    out = tmp_path / "r"
    assert run(scene, out)["status"] == "completed"
    ds, c = _read(out), _npz(out)
    _same_as_npz(ds, c, time_scale=0.5, length_scale=0.01)
    np.testing.assert_array_equal(ds["x"].values, c["xy"][:, 0] * 0.01)
    assert ds["time"].attrs["units"] == "s" and ds["depth"].attrs["units"] == "m"
    assert ds["t_fs_below_1"].attrs["units"] == "s" and ds["z_fs_min"].attrs["units"] == "m"


def test_first_trigger_run_writes_columns_nc(tmp_path):
    scene = loads_scene(with_keys(COUPLED, scene='mode = "first_trigger"'), "tiny.toml")
    out = tmp_path / "r"
    assert run(scene, out)["status"] == "completed"
    _same_as_npz(_read(out), _npz(out))


@pytest.mark.parametrize("text", [HYDRO_ONLY, RICHARDS], ids=["fractal", "richards"])
def test_hydro_only_run_writes_columns_nc(tmp_path, text):
    out = tmp_path / "h"
    assert run(loads_scene(text, "h.toml"), out)["status"] == "completed"
    ds, c = _read(out), _npz(out)
    _same_as_npz(ds, c)
    assert ds.sizes["cell"] == c["xy"].shape[0] and ds.attrs["mode"] == "hydro"
    np.testing.assert_array_equal(np.stack([ds["x"], ds["y"]], axis=1), c["xy"])


def test_richards_run_records_the_pressure_head_on_its_retention_curve(tmp_path):
    """A richards run's columns.nc carries its head h: at every node and frame the recorded
    water content (above theta_r, k = 1) is van Genuchten's theta(h) - theta_r, eq. of
    docs/model/richards.md; and a resumed run writes the straight run's heads."""
    out = tmp_path / "h"
    scene = loads_scene(RICHARDS, "h.toml")
    assert run(scene, out)["status"] == "completed"
    ds = _read(out)
    h, th = ds["pressure_head"].values, ds["theta"].values
    assert h.shape == th.shape and h.min() < -1.0 and np.isfinite(h).all()
    a, n, tr, ts = 1.0, 2.0, 0.05, 0.45
    se = np.where(h < 0, (1.0 + (a * np.abs(h)) ** n) ** -(1.0 - 1.0 / n), 1.0)
    np.testing.assert_allclose(th, (ts - tr) * se, rtol=1e-10, atol=1e-12)
    split = tmp_path / "split"

    def ctrl_c(step, total, info):
        if step == 10:
            signal.raise_signal(signal.SIGINT)

    assert run(scene, split, progress=ctrl_c)["status"] == "interrupted"
    assert run(scene, split, resume=True)["status"] == "completed"
    np.testing.assert_array_equal(_read(split)["pressure_head"].values, h)


def test_resumed_and_overwritten_runs_write_the_straight_runs_content(tmp_path):
    scene = loads_scene(COUPLED, "tiny.toml")
    straight, split = tmp_path / "straight", tmp_path / "split"
    run(scene, straight)

    def ctrl_c(step, total, info):
        if step == 100:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once

    assert run(scene, split, progress=ctrl_c)["status"] == "interrupted"
    assert _read(split).sizes["time"] < _read(straight).sizes["time"]
    assert run(scene, split, resume=True)["status"] == "completed"
    assert _read(straight).identical(_read(split))
    # --overwrite replaces the file; a resume of the finished run rewrites the same content
    assert run(scene, split, overwrite=True)["status"] == "completed"
    assert run(scene, split, resume=True)["status"] == "completed"
    assert _read(straight).identical(_read(split))
    # a hydrology-only run extended with --resume --steps
    hyd = loads_scene(HYDRO_ONLY, "h.toml")
    run(hyd, tmp_path / "h")
    run(hyd.with_steps(37), tmp_path / "h-short")
    run(hyd, tmp_path / "h-short", resume=True)
    assert _read(tmp_path / "h").identical(_read(tmp_path / "h-short"))


TERRAIN = """
[scene]
mode = "first_trigger"
seed = 2
[rain]
a = 1.0
duration = 1.0
[hydro]
nz = 12
[particles]
kind = "simulation1"
[dem]
steps = 100
[terrain]
file = "terrain.asc"
release = "release.asc"
thickness = 3.0
scale = 2.0
"""


@pytest.mark.skipif("terrain" not in {f.name for f in dataclasses.fields(dem.config.DEMConfig)},
                    reason="dem.DEMConfig has no terrain field")
def test_terrain_run_gives_map_coordinates_in_metres(tmp_path):
    nx, ny, cs = 8, 5, 2.0
    x = cs * (np.arange(nx) + 0.5)
    grid = Grid(100.0 - math.tan(math.radians(30.0)) * np.tile(x, (ny, 1)), 1000.0, 2000.0, cs)
    mask = np.zeros(grid.shape)
    mask[1, 1] = mask[1, 2] = mask[3, 2] = 1.0  # row 0 of a Grid is the southern row
    write_asc(tmp_path / "terrain.asc", grid)
    write_asc(tmp_path / "release.asc", Grid(mask, grid.xll, grid.yll, cs))
    (tmp_path / "scene.toml").write_text(TERRAIN)
    out = tmp_path / "r"
    assert run(load_scene(tmp_path / "scene.toml"), out)["status"] == "completed"
    ds, c = _read(out), _npz(out)
    _same_as_npz(ds, c, length_scale=2.0)  # terrain.scale: metres per model unit
    iy, ix = np.nonzero(mask)  # the release cells, in the terrain's order (iy * nx + ix)
    np.testing.assert_array_equal(ds["x"].values, 1000.0 + (ix + 0.5) * cs)
    np.testing.assert_array_equal(ds["y"].values, 2000.0 + (iy + 0.5) * cs)
    np.testing.assert_allclose(ds["x"].values, 1000.0 + c["xy"][:, 0] * 2.0, atol=1e-9)
    np.testing.assert_allclose(ds["y"].values, 2000.0 + c["xy"][:, 1] * 2.0, atol=1e-9)
    np.testing.assert_array_equal(ds["row"].values, ny - 1 - iy)
    np.testing.assert_array_equal(ds["col"].values, ix)
    assert ds["x"].attrs["units"] == "m" and ds.attrs["xllcorner"] == 1000.0
    assert ds.attrs["nrows"] == ny and ds.attrs["cellsize"] == cs
    assert "normal" in ds["depth"].attrs["long_name"]
