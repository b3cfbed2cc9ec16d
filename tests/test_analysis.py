"""Analysis of a run directory: eq. 19, windows, segregation counter, analyze() end to end.

The run directories are synthetic, built here in the exact run-directory format (summary.json,
timeseries.csv, triggers.csv, particles.pvd + meshio VTU snapshots), so these tests do not need
a simulation.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import meshio
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coupling.analysis import physics
from coupling.analysis import sections as analysis
from coupling.io.readers import list_snapshots, read_snapshot, read_timeseries

DT = 1e-3
EVERY = 10


@pytest.fixture(autouse=True)
def _cheap_outputs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Low-resolution PNGs and a short bootstrap: these tests check files and numbers that do
    not depend on either (the bootstrap itself is tested in test_fits.py)."""
    from coupling.analysis import figures

    monkeypatch.setattr(figures, "DPI", 40)
    monkeypatch.setattr(analysis, "N_BOOT", 40)


def _write_csv(path: Path, header: list[str], rows: list[list[float]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def make_run_dir(
    root: Path,
    n: int = 400,
    n_trigger: int | None = None,
    radii_vary: bool = True,
    steps: int = 6000,
    seed: int = 0,
    segregate: bool = True,
) -> Path:
    """A run directory in the contract format with progressive triggering from t = 1."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    phi, gamma, g = math.radians(60.0), 0.01, 1.0
    n_trigger = n if n_trigger is None else n_trigger
    # initial positions on a jittered grid in the plane frame
    nx, ny = 20, 5
    nz = int(math.ceil(n / (nx * ny)))
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    pos0 = grid.reshape(-1, 3)[:n].astype(float) + 0.5 + rng.normal(0, 0.05, (n, 3))
    if radii_vary:
        radius = rng.uniform(0.5, 0.6666, n)
    else:
        radius = np.full(n, 0.5)
    mass = 8e-3 * radius**3 / 0.125 * rng.uniform(0.8, 1.2, n)
    # trigger times: heavy-tailed intervals, quantised to the DEM step
    trig = np.full(n, np.inf)
    if n_trigger:
        gaps = (rng.pareto(1.5, n_trigger) + 1) * 2 * DT
        tt = 1.0 + np.concatenate([[0.0], np.cumsum(gaps[1:])])
        trig[rng.permutation(n)[:n_trigger]] = np.round(tt / DT) * DT
    m_mean, mu_D = float(mass.mean()), 0.5
    v_inf = m_mean * g * (math.sin(phi) - mu_D * math.cos(phi)) / gamma
    times = np.arange(0, steps + 1, EVERY) * DT
    rows = []
    for k, t in enumerate(times):
        mob = trig <= t + 1e-12
        nm = int(mob.sum())
        tsince = np.where(mob, t - np.where(mob, trig, 0), 0.0)
        v = v_inf * (1 - np.exp(-gamma * tsince / m_mean))  # eq. 19 with v0 = 0 per particle
        ke = 0.5 * mass * v**2 + mob * rng.normal(0, 1e-6, n) ** 2
        rows.append(
            [k * EVERY, t, ke.mean(), v.mean(), 0.0, 0.0, nm, 0.1 * t, mu_D if nm else math.nan]
        )
    _write_csv(
        root / "timeseries.csv",
        [
            "step",
            "time",
            "mean_ke",
            "mean_vx",
            "mean_vy",
            "mean_vz",
            "n_mobile",
            "mean_theta",
            "mean_mu_D",
        ],
        rows,
    )
    trows = [[i, trig[i], *pos0[i], radius[i], mass[i]] for i in range(n) if np.isfinite(trig[i])]
    _write_csv(
        root / "triggers.csv",
        ["particle", "trigger_time", "x0", "y0", "z0", "radius", "mass"],
        trows,
    )
    # snapshots
    (root / "snapshots").mkdir(exist_ok=True)
    snap_steps = np.linspace(0, steps, 5).astype(int)
    pvd = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "<Collection>"]
    for s in snap_steps:
        t = s * DT
        mob = (trig <= t + 1e-12).astype(np.int32)
        pos = pos0.copy()
        pos[:, 0] += mob * 5 * (t - 1.0)
        if segregate and radii_vary and s == snap_steps[-1]:
            # large particles sink: put them low in z
            big = radius >= 0.62
            u = rng.uniform(0, 1, n)
            pos[:, 2] = nz * np.where(big, u**3, u)
        vel = np.zeros((n, 3))
        m = mob.astype(bool)
        vel[m] = rng.normal([0.3, 0.0, 0.0], [0.05, 0.03, 0.02], (m.sum(), 3))
        fname = f"snapshots/particles_{s:06d}.vtu"
        meshio.write(
            root / fname,
            meshio.Mesh(
                pos,
                [("vertex", np.arange(n).reshape(-1, 1))],
                point_data={
                    "mobile": mob,
                    "velocity": vel,
                    "theta": np.full(n, 0.1 * t),
                    "radius": radius,
                    "mass": mass,
                    "trigger_time": np.where(np.isfinite(trig), trig, -1.0),
                    "id": np.arange(n, dtype=np.int32),
                },
            ),
        )
        pvd.append(f'<DataSet timestep="{t}" group="" part="0" file="{fname}"/>')
    pvd += ["</Collection>", "</VTKFile>"]
    (root / "particles.pvd").write_text("\n".join(pvd) + "\n")
    ft = float(np.min(trig)) if n_trigger else None
    summary = {
        "scene": {"dem": {"dt": DT}},
        "versions": {"rainslide": "test"},
        "first_trigger_time": ft,
        "triggered_fraction": n_trigger / n,
        "final_mean_velocity": [rows[-1][3], 0.0, 0.0],
        "steps": steps,
        "time": steps * DT,
        "wall_time": 1.0,
        "n_particles": n,
        "status": "completed",
        "message": "",
        "dem_config": {"slope_deg": 60.0, "gamma": gamma, "g": g, "gravity": True},
    }
    (root / "summary.json").write_text(json.dumps(summary))
    return root


# ----------------------------------------------------------------------------- eq. 19
@pytest.mark.parametrize("v0", [0.0, 0.2, 1.5])
def test_eq19_solves_eq18(v0: float) -> None:
    """Eq. 19 is the solution of dv/dt = g sin phi - mu g cos phi - gamma v / m (eq. 18)."""
    m, mu, phi, gamma, g = 0.007, 0.45, math.radians(60), 0.01, 1.0
    t = np.linspace(0, 3 * m / gamma, 40)
    ref = solve_ivp(
        lambda _t, v: g * math.sin(phi) - mu * g * math.cos(phi) - gamma * v / m,
        (0, t[-1]),
        [v0],
        t_eval=t,
        rtol=1e-11,
        atol=1e-13,
    ).y[0]
    got = analysis.effective_velocity(t, v0, m, mu, phi, gamma, g)
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-10)
    # the terminal velocity is the fixed point of eq. 18
    vinf = analysis.effective_terminal_velocity(m, mu, phi, gamma, g)
    assert g * math.sin(phi) - mu * g * math.cos(phi) - gamma * vinf / m == pytest.approx(
        0, abs=1e-12
    )


def test_eq19_rejects_bad_gamma() -> None:
    with pytest.raises(ValueError, match="gamma"):
        analysis.effective_velocity(1.0, 0.0, 0.007, 0.4, 1.0, 0.0)


def test_eq18_time_varying_is_eq19_for_constant_coefficients() -> None:
    """integrate_eq18 with constant a, b is the closed form of eq. 19, on an uneven grid."""
    m, mu, phi, gamma, g = 0.0081, 0.37, math.radians(60), 0.01, 1.0
    t = np.cumsum(np.random.default_rng(0).uniform(0.01, 0.3, 60))
    for v0 in (0.0, 0.3, 2.0):
        a = g * (math.sin(phi) - mu * math.cos(phi))
        got = analysis.integrate_eq18(t, v0, np.full(t.size, a), np.full(t.size, gamma / m))
        ref = analysis.effective_velocity(t - t[0], v0, m, mu, phi, gamma, g)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)


def test_eq18_time_varying_converges_at_second_order() -> None:
    """Smooth a(t), b(t) sampled every h: the error against solve_ivp falls as h^2."""
    def a(t):
        return 0.4 + 0.3 * np.sin(2 * t)

    def b(t):
        return 1.2 + 0.8 * np.cos(3 * t)

    ref = solve_ivp(lambda t, v: a(t) - b(t) * v, (0, 4), [0.1], rtol=1e-12, atol=1e-14,
                    dense_output=True)
    errs = []
    for n in (40, 80, 160):
        t = np.linspace(0, 4, n + 1)
        errs.append(np.max(np.abs(analysis.integrate_eq18(t, 0.1, a(t), b(t)) - ref.sol(t)[0])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.9) & (orders < 2.1)), orders


def test_applied_coefficients_by_hand() -> None:
    """a = f_mob g (sin phi - f_base mu_base cos phi), b = gamma / <M>_mob; no mobile: a = 0."""
    phi, gamma = math.radians(60), 0.01
    ts = {
        "time": np.array([0.0, 1.0, 2.0, 3.0]),
        "n_mobile": np.array([0, 10, 40, 40]),
        "base_fraction": np.array([np.nan, 0.0, 0.25, 0.5]),
        "mean_mu_D_base": np.array([np.nan, np.nan, 0.6, 0.4]),
        "mobile_wet_mass": np.array([np.nan, 0.008, 0.01, 0.012]),
    }
    a, b = analysis.applied_coefficients(ts, 40, phi, gamma)
    s, c = math.sin(phi), math.cos(phi)
    np.testing.assert_allclose(a, [0.0, 0.25 * s, s - 0.25 * 0.6 * c, s - 0.5 * 0.4 * c],
                               rtol=1e-15)
    np.testing.assert_allclose(b, gamma / np.array([0.008, 0.008, 0.01, 0.012]), rtol=1e-15)
    with pytest.raises(ValueError, match="n_particles"):
        analysis.applied_coefficients(ts, 0, phi, gamma)


def test_trigger_event_energies_hand_built() -> None:
    """E sampled at successive trigger events: one sample per distinct trigger step on a
    series with a row per step; events between two coarser rows share the next row."""
    dt = 1e-3
    steps = np.arange(0, 61)
    t = steps * dt
    e = 1e-3 * steps.astype(float) ** 2  # known energy at every step
    trig = np.array([5, 5, 9, 20, 21, 40, np.inf, -1.0]) * dt  # 5 events (5 twice)
    te, ee, n = analysis.trigger_event_energies(t, e, trig, tol=0.5 * dt)
    assert n == 5
    np.testing.assert_allclose(te, np.array([5, 9, 20, 21, 40]) * dt)
    np.testing.assert_allclose(np.diff(ee), 1e-3 * np.diff(np.array([5, 9, 20, 21, 40]) ** 2))
    rows = steps[::10]  # rows every 10 steps: events 5, 9 -> row 10; 21 -> row 30
    te, ee, n = analysis.trigger_event_energies(t[rows], e[rows], trig, tol=0.5 * dt)
    assert n == 5
    np.testing.assert_allclose(te, np.array([10, 20, 30, 40]) * dt)
    np.testing.assert_allclose(ee, 1e-3 * np.array([10, 20, 30, 40]) ** 2.0)


# ----------------------------------------------------------------------------- statistics
def test_trigger_intervals_merge_simultaneous_and_skip_inf() -> None:
    t = np.array([3.0, 1.0, 1.0, np.inf, 2.5, -1.0, np.nan])
    np.testing.assert_allclose(analysis.trigger_intervals(t), [1.5, 0.5])


def test_segregation_counter_hand_built() -> None:
    """Layers split [min z, max z] into 4 equal slabs; large = radius in [0.62, 0.6667]."""
    z = np.array([0.0, 0.5, 0.9, 1.1, 1.2, 2.2, 2.9, 3.5, 4.0, 4.0])
    r = np.array([0.65, 0.63, 0.55, 0.66, 0.5, 0.62, 0.61, 0.6666, 0.7, 2 / 3])
    edges, n_large, n_all = analysis.count_large_by_layer(z, r)
    np.testing.assert_allclose(edges, [0, 1, 2, 3, 4])
    # layer 1: z 0, .5 (.65, .63 large), .9 small -> 2 of 3; layer 2: 1.1 (.66), 1.2 -> 1 of 2
    # layer 3: 2.2 (.62 large, edge inclusive), 2.9 (.61 small) -> 1 of 2
    # layer 4: 3.5 (.6666), 4.0 (0.7 too large), 4.0 (2/3) -> 2 of 3 (top edge in layer 4)
    assert n_large.tolist() == [2, 1, 1, 2]
    assert n_all.tolist() == [3, 2, 2, 3]


def test_segregation_test_separates_fraction_from_population() -> None:
    """Counts falling upwards with a constant large fraction are not segregation; a fraction
    falling from 0.6 to 0.1 over 200 particles per layer is (binomial sd ~ 0.035)."""
    p, verdict = analysis.segregation_test(np.array([60, 30, 15, 8]), np.array([200, 100, 50, 27]))
    assert p > 0.05 and "not segregation" in verdict
    p, verdict = analysis.segregation_test(np.array([120, 70, 40, 20]), np.full(4, 200))
    assert p < 1e-6 and "over-represented low" in verdict
    assert np.isnan(analysis.segregation_test(np.array([3, 0]), np.array([3, 0]))[0])


def test_windows_follow_mobile_fraction() -> None:
    t = np.arange(0, 10.0)
    ts = {"time": t, "n_mobile": np.array([0, 0, 5, 10, 30, 60, 90, 96, 100, 100.0])}
    w = physics.triggering_windows(ts, np.array([2.0, 3.0, 8.0, np.inf]), 100)
    assert (w.t_first, w.t_10, w.t_95, w.t_last) == (2.0, 3.0, 7.0, 8.0)
    assert w.t_end == 7.0  # the earlier of the last trigger and 95 % mobile
    assert w.t_failure == 5.0 and "50 %" in w.failure_rule


def test_dem_constants_units_and_fallback() -> None:
    c = physics.dem_constants({"dem_config": {"slope_deg": 45.0, "gamma": 0.02, "gravity": True}})
    assert c["phi"] == pytest.approx(math.pi / 4) and c["gamma"] == 0.02
    assert c["g"] == 1.0 and "g" in c["defaults"]  # bool switch "gravity" is not g
    c = physics.dem_constants({"dem_config": {"slope": 0.5}})
    assert c["phi"] == 0.5  # <= pi/2 without a unit suffix: radians


# ----------------------------------------------------------------------------- end to end
EXPECTED = {
    "configurations.png",
    "final_configuration.png",
    "trigger_intervals.png",
    "kinetic_energy.png",
    "ke_increments.png",
    "ke_increments_events.png",
    "mean_velocity.png",
    "velocity_components.png",
    "segregation.png",
    "report.md",
    "analysis.json",
}


def test_analyze_synthetic_run_writes_every_figure(tmp_path: Path) -> None:
    run = make_run_dir(tmp_path / "run")
    assert len(list_snapshots(run)) == 5
    assert read_timeseries(run)["time"].size == 601
    paths = analysis.analyze(run)
    names = {p.name for p in paths}
    assert EXPECTED <= names
    for p in paths:
        assert p.parent == run / "analysis" and p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (run / "analysis" / "report.md").read_text()
    # every section of the paper's particle figures runs; the synthetic run has no column
    # record, so only the sections drawn from columns.npz (water content, factor of safety,
    # water balance) say why they are skipped, and it is on the plane, so the runout maps
    # (a terrain's) too
    skipped = [ln for ln in report.splitlines() if "Skipped" in ln]
    assert skipped == ["**Skipped:** no columns.npz."] * 3 + [
        "**Skipped:** not a run on a terrain (no terrain.npz)."], skipped
    num = json.loads((run / "analysis" / "analysis.json").read_text())
    sec = num["sections"]
    # the synthetic mean velocity is eq. 19 per particle: the model must be close at the end
    mv = sec["mean_velocity"]
    assert abs(mv["final_sim"] - mv["final_model"]) < 0.1 * abs(mv["final_model"])
    # intervals were drawn as Pareto(alpha = 2.5) before quantisation; the ML fit finds a tail
    assert 1.8 < sec["trigger_intervals"]["ml"]["alpha"] < 3.5
    # the synthetic final configuration puts large particles low: counts fall upwards
    seg = sec["segregation"]
    assert seg["n_large"][0] > seg["n_large"][-1] and seg["slope"] < 0
    assert seg["p_homogeneous"] < 1e-3


def test_analyze_equal_radii_skips_segregation(tmp_path: Path) -> None:
    run = make_run_dir(tmp_path / "run", n=200, radii_vary=False, steps=3000)
    out = tmp_path / "out"
    names = {p.name for p in analysis.analyze(run, out)}
    assert "segregation.png" not in names and "trigger_intervals.png" in names
    assert "all radii equal" in (out / "report.md").read_text()


@pytest.mark.parametrize("n_trigger", [0, 1])
def test_analyze_degenerate_runs_still_report(tmp_path: Path, n_trigger: int) -> None:
    run = make_run_dir(tmp_path / "run", n=100, n_trigger=n_trigger, steps=200)
    paths = analysis.analyze(run)
    report = (run / "analysis" / "report.md").read_text()
    assert run / "analysis" / "report.md" in paths
    assert "failed with" not in report  # skipped cleanly, not by an exception
    assert report.count("**Skipped:**") >= 3
    assert "trigger_intervals.png" not in {p.name for p in paths}
    if n_trigger == 0:
        assert "no particle ever triggered" in report


def test_analyze_all_at_once_and_short_series(tmp_path: Path) -> None:
    """Every particle triggers at the same step; the time series has only 3 rows."""
    run = make_run_dir(tmp_path / "run", n=100, steps=20)
    import csv as _csv

    tr = list(_csv.reader(open(run / "triggers.csv")))
    for row in tr[1:]:
        row[1] = "0.001"
    _write_csv(run / "triggers.csv", tr[0], tr[1:])
    paths = analysis.analyze(run)
    report = (run / "analysis" / "report.md").read_text()
    assert "failed with" not in report
    assert "1 triggered" in report or "0 positive intervals" in report
    assert (run / "analysis" / "report.md") in paths


def test_analyze_missing_files(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    paths = analysis.analyze(tmp_path / "empty")
    report = paths[-2].read_text()
    assert "MISSING" in report and "failed with" not in report
    with pytest.raises(ValueError, match="run_dir"):
        analysis.analyze(tmp_path / "nope")


def test_snapshot_roundtrip(tmp_path: Path) -> None:
    run = make_run_dir(tmp_path / "run", n=50, steps=100, radii_vary=False)
    t, p = list_snapshots(run)[-1]
    s = read_snapshot(t, p)
    assert t == pytest.approx(0.1) and s.points.shape == (50, 3)
    assert set(np.unique(s.get("mobile"))) <= {0, 1}


def test_contract_with_coupling_output_writers(tmp_path: Path) -> None:
    """A run directory written by coupling.io.output's own writers is read and analysed.

    Guards the run-directory contract from both sides: if the writers change what they write,
    this fails here rather than on a real run.
    """
    output = pytest.importorskip("coupling.io.output")
    needed = ("TimeSeries", "write_triggers", "write_vtu", "snapshot_point_data", "write_pvd",
              "write_summary")  # fmt: skip
    missing = [n for n in needed if not hasattr(output, n)]
    if missing:
        pytest.skip(f"coupling.io.output lacks {missing}")
    rng = np.random.default_rng(3)
    n = 120
    pos0 = rng.uniform(0, 5, (n, 3))
    radii = rng.uniform(0.5, 0.6666, n)
    masses = 8e-3 * radii**3 / 0.125
    trig = np.where(rng.random(n) < 0.8, np.round(rng.uniform(1, 2, n), 3), np.inf)
    ts = output.TimeSeries(tmp_path / "timeseries.csv")
    for k in range(301):
        t = k * 10 * DT
        nm = int(np.sum(trig <= t))
        ts.add(10 * k, t, 1e-4 * nm / n + 1e-7 * rng.random(), (0.3 * nm / n, 0.0, 0.0), nm,
               0.1, 0.5 if nm else math.nan)  # fmt: skip
    ts.flush()
    output.write_triggers(tmp_path / "triggers.csv", trig, pos0, radii, masses)
    (tmp_path / "snapshots").mkdir()
    entries = []
    for step in (0, 1500, 3000):
        t = step * DT
        mob = trig <= t
        vel = np.where(mob[:, None], rng.normal(0.3, 0.05, (n, 3)), 0.0)
        data = output.snapshot_point_data(vel, mob, np.full(n, 0.1), radii, masses, trig)
        name = f"snapshots/particles_{step:06d}.vtu"
        output.write_vtu(tmp_path / name, pos0 + mob[:, None] * [t, 0, 0], data)
        entries.append((t, name))
    output.write_pvd(tmp_path / "particles.pvd", entries)
    output.write_summary(tmp_path / "summary.json", {
        "scene": {"dem": {"dt": DT}, "coupling": {"exchange_interval": 10}},
        "first_trigger_time": float(np.min(trig)), "n_particles": n, "status": "completed",
        "message": "", "steps": 3000, "time": 3.0, "triggered_fraction": 0.8,
        "dem_config": {"slope_deg": 60.0, "gamma": 0.01, "g": 1.0},
    })  # fmt: skip
    paths = analysis.analyze(tmp_path)
    report = (tmp_path / "analysis" / "report.md").read_text()
    assert "failed with" not in report and "MISSING" not in report
    assert {"configurations.png", "mean_velocity.png", "segregation.png"} <= {p.name for p in paths}
    num = json.loads((tmp_path / "analysis" / "analysis.json").read_text())
    assert num["n_particles"] == n
    assert num["windows"]["t_first"] == pytest.approx(float(np.min(trig)))
    assert num["sections"]["segregation"]["n_all"] == [
        int(v) for v in analysis.count_large_by_layer(pos0[trig <= 3.0, 2], radii[trig <= 3.0])[2]
    ]


def test_no_figure_text_overlaps(tmp_path: Path, monkeypatch) -> None:
    """Every figure of analyze(): no two drawn texts (titles, axis and tick labels, legends,
    annotations) overlap (the window marks of kinetic_energy.png once printed on each other)."""
    from helpers.figures import watch_saved_figures


    run = make_run_dir(tmp_path / "run")
    bad = watch_saved_figures(monkeypatch)
    names = {p.name for p in analysis.analyze(run)}
    assert EXPECTED <= names
    assert not bad, bad


# ------------------------------------------------------------------ damaged run directories
def test_read_table_leaves_out_a_cut_row_with_one_warning(tmp_path: Path, caplog) -> None:
    """A CSV cut short (a run killed while writing, a copy cut off) loses its last row only:
    cut between cells (too few cells) or inside the last cell (no line end); one warning names
    the file and the line."""
    from coupling.io.readers import read_table

    p = tmp_path / "t.csv"
    whole = "a,b,c\n1,2,3\n4,5,6\n7,8,9\n"
    for cut, line, why in ((len(whole) - 3, 4, "2 cells, the header has 3"),
                           (len(whole) - 2, 4, "no line end")):
        p.write_text(whole[:cut])
        caplog.clear()
        t = read_table(p)
        assert t["a"].tolist() == [1.0, 4.0] and t["c"].tolist() == [3.0, 6.0]
        [rec] = [r for r in caplog.records if r.levelname == "WARNING"]
        assert f"{p} line {line}: {why}" in rec.getMessage() and rec.exc_info is None
    p.write_text(whole)
    caplog.clear()
    assert read_table(p)["b"].tolist() == [2.0, 5.0, 8.0] and not caplog.records
    p.write_text("a,b,c\n1,2\n4,5,6\n7\n")  # ragged rows inside: each left out, one warning
    caplog.clear()
    assert read_table(p)["a"].tolist() == [4.0]
    [rec] = caplog.records
    assert "line 2: 2 cells" in rec.getMessage() and "and 1 more rows" in rec.getMessage()
    p.write_bytes(b"a,b\n\xff\xfe,1\n")  # not text: read as missing, naming the file
    caplog.clear()
    assert read_table(p) is None and str(p) in caplog.records[0].getMessage()


def test_rainslide_analyze_a_damaged_run_prints_no_traceback(tmp_path: Path) -> None:
    """timeseries.csv and triggers.csv cut inside a row, columns.npz cut short: `rainslide
    analyze` reports, exits 0, and stderr holds one line per damaged file, no traceback."""
    import subprocess
    import sys
    import zipfile

    run = make_run_dir(tmp_path / "run", n=60, steps=400)
    for name in ("timeseries.csv", "triggers.csv"):
        b = (run / name).read_bytes()
        (run / name).write_bytes(b[: len(b) - 7])
    np.savez(run / "columns.npz", t=np.arange(3.0), theta=np.zeros((3, 2, 4)))
    b = (run / "columns.npz").read_bytes()
    (run / "columns.npz").write_bytes(b[: len(b) // 2])
    with pytest.raises(zipfile.BadZipFile):
        np.load(run / "columns.npz")
    r = subprocess.run([sys.executable, "-m", "coupling", "analyze", str(run)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 3, r.stderr
    assert any(f"{run / 'timeseries.csv'} line " in x for x in lines)
    assert any(f"{run / 'triggers.csv'} line " in x for x in lines)
    assert any(f"cannot read {run / 'columns.npz'}: BadZipFile" in x for x in lines)
    report = (run / "analysis" / "report.md").read_text()
    assert report.count("columns.npz is unreadable (BadZipFile") == 2
    assert "(columns.npz unreadable)" in report  # the water balance's own reader
