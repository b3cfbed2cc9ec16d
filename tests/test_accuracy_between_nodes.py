"""Accuracy of theta between the nodes and output times (``Solution.at``, the particle map).

The solution of eq. (2) is smooth in z* = z^{beta/2}, not in z: for beta != 2 dz*/dz is singular
at the surface, so interpolating linearly in physical z costs 4e-4..8e-4 in the first cells at
nz = 100 even where the nodal values are exact. ``Solution.at`` interpolates in z* (linear in t
between output times) and, for method "analytic", evaluates the series at the points asked.
References are the exact series ``hydro.analytic.theta``.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydro
from hydro import analytic
from hydro.verify import available_methods

CASES = [(alpha, beta) for alpha in (1.0, 0.75) for beta in (2.2, 2.4, 1.7)]
T_END = 1.0


def problem(alpha: float, beta: float) -> hydro.FractalProblem:
    return hydro.FractalProblem(L=1.0, D=1.0, alpha=alpha, beta=beta, a=1.0)


def between(sol: hydro.Solution, n_times: int = 40, per_time: int = 8, seed: int = 0):
    """(z, t) between the nodes and the output times: every z* midpoint and every physical
    midpoint at the midpoint of the first output interval (where the time interpolation is
    worst) and at a mid-run one, and ``per_time`` random depths at each of ``n_times`` random
    times, a quarter of those in the first two output intervals and the first two cells."""
    p = sol.problem.beta / 2
    zs = sol.z**p
    z_mid = np.concatenate([((zs[1:] + zs[:-1]) / 2) ** (1 / p), (sol.z[1:] + sol.z[:-1]) / 2])
    t_first = (sol.t[0] + sol.t[1]) / 2
    t_mid = (sol.t[50] + sol.t[51]) / 2
    rng = np.random.default_rng(seed)
    tr = rng.uniform(0.0, sol.t[-1], n_times)
    tr[: n_times // 4] = rng.uniform(0.0, sol.t[2], n_times // 4)
    zr = rng.uniform(0.0, sol.z[-1], (n_times, per_time))
    zr[: n_times // 4, : per_time // 2] = rng.uniform(0.0, sol.z[2], (n_times // 4, per_time // 2))
    z = np.concatenate([z_mid, z_mid, zr.ravel()])
    t = np.concatenate([np.full(z_mid.size, t_first), np.full(z_mid.size, t_mid),
                        np.repeat(tr, per_time)])
    return z, t


def exact(pb: hydro.FractalProblem, z: np.ndarray, t: np.ndarray) -> np.ndarray:
    """hydro.analytic.theta at each point (one series per distinct time)."""
    out = np.empty(z.shape)
    for ti in np.unique(t):
        sel = t == ti
        out[sel] = analytic.theta(pb, z[sel], float(ti))
    return out


@pytest.fixture(scope="module")
def analytic_solutions():
    return {c: hydro.solve(problem(*c), T_END, method="analytic") for c in CASES}


@pytest.mark.parametrize("alpha, beta", CASES)
def test_analytic_at_is_the_series_between_nodes(alpha, beta, analytic_solutions):
    """method 'analytic': Solution.at is within 1e-6 of the series anywhere (it evaluates it).
    Linear interpolation in physical z and t missed by 4e-4..1e-3 here."""
    pb = problem(alpha, beta)
    sol = analytic_solutions[(alpha, beta)]
    z, t = between(sol)
    err = np.max(np.abs(sol.at(z, t) - exact(pb, z, t)))
    assert err <= 1e-6, err


@pytest.mark.parametrize("alpha, beta", CASES)
def test_interpolation_in_zstar_of_exact_nodes(alpha, beta, analytic_solutions):
    """Without the series (a Solution holding the exact nodal values under another method
    name), at() interpolates in z* and t: within 1e-3 between the nodes, and in the first cells
    within the linear-interpolation bound of a smooth function of z* rather than of z."""
    pb = problem(alpha, beta)
    ref = analytic_solutions[(alpha, beta)]
    sol = hydro.Solution(z=ref.z, t=ref.t, theta=ref.theta, method="nodes", problem=pb)
    z, t = between(sol)
    err = np.abs(sol.at(z, t) - exact(pb, z, t))
    assert err.max() <= 1e-3, err.max()
    # at an output time (no time interpolation) the error between the nodes is the z*
    # interpolation's alone: h*^2/8 max|theta_z*z*| = h*^2/8 max|theta_t*| / D (eq. 2) is
    # ~1.3e-5 at t = 1, well below the 4e-4..8e-4 of linear interpolation in z
    zs = sol.z ** (beta / 2)
    zm = ((zs[1:] + zs[:-1]) / 2) ** (2 / beta)
    err_t1 = np.max(np.abs(sol.at(zm, T_END) - analytic.theta(pb, zm, T_END)))
    h = zs[1] - zs[0]
    dts = 1e-4
    rate = (analytic.theta(pb, sol.z, (T_END**alpha + dts) ** (1 / alpha))
            - analytic.theta(pb, sol.z, (T_END**alpha - dts) ** (1 / alpha))) / (2 * dts)
    bound = h**2 / 8 * np.max(np.abs(rate)) / pb.D
    assert err_t1 <= 1.05 * bound, (err_t1, bound)
    linear_z = np.interp(zm, sol.z, sol.theta[-1])
    assert np.max(np.abs(linear_z - analytic.theta(pb, zm, T_END))) > 10 * err_t1


NUMERIC = ("abm", "fipy", "skfem")


@pytest.mark.parametrize("alpha, beta", CASES)
def test_numeric_backends_within_1e3_between_nodes(alpha, beta):
    """Every numeric backend that applies, at solve's default resolution (nz = 100,
    dt = 1e-3), is within 1e-3 of the series anywhere in the column between its output times."""
    pb = problem(alpha, beta)
    names = [m for m in NUMERIC if m in available_methods(pb)]
    assert "abm" in names
    z = t = ref = None
    for m in names:
        sol = hydro.solve(pb, T_END, method=m)
        if ref is None:
            z, t = between(sol)
            ref = exact(pb, z, t)
        err = np.max(np.abs(sol.at(z, t) - ref))
        assert err <= 1e-3, f"{m}: {err:.3g}"


def test_at_refuses_points_outside_and_keeps_shapes(analytic_solutions):
    sol = analytic_solutions[(1.0, 2.2)]
    assert sol.at(0.5, 0.5).shape == ()
    assert sol.at(np.full((2, 3), 0.5), 0.25).shape == (2, 3)
    # the nodes and output times are reproduced exactly
    np.testing.assert_array_equal(
        hydro.Solution(z=sol.z, t=sol.t, theta=sol.theta, method="x",
                       problem=sol.problem).at(sol.z[None, :], sol.t[:, None]), sol.theta)
    with pytest.raises(ValueError, match="^z="):
        sol.at(1.5, 0.5)
    with pytest.raises(ValueError, match="^t="):
        sol.at(0.5, 1.5)


def test_analytic_at_fractional_is_the_mittag_leffler_expansion():
    """The fractional eq. (1) (beta = 2) under method 'analytic': at() evaluates the expansion
    of hydro.analytic_fractional at the points asked (z* = z there)."""
    from hydro import analytic_fractional

    frac = hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.0, a=1.0, d_rate=0.2)
    sol = hydro.solve(frac, 0.5, method="analytic", nz=10, t_eval=np.linspace(0, 0.5, 6))
    rng = np.random.default_rng(5)
    z, t = rng.uniform(0, 1, 30), rng.uniform(0.01, 0.5, 30)
    ref = np.array([analytic_fractional.theta(frac, np.array([zi]), ti)[0]
                    for zi, ti in zip(z, t, strict=True)])
    np.testing.assert_allclose(sol.at(z, t), ref, rtol=1e-12, atol=1e-14)


def _theta_tstar(pb: hydro.FractalProblem, z: np.ndarray, t: float, dts: float = 1e-4):
    """d theta / d t* of the series (central difference in t*): D theta_z*z* by eq. (2)."""
    ts = t**pb.alpha
    return (analytic.theta(pb, z, (ts + dts) ** (1 / pb.alpha))
            - analytic.theta(pb, z, (ts - dts) ** (1 / pb.alpha))) / (2 * dts)


@pytest.mark.parametrize("alpha, beta", [(1.0, 2.5), (1.0, 2.2), (0.75, 1.7)])
def test_particle_map_on_the_analytic_stepper(alpha, beta):
    """coupling.run.exchange.ParticleMap on hydro.Stepper('analytic'): at the nodes' depths each
    particle reads the series exactly (k theta of eq. (8)); between them it reads the series'
    nodal values interpolated linearly in z* (depth_weights, power = beta/2), so its error is
    the interpolation's, h*^2/8 max|theta_z*z*|: 1e-5..1e-4 at nz = 50, second order in h*, not
    the 1e-6 of the series itself (the map holds only the nodes)."""
    from coupling.run.exchange import ParticleMap

    pb = (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0, rain_duration=1.0)
          if beta == 2.5 else problem(alpha, beta))  # Simulation 1's column, and two others
    rng = np.random.default_rng(3)
    k = np.array([1.0, 0.9, 1.1, 1.05])
    errs = {}
    for nz in (50, 100):
        st = hydro.Stepper("analytic", pb, ncol=4, nz=nz, k=k)
        assert st.power == beta / 2
        depth = np.concatenate([st.z, rng.uniform(0.0, pb.L, 300), rng.uniform(0, st.z[2], 50)])
        xy = rng.uniform(0.0, 1.0, (depth.size, 2))
        pm = ParticleMap(xy, depth, 2, 2, st.z, st.power)
        h = st.z[-1] ** st.power / nz
        for t in (0.05, 0.5, 2.0):
            st.advance(t)
            got = pm.theta(st.theta)
            ref = k[pm.col] * analytic.theta(pb, depth, t)
            node = slice(0, nz + 1)
            np.testing.assert_allclose(got[node], ref[node], rtol=1e-12, atol=1e-13)
            err = np.max(np.abs(got - ref))
            bound = h**2 / 8 * k.max() * np.max(np.abs(_theta_tstar(pb, st.z, t))) / pb.D
            # the node-wise bound of theta_z*z* stands for its max over each cell (+10 %)
            assert err <= 1.1 * bound, (nz, t, err, bound)
            errs[(nz, t)] = err
    assert max(errs.values()) > 1e-6  # the map is not the series between the nodes
    for t in (0.05, 0.5, 2.0):
        assert errs[(100, t)] < errs[(50, t)] / 2.5, errs  # second order (x4 per halving)


@pytest.mark.parametrize("alpha, beta", [(1.0, 2.5), (0.75, 1.7)])
def test_particle_map_reads_an_exact_backend_at_the_particles_depths(alpha, beta):
    """ParticleMap.theta_of: from hydro.Stepper('analytic') each particle gets the series summed
    at its own depth (k theta of eq. (8)), within 1e-6 anywhere in the column (the gather of
    the nodes above misses by up to 1e-4), while a numeric backend's particles read the
    nodes (the same numbers as the gather) within 1e-3 of the series at nz = 50."""
    from coupling.run.exchange import ParticleMap

    pb = (hydro.FractalProblem(L=10.0, D=100.0, alpha=1.0, beta=2.5, a=1.0, rain_duration=1.0)
          if beta == 2.5 else problem(alpha, beta))
    rng = np.random.default_rng(4)
    k = np.array([1.0, 0.9, 1.1, 1.05])
    depth = rng.uniform(0.0, pb.L, 400)
    xy = rng.uniform(0.0, 1.0, (depth.size, 2))
    exact = hydro.Stepper("analytic", pb, ncol=4, nz=50, k=k)
    numeric = hydro.Stepper("abm", pb, ncol=4, nz=50, dt=1e-3, k=k)
    pm = ParticleMap(xy, depth, 2, 2, exact.z, exact.power)
    for t in (0.05, 0.5, 2.0):
        exact.advance(t)
        numeric.advance(t)
        ref = np.maximum(k[pm.col] * analytic.theta(pb, depth, t), 0.0)
        assert np.max(np.abs(pm.theta_of(exact) - ref)) <= 1e-6
        np.testing.assert_array_equal(pm.theta_of(numeric), pm.theta(numeric.theta))
        assert np.max(np.abs(pm.theta_of(numeric) - ref)) <= 1e-3
