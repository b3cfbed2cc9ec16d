"""Runs: bit-exact resume, divergence stop, first-trigger mode, run-directory files."""

from __future__ import annotations

import json
import math
import os
import signal

import meshio
import numpy as np
import pytest
from helpers.outputs import files_equal
from helpers.scenes import FRACTIONAL_HYDRO, HYDRO, ONE_PARTICLE, tiny, with_keys
from scipy.optimize import brentq

import hydro
from coupling.cli import EXIT_OK
from coupling.io import output
from coupling.run.driver import Run, run
from coupling.scene.files import loads_scene


def _checkpoint_arrays(path):
    with np.load(path) as f:
        return {k: f[k] for k in f.files if k != "meta"}


def test_resume_is_bit_identical(tmp_path):
    scene = loads_scene(tiny(), "tiny.toml")
    straight = tmp_path / "straight"
    s1 = run(scene, straight)
    assert s1["status"] == "completed" and s1["steps"] == 300
    assert s1["first_trigger_time"] is not None  # something moves: the test compares dynamics

    # the same run, stopped by SIGINT (Ctrl-C) after step 150 and resumed
    split = tmp_path / "split"

    def ctrl_c(step, total, info):
        if step == 150:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once

    s2 = run(scene, split, progress=ctrl_c)
    assert s2["status"] == "interrupted" and s2["steps"] == 150
    assert output.list_checkpoints(split)[-1].name == "step_000000150.npz"
    s3 = run(scene, split, resume=True)
    assert s3["status"] == "completed" and s3["steps"] == 300

    a = _checkpoint_arrays(output.checkpoint_path(straight, 300))
    b = _checkpoint_arrays(output.checkpoint_path(split, 300))
    assert a.keys() == b.keys() and "dem/positions" in a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for name in ("timeseries.csv", "triggers.csv", "particles.pvd"):
        files_equal(straight, split, name)
    ca, cb = np.load(straight / "columns.npz"), np.load(split / "columns.npz")
    for k in ca.files:
        np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    assert s1["first_trigger_time"] == s3["first_trigger_time"]
    assert s1["final_mean_velocity"] == s3["final_mean_velocity"]
    # the summary counts the whole run's exchanges, not the last segment's
    assert s1["exchanges"] > s2["exchanges"] > 0
    assert s3["exchanges"] == s1["exchanges"]

    # a shorter run extended with --resume --steps gives the same files as well
    short = tmp_path / "short"
    run(scene.with_steps(100), short)
    run(scene, short, resume=True)
    for name in ("timeseries.csv", "triggers.csv"):
        files_equal(straight, short, name)


