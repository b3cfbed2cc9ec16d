"""Fractional problem (first of eq. (1)): Riesz matrix, SOE memory, caputo-abm, ML solution."""

import math

import numpy as np
import pytest
from scipy.special import erf, gamma, hyp1f1

import hydro
from hydro import analytic_fractional, caputo
from hydro.grid import Recorder, make_grid
from hydro.mittag_leffler import mittag_leffler
from hydro.problems import FractalProblem, FractionalProblem
from hydro.riesz import (
    centred_weights,
    riesz_derivative,
    riesz_dirichlet,
    riesz_reflecting,
)


# ------------------------------------------------------------------ independent references
def riesz_gauss(x, beta):
    """d^beta/d|x|^beta exp(-x^2) = -4^s Gamma(s+1/2)/sqrt(pi) 1F1(s+1/2; 1/2; -x^2), s = beta/2."""
    s = beta / 2
    return -(4**s) * gamma(s + 0.5) / math.sqrt(math.pi) * hyp1f1(s + 0.5, 0.5, -x**2)


def riesz_erf(x, beta):
    """d^beta/d|x|^beta erf(x): the x-integral of the Riesz derivative of 2/sqrt(pi) exp(-x^2).

    Uses int_0^x 1F1(a; 1/2; -y^2) dy = x 1F1(a; 3/2; -x^2) (termwise) and oddness of erf.
    """
    s = beta / 2
    return -2 / math.pi * 4**s * gamma(s + 0.5) * x * hyp1f1(s + 0.5, 1.5, -x**2)


def step(z, c=0.5, w=0.08):
    """Smooth step 0 -> 1; within 1e-16 of its limits at z = 0 and z = 1 (constant extension)."""
    return 0.5 * (1 + erf((z - c) / w))


def riesz_step(z, beta, c=0.5, w=0.08):
    return 0.5 * riesz_erf((z - c) / w, beta) * w**-beta


