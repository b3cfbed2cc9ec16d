"""NumPy + scipy cKDTree peer of the Simulation-1 particle step (paper eqs. 10, 14, 16).

An independent, deliberately plain implementation of the "pure force + integrate" step that the
throughput benchmark (``dem_throughput.py``) times against LAMMPS and the Taichi ``dem`` package,
and that ``tests/test_numpy_peer.py`` uses as a reference for ``dem``:

* pair force, eq. (10): for a pair at distance ``r < L_r`` (eq. 16, ``L_r = sqrt(2)``) the force on
  ``i`` due to ``j`` is ``-k1 (r/D)^-2 r_hat_ij`` if ``r < D`` (repulsive) and ``+k2 (r/D)^-2
  r_hat_ij`` if ``r >= D`` (attractive), ``r_hat_ij`` the unit vector from ``i`` to ``j``;
  ``F_ji = -F_ij``;
* integration, eq. (14) (explicit Euler): ``r(t+dt) = r(t) + v(t) dt``,
  ``v(t+dt) = v(t) + F(r(t))/m dt``;
* neighbours: a Verlet pair list from ``cKDTree.query_pairs(L_r + skin)``, rebuilt when any
  particle has moved more than ``skin/2`` since the last build (then no pair inside ``L_r`` can be
  missing); per step the list is filtered to ``r < L_r``.

No gravity, walls, base, friction, triggering or water: only the interaction force, plus an
optional viscous term ``-gamma v`` (eq. 12) that is off by default.

Run as a script to time it: ``python benchmarks/numpy_peer.py --grid 20 15 10 --steps 200``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time

import numpy as np
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

K1 = 0.006  # Table 1, repulsive coefficient
K2 = 0.002  # Table 1, attractive coefficient
DIAMETER = 1.0  # D of eq. (10)
CUTOFF = math.sqrt(2.0)  # L_r of eq. (16)
M0 = 0.007  # Simulation 1 reference mass


def _check_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r} is out of range: must be a finite number > 0")


def jittered_grid(
    nx: int, ny: int, nz: int, seed: int = 0, jitter: float = 0.1, spacing: float = 1.0,
    m0: float = M0, mass_sigma: float = 0.1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulation-1-like particles (Sec. 3.1): a regular grid of ``spacing`` with normal jitter.

    Fallback initial condition for the benchmark when ``dem.initial.simulation1`` is not
    available. ``jitter`` is the standard deviation of the normal displacement per axis in units
    of ``spacing`` (0.1: "variations in a range of 20%" read as +-2 sigma); masses are
    ``m0 (1 + mass_sigma N(0,1))`` clipped to ``m0 [0.6, 1.4]`` (the paper's "40%" range).
    Returns ``(positions (N,3), radii (N,), masses (N,))``.
    """
    for name, v in (("nx", nx), ("ny", ny), ("nz", nz)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name}={v!r} is out of range: must be an integer >= 1")
    if not (0 <= jitter < 0.5):
        raise ValueError(f"jitter={jitter!r} is out of range: must be in [0, 0.5)")
    _check_positive("spacing", spacing)
    _check_positive("m0", m0)
    rng = np.random.default_rng(seed)
    g = np.stack(
        np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), axis=-1
    ).reshape(-1, 3).astype(np.float64)
    pos = spacing * (g + jitter * rng.standard_normal(g.shape))
    masses = m0 * np.clip(1.0 + mass_sigma * rng.standard_normal(len(pos)), 0.6, 1.4)
    radii = np.full(len(pos), 0.5 * DIAMETER)
    return pos, radii, masses


def eq10_radial_force(
    r: np.ndarray, k1: float = K1, k2: float = K2, diameter: float = DIAMETER,
    cutoff: float = CUTOFF,
) -> np.ndarray:
    """Radial force of eq. (10) in the MD convention ``F(r) = -dU/dr`` (positive = repulsive).

    ``k1 (r/D)^-2`` for ``r < D``, ``-k2 (r/D)^-2`` for ``D <= r < L_r`` (eq. 16), 0 beyond.
    This is the force column of the LAMMPS table.
    """
    r = np.asarray(r, dtype=np.float64)
    inv = (diameter / r) ** 2
    return np.where(r < diameter, k1 * inv, np.where(r < cutoff, -k2 * inv, 0.0))


