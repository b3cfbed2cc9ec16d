"""The "abm" backend: agreement with the analytic solution, measured orders, stability limits,
maximum principle, water balance after the rain, the noise path."""

import itertools
import math

import numpy as np
import pytest

import hydro
from hydro import abm
from hydro.abm import Core
from hydro.analytic import theta as exact
from hydro.grid import make_grid


def _pb(**kw):
    base = dict(L=2.0, D=0.5, alpha=1.0, beta=2.0, a=1.0)
    base.update(kw)
    return hydro.FractalProblem(**base)


def _err(pb, nz, dt, t_eval, **opt):
    sol = hydro.solve(pb, float(t_eval[-1]), method="abm", nz=nz, dt=dt, t_eval=t_eval, **opt)
    ref = np.array([exact(pb, sol.z, t) for t in sol.t])
    return float(np.max(np.abs(sol.theta - ref)))


@pytest.mark.parametrize("beta", [2.0, 1.6, 2.5])
@pytest.mark.parametrize("alpha", [1.0, 0.75, 0.5, 1 / 3])
@pytest.mark.parametrize("d, d_rate", [(0.5, 0.0), (0.0, 0.5)])
def test_matches_analytic_fig2_and_fig3_cases(alpha, beta, d, d_rate):
    # L = 2 so beta changes L* = L^{beta/2}; outputs over t in [0.1, 1] (theta scale ~1).
    pb = _pb(alpha=alpha, beta=beta, d=d, d_rate=d_rate)
    te = np.linspace(0.1, 1.0, 10)
    e1 = _err(pb, 50, 1e-2, te)
    e2 = _err(pb, 100, 5e-3, te)
    # second order in (h*, dt*): e ~ C (h*^2 + dt*^2); with h*/L* = 1/50, dt* = 1e-2 the
    # measured constants give ~1e-4..6e-4, so 1e-3 is the resolution's budget, and halving both
    # steps must cut the error by ~4
    assert e1 < 1e-3
    assert 3.3 < e1 / e2 < 4.8


def _slope(hs, errs):
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


@pytest.mark.parametrize("alpha, beta", [(1.0, 2.0), (0.5, 2.5)])
def test_space_order_two(alpha, beta):
    pb = _pb(alpha=alpha, beta=beta, d=0.3, d_rate=0.2)
    nzs = [8, 16, 32, 64]
    errs = [_err(pb, nz, 2e-4, [0.5]) for nz in nzs]  # dt* tiny: time error ~1e-8
    assert 1.85 < _slope(1.0 / np.array(nzs, float), errs) < 2.15


def _self_diff(pb, nz, dts, t_end, **opt):
    sols = [hydro.solve(pb, t_end, method="abm", nz=nz, dt=dt, t_eval=[t_end], **opt).theta[-1]
            for dt in dts]
    return [float(np.max(np.abs(a - b))) for a, b in zip(sols[:-1], sols[1:], strict=True)]


@pytest.mark.parametrize("alpha, t_end, d", [(1.0, 0.5, 0.3), (0.5, 0.01, 0.0),
                                             (1 / 3, 1e-3, 0.0), (0.5, 0.5, 0.3)])
def test_time_order_two(alpha, t_end, d):
    # self-convergence in dt* at fixed fine nz (space error cancels); short windows near t = 0
    # for alpha < 1 where the surface data a t*^{1/alpha} are the least smooth; d > 0 checks
    # that Rannacher start-up keeps order 2 with the incompatible initial corner
    pb = _pb(L=1.0, alpha=alpha, d=d)
    dts = [t_end / n for n in (20, 40, 80, 160)]
    diffs = _self_diff(pb, 200, dts, t_end)
    order = _slope(np.array(dts[:-1]), diffs)
    assert 1.8 < order < 2.3


@pytest.mark.parametrize("corrector", ["pece", "iterate"])
def test_explicit_correctors_time_order_two(corrector):
    pb = _pb(L=1.0, alpha=0.75, d_rate=0.5)
    dts = [1e-3, 5e-4, 2.5e-4]  # r = D dt*/h*^2 <= 0.4 at nz = 20
    diffs = _self_diff(pb, 20, dts, 0.3, corrector=corrector)
    assert 1.8 < _slope(np.array(dts[:-1]), diffs) < 2.3


