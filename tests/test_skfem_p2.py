"""The P2 / BDF2 backend ``skfem-p2`` (hydro.skfem_p2): accuracy against the Fourier series
eq. (5) (hydro.analytic), its own convergence orders, independence from ``abm``, the stepper
contract (state round trip, batched columns) and what it does at an under-resolved front.

References are the analytic solution evaluated pointwise (``hydro.analytic.theta``) at the
solution's nodes and output times.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydro
from hydro import analytic, skfem_p2
from hydro.stepper import Stepper, column_nodes
from hydro.verify import fit_order, max_error

L, D, A, T = 1.0, 0.5, 1.0, 0.5
TIMES = np.array([T / 2, T])


def fractal(**kw) -> hydro.FractalProblem:
    base = dict(L=L, D=D, alpha=1.0, beta=2.0, a=A, d_rate=1.0)
    base.update(kw)
    return hydro.FractalProblem(**base)


def error(sol: hydro.Solution) -> float:
    """max |theta - theta_series| over the nodes and output times of ``sol``."""
    ref = np.array([analytic.theta(sol.problem, sol.z, t) for t in sol.t])
    return float(np.max(np.abs(sol.theta - ref)))


def h_star(p: hydro.FractalProblem, nz: int) -> float:
    return p.L_star / nz


# beta = 2 (z* = z) and beta = 2.5 on L = 2 (z* = z^1.25 differs from z)
PROBLEMS = {"beta=2": fractal(), "beta=2.5": fractal(beta=2.5, L=2.0)}


def test_contract_and_refusals():
    """Module attributes of the stepper contract; eq. (1) and bad options are refused."""
    assert skfem_p2.BATCHED is True
    assert "skfem-p2" in hydro.METHODS
    assert skfem_p2.applies(fractal()) is None
    assert skfem_p2.applies(hydro.FractionalProblem(L=L, D=D, alpha=0.5, beta=2.0, a=A))
    zs, z = column_nodes(fractal(), 6)
    for bad in (dict(start=0), dict(start=True), dict(start=1.5), dict(lumped=True)):
        with pytest.raises(ValueError, match=next(iter(bad)) if "start" in bad else "options"):
            skfem_p2.make_core(fractal(), zs, z, None, dt=0.1, **bad)
    core = skfem_p2.make_core(fractal(), zs, z, None, dt=0.1)
    assert core.theta.shape == (7, 1) and core.u.shape == (13, 1)  # 2 nz + 1 dofs


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_matches_fourier_series(name):
    """nz = 20, dt = T/200: max error vs eq. (5) below 2e-5 (1 % of K_AGREE h*^2 of the
    second-order backends' bound), on an odd nz too (one element per cell, any nz)."""
    p = PROBLEMS[name]
    for nz in (20, 7):
        s = hydro.solve(p, T, method="skfem-p2", nz=nz, dt=T / 200, t_eval=TIMES)
        assert s.theta.shape == (2, nz + 1)
        assert error(s) < 0.01 * h_star(p, 20) ** 2 * (1 if nz == 20 else 200)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_space_order_above_three(name):
    """Space: nz = 3, 6, 12 with dt = T/4000 (BDF2 error ~1e-9, far below): P2 with nodal
    superconvergence, slope >= 3.3 (measured 3.87 at beta = 2 and 3.54 at beta = 2.5),
    where the second-order backends give 2."""
    p = PROBLEMS[name]
    nzs = (3, 6, 12)
    errs = [error(hydro.solve(p, T, method="skfem-p2", nz=nz, dt=T / 4000, t_eval=TIMES))
            for nz in nzs]
    order = fit_order([h_star(p, nz) for nz in nzs], errs)
    assert order >= 3.3, f"space order {order:.2f}, errors {errs}"


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_time_order_two(alpha):
    """Time: nz = 20 (space error < 1e-7), n = 20..160 steps, against the series: BDF2 is
    second order, slope in [1.8, 2.3]."""
    p = fractal(alpha=alpha)
    t_eval = np.linspace(T / 2, T, 6)
    ns = (20, 40, 80, 160)
    errs = [error(hydro.solve(p, T, method="skfem-p2", nz=20, dt=T / n, t_eval=t_eval))
            for n in ns]
    order = fit_order([T / n for n in ns], errs)
    assert 1.8 <= order <= 2.3, f"time order {order:.2f}, errors {errs}"


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_independent_of_abm(name):
    """dt = h* (the verification study's refinement): both converge at order >= 2 but with their
    own errors -- P2/BDF2 differs from abm by far more than round-off and its error is not
    abm's (abm and lumped P1 agree to 1e-15 for constant D; this backend must not)."""
    p = PROBLEMS[name]
    nzs = (10, 20, 40)
    e_p2, e_abm = [], []
    for nz in nzs:
        kw = dict(nz=nz, dt=h_star(p, nz) * T / p.L_star, t_eval=TIMES)
        s2 = hydro.solve(p, T, method="skfem-p2", **kw)
        sa = hydro.solve(p, T, method="abm", **kw)
        e_p2.append(error(s2))
        e_abm.append(error(sa))
        assert max_error(s2, sa) > 1e-3 * max(e_abm[-1], e_p2[-1]) + 1e-12
        assert abs(e_p2[-1] - e_abm[-1]) > 0.1 * e_abm[-1]
    hs = [h_star(p, nz) for nz in nzs]
    assert fit_order(hs, e_p2) >= 1.8  # 2.37 at beta = 2: the start-up error fades faster
    assert 1.8 <= fit_order(hs, e_abm) <= 2.3


def test_power_law_and_noise_agree_with_abm():
    """No analytic solution (D = D0 z^-0.5, noise): P2 and abm at nz = 40 agree to
    K h*^2 with K = 1 (both converge, independently, to the same solution)."""
    p = fractal(D=hydro.PowerLaw(D0=D, gamma=0.5), noise=hydro.Noise(0.5, seed=3))
    kw = dict(nz=40, dt=T / 400, t_eval=TIMES)
    s2 = hydro.solve(p, T, method="skfem-p2", **kw)
    sa = hydro.solve(p, T, method="abm", **kw)
    assert max_error(s2, sa) <= h_star(p, 40) ** 2
    # and the noise matters at that level (the comparison is not vacuous)
    s0 = hydro.solve(fractal(D=hydro.PowerLaw(D0=D, gamma=0.5)), T, method="skfem-p2", **kw)
    assert max_error(s2, s0) > 10 * h_star(p, 40) ** 2


def _steps(problem, n: int) -> np.ndarray:
    """t* nodes with the rain end on a node and one sliver step (ratio > OMEGA_MAX after it)."""
    ts = list(np.linspace(0.0, T**problem.alpha, n + 1))
    ts.insert(5, 0.5 * (ts[4] + ts[5]) - 0.45 * (ts[5] - ts[4]))  # 0.05 dt, then 0.95 dt
    return np.array(ts)


def test_state_round_trip_bit_identical():
    """step, state(), a fresh core, load_state, continue == stepping straight through, bit for
    bit: three noisy columns, across the end of the rain and a BDF2 restart at a step ratio
    above OMEGA_MAX (a sliver step), with the factor caches rebuilt from the state."""
    p = fractal(rain_duration=0.3, noise=hydro.Noise(0.3, seed=1))
    zs, z = column_nodes(p, 12)
    noises = [p.noise.for_column(i) for i in range(3)]
    ts = _steps(p, 40)
    straight = skfem_p2.make_core(p, zs, z, noises, dt=T / 40)
    for t1 in ts[1:]:
        straight.step(t1)
    for cut in (3, 5, 6, 24, 30):
        first = skfem_p2.make_core(p, zs, z, noises, dt=T / 40)
        for t1 in ts[1:cut + 1]:
            first.step(t1)
        s = first.state()
        fresh = skfem_p2.make_core(p, zs, z, noises, dt=T / 40)
        fresh.load_state({k: (v.copy() if isinstance(v, np.ndarray) else v)
                          for k, v in s.items()})
        for t1 in ts[cut + 1:]:
            fresh.step(t1)
        assert np.array_equal(fresh.theta, straight.theta), cut
        assert np.array_equal(fresh.u, straight.u) and fresh.tstar == straight.tstar
        assert fresh.stats() == straight.stats()
    assert straight.stats()["bdf2_steps"] > 0 and not straight.raining
    # the sliver forced a restart beyond the two start-up steps at t = 0 and at the rain end
    assert straight.stats()["be_half_steps"] == 2 * (2 + 2 + 1)


def test_batched_columns_match_single_columns():
    """A block of three noisy columns equals each column stepped alone (to 1e-14)."""
    p = fractal(noise=hydro.Noise(0.3, seed=2))
    zs, z = column_nodes(p, 10)
    noises = [p.noise.for_column(i) for i in range(3)]
    ts = np.linspace(0.0, T, 21)
    block = skfem_p2.make_core(p, zs, z, noises, dt=T / 20)
    alone = [skfem_p2.make_core(p, zs, z, [n], dt=T / 20) for n in noises]
    for t1 in ts[1:]:
        block.step(t1)
        for c in alone:
            c.step(t1)
    for i, c in enumerate(alone):
        np.testing.assert_allclose(block.theta[:, i], c.theta[:, 0], rtol=0, atol=1e-14)
    assert np.ptp(block.theta[5]) > 1e-3  # the columns do differ


def test_stepper_drives_it():
    """hydro.stepper.Stepper('skfem-p2') lands on requested times and matches solve() there."""
    p = fractal()
    st = Stepper("skfem-p2", p, ncol=2, nz=10, dt=T / 50, k=[1.0, 0.5])
    st.advance(T)
    s = hydro.solve(p, T, method="skfem-p2", nz=10, dt=T / 50, t_eval=[T])
    np.testing.assert_allclose(st.theta[0], s.theta[-1], rtol=0, atol=1e-13)
    np.testing.assert_allclose(st.theta[1], 0.5 * s.theta[-1], rtol=0, atol=1e-13)


def test_bounded_where_the_front_is_resolved():
    """D = 0.5, sharp corner data (bottom jump d at t = 0), rain stopping mid-run, and the
    after-rain worst case of the P1 schemes (r = 6): within [0, theta_max] to 1e-12 -- BDF2 is
    L-stable and the two backward-Euler start-up steps damp the switch to no-flux."""
    cases = [(fractal(d=0.5, d_rate=0.0), T, 20, T / 20),
             (fractal(rain_duration=T / 2, d=0.2, d_rate=0.0), T, 20, T / 20),
             (hydro.FractalProblem(L=2.0, D=10**2.5, alpha=0.5, beta=2.0, a=0.0, d=1.0,
                                   rain_duration=0.40625), 0.45703125, 2, 0.45703125 / 35)]
    for p, t_end, nz, dt in cases:
        s = hydro.solve(p, t_end, method="skfem-p2", nz=nz, dt=dt,
                        t_eval=np.linspace(0, t_end, 21))
        assert s.theta.min() >= -1e-12 and s.theta.max() <= p.theta_max(t_end) + 1e-12


def test_undershoots_at_an_under_resolved_front():
    """No discrete maximum principle (consistent P2 mass, non-M-matrix stiffness): with a
    front thinner than a cell (D = 1e-3, sqrt(D T) = 0.02 < h* = 0.05) theta dips below 0
    (measured -9.8e-5 for the rain front, -0.018 next to the bottom jump d = 0.5), where abm
    stays >= 0. The dip is small against the data (< 5 %) and shrinks as nz resolves the
    front (nz = 160: h* < sqrt(D T)/3)."""
    for kw, worst in ((dict(d_rate=0.0), 1e-3), (dict(d=0.5, d_rate=0.0), 0.05 * 0.5)):
        p = fractal(D=1e-3, **kw)
        t_eval = np.linspace(0, T, 21)
        coarse = hydro.solve(p, T, method="skfem-p2", nz=20, dt=T / 20, t_eval=t_eval)
        fine = hydro.solve(p, T, method="skfem-p2", nz=160, dt=T / 20, t_eval=t_eval)
        abm = hydro.solve(p, T, method="abm", nz=20, dt=T / 20, t_eval=t_eval)
        assert -worst < coarse.theta.min() < -1e-6
        assert fine.theta.min() > 0.1 * coarse.theta.min()
        assert abm.theta.min() >= 0.0
        assert coarse.theta.max() <= p.theta_max(T) + 1e-12


def test_space_order_singular_power_law():
    """D = D0 z^-0.5 (infinite at the surface), no analytic solution: successive differences
    at nz = 10..80 (dt = T/400) shrink at a rate >= 2.5 (measured 2.82; the second-order
    backends show ~2 here, tests/test_verification.py)."""
    p = fractal(D=hydro.PowerLaw(D0=D, gamma=0.5))
    sols = {nz: hydro.solve(p, T, method="skfem-p2", nz=nz, dt=T / 400, t_eval=TIMES)
            for nz in (10, 20, 40, 80)}
    diffs = [max_error(sols[nz], sols[2 * nz]) for nz in (10, 20, 40)]
    order = fit_order([h_star(p, nz) for nz in (10, 20, 40)], diffs)
    assert order >= 2.5, f"order {order:.2f}, successive differences {diffs}"