def orders(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


# ------------------------------------------------------------------ hydro.riesz
def test_beta_two_is_classical_second_difference():
    nz, h = 7, 0.1
    A, c0, cL = riesz_dirichlet(nz, h, 2.0)
    ref = (np.diag(-2 * np.ones(nz - 1)) + np.diag(np.ones(nz - 2), 1)
           + np.diag(np.ones(nz - 2), -1)) / h**2
    np.testing.assert_allclose(A, ref, rtol=1e-14, atol=1e-10)
    np.testing.assert_allclose(c0, np.eye(nz - 1)[0] / h**2, atol=1e-10)
    np.testing.assert_allclose(cL, np.eye(nz - 1)[-1] / h**2, atol=1e-10)
    Ar, cLr = riesz_reflecting(nz, h, 2.0)
    assert Ar[0, 0] == pytest.approx(-2 / h**2) and Ar[0, 1] == pytest.approx(2 / h**2)
    full = (np.diag(-2 * np.ones(nz)) + np.diag(np.ones(nz - 1), 1)
            + np.diag(np.ones(nz - 1), -1)) / h**2
    np.testing.assert_allclose(Ar[1:], full[1:], atol=1e-10)
    assert cLr[-1] == pytest.approx(1 / h**2)


@pytest.mark.parametrize("beta", [1.01, 1.3, 1.7, 2.0])
def test_weights_and_uniform_state(beta):
    g = centred_weights(beta, 4000)
    assert g[0] > 0 and np.all(g[1:] <= 0)
    # symbol |2 sin(theta/2)|^beta at theta = pi: sum_k (-1)^k g_k = 2^beta (full line)
    k = np.arange(1, g.size)
    assert g[0] + 2 * np.sum((-1.0) ** k * g[1:]) == pytest.approx(2**beta, rel=1e-6)
    for nz in (2, 3, 40):
        A, c0, cL = riesz_dirichlet(nz, 0.3, beta)
        np.testing.assert_allclose(A @ np.ones(nz - 1) + c0 + cL, 0, atol=1e-9 * 0.3**-beta)
        assert np.all(c0 >= 0) and np.all(cL >= 0)
        off = A - np.diag(np.diag(A))
        assert np.all(np.diag(A) < 0) and np.all(off >= 0)
        Ar, cLr = riesz_reflecting(nz, 0.3, beta)
        np.testing.assert_allclose(Ar @ np.ones(nz) + cLr, 0, atol=1e-9 * 0.3**-beta)
        assert np.all(Ar - np.diag(np.diag(Ar)) >= 0) and np.all(cLr >= 0)


@pytest.mark.parametrize("beta", [1.1, 1.5, 1.9])
def test_riesz_second_order_on_smooth_step(beta):
    # u = 0.2 + 0.7 step: distinct boundary values, smooth when continued by them; reference
    # from the closed form of the Riesz derivative of erf (hypergeometric, independent).
    errs = []
    for nz in (20, 40, 80, 160):
        z = np.linspace(0, 1, nz + 1)
        u = 0.2 + 0.7 * step(z)
        ref = 0.7 * riesz_step(z, beta)[1:-1]
        errs.append(np.max(np.abs(riesz_derivative(u, 1 / nz, beta) - ref)))
    p = orders(errs)
    assert np.all(p[1:] > 1.9) and np.all(p < 2.1), p


@pytest.mark.parametrize("beta", [1.3, 1.8])
def test_reflecting_operator_second_order(beta):
    # an even Gaussian about the surface: its even reflection is itself
    errs = []
    for nz in (20, 40, 80):
        z = np.linspace(0, 1, nz + 1)
        u = np.exp(-(z / 0.15) ** 2)
        A, cL = riesz_reflecting(nz, 1 / nz, beta)
        ref = riesz_gauss(z / 0.15, beta) * 0.15**-beta
        errs.append(np.max(np.abs(A @ u[:-1] + cL * u[-1] - ref[:-1])))
    p = orders(errs)
    assert np.all(p > 1.9) and np.all(p < 2.1), p


# ------------------------------------------------------------------ SOE memory kernel
@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.95])
def test_soe_kernel_accuracy(alpha):
    s, w, err = caputo.soe_kernel(alpha, 1e-5, 1.0, tol=1e-10)
    assert np.all(s > 0) and np.all(w > 0)
    tau = np.concatenate([[1e-5, 1.0], np.random.default_rng(1).uniform(1e-5, 1, 500)])
    rel = np.abs(np.exp(-np.outer(tau, s)) @ w * tau**alpha - 1)
    assert err <= 1e-10 and rel.max() <= 1e-10


# ------------------------------------------------------------------ analytic (beta = 2)
def heat_series(z, t, L, D, a, d, dr, modes=4000):
    """Classical heat-equation solution (alpha = 1) of the same data, written out directly."""
    n = np.arange(1, modes + 1)
    lam = D * (n * np.pi / L) ** 2
    sign = (-1.0) ** (n + 1)
    bn = (-2 * d * sign / (n * np.pi)) * np.exp(-lam * t) \
        - 2 * (a + sign * dr) / (n * np.pi) * (-np.expm1(-lam * t)) / lam
    g = a * t * (1 - z / L) + (d + dr * t) * z / L
    return g + np.sin(np.pi * np.outer(z / L, n)) @ bn


def test_ml_expansion_reduces_to_heat_series_at_alpha_one():
    pb = FractionalProblem(L=2.0, D=0.3, alpha=1.0, beta=2.0, a=1.0, d=0.4, d_rate=0.2)
    z = np.linspace(0, 2, 41)
    for t in (0.05, 1.0, 7.0):
        ref = heat_series(z, t, 2.0, 0.3, 1.0, 0.4, 0.2)
        np.testing.assert_allclose(analytic_fractional.theta(pb, z, t), ref, atol=1e-7)


