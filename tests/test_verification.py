"""Cross-backend verification of the infiltration solvers (paper Figs. 2-3, eqs. (2)-(5)).

* every numerical backend agrees with the Fourier series (eq. (5), method "analytic") on the
  Fig. 2 cases and on beta in {1.6, 2.5}, with both bottom conditions; caputo-abm agrees with
  the Mittag-Leffler solution of the fractional eq. (1) for beta = 2;
* where no analytic solution exists (D = D0 z^-gamma, noise) the independent backends agree;
* observed orders in space and time (least-squares slope over 4 resolutions), including a
  window near t = 0;
* extremes: each backend either returns a bounded, NaN-free answer obeying the maximum
  principle or refuses with a ValueError naming the parameter; plus a small hypothesis fuzz.

Tolerances are stated as multiples of h*^2 (h* = L*/nz, the cell in the transformed depth) for
the second-order schemes: the measured constant of the leading error term on these problems
is <= 0.45 (docs/model.md (verification)), so ``K_AGREE * h*^2`` with K_AGREE = 1 leaves a
margin >= 2 while a first-order slip (error ~ h*) would exceed it by an order of magnitude.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hydro
from hydro.verify import available_methods, fit_order, max_error, numerical_methods

# Test problem: theta(0, t) = a t on a column where the bottom matters by t = T (sqrt(D T) ~ L/2).
L, D, A, T = 1.0, 0.5, 1.0, 0.5
K_AGREE = 1.0


def fractal(**kw) -> hydro.FractalProblem:
    base = dict(L=L, D=D, alpha=1.0, beta=2.0, a=A)
    base.update(kw)
    return hydro.FractalProblem(**base)


def variants(problem) -> list[tuple[str, str, dict]]:
    """(id, method, options) for every numerical backend variant that applies to ``problem``."""
    out = []
    for m in numerical_methods(problem):
        if m == "abm":
            out += [("abm", "abm", {"corrector": "solve"}),
                    ("abm-pece", "abm", {"corrector": "pece"}),
                    ("abm-iterate", "abm", {"corrector": "iterate"})]
        else:
            out.append((m, m, {}))
    return out


def implicit_variants(problem) -> list[tuple[str, str, dict]]:
    """The unconditionally stable variants (explicit abm correctors have their own tests)."""
    return [v for v in variants(problem) if v[0] not in ("abm-pece", "abm-iterate")]


_FRACTAL = fractal()
IMPLICIT = implicit_variants(_FRACTAL)
IDS = [v[0] for v in IMPLICIT]


def h_star(problem, nz: int) -> float:
    """Cell size in the variable the grid is uniform in: z* = z^{beta/2} (eq. 2) or z (eq. 1)."""
    if isinstance(problem, hydro.FractionalProblem):
        return problem.L / nz
    return problem.L ** (problem.beta / 2) / nz


def analytic(problem, t_end, nz, t_eval):
    return hydro.solve(problem, t_end, method="analytic", nz=nz, dt=t_end, t_eval=t_eval)


# --------------------------------------------------------------------------------------------
# agreement with the analytic solutions
# --------------------------------------------------------------------------------------------
BOTTOMS = {"d": dict(d=0.5), "d_rate": dict(d_rate=1.0)}
FIG2 = [(alpha, beta, lkey) for alpha in (1.0, 0.75, 0.5, 1 / 3) for beta in (2.0,)
        for lkey in BOTTOMS] + [(1.0, beta, lkey) for beta in (1.6, 2.5) for lkey in BOTTOMS]


@pytest.mark.parametrize("variant", IMPLICIT, ids=IDS)
def test_backends_match_fourier_series(variant):
    """Fig. 2 (beta = 2, alpha = 1, 3/4, 1/2, 1/3) and beta = 1.6, 2.5 (on L = 2, so z* differs
    from z), bottom theta = d (corner discontinuity at t = 0: errors measured for t >= T/2) and
    theta = d_rate t, at nz = 20, dt = T/20: max error <= K_AGREE h*^2."""
    _, method, opts = variant
    nz = 20
    t_eval = np.array([T / 4, T / 2, 3 * T / 4, T])
    worst = []
    for alpha, beta, lkey in FIG2:
        p = fractal(alpha=alpha, beta=beta, L=L if beta == 2 else 2.0, **BOTTOMS[lkey])
        s = hydro.solve(p, T, method=method, nz=nz, dt=T / 20, t_eval=t_eval, **opts)
        ref = analytic(p, T, nz, t_eval)
        err = max_error(s, ref, t_min=T / 2 if lkey == "d" else 0.0)
        tol = K_AGREE * h_star(p, nz) ** 2
        worst.append((err / tol, alpha, beta, lkey, err))
        assert err <= tol, f"alpha={alpha} beta={beta} bottom={lkey}: error {err:.3g} > {tol:.3g}"
    # the comparison is not vacuous: the tolerance is a few % of the solution's range at most
    assert np.max(np.abs(ref.theta)) > 30 * K_AGREE * h_star(p, nz) ** 2


def fractional(**kw) -> hydro.FractionalProblem:
    base = dict(L=L, D=D, alpha=0.75, beta=2.0, a=A, d_rate=1.0)
    base.update(kw)
    return hydro.FractionalProblem(**base)


def _need(method, problem):
    if method not in available_methods(problem):
        pytest.skip(f"{method} is not installed yet")


@pytest.mark.parametrize("alpha", [0.75, 0.5])
def test_caputo_abm_matches_mittag_leffler(alpha):
    """Fractional eq. (1) with beta = 2: caputo-abm (L1 rule, order 2 - alpha) vs the
    Mittag-Leffler expansion: error <= K_AGREE h*^2 at nz = 20, n = 160, and it falls with dt."""
    p = fractional(alpha=alpha)
    _need("caputo-abm", p)
    _need("analytic", p)
    nz = 20
    t_eval = np.array([T / 4, T / 2, T])
    ref = analytic(p, T, nz, t_eval)
    errs = [max_error(hydro.solve(p, T, method="caputo-abm", nz=nz, dt=T / n,
                                  t_eval=t_eval), ref) for n in (20, 160)]
    assert errs[-1] <= K_AGREE * h_star(p, nz) ** 2
    assert errs[-1] < errs[0]


def test_caputo_abm_alpha1_is_the_heat_equation():
    """alpha = 1, beta = 2: the Caputo/Riesz problem is the classical heat equation, so
    caputo-abm (backward Euler there) must match the fractal series eq. (5) with alpha = 1, to
    K_AGREE h*^2 + its first-order time error (measured 9e-4 at n = 160; bound 2 dt)."""
    p = fractional(alpha=1.0)
    _need("caputo-abm", p)
    nz, n = 20, 160
    t_eval = np.array([T / 4, T / 2, T])
    s = hydro.solve(p, T, method="caputo-abm", nz=nz, dt=T / n, t_eval=t_eval)
    heat = fractal(alpha=1.0, d_rate=1.0)
    err = max_error(s, analytic(heat, T, nz, t_eval))
    assert err <= K_AGREE * h_star(p, nz) ** 2 + 2 * T / n


@pytest.mark.parametrize("beta", [1.2, 1.5, 1.8])
def test_caputo_abm_space_order_riesz(beta):
    """beta < 2, no analytic solution, caputo-abm is the only backend: successive differences at
    nz = 10..80 shrink at the rate ~ beta/2, the boundary regularity of the fractional Dirichlet
    problem (theta ~ dist^{beta/2} at the walls), not the scheme's interior order 2. Measured
    0.51, 0.69, 0.88 for beta = 1.2, 1.5, 1.8."""
    p = fractional(beta=beta)
    _need("caputo-abm", p)
    t_eval = np.array([T / 4, T / 2, T])
    sols = {nz: hydro.solve(p, T, method="caputo-abm", nz=nz, dt=T / 400, t_eval=t_eval)
            for nz in (10, 20, 40, 80)}
    diffs = [max_error(sols[nz], sols[2 * nz]) for nz in (10, 20, 40)]
    order = fit_order([1 / 10, 1 / 20, 1 / 40], diffs)
    assert beta / 2 - 0.2 <= order <= beta / 2 + 0.25, f"order {order:.2f}, diffs {diffs}"


def test_caputo_abm_riesz_tends_to_laplacian():
    """beta -> 2: the Riesz derivative tends to d^2/dz^2 linearly in 2 - beta; the gap to the
    beta = 2 solution shrinks tenfold from beta = 1.9 to 1.99 (measured ratio 0.099)."""
    p2 = fractional()
    _need("caputo-abm", p2)
    t_eval = np.array([T / 4, T / 2, T])
    kw = dict(method="caputo-abm", nz=40, dt=T / 100, t_eval=t_eval)
    ref = hydro.solve(p2, T, **kw)
    gap = [max_error(hydro.solve(fractional(beta=b), T, **kw), ref) for b in (1.9, 1.99)]
    assert gap[0] > 0.01  # the fractional case really differs
    assert 0.07 <= gap[1] / gap[0] <= 0.13


@pytest.mark.parametrize("alpha, lo, hi", [(1.0, 0.9, 1.15), (0.75, 1.05, 1.4)])
def test_caputo_abm_time_order(alpha, lo, hi):
    """L1 rule: order 1 at alpha = 1 (backward Euler), 2 - alpha for alpha < 1 away from t = 0
    (measured 1.22 at alpha = 0.75 for t in [T/4, T]); nz = 20, n = 20..160 vs n = 1280."""
    p = fractional(alpha=alpha, beta=1.5)
    _need("caputo-abm", p)
    t_eval = np.array([T / 4, T / 2, T])
    ref = hydro.solve(p, T, method="caputo-abm", nz=20, dt=T / 1280, t_eval=t_eval)
    ns = (20, 40, 80, 160)
    errs = [max_error(hydro.solve(p, T, method="caputo-abm", nz=20, dt=T / n, t_eval=t_eval),
                      ref) for n in ns]
    order = fit_order([T / n for n in ns], errs)
    assert lo <= order <= hi, f"time order {order:.2f}, errors {errs}"


FRACTIONAL_EXTREMES = [
    ("alpha=0.1", dict(alpha=0.1), 20, {"alpha", "dt"}),
    ("beta=1.1", dict(beta=1.1), 20, {"beta", "dt"}),
    ("D=1e-3", dict(D=1e-3), 20, {"D", "dt"}),
    ("D=1e3", dict(D=1e3, d=0.5), 20, {"D", "dt"}),
    ("nz=2", dict(), 2, {"nz"}),
    ("rain stops", dict(rain_duration=T / 2, d=0.2), 20, {"dt", "rain_duration"}),
]


@pytest.mark.parametrize("extreme", FRACTIONAL_EXTREMES, ids=[e[0] for e in FRACTIONAL_EXTREMES])
def test_caputo_abm_extremes(extreme):
    _, kw, nz, names = extreme
    p = fractional(**kw)
    _need("caputo-abm", p)
    _bounded_or_refused("caputo-abm", {}, p, T, nz, T / 20, names, after_rain_tol=0)


# --------------------------------------------------------------------------------------------
# agreement without an analytic solution
# --------------------------------------------------------------------------------------------
NO_ANALYTIC = {
    "power-law": dict(D=hydro.PowerLaw(D0=D, gamma=0.5)),
    "noise": dict(noise=hydro.Noise(amplitude=2.0, seed=3, modes=6, frequency=2.0)),
    "power-law+noise beta=2.5": dict(D=hydro.PowerLaw(D0=D, gamma=0.5), beta=2.5, L=1.5,
                                     noise=hydro.Noise(amplitude=2.0, seed=5, modes=6,
                                                       frequency=2.0)),
}


@pytest.mark.parametrize("case", list(NO_ANALYTIC))
def test_independent_backends_agree(case):
    """D = D0 z^-gamma (singular at the surface) and/or noise: every pair of independent
    backends agrees to K_AGREE h*^2 at nz = 40, and the feature changes the answer by far more
    than that (so the agreement is not that of two solvers ignoring it)."""
    p = fractal(d_rate=1.0, **NO_ANALYTIC[case])
    vs = implicit_variants(p)
    if len(vs) < 2:
        pytest.skip("fewer than two backends installed")
    nz = 40
    t_eval = np.array([T / 4, T / 2, T])
    sols = {v[0]: hydro.solve(p, T, method=v[1], nz=nz, dt=T / nz, t_eval=t_eval, **v[2])
            for v in vs}
    tol = K_AGREE * h_star(p, nz) ** 2
    names = list(sols)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            diff = max_error(sols[a], sols[b])
            assert diff <= tol, f"{case}: {a} vs {b} differ by {diff:.3g} > {tol:.3g}"
    plain = fractal(d_rate=1.0, beta=p.beta, L=p.L)
    base = hydro.solve(plain, T, method=vs[0][1], nz=nz, dt=T / nz, t_eval=t_eval, **vs[0][2])
    assert max_error(sols[names[0]], base) > 20 * tol


# --------------------------------------------------------------------------------------------
# convergence orders
# --------------------------------------------------------------------------------------------
# skfem-p2 (P2 elements) is not second order in space: its orders (>= 3.3 with a fine dt,
# nodal superconvergence) are asserted in tests/test_skfem_p2.py; here dt = T/400 would make
# its time error the floor of the fit.
SECOND_ORDER_SPACE = [v for v in IMPLICIT if v[0] != "skfem-p2"]


@pytest.mark.parametrize("variant", SECOND_ORDER_SPACE, ids=[v[0] for v in SECOND_ORDER_SPACE])
def test_space_order(variant):
    """Space: errors vs eq. (5) at nz = 5, 10, 20, 40 with a fine dt (time error < 1 % of the
    space error at nz = 40); second-order schemes: slope in [1.8, 2.2]."""
    _, method, opts = variant
    p = fractal(d_rate=1.0)
    t_eval = np.array([T / 2, T])
    hs, errs = [], []
    for nz in (5, 10, 20, 40):
        s = hydro.solve(p, T, method=method, nz=nz, dt=T / 400, t_eval=t_eval, **opts)
        errs.append(max_error(s, analytic(p, T, nz, t_eval)))
        hs.append(h_star(p, nz))
    order = fit_order(hs, errs)
    assert 1.8 <= order <= 2.2, f"space order {order:.2f}, errors {errs}"


@pytest.mark.parametrize("variant", SECOND_ORDER_SPACE, ids=[v[0] for v in SECOND_ORDER_SPACE])
def test_space_order_singular_power_law(variant):
    """D = D0 z^-gamma, gamma = 0.5 (infinite at the surface), no analytic solution: the
    successive differences |theta_h - theta_h/2| at nz = 10..80 shrink at a rate >= 1.5."""
    _, method, opts = variant
    p = fractal(d_rate=1.0, D=hydro.PowerLaw(D0=D, gamma=0.5))
    t_eval = np.array([T / 2, T])
    sols = {nz: hydro.solve(p, T, method=method, nz=nz, dt=T / 400, t_eval=t_eval, **opts)
            for nz in (10, 20, 40, 80)}
    hs = [h_star(p, nz) for nz in (10, 20, 40)]
    diffs = [max_error(sols[nz], sols[2 * nz]) for nz in (10, 20, 40)]
    order = fit_order(hs, diffs)
    assert 1.5 <= order <= 2.5, f"order {order:.2f}, successive differences {diffs}"


LATE = np.linspace(T / 2, T, 6)
EARLY = np.array([0.01, 0.02, 0.03, 0.04, 0.05]) * T / 0.5  # t <= T/10


@pytest.mark.parametrize("alpha, window, lo, hi", [
    (1.0, "late", 1.8, 2.3),
    (0.5, "late", 1.8, 2.3),
    (1.0, "early", 1.2, 2.3),
    (0.75, "early", 1.7, 2.3),
    (0.5, "early", 1.7, 2.3),
])
@pytest.mark.parametrize("variant", IMPLICIT, ids=IDS)
def test_time_order(variant, alpha, window, lo, hi):
    """Time, in physical t: nz = 20 fixed, n = 20..160 steps, error vs the same backend at
    n = 1280 (isolates the time error). Late window [T/2, T]: second order. Early window
    t <= T/10: alpha < 1 keeps order ~2 (steps uniform in t* = t^alpha are graded towards
    t = 0 in physical time); alpha = 1 loses order there to the incompatible corner data
    (theta_t(0, 0) = a while theta(z, 0) = 0) -- about 1.36 with the Rannacher start
    (docs/model/verification.md, table verification-tests)."""
    _, method, opts = variant
    p = fractal(alpha=alpha, d_rate=1.0)
    t_eval = LATE if window == "late" else EARLY
    ref = hydro.solve(p, T, method=method, nz=20, dt=T / 1280, t_eval=t_eval, **opts)
    hs, errs = [], []
    for n in (20, 40, 80, 160):
        s = hydro.solve(p, T, method=method, nz=20, dt=T / n, t_eval=t_eval, **opts)
        errs.append(max_error(s, ref))
        hs.append(T / n)
    order = fit_order(hs, errs)
    assert lo <= order <= hi, f"time order {order:.2f} ({window}), errors {errs}"


# --------------------------------------------------------------------------------------------
# extremes
# --------------------------------------------------------------------------------------------
# (id, problem kwargs, t_end, nz, dt, parameter names a refusal may name)
EXTREMES = [
    ("alpha=0.1", dict(alpha=0.1), T, 20, T / 20, {"alpha", "dt"}),
    ("alpha=1", dict(alpha=1.0, d=0.5), T, 20, T / 20, {"dt"}),
    ("beta=1.1", dict(beta=1.1), T, 20, T / 20, {"beta", "dt"}),
    ("beta=3", dict(beta=3.0), T, 20, T / 20, {"beta", "dt"}),
    ("D=1e-3", dict(D=1e-3), T, 20, T / 20, {"D", "dt"}),
    ("D=1e3", dict(D=1e3, d=0.5), T, 20, T / 20, {"D", "dt"}),
    ("singular D0 z^-1.5", dict(D=hydro.PowerLaw(D0=D, gamma=1.5)), T, 20, T / 20,
     {"D", "gamma", "dt"}),
    ("nz=2", dict(d_rate=1.0), T, 2, T / 20, {"nz"}),
    ("rain stops", dict(rain_duration=T / 2, d=0.2), T, 20, T / 20, {"dt", "rain_duration"}),
    # hypothesis-found worst case of the after-rain overshoot (see AFTER_RAIN_TOL): 3.2 %
    # before the rain end was snapped onto a step node
    ("rain stops off-grid, r=6", dict(L=2.0, D=10**2.5, alpha=0.5, a=0.0, d=1.0,
                                      rain_duration=0.40625), 0.45703125, 2, 0.45703125 / 35,
     {"dt", "rain_duration"}),
]


# After the rain the surface switches from Dirichlet to no-flux. Crank-Nicolson (every scheme
# here but caputo-abm) is A- but not L-stable and monotone only for r = D dt*/h*^2 <= 1; with
# r >> 1 the modes excited by the switch outlive the two Rannacher (backward-Euler) steps and
# overshoot the bounds. Measured before the grid snapped the nearest step onto the rain end:
# <= 1.5 % (random search, 4000 problems), 3.2 % in the worst case hypothesis found (r = 6,
# a sliver step 3e-5 dt* long spent one of the two Rannacher steps). After snapping: <= 0.6 %
# in a random search of 300 problems (D in 1e-1..1e3, alpha in {1, 3/4, 1/2}, nz 2..30,
# 5..60 steps), 1e-4 with rannacher=4 and 8e-8 with 8 (fipy/skfem option), at the price of
# first-order start-up error at coarse steps. Allowed after the rain: 1 %.
AFTER_RAIN_TOL = 0.01


def _noise_bound(problem) -> float:
    """sup |delta| of the problem's noise (0 without): amplitude sqrt(2/K) sum |c_k|."""
    if problem.deterministic:
        return 0.0
    c, _, _ = problem.noise.coefficients()
    return problem.noise.amplitude * math.sqrt(2.0 / problem.noise.modes) * np.abs(c).sum()


