"""Scene keys hydro.rtol / hydro.atol: the run's hydrology resolution chosen by hydro.solve
(coupling.scene.tolerance), refused with hydro.nz / hydro.dt, and its block in summary.json."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.scenes import TINY

import hydro
from coupling.run.driver import build, run
from coupling.scene.files import load_scene, loads_scene
from coupling.scene.keys import SceneError
from coupling.scene.resolver import resolve

HYDRO = """
[scene]
mode = "hydro"
[rain]
a = 0.5
duration = 0.5
[hydro]
L = 3.0
D = 1.0
t_end = 1.0
{tol}
"""
"""A hydrology-only scene (constant D, beta = 2: the analytic series is its exact solution)."""

COUPLED = TINY.replace("nz = 12\n", "rtol = 1e-3\n", 1)
"""The tiny coupled run with a tolerance instead of hydro.nz (300 DEM steps)."""


def _expected(scene, t_end: float, rtol: float | None, atol: float | None = None) -> tuple:
    """(nz, dt in t*) that hydro.solve picks for the scene's column problem."""
    sol = hydro.solve(scene.problem, t_end, method=scene.resolved["hydro"]["method"],
                      rtol=rtol, atol=atol)
    n = round(t_end / sol.stats["dt"])
    return sol.stats["nz"], t_end ** scene.problem.alpha / n, sol.stats


def _check_block(block: dict, scene, t_end: float, rtol, atol=None) -> None:
    nz, dt, stats = _expected(scene, t_end, rtol, atol)
    assert block["tolerance_met"] is True
    assert block["error_ratio"] <= 1.0
    # the estimate is within the tolerance: atol + rtol |theta| >= atol
    assert 0 < block["error_estimate"] <= block["atol"] + (rtol or 0.0) * 1.0
    assert block["error_estimate"] == pytest.approx(stats["error_estimate"], rel=1e-12)
    assert (block["nz"], block["dt"]) == (nz, pytest.approx(dt, rel=1e-12))
    assert block["t_end"] == pytest.approx(t_end)
    assert len(block["levels"]) == len(stats["refinements"]) >= 3
    assert block["wall_time"] == pytest.approx(sum(lv["wall_time"] for lv in block["levels"]))


# ------------------------------------------------------------------------------------------
# the keys resolve and refuse
# ------------------------------------------------------------------------------------------
def test_tolerance_keys_resolve_to_a_chosen_resolution():
    s = loads_scene(HYDRO.format(tol="rtol = 1e-3"), "h.toml")
    h = s.resolved["hydro"]
    assert h["rtol"] == 1e-3 and h["atol"] is None
    assert h["nz"] is None and h["dt"] is None  # chosen, not given
    res = s.hydro_resolution
    assert res == {"nz": s.extra["hydro_tolerance"]["nz"],
                   "dt": s.extra["hydro_tolerance"]["dt"]}
    assert s.steps == int(np.ceil(1.0 / res["dt"] - 1e-9)) and s.dt == res["dt"]
    assert s.sections.hydro.rtol == 1e-3
    again = resolve(s.resolved, source=s.source)  # the resolved scene is a fixed point
    assert again.resolved == s.resolved and again.hydro_resolution == res


def test_without_a_tolerance_the_resolved_scene_is_unchanged():
    for s in (load_scene("simulation1"), load_scene("simulation2"),
              loads_scene(HYDRO.format(tol=""), "h.toml")):
        assert "rtol" not in s.resolved["hydro"] and "atol" not in s.resolved["hydro"]
        assert "hydro_tolerance" not in s.extra
        assert s.hydro_resolution == {"nz": s.resolved["hydro"]["nz"],
                                      "dt": s.resolved["hydro"]["dt"]}


@pytest.mark.parametrize("tol, given, named", [
    ("rtol = 1e-3\nnz = 40", "hydro.nz=40", "hydro.rtol=0.001"),
    ("rtol = 1e-3\ndt = 1e-3", "hydro.dt=0.001", "hydro.rtol=0.001"),
    ("atol = 1e-4\nnz = 40", "hydro.nz=40", "hydro.atol=0.0001"),
])
def test_a_tolerance_with_nz_or_dt_is_refused_naming_both(tol, given, named):
    with pytest.raises(SceneError) as err:
        loads_scene(HYDRO.format(tol=tol), "h.toml")
    msg = str(err.value)
    assert msg.startswith(given + " is invalid") and named in msg and "not both" in msg


