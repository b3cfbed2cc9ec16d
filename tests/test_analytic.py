"""The "analytic" backend (corrected eq. (5)) against independent facts.

References used: the method-of-lines heat equation integrated by scipy's Radau (alpha = 1,
beta = 2), the half-space closed forms 4 t i^2 erfc and Gamma(p+1) (4 t*)^p i^{2p} erfc
(valid up to exponentially small terms while the column is many diffusion lengths deep),
the steady state d z*/L*, the PDE itself (finite-difference residual of the series) and
quadrature of Kummer's integral.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.sparse import diags
from scipy.special import erfc, hyp1f1

import hydro
from hydro import analytic
from hydro.analytic import kummer_1f1, kummer_e, theta


def _pb(**kw):
    base = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    base.update(kw)
    return hydro.FractalProblem(**base)


@pytest.mark.parametrize("p", [1.0, 4 / 3, 2.0, 3.0, 1.25, 10.0])
def test_kummer_matches_quadrature_and_scipy(p):
    x = np.array([1e-3, 0.5, 5.0, 30.0, 39.9, 40.1, 60.0, 200.0, 1e4])
    ref = np.array([quad(lambda s, xx=xx: p * math.exp(-xx * s) * (1 - s) ** (p - 1), 0, 1,
                         epsabs=0, epsrel=1e-13, limit=200, points=[min(1.0, 10 / xx)])[0]
                    for xx in x])
    got = kummer_1f1(p, x)
    assert np.max(np.abs(got / ref - 1)) < 2e-13
    assert np.max(np.abs(got / hyp1f1(1, 1 + p, -x) - 1)) < 2e-13
    # E_p = 1F1 - p/x, checked where the subtraction loses nothing
    xl = x[x >= 40]
    assert np.allclose(kummer_e(p, xl) * xl**2, (ref[x >= 40] - p / xl) * xl**2,
                       rtol=1e-9, atol=1e-12)


def test_no_overflow_for_large_lambda_t():
    pb = _pb(D=1e3, alpha=0.5, beta=2.0, a=2.0, d=0.5, d_rate=1.0, L=3.0)
    z = np.linspace(0, 3.0, 31)
    for t in (1e3, 1e6):
        th = theta(pb, z, t)
        assert np.all(np.isfinite(th))
        # long after the start the profile is the linear lift plus a small quasi-steady bend
        lift = pb.a * t * (1 - z / 3) + (pb.d + pb.d_rate * t) * z / 3
        assert np.all(th <= pb.theta_max(t) * (1 + 1e-12))
        assert np.max(np.abs(th - lift)) < 1e-2 * pb.theta_max(t)


@pytest.mark.parametrize("alpha", [1.0, 0.75, 0.5, 1 / 3, 0.1])
@pytest.mark.parametrize("beta", [2.0, 1.6, 2.5])
def test_boundary_values_and_pde_residual(alpha, beta):
    pb = _pb(L=1.7, D=0.5, alpha=alpha, beta=beta, d=0.3, d_rate=0.2)
    z = np.linspace(0, pb.L, 9)
    Ls = pb.L_star
    for t in (0.05, 0.6, 4.0):
        th = theta(pb, z, t)
        assert abs(th[0] - pb.a * t) < 1e-13 * pb.theta_max(t)
        assert abs(th[-1] - pb.bottom(t)) < 1e-13 * pb.theta_max(t)
        # residual of theta_t* - D theta_z*z* by central differences in (z*, t*)
        zs = np.array([0.2, 0.4, 0.6, 0.8]) * Ls
        ts = t**alpha
        h, k = 1e-3 * Ls, 1e-4 * ts

        def f(zz, tt):
            return theta(pb, np.clip(zz, 0, Ls) ** (2 / beta), tt ** (1 / alpha))

        dth = (f(zs, ts + k) - f(zs, ts - k)) / (2 * k)
        lap = (f(zs + h, ts) - 2 * f(zs, ts) + f(zs - h, ts)) / h**2
        # FD truncation ~ h^2 theta'''' and k^2 theta_ttt: far below 1e-4 of the rate a p t*^{p-1}
        rate = pb.a * t / ts / alpha
        assert np.max(np.abs(dth - pb.D * lap)) < 1e-4 * rate


def _mol_heat(pb, nz, t_end):
    """Independent reference: central-difference method of lines, Radau, rtol 1e-11."""
    z = np.linspace(0, pb.L, nz + 1)
    h = z[1] - z[0]

    def rhs(t, u):
        full = np.concatenate([[pb.a * t], u, [pb.bottom(t)]])
        return pb.D * (full[:-2] - 2 * full[1:-1] + full[2:]) / h**2

    n = nz - 1
    jac = pb.D / h**2 * diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1])
    sol = solve_ivp(rhs, (0, t_end), np.zeros(n), method="Radau", rtol=1e-11, atol=1e-13,
                    jac=jac.tocsc())
    return z, np.concatenate([[pb.a * t_end], sol.y[:, -1], [pb.bottom(t_end)]])


@pytest.mark.parametrize("d, d_rate", [(0.0, 0.0), (0.4, 0.0), (0.0, 0.7)])
def test_heat_equation_vs_method_of_lines(d, d_rate):
    pb = _pb(D=0.8, d=d, d_rate=d_rate)
    t_end = 0.3
    # Richardson extrapolation of the O(h^2) reference on nz = 40, 80 (error ~h^4 ~ 1e-7)
    z1, u1 = _mol_heat(pb, 40, t_end)
    z2, u2 = _mol_heat(pb, 80, t_end)
    ref = (4 * u2[::2] - u1) / 3
    got = theta(pb, z1, t_end)
    assert np.max(np.abs(got - ref)) < 2e-6
    # and the unextrapolated fine reference is off by its own O(h^2) error, not less
    assert np.max(np.abs(got - u2[::2])) > 10 * np.max(np.abs(got - ref))


def test_steady_state_linear_profile():
    pb = _pb(L=2.0, D=0.7, a=0.0, d=0.9, beta=2.5, alpha=0.5)
    z = np.linspace(0, 2.0, 21)
    t = (30 * pb.L_star**2 / pb.D) ** (1 / pb.alpha)  # D t*/L*^2 = 30: e^{-pi^2 30} ~ 0
    xi = z ** (pb.beta / 2) / pb.L_star
    assert np.max(np.abs(theta(pb, z, t) - pb.d * xi)) < 1e-12


def _ierfc(order: int, x: np.ndarray) -> np.ndarray:
    """Repeated integrals i^n erfc by the recurrence n i^n = -x i^{n-1} + i^{n-2}/2."""
    prev, cur = 2 / math.sqrt(math.pi) * np.exp(-x**2), erfc(x)
    for n in range(1, order + 1):
        prev, cur = cur, (-x * cur + 0.5 * prev) / n
    return cur


@pytest.mark.parametrize("alpha, t", [(1.0, 1e-4), (1.0, 1e-7), (0.5, 1e-6), (0.5, 1e-5)])
def test_small_time_half_space_limit(alpha, t):
    # a column >= 12 diffusion lengths deep: surface and bottom layers do not interact
    pb = _pb(D=0.5, alpha=alpha, d=0.3)
    p = 1 / alpha
    ts = t**alpha
    z = np.linspace(0, 1, 401)
    eta = z / (2 * math.sqrt(pb.D * ts))
    surf = pb.a * math.gamma(p + 1) * (4 * ts) ** p * _ierfc(int(2 * p), eta)
    bottom = pb.d * erfc((1 - z) / (2 * math.sqrt(pb.D * ts)))
    got = theta(pb, z, t)
    assert np.max(np.abs(got - surf - bottom)) < 1e-9 * max(pb.d, pb.a * t)


def test_initial_condition_exact_at_t0():
    pb = _pb(d=0.5)
    z = np.linspace(0, 1, 11)
    th0 = theta(pb, z, 0.0)
    assert np.all(th0[:-1] == 0) and th0[-1] == pb.d
    # and the limit t -> 0+ approaches it away from the bottom corner
    assert np.max(np.abs(theta(pb, z[1:-1], 1e-9))) < 1e-12


def test_after_rain_no_flux_surface_and_continuity():
    Tr = 0.4
    pb = _pb(L=1.5, D=0.6, alpha=0.75, beta=2.5, d=0.2, d_rate=0.3, rain_duration=Tr)
    z = np.linspace(0, 1.5, 13)
    # continuity across the switch: the surface layer adjusts on sqrt(D dt*) scales, so the
    # jump over dt* shrinks like sqrt(dt*) (100x smaller dt* -> ~10x smaller change)
    before = theta(pb, z, Tr)
    jump = [np.max(np.abs(theta(pb, z, Tr * (1 + eps)) - before)) for eps in (1e-4, 1e-6)]
    assert jump[1] < jump[0] / 5 and jump[1] < 1e-3
    Ls = pb.L_star
    for t in (0.5, 1.0, 3.0):
        ts = t**pb.alpha
        h = 1e-3 * Ls

        def f(zz, tt=ts):
            return theta(pb, np.clip(zz, 0, Ls) ** (2 / pb.beta), tt ** (1 / pb.alpha))

        grad0 = (-3 * f(np.array([0.0])) + 4 * f(np.array([h])) - f(np.array([2 * h]))) / (2 * h)
        assert abs(grad0[0]) < 1e-5  # one-sided O(h^2) difference of a zero slope
        assert abs(f(np.array([Ls]))[0] - pb.bottom(t)) < 1e-12
        zs = np.array([0.0, 0.3, 0.6]) * Ls + 2 * h
        k = 1e-4 * ts
        dth = (f(zs, ts + k) - f(zs, ts - k)) / (2 * k)
        lap = (f(zs + h) - 2 * f(zs) + f(zs - h)) / h**2
        assert np.max(np.abs(dth - pb.D * lap)) < 1e-4 * max(1.0, np.max(np.abs(dth)))


def test_after_rain_relaxes_to_bottom_value():
    pb = _pb(L=1.0, D=1.0, d=0.25, rain_duration=0.3)
    z = np.linspace(0, 1, 11)
    assert np.max(np.abs(theta(pb, z, 40.0) - pb.d)) < 1e-12


def test_applies_and_invalid_input():
    assert analytic.applies(_pb()) is None
    assert "PowerLaw" in analytic.applies(_pb(D=hydro.PowerLaw(1.0, 0.5)))
    assert "noise" in analytic.applies(_pb(noise=hydro.Noise(0.1)))
    frac = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    assert "beta = 2" in analytic.applies(frac)
    with pytest.raises(ValueError, match="^t="):
        theta(_pb(), np.array([0.5]), -1.0)
    with pytest.raises(ValueError, match="^z="):
        theta(_pb(), np.array([2.0]), 1.0)
    with pytest.raises(ValueError, match="^problem="):
        theta(_pb(D=hydro.PowerLaw(1.0, 0.5)), np.array([0.5]), 1.0)


@pytest.mark.parametrize("nz", [2, 7, 20])
def test_backend_through_solve(nz):
    # the backend sums the series on the uniform z* nodes by aliasing onto DST-I / DCT-II;
    # early times need far more terms than 2 nz, so the folding is exercised
    pb = _pb(L=2.0, beta=1.6, alpha=0.5, d=0.1, d_rate=0.3, rain_duration=0.5)
    te = [0.0, 1e-4, 0.25, 0.5, 0.5 + 1e-5, 1.0]
    sol = hydro.solve(pb, 1.0, method="analytic", nz=nz, t_eval=te)
    assert sol.theta.shape == (6, nz + 1) and sol.stats["terms_max"] > 2 * nz
    for i, t in enumerate(sol.t):
        assert np.allclose(sol.theta[i], theta(pb, sol.z, t), rtol=1e-12, atol=1e-14)


def test_fractional_beta2_dispatches_to_mittag_leffler():
    frac = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.0, a=1.0)
    pytest.importorskip("hydro.analytic_fractional")
    from hydro import analytic_fractional

    assert analytic.applies(frac) == analytic_fractional.applies(frac)
    if analytic.applies(frac) is None:
        sol = hydro.solve(frac, 0.5, method="analytic", nz=10, t_eval=[0.25, 0.5])
        g = hydro.grid.make_grid(frac, 0.5, 10, 1e-3, [0.25, 0.5])
        assert np.array_equal(sol.theta, analytic_fractional.run(frac, g)[0])


# ------------------------------------------------------------------ the stepper core
def _core(pb, nz=20):
    zstar, z = hydro.stepper.column_nodes(pb, nz)
    return analytic.make_core(pb, zstar, z, None, dt=1e-3), z


@pytest.mark.parametrize("alpha, beta", [(1.0, 2.5), (0.75, 1.6), (0.5, 2.0)])
def test_core_jumps_to_any_time_exactly(alpha, beta):
    # EXACT: one step from t* to any later t* is the series there (no stepping error), before
    # and after the rain end; the FFT sums on the uniform z* nodes agree with the direct sum
    pb = _pb(L=2.0, alpha=alpha, beta=beta, d=0.1, d_rate=0.3, rain_duration=0.5)
    assert analytic.EXACT and analytic.BATCHED
    core, z = _core(pb)
    assert core.theta.shape == (21, 1) and core.tstar == 0.0
    np.testing.assert_array_equal(core.theta[:, 0], theta(pb, z, 0.0))
    for t in (0.01, 0.5, 0.5 + 1e-6, 0.8, 3.0):
        core.step(t**alpha)
        assert core.tstar == t**alpha
        np.testing.assert_allclose(core.theta[:, 0], theta(pb, z, t), rtol=1e-12, atol=1e-13)
    assert core.stats()["evaluations"] == 5 and core.stats()["terms_max"] >= 16
    with pytest.raises(ValueError, match="^t1s="):
        core.step(0.1)


def test_core_resume_is_bit_identical():
    # the state is t* (and counters): load_state recomputes the profile, so a resumed stepper
    # continues exactly like the uninterrupted one
    pb = _pb(L=2.0, alpha=0.75, beta=2.5, d=0.1, d_rate=0.3, rain_duration=0.5)
    k = np.array([1.0, 0.5, 1.2])
    a = hydro.Stepper("analytic", pb, ncol=3, nz=20, k=k)
    for t in (0.1, 0.3):
        a.advance(t)
    s = a.state()
    assert set(s) == {"time", "steps", "k", "tstar", "terms_max", "evaluations"}
    b = hydro.Stepper("analytic", pb, ncol=3, nz=20, k=k)
    b.load_state(s)
    np.testing.assert_array_equal(b.theta, a.theta)
    for t in (0.45, 0.7, 2.0):
        a.advance(t)
        b.advance(t)
        np.testing.assert_array_equal(b.theta, a.theta)
    assert a.stats() == b.stats() and a.steps == b.steps
    # k of eq. (8) scales one base column; the rain end was a node, and the value is exact
    np.testing.assert_allclose(a.theta, k[:, None] * theta(pb, a.z, 2.0)[None, :],
                               rtol=1e-12, atol=1e-13)
    with pytest.raises(ValueError, match="tstar"):
        b.load_state({**s, "tstar": -1.0})


def test_core_refuses_noise_options_and_other_problems():
    pb = _pb()
    zstar, z = hydro.stepper.column_nodes(pb, 10)
    with pytest.raises(ValueError, match="^noises"):
        analytic.make_core(pb, zstar, z, [hydro.Noise(0.1)], dt=1e-3)
    with pytest.raises(ValueError, match="^options"):
        analytic.make_core(pb, zstar, z, None, dt=1e-3, corrector="solve")
    with pytest.raises(ValueError, match="^problem=.*PowerLaw"):
        analytic.make_core(_pb(D=hydro.PowerLaw(1.0, 0.5)), zstar, z, None, dt=1e-3)
    with pytest.raises(ValueError, match="does not apply.*noise"):
        hydro.Stepper("analytic", _pb(noise=hydro.Noise(0.1)), ncol=2)
    assert not hasattr(analytic, "run")  # solve drives make_core; nothing calls a run()


def test_fractional_core_is_the_mittag_leffler_expansion_while_it_rains():
    from hydro import analytic_fractional

    frac = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.0, a=1.0, d_rate=0.2,
                                   rain_duration=0.5)
    st = hydro.Stepper("analytic", frac, ncol=2, nz=10, k=np.array([1.0, 2.0]))
    st.advance(0.25)
    ref = analytic_fractional.theta(frac, st.z, 0.25)
    np.testing.assert_allclose(st.theta[0], ref, rtol=0, atol=1e-14)
    assert st.theta[0, 0] == 0.25 and st.theta[0, -1] == pytest.approx(0.05, abs=1e-15)
    np.testing.assert_array_equal(st.theta[1], 2.0 * st.theta[0])
    with pytest.raises(ValueError, match="rain_duration"):
        st.advance(0.6)
    assert "rain_duration" in analytic.refuses(frac, [0.25, 0.6])
    assert analytic.refuses(frac, [0.25, 0.5]) is None
    with pytest.raises(ValueError, match="method='analytic' is invalid.*rain_duration"):
        hydro.solve(frac, 1.0, method="analytic", nz=10)
