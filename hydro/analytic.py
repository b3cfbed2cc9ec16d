"""Method "analytic": the Fourier-series solution of eq. (2) for constant D and no noise.

With t* = t^alpha, z* = z^{beta/2}, xi = z*/L*, eq. (2) is the heat equation
theta_t* = D theta_z*z* on 0 <= xi <= 1 (eq. (4) for beta = 2). While it rains
(t <= rain_duration) the data are theta(0, t) = a t, theta(L, t) = d + d_rate t, theta(z, 0) = 0
and the solution is (the corrected eq. (5), derivation in docs/model.md (ABM))::

    theta = g + q + sum_n c_n(t) sin(n pi xi)
    g     = a t (1 - xi) + (d + d_rate t) xi                         (lift of the boundary data)
    q     = (p t*^(p-1) L*^2 / D) (a Q1(xi) + d_rate Q2(xi))          (quasi-steady part)
    c_n   = b_n(0) e^{-x_n} - f_n t E_p(x_n),   x_n = lambda_n t*,  lambda_n = D (n pi / L*)^2
    b_n(0) = 2 d (-1)^n / (n pi),  f_n = 2 (a + (-1)^{n+1} d_rate) / (n pi),  p = 1/alpha
    E_p(x) = 1F1(1; 1 + p; -x) - p / x

Subtracting the quasi-steady part q (whose sine coefficients are the 1/x leading term of
f_n t 1F1) makes the remaining coefficients decay like n^-5 instead of n^-3, so few terms
are needed even at small t. After the rain the surface is no-flux; the solution is expanded in
the eigenfunctions cos((n - 1/2) pi xi) of the mixed problem, starting from the exact
projection of the rain-phase solution at t = rain_duration.

All special functions are evaluated in real arithmetic: 1F1(1; 1+p; -x) by Gauss-Jacobi
quadrature of p int_0^1 e^{-x s} (1-s)^{p-1} ds for x <= 40 and by its (convergent to
e^{-x} accuracy) asymptotic series for x > 40, so nothing overflows for large D t^alpha.

Stepper core (:mod:`hydro.stepper`): ``BATCHED`` and ``EXACT``; :func:`make_core`'s core sums
the series at each time it is stepped to, exactly (no stepping error), on nodes uniform in z*
by FFT. Its cost is one evaluation per requested time (a coupled run: every exchange); see
``WORK_MAX`` for the rate per term.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.fft import dct, dst
from scipy.special import roots_jacobi

from .problems import FractalProblem, FractionalProblem

log = logging.getLogger(__name__)

TOL = 1e-13  # relative truncation target of the series (relative to the boundary scale)
N_MAX = 200_000  # hard cap on the number of Fourier terms per output time
_X_ASYM = 40.0  # switch from quadrature to the asymptotic series of 1F1
_CHUNK = 2_000_000  # elements per block of the (terms x points) matrices


# --------------------------------------------------------------------------------------------
# Kummer's function 1F1(1; 1 + p; -x) and E_p(x) = 1F1 - p/x
# --------------------------------------------------------------------------------------------
_JACOBI_CACHE: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _jacobi(p: float) -> tuple[np.ndarray, np.ndarray]:
    if p not in _JACOBI_CACHE:
        y, w = roots_jacobi(64, p - 1.0, 0.0)
        _JACOBI_CACHE[p] = (0.5 * (1.0 + y), w * p * 2.0**-p)
    return _JACOBI_CACHE[p]


def kummer_1f1(p: float, x: np.ndarray) -> np.ndarray:
    """1F1(1; 1 + p; -x) for x >= 0, p > 0, in real arithmetic without overflow.

    This is the time kernel of the corrected eq. (5): int_0^t* e^{-lam (t*-s)} d(s^p) =
    t * 1F1(1; 1+p; -lam t*). Uses 1F1(1; 1+p; -x) = p int_0^1 e^{-x s} (1-s)^{p-1} ds
    (Gauss-Jacobi, 64 nodes, exact to rounding for x <= 40) and the asymptotic series
    p sum_k (1-p)_k / x^{k+1} beyond (truncated at its smallest term, error ~ e^{-x}).
    """
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    small = x <= _X_ASYM
    if np.any(small):
        s, w = _jacobi(p)
        out[small] = np.exp(-np.multiply.outer(x[small], s)) @ w
    if np.any(~small):
        out[~small] = p / x[~small] + _asym_tail(p, x[~small])
    return out


def _asym_tail(p: float, x: np.ndarray) -> np.ndarray:
    """p sum_{k>=1} (1-p)_k / x^{k+1}: E_p(x) for large x (x > 40), cut at the smallest term."""
    total = np.zeros_like(x)
    term = p / x
    active = np.ones(x.shape, dtype=bool)
    for k in range(1, 80):
        new = term * (k - p) / x  # (1-p)_k / x^{k+1}: ratio (k - p) / x
        active &= np.abs(new) < np.abs(term)
        if not np.any(active):
            break
        total = np.where(active, total + new, total)
        term = new
    return total


def kummer_e(p: float, x: np.ndarray) -> np.ndarray:
    """E_p(x) = 1F1(1; 1+p; -x) - p/x (x > 0): the corrected eq. (5)'s kernel after removing q."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    small = x <= _X_ASYM
    if np.any(small):
        out[small] = kummer_1f1(p, x[small]) - p / x[small]
    if np.any(~small):
        out[~small] = _asym_tail(p, x[~small])
    return out