def _bounded(sol, problem, t_end, after_rain_tol=AFTER_RAIN_TOL):
    """Finite, and inside the comparison-principle bounds of theta_t* = D theta_z*z* + delta:
    -M t*_end <= theta <= theta_max(t_end) + M t*_end with M = sup |delta| (M = 0: the maximum
    principle 0 <= theta <= theta_max)."""
    th = sol.theta
    assert np.all(np.isfinite(th))
    t_star = t_end ** problem.alpha if isinstance(problem, hydro.FractalProblem) else t_end
    margin = _noise_bound(problem) * t_star
    hi = problem.theta_max(t_end) + margin
    tol = 1e-6 * max(hi, 1.0)
    if problem.rain_duration < t_end and after_rain_tol > 0:
        tol = after_rain_tol * max(hi, 1e-300)
    assert th.min() >= -margin - tol, f"min theta {th.min():.3g} < {-margin:.3g}"
    assert th.max() <= hi + tol, f"max theta {th.max():.3g} > {hi:.3g}"


def _bounded_or_refused(method, opts, problem, t_end, nz, dt, names,
                        after_rain_tol=AFTER_RAIN_TOL):
    try:
        s = hydro.solve(problem, t_end, method=method, nz=nz, dt=dt,
                        t_eval=np.linspace(0, t_end, 6), **opts)
    except ValueError as err:
        named = str(err).split("=", 1)[0].rstrip("*")  # "dt*=" names the step in t*
        assert named in names, f"refusal names {named!r}, expected one of {names}: {err}"
        return None
    _bounded(s, problem, t_end, after_rain_tol)
    return s


