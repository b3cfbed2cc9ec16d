"""Method "skfem" (P1 finite elements, Crank-Nicolson): eq. (2) against closed forms and peers."""

import numpy as np
import pytest
from helpers.fvfe import (
    batch_equals_single_columns,
    core_for,
    forced_problem,
    round_trip,
    stepper_equals_solve,
)

from hydro import FractalProblem, Noise, PowerLaw, solve
from hydro.grid import make_grid
from hydro.skfem_fe import NoiseColumns


def test_invalid_options_name_the_parameter():
    p = FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)
    with pytest.raises(ValueError, match="rannacher=-1"):
        solve(p, 0.1, method="skfem", nz=4, dt=0.01, rannacher=-1)
    with pytest.raises(ValueError, match="lumped='yes'"):
        solve(p, 0.1, method="skfem", nz=4, dt=0.01, lumped="yes")


def test_identical_to_fipy_for_constant_D():
    # For constant D and data linear in t*, the cell-centred FV scheme with node values = face
    # averages and the lumped P1 scheme satisfy the same three-point recursion (the averages of
    # neighbouring cells obey the node stencil, the Dirichlet face included), and the implicit
    # midpoint rule with mid-step data equals CN with averaged data: the outputs must coincide.
    p = FractalProblem(L=2.0, D=3.0, alpha=1.0, beta=2.5, a=1.0, d=0.4, d_rate=0.5)
    kw = dict(nz=12, dt=0.01, t_eval=[0.02, 0.1, 0.3])
    fe = solve(p, 0.3, method="skfem", lumped=True, **kw)
    fv = solve(p, 0.3, method="fipy", **kw)
    assert np.abs(fe.theta - fv.theta).max() < 1e-11 * p.theta_max(0.3)


def test_agrees_with_fipy_for_power_law_D_and_noise():
    # no closed form here: the two independent discretisations must converge to each other
    p = forced_problem(D=PowerLaw(2.0, 1.5))
    kw = dict(dt=4e-3, t_eval=[0.05, 0.1, 0.2])
    diffs = []
    for nz in (16, 32):
        fe = solve(p, 0.2, method="skfem", nz=nz, **kw)
        fv = solve(p, 0.2, method="fipy", nz=nz, **kw)
        diffs.append(np.abs(fe.theta - fv.theta).max())
    scale = np.abs(fe.theta).max()
    assert diffs[1] < 2e-3 * scale
    assert diffs[0] / diffs[1] > 3.0  # the gap closes at the second-order rate


@pytest.mark.parametrize("D", [1e-3, 1e3])
@pytest.mark.parametrize("lumped", [False, True])
def test_maximum_principle_and_finite_with_huge_steps(D, lumped):
    nz = 2
    h = 1.0 / nz
    dt = 100 * h * h / (2 * D)  # 100 x the explicit (FTCS) stability limit
    p = FractalProblem(L=1.0, D=D, alpha=1.0, beta=2.0, a=1.0, d=0.5, rain_duration=3 * dt)
    t_end = 12 * dt
    s = solve(p, t_end, method="skfem", nz=nz, dt=dt, t_eval=np.linspace(0, t_end, 13),
              lumped=lumped)
    assert np.all(np.isfinite(s.theta))
    bound = np.array([p.theta_max(t) for t in s.t])[:, None]
    tol = 1e-4 * p.theta_max(t_end)
    assert s.theta.min() > -tol
    assert (s.theta - bound).max() < tol


@pytest.mark.parametrize("dt_factor", [0.01, 1.0, 100.0])
def test_lumped_mass_keeps_the_maximum_principle_for_small_steps_too(dt_factor):
    nz, D = 10, 1.0
    dt = dt_factor * (1.0 / nz) ** 2 / (2 * D)
    p = FractalProblem(L=1.0, D=D, alpha=1.0, beta=2.0, a=1.0, d=0.5, rain_duration=3 * dt)
    t_end = 12 * dt
    s = solve(p, t_end, method="skfem", nz=nz, dt=dt, t_eval=np.linspace(0, t_end, 13),
              lumped=True)
    bound = np.array([p.theta_max(t) for t in s.t])[:, None]
    assert s.theta.min() > -1e-12
    assert (s.theta - bound).max() < 1e-4 * p.theta_max(t_end)