def test_run_directory_files(tmp_path):
    scene = loads_scene(tiny(), "tiny.toml")
    out = tmp_path / "r"
    run(scene.with_steps(200), out)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scene", "versions", "first_trigger_time", "triggered_fraction",
                "final_mean_velocity", "steps", "time", "wall_time", "n_particles", "status",
                "message", "dem_config"):
        assert key in summary, key
    assert summary["n_particles"] == 36 and summary["steps"] == 200
    assert summary["time"] == pytest.approx(0.2)
    assert summary["scene"]["dem"]["k1"] == 0.006 and summary["dem_config"]["k1"] == 0.006

    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert list(ts.dtype.names) == output.TIMESERIES_COLUMNS
    np.testing.assert_array_equal(ts["step"], np.arange(0, 201, 10))
    assert np.all(ts["n_mobile"] >= 0) and np.all(ts["n_mobile"] <= 36)
    # mean_mu_D of eq. (13) lies between mu_dlow0 and mu_d0 whenever something moves
    mu = ts["mean_mu_D"][ts["n_mobile"] > 0]
    assert mu.size and np.all((mu >= 0.4 - 1e-12) & (mu <= 0.69 + 1e-12))
    assert np.all(np.isnan(ts["mean_mu_D"][ts["n_mobile"] == 0]))

    # the .pvd lists every snapshot and every snapshot is a readable VTU
    entries = output.read_pvd(out / "particles.pvd")
    assert [t for t, _ in entries] == pytest.approx([0.0, 0.1, 0.2])
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == \
        [f.split("/")[-1] for _, f in entries]
    trig = np.genfromtxt(out / "triggers.csv", delimiter=",", names=True, ndmin=1)
    for _, f in entries:
        m = meshio.read(out / f)
        assert m.points.shape == (36, 3)
        for name in ("mobile", "velocity", "theta", "radius", "mass", "trigger_time", "id"):
            assert name in m.point_data, name
        assert m.cells[0].type == "vertex"
    last = meshio.read(out / entries[-1][1])
    tt = last.point_data["trigger_time"]
    assert set(np.flatnonzero(tt >= 0)) == set(trig["particle"].astype(int))

    # columns: z, t, theta (nt, ncol, nz+1) k-scaled, xy, k; XDMF readable by meshio
    c = np.load(out / "columns.npz")
    assert c["theta"].shape == (5, 12, 13) and c["xy"].shape == (12, 2)
    np.testing.assert_allclose(c["t"], [0.0, 0.05, 0.1, 0.15, 0.2])
    assert np.all(c["theta"][0] == 0)
    # surface node = k * a * t while it rains (boundary condition of eq. 3, scaled by eq. 8)
    np.testing.assert_allclose(c["theta"][2, :, 0], c["k"] * 3.0 * 0.1, rtol=1e-12)
    cwd = os.getcwd()
    try:
        os.chdir(out)  # meshio resolves the XDMF's binary files against the working dir
        with meshio.xdmf.TimeSeriesReader("columns.xdmf") as r:
            pts, _ = r.read_points_cells()
            assert r.num_steps == 5 and pts.shape == (12 * 13, 3)
            t2, pd, _ = r.read_data(2)
            np.testing.assert_array_equal(pd["theta"], c["theta"][2].reshape(-1))
    finally:
        os.chdir(cwd)
    assert (out / "run.log").read_text().count("completed") >= 1

    # end to end, eq. (8): the theta each particle carries in the step-100 snapshot is its
    # initial column's profile (columns.npz frame at step 100) at its initial depth
    from coupling.run.exchange import column_index, depth_weights
    from dem.columns import depth_below_surface

    first = meshio.read(out / entries[0][1])
    pos0, radii = first.points, first.point_data["radius"]
    col, _ = column_index(pos0[:, :2], 4, 3)
    j, w = depth_weights(c["z"], depth_below_surface(pos0, radii, 1.0))
    frame = c["theta"][2]  # t = 0.1
    expected = (1 - w) * frame[col, j] + w * frame[col, j + 1]
    np.testing.assert_allclose(meshio.read(out / entries[1][1]).point_data["theta"],
                               np.maximum(expected, 0), rtol=1e-12, atol=1e-15)


def test_divergence_stops_and_keeps_last_good_checkpoint(tmp_path):
    # a kinetic-energy bound below that of the first moving particles stops the run (an
    # absurd dem.dt that explodes is refused by the loader now); a slower rain (theta = a t,
    # interpolated per step) delays the trigger (t ~ 0.2) past two checkpoints
    text = tiny("max_kinetic_energy = 1e-9",
                **{"checkpoint_interval = 100": "checkpoint_interval = 10",
                   "duration = 0.2": "duration = inf", "a = 3.0": "a = 1.0"})
    scene = loads_scene(text, "boom.toml")
    out = tmp_path / "boom"
    s = run(scene, out)
    assert s["status"] == "diverged"
    assert "diverged at step" in s["message"]
    step = int(s["message"].split("diverged at step ")[1].split()[0])
    assert 0 < step <= 300 and s["steps"] == step
    ckpts = output.list_checkpoints(out)
    assert len(ckpts) >= 2 and all(int(p.stem.split("_")[1]) < step for p in ckpts)
    dem_state, hyd_state, meta = output.load_checkpoint(ckpts[-1])
    assert np.all(np.isfinite(dem_state["positions"]))
    # the checkpoint loads into a fresh simulation
    r = Run(scene, tmp_path / "again")
    r._build_particles()
    r.sim.load_state(dem_state)
    np.testing.assert_array_equal(r.sim.positions, dem_state["positions"])
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True, ndmin=1)
    assert ts["step"][-1] < step


