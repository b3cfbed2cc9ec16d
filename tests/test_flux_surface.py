"""The flux surface condition with ponding (surface_condition="flux", hydro.abm, hydro.caputo).

Exact solutions (docs/model.md, "Flux surface and water balance"): a semi-infinite column with
constant D, theta(z, 0) = 0 and the surface flux q* (t*) of eq. (2) in z*, t*:

* constant intensity i, alpha = 1, beta = 2 (eq. 2 and eq. 1 alike): the classical
  theta(z, t) = 2 i sqrt(t/D) ierfc(z / (2 sqrt(D t))), theta(0, t) = 2 i sqrt(t/(pi D));
* eq. (2), any alpha, beta: q* = dR/dt* = (i/alpha) t*^(1/alpha - 1), whose surface value is
  theta(0, t*) = (i/alpha) Gamma(1/alpha) t*^(1/alpha - 1/2) / (sqrt(D) Gamma(1/alpha + 1/2));
* eq. (1), beta = 2, any alpha: the Caputo flux D^alpha R gives, by Laplace transform,
  theta(0, t) = i t^(1 - alpha/2) / (sqrt(D) Gamma(2 - alpha/2)).

The column (L = 1, D = 0.01, t = 0.2) is semi-infinite to erfc(11) ~ 1e-54.
"""

import math

import numpy as np
import pytest
from scipy.special import erfc, gamma

import hydro
from hydro import FractalProblem, FractionalProblem, Noise, Soil, Stepper

I, D, T = 0.5, 0.01, 0.2


def _ierfc(x):
    return np.exp(-x * x) / math.sqrt(math.pi) - x * erfc(x)


def _orders(errs):
    errs = np.asarray(errs)
    return np.log2(errs[:-1] / errs[1:])


@pytest.mark.parametrize("method", ["abm", "caputo-abm"])
def test_constant_flux_profile_converges_at_order_2(method):
    """alpha = 1, beta = 2: max error over the column at t = 0.2 against the erfc solution;
    orders about 2.2 and 2.04 for both backends (the errors:
    docs/model/hydrology.md, table flux-surface-exact)."""
    P = FractalProblem if method == "abm" else FractionalProblem
    errs = []
    for nz in (20, 40, 80):
        pb = P(L=1.0, D=D, alpha=1.0, beta=2.0, a=I, surface_condition="flux")
        dt = T / nz if method == "abm" else 5 * T / nz**2  # caputo: backward Euler at alpha 1
        st = Stepper(method, pb, nz=nz, dt=dt, t_end=T)
        st.advance(T)
        exact = 2 * I * math.sqrt(T / D) * _ierfc(st.z / (2 * math.sqrt(D * T)))
        errs.append(np.max(np.abs(st.theta[0] - exact)))
    assert errs[-1] < 0.02
    assert np.all(_orders(errs) > 1.9), errs


@pytest.mark.parametrize("alpha,beta", [(0.5, 3.0), (0.7, 2.0)])
def test_fractal_flux_in_tstar_surface_value_order_2(alpha, beta):
    """eq. (2): the intensity enters as dR/dt* = (i/alpha) t*^(1/alpha - 1); the surface
    value against the exact one, measured orders 1.94, 1.99 (alpha 0.5, beta 3) and 2.01, 2.00
    (alpha 0.7, beta 2); beta only maps z* to z and must not matter."""
    ts, p = T**alpha, 1 / alpha
    exact = (I / alpha) * gamma(p) * ts ** (p - 0.5) / (math.sqrt(D) * gamma(p + 0.5))
    errs = []
    for nz in (20, 40, 80):
        pb = FractalProblem(L=1.0, D=D, alpha=alpha, beta=beta, a=I, surface_condition="flux")
        st = Stepper("abm", pb, nz=nz, dt=ts / nz)
        st.advance(T)
        errs.append(abs(st.theta[0, 0] - exact))
    assert errs[-1] < 0.02 * exact
    assert np.all(_orders(errs) > 1.85), errs


def test_caputo_flux_surface_value_order_2():
    """eq. (1), alpha = 0.6, beta = 2: theta(0, t) = i t^(1 - alpha/2) / (sqrt(D)
    Gamma(2 - alpha/2)); measured orders 1.93, 1.98."""
    alpha = 0.6
    exact = I * T ** (1 - alpha / 2) / (math.sqrt(D) * gamma(2 - alpha / 2))
    errs = []
    for nz in (20, 40, 80):
        pb = FractionalProblem(L=1.0, D=D, alpha=alpha, beta=2.0, a=I, surface_condition="flux")
        st = Stepper("caputo-abm", pb, nz=nz, dt=5 * T / nz**2, t_end=T)
        st.advance(T)
        errs.append(abs(st.theta[0, 0] - exact))
    assert np.all(_orders(errs) > 1.85), errs