@pytest.mark.parametrize("alpha", [0.3, 0.8])
def test_ml_expansion_acceleration_consistent(alpha):
    # The quasi-static subtraction is an identity: the accelerated sum equals the plain series
    # with many modes (whose truncation error is ~ 1/(N^2 lambda_1 t^alpha) ~ 1e-9 here).
    pb = FractionalProblem(L=1.0, D=1.0, alpha=alpha, beta=2.0, a=1.0, d=0.3, d_rate=0.5)
    z = np.linspace(0, 1, 21)
    acc = analytic_fractional.theta(pb, z, 0.4)
    k = np.arange(1, 20001)
    sign = (-1.0) ** (k + 1)
    x = -(k * np.pi) ** 2 * 0.4**alpha
    b = (-0.6 * sign / (k * np.pi)) * mittag_leffler(x, alpha) \
        - 2 * (1 + 0.5 * sign) / (k * np.pi) * 0.4 * mittag_leffler(x, alpha, 2.0)
    plain = 0.4 * (1 - z) + (0.3 + 0.2) * z + np.sin(np.pi * np.outer(z, k)) @ b
    np.testing.assert_allclose(acc, plain, atol=2e-8)


def test_analytic_refuses_after_rain_and_beta_below_two():
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.0, a=1.0, rain_duration=0.5)
    grid = make_grid(pb, 1.0, 10, 0.1)
    with pytest.raises(ValueError, match="rain_duration"):
        analytic_fractional.run(pb, grid)
    assert analytic_fractional.applies(
        FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)) is not None


# ------------------------------------------------------------------ caputo-abm
@pytest.mark.parametrize("alpha", [1.0, 0.75, 0.5, 1 / 3])
@pytest.mark.parametrize("bottom", [(0.0, 0.0), (0.3, 0.5)], ids=["rock", "groundwater"])
def test_beta_two_against_mittag_leffler_solution(alpha, bottom):
    pb = FractionalProblem(L=1.0, D=1.0, alpha=alpha, beta=2.0, a=1.0, d=bottom[0],
                           d_rate=bottom[1])
    errs = []
    for nz, dt in ((25, 1e-2), (50, 2.5e-3)):
        sol = hydro.solve(pb, 0.5, method="caputo-abm", nz=nz, dt=dt, t_eval=[0.1, 0.5])
        ref = np.array([analytic_fractional.theta(pb, sol.z, t) for t in sol.t])
        errs.append(np.max(np.abs(sol.theta - ref)))
    # first order in dt (measured: the solution starts like t^alpha) and second in h:
    # refining dt by 4 and h by 2 cuts the error by 4 (measured 3.9-6.5 over these cases)
    assert errs[1] < 1e-3
    assert errs[0] / errs[1] > 3.5, errs


def test_after_rain_no_flux_against_classical_series():
    # alpha = 1, beta = 2 is the heat equation: the fractal analytic backend (cosine series of
    # the mixed problem after the rain) is an independent reference for the reflecting surface.
    kw = dict(L=1.0, D=0.5, alpha=1.0, beta=2.0, a=1.0, d=0.0, d_rate=0.2, rain_duration=0.3)
    fr = FractionalProblem(**kw)
    ref = hydro.solve(FractalProblem(**kw), 1.0, method="analytic", nz=40, t_eval=[0.3, 0.6, 1.0])
    errs = []
    for nz, dt in ((20, 4e-3), (40, 1e-3)):
        sol = hydro.solve(fr, 1.0, method="caputo-abm", nz=nz, dt=dt, t_eval=[0.3, 0.6, 1.0])
        errs.append(np.max(np.abs(sol.at(ref.z[None, :], sol.t[:, None]) - ref.theta)))
    assert errs[1] < 2e-3 and errs[0] / errs[1] > 3.0, errs


def _run(pb, grid, **options):
    """(theta at grid.t_eval, stats): the core stepped through every node of ``grid`` with the
    Recorder, as hydro.solve drives it (dt = the grid's median step, t_end its end)."""
    core = caputo.make_core(pb, grid.zstar, grid.z, None,
                            dt=float(np.median(np.diff(grid.tstar))),
                            t_end=float(grid.t[-1]), **options)
    rec = Recorder(pb, grid)
    rec.push(0.0, core.theta[:, 0])
    for t1s in grid.tstar[1:]:
        core.step(float(t1s))
        rec.push(float(t1s), core.theta[:, 0])
    return rec.out, core.stats()