def test_first_trigger_single_particle_by_hand(tmp_path):
    """One particle, no neighbours: eq. (9) is solved by hand against eq. (5)."""
    text = with_keys(ONE_PARTICLE, dem="steps = 2000")  # dt = 1e-3: t = 2.0, solved to below
    scene = loads_scene(text, "one.toml")
    out = tmp_path / "one"
    s = run(scene, out)
    trig = np.genfromtxt(out / "triggers.csv", delimiter=",", names=True, ndmin=1)
    assert trig.size == 1 and s["triggered_fraction"] == 1.0
    c = scene.dem_config
    m, z = float(trig["mass"][0]), 0.5  # a top particle sits one radius below the surface
    phi, phi_f = math.radians(c.slope_deg), math.radians(c.friction_angle_deg)
    ck = c.c_k0 * (1 + c.cohesion_depth_gradient * z)

    def margin(th):  # driving force - Mohr-Coulomb resistance, eqs. (7)-(9)
        M = m * (1 + th)
        fs = max(M * c.g * math.cos(phi) - c.k_p * th * m * c.g * z, 0.0) * math.tan(phi_f)
        return M * c.g * math.sin(phi) - (fs + ck * math.exp(-c.k_c * th))

    th_star = brentq(margin, 0.0, 5.0)
    sol = hydro.solve(scene.problem, 2.0, method="analytic", nz=40,
                      t_eval=np.linspace(0, 2.0, 2001))
    t_star = brentq(lambda t: float(sol.at(z, t)) - th_star, 1e-6, 2.0)
    # the check runs every step (dt = 1e-3): the first step at or after t*, up to the
    # hydrology's discretisation error (~1e-4 in theta, ~1e-4 in time at dtheta/dt ~ a = 1)
    assert t_star - 3e-4 <= s["first_trigger_time"] <= t_star + 1e-3 + 3e-4


@pytest.mark.parametrize("kind", ["simulation1", "simulation2"])  # eq10 + Euler, eq11 + Heun
def test_first_trigger_mode_equals_coupled_first_trigger(tmp_path, kind):
    k = {'kind = "simulation1"': f'kind = "{kind}"'}
    coupled = run(loads_scene(tiny(**k), "c.toml"), tmp_path / "c")
    ft_text = tiny(**k, **{'mode = "coupled"': 'mode = "first_trigger"'})
    ft = run(loads_scene(ft_text, "f.toml"), tmp_path / "f")
    assert coupled["first_trigger_time"] is not None
    assert ft["mode"] == "first_trigger"
    assert ft["first_trigger_time"] == coupled["first_trigger_time"]
    a = np.genfromtxt(tmp_path / "f" / "triggers.csv", delimiter=",", names=True, ndmin=1)
    b = np.genfromtxt(tmp_path / "c" / "triggers.csv", delimiter=",", names=True, ndmin=1)
    first = b["particle"][b["trigger_time"] == b["trigger_time"].min()]
    assert sorted(a["particle"]) == sorted(first)


def test_hydrology_only_run_matches_single_column_solve(tmp_path):
    text = """
[scene]
mode = "hydro"
[rain]
a = 0.5
duration = 0.3
[hydro]
L = 4.0
nz = 20
beta = 2.5
D = 5.0
k_sigma = 0.3
columns = [3, 2]
t_end = 0.6
[output]
columns_every = 100
"""
    scene = loads_scene(text, "h.toml")
    s = run(scene, tmp_path / "h")
    assert s["mode"] == "hydro" and s["status"] == "completed" and s["n_particles"] == 0
    c = np.load(tmp_path / "h" / "columns.npz")
    assert c["theta"].shape == (7, 6, 21)
    ref = hydro.solve(scene.problem, 0.6, method="analytic", nz=20, t_eval=c["t"])
    # every column is k times the same eq. (2) solution (eq. 8), here against eq. (5)
    err = np.abs(c["theta"] - c["k"][None, :, None] * ref.theta[:, None, :]).max()
    assert err < 2e-2 * c["theta"].max()


