"""Method "iverson": Iverson's (2000) linearized saturated pressure head, as TRIGRS computes it.

Facts checked: the finite column's image and Fourier series are one function (early and late
forms agree where both converge); the finite solution becomes the infinite one as the base goes
deep and tends to its long-time profile (uniform rise D1 t / Z_max plus the steady-flux
parabola); the superposed multi-period solution equals a fine numerical solve of the same
linear diffusion (method of lines, 2nd order, BDF to 1e-11), infinite and finite base; splitting
a period changes nothing; the beta line caps the head; the steady background; the rising water
table of upward seepage; the stepper contract (exact jumps, state, pressure head in Solution).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import hydro
from hydro import iverson

DEG = math.pi / 180
KS = 1e-5
BASE = dict(slope=31 * DEG, z_max=2.0, water_table=1.2, Ks=KS, D0=2e-5, theta_s=0.4)


def problem(**kw) -> hydro.SlopeProblem:
    return hydro.SlopeProblem(**{**BASE, **kw})


def fd_transient(D1: float, periods, t_out, L: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """psi1 of d psi/dt = D1 psi_ZZ, -psi_Z(0) = r(t) (the flux ratio I/Ks, piecewise constant:
    ``periods`` of (start, end, ratio)), psi_Z(L) = 0 (the impermeable base, or deep enough to
    be the infinite column): vertex-centred finite volumes on n cells (half cells at the ends,
    second order in space), integrated exactly in time through the eigenvectors of the
    symmetrised operator (each period's constant source: psi(b) = e^{A dt} psi(a) +
    phi(A dt) dt src). Returns the nodes and psi1 at each time of ``t_out`` (nt, n+1)."""
    z = np.linspace(0.0, L, n + 1)
    h = z[1] - z[0]
    w = np.full(n + 1, h)
    w[0] = w[-1] = h / 2
    K = (np.diag(np.full(n, 1.0), -1) + np.diag(np.full(n, 1.0), 1)
         - np.diag(np.r_[1.0, np.full(n - 1, 2.0), 1.0])) * (D1 / h)
    s = 1.0 / np.sqrt(w)
    lam, V = np.linalg.eigh(s[:, None] * K * s[None, :])  # A = W^-1 K ~ S = W^-1/2 K W^-1/2
    lam = np.minimum(lam, 0.0)
    edges = sorted({0.0, *[p[0] for p in periods], *[p[1] for p in periods], *t_out})
    edges = [e for e in edges if e <= max(t_out)]
    y = np.zeros(n + 1)  # y = W^1/2 psi in the eigenbasis
    out = {0.0: np.zeros(n + 1)}
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        r = sum(p[2] for p in periods if p[0] <= a < p[1])
        src = np.zeros(n + 1)
        src[0] = D1 * r / w[0]
        g = V.T @ (src / s)  # W^1/2 src in the eigenbasis
        dt = b - a
        e = np.exp(lam * dt)
        phi = np.where(lam < 0, np.expm1(lam * dt) / np.where(lam < 0, lam, 1.0), dt)
        y = e * y + phi * g
        out[b] = s * (V @ y)
    return z, np.array([out[t] for t in t_out])


# --- the two finite forms, the limits ----------------------------------------------------------
@pytest.mark.parametrize("tau", [0.05, 0.3, 1.0, 4.0, 12.0])
def test_finite_image_and_fourier_series_are_one_function(tau):
    L, D1 = 1.5, np.array([3e-5])
    s = tau * L * L / D1[0]
    Z = np.linspace(0.0, L, 31)[None, :]
    img = iverson.unit_response(Z, s, D1, np.array([L]), form="images")
    mod = iverson.unit_response(Z, s, D1, np.array([L]), form="modes")
    assert np.max(np.abs(img - mod)) < 1e-12 * max(1.0, float(np.max(np.abs(img))))


def test_finite_base_deep_below_the_front_is_the_infinite_solution():
    D1, t = np.array([1e-5]), 3600.0  # diffusion length sqrt(D1 t) = 0.19 m
    Z = np.linspace(0.0, 1.0, 21)[None, :]
    inf = iverson.unit_response(Z, t, D1)
    for L, tol in [(2.0, 1e-12), (1.5, 1e-8)]:
        fin = iverson.unit_response(Z, t, D1, np.array([L]))
        assert np.max(np.abs(fin - inf)) < tol
    # a shallow base holds the water: more head than the infinite column everywhere
    assert np.all(iverson.unit_response(Z, t, D1, np.array([1.0])) > inf)


def test_long_time_limits():
    D1 = np.array([2e-5])
    # finite: uniform rise D1 t / L plus the steady-flux parabola (3 x^2 - L^2) / (6 L)
    L = 1.0
    t = 40 * L * L / D1[0]
    Z = np.linspace(0.0, L, 11)[None, :]
    x = L - Z
    u = iverson.unit_response(Z, t, D1, np.array([L]), form="images")
    assert np.max(np.abs(u - (D1[0] * t / L + (3 * x**2 - L**2) / (6 * L)))) < 1e-11
    # infinite: u = 2 sqrt(D1 t / pi) - Z + Z^2 / (2 sqrt(pi D1 t)) + O(Z^4 / (D1 t)^1.5)
    t = 1e9
    Z = np.array([[0.0, 0.05, 0.1]])
    u = iverson.unit_response(Z, t, D1)
    a = math.sqrt(D1[0] * t)
    approx = 2 * a / math.sqrt(math.pi) - Z + Z**2 / (2 * math.sqrt(math.pi) * a)
    assert np.max(np.abs(u - approx)) < 1e-8
    # the surface value is exact: 2 sqrt(D1 t / pi)
    assert abs(iverson.unit_response(np.zeros((1, 1)), 900.0, D1)[0, 0]
               - 2 * math.sqrt(D1[0] * 900.0 / math.pi)) < 1e-15


# --- against a fine numerical solve ------------------------------------------------------------
@pytest.mark.parametrize("base", ["infinite", "finite"])
def test_multi_period_solution_equals_a_fine_numerical_diffusion_solve(base):
    """The numerical solve converges at second order to the series (error ratio 4 from n to
    2n cells) and its Richardson extrapolation matches the series to 1e-9 m."""
    rain = [(0.0, 0.3 * KS), (7200.0, 0.9 * KS), (10800.0, 0.0), (14400.0, 0.5 * KS),
            (18000.0, 0.0)]
    pb = problem(rain=rain, base=base)
    D1 = float(iverson.diffusivity(pb)[0])
    periods = [(rain[i][0], rain[i + 1][0], rain[i][1] / KS) for i in range(len(rain) - 1)]
    t_out = [3600.0, 9000.0, 10800.0, 16000.0, 30000.0]
    # infinite: a base at 6 m lies 6.6 diffusion lengths below the surface at 30000 s
    L, n = (2.0, 200) if base == "finite" else (6.0, 600)
    za, coarse = fd_transient(D1, periods, t_out, L, n)
    _, fine = fd_transient(D1, periods, t_out, L, 2 * n)
    sel = za <= 2.0 + 1e-12
    for k, t in enumerate(t_out):
        exact = iverson.transient_head(pb, za[sel], t)[0]
        e1 = np.max(np.abs(coarse[k][sel] - exact))
        e2 = np.max(np.abs(fine[k][::2][sel] - exact))
        assert 3.9 < e1 / e2 < 4.1 and e2 < 2e-5, (t, e1, e2)
        rich = (4 * fine[k][::2][sel] - coarse[k][sel]) / 3
        assert np.max(np.abs(rich - exact)) < 1e-9, t
        assert np.max(np.abs(exact)) > 0.05  # a real signal


def test_splitting_a_period_changes_nothing_and_rain_adds_linearly():
    z = np.linspace(0.0, 2.0, 21)
    one = problem(rain=[(0.0, 0.6 * KS), (9000.0, 0.0)], base="finite")
    two = problem(rain=[(0.0, 0.6 * KS), (4000.0, 0.6 * KS), (9000.0, 0.0)], base="finite")
    half = problem(rain=[(0.0, 0.3 * KS), (9000.0, 0.0)], base="finite")
    for t in [2000.0, 4000.0, 8000.0, 20000.0, 2e6]:
        a = iverson.transient_head(one, z, t)
        assert np.max(np.abs(a - iverson.transient_head(two, z, t))) < 1e-13
        assert np.max(np.abs(a - 2 * iverson.transient_head(half, z, t))) < 1e-13
    # finite column, long after the rain: the stored water I T / Ks spread uniformly
    # (psi1 * 1 over the depth of the column, storage per unit head = Z_max / D1 ... ) i.e.
    # psi1 = (I/Ks) D1 T / Z_max everywhere
    D1 = float(iverson.diffusivity(one)[0])
    late = iverson.transient_head(one, z, 5e6)
    np.testing.assert_allclose(late, 0.6 * D1 * 9000.0 / 2.0, rtol=1e-12)


def test_trigrs_quirk_keeps_the_steady_flux_profile_after_the_rain():
    """TRIGRS's Fourier branch keeps (I/Ks)(3x^2 - L^2)/(6L) of an ended period: it holds no
    water (zero depth integral) and is absent from the exact solution."""
    pb = problem(rain=[(0.0, 0.6 * KS), (9000.0, 0.0)], base="finite")
    D1 = float(iverson.diffusivity(pb)[0])
    z = np.linspace(0.0, 2.0, 401)
    t = 9000.0 + 6 * 4.0 / D1  # the period's D1 (t - t_n) / L^2 > 5
    d = (iverson.transient_head(pb, z, t, trigrs_quirks=True)
         - iverson.transient_head(pb, z, t))[0]
    np.testing.assert_allclose(d, 0.6 * (3 * (2.0 - z) ** 2 - 4.0) / 12.0, atol=1e-12)
    assert abs(np.trapezoid(d, z)) < 1e-5
    # while the period lasts the quirk is the exact solution
    during = problem(rain=[(0.0, 0.6 * KS)], base="finite")
    np.testing.assert_array_equal(iverson.transient_head(during, z, t, trigrs_quirks=True),
                                  iverson.transient_head(during, z, t))


# --- the head: background, beta line, upward seepage ------------------------------------------
def test_initial_head_is_the_steady_background_and_beta():
    c2 = math.cos(31 * DEG) ** 2
    z = np.linspace(0.0, 2.0, 11)
    pb = problem(Iz=0.2 * KS)
    np.testing.assert_allclose(pb.beta, c2 - 0.2)
    np.testing.assert_allclose(iverson.pressure_head(pb, z, 0.0)[0],
                               np.minimum((c2 - 0.2) * (z - 1.2), (c2 - 0.2) * z), atol=1e-15)
    assert problem(flow="slope").beta[0] == pytest.approx(c2)
    assert problem(flow="hydro").beta[0] == 1.0
    # an inverted water table (Iz/Ks >= cos^2): TRIGRS sets the ratio to cos(delta), beta = 0,
    # and the heads are zero at most
    inv = problem(Iz=0.9 * KS)
    assert inv.background_ratio[0] == pytest.approx(math.cos(31 * DEG)) and inv.beta[0] == 0
    assert np.all(iverson.pressure_head(inv, z, 5000.0) <= 0.0)


def test_beta_line_caps_the_head():
    z = np.linspace(0.0, 2.0, 41)
    pb = problem(rain=[(0.0, KS)], base="finite", water_table=0.3)
    beta = pb.beta[0]
    for t in [600.0, 6000.0, 60000.0]:
        raw = beta * (z - 0.3) + iverson.transient_head(pb, z, t)[0]
        psi = iverson.pressure_head(pb, z, t)[0]
        assert np.all(psi <= beta * z + 1e-15)
        capped = raw >= beta * z
        np.testing.assert_array_equal(psi[capped], beta * z[capped])
        np.testing.assert_array_equal(psi[~capped], raw[~capped])
    assert np.any(capped)  # the cap binds (60000 s of rain at Ks on a shallow water table)
    # a water table at the surface stays there: any rain keeps psi on the beta line
    wet = problem(rain=[(0.0, 0.1 * KS)], water_table=0.0)
    np.testing.assert_allclose(iverson.pressure_head(wet, z, 3600.0)[0], beta * z, atol=1e-15)


def test_upward_seepage_moves_the_water_table_to_the_deepest_suction():
    z = np.array([[0.0, 0.5, 1.0, 1.5, 2.0]])
    psi = np.array([[0.1, -0.2, 0.05, 0.3, 0.4]])
    out = iverson.upward_seepage(psi, z, np.array([0.5]), np.array([True]))
    # deepest node with psi < 0 is z = 0.5: above it positive heads become 0, at and below it
    # heads >= 0 follow beta (Z - 0.5)
    np.testing.assert_allclose(out, [[0.0, -0.2, 0.25, 0.5, 0.75]])
    np.testing.assert_array_equal(iverson.upward_seepage(psi, z, np.array([0.5]),
                                                         np.array([False])), psi)
    pb = problem(Iz=-0.1 * KS, water_table=0.8)
    p = iverson.pressure_head(pb, np.linspace(0.0, 2.0, 21), 0.0)[0]
    assert np.all(np.diff(p) > 0)


# --- many cells, the stepper contract ----------------------------------------------------------
def test_cells_are_independent_and_batched():
    slopes = np.array([20.0, 31.0, 40.0]) * DEG
    rain = np.array([0.2, 0.5, 1.5]) * KS  # the last one is capped at Ks
    pb = problem(slope=slopes, z_max=np.array([1.0, 2.0, 3.0]), rain=[(0.0, rain),
                 (5000.0, 0.0)], base="finite")
    z = pb.nodes(20)
    got = iverson.pressure_head(pb, z, 7000.0)
    for i in range(3):
        one = problem(slope=slopes[i], z_max=[1.0, 2.0, 3.0][i],
                      rain=[(0.0, min(rain[i], KS)), (5000.0, 0.0)], base="finite")
        np.testing.assert_array_equal(got[i], iverson.pressure_head(one, z[i], 7000.0)[0])


def test_solve_and_stepper_carry_the_pressure_head():
    pb = problem(rain=[(0.0, 0.5 * KS), (3600.0, 0.0)], base="finite")
    sol = hydro.solve(pb, 7200.0, method="iverson", nz=20, t_eval=[0.0, 1800.0, 3600.0, 7200.0])
    assert sol.pressure_head.shape == (4, 21) and sol.stats["evaluations"] >= 3
    for k, t in enumerate(sol.t):
        np.testing.assert_array_equal(sol.pressure_head[k],
                                      iverson.pressure_head(pb, sol.z, t)[0])
    np.testing.assert_allclose(sol.theta, 0.4)
    st = hydro.Stepper("iverson", pb, nz=20)
    st.advance(1800.0)
    st.advance(7200.0)
    np.testing.assert_array_equal(st.pressure_head, sol.pressure_head[-1:])
    again = hydro.Stepper("iverson", pb, nz=20)
    again.load_state(st.state())
    np.testing.assert_array_equal(again.pressure_head, st.pressure_head)
    # many cells in one stepper: each column its own
    many = problem(slope=np.array([25.0, 35.0]) * DEG, rain=[(0.0, 0.5 * KS)])
    st2 = hydro.Stepper("iverson", many, ncol=2, nz=10)
    st2.advance(3600.0)
    np.testing.assert_array_equal(st2.pressure_head,
                                  iverson.pressure_head(many, many.nodes(10), 3600.0))
    with pytest.raises(ValueError, match="ncell=2"):
        hydro.solve(many, 10.0, method="iverson")
    assert "iverson" in hydro.methods(pb, 10.0) and "iverson" not in hydro.methods(
        hydro.RichardsProblem(L=1.0, soil=hydro.Gardner(0.05, 0.4, 1.0, 1.0), h0=-1.0), 1.0)


def test_validation_names_the_field():
    for kw, name in [(dict(slope=math.pi / 2), "slope"), (dict(Ks=0.0), "Ks"),
                     (dict(z_max=-1.0), "z_max"), (dict(rain=[(5.0, 1.0), (1.0, 0.0)]), "rain"),
                     (dict(rain=[(0.0, -1e-6)]), "rain"), (dict(base="deep"), "base"),
                     (dict(flow="up"), "flow"), (dict(theta_r=0.05), "alpha"),
                     (dict(slope=[0.1, 0.2], Ks=[1e-5, 1e-5, 1e-5]), "slope"),
                     (dict(theta_r=0.5, alpha=1.0), "theta_r"), (dict(zmin=3.0), "zmin")]:
        with pytest.raises(ValueError, match=f"^{name}="):
            problem(**kw)
