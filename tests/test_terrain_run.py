"""Scenes and runs on a terrain ([terrain], issue 14): the scene reads and checks its grids key by
key; a planar DEM reproduces the plane-frame run; turned in azimuth it gives the same run with
the runout map turned with it."""

from __future__ import annotations

import dataclasses  # noqa: E402
import json
import math

import numpy as np
import pytest

import dem.config  # noqa: E402
from coupling.io.grids import Grid, write_asc
from coupling.scene.files import load_scene
from coupling.scene.keys import SceneError

if "terrain" not in {f.name for f in dataclasses.fields(dem.config.DEMConfig)}:
    pytest.skip("dem.DEMConfig has no terrain field yet (issue 14, particle side)",
                allow_module_level=True)

SCENE = """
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
{particles}
[dem]
steps = 200
{dem}
[terrain]
file = "terrain.asc"
{terrain}
"""


def _plane_grid(nx: int = 8, ny: int = 5, cellsize: float = 2.0, slope_deg: float = 30.0
                ) -> Grid:
    """A plane falling towards +x, heights in metres, lower-left corner (1000, 2000)."""
    x = cellsize * (np.arange(nx) + 0.5)
    z = 100.0 - math.tan(math.radians(slope_deg)) * np.tile(x, (ny, 1))
    return Grid(z, 1000.0, 2000.0, cellsize)


def _mask(grid: Grid, cells) -> Grid:
    m = np.zeros(grid.shape)
    for iy, ix in cells:
        m[iy, ix] = 1.0
    return Grid(m, grid.xll, grid.yll, grid.cellsize)


def _scene(tmp_path, particles="", dem="", terrain="", grid=None, release=((1, 1), (1, 2))):
    grid = grid if grid is not None else _plane_grid()
    write_asc(tmp_path / "terrain.asc", grid)
    if release is not None:
        write_asc(tmp_path / "release.asc", _mask(grid, release))
        terrain = 'release = "release.asc"\n' + terrain
    if "scale" not in terrain:
        terrain += "\nscale = 2.0"
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.format(particles=particles, dem=dem, terrain=terrain))
    return path


# ------------------------------------------------------------------------------------------
# the scene
# ------------------------------------------------------------------------------------------
def test_terrain_scene_resolves_in_model_units(tmp_path):
    from dem.terrain import HeightField

    s = load_scene(_scene(tmp_path, terrain="thickness = 3.0"))
    t = s.terrain
    assert isinstance(s.dem_config.terrain, HeightField)
    f = s.dem_config.terrain
    # metres / scale, the model frame's origin at the grid's lower-left corner
    assert (f.x0, f.y0, f.cellsize) == (0.5, 0.5, 1.0)
    np.testing.assert_array_equal(f.z, _plane_grid().values / 2.0)
    # one hydrology column per release cell, as deep as the soil normal to the 30 degree
    # slope (3 m = 1.5 model units vertically)
    assert t.ncol == 2 and s.ncol_xy == (2, 1)
    assert s.resolved["hydro"]["columns"] == [2, 1]
    assert s.resolved["hydro"]["L"] == pytest.approx(1.5 * math.cos(math.radians(30.0)),
                                                     rel=1e-12)
    assert t.cells.tolist() == [1 * 8 + 1, 1 * 8 + 2]
    np.testing.assert_allclose(t.cell_centres(), [[1.5, 1.5], [2.5, 1.5]])
    # the lattice estimate: soil volume / spacing^3 = 2 cells x 1 x 1.5
    assert t.n_estimate == 3
    r = s.resolved
    assert r["terrain"] == {"file": "terrain.asc", "thickness": 3.0, "release": "release.asc",
                            "scale": 2.0, "nodata": "wall", "fill_every_cell": False}
    assert r["particles"]["nx"] is None and "terrain" not in r["dem"]
    json.dumps(r)  # the resolved scene stays plain JSON


def test_thickness_grid_and_default_release(tmp_path):
    g = _plane_grid()
    th = Grid(np.full(g.shape, 4.0), g.xll, g.yll, g.cellsize)
    write_asc(tmp_path / "thick.asc", th)
    s = load_scene(_scene(tmp_path, terrain='thickness = "thick.asc"', release=None))
    assert s.terrain.ncol == 40  # every data cell
    assert s.resolved["hydro"]["L"] == pytest.approx(2.0 * math.cos(math.radians(30.0)),
                                                     rel=1e-12)


