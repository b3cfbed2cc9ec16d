"""The runout chain (issue 21): ``rainslide trigrs TR_IN --runout --out DIR``.

Two small TRIGRS projects of our own on planar 35-degree DEMs in a projected CRS (written
here with examples/make_trigrs_synthetic.py's writers): ``zoned`` (three soils: one never
fails, two fail at different output times) and ``uniform`` (one soil everywhere), beside the
one-cell project of the uniform soil (the single column).
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from coupling import cli
from coupling.io.grids import read_asc, read_crs
from coupling.slope import infinite_slope as isl
from coupling.terrain import runout as tro
from coupling.trigrs.run import run_trigrs
from coupling.trigrs.runout import (
    RunoutOptions,
    bridge,
    particle_failure,
    run_runout,
    runout_options,
)

ROOT = Path(__file__).resolve().parents[1]
SLOPE = 35.0
Z = 1.5
CELL = 4.0
XLL, YLL = 512000.0, 4180000.0
UTM10N = ROOT / "examples" / "runout_hillslope" / "slope.prj"
#: c [Pa], phi, gamma_s, D0, Ks, theta_s, theta_r, alpha (TRIGRS's zone line)
STABLE = (9000.0, 36.0, 20000.0, 1.0e-4, 1.0e-5, 0.40, 0.05, -3.0)
LATE = (2000.0, 36.0, 20000.0, 5.0e-5, 1.0e-5, 0.40, 0.05, -3.0)
EARLY = (2000.0, 36.0, 20000.0, 2.0e-4, 1.0e-5, 0.40, 0.05, -3.0)
TIMES = (0.0, 7200.0, 14400.0, 21600.0)


def _writers():
    spec = importlib.util.spec_from_file_location(
        "make_trigrs_synthetic", ROOT / "examples" / "make_trigrs_synthetic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _project(out: Path, zone_grid: np.ndarray, zones) -> Path:
    """A planar DEM falling east at SLOPE degrees, soil Z m deep, water table at its base,
    20 mm/h of rain for 6 h."""
    mts = _writers()
    out.mkdir(parents=True, exist_ok=True)
    ny, nx = zone_grid.shape
    x = (np.arange(nx) + 0.5) * CELL
    elev = np.tile(100.0 - math.tan(math.radians(SLOPE)) * x, (ny, 1))
    grids = {"elev": elev, "slope": np.full((ny, nx), SLOPE), "zones": zone_grid.astype(float),
             "zmax": np.full((ny, nx), Z), "depth": np.full((ny, nx), 0.8 * Z)}
    for name, v in grids.items():
        mts.write_grid(out / f"{name}.asc", v, XLL, YLL, CELL)
    (out / "slope.prj").write_text(UTM10N.read_text())
    (out / "tr_in.txt").write_text(mts.tr_in("runout test", zones, (20.0 / 3.6e6, 0.0),
                                             (0.0, 21600.0, 43200.0), TIMES, "t", tx=12))
    return out / "tr_in.txt"


def _zoned_grid() -> np.ndarray:
    """The zones, row 0 north (as the file; read_asc's grids have row 0 south)."""
    z = np.ones((6, 10), dtype=int)
    z[1:3, 1:5] = 3   # fails first
    z[3:5, 2:7] = 2   # fails later
    return z


@pytest.fixture(scope="module")
def zoned(tmp_path_factory):
    """(project, hydrology-only DIR, chain DIR, chain summary) of the zoned project."""
    base = tmp_path_factory.mktemp("zoned")
    tr_in = _project(base / "project", _zoned_grid(), (STABLE, LATE, EARLY))
    run_trigrs(tr_in, base / "hydro")
    summary = run_runout(tr_in, base / "chain", RunoutOptions(diameter=1.0, duration=3.0))
    return tr_in, base / "hydro", base / "chain", summary


@pytest.fixture(scope="module")
def uniform(tmp_path_factory):
    """(chain DIR, summary, single column DIR) of the uniform project, no viscosity."""
    base = tmp_path_factory.mktemp("uniform")
    tr_in = _project(base / "project", np.ones((4, 8), dtype=int), (LATE,))
    one = _project(base / "column", np.ones((1, 1), dtype=int), (LATE,))
    run_trigrs(one, base / "single")
    summary = run_runout(tr_in, base / "chain", RunoutOptions(
        diameter=1.0, duration=3.0, snapshot_every=0.25))
    return base / "chain", summary, base / "single"


def test_released_cells_are_the_fs_below_1_cells_of_the_hydrology_run(zoned):
    _, hydro, chain, s = zoned
    t_fail = read_asc(hydro / "maps" / "time_of_failure.asc").values
    released = read_asc(chain / "released.asc").values
    fs_below_1 = t_fail >= 0
    assert fs_below_1.any() and not fs_below_1.all()
    np.testing.assert_array_equal(released > 0, fs_below_1)
    r = s["runout"]
    assert r["cells_released"] == r["cells_fs_below_1"] == int(fs_below_1.sum())
    assert r["cells_released_equal_fs_below_1"]
    # released at the time of failure, not all at t = 0: two soils, two epochs
    rt = read_asc(chain / "release_time.asc").values
    np.testing.assert_array_equal(rt[fs_below_1], t_fail[fs_below_1])
    assert len(r["epochs_s"]) == 2 == len(np.unique(t_fail[fs_below_1]))
    import matplotlib.image

    png = matplotlib.image.imread(chain / "runout.png")  # FS at failure beside the deposit
    assert png.shape[1] > 2 * png.shape[0] > 400


def test_released_volume_is_the_deposit_plus_what_left_the_grid(zoned, uniform):
    for chain, s in ((zoned[2], zoned[3]), (uniform[0], uniform[1])):
        r = s["runout"]
        t_fail = read_asc(chain / "maps" / "time_of_failure.asc").values
        z_f = np.zeros_like(t_fail)
        for k in range(1, len(TIMES) + 1):
            at = t_fail == TIMES[k - 1]
            z_f[at] = read_asc(chain / "maps" / f"z_fs_min_{k}.asc").values[at]
        soil = float(z_f[t_fail >= 0].sum()) * CELL ** 2
        assert r["released_volume_m3"] == pytest.approx(soil, rel=1e-12)
        assert r["volume_balance_error"] <= 1e-9
        total = r["deposit_volume_m3"] + r["left_domain_volume_m3"]
        assert abs(total - r["released_volume_m3"]) <= 1e-9 * r["released_volume_m3"]
        final = read_asc(chain / "runout" / "final_thickness.asc").values
        assert np.nansum(final) * CELL ** 2 == pytest.approx(r["deposit_volume_m3"], rel=1e-9)


def test_planar_uniform_soil_fails_at_the_single_columns_depth_and_time(uniform):
    chain, s, single = uniform
    t_col = read_asc(single / "maps" / "time_of_failure.asc").values[0, 0]
    assert t_col > 0
    k = TIMES.index(t_col) + 1
    z_col = read_asc(single / "maps" / f"z_fs_min_{k}.asc").values[0, 0]
    np.testing.assert_array_equal(read_asc(chain / "release_time.asc").values, t_col)
    base = read_asc(chain / "particles_input" / "base.asc").values
    elev = read_asc(chain.parent / "project" / "elev.asc").values
    np.testing.assert_allclose(base, elev - z_col, rtol=0, atol=1e-12)
    assert s["runout"]["epochs_s"] == [t_col]


def _along_slope(v: np.ndarray) -> np.ndarray:
    d = math.radians(SLOPE)
    return v[:, 0] * math.cos(d) - v[:, 2] * math.sin(d)  # x falls east, z is up


def test_released_slab_slides_as_eq_19_predicts_for_its_friction(uniform):
    """The slab's mean down-slope speed follows eq. (19), v(t) = (v1 - v_inf) exp(-b (t - t1))
    + v_inf with b = gamma / m and v_inf = g (sin d - mu cos d) / b (model units, g = 1), for
    the bridge's mu = mu_D: the mu that makes eq. (19) meet the measured speeds from t1 (after
    the lattice's first pushes) on, over the particles still on the grid, is mu_D times the
    mean fraction of them that touch the base (distance <= R + base_contact_gap along its
    normal; friction acts only there: eq. 13), to 1.5 %. (Eq. (19) is one-dimensional; the
    slab also spreads a little across the slope.)"""
    chain, s, _ = uniform
    r = s["runout"]
    frames = list(tro.snapshot_frames(chain / "particles"))
    keep = ~frames[-1].left_domain
    assert keep.sum() > 100
    ps = json.loads((chain / "particles" / "summary.json").read_text())
    assert ps["scene"]["particles"]["mass_range"] == 0.0  # every particle of mass m0
    b = ps["dem_config"]["gamma"] / ps["scene"]["particles"]["m0"]
    assert b > 0
    d = math.radians(SLOPE)
    base = read_asc(chain / "particles_input" / "base.asc")
    xc = (np.arange(base.ncols) + 0.5) * base.cellsize / r["diameter_m"]  # model units
    slope_k, z0 = np.polyfit(xc, base.values[0] / r["diameter_m"], 1)
    touch = 0.5 + ps["dem_config"]["base_contact_gap"]

    def on_base(f) -> float:
        p = f.positions[keep]
        return float(np.mean((p[:, 2] - (slope_k * p[:, 0] + z0)) * math.cos(d) <= touch))

    t1, v1 = frames[4].time, _along_slope(frames[4].velocities[keep]).mean()
    assert frames[-1].time - t1 > 5.0  # over more than 1.5 s of particle time
    fractions = [on_base(f) for f in frames[4:]]
    for k, f in enumerate(frames[4:]):
        if k < 4 or k % 4:
            continue
        e = math.exp(-b * (f.time - t1))
        v = _along_slope(f.velocities[keep]).mean()
        v_inf = (v - v1 * e) / (1.0 - e)
        mu = (math.sin(d) - v_inf * b) / math.cos(d)
        assert mu == pytest.approx(r["mu_D"] * np.mean(fractions[:k + 1]), rel=0.015), f.time
    # and the friction is the bridge's, not the dry soil's (which would not slide at all)
    assert r["mu_D"] < math.tan(d) < math.tan(math.radians(LATE[1]))


def test_particles_terrain_and_rasters_share_one_map_frame(zoned):
    """terrain_map.vtu's points are the raster's cell centres at the particles' base heights,
    every particle of the first map snapshot stands in a released cell between that base and
    the ground, and the rasters carry the project's CRS."""
    meshio = pytest.importorskip("meshio")
    _, _, chain, _ = zoned
    grid = read_asc(chain / "runout" / "final_thickness.asc")
    base = read_asc(chain / "particles_input" / "base.asc")
    ny, nx = grid.values.shape
    xc = grid.xll + (np.arange(nx) + 0.5) * grid.cellsize
    yc = grid.yll + (np.arange(ny) + 0.5) * grid.cellsize  # row 0 south
    terrain = meshio.read(chain / "particles" / "terrain_map.vtu").points
    want = np.column_stack([np.tile(xc, ny), np.repeat(yc, nx), base.values.ravel()])
    order = np.lexsort((terrain[:, 0], terrain[:, 1]))
    order_w = np.lexsort((want[:, 0], want[:, 1]))
    np.testing.assert_allclose(terrain[order], want[order_w], atol=1e-6)
    snap = sorted((chain / "particles" / "snapshots_map").glob("*.vtu"))[0]
    p = meshio.read(snap).points
    ix = np.floor((p[:, 0] - grid.xll) / grid.cellsize).astype(int)
    iy = np.floor((p[:, 1] - grid.yll) / grid.cellsize).astype(int)
    released = read_asc(chain / "released.asc").values > 0
    # a particle's column is the cell of its foot along the (planar) base's normal
    d = math.radians(SLOPE)
    dist = (p[:, 2] - base.values[iy, ix]) * math.cos(d)
    fx = np.floor((p[:, 0] - dist * math.sin(d) - grid.xll) / grid.cellsize).astype(int)
    assert released[iy, fx].all()
    ground = base.values[iy, ix] + Z
    assert (p[:, 2] > base.values[iy, ix] - 1.0).all() and (p[:, 2] < ground + 1.0).all()
    wkt = UTM10N.read_text().strip()
    for name in ("final_thickness", "max_speed", "arrival_time", "max_thickness"):
        assert read_crs(chain / "runout" / f"{name}.asc") is not None
    assert read_crs(chain / "released.asc") is not None
    rasterio = pytest.importorskip("rasterio")
    with rasterio.open(chain / "runout" / "final_thickness.tif") as ds:
        assert ds.crs == rasterio.crs.CRS.from_wkt(wkt)
        assert ds.transform.c == pytest.approx(grid.xll)
        assert ds.transform.f == pytest.approx(grid.yll + ny * grid.cellsize)
        np.testing.assert_allclose(ds.read(1, masked=True).filled(np.nan)[::-1], grid.values,
                                   equal_nan=True)  # row 0 north in the GeoTIFF


def test_runout_rasters_are_in_seconds_and_metres(zoned):
    _, _, chain, s = zoned
    r = s["runout"]
    arrival = read_asc(chain / "runout" / "arrival_time.asc").values
    released = read_asc(chain / "released.asc").values > 0
    t_fail = read_asc(chain / "release_time.asc").values
    # soil moves only after the first failure, a cell that fails first no sooner than its own
    # time of failure, and the flow is over within the epochs' windows
    first, last = r["epochs_s"][0], r["epochs_s"][-1]
    seen = np.isfinite(arrival)
    assert (released & seen).any()
    assert (arrival[seen] >= first).all()
    assert (arrival[seen] <= last + r["seconds_per_epoch"] + 1e-6).all()
    early = released & seen & (t_fail == first)
    assert early.any() and (arrival[early] <= first + r["seconds_per_epoch"]).all()
    speed = read_asc(chain / "runout" / "max_speed.asc").values
    d = math.radians(SLOPE)
    # no faster than a frictionless slide for all the particle time (m/s)
    t_all = r["seconds_per_epoch"] * len(r["epochs_s"])
    assert np.nanmax(speed) < 9.80665 * math.sin(d) * t_all


@pytest.mark.parametrize("seed", range(40))
def test_particle_law_of_diameter_z_cos_delta_is_the_infinite_slope_at_that_depth(seed):
    """Eqs. (6)-(7) in SI for a particle of diameter d = Z cos(delta) at depth Z fail exactly
    where the infinite slope's FS at Z is below 1 (the two are one inequality then)."""
    rng = np.random.default_rng(seed)
    n = 200
    slope = rng.uniform(10.0, 60.0, n)
    phi = rng.uniform(20.0, 45.0, n)
    c = rng.uniform(0.0, 8000.0, n) * (rng.random(n) < 0.7)
    gam = rng.uniform(15000.0, 22000.0, n)
    z = rng.uniform(0.3, 4.0, n)
    psi = rng.uniform(-0.5, 1.0, n) * z * np.cos(np.radians(slope)) ** 2
    fs = isl.factor_of_safety(z, psi, slope_deg=slope, phi_deg=phi, cohesion=c,
                              unit_weight=gam, gamma_w=9810.0, ignore_negative_pressure=True)
    d = z * np.cos(np.radians(slope))
    fails = np.array([particle_failure(psi[i], math.radians(slope[i]),
                                       math.tan(math.radians(phi[i])), c[i], gam[i], 9810.0,
                                       d[i]) for i in range(n)])
    clear = np.abs(fs - 1.0) > 1e-9
    np.testing.assert_array_equal(fails[clear], (fs < 1.0)[clear])


def test_bridge_time_scale_and_friction():
    b = bridge(0.5, math.tan(math.radians(30.0)), 0.25)
    assert b.time_scale == pytest.approx(math.sqrt(0.5 / 9.80665))
    assert b.speed_scale == pytest.approx(math.sqrt(0.5 * 9.80665))
    assert b.mu_d == pytest.approx(0.75 * math.tan(math.radians(30.0)))


def test_particle_mechanism_runs_on_the_same_hydrology_and_balances(tmp_path):
    tr_in = _project(tmp_path / "project", _zoned_grid(), (STABLE, LATE, EARLY))
    s = run_runout(tr_in, tmp_path / "chain", RunoutOptions(diameter=1.0, duration=1.0,
                                                            mechanism="particle"))
    r = s["runout"]
    assert r["mechanism"] == "particle" and r["particle_run"]["status"] == "completed"
    assert 0 < r["particles_released"] < r["particles"]
    assert r["volume_balance_error"] <= 1e-9
    # the stable soil never fails by either law
    released = read_asc(tmp_path / "chain" / "released.asc").values > 0
    assert not released[_zoned_grid()[::-1] == 1].any()


def test_cli_runout_refuses_a_used_dir_and_overwrites_on_request(zoned, tmp_path, capsys):
    tr_in = zoned[0]
    out = tmp_path / "run"
    args = ["trigrs", str(tr_in), "--out", str(out), "--runout", "--diameter", "1.0",
            "--duration", "0.5", "-q"]
    assert cli.main(args[:-1]) == 0  # with progress: the output times, then the steps
    err = capsys.readouterr().err
    assert "rainslide trigrs: output time" in err and "rainslide: step 0/" in err
    assert re.search(r"rainslide: step (\d+)/\1 \(100\.0 %\)", err)
    first = json.loads((out / "summary.json").read_text())["runout"]
    assert cli.main(args) != 0
    assert "overwrite" in capsys.readouterr().err
    (out / "notes.txt").write_text("mine")  # a file no run writes: --overwrite refuses
    assert cli.main(args + ["--overwrite"]) != 0
    assert "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine" and (out / "particles").is_dir()
    (out / "notes.txt").unlink()
    assert cli.main(args + ["--overwrite"]) == 0
    again = json.loads((out / "summary.json").read_text())["runout"]
    assert again == first  # the same chain again, bit for bit
    assert cli.main(args[:-1] + ["--damping-time", "-1"]) != 0


def test_a_toml_scene_of_the_project_runs_the_same_chain(zoned, tmp_path):
    """The project as a rainslide TRIGRS scene (terrain, soil depth, zones and rain in SI units
    with unit strings; ``rainslide trigrs TR_IN --to-toml``) runs the same chain, bit for bit."""
    tr_in, _, chain, s = zoned
    scene = tr_in.parent / "scene.toml"
    assert cli.main(["trigrs", str(tr_in), "--to-toml", str(scene)]) == 0
    again = run_runout(scene, tmp_path / "chain", RunoutOptions(diameter=1.0, duration=3.0))
    a = {k: v for k, v in s["runout"].items() if k != "particle_run"}  # its dir differs
    b = {k: v for k, v in again["runout"].items() if k != "particle_run"}
    assert a == b
    for name in ("released.asc", "release_time.asc", "runout/final_thickness.asc",
                 "runout/arrival_time.asc"):
        assert (chain / name).read_bytes() == (tmp_path / "chain" / name).read_bytes(), name


def test_the_mechanism_is_the_scenes_choice(zoned, tmp_path, capsys):
    """A TOML scene's [runout] table chooses the mechanism, diameter, duration and damping
    (SI with units); the command line's options override it; a wrong key is one line naming
    it."""
    tr_in = zoned[0]
    scene = tmp_path / "scene.toml"
    assert cli.main(["trigrs", str(tr_in), "--to-toml", str(scene)]) == 0
    text = scene.read_text()
    scene.write_text(text + '\n[runout]\nmechanism = "particle"\ndiameter = "100 cm"\n'
                     'duration = "0.5 s"\ndamping_time = "0 s"\n')
    opts = runout_options(scene)
    assert (opts.mechanism, opts.diameter, opts.duration, opts.damping_time) == (
        "particle", 1.0, 0.5, None)
    assert runout_options(scene, mechanism="infinite-slope", duration=2.0).mechanism \
        == "infinite-slope"
    assert runout_options(tr_in) == RunoutOptions()  # a tr_in has no [runout]
    out = tmp_path / "run"
    assert cli.main(["trigrs", str(scene), "--out", str(out), "--runout", "-q"]) == 0
    r = json.loads((out / "summary.json").read_text())["runout"]
    assert r["mechanism"] == "particle" and r["diameter_m"] == 1.0
    ps = json.loads((out / "particles" / "summary.json").read_text())
    assert ps["dem_config"]["gamma"] == 0.0
    scene.write_text(text + '\n[runout]\nmechanism = "bingham"\n')
    assert cli.main(["trigrs", str(scene), "--out", str(tmp_path / "bad"), "--runout",
                     "-q"]) != 0
    assert "runout.mechanism" in capsys.readouterr().err


def test_particle_snapshots_are_indexed_on_the_projects_clock(zoned):
    """DIR/runout_particles.pvd lists the map-frame snapshots at TRIGRS's times in seconds:
    each failure epoch's from its time of failure to seconds_per_epoch after it."""
    from coupling.io.output import read_pvd

    _, _, chain, s = zoned
    r = s["runout"]
    entries = read_pvd(chain / "runout_particles.pvd")
    times = np.array([t for t, _ in entries])
    assert len(entries) == len(read_pvd(chain / "particles" / "particles_map.pvd")) > 4
    assert all((chain / f).is_file() and "snapshots_map" in f for _, f in entries)
    assert times[0] == r["epochs_s"][0] and (np.diff(times) > 0).all()
    span = r["seconds_per_epoch"] + 1e-9
    for e in r["epochs_s"]:
        assert ((times >= e) & (times <= e + span)).any()
    assert all(any(e <= t <= e + span for e in r["epochs_s"]) for t in times)


def test_nothing_fails_nothing_is_released(tmp_path, capsys):
    tr_in = _project(tmp_path / "project", np.ones((4, 6), dtype=int), (STABLE,))
    out = tmp_path / "run"
    assert cli.main(["trigrs", str(tr_in), "--out", str(out), "--runout", "-q"]) == 0
    assert "nothing is released" in capsys.readouterr().out
    r = json.loads((out / "summary.json").read_text())["runout"]
    assert r["cells_fs_below_1"] == 0 and "particles" not in r
    assert not (out / "particles").exists() and not (out / "released.asc").exists()


def test_resume_of_a_finished_chain_gives_the_same_runout(zoned, tmp_path):
    tr_in = zoned[0]
    opts = RunoutOptions(diameter=1.0, duration=1.0)
    first = run_runout(tr_in, tmp_path / "r", opts)
    again = run_runout(tr_in, tmp_path / "r", opts, resume=True)
    assert again["status"] == "done" and again["runout"] == first["runout"]
