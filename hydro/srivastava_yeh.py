"""Method ``"srivastava-yeh"``: TRIGRS 2.1's unsaturated model (``unsinf`` / ``unsfin``, Baum
et al. 2008 eqs. 8-13, 2010), derived here: a Gardner soil above the water table solved by
Srivastava & Yeh (1991), the basal flux it delivers raising the water table, the saturated zone
below answering that rise by Iverson's (2000) linear diffusion. SI units, depths Z vertical
below the ground surface; the columns of a :class:`hydro.SlopeProblem` with ``theta_r`` and
``alpha``.

1. The unsaturated zone 0 <= Z <= d (d the initial water-table depth). With Gardner's
   K = Ks exp(alpha1 psi*), alpha1 = alpha cos^2(delta) (TRIGRS's coordinate transformation
   of the slope-normal flow to the vertical), the Richards equation is linear in K (the
   Kirchhoff route of :mod:`hydro.richards_exact`)::

       dK/dt = Dk K_ZZ - alpha1 Dk K_Z,   Dk = Ks / (alpha1 (theta_s - theta_r)),
       K - K_Z / alpha1 = q(t) at Z = 0,  K = Ks at Z = d (psi = 0: the water table),
       K(Z, 0) = K_A(Z) = qa + (Ks - qa) exp(-alpha1 (d - Z))   (the steady flux qa = Iz).

   The surface flux is q_n = I_n + Iz in period n (TRIGRS's ``bkgrof``: the background flux
   added to the rain; ``background_offset=False``: q_n = I_n; a time T: added in the periods
   starting before T, as TRIGRS adds it to its nper periods only, q = I_n after them). The
   problem is linear in
   (K - K_A, q - qa), so with G(Z, s) the response to a unit flux step (zero initial state,
   zero bottom value; :class:`UnitResponse`, the series of :class:`GardnerInfiltration`)::

       K(Z, t) = K_A(Z) + sum_n (q_n - qa) [G(Z, t - t_n) - G(Z, t - t_{n+1})].

   The pressure head is TRIGRS's ``psi = cos(delta) ln(K/Ks) / alpha1``, held between its
   initial value and 0 (TRIGRS's bounds), theta = theta_r + (theta_s - theta_r) K/Ks (the water
   content the linear equation conserves; TRIGRS reports exp(alpha1 psi) instead of K/Ks).

2. The water table. The flux through Z = d, q_b = K - K_Z/alpha1 (analytic from the series),
   beyond what the saturated zone drains, q_zmax = c_d ((1 - beta) Ks - Iz) (``"gener"``;
   ``"slope"``: c_d (1 - beta) Ks; ``"hydro"``: 0; c_d = 1 on an infinite base, 0.1 on an
   impermeable one: TRIGRS's drainage rule), accumulates::

       V(t) = max(int_0^t max(q_b - q_zmax, 0) ds - Iz t, 0)

   and fills the pore space above the water table: the water table stands at the depth Z_w
   where the fillable porosity ``Delta theta int_{Z_w}^d (1 - K/Ks) dZ`` (analytic) equals V
   (the surface if V exceeds it all); the rise is h(t) = d - Z_w. ``water_table_rise=False``
   (TRIGRS's ``llus = F``: "estimate positive pressure head in rising water table zone" off)
   keeps h = 0: the basal flux leaves the column and the water table stays at d (TRIGRS's
   ``unsth`` sets its rise ``delh`` only when llus is on).

3. The saturated zone. Between Z_w and d the head is beta (Z - Z_w). Below d the rise loads
   the saturated zone as a head step at its top (Iverson's diffusion, D1 = D0/cos^2(delta))::

       psi = beta (Z - d) + beta int_0^t R(Z, t - s) dh(s),
       R = erfc((Z - d) / (2 sqrt(D1 s)))                               (infinite base),
       R = sum_m (-1)^(m+1) [erfc(((2m-1) L - x)/(2 sqrt(D1 s)))
                            + erfc(((2m-1) L + x)/(2 sqrt(D1 s)))]        (finite: L = Z_max - d,
                                                                           x = Z_max - Z)

   (Carslaw & Jaeger 1959, 3.8; summed by modes at late time), the Stieltjes integral on
   ``time_nodes`` uniform steps of [0, t] (with the rain period ends); TRIGRS instead applies
   the current rise as one step at t = 0, beta h(t) R(Z, t) (``trigrs_quirks=True``). The head
   is capped by the beta line, psi <= beta Z.

4. ``trigrs_quirks=True``: TRIGRS 2.1's own approximations of items 2 and 3 (read from its
   ``unsfin``/``unsinf``, ``flux``, ``smallt``, ``unsth``, ``pstpf``/``pstpi`` at commit
   9bb5ec2), so that a TRIGRS project gives TRIGRS's numbers:

   - the basal flux (``flux``) on the run's half steps (``run_time`` / ``run_steps``: TRIGRS's
     t and nts) is the sum over periods of F_n(t - t_n) - F_n(t - t_{n+1}), F_n(s) =
     qa + (q_n - qa) G_b(s), but F_n = 0 while alpha1 Ks s / Delta theta < 0.1 (its early-time
     formula, ``smallt``, evaluated at the water table, is 0 there); set to 0 where it leaves
     [0, max q_n], raised to Iz, capped at Ks; V by Simpson's rule on the half steps, less
     Iz t (without ``run_steps``: V of item 2);
   - the rise (``unsth``) from a fillable porosity on the nodes only: vf_j =
     |Delta theta ((d - z_j) - T_j/Ks)| with T_j the analytic int_{z_j}^d K (clamped as the
     head is), replaced by trapezoids of K from the base (less (Z_max - d) Ks) when the last
     period's series is early-time or with ``fillable_porosity="numeric"`` (``lany = F``);
     but T = (Z_max - z) Ks at a node on or below the water table, so a node exactly at d
     holds Delta theta (Z_max - d); then the deepest node pair bracketing V: linear
     interpolation if the lower node lies above d, else d - h = d - dz V/(vf_j - vf_{j+1});
     V above vf at the top fills the column (the uf column: rise 2.8e-4 m, the exact one
     0.037 m);
   - below d the current rise as one step at t = 0, beta h R(Z, t), R on a finite base past
     sqrt(D1 t)/L^2 > 5 (sic) by 1 - 4/pi sum (-1)^(n-1) exp(-(2n-1)^2 pi^2 sqrt(D1 t)/(4 L^2))
     cos((2n-1) pi (Z/L - 1)/2)/(2n-1) (``pstpf``, Z from the surface);
   - the cap at the beta line, then from the last node above d up over int(1/(alpha dz))
     nodes a transient head above the one of the node below takes that one (``pstpf``'s
     smoothing); theta = theta_r + Delta theta exp(alpha1 psi) of the unsmoothed unsaturated
     head where the head is negative, theta_s elsewhere;
   - TRIGRS's tests on its single-precision inputs: the fringe test d - 1/alpha > 0, the
     node depths as its loops accumulate them against the water table;
   - the fringe cells' Iverson solution with the rain ratios I_n / Ks (``ivestp``/``svgstp``
     ignore the background offset).

A cell whose capillary fringe reaches the surface (d <= 1/alpha) and a cell without a Gardner
soil take the surface flux straight into Iverson's saturated solution (TRIGRS's ``ivestp``:
flux ratios q_n / Ks, resp. :mod:`hydro.iverson`). Not modelled: TRIGRS's psi0 = -1/alpha
variant (``lps0``), its early-time approximation of K above the water table (this series is
exact at all times), and upward background seepage (Iz < 0) in an unsaturated cell (refused).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.special import erfc

from . import iverson
from .slope_problem import SlopeProblem

NAME = "srivastava-yeh"
BATCHED = True
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
EXACT = True
DRAINAGE = {"infinite": 1.0, "finite": 0.1}  # TRIGRS's c_d
SMALL_TSTAR = 0.1  # TRIGRS's smt: its early-time switch of the unsaturated series
TRIGRS_LATE = 5.0  # TRIGRS pstpf's switch to its late-time series, on sqrt(D1 s)/L^2
_OPTIONS = ("trigrs_quirks", "background_offset", "time_nodes", "terms", "water_table_rise",
            "fillable_porosity", "run_time", "run_steps")


def unit_series(alpha1: np.ndarray, d: np.ndarray, terms: int) -> tuple[np.ndarray,
                                                                       np.ndarray]:
    """(lambda_n, c_n), each (ncell, terms), of :class:`UnitResponse` for many cells at once:
    the series of :class:`hydro.richards_exact.GardnerInfiltration` with a fixed head 0 at
    Z = d (its eigenvalues, roots of 2 lambda cos(lambda d) + alpha1 sin(lambda d) = 0, one in
    each ((n - 1/2) pi, n pi)/d, by bisection; its coefficients of the unit flux step in
    closed form, the integrals of exp(+-alpha1 z/2) Phi_n and Phi_n^2 over [0, d])."""
    a = np.asarray(alpha1, dtype=float)[:, None]
    L = np.asarray(d, dtype=float)[:, None]
    b = 0.5 * a * L
    n = np.arange(1, terms + 1)[None, :]
    lo = np.broadcast_to((n - 0.5) * math.pi, (a.shape[0], terms)).copy()
    hi = np.broadcast_to(n * math.pi + 0.0, lo.shape).copy()
    sign = np.where(n % 2 == 1, 1.0, -1.0)
    for _ in range(80):  # (-1)^(n-1) (x cos x + b sin x) > 0 at the left end, < 0 at the right
        mid = 0.5 * (lo + hi)
        pos = sign * (mid * np.cos(mid) + b * np.sin(mid)) > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    lam = 0.5 * (lo + hi) / L
    lL = lam * L
    sn, cs = np.sin(lL), np.cos(lL)
    r = 0.5 * a / lam  # Phi = cos + r sin

    def ephi(g):  # int_0^L e^{g z} Phi dz
        e = np.exp(g * L)
        ic = (e * (g * cs + lam * sn) - g) / (g * g + lam * lam)
        isn = (e * (g * sn - lam * cs) + lam) / (g * g + lam * lam)
        return ic + r * isn

    num = ephi(-0.5 * a) - np.exp(-a * L) * ephi(0.5 * a)  # int (1 - e^{a(z-L)}) e^{-az/2} Phi
    s2 = np.sin(2 * lL) / (2 * lam)
    den = 0.5 * (L + s2) + r * sn * sn / lam + r * r * 0.5 * (L - s2)
    return lam, -num / den


class UnitResponse:
    """G(Z, s): the unsaturated layer's response to a unit step of the surface flux (module
    docstring, item 1), from the series of :class:`hydro.richards_exact.GardnerInfiltration`
    with a fixed head 0 at Z = d: G = (K - K_A) / (qB - qA) of any two fluxes qA, qB
    (:func:`unit_series`; ``series`` its (lambda_n, c_n) when computed for many cells)."""

    def __init__(self, alpha1: float, d: float, theta_r: float, theta_s: float, Ks: float,
                 terms: int = 200, series: tuple[np.ndarray, np.ndarray] | None = None):
        self.a, self.d, self.Ks = alpha1, d, Ks
        self.Dk = Ks / (alpha1 * (theta_s - theta_r))
        if series is None:
            lam, c = unit_series(np.array([alpha1]), np.array([d]), terms)
            series = lam[0], c[0]
        self.lam, self.c = series

    def _decay(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        on = s > 0
        e = np.exp(-self.Dk * (self.lam**2 + self.a**2 / 4) * np.where(on, s, 0.0)[..., None])
        return np.where(on[..., None], e * self.c, 0.0), on

    def K(self, z: np.ndarray, s: np.ndarray) -> np.ndarray:
        """G at depths ``z`` (nz,) and times ``s`` (ns,): (ns, nz); 0 for s <= 0."""
        z = np.asarray(z, dtype=float)
        w, on = self._decay(s)
        lz = np.multiply.outer(z, self.lam)
        phi = np.cos(lz) + (0.5 * self.a / self.lam) * np.sin(lz)
        steady = 1.0 - np.exp(self.a * (z - self.d))
        return np.where(on[:, None], steady + np.exp(0.5 * self.a * z) * (w @ phi.T), 0.0)

    def integral(self, z: np.ndarray, s: np.ndarray) -> np.ndarray:
        """int_z^d G dz' (ns, nz): int e^{a z/2} Phi_n dz = e^{a z/2} sin(lambda_n z)/lambda_n."""
        z = np.asarray(z, dtype=float)
        a, d = self.a, self.d
        w, on = self._decay(s)
        prim = lambda x: np.exp(0.5 * a * x)[..., None] * np.sin(  # noqa: E731
            np.multiply.outer(x, self.lam)) / self.lam
        steady = (d - z) - (1.0 - np.exp(-a * (d - z))) / a
        tr = (prim(np.asarray(d)) - prim(z)) @ w.T  # (nz, ns)
        return np.where(on[:, None], steady + tr.T, 0.0)

    def base_flux(self, s: np.ndarray) -> np.ndarray:
        """The flux K - K_Z/alpha1 of G through Z = d at times ``s`` (ns,): 1 at late time."""
        a, d, lam = self.a, self.d, self.lam
        w, on = self._decay(s)
        f = math.exp(0.5 * a * d) * (w @ ((a / (4 * lam) + lam / a) * np.sin(lam * d)))
        return np.where(on, 1.0 + f, 0.0)


