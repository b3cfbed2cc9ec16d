"""Method "srivastava-yeh": TRIGRS 2.1's unsaturated model (Srivastava & Yeh 1991 above the
water table, its rise from the basal flux, Iverson's diffusion below).

Facts checked: the superposed unit responses equal the ``richards`` backend (Gardner soil,
fine grid) for a two-period storm; splitting a period changes nothing; the basal flux and the
analytic depth integral close the water balance of the unsaturated layer; the water table's
rise fills exactly the excess volume; the head-step response's image and Fourier sums agree;
cells whose capillary fringe reaches the surface and cells without a Gardner soil take the
saturated solution; the stepper contract.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import hydro
from hydro import iverson
from hydro import srivastava_yeh as sy

DEG = math.pi / 180
KS = 2e-5
BASE = dict(slope=35 * DEG, z_max=2.5, water_table=2.0, Ks=KS, D0=5e-5, theta_s=0.4,
            theta_r=0.05, alpha=3.5, Iz=2e-7, base="finite",
            rain=[(0.0, 1e-5), (3600.0, 3e-5), (5400.0, 0.0)])


def problem(**kw) -> hydro.SlopeProblem:
    return hydro.SlopeProblem(**{**BASE, **kw})


def test_unsaturated_zone_equals_the_richards_backend_on_a_fine_grid():
    """Flat cell (alpha1 = alpha, psi = ln(K/Ks)/alpha): a storm of two rates on the steady
    background profile; the richards backend (Gardner soil, fixed head 0 at the water table)
    on 200 cells agrees with the series to 2e-4 in theta."""
    a, d, thr, ths = 2.0, 1.0, 0.05, 0.40
    ks, iz = 1e-5, 1e-6
    rain = [(0.0, 4e-6), (1800.0, 8e-6)]
    pb = problem(slope=0.0, z_max=1.5, water_table=d, Ks=ks, theta_s=ths, theta_r=thr,
                 alpha=a, Iz=iz, rain=rain)
    core = sy.Core(pb, 20)
    soil = hydro.Gardner(theta_r=thr, theta_s=ths, alpha=a, Ks=ks)

    def h0(z):
        return np.log((iz + (ks - iz) * np.exp(-a * (d - z))) / ks) / a

    rp = hydro.RichardsProblem(L=d, soil=soil, h0=h0, rain=[(0.0, 4e-6 + iz),
                                                             (1800.0, 8e-6 + iz)], bottom=0.0)
    t_out = [900.0, 1800.0, 3600.0]
    sol = hydro.solve(rp, 3600.0, method="richards", nz=200, dt=5.0, t_eval=t_out)
    zc = sol.z[::10]
    for k, t in enumerate(t_out):
        K = core.conductivity(0, zc, t)
        theta = thr + (ths - thr) * K / ks
        err = np.max(np.abs(theta - sol.theta[k][::10]))
        assert err < 2e-4, (t, err)
        assert np.max(np.abs(theta - thr - (ths - thr) * np.exp(a * h0(zc)))) > 0.02  # wetted


def test_splitting_a_period_changes_nothing():
    z = np.linspace(0.0, 2.0, 21)
    one = sy.Core(problem(), 25)
    two = sy.Core(problem(rain=[(0.0, 1e-5), (2000.0, 1e-5), (3600.0, 3e-5), (5400.0, 0.0)]),
                  25)
    for t in [1000.0, 3000.0, 6000.0, 12000.0]:
        np.testing.assert_allclose(two.conductivity(0, z, t), one.conductivity(0, z, t),
                                   rtol=1e-12, atol=1e-20)


def test_basal_flux_and_depth_integral_close_the_water_balance():
    """int_0^t q_b ds = int_0^t q_top ds - int_0^d (K - K_A) dZ / Ks * Delta theta ... in K
    units: the storage is Delta theta / Ks int (K - K_A) dZ."""
    core = sy.Core(problem(), 25)
    u = core._units[0]
    t = 12000.0
    s = np.linspace(0.0, t, 24001)
    qb = core.base_flux(0, s)
    out = np.sum(0.5 * (qb[1:] + qb[:-1]) * np.diff(s))
    q_in = 2e-7 * t + 1e-5 * 3600.0 + KS * 1800.0  # q_n = I_n + Iz (rain above Ks capped)
    z = np.array([0.0])
    kint = core._superpose(lambda x: u.integral(z, x), 0, np.array([t]))[0, 0]
    stored = 0.35 * kint / KS  # Delta theta int (K - K_A) dZ / Ks
    assert abs(q_in - out - stored) < 1e-6 * q_in
    assert stored > 0.5 * q_in  # most of the rain is still above the water table


def test_water_table_rise_fills_the_excess_volume():
    pb = problem(flow="hydro", base="infinite")  # no drainage: the rise is large
    core = sy.Core(pb, 25)
    u = core._units[0]
    s = np.linspace(0.0, 14400.0, 801)
    h = core.water_table_rise(0, s)
    ex = np.maximum(core.base_flux(0, s), 0.0)
    vol = np.sum(0.5 * (ex[1:] + ex[:-1]) * np.diff(s)) - 2e-7 * 14400.0
    zw = np.array([2.0 - h[-1]])
    kint = core._superpose(lambda x: u.integral(zw, x), 0, s[-1:])[0, 0]
    ka = 2e-7 * h[-1] + (KS - 2e-7) * (1 - math.exp(-u.a * h[-1])) / u.a
    filled = 0.35 * (h[-1] - (ka + kint) / KS)
    assert h[-1] > 0.05 and np.all(np.diff(h) >= -1e-12)
    assert abs(filled - vol) < 1e-2 * vol


def test_head_step_response_images_and_modes_agree():
    Z = np.linspace(2.0, 2.5, 11)
    D1, d, zb = 7e-5, 2.0, 2.5
    for tau in [0.3, 0.9, 1.0 + 1e-9, 3.0]:
        s = tau * 0.25 / D1
        lo = sy.head_step_response(Z, np.array([s * (1 - 1e-12)]), D1, d, zb)[0]
        np.testing.assert_allclose(lo[0], 1.0, atol=1e-12)
        hi = sy.head_step_response(Z, np.array([s]), D1, d, zb)[0]
        np.testing.assert_allclose(lo, hi, atol=1e-9)
    # s around tau = 1 crosses the switch between the two sums
    a = sy.head_step_response(Z, np.array([0.25 / D1 * (1 - 1e-9)]), D1, d, zb)
    b = sy.head_step_response(Z, np.array([0.25 / D1 * (1 + 1e-9)]), D1, d, zb)
    np.testing.assert_allclose(a, b, atol=1e-8)
    inf = sy.head_step_response(Z, np.array([100.0]), D1, d, None)[0]
    np.testing.assert_allclose(sy.head_step_response(Z, np.array([100.0]), D1, d, 10.0)[0],
                               inf, atol=1e-12)


def test_heads_water_table_and_beta_line():
    pb = problem(flow="hydro", base="infinite")
    core = sy.Core(pb, 25)
    z = core.nodes[0]
    np.testing.assert_allclose(core.psi[:, 0][z >= 2.0], (z - 2.0)[z >= 2.0], atol=1e-15)
    core.step(14400.0)
    h = core.rise[0]
    zw = 2.0 - h
    psi = core.psi[:, 0]
    sel = (z >= zw) & (z <= 2.0)
    np.testing.assert_allclose(psi[sel], z[sel] - zw)
    assert np.all(psi <= z + 1e-15) and np.all(psi[z < zw] <= 0)
    assert np.all(core.theta[:, 0][z >= zw] == 0.4) and np.all(core.theta[:, 0][z < zw] < 0.4)
    quirk = sy.Core(pb, 25, trigrs_quirks=True)
    quirk.step(14400.0)
    deep = z > 2.0
    # TRIGRS's rise (item 4) is smaller, and applied whole as one step at t = 0
    hq = quirk.rise[0]
    assert 0 < hq < h / 10
    R = sy.head_step_response(z, np.array([14400.0]), iverson.diffusivity(pb)[0], 2.0, None)[0]
    np.testing.assert_allclose(quirk.psi[deep, 0], np.minimum(z[deep] - 2.0 + hq * R[deep],
                                                              z[deep]), atol=1e-12)


def test_fringe_and_saturated_cells_take_iverson():
    pb = problem(water_table=np.array([0.2, 2.0, 2.0]), alpha=np.array([3.5, 3.5, 0.0]))
    core = sy.Core(pb, 25)
    core.step(3000.0)
    sat = hydro.SlopeProblem(**{**BASE, "theta_r": None, "alpha": None,
                                "water_table": np.array([0.2, 2.0, 2.0])})
    np.testing.assert_array_equal(core.psi[:, 2], iverson.pressure_head(sat, core.nodes,
                                                                        3000.0)[2])
    # the fringe cell: Iverson with the surface flux ratio (I_1 + Iz) / Ks
    ratio = hydro.SlopeProblem(**{**BASE, "theta_r": None, "alpha": None, "water_table": 0.2,
                                  "rain": [(0.0, 1e-5 + 2e-7)]})
    np.testing.assert_allclose(core.psi[:, 0], iverson.pressure_head(
        ratio, core.nodes[0], 3000.0)[0], atol=1e-14)
    assert np.any(core.psi[:, 1] < 0)
    # TRIGRS's ivestp / svgstp take the rain ratio I_1 / Ks, without the background offset
    quirk = sy.Core(pb, 25, trigrs_quirks=True)
    quirk.step(3000.0)
    rain = hydro.SlopeProblem(**{**BASE, "theta_r": None, "alpha": None, "water_table": 0.2,
                                 "rain": [(0.0, 1e-5)]})
    np.testing.assert_allclose(quirk.psi[:, 0], iverson.pressure_head(
        rain, core.nodes[0], 3000.0)[0], atol=1e-14)
    assert np.all(quirk.psi[:, 0] <= core.psi[:, 0]) and np.any(quirk.psi[:, 0] < core.psi[:, 0])


def test_stepper_and_solve_carry_the_head():
    pb = problem()
    sol = hydro.solve(pb, 9000.0, method="srivastava-yeh", nz=25, t_eval=[0.0, 3600.0, 9000.0])
    assert sol.pressure_head.shape == (3, 26) and sol.theta.shape == (3, 26)
    st = hydro.Stepper("srivastava-yeh", pb, nz=25)
    st.advance(9000.0)
    np.testing.assert_array_equal(st.pressure_head, sol.pressure_head[-1:])
    assert "srivastava-yeh" in hydro.methods(pb, 10.0)
    assert "srivastava-yeh" not in hydro.methods(problem(theta_r=None, alpha=None), 10.0)
    with pytest.raises(ValueError, match="Iz < 0"):
        hydro.Stepper("srivastava-yeh", problem(Iz=-1e-7), nz=10)
    with pytest.raises(ValueError, match="^background_offset="):
        hydro.Stepper("srivastava-yeh", pb, nz=10, background_offset="yes")


def test_without_the_water_table_rise_the_table_stays_and_the_unsaturated_zone_is_the_same():
    """water_table_rise=False (TRIGRS's llus = F): no rise, hydrostatic below the initial
    table, and above it the same heads as with the rise where the rise has not reached."""
    pb = problem()
    on, off = sy.Core(pb, 25), sy.Core(pb, 25, water_table_rise=False)
    for c in (on, off):
        c.step(14400.0)
    assert on.rise[0] > 1e-2 and off.rise[0] == 0.0
    z = off.nodes[0]
    d = pb.cells("water_table")[0]
    below = z >= d
    np.testing.assert_allclose(off.psi[below, 0], pb.beta[0] * (z[below] - d), atol=1e-14)
    above = z < d - on.rise[0]
    np.testing.assert_array_equal(off.psi[above, 0], on.psi[above, 0])
    with pytest.raises(ValueError, match="^water_table_rise="):
        hydro.Stepper("srivastava-yeh", pb, nz=10, water_table_rise=1)


# --- trigrs_quirks: TRIGRS 2.1's own approximations (module docstring, item 4) -----------------
RUN = dict(trigrs_quirks=True, run_time=14400.0, run_steps=16)  # tr_in_uf.txt's steps


def test_trigrs_rise_divides_the_volume_by_its_water_table_node():
    """The uf column (d = 2.0 m on a node, 0.1 m steps, late-time last period at 14400 s):
    TRIGRS's fillable porosity at the water-table node is Delta theta (Z_max - d) (its
    transmissivity of the saturated zone there), so its rise is 0.1 V / (0.35 x 0.5); with
    the numerical porosity (lany = F) it interpolates between the nodes 1.9 and 2.0 m."""
    pb = problem()
    q = sy.Core(pb, 25, **RUN)
    q.step(14400.0)
    v = q.trigrs_volume(0, 14400.0)
    exact_v = q.excess_volume(0, np.linspace(0.0, 14400.0, 401))[-1]
    assert 0.99 * exact_v < v < exact_v  # its basal flux on half steps, zero while early
    np.testing.assert_allclose(q.rise[0], 0.1 * v / (0.35 * 0.5), rtol=1e-12)
    n = sy.Core(pb, 25, fillable_porosity="numeric", **RUN)
    n.step(14400.0)
    k = n.conductivity(0, np.array([1.9]), 14400.0)[0]
    vf = 0.35 * (0.1 - 0.1 * (k + KS) / (2 * KS))  # the trapezoid of K from 1.9 to 2.0 m
    np.testing.assert_allclose(n.rise[0], 0.1 * v / vf, rtol=1e-12)
    exact = sy.Core(pb, 25)
    exact.step(14400.0)
    assert q.rise[0] < n.rise[0] < exact.rise[0]
    with pytest.raises(ValueError, match="^fillable_porosity="):
        hydro.Stepper("srivastava-yeh", pb, nz=10, fillable_porosity="numerical")


def test_trigrs_head_step_response_late_time_form():
    """Past sqrt(D1 s)/L^2 > 5 TRIGRS's pstpf sums 1 - 4/pi sum (-1)^(n-1)
    exp(-(2n-1)^2 pi^2 sqrt(D1 s)/(4 L^2)) cos((2n-1) pi (Z/L - 1)/2)/(2n-1); before it, the
    image sum, as the exact response."""
    D1, d, zb = 3.2e-5, 0.41, 0.67
    L = zb - d
    Z = np.linspace(d, zb, 6)
    s_late = (5.5 * L * L) ** 2 / D1
    late = sy.head_step_response(Z, np.array([s_late]), D1, d, zb, trigrs=True)[0]
    ts = math.sqrt(D1 * s_late) / L**2
    hand = 1 - 4 / math.pi * np.exp(-math.pi**2 * ts / 4) * np.cos(math.pi * (Z / L - 1) / 2)
    np.testing.assert_allclose(late, hand, atol=1e-15)
    s_early = (4.5 * L * L) ** 2 / D1
    np.testing.assert_allclose(
        sy.head_step_response(Z, np.array([s_early]), D1, d, zb, trigrs=True),
        sy.head_step_response(Z, np.array([s_early]), D1, d, zb), atol=0)
    exact = sy.head_step_response(Z, np.array([3600.0]), D1, d, zb)[0]
    trg = sy.head_step_response(Z, np.array([3600.0]), D1, d, zb, trigrs=True)[0]
    assert np.max(np.abs(trg - exact)) > 1e-2  # the grid cell where it mattered (g_uf, 3600 s)


def test_trigrs_smoothing_near_the_initial_water_table():
    """pstpf's smoothing: from the last node above the water table up over int(1/alpha/dz)
    nodes, a head above the one of the node below takes it; the cap at the beta line first."""
    pb = problem()
    q = sy.Core(pb, 25, **RUN)
    z = q.nodes[0]
    beta = float(pb.beta[0])
    psi = np.where(z < 2.0, -0.5 + 0.2 * z, beta * (z - 2.0))
    psi[17] = -0.05  # z = 1.7 m: above the nodes below it
    psi[15] = -0.01  # z = 1.5 m: beyond the 2 nodes (1/alpha = 0.29 m) above 1.9 m
    out = q._trigrs_smoothed(0, psi.copy(), beta)
    assert out[17] == psi[18] and out[15] == psi[15]
    np.testing.assert_array_equal(np.delete(out, 17), np.minimum(np.delete(psi, 17),
                                                                  beta * np.delete(z, 17)))


def test_unit_series_in_closed_form_equals_the_quadrature_of_richards_exact():
    """unit_series (every cell at once: bisection roots, closed-form coefficients) equals the
    GardnerInfiltration series (brentq roots, Gauss-Legendre coefficients) it replaces."""
    from hydro.richards_exact import GardnerInfiltration
    from hydro.richards_problem import Gardner

    a = np.array([0.4, 2.35, 5.8])
    d = np.array([3.9, 2.0, 0.35])
    lam, c = sy.unit_series(a, d, 200)
    for k in range(a.size):
        soil = Gardner(theta_r=0.05, theta_s=0.4, alpha=a[k], Ks=KS)
        g = GardnerInfiltration(soil, d[k], 0.25 * KS, 0.75 * KS, bottom=0.0, terms=200)
        np.testing.assert_allclose(lam[k], g.lam, rtol=1e-14)
        np.testing.assert_allclose(c[k], g.c / (0.5 * KS), rtol=0, atol=1e-13)