@pytest.mark.parametrize("terrain, particles, dem, match", [
    ("", "nx = 3", "", r"particles\.nx=3 is invalid: particles\.nx must be left out with "
     r"\[terrain\]"),
    ("", "", "slope_deg = 60.0", r"dem\.slope_deg=60\.0 is invalid: .*local slope"),
    ("", "", "container_length = 10.0", r"dem\.container_length=10\.0 is invalid"),
    ("nodata = \"lake\"", "", "", r"terrain\.nodata='lake' is invalid: terrain\.nodata must "
     r"be one of \['wall', 'hole'\]"),
    ("thickness = 0.0", "", "", r"terrain\.thickness=0\.0 is invalid: .*a number in \(0, "
     r"1e6\]"),
    ("scale = -1.0", "", "", r"terrain\.scale=-1\.0 is invalid"),
    ("colour = 1", "", "", r"terrain\.colour=1 is invalid: unknown key terrain\.colour"),
])
def test_terrain_keys_refused_by_dotted_key(tmp_path, terrain, particles, dem, match):
    with pytest.raises(SceneError, match=match):
        load_scene(_scene(tmp_path, particles=particles, dem=dem, terrain=terrain))


def test_bad_grids_refused_naming_key_file_and_place(tmp_path):
    # an empty release area
    with pytest.raises(SceneError, match=r"terrain\.release='release\.asc' is invalid: "
                       r"terrain\.release must be a mask with at least one release cell"):
        load_scene(_scene(tmp_path, release=()))
    # a mask on another grid
    p = _scene(tmp_path)
    g = _plane_grid(nx=7)
    write_asc(tmp_path / "release.asc", _mask(g, [(1, 1)]))
    with pytest.raises(SceneError, match=r"terrain\.release='release\.asc' is invalid: .*does "
                       r"not match the terrain .*5 x 7 cells"):
        load_scene(p)
    # a malformed terrain file: the row named
    text = (tmp_path / "terrain.asc").read_text().splitlines()
    text[7] = " ".join(text[7].split()[:-1])
    (tmp_path / "terrain.asc").write_text("\n".join(text) + "\n")
    with pytest.raises(SceneError, match=r"terrain\.file='terrain\.asc' is invalid: .*"
                       r"terrain\.asc: line 8 \(row 3 of 5, counted from the north\): 7 values"):
        load_scene(p)


def test_release_on_nodata_and_bad_thickness_named_by_cell(tmp_path):
    g = _plane_grid()
    v = g.values.copy()
    v[1, 2] = np.nan
    with pytest.raises(SceneError, match=r"terrain\.release=.*\(1 lie on NODATA, the first at "
                       r"row 4 \(from the north\), column 3"):
        load_scene(_scene(tmp_path, grid=Grid(v, g.xll, g.yll, g.cellsize)))
    th = np.full(g.shape, 2.0)
    th[1, 1] = 0.0
    write_asc(tmp_path / "thick.asc", Grid(th, g.xll, g.yll, g.cellsize))
    with pytest.raises(SceneError, match=r"terrain\.thickness='thick\.asc' is invalid: .*1 are "
                       r"not, the first 0\.0 at row 4 \(from the north\), column 2"):
        load_scene(_scene(tmp_path, terrain='thickness = "thick.asc"'))


def test_lattice_beyond_memory_is_refused_by_terrain_release(tmp_path, monkeypatch):
    import coupling.scene.machine as S

    monkeypatch.setattr(S, "available_memory", lambda: 10**6)
    # 2 cells x (2 x 2 m^2 / 2^2 per model unit^2) x 1950 model units deep (within the 2000
    # layers of terrain.thickness): 3900 particles
    with pytest.raises(SceneError, match=r"terrain\.release='release\.asc' is invalid: "
                       r"terrain\.release must be smaller: the run needs an estimated"):
        load_scene(_scene(tmp_path, terrain="thickness = 3900.0"))


def test_terrain_needs_particles(tmp_path):
    p = _scene(tmp_path)
    text = p.read_text().replace('mode = "first_trigger"', 'mode = "hydro"')
    text = text.replace("[particles]\nkind = \"simulation1\"\n", "").replace(
        "[dem]\nsteps = 200\n", "")
    p.write_text(text)
    with pytest.raises(SceneError, match=r"scene\.mode='hydro' has no particles and no "
                       r"\[terrain\]"):
        load_scene(p)


