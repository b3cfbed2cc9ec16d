"""A terrain run's spatial outputs in one map frame (issue 21, "Outputs in map coordinates"):
the map-frame snapshots (particles_map.pvd), terrain_map.vtu and the runout rasters overlay
the terrain file's grid (its corner, cell size, metres), and the rasters carry its CRS."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers.crs import UTM10N_ESRI

import dem.config
from coupling.io.grids import Grid, read_asc, write_asc

if "terrain" not in {f.name for f in dataclasses.fields(dem.config.DEMConfig)}:
    pytest.skip("dem.DEMConfig has no terrain field", allow_module_level=True)

XLL, YLL, CELL, SCALE = 512_340.0, 4_180_560.0, 2.0, 2.0
RELEASE = ((2, 2), (2, 3), (3, 2), (3, 3))  # (iy, ix), row 0 south
SCENE = """
[scene]
mode = "coupled"
seed = 1
[rain]
a = 1.0
duration = 1.0
[hydro]
nz = 12
[particles]
kind = "simulation1"
[dem]
steps = 400
max_kinetic_energy = 10.0
[coupling]
exchange_interval = 10
[output]
timeseries_every = 50
snapshot_interval = 200
checkpoint_interval = 0
columns_every = 100
write = ["timeseries", "triggers", "snapshots", "columns"]
[terrain]
file = "terrain.asc"
release = "release.asc"
thickness = 5.0
scale = {scale}
"""


def _grid() -> Grid:
    """A gentle plane (10 degrees, falling east) plus a bump, on a UTM 10N corner."""
    ny, nx = 7, 9
    x = CELL * (np.arange(nx) + 0.5)
    y = CELL * (np.arange(ny) + 0.5)
    gx, gy = np.meshgrid(x, y)
    z = 120.0 - math.tan(math.radians(10.0)) * gx + 0.3 * np.sin(gy / 3.0)
    return Grid(z, XLL, YLL, CELL)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from coupling.run.driver import run
    from coupling.scene.files import load_scene

    d = tmp_path_factory.mktemp("mapframe")
    g = _grid()
    write_asc(d / "terrain.asc", g)
    (d / "terrain.prj").write_text(UTM10N_ESRI)
    m = np.zeros(g.shape)
    for iy, ix in RELEASE:
        m[iy, ix] = 1.0
    write_asc(d / "release.asc", Grid(m, g.xll, g.yll, g.cellsize))
    (d / "scene.toml").write_text(SCENE.format(scale=SCALE))
    s = run(load_scene(d / "scene.toml"), d / "run")
    assert s["status"] == "completed", s.get("message")
    return d / "run"


def _raster(path):
    """(values row 0 south, xll, yll, cellsize, crs or None): rasterio if there, else .asc."""
    try:
        import rasterio
    except ImportError:
        g = read_asc(path.with_suffix(".asc"))
        return g.values, g.xll, g.yll, g.cellsize, None
    with rasterio.open(path.with_suffix(".tif")) as src:
        v = src.read(1).astype(float)[::-1]
        v[v == src.nodata] = np.nan
        tr = src.transform
        return v, tr.c, tr.f + tr.e * src.height, tr.a, src.crs


def _last_map_snapshot(run_dir):
    import meshio

    from coupling.io.output import read_pvd

    entries = read_pvd(run_dir / "particles_map.pvd")
    assert len(entries) == len(read_pvd(run_dir / "particles.pvd")) >= 2
    return meshio.read(run_dir / entries[-1][1]), meshio.read(
        run_dir / read_pvd(run_dir / "particles.pvd")[-1][1])


def test_particles_terrain_and_rasters_share_the_map_frame(run_dir):
    import meshio

    from dem.terrain import HeightField

    g = _grid()
    h, xll, yll, cs, _ = _raster(run_dir / "runout" / "final_thickness")
    assert h.shape == g.shape
    assert (xll, yll, cs) == pytest.approx((XLL, YLL, CELL), abs=1e-9)
    # terrain_map.vtu: a point at every cell centre of the raster, z = the terrain's height
    t = meshio.read(run_dir / "terrain_map.vtu")
    cx = xll + cs * (np.arange(g.ncols) + 0.5)
    cy = yll + cs * (np.arange(g.nrows) + 0.5)
    gx, gy = np.meshgrid(cx, cy)
    np.testing.assert_allclose(t.points[:, 0], gx.ravel(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(t.points[:, 1], gy.ravel(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(t.points[:, 2], g.values.ravel(), rtol=1e-12)
    np.testing.assert_allclose(t.point_data["final_thickness"], np.nan_to_num(h.ravel(),
                               nan=0.0), rtol=1e-12)
    # the particles, in the map frame: X = x s + xll, Y = y s + yll, Z = z s of the model
    # frame's; at rest on the release cells, whose raster cells hold their deposit; the bottom
    # layer's centres a radius (in metres) above the surface (vertically: R / cos 10 degrees)
    p, p_model = _last_map_snapshot(run_dir)
    xy, r = p.points, p.point_data["radius"]
    np.testing.assert_allclose(xy, p_model.points * SCALE + [XLL, YLL, 0.0], rtol=1e-15)
    np.testing.assert_allclose(r, p_model.point_data["radius"] * SCALE, rtol=1e-15)
    assert np.abs(p.point_data["velocity"]).max() < 1e-3 and len(r) >= 4
    ix = np.floor((xy[:, 0] - xll) / cs).astype(int)
    iy = np.floor((xy[:, 1] - yll) / cs).astype(int)
    assert set(zip(iy.tolist(), ix.tolist(), strict=True)) <= set(RELEASE)
    assert all(h[c] > 0 for c in RELEASE)
    assert np.nansum(h) * cs * cs == pytest.approx((4 / 3 * math.pi * r**3).sum(), rel=1e-12)
    field = HeightField(x0=float(cx[0]), y0=float(cy[0]), cellsize=cs, z=g.values)
    gap = xy[:, 2] - field.height(xy[:, 0], xy[:, 1])
    bottom = gap < 1.5 * r
    assert bottom.any()
    np.testing.assert_allclose(gap[bottom], r[bottom] / math.cos(math.radians(10.0)),
                               rtol=0.05)


def test_runout_rasters_carry_the_terrains_crs(run_dir):
    names = ("max_thickness", "final_thickness", "max_speed", "arrival_time")
    for name in names:
        assert (run_dir / "runout" / f"{name}.prj").read_text().strip() == UTM10N_ESRI
    assert (run_dir / "terrain.prj").read_text().strip() == UTM10N_ESRI
    rasterio = pytest.importorskip("rasterio")
    for name in names:
        with rasterio.open(run_dir / "runout" / f"{name}.tif") as src:
            assert src.crs.to_epsg() == 32610
            a = read_asc(run_dir / "runout" / f"{name}.asc").values[::-1]
            np.testing.assert_array_equal(np.where(np.isnan(a), src.nodata, a), src.read(1))


def test_a_bad_prj_is_refused_naming_terrain_file(tmp_path):
    pytest.importorskip("rasterio")  # without it a .prj's text is kept unchecked
    from coupling.scene.files import load_scene
    from coupling.scene.keys import SceneError

    g = _grid()
    write_asc(tmp_path / "terrain.asc", g)
    write_asc(tmp_path / "release.asc", Grid(np.ones(g.shape), g.xll, g.yll, g.cellsize))
    (tmp_path / "terrain.prj").write_text("not a CRS")
    (tmp_path / "scene.toml").write_text(SCENE.format(scale=SCALE))
    with pytest.raises(SceneError, match=r"terrain\.file='terrain\.asc' is invalid: .*\.prj"):
        load_scene(tmp_path / "scene.toml")


def test_read_crs_of_a_geotiff_and_of_an_asc_without_prj(tmp_path):
    pytest.importorskip("rasterio")
    from rasterio.crs import CRS

    from coupling.io.grids import read_crs, write_geotiff

    g = _grid()
    write_geotiff(tmp_path / "t.tif", g, crs="EPSG:32610")
    assert CRS.from_wkt(read_crs(tmp_path / "t.tif")).to_epsg() == 32610
    write_asc(tmp_path / "t.asc", g)
    assert read_crs(tmp_path / "t.asc") is None


def test_the_map_frame_files_are_the_runs_own(run_dir):
    """--overwrite may remove them: every one is a run's name, held by the manifest."""
    from coupling.io import rundir

    assert rundir.foreign_files(run_dir) == []
    assert rundir.unwritten_files(run_dir) == []
    held = rundir.read_manifest(run_dir)
    for rel in ("terrain_map.vtu", "terrain.prj", "particles_map.pvd",
                "runout/max_speed.prj"):
        assert rel in held
    assert any(r.startswith("snapshots_map/") for r in held)