_ALL = variants(_FRACTAL) + ([("skfem-consistent", "skfem", {"lumped": False})]
                              if "skfem" in numerical_methods(_FRACTAL) else [])
# Consistent-mass P1 elements (skfem lumped=False; the default is lumped) do not satisfy a
# discrete maximum principle when the front is thinner than a cell (sqrt(D t) < h): measured
# undershoots -0.039 (D = 1e-3, nz = 20) and -0.011 (nz = 2). strict: documented limitation of
# that option; if it becomes bounded these turn into failures to be removed.
# P2 elements with consistent mass (skfem-p2, the verification cross-check) likewise: -8.6e-5
# at D = 1e-3, nz = 20 (hydro/skfem_p2.py, tests/test_skfem_p2.py); bounded at every other one.
_KNOWN_UNBOUNDED = {("skfem-consistent", "D=1e-3"), ("skfem-consistent", "nz=2"),
                    ("skfem-p2", "D=1e-3")}


@pytest.mark.parametrize("extreme", EXTREMES, ids=[e[0] for e in EXTREMES])
@pytest.mark.parametrize("variant", _ALL, ids=[v[0] for v in _ALL])
def test_extremes(variant, extreme, request):
    """Bounded, NaN-free and within [0, theta_max(t_end)] (no noise), or a ValueError that
    names one of the parameters responsible."""
    vid, method, opts = variant
    eid, kw, t_end, nz, dt, names = extreme
    if (vid, eid) in _KNOWN_UNBOUNDED:
        request.applymarker(pytest.mark.xfail(
            strict=True, reason="consistent-mass FE (P1 lumped=False, P2): no discrete maximum "
            "principle for an under-resolved front (the default lumped P1 mass is bounded)"))
    p = fractal(**kw)
    _bounded_or_refused(method, opts, p, t_end, nz, dt, names)