@pytest.mark.parametrize("beta", [1.5, 2.0])
def test_fast_history_matches_direct(beta):
    pb = FractionalProblem(L=1.0, D=2.0, alpha=0.4, beta=beta, a=1.0, d=0.2, d_rate=0.3,
                           rain_duration=0.3712)  # not a step node: unequal steps
    grid = make_grid(pb, 1.0, 30, 2.5e-3)
    fast, sf = _run(pb, grid, history="fast")
    direct, sd = _run(pb, grid, history="direct")
    assert np.max(np.abs(fast - direct)) <= 1e-8 * np.max(np.abs(direct))
    assert sf["soe_error"] <= 1e-10


def test_fast_history_storage_does_not_grow_with_steps():
    # The fast memory stores modes x nodes numbers; the modes depend only on log(t_end/dt)
    # (the SOE range), so 100x more steps cost a few more modes, not 100x more storage.
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.6, beta=1.6, a=1.0)
    grid = make_grid(pb, 1.0, 20, 1e-2)
    _, fast = _run(pb, grid)
    _, direct = _run(pb, grid, history="direct")
    assert fast["history_size"] == fast["history_modes"] * 20
    assert direct["history_size"] == 100 * 20  # direct keeps every step's increment
    sizes = {n: caputo._FastHistory(0.6, np.full(n, 1.0 / n), 1.0, 20, 1e-10).size
             for n in (10**3, 10**4, 10**5)}
    assert sizes[10**5] <= 2 * sizes[10**3], sizes


def _manufactured_source(pb, theta_t, riesz_zt):
    """f = D^alpha theta - D R theta for a given Caputo derivative and Riesz derivative."""
    def source(z, t):
        return theta_t(z, t) - pb.D * riesz_zt(z, t)
    return source


@pytest.mark.parametrize("beta", [1.3, 1.7])
def test_manufactured_space_order(beta):
    # theta = t (a + (d_rate - a) step(z)): matches theta(0,t) = a t, theta(L,t) = d_rate t,
    # theta(z,0) = 0. Linear in t, so L1 is exact in time: the error is the Riesz one.
    a, dr, alpha = 1.0, 0.4, 0.6
    pb = FractionalProblem(L=1.0, D=0.05, alpha=alpha, beta=beta, a=a, d=0.0, d_rate=dr)
    ct = 1 / math.gamma(2 - alpha)

    def exact(z, t):
        return t * (a + (dr - a) * step(z))

    src = _manufactured_source(pb, lambda z, t: t ** (1 - alpha) * ct * (a + (dr - a) * step(z)),
                               lambda z, t: t * (dr - a) * riesz_step(z, beta))
    errs = []
    for nz in (20, 40, 80):
        grid = make_grid(pb, 1.0, nz, 0.05, t_eval=[1.0])
        th, _ = _run(pb, grid, _source=src)
        errs.append(np.max(np.abs(th[-1] - exact(grid.z, 1.0))))
    p = orders(errs)
    assert np.all(p > 1.8) and np.all(p < 2.2), (errs, p)


@pytest.mark.parametrize("alpha, expected", [(0.5, 1.5), (0.25, 1.75), (1.0, 1.0)])
def test_manufactured_time_order(alpha, expected):
    # semi-discrete manufactured solution theta_i(t) = t^2 phi(z_i) with the source built
    # from the *discrete* Riesz operator: only the time error remains. L1 is of order 2 - alpha
    # for solutions smooth in t (backward Euler, order 1, at alpha = 1).
    beta = 1.5
    pb = FractionalProblem(L=1.0, D=1.0, alpha=alpha, beta=beta, a=0.0)
    nz = 16
    z = np.linspace(0, 1, nz + 1)
    phi = np.sin(np.pi * z) ** 2
    A, c0, cL = riesz_dirichlet(nz, 1 / nz, beta)
    Aphi = np.concatenate([[0.0], A @ phi[1:-1], [0.0]])
    c2 = 2 / math.gamma(3 - alpha)

    def src(zz, t):
        return c2 * t ** (2 - alpha) * phi[: zz.size] - pb.D * t**2 * Aphi[: zz.size]

    errs = []
    for dt in (0.1, 0.05, 0.025, 0.0125):
        grid = make_grid(pb, 1.0, nz, dt, t_eval=[1.0])
        th, _ = _run(pb, grid, _source=src)
        errs.append(np.max(np.abs(th[-1] - phi)))
    p = orders(errs)
    assert abs(p[-1] - expected) < 0.1, (errs, p)


