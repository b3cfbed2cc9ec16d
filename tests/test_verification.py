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
is 0.05-0.4 (docs/parts/hydro-verify.md), so ``K_AGREE * h*^2`` with K_AGREE = 1 leaves a
margin of ~3 while a first-order slip (error ~ h*) would exceed it by an order of magnitude.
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


def test_caputo_abm_matches_mittag_leffler():
    """Fractional eq. (1) with beta = 2: caputo-abm vs the Mittag-Leffler expansion."""
    p = hydro.FractionalProblem(L=L, D=D, alpha=0.75, beta=2.0, a=A, d_rate=1.0)
    if "caputo-abm" not in available_methods(p) or "analytic" not in available_methods(p):
        pytest.skip("caputo-abm or its analytic reference is not installed yet")
    nz = 20
    t_eval = np.array([T / 4, T / 2, T])
    ref = analytic(p, T, nz, t_eval)
    errs = []
    for n in (20, 40, 80):
        s = hydro.solve(p, T, method="caputo-abm", nz=nz, dt=T / n, t_eval=t_eval)
        errs.append(max_error(s, ref))
    # the space error at nz = 20 is ~ h^2/4; the time error must shrink with dt
    assert errs[-1] <= K_AGREE * h_star(p, nz) ** 2
    assert errs[-1] < errs[0]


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
@pytest.mark.parametrize("variant", IMPLICIT, ids=IDS)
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


@pytest.mark.parametrize("variant", IMPLICIT, ids=IDS)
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
    (theta_t(0, 0) = a while theta(z, 0) = 0) -- measured 1.35 with the Rannacher start."""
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
]


def _bounded(sol, problem, t_end):
    th = sol.theta
    assert np.all(np.isfinite(th))
    hi = problem.theta_max(t_end)
    tol = 1e-6 * max(hi, 1.0)
    assert th.min() >= -tol, f"min theta {th.min():.3g} < 0"
    assert th.max() <= hi + tol, f"max theta {th.max():.3g} > {hi:.3g}"


def _bounded_or_refused(method, opts, problem, t_end, nz, dt, names):
    try:
        s = hydro.solve(problem, t_end, method=method, nz=nz, dt=dt,
                        t_eval=np.linspace(0, t_end, 6), **opts)
    except ValueError as err:
        named = str(err).split("=", 1)[0].rstrip("*")  # "dt*=" names the step in t*
        assert named in names, f"refusal names {named!r}, expected one of {names}: {err}"
        return None
    _bounded(s, problem, t_end)
    return s


_ALL = variants(_FRACTAL) + ([("skfem-lumped", "skfem", {"lumped": True})]
                              if "skfem" in numerical_methods(_FRACTAL) else [])
# Consistent-mass P1 elements do not satisfy a discrete maximum principle when the front is
# thinner than a cell (sqrt(D t) < h): measured undershoots -0.039 (D = 1e-3, nz = 20) and
# -0.011 (nz = 2). The lumped mass (skfem-lumped above) is bounded on every extreme. strict:
# if the default backend changes to a bounded scheme these turn into failures to be removed.
_KNOWN_UNBOUNDED = {("skfem", "D=1e-3"), ("skfem", "nz=2")}


@pytest.mark.parametrize("extreme", EXTREMES, ids=[e[0] for e in EXTREMES])
@pytest.mark.parametrize("variant", _ALL, ids=[v[0] for v in _ALL])
def test_extremes(variant, extreme, request):
    """Bounded, NaN-free and within [0, theta_max(t_end)] (no noise), or a ValueError that
    names one of the parameters responsible."""
    vid, method, opts = variant
    eid, kw, t_end, nz, dt, names = extreme
    if (vid, eid) in _KNOWN_UNBOUNDED:
        request.applymarker(pytest.mark.xfail(
            strict=True, reason="consistent-mass P1 FE: no discrete maximum principle for an "
            "under-resolved front (use lumped=True)"))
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


@pytest.mark.parametrize("corrector", ["pece", "iterate"])
def test_explicit_corrector_beyond_limit(corrector):
    """abm corrector="pece"/"iterate" with D dt*/h*^2 = 100 (50x the explicit limit 1/2):
    refuses naming dt (or corrector), or stays bounded."""
    p = fractal(d_rate=1.0)
    if "abm" not in available_methods(p):
        pytest.skip("abm not installed yet")
    nz = 20
    dt = 100 * h_star(p, nz) ** 2 / D
    _bounded_or_refused("abm", {"corrector": corrector}, p, T, nz, dt, {"dt", "corrector"})


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(alpha=st.floats(0.1, 1.0), beta=st.floats(1.1, 3.0), logD=st.floats(-3, 3),
       a=st.floats(0, 2), d=st.floats(0, 1), d_rate=st.floats(0, 1), Lc=st.floats(0.2, 3),
       nz=st.integers(2, 40), n=st.integers(1, 40), t_end=st.floats(0.05, 3))
def test_fuzz_abm_bounded(alpha, beta, logD, a, d, d_rate, Lc, nz, n, t_end):
    """abm (default corrector) on random valid problems: finite, 0 <= theta <= theta_max."""
    p = hydro.FractalProblem(L=Lc, D=10.0**logD, alpha=alpha, beta=beta, a=a, d=d,
                             d_rate=d_rate)
    if "abm" not in available_methods(p):
        pytest.skip("abm not installed yet")
    _bounded_or_refused("abm", {}, p, t_end, nz, t_end / n, {"dt"})


def test_fit_order_recovers_a_known_slope():
    """The order estimator itself: exact power law err = 3 h^1.7 gives 1.7."""
    h = np.array([0.1, 0.05, 0.025])
    assert math.isclose(fit_order(h, 3 * h**1.7), 1.7, rel_tol=1e-12)
    with pytest.raises(ValueError, match="err="):
        fit_order(h, np.array([1.0, 0.0, 1.0]))