@pytest.mark.parametrize("variant", [v for v in IMPLICIT if v[0] in ("abm", "skfem")],
                         ids=[v[0] for v in IMPLICIT if v[0] in ("abm", "skfem")])
def test_extreme_nz_1e4(variant):
    """nz = 10^4 with the cheap direct solvers (banded / sparse LU): bounded, and agrees with
    the series to K_AGREE h*^2 + the time error of 10 steps."""
    _, method, opts = variant
    p = fractal(d_rate=1.0)
    s = _bounded_or_refused(method, opts, p, T, 10_000, T / 10, {"nz"})
    assert s is not None
    err = max_error(s, analytic(p, T, 10_000, s.t), t_min=T / 2)
    assert err < 2e-3


def _explicit_dt(problem, nz: int, r: float, t_end: float) -> float:
    """Physical dt giving r = D dt*/h*^2 (steps are uniform in t* = t^alpha)."""
    n = math.ceil(t_end**problem.alpha / (r * h_star(problem, nz) ** 2 / D))
    return t_end / n


@pytest.mark.parametrize("alpha", [1.0, 0.5])
@pytest.mark.parametrize("corrector", ["pece", "iterate"])
def test_explicit_correctors_match_series(corrector, alpha):
    """abm corrector="pece"/"iterate" inside the explicit limit (r = D dt*/h*^2 = 0.3 < 1/2):
    same accuracy as the implicit schemes, max error vs eq. (5) <= K_AGREE h*^2 at nz = 20."""
    p = fractal(alpha=alpha, d_rate=1.0)
    if "abm" not in available_methods(p):
        pytest.skip("abm not installed yet")
    nz = 20
    t_eval = np.array([T / 4, T / 2, T])
    s = hydro.solve(p, T, method="abm", nz=nz, dt=_explicit_dt(p, nz, 0.3, T), t_eval=t_eval,
                    corrector=corrector)
    assert max_error(s, analytic(p, T, nz, t_eval)) <= K_AGREE * h_star(p, nz) ** 2


