"""Input files and scene keys that hung, crashed or passed (issue 18, "Inputs that hang, crash or
pass"): grids and rain CSV files must be regular files under a size bound (a FIFO or /dev/zero
refused before it is read); terrain.thickness, terrain.scale and the terrain's heights are
checked at load naming the user's key; a grid without NODATA_value holding -9999 is refused;
soil.h0 >= 0 with free drainage is refused naming soil.h0. Scenes are only loaded, never run."""

from __future__ import annotations

import math
import os
import threading

import numpy as np
import pytest
from helpers.limits import HANG_S

from coupling.cli import EXIT_USAGE, main
from coupling.io.grids import Grid, GridError, read_asc, write_asc
from coupling.scene.files import load_scene
from coupling.scene.keys import SceneError

TERRAIN_SCENE = """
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
steps = 200
[terrain]
file = "terrain.asc"
release = "release.asc"
scale = 2.0
{terrain}
"""

RAIN_SCENE = """
[scene]
mode = "hydro"
[rain]
file = "{file}"
[hydro]
L = 5.0
nz = 10
"""


def _plane(nx: int = 8, ny: int = 5, cellsize: float = 2.0, slope_deg: float = 30.0) -> Grid:
    x = cellsize * (np.arange(nx) + 0.5)
    z = 100.0 - math.tan(math.radians(slope_deg)) * np.tile(x, (ny, 1))
    return Grid(z, 1000.0, 2000.0, cellsize)


def _terrain_scene(tmp_path, terrain: str = "", grid: Grid | None = None,
                   release=((1, 1), (1, 2))):
    grid = grid if grid is not None else _plane()
    write_asc(tmp_path / "terrain.asc", grid)
    m = np.zeros(grid.shape)
    for iy, ix in release:
        m[iy, ix] = 1.0
    write_asc(tmp_path / "release.asc", Grid(m, grid.xll, grid.yll, grid.cellsize))
    p = tmp_path / "scene.toml"
    p.write_text(TERRAIN_SCENE.format(terrain=terrain))
    return p


def _load_within(path, seconds: float = 20.0):
    """load_scene(path) in a thread: returns its exception (None: loaded); fails if it is
    still reading after ``seconds`` (a FIFO would block the open forever)."""
    out: dict = {}

    def go():
        try:
            out["scene"] = load_scene(path)
        except Exception as err:  # noqa: BLE001 (the test asserts the type)
            out["err"] = err

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"loading {path} did not return within {seconds} s"
    return out.get("err")


# ------------------------------------------------------------------------------------------
# regular files under a size bound
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["file", "thickness", "release"])
@pytest.mark.parametrize("what", ["fifo", "zero", "dir"])
def test_terrain_grids_must_be_regular_files(tmp_path, key, what):
    bad = {"fifo": tmp_path / "pipe.asc", "zero": "/dev/zero", "dir": tmp_path / "d.asc"}[what]
    if what == "fifo":
        os.mkfifo(bad)
    elif what == "dir":
        bad.mkdir()
    terrain = f'{key} = "{bad}"' if key == "thickness" else ""
    p = _terrain_scene(tmp_path, terrain)
    if key != "thickness":  # replace the file or release path in the scene text
        text = p.read_text().replace(f'"{key}.asc"' if key == "release" else '"terrain.asc"',
                                     f'"{bad}"')
        p.write_text(text)
    err = _load_within(p)
    kind = {"fifo": "a FIFO", "zero": "a character device", "dir": "a directory"}[what]
    assert isinstance(err, SceneError), err
    msg = str(err)
    assert msg.startswith(f"terrain.{key}='{bad}' is invalid: "), msg
    assert f"{bad}: not a regular file ({kind})" in msg and "\n" not in msg, msg


@pytest.mark.parametrize("what", ["fifo", "zero"])
def test_rain_file_must_be_a_regular_file(tmp_path, what):
    bad = tmp_path / "rain.csv" if what == "fifo" else "/dev/zero"
    if what == "fifo":
        os.mkfifo(bad)
    p = tmp_path / "s.toml"
    p.write_text(RAIN_SCENE.format(file=bad))
    err = _load_within(p)
    assert isinstance(err, SceneError), err
    assert str(err).startswith(f"rain.file='{bad}' is invalid: rain.file must be a readable "
                               "rainfall CSV file ("), str(err)
    assert "not a regular file (a " in str(err)