def test_fractional_scene_scales_one_caputo_column(tmp_path):
    """Eq. (1) has no column noise: every column is k times one caputo-abm solve (eq. 8)."""
    text = FRACTIONAL_HYDRO
    scene = loads_scene(text, "frac.toml")
    s = run(scene, tmp_path / "f")
    assert s["status"] == "completed"
    c = np.load(tmp_path / "f" / "columns.npz")
    ref = hydro.solve(scene.problem, 1.0, method="caputo-abm", nz=16, dt=0.01, t_eval=c["t"])
    np.testing.assert_allclose(c["theta"], c["k"][None, :, None] * ref.theta[:, None, :],
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c["theta"][5, :, 0], c["k"] * 0.5, rtol=1e-12)  # a t at t=0.5


def test_resuming_a_finished_run_changes_nothing(tmp_path):
    # 95 steps: the final time-series row and snapshot are off their 10 / 100 step grids
    scene = loads_scene(tiny(), "tiny.toml").with_steps(95)
    out = tmp_path / "r"
    run(scene, out)
    before = {n: (out / n).read_bytes() for n in ("timeseries.csv", "triggers.csv",
                                                  "particles.pvd")}
    assert before["timeseries.csv"].decode().splitlines()[-1].startswith("95,")
    first = json.loads((out / "summary.json").read_text())
    s = run(scene, out, resume=True)
    assert s["status"] == "completed" and s["steps"] == 95
    for key in ("first_trigger_time", "triggered_fraction", "final_mean_velocity"):
        assert s[key] == first[key], key
    for n, b in before.items():
        assert (out / n).read_bytes() == b, n


def test_non_finite_state_is_a_divergence_naming_the_step(tmp_path):
    from types import SimpleNamespace

    from coupling.run.errors import Diverged

    r = Run(loads_scene(tiny(), "tiny.toml"), tmp_path / "nan")
    r.masses = np.full(2, 0.007)
    vel = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    r.sim = SimpleNamespace(velocities=vel, positions=np.zeros((2, 3)),
                            mobile=np.array([0, 1]))
    with pytest.raises(Diverged, match="diverged at step 42 .*non-finite"):
        r.observe(42)
    r.sim.velocities = np.zeros((2, 3))
    r.sim.positions = np.array([[0.0, 0.0, np.inf], [0.0, 0.0, 0.0]])
    r.observe(43)  # positions are only checked when they are copied (snapshot/checkpoint)
    with pytest.raises(Diverged, match="diverged at step 44 .*non-finite"):
        r.observe(44, positions=True)


def test_resume_mid_exchange_interval_is_bit_identical(tmp_path):
    """theta(t) is interpolated between exchange nodes with the hydrology one node ahead: a
    Ctrl-C checkpoint between two nodes (step 145, exchanges every 20) and a run extended
    with --steps from a length that is not a multiple of the interval (110) both continue
    bit-identically."""
    text = tiny(**{"exchange_interval = 10": "exchange_interval = 20",
                   "timeseries_every = 10": "timeseries_every = 5"})
    scene = loads_scene(text, "mid.toml")
    straight = tmp_path / "straight"
    s1 = run(scene, straight)
    assert s1["first_trigger_time"] is not None

    def ctrl_c(step, total, info):
        if step == 145:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once

    split = tmp_path / "split"
    assert run(scene, split, progress=ctrl_c)["steps"] == 145
    run(scene, split, resume=True)
    short = tmp_path / "short"
    run(scene.with_steps(110), short)
    run(scene, short, resume=True)
    a = _checkpoint_arrays(output.checkpoint_path(straight, 300))
    for other in (split, short):
        b = _checkpoint_arrays(output.checkpoint_path(other, 300))
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        for name in ("timeseries.csv", "triggers.csv"):
            files_equal(straight, other, name)


def test_trigger_clock_independent_of_exchange_interval(tmp_path):
    """With theta interpolated per step, the first trigger is found at (within one step of)
    the step of the every-step exchange, not at the next exchange step (up to 10 late)."""
    times = {}
    for e in (1, 10):
        text = tiny(**{"exchange_interval = 10": f"exchange_interval = {e}",
                       "columns_every = 50": "columns_every = 0"})
        times[e] = run(loads_scene(text, "e.toml"), tmp_path / f"e{e}")["first_trigger_time"]
    assert times[1] is not None
    assert abs(times[10] - times[1]) <= 1e-3 + 1e-12


