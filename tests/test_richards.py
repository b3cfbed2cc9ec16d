"""Method "richards": the mixed-form Richards equation against the exact Gardner solution.

Reference: hydro.richards_exact (Kirchhoff transform of the Gardner model, Srivastava & Yeh
1991, derived there for z downwards, free drainage or a fixed head at the bottom). Facts
checked: the reference itself (initial state, surface flux condition, steady limit), second
order in space and first in time (backward Euler), water balance closure to round-off, the
extremes (very dry soil, a sharp front, ponding on and off), the step-cut path and its error,
bit-identical resume.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydro
from hydro import richards
from hydro.richards_exact import GardnerInfiltration, steady_head
from hydro.stepper import Stepper
from hydro.verify import fit_order

GARDNER = hydro.Gardner(theta_r=0.05, theta_s=0.45, alpha=2.0, Ks=1.0)
LOAM = hydro.VanGenuchten(theta_r=0.065, theta_s=0.41, alpha=7.5, n=1.89, Ks=1.061)
T = 0.25


def fixed(nz: int, dt: float, pb, **kw) -> Stepper:
    """A stepper with fixed sub-steps dt."""
    return Stepper("richards", pb, nz=nz, dt=T, dt_init=dt, adapt=False, **kw)


# --- problem and soil models -----------------------------------------------------------------
@pytest.mark.parametrize("kw, name", [
    (dict(theta_r=0.5, theta_s=0.4), "theta_s"), (dict(n=1.0), "n"), (dict(Ks=0.0), "Ks"),
    (dict(alpha=-1.0), "alpha"), (dict(theta_r=-0.1), "theta_r")])
def test_van_genuchten_validation_names_the_field(kw, name):
    base = dict(theta_r=0.065, theta_s=0.41, alpha=7.5, n=1.89, Ks=1.0)
    with pytest.raises(ValueError, match=f"^{name}="):
        hydro.VanGenuchten(**{**base, **kw})


def test_problem_validation_names_the_field():
    with pytest.raises(ValueError, match="^Ks="):
        hydro.Gardner(0.05, 0.45, 1.0, Ks=float("nan"))
    for kw, name in [(dict(L=0), "L"), (dict(rain=[(1.0, 1.0), (0.5, 0.0)]), "rain"),
                     (dict(rain=[(0.0, -1.0)]), "rain"), (dict(h0="dry"), "h0"),
                     (dict(bottom="closed"), "bottom"), (dict(ponding_depth=-1), "ponding_depth"),
                     (dict(soil=1.0), "soil")]:
        with pytest.raises(ValueError, match=f"^{name}="):
            hydro.RichardsProblem(**{**dict(L=1.0, soil=GARDNER, h0=-1.0), **kw})
    pb = hydro.RichardsProblem(L=1.0, soil=GARDNER, h0=[(0.0, -2.0), (1.0, 0.0)],
                               rain=[(0.0, 0.0), (1.0, 2.0), (3.0, 0.0)])
    assert pb.rain_duration == 3.0 and pb.intensity(0.5) == 0 and pb.intensity(1.0) == 2.0
    np.testing.assert_allclose(pb.initial_head(np.array([0.0, 0.5, 1.0])), [-2.0, -1.0, 0.0])


@pytest.mark.parametrize("soil", [LOAM, GARDNER], ids=["vg", "gardner"])
def test_soil_derivatives_are_those_of_theta_and_K(soil):
    h = -np.logspace(-3, 0.5, 40)  # (drier: the difference quotients lose digits)
    th, k, c, dk = soil.evaluate(h)
    eps = 1e-6 * np.abs(h)
    thp, kp, _, _ = soil.evaluate(h + eps, derivatives=False)
    thm, km, _, _ = soil.evaluate(h - eps, derivatives=False)
    np.testing.assert_allclose(c, (thp - thm) / (2 * eps), rtol=1e-6)
    np.testing.assert_allclose(dk, (kp - km) / (2 * eps), rtol=1e-6)
    th0, k0, c0, dk0 = soil.evaluate(np.array([0.0, 1.0]))
    assert np.all(th0 == soil.theta_s) and np.all(k0 == soil.Ks) and not np.any(c0)
    np.testing.assert_allclose(soil.head(th), h, rtol=1e-9)


def test_only_richards_applies_to_a_richards_problem():
    pb = hydro.RichardsProblem(L=1.0, soil=GARDNER, h0=-1.0, rain=[(0.0, 0.5)])
    assert hydro.methods(pb) == ["richards"]
    assert richards.applies(hydro.FractalProblem(L=1, D=1, alpha=1, beta=2, a=1)) is not None
    assert "richards" not in hydro.methods(hydro.FractalProblem(L=1, D=1, alpha=1, beta=2, a=1))
    with pytest.raises(ValueError, match="options="):
        Stepper("richards", pb, nz=10, dt=0.1, corrector="solve")


# --- the exact solution ----------------------------------------------------------------------
@pytest.mark.parametrize("bottom", ["free", 0.0])
def test_exact_solution_is_one(bottom):
    """The series starts from the initial steady state, meets the surface flux condition
    K - K_z/alpha = qB and the bottom condition, and tends to the steady state of qB."""
    ex = GardnerInfiltration(GARDNER, 1.0, 0.1, 0.9, bottom)
    z = np.linspace(0.0, 1.0, 41)
    k0 = GARDNER.Ks * np.exp(GARDNER.alpha * ex.problem().initial_head(z))
    # (outside the surface boundary layer of width ~ sqrt(Dk t), where the flux already acts)
    np.testing.assert_allclose(ex.conductivity(z, 1e-5)[1:], k0[1:], atol=1e-3)
    for t in (0.02, 0.1, 0.3):
        e = 1e-5
        kz = (ex.conductivity(np.array([e]), t) - ex.conductivity(np.array([0.0]), t))[0] / e
        kz2 = (-3 * ex.conductivity(np.array([0.0]), t) + 4 * ex.conductivity(np.array([e]), t)
               - ex.conductivity(np.array([2 * e]), t))[0] / (2 * e)
        q0 = ex.conductivity(np.array([0.0]), t)[0] - kz2 / GARDNER.alpha
        assert abs(q0 - 0.9) < 1e-6, (t, q0, kz)
        kL = ex.conductivity(np.array([1.0 - e, 1.0]), t)
        if bottom == "free":
            assert abs(kL[1] - kL[0]) / e < 1e-4  # dK/dz = 0: unit gradient
        else:
            assert abs(kL[1] - GARDNER.Ks) < 1e-12
    steady = GARDNER.Ks * np.exp(GARDNER.alpha * steady_head(GARDNER, 1.0, 0.9, bottom, z))
    np.testing.assert_allclose(ex.conductivity(z, 20.0), steady, atol=1e-12)


@pytest.mark.parametrize("bottom", ["free", 0.0])
def test_second_order_in_space_and_balance_closes(bottom):
    """dt = 0.25/nz^2 (time error below the space error): errors fall 4x per halving."""
    ex = GardnerInfiltration(GARDNER, 1.0, 0.1, 0.9, bottom)
    pb = ex.problem()
    errs, hs = [], []
    for nz in (10, 20, 40):
        st = fixed(nz, T / nz**2, pb)
        st.advance(T)
        errs.append(float(np.max(np.abs(st.theta[0] - ex.theta(st.z, T)))))
        hs.append(1.0 / nz)
        b = st.stats()["balance"]
        assert b["closure_relative"] < 1e-10, b
        assert b["offered"] == pytest.approx(0.9 * T, rel=1e-13)
        assert b["runoff"] == pytest.approx(0.0, abs=1e-15)
    order = fit_order(hs, errs)
    assert 1.9 < order < 2.1, (errs, order)
    assert errs[-1] < 1e-4


def test_first_order_in_time():
    ex = GardnerInfiltration(GARDNER, 1.0, 0.1, 0.9, "free")
    pb = ex.problem()
    errs, dts = [], (0.02, 0.01, 0.005)
    for dt in dts:
        st = fixed(200, dt, pb)
        st.advance(T)
        errs.append(float(np.max(np.abs(st.theta[0] - ex.theta(st.z, T)))))
    order = fit_order(dts, errs)
    assert 0.9 < order < 1.1, (errs, order)


def test_picard_reaches_the_newton_solution():
    pb = GardnerInfiltration(GARDNER, 1.0, 0.1, 0.9, "free").problem()
    a, b = fixed(20, 0.01, pb), fixed(20, 0.01, pb, iteration="picard", max_iter=200)
    a.advance(0.1)
    b.advance(0.1)
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-11)
    assert b.stats()["iterations"] > a.stats()["iterations"]


def test_adaptive_default_is_accurate_and_lands_on_every_exchange():
    ex = GardnerInfiltration(GARDNER, 1.0, 0.1, 0.9, "free")
    st = Stepper("richards", ex.problem(), nz=40, dt=0.01)
    for j in range(1, 26):
        st.advance(0.01 * j)
        assert st._core.tstar == st.time
    assert np.max(np.abs(st.theta[0] - ex.theta(st.z, T))) < 5e-3
    assert st.stats()["closure_relative_max"] < 1e-10


# --- extremes --------------------------------------------------------------------------------
def _dry_burst(h0: float, soil=LOAM, nz: int = 40):
    """A burst of rain at twice Ks on dry soil for 0.1, dry until 0.15, then a light rain."""
    return hydro.RichardsProblem(L=1.0, soil=soil, h0=h0,
                                 rain=[(0.0, 2.0 * soil.Ks), (0.1, 0.0), (0.15, 0.2 * soil.Ks),
                                       (0.2, 0.0)])


@pytest.mark.parametrize("h0", [-100.0, -1e4], ids=["dry", "very-dry"])
def test_very_dry_soil_sharp_front_ponding_on_and_off(h0):
    pb = _dry_burst(h0)
    st = Stepper("richards", pb, nz=40, dt=0.01)
    core = st._core
    seen = []
    for j in range(1, 31):
        st.advance(0.01 * j)
        seen.append(bool(core.ponded[0]))
        th = st.theta
        assert np.all(np.isfinite(th))
        assert np.all(th >= LOAM.theta_r - 1e-12) and np.all(th <= LOAM.theta_s + 1e-12)
    # ponded during the burst (rain twice Ks), off after it and during the light rain
    assert seen[5] and not any(seen[10:]), seen
    s = st.stats()
    assert s["switches"] >= 2
    b = s["balance"]
    assert b["runoff"] > 0.01 and b["infiltrated"] < b["offered"]
    assert b["offered"] == pytest.approx(0.1 * 2 * LOAM.Ks + 0.05 * 0.2 * LOAM.Ks, rel=1e-12)
    assert b["closure_relative"] < 1e-10, b
    # a sharp front: the wetted top and the dry bottom differ by most of the pore space
    assert th[0, 0] - th[0, -1] > 0.5 * (LOAM.theta_s - LOAM.theta_r)
    assert th[0, -1] < LOAM.theta_r + 0.01


def test_ponding_infiltration_is_below_the_rain_and_fixed_head_bottom_balance():
    soil = hydro.Gardner(0.05, 0.45, 2.0, 1.0)
    pb = hydro.RichardsProblem(L=1.0, soil=soil, h0=lambda z: z - 1.0, rain=[(0.0, 3.0)],
                               bottom=0.0, ponding_depth=0.01)
    st = Stepper("richards", pb, nz=20, dt=0.05)
    st.advance(2.0)
    core = st._core
    assert core.ponded[0] and core.h[0, 0] == 0.01
    b = st.stats()["balance"]
    # late on the column is saturated: the infiltration is the saturated flow Ks (1 + hp/L)
    assert b["closure_relative"] < 1e-10, b
    assert 0 < b["infiltrated"] < b["offered"] and b["runoff"] > 0
    np.testing.assert_allclose(core.theta[:, 0], soil.theta_s)


def test_step_cut_then_clear_error_and_no_nan():
    pb = _dry_burst(-100.0)
    st = Stepper("richards", pb, nz=20, dt=0.01, dt_init=0.01, max_iter=5)
    st.advance(0.01)  # cut steps succeed: rejected, then done
    assert st.stats()["rejected"] > 0
    # one Newton iteration cannot reach tol on the first rain step; dt_min stops the cuts
    bad = Stepper("richards", pb, nz=20, dt=0.01, max_iter=1, dt_min=1e-3)
    before = bad.theta.copy()
    with pytest.raises(richards.RichardsConvergenceError, match=r"t=0 in base column 0.*dt_min"):
        bad.advance(0.01)
    assert np.array_equal(bad.theta, before) and np.all(np.isfinite(bad.theta))


# --- resume ----------------------------------------------------------------------------------
@pytest.mark.parametrize("noise", [None, hydro.Noise(0.01, seed=2)], ids=["plain", "noise"])
def test_state_round_trip_is_bit_identical(noise):
    pb = _dry_burst(-10.0)
    kw = dict(ncol=3, nz=20, dt=0.01, noise=noise)
    straight = Stepper("richards", pb, **kw)
    first = Stepper("richards", pb, **kw)
    for j in range(1, 8):
        straight.advance(0.01 * j)
        first.advance(0.01 * j)
    saved = first.state()
    assert all(isinstance(v, (np.ndarray, int, float, bool)) for v in saved.values())
    resumed = Stepper("richards", pb, **kw)
    resumed.load_state(saved)
    for j in range(8, 16):
        straight.advance(0.01 * j)
        resumed.advance(0.01 * j)
    assert np.array_equal(straight.theta, resumed.theta)
    assert straight.stats() == resumed.stats()
    assert straight.base_theta.shape[1] == (3 if noise else 1)


def test_solve_drives_richards_like_the_stepper():
    """hydro.solve takes a RichardsProblem: its one loop over the core gives the Stepper's
    profiles at the output times (both land exactly on them)."""
    from hydro.richards_problem import Gardner, RichardsProblem

    pb = RichardsProblem(L=1.0, soil=Gardner(theta_r=0.05, theta_s=0.45, alpha=2.0, Ks=1.0),
                         h0=-1.0, rain=[(0.0, 0.5), (0.2, 0.0)])
    assert hydro.methods(pb) == ["richards"]
    sol = hydro.solve(pb, 0.3, method="richards", nz=20, dt=0.01, t_eval=[0.1, 0.3])
    st = hydro.Stepper("richards", pb, ncol=1, nz=20, dt=0.01)
    for i, t in enumerate((0.1, 0.3)):
        st.advance(t)
        np.testing.assert_allclose(sol.theta[i], st.theta[0], rtol=0, atol=1e-12)
    assert np.all((sol.theta >= 0.05 - 1e-12) & (sol.theta <= 0.45 + 1e-12))


def test_noise_on_dry_soil_stays_within_the_bounds_and_the_balance_closes(monkeypatch):
    """A strong noise on soil near theta_r: the sink is scaled by Se, the source by 1 - Se, so
    theta stays in [theta_r, theta_s], the solver converges and the balance (source included)
    closes; the raw sink asks for water that is not there and no head solves the step."""
    pb = hydro.RichardsProblem(L=1.0, soil=LOAM, h0=-100.0)
    kw = dict(ncol=4, nz=20, dt=0.01, noise=hydro.Noise(0.5, seed=3), dt_min=1e-6)
    st = Stepper("richards", pb, **kw)
    for j in range(1, 21):
        st.advance(0.02 * j)
        assert np.all(st.theta >= LOAM.theta_r) and np.all(st.theta <= LOAM.theta_s)
    b = st._core.balance()
    assert np.all(np.abs(b["source"]) > 1e-4) and np.all(b["closure_relative"] < 1e-10), b
    monkeypatch.setattr(richards.Core, "_bounded_source", lambda self, d, th: d)
    raw = Stepper("richards", pb, **kw)
    with pytest.raises(richards.RichardsConvergenceError):
        for j in range(1, 21):
            raw.advance(0.02 * j)


def test_van_genuchten_conductivity_of_very_dry_soil_is_exact():
    """Far on the dry side (x = (alpha|h|)^n >> 1) 1 - (1 - Se^(1/m))^m = m/x (1 + O(1/x)), so
    K = Ks Se^l (m/x)^2 to round-off: the evaluation keeps that (1 - s^m with s rounded to 1
    would not); and absurd heads (a Newton iterate) give K = Se = 0, finite derivatives."""
    soil = hydro.VanGenuchten(theta_r=0.05, theta_s=0.45, alpha=1.5, n=3.0, Ks=2.0, l=2.0)
    h = -np.array([1e5, 1e6, 1e8])
    x = (1.5 * -h) ** 3.0
    m = 1.0 - 1.0 / 3.0
    se = (1.0 + x) ** -m
    _, k, c, dk = soil.evaluate(h)
    np.testing.assert_allclose(k, 2.0 * se**2 * (m / x) ** 2, rtol=1e-12)
    th, k, c, dk = soil.evaluate(np.array([-1e200]))
    assert th[0] == soil.theta_r and k[0] == 0 and np.isfinite(c[0]) and np.isfinite(dk[0])
