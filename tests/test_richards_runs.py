"""Method "richards" in scenes and runs: the [soil] model by dotted key, the water content the
particles read (above theta_r), a coupled run stopped by Ctrl-C and resumed bit for bit, and
the failure path (a sub-step that does not converge at hydro.dt_min: status "failed", exit
code 4, one line naming the time and the column, the last good checkpoint kept and loadable,
no NaN handed to the particles, --resume with other solver controls gets past it)."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from helpers.outputs import files_equal
from helpers.scenes import tiny

import hydro
from coupling.cli import EXIT_IO, main
from coupling.io import output
from coupling.run.driver import run
from coupling.run.exchange import column_theta, hydrology
from coupling.scene.files import load_scene, loads_scene
from coupling.scene.keys import SceneError

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "richards.toml"

SOIL = """[soil]
model = "van_genuchten"
theta_r = 0.05
theta_s = 0.45
alpha = 1.0
n = 2.0
K_s = 10.0
h0 = -20.0
"""
# dry until t = 0.15, then a burst of 5 K_s on the dry soil (h0 = -20: Se = 0.05) to t = 0.25
RAIN = "[rain]\nperiods = [[0.0, 0.0], [0.15, 50.0], [0.25, 0.0]]\n"


def richards_tiny(extra_hydro: str = "") -> str:
    """helpers.scenes.tiny's coupled scene (36 particles, 300 steps) on a richards column."""
    return tiny().replace("[rain]\na = 3.0\nduration = 0.2\n", RAIN + SOIL).replace(
        "[hydro]\n", '[hydro]\nmethod = "richards"\n' + extra_hydro, 1)


SCENE = loads_scene(richards_tiny(), "tiny.toml")


# --- the scene -------------------------------------------------------------------------------
def test_the_example_scene_builds_the_richards_column_of_its_soil():
    sc = load_scene(EXAMPLE)
    pb = sc.problem
    assert isinstance(pb, hydro.RichardsProblem) and hydro.methods(pb) == ["richards"]
    assert pb.soil == hydro.VanGenuchten(theta_r=0.05, theta_s=0.45, alpha=1.0, n=2.0, Ks=10.0)
    assert pb.L == 10.0 and pb.free_drainage and pb.h0 == -20.0
    assert pb.periods == ((0.0, 0.0), (0.2, 20.0), (0.5, 5.0), (1.0, 0.0))
    h = sc.resolved["hydro"]
    # one stepper step per exchange (the core sub-steps adaptively inside)
    assert h["method"] == "richards" and h["dt"] == pytest.approx(10 * 1e-3)


@pytest.mark.parametrize("over, key", [
    ({"soil.theta_r": 0.5}, r"soil.theta_s=0.45 is invalid: .*\(theta_r=0.5, 1\]"),
    ({"soil.n": 1.0}, "soil.n"), ({"soil.n": 0.5}, "soil.n"),
    ({"soil.K_s": 0.0}, "soil.K_s"), ({"soil.K_s": -1.0}, "soil.K_s"),
    ({"soil.alpha": 0.0}, "soil.alpha"), ({"soil.theta_s": 1.5}, "soil.theta_s"),
    ({"soil.ponding_depth": -0.1}, "soil.ponding_depth"),
    ({"soil.K_s": None}, "soil.K_s"), ({"soil.h0": None}, "soil.h0"),
    ({"soil.theta_s": None}, "soil.theta_s"), ({"soil.n": None}, "soil.n"),
    ({"soil.model": "gardner"}, "soil.n"),          # n is van Genuchten's
    ({"hydro.bottom_head": -1.0}, "hydro.bottom_head"),  # with bottom = "free"
    ({"hydro.dt_min": 0.1}, "hydro.dt_min"),        # above hydro.dt = 0.01
    ({"hydro.max_iter": 0}, "hydro.max_iter"), ({"hydro.iteration": "jacobi"}, "hydro.iteration"),
    ({"hydro.equation": "fractional"}, "hydro.equation"),
    ({"hydro.method": "abm"}, "soil.alpha"),        # the soil model is richards' only
])
def test_bad_soil_and_richards_keys_are_refused_by_dotted_key(over, key):
    # (a value None: the key left out)
    with pytest.raises(SceneError, match=rf"^{key}" + ("=" if "=" not in key else "")):
        SCENE.with_overrides(over)


def loads_scene_raw(raw: dict, over: dict):
    from coupling.scene.overrides import apply_overrides
    from coupling.scene.resolver import resolve

    return resolve(apply_overrides(raw, over), source="tiny.toml")


def test_gardner_and_a_fixed_head_bottom_from_the_scene():
    sc = SCENE.with_overrides({"soil.model": "gardner", "soil.n": None, "hydro.bottom": "head",
                               "hydro.bottom_head": -0.5})
    assert sc.problem.soil == hydro.Gardner(theta_r=0.05, theta_s=0.45, alpha=1.0, Ks=10.0)
    assert sc.problem.bottom == -0.5 and not sc.problem.free_drainage