@pytest.mark.parametrize("alpha", [0.1, 1.0])
@pytest.mark.parametrize("beta", [1.1, 2.0])
@pytest.mark.parametrize("D", [1e-3, 1e3])
@pytest.mark.parametrize("nz", [2, 1000])
def test_bounds_at_extremes(alpha, beta, D, nz):
    pb = FractionalProblem(L=1.0, D=D, alpha=alpha, beta=beta, a=1.0, d=0.5, d_rate=0.0,
                           rain_duration=0.6)
    grid = make_grid(pb, 1.0, nz, 0.1, t_eval=np.linspace(0, 1, 11))
    th, _ = _run(pb, grid)
    top = pb.theta_max(1.0)
    assert th.min() >= -1e-12 and th.max() <= top * (1 + 1e-9), (th.min(), th.max())


def test_invalid_options_and_problem():
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    grid = make_grid(pb, 1.0, 10, 0.1)
    with pytest.raises(ValueError, match="history"):
        _run(pb, grid, history="lubich")
    with pytest.raises(ValueError, match="tol"):
        _run(pb, grid, tol=0.5)
    fr = FractalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    assert caputo.applies(fr) is not None and caputo.applies(pb) is None
    with pytest.raises(ValueError, match="beta"):
        riesz_dirichlet(10, 0.1, 0.9)


# ------------------------------------------------------------------ the stepper core
# The whole-run loop caputo.run had before the stepper core, frozen here as the reference the
# core must repeat bit for bit (its SOE kernel and phi are the module's, unchanged).
class _RefFast:
    def __init__(self, alpha, steps, t_end, n_nodes, tol):
        delta = float(np.min(steps))
        self.s, self.w, self.err = caputo.soe_kernel(alpha, delta, max(float(t_end), 2 * delta),
                                                     tol)
        self.Z = np.zeros((self.s.size, n_nodes))
        self._Y = self.Z
        self._f = {}

    def _for(self, h):
        if h not in self._f:
            decay = np.exp(-self.s * h)
            self._f[h] = (decay[:, None], caputo._phi(self.s * h)[:, None], self.w * decay)
        return self._f[h]

    def term(self, h):
        decay, _, wdecay = self._for(h)
        self._Y = decay * self.Z
        return wdecay @ self.Z

    def push(self, du, h):
        self._Y += self._for(h)[1] * du[None, :]
        self.Z = self._Y


class _RefDirect:
    def __init__(self, alpha, t, n_nodes):
        self.alpha, self.t, self.du, self.n = alpha, t, np.zeros((t.size - 1, n_nodes)), 0

    def term(self, h):
        n = self.n
        if n < 1:
            return np.zeros(self.du.shape[1])
        t_new = self.t[n] + h
        a = 1.0 - self.alpha
        tj = self.t[: n + 1]
        c = ((t_new - tj[:-1]) ** a - (t_new - tj[1:]) ** a) / (a * np.diff(tj))
        return c @ self.du[:n]

    def push(self, du, h):
        self.du[self.n] = du
        self.n += 1