@pytest.mark.parametrize("tol, key", [("rtol = 0.0", "hydro.rtol"), ("rtol = 0.9", "hydro.rtol"),
                                      ("atol = -1e-3", "hydro.atol"),
                                      ("rtol = 'x'", "hydro.rtol"),
                                      ("rtol = 1e-3\ncorrector = 'pece'", "hydro.corrector")])
def test_bad_tolerances_are_refused(tol, key):
    with pytest.raises(SceneError, match=rf"^{key}="):
        loads_scene(HYDRO.format(tol=tol), "h.toml")


def test_coupled_scene_with_nz_and_rtol_is_refused():
    with pytest.raises(SceneError, match=r"^hydro.nz=12 is invalid.*hydro.rtol=0.001"):
        loads_scene(TINY.replace("nz = 12\n", "nz = 12\nrtol = 1e-3\n", 1), "c.toml")


# ------------------------------------------------------------------------------------------
# runs: the summary's estimate and the Stepper's resolution
# ------------------------------------------------------------------------------------------
def test_hydro_run_with_rtol_reports_its_estimate(tmp_path):
    s = loads_scene(HYDRO.format(tol="rtol = 1e-3"), "h.toml")
    r = run(s, tmp_path / "out")
    assert r.status == "completed"
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["hydro_tolerance"]
    _check_block(block, s, 1.0, 1e-3)
    assert block["rtol"] == 1e-3 and block["method"] == "abm"
    # the run's Stepper is built at the chosen resolution, and the run's own error against
    # the exact (analytic) column is within the tolerance too
    st = build(s, tmp_path / "b")
    st.build()
    assert st.hyd.z.size == block["nz"] + 1 and st.hyd.dt == pytest.approx(block["dt"])
    err = 0.0
    for t in (0.25, 0.5, 0.75, 1.0):
        st.hyd.advance(t)
        exact = hydro.solve(s.problem, 1.0, method="analytic", nz=block["nz"], t_eval=[t])
        err = max(err, float(np.max(np.abs(st.hyd.theta[0] - exact.theta[-1]))))
    assert err <= block["atol"]


def test_coupled_run_with_rtol_reports_its_estimate(tmp_path):
    s = loads_scene(COUPLED, "c.toml")
    d = s.resolved["dem"]
    t_end = (d["steps"] + s.resolved["coupling"]["exchange_interval"]) * d["dt"]
    r = run(s, tmp_path / "out")
    assert r.status == "completed"
    block = json.loads((tmp_path / "out" / "summary.json").read_text())["hydro_tolerance"]
    _check_block(block, s, t_end, 1e-3)
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["scene"]["hydro"][
        "nz"] is None
    st = build(s, tmp_path / "b")
    st.build()
    assert st.hyd.z.size == block["nz"] + 1 and st.hyd.dt == pytest.approx(block["dt"])


def test_atol_alone(tmp_path):
    s = loads_scene(HYDRO.format(tol="atol = 1e-3"), "h.toml")
    block = s.extra["hydro_tolerance"]
    assert block["rtol"] is None and block["atol"] == 1e-3 and block["atol_given"]
    _check_block(block, s, 1.0, None, 1e-3)


def test_resume_with_another_chosen_resolution_is_refused(tmp_path):
    """--steps changes the end, so the tolerance chooses again: a resolution other than the
    checkpoint's is refused; the same scene resumes."""
    from coupling.io.rundir import RunDirError

    s = loads_scene(HYDRO.format(tol="rtol = 1e-2"), "h.toml")
    short = s.with_steps(s.steps // 2)
    assert short.hydro_resolution != s.hydro_resolution
    assert run(short, tmp_path / "a").status == "completed"
    with pytest.raises(RunDirError, match="differs from the scene"):
        run(s, tmp_path / "a", resume=True)
    assert run(s, tmp_path / "b").status == "completed"
    assert run(s, tmp_path / "b", resume=True).status == "completed"
