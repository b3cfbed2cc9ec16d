"""Power-law and Gaussian fits recover known parameters from samples of known distributions."""

from __future__ import annotations

import numpy as np
import pytest

from coupling.analysis import fits

ALPHA = 2.5  # pdf p(x) ~ x^-2.5 for x >= 1: numpy's pareto(a) + 1 has a = alpha - 1


def _pareto(n: int, seed: int, alpha: float = ALPHA, xmin: float = 1.0) -> np.ndarray:
    return xmin * (np.random.default_rng(seed).pareto(alpha - 1.0, n) + 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lsq_histogram_recovers_exponent(seed: int) -> None:
    """Least squares on the log-binned pdf (the paper's method).

    With n = 5000 and 20 log bins the estimator's spread over 40 seeds is 0.05 and its bias
    -0.02 (measured; the regression's own standard error is ~0.04): 0.15 is three spreads.
    """
    f = fits.fit_power_law_lsq(_pareto(5000, seed))
    assert f.alpha == pytest.approx(ALPHA, abs=0.15)
    assert f.r2 > 0.97
    assert 0 < f.alpha_err < 0.15


def test_lsq_ccdf_recovers_exponent() -> None:
    """CCDF slope 1 - alpha; spread over seeds at n = 5000 is ~0.04 (measured): tolerance 0.12."""
    f = fits.fit_power_law_ccdf(_pareto(5000, 3))
    assert f.alpha == pytest.approx(ALPHA, abs=0.12)


@pytest.mark.parametrize("seed", [0, 1])
def test_ml_recovers_exponent_and_does_not_reject(seed: int) -> None:
    """MLE sigma = (alpha - 1) / sqrt(n_tail) ~ 0.03 at n = 3000; allow 4 sigma (+ xmin choice)."""
    f = fits.fit_power_law_ml(_pareto(3000, seed), n_boot=100, seed=seed)
    assert f.alpha == pytest.approx(ALPHA, abs=4 * f.alpha_err + 0.02)
    assert f.alpha_err == pytest.approx((f.alpha - 1) / np.sqrt(f.n_tail), rel=0.05)
    assert f.p_value >= 0.1  # a true power law is not rejected by the KS bootstrap
    assert f.ks < 1.36 / np.sqrt(f.n_tail)  # KS distance inside the 95 % band
    assert not (f.lr_exponential < 0 and f.p_exponential < 0.1)


@pytest.mark.parametrize("discrete", [False, True])
def test_ml_steep_tail_not_clipped(discrete: bool) -> None:
    """alpha = 4.5 is found (powerlaw 2.0 alone clips every exponent to 3)."""
    rng = np.random.default_rng(4)
    if discrete:
        x = fits.sample_discrete_power_law(3000, 5, 4.5, rng)
    else:
        x = 1.0 + rng.pareto(3.5, 3000)
    f = fits.fit_power_law_ml(x, xmin=5 if discrete else 1.0, discrete=discrete, n_boot=0)
    assert f.alpha == pytest.approx(4.5, abs=4 * f.alpha_err)
    assert f.alpha_err == pytest.approx(3.5 / np.sqrt(3000), rel=0.1)


def test_ml_distinguishes_exponential_sample() -> None:
    """An exponential tail is preferred over a power law by the likelihood ratio, and rejected."""
    x = 1.0 + np.random.default_rng(5).exponential(1.0, 3000)
    f = fits.fit_power_law_ml(x, xmin=1.0, n_boot=100)
    assert f.lr_exponential < 0 and f.p_exponential < 1e-3
    assert f.p_value < 0.1


def test_gof_pvalue_is_uniform_scale_for_true_model() -> None:
    """For the exact model (known xmin) the bootstrap p-value is not systematically small."""
    ps = []
    for seed in range(6):
        x = _pareto(400, 100 + seed)
        a = 1.0 + x.size / np.sum(np.log(x))
        ps.append(fits.power_law_gof_pvalue(x, 1.0, a, n_boot=100, seed=seed)[1])
    assert np.mean(ps) > 0.2


def test_discrete_sampler_matches_pmf() -> None:
    """Draws of p(k) = k^-alpha / zeta(alpha, kmin): frequencies within 4 binomial sigmas."""
    from scipy.special import zeta

    x = fits.sample_discrete_power_law(20000, 3, 2.3, np.random.default_rng(0))
    k = np.arange(3, 9)
    p = k**-2.3 / zeta(2.3, 3)
    freq = np.array([(x == kk).mean() for kk in k])
    assert np.all(np.abs(freq - p) < 4 * np.sqrt(p * (1 - p) / x.size))


def test_discrete_lattice_ml() -> None:
    """Lattice data (intervals in multiples of dt) fitted as discrete in units of the step.

    n_tail ~ 3000: sigma ~ (alpha - 1)/sqrt(n) ~ 0.025; tolerance 0.1 (4 sigma)."""
    x = fits.sample_discrete_power_law(3000, 4, ALPHA, np.random.default_rng(7))
    assert fits.lattice_unit(x * 1e-3, 1e-3) == 1e-3
    assert fits.lattice_unit(np.array([0.0015, 0.003]), 1e-3) is None
    f = fits.fit_power_law_ml(x, discrete=True, n_boot=50)
    assert f.alpha == pytest.approx(ALPHA, abs=0.1)
    assert f.p_value >= 0.1  # the discrete bootstrap does not reject a true discrete power law
    g = np.random.default_rng(8).geometric(0.2, 3000).astype(float)  # discrete exponential
    # xmin fixed at the start of the support: with xmin free, the KS scan retreats into the far
    # tail (~150 values), where a steep power law and an exponential are indistinguishable
    fg = fits.fit_power_law_ml(g, xmin=1, discrete=True, n_boot=50)
    assert fg.lr_exponential < 0 and fg.p_exponential < 1e-3 and fg.p_value < 0.1


@pytest.mark.parametrize(("mu", "sigma"), [(0.0, 1.0), (-3e-4, 2e-5)])
def test_gaussian_fit_recovers_mu_sigma(mu: float, sigma: float) -> None:
    """n = 4000: the standard errors are sigma/sqrt(n) ~ 0.016 sigma (mean) and ~0.011 sigma (sd);
    the histogram least squares is noisier, tolerance 0.06 sigma."""
    x = np.random.default_rng(11).normal(mu, sigma, 4000)
    g = fits.fit_gaussian(x)
    assert g.mu == pytest.approx(mu, abs=0.06 * sigma)
    assert g.sigma == pytest.approx(sigma, rel=0.06)
    assert g.mu_ml == pytest.approx(mu, abs=0.05 * sigma)
    assert g.sigma_ml == pytest.approx(sigma, rel=0.04)
    assert g.r2 > 0.95


def test_gaussian_normality_test_rejects_heavy_tail() -> None:
    """The histogram R^2 is lenient (a Pareto sample still scores ~0.95): the normality test is
    what tells a bell from a heavy tail."""
    g = fits.fit_gaussian(_pareto(4000, 1))
    assert g.normal_p < 1e-6
    ps = [fits.fit_gaussian(np.random.default_rng(s).normal(0, 1, 500)).normal_p for s in range(5)]
    assert np.median(ps) > 0.05


def test_xy_power_law() -> None:
    k = np.arange(1, 5)
    f = fits.fit_power_law_xy(k, 300 * k**-1.7)
    assert f.slope == pytest.approx(-1.7, abs=1e-12) and f.r2 == pytest.approx(1.0)
    with pytest.raises(fits.FitError):
        fits.fit_power_law_xy(k, np.array([3, 0, 0, 0]))


@pytest.mark.parametrize("bad", [[], [1.0] * 50, [-1.0, 0.0, 2.0], [1.0, 2.0, 3.0]])
def test_degenerate_data_raise_fiterror(bad: list[float]) -> None:
    for fn in (fits.fit_power_law_lsq, fits.fit_power_law_ccdf, fits.fit_power_law_ml):
        with pytest.raises(ValueError):
            fn(np.array(bad))


def test_bad_bins_named() -> None:
    with pytest.raises(ValueError, match="bins=2"):
        fits.fit_power_law_lsq(_pareto(100, 0), bins=2)


def test_discrete_ml_fit_with_few_distinct_values():
    # most intervals one recording step (as in Simulation 1's trigger intervals): powerlaw's own
    # discrete xmin scan fails there; the fit must still recover the exponent
    alpha = 2.8
    x = fits.sample_discrete_power_law(900, 1, alpha, np.random.default_rng(3))
    assert np.unique(x).size < 40 and np.mean(x == 1) > 0.6
    f = fits.fit_power_law_ml(x, discrete=True, n_boot=0)
    assert abs(f.alpha - alpha) < 4 * f.alpha_err + 0.05
