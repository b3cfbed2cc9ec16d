"""Hydrology -> particles: one 1D column per (x, y) cell, theta(x, y, z, t) = k(x, y) theta(z, t).

The initial particle layer is cut into the grid's ``nx * ny`` cells in the (x, y) plane of the
slope (x along the slope, y across it). Each cell carries one infiltration column of eq. (2)
(or eq. (1)), all columns stepped together by one :class:`hydro.Stepper`; the column is
scaled by the Gaussian factor of eq. (8), ``k = max(0, 1 + k_sigma N(0, 1))``.

With ``hydro.method = "richards"`` the column's own theta is the total volumetric water content
theta_r <= theta <= theta_s of its soil model; the particles (and the column record) get the
water content above the residual, ``k (theta - theta_r)`` clipped to [0, theta_s - theta_r]
(:func:`column_theta`): the meaning theta has in the fractal model with a ``[soil]`` section
(theta = 0 is the residual state, so a column at its residual water content is the paper's dry
theta(z, 0) = 0, and the DEM's laws of eqs. 7, 8 and 13 read it unchanged).

A particle reads theta at its depth below the initial local surface in the column of its
initial (x, y): the water travels with the grain (a grain that slides away keeps the water
history of the soil it came from, and keeps following that column's infiltration). The map
(column index, interpolation node and weight) is computed once, so an exchange costs one
gather over the particles.
"""

from __future__ import annotations

import logging
import math

import numpy as np

import hydro

log = logging.getLogger(__name__)


def column_index(xy: np.ndarray, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Assign points to the ``nx * ny`` equal cells of their bounding box (eq. (8)'s (x, y)).

    Returns ``(col, centres)``: ``col`` (N,) int with ``col = ix * ny + iy`` and ``centres``
    (nx * ny, 2) the cell centres. Points on the upper edge go to the last cell.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] == 0:
        raise ValueError(f"xy.shape={xy.shape!r} is invalid: xy must have shape (N, 2), N >= 1")
    for name, n in (("nx", nx), ("ny", ny)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"{name}={n!r} is invalid: {name} must be an integer >= 1")
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    width = np.where(hi > lo, hi - lo, 1.0)
    counts = np.array([nx, ny])
    idx = np.floor((xy - lo) / width * counts).astype(np.int64)
    idx = np.clip(idx, 0, counts - 1)
    col = idx[:, 0] * ny + idx[:, 1]
    cx = lo[0] + (np.arange(nx) + 0.5) * width[0] / nx
    cy = lo[1] + (np.arange(ny) + 0.5) * width[1] / ny
    centres = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
    return col, centres


def k_field(ncol: int, k_sigma: float, seed: int) -> np.ndarray:
    """Eq. (8): k(x, y) = max(0, 1 + k_sigma N(0, 1)) per column, reproducible from ``seed``."""
    if isinstance(ncol, bool) or not isinstance(ncol, (int, np.integer)) or ncol < 1:
        raise ValueError(f"ncol={ncol!r} is invalid: ncol must be an integer >= 1")
    if not (math.isfinite(k_sigma) and k_sigma >= 0):
        raise ValueError(f"k_sigma={k_sigma!r} is invalid: k_sigma must be a finite number >= 0")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 8]))
    return np.maximum(0.0, 1.0 + k_sigma * rng.standard_normal(int(ncol)))


