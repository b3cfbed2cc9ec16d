"""Method ``"skfem-p2"``: quadratic (P2) finite elements and BDF2 for the fractal eq. (2).

Why this backend exists: with its lumped default the P1 backend ``"skfem"`` *is* the ABM's
central-difference operator (the row-sum lumped P1 mass on a uniform mesh is h times the
identity and the P1 stiffness is the three-point Laplacian), and both use Crank-Nicolson (the
ABM's AM2 corrector solved exactly) with the same Rannacher start, so for constant D the two
agree to round-off and the "cross-check" checks nothing. This backend shares no algebra with
either, in space or in time:

* space: P2 Lagrange elements (``skfem.ElementLineP2``) on ``MeshLine(zstar)``: one element per
  cell of the shared grid, so the element vertices are the output nodes and every cell carries
  one more (midpoint) unknown, 2 nz + 1 in all; any nz >= 2 works. The mass matrix is the
  *consistent* 1/D-weighted Galerkin mass (a lumped P2 mass has no useful meaning here), the
  stiffness the z*-Laplacian, the load int (delta/D) phi_i dz*, all with 4-point Gauss
  quadrature (``intorder=6``) strictly inside the elements, so a singular ``PowerLaw`` D is
  never evaluated at z = 0. The weak form is that of ``hydro.skfem_fe`` (eq. (2) divided by D,
  natural no-flux surface after the rain). For constant D the error at the vertices of the
  semi-discrete Galerkin solution is O(h*^4) (nodal superconvergence of P2), not O(h*^2).
* time: variable-step BDF2 in t*, ``(c0 M + h K) u^{n+1} = M (c1 u^n - c2 u^{n-1}) + h F^{n+1}``
  with w = h_n / h_{n-1}, c0 = (1 + 2w)/(1 + w), c1 = 1 + w, c2 = w^2/(1 + w): A-stable and
  L-stable (the modes excited by the switch of the surface to no-flux are damped, not kept
  as Crank-Nicolson keeps them), second order, with an error constant of its own. Damped
  start: the first ``start`` steps after t = 0 and after the end of the rain (and any step
  more than ``OMEGA_MAX`` times longer than the previous, where variable-step BDF2 loses
  zero-stability) are each done as two backward-Euler half steps (``start = 2`` by default:
  with one, the first BDF2 step after the rain end overshoots by 4 % at r = D dt*/h*^2 >> 1).
* boundary data as every backend (:mod:`hydro.problems`): theta(0, t) = a t while raining,
  theta(L, t) = d + d_rate t (Dirichlet dofs eliminated with :func:`skfem.condense`), no-flux
  surface after the rain (the surface vertex becomes free; the boundary term vanishes).

What it does not keep: the discrete maximum principle. The P2 stiffness has positive
vertex-vertex couplings and the consistent mass is not diagonal, so neither matrix is an
M-matrix and BDF2's negative weight on u^{n-1} adds to it: next to a front thinner than a cell
(sqrt(D t*) < h*) the vertex values undershoot below 0 (measured, tests/test_skfem_p2.py and
tests/test_verification.py::test_extremes: -9.8e-5 for the rain front at D = 1e-3, nz = 20,
a = 1; -0.018 next to a bottom jump d = 0.5 at t = 0, where abm and lumped P1 stay >= 0).
Where the front is resolved it stays in [0, theta_max] (every other extreme of the study,
the rain stopping included) and converges fast.
So this is the *verification* cross-check (``rainslide verify``), not a coupled-run default:
use ``"abm"`` there.

Stepper core (:mod:`hydro.stepper`): ``BATCHED = True``; all columns share the mesh, the
matrices and the factored systems; one Core steps a (2 nz + 1, ncol) block with one SuperLU
solve of ncol right-hand sides per (half) step. ``theta`` is the (nz+1, ncol) vertex block (a
view). :meth:`Core.state` holds both time levels, the previous step, the phase, the start
counter, the counters and the (h, w) each cached system was built with (factorisations are
caches, rebuilt on demand from those numbers, so a restored core continues bit-identically).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .problems import FractalProblem, FractionalProblem, Noise
from .skfem_fe import FEData, check_noises, weighted_matrices

log = logging.getLogger(__name__)

NAME = "skfem-p2"
BATCHED = True  # one Core steps every column as one block (module docstring)
EXACT = False  # stepping error: the driver steps on its lattice
FLUX_SURFACE = False  # no flux surface (surface_condition="flux")
MAX_CACHED_SYSTEMS = 16  # factored (h, w, boundary set) systems kept; more: all are dropped
OMEGA_MAX = 2.0  # variable-step BDF2 is zero-stable for w < 1 + sqrt(2); longer: restart
INTORDER = 6  # Gauss rule exact for degree 7 (4 points per element)


def applies(problem: FractalProblem | FractionalProblem) -> str | None:
    """None if this backend solves ``problem`` (the fractal eq. (2)), else the reason why not."""
    if not isinstance(problem, FractalProblem):
        return ("the P2 scikit-fem backend solves the fractal eq. (2) only "
                f"(got {type(problem).__name__})")
    return None


def assemble(problem: FractalProblem, zstar: np.ndarray
             ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    """P2 matrices of eq. (2) divided by D on the cells of ``zstar``, vertex dofs first.

    Returns ``(M, K, P, z_qp)``: the consistent mass int (1/D) phi_i phi_j dz*, the stiffness
    int phi_i' phi_j' dz*, the map ``P`` with load ``F = P @ delta(z_qp)`` (int (delta/D) phi_i
    dz*) and the physical depths ``z_qp`` of the quadrature points. Dofs 0..nz are the vertices
    ``zstar`` in order, dofs nz+1..2nz the cell midpoints.
    """
    import skfem

    zstar = np.asarray(zstar, dtype=float)
    basis = skfem.Basis(skfem.MeshLine(zstar), skfem.ElementLineP2(), intorder=INTORDER)
    M, K, P, z_qp = weighted_matrices(problem, basis)
    # vertices first, in the order of zstar (skfem numbers them so; made explicit here)
    perm = np.concatenate([basis.nodal_dofs[0], basis.interior_dofs[0]])
    if not np.allclose(basis.doflocs[0, basis.nodal_dofs[0]], zstar, rtol=0, atol=1e-12):
        raise RuntimeError("skfem numbered the P2 vertex dofs out of the order of zstar")
    M, K, P = M[perm][:, perm].tocsr(), K[perm][:, perm].tocsr(), P[perm].tocsr()
    return M, K, P, z_qp


class NoisePoints:
    """delta(z_q, t) of every column at fixed physical depths ``z``: an (nq, ncol) array.

    Column i is ``noises[i](z, t, L)`` (:class:`hydro.Noise` itself, one call per forced
    column; columns of amplitude 0 are zero).
    """

    def __init__(self, noises: list[Noise], z: np.ndarray, L: float):
        self.noises = list(noises)
        self.z = np.asarray(z, dtype=float)
        self.L = float(L)

    def __call__(self, t: float) -> np.ndarray:
        """delta at the depths for every column at physical time ``t``, shape (nq, ncol)."""
        out = np.zeros((self.z.size, len(self.noises)))
        for i, n in enumerate(self.noises):
            if n.amplitude != 0:
                out[:, i] = n(self.z, t, self.L)
        return out


def _check_options(start: object, options: dict) -> None:
    if options:
        raise ValueError(f"options={sorted(options)!r} are invalid: the skfem-p2 backend "
                         "accepts only start=")
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 1:
        raise ValueError(f"start={start!r} is invalid: start must be an integer >= 1 (steps "
                         "done as two backward-Euler half steps after t = 0 and the rain end)")


class Core(FEData):
    """The P2/BDF2 stepping core of eq. (2) for ``ncol`` base columns (:mod:`hydro.stepper`).

    ``u`` (2 nz + 1, ncol) all dofs, ``theta`` the (nz+1, ncol) vertex values (a view of
    ``u``), ``tstar`` the current t*. :meth:`step` is one variable-step BDF2 step, or two
    backward-Euler half steps during the first ``start`` steps after t = 0 and after the end
    of the rain and after a step ratio above ``OMEGA_MAX``.
    """

    def __init__(self, problem: FractalProblem, zstar: np.ndarray,
                 noises: list[Noise] | None = None, start: int = 2):
        self.pb = problem
        self.start = int(start)
        zstar = np.asarray(zstar, dtype=float)
        self.nv = zstar.size
        self.M, self.K, self.P, z_qp = assemble(problem, zstar)
        self.nn = self.M.shape[0]
        self.ncol = len(noises) if noises else 1
        self._noise = NoisePoints(noises, z_qp, problem.L) if noises else None
        self.ts_rain = problem.rain_duration**problem.alpha \
            if math.isfinite(problem.rain_duration) else math.inf
        self._systems: dict = {}
        self.reset()

    @property
    def theta(self) -> np.ndarray:
        """(nz+1, ncol) the vertex values: theta on the nodes ``zstar``."""
        return self.u[:self.nv]

    # --- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: theta = 0 inside, the Dirichlet data on both ends."""
        self.u = np.zeros((self.nn, self.ncol))
        self.u[0], self.u[self.nv - 1] = self.pb.surface(0.0), self.pb.bottom(0.0)
        self.u_prev = self.u.copy()
        self.h_prev = 0.0
        self.tstar = 0.0
        self.raining = True
        self.since_restart = 0
        self.n_be = self.n_bdf2 = 0
        self._built: dict[tuple, tuple[float, float]] = {}  # key -> (h, w) it was built with
        self._systems.clear()

    def state(self) -> dict[str, Any]:
        """Both time levels, t*, previous step, phase, start counter, counts, cached (h, w)."""
        keys = list(self._built)
        return {"u": self.u.copy(), "u_prev": self.u_prev.copy(), "h_prev": self.h_prev,
                "tstar": self.tstar, "raining": self.raining,
                "since_restart": self.since_restart, "be_half_steps": self.n_be,
                "bdf2_steps": self.n_bdf2,
                "cache_h": np.array([self._built[k][0] for k in keys], dtype=float),
                "cache_w": np.array([self._built[k][1] for k in keys], dtype=float),
                "cache_raining": np.array([k[2] for k in keys], dtype=bool)}

    def load_state(self, s: dict) -> None:
        """Restore a :meth:`state` of a core built with the same arguments (ValueError)."""
        shape = (self.nn, self.ncol)
        u = np.array(s["u"], dtype=float)
        u_prev = np.array(s["u_prev"], dtype=float)
        if u.shape != shape or u_prev.shape != shape:
            raise ValueError(f"state u shape={u.shape} / u_prev shape={u_prev.shape} is "
                             f"invalid: expected {shape}")
        ch = np.array(s["cache_h"], dtype=float).reshape(-1)
        cw = np.array(s["cache_w"], dtype=float).reshape(-1)
        cr = np.array(s["cache_raining"], dtype=bool).reshape(-1)
        if not ch.shape == cw.shape == cr.shape:
            raise ValueError("state cache_h / cache_w / cache_raining are invalid: lengths "
                             "differ")
        self.u, self.u_prev = u, u_prev
        self.h_prev = float(s["h_prev"])
        self.tstar = float(s["tstar"])
        self.raining = bool(s["raining"])
        self.since_restart = int(s["since_restart"])
        self.n_be, self.n_bdf2 = int(s["be_half_steps"]), int(s["bdf2_steps"])
        self._systems.clear()
        self._built = {self._key(float(h), float(w), bool(r)): (float(h), float(w))
                       for h, w, r in zip(ch, cw, cr, strict=True)}

    def stats(self) -> dict[str, Any]:
        """The scheme, the space discretisation and the step / factorisation counts."""
        return {"scheme": "variable-step BDF2 in t*, backward-Euler half-step start",
                "space": "P2 FE on MeshLine(grid.zstar), consistent mass",
                "dofs": self.nn, "be_half_steps": self.n_be, "bdf2_steps": self.n_bdf2,
                "factorizations": len(self._built)}

    # --- data --------------------------------------------------------------------------------
    def _key(self, h: float, w: float, raining: bool) -> tuple:
        return (round(h, 14), round(w, 12), bool(raining))

    def _system(self, h: float, w: float, raining: bool):
        """(LU of the condensed c0 M + h K, free dofs, Dirichlet dofs, A_ID, h, w) for a BDF2
        step of ratio w (w = 0: a backward-Euler step of size h, c0 = 1).

        Built with the first (h, w) seen for its key (kept in the state, so a restored core
        rebuilds the same factors); past MAX_CACHED_SYSTEMS keys all are dropped.
        """
        key = self._key(h, w, raining)
        sys_ = self._systems.get(key)
        if sys_ is None:
            import skfem

            if key not in self._built:
                if len(self._built) >= MAX_CACHED_SYSTEMS:
                    self._built.clear()
                    self._systems.clear()
                self._built[key] = (h, w)
            hb, wb = self._built[key]
            c0 = (1.0 + 2.0 * wb) / (1.0 + wb)
            A = (c0 * self.M + hb * self.K).tocsr()
            D = np.array([0, self.nv - 1] if raining else [self.nv - 1], dtype=int)
            AII, _, _, I = skfem.condense(A, np.zeros(A.shape[0]), D=D)
            AID = A[I][:, D].tocsr()
            sys_ = (splu(AII.tocsc()), I, D, AID, hb, wb)
            self._systems[key] = sys_
            log.debug("skfem-p2: factored system h=%g w=%g raining=%s", hb, wb, raining)
        return sys_

    def _solve(self, sys_, b: np.ndarray, xd: np.ndarray) -> np.ndarray:
        lu, I, D, AID, _, _ = sys_
        u = np.empty_like(b)
        u[I] = lu.solve(b[I] - (AID @ xd)[:, None])
        u[D] = xd[:, None]
        return u

    # --- one step ----------------------------------------------------------------------------
    def step(self, t1s: float) -> None:
        """Advance every column from ``tstar`` to ``t1s`` (t* units) in one step."""
        t0, t1 = self.tstar, float(t1s)
        h = t1 - t0
        step_raining = t1 <= self.ts_rain * (1 + 1e-12)
        if self.raining and not step_raining:
            self.raining = False
            self.since_restart = 0
            log.debug("skfem-p2: rain ended at t*=%g, surface vertex released (no-flux)", t0)
        raining = self.raining
        u = self.u
        w = h / self.h_prev if self.h_prev > 0 else math.inf
        if self.since_restart < self.start or w > OMEGA_MAX:
            # two backward-Euler half steps: (M + h/2 K) x = M u + h/2 F(end)
            sys_ = self._system(0.5 * h, 0.0, raining)
            hb = sys_[4]
            for tend in (t0 + 0.5 * h, t1):
                b = self.M @ u + hb * self._load(tend)
                u = self._solve(sys_, b, self._boundary(tend, raining))
            self.n_be += 2
        else:
            sys_ = self._system(h, w, raining)
            hb, wb = sys_[4], sys_[5]
            c1, c2 = 1.0 + wb, wb * wb / (1.0 + wb)
            b = self.M @ (c1 * u - c2 * self.u_prev) + hb * self._load(t1)
            u = self._solve(sys_, b, self._boundary(t1, raining))
            self.n_bdf2 += 1
        self.u_prev = self.u
        self.u = self.pb.clip(u)  # saturation bounds (problems.Soil), if any
        self.h_prev = h
        self.since_restart += 1
        self.tstar = t1


def make_core(problem: FractalProblem, zstar: np.ndarray, z: np.ndarray,
              noises: list[Noise] | None, *, dt: float, t_end: float | None = None,
              start: int = 2, **options) -> Core:
    """The stepper core of eq. (2) (see :mod:`hydro.stepper`) with P2 elements and BDF2.

    Weak form of (1/D) d theta/dt* = d^2 theta/dz*^2 + delta/D (eq. 2 after t* = t^alpha,
    z* = z^{beta/2}) with theta(0, t) = a t while raining, no-flux surface afterwards,
    theta(L, t) = d + d_rate t, theta(z, 0) = 0, on one P2 element per cell of ``zstar``
    (``z``, ``dt`` and ``t_end`` are not needed). ``noises``: one :class:`hydro.Noise` per base
    column, used as given, or None (one unforced column). ``start`` (int >= 1): steps done as
    two backward-Euler half steps after t = 0 and after the rain. Raises ValueError naming an
    invalid option or problem.
    """
    _check_options(start, options)
    why = applies(problem)
    if why is not None:
        raise ValueError(f"problem={problem!r} is invalid: {why}")
    return Core(problem, zstar, check_noises(noises), start=start)
