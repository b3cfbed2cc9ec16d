"""Column binning of the initial layer: depth below the local surface and rn1(x, y).

Both the pore pressure (eq. 8) and the cohesion depth law (Section 2.3) need the depth of each
particle below the surface of the initial layer; the cohesion variation rn1(x, y) of Section 3 is
one uniform number per (x, y) column.  Columns are square bins of side ``spacing``.
"""

from __future__ import annotations

import numpy as np


def column_ids(positions: np.ndarray, spacing: float) -> np.ndarray:
    """Integer (ix, iy) bin of each particle, shape (N, 2)."""
    xy = np.asarray(positions, dtype=np.float64)[:, :2]
    return np.floor(xy / spacing).astype(np.int64)


def depth_below_surface(positions: np.ndarray, radii: np.ndarray, spacing: float) -> np.ndarray:
    """Depth of each centre below the top of its column, ``max_col(z + R) - z`` (eq. 8's z).

    The top particle of a column has depth R (its centre lies one radius below the surface).
    """
    x = np.asarray(positions, dtype=np.float64)
    cols = column_ids(x, spacing)
    _, inv = np.unique(cols, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    top = np.full(inv.max() + 1, -np.inf)
    np.maximum.at(top, inv, x[:, 2] + np.asarray(radii, dtype=np.float64))
    return top[inv] - x[:, 2]


def _mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (a counter-based hash: same input, same output)."""
    x = x.astype(np.uint64)
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    return x


def column_uniform(positions: np.ndarray, spacing: float, seed: int) -> np.ndarray:
    """rn1(x, y) ~ U[0, 1): one value per column, a hash of (seed, ix, iy) (Section 3)."""
    cols = column_ids(positions, spacing)
    with np.errstate(over="ignore"):
        key = (_mix64(np.uint64(seed) + np.uint64(0x9E3779B97F4A7C15))
               ^ (cols[:, 0].astype(np.uint64) * np.uint64(0xD1B54A32D192ED03))
               ^ (cols[:, 1].astype(np.uint64) * np.uint64(0xABC98388FB8FAC03)))
    return (_mix64(key) >> np.uint64(11)).astype(np.float64) / float(1 << 53)
