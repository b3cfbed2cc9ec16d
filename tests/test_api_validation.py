"""The public API refuses bad arguments with a ValueError naming the argument and its value.

Each refusal here was accepted (or failed deep inside NumPy / a backend) before; the valid
neighbours of each refused call still give physically right numbers.
"""

import math
import time

import numpy as np
import pytest
from helpers.limits import HANG_S

import hydro
from hydro import analytic

BASE = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)


def _fractal(**changes):
    kw = dict(BASE)
    kw.update(changes)
    return hydro.FractalProblem(**kw)


# --------------------------------------------------------------------------- booleans
@pytest.mark.parametrize("name", ["L", "D", "alpha", "beta", "a", "d", "d_rate", "rain_duration"])
@pytest.mark.parametrize("flag", [True, np.True_])
def test_problem_refuses_booleans(name, flag):
    kw = dict(BASE)
    kw[name] = flag
    with pytest.raises(ValueError, match=rf"^{name}=(np\.)?True_? is invalid: {name} must be"):
        hydro.FractalProblem(**kw)
    if name != "D":
        kw["beta"] = 2.0 if name != "beta" else flag
        with pytest.raises(ValueError, match=rf"^{name}=(np\.)?True_? is invalid"):
            hydro.FractionalProblem(**kw)


@pytest.mark.parametrize("kwargs, name", [
    (dict(D0=True, gamma=0.5), "D0"), (dict(D0=1.0, gamma=True), "gamma"),
])
def test_power_law_refuses_booleans(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}=True is invalid"):
        hydro.PowerLaw(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    (dict(amplitude=True), "amplitude"), (dict(amplitude=0.1, seed=True), "seed"),
    (dict(amplitude=0.1, modes=True), "modes"), (dict(amplitude=0.1, frequency=True), "frequency"),
    (dict(amplitude=0.1, modes=2.0), "modes"), (dict(amplitude=0.1, seed=-1), "seed"),
    (dict(amplitude=0.1, seed=1.5), "seed"),
])
def test_noise_refuses_non_integers_and_booleans(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}=\S+ is invalid: {name} must be"):
        hydro.Noise(**kwargs)


def test_noise_field_must_be_a_noise():
    with pytest.raises(ValueError, match=r"^noise=0.1 is invalid: noise must be a Noise"):
        _fractal(noise=0.1)


def test_valid_numpy_scalars_still_accepted():
    p = hydro.FractalProblem(L=np.float64(1.0), D=np.int64(1), alpha=1.0, beta=2.0, a=1.0,
                             noise=hydro.Noise(0.01, seed=np.int64(3), modes=np.int32(4)))
    assert p.L == 1.0 and p.noise.modes == 4


# --------------------------------------------------------------------------- solve()
ALL = ["abm", "fipy", "skfem", "analytic"]


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("t_eval", [[math.nan], [], [0.5, math.inf], [0.5, 0.2], [-0.1],
                                    [1.5], [[0.5]], ["a"], [0.5, True], None])
def test_solve_refuses_bad_t_eval(method, t_eval):
    p = _fractal()
    if t_eval is None:
        t_eval = np.array([True])
    with pytest.raises(ValueError, match=r"^t_eval=.* is invalid: t_eval must be a non-empty"):
        hydro.solve(p, 1.0, method=method, nz=10, dt=0.1, t_eval=t_eval)


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=1e300), "dt"), (dict(dt=1.5), "dt"), (dict(dt=math.nan), "dt"),
    (dict(dt=math.inf), "dt"), (dict(dt=-1.0), "dt"), (dict(dt=True), "dt"),
    (dict(dt=1e-300), "dt"), (dict(nz=True), "nz"), (dict(nz=10.0), "nz"),
    (dict(t_end=True), "t_end"), (dict(t_end=math.nan), "t_end"), (dict(t_end=-1.0), "t_end"),
    (dict(t_end=1e300, dt=1e-300), "dt"),
])
def test_solve_refuses_bad_grid_arguments(method, kwargs, name):
    kw = dict(t_end=1.0, nz=10, dt=0.1)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name}=\S+ is invalid: {name} must be"):
        hydro.solve(_fractal(), kw.pop("t_end"), method=method, **kw)


def test_dt_equal_to_t_end_is_still_one_step():
    p = _fractal(D=1.0, a=1.0, d=0.2)
    for method in ("abm", "fipy", "skfem"):
        s = hydro.solve(p, 1.0, method=method, nz=8, dt=1.0)
        assert s.stats["steps"] == 1
        assert list(s.t) == [0.0, 1.0]
        assert s.theta[-1, 0] == pytest.approx(1.0) and s.theta[-1, -1] == pytest.approx(0.2)