FRACTIONAL = {"hydro.equation": "fractional", "hydro.beta": 1.8, "hydro.alpha": 0.8,
              "hydro.method": "caputo-abm"}


def test_fractional_run_extended_with_more_steps_equals_the_straight_run(tmp_path):
    """caputo-abm's memory (its SOE modes and step table) is sized for the longest run the
    scene allows, not for this run's end: a coupled and a hydrology-only fractional run
    resumed with more steps write the straight run's bytes (the memory's size used to follow
    the run length, and the resume was refused: soe_Z shape=(96, 50), expected (104, 50))."""
    scene = loads_scene(tiny(), "tiny.toml").with_overrides(FRACTIONAL)
    assert run(scene, tmp_path / "straight")["status"] == "completed"
    assert run(scene.with_steps(120), tmp_path / "short")["status"] == "completed"
    s = run(scene, tmp_path / "short", resume=True)
    assert s["status"] == "completed" and s["steps"] == 300
    for name in ("timeseries.csv", "triggers.csv", "columns.npz", "particles.pvd"):
        files_equal(tmp_path / "straight", tmp_path / "short", name)
    hyd = loads_scene(FRACTIONAL_HYDRO, "frac.toml")
    assert run(hyd, tmp_path / "h-straight")["status"] == "completed"
    assert run(hyd.with_steps(37), tmp_path / "h-short")["status"] == "completed"
    assert run(hyd, tmp_path / "h-short", resume=True)["status"] == "completed"
    files_equal(tmp_path / "h-straight", tmp_path / "h-short", "columns.npz")


HYDRO_ONLY = with_keys(HYDRO, hydro="t_end = 1.05", output="columns_every = {every}")


def test_a_hydrology_only_run_records_its_last_frame_at_t_end(tmp_path):
    """1050 steps with a frame every 100: the record ends at t_end (it used to end at the
    frame of step 1000), and that last frame is the state at step 1050 that a record every
    50 steps holds too."""
    odd = run(loads_scene(HYDRO_ONLY.format(every=100), "odd.toml"), tmp_path / "odd")
    even = run(loads_scene(HYDRO_ONLY.format(every=50), "even.toml"), tmp_path / "even")
    assert odd["status"] == even["status"] == "completed" and odd["steps"] == 1050
    with np.load(tmp_path / "odd" / "columns.npz") as a, \
            np.load(tmp_path / "even" / "columns.npz") as b:
        assert a["t"].size == 12 and a["t"][-1] == pytest.approx(1.05, rel=1e-12)
        np.testing.assert_array_equal(a["t"][:-1], b["t"][::2])
        np.testing.assert_array_equal(a["theta"], b["theta"][list(range(0, 21, 2)) + [21]])
        assert np.any(a["theta"][-1] != a["theta"][-2])  # a new state, not a repeated frame


def test_theta_past_one_without_soil_is_warned_once(tmp_path, write_scene, capsys):
    """Nothing bounds theta without [soil]: when it passes 1 the run warns once (summary,
    run.log, the CLI's stderr) naming soil.theta_s; with soil.theta_s set, no warning."""
    from coupling.cli import main

    wet = HYDRO_ONLY.format(every=50) + "[rain]\na = 5.0\nduration = 1.05\n"
    s = run(loads_scene(wet, "wet.toml"), tmp_path / "wet")
    assert len(s["warnings"]) == 1 and "soil.theta_s" in s["warnings"][0]
    with np.load(tmp_path / "wet" / "columns.npz") as f:
        assert f["theta"].max() > 1.0
    assert (tmp_path / "wet" / "run.log").read_text().count("soil.theta_s") == 1
    capped = wet + "[soil]\ntheta_s = 0.45\n"
    assert run(loads_scene(capped, "capped.toml"), tmp_path / "capped")["warnings"] == []
    path = write_scene(wet, "wet.toml")
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(tmp_path / "cli"), "-q"]) == EXIT_OK
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rainslide run: warning: theta reached"), err