def depth_weights(z: np.ndarray, depth: np.ndarray,
                  power: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation weights on the column nodes ``z`` (nz+1,): ``(j, w)`` per depth.

    theta(depth) = (1 - w) theta[j] + w theta[j + 1], linear in ``z**power``: ``power`` =
    beta/2 interpolates in the transformed depth z* of eq. (2), where the nodes are uniform
    (as ``hydro.Stepper.at_depth`` does); 1 interpolates in z. Depths outside [0, L] are clamped
    to the surface / bottom value (a grain above the initial surface reads the surface, one
    below the column the bottom condition).
    """
    z = np.asarray(z, dtype=float)
    depth = np.asarray(depth, dtype=float)
    if z.ndim != 1 or z.size < 2 or np.any(np.diff(z) <= 0):
        raise ValueError("z is invalid: z must be an increasing 1D array of >= 2 nodes")
    if not np.all(np.isfinite(depth)):
        raise ValueError("depth is invalid: depth must be finite")
    if not (math.isfinite(power) and power > 0):
        raise ValueError(f"power={power!r} is invalid: power must be a finite number > 0")
    s = np.power(z, power)
    d = np.power(np.clip(depth, z[0], z[-1]), power)
    j = np.clip(np.searchsorted(s, d, side="right") - 1, 0, z.size - 2)
    w = np.clip((d - s[j]) / (s[j + 1] - s[j]), 0.0, 1.0)
    return j.astype(np.int64), w


def column_theta(stepper: hydro.Stepper) -> np.ndarray:
    """(ncol, nz+1) the k-scaled water content of every column as the particles read it
    (eq. 8): ``stepper.theta`` for the paper's equations; for a :class:`hydro.RichardsProblem`
    the water content above the residual, ``k (theta - theta_r)`` clipped to
    [0, theta_s - theta_r] (module docstring)."""
    pb = stepper.problem
    if isinstance(pb, hydro.RichardsProblem):
        above = stepper.base_theta.T - pb.soil.theta_r  # (nbase, nz+1), nbase 1 or ncol
        return np.clip(stepper.k[:, None] * above, 0.0, pb.soil.theta_s - pb.soil.theta_r)
    return stepper.theta


def particle_theta(theta_cols: np.ndarray, col: np.ndarray, j: np.ndarray,
                   w: np.ndarray) -> np.ndarray:
    """Gather eq. (8)'s theta(x_i, y_i, z_i, t) for every particle from the k-scaled columns.

    ``theta_cols`` (ncol, nz+1), ``col``/``j``/``w`` from :func:`column_index` and
    :func:`depth_weights`.
    """
    return (1.0 - w) * theta_cols[col, j] + w * theta_cols[col, j + 1]


class ParticleMap:
    """The fixed particle -> (column, depth) map of a run (see the module docstring)."""

    def __init__(self, xy0: np.ndarray, depth0: np.ndarray, nx: int, ny: int, z: np.ndarray,
                 power: float = 1.0):
        self.col, self.centres = column_index(xy0, nx, ny)
        self.depth = np.asarray(depth0, dtype=float).copy()
        self.j, self.w = depth_weights(z, self.depth, power)

    @classmethod
    def on_columns(cls, col: np.ndarray, depth0: np.ndarray, centres: np.ndarray,
                   z: np.ndarray, power: float = 1.0) -> ParticleMap:
        """The map of particles whose columns are known (a run on a terrain: the release cell
        each particle starts in, ``coupling.terrain.inputs``), ``depth0`` their depth below the
        local soil surface z_b + thickness, ``centres`` (ncol, 2) the columns' (x, y)."""
        centres = np.asarray(centres, dtype=float)
        col = np.asarray(col, dtype=np.int64)
        if col.ndim != 1 or (col.size and (col.min() < 0 or col.max() >= len(centres))):
            raise ValueError(f"col is invalid: col must be (N,) column indices in [0, "
                             f"{len(centres)})")
        self = cls.__new__(cls)
        self.col, self.centres = col.copy(), centres
        self.depth = np.asarray(depth0, dtype=float).copy()
        self.j, self.w = depth_weights(z, self.depth, power)
        return self

    def theta_of(self, stepper: hydro.Stepper) -> np.ndarray:
        """Per-particle theta of a stepper's columns, >= 0: gathered from the nodes (linear in
        z*), or summed at the particles' depths by an exact backend (analytic), so the map adds
        no interpolation error to it."""
        if stepper.exact:
            return np.maximum(stepper.at_depth(self.depth, self.col), 0.0)
        return self.theta(column_theta(stepper))

    def theta(self, theta_cols: np.ndarray) -> np.ndarray:
        """Per-particle theta from the k-scaled column profiles (ncol, nz+1), >= 0.

        Round-off undershoots of the implicit scheme just ahead of the wetting front (a water
        content of -1e-9) are clipped to 0: the DEM accepts theta >= 0 only.
        """
        return np.maximum(particle_theta(theta_cols, self.col, self.j, self.w), 0.0)


def hydrology(problem, k: np.ndarray, h: dict, noise=None,
              t_end: float | None = None) -> hydro.Stepper:
    """Every column of a scene as one :class:`hydro.Stepper` of the scene's ``hydro.method``.

    ``h`` is the resolved ``[hydro]`` table (``method``, ``nz``, ``dt``, ``corrector`` for abm;
    ``iteration``, ``max_iter``, ``dt_min`` for richards), ``k`` the eq. (8) multipliers (one
    column each), ``t_end`` the last time the run asks for. Any backend steps here: the
    fractional eq. (1) with caputo-abm carries its memory in the stepper's state like the
    others (sized for any run length up to the scene's limit, ``horizon`` of
    :func:`hydro.caputo.make_core`, so that a resume with more steps is bit-identical);
    richards sub-steps adaptively inside each step of ``h["dt"]``.
    """
    options = richards_options(h) if h["method"] == "richards" else \
        {"corrector": h["corrector"]} if h["method"] == "abm" else {}
    if h["method"] == "richards" and (h.get("rtol") is not None or h.get("atol") is not None):
        # the resolution a tolerance chose (coupling.scene.tolerance) is that of fixed
        # sub-steps equal to hydro.dt, as hydro.solve ran it
        options["adapt"] = False
    if h["method"] == "caputo-abm" and t_end is not None:
        # the memory kernel and step table for the longest run the scene allows, not this
        # run's end: a checkpoint resumed with more steps then repeats the straight run's bits
        from hydro.grid import MAX_STEPS

        options["horizon"] = max(float(t_end), MAX_STEPS * float(h["dt"]))
    k = np.asarray(k, dtype=float)
    return hydro.Stepper(h["method"], problem, ncol=k.size, nz=h["nz"], dt=h["dt"], k=k,
                         noise=noise, t_end=t_end, **options)


def richards_options(h: dict) -> dict:
    """The richards core's solver controls from the resolved ``[hydro]`` table
    (``hydro.iteration``, ``hydro.max_iter``, ``hydro.dt_min``; see :mod:`hydro.richards`)."""
    out = {"iteration": h.get("iteration", "newton"), "max_iter": h.get("max_iter", 25)}
    if h.get("dt_min") is not None:
        out["dt_min"] = h["dt_min"]
    return out
