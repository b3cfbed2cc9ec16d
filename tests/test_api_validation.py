"""The public API refuses bad arguments with a ValueError naming the argument and its value.

Each refusal here was accepted (or failed deep inside NumPy / a backend) before; the valid
neighbours of each refused call still give physically right numbers.
"""

import math

import numpy as np
import pytest

import hydro

BASE = dict(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=1.0)


def _fractal(**changes):
    kw = dict(BASE)
    kw.update(changes)
    return hydro.FractalProblem(**kw)


# --------------------------------------------------------------------------- booleans
@pytest.mark.parametrize("name", ["L", "D", "alpha", "beta", "a", "d", "d_rate", "rain_duration"])
@pytest.mark.parametrize("flag", [True, np.True_])
def test_problem_refuses_booleans(name, flag):
    kw = dict(BASE)
    kw[name] = flag
    with pytest.raises(ValueError, match=rf"^{name}=(np\.)?True_? is invalid: {name} must be"):
        hydro.FractalProblem(**kw)
    if name != "D":
        kw["beta"] = 2.0 if name != "beta" else flag
        with pytest.raises(ValueError, match=rf"^{name}=(np\.)?True_? is invalid"):
            hydro.FractionalProblem(**kw)


@pytest.mark.parametrize("kwargs, name", [
    (dict(D0=True, gamma=0.5), "D0"), (dict(D0=1.0, gamma=True), "gamma"),
])
def test_power_law_refuses_booleans(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}=True is invalid"):
        hydro.PowerLaw(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    (dict(amplitude=True), "amplitude"), (dict(amplitude=0.1, seed=True), "seed"),
    (dict(amplitude=0.1, modes=True), "modes"), (dict(amplitude=0.1, frequency=True), "frequency"),
    (dict(amplitude=0.1, modes=2.0), "modes"), (dict(amplitude=0.1, seed=-1), "seed"),
    (dict(amplitude=0.1, seed=1.5), "seed"),
])
def test_noise_refuses_non_integers_and_booleans(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}=\S+ is invalid: {name} must be"):
        hydro.Noise(**kwargs)


def test_noise_field_must_be_a_noise():
    with pytest.raises(ValueError, match=r"^noise=0.1 is invalid: noise must be a Noise"):
        _fractal(noise=0.1)


def test_valid_numpy_scalars_still_accepted():
    p = hydro.FractalProblem(L=np.float64(1.0), D=np.int64(1), alpha=1.0, beta=2.0, a=1.0,
                             noise=hydro.Noise(0.01, seed=np.int64(3), modes=np.int32(4)))
    assert p.L == 1.0 and p.noise.modes == 4


# --------------------------------------------------------------------------- solve()
ALL = ["abm", "fipy", "skfem", "analytic"]


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("t_eval", [[math.nan], [], [0.5, math.inf], [0.5, 0.2], [-0.1],
                                    [1.5], [[0.5]], ["a"], [0.5, True], None])
def test_solve_refuses_bad_t_eval(method, t_eval):
    p = _fractal()
    if t_eval is None:
        t_eval = np.array([True])
    with pytest.raises(ValueError, match=r"^t_eval=.* is invalid: t_eval must be a non-empty"):
        hydro.solve(p, 1.0, method=method, nz=10, dt=0.1, t_eval=t_eval)


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=1e300), "dt"), (dict(dt=1.5), "dt"), (dict(dt=math.nan), "dt"),
    (dict(dt=math.inf), "dt"), (dict(dt=-1.0), "dt"), (dict(dt=True), "dt"),
    (dict(dt=1e-300), "dt"), (dict(nz=True), "nz"), (dict(nz=10.0), "nz"),
    (dict(t_end=True), "t_end"), (dict(t_end=math.nan), "t_end"), (dict(t_end=-1.0), "t_end"),
    (dict(t_end=1e300, dt=1e-300), "dt"),
])
def test_solve_refuses_bad_grid_arguments(method, kwargs, name):
    kw = dict(t_end=1.0, nz=10, dt=0.1)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name}=\S+ is invalid: {name} must be"):
        hydro.solve(_fractal(), kw.pop("t_end"), method=method, **kw)


def test_dt_equal_to_t_end_is_still_one_step():
    p = _fractal(D=1.0, a=1.0, d=0.2)
    for method in ("abm", "fipy", "skfem"):
        s = hydro.solve(p, 1.0, method=method, nz=8, dt=1.0)
        assert s.stats["steps"] == 1
        assert list(s.t) == [0.0, 1.0]
        assert s.theta[-1, 0] == pytest.approx(1.0) and s.theta[-1, -1] == pytest.approx(0.2)


def test_valid_solve_matches_the_analytic_series():
    p = _fractal(D=0.5, a=0.5, d=0.1, d_rate=0.05)
    te = [0.25, 0.5]
    ref = hydro.solve(p, 0.5, method="analytic", nz=20, t_eval=te)
    abm = hydro.solve(p, 0.5, method="abm", nz=20, dt=1e-3, t_eval=te)
    assert np.abs(abm.theta - ref.theta).max() < 2e-3
    # boundary data are exact
    assert np.allclose(ref.theta[:, 0], 0.5 * np.array(te), atol=1e-12)
    assert np.allclose(ref.theta[:, -1], 0.1 + 0.05 * np.array(te), atol=1e-12)