# ------------------------------------------------------------------------------------------
# end to end: a planar DEM at 60 degrees against the plane frame
# ------------------------------------------------------------------------------------------
def _has_on_terrain() -> bool:
    import dem.initial

    return hasattr(dem.initial, "on_terrain")


needs_on_terrain = pytest.mark.skipif(not _has_on_terrain(),
                                      reason="dem.initial.on_terrain not there yet")

BLOCK = (8, 3, 3)  # Simulation 1's block at reduced size (nx, ny, nz)
STEPS = 1500
RUN = """
[scene]
mode = "coupled"
seed = 3
[rain]
a = 1.0
duration = 1.0
[hydro]
beta = 2.5
D = 100.0
L = {L}
nz = 30
k_sigma = 0.0
[particles]
kind = "simulation1"
{particles}
[dem]
steps = {steps}
max_kinetic_energy = 10.0
{dem}
[coupling]
exchange_interval = 10
[output]
timeseries_every = 10
snapshot_interval = 150
checkpoint_interval = 0
columns_every = 20
write = ["timeseries", "triggers", "snapshots", "columns"]
{terrain}
"""


def _plane_run(tmp_path):
    from coupling.run.driver import run
    from coupling.scene.files import loads_scene

    nx, ny, nz = BLOCK
    text = RUN.format(L=float(nz), particles=f"nx = {nx}\nny = {ny}\nnz = {nz}",
                      steps=STEPS, dem="slope_deg = 60.0", terrain="")
    return run(loads_scene(text, "plane.toml"), tmp_path / "plane")


def _terrain_run(tmp_path, turns: int = 0):
    """The block on a planar DEM falling at 60 degrees towards +x (turned by turns x 90
    degrees): horizontal cells of 0.5 (1 x 0.5 on the slope), a NODATA wall column up-slope
    and wall rows at the sides standing in for Simulation 1's container, the release area the
    block's footprint, 2 nx cells of run-out below it."""
    from coupling.run.driver import run

    nx, ny, nz = BLOCK
    c, phi = 0.5, math.radians(60.0)
    rx, ry = int(round(nx * math.cos(phi) / c)), int(round(ny / c))
    gx, gy = 1 + rx + 2 * nx, ry + 2
    z = -math.tan(phi) * np.tile((np.arange(gx) - 0.5) * c, (gy, 1))
    z[:, 0] = z[0, :] = z[-1, :] = np.nan
    rel = np.zeros((gy, gx))
    rel[1:-1, 1:1 + rx] = 1.0
    d = tmp_path / f"terrain{turns}"
    d.mkdir()
    write_asc(d / "terrain.asc", Grid(np.rot90(z, -turns), 0.0, 0.0, c))
    write_asc(d / "release.asc", Grid(np.rot90(rel, -turns), 0.0, 0.0, c))
    terrain = ('[terrain]\nfile = "terrain.asc"\nrelease = "release.asc"\n'
               f"thickness = {nz / math.cos(phi) + 1e-9}\nscale = 1.0\n")
    (d / "scene.toml").write_text(RUN.format(L=float(nz), particles="", steps=STEPS, dem="",
                                             terrain=terrain))
    return run(load_scene(d / "scene.toml"), d / "run"), d / "run"