@pytest.mark.parametrize("r", [0.45, 1.0, 100.0])
@pytest.mark.parametrize("corrector", ["pece", "iterate"])
def test_explicit_corrector_near_and_beyond_limit(corrector, r):
    """abm explicit correctors at r = D dt*/h*^2 = 0.45 (just inside pece's limit 1/2, beyond
    iterate's 0.4, where its fixed point would need > ITER_MAX sweeps), 1 and 100: a bounded
    answer or a ValueError naming dt (or corrector) -- never a blow-up or another exception."""
    p = fractal(d_rate=1.0)
    if "abm" not in available_methods(p):
        pytest.skip("abm not installed yet")
    nz = 20
    _bounded_or_refused("abm", {"corrector": corrector}, p, T, nz, _explicit_dt(p, nz, r, T),
                        {"dt", "corrector"})


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(alpha=st.floats(0.1, 1.0), beta=st.floats(1.1, 3.0), logD=st.floats(-3, 3),
       gamma=st.one_of(st.none(), st.floats(0, 1.9)), a=st.floats(0, 2), d=st.floats(0, 1),
       d_rate=st.floats(0, 1), Lc=st.floats(0.2, 3), nz=st.integers(2, 40),
       n=st.integers(1, 40), t_end=st.floats(0.05, 3),
       rain=st.one_of(st.just(math.inf), st.floats(0.01, 3)),
       noise=st.one_of(st.none(), st.tuples(st.floats(0, 2), st.integers(0, 2**16))))
