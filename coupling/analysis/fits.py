"""Statistical fits used by the analysis of a run (Figs. 8, 10, 14, 15, 17 of the paper).

Two families of power-law fits are offered, because the paper and the statistics literature
disagree on how to fit one:

* **least squares, as the paper does** (:func:`fit_power_law_lsq`, :func:`fit_power_law_ccdf`,
  :func:`fit_power_law_xy`): a straight line through ``log10`` of a log-binned histogram (or of
  the complementary cumulative distribution), with the coefficient of determination R^2 of that
  line. Simple and what the paper's "R-square" refers to, but the errors are not independent and
  R^2 is close to 1 for almost any heavy-tailed sample, so it is no test of the power law.
* **maximum likelihood with a goodness-of-fit test** (:func:`fit_power_law_ml`, Clauset, Shalizi &
  Newman 2009, via the ``powerlaw`` package): the exponent of ``p(x) ~ x^-alpha`` for
  ``x >= xmin``, ``xmin`` chosen by minimising the Kolmogorov-Smirnov distance, a semi-parametric
  bootstrap p-value of that distance (fixed-``xmin`` variant, see :func:`power_law_gof_pvalue`),
  and log-likelihood-ratio tests against an exponential and a lognormal alternative.

All functions take plain arrays and return small dataclasses; degenerate input (too few points,
non-positive values) raises :class:`FitError` (a ``ValueError``) with the reason, which the
analysis turns into a note in the report instead of crashing.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import optimize, special, stats

log = logging.getLogger(__name__)

#: fewest samples any distribution fit accepts
MIN_SAMPLES = 10
#: upper end of the exponent range of the ML fits (powerlaw's own default stops at 3)
ALPHA_MAX = 20.0


class FitError(ValueError):
    """The data cannot be fitted (too few points, no positive values, ...)."""


def _r2(y: np.ndarray, yhat: np.ndarray) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot (NaN when y is constant)."""
    ss_res = float(np.sum((y - yhat) ** 2))
    ss_tot = float(np.sum((y - np.mean(y)) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")


def _clean_positive(data: np.ndarray, name: str, minimum: int = MIN_SAMPLES) -> np.ndarray:
    x = np.asarray(data, dtype=float).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    if x.size < minimum:
        raise FitError(f"{name}: {x.size} positive finite values, need at least {minimum}")
    if np.unique(x).size < 3:
        raise FitError(f"{name}: fewer than 3 distinct positive values")
    return x


@dataclass
class LineFit:
    """A straight line ``log10 y = intercept + slope log10 x`` fitted by least squares."""

    slope: float
    slope_err: float
    intercept: float
    r2: float
    x: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The fitted power law ``10^intercept x^slope``."""
        return 10.0**self.intercept * np.asarray(x, dtype=float) ** self.slope


def _loglog_line(x: np.ndarray, y: np.ndarray) -> LineFit:
    lx, ly = np.log10(x), np.log10(y)
    n = lx.size
    if n < 3:
        raise FitError(f"{n} points on the log-log line, need at least 3")
    A = np.vstack([lx, np.ones_like(lx)]).T
    coef, *_ = np.linalg.lstsq(A, ly, rcond=None)
    slope, intercept = float(coef[0]), float(coef[1])
    resid = ly - (slope * lx + intercept)
    sxx = float(np.sum((lx - lx.mean()) ** 2))
    if sxx == 0:
        raise FitError("all x values equal on the log-log line")
    s2 = float(np.sum(resid**2)) / (n - 2) if n > 2 else float("nan")
    return LineFit(slope, math.sqrt(s2 / sxx), intercept, _r2(ly, slope * lx + intercept), x, y)


@dataclass
class PowerLawLSQ:
    """Least-squares power-law fit ``p(x) ~ x^-alpha`` on log-log axes (the paper's method)."""

    alpha: float
    alpha_err: float
    r2: float
    n: int
    xmin: float
    method: str
    line: LineFit = field(repr=False)

    def summary(self) -> dict:
        """Plain-number dictionary for JSON / the report."""
        return {k: v for k, v in asdict(self).items() if k != "line"}


def default_log_bins(n: int) -> int:
    """Number of log bins: sqrt(n) clipped to [6, 20] (20 bins for n >= 400; a small sample in
    20 bins leaves most bins below the 5-count floor of :func:`fit_power_law_lsq`)."""
    return int(np.clip(round(math.sqrt(max(n, 1))), 6, 20))


def log_histogram(
    data: np.ndarray, bins: int | None = None, xmin: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Log-spaced histogram: (geometric bin centres, density, counts, edges).

    ``bins`` defaults to :func:`default_log_bins`. The density is normalised by the number of
    samples >= ``xmin`` and the bin width, so it estimates the pdf of the tail; for a pure power
    law the mean density of a bin equals the pdf at a point a fixed factor above its lower edge,
    so log density vs log geometric centre has exactly
    the slope ``-alpha`` (no binning bias, only Poisson noise).
    """
    x = _clean_positive(data, "histogram data")
    lo = float(x.min()) if xmin is None else float(xmin)
    x = x[x >= lo]
    hi = float(x.max())
    if hi <= lo:
        raise FitError("histogram data span zero range")
    if bins is None:
        bins = default_log_bins(x.size)
    edges = np.geomspace(lo, hi * (1 + 1e-12), int(bins) + 1)
    counts, _ = np.histogram(x, bins=edges)
    density = counts / (x.size * np.diff(edges))
    centres = np.sqrt(edges[:-1] * edges[1:])
    return centres, density, counts, edges


def fit_power_law_lsq(
    data: np.ndarray, bins: int | None = None, xmin: float | None = None, min_count: int = 5
) -> PowerLawLSQ:
    """Fit ``p(x) ~ x^-alpha`` by least squares on the log-binned histogram (Figs. 8, 10, 15, 17).

    This is the paper's method: a straight line through log density vs log x; ``alpha = -slope``,
    its standard error from the regression, and R^2 of the line. Bins with fewer than
    ``min_count`` samples are dropped: an empty bin has no logarithm, and keeping the sparse
    far-tail bins (1-2 counts) biases the slope shallow (measured: alpha 2.38 instead of 2.5 for
    5000 Pareto samples with min_count=1, 2.48 with min_count=5).
    """
    if bins is not None and bins < 3:
        raise ValueError(f"bins={bins} must be >= 3")
    centres, density, counts, _ = log_histogram(data, bins=bins, xmin=xmin)
    keep = counts >= max(int(min_count), 1)
    line = _loglog_line(centres[keep], density[keep])
    n = int(np.sum(counts))
    return PowerLawLSQ(-line.slope, line.slope_err, line.r2, n, float(centres[0]), "pdf-lsq", line)


def fit_power_law_ccdf(data: np.ndarray, xmin: float | None = None) -> PowerLawLSQ:
    """Fit the complementary CDF ``P(X >= x) ~ x^(1-alpha)`` by least squares on log-log axes.

    Every sample is a point (no binning); ``alpha = 1 - slope``. The R^2 of a cumulative curve is
    high for nearly any monotone tail, so it is reported for comparison with the paper only.
    """
    x = _clean_positive(data, "ccdf data")
    if xmin is not None:
        x = x[x >= float(xmin)]
    xs = np.sort(x)
    n = xs.size
    ccdf = 1.0 - np.arange(n) / n  # P(X >= xs[i])
    # one point per distinct value (ties would put several ordinates at one abscissa)
    uniq, first = np.unique(xs, return_index=True)
    line = _loglog_line(uniq, ccdf[first])
    return PowerLawLSQ(1.0 - line.slope, line.slope_err, line.r2, n, float(xs[0]), "ccdf-lsq", line)


def fit_power_law_xy(x: np.ndarray, y: np.ndarray) -> LineFit:
    """Least-squares power law ``y = A x^b`` through positive (x, y) pairs (Fig. 14 counts).

    Pairs with ``y <= 0`` are dropped; returns the log-log line (``slope`` = b) with R^2.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x and y shapes differ: {x.shape} vs {y.shape}")
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if keep.sum() < 3:
        raise FitError(f"{int(keep.sum())} positive (x, y) pairs, need at least 3")
    return _loglog_line(x[keep], y[keep])


@dataclass
class GaussianFit:
    """Gaussian fit of a sample: by moments (ML) and by least squares on its histogram."""

    mu: float
    sigma: float
    mu_ml: float
    sigma_ml: float
    r2: float
    n: int
    normal_p: float
    centres: np.ndarray = field(repr=False)
    density: np.ndarray = field(repr=False)

    def pdf(self, x: np.ndarray) -> np.ndarray:
        """The least-squares Gaussian density at ``x``."""
        return _gauss(np.asarray(x, dtype=float), self.mu, self.sigma)

    def summary(self) -> dict:
        """Plain-number dictionary for JSON / the report."""
        return {k: v for k, v in asdict(self).items() if k not in ("centres", "density")}


def _gauss(x: np.ndarray, mu: float, sigma: float) -> np.ndarray:
    return np.exp(-0.5 * ((x - mu) / sigma) ** 2) / (abs(sigma) * math.sqrt(2 * math.pi))


def fit_gaussian(data: np.ndarray, bins: int | None = None) -> GaussianFit:
    """Fit a normal density to the histogram of ``data`` by least squares (Fig. 10 top, Fig. 17).

    ``mu``, ``sigma`` and R^2 (linear axes, as the paper's "R-square") come from the histogram
    fit; ``mu_ml``, ``sigma_ml`` are the sample mean and standard deviation (the maximum
    likelihood estimates). R^2 of a histogram is lenient (a half-bell fits an exponential decay
    with R^2 ~ 0.86, a Laplace sample gives 0.93), so ``normal_p``, the p-value of D'Agostino and
    Pearson's omnibus normality test (``scipy.stats.normaltest``, n >= 20), is reported too.
    The histogram spans the central 99 % of the sample (a few far outliers would otherwise
    squeeze the whole bell into one bin and make R^2 meaningless; the density is still
    normalised by the full sample size); ``bins`` defaults to the Freedman-Diaconis rule,
    capped to [8, 60].
    """
    x = np.asarray(data, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size < MIN_SAMPLES:
        raise FitError(f"{x.size} finite values, need at least {MIN_SAMPLES}")
    mu0, s0 = float(np.mean(x)), float(np.std(x, ddof=1))
    if not s0 > 0:
        raise FitError("all values equal: zero spread")
    lo, hi = np.percentile(x, [0.5, 99.5])
    if not hi > lo:
        lo, hi = float(x.min()), float(x.max())
    if bins is None:
        q75, q25 = np.percentile(x, [75, 25])
        h = 2 * (q75 - q25) / x.size ** (1 / 3)
        bins = int(np.clip(np.ceil((hi - lo) / h) if h > 0 else 8, 8, 60))
    counts, edges = np.histogram(x, bins=int(bins), range=(lo, hi))
    density = counts / (x.size * np.diff(edges))
    centres = 0.5 * (edges[:-1] + edges[1:])
    try:
        (mu, sigma), _ = optimize.curve_fit(_gauss, centres, density, p0=(mu0, s0), maxfev=5000)
        sigma = abs(float(sigma))
        mu = float(mu)
    except (RuntimeError, optimize.OptimizeWarning) as exc:  # pragma: no cover - rare
        log.warning("Gaussian least-squares fit failed (%s); using moments", exc)
        mu, sigma = mu0, s0
    r2 = _r2(density, _gauss(centres, mu, sigma))
    try:
        normal_p = float(stats.normaltest(x).pvalue) if x.size >= 20 else float("nan")
    except ValueError:  # pragma: no cover - scipy refuses tiny samples
        normal_p = float("nan")
    return GaussianFit(mu, sigma, mu0, s0, r2, int(x.size), normal_p, centres, density)


@dataclass
class PowerLawML:
    """Maximum-likelihood power-law fit of the tail with goodness-of-fit numbers."""

    alpha: float
    alpha_err: float
    xmin: float
    n_tail: int
    n: int
    ks: float
    p_value: float
    n_boot: int
    lr_exponential: float
    p_exponential: float
    lr_lognormal: float
    p_lognormal: float
    discrete: bool

    def summary(self) -> dict:
        """Plain-number dictionary for JSON / the report."""
        return asdict(self)


def _ks_power_law(tail: np.ndarray, xmin: float, alpha: float) -> float:
    """KS distance between the tail sample and the continuous power law (xmin, alpha)."""
    xs = np.sort(tail)
    n = xs.size
    cdf = 1.0 - (xs / xmin) ** (1.0 - alpha)
    upper = np.arange(1, n + 1) / n
    lower = np.arange(0, n) / n
    return float(max(np.max(upper - cdf), np.max(cdf - lower)))


def power_law_gof_pvalue(
    data: np.ndarray, xmin: float, alpha: float, n_boot: int = 200, seed: int = 0
) -> tuple[float, float]:
    """Bootstrap p-value of the KS distance of a continuous power-law fit (Clauset et al. 2009).

    Semi-parametric bootstrap with ``xmin`` held fixed: each synthetic sample has the observed
    tail size (the values below ``xmin`` do not enter a fixed-``xmin`` statistic) and is drawn
    from the fitted power law, the exponent is re-estimated by the closed-form MLE
    ``1 + n / sum(ln(x / xmin))`` and the KS distance recomputed. Returns ``(ks_obs, p)`` with
    ``p`` = fraction of synthetic distances >= the observed one; ``p < 0.1`` rejects the power
    law. Holding ``xmin`` fixed makes the test slightly liberal (it does not pay for choosing
    ``xmin``); it is what keeps it cheap enough for every figure.
    """
    x = np.asarray(data, dtype=float).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    tail = x[x >= xmin]
    if tail.size < MIN_SAMPLES or not alpha > 1:
        raise FitError(f"tail of {tail.size} values with alpha={alpha}: no bootstrap possible")
    ks_obs = _ks_power_law(tail, xmin, alpha)
    rng = np.random.default_rng(seed)
    nt = tail.size
    hits = 0
    for _ in range(int(n_boot)):
        syn = xmin * (1.0 - rng.random(nt)) ** (-1.0 / (alpha - 1.0))
        a_hat = 1.0 + nt / float(np.sum(np.log(syn / xmin)))
        if _ks_power_law(syn, xmin, a_hat) >= ks_obs:
            hits += 1
    return ks_obs, hits / max(int(n_boot), 1)


def _min_tail(n: int, cap: int = 50) -> int:
    """Fewest values a fitted tail keeps: a fifth of the sample, at least 10, at most ``cap``."""
    return int(min(max(n // 5, MIN_SAMPLES), cap, n))


def select_xmin(data: np.ndarray, n_candidates: int = 200, min_tail: int = 50) -> float:
    """Clauset's xmin: the candidate minimising the KS distance of the continuous power-law fit.

    Candidates are at most ``n_candidates`` sample quantiles (``powerlaw`` scans every distinct
    value, which takes ~20 s for 10^4 samples); each keeps at least ``min(min_tail, n/5)``
    values (and at least 10) above it.
    """
    x = np.sort(_clean_positive(data, "xmin data"))
    keep = _min_tail(x.size, min_tail)
    hi = x.size - keep
    if hi <= 0:
        return float(x[0])
    cand = np.unique(x[np.unique(np.linspace(0, hi, min(n_candidates, hi + 1)).astype(int))])
    best, best_d = float(x[0]), math.inf
    for xm in cand:
        tail = x[x >= xm]
        s = float(np.sum(np.log(tail / xm)))
        if s <= 0:
            continue
        a = 1.0 + tail.size / s
        d = _ks_power_law(tail, xm, a)
        if d < best_d:
            best, best_d = float(xm), d
    return best


def _zeta(alpha: float, x: np.ndarray | float) -> np.ndarray:
    return special.zeta(alpha, x)


def discrete_power_law_mle(tail: np.ndarray, xmin: int) -> float:
    """MLE of alpha for the discrete power law ``p(x) = x^-alpha / zeta(alpha, xmin)``, x >= xmin.

    Maximises ``-alpha sum(ln x) - n ln zeta(alpha, xmin)`` on (1, 20) (Clauset et al. eq. 3.5).
    """
    s = float(np.sum(np.log(tail)))
    n = tail.size

    def nll(a: float) -> float:
        return a * s + n * math.log(float(_zeta(a, xmin)))

    res = optimize.minimize_scalar(nll, bounds=(1.0 + 1e-6, ALPHA_MAX), method="bounded")
    return float(res.x)


def _ks_discrete(tail: np.ndarray, xmin: int, alpha: float) -> float:
    """KS distance between integer data >= xmin and the discrete power law (xmin, alpha)."""
    xs = np.sort(tail)
    u, cnt = np.unique(xs, return_counts=True)
    emp = np.cumsum(cnt) / xs.size  # S(u_i) = P_n(X <= u_i)
    z0 = float(_zeta(alpha, xmin))
    F = 1.0 - _zeta(alpha, u + 1.0) / z0  # P(X <= u_i)
    F_before = 1.0 - _zeta(alpha, u) / z0  # P(X <= u_i - 1), where S is the previous step
    emp_before = np.concatenate([[0.0], emp[:-1]])
    return float(max(np.max(np.abs(emp - F)), np.max(np.abs(emp_before - F_before))))


def sample_discrete_power_law(
    n: int,
    xmin: int,
    alpha: float,
    rng: np.random.Generator,
    table: int = 100_000,
    _cdf: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Exact inverse-CDF draws of the discrete power law up to ``xmin + table``; beyond, the
    continuous approximation ``floor((xmin - 1/2)(1 - u)^(-1/(alpha-1)) + 1/2)`` (Clauset et al.
    App. D), whose error there is far below the sampling noise."""
    if _cdf is None:
        ks = np.arange(xmin, xmin + table, dtype=float)
        cdf = 1.0 - _zeta(alpha, ks + 1.0) / float(_zeta(alpha, xmin))
    else:
        ks, cdf = _cdf
    u = rng.random(n)
    idx = np.searchsorted(cdf, u, side="left")
    out = np.empty(n)
    inside = idx < ks.size
    out[inside] = ks[idx[inside]]
    far = ~inside
    out[far] = np.floor((xmin - 0.5) * (1.0 - u[far]) ** (-1.0 / (alpha - 1.0)) + 0.5)
    return np.maximum(out, ks[-1] + 1, where=far, out=out)


def discrete_power_law_gof_pvalue(
    data: np.ndarray, xmin: int, alpha: float, n_boot: int = 200, seed: int = 0
) -> tuple[float, float]:
    """Bootstrap p-value of the KS distance of a discrete power-law fit (xmin fixed).

    As :func:`power_law_gof_pvalue`, with synthetic tails from
    :func:`sample_discrete_power_law` and alpha refitted by :func:`discrete_power_law_mle`.
    """
    x = np.asarray(data, dtype=float).ravel()
    x = np.round(x[np.isfinite(x) & (x > 0)])
    xmin = int(round(xmin))
    tail = x[x >= xmin]
    if tail.size < MIN_SAMPLES or not alpha > 1:
        raise FitError(f"tail of {tail.size} values with alpha={alpha}: no bootstrap possible")
    ks_obs = _ks_discrete(tail, xmin, alpha)
    rng = np.random.default_rng(seed)
    ks = np.arange(xmin, xmin + 100_000, dtype=float)
    table = (ks, 1.0 - _zeta(alpha, ks + 1.0) / float(_zeta(alpha, xmin)))
    hits = 0
    for _ in range(int(n_boot)):
        syn = sample_discrete_power_law(tail.size, xmin, alpha, rng, _cdf=table)
        a_hat = discrete_power_law_mle(syn, xmin)
        if _ks_discrete(syn, xmin, a_hat) >= ks_obs:
            hits += 1
    return ks_obs, hits / max(int(n_boot), 1)


def fit_power_law_ml(
    data: np.ndarray,
    xmin: float | None = None,
    discrete: bool = False,
    n_boot: int = 200,
    seed: int = 0,
) -> PowerLawML:
    """Maximum-likelihood power-law fit with KS distance, bootstrap p and likelihood-ratio tests.

    Uses ``powerlaw.Fit``; ``xmin``, unless given, minimises the KS distance: ``powerlaw``'s own
    scan for discrete data or up to 200 distinct values, :func:`select_xmin` on quantiles above
    that (same criterion, coarser grid); either way the tail keeps at least min(50, n/5) values
    (and 10), so a handful of extreme points cannot make the fit. The likelihood ratios are
    ``powerlaw``'s normalised log-likelihood ratios ``R`` (positive favours the power law) with
    their two-sided p-values (small p: the sign of ``R`` is significant). The bootstrap p-value is
    :func:`power_law_gof_pvalue` (continuous) or :func:`discrete_power_law_gof_pvalue`
    (``discrete=True``, integer data); ``n_boot=0`` skips it (p = NaN).
    """
    import powerlaw  # local: optional at import time of the package

    x = _clean_positive(data, "power-law data")
    xmin_arg: float | tuple[float, float] | None = xmin
    if xmin is None and not discrete and np.unique(x).size > 200:
        xmin_arg = select_xmin(x)
    elif xmin is None and discrete:
        xmin_arg = _select_discrete_xmin(x, powerlaw)
    elif xmin is None:
        # keep a tail worth fitting: powerlaw alone may pick an xmin with 5 values above it
        xs = np.sort(x)
        keep = _min_tail(xs.size)
        xmin_arg = (float(xs[0]), float(xs[xs.size - keep]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            # powerlaw 2.0's default alpha range is [0, 3]: steeper tails are silently clipped
            # to alpha = 3, so the range is widened explicitly
            fit = powerlaw.Fit(
                x,
                xmin=xmin_arg,
                discrete=discrete,
                verbose=0,
                parameter_ranges={"alpha": [1.0, ALPHA_MAX]},
            )
            pl = fit.power_law
            alpha = float(pl.alpha)
            sigma = float(pl.sigma)
            fxmin = float(fit.xmin)
            # powerlaw 2.0's Distribution.KS() raises NameError; .D holds the KS distance
            ks = float(pl.D)
            tail = x[x >= fxmin]
            if tail.size < MIN_SAMPLES or not np.isfinite(alpha):
                raise FitError(f"power-law tail above xmin={fxmin:g} has {tail.size} values")
            lr_e, p_e = _compare(fit, "exponential")
            lr_l, p_l = _compare(fit, "lognormal")
    p_boot = float("nan")
    nb = 0
    if n_boot > 0:
        gof = discrete_power_law_gof_pvalue if discrete else power_law_gof_pvalue
        _, p_boot = gof(x, fxmin, alpha, n_boot=n_boot, seed=seed)
        nb = int(n_boot)
    return PowerLawML(
        alpha,
        sigma,
        fxmin,
        int(tail.size),
        int(x.size),
        ks,
        p_boot,
        nb,
        lr_e,
        p_e,
        lr_l,
        p_l,
        bool(discrete),
    )


def _select_discrete_xmin(x: np.ndarray, powerlaw) -> float:
    """Clauset's xmin for integer data: the distinct value minimising the KS distance of the
    discrete fit, among those leaving at least ``_min_tail`` values in the tail.

    ``powerlaw`` 2.0 fails on a discrete fit given an xmin *range* when the data have few
    distinct values ("No data points in defined range of the distribution": seen on the trigger
    intervals of Simulation 1, 17 distinct step counts, 700 of 861 equal to one step), so the
    scan is done here, one fixed-xmin fit per candidate.
    """
    xs = np.sort(x)
    hi = xs[xs.size - _min_tail(xs.size)]
    best, best_d = None, np.inf
    for u in np.unique(xs[xs <= hi]):
        try:
            f = powerlaw.Fit(x, xmin=float(u), discrete=True, verbose=0,
                             parameter_ranges={"alpha": [1.0, ALPHA_MAX]})
            d = float(f.power_law.D)
        except Exception as exc:  # noqa: BLE001 - powerlaw raises many kinds on bad tails
            log.debug("discrete xmin=%g skipped: %s", u, exc)
            continue
        if np.isfinite(d) and d < best_d:
            best, best_d = float(u), d
    if best is None:
        raise FitError("no xmin candidate gives a discrete power-law fit")
    return best


def _compare(fit, other: str) -> tuple[float, float]:
    try:
        r, p = fit.distribution_compare("power_law", other, normalized_ratio=True)
        return float(r), float(p)
    except Exception as exc:  # noqa: BLE001 - powerlaw raises many kinds on bad alternatives
        log.info("likelihood ratio power_law vs %s failed: %s", other, exc)
        return float("nan"), float("nan")


def lattice_unit(data: np.ndarray, unit: float | None = None, rtol: float = 1e-6) -> float | None:
    """Return ``unit`` (or the smallest positive value) if every value is an integer multiple of it.

    Trigger times are recorded on the DEM step, so their intervals are multiples of ``dt``; such
    data are fitted as discrete (in units of the lattice step).
    """
    x = np.asarray(data, dtype=float).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    if x.size == 0:
        return None
    u = float(unit) if unit else float(x.min())
    if u <= 0:
        return None
    k = x / u
    if np.all(np.abs(k - np.round(k)) <= rtol * np.maximum(k, 1.0) + 1e-9) and np.all(
        np.round(k) >= 1
    ):
        return u
    return None


CONFIDENCE = 0.95


def loglog_band(line: LineFit, x: np.ndarray, level: float = CONFIDENCE,
                prediction: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise ``level`` band (lower, upper) of the log-log line ``line`` at ``x``.

    The band of ``log10 y``: ``a + b u +- t s sqrt(1/n + (u - mean u)^2 / Sxx)`` with
    ``u = log10 x``, ``s`` the residual standard deviation and ``t`` Student's quantile with
    ``n - 2`` degrees of freedom; ``prediction`` adds the scatter of a new point (``1 +``
    under the root). Returned as values of ``y`` (``10**``).
    """
    u = np.log10(np.asarray(line.x, dtype=float))
    v = np.log10(np.asarray(line.y, dtype=float))
    n = u.size
    fit_u = line.intercept + line.slope * u
    dof = n - 2
    s2 = float(np.sum((v - fit_u) ** 2)) / dof if dof > 0 else math.nan
    sxx = float(np.sum((u - u.mean()) ** 2))
    ux = np.log10(np.asarray(x, dtype=float))
    var = s2 * ((1.0 if prediction else 0.0) + 1.0 / n + (ux - u.mean()) ** 2 / sxx)
    half = float(stats.t.ppf(0.5 + level / 2.0, dof)) * np.sqrt(var) if dof > 0 else np.nan
    mid = line.intercept + line.slope * ux
    return 10.0 ** (mid - half), 10.0 ** (mid + half)
