"""Mittag-Leffler function E_{alpha,beta}(z), z <= 0: closed forms, series, asymptotics, shape."""

import math

import numpy as np
import pytest
from scipy.special import erfcx

from hydro.mittag_leffler import _by_contour, mittag_leffler, ml_asymptotic

X = np.concatenate([[0.0], np.logspace(-6, 8, 57)])


def _series(z: float, alpha: float, beta: float) -> float:
    """Defining power series, summed in double precision (only used for |z| <= 1)."""
    total, k = 0.0, 0
    while True:
        term = z**k / math.gamma(alpha * k + beta)
        total += term
        k += 1
        if k > 5 and abs(term) < 1e-18:
            return total


def test_alpha_one_is_exponential():
    np.testing.assert_allclose(mittag_leffler(-X, 1.0), np.exp(-X), rtol=1e-13, atol=0)
    x = X[1:]
    np.testing.assert_allclose(mittag_leffler(-x, 1.0, 2.0), -np.expm1(-x) / x, rtol=1e-13)


def test_alpha_one_contour_matches_closed_forms():
    # The public function uses closed forms at alpha = 1; the contour itself must agree there
    # too (the pole s = -x lies left of the parabola), absolutely to ~1e-14 (relative where
    # the value is not exponentially small).
    x = np.array([0.0, 1e-2, 0.5, 3.0, 20.0, 1e3, 1e6])
    np.testing.assert_allclose(_by_contour(-x, 1.0, 1.0), np.exp(-x), rtol=1e-12, atol=1e-15)
    exact = np.concatenate([[1.0], -np.expm1(-x[1:]) / x[1:]])
    np.testing.assert_allclose(_by_contour(-x, 1.0, 2.0), exact, rtol=1e-11)


def test_alpha_half_is_erfcx():
    # E_{1/2}(-x) = exp(x^2) erfc(x) = erfcx(x), from 1e-6 to 1e8 where E ~ 1/(x sqrt(pi))
    np.testing.assert_allclose(mittag_leffler(-X, 0.5), erfcx(X), rtol=1e-12, atol=0)


@pytest.mark.parametrize("alpha", [0.1, 1 / 3, 0.5, 0.75, 0.9, 0.99])
@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_series_for_small_argument(alpha, beta):
    z = -np.array([0.0, 1e-4, 0.01, 0.3, 1.0])
    ref = np.array([_series(v, alpha, beta) for v in z])
    np.testing.assert_allclose(mittag_leffler(z, alpha, beta), ref, rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("alpha", [0.1, 1 / 3, 0.5, 0.75, 0.9, 0.99])
@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_asymptotic_expansion_for_large_argument(alpha, beta):
    # E_{alpha,beta}(-x) ~ sum_k (-1)^{k+1} x^{-k} / Gamma(beta - alpha k); for x >= 1e3 eight
    # terms are exact to rounding, and the value itself is as small as ~1e-8: relative check.
    x = np.array([1e3, 1e5, 1e8])
    np.testing.assert_allclose(mittag_leffler(-x, alpha, beta), ml_asymptotic(-x, alpha, beta, 8),
                               rtol=1e-10, atol=0)


@pytest.mark.parametrize("alpha", [0.1, 0.4, 0.7, 0.95])
def test_complete_monotonicity_shape(alpha):
    # E_alpha(-x), 0 < alpha <= 1, is completely monotone: 1 at 0, positive, decreasing,
    # convex; and x E_alpha(-x) -> 1/Gamma(1 - alpha) as x -> inf.
    x = np.linspace(0, 50, 2001)
    e = mittag_leffler(-x, alpha)
    assert e[0] == 1.0
    assert np.all(e > 0)
    assert np.all(np.diff(e) < 0)
    assert np.all(np.diff(e, 2) > -1e-15)
    big = 1e7
    assert big * mittag_leffler(-big, alpha) == pytest.approx(1 / math.gamma(1 - alpha), rel=1e-6)


def test_relaxation_ode_for_beta_two():
    # t E_{alpha,2}(-t^alpha) is the Riemann-Liouville integral of order 1 of E_alpha(-t^alpha):
    # d/dt [t E_{alpha,2}(-t^alpha)] = E_{alpha,1}(-t^alpha).  Check by central differences.
    alpha, t, h = 0.6, 0.7, 1e-5
    def y(s):
        return s * mittag_leffler(-(s**alpha), alpha, 2.0)
    deriv = (y(t + h) - y(t - h)) / (2 * h)
    assert deriv == pytest.approx(float(mittag_leffler(-(t**alpha), alpha)), rel=1e-8)


def test_shape_and_invalid_input():
    z = -np.arange(6.0).reshape(2, 3)
    assert mittag_leffler(z, 0.5).shape == (2, 3)
    assert float(mittag_leffler(-np.inf, 0.3)) == 0.0
    with pytest.raises(ValueError, match="alpha"):
        mittag_leffler(-1.0, 1.5)
    with pytest.raises(ValueError, match="alpha"):
        mittag_leffler(-1.0, 0.0)
    with pytest.raises(ValueError, match="beta"):
        mittag_leffler(-1.0, 0.5, -1.0)
    with pytest.raises(ValueError, match="beta"):
        mittag_leffler(-1.0, 0.5, 3.0)
    with pytest.raises(ValueError, match="z="):
        mittag_leffler(np.array([-1.0, 2.0]), 0.5)