def head_step_response(Z: np.ndarray, s: np.ndarray, D1: float, d: float,
                       z_max: float | None, trigrs: bool = False) -> np.ndarray:
    """R(Z, s) (ns, nz): the saturated zone below d after a unit head step at Z = d (module
    docstring, item 3); 0 above d or for s <= 0. ``z_max`` None: infinite base. ``trigrs``:
    TRIGRS's late-time form on a finite base (module docstring, item 4)."""
    Z = np.asarray(Z, dtype=float)[None, :]
    s = np.asarray(s, dtype=float)[:, None]
    below = Z >= d
    out = np.zeros(np.broadcast_shapes(Z.shape, s.shape))
    on = (s > 0)[:, 0]
    if not np.any(on):
        return out
    sv = s[on]
    w = 2.0 * np.sqrt(D1 * sv)
    if z_max is None:
        r = erfc((Z - d) / w)
    else:
        L = z_max - d
        x = z_max - Z
        tau = D1 * sv / (L * L)
        r = np.zeros(np.broadcast_shapes(Z.shape, sv.shape))
        early = (tau <= 1.0)[:, 0]
        if np.any(early):
            we = w[early]
            terms = int(math.ceil(6.5 * math.sqrt(float(np.max(tau[early]))))) + 2
            acc = 0.0
            for m in range(1, terms + 1):
                acc = acc + (-1.0) ** (m + 1) * (erfc(((2 * m - 1) * L - x) / we)
                                                 + erfc(((2 * m - 1) * L + x) / we))
            r[early] = acc
        if np.any(~early):
            tl = tau[~early]
            acc = 0.0
            for m in range(0, 12):
                k = 2 * m + 1
                acc = acc + np.exp(-(k * math.pi / 2) ** 2 * tl) * np.sin(
                    k * math.pi * (Z - d) / (2 * L)) / k
            r[~early] = 1.0 - (4.0 / math.pi) * acc
        if trigrs:
            late = (np.sqrt(D1 * sv) / (L * L) > TRIGRS_LATE)[:, 0]
            if np.any(late):
                ts = np.sqrt(D1 * sv[late]) / (L * L)
                acc = 0.0
                for m in range(1, 4):
                    k = 2 * m - 1
                    acc = acc + (-1.0) ** (m - 1) * np.exp(-(k * math.pi) ** 2 * ts / 4) * np.cos(
                        k * math.pi * (Z / L - 1.0) / 2) / k
                r[late] = 1.0 - (4.0 / math.pi) * acc
    out[on] = np.where(below, r, 0.0)
    return out


