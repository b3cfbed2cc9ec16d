"""Methods "fipy" and "skfem" against closed forms and the analytic backend (shared cases).

The two backends are independent discretisations of eq. (2); each case below runs on both,
with the resolution and tolerance each needs (FiPy is costlier per step, so it runs coarser).
Backend-specific checks live in tests/test_fipy_fv.py and tests/test_skfem_fe.py.
"""

import math

import numpy as np
import pytest
from helpers.fvfe import forced_problem, order
from hypothesis import given, settings
from hypothesis import strategies as st

from hydro import FractalProblem, FractionalProblem, PowerLaw, solve
from hydro.grid import make_grid
from hydro.registry import backend

# per backend: variants (options), then (nz pair, dt, tolerance) of each study
SETTINGS = {
    "fipy": dict(variants=[{}], series=((10, 20), 4e-3, 5e-3), fig=(20, 5e-3, 3e-3),
                 after=((10, 20), 2e-3, 2e-3),
                 # (dt, upper band) / (nz, reference steps, step counts, upper band)
                 space=(5e-3, 2.4), time=(10, 320, (10, 20, 40), 2.6)),
    "skfem": dict(variants=[{"lumped": False}, {"lumped": True}], series=((20, 40), 2e-3, 3e-3),
                  fig=(40, 2e-3, 2e-3), after=((20, 40), 1e-3, 2e-3),
                  space=(2e-3, 2.3), time=(20, 1280, (10, 20, 40, 80), 2.5)),
}
BACKENDS = list(SETTINGS)