def test_fuzz_abm_bounded(alpha, beta, logD, gamma, a, d, d_rate, Lc, nz, n, t_end, rain,
                          noise):
    """abm (default corrector) on random valid problems (constant or power-law D, rain that
    may stop, optional noise): finite and within the comparison-principle bounds."""
    D_ = 10.0**logD if gamma is None else hydro.PowerLaw(D0=10.0**logD, gamma=gamma)
    nz_ = None if noise is None else hydro.Noise(amplitude=noise[0], seed=noise[1])
    p = hydro.FractalProblem(L=Lc, D=D_, alpha=alpha, beta=beta, a=a, d=d, d_rate=d_rate,
                             rain_duration=rain, noise=nz_)
    if "abm" not in available_methods(p):
        pytest.skip("abm not installed yet")
    _bounded_or_refused("abm", {}, p, t_end, nz, t_end / n, {"dt"})


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(alpha=st.floats(0.1, 1.0), beta=st.floats(1.05, 2.0), logD=st.floats(-3, 3),
       a=st.floats(0, 2), d=st.floats(0, 1), d_rate=st.floats(0, 1), Lc=st.floats(0.2, 3),
       nz=st.integers(2, 30), n=st.integers(1, 30), t_end=st.floats(0.05, 3),
       rain=st.one_of(st.just(math.inf), st.floats(0.01, 3)))
