"""Method "skfem" (P1 finite elements, Crank-Nicolson): eq. (2) against closed forms and peers."""

import numpy as np
import pytest
from _fvfe import forced_problem

from hydro import FractalProblem, PowerLaw, solve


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