@needs_on_terrain
def test_planar_dem_reproduces_the_plane_frame_and_turns_with_azimuth(tmp_path):
    from coupling.terrain.outputs import runout_from_run

    plane = _plane_run(tmp_path)
    flat, run0 = _terrain_run(tmp_path, 0)
    turned, run1 = _terrain_run(tmp_path, 1)
    n = math.prod(BLOCK)
    for s in (plane, flat, turned):
        assert s["status"] == "completed", s["message"]
        assert s["n_particles"] == n
    t0 = plane["first_trigger_time"]
    assert t0 is not None and 0 < t0 < STEPS * 1e-3
    # the tolerances: first trigger within 1 %, triggered fraction within 2 %
    for s in (flat, turned):
        assert abs(s["first_trigger_time"] - t0) <= 0.01 * t0
        assert abs(s["triggered_fraction"] - plane["triggered_fraction"]) <= 0.02
        assert s["left_domain"] == 0
    # the mean velocity down the slope: the plane frame's v_x, the DEM's along its fall line
    # (+x turned by 0 / 90 degrees, 60 degrees below the horizontal)
    vp = plane["final_mean_velocity"][0]
    for s, (ex, ey) in ((flat, (1.0, 0.0)), (turned, (0.0, 1.0))):
        v = np.asarray(s["final_mean_velocity"])
        down = (v[0] * ex + v[1] * ey) * 0.5 - v[2] * math.sqrt(3) / 2
        assert down == pytest.approx(vp, rel=0.1)
    # the runout maps turn with the DEM: the deposit's volume-weighted centroid
    m0, m1 = runout_from_run(run0), runout_from_run(run1)
    h0, h1 = m0.final_thickness, np.rot90(m1.final_thickness, 1)
    assert h1.shape == h0.shape
    vol = 4 / 3 * math.pi * 0.5**3 * n
    for h in (h0, h1):  # every particle is on the grid: the balance is exact
        assert h.sum() * m0.grid.cell_area == pytest.approx(vol, rel=1e-12)
    iy, ix = np.indices(h0.shape)
    for w in (iy, ix):
        assert (w * h1).sum() / h1.sum() == pytest.approx((w * h0).sum() / h0.sum(), abs=0.5)
    # the factor of safety per column (coupling.run.safety at each release cell's local slope):
    # the same when turned; near the plane frame's first FS < 1 (0.26 there, 0.24 here, frames
    # every 0.02): its columns average the grains of 1 x 1 bins, the DEM's release cells
    # 1 x 0.5 on the slope (every other one empty across), so the column means differ
    first = []
    for d in (tmp_path / "plane", run0, run1):
        with np.load(d / "columns.npz") as f:
            first.append(float(np.nanmin(f["t_fs_below_1"])))
    assert first[2] == first[1] and first[1] == pytest.approx(first[0], rel=0.1)
    # the arrival times of the turned run are the first run's, turned
    a0, a1 = m0.arrival_time, np.rot90(m1.arrival_time, 1)
    both = np.isfinite(a0) & np.isfinite(a1)
    assert both.sum() >= 0.9 * max(np.isfinite(a0).sum(), np.isfinite(a1).sum())
    # analyze's eq. 19 section reads the DEM runs along their fall line at their slope angle:
    # the plane frame's velocity and model, not the global v_x (half of it at 60 degrees)
    from coupling.analysis.sections import analyze

    mv = []
    for d in (tmp_path / "plane", run0, run1):
        analyze(d)
        mv.append(json.loads((d / "analysis" / "analysis.json").read_text())
                  ["sections"]["mean_velocity"])
    for m in mv[1:]:
        assert m["constants"]["phi"] == pytest.approx(math.radians(60.0), rel=1e-12)
        assert m["final_sim"] == pytest.approx(mv[0]["final_sim"], rel=0.1)
        assert m["final_model"] == pytest.approx(mv[0]["final_model"], rel=0.02)