def test_oversize_grid_and_rain_files_are_refused_by_size(tmp_path, monkeypatch):
    import coupling.io.grids
    import hydro.rain

    p = _terrain_scene(tmp_path)
    size = (tmp_path / "terrain.asc").stat().st_size
    monkeypatch.setattr(coupling.io.grids, "MAX_GRID_BYTES", size - 1)
    with pytest.raises(SceneError, match=rf"^terrain\.file='terrain\.asc' is invalid: .*"
                       rf"terrain\.asc: {size} bytes, more than the {size - 1} bytes"):
        load_scene(p)
    (tmp_path / "rain.csv").write_text("time,intensity\n0,1.0\n1,0.0\n")
    r = tmp_path / "r.toml"
    r.write_text(RAIN_SCENE.format(file="rain.csv"))
    assert load_scene(r).resolved["rain"]["periods"] == [[0.0, 1.0], [1.0, 0.0]]
    monkeypatch.setattr(hydro.rain, "MAX_RAIN_BYTES", 10)
    with pytest.raises(SceneError, match=r"^rain\.file='rain\.csv' is invalid: .* bytes, more "
                       r"than the 10 bytes"):
        load_scene(r)


def test_cli_refuses_a_device_rain_file_in_one_line(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(RAIN_SCENE.format(file="/dev/zero"))
    assert main(["run", str(p), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rain.file='/dev/zero' is invalid" in err[0], err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------
# thickness, scale and heights checked at load
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("terrain, match", [
    # 1e6 m at 2 m per layer: 5e5 layers (it used to pass and walk them all)
    ("thickness = 1e6", r"^terrain\.thickness=1000000\.0 is invalid: terrain\.thickness must be "
     r"at most 2000 particle layers thick, 4000 m"),
    # thinner than a particle: failed inside the run ("the release area holds no particle")
    ("thickness = 0.5", r"^terrain\.thickness=0\.5 is invalid: terrain\.thickness must be thick "
     r"enough to hold a particle in the release area \(it holds none"),
    ("scale = 1e6", r"^terrain\.thickness=1\.0 is invalid: .*hold a particle.*terrain\.scale "
     r"1e\+06 m"),
])
def test_thickness_and_scale_are_checked_at_load(tmp_path, terrain, match):
    p = _terrain_scene(tmp_path, "" if "scale" in terrain else terrain)
    if "scale" in terrain:  # in place of the scene's scale = 2.0
        p.write_text(p.read_text().replace("scale = 2.0", terrain))
    with pytest.raises(SceneError, match=match):
        load_scene(p)


@pytest.mark.parametrize("factor", [1e298, 1e306])
def test_absurd_heights_are_refused_naming_terrain_file(tmp_path, factor):
    g = _plane()
    with pytest.raises(SceneError, match=r"^terrain\.file='terrain\.asc' is invalid: terrain\."
                       r"file must be a grid of heights in metres within \+-1e\+05 \(40 are not"):
        load_scene(_terrain_scene(tmp_path, grid=Grid(g.values * factor, g.xll, g.yll,
                                                     g.cellsize)))


def test_relief_beyond_the_lattice_bound_is_refused(tmp_path):
    # a 3 x 3 release area on a flat terrain with a 90 km spike in its middle: the corners of
    # its cell lie 22.5 km (11250 layers of 2 m, more than 2000) above the others
    g = _plane(slope_deg=0.0)
    v = np.zeros(g.shape)
    v[2, 2] = 9.0e4
    p = _terrain_scene(tmp_path, grid=Grid(v, g.xll, g.yll, g.cellsize),
                       release=[(iy, ix) for iy in (1, 2, 3) for ix in (1, 2, 3)])
    with pytest.raises(SceneError, match=r"^terrain\.file='terrain\.asc' is invalid: .*within "
                       r"2000 particle layers of its mean plane"):
        load_scene(p)


def test_a_valid_terrain_scene_still_resolves(tmp_path):
    s = load_scene(_terrain_scene(tmp_path, "thickness = 3.0"))
    assert s.terrain.ncol == 2 and s.terrain.n_estimate == 3


# ------------------------------------------------------------------------------------------
# NODATA sentinels without NODATA_value
# ------------------------------------------------------------------------------------------
HEAD = "ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n"


@pytest.mark.parametrize("sentinel", ["-9999", "-9999.0", "-32768", "-3.4028234663852886e+38",
                                      "-1e30"])
def test_a_sentinel_without_nodata_value_is_refused(tmp_path, sentinel):
    p = tmp_path / "g.asc"
    p.write_text(HEAD + f"1 2 3\n4 {sentinel} 6\n")
    with pytest.raises(GridError) as err:
        read_asc(p)
    msg = str(err.value)
    assert msg == (f"{p}: line 7 (row 2, column 2): {sentinel} looks like a NODATA sentinel "
                   "but the file declares no NODATA value, so it would be read as data; add "
                   f"the header line 'NODATA_value {sentinel}', or replace the value"), msg
    # declared, it is NODATA
    p.write_text(HEAD + f"NODATA_value {sentinel}\n1 2 3\n4 {sentinel} 6\n")
    g = read_asc(p)
    assert np.isnan(g.values[0, 1]) and int(np.isnan(g.values).sum()) == 1
    # an ordinary negative height stays a height
    p.write_text(HEAD + "1 2 3\n4 -430.5 6\n")
    assert read_asc(p).values[0, 1] == -430.5


def test_a_sentinel_in_the_terrain_is_refused_naming_key_and_file(tmp_path):
    p = _terrain_scene(tmp_path)
    lines = (tmp_path / "terrain.asc").read_text().splitlines()
    cells = lines[5].split()
    cells[0] = "-9999"
    lines[5] = " ".join(cells)
    (tmp_path / "terrain.asc").write_text("\n".join(lines) + "\n")
    with pytest.raises(SceneError, match=r"^terrain\.file='terrain\.asc' is invalid: .*"
                       r"terrain\.asc: line 6 \(row 1, column 1\): -9999 looks like a NODATA "
                       r"sentinel .*add the header line 'NODATA_value -9999'"):
        load_scene(p)


# ------------------------------------------------------------------------------------------
# soil.h0
# ------------------------------------------------------------------------------------------
RICHARDS = """
[scene]
mode = "hydro"
[rain]
periods = [[0.0, 0.0], [0.2, 20.0]]
[soil]
theta_r = 0.05
theta_s = 0.45
alpha = 1.0
n = 2.0
K_s = 10.0
h0 = {h0}
[hydro]
method = "richards"
bottom = "{bottom}"
L = 10.0
nz = 20
dt = 0.01
t_end = 0.1
"""


@pytest.mark.parametrize("h0", ["0.0", "0.5", "1e6"])
def test_saturated_h0_with_free_drainage_is_refused_naming_soil_h0(tmp_path, h0):
    p = tmp_path / "r.toml"
    p.write_text(RICHARDS.format(h0=h0, bottom="free"))
    with pytest.raises(SceneError, match=rf"^soil\.h0={float(h0)!r} is invalid: soil\.h0 must "
                       r"be < 0 with hydro\.bottom = 'free'"):
        load_scene(p)
    p.write_text(RICHARDS.format(h0=h0, bottom="head"))  # a water table: it runs
    assert load_scene(p).problem.h0 == float(h0)
    p.write_text(RICHARDS.format(h0="-0.001", bottom="free"))
    assert load_scene(p).problem.h0 == -0.001


def test_a_pit_with_no_particle_is_refused_quickly(tmp_path):
    """Found by the fuzz: -9999 as data (NODATA_value is -32768) tilts the release area's mean
    plane, so the lattice box has ~2e5 nodes a layer; the walk that finds no particle took
    11 s (now the nodes outside the soil layer skip their foot: about 2 s)."""
    import time

    rows = ["99.42264973081038 -9999 97.11324865405187 95.95854811567261 94.80384757729337"]
    rows += ["99.42264973081038 98.26794919243112 97.11324865405187 95.95854811567261 "
             "94.80384757729337"] * 3
    (tmp_path / "terrain.asc").write_text("ncols 5\nnrows 4\nxllcorner 1000.0\nyllcorner "
                                          "2000.0\ncellsize 2.0\nNODATA_value -32768\n"
                                          + "\n".join(rows) + "\n")
    p = tmp_path / "scene.toml"
    p.write_text(TERRAIN_SCENE.replace('release = "release.asc"\n', "")
                 .replace("scale = 2.0", "scale = 1.0").format(terrain=""))
    t0 = time.perf_counter()
    with pytest.raises(SceneError, match=r"^terrain\.thickness=1\.0 is invalid: .*it holds "
                       "none"):
        load_scene(p)
    assert time.perf_counter() - t0 < HANG_S  # not a loop over the layers