def _reference_run(problem, grid, history="fast", tol=1e-10):
    from scipy.linalg import lu_factor, lu_solve
    from scipy.special import rgamma

    alpha, beta, D = float(problem.alpha), float(problem.beta), float(problem.D)
    nz, h = grid.nz, grid.dzstar
    t = grid.tstar
    steps = np.diff(t)
    A_d, c0, cL = riesz_dirichlet(nz, h, beta)
    A_r, cL_r = riesz_reflecting(nz, h, beta)
    memory = alpha < 1.0
    inv_g1 = float(rgamma(1.0 - alpha)) if memory else 0.0
    inv_g2 = float(rgamma(2.0 - alpha))
    hist = None if not memory else (_RefFast(alpha, steps, t[-1], nz, tol) if history == "fast"
                                    else _RefDirect(alpha, t, nz))
    u = np.zeros(nz + 1)
    u[-1] = problem.bottom(0.0)
    rec = Recorder(problem, grid)
    rec.push(t[0], u)
    uniq, which = np.unique(np.round(np.log(steps), 9), return_inverse=True)
    h_of = [float(np.mean(steps[which == i])) for i in range(uniq.size)]
    ops = {}
    eye_d, eye_r = np.eye(nz - 1), np.eye(nz)
    for n in range(1, t.size):
        ik = int(which[n - 1])
        hn = h_of[ik]
        tn = float(t[n])
        rain = tn <= problem.rain_duration
        if (rain, ik) not in ops:
            k = hn**-alpha * inv_g2
            M = k * (eye_d if rain else eye_r) - D * (A_d if rain else A_r)
            ops[rain, ik] = (k, lu_solve(lu_factor(M), eye_d if rain else eye_r))
        k, Minv = ops[rain, ik]
        rhs = k * u[:nz]
        if hist is not None:
            rhs -= inv_g1 * hist.term(hn)
        u_old = u.copy()
        u[-1] = problem.d + problem.d_rate * tn
        if rain:
            u[0] = problem.a * tn
            u[1:nz] = Minv @ (rhs[1:] + D * (c0 * u[0] + cL * u[-1]))
        else:
            u[:nz] = Minv @ (rhs + D * cL_r * u[-1])
        if hist is not None:
            hist.push(u[:nz] - u_old[:nz], hn)
        rec.push(tn, u)
    return rec.out, len(ops)


def _drive(core, times):
    """Step ``core`` through ``times``; (len(times), nz+1) columns after each step."""
    out = []
    for t1 in times:
        core.step(float(t1))
        out.append(core.theta[:, 0].copy())
    return np.array(out)


_CASES = [  # (alpha, beta, t_end, dt, rain_duration): uniform steps, rain end off a node, ...
    (0.4, 1.5, 1.0, 2.5e-3, 0.3712),
    (0.75, 2.0, 0.5, 1e-2, math.inf),
    (0.1, 1.2, 3.1, 7e-3, 1.3),
    (0.5, 1.8, 1.0, 0.3, 0.5),  # t_end not a multiple of dt: steps of 0.25
    (1.0, 1.5, 1.0, 0.1, 0.02),  # rain end inserted next to t = 0 (a sliver step)
    (0.6, 2.0, 1.0, 0.1, 0.98),  # rain end inserted next to t_end
]


@pytest.mark.parametrize("history", caputo.HISTORIES)
@pytest.mark.parametrize("case", _CASES)
def test_solve_is_bit_identical_to_the_former_loop(case, history):
    alpha, beta, T, dt, rd = case
    pb = FractionalProblem(L=1.0, D=2.0, alpha=alpha, beta=beta, a=1.0, d=0.2, d_rate=0.3,
                           rain_duration=rd)
    t_eval = np.linspace(0, T, 7)
    grid = make_grid(pb, T, 17, dt, t_eval)
    ref, nops = _reference_run(pb, grid, history)
    sol = hydro.solve(pb, T, method="caputo-abm", nz=17, dt=dt, t_eval=t_eval, history=history)
    np.testing.assert_array_equal(sol.theta, ref)
    # the core made from (dt, t_end) alone, stepped over the grid's nodes, repeats it too
    # (as solve drives a module with make_core: the Recorder fed after every step)
    core = caputo.make_core(pb, grid.zstar, grid.z, None, dt=dt, t_end=T, history=history)
    rec = Recorder(pb, grid)
    rec.push(0.0, core.theta[:, 0])
    for t1s in grid.tstar[1:]:
        core.step(float(t1s))
        rec.push(float(t1s), core.theta[:, 0])
    np.testing.assert_array_equal(rec.out, ref)
    assert core.stats()["factorizations"] == nops


def _state_is_plain(s):
    for key, v in s.items():
        assert isinstance(v, (np.ndarray, int, float)) and not isinstance(v, bool), key
        if isinstance(v, np.ndarray):
            assert v.dtype.kind in "fiu", key


