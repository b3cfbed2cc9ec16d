"""Method ``"skfem"``: scikit-fem P1 finite elements for the transformed fractal eq. (2).

With t* = t^alpha and z* = z^{beta/2}, eq. (2) is d theta/dt* = D(z) d^2 theta/dz*^2 + delta.
Divided by D it is the conservative form (1/D) theta_t* = theta_z*z* + delta/D, whose weak form
on H^1(0, L*) with test functions v is

    int (1/D) theta_t* v dz* + int theta_z* v_z* dz* = int (delta/D) v dz* + [theta_z* v]_0^L*,

i.e. M theta' + K theta = F with the 1/D-weighted mass matrix M, the z*-Laplacian stiffness K
and the load F. Dirichlet data (theta(0) = a t while raining, theta(L) = d + d_rate t) are
eliminated with :func:`skfem.condense`; after the rain the surface node is kept free and the
boundary term vanishes, which is the natural no-flux condition d theta/dz* = 0.

Space: P1 on a ``MeshLine`` whose nodes are ``grid.zstar`` (the returned node values are the
nodal values). 1/D and delta are evaluated at Gauss points, which lie strictly inside the
elements, so a singular ``PowerLaw`` D is never evaluated at z = 0. By default (``lumped=True``)
M is replaced by its row sums: still second order on the uniform mesh, and bounded (it respects
the maximum principle at every extreme of the verification study). ``lumped=False`` keeps the
consistent Galerkin mass matrix, which undershoots below 0 next to an under-resolved front
(measured -0.039 at D = 1e-3, nz = 20; -0.0073 at nz = 10 next to the bottom jump d).

Time: Crank-Nicolson in t*, (M + h/2 K) theta^{n+1} = (M - h/2 K) theta^n + h/2 (F^n + F^{n+1}),
with a Rannacher start: the first ``rannacher`` steps after t = 0 and after the end of the rain
are each replaced by two backward-Euler half steps, (M + h/2 K) x = M theta^n + h/2 F. Both use
the same matrix, which is condensed and LU-factored (``scipy.sparse.linalg.splu``) once per step
size and boundary configuration.

Stepper core (:mod:`hydro.stepper`): ``BATCHED = True``. All columns share the mesh, M, K and
the factored systems, so :class:`Core` steps a (nz+1, ncol) block: one sparse product and one
SuperLU solve with ncol right-hand sides per (half) step. Each column is bit-identical to the
same column stepped alone: SuperLU's multi-right-hand-side solve and scipy's CSR product with a
block give the per-column numbers, and :class:`NoiseColumns` evaluates every column's forcing
with numpy's matrix-vector product exactly as :class:`hydro.Noise` does (a stacked ``matmul``;
one (nq, K) x (K, ncol) GEMM would be ~10 x cheaper but rounds differently). There is no
per-column Python loop. Cost (measured on a shared 2-core machine, nz = 50, the column of
Simulation 1, ``OPENBLAS_NUM_THREADS=1``): 0.03-0.06 ms a step for one column; 300 noisy
columns 0.5-2.3 ms a step batched against 20-34 ms as 300 one-column cores (abm: ~0.8 ms).
The step counter of the Rannacher start, the phase (raining or not), the load at the current
time and the step sizes the cached systems were built with are part of :meth:`Core.state`; the
factorisations are caches, rebuilt on demand.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .grid import to_t
from .problems import FractalProblem, FractionalProblem, Noise

log = logging.getLogger(__name__)

NAME = "skfem"
BATCHED = True  # one Core steps every column as one (nz+1, ncol) block (module docstring)
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
MAX_CACHED_SYSTEMS = 16  # factored (h, boundary set) systems kept; more: all are dropped


def applies(problem: FractalProblem | FractionalProblem) -> str | None:
    """None if this backend solves ``problem`` (the fractal eq. (2)), else the reason why not."""
    if not isinstance(problem, FractalProblem):
        return ("the scikit-fem backend solves the fractal eq. (2) only "
                f"(got {type(problem).__name__})")
    return None


def assemble(problem: FractalProblem, zstar: np.ndarray, intorder: int = 4
             ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    """P1 matrices of the weak form of eq. (2) divided by D, on nodes ``zstar``.

    Returns ``(M, K, P, z_qp)``: the 1/D-weighted mass matrix int (1/D) phi_i phi_j dz*, the
    stiffness int phi_i' phi_j' dz*, the sparse map ``P`` with ``F = P @ delta(z_qp)`` giving the
    load int (delta/D) phi_i dz*, and the physical depths ``z_qp`` of the quadrature points.
    """
    import skfem

    mesh = skfem.MeshLine(np.asarray(zstar, dtype=float))
    return weighted_matrices(problem, skfem.Basis(mesh, skfem.ElementLineP1(),
                                                  intorder=intorder))


def weighted_matrices(problem: FractalProblem, basis
                      ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    """``(M, K, P, z_qp)`` of eq. (2) divided by D on a scikit-fem ``basis`` in z* (P1 here,
    P2 in :mod:`hydro.skfem_p2`): see :func:`assemble`."""
    import skfem

    zs_qp = basis.global_coordinates().value[0]  # (nelems, nqp), strictly inside elements
    z_qp = np.power(zs_qp, 2.0 / problem.beta)
    inv_d = 1.0 / problem.diffusivity(z_qp)

    @skfem.BilinearForm
    def mass(u, v, w):
        return w.inv_d * u * v

    @skfem.BilinearForm
    def stiffness(u, v, w):
        return u.grad[0] * v.grad[0]

    M = mass.assemble(basis, inv_d=inv_d).tocsr()
    K = stiffness.assemble(basis).tocsr()
    # Load map: F_i = sum_{e,q} phi_i(x_eq) (1/D)(x_eq) |J| w_q delta(x_eq).
    nel, nqp = zs_qp.shape
    rows, cols, vals = [], [], []
    qp_index = np.arange(nel * nqp).reshape(nel, nqp)
    for i in range(basis.Nbfun):
        phi = basis.basis[i][0].value  # (nelems, nqp)
        rows.append(np.repeat(basis.element_dofs[i], nqp))
        cols.append(qp_index.ravel())
        vals.append((phi * basis.dx * inv_d).ravel())
    P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(basis.N, nel * nqp))
    return M, K, P, z_qp.ravel()


class NoiseColumns:
    """delta(z_q, t) of several columns at fixed physical depths ``z``: an (nq, ncol) array.

    Column i is bit-identical to ``noises[i](z, t, L)``: the same sine matrix, amplitudes and
    numpy matrix-vector product (one stacked ``matmul``, a GEMV per column inside numpy).
    Columns of amplitude 0 are zero; columns may have different numbers of modes.
    """

    def __init__(self, noises: list[Noise], z: np.ndarray, L: float):
        z = np.asarray(z, dtype=float)
        self.shape = (z.size, len(noises))
        groups: dict[int, list[int]] = {}
        for i, n in enumerate(noises):
            if n.amplitude != 0:
                groups.setdefault(n.modes, []).append(i)
        self._groups = []
        for modes, idx in groups.items():
            k = np.arange(1, modes + 1)
            sin = np.sin(np.pi * np.multiply.outer(z / L, k))  # as Noise.__call__ builds it
            coeffs = [noises[i].coefficients() for i in idx]
            # Noise.__call__: amplitude * sqrt(2/K) * c * cos(2 pi f t + phi), left to right
            scale = np.stack([noises[i].amplitude * math.sqrt(2.0 / modes) * c
                              for i, (c, _, _) in zip(idx, coeffs, strict=True)])
            omega = np.stack([2 * np.pi * f for _, f, _ in coeffs])
            phase = np.stack([phi for _, _, phi in coeffs])
            self._groups.append((np.array(idx), sin, scale, omega, phase))

    def __call__(self, t: float) -> np.ndarray:
        """delta at the depths for every column at physical time ``t``, shape (nq, ncol)."""
        out = np.zeros(self.shape)
        for idx, sin, scale, omega, phase in self._groups:
            amp = scale * np.cos(omega * t + phase)  # (ncol_g, K)
            out[:, idx] = np.matmul(sin, amp[:, :, None])[:, :, 0].T
        return out


def _check_options(rannacher: object, lumped: object, options: dict) -> None:
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the skfem backend accepts "
                         "only rannacher= and lumped=")
    if isinstance(rannacher, bool) or not isinstance(rannacher, (int, np.integer)) \
            or rannacher < 0:
        raise ValueError(f"rannacher={rannacher!r} is invalid: rannacher must be an "
                         "integer >= 0")
    if not isinstance(lumped, (bool, np.bool_)):
        raise ValueError(f"lumped={lumped!r} is invalid: lumped must be True or False")


def check_noises(noises: object) -> list[Noise] | None:
    """``noises`` as a list of :class:`hydro.Noise` (one per base column) or None; ValueError."""
    if noises is None:
        return None
    if not isinstance(noises, (list, tuple)) or len(noises) == 0 or \
            not all(isinstance(n, Noise) for n in noises):
        raise ValueError(f"noises={noises!r} is invalid: noises must be None or a non-empty "
                         "list of hydro.Noise (one per base column)")
    return list(noises)


class FEData:
    """The data of eq. (2) as an FE core needs them (P1 here, P2 in :mod:`hydro.skfem_p2`): the
    noise load and the Dirichlet values; the core holds ``pb``, ``P``, ``_noise``, ``nn``,
    ``ncol``."""

    def _load(self, tstar: float) -> np.ndarray:
        """The load int (delta/D) phi_i dz* of every column at t*, (dofs, ncol)."""
        if self._noise is None:
            return np.zeros((self.nn, self.ncol))
        return self.P @ self._noise(float(to_t(self.pb, tstar)))

    def _boundary(self, tstar: float, raining: bool) -> np.ndarray:
        """(surface, bottom) while it rains, (bottom,) after: theta at the Dirichlet dofs."""
        t = float(to_t(self.pb, tstar))
        return np.array([self.pb.surface(t), self.pb.bottom(t)] if raining
                        else [self.pb.bottom(t)])


class Core(FEData):
    """The scikit-fem stepping core of eq. (2) for ``ncol`` base columns (:mod:`hydro.stepper`).

    ``theta`` (nz+1, ncol) nodal values, ``tstar`` the current t*. :meth:`step` is one step of
    Crank-Nicolson in t*, or two backward-Euler half steps during the first ``rannacher`` steps
    after t = 0 and after the end of the rain (``since_restart`` counts them; the surface node
    is released at the first step ending after the rain).
    """

    def __init__(self, problem: FractalProblem, zstar: np.ndarray,
                 noises: list[Noise] | None = None, rannacher: int = 2, lumped: bool = True):
        self.pb = problem
        self.rannacher = int(rannacher)
        self.lumped = bool(lumped)
        M, K, P, z_qp = assemble(problem, np.asarray(zstar, dtype=float))
        if lumped:
            M = sp.diags(np.asarray(M.sum(axis=1)).ravel()).tocsr()
        self.M, self.K, self.P = M, K, P
        self.nn = M.shape[0]
        self.ncol = len(noises) if noises else 1
        self._noise = NoiseColumns(noises, z_qp, problem.L) if noises else None
        self.ts_rain = problem.rain_duration**problem.alpha \
            if math.isfinite(problem.rain_duration) else math.inf
        self._systems: dict = {}
        self.reset()

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: theta = 0 inside, the Dirichlet data on both ends."""
        self.theta = np.zeros((self.nn, self.ncol))
        self.theta[0], self.theta[-1] = self.pb.surface(0.0), self.pb.bottom(0.0)
        self.tstar = 0.0
        self.raining = True
        self.since_restart = 0
        self.f_old = self._load(0.0)
        self.n_be = self.n_cn = 0
        self._built: dict[tuple, float] = {}  # system key -> the step size it was built with
        self._systems.clear()

    def state(self) -> dict[str, Any]:
        """theta, t*, phase, Rannacher counter, current load, step counts and cached step sizes."""
        keys = list(self._built)
        return {"theta": self.theta.copy(), "tstar": self.tstar, "raining": self.raining,
                "since_restart": self.since_restart, "f_old": self.f_old.copy(),
                "be_half_steps": self.n_be, "cn_steps": self.n_cn,
                "cache_h": np.array([self._built[k] for k in keys], dtype=float),
                "cache_raining": np.array([len(k[1]) == 2 for k in keys], dtype=bool)}

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state` of a core built with the same arguments (ValueError)."""
        shape = (self.nn, self.ncol)
        theta = np.array(s["theta"], dtype=float)
        f_old = np.array(s["f_old"], dtype=float)
        if theta.shape != shape or f_old.shape != shape:
            raise ValueError(f"state theta shape={theta.shape} / f_old shape={f_old.shape} is "
                             f"invalid: expected {shape}")
        cache_h = np.array(s["cache_h"], dtype=float).reshape(-1)
        cache_raining = np.array(s["cache_raining"], dtype=bool).reshape(-1)
        if cache_h.shape != cache_raining.shape:
            raise ValueError("state cache_h / cache_raining are invalid: lengths differ")
        self.theta, self.f_old = theta, f_old
        self.tstar = float(s["tstar"])
        self.raining = bool(s["raining"])
        self.since_restart = int(s["since_restart"])
        self.n_be, self.n_cn = int(s["be_half_steps"]), int(s["cn_steps"])
        self._systems.clear()
        self._built = {self._key(float(h), bool(r)): float(h)
                       for h, r in zip(cache_h, cache_raining, strict=True)}

    def stats(self) -> dict[str, Any]:
        """The scheme, the space discretisation and the step / factorisation counts."""
        return {"scheme": "Crank-Nicolson in t*, Rannacher BE start",
                "space": "P1 FE on MeshLine(grid.zstar)" + (", lumped mass" if self.lumped
                                                           else ""),
                "be_half_steps": self.n_be, "cn_steps": self.n_cn,
                "factorizations": len(self._built)}

    # --- data --------------------------------------------------------------------------------
    def _key(self, h: float, raining: bool) -> tuple:
        return (round(h, 14), (0, self.nn - 1) if raining else (self.nn - 1,))

    def _system(self, h: float, raining: bool):
        """(LU of the condensed M + h/2 K, free dofs, Dirichlet dofs, A_ID, M - h/2 K).

        Built with the first step size seen for its key (kept in the state, so a restored core
        rebuilds the same factors); past MAX_CACHED_SYSTEMS keys all are dropped.
        """
        key = self._key(h, raining)
        sys_ = self._systems.get(key)
        if sys_ is None:
            import skfem

            if key not in self._built:
                if len(self._built) >= MAX_CACHED_SYSTEMS:
                    self._built.clear()
                    self._systems.clear()
                self._built[key] = h
            hb = self._built[key]
            A = (self.M + 0.5 * hb * self.K).tocsr()
            D = np.array(key[1], dtype=int)
            AII, _, _, I = skfem.condense(A, np.zeros(A.shape[0]), D=D)
            AID = A[I][:, D].tocsr()
            B = (self.M - 0.5 * hb * self.K).tocsr()
            sys_ = (splu(AII.tocsc()), I, D, AID, B)
            self._systems[key] = sys_
            log.debug("skfem: factored system h=%g dirichlet=%s", hb, key[1])
        return sys_

    # --- one step ----------------------------------------------------------------------------
    def step(self, t1s: float) -> None:
        """Advance every column from ``tstar`` to ``t1s`` (t* units) in one step."""
        t0, t1 = self.tstar, float(t1s)
        h = t1 - t0
        step_raining = t1 <= self.ts_rain * (1 + 1e-12)
        if self.raining and not step_raining:
            self.raining = False
            self.since_restart = 0
            log.debug("skfem: rain ended at t*=%g, surface node released (no-flux)", t0)
        raining = self.raining
        lu, I, D, AID, B = self._system(h, raining)
        theta = self.theta
        if self.since_restart < self.rannacher:
            # two backward-Euler half steps: (M + h/2 K) x = M theta + h/2 F(end)
            for tend in (t0 + 0.5 * h, t1):
                f = self._load(tend)
                xd = self._boundary(tend, raining)
                b = self.M @ theta + 0.5 * h * f
                theta = theta.copy()
                theta[I] = lu.solve(b[I] - (AID @ xd)[:, None])
                theta[D] = xd[:, None]
            self.n_be += 2
        else:
            f = self._load(t1)
            xd = self._boundary(t1, raining)
            b = B @ theta + 0.5 * h * (self.f_old + f)
            theta = theta.copy()
            theta[I] = lu.solve(b[I] - (AID @ xd)[:, None])
            theta[D] = xd[:, None]
            self.n_cn += 1
        self.theta = self.pb.clip(theta)  # saturation bounds (problems.Soil), if any
        self.f_old = f
        self.since_restart += 1
        self.tstar = t1


def make_core(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              rannacher: int = 2, lumped: bool = True, **options) -> Core:
    """The stepper core of eq. (2) (see :mod:`hydro.stepper`) with P1 elements and CN.

    Implements the weak form of (1/D) d theta/dt* = d^2 theta/dz*^2 + delta/D (eq. 2 after
    t* = t^alpha, z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface
    afterwards, theta(L, t) = d + d_rate t, theta(z, 0) = 0 (eq. 3 data), on the nodes
    ``zstar`` (``z`` and ``dt``, ``t_end`` are not needed). ``noises``: one
    :class:`hydro.Noise` per base column, used as given, or None (one unforced column).
    ``rannacher`` (int >= 0): steps done as two backward-Euler half steps at the start and
    after the rain; ``lumped``: row-sum lumped mass matrix (default, bounded) or the consistent
    one. Raises ValueError naming an invalid option or problem.
    """
    _check_options(rannacher, lumped, options)
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    return Core(problem, zstar, check_noises(noises), rannacher=rannacher, lumped=lumped)