def test_fuzz_caputo_abm_bounded(alpha, beta, logD, a, d, d_rate, Lc, nz, n, t_end, rain):
    """caputo-abm (implicit L1, an M-matrix scheme) on random valid fractional problems:
    finite and 0 <= theta <= theta_max (its discrete maximum principle holds for every dt)."""
    p = hydro.FractionalProblem(L=Lc, D=10.0**logD, alpha=alpha, beta=beta, a=a, d=d,
                                d_rate=d_rate, rain_duration=rain)
    if "caputo-abm" not in available_methods(p):
        pytest.skip("caputo-abm not installed yet")
    _bounded_or_refused("caputo-abm", {}, p, t_end, nz, t_end / n, {"dt"}, after_rain_tol=0)


def test_fit_order_recovers_a_known_slope():
    """The order estimator itself: exact power law err = 3 h^1.7 gives 1.7."""
    h = np.array([0.1, 0.05, 0.025])
    assert math.isclose(fit_order(h, 3 * h**1.7), 1.7, rel_tol=1e-12)
    with pytest.raises(ValueError, match="err="):
        fit_order(h, np.array([1.0, 0.0, 1.0]))


def test_run_study_quick(tmp_path):
    """``rainslide verify`` (quick): writes both figures and the table; every backend that has
    the analytic reference shows second order (slope >= 1.8, nz = 10..40, dt ~ h*) on every
    Fig. 2 / Fig. 3 case, and at least the registry's numerical backends appear; richards has
    its orders against the exact Gardner solution."""
    import json

    from hydro.verify import run_study

    paths = run_study(tmp_path, quick=True, progress=False)
    names = {p.name for p in paths}
    assert names == {"fig2.png", "fig3.png", "convergence.png", "verify.md", "verify.json"}
    assert all(p.stat().st_size > 0 for p in paths)
    rows = json.loads((tmp_path / "verify.json").read_text())["rows"]
    ordered = [r for r in rows if r["order"] is not None and r["reference"] == "analytic"]
    fractal_backends = set(numerical_methods(_FRACTAL))
    assert fractal_backends <= {r["backend"] for r in ordered}
    for r in ordered:
        if r["backend"] in fractal_backends:
            assert r["order"] >= 1.8, r
    assert "| case | backend |" in (tmp_path / "verify.md").read_text()
    # richards against the exact Gardner infiltration: second order in space (dt = T/(2 nz^2)),
    # first in time (backward Euler), the water balance closed to round-off
    data = json.loads((tmp_path / "verify.json").read_text())
    rich = {r["case"].split()[2]: r for r in data["summary"] if r["backend"] == "richards"}
    assert set(rich) == {"space", "time"}
    assert 1.9 < rich["space"]["order"] < 2.1 and rich["space"]["error"] < 2e-4, rich
    assert 0.9 < rich["time"]["order"] < 1.1, rich
    assert data["constants"]["richards"]["balance_closure_relative_max"] < 1e-10
    # error control: per backend the tolerance asked, the error against the exact solution
    # and the cost; every row within its tolerance (the claim allows 3x; these are within)
    tol = {r["backend"]: r for r in data["tolerance"]}
    assert set(tol) == {"abm", "skfem", "caputo-abm", "richards"}
    for r in tol.values():
        assert r["rtol"] == (1e-3 if r["backend"] == "richards" else 1e-4), r
        assert r["tolerance_met"] and r["error_ratio"] <= 1.0 and r["error_relative"] < 1e-3, r
        assert r["wall_time"] > 0 and r["nz"] >= 40 and r["levels"] >= 3, r
    text = (tmp_path / "verify.md").read_text()
    assert "| problem | backend | rtol | error (max) |" in text
    assert "| richards gardner (exact infiltration) | richards | 0.001 |" in text


# --------------------------------------------------------------------------------------------
# the study on a user's problem (rainslide verify --problem)
# --------------------------------------------------------------------------------------------
def _summary(path):
    import json

    return json.loads((path / "verify.json").read_text())["summary"]


