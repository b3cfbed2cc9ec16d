"""Error-controlled hydrology: ``hydro.solve(..., rtol=..., atol=...)`` (:mod:`hydro.tolerance`).

The claims are checked on problems generated at random over beta in [1.6, 2.6], alpha in
[0.4, 1] (:mod:`hydro.tolerance_cases`, the first ``n`` of a seed, not picked) against exact
solutions that no backend computes (the Fourier series of eq. 5 and the Mittag-Leffler
expansion of eq. 1), at the output times t > 0 and at depths between the nodes. The larger
study (every backend, more cases) is ``python benchmarks/hydro_tradeoff.py --tolerance``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hydro
from hydro.tolerance import DEFAULT_RTOL, ToleranceWarning, graded_grid
from hydro.tolerance_cases import Case, exact, generate, true_error

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

FRACTAL_BACKENDS = ("abm", "fipy", "skfem", "skfem-p2", "analytic")


def solve_tol(case, method, rtol=DEFAULT_RTOL, atol=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ToleranceWarning)
        return hydro.solve(case.problem, case.t_end, method=method, rtol=rtol, atol=atol)


def test_generated_fractal_problems_within_tolerance():
    """abm on 20 generated fractal columns (half of them with the rain ending inside the run),
    at rtol = 1e-4 and 1e-3: the true error (between the nodes, at every output time) is
    within the tolerance in >= 95 % of the cases and never more than 3x over."""
    ratios = []
    for rtol, seed in ((1e-4, 11), (1e-3, 12)):
        for case in generate("fractal", 10, seed=seed):
            sol = solve_tol(case, "abm", rtol)
            ratios.append(true_error(sol, case.problem, rtol, sol.stats["atol"]).ratio)
    ratios = np.array(ratios)
    assert np.mean(ratios <= 1.0) >= 0.95, ratios
    assert ratios.max() <= 3.0, ratios


@pytest.mark.parametrize("method", FRACTAL_BACKENDS)
def test_every_fractal_backend_at_the_default_tolerance(method):
    """At the default rtol = 1e-4 every fractal backend is within 1e-3 relative of the exact
    solution anywhere in the column (generated columns, beta != 2), and within
    the tolerance itself up to the 3x the claim allows."""
    # analytic: one column (its Solution.at sums the series at every depth asked, seconds)
    for case in generate("fractal", 1 if method == "analytic" else 2, seed=21, rain_end=False):
        sol = solve_tol(case, method)
        err = true_error(sol, case.problem, DEFAULT_RTOL, sol.stats["atol"])
        assert err.relative <= 1e-3, (method, case, err)
        assert err.ratio <= 3.0, (method, case, err)


@pytest.mark.parametrize("method", ("caputo-abm", "analytic"))
def test_fractional_problem_against_mittag_leffler(method):
    """The fractional problem (eq. 1, beta = 2) against its Mittag-Leffler expansion, at the
    default tolerance: within 1e-3 relative and within 3x of the tolerance. The bottom starts
    at 0 here (d = 0): with a jump d > 0 at t = 0 caputo-abm needs 10^4 steps and more and
    reaches 1-2x the tolerance (benchmarks/hydro_tradeoff.py --tolerance)."""
    for case in generate("fractional", 3, seed=31, bottom_jump=False):
        sol = solve_tol(case, method)
        err = true_error(sol, case.problem, DEFAULT_RTOL, sol.stats["atol"])
        assert err.relative <= 1e-3, (method, case, err)
        assert err.ratio <= 3.0, (method, case, err)


def test_rain_end_inside_the_run():
    """A column whose rain ends just before an output time (the surface switches to no flux:
    the error there first grows with the resolution): the estimate does not stop early.
    Before the graded steps and the per-time order it stopped at nz = 80, 3.4x over."""
    pb = hydro.FractalProblem(L=1.2612, D=2.4321, alpha=0.6762, beta=2.5630, a=0.36694,
                              rain_duration=1.12209)
    sol = solve_tol(Case(pb, 1.13104), "abm")
    err = true_error(sol, pb, DEFAULT_RTOL, sol.stats["atol"])
    assert err.ratio <= 1.0, err


def test_stats_report_the_estimate_resolution_and_cost():
    case = generate("fractal", 1, seed=5, rain_end=False)[0]
    sol = solve_tol(case, "abm", 1e-3)
    st = sol.stats
    levels = st["refinements"]
    assert st["nz"] == sol.z.size - 1 == levels[-1]["nz"]
    assert st["tolerance_met"] and st["error_ratio"] <= 1.0
    assert 0.0 < st["error_estimate"]
    assert st["wall_time"] >= sum(lv["wall_time"] for lv in levels) * (1 - 1e-9)
    assert [lv["nz"] for lv in levels] == [10 * 2**k for k in range(len(levels))]
    # the outputs: 101 times over [0, t_end] unless t_eval is given
    assert np.allclose(sol.t, np.linspace(0.0, case.t_end, 101))
    t_eval = [0.25 * case.t_end, case.t_end]
    sol2 = hydro.solve(case.problem, case.t_end, method="abm", rtol=1e-3, t_eval=t_eval)
    assert np.array_equal(sol2.t, t_eval)
    for t in t_eval:
        e = np.abs(sol2.at(sol2.z, t) - exact(case.problem, sol2.z, t))
        assert np.all(e <= 3 * (sol2.stats["atol"] + 1e-3 * np.abs(sol2.at(sol2.z, t))))


def test_an_absolute_tolerance_alone():
    case = generate("fractal", 1, seed=6, rain_end=False)[0]
    sol = solve_tol(case, "skfem", rtol=None, atol=1e-4)
    assert sol.stats["rtol"] == 0.0 and sol.stats["atol"] == 1e-4
    assert true_error(sol, case.problem, 0.0, 1e-4).ratio <= 1.0


def test_unreachable_tolerance_warns_and_returns_the_finest():
    case = generate("fractal", 1, seed=7, rain_end=False)[0]
    with pytest.warns(ToleranceWarning, match="was not reached"):
        sol = hydro.solve(case.problem, case.t_end, method="abm", rtol=1e-12)
    assert not sol.stats["tolerance_met"]
    assert sol.stats["nz"] == 2560


@pytest.mark.parametrize("method", ("abm", "skfem", "caputo-abm", "analytic"))
def test_the_fixed_path_is_unchanged(method):
    """Without a tolerance solve is today's fixed-resolution solve: defaults nz = 100,
    dt = 1e-3, the same bytes with rtol/atol None."""
    pb = (hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.7, beta=2.0, a=1.0)
          if method == "caputo-abm" else
          hydro.FractalProblem(L=1.0, D=1.0, alpha=0.7, beta=2.3, a=1.0, rain_duration=0.6))
    a = hydro.solve(pb, 0.5, method=method)
    b = hydro.solve(pb, 0.5, method=method, nz=100, dt=1e-3, rtol=None, atol=None)
    assert a.z.size == 101 and a.stats["steps"] == b.stats["steps"]
    assert a.theta.tobytes() == b.theta.tobytes()
    assert "error_estimate" not in a.stats


@pytest.mark.parametrize("kwargs, name", [
    (dict(rtol=-1e-3), "rtol"), (dict(rtol=1.5), "rtol"), (dict(rtol=float("nan")), "rtol"),
    (dict(rtol=True), "rtol"), (dict(atol=-1.0), "atol"), (dict(rtol=0.0, atol=0.0), "rtol"),
    (dict(rtol=1e-3, nz=50), "nz"), (dict(rtol=1e-3, dt=1e-3), "nz")])
def test_invalid_tolerances_are_refused(kwargs, name):
    pb = hydro.FractalProblem(L=1.0, D=1.0, alpha=0.7, beta=2.3, a=1.0)
    with pytest.raises(ValueError, match=name):
        hydro.solve(pb, 1.0, method="abm", **kwargs)


def test_graded_steps_after_the_rain_end():
    """The step after the end of the rain is split geometrically (ratio 2, first step
    h / steps); the rest of the lattice is untouched."""
    pb = hydro.FractalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.3, a=1.0, rain_duration=0.5)
    from hydro.grid import make_grid, to_tstar

    grid = make_grid(pb, 1.0, 10, 1.0 / 64)
    g = graded_grid(pb, grid)
    s = float(to_tstar(pb, 0.5))
    assert set(grid.tstar) <= set(g.tstar) and g.t[-1] == grid.t[-1]
    new = np.setdiff1d(g.tstar, grid.tstar)
    assert new.size == 6 and np.all(new > s)
    steps = np.diff(np.concatenate([[s], new]))
    assert np.isclose(steps[0], steps[1]) and np.allclose(steps[2:] / steps[1:-1], 2.0)


def test_methods_ranks_the_backends_by_measured_cost():
    """hydro.methods(problem, rtol=...): every applicable backend solved to the tolerance,
    those reaching it cheapest first; each entry's resolution and estimate are the ones its
    own solve reports, and its true error is within 3x the tolerance."""
    case = generate("fractal", 1, seed=41, rain_end=False)[0]
    pb = case.problem
    names = hydro.methods(pb, case.t_end)
    ranked = hydro.methods(pb, case.t_end, rtol=1e-3)
    assert sorted(r.name for r in ranked) == sorted(names)
    met = [r for r in ranked if r.tolerance_met]
    assert [r.wall_time for r in met] == sorted(r.wall_time for r in met)
    assert ranked[: len(met)] == met
    for r in ranked:
        assert r.error_estimate >= 0.0 and r.nz >= 10
        if r.name == "analytic":
            continue
        steps = int(round(case.t_end / r.dt))
        sol = hydro.solve(pb, case.t_end, method=r.name, rtol=1e-3)
        assert (sol.stats["nz"], int(round(case.t_end / sol.stats["dt"]))) == (r.nz, steps)
        assert true_error(sol, pb, 1e-3, sol.stats["atol"]).ratio <= 3.0


def test_methods_without_a_tolerance_is_the_list_of_names():
    pb = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.7, beta=1.8, a=1.0)
    assert hydro.methods(pb) == ["caputo-abm"]
    with pytest.raises(ValueError, match="rtol"):
        hydro.methods(pb, rtol=-1.0)


@pytest.mark.parametrize("bottom", ["free", 0.0])
def test_richards_against_the_gardner_exact_solution(bottom):
    """richards to rtol = 1e-3 against the exact Gardner infiltration (Kirchhoff transform,
    hydro.richards_exact), between the nodes at every output time: within the tolerance."""
    from hydro.richards_exact import GardnerInfiltration

    soil = hydro.Gardner(theta_r=0.05, theta_s=0.45, alpha=2.0, Ks=1.0)
    ex = GardnerInfiltration(soil, 1.0, 0.1, 0.9, bottom)
    t_end, rtol = 0.25, 1e-3
    sol = solve_tol(Case(ex.problem(), t_end), "richards", rtol)
    assert sol.stats["tolerance_met"]
    z = np.linspace(0.0, 1.0, 1001)
    ratio = 0.0
    for t in sol.t[1:]:
        ref = ex.theta(z, float(t))
        e = np.abs(sol.at(z, float(t)) - ref)
        ratio = max(ratio, float(np.max(e / (sol.stats["atol"] + rtol * np.abs(ref)))))
    assert ratio <= 1.0, ratio
