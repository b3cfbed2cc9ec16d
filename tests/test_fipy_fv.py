"""Method "fipy" (FiPy finite volumes, implicit midpoint): eq. (2) against closed forms."""

import numpy as np
import pytest
from helpers.fvfe import (
    batch_equals_single_columns,
    core_for,
    forced_problem,
    round_trip,
    stepper_equals_solve,
)

from hydro import FractalProblem, Noise, solve
from hydro.grid import make_grid


def test_invalid_options_name_the_parameter():
    p = FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)
    with pytest.raises(ValueError, match="rannacher=-1"):
        solve(p, 0.1, method="fipy", nz=4, dt=0.01, rannacher=-1)
    with pytest.raises(ValueError, match="options="):
        solve(p, 0.1, method="fipy", nz=4, dt=0.01, lumped=True)
    with pytest.raises(ValueError, match="cache=1"):
        solve(p, 0.1, method="fipy", nz=4, dt=0.01, cache=1)


@pytest.mark.parametrize("D", [1e-3, 1e3])
def test_maximum_principle_and_finite_with_huge_steps(D):
    nz = 2
    h = 1.0 / nz
    dt = 100 * h * h / (2 * D)  # 100 x the explicit (FTCS) stability limit
    p = FractalProblem(L=1.0, D=D, alpha=1.0, beta=2.0, a=1.0, d=0.5, rain_duration=3 * dt)
    t_end = 12 * dt
    s = solve(p, t_end, method="fipy", nz=nz, dt=dt, t_eval=np.linspace(0, t_end, 13))
    assert np.all(np.isfinite(s.theta))
    bound = np.array([p.theta_max(t) for t in s.t])[:, None]
    tol = 1e-4 * p.theta_max(t_end)
    assert s.theta.min() > -tol
    assert (s.theta - bound).max() < tol


def test_rannacher_start_is_what_keeps_large_steps_monotone():
    # without the backward-Euler start the midpoint rule flips the stiff modes excited by
    # theta(L, 0) = d against theta(z, 0) = 0 instead of damping them (amplification -> -1)
    p = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.0, d=1.0)
    kw = dict(nz=10, dt=0.5, t_eval=[0.5, 1.0])
    plain = solve(p, 1.0, method="fipy", rannacher=0, **kw)
    damped = solve(p, 1.0, method="fipy", **kw)
    assert plain.theta.max() > 1.1  # overshoots the bottom value d = 1
    assert damped.theta.min() > -1e-4 and damped.theta.max() < 1 + 1e-4


def test_cached_system_reproduces_plain_fipy_solves():
    # cache=True reuses FiPy's assembled matrix/RHS; cache=False calls eq.solve every step
    p = forced_problem(rain_duration=0.07)
    kw = dict(nz=12, dt=0.01, t_eval=[0.05, 0.07, 0.1, 0.15])
    fast = solve(p, 0.15, method="fipy", **kw)
    plain = solve(p, 0.15, method="fipy", cache=False, **kw)
    assert np.abs(fast.theta - plain.theta).max() < 1e-12 * np.abs(plain.theta).max()


# --- the stepper core (hydro.stepper contract) ------------------------------------------------
def _nodes(problem, t_end=0.6, dt=0.01):
    return make_grid(problem, t_end, 8, dt).tstar  # alpha < 1: step sizes differ in the last bits


@pytest.mark.parametrize("rain, split", [
    (0.45, 30),  # checkpoint while raining, rain end after it
    (0.2, 30),  # checkpoint after the rain (surface constraint released)
    (0.29, 30),  # checkpoint inside the Rannacher start after the rain
    (0.45, 1),  # checkpoint inside the Rannacher start at t = 0
])
def test_state_round_trip_is_bit_identical(rain, split):
    p = forced_problem(rain_duration=rain)
    noises = [p.noise.for_column(i) for i in range(3)]
    round_trip("fipy", p, _nodes(p), split, nz=8, noises=noises)
    round_trip("fipy", forced_problem(rain_duration=rain, noise=None), _nodes(p), split, nz=8)


@pytest.mark.parametrize("rain, split", [(0.3, 10), (0.1, 8)])  # rain end after / before
def test_state_round_trip_of_plain_fipy_solves(rain, split):
    # cache=False: FiPy's variables and equation are rebuilt (constraint released after rain)
    p = forced_problem(rain_duration=rain)
    nodes = _nodes(p, t_end=0.4, dt=0.02)
    assert (nodes[split] < rain ** p.alpha) == (rain == 0.3)
    round_trip("fipy", p, nodes, split, nz=6, noises=[p.noise, p.noise.for_column(1)],
               cache=False)


def test_restored_core_rebuilds_its_systems_with_the_recorded_step():
    # steps equal to 14 decimals share one system, built with the first of them; a restored
    # core must build it with that step, not with the next one it sees
    p = forced_problem(alpha=1.0, rain_duration=10.0)
    h1, h2 = 0.01, 0.01 * (1 + 1e-15)
    nodes = np.concatenate([[0.0], np.arange(1, 6) * h1, 5 * h1 + np.arange(1, 6) * h2])
    assert round(h1, 14) == round(h2, 14) and h1 != h2
    round_trip("fipy", p, nodes, 5, nz=8, noises=[p.noise])


def test_load_state_refuses_a_wrong_shape():
    p = forced_problem()
    core = core_for("fipy", p, 8, [p.noise, p.noise.for_column(1)])
    s = core.state()
    s["cells"] = s["cells"][:-1]
    with pytest.raises(ValueError, match="cells shape"):
        core.load_state(s)


@pytest.mark.parametrize("cache", [True, False])
def test_batched_columns_equal_single_column_cores(cache):
    # own noise per column, one of another number of modes and one without forcing
    p = forced_problem(rain_duration=0.25)
    noises = [p.noise.for_column(0), Noise(1.0, seed=9, modes=3), Noise(0.0),
              p.noise.for_column(3)]
    nodes = _nodes(p, t_end=0.4, dt=0.02) if not cache else _nodes(p)
    batch_equals_single_columns("fipy", p, nodes, noises, nz=8, cache=cache)


def test_stepper_at_exchange_times_equals_solve():
    stepper_equals_solve("fipy", nz=10)
    stepper_equals_solve("fipy", nz=10, rannacher=1)


def test_stats_count_the_steps_of_each_kind():
    # Rannacher: 2 steps of two BE halves at the start and after the rain, midpoint otherwise
    p = forced_problem(alpha=1.0, rain_duration=0.1)
    s = solve(p, 0.3, method="fipy", nz=8, dt=0.01, t_eval=[0.3])
    assert s.stats["be_half_steps"] == 2 * 2 * 2
    assert s.stats["midpoint_steps"] == 30 - 4
    assert s.stats["cached_systems"] == 2  # one half-step size, two boundary sets
