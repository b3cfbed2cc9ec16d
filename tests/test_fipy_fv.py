"""Method "fipy" (FiPy finite volumes, implicit midpoint): eq. (2) against closed forms."""

import numpy as np
import pytest
from _fvfe import forced_problem

from hydro import FractalProblem, solve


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