def applies(problem: object) -> str | None:
    """None for a :class:`hydro.SlopeProblem` with a Gardner soil (``theta_r``, ``alpha``)
    and no upward background seepage in a cell with alpha > 0, else the reason."""
    if not isinstance(problem, SlopeProblem):
        return ("the Srivastava-Yeh unsaturated model solves a hydro.SlopeProblem only "
                f"(got {type(problem).__name__})")
    if "alpha" not in problem._a:
        return "the problem has no Gardner soil (SlopeProblem theta_r and alpha are None)"
    if np.any(problem.unsaturated & (problem.cells("Iz") < 0)):
        return "upward background seepage (Iz < 0) in a cell with an unsaturated zone"
    return None


def _periods_before(starts: np.ndarray, run_time: float | None) -> int:
    """TRIGRS's kper: how many of the periods ``starts`` its unsth sums in a run to
    ``run_time`` (all after the last start, else up to the last one whose span holds it)."""
    n = starts.size
    if run_time is None or run_time > starts[-1]:
        return n
    k = n - 1
    for j in range(n - 1):
        if starts[j] <= run_time <= starts[j + 1]:
            k = j + 1
    return k


class Core(iverson.TimeCore):
    """The stepper core of method ``"srivastava-yeh"`` (module docstring); ``psi`` and
    ``theta`` (nz+1, ncell) on :meth:`hydro.SlopeProblem.nodes`."""

    def __init__(self, problem: SlopeProblem, nz: int, trigrs_quirks: bool = False,
                 background_offset: bool = True, time_nodes: int = 400, terms: int = 200,
                 water_table_rise: bool = True, fillable_porosity: str = "analytic",
                 run_time: float | None = None, run_steps: int | None = None):
        self.pb = problem
        self.run_time, self.run_steps = run_time, run_steps
        self._trigrs_v: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.numeric_fill = fillable_porosity == "numeric"
        self.run_periods = _periods_before(problem.starts, run_time)
        self.quirks = bool(trigrs_quirks)
        self.rises = bool(water_table_rise)
        self.offset = background_offset is not False
        self.offset_end = (math.inf if isinstance(background_offset, (bool, np.bool_))
                           else float(background_offset))
        self.time_nodes, self.terms = int(time_nodes), int(terms)
        self.nodes = problem.nodes(nz)
        self.evaluations = 0
        pb = problem
        c = np.cos(pb.cells("slope"))
        self._alpha1 = pb.cells("alpha") * c * c
        d = pb.cells("water_table")
        inv_alpha = 1.0 / np.where(pb.unsaturated, pb.cells("alpha"), 1.0)
        if self.quirks:  # TRIGRS's test, on its single-precision depth and alpha
            d32 = d.astype(np.float32).astype(float)
            inv32 = 1.0 / np.where(pb.unsaturated, pb.cells("alpha"), 1.0).astype(
                np.float32).astype(float)
            fringe = ~(d32 - inv32 > 0)
        else:
            fringe = d <= inv_alpha
        self._mode = np.where(~pb.unsaturated, "sat", np.where(fringe, "fringe", "unsat"))
        self._units: dict[int, UnitResponse] = {}
        cells = np.flatnonzero(self._mode == "unsat")
        lam, coef = unit_series(self._alpha1[cells], d[cells], self.terms)
        for k, i in enumerate(cells):
            self._units[int(i)] = UnitResponse(
                float(self._alpha1[i]), float(d[i]), float(pb.cells("theta_r")[i]),
                float(pb.cells("theta_s")[i]), float(pb.cells("Ks")[i]), self.terms,
                series=(lam[k], coef[k]))
        self.rise = np.zeros(pb.ncell)
        self._set(0.0)

    # --- the fluxes ---------------------------------------------------------------------------
    def _flux_steps(self, i: int) -> np.ndarray:
        """(nper,) q_n - qa of cell i (module docstring, item 1)."""
        inf = self.pb.infiltration[:, i]
        on = self.pb.starts < self.offset_end if self.offset else np.zeros(inf.size, bool)
        return np.where(on, inf, inf - self.pb.cells("Iz")[i])

    def _superpose(self, fn, i: int, s: np.ndarray) -> np.ndarray:
        """sum_n (q_n - qa) [fn(s - t_n) - fn(s - t_{n+1})] for fn of an (ns,) time array."""
        out = 0.0
        for dq, t0, t1 in zip(self._flux_steps(i), self.pb.starts, self.pb.ends, strict=True):
            if dq == 0.0:
                continue
            part = fn(s - t0)
            if math.isfinite(t1):
                part = part - fn(s - t1)
            out = out + dq * part
        return out

    def conductivity(self, i: int, z: np.ndarray, t: float) -> np.ndarray:
        """K(z, t) of unsaturated cell i at depths ``z`` (nz,)."""
        u = self._units[i]
        qa = float(self.pb.cells("Iz")[i])
        ka = qa + (u.Ks - qa) * np.exp(-u.a * (u.d - np.asarray(z, float)))
        return ka + self._superpose(lambda s: u.K(z, s), i, np.array([t]))[0]

    def base_flux(self, i: int, s: np.ndarray) -> np.ndarray:
        """q_b(s) of unsaturated cell i: the flux through the initial water table."""
        u = self._units[i]
        return float(self.pb.cells("Iz")[i]) + self._superpose(u.base_flux, i, s)

    def excess_volume(self, i: int, s: np.ndarray) -> np.ndarray:
        """V(s) (ns,) of unsaturated cell i (module docstring, item 2) at the increasing times
        ``s`` starting at 0 (the trapezoid rule on ``s``)."""
        pb, u = self.pb, self._units[i]
        iz = float(pb.cells("Iz")[i])
        beta = float(pb.beta[i])
        ks = u.Ks
        cd = DRAINAGE[pb.base]
        qzmax = {"gener": cd * ((1 - beta) * ks - iz), "slope": cd * (1 - beta) * ks,
                 "hydro": 0.0}[pb.flow]
        ex = np.maximum(self.base_flux(i, s) - qzmax, 0.0)
        vol = np.concatenate([[0.0], np.cumsum(0.5 * (ex[1:] + ex[:-1]) * np.diff(s))])
        return np.maximum(vol - iz * s, 0.0)

    def water_table_rise(self, i: int, s: np.ndarray, fine: int = 400) -> np.ndarray:
        """h(s) (ns,) of unsaturated cell i (module docstring, item 2) at the increasing times
        ``s`` starting at 0 (the excess volume integrated by the trapezoid rule on ``s``)."""
        pb, u = self.pb, self._units[i]
        iz = float(pb.cells("Iz")[i])
        ks = u.Ks
        vol = self.excess_volume(i, s)
        dth = float(pb.cells("theta_s")[i] - pb.cells("theta_r")[i])
        zf = np.linspace(0.0, u.d, fine + 1)
        qa = iz
        ka_int = qa * (u.d - zf) + (ks - qa) * (1.0 - np.exp(-u.a * (u.d - zf))) / u.a
        h = np.zeros(s.size)
        wet = np.flatnonzero(vol > 0)
        if wet.size:  # all the times at once: int_z^d K (ns, nz)
            kints = ka_int + self._superpose(lambda x: u.integral(zf, x), i, s[wet])
        for n, k in enumerate(wet):
            vf = dth * ((u.d - zf) - kints[n] / ks)  # decreasing to 0 at d where K <= Ks
            if vol[k] >= vf[0]:
                h[k] = u.d
                continue
            j = np.flatnonzero(vf >= vol[k])[-1]  # the deepest node still holding V
            zw = zf[j] + (zf[j + 1] - zf[j]) * (vf[j] - vol[k]) / (vf[j] - vf[j + 1])
            h[k] = u.d - zw
        return h

    def _trigrs_nodes(self, i: int) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """TRIGRS's node depths of cell i as its loops accumulate them: (z from the top,
        z from the base up, the step, the water table, the base), from its single-precision
        inputs (what its comparisons with the water table see)."""
        f32 = lambda x: float(np.float32(x))  # noqa: E731
        zmax, zmin, d = f32(self.pb.cells("z_max")[i]), f32(self.pb.zmin), f32(
            self.pb.cells("water_table")[i])
        nz = self.nodes.shape[1] - 1
        zinc = f32(np.float32(zmax) - np.float32(zmin)) / nz
        z_up = np.empty(nz + 1)
        z_dn = np.empty(nz + 1)
        z = zmin
        for j in range(nz + 1):
            z_up[j] = z
            z += zinc
        z = zmax - zinc
        z_dn[nz] = zmax
        for j in range(nz - 1, -1, -1):
            z_dn[j] = z
            z -= zinc
        return z_up, z_dn, zinc, d, zmax

    def trigrs_volume(self, i: int, t: float) -> float:
        """TRIGRS's excess volume vqt of unsaturated cell i at its step time t
        (``trigrs_quirks``; module docstring, item 4): its basal flux on half steps of the run
        (zero while the response to a period is early-time, then clamped), less the drainage,
        by Simpson's rule, less Iz t."""
        if i not in self._trigrs_v:
            pb, u = self.pb, self._units[i]
            f32 = lambda x: float(np.float32(x))  # noqa: E731
            nts = self.run_steps
            tinc = self.run_time / nts
            half = np.empty(2 * nts + 1)
            ts = 0.0
            for j in range(half.size):
                half[j] = ts
                ts += tinc / 2.0
            qa = f32(pb.cells("Iz")[i])
            ks = f32(u.Ks)
            dth = f32(pb.cells("theta_s")[i]) - f32(pb.cells("theta_r")[i])
            tf = u.a * ks / dth
            dq = self._flux_steps(i)
            q = dq + float(pb.cells("Iz")[i])
            starts = pb.starts[: self.run_periods]
            ends = np.append(starts[1:], self.run_time)
            qt = np.zeros(half.size)
            for n, (t0, t1) in enumerate(zip(starts, ends, strict=True)):
                for tn, sign in ((t0, 1.0), (t1, -1.0)):
                    sd = half - tn
                    on = (sd > 0) & (tf * sd >= SMALL_TSTAR)
                    g = u.base_flux(np.where(on, sd, 0.0))
                    qt += sign * np.where(on, qa + dq[n] * g, 0.0)
            qmax = max(float(np.max(np.float32(q[: self.run_periods]))), 0.0)
            with np.errstate(divide="ignore"):
                seep = ks / (f32(pb.cells("theta_s")[i]) * half)
            qt = np.where(((qt > qmax) | (qt < 0)) & (seep < u.d), 0.0, qt)
            qt = np.maximum(qt, qa)
            cap = ks + (qa if self.offset else 0.0) + ks * 5e-7
            qt = np.where(qt > cap, ks, qt)
            beta = float(pb.beta[i])
            cd = DRAINAGE[pb.base]
            qzmax = {"gener": cd * ((1 - beta) * ks - qa), "slope": cd * (1 - beta) * ks,
                     "hydro": 0.0}[pb.flow]
            ex = np.maximum(qt - qzmax, 0.0)
            simp = np.concatenate([[0.0], np.cumsum(ex[:-1:2] + 4 * ex[1::2] + ex[2::2])
                                   * (tinc / 2.0) / 3.0])
            steps = np.empty(nts + 1)
            ts = 0.0
            for j in range(nts + 1):
                steps[j] = ts
                ts += tinc
            self._trigrs_v[i] = (steps, np.maximum(simp - steps * qa, 0.0))
        steps, v = self._trigrs_v[i]
        return float(v[int(np.argmin(np.abs(steps - t)))])

    def trigrs_rise(self, i: int, t: float, K: np.ndarray, vol: float) -> float:
        """TRIGRS's rise delh of unsaturated cell i at time t (``trigrs_quirks``; module
        docstring, item 4) from the excess volume ``vol`` and K at the nodes (nz+1,)."""
        pb, u = self.pb, self._units[i]
        f32 = lambda x: float(np.float32(x))  # noqa: E731  (TRIGRS reads single precision)
        z_up, z_dn, zinc, d, zmax = self._trigrs_nodes(i)
        nz = z_up.size - 1
        ks, a = u.Ks, u.a
        c = math.cos(float(pb.cells("slope")[i]))
        qa = float(pb.cells("Iz")[i])
        sat = z_up >= d
        zu = np.minimum(z_up, d)
        ka_int = qa * (d - zu) + (ks - qa) * (1.0 - np.exp(-a * (d - zu))) / a
        kz = np.where(sat, ks, K)
        # the analytic transmissivity int_z^d K, TRIGRS's at the saturated nodes
        trz = ka_int + self._superpose(lambda x: u.integral(zu, x), i, np.array([t]))[0]
        ck0 = qa + (ks - qa) * np.exp(-a * (d - zu))
        with np.errstate(divide="ignore", invalid="ignore"):
            raw = np.where(kz > 0, c * np.log(np.maximum(kz, 1e-300) / ks) / a, -c / a)
        psi0 = c * np.log(ck0 / ks) / a
        trz = np.where(raw < psi0, ka_int, np.where(raw > 0, (d - zu) * (qa - ks), trz))
        trz = np.where(sat, (zmax - z_up) * ks, trz)
        # the numerical one (trapezoids of K from the base up), in place of the analytic one
        # when the last period's series is early-time
        trv = -(zmax - d) * ks + np.concatenate(
            [np.cumsum((zinc * 0.5 * (kz[1:] + kz[:-1]))[::-1])[::-1], [0.0]])
        starts = self.pb.starts[: self.run_periods]
        dth = float(pb.cells("theta_s")[i] - pb.cells("theta_r")[i])
        m = np.flatnonzero(starts <= t)
        dt = t - starts[m[-1]] if m.size else 0.0
        if not (dt > 1e-10 and a * ks / dth * dt >= SMALL_TSTAR):
            trz[:nz] = trv[:nz]
        if self.numeric_fill:
            vf = np.where(z_dn >= d, 0.0, np.abs(dth * ((d - z_dn) - trv / ks)))
        else:
            vf = np.where(z_dn > d, 0.0, np.abs(dth * ((d - z_dn) - trz / ks)))
        vf[nz] = 0.0
        if not vol > 0:
            return 0.0
        zhi, zlo, vhi, vlo = 0.0, zmax, f32(pb.cells("theta_s")[i]) * zmax, 0.0
        for j in range(nz):  # the deepest node pair that brackets V
            if vf[j] > 0:
                if vf[j] == vol:
                    break
                if vf[j] > vol and vf[j + 1] < vol:
                    vhi, zhi, vlo, zlo = vf[j], z_up[j], vf[j + 1], z_up[j] + zinc
        if vol > vf[0]:
            return float(d)
        if zlo < d:
            new = zhi + zinc * (vhi - vol) / (vhi - vlo)
        else:
            new = d - zinc * vol / (vhi - vlo)
        return float(d - new) - max(d - zmax, 0.0)

    # --- the heads ----------------------------------------------------------------------------
    def _cell(self, i: int, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        pb = self.pb
        Z = self.nodes[i]
        beta = float(pb.beta[i])
        ths = float(pb.cells("theta_s")[i])
        u = self._units[i]
        d = u.d
        c = math.cos(float(pb.cells("slope")[i]))
        K = self.conductivity(i, Z, t)
        qa = float(pb.cells("Iz")[i])
        ka = qa + (u.Ks - qa) * np.exp(-u.a * (d - Z))
        psi_init = c * np.log(ka / u.Ks) / u.a
        with np.errstate(divide="ignore", invalid="ignore"):
            psi_u = np.where(K > 0, c * np.log(np.maximum(K, 1e-300) / u.Ks) / u.a, -c / u.a)
        psi_u = np.clip(psi_u, psi_init, 0.0)
        ratio = np.exp(u.a * psi_u / c)
        theta = np.where(Z < d, pb.cells("theta_r")[i] + (ths - pb.cells("theta_r")[i]) * ratio,
                         ths)
        psi = np.where(Z < d, psi_u, beta * (Z - d))
        h = 0.0
        if t > 0 and self.rises:
            s = np.union1d(np.linspace(0.0, t, self.time_nodes + 1),
                           [x for x in pb.starts if 0 < x < t])
            if self.quirks:
                vol = (self.trigrs_volume(i, t) if self.run_steps else
                       float(self.excess_volume(i, s)[-1]))
                h = self.trigrs_rise(i, t, K, vol)
            else:
                hs = self.water_table_rise(i, s)
                h = float(hs[-1])
            D1 = float(iverson.diffusivity(pb)[i])
            zb = float(pb.cells("z_max")[i]) if pb.base == "finite" else None
            if d < float(pb.cells("z_max")[i]) and h > 0:
                if self.quirks:
                    load = h * head_step_response(Z, np.array([t]), D1, d, zb, trigrs=True)[0]
                else:
                    dh = np.diff(hs)
                    mid = t - 0.5 * (s[1:] + s[:-1])
                    nzr = dh != 0
                    load = dh[nzr] @ head_step_response(Z, mid[nzr], D1, d, zb)
                psi = psi + beta * np.where(Z >= d, load, 0.0)
            # TRIGRS fills from its single-precision water table
            zw = (float(np.float32(d)) if self.quirks else d) - h
            fill = (Z >= zw) & (Z < d)
            psi = np.where(fill, beta * (Z - zw), psi)
            theta = np.where(Z >= zw, ths, theta)
        if self.quirks:
            psi = self._trigrs_smoothed(i, psi, beta) if self.rises else np.minimum(psi, beta * Z)
            # TRIGRS's water content: its Gardner curve in the transformed head, of the
            # unsaturated head before the smoothing, where the head is negative
            thr = float(pb.cells("theta_r")[i])
            thz = np.minimum(thr + (ths - thr) * np.exp(u.a * psi_u), ths)
            return psi, np.where((Z < d) & (psi < 0), thz, ths), h
        psi = np.minimum(psi, beta * Z)
        return psi, theta, h

    def _trigrs_smoothed(self, i: int, psi: np.ndarray, beta: float) -> np.ndarray:
        """TRIGRS's cap and its smoothing near the initial water table (``trigrs_quirks``;
        module docstring, item 4): from the last node above the table up, over the 1/alpha
        above it, a transient head above the one of the node below takes that one."""
        z_up, _, zinc, d, zmax = self._trigrs_nodes(i)
        Z = self.nodes[i]
        pzero = np.where(z_up > d, beta * (Z - d), 0.0)
        ptran = psi - pzero
        out = np.minimum(psi, beta * Z)
        if not zmax > d:
            return out
        above = np.flatnonzero(z_up < d)
        jmark = int(above[-1]) if above.size else 0
        nstp = int(float(np.float32(1.0) / np.float32(self.pb.cells("alpha")[i])) / zinc)
        for j in range(jmark, max(jmark - nstp, 0) - 1, -1):
            if ptran[j] > ptran[j + 1]:
                ptran[j] = ptran[j + 1]
                out[j] = ptran[j] + pzero[j]
        return out

    def _fringe(self, t: float) -> np.ndarray:
        """Iverson's head with the surface flux ratios q_n/Ks in every cell (ivestp)."""
        pb = self.pb
        Z = self.nodes
        D1 = iverson.diffusivity(pb)
        L = pb.cells("z_max") if pb.base == "finite" else None
        ks = pb.cells("Ks")
        # TRIGRS's ivestp / svgstp take the rain ratios without the background offset
        on = (pb.starts < self.offset_end if self.offset and not self.quirks
              else np.zeros(pb.starts.size, bool))
        rik = (pb.infiltration + np.where(on[:, None], pb.cells("Iz"), 0.0)) / ks
        out = np.zeros(Z.shape)
        for n, (t0, t1) in enumerate(zip(pb.starts, pb.ends, strict=True)):
            if t <= t0:
                break
            du = iverson.unit_response(Z, t - t0, D1, L)
            if t > t1:
                du = du - iverson.unit_response(Z, t - t1, D1, L)
            out += rik[n][:, None] * du
        beta = pb.beta[:, None]
        return np.minimum(beta * (Z - pb.cells("water_table")[:, None]) + out, beta * Z)

    def _set(self, t: float) -> None:
        self.tstar = float(t)
        pb = self.pb
        psi = np.empty(self.nodes.shape)
        theta = np.broadcast_to(pb.cells("theta_s")[:, None], psi.shape).copy()
        if np.any(self._mode == "sat"):
            sat = self._mode == "sat"
            psi[sat] = iverson.pressure_head(pb, self.nodes, t)[sat]
        if np.any(self._mode == "fringe"):
            fr = self._mode == "fringe"
            psi[fr] = self._fringe(t)[fr]
        for i in self._units:
            psi[i], theta[i], self.rise[i] = self._cell(i, t)
        self.psi = psi.T.copy()
        self.theta = theta.T.copy()

    def stats(self) -> dict[str, Any]:
        """The model, its switches and the number of evaluations."""
        return {"scheme": f"Srivastava-Yeh (1991) unsaturated + Iverson (2000) saturated, "
                          f"{self.pb.base} depth", "trigrs_quirks": self.quirks,
                "background_offset": self.offset, "water_table_rise": self.rises,
                "time_nodes": self.time_nodes,
                "evaluations": self.evaluations}


def make_core(problem: SlopeProblem, zstar: np.ndarray, z: np.ndarray, noises: list | None, *,
              dt: float, t_end: float | None = None, **options) -> Core:
    """The stepper core (module docstring) on ``len(z) - 1`` cells per column. Options:
    ``trigrs_quirks`` (False), ``background_offset`` (True: TRIGRS's ``bkgrof``; or the
    time it ends),
    ``time_nodes`` (400: the steps of [0, t] of the water-table rise), ``terms`` (200),
    ``water_table_rise`` (True; False: TRIGRS's llus = F, no rise); with ``trigrs_quirks``
    (module docstring, item 4): ``fillable_porosity`` ("analytic"; "numeric": TRIGRS's
    lany = F), ``run_time`` (TRIGRS's t [s]: the periods its unsth sums) and ``run_steps``
    (its nts: the half steps of its basal flux; None: V of item 2)."""
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    if noises is not None:
        raise ValueError("noises is invalid: the Srivastava-Yeh model has no noise forcing "
                         "(noises must be None)")
    bad = sorted(set(options) - set(_OPTIONS))
    if bad:
        raise ValueError(f"options={bad!r} are invalid: method 'srivastava-yeh' accepts "
                         f"{list(_OPTIONS)}")
    for k in ("trigrs_quirks", "water_table_rise"):
        q = options.get(k, False)
        if not isinstance(q, (bool, np.bool_)):
            raise ValueError(f"{k}={q!r} is invalid: {k} must be True or False")
    b = options.get("background_offset", True)
    if not (isinstance(b, (bool, np.bool_)) or (isinstance(b, (int, float, np.floating))
                                                and math.isfinite(b) and b >= 0)):
        raise ValueError(f"background_offset={b!r} is invalid: background_offset must be "
                         "True, False or a time >= 0 [s]")
    for k in ("time_nodes", "terms"):
        v = options.get(k, 2)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
            raise ValueError(f"{k}={v!r} is invalid: {k} must be an integer >= 2")
    f = options.get("fillable_porosity", "analytic")
    if f not in ("analytic", "numeric"):
        raise ValueError(f"fillable_porosity={f!r} is invalid: fillable_porosity must be "
                         "'analytic' or 'numeric'")
    rt = options.get("run_time")
    if rt is not None and (isinstance(rt, bool) or not isinstance(rt, (int, float, np.floating))
                           or not (math.isfinite(rt) and rt > 0)):
        raise ValueError(f"run_time={rt!r} is invalid: run_time must be a time > 0 [s] or None")
    ns = options.get("run_steps")
    if ns is not None and (isinstance(ns, bool) or not isinstance(ns, (int, np.integer))
                           or ns < 1 or rt is None):
        raise ValueError(f"run_steps={ns!r} is invalid: run_steps must be an integer >= 1, "
                         "with run_time")
    return Core(problem, np.asarray(z).size - 1, **options)