def series_reference(z, t, *, L, D, alpha, beta, a, d=0.0, d_rate=0.0, modes=2000):
    """theta(z, t) of eq. (2)-(4) for constant D while raining, with p = 1/alpha an integer.

    In xi = z*/L* the lift g = a t (1 - xi) + (d + d_rate t) xi leaves w = theta - g with
    w_t* = D w_z*z* - g_t*, w = 0 on both ends, w(0) = -d xi; mode n of sin(n pi xi) obeys
    w_n' = -lam_n w_n - 2 (a + (-1)^(n+1) d_rate) p t*^(p-1) / (n pi), so
    w_n(T) = w_n(0) e^{-lam T} - f_n p int_0^T e^{-lam u} (T - u)^(p-1) du; the integral is
    summed exactly by repeated integration by parts (p integer). Written independently of
    hydro.analytic (which uses the 1F1 form for any alpha).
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


@pytest.mark.parametrize("method", BACKENDS)
def test_applies_only_to_the_fractal_problem(method):
    be = backend(method)
    assert be.applies(FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)) is None
    frac = FractionalProblem(L=1, D=1, alpha=1, beta=2, a=1)
    assert "fractal" in be.applies(frac)
    grid = make_grid(frac, 0.1, 4, 0.01)
    with pytest.raises(ValueError, match="problem="):
        be.make_core(frac, grid.zstar, grid.z, None, dt=0.01)


@pytest.mark.parametrize("method", BACKENDS)
@pytest.mark.parametrize("alpha,beta,L,d,d_rate", [
    (1.0, 2.0, 1.0, 0.5, 0.0),  # classical heat equation, groundwater at the bottom
    (0.5, 2.0, 1.0, 0.0, 1.0),  # sub-diffusive, rising bottom d_rate t
    (1.0, 2.5, 2.0, 0.3, 0.5),  # fractal Laplacian (Fig. 3 beta), both bottom terms
])
def test_matches_fourier_series(method, alpha, beta, L, d, d_rate):
    p = FractalProblem(L=L, D=1.0, alpha=alpha, beta=beta, a=1.0, d=d, d_rate=d_rate)
    nzs, dt, tol = SETTINGS[method]["series"]
    t_eval = [0.05, 0.2]
    for opts in SETTINGS[method]["variants"]:
        errs = []
        for nz in nzs:
            s = solve(p, 0.2, method=method, nz=nz, dt=dt, t_eval=t_eval, **opts)
            ref = np.array([series_reference(s.z, t, L=L, D=1.0, alpha=alpha, beta=beta,
                                             a=1.0, d=d, d_rate=d_rate) for t in t_eval])
            errs.append(np.abs(s.theta - ref).max())
        assert errs[1] < tol * p.theta_max(0.2), opts
        assert errs[0] / errs[1] > 3.0, opts  # second order in space


@pytest.mark.parametrize("method", BACKENDS)
@pytest.mark.parametrize("alpha,beta,d,d_rate", [
    (1.0, 2.0, 0.5, 0.0), (0.75, 2.0, 0.5, 0.0), (0.5, 2.0, 0.5, 0.0), (1 / 3, 2.0, 0.5, 0.0),
    (1.0, 1.6, 0.5, 0.0), (1.0, 1.6, 0.0, 1.0), (1.0, 2.5, 0.5, 0.0), (1.0, 2.5, 0.0, 1.0),
])
def test_fig2_fig3_cases_match_analytic(method, alpha, beta, d, d_rate):
    p = FractalProblem(L=1.0, D=1.0, alpha=alpha, beta=beta, a=1.0, d=d, d_rate=d_rate)
    nz, dt, tol = SETTINGS[method]["fig"]
    kw = dict(nz=nz, dt=dt, t_eval=[0.05, 0.2])
    s = solve(p, 0.2, method=method, **kw)
    ref = solve(p, 0.2, method="analytic", **kw)
    assert np.abs(s.theta - ref.theta).max() < tol * p.theta_max(0.2)


@pytest.mark.parametrize("method", BACKENDS)
def test_after_the_rain_matches_analytic_and_converges(method):
    # no-flux surface after the rain (docs/model.md); alpha < 1, beta != 2, rising bottom
    p = FractalProblem(L=1.0, D=1.0, alpha=0.75, beta=2.5, a=1.0, d=0.2, d_rate=0.3,
                       rain_duration=0.13)
    nzs, dt, tol = SETTINGS[method]["after"]
    errs = []
    for nz in nzs:
        kw = dict(nz=nz, dt=dt, t_eval=[0.13, 0.2, 0.3])
        s = solve(p, 0.3, method=method, **kw)
        ref = solve(p, 0.3, method="analytic", **kw)
        errs.append(np.abs(s.theta - ref.theta).max())
    assert errs[1] < tol * p.theta_max(0.3)
    assert errs[0] / errs[1] > 3.0


@pytest.mark.parametrize("method", BACKENDS)
def test_steady_state_is_linear_in_zstar_even_for_power_law_D(method):
    # a = 0, d > 0: theta -> d z*/L* for any D(z) > 0 (theta_z*z* = 0 in the steady state)
    p = FractalProblem(L=2.0, D=PowerLaw(0.5, 1.2), alpha=1.0, beta=2.5, a=0.0, d=0.7)
    s = solve(p, 200.0, method=method, nz=16, dt=1.0, t_eval=[200.0])
    exact = 0.7 * s.z ** 1.25 / 2.0 ** 1.25
    assert np.abs(s.theta[-1] - exact).max() < 1e-8


@pytest.mark.parametrize("method", BACKENDS)
def test_after_the_rain_the_column_drains_to_the_bottom_value(method):
    # no-flux surface + Dirichlet bottom: the only steady state is theta = d everywhere
    p = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=2.0, d=0.2, rain_duration=0.1)
    s = solve(p, 40.0, method=method, nz=20, dt=0.05, t_eval=[0.1, 40.0])
    assert s.theta[0].max() > 0.19  # it did rain
    assert np.abs(s.theta[-1] - 0.2).max() < 1e-8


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


@pytest.mark.parametrize("method", BACKENDS)
@settings(max_examples=12, deadline=None, derandomize=True)
@given(_dry_problems())
def test_maximum_principle_at_the_steps_for_random_columns(method, case):
    # at the step nodes (no output interpolation) 0 <= theta <= max boundary value so far;
    # skfem with its default lumped mass (the consistent one is not bounded)
    p, nz, n = case
    t_end = 2.0
    steps = make_grid(p, t_end, nz, t_end / n).t
    s = solve(p, t_end, method=method, nz=nz, dt=t_end / n, t_eval=np.minimum(steps, t_end))
    bound = np.array([p.theta_max(t) for t in s.t])[:, None]
    tol = 1e-4 * p.theta_max(t_end)
    assert s.theta.min() >= -tol
    assert (s.theta - bound).max() <= tol


@pytest.mark.parametrize("method", BACKENDS)
def test_spatial_order_two_with_power_law_D_and_noise(method):
    p = forced_problem()
    dt, hi = SETTINGS[method]["space"]
    for opts in SETTINGS[method]["variants"]:
        kw = dict(dt=dt, t_eval=[0.05, 0.1, 0.2], **opts)
        ref = solve(p, 0.2, method=method, nz=256, **kw)
        ns = np.array([8, 16, 32, 64])
        errs = [np.abs(solve(p, 0.2, method=method, nz=int(n), **kw).theta
                       - ref.theta[:, ::256 // n]).max() for n in ns]
        assert 1.8 < order(ns, errs) < hi, opts


@pytest.mark.parametrize("method", BACKENDS)
def test_time_order_two_across_the_rain_end(method):
    p = forced_problem(alpha=0.5, beta=2.0, rain_duration=0.13)
    nz, nref, steps, hi = SETTINGS[method]["time"]
    kw = dict(nz=nz, t_eval=[0.1, 0.2, 0.3])
    ref = solve(p, 0.3, method=method, dt=0.3 / nref, **kw)
    ns = np.array(steps)
    errs = [np.abs(solve(p, 0.3, method=method, dt=0.3 / n, **kw).theta - ref.theta).max()
            for n in ns]
    assert 1.7 < order(ns, errs) < hi