@pytest.mark.parametrize("noisy", [False, True], ids=["analytic", "no-analytic"])
def test_run_study_user_problem(tmp_path, noisy):
    """run_study(problem=...) on a tiny problem (rain stopping mid-run; with noise there is no
    analytic solution): every numerical backend of hydro.methods gets its own error and
    observed order (second order or better against the series or the reference run), the
    P2 backend's error is its own (not abm's), and abm / lumped P1 are flagged as the same
    algebra where no noise breaks the tie."""
    from hydro.verify import run_study

    p = fractal(rain_duration=0.3, d_rate=0.5,
                noise=hydro.Noise(0.5, seed=4) if noisy else None)
    paths = run_study(tmp_path, quick=True, progress=False, problem=p, t_end=T, name="tiny")
    assert {q.name for q in paths} == {"convergence.png", "verify.md", "verify.json"}
    assert (tmp_path / "convergence.png").stat().st_size > 0
    summary = {r["backend"]: r for r in _summary(tmp_path)}
    expected = set(hydro.methods(p, T, t_eval=[T / 4, T / 2, 3 * T / 4, T])) - {"analytic"}
    assert set(summary) == expected and "skfem-p2" in summary
    for r in summary.values():
        assert r["order"] >= 1.8, r
        if not noisy:
            assert r["reference"] == "analytic"
    if noisy:
        ref = summary["abm"]["reference"]
        assert ref.endswith(" nz=80") and all(r["reference"] == ref for r in summary.values())
    e_p2, e_abm = summary["skfem-p2"]["error"], summary["abm"]["error"]
    assert abs(e_p2 - e_abm) > 0.1 * e_abm
    assert "abm" not in summary["skfem-p2"]["identical_to"]
    if not noisy and "skfem" in summary:
        assert "skfem" in summary["abm"]["identical_to"]  # lumped P1 == the ABM's algebra
    assert "| tiny | skfem-p2 |" in (tmp_path / "verify.md").read_text()


HYDRO_SCENE = """
[scene]
mode = "hydro"
name = "tiny"

[rain]
a = 1.0
duration = 0.3

[hydro]
D = 0.5
L = 1.0
t_end = 0.5
dt = 0.01
nz = 10
"""


def test_cli_verify_problem(tmp_path, capsys):
    """rainslide verify --problem FILE.toml --quick on a hydro-only scene: exit 0, the
    convergence plot and a table with every backend's own order; a broken file: exit 2 and
    one line on stderr."""
    from coupling.cli import main

    f = tmp_path / "tiny.toml"
    f.write_text(HYDRO_SCENE)
    out = tmp_path / "out"
    assert main(["verify", "--problem", str(f), "--quick", "--out", str(out)]) == 0
    assert (out / "convergence.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| tiny | skfem-p2 | 40 |" in printed and "| tiny | abm | 40 |" in printed
    assert all(r["order"] is not None for r in _summary(out))
    bad = tmp_path / "bad.toml"
    bad.write_text(HYDRO_SCENE.replace("D = 0.5", "D = -1.0"))
    capsys.readouterr()
    assert main(["verify", "--problem", str(bad), "--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rainslide verify: ") and "hydro.D" in err[0]
    assert main(["verify", "--problem", str(tmp_path / "missing.toml"), "--quick"]) == 2


RICHARDS_HYDRO_SCENE = """
[scene]
mode = "hydro"
[rain]
periods = [[0.0, 0.5], [0.5, 0.0]]
[soil]
theta_r = 0.05
theta_s = 0.45
alpha = 1.0
n = 2.0
K_s = 1.0
h0 = -5.0
[hydro]
method = "richards"
L = 3.0
dt = 0.01
t_end = 1.0
noise = 0.02
"""


def test_cli_verify_problem_of_a_richards_scene(tmp_path, capsys):
    """rainslide verify --problem on a richards hydro-only scene (noise given: not part of the
    study): exit 0, richards against its own run at twice the finest nz, the error falling as
    nz doubles."""
    import json

    from coupling.cli import main

    f = tmp_path / "r.toml"
    f.write_text(RICHARDS_HYDRO_SCENE)
    out = tmp_path / "out"
    assert main(["verify", "--problem", str(f), "--quick", "--out", str(out)]) == 0
    assert "| r | richards | 40 |" in capsys.readouterr().out
    rows = [r for r in json.loads((out / "verify.json").read_text())["rows"]
            if r["backend"] == "richards"]
    errs = [r["error"] for r in sorted(rows, key=lambda r: r["nz"])]
    assert [r["reference"] for r in rows] == ["richards nz=80"] * 3
    assert errs[0] > errs[1] > errs[2] > 0, errs
