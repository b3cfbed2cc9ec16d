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
from coupling.grids import Grid, write_asc
from coupling.scene import SceneError, load_scene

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
                            "scale": 2.0, "nodata": "wall"}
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
    import coupling.scene as S

    monkeypatch.setattr(S, "available_memory", lambda: 10**6)
    # 2 cells x (2 x 2 m^2 / 2^2 per model unit^2) x 2e4 model units deep: 4e4 particles
    with pytest.raises(SceneError, match=r"terrain\.release='release\.asc' is invalid: "
                       r"terrain\.release must be smaller: the run needs an estimated"):
        load_scene(_scene(tmp_path, terrain="thickness = 40000.0"))


def test_terrain_needs_particles(tmp_path):
    p = _scene(tmp_path)
    text = p.read_text().replace('mode = "first_trigger"', 'mode = "hydro"')
    text = text.replace("[particles]\nkind = \"simulation1\"\n", "").replace(
        "[dem]\nsteps = 200\n", "")
    p.write_text(text)
    with pytest.raises(SceneError, match=r"scene\.mode='hydro' has no particles and no "
                       r"\[terrain\]"):
        load_scene(p)
