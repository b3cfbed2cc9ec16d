"""Rainfall series (hydro.rain), saturation bounds (hydro.problems.Soil) and their scene keys."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.scenes import HYDRO

import hydro
from coupling.scene.files import loads_scene
from coupling.scene.keys import SceneError
from coupling.scene.resolver import resolve
from hydro import analytic
from hydro.errors import ParameterError
from hydro.problems import Soil
from hydro.rain import Rainfall, read_rainfall_csv

BASE = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0)
STORM = Rainfall(((0.0, 2.0), (0.2, 0.0), (0.4, 1.5), (0.6, 0.0)))


# ------------------------------------------------------------------------------------------
# the series
# ------------------------------------------------------------------------------------------
def test_cumulative_rain_is_exact_and_piecewise_linear():
    r = STORM
    assert r.end == 0.6 and r.total() == pytest.approx(0.7)
    # R(t) by hand at the kinks and inside each period
    for t, want in [(-1.0, 0.0), (0.0, 0.0), (0.1, 0.2), (0.2, 0.4), (0.3, 0.4), (0.4, 0.4),
                    (0.5, 0.55), (0.6, 0.7), (5.0, 0.7)]:
        assert r.cumulative(t) == pytest.approx(want, abs=1e-15), t
    assert [r.intensity(t) for t in (0.0, 0.19, 0.2, 0.45, 0.6, 9.0)] == [2, 2, 0, 1.5, 0, 0]
    # against a fine quadrature of the intensity
    ts = np.linspace(0, 1, 100_001)
    i = np.array([r.intensity(t) for t in ts])
    quad = np.concatenate([[0.0], np.cumsum(0.5 * (i[1:] + i[:-1]) * np.diff(ts))])
    assert np.max(np.abs(quad - [r.cumulative(t) for t in ts])) < 1e-4
    # the paper's shorthand
    assert Rainfall.constant(2.0, 0.5) == Rainfall(((0, 2.0), (0.5, 0)))
    assert Rainfall.constant(2.0, 0.5).as_constant() == (2.0, 0.5)
    assert Rainfall.constant(1.0).end == math.inf and Rainfall.constant(1.0).cumulative(3) == 3
    assert STORM.as_constant() is None


@pytest.mark.parametrize("periods, match", [
    ((), "non-empty"), (((0.5, 1.0),), "start at 0"), (((0, 1), (0, 2)), "strictly"),
    (((0, 1), (0.5, -1)), "intensity=-1"), (((0, math.nan),), "intensity=nan"),
    (((0, 1), (math.inf, 0)), "finite"), (((0, 1, 2),), "pairs")])
def test_bad_periods_are_refused(periods, match):
    with pytest.raises(ValueError, match=match):
        Rainfall(periods)


@pytest.mark.parametrize("text, row, column", [
    ("time,intensity\n0,1\n0.5,0\n0.3,1\n", 4, "time"),          # unsorted
    ("time,intensity\n0,1\n0.5,0\n0.5,1\n", 4, "time"),          # duplicate
    ("time,intensity\n0,1\n0.5,-2\n", 3, "intensity"),           # negative
    ("time,intensity\n0,1\n0.5,nan\n", 3, "intensity"),          # NaN
    ("time,intensity\n0,1\n0.5,\n", 3, "intensity"),             # missing value
    ("time,intensity\n0,1\n0.5,x\n", 3, "intensity"),            # not a number
    ("time,rate\n0,1\n", 1, "intensity"),                        # missing column
    ("time,,intensity\n0,1,1\n", 1, "column 2"),                 # unnamed column
    ("time,intensity\n", 2, "no data rows"),                     # no rows
    ("", 1, "no header"),                                        # nothing at all
    ("time,intensity\n0.1,1\n", 2, "time"),                      # first time not 0
])
def test_bad_rainfall_files_are_refused_naming_file_row_and_column(tmp_path, text, row, column):
    f = tmp_path / "storm.csv"
    f.write_text(text)
    with pytest.raises(ValueError) as err:
        read_rainfall_csv(f)
    msg = str(err.value)
    assert "storm.csv" in msg and f"row {row}" in msg and column in msg, msg


def test_rainfall_file_with_named_columns(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text("t_start,mm,comment\n0,2,first burst\n0.2,0,\n\n0.4,1.5,x\n0.6,0,dry\n")
    assert read_rainfall_csv(f, "t_start", "mm") == STORM
    with pytest.raises(ValueError, match=r"s\.csv.*row 1.*'time' is missing"):
        read_rainfall_csv(f)
    with pytest.raises(ValueError, match="cannot be read"):
        read_rainfall_csv(tmp_path / "none.csv")


# ------------------------------------------------------------------------------------------
# problems: surface = min(R, capacity), bottom capped, shorthand normalised
# ------------------------------------------------------------------------------------------
def test_problem_boundary_data_with_series_and_bounds():
    p = hydro.FractalProblem(**BASE, rain=STORM, soil=Soil(0.05, 0.55))
    assert p.rain_duration == 0.6 and p.capacity == pytest.approx(0.5) and p.bounded
    assert p.surface(0.1) == pytest.approx(0.2) and p.surface(0.3) == pytest.approx(0.4)
    assert p.surface(0.6) == pytest.approx(0.5)  # R = 0.7 capped at 0.5
    q = hydro.FractalProblem(**BASE, a=0.0, d=0.1, d_rate=1.0, soil=Soil(0.0, 0.3))
    assert q.bottom(0.1) == pytest.approx(0.2) and q.bottom(5.0) == 0.3
    # the shorthand spelled as a series is the paper's problem itself
    s = hydro.FractalProblem(**BASE, rain=Rainfall.constant(1.0, 0.5))
    assert s == hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5) and s.rain is None
    # the defaults: unbounded, clip is the identity
    d = hydro.FractalProblem(**BASE, a=1.0)
    x = np.array([-0.01, 2.0])
    assert not d.bounded and d.clip(x) is x and d.surface(3.0) == 3.0
    with pytest.raises(ParameterError) as err:
        hydro.FractalProblem(**BASE, a=1.0, rain=STORM)
    assert err.value.name == "rain"


@pytest.mark.parametrize("kw, name", [(dict(theta_r=0.4, theta_s=0.4), "theta_r"),
                                      (dict(theta_r=0.5, theta_s=0.3), "theta_r"),
                                      (dict(theta_r=-0.1), "theta_r"),
                                      (dict(theta_s=1.5), "theta_s"),
                                      (dict(theta_s=0.0), "theta_s"),
                                      (dict(theta_s=math.nan), "theta_s")])
def test_bad_soil_is_refused(kw, name):
    with pytest.raises(ParameterError) as err:
        Soil(**kw)
    assert (err.value.owner, err.value.name) == ("Soil", name)


# ------------------------------------------------------------------------------------------
# backends: the bounds hold, the series is solved
# ------------------------------------------------------------------------------------------
NUMERIC = ["abm", "fipy", "skfem", "skfem-p2"]


@pytest.mark.parametrize("method", NUMERIC)
def test_every_backend_holds_the_saturation_bound(method):
    p = hydro.FractalProblem(**BASE, rain=STORM, soil=Soil(0.05, 0.45))
    assert method in hydro.methods(p)
    sol = hydro.solve(p, 1.0, method=method, nz=20, dt=1e-3, t_eval=np.linspace(0, 1, 21))
    cap = p.capacity
    assert sol.theta.max() <= cap + 1e-12 and sol.theta.min() >= 0.0
    i = np.searchsorted(sol.t, 0.55)
    assert sol.theta[i, 0] == pytest.approx(cap)  # surface held at saturation
    assert sol.theta[-1, 1:-1].min() > 0.005  # and water got in


@pytest.mark.parametrize("method", NUMERIC)
def test_noise_never_leaves_the_bounds(method):
    noise = hydro.Noise(0.5, seed=3)
    bounded = hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5, noise=noise,
                                   soil=Soil(0.0, 0.3))
    free = hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5, noise=noise)
    kw = dict(nz=20, dt=2e-3, t_eval=np.linspace(0, 1, 51))
    th = hydro.solve(bounded, 1.0, method=method, **kw).theta
    assert th.min() >= 0.0 and th.max() <= 0.3 + 1e-12
    raw = hydro.solve(free, 1.0, method=method, **kw).theta
    assert raw.min() < -1e-3  # without the bounds this noise drives theta below 0


def test_stepper_columns_with_k_stay_within_the_bound():
    p = hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5, noise=hydro.Noise(0.3),
                             soil=Soil(0.05, 0.35))
    st = hydro.Stepper("abm", p, ncol=4, nz=20, dt=1e-3, k=np.array([0.8, 1.0, 1.2, 1.5]))
    for t in np.linspace(0.05, 1.0, 20):
        st.advance(float(t))
        assert st.theta.min() >= 0.0 and st.theta.max() <= 0.3 + 1e-12
        v = st.at_depth(np.full(4, 0.2), np.arange(4))
        assert v.min() >= 0.0 and v.max() <= 0.3 + 1e-12


def test_caputo_takes_the_series_and_the_bound():
    kw = dict(L=1.0, D=1.0, alpha=0.8, beta=2.0)
    p = hydro.FractionalProblem(**kw, rain=STORM, soil=Soil(0.0, 0.5))
    assert hydro.methods(p) == ["caputo-abm"]
    sol = hydro.solve(p, 1.0, method="caputo-abm", nz=20, dt=2e-3, t_eval=[0.1, 0.3, 0.6])
    assert sol.theta[:, 0] == pytest.approx([0.2, 0.4, 0.5])
    assert sol.theta.max() <= 0.5 + 1e-12
    # rain=None: caputo's numbers are the shorthand's (its surface is problem.surface now)
    a = hydro.solve(hydro.FractionalProblem(**kw, a=1.0, rain_duration=0.5), 0.8,
                    method="caputo-abm", nz=20, dt=2e-3, t_eval=[0.25, 0.5, 0.8])
    b = hydro.solve(hydro.FractionalProblem(**kw, rain=Rainfall.constant(1.0, 0.5)), 0.8,
                    method="caputo-abm", nz=20, dt=2e-3, t_eval=[0.25, 0.5, 0.8])
    assert np.array_equal(a.theta, b.theta)


def test_a_series_solves_like_the_analytic_constant_rain():
    # constant a = 1 written as two periods: the series path, against eq. (5)
    two = hydro.FractalProblem(**BASE, rain=Rainfall(((0.0, 1.0), (0.3, 1.0), (0.5, 0.0))))
    assert two.rain is not None and "analytic" not in hydro.methods(two)
    ref = hydro.solve(hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5), 1.0,
                      method="analytic", nz=20, t_eval=[0.25, 0.5, 1.0])
    sol = hydro.solve(two, 1.0, method="abm", nz=20, dt=1e-3, t_eval=[0.25, 0.5, 1.0])
    assert np.max(np.abs(sol.theta - ref.theta)) < 5e-3
    # the default path: a bound that is never reached changes nothing measurable
    loose = hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5, soil=Soil(0.0, 1.0))
    assert "analytic" in hydro.methods(loose)
    same = hydro.solve(loose, 1.0, method="abm", nz=20, dt=1e-3, t_eval=[0.25, 0.5, 1.0])
    base = hydro.solve(hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5), 1.0,
                       method="abm", nz=20, dt=1e-3, t_eval=[0.25, 0.5, 1.0])
    assert np.allclose(same.theta, base.theta, rtol=0, atol=1e-15)


def test_methods_and_the_analytic_reason():
    series = hydro.FractalProblem(**BASE, rain=STORM)
    assert "analytic" not in hydro.methods(series)
    assert "a t surface only" in analytic.applies(series)
    capped = hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5, soil=Soil(0.0, 0.3))
    assert "saturation" in analytic.applies(capped) and "analytic" not in hydro.methods(capped)
    fr = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.8, beta=2.0, rain=STORM)
    assert "a t surface only" in analytic.applies(fr)
    with pytest.raises(ValueError, match="a t surface only"):
        hydro.solve(series, 1.0, method="analytic")
    assert "analytic" in hydro.methods(hydro.FractalProblem(**BASE, a=1.0, rain_duration=0.5))


# ------------------------------------------------------------------------------------------
# scenes
# ------------------------------------------------------------------------------------------
HYDRO_SCENE = HYDRO


def _scene(rain: str, soil: str = "", source: str = ""):
    return loads_scene(HYDRO_SCENE + "[rain]\n" + rain + ("\n[soil]\n" + soil if soil else ""),
                       source)


def test_scene_periods_inline_and_from_a_file(tmp_path):
    s = _scene("periods = [[0.0, 2.0], [0.2, 0.0], [0.4, 1.5], [0.6, 0.0]]",
               "theta_r = 0.05\ntheta_s = 0.45")
    assert s.problem.rain == STORM and s.problem.soil == Soil(0.05, 0.45)
    r = s.resolved["rain"]
    assert r["periods"] == [[0.0, 2.0], [0.2, 0.0], [0.4, 1.5], [0.6, 0.0]]
    assert r["a"] is None and r["duration"] is None
    again = resolve(s.resolved, source=s.source)  # the resolved scene is a fixed point
    assert again.resolved == s.resolved and again.problem == s.problem
    # a file, relative to the scene file, with its own column names
    (tmp_path / "storm.csv").write_text("t,i\n0,2\n0.2,0\n0.4,1.5\n0.6,0\n")
    scene_file = tmp_path / "x.toml"
    scene_file.write_text("")
    f = _scene('file = "storm.csv"\ntime_column = "t"\nintensity_column = "i"',
               source=str(scene_file))
    assert f.problem.rain == STORM and f.resolved["rain"]["periods"] == r["periods"]
    assert f.resolved["rain"]["file"] is None
    # the defaults are the paper's: nothing new in the problem
    d = _scene("a = 1.0\nduration = 0.5")
    assert d.problem.rain is None and d.problem.soil is None
    assert d.resolved["soil"] == {"theta_r": 0.0, "theta_s": None}
    assert _scene("a = 1.0", "theta_s = inf").resolved["soil"]["theta_s"] is None


@pytest.mark.parametrize("rain, soil, match", [
    ("a = 1.0\nperiods = [[0.0, 1.0]]", "", r"^rain\.a=1\.0 is invalid: rain\.a must be left "
                                             "out when rain.periods"),
    ("duration = 1.0\nfile = 'x.csv'", "", r"^rain\.duration=1\.0 is invalid"),
    ("periods = [[0.0, 1.0]]\nfile = 'x.csv'", "", r"^rain\.file='x\.csv' is invalid"),
    ("periods = [[0.5, 1.0]]", "", r"^rain\.periods\[0\]=\[0\.5, 1\.0\] is invalid"),
    ("periods = [[0.0, 1.0], [0.0, 2.0]]", "", r"^rain\.periods\[1\]="),
    ("periods = [[0.0, -1.0]]", "", r"^rain\.periods\[0\]="),
    ("periods = [[0.0, 1.0, 2.0]]", "", r"^rain\.periods\[0\]="),
    ("periods = []", "", r"^rain\.periods=\[\] is invalid"),
    ("periods = [1.0]", "", r"^rain\.periods\[0\]=1\.0 is invalid"),
    ("file = 'missing.csv'", "", r"^rain\.file='missing\.csv' is invalid.*cannot be read"),
    ("a = 1.0", "theta_r = 0.5\ntheta_s = 0.4", r"^soil\.theta_r=0\.5 is invalid"),
    ("a = 1.0", "theta_s = 2.0", r"^soil\.theta_s=2\.0 is invalid"),
    ("a = 1.0", "theta_r = -0.1", r"^soil\.theta_r=-0\.1 is invalid"),
    ("a = 1.0", "theta_q = 0.1", r"unknown key soil\.theta_q"),
])
def test_scene_refusals_name_the_key(rain, soil, match):
    with pytest.raises(SceneError, match=match):
        _scene(rain, soil)


def test_scene_rain_file_refusal_names_row_and_column(tmp_path):
    (tmp_path / "bad.csv").write_text("time,intensity\n0,1\n0.5,-1\n")
    scene_file = tmp_path / "s.toml"
    scene_file.write_text("")
    with pytest.raises(SceneError, match=r"^rain\.file='bad\.csv' is invalid.*bad\.csv.*row 3, "
                                         r"column 'intensity'"):
        _scene("file = 'bad.csv'", source=str(scene_file))


def test_the_example_loads_with_its_storm():
    from coupling.scene.files import load_scene

    path = Path(__file__).resolve().parents[1] / "examples" / "hyetograph.toml"
    s = load_scene(str(path))
    assert s.problem.rain is not None and s.problem.bounded
    assert s.resolved["rain"]["periods"][0] == [0.0, 2.0]