@needs_on_terrain
def test_a_terrain_run_resumes_bit_identically(tmp_path):
    """Ctrl-C at step 1200 and --resume: every file of the straight run, the runout maps and the
    particles that left the domain (a hole across the run-out) included."""
    import signal

    from coupling.run.driver import run

    nx, ny, nz = 4, 2, 2
    c, phi = 0.5, math.radians(60.0)
    rx, ry = int(round(nx * math.cos(phi) / c)), int(round(ny / c))
    gx, gy = 1 + rx + 2 * nx, ry + 2
    z = -math.tan(phi) * np.tile((np.arange(gx) - 0.5) * c, (gy, 1))
    z[:, 0] = z[0, :] = z[-1, :] = np.nan
    z[1:-1, 2 + rx:] = np.nan  # NODATA holes from one cell below the release area on
    rel = np.zeros((gy, gx))
    rel[1:-1, 1:1 + rx] = 1.0
    write_asc(tmp_path / "terrain.asc", Grid(z, 0.0, 0.0, c))
    write_asc(tmp_path / "release.asc", Grid(rel, 0.0, 0.0, c))
    terrain = ('[terrain]\nfile = "terrain.asc"\nrelease = "release.asc"\nnodata = "hole"\n'
               f"thickness = {nz / math.cos(phi) + 1e-9}\nscale = 1.0\n")
    text = RUN.format(L=float(nz), particles="", steps=3000, dem="friction = false",
                      terrain=terrain).replace(
        "checkpoint_interval = 0", "checkpoint_interval = 300")
    (tmp_path / "scene.toml").write_text(text)
    scene = load_scene(tmp_path / "scene.toml")

    def ctrl_c(step, total, info):
        if step == 1200:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once

    a = run(scene, tmp_path / "a")
    # a refused --resume (another rain, another scene) touches nothing: terrain.vtu keeps its
    # runout fields, no scratch file or log line appears (it used to rewrite terrain.vtu first)
    from coupling.run.driver import RunDirError
    from coupling.scene.files import loads_scene

    def tree(d):
        return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
                if p.is_file()}

    before = tree(tmp_path / "a")
    assert "runout/final_thickness.asc" in before
    with pytest.raises(RunDirError, match="differs from the scene"):
        run(scene.with_overrides({"rain.a": 2.0}), tmp_path / "a", resume=True)
    plane = RUN.format(L=2.0, particles="nx = 3\nny = 2\nnz = 2", steps=3000, dem="",
                       terrain="")
    with pytest.raises(RunDirError, match="differs from the scene"):
        run(loads_scene(plane, "plane.toml"), tmp_path / "a", resume=True)
    assert tree(tmp_path / "a") == before
    s = run(scene, tmp_path / "b", progress=ctrl_c)
    assert s["status"] == "interrupted" and s["steps"] == 1200
    b = run(scene, tmp_path / "b", resume=True)
    assert a["status"] == b["status"] == "completed"
    assert a["left_domain"] == b["left_domain"] >= 1  # one falls into the holes after t = 1.5
    for name in ("timeseries.csv", "triggers.csv", "particles.pvd", "terrain.vtu"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    for f in sorted((tmp_path / "a" / "runout").glob("*.asc")):
        assert f.read_bytes() == (tmp_path / "b" / "runout" / f.name).read_bytes(), f.name
    with np.load(tmp_path / "a" / "columns.npz") as ca, \
            np.load(tmp_path / "b" / "columns.npz") as cb:
        for k in ca.files:
            np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)


def test_a_geotiff_terrain_resolves_as_its_ascii_twin(tmp_path):
    pytest.importorskip("rasterio")
    import rasterio
    from affine import Affine

    g = _plane_grid()
    asc = load_scene(_scene(tmp_path, terrain="thickness = 3.0")).dem_config.terrain
    tr = Affine(g.cellsize, 0.0, g.xll, 0.0, -g.cellsize, g.yll + g.cellsize * g.nrows)
    with rasterio.open(tmp_path / "terrain.tif", "w", driver="GTiff", height=g.nrows,
                       width=g.ncols, count=1, dtype="float64", transform=tr) as dst:
        dst.write(g.values[::-1], 1)
    p = tmp_path / "scene.toml"
    p.write_text(p.read_text().replace('file = "terrain.asc"', 'file = "terrain.tif"'))
    tif = load_scene(p).dem_config.terrain
    np.testing.assert_array_equal(tif.z, asc.z)
    assert (tif.x0, tif.y0, tif.cellsize) == (asc.x0, asc.y0, asc.cellsize)


def test_radius_beyond_a_cell_with_nodata_walls_is_refused(tmp_path):
    g = _plane_grid()
    v = g.values.copy()
    v[0, :] = np.nan  # a wall row; cells of 2 m / scale 8 = 0.25 model units < radius 0.5
    with pytest.raises(SceneError, match=r"terrain\.scale=8\.0 is invalid: terrain\.scale must "
                       r"be at most 4 \(the terrain's cellsize 2 m / particles\.radius 0\.5\)"):
        load_scene(_scene(tmp_path, grid=Grid(v, g.xll, g.yll, g.cellsize), terrain="scale = 8.0"))


def test_a_bad_terrain_value_is_named_before_a_missing_file(tmp_path):
    p = _scene(tmp_path, terrain="nodata = true")
    p.write_text(p.read_text().replace('file = "terrain.asc"\n', ""))
    with pytest.raises(SceneError, match=r"^terrain\.nodata=True is invalid"):
        load_scene(p)
    p.write_text(p.read_text().replace("nodata = true\n", ""))
    with pytest.raises(SceneError, match=r"^terrain\.file=None is invalid: terrain\.file must be "
                       "given"):
        load_scene(p)