def eq10_pair_energy(
    r: np.ndarray, k1: float = K1, k2: float = K2, diameter: float = DIAMETER,
    cutoff: float = CUTOFF,
) -> np.ndarray:
    """Pair potential whose negative derivative is eq. (10), continuous, zero at ``L_r``.

    ``U = k2 D^2 (1/L_r - 1/r)`` for ``D <= r < L_r`` and ``U = k1 D^2/r + C`` for ``r < D`` with
    ``C = -(k1 + k2) D + k2 D^2/L_r`` (continuity at ``r = D``; the force jumps there).
    """
    r = np.asarray(r, dtype=np.float64)
    d2 = diameter * diameter
    c = -(k1 + k2) * diameter + k2 * d2 / cutoff
    return np.where(
        r < diameter, k1 * d2 / r + c, np.where(r < cutoff, k2 * d2 * (1.0 / cutoff - 1.0 / r), 0.0)
    )


def pair_forces(
    positions: np.ndarray, i: np.ndarray, j: np.ndarray, k1: float = K1, k2: float = K2,
    diameter: float = DIAMETER, cutoff: float = CUTOFF,
) -> np.ndarray:
    """Total eq.-(10) force on every particle from the candidate pairs ``(i, j)`` (each pair once).

    Pairs with ``r >= cutoff`` (eq. 16) are skipped; ``F_ji = -F_ij`` is applied exactly, so the
    forces sum to zero up to round-off. Returns an ``(N, 3)`` array.
    """
    n = len(positions)
    d = positions[j] - positions[i]  # from i to j
    r2 = np.einsum("ij,ij->i", d, d)
    keep = r2 < cutoff * cutoff
    if not keep.all():
        i, j, d, r2 = i[keep], j[keep], d[keep], r2[keep]
    d2 = diameter * diameter
    # F_ij = coef * r_hat_ij, coef = -k1 (r/D)^-2 (r < D) or +k2 (r/D)^-2 (r >= D)
    coef = np.where(r2 < d2, -k1, k2) * (d2 / r2)
    s = coef / np.sqrt(r2)
    forces = np.empty((n, 3))
    for c in range(3):
        fc = s * d[:, c]
        forces[:, c] = np.bincount(i, fc, minlength=n) - np.bincount(j, fc, minlength=n)
    return forces


