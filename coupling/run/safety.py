"""Factor of safety per column and depth: the particle model's own Mohr-Coulomb criterion.

For a particle at rest at depth z in a column, loaded only by gravity and water (no pair
forces), eq. (9) compares the in-plane driving force with the resistance of eqs. (7)-(8):

    FS(z, t) = (F_s + C') / |F_driving|,
    F_s = max(M g cos(phi) - p, 0) tan(phi'),   C' = c_k exp(-k_c theta),
    p = k_p theta m g z,   M = m (1 + theta),   |F_driving| = M g sin(phi),
    c_k = c_k0 (1 + 0.05 rn1) (1 + grad z),

with theta(z, t) the column's water content (k-scaled, eq. 8), m the column's mean dry particle
mass and rn1 its particles' mean cohesion variation (Section 3). FS < 1 is the failure of
eq. (9) for such a particle (``dem.forces.mohr_coulomb_threshold`` is the same resistance the
step kernel uses). It is the TRIGRS-style factor of safety of the paper's particle law, not of
an infinite slope: the particle's own cohesion, not a soil's per unit area. The time at which a
column first drops below 1 (at any depth) is what a user compares with the particles' first
trigger times (docs/model.md).
"""

from __future__ import annotations

import math

import numpy as np


def factor_of_safety(theta: np.ndarray, depth: np.ndarray, config, mass: np.ndarray,
                     rn1: np.ndarray, slope: np.ndarray | None = None) -> np.ndarray:
    """FS of eqs. (7)-(9) for a particle at rest (gravity and water only).

    ``theta`` (..., ncol, nz+1) k-scaled water content, ``depth`` (nz+1,) the column nodes,
    ``config`` a ``dem.DEMConfig``, ``mass`` and ``rn1`` (ncol,) per column, ``slope`` (ncol,)
    each column's own slope angle in radians (a terrain; None: the plane's). Returns an array
    of ``theta``'s shape; inf where nothing drives (a flat slope or no gravity).
    """
    from dem import forces

    theta = np.asarray(theta, dtype=float)
    z = np.broadcast_to(np.asarray(depth, dtype=float), theta.shape)
    m = np.broadcast_to(np.asarray(mass, dtype=float)[:, None], theta.shape)
    c_k = forces.cohesion_coefficient(np.asarray(rn1, dtype=float)[:, None],
                                      np.asarray(depth, dtype=float)[None, :], config)
    c_k = np.broadcast_to(c_k, theta.shape)
    if slope is None:
        cos, sin = None, math.sin(config.slope)
    else:
        a = np.asarray(slope, dtype=float)[:, None]
        cos, sin = np.cos(a), np.sin(a)
    resist = forces.mohr_coulomb_threshold(m, theta, z, c_k, config, cos_slope=cos)
    drive = forces.wet_mass(m, theta, config) * config.g * sin \
        if config.gravity else np.zeros(theta.shape)
    with np.errstate(divide="ignore"):
        return np.where(drive > 0, resist / np.where(drive > 0, drive, 1.0), np.inf)


def first_below_one(fs: np.ndarray, t: np.ndarray, depth: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the first time FS < 1 anywhere in the column and the depth where it is
    smallest then (NaN for a column that never fails). ``fs`` is (nt, ncol, nz+1)."""
    fs = np.asarray(fs, dtype=float)
    low = fs.min(axis=2)  # (nt, ncol)
    fails = low < 1.0
    any_fail = fails.any(axis=0)
    first = np.argmax(fails, axis=0)
    ncol = fs.shape[1]
    t_fail = np.where(any_fail, np.asarray(t, dtype=float)[first], np.nan)
    z_at = np.asarray(depth, dtype=float)[np.argmin(fs[first, np.arange(ncol)], axis=1)]
    return t_fail, np.where(any_fail, z_at, np.nan)


def column_means(values: np.ndarray, col: np.ndarray, ncol: int) -> np.ndarray:
    """Mean of per-particle ``values`` over the particles of each column (NaN if none)."""
    n = np.bincount(col, minlength=ncol).astype(float)
    s = np.bincount(col, weights=np.asarray(values, dtype=float), minlength=ncol)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.where(n > 0, n, 1.0), np.nan)


class FirstFailure:
    """Per column, the first time FS < 1 anywhere in the column and the depth where FS is
    smallest then, watched at every hydrology node (exchange) of a run, not only at the
    frames of its column record. NaN for a column that has not failed."""

    def __init__(self, ncol: int):
        self.t = np.full(ncol, np.nan)
        self.z = np.full(ncol, np.nan)

    def pending(self) -> np.ndarray:
        """The columns that have not failed yet (the only ones :meth:`update` needs)."""
        return np.flatnonzero(np.isnan(self.t))

    def update(self, t: float, fs: np.ndarray, depth: np.ndarray,
               cols: np.ndarray | None = None) -> None:
        """``fs`` (ncol, nz+1) the factor of safety at time ``t``; with ``cols``, the rows of
        ``fs`` are those columns only (:meth:`pending`)."""
        fs = np.asarray(fs, dtype=float)
        cols = np.arange(self.t.size) if cols is None else np.asarray(cols)
        new = np.isnan(self.t[cols]) & (fs.min(axis=1) < 1.0)
        if new.any():
            self.t[cols[new]] = t
            self.z[cols[new]] = np.asarray(depth, dtype=float)[np.argmin(fs[new], axis=1)]