# --------------------------------------------------------------------------------------------
# series pieces
# --------------------------------------------------------------------------------------------
def _q_poly(xi: np.ndarray, a: float, d_rate: float) -> np.ndarray:
    """a Q1 + d_rate Q2 with Q1'' = 1 - xi, Q2'' = xi, Q(0) = Q(1) = 0."""
    q1 = xi**2 / 2 - xi**3 / 6 - xi / 3
    q2 = xi**3 / 6 - xi / 6
    return a * q1 + d_rate * q2


def _q_poly_cos(k: np.ndarray, a: float, d_rate: float) -> np.ndarray:
    """2 int_0^1 (a Q1 + d_rate Q2) cos(k xi) d xi for k = (n - 1/2) pi (sin k = +-1, cos k = 0)."""
    s = np.where(np.arange(1, k.size + 1) % 2 == 1, 1.0, -1.0)
    i1 = s / k - 1 / k**2
    i2 = s / k - 2 * s / k**3
    i3 = s / k - 6 * s / k**3 + 6 / k**4
    q1 = i2 / 2 - i3 / 6 - i1 / 3
    q2 = i3 / 6 - i1 / 6
    return 2 * (a * q1 + d_rate * q2)


def _series_sum(coef: np.ndarray, freq: np.ndarray, xi: np.ndarray, fn) -> np.ndarray:
    """sum_n coef_n fn(freq_n xi) evaluated in blocks (bounded memory)."""
    out = np.zeros(xi.shape, dtype=float)
    step = max(1, _CHUNK // max(xi.size, 1))
    for i in range(0, coef.size, step):
        out += fn(np.multiply.outer(xi, freq[i:i + step])) @ coef[i:i + step]
    return out


def _sine_sum_uniform(coef: np.ndarray, nz: int) -> np.ndarray:
    """sum_n coef_n sin(n pi j / nz), j = 0..nz, by aliasing onto a DST-I (exact identity).

    sin(n pi j/nz) repeats with period 2 nz in n and flips sign under n -> 2 nz - n, so the
    coefficients fold onto r = 1..nz-1 and one DST-I of length nz-1 sums them all.
    """
    n = np.arange(1, coef.size + 1)
    r = n % (2 * nz)
    sign = np.where(r > nz, -1.0, 1.0)
    r = np.where(r > nz, 2 * nz - r, r)
    folded = np.zeros(nz + 1)
    np.add.at(folded, r, sign * coef)
    out = np.zeros(nz + 1)
    if nz >= 2:
        out[1:-1] = 0.5 * dst(folded[1:nz], type=1)
    return out


def _cos_sum_uniform(coef: np.ndarray, nz: int) -> np.ndarray:
    """sum_n coef_n cos((n - 1/2) pi j / nz), j = 0..nz, by aliasing onto a DCT-II.

    With m = n - 1 the argument is pi j (2m + 1)/(2 nz): period 2 nz in m, symmetric under
    m -> 2 nz - 1 - m, so the coefficients fold onto m = 0..nz-1; the node j = nz is 0.
    """
    m = np.arange(coef.size) % (2 * nz)
    m = np.where(m >= nz, 2 * nz - 1 - m, m)
    folded = np.zeros(nz)
    np.add.at(folded, m, coef)
    out = np.zeros(nz + 1)
    out[:-1] = 0.5 * dct(folded, type=2)
    return out


def _n_terms(x1: float, amp_exp: float, amp_alg: float, p: float, tol_abs: float) -> int:
    """Number of sine terms so that both tails are below tol_abs.

    amp_exp * e^{-n^2 x1} / n (initial-data part) and, for the forced part, coefficients
    bounded by amp_alg * p |1-p| / (n^5 x1^2) (n^-5 tail after removing q; exponential for p=1).
    """
    n = 16
    if amp_exp > 0:
        arg = math.log(max(amp_exp / tol_abs, 1.0)) / x1
        n = max(n, math.ceil(math.sqrt(arg)) + 1)
    if amp_alg > 0:
        if abs(p - 1) > 1e-14:
            n = max(n, math.ceil((4 * amp_alg * p * abs(1 - p) / (x1**2 * tol_abs)) ** 0.25) + 1)
        else:
            arg = math.log(max(amp_alg / tol_abs, 1.0)) / x1
            n = max(n, math.ceil(math.sqrt(arg)) + 1)
    return n


def _rain_coefficients(pb: FractalProblem, t: float, n: int) -> np.ndarray:
    """c_n(t), n = 1..n, of theta = g + q + sum c_n sin(n pi xi) during the rain (t > 0)."""
    p = 1.0 / pb.alpha
    ts = t**pb.alpha
    m = np.arange(1, n + 1, dtype=float)
    sign = np.where(m % 2 == 1, 1.0, -1.0)  # (-1)^{n+1}
    x = pb.D * (m * math.pi / pb.L_star) ** 2 * ts
    b0 = -2 * pb.d * sign / (m * math.pi)
    f = 2 * (pb.a + sign * pb.d_rate) / (m * math.pi)
    return b0 * np.exp(-x) - f * t * kummer_e(p, x)


def _rain_terms(pb: FractalProblem, t: float) -> int:
    """Sine terms the rain-phase series needs at time t > 0 (before the N_MAX cap)."""
    p = 1.0 / pb.alpha
    ts = t**pb.alpha
    scale = max(pb.a * t, pb.d + pb.d_rate * t, 1e-300)
    x1 = pb.D * (math.pi / pb.L_star) ** 2 * ts
    return _n_terms(x1, 2 * pb.d / math.pi, 2 * (pb.a + pb.d_rate) * t / math.pi, p, TOL * scale)


def _projection_terms(pb: FractalProblem) -> int:
    """Sine terms of the rain-phase solution at T_r that the after-rain projection needs
    (1e-3 of the rain tolerance, before the N_MAX cap)."""
    tsr = pb.rain_duration**pb.alpha
    scale = max(pb.a * pb.rain_duration, pb.d + pb.d_rate * pb.rain_duration, 1e-300)
    x1 = pb.D * (math.pi / pb.L_star) ** 2 * tsr
    return _n_terms(x1, 2 * pb.d / math.pi, 2 * (pb.a + pb.d_rate) * pb.rain_duration / math.pi,
                    1.0 / pb.alpha, 1e-3 * TOL * scale)


def _rain_profile(pb: FractalProblem, xi: np.ndarray, t: float,
                  uniform: int | None = None) -> tuple[np.ndarray, int]:
    p = 1.0 / pb.alpha
    ts = t**pb.alpha
    n = _rain_terms(pb, t)
    if n > N_MAX:
        log.warning("analytic: t=%g needs %d terms, truncated at %d", t, n, N_MAX)
        n = N_MAX
    c = _rain_coefficients(pb, t, n)
    k = math.pi * np.arange(1, n + 1)
    g = pb.a * t * (1 - xi) + (pb.d + pb.d_rate * t) * xi
    q = p * ts ** (p - 1) * pb.L_star**2 / pb.D * _q_poly(xi, pb.a, pb.d_rate)
    if uniform is not None:
        return g + q + _sine_sum_uniform(c, uniform), n
    return g + q + _series_sum(c, k, xi, np.sin), n


class _AfterRain:
    """Cosine-series solution for t > rain_duration (surface no-flux, bottom d + d_rate t)."""

    def __init__(self, pb: FractalProblem):
        self.pb = pb
        self.p = 1.0 / pb.alpha
        self.Tr = pb.rain_duration
        self.tsr = self.Tr**pb.alpha
        # rain-phase sine coefficients at T_r, to the same tolerance as the rain profile
        scale = max(pb.a * self.Tr, pb.d + pb.d_rate * self.Tr, 1e-300)
        self.scale = scale
        self.nr = min(N_MAX, _projection_terms(pb))
        self.c_r = _rain_coefficients(pb, self.Tr, self.nr)
        self._w0 = np.zeros(0)

    def _w_initial(self, n: int) -> np.ndarray:
        """Cosine coefficients of theta(., T_r) - (d + d_rate T_r), modes 1..n (exact)."""
        if self._w0.size >= n:
            return self._w0[:n]
        pb, p, Tr = self.pb, self.p, self.Tr
        k = (np.arange(1, n + 1) - 0.5) * math.pi
        lift = 2 * (pb.a * Tr - pb.d - pb.d_rate * Tr) / k**2  # (g - h) = (.)(1 - xi)
        kq = p * self.tsr ** (p - 1) * pb.L_star**2 / pb.D
        w = lift + kq * _q_poly_cos(k, pb.a, pb.d_rate)
        # sine modes: 2 int_0^1 sin(m pi xi) cos(k xi) = 2 m pi / (m^2 pi^2 - k^2)
        mpi = math.pi * np.arange(1, self.nr + 1)
        step = max(1, _CHUNK // self.nr)
        for i in range(0, n, step):
            kk = k[i:i + step]
            mat = 2 * mpi[None, :] / (mpi[None, :] ** 2 - kk[:, None] ** 2)
            w[i:i + step] += mat @ self.c_r
        self._w0 = w
        return w

    def profile(self, xi: np.ndarray, t: float,
                uniform: int | None = None) -> tuple[np.ndarray, int]:
        pb, p = self.pb, self.p
        ts = t**pb.alpha
        dts = ts - self.tsr
        k1 = 0.5 * math.pi
        mu1 = pb.D * (k1 / pb.L_star) ** 2
        w_probe = self._w_initial(64)
        kk = (np.arange(1, 65) - 0.5) * math.pi
        amp = 2 * np.max(np.abs(w_probe) * kk**2) + 2 * pb.d_rate * t
        tol_abs = TOL * max(self.scale, pb.d + pb.d_rate * t)
        # tail of amp / k^2 e^{-mu_n dts} below tol_abs (and the forced part like the rain one)
        n = 16
        if amp > 0:
            arg = math.log(max(amp / (tol_abs * math.pi**2), 1.0)) / (4 * mu1 * dts)
            n = max(n, math.ceil(math.sqrt(arg)) + 1)
        if pb.d_rate > 0:
            n = max(n, _n_terms(mu1 * ts * 4, 0.0, 2 * pb.d_rate * t, p, tol_abs))
        if n > N_MAX:
            log.warning("analytic: t=%g after the rain needs %d terms, truncated at %d",
                        t, n, N_MAX)
            n = N_MAX
        k = (np.arange(1, n + 1) - 0.5) * math.pi
        mu = pb.D * (k / pb.L_star) ** 2
        decay = np.exp(-mu * dts)
        coef = self._w_initial(n) * decay
        if pb.d_rate > 0:
            e = 2 * np.where(np.arange(1, n + 1) % 2 == 1, 1.0, -1.0) / k
            forced = t * kummer_e(p, mu * ts) - decay * self.Tr * kummer_1f1(p, mu * self.tsr)
            coef = coef - e * pb.d_rate * forced
        h = pb.d + pb.d_rate * t
        r = p * ts ** (p - 1) * pb.L_star**2 / pb.D * pb.d_rate * (xi**2 - 1) / 2
        if uniform is not None:
            return h + r + _cos_sum_uniform(coef, uniform), n
        return h + r + _series_sum(coef, k, xi, np.cos), n


# --------------------------------------------------------------------------------------------
# cost estimate (formulas only: nothing is summed)
# --------------------------------------------------------------------------------------------
#: the most series work one solve may take, in sine-term evaluations (one term of one output
#: time; an after-rain projection product counts 1/100). Measured on one core (nz = 100, 101
#: outputs): 0.3-0.5 us per term for non-integer p = 1/alpha and for alpha = 1 (the 64-node
#: quadrature or the full asymptotic series per term), 0.05-0.13 us for other integer p
#: (whose asymptotic series terminates), up to 2x more on a loaded machine: WORK_MAX takes
#: about 2 s (4 s loaded) at the slow rate.
WORK_MAX = 4_000_000
_HUGE = 10**18  # the term count reported when the formula's x1 underflows (D t^alpha ~ 0)
_PRODUCTS_PER_TERM = 100  # after-rain projection: ~9 ns per (mode, sine term) product
#: backend suggested instead of the analytic series
_INSTEAD = "use method='abm' (or 'fipy' / 'skfem')"


def _after_terms(pb: FractalProblem, t: float) -> int:
    """Cosine terms the after-rain series needs at t > rain_duration (before the N_MAX cap).

    The formula of :meth:`_AfterRain.profile` with its amplitude 2 max_k |w_k| k^2 (k <= 64,
    which needs the projection) replaced by the bound 20 theta_r (1 + 1 / sqrt(x1_r)),
    theta_r = max(a T_r, d + d_rate T_r): 2.4..18.5 times theta_r (1 + x1_r^-1/2) over 220
    measured problems (alpha 0.2..1, D 1e-3..1, beta 2 and 2.5, T_r 0.05..5); it enters
    through a log, so the count is over-estimated by at most a few percent.
    """
    p = 1.0 / pb.alpha
    Tr = pb.rain_duration
    ts = t**pb.alpha
    tsr = Tr**pb.alpha
    dts = ts - tsr
    scale = max(pb.a * Tr, pb.d + pb.d_rate * Tr, 1e-300)
    mu1 = pb.D * (0.5 * math.pi / pb.L_star) ** 2
    x1r = pb.D * (math.pi / pb.L_star) ** 2 * tsr
    theta_r = max(pb.a * Tr, pb.d + pb.d_rate * Tr)
    amp = 20 * theta_r * (1 + 1 / math.sqrt(x1r)) + 2 * pb.d_rate * t
    tol_abs = TOL * max(scale, pb.d + pb.d_rate * t)
    n = 16
    if amp > 0 and dts > 0:
        arg = math.log(max(amp / (tol_abs * math.pi**2), 1.0)) / (4 * mu1 * dts)
        n = max(n, math.ceil(min(math.sqrt(arg), 1e18)) + 1)
    if pb.d_rate > 0:
        n = max(n, _n_terms(mu1 * ts * 4, 0.0, 2 * pb.d_rate * t, p, tol_abs))
    return n


def series_cost(problem: FractalProblem, t_eval) -> dict:
    """What the Fourier solution of ``problem`` at the times ``t_eval`` would cost, from the
    term-count formulas alone (microseconds): ``terms_max`` (the most terms one output time
    needs) and the time ``t_max`` needing them, ``projection_terms`` (sine terms of the
    after-rain projection, 0 without one) and ``work`` (sine-term evaluations in all, the
    projection's products counted 1/100, see ``WORK_MAX``)."""
    t_eval = np.asarray(t_eval, dtype=float).ravel()
    work = 0.0
    terms_max, t_max = 0, 0.0
    after_max = 0
    for t in t_eval:
        t = float(t)
        if t <= 0:
            continue
        after = t > problem.rain_duration
        try:
            n = min(_after_terms(problem, t) if after else _rain_terms(problem, t), _HUGE)
        except (ZeroDivisionError, OverflowError):  # x1 underflows: unboundedly many terms
            n = _HUGE
        work += n
        if after:
            after_max = max(after_max, n)
        if n > terms_max:
            terms_max, t_max = n, t
    nr = 0
    if after_max:
        try:
            nr = min(_projection_terms(problem), _HUGE)
        except (ZeroDivisionError, OverflowError):
            nr = _HUGE
        work += nr + nr * (64 + min(after_max, N_MAX)) / _PRODUCTS_PER_TERM
    return {"terms_max": terms_max, "t_max": t_max, "projection_terms": nr, "work": work}


def refuses(problem, t_eval) -> str | None:
    """None if the series solves ``problem`` at ``t_eval`` correctly (no term cap reached) and
    within ``WORK_MAX`` (a few seconds), else the reason, naming the terms and the limit; for
    the fractional eq. (1), the reason when a time lies after the rain (the Mittag-Leffler
    expansion holds only while it rains)."""
    if isinstance(problem, FractionalProblem):
        # the Mittag-Leffler expansion bounds its own modes, but holds only while it rains
        t_last = float(np.max(t_eval)) if np.size(t_eval) else 0.0
        if t_last > problem.rain_duration:
            return (f"t_eval up to {t_last!r} is invalid: the Mittag-Leffler expansion holds "
                    f"only while it rains (t <= rain_duration = {problem.rain_duration}); use "
                    "method='caputo-abm' after the rain")
        return None
    if not isinstance(problem, FractalProblem) or _fractal_reason(problem) is not None:
        return None
    t_eval = np.asarray(t_eval, dtype=float).ravel()
    npos = int(np.count_nonzero(t_eval > 0))
    if 16 * npos > WORK_MAX:  # every output time t > 0 sums at least 16 terms
        return (f"the Fourier series needs at least {16 * npos} term evaluations over "
                f"{npos} output times t > 0, more than its limit WORK_MAX={WORK_MAX} (a few "
                f"seconds); {_INSTEAD}, or fewer output times")
    c = series_cost(problem, t_eval)
    if c["terms_max"] > N_MAX:
        return (f"the Fourier series needs {c['terms_max']} terms at t={c['t_max']:g}, more "
                f"than its limit N_MAX={N_MAX} (the sum would be truncated, the result wrong); "
                f"{_INSTEAD}")
    if c["projection_terms"] > N_MAX:
        return (f"the after-rain projection needs {c['projection_terms']} sine terms at "
                f"t=rain_duration={problem.rain_duration:g}, more than its limit "
                f"N_MAX={N_MAX} (the result would be wrong); {_INSTEAD}")
    if c["work"] > WORK_MAX:
        return (f"the Fourier series needs {c['work']:.3g} term evaluations over "
                f"{np.size(t_eval)} output times (up to {c['terms_max']} terms at "
                f"t={c['t_max']:g}), more than its limit WORK_MAX={WORK_MAX} (a few seconds); "
                f"{_INSTEAD}, or fewer output times")
    return None


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------
def _boundary_reason(problem) -> str | None:
    """Why the series (eq. 5, and the Mittag-Leffler expansion of eq. 1) cannot take this
    problem's boundary data, or None: they solve the paper's theta(0, t) = a t surface and
    d + d_rate t bottom only, not a rain series nor data capped at saturation."""
    if getattr(problem, "rain", None) is not None:
        return ("the series solves the paper's a t surface only (a constant rain a for "
                "rain_duration), not a rain series of several periods")
    if problem.bounded:
        cap = problem.capacity
        if problem.a * problem.rain_duration > cap:
            return (f"the series solves the paper's a t surface only, and a t reaches the "
                    f"saturation capacity theta_s - theta_r = {cap:g} during the rain (the "
                    "surface is capped there)")
        if problem.d_rate > 0 or problem.d > cap:
            return (f"the series solves the uncapped bottom d + d_rate t only, and it reaches "
                    f"the saturation capacity theta_s - theta_r = {cap:g}")
    return None


def _fractal_reason(problem: FractalProblem) -> str | None:
    why = _boundary_reason(problem)
    if why is not None:
        return why
    if not problem.constant_D:
        return "the Fourier solution needs a constant D (got a PowerLaw)"
    if not problem.deterministic:
        return "the Fourier solution needs noise=None (delta = 0)"
    return None


def applies(problem) -> str | None:
    """None if eq. (5) (corrected) solves ``problem``, else the reason."""
    if getattr(problem, "surface_condition", "value") == "flux":
        return ("the flux surface (surface_condition='flux', with ponding) has no series "
                "solution here; the exact constant-flux solution theta(0, t) = 2 q "
                "sqrt(t*/(pi D)) holds only for a semi-infinite column "
                "(tests/test_flux_surface.py)")
    if isinstance(problem, FractionalProblem):
        why = _boundary_reason(problem)
        if why is not None:
            return why
        if problem.beta != 2:
            return "the fractional problem has an analytic solution here only for beta = 2"
        try:
            from . import analytic_fractional
        except ImportError:
            return "hydro.analytic_fractional (Mittag-Leffler solution) is not available"
        return analytic_fractional.applies(problem)
    if isinstance(problem, FractalProblem):
        return _fractal_reason(problem)
    return f"unsupported problem type {type(problem).__name__}"


def theta(problem: FractalProblem, z: np.ndarray, t: float) -> np.ndarray:
    """Exact theta(z, t) of eq. (2) (constant D, delta = 0) at physical depths z, one time t.

    Corrected eq. (5) in the transformed variables (see the module docstring); at t = 0 the
    initial condition theta = 0 is returned, with the bottom value d at z = L.
    """
    why = _fractal_reason(problem) if isinstance(problem, FractalProblem) else "not fractal"
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid for the analytic solution: {why}")
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"t={t!r} is invalid: t must be a finite number >= 0")
    z = np.asarray(z, dtype=float)
    if np.any(z < 0) or np.any(z > problem.L * (1 + 1e-12)):
        raise ValueError(f"z={z!r} is invalid: depths must lie in [0, L={problem.L}]")
    why = refuses(problem, [t])
    if why is not None:
        raise ValueError(f"t={t!r} is invalid for the analytic solution of this problem: {why}")
    return _profile(problem, np.clip(z, 0, problem.L) ** (problem.beta / 2) / problem.L_star,
                    t, None)[0]


def _profile(pb: FractalProblem, xi: np.ndarray, t: float, after: _AfterRain | None,
             uniform: int | None = None):
    """theta at xi (uniform = nz when xi = j/nz, j = 0..nz: sums by FFT instead of a matrix)."""
    if t == 0:
        out = np.zeros_like(xi)
        out[xi >= 1] = pb.d
        return out, 0
    if t <= pb.rain_duration:
        return _rain_profile(pb, xi, t, uniform)
    if after is None:
        after = _after_rain(pb)
    return after.profile(xi, t, uniform)


_AFTER_CACHE: dict[FractalProblem, _AfterRain] = {}


def _after_rain(pb: FractalProblem) -> _AfterRain:
    """The (cached) after-rain expansion of ``pb``: its projection is the expensive part."""
    if pb not in _AFTER_CACHE:
        if len(_AFTER_CACHE) > 8:
            _AFTER_CACHE.clear()
        _AFTER_CACHE[pb] = _AfterRain(pb)
    return _AFTER_CACHE[pb]


# --------------------------------------------------------------------------------------------
# the stepper core (hydro.stepper): the series evaluated exactly at every time asked
# --------------------------------------------------------------------------------------------
BATCHED = True  # one base column (no noise: every column is it scaled by k)
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
EXACT = True  # no stepping error: a step to any t* evaluates the series there exactly


class Core:
    """The stepper core of method "analytic" (see :mod:`hydro.stepper`).

    ``step(t1s)`` evaluates the series at the physical time t = t1s^(1/alpha) (t = t1s for the
    fractional eq. (1)) on the nodes ``z``: there is no stepping error, so the core may jump to
    any later time in one step. ``theta`` is (nz+1, 1). The state is the time (and counters):
    the profile is a function of it, and :meth:`load_state` recomputes it bit-identically.
    """

    def __init__(self, problem: FractalProblem | FractionalProblem, zstar: np.ndarray,
                 z: np.ndarray, modes: int | None = None):
        self.pb = problem
        self.z = np.asarray(z, dtype=float)
        zstar = np.asarray(zstar, dtype=float)
        if zstar.shape != self.z.shape or zstar.ndim != 1 or zstar.size < 2:
            raise ValueError(f"zstar with shape {zstar.shape} is invalid: zstar and z must be "
                             "the same 1D nodes (>= 2)")
        self.fractional = isinstance(problem, FractionalProblem)
        self.modes = modes
        self.xi = zstar / zstar[-1]
        nz = zstar.size - 1
        # nodes uniform in z* (xi_j = j/nz): the series are summed by FFT there
        self.uniform = nz if np.allclose(self.xi, np.arange(nz + 1) / nz, rtol=0,
                                         atol=1e-14) else None
        self.p_time = 1.0 if self.fractional else float(problem.alpha)
        rd = problem.rain_duration
        self.ts_rain = rd**self.p_time if math.isfinite(rd) else math.inf
        self.terms_max = 0
        self.evaluations = 0
        self.tstar = 0.0
        self.theta = self._evaluate(0.0)

    def _time(self, tstar: float) -> float:
        """Physical time of ``tstar``; the rain end's t* maps onto rain_duration exactly (the
        series switch there, and (T^alpha)^(1/alpha) may miss T by a rounding error)."""
        if math.isfinite(self.ts_rain) and abs(tstar - self.ts_rain) <= 1e-13 * self.ts_rain:
            return float(self.pb.rain_duration)
        return float(tstar) ** (1.0 / self.p_time)

    def _evaluate(self, tstar: float) -> np.ndarray:
        """theta (nz+1, 1) at ``tstar`` on the nodes, summed to the series' tolerance."""
        th = self._series(self._time(tstar), self.z, self.xi, self.uniform)
        th[0] = self._boundary(th[0], 0.0, self._time(tstar))
        th[-1] = self._boundary(th[-1], self.pb.L, self._time(tstar))
        return th[:, None]

    def _boundary(self, value: float, z: float, t: float) -> float:
        # the fractional expansion's Dirichlet values are set exactly (the modes vanish there)
        if not self.fractional:
            return value
        return self.pb.surface(t) if z == 0.0 else self.pb.bottom(t)

    def _series(self, t: float, z: np.ndarray, xi: np.ndarray, uniform: int | None
                ) -> np.ndarray:
        pb = self.pb
        if self.fractional:
            from . import analytic_fractional

            if t > pb.rain_duration:
                raise ValueError(f"t={t!r} is invalid: the Mittag-Leffler expansion holds only "
                                 f"while it rains (t <= rain_duration = {pb.rain_duration}); "
                                 "use method='caputo-abm' after the rain")
            th = analytic_fractional.theta(pb, z, t, self.modes)
        else:
            after = _after_rain(pb) if t > pb.rain_duration else None
            th, n = _profile(pb, xi, t, after, uniform)
            self.terms_max = max(self.terms_max, int(n))
        if t > 0:
            self.evaluations += 1
        return th

    def theta_at(self, z: np.ndarray) -> np.ndarray:
        """theta at the physical depths ``z`` (clipped to [0, L]) at the current time, summed
        there (not interpolated between nodes): what the particle map reads from an exact
        backend."""
        pb = self.pb
        z = np.clip(np.asarray(z, dtype=float), 0.0, pb.L)
        t = self._time(self.tstar)
        xi = np.power(z, 1.0 if self.fractional else pb.beta / 2) / (
            pb.L if self.fractional else pb.L_star)
        th = self._series(t, z, xi, None)
        if self.fractional:
            th = np.where(z == 0.0, pb.surface(t), np.where(z == pb.L, pb.bottom(t), th))
        return th

    def step(self, t1s: float) -> None:
        """Jump from ``tstar`` to ``t1s`` (t*): the series evaluated at t = t1s^(1/alpha)."""
        t1s = float(t1s)
        if not (math.isfinite(t1s) and t1s >= self.tstar):
            raise ValueError(f"t1s={t1s!r} is invalid: t1s must be a finite number >= the "
                             f"current t* = {self.tstar!r}")
        self.theta = self._evaluate(t1s)
        self.tstar = t1s

    def state(self) -> dict:
        """The current t* and the counters (the profile is recomputed from t*)."""
        return {"tstar": self.tstar, "terms_max": self.terms_max,
                "evaluations": self.evaluations}

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state`: theta is the series at its t*, exactly as when saved."""
        tstar = float(s["tstar"])
        if not (math.isfinite(tstar) and tstar >= 0):
            raise ValueError(f"state tstar={tstar!r} is invalid: tstar must be a finite "
                             "number >= 0")
        self.theta = self._evaluate(tstar)
        self.tstar = tstar
        self.terms_max = int(s["terms_max"])
        self.evaluations = int(s["evaluations"])

    def stats(self) -> dict:
        """``terms_max`` (the most Fourier terms one evaluation summed; fractal problem) and
        ``evaluations`` (series evaluations at t > 0); ``modes`` for the fractional one."""
        if self.fractional:
            return {"modes": self.modes if self.modes is not None else "auto",
                    "evaluations": self.evaluations}
        return {"terms_max": self.terms_max, "evaluations": self.evaluations}


def make_core(problem: FractalProblem | FractionalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list | None, *, dt: float, t_end: float | None = None,
              **options) -> Core:
    """The stepper core of eq. (2) (corrected eq. (5)), or of eq. (1) with beta = 2 (the
    Mittag-Leffler expansion of :mod:`hydro.analytic_fractional`, option ``modes=``).

    ``noises`` must be None (the series has no forcing); ``dt`` and ``t_end`` are not needed
    (the core is exact at any time). A FractalProblem takes no options.
    """
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid for the analytic solution: {why}")
    if noises is not None:
        raise ValueError("noises is invalid: the analytic solution applies only without noise "
                         "(noises must be None)")
    if isinstance(problem, FractionalProblem):
        bad = sorted(set(options) - {"modes"})
        if bad:
            raise ValueError(f"options={bad!r} are invalid: method 'analytic' takes only "
                             "modes= for FractionalProblem")
        return Core(problem, zstar, z, options.get("modes"))
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: method 'analytic' takes "
                         "none for FractalProblem")
    return Core(problem, zstar, z)