def _grows(corrector, nz, r, steps=300):
    pb = _pb(L=1.0, D=1.0, a=0.0)
    zs = np.linspace(0.0, 1.0, nz + 1)
    core = Core(pb, zs, zs.copy(), corrector)
    core.theta[1:-1, 0] = np.random.default_rng(1).uniform(-1, 1, nz - 1)
    dt = r / nz**2
    try:
        for _ in range(steps):
            core.step(core.tstar + dt)
    except FloatingPointError:  # "iterate" gives up when the fixed point does not contract
        return True
    return not np.max(np.abs(core.theta)) < 1.0


@pytest.mark.parametrize("corrector, limit", [("pece", 0.5), ("iterate", 0.5)])
def test_measured_stability_limits(corrector, limit):
    # theory (docs/model.md (ABM)): bounded for r cos^2(pi/2nz) <= limit, unbounded beyond
    nz = 40
    edge = limit / math.cos(math.pi / (2 * nz)) ** 2
    assert not _grows(corrector, nz, 0.97 * edge if corrector == "pece" else 0.38)
    assert _grows(corrector, nz, 1.05 * edge)
    assert not _grows("solve", nz, 1e4 * edge)


@pytest.mark.parametrize("corrector", ["pece", "iterate"])
def test_explicit_beyond_limit_refused(corrector):
    pb = _pb(L=1.0, D=1.0)
    with pytest.raises(ValueError, match=r"^dt=0.001 .*stability limit.*corrector='solve'"):
        hydro.solve(pb, 1.0, method="abm", nz=50, dt=1e-3, corrector=corrector)
    with pytest.raises(ValueError, match="^corrector="):
        hydro.solve(pb, 1.0, method="abm", nz=50, dt=1e-3, corrector="rk4")


@pytest.mark.parametrize("alpha, beta, D", itertools.product([0.1, 1.0], [1.1, 3.0],
                                                              [1e-3, 1e3]))
def test_maximum_principle_at_extremes(alpha, beta, D):
    for nz, (d, d_rate, rain) in itertools.product([2, 50, 10_000], [(0.0, 0.0, math.inf),
                                                                    (0.5, 0.0, math.inf),
                                                                    (0.5, 0.3, 0.5)]):
        pb = _pb(D=D, alpha=alpha, beta=beta, d=d, d_rate=d_rate, rain_duration=rain)
        dt = 0.25  # r up to D dt*/h*^2 ~ 1e10: far beyond the explicit limit 0.5
        g = make_grid(pb, 2.0, nz, dt)
        sol = hydro.solve(pb, 2.0, method="abm", nz=nz, dt=dt, t_eval=g.t)
        bound = np.array([pb.theta_max(t) for t in sol.t])[:, None]
        # rounding of the implicit solve grows like eps * (1 + 4 r): allow 1e-9 of the scale
        tol = 1e-9 * bound.max()
        assert sol.theta.min() >= -tol
        assert np.all(sol.theta <= bound + tol)


