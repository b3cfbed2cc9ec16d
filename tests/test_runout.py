"""coupling.terrain.runout: maps of hand-built particle sets whose maps are known exactly, and the
volume balance sum(h x cell area) = volume of the particles inside the extent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupling.io.grids import Grid, read_asc
from coupling.terrain.runout import CellGrid, Frame, deposit_thickness, runout_maps, write_maps

# 3 rows x 4 columns of 2 x 2 cells, lower-left corner (0, 0): cell (iy, ix) = [2ix, 2ix+2) x
# [2iy, 2iy+2)
GRID = CellGrid(x0=1.0, y0=1.0, cellsize=2.0, ny=3, nx=4)


def _vol(r):
    return 4.0 / 3.0 * math.pi * r**3


def test_cell_of_half_open_cells_and_outside():
    xy = np.array([[0.0, 0.0], [1.999, 0.5], [2.0, 0.5], [7.999, 5.999], [8.0, 1.0],
                   [-1e-9, 1.0], [1.0, 6.0], [np.nan, 1.0]])
    assert GRID.cell_of(xy).tolist() == [0, 0, 1, 11, -1, -1, -1, -1]


def test_thickness_is_volume_over_area_and_conserves_volume():
    pos = np.array([[1.0, 1.0, 0.5], [1.5, 0.2, 0.5], [7.0, 5.0, 3.0], [20.0, 1.0, 0.0],
                    [3.0, 3.0, 0.0]])
    r = np.array([0.5, 0.25, 0.5, 0.5, 0.4])
    left = np.array([False, False, False, False, True])
    h = deposit_thickness(GRID, pos, r, left)
    want = np.zeros((3, 4))
    want[0, 0] = (_vol(0.5) + _vol(0.25)) / 4.0
    want[2, 3] = _vol(0.5) / 4.0
    np.testing.assert_allclose(h, want, rtol=1e-15)
    # random sets: the balance holds to round-off, whatever lies outside or left
    rng = np.random.default_rng(1)
    pos = rng.uniform(-2, 10, (500, 3))
    r = rng.uniform(0.3, 0.7, 500)
    left = rng.random(500) < 0.1
    h = deposit_thickness(GRID, pos, r, left)
    inside = ((pos[:, 0] >= 0) & (pos[:, 0] < 8) & (pos[:, 1] >= 0) & (pos[:, 1] < 6) & ~left)
    assert h.sum() * GRID.cell_area == pytest.approx(_vol(r[inside]).sum(), rel=1e-12)


def test_maps_of_a_particle_sliding_across_two_cells():
    """One grain rests in cell (0, 0), then slides at speed 0.5 to (0, 1), then at 2.0 into
    (1, 1) where it stops; a second grain never moves."""
    r = np.array([0.5, 0.5])
    still = [5.0, 5.0, 0.5]
    frames = [
        Frame(0.0, np.array([[1.0, 1.0, 0.5], still]), r, np.zeros((2, 3))),
        Frame(1.0, np.array([[3.0, 1.0, 0.5], still]), r, np.array([[0.5, 0, 0], [0, 0, 0]])),
        Frame(2.0, np.array([[3.0, 3.0, 0.5], still]), r, np.array([[0, 2.0, 0], [0, 0, 0]])),
        Frame(3.0, np.array([[3.0, 3.0, 0.5], still]), r, np.zeros((2, 3))),
    ]
    m = runout_maps(GRID, frames, v_min=1e-3)
    h1 = _vol(0.5) / 4.0
    max_h = np.zeros((3, 4))
    max_h[0, 0] = max_h[0, 1] = max_h[1, 1] = max_h[2, 2] = h1
    np.testing.assert_allclose(m.max_thickness, max_h, rtol=1e-15)
    fin = np.zeros((3, 4))
    fin[1, 1] = fin[2, 2] = h1
    np.testing.assert_allclose(m.final_thickness, fin, rtol=1e-15)
    # speeds: where a particle was; NaN where none ever was
    assert m.max_speed[0, 0] == 0.0 and m.max_speed[2, 2] == 0.0
    assert m.max_speed[0, 1] == 0.5 and m.max_speed[1, 1] == 2.0
    assert np.isnan(m.max_speed).sum() == 12 - 4
    # arrival of a moving particle: (0, 1) at t = 1, (1, 1) at t = 2; never in (0, 0) (it left
    # before moving there) nor under the still grain
    t = m.arrival_time
    assert t[0, 1] == 1.0 and t[1, 1] == 2.0
    assert np.isnan(t).sum() == 12 - 2
    assert m.times.tolist() == [0.0, 1.0, 2.0, 3.0]


def test_maps_with_the_volume_each_particle_stands_for():
    """``volumes``: a particle counts its given volume (the runout chain's bulk soil), and one
    of volume 0 counts in no map (the still grain of the sliding test, held as ground)."""
    r = np.array([0.5, 0.5])
    still = [5.0, 5.0, 0.5]
    frames = [
        Frame(0.0, np.array([[1.0, 1.0, 0.5], still]), r, np.zeros((2, 3))),
        Frame(1.0, np.array([[3.0, 1.0, 0.5], still]), r, np.array([[0.5, 0, 0], [0, 0, 0]])),
    ]
    vol = np.array([2.5, 0.0])
    m = runout_maps(GRID, frames, v_min=1e-3, volumes=vol)
    fin = np.zeros((3, 4))
    fin[0, 1] = 2.5 / GRID.cell_area
    np.testing.assert_allclose(m.final_thickness, fin, rtol=1e-15)
    assert m.max_thickness[0, 0] == 2.5 / GRID.cell_area and m.max_thickness[2, 2] == 0.0
    assert np.isnan(m.max_speed[2, 2]) and m.max_speed[0, 1] == 0.5
    rng = np.random.default_rng(2)
    pos = rng.uniform(-2, 10, (300, 3))
    v = rng.uniform(0, 3, 300)
    h = deposit_thickness(GRID, pos, np.full(300, 0.5), volumes=v)
    inside = (pos[:, 0] >= 0) & (pos[:, 0] < 8) & (pos[:, 1] >= 0) & (pos[:, 1] < 6)
    assert h.sum() * GRID.cell_area == pytest.approx(v[inside].sum(), rel=1e-12)


def test_maps_turn_with_the_particles():
    """Particles turned by +90 degrees about the centre of a square grid give the maps turned
    the same way (row 0 is south, so that is np.rot90(k=-1) of the array)."""
    g = CellGrid(0.5, 0.5, 1.0, 6, 6)
    rng = np.random.default_rng(4)
    pos = rng.uniform(0.01, 5.99, (300, 3))
    vel = rng.normal(0, 1, (300, 3))
    r = np.full(300, 0.3)
    turn = np.array([[0.0, -1.0], [1.0, 0.0]])  # +90 degrees about (3, 3)
    pos2 = pos.copy()
    pos2[:, :2] = (pos[:, :2] - 3.0) @ turn.T + 3.0
    a = runout_maps(g, [Frame(0.0, pos, r, vel)])
    b = runout_maps(g, [Frame(0.0, pos2, r, vel)])
    np.testing.assert_allclose(b.final_thickness, np.rot90(a.final_thickness, -1), rtol=1e-14)
    np.testing.assert_array_equal(b.max_speed, np.rot90(a.max_speed, -1))


def test_write_maps_on_the_terrain_grid_in_metres(tmp_path):
    pos = np.array([[1.0, 1.0, 0.5]])
    m = runout_maps(GRID, [Frame(0.0, pos, np.array([0.5]), np.array([[0.0, 0.3, 0.4]]))])
    terrain = Grid(np.zeros((3, 4)), 500.0, 800.0, 20.0)  # scale 10 m per model unit
    paths = write_maps(m, tmp_path, terrain, scale=10.0, geotiff=False)
    assert sorted(p.name for p in paths) == sorted(
        ["max_thickness.asc", "final_thickness.asc", "max_speed.asc", "arrival_time.asc"])
    h = read_asc(tmp_path / "final_thickness.asc")
    assert (h.xll, h.yll, h.cellsize) == (500.0, 800.0, 20.0)
    assert h.values[0, 0] == pytest.approx(10.0 * _vol(0.5) / 4.0, rel=1e-15)
    # speed 0.5 model units x 10 m; arrival time unscaled, NODATA where never
    assert read_asc(tmp_path / "max_speed.asc").values[0, 0] == pytest.approx(5.0)
    t = read_asc(tmp_path / "arrival_time.asc").values
    assert t[0, 0] == 0.0 and np.isnan(t).sum() == 11
    # with a CRS: a .prj beside each .asc and (rasterio) GeoTIFFs of the same values
    paths = write_maps(m, tmp_path, terrain, scale=10.0, crs="EPSG:32610", geotiff=None)
    names = {p.name for p in paths}
    assert {f"{n}.prj" for n in ("max_thickness", "final_thickness", "max_speed",
                                 "arrival_time")} <= names
    if "max_speed.tif" in names:
        from coupling.io.grids import read_geotiff

        g = read_geotiff(tmp_path / "max_speed.tif")
        assert (g.xll, g.yll, g.cellsize) == (500.0, 800.0, 20.0)
        np.testing.assert_array_equal(g.values, read_asc(tmp_path / "max_speed.asc").values)
    with pytest.raises(ValueError, match="terrain.shape"):
        write_maps(m, tmp_path, Grid(np.zeros((2, 2)), 0.0, 0.0, 1.0))


def test_refusals():
    with pytest.raises(ValueError, match="no frames"):
        runout_maps(GRID, [])
    f = Frame(1.0, np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="time order"):
        runout_maps(GRID, [f, Frame(0.5, f.positions, f.radii, f.velocities)])
    with pytest.raises(ValueError, match="cellsize=0.0 is invalid"):
        CellGrid(0.0, 0.0, 0.0, 2, 2)


# ------------------------------------------------------------------------------------------
# the terrain in a run directory, and the analysis section
# ------------------------------------------------------------------------------------------
def _bowl():
    """A 5 x 6 grid (cellsize 2) of a bowl z = ((x - 6)^2 + (y - 5)^2) / 20, one NODATA cell."""
    from types import SimpleNamespace

    x = 1.0 + 2.0 * np.arange(6)
    y = 1.0 + 2.0 * np.arange(5)
    gx, gy = np.meshgrid(x, y)
    z = ((gx - 6.0) ** 2 + (gy - 5.0) ** 2) / 20.0
    z[4, 5] = np.nan
    return SimpleNamespace(x0=1.0, y0=1.0, cellsize=2.0, z=z, nodata="wall")


def test_terrain_vtu_is_the_surface_through_the_cell_centres(tmp_path):
    import meshio

    from coupling.terrain.outputs import read_terrain, write_terrain

    f = _bowl()
    write_terrain(tmp_path, f, scale=10.0, xll=300.0, yll=400.0)
    mesh = meshio.read(tmp_path / "terrain.vtu")
    pts = mesh.points
    assert pts.shape == (30, 3)
    # point iy * nx + ix at the centre of cell (iy, ix), at its height
    assert pts[6 * 2 + 3].tolist() == [7.0, 5.0, f.z[2, 3]]
    np.testing.assert_array_equal(mesh.point_data["height"], f.z.ravel())
    quads = mesh.cells_dict["quad"]
    assert len(quads) == 4 * 5 - 1  # the one quad touching the NODATA corner is left out
    assert 29 not in quads
    # counter-clockwise seen from above: every quad's normal points up
    p = pts[quads]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 3] - p[:, 0])
    assert np.all(n[:, 2] > 0)
    back = read_terrain(tmp_path)
    assert (back.x0, back.cellsize, back.scale, back.xll, back.nodata) == (1.0, 2.0, 10.0,
                                                                            300.0, "wall")
    np.testing.assert_array_equal(back.z, f.z)


def _terrain_run_dir(tmp_path):
    """A run directory of a terrain run: terrain, summary and two snapshots of 3 grains, one
    moving from cell (0, 0) to (2, 3), one resting in (1, 1), one leaving the domain."""
    from coupling.io import output
    from coupling.terrain.outputs import write_terrain

    d = tmp_path / "run"
    d.mkdir()
    write_terrain(d, _bowl(), scale=10.0, xll=300.0, yll=400.0)
    r = np.full(3, 0.5)
    frames = [(0.0, [[1.0, 1.0, 1.0], [3.0, 3.0, 1.0], [11.0, 9.0, 1.0]],
               [[0.0, 0, 0], [0, 0, 0], [0.0, 0, 0]], [0, 0, 0]),
              (2.0, [[7.0, 5.0, 1.0], [3.0, 3.0, 1.0], [30.0, 9.0, 1.0]],
               [[1.5, 0, 0], [0, 0, 0], [3.0, 0, 0]], [0, 0, 1])]
    entries = []
    for i, (t, pos, vel, left) in enumerate(frames):
        name = f"snapshots/particles_{i:06d}.vtu"
        (d / "snapshots").mkdir(exist_ok=True)
        data = output.snapshot_point_data(np.array(vel), np.zeros(3), np.zeros(3), r,
                                          np.full(3, 0.007), np.full(3, np.inf))
        data["left_domain"] = np.array(left, dtype=np.int32)
        output.write_vtu(d / name, np.array(pos), data)
        entries.append((t, name))
    output.write_pvd(d / "particles.pvd", entries)
    output.write_summary(d / "summary.json", {"status": "completed", "steps": 2, "time": 2.0,
                                              "n_particles": 3, "left_domain": 1,
                                              "dem_config": {"v_d": 1e-3}})
    return d


def test_runout_from_run_writes_maps_and_the_analysis_draws_them(tmp_path, monkeypatch):
    from helpers.figures import watch_saved_figures

    from coupling.analysis import sections as analysis
    from coupling.terrain.outputs import runout_from_run

    d = _terrain_run_dir(tmp_path)
    m = runout_from_run(d)
    h1 = _vol(0.5) / 4.0
    assert m.max_thickness[0, 0] == m.max_thickness[2, 3] == m.max_thickness[1, 1] == h1
    assert m.max_thickness[4, 5] == h1  # the third grain, before it left
    assert m.final_thickness.sum() == pytest.approx(2 * h1)  # it does not count at the end
    assert m.arrival_time[2, 3] == 2.0 and np.isfinite(m.arrival_time).sum() == 1
    asc = read_asc(d / "runout" / "final_thickness.asc")
    assert (asc.xll, asc.yll, asc.cellsize) == (300.0, 400.0, 20.0)
    assert asc.values[2, 3] == pytest.approx(10.0 * h1)
    import meshio

    assert "max_speed" in meshio.read(d / "terrain.vtu").point_data

    bad = watch_saved_figures(monkeypatch)
    names = {p.name for p in analysis.analyze(d)}
    assert "runout_maps.png" in names and not bad, bad
    sec = __import__("json").loads((d / "analysis" / "analysis.json").read_text())
    sec = sec["sections"]["runout"]
    assert sec["skipped"] is None and sec["cells_reached"] == 1 and sec["left_domain"] == 1
    assert sec["deposit_volume"] == pytest.approx(2 * _vol(0.5))
    assert (d / "analysis" / "runout" / "arrival_time.asc").is_file()


def test_hillshade_lights_the_slope_facing_the_sun():
    from coupling.analysis.figures import hillshade

    # a plane rising to the east (z = x) faces west: brighter lit from the west than the east
    z = np.tile(np.arange(5.0), (4, 1))
    west, east = hillshade(z, 1.0, azdeg=270.0), hillshade(z, 1.0, azdeg=90.0)
    assert np.all(west > east)
    # a plane rising to the north (row 0 = south) faces south: brighter lit from the south
    zn = np.tile(np.arange(4.0)[:, None], (1, 5))
    assert np.all(hillshade(zn, 1.0, azdeg=180.0) > hillshade(zn, 1.0, azdeg=0.0))
    z[1, 1] = np.nan
    assert np.isnan(hillshade(z, 1.0))[1, 1]


@pytest.mark.parametrize("azimuth", [0.0, 90.0, 210.0])
def test_mean_fall_line_of_a_planar_dem_is_its_steepest_descent(azimuth):
    from types import SimpleNamespace

    from coupling.terrain.outputs import mean_fall_line

    phi, az = math.radians(35.0), math.radians(azimuth)
    iy, ix = np.indices((7, 9))
    x, y = 2.0 + 0.5 * ix, -1.0 + 0.5 * iy
    z = 10.0 - math.tan(phi) * (x * math.cos(az) + y * math.sin(az))
    z[0, 0] = np.nan  # NODATA cells take no part in the fit
    e, angle = mean_fall_line(SimpleNamespace(x0=2.0, y0=-1.0, cellsize=0.5, z=z))
    assert angle == pytest.approx(phi, rel=1e-12)
    want = [math.cos(phi) * math.cos(az), math.cos(phi) * math.sin(az), -math.sin(phi)]
    np.testing.assert_allclose(e, want, atol=1e-12)
