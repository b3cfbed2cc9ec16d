"""The two-parameter Mittag-Leffler function E_{alpha,beta}(z) for real z <= 0, 0 < alpha <= 1.

It is the relaxation function of the Caputo equation in time (eq. (1), first): the solution of
``D^alpha y = -lam y`` is ``y(0) E_alpha(-lam t^alpha)``, and ``t E_{alpha,2}(-lam t^alpha)``
solves ``D^alpha y = -lam y + D^alpha[t]``. It is used by :mod:`hydro.analytic_fractional`.

Method: numerical inversion of the Laplace transform

    t^{beta-1} E_{alpha,beta}(-x t^alpha)  <->  s^{alpha-beta} / (s^alpha + x)

at t = 1 by the trapezoidal rule on a parabolic Hankel contour ``s(u) = mu (1 + i u)^2``
(R. Garrappa, "Numerical evaluation of two and three parameter Mittag-Leffler functions",
SIAM J. Numer. Anal. 53 (2015) 1350-1369, Sec. 3-4, "right-unbounded region"). For real
z = -x <= 0 and 0 < alpha <= 1 every singularity of the transform on the principal sheet lies
on the closed negative real axis (branch point 0; for alpha = 1 the pole s = -x), left of every
such parabola, so no residues are needed and one contour, independent of x, serves all
arguments: the function is a fixed weighted sum over ~30 nodes, vectorised over z. Because
the transform is proportional to 1/x on the whole contour for large x, the error is relative
(~1e-14) even where E is tiny (x up to 1e8 and beyond), with no overflow and no cancellation.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.special import rgamma

_LOG_EPS_MACHINE = math.log(np.finfo(float).eps)
_LOG_TOL = math.log(1e-15)
_CHUNK = 1 << 16


def _check_params(alpha: float, beta: float) -> None:
    if not (isinstance(alpha, (int, float, np.floating)) and 0 < float(alpha) <= 1):
        raise ValueError(f"alpha={alpha!r} is invalid: alpha must be in (0, 1]")
    if not (isinstance(beta, (int, float, np.floating)) and 0 < float(beta) <= 2):
        raise ValueError(f"beta={beta!r} is invalid: beta must be in (0, 2]")


def _parabola(p: float, log_tol: float) -> tuple[float, float, int] | None:
    """(mu, h, N) of the optimal parabola, or None where round-off control has no solution."""
    phibar = 0.01
    sq_phibar = math.sqrt(phibar)
    f_min, f_max, f_tar = 1.0, 10.0, 5.0
    for _ in range(200):
        ratio = log_tol / phibar
        n_nodes = math.ceil(phibar / math.pi * (1.0 - 1.5 * ratio + math.sqrt(1.0 - 2.0 * ratio)))
        big_a = math.pi * n_nodes / phibar
        sq_mu = sq_phibar * abs(4.0 - big_a) / abs(7.0 - math.sqrt(1.0 + 12.0 * big_a))
        fbar = (sq_phibar / sq_mu) ** (-p)
        if p < 1e-14 or f_min < fbar < f_max:
            break
        sq_phibar = f_tar ** (-1.0 / p) * sq_mu
        phibar = sq_phibar**2
    mu = sq_mu**2
    h = (-3.0 * big_a - 2.0 + 2.0 * math.sqrt(1.0 + 12.0 * big_a)) / (4.0 - big_a) / n_nodes
    threshold = log_tol - _LOG_EPS_MACHINE  # keep exp(mu) * eps below the tolerance
    if mu > threshold:
        q = 0.0 if p < 1e-14 else f_tar ** (-1.0 / p) * math.sqrt(mu)
        phibar = q**2
        if phibar >= threshold:
            return None
        w = math.sqrt(_LOG_EPS_MACHINE / (_LOG_EPS_MACHINE - log_tol))
        u = math.sqrt(-phibar / _LOG_EPS_MACHINE)
        if u * w >= 1.0:
            return None
        mu = threshold
        n_nodes = math.ceil(w * log_tol / (2.0 * math.pi) / (u * w - 1.0))
        h = w / n_nodes
    return mu, h, n_nodes


@lru_cache(maxsize=64)
def _contour(alpha: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes s_k and weights w_k with E_{alpha,beta}(z) ~ Re sum_k w_k / (s_k^alpha - z).

    Optimal parameters (mu, h, N) of the parabola for a right-unbounded region whose left
    singularity is the origin with strength p = max(0, 2 (beta - alpha - 1)) (Garrappa 2015,
    Sec. 4.2 and the round-off control of Sec. 4.3), with target accuracy 1e-15 and t = 1.
    """
    p = max(0.0, -2.0 * (alpha - beta + 1.0))
    log_tol = _LOG_TOL
    params = _parabola(p, log_tol)
    while params is None or params[2] > 400:  # Garrappa's fallback: relax the tolerance
        log_tol += math.log(10.0)
        params = _parabola(p, log_tol)
    mu, h, n_nodes = params
    # the integrand is conjugate-symmetric in u: keep u >= 0 and double (half weight at u = 0)
    u = h * np.arange(0, n_nodes + 1)
    s = mu * (1.0 + 1j * u) ** 2
    ds = 2j * mu * (1.0 + 1j * u)
    w = h / (2j * np.pi) * np.exp(s) * s ** (alpha - beta) * ds * 2.0
    w[0] *= 0.5
    return s**alpha, w