@pytest.mark.parametrize("history", caputo.HISTORIES)
@pytest.mark.parametrize("alpha", [0.45, 1.0])
def test_state_round_trip_is_bit_identical(history, alpha):
    # 80 steps across the end of the rain (t = 0.0437: two unequal steps there) and one short
    # step (0.0601 -> 0.06013 -> 0.061): 40, state(), a fresh core, load_state(), 40 more
    pb = FractionalProblem(L=1.0, D=0.7, alpha=alpha, beta=1.6, a=1.0, d=0.1, d_rate=0.4,
                           rain_duration=0.0437)
    zstar = np.linspace(0, 1, 31)
    times = np.arange(1, 81) * 1e-3
    times[43] = 0.0437
    times = np.sort(np.append(times[times != 0.061], [0.06013, 0.061]))[:80]
    kw = dict(dt=1e-3, t_end=0.1, history=history)
    straight = _drive(caputo.make_core(pb, zstar, zstar, None, **kw), times)
    first = caputo.make_core(pb, zstar, zstar, None, **kw)
    _drive(first, times[:40])
    s = first.state()
    _state_is_plain(s)
    fresh = caputo.make_core(pb, zstar, zstar, None, **kw)
    fresh.load_state(s)
    np.testing.assert_array_equal(_drive(fresh, times[40:]), straight[40:])
    # and a state taken right after the short step (the exact recent interval is in it)
    j = int(np.flatnonzero(times == 0.06013)[0]) + 1
    a = caputo.make_core(pb, zstar, zstar, None, **kw)
    _drive(a, times[:j])
    b = caputo.make_core(pb, zstar, zstar, None, **kw)
    b.load_state(a.state())
    np.testing.assert_array_equal(_drive(b, times[j:]), straight[j:])


def test_load_state_refuses_another_core():
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    z10, z20 = np.linspace(0, 1, 11), np.linspace(0, 1, 21)
    fast = caputo.make_core(pb, z10, z10, None, dt=1e-2, t_end=1.0)
    fast.step(0.01)
    with pytest.raises(ValueError, match="shape"):
        caputo.make_core(pb, z20, z20, None, dt=1e-2, t_end=1.0).load_state(fast.state())
    with pytest.raises(ValueError, match="direct_t"):
        caputo.make_core(pb, z10, z10, None, dt=1e-2, t_end=1.0,
                         history="direct").load_state(fast.state())


def test_stepper_matches_solve_and_resumes():
    # hydro.Stepper advancing to exchange times (every 0.01, dt = 1e-3, the rain ending off a
    # node) vs solve at those times, scaled by k; and a checkpoint mid-run resumes bit-identically
    pb = FractionalProblem(L=1.0, D=0.5, alpha=0.6, beta=1.7, a=1.0, d=0.2, d_rate=0.5,
                           rain_duration=0.0437)
    k = np.array([0.5, 1.0, 2.0])
    times = np.arange(1, 11) * 0.01
    kw = dict(ncol=3, nz=24, dt=1e-3, k=k, t_end=0.1)
    st = hydro.Stepper("caputo-abm", pb, **kw)
    prof = []
    for t in times:
        st.advance(t)
        prof.append(st.theta)
    prof = np.array(prof)  # (nt, ncol, nz+1)
    sol = hydro.solve(pb, 0.1, method="caputo-abm", nz=24, dt=1e-3, t_eval=times)
    ref = k[None, :, None] * sol.theta[:, None, :]
    np.testing.assert_allclose(prof, ref, rtol=1e-12, atol=1e-14)
    assert st.steps == 100
    a = hydro.Stepper("caputo-abm", pb, **kw)
    a.advance(0.05)
    b = hydro.Stepper("caputo-abm", pb, **kw)
    b.load_state(a.state())
    for i, t in enumerate(times[5:], start=5):
        b.advance(t)
        np.testing.assert_array_equal(b.theta, prof[i])


