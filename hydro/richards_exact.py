"""Exact transient infiltration for the Gardner soil: the reference of method ``"richards"``.

Derivation (the Kirchhoff-transform route of Srivastava & Yeh 1991, Water Resour. Res. 27(5),
753-762, here with z positive downwards and either bottom). With the Gardner model
K = Ks exp(alpha h), theta = theta_r + (theta_s - theta_r) K / Ks (h <= 0),
K dh/dz = (1/alpha) dK/dz, so the Richards equation d theta/dt = d/dz [K (dh/dz - 1)] becomes
linear in K::

    dK/dt = Dk d2K/dz2 - v dK/dz,   Dk = Ks / (alpha (theta_s - theta_r)),  v = alpha Dk,
    surface flux  q(0) = K - (1/alpha) dK/dz = qB,
    bottom: free drainage dK/dz = 0, or a fixed head K(L) = K_L = Ks exp(alpha h_L).

The initial state is the steady profile under a surface flux qA (free drainage: the uniform
K = qA; fixed head: K_A(z) = qA + (K_L - qA) exp(alpha (z - L))); at t = 0 the flux becomes qB
and K tends to the steady K_B (the same with qB). The difference u = K - K_B solves the
homogeneous problem; u = exp(alpha z / 2 - Dk alpha^2 t / 4) W with W_t = Dk W_zz,
W_z = (alpha/2) W at z = 0 and W_z = -(alpha/2) W (free) or W = 0 (fixed) at z = L, so::

    u(z, t) = exp(alpha z/2 - Dk alpha^2 t/4) sum_n c_n Phi_n(z) exp(-Dk lambda_n^2 t),
    Phi_n = cos(lambda_n z) + alpha/(2 lambda_n) sin(lambda_n z),
    c_n = int_0^L u(z, 0) exp(-alpha z/2) Phi_n dz / int_0^L Phi_n^2 dz,

with lambda_n > 0 the roots of (lambda^2 - alpha^2/4) sin(lambda L) - alpha lambda
cos(lambda L) = 0 (free drainage) or 2 lambda cos(lambda L) + alpha sin(lambda L) = 0 (fixed
head). The operator is positive definite (no lambda^2 <= 0 mode). The integrals use
composite Gauss-Legendre quadrature, exact to round-off for these smooth integrands; 200
terms (default) sum the series to round-off for Dk t >= 1e-3 L^2.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from .richards_problem import Gardner, RichardsProblem


def steady_conductivity(soil: Gardner, L: float, q: float, bottom: str | float,
                        z: np.ndarray) -> np.ndarray:
    """K(z) of the steady column under surface flux ``q`` (free drainage or fixed head)."""
    z = np.asarray(z, dtype=float)
    if bottom == "free":
        return np.full(z.shape, float(q))
    kl = soil.Ks * math.exp(soil.alpha * float(bottom))
    return q + (kl - q) * np.exp(soil.alpha * (z - L))


def steady_head(soil: Gardner, L: float, q: float, bottom: str | float,
                z: np.ndarray) -> np.ndarray:
    """h(z) = ln(K/Ks)/alpha of :func:`steady_conductivity` (the initial state, flux qA)."""
    return np.log(steady_conductivity(soil, L, q, bottom, z) / soil.Ks) / soil.alpha


class GardnerInfiltration:
    """theta(z, t) and K(z, t) of the exact solution (module docstring) for a column of
    length ``L`` with Gardner ``soil``, initial steady flux ``qA``, surface flux ``qB`` from
    t = 0, ``bottom`` "free" or a fixed head <= 0. Needs 0 < qA, qB <= K at the bottom."""

    def __init__(self, soil: Gardner, L: float, qA: float, qB: float,
                 bottom: str | float = "free", terms: int = 200):
        if not isinstance(soil, Gardner):
            raise ValueError(f"soil={soil!r} is invalid: the exact solution needs a Gardner soil")
        ks_l = soil.Ks if bottom == "free" else soil.Ks * math.exp(soil.alpha * float(bottom))
        for name, q in (("qA", qA), ("qB", qB)):
            if not (0 < q <= ks_l):
                raise ValueError(f"{name}={q!r} is invalid: the column stays unsaturated only "
                                 f"for 0 < {name} <= {ks_l}")
        self.soil, self.L, self.qA, self.qB, self.bottom = soil, float(L), qA, qB, bottom
        a = soil.alpha
        self.Dk = soil.Ks / (a * (soil.theta_s - soil.theta_r))
        self.lam = self._roots(terms)
        # composite Gauss-Legendre: 16 points on each of `terms` panels (each panel spans
        # at most half a wavelength of the highest mode)
        xg, wg = np.polynomial.legendre.leggauss(16)
        edges = np.linspace(0.0, self.L, terms + 1)
        half = 0.5 * np.diff(edges)
        zq = ((edges[:-1] + half)[:, None] + half[:, None] * xg).ravel()
        wq = (half[:, None] * wg).ravel()
        u0 = steady_conductivity(soil, L, qA, bottom, zq) - steady_conductivity(
            soil, L, qB, bottom, zq)
        phi = self._phi(zq)  # (nq, terms)
        self.c = (wq * u0 * np.exp(-0.5 * a * zq)) @ phi / (wq @ phi**2)

    def _roots(self, terms: int) -> np.ndarray:
        a, L = self.soil.alpha, self.L
        if self.bottom == "free":
            def f(lam):
                return (lam * lam - a * a / 4) * math.sin(lam * L) - a * lam * math.cos(lam * L)
        else:
            def f(lam):
                return 2 * lam * math.cos(lam * L) + a * math.sin(lam * L)
        roots: list[float] = []
        step = math.pi / (16 * L)
        lo = 1e-9 / L
        flo = f(lo)
        while len(roots) < terms:
            hi = lo + step
            fhi = f(hi)
            if flo == 0.0:
                roots.append(lo)
            elif flo * fhi < 0:
                roots.append(brentq(f, lo, hi, xtol=1e-15, rtol=1e-15, maxiter=200))
            lo, flo = hi, fhi
        return np.array(roots)

    def _phi(self, z: np.ndarray) -> np.ndarray:
        lz = np.multiply.outer(np.asarray(z, float), self.lam)
        return np.cos(lz) + (0.5 * self.soil.alpha / self.lam) * np.sin(lz)

    def conductivity(self, z: np.ndarray, t: float) -> np.ndarray:
        """K(z, t) (t > 0; the series converges slowly at t = 0)."""
        z = np.asarray(z, dtype=float)
        a = self.soil.alpha
        decay = np.exp(-self.Dk * (self.lam**2 + a * a / 4) * t)
        u = np.exp(0.5 * a * z) * (self._phi(z) @ (self.c * decay))
        return steady_conductivity(self.soil, self.L, self.qB, self.bottom, z) + u

    def theta(self, z: np.ndarray, t: float) -> np.ndarray:
        """theta(z, t) = theta_r + (theta_s - theta_r) K / Ks."""
        s = self.soil
        return s.theta_r + (s.theta_s - s.theta_r) * self.conductivity(z, t) / s.Ks

    def problem(self) -> RichardsProblem:
        """The :class:`hydro.RichardsProblem` this solution solves (rain qB from t = 0)."""
        s, L, qA, b = self.soil, self.L, self.qA, self.bottom
        h0 = (math.log(qA / s.Ks) / s.alpha if b == "free"
              else (lambda z: steady_head(s, L, qA, b, z)))
        return RichardsProblem(L=L, soil=s, h0=h0, rain=[(0.0, self.qB)], bottom=b)
