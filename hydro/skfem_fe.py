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
"""

from __future__ import annotations

import logging
import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .grid import Grid, Recorder, to_t
from .problems import FractalProblem, FractionalProblem

log = logging.getLogger(__name__)

NAME = "skfem"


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
    basis = skfem.Basis(mesh, skfem.ElementLineP1(), intorder=intorder)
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


class _Stepper:
    """Condensed, factored systems (M + h/2 K) per (h, Dirichlet set), built on demand."""

    def __init__(self, M, K):
        self.M, self.K = M, K
        self._cache: dict = {}

    def system(self, h: float, dirichlet: tuple[int, ...]):
        key = (round(h, 14), dirichlet)
        if key not in self._cache:
            import skfem

            A = (self.M + 0.5 * h * self.K).tocsr()
            D = np.array(dirichlet, dtype=int)
            AII, _, _, I = skfem.condense(A, np.zeros(A.shape[0]), D=D)
            AID = A[I][:, D].tocsr()
            B = (self.M - 0.5 * h * self.K).tocsr()
            self._cache[key] = (splu(AII.tocsc()), I, D, AID, B)
            log.debug("skfem: factored system h=%g dirichlet=%s", h, dirichlet)
        return self._cache[key]


def run(problem: FractalProblem, grid: Grid, rannacher: int = 2, lumped: bool = True,
        **options) -> tuple[np.ndarray, dict]:
    """Solve eq. (2) in (t*, z*) with P1 finite elements and Crank-Nicolson (Rannacher start).

    Implements the weak form of (1/D) d theta/dt* = d^2 theta/dz*^2 + delta/D (eq. 2 after
    t* = t^alpha, z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface
    afterwards, theta(L, t) = d + d_rate t, theta(z, 0) = 0 (eq. 3 data). ``rannacher``
    (int >= 0): steps done as two backward-Euler half steps at the start and after the rain;
    ``lumped``: row-sum lumped mass matrix (default, bounded) or the consistent one. Returns
    theta at ``grid.t_eval`` on the nodes ``grid.z`` and a stats dict.
    """
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the skfem backend accepts "
                         "only rannacher= and lumped=")
    if isinstance(rannacher, bool) or not isinstance(rannacher, (int, np.integer)) \
            or rannacher < 0:
        raise ValueError(f"rannacher={rannacher!r} is invalid: rannacher must be an "
                         "integer >= 0")
    if not isinstance(lumped, (bool, np.bool_)):
        raise ValueError(f"lumped={lumped!r} is invalid: lumped must be True or False")
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")

    M, K, P, z_qp = assemble(problem, grid.zstar)
    if lumped:
        M = sp.diags(np.asarray(M.sum(axis=1)).ravel()).tocsr()
    stepper = _Stepper(M, K)
    nn = grid.nz + 1
    noise = None if problem.deterministic else problem.noise

    def load(tstar: float) -> np.ndarray:
        if noise is None:
            return np.zeros(nn)
        return P @ noise(z_qp, float(to_t(problem, tstar)), problem.L)

    def boundary(tstar: float, raining: bool) -> np.ndarray:
        t = float(to_t(problem, tstar))
        return np.array([problem.surface(t), problem.bottom(t)] if raining
                        else [problem.bottom(t)])

    ts = grid.tstar
    ts_rain = problem.rain_duration**problem.alpha if math.isfinite(problem.rain_duration) \
        else math.inf
    theta = np.zeros(nn)
    theta[0], theta[-1] = problem.surface(0.0), problem.bottom(0.0)
    rec = Recorder(problem, grid)
    rec.push(ts[0], theta)
    raining = True
    since_restart = 0
    n_be = n_cn = 0
    f_old = load(ts[0])
    for n in range(ts.size - 1):
        if rec.done:
            break
        t0, t1 = float(ts[n]), float(ts[n + 1])
        h = t1 - t0
        step_raining = t1 <= ts_rain * (1 + 1e-12)
        if raining and not step_raining:
            raining = False
            since_restart = 0
            log.debug("skfem: rain ended at t*=%g, surface node released (no-flux)", t0)
        dirichlet = (0, nn - 1) if raining else (nn - 1,)
        lu, I, D, AID, B = stepper.system(h, dirichlet)
        if since_restart < rannacher:
            # two backward-Euler half steps: (M + h/2 K) x = M theta + h/2 F(end)
            for tend in (t0 + 0.5 * h, t1):
                f = load(tend)
                xd = boundary(tend, raining)
                b = M @ theta + 0.5 * h * f
                theta = theta.copy()
                theta[I] = lu.solve(b[I] - AID @ xd)
                theta[D] = xd
            n_be += 2
        else:
            f = load(t1)
            xd = boundary(t1, raining)
            b = B @ theta + 0.5 * h * (f_old + f)
            theta = theta.copy()
            theta[I] = lu.solve(b[I] - AID @ xd)
            theta[D] = xd
            n_cn += 1
        f_old = f
        since_restart += 1
        rec.push(t1, theta)
    stats = {"scheme": "Crank-Nicolson in t*, Rannacher BE start",
             "space": "P1 FE on MeshLine(grid.zstar)" + (", lumped mass" if lumped else ""),
             "be_half_steps": n_be, "cn_steps": n_cn, "factorizations": len(stepper._cache)}
    return rec.out, stats