def mittag_leffler(z: np.ndarray | float, alpha: float, beta: float = 1.0) -> np.ndarray:
    """E_{alpha,beta}(z) = sum_k z^k / Gamma(alpha k + beta) for real z <= 0, 0 < alpha <= 1.

    Used for the eigen-expansion of eq. (1) (first, beta_space = 2), see
    :mod:`hydro.analytic_fractional`. Accuracy ~1e-14 relative for |z| from 0 to 1e8 and
    beyond (Laplace inversion on Garrappa's optimal parabolic contour, see the module doc).
    ``z`` may be any array; the result has its shape. Raises ValueError for z > 0, alpha
    outside (0, 1] or beta outside (0, 2] (the
    contour parameters assume a branch-point strength p = 2 (beta - alpha - 1) < 2).
    """
    _check_params(alpha, beta)
    alpha, beta = float(alpha), float(beta)
    z = np.asarray(z, dtype=float)
    if np.any(np.isnan(z)) or np.any(z > 0):
        bad = z[np.isnan(z) | (z > 0)].ravel()[0]
        raise ValueError(f"z={bad!r} is invalid: mittag_leffler needs real z <= 0")
    flat = z.ravel()
    if alpha == 1.0 and beta in (1.0, 2.0):  # closed forms: exp(z), (exp(z) - 1)/z
        if beta == 1.0:
            return np.exp(z)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(flat == 0, 1.0, np.expm1(flat) / flat)
        out[np.isneginf(flat)] = 0.0
        return out.reshape(z.shape)
    return _by_contour(flat, alpha, beta).reshape(z.shape)


def _by_contour(flat: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """The contour quadrature for a flat array of z <= 0 (no special cases but z = 0, -inf)."""
    sa, w = _contour(alpha, beta)
    out = np.empty(flat.size)
    for start in range(0, flat.size, _CHUNK):
        zz = flat[start:start + _CHUNK]
        out[start:start + _CHUNK] = np.real((1.0 / (sa[None, :] - zz[:, None])) @ w)
    out[np.isneginf(flat)] = 0.0
    out[flat == 0] = rgamma(beta)
    return out


def ml_asymptotic(z: np.ndarray | float, alpha: float, beta: float = 1.0,
                  terms: int = 6) -> np.ndarray:
    """Algebraic asymptotic expansion E_{alpha,beta}(z) ~ -sum_{k>=1} z^{-k}/Gamma(beta - alpha k).

    Valid for z -> -inf when 0 < alpha < 1 (the exponentially small terms are dropped), the
    large-|z| reference of the tests (Podlubny 1999, eq. (1.143)).
    """
    _check_params(alpha, beta)
    z = np.asarray(z, dtype=float)
    k = np.arange(1, terms + 1)
    return -np.sum(np.power.outer(z, -k.astype(float)) * rgamma(beta - alpha * k), axis=-1)
