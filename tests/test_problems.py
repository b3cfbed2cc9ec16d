"""Validation of problem data and the shared grid: invalid input names the parameter."""

import math

import numpy as np
import pytest

import hydro
from hydro.grid import Recorder, make_grid


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(alpha=0.0), "alpha"),
        (dict(alpha=1.5), "alpha"),
        (dict(beta=0.0), "beta"),
        (dict(L=0.0), "L"),
        (dict(L=-1.0), "L"),
        (dict(D=-1.0), "D"),
        (dict(a=-1.0), "a"),
        (dict(rain_duration=0.0), "rain_duration"),
    ],
)
def test_fractal_problem_rejects(kwargs, name):
    base = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name}="):
        hydro.FractalProblem(**base)


@pytest.mark.parametrize("beta", [1.0, 2.5])
def test_fractional_beta_range(beta):
    with pytest.raises(ValueError, match=r"beta=.*\(1, 2\]"):
        hydro.FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=beta, a=1.0)


@pytest.mark.parametrize("nz, dt, name", [(1, 0.1, "nz"), (10, 0.0, "dt"), (10, -1.0, "dt")])
def test_grid_rejects(nz, dt, name):
    p = hydro.FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    with pytest.raises(ValueError, match=rf"^{name}="):
        make_grid(p, 1.0, nz, dt)


def test_unknown_method_lists_choices():
    p = hydro.FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)
    with pytest.raises(ValueError, match="method='nope'.*abm"):
        hydro.solve(p, 1.0, method="nope")


def test_grid_is_uniform_in_transformed_variables_and_hits_rain_end():
    p = hydro.FractalProblem(L=2.0, D=1.0, alpha=0.5, beta=2.5, a=1.0, rain_duration=0.3)
    g = make_grid(p, 1.0, 8, 0.1)
    assert np.allclose(np.diff(g.zstar), g.zstar[1])
    assert np.allclose(g.z ** (2.5 / 2), g.zstar)
    assert g.z[-1] == 2.0
    assert np.any(np.isclose(g.t, 0.3))
    assert math.isclose(g.tstar[-1], 1.0)


def test_recorder_interpolates_linearly_in_t_and_keeps_the_bound():
    # alpha = 0.1: the surface value a*t is strongly convex in t*; interpolating outputs in
    # physical t reproduces it exactly, so an output between steps never exceeds a*t.
    p = hydro.FractalProblem(L=1.0, D=1.0, alpha=0.1, beta=2.0, a=1.0)
    g = make_grid(p, 1.0, 2, 0.5, t_eval=[0.0, 0.1, 0.3, 1.0])
    rec = Recorder(p, g)
    for ts, t in zip(g.tstar, g.t, strict=True):
        rec.push(ts, np.full(3, p.surface(t)))
    assert np.allclose(rec.out[:, 0], [0.0, 0.1, 0.3, 1.0])
    assert np.all(rec.out[:, 0] <= [p.theta_max(t) for t in g.t_eval])


def test_noise_is_reproducible_and_vanishes_on_boundaries():
    z = np.linspace(0, 3.0, 7)
    n1, n2 = hydro.Noise(0.5, seed=4), hydro.Noise(0.5, seed=4)
    assert np.array_equal(n1(z, 0.7, 3.0), n2(z, 0.7, 3.0))
    assert not np.allclose(n1(z, 0.7, 3.0), hydro.Noise(0.5, seed=5)(z, 0.7, 3.0))
    assert abs(n1(z, 0.7, 3.0)[0]) < 1e-14 and abs(n1(z, 0.7, 3.0)[-1]) < 1e-12
    assert not np.allclose(n1.for_column(0)(z, 0.7, 3.0), n1.for_column(1)(z, 0.7, 3.0))
