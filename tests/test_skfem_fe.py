"""Method "skfem" (P1 finite elements, Crank-Nicolson): eq. (2) against closed forms and peers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydro import FractalProblem, FractionalProblem, Noise, PowerLaw, solve
from hydro.grid import make_grid
from hydro.solve import _backend

METHOD = "skfem"
OPTIONS = {"lumped": True}  # the consistent mass undershoots for small steps


def series_reference(z, t, *, L, D, alpha, beta, a, d=0.0, d_rate=0.0, modes=2000):
    """theta(z, t) of eq. (2)-(4) for constant D while raining, with p = 1/alpha an integer.

    In xi = z*/L* the lift g = a t (1 - xi) + (d + d_rate t) xi leaves w = theta - g with
    w_t* = D w_z*z* - g_t*, w = 0 on both ends, w(0) = -d xi; mode n of sin(n pi xi) obeys
    w_n' = -lam_n w_n - 2 (a + (-1)^(n+1) d_rate) p t*^(p-1) / (n pi), so
    w_n(T) = w_n(0) e^{-lam T} - f_n p int_0^T e^{-lam u} (T - u)^(p-1) du; the integral is
    summed exactly by repeated integration by parts (p integer).
    """
    p = round(1 / alpha)
    assert abs(p - 1 / alpha) < 1e-12
    Ls = L ** (beta / 2)
    xi = np.asarray(z, float) ** (beta / 2) / Ls
    T = t**alpha
    n = np.arange(1, modes + 1)
    lam = D * (n * np.pi / Ls) ** 2
    k = p - 1
    integral = np.zeros_like(lam)
    for j in range(k + 1):
        q0 = (-1) ** j * math.factorial(k) / math.factorial(k - j) * T ** (k - j)
        qT = (-1) ** k * math.factorial(k) if j == k else 0.0
        integral += (q0 - np.exp(-lam * T) * qT) / lam ** (j + 1)
    sgn = (-1.0) ** (n + 1)
    w = -2 * d * sgn / (n * np.pi) * np.exp(-lam * T) \
        - 2 * (a + sgn * d_rate) / (n * np.pi) * p * integral
    return a * t * (1 - xi) + (d + d_rate * t) * xi + np.sin(np.pi * np.outer(xi, n)) @ w


def _has_analytic() -> bool:
    try:
        mod = _backend("analytic")
    except Exception:  # (another engineer's module, possibly mid-edit)
        return False
    return hasattr(mod, "run") and hasattr(mod, "applies")


def _order(ns, errs):
    return -np.polyfit(np.log(ns), np.log(errs), 1)[0]


def test_applies_only_to_the_fractal_problem():
    be = _backend("skfem")
    assert be.applies(FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)) is None
    frac = FractionalProblem(L=1, D=1, alpha=1, beta=2, a=1)
    assert "fractal" in be.applies(frac)
    with pytest.raises(ValueError, match="problem="):
        be.run(frac, make_grid(frac, 0.1, 4, 0.01))


def test_invalid_options_name_the_parameter():
    p = FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)
    with pytest.raises(ValueError, match="rannacher=-1"):
        solve(p, 0.1, method="skfem", nz=4, dt=0.01, rannacher=-1)
    with pytest.raises(ValueError, match="lumped='yes'"):
        solve(p, 0.1, method="skfem", nz=4, dt=0.01, lumped="yes")


@pytest.mark.parametrize("alpha,beta,L,d,d_rate", [
    (1.0, 2.0, 1.0, 0.5, 0.0),  # classical heat equation, groundwater at the bottom
    (0.5, 2.0, 1.0, 0.0, 1.0),  # sub-diffusive, rising bottom d_rate t
    (1.0, 2.5, 2.0, 0.3, 0.5),  # fractal Laplacian (Fig. 3 beta), both bottom terms
])
def test_matches_fourier_series(alpha, beta, L, d, d_rate):
    p = FractalProblem(L=L, D=1.0, alpha=alpha, beta=beta, a=1.0, d=d, d_rate=d_rate)
    t_eval = [0.05, 0.2]
    for lumped in (False, True):
        errs = []
        for nz in (20, 40):
            s = solve(p, 0.2, method="skfem", nz=nz, dt=2e-3, t_eval=t_eval, lumped=lumped)
            ref = np.array([series_reference(s.z, t, L=L, D=1.0, alpha=alpha, beta=beta,
                                             a=1.0, d=d, d_rate=d_rate) for t in t_eval])
            errs.append(np.abs(s.theta - ref).max())
        assert errs[1] < 3e-3 * p.theta_max(0.2)
        assert errs[0] / errs[1] > 3.0  # second order in space


@pytest.mark.skipif(not _has_analytic(), reason="hydro.analytic not available")
@pytest.mark.parametrize("alpha,beta,d,d_rate", [
    (1.0, 2.0, 0.5, 0.0), (0.75, 2.0, 0.5, 0.0), (0.5, 2.0, 0.5, 0.0), (1 / 3, 2.0, 0.5, 0.0),
    (1.0, 1.6, 0.5, 0.0), (1.0, 1.6, 0.0, 1.0), (1.0, 2.5, 0.5, 0.0), (1.0, 2.5, 0.0, 1.0),
])
def test_fig2_fig3_cases_match_analytic(alpha, beta, d, d_rate):
    p = FractalProblem(L=1.0, D=1.0, alpha=alpha, beta=beta, a=1.0, d=d, d_rate=d_rate)
    kw = dict(nz=40, dt=2e-3, t_eval=[0.05, 0.2])
    s = solve(p, 0.2, method="skfem", **kw)
    ref = solve(p, 0.2, method="analytic", **kw)
    assert np.abs(s.theta - ref.theta).max() < 2e-3 * p.theta_max(0.2)


@pytest.mark.skipif(not _has_analytic(), reason="hydro.analytic not available")
def test_after_the_rain_matches_analytic_and_converges():
    # no-flux surface after the rain (docs/model.md); alpha < 1, beta != 2, rising bottom
    p = FractalProblem(L=1.0, D=1.0, alpha=0.75, beta=2.5, a=1.0, d=0.2, d_rate=0.3,
                       rain_duration=0.13)
    errs = []
    for nz in (20, 40):
        kw = dict(nz=nz, dt=0.001, t_eval=[0.13, 0.2, 0.3])
        s = solve(p, 0.3, method="skfem", **kw)
        ref = solve(p, 0.3, method="analytic", **kw)
        errs.append(np.abs(s.theta - ref.theta).max())
    assert errs[1] < 2e-3 * p.theta_max(0.3)
    assert errs[0] / errs[1] > 3.0


def test_steady_state_is_linear_in_zstar_even_for_power_law_D():
    # a = 0, d > 0: theta -> d z*/L* for any D(z) > 0 (theta_z*z* = 0 in the steady state)
    p = FractalProblem(L=2.0, D=PowerLaw(0.5, 1.2), alpha=1.0, beta=2.5, a=0.0, d=0.7)
    s = solve(p, 200.0, method="skfem", nz=16, dt=1.0, t_eval=[200.0])
    exact = 0.7 * s.z ** 1.25 / 2.0 ** 1.25
    assert np.abs(s.theta[-1] - exact).max() < 1e-8


def test_after_the_rain_the_column_drains_to_the_bottom_value():
    # no-flux surface + Dirichlet bottom: the only steady state is theta = d everywhere
    p = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=2.0, d=0.2, rain_duration=0.1)
    s = solve(p, 40.0, method="skfem", nz=20, dt=0.05, t_eval=[0.1, 40.0])
    assert s.theta[0].max() > 0.19  # it did rain
    assert np.abs(s.theta[-1] - 0.2).max() < 1e-8


def _forced_problem(**kw):
    base = dict(L=1.0, D=PowerLaw(1.0, 0.5), alpha=0.75, beta=2.5, a=1.0, d=0.2, d_rate=0.5,
                noise=Noise(2.0, seed=3), rain_duration=0.1)
    base.update(kw)
    return FractalProblem(**base)


@pytest.mark.parametrize("lumped", [False, True])
def test_spatial_order_two_with_power_law_D_and_noise(lumped):
    p = _forced_problem()
    kw = dict(dt=2e-3, t_eval=[0.05, 0.1, 0.2], lumped=lumped)
    ref = solve(p, 0.2, method="skfem", nz=256, **kw)
    ns = np.array([8, 16, 32, 64])
    errs = [np.abs(solve(p, 0.2, method="skfem", nz=int(n), **kw).theta
                   - ref.theta[:, ::256 // n]).max() for n in ns]
    assert 1.8 < _order(ns, errs) < 2.3


def test_time_order_two_across_the_rain_end():
    p = _forced_problem(alpha=0.5, beta=2.0, rain_duration=0.13)
    kw = dict(nz=20, t_eval=[0.1, 0.2, 0.3])
    ref = solve(p, 0.3, method="skfem", dt=0.3 / 1280, **kw)
    ns = np.array([10, 20, 40, 80])
    errs = [np.abs(solve(p, 0.3, method="skfem", dt=0.3 / n, **kw).theta - ref.theta).max()
            for n in ns]
    assert 1.7 < _order(ns, errs) < 2.5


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
    p = _forced_problem(D=PowerLaw(2.0, 1.5))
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

@st.composite
def _dry_problems(draw):
    """Random deterministic columns: constant or power-law D over six decades, any alpha, beta."""
    if draw(st.booleans()):
        D = PowerLaw(10 ** draw(st.floats(-2, 2)), draw(st.floats(0, 1.9)))
    else:
        D = 10 ** draw(st.floats(-3, 3))
    p = FractalProblem(L=10 ** draw(st.floats(-1, 1)), D=D, alpha=draw(st.floats(0.2, 1)),
                       beta=draw(st.floats(0.3, 3)), a=draw(st.floats(0, 2)),
                       d=draw(st.floats(0, 1)), d_rate=draw(st.sampled_from([0.0, 0.7])),
                       rain_duration=draw(st.floats(0.1, 2)))
    return p, draw(st.integers(2, 24)), draw(st.integers(2, 30))


@settings(max_examples=12, deadline=None, derandomize=True)
@given(_dry_problems())
def test_maximum_principle_at_the_steps_for_random_columns(case):
    # at the step nodes (no output interpolation) 0 <= theta <= max boundary value so far
    p, nz, n = case
    t_end = 2.0
    steps = make_grid(p, t_end, nz, t_end / n).t
    s = solve(p, t_end, method=METHOD, nz=nz, dt=t_end / n, t_eval=np.minimum(steps, t_end),
              **OPTIONS)
    bound = np.array([p.theta_max(t) for t in s.t])[:, None]
    tol = 1e-4 * p.theta_max(t_end)
    assert s.theta.min() >= -tol
    assert (s.theta - bound).max() <= tol