def test_valid_solve_matches_the_analytic_series():
    p = _fractal(D=0.5, a=0.5, d=0.1, d_rate=0.05)
    te = [0.25, 0.5]
    ref = hydro.solve(p, 0.5, method="analytic", nz=20, t_eval=te)
    abm = hydro.solve(p, 0.5, method="abm", nz=20, dt=1e-3, t_eval=te)
    assert np.abs(abm.theta - ref.theta).max() < 2e-3
    # boundary data are exact
    assert np.allclose(ref.theta[:, 0], 0.5 * np.array(te), atol=1e-12)
    assert np.allclose(ref.theta[:, -1], 0.1 + 0.05 * np.array(te), atol=1e-12)


# --------------------------------------------------------------------------- analytic extremes
def test_analytic_refuses_extremes_up_front_and_names_terms_limit_and_backend():
    p = _fractal(D=1e-6, alpha=0.05, a=0.04, d_rate=0.01)
    assert "analytic" not in hydro.methods(p)
    assert hydro.methods(p) == ["abm", "fipy", "skfem", "skfem-p2"]
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"method='analytic'.*needs \d+ terms at t=.*"
                                         r"N_MAX=200000.*method='abm'"):
        hydro.solve(p, 10.0, method="analytic", nz=50, dt=1e-2)
    assert time.perf_counter() - t0 < HANG_S  # a formula, not a sum (it ran > 60 s before)
    with pytest.raises(ValueError, match=r"^t=1.0 is invalid.*needs \d+ terms"):
        analytic.theta(p, np.array([0.5]), 1.0)


def test_analytic_refuses_too_much_work_over_many_outputs():
    # 172835 terms at t = 0.01 (below N_MAX, ~1 s at 101 outputs), but 2000 output times
    p = _fractal(D=1e-8, a=0.04)
    with pytest.raises(ValueError, match=r"term evaluations over 2000 output times.*"
                                         r"WORK_MAX=4000000.*method='abm'"):
        hydro.solve(p, 1.0, method="analytic", nz=20, t_eval=np.linspace(0.01, 1.0, 2000))
    assert "analytic" in hydro.methods(p, 1.0, t_eval=[0.5, 1.0])
    assert "analytic" not in hydro.methods(p, 1.0, t_eval=np.linspace(0.01, 1.0, 2000))


@pytest.mark.parametrize("alpha, D, d, d_rate, rain", [
    (1.0, 1e-6, 0.0, 0.0, math.inf), (0.75, 0.05, 0.0, 0.01, 0.3), (0.5, 0.01, 0.0, 0.0, 0.5),
    (1.0, 1e-3, 0.01, 0.01, 0.5), (0.2, 0.01, 0.0, 0.0, 0.5),
])
def test_analytic_term_estimate_bounds_the_sum(alpha, D, d, d_rate, rain, caplog):
    p = _fractal(D=D, alpha=alpha, a=0.04, d=d, d_rate=d_rate, rain_duration=rain)
    assert "analytic" in hydro.methods(p, 1.0)
    with caplog.at_level("WARNING", logger="hydro.analytic"):
        s = hydro.solve(p, 1.0, method="analytic", nz=40)
    assert "truncated" not in caplog.text
    est = analytic.series_cost(p, s.t)["terms_max"]
    assert s.stats["terms_max"] <= est <= 1.05 * s.stats["terms_max"]
    # the series is the solution: boundary data exact, and within the maximum principle
    assert np.allclose(s.theta[:, -1], d + d_rate * s.t, rtol=0, atol=1e-10)
    assert s.theta.min() >= -1e-10  # round-off of g + q + series, q ~ L^2 / D
    assert s.theta.max() <= max(0.04 * min(1.0, rain), d + d_rate) + 1e-10


# --------------------------------------------------------------------------- dem
import dem  # noqa: E402
from dem.config import DEMConfig  # noqa: E402


@pytest.mark.parametrize("kwargs, name", [
    (dict(k1="1"), "k1"), (dict(k1=None), "k1"), (dict(slope_deg=True), "slope_deg"),
    (dict(g=np.True_), "g"), (dict(skin="0.2"), "skin"), (dict(container_length="3"),
                                                         "container_length"),
    (dict(container_width=True), "container_width"), (dict(diameter=[1.0]), "diameter"),
    (dict(max_neighbours=48.0), "max_neighbours"), (dict(max_neighbours=True), "max_neighbours"),
    (dict(force=1), "force"), (dict(force=["eq10"]), "force"), (dict(gravity=1), "gravity"),
    (dict(open_front="yes"), "open_front"), (dict(terrain="dem.asc"), "terrain"),
    (dict(terrain=np.zeros((3, 3))), "terrain"),
])
def test_demconfig_refuses_wrong_types_with_valueerror(kwargs, name):
    with pytest.raises(ValueError, match=rf"^DEMConfig\.{name}="):
        DEMConfig(**kwargs)


