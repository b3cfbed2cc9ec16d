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

A cell whose capillary fringe reaches the surface (d <= 1/alpha) and a cell without a Gardner
soil take the surface flux straight into Iverson's saturated solution (TRIGRS's ``ivestp``:
flux ratios q_n / Ks, resp. :mod:`hydro.iverson`). Not modelled: TRIGRS's psi0 = -1/alpha
variant (``lps0``), its numerical fillable porosity (``lany = F``), its early-time
approximations (this series is exact at all times), its smoothing of heads near the initial
water table, and upward background seepage (Iz < 0) in an unsaturated cell (refused).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.special import erfc

from . import iverson
from .richards_exact import GardnerInfiltration
from .richards_problem import Gardner
from .slope_problem import SlopeProblem

NAME = "srivastava-yeh"
BATCHED = True
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
EXACT = True
DRAINAGE = {"infinite": 1.0, "finite": 0.1}  # TRIGRS's c_d
_OPTIONS = ("trigrs_quirks", "background_offset", "time_nodes", "terms", "water_table_rise")


class UnitResponse:
    """G(Z, s): the unsaturated layer's response to a unit step of the surface flux (module
    docstring, item 1), from the series of :class:`hydro.richards_exact.GardnerInfiltration`
    with a fixed head 0 at Z = d: G = (K - K_A) / (qB - qA) of any two fluxes qA, qB."""

    def __init__(self, alpha1: float, d: float, theta_r: float, theta_s: float, Ks: float,
                 terms: int = 200):
        soil = Gardner(theta_r=theta_r, theta_s=theta_s, alpha=alpha1, Ks=Ks)
        qa, qb = 0.25 * Ks, 0.75 * Ks
        g = GardnerInfiltration(soil, d, qa, qb, bottom=0.0, terms=terms)
        self.a, self.d, self.Ks, self.Dk = alpha1, d, Ks, g.Dk
        self.lam = g.lam
        self.c = g.c / (qb - qa)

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
                       z_max: float | None) -> np.ndarray:
    """R(Z, s) (ns, nz): the saturated zone below d after a unit head step at Z = d (module
    docstring, item 3); 0 above d or for s <= 0. ``z_max`` None: infinite base."""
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


class Core(iverson.TimeCore):
    """The stepper core of method ``"srivastava-yeh"`` (module docstring); ``psi`` and
    ``theta`` (nz+1, ncell) on :meth:`hydro.SlopeProblem.nodes`."""

    def __init__(self, problem: SlopeProblem, nz: int, trigrs_quirks: bool = False,
                 background_offset: bool = True, time_nodes: int = 400, terms: int = 200,
                 water_table_rise: bool = True):
        self.pb = problem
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
        self._mode = np.where(~pb.unsaturated, "sat", np.where(
            d <= 1.0 / np.where(pb.unsaturated, pb.cells("alpha"), 1.0), "fringe", "unsat"))
        self._units: dict[int, UnitResponse] = {}
        for i in np.flatnonzero(self._mode == "unsat"):
            self._units[int(i)] = UnitResponse(
                float(self._alpha1[i]), float(d[i]), float(pb.cells("theta_r")[i]),
                float(pb.cells("theta_s")[i]), float(pb.cells("Ks")[i]), self.terms)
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

    def water_table_rise(self, i: int, s: np.ndarray, fine: int = 400) -> np.ndarray:
        """h(s) (ns,) of unsaturated cell i (module docstring, item 2) at the increasing times
        ``s`` starting at 0 (the excess volume integrated by the trapezoid rule on ``s``)."""
        pb, u = self.pb, self._units[i]
        iz = float(pb.cells("Iz")[i])
        beta = float(pb.beta[i])
        ks = u.Ks
        cd = DRAINAGE[pb.base]
        qzmax = {"gener": cd * ((1 - beta) * ks - iz), "slope": cd * (1 - beta) * ks,
                 "hydro": 0.0}[pb.flow]
        ex = np.maximum(self.base_flux(i, s) - qzmax, 0.0)
        vol = np.concatenate([[0.0], np.cumsum(0.5 * (ex[1:] + ex[:-1]) * np.diff(s))])
        vol = np.maximum(vol - iz * s, 0.0)
        dth = float(pb.cells("theta_s")[i] - pb.cells("theta_r")[i])
        zf = np.linspace(0.0, u.d, fine + 1)
        qa = iz
        ka_int = qa * (u.d - zf) + (ks - qa) * (1.0 - np.exp(-u.a * (u.d - zf))) / u.a
        h = np.zeros(s.size)
        for k in np.flatnonzero(vol > 0):
            kint = ka_int + self._superpose(lambda x: u.integral(zf, x), i, s[k:k + 1])[0]
            vf = dth * ((u.d - zf) - kint / ks)  # decreasing to 0 at d where K <= Ks
            if vol[k] >= vf[0]:
                h[k] = u.d
                continue
            j = np.flatnonzero(vf >= vol[k])[-1]  # the deepest node still holding V
            zw = zf[j] + (zf[j + 1] - zf[j]) * (vf[j] - vol[k]) / (vf[j] - vf[j + 1])
            h[k] = u.d - zw
        return h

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
            hs = self.water_table_rise(i, s)
            h = float(hs[-1])
            D1 = float(iverson.diffusivity(pb)[i])
            zb = float(pb.cells("z_max")[i]) if pb.base == "finite" else None
            if d < float(pb.cells("z_max")[i]) and h > 0:
                if self.quirks:
                    load = h * head_step_response(Z, np.array([t]), D1, d, zb)[0]
                else:
                    dh = np.diff(hs)
                    mid = t - 0.5 * (s[1:] + s[:-1])
                    nzr = dh != 0
                    load = dh[nzr] @ head_step_response(Z, mid[nzr], D1, d, zb)
                psi = psi + beta * np.where(Z >= d, load, 0.0)
            zw = d - h
            fill = (Z >= zw) & (Z < d)
            psi = np.where(fill, beta * (Z - zw), psi)
            theta = np.where(Z >= zw, ths, theta)
        psi = np.minimum(psi, beta * Z)
        return psi, theta, h

    def _fringe(self, t: float) -> np.ndarray:
        """Iverson's head with the surface flux ratios q_n/Ks in every cell (ivestp)."""
        pb = self.pb
        Z = self.nodes
        D1 = iverson.diffusivity(pb)
        L = pb.cells("z_max") if pb.base == "finite" else None
        ks = pb.cells("Ks")
        on = (pb.starts < self.offset_end if self.offset else np.zeros(pb.starts.size, bool))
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
    ``water_table_rise`` (True; False: TRIGRS's llus = F, no rise)."""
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
    return Core(problem, np.asarray(z).size - 1, **options)
