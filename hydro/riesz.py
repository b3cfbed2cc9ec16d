"""Second-order discretisation of the Riesz derivative d^beta / d|z|^beta, 1 < beta <= 2 (eq. (1)).

The Riesz derivative is the Fourier multiplier -|k|^beta (so -(-Laplacian)^{beta/2}). Its
fractional centred difference (Ortigueira 2006; Celik & Duman, J. Comput. Phys. 231 (2012)
1743, eq. (9) and Theorem 2.4)

    d^beta u / d|z|^beta (z) = -h^{-beta} sum_{k=-inf}^{inf} g_k u(z - k h) + O(h^2),
    g_k = (-1)^k Gamma(beta + 1) / (Gamma(beta/2 - k + 1) Gamma(beta/2 + k + 1)),

has symbol |2 sin(k h / 2)|^beta; g_0 > 0, g_k = g_{-k} < 0 for k != 0, sum_k g_k = 0, and for
beta = 2 it is exactly the classical [1, -2, 1] / h^2 (g_k = 0 for |k| >= 2).

On the column 0 <= z <= L the full-line sum needs u outside [0, L]. Choice (docs/model.md,
fractional): the *constant extension by the boundary values*, u(z) = u(0) for z < 0 and
u(z) = u(L) for z > L (a reservoir at the boundary value on each side). Then a uniform state
has zero derivative, beta = 2 gives the classical Dirichlet second difference, and the
infinite tails are summed in closed form with the tail sums T(m) = sum_{k >= m} g_k =
-g_0/2 - sum_{k=1}^{m-1} g_k (from sum_k g_k = 0). For the no-flux surface after the rain the
extension at z = 0 is instead the *even reflection* u(-z) = u(z) (mirror image of the column,
continued beyond -L by u(L)), which for beta = 2 is the classical ghost-node Neumann row.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import toeplitz
from scipy.special import gammaln


def _check(beta: float, nz: int, h: float) -> None:
    if not (isinstance(beta, (int, float, np.floating)) and 1 < float(beta) <= 2):
        raise ValueError(f"beta={beta!r} is invalid: beta must be in (1, 2]")
    if isinstance(nz, bool) or not isinstance(nz, (int, np.integer)) or nz < 2:
        raise ValueError(f"nz={nz!r} is invalid: nz must be an integer >= 2")
    if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
        raise ValueError(f"h={h!r} is invalid: h must be a finite number > 0")


def centred_weights(beta: float, n: int) -> np.ndarray:
    """g_0..g_n of the centred difference for the Riesz derivative of eq. (1) (Celik-Duman eq. 9).

    Computed by g_0 = Gamma(beta+1)/Gamma(beta/2+1)^2, g_{k+1} = (1 - (beta+1)/(beta/2+k+1)) g_k.
    """
    _check(beta, 2, 1.0)
    if n < 0:
        raise ValueError(f"n={n!r} is invalid: n must be >= 0")
    k = np.arange(n)
    ratio = 1.0 - (beta + 1.0) / (beta / 2.0 + k + 1.0)
    g0 = math.exp(gammaln(beta + 1.0) - 2.0 * gammaln(beta / 2.0 + 1.0))
    g = np.empty(n + 1)
    g[0] = g0
    g[1:] = g0 * np.cumprod(ratio)
    if beta == 2:
        g[2:] = 0.0  # exact zeros (the recurrence gives ratio 0 at k = 1)
    return g


def tail_sums(g: np.ndarray) -> np.ndarray:
    """Tail sums T(m) = sum_{k >= m} g_k, m = 0..len(g), of the eq. (1) Riesz stencil (closed form).

    T(0) = g_0/2, T(m) = -g_0/2 - sum_{k=1}^{m-1} g_k for m >= 1 (all < 0 for m >= 1).
    """
    T = np.empty(g.size + 1)
    T[0] = g[0] / 2.0
    T[1:] = -g[0] / 2.0 - np.concatenate([[0.0], np.cumsum(g[1:])])
    return T


def riesz_dirichlet(nz: int, h: float, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Riesz derivative on interior nodes 1..nz-1 with the constant extension (eq. (1)).

    Returns ``(A, c0, cL)`` with A of shape (nz-1, nz-1) and c0, cL of shape (nz-1,) such that
    ``(d^beta u/d|z|^beta)(z_i) ~ (A @ u[1:-1] + c0 * u[0] + cL * u[-1])[i-1]``, second order
    in h where u extended by its boundary values is smooth. ``A`` is a symmetric Toeplitz
    matrix with negative diagonal and non-negative off-diagonals, c0, cL >= 0 and
    ``A @ 1 + c0 + cL = 0`` (a uniform state has zero derivative).
    """
    _check(beta, nz, h)
    g = centred_weights(beta, nz)
    T = tail_sums(g)
    scale = -(h ** -float(beta))
    A = scale * toeplitz(g[: nz - 1])
    i = np.arange(1, nz)
    # u(0) takes the node j = 0 and the whole tail j < 0: sum_{k >= i} g_k = T(i)
    c0 = scale * T[i]
    cL = scale * T[nz - i]
    return A, c0, cL


def riesz_reflecting(nz: int, h: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """The Riesz derivative on nodes 0..nz-1 with an even reflection at z = 0 (no-flux surface).

    u(-z) = u(z) for 0 < z <= L, u = u(L) beyond z > L and z < -L. Returns ``(A, cL)`` with A
    of shape (nz, nz) and cL of shape (nz,), derivative ~ ``A @ u[:-1] + cL * u[-1]``. For
    beta = 2 row 0 is the ghost-node Neumann row 2 (u_1 - u_0)/h^2. Off-diagonals >= 0,
    ``A @ 1 + cL = 0``.
    """
    _check(beta, nz, h)
    g = centred_weights(beta, 2 * nz)
    T = tail_sums(g)
    scale = -(h ** -float(beta))
    i = np.arange(nz)[:, None]
    j = np.arange(nz)[None, :]
    G = g[np.abs(i - j)] + np.where(j > 0, g[i + j], 0.0)
    A = scale * G
    ii = np.arange(nz)
    cL = scale * (T[nz - ii] + T[nz + ii])
    return A, cL


def riesz_derivative(u: np.ndarray, h: float, beta: float) -> np.ndarray:
    """Riesz derivative of eq. (1) of nodal values u[0..nz] (constant extension): interior values.

    Convenience for tests and diagnostics; returns shape (nz-1,).
    """
    u = np.asarray(u, dtype=float)
    A, c0, cL = riesz_dirichlet(u.size - 1, h, beta)
    return A @ u[1:-1] + c0 * u[0] + cL * u[-1]