def test_demconfig_names_a_non_number():
    with pytest.raises(ValueError, match=r"^DEMConfig\.k1='1' is outside the valid range "
                                         r"\[0\.0, inf\): k1 must be a number"):
        DEMConfig(k1="1")


def test_demconfig_every_field_type_is_checked():
    from dataclasses import fields

    assert {f.type for f in fields(DEMConfig)} <= {"float", "int", "bool", "str", "float | None",
                                                   "HeightField | None"}


def _pair(gap=1.0, **kw):
    x = np.array([[2.0, 2.0, 2.0], [2.0 + gap, 2.0, 2.0]])
    return dem.Simulation(x, np.full(2, 0.5), np.full(2, 0.007), DEMConfig(**kw), dt=1e-3)


@pytest.mark.parametrize("dt", [True, np.True_, 1e300, 1e4, math.nan, math.inf, 0.0, -1e-3, "1"])
def test_simulation_refuses_bad_dt(dt):
    x = np.array([[2.0, 2.0, 2.0]])
    with pytest.raises(ValueError, match=r"^dt=\S+ is outside the valid range \(0, 1000\]"):
        dem.Simulation(x, np.full(1, 0.5), np.full(1, 0.007), DEMConfig(), dt=dt)


def test_simulation_refuses_boolean_seed_and_step_count():
    x = np.array([[2.0, 2.0, 2.0]])
    with pytest.raises(ValueError, match=r"^seed=True is outside the valid range"):
        dem.Simulation(x, np.full(1, 0.5), np.full(1, 0.007), seed=True)
    sim = _pair()
    for n in (True, np.True_, -1, 1.0):
        with pytest.raises(ValueError, match=r"^n=\S+ is outside the valid range \[0, inf\)"):
            sim.step(n)
    assert sim.steps == 0


@pytest.mark.parametrize("force", ["eq10", "eq11"])
@pytest.mark.parametrize("gap", [0.0, 1e-4, 9.9e-4])
def test_simulation_refuses_coincident_particles(force, gap):
    x = np.array([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0], [5.0, 1.0, 1.0], [3.0 + gap, 3.0, 3.0]])
    with pytest.raises(ValueError, match=r"^positions\[1\] and positions\[3\] are (\S+) "
                                         r"apart, outside the valid range \[0.001, inf\)") as err:
        dem.Simulation(x, np.full(4, 0.5), np.full(4, 0.007), DEMConfig(force=force))
    assert float(str(err.value).split(" are ")[1].split()[0]) == pytest.approx(gap, abs=1e-15)


def test_close_but_not_coincident_pair_is_accepted_and_repels():
    sim = _pair(gap=2e-3, gravity=False, base=False, walls=False, triggering=False,
                friction=False)
    sim.step(10)
    x = sim.positions
    assert np.isfinite(x).all()
    assert x[1, 0] - x[0, 0] > 2e-3  # the repulsive branch of eq. (10) pushes them apart
    assert np.allclose(x[:, 1:], 2.0)  # along the line of centres only


def test_load_state_validates_every_array_and_counter():
    sim = _pair(gravity=True)
    sim.step(5)
    good = sim.state()
    n = 2
    bad_states = {
        "positions": np.full((n, 3), np.nan), "velocities": np.full((n, 3), np.inf),
        "accelerations": np.zeros((n, 2)), "reference_positions": np.full((n, 3), np.nan),
        "radii": np.array([0.5, -0.5]), "masses": np.array([0.007, np.nan]),
        "theta": np.array([-0.1, 0.0]), "depth": np.array([np.nan, 0.0]),
        "rn1": np.array([0.5, 2.0]), "theta_rate": np.array([np.nan, 0.0]),
        "trigger_times": np.array([np.nan, np.inf]), "mobile": np.array([0, 3]),
        "steps": -1, "theta_step": -2, "theta_until": -5, "rebuild_pending": 7,
    }
    for key, value in bad_states.items():
        state = dict(good)
        state[key] = value
        with pytest.raises(ValueError, match=rf"state\[{key!r}\]"):
            sim.load_state(state)
    for value in (True, 2.0, np.array(-3)):
        with pytest.raises(ValueError, match=r"state\['steps'\]"):
            sim.load_state(dict(good, steps=value))
    missing = dict(good)
    del missing["rn1"]
    with pytest.raises(ValueError, match=r"state is missing \['rn1'\]"):
        sim.load_state(missing)
    # a refused state changed nothing; a valid one (also as 0-d arrays, as from a checkpoint
    # file) continues exactly like the simulation it came from
    assert sim.steps == 5
    ref = _pair(gravity=True)
    ref.step(5)
    sim.load_state({k: np.asarray(v) for k, v in good.items()})
    sim.step(20)
    ref.step(20)
    assert np.array_equal(sim.positions, ref.positions)
    assert np.array_equal(sim.velocities, ref.velocities)