def all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every unordered pair ``i < j`` of ``n`` particles (brute force; small ``n`` only)."""
    i, j = np.triu_indices(n, k=1)
    return i.astype(np.intp), j.astype(np.intp)


class NumpyPeer:
    """Euler-integrated (eq. 14) eq.-(10) particle system with a cKDTree Verlet pair list.

    ``skin = 0`` rebuilds the pair list from a fresh ``query_pairs(L_r)`` every step;
    ``brute_force=True`` uses all pairs (O(N^2), an independent check of the list logic).
    """

    def __init__(
        self, positions: np.ndarray, masses: np.ndarray, *, velocities: np.ndarray | None = None,
        dt: float = 1e-3, k1: float = K1, k2: float = K2, diameter: float = DIAMETER,
        cutoff: float = CUTOFF, skin: float = 0.2, gamma: float = 0.0, brute_force: bool = False,
        integrator: str = "euler",
    ) -> None:
        pos = np.array(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions.shape={pos.shape} is out of range: must be (N, 3)")
        m = np.array(masses, dtype=np.float64).reshape(-1)
        if m.shape != (len(pos),) or not np.all(m > 0):
            raise ValueError(f"masses (shape {m.shape}) must be (N,)={len(pos)} values > 0")
        for name, v in (("dt", dt), ("diameter", diameter), ("cutoff", cutoff)):
            _check_positive(name, v)
        if not (skin >= 0):
            raise ValueError(f"skin={skin!r} is out of range: must be >= 0")
        if integrator not in ("euler", "verlet"):
            raise ValueError(f"integrator={integrator!r} is out of range: 'euler' or 'verlet'")
        if not (gamma >= 0):
            raise ValueError(f"gamma={gamma!r} is out of range: must be >= 0")
        self.positions = pos
        self.velocities = (
            np.zeros_like(pos) if velocities is None else np.array(velocities, dtype=np.float64)
        )
        self.masses = m
        self.dt, self.k1, self.k2 = float(dt), float(k1), float(k2)
        self.diameter, self.cutoff, self.skin, self.gamma = (
            float(diameter), float(cutoff), float(skin), float(gamma)
        )
        self.brute_force = bool(brute_force)
        self.integrator = integrator
        self._f: np.ndarray | None = None
        self.time = 0.0
        self.rebuilds = 0
        self._pairs: tuple[np.ndarray, np.ndarray] | None = None
        self._ref: np.ndarray | None = None

    def _pair_list(self) -> tuple[np.ndarray, np.ndarray]:
        if self.brute_force:
            if self._pairs is None:
                self._pairs = all_pairs(len(self.positions))
            return self._pairs
        if self._pairs is not None and self.skin > 0:
            disp = self.positions - self._ref
            if 2.0 * math.sqrt(np.einsum("ij,ij->i", disp, disp).max()) <= self.skin:
                return self._pairs
        p = cKDTree(self.positions).query_pairs(self.cutoff + self.skin, output_type="ndarray")
        self._pairs = (p[:, 0].astype(np.intp), p[:, 1].astype(np.intp))
        self._ref = self.positions.copy()
        self.rebuilds += 1
        return self._pairs

    def forces(self) -> np.ndarray:
        """Eq. (10) interaction force (plus ``-gamma v``, eq. 12, if ``gamma > 0``) at the state."""
        i, j = self._pair_list()
        f = pair_forces(self.positions, i, j, self.k1, self.k2, self.diameter, self.cutoff)
        if self.gamma:
            f -= self.gamma * self.velocities
        return f

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of explicit Euler, eq. (14) (forces at t, then r and v together), or
        of velocity Verlet (``integrator="verlet"``, as LAMMPS ``fix nve``; needs ``gamma = 0``)."""
        if int(n) != n or n < 0:
            raise ValueError(f"n={n!r} is out of range: must be an integer >= 0")
        inv_m = (self.dt / self.masses)[:, None]
        if self.integrator == "verlet":
            if self.gamma:
                raise ValueError(f"gamma={self.gamma!r} is out of range: must be 0 for 'verlet'")
            f = self.forces() if self._f is None else self._f
            for _ in range(int(n)):
                self.velocities += 0.5 * inv_m * f
                self.positions += self.dt * self.velocities
                f = self.forces()
                self.velocities += 0.5 * inv_m * f
                self.time += self.dt
            self._f = f
            return
        for _ in range(int(n)):
            f = self.forces()
            self.positions += self.dt * self.velocities
            self.velocities += inv_m * f
            self.time += self.dt

    def momentum(self) -> np.ndarray:
        """Total linear momentum ``sum m v`` (conserved: eq. 10 obeys ``F_ij = -F_ji``)."""
        return (self.masses[:, None] * self.velocities).sum(axis=0)

    def energy(self) -> float:
        """Kinetic plus eq.-(10) pair energy (``eq10_pair_energy``) of all pairs within ``L_r``."""
        p = cKDTree(self.positions).query_pairs(self.cutoff, output_type="ndarray")
        r = np.linalg.norm(self.positions[p[:, 1]] - self.positions[p[:, 0]], axis=1)
        u = eq10_pair_energy(r, self.k1, self.k2, self.diameter, self.cutoff).sum()
        return float(0.5 * (self.masses * (self.velocities**2).sum(axis=1)).sum() + u)

    def memory_bytes(self) -> int:
        """Bytes held in the state arrays and the current pair list."""
        b = self.positions.nbytes + self.velocities.nbytes + self.masses.nbytes
        if self._pairs is not None:
            b += self._pairs[0].nbytes + self._pairs[1].nbytes
        if self._ref is not None:
            b += self._ref.nbytes
        return int(b)


def time_peer(
    positions: np.ndarray, masses: np.ndarray, steps: int, warmup: int = 2, skin: float = 0.2,
    dt: float = 1e-3,
) -> dict:
    """Time ``steps`` Euler steps of :class:`NumpyPeer` after ``warmup`` untimed ones."""
    peer = NumpyPeer(positions, masses, dt=dt, skin=skin)
    peer.step(warmup)
    t0 = time.perf_counter()
    peer.step(steps)
    wall = time.perf_counter() - t0
    n = len(positions)
    return {
        "engine": "numpy", "n": n, "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
        "particle_steps_per_s": n * steps / wall, "skin": skin, "rebuilds": peer.rebuilds,
        "memory_bytes": peer.memory_bytes(), "positions_final": peer.positions,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, nargs=3, default=[20, 15, 10])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--skin", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the timing record to this file")
    args = ap.parse_args(argv)
    pos, _, m = jittered_grid(*args.grid, seed=args.seed)
    rec = time_peer(pos, m, args.steps, skin=args.skin)
    rec.pop("positions_final")
    print(json.dumps(rec, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