def test_short_steps_are_exact_and_past_t_end_refused():
    # Steps far below the SOE's lower end delta (= dt here): the memory of the intervals closer
    # than delta is summed exactly, so the fast history still matches the direct (exact) one.
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.3, beta=1.5, a=1.0, d=0.1, d_rate=0.2,
                           rain_duration=0.3)
    zstar = np.linspace(0, 1, 21)
    lattice = np.arange(1, 501) * 1e-3
    extra = [0.0400001, 0.0400002, 0.0400005, 0.1000003, 0.29999999, 0.3000001]
    times = np.unique(np.concatenate([lattice, extra]))
    kw = dict(dt=1e-3, t_end=0.5)
    fast = _drive(caputo.make_core(pb, zstar, zstar, None, **kw), times)
    direct = _drive(caputo.make_core(pb, zstar, zstar, None, history="direct", **kw), times)
    assert np.max(np.abs(fast - direct)) <= 1e-8 * np.max(np.abs(direct))
    # not vacuous: the SOE alone is far off at the shortest distance met (tau = 1e-7)
    core = caputo.make_core(pb, zstar, zstar, None, **kw)
    s, w = core.hist.s, core.hist.w
    assert abs(np.exp(-1e-7 * s) @ w * 1e-7**0.3 - 1) > 0.1
    assert core.stats()["soe_error"] <= 1e-10
    # past t_end the kernel is not sized: refused, naming t_end
    late = caputo.make_core(pb, zstar, zstar, None, dt=0.1, t_end=0.2)
    late.step(0.1)
    late.step(0.2)
    with pytest.raises(ValueError, match="t_end"):
        late.step(0.3)


def test_make_core_refusals():
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0)
    z = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match="t_end"):
        caputo.make_core(pb, z, z, None, dt=1e-2)
    with pytest.raises(ValueError, match="noises"):
        caputo.make_core(pb, z, z, [hydro.Noise(amplitude=0.1)], dt=1e-2, t_end=1.0)
    with pytest.raises(ValueError, match="dt"):
        caputo.make_core(pb, z, z, None, dt=0.0, t_end=1.0)
    with pytest.raises(ValueError, match="history"):
        caputo.make_core(pb, z, z, None, dt=1e-2, t_end=1.0, history="lubich")
    with pytest.raises(ValueError, match="FractionalProblem|fractional"):
        caputo.make_core(FractalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0), z, z, None,
                         dt=1e-2, t_end=1.0)
    core = caputo.make_core(pb, z, z, None, dt=1e-2, t_end=1.0)
    core.step(0.01)
    with pytest.raises(ValueError, match="t1s"):
        core.step(0.01)
    # no memory (alpha = 1) or the direct history need no t_end; their steps are exact
    heat = FractionalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    for p, hist in ((heat, "fast"), (pb, "direct")):
        c = caputo.make_core(p, z, z, None, dt=1e-2, history=hist)
        _drive(c, np.arange(1, 201) * 1e-2)
        assert c.stats()["history_size"] == (200 * 10 if hist == "direct" else 0)
    assert caputo.BATCHED is True


def test_horizon_makes_the_core_independent_of_t_end():
    # Built for a horizon, a core does the same arithmetic whatever t_end says: the 0.05 run
    # continued from its state to 0.1 equals the 0.1 run bit for bit (what a resumed coupled
    # run with more steps needs), and both stay within the SOE tolerance of the direct history.
    pb = FractionalProblem(L=1.0, D=0.5, alpha=0.6, beta=1.7, a=1.0, d=0.2, d_rate=0.5,
                           rain_duration=0.0437)
    times = np.arange(1, 11) * 0.01
    kw = dict(ncol=2, nz=24, dt=1e-3, k=np.array([0.5, 2.0]), horizon=50.0)
    long = hydro.Stepper("caputo-abm", pb, t_end=0.1, **kw)
    prof = []
    for t in times:
        long.advance(t)
        prof.append(long.theta)
    short = hydro.Stepper("caputo-abm", pb, t_end=0.05, **kw)
    short.advance(0.05)
    more = hydro.Stepper("caputo-abm", pb, t_end=0.1, **kw)
    more.load_state(short.state())
    for i, t in enumerate(times[5:], start=5):
        more.advance(t)
        np.testing.assert_array_equal(more.theta, prof[i])
    direct = hydro.solve(pb, 0.1, method="caputo-abm", nz=24, dt=1e-3, t_eval=times,
                         history="direct")
    np.testing.assert_allclose(np.array(prof)[:, 1] / 2.0, direct.theta, rtol=1e-8, atol=1e-12)
    with pytest.raises(ValueError, match="horizon"):
        caputo.make_core(pb, np.linspace(0, 1, 9), np.linspace(0, 1, 9), None, dt=1e-3,
                         t_end=1.0, horizon=0.5)