def test_rannacher_start_is_what_keeps_large_steps_monotone():
    # CN flips the stiff modes of theta(L, 0) = d against theta(z, 0) = 0 (amplification -> -1);
    # the backward-Euler half steps at the start damp them
    p = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.0, d=1.0)
    kw = dict(nz=10, dt=0.5, t_eval=[0.5, 1.0], lumped=True)
    plain = solve(p, 1.0, method="skfem", rannacher=0, **kw)
    damped = solve(p, 1.0, method="skfem", **kw)
    assert plain.theta.max() > 1.1  # overshoots the bottom value d = 1
    assert damped.theta.min() > -1e-4 and damped.theta.max() < 1 + 1e-4


# --- the stepper core (hydro.stepper contract) ------------------------------------------------
def _nodes(problem, t_end=0.6, dt=0.01):
    return make_grid(problem, t_end, 8, dt).tstar  # alpha < 1: step sizes differ in the last bits


@pytest.mark.parametrize("rain, split", [
    (0.45, 30),  # checkpoint while raining, rain end after it
    (0.2, 30),  # checkpoint after the rain (surface released)
    (0.29, 30),  # checkpoint inside the Rannacher start after the rain
    (0.45, 1),  # checkpoint inside the Rannacher start at t = 0
])
@pytest.mark.parametrize("lumped", [True, False])
def test_state_round_trip_is_bit_identical(rain, split, lumped):
    p = forced_problem(rain_duration=rain)
    noises = [p.noise.for_column(i) for i in range(3)]
    round_trip("skfem", p, _nodes(p), split, nz=10, noises=noises, lumped=lumped)
    round_trip("skfem", forced_problem(rain_duration=rain, noise=None), _nodes(p), split, nz=10,
               lumped=lumped)


def test_restored_core_rebuilds_its_systems_with_the_recorded_step():
    # steps equal to 14 decimals share one factorisation, built with the first of them; a
    # restored core must build it with that step, not with the next one it sees
    p = forced_problem(alpha=1.0, rain_duration=10.0)
    h1, h2 = 0.01, 0.01 * (1 + 1e-15)
    nodes = np.concatenate([[0.0], np.arange(1, 6) * h1, 5 * h1 + np.arange(1, 6) * h2])
    assert round(h1, 14) == round(h2, 14) and h1 != h2
    round_trip("skfem", p, nodes, 5, nz=8, noises=[p.noise])


def test_load_state_refuses_a_wrong_shape():
    p = forced_problem()
    core = core_for("skfem", p, 8, [p.noise, p.noise.for_column(1)])
    s = core.state()
    s["theta"] = s["theta"][:, :1]
    with pytest.raises(ValueError, match="theta shape"):
        core.load_state(s)


def test_batched_columns_equal_single_column_cores():
    # own noise per column, one of another number of modes and one without forcing
    p = forced_problem(rain_duration=0.25)
    noises = [p.noise.for_column(0), Noise(1.0, seed=9, modes=3), Noise(0.0),
              p.noise.for_column(3)]
    for lumped in (True, False):
        batch_equals_single_columns("skfem", p, _nodes(p), noises, nz=10, lumped=lumped)


def test_noise_columns_are_each_noise_exactly():
    z = np.linspace(0.0, 2.0, 37) ** 1.3
    noises = [Noise(2.0, seed=3), Noise(0.5, seed=1, modes=3), Noise(0.0, seed=2),
              Noise(1.0, seed=5, modes=3, frequency=4.0)]
    bank = NoiseColumns(noises, z, 2.0)
    for t in (0.0, 0.31, 7.5):
        out = bank(t)
        assert out.shape == (z.size, len(noises))
        for i, n in enumerate(noises):
            np.testing.assert_array_equal(out[:, i], n(z, t, 2.0))


def test_stepper_at_exchange_times_equals_solve():
    stepper_equals_solve("skfem", nz=12)
    stepper_equals_solve("skfem", nz=12, lumped=False, rannacher=1)


def test_stats_count_the_steps_of_each_kind():
    # Rannacher: 2 steps of two BE halves at the start and after the rain, CN otherwise
    p = forced_problem(alpha=1.0, rain_duration=0.1)
    s = solve(p, 0.3, method="skfem", nz=8, dt=0.01, t_eval=[0.3])
    assert s.stats["be_half_steps"] == 2 * 2 * 2
    assert s.stats["cn_steps"] == 30 - 4
    assert s.stats["factorizations"] == 2  # one step size, two boundary sets