@pytest.mark.parametrize("method", ["abm", "caputo-abm"])
def test_ponding_time_and_saturated_surface(method):
    """The surface saturates (cap = 1) when 2 i sqrt(t/(pi D)) = cap: t_p = pi D (cap/2i)^2
    = 0.0314. Ponded from there on: theta(0) = cap exactly, theta <= cap everywhere, the excess
    runs off, and the column takes less than the rain."""
    cap = 1.0
    t_p = math.pi * D * (cap / (2 * I)) ** 2
    P = FractalProblem if method == "abm" else FractionalProblem
    pb = P(L=1.0, D=D, alpha=1.0, beta=2.0, a=I, surface_condition="flux",
           soil=Soil(0.0, cap))
    dt = 2e-4
    st = Stepper(method, pb, nz=160, dt=dt, t_end=T)
    seen = None
    for t in np.arange(1, int(round(T / dt)) + 1) * dt:
        st.advance(float(t))
        if seen is None and st.stats()["switches"] > 0:
            seen = float(t)
        assert np.max(st.theta) <= cap
    assert seen is not None and abs(seen - t_p) < 0.03 * t_p, (seen, t_p)
    assert st.theta[0, 0] == cap
    b = st.balance()
    assert b["runoff"][0] > 0.1 * b["offered"][0]
    assert b["offered"][0] == pytest.approx(I * T, rel=1e-12)
    assert b["infiltrated"][0] + b["runoff"][0] == pytest.approx(b["offered"][0], rel=1e-12)
    assert b["closure_relative"][0] < 1e-10


def test_ponding_switches_off_between_bursts_and_on_again():
    """A two-burst storm on a bounded column: ponded in each burst, back to the flux in the
    dry gap (the surface drains below saturation), never above saturation; noise columns
    switch on their own."""
    rain = hydro.Rainfall(((0.0, 2.0), (0.1, 0.0), (0.4, 2.0), (0.5, 0.0)))
    pb = FractalProblem(L=1.0, D=0.05, alpha=1.0, beta=2.0, rain=rain, surface_condition="flux",
                        soil=Soil(0.05, 0.45))
    st = Stepper("abm", pb, ncol=3, nz=40, dt=1e-3, noise=Noise(0.2, seed=2))
    states = {}
    for t in (0.09, 0.3, 0.49, 0.8):
        st.advance(t)
        states[t] = st._core.ponded.copy()
        assert np.max(st.theta) <= 0.4 + 1e-15
    assert states[0.09].all() and not states[0.3].any() and states[0.49].all()
    assert not states[0.8].any()  # the rain has ended: no-flux
    b = st.balance()
    assert np.all(b["runoff"] > 0) and np.all(b["closure_relative"] < 1e-10)
    assert st.stats()["switches"] >= 9  # each column: on, off, on, off


def test_methods_answer_which_backends_take_the_flux_surface():
    fr = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.5, surface_condition="flux")
    fc = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=2.0, a=0.5, surface_condition="flux")
    assert hydro.methods(fr) == ["abm"]
    assert hydro.methods(fc) == ["caputo-abm"]
    assert "analytic" in hydro.methods(FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.5))
    why = hydro.analytic.applies(fr)
    assert why is not None and "flux" in why
    for m in ("analytic", "fipy", "skfem"):
        with pytest.raises(ValueError, match="flux"):
            Stepper(m, fr, nz=10, dt=1e-3)
    with pytest.raises(ValueError, match="surface_condition"):
        FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, surface_condition="neumann")


@pytest.mark.parametrize("method", ["abm", "caputo-abm"])
def test_resume_mid_ponding_is_bit_identical(method):
    """state() / load_state() carry the ponding flag and the balance accumulators."""
    P = FractalProblem if method == "abm" else FractionalProblem
    kw = dict(noise=Noise(0.3, seed=4), ncol=2) if method == "abm" else {}
    pb = P(L=1.0, D=0.05, alpha=0.8, beta=2.0, a=2.0, rain_duration=0.3,
           surface_condition="flux", soil=Soil(0.0, 0.4))

    def make():
        return Stepper(method, pb, nz=30, dt=1e-3, t_end=0.6, **kw)

    a = make()
    a.advance(0.2)
    assert a.stats()["switches"] > 0
    s = a.state()
    b = make()
    b.load_state(s)
    for st in (a, b):
        st.advance(0.6)
    np.testing.assert_array_equal(a.theta, b.theta)
    ba, bb = a.balance(), b.balance()
    for k in ba:
        np.testing.assert_array_equal(ba[k], bb[k], err_msg=k)