def test_after_rain_water_balance():
    Tr = 0.3
    pb = _pb(L=1.5, D=0.4, alpha=0.7, beta=2.4, rain_duration=Tr)
    nz, dt, t_end = 60, 2e-3, 1.5
    g = make_grid(pb, t_end, nz, dt)
    sol = hydro.solve(pb, t_end, method="abm", nz=nz, dt=dt, t_eval=g.t)
    h = g.dzstar
    after = g.tstar >= Tr**pb.alpha - 1e-15
    th = sol.theta[after]
    ts = g.tstar[after]
    # discrete law of the scheme (trapezoid corrector): mass in the trapezoid-weighted unknown
    # rows changes only by the discrete bottom flux D (theta_nz - theta_nz-1)/h
    w = np.full(nz + 1, h)
    w[0] = h / 2
    mass = th[:, :-1] @ w[:-1]
    flux = pb.D * (th[:, -1] - th[:, -2]) / h
    # exactness needs the full CN steps (Rannacher BE steps conserve with a one-sided rule)
    dm = np.diff(mass)[3:]
    assert np.allclose(dm, 0.5 * np.diff(ts)[3:] * (flux[3:-1] + flux[4:]), rtol=1e-9,
                       atol=1e-14)
    # continuous law: water leaves only at the bottom (theta(L) = 0), so the z*-integral
    # decreases, by the bottom flux integrated in t*; the trapezoid mass vs analytic solution
    xs = g.zstar / g.zstar[-1]
    ref_mass = [np.trapezoid(exact(pb, g.z, t), xs * g.zstar[-1]) for t in (0.5, 1.0, 1.5)]
    got = [np.interp(t**pb.alpha, ts, th @ np.r_[h / 2, np.full(nz - 1, h), h / 2])
           for t in (0.5, 1.0, 1.5)]
    assert np.all(np.diff(got) < 0)
    assert np.allclose(got, ref_mass, rtol=2e-3)
    # nothing exceeds the surface value reached when the rain stopped
    assert th.max() <= pb.a * Tr * (1 + 1e-12)


def test_after_rain_matches_analytic():
    pb = _pb(L=1.5, D=0.4, alpha=0.7, beta=2.4, d=0.2, d_rate=0.3, rain_duration=0.3)
    # from a few steps after the switch on (right after it the new surface layer is thinner
    # than h*: at t = 0.31 the error is 5.5e-3 at nz = 50 and converges more slowly there)
    te = np.array([0.35, 0.5, 1.0, 2.0])
    e1 = _err(pb, 50, 1e-2, te)
    e2 = _err(pb, 100, 5e-3, te)
    assert e1 < 2e-3
    assert 3.3 < e1 / e2 < 4.8


def test_singular_power_law_diffusivity_is_bounded():
    # D = D0 z^-gamma is infinite at the surface; the scheme never evaluates D(0)
    for gamma, rain in itertools.product([0.5, 1.5, 1.99], [math.inf, 0.4]):
        pb = _pb(D=hydro.PowerLaw(0.2, gamma), beta=2.5, rain_duration=rain, d=0.1)
        g = make_grid(pb, 1.0, 200, 0.01)
        sol = hydro.solve(pb, 1.0, method="abm", nz=200, dt=0.01, t_eval=g.t)
        bound = np.array([pb.theta_max(t) for t in sol.t])[:, None]
        assert np.all(np.isfinite(sol.theta))
        assert sol.theta.min() >= -1e-12 and np.all(sol.theta <= bound + 1e-12)
        # refining the grid changes the answer little: a bounded limit, not a blow-up
        coarse = hydro.solve(pb, 1.0, method="abm", nz=100, dt=0.01, t_eval=[1.0]).theta[-1]
        assert np.max(np.abs(coarse - sol.theta[-1, ::2])) < 0.05


def test_noise_single_mode_closed_form():
    # modes=1, frequency=0: delta = A sqrt(2) c cos(phi) sin(pi z/L) is constant in time; with
    # beta = 2, a = d = 0 it is an eigenfunction: theta = delta (1 - e^{-lam t*}) / lam with
    # lam = D pi^2 / L^2
    noise = hydro.Noise(0.7, seed=5, modes=1, frequency=0.0)
    pb = _pb(a=0.0, alpha=0.6, noise=noise)
    c, _, phi = noise.coefficients()
    amp = 0.7 * math.sqrt(2.0) * c[0] * math.cos(phi[0])
    lam = pb.D * (math.pi / pb.L) ** 2
    t = 0.8
    sol = hydro.solve(pb, t, method="abm", nz=100, dt=4e-3, t_eval=[t])
    ref = amp * (1 - math.exp(-lam * t**pb.alpha)) / lam * np.sin(math.pi * sol.z / pb.L)
    # spatial error of the discrete eigenvalue: (pi h/L)^2/12 ~ 1e-4 relative
    assert np.max(np.abs(sol.theta[-1] - ref)) < 3e-4 * abs(ref).max()


def test_applies():
    assert abm.applies(_pb()) is None
    frac = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    assert "FractalProblem" in abm.applies(frac)