def test_particles_read_the_water_content_above_theta_r():
    """k (theta - theta_r): at t = 0 the van Genuchten Se(h0) of the initial head, exactly; a
    saturated column gives k (theta_s - theta_r), capped there for k > 1."""
    sc = SCENE
    k = np.array([0.5, 1.0, 1.5])
    st = hydrology(sc.problem, k, sc.resolved["hydro"])
    se = (1.0 + 20.0 ** 2) ** -0.5  # alpha |h0| = 20, n = 2, m = 1/2
    np.testing.assert_allclose(column_theta(st), (k * 0.4 * se)[:, None] * np.ones((3, 13)),
                               rtol=1e-13)
    wet = hydro.RichardsProblem(L=3.0, soil=sc.problem.soil, h0=0.0)  # saturated
    st = hydro.Stepper("richards", wet, ncol=3, nz=12, dt=0.01, k=k)
    np.testing.assert_allclose(column_theta(st)[:, 0], np.minimum(k * 0.4, 0.4), rtol=1e-14)


# --- runs ------------------------------------------------------------------------------------
def _stop_at(step_stop):
    def ctrl_c(step, total, info):
        if step == step_stop:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once
    return ctrl_c


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("richards") / "straight"
    s = run(SCENE, out)
    assert s["status"] == "completed" and s["steps"] == 300
    return out, s


def test_coupled_richards_run_triggers_after_the_rain_and_resumes_bit_identically(
        straight, tmp_path):
    out, s = straight
    # nothing moves in the dry phase; the burst from t = 0.15 triggers the block
    assert s["first_trigger_time"] is not None and 0.15 < s["first_trigger_time"] < 0.3
    with np.load(out / "columns.npz") as c:
        th = c["theta"]
        assert np.all(np.isfinite(th)) and th.min() >= 0 and th.max() <= 0.4 + 1e-12
        # the dry phase keeps the initial water content above theta_r (0.4 Se(h0) times k)
        assert float(th[0].max()) < 0.03
    split = tmp_path / "split"
    assert run(SCENE, split, progress=_stop_at(200))["status"] == "interrupted"
    assert run(SCENE, split, resume=True)["status"] == "completed"
    for name in ("timeseries.csv", "triggers.csv", "particles.pvd"):
        files_equal(out, split, name)
    with np.load(out / "columns.npz") as a, np.load(split / "columns.npz") as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_sub_step_that_fails_at_dt_min_stops_the_run_and_keeps_the_last_checkpoint(
        straight, tmp_path, write_scene, capsys):
    """max_iter = 3 and dt_min = 1e-3 cannot take the burst at t = 0.15 on the dry soil: the run
    fails there (step 150), naming t and the column, exit code 4; checkpoint 100 stays the
    newest, loads, and holds finite water contents; every time-series row before the failure
    is the straight run's; --resume with the default controls continues past it."""
    out = tmp_path / "bad"
    scene = write_scene(richards_tiny("max_iter = 3\ndt_min = 1e-3\n"), "tiny.toml")
    rc = main(["run", str(scene), "--out", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == EXIT_IO and len(err.splitlines()) == 1, err
    assert "did not converge at t=0.15 in the unforced column" in err
    assert "checkpoints/step_000000100.npz" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and s["steps"] == 150
    ckpts = [p.name for p in output.list_checkpoints(out)]
    assert ckpts == ["step_000000000.npz", "step_000000100.npz"]
    path, (dem_state, hyd_state, meta), skipped = output.latest_valid_checkpoint(out)
    assert path.name == "step_000000100.npz" and not skipped
    assert np.all(np.isfinite(meta["arrays"]["theta_p"])) and np.all(np.isfinite(hyd_state["h"]))
    rows = (out / "timeseries.csv").read_text().splitlines()
    good = (straight[0] / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 10 and rows == good[:len(rows)]  # finite, and the straight run's
    # --resume may change the solver controls: from checkpoint 100 with the defaults the run
    # retraces the straight one (the failed controls took no other sub-step before 0.15)
    s = run(SCENE, out, resume=True)
    assert s["status"] == "completed" and s["resumed_from"]["checkpoint"] == "step_000000100.npz"
    files_equal(straight[0], out, "timeseries.csv")


def test_a_hydrology_only_richards_run_fails_the_same_way(tmp_path):
    text = richards_tiny("max_iter = 3\ndt_min = 1e-3\n")
    hydro_only = loads_scene_raw({k: v for k, v in loads_scene(text).extra["raw"].items()
                                  if k not in ("particles", "dem")},
                                 {"scene.mode": "hydro", "hydro.t_end": 0.3, "hydro.dt": 0.01,
                                  "hydro.columns": [2, 2], "output.columns_every": 5})
    s = run(hydro_only, tmp_path / "h")
    assert s["status"] == "failed" and "t=0.15" in s["message"] and s["steps"] == 15
    with np.load(tmp_path / "h" / "columns.npz") as c:  # the frames up to the failure
        assert c["theta"].shape[0] == 4 and np.all(np.isfinite(c["theta"]))


def test_first_trigger_mode_with_richards_finds_the_coupled_runs_first_trigger(straight,
                                                                                tmp_path):
    s = run(SCENE.with_overrides({"scene.mode": "first_trigger"}), tmp_path / "ft")
    assert s["status"] == "completed" and s["first_trigger_time"] == straight[1][
        "first_trigger_time"]


def test_a_scene_of_the_papers_equations_resolves_without_the_richards_keys():
    """summary.json and the checkpoints' scene of a fractal run hold no richards key, so runs
    checkpointed before method richards existed still --resume (their scene compares equal)."""
    res = load_scene("simulation1").resolved
    assert set(res["soil"]) == {"theta_r", "theta_s"}
    assert not {"bottom", "bottom_head", "iteration", "max_iter", "dt_min"} & set(res["hydro"])
    assert {"model", "K_s", "h0"} <= set(SCENE.resolved["soil"])
