"""The infinite-slope factor of safety per cell and depth, as TRIGRS 2.1 computes it (issue 20).

For a soil column on a planar slope of angle delta, at depth z (vertical, below the surface)
with pressure head psi, the ratio of the shear strength to the driving shear stress on a plane
parallel to the surface is (Iverson 2000, eq. 28; Baum et al. 2008, TRIGRS 2.0 report, eq. 28;
with the suction-stress factor chi of Lu & Likos 2006 / Baum et al. 2010 for the unsaturated
zone)::

    FS = tan(phi)/tan(delta) + (c - chi psi gamma_w tan(phi)) / (gamma z sin(delta) cos(delta))
       = ff + fw + fc
    ff = tan(phi)/tan(delta)                         (friction)
    fw = -chi psi gamma_w tan(phi) / (gamma z sin(delta) cos(delta))      (pore water)
    fc = c / (gamma z sin(delta) cos(delta))        (cohesion)

with phi the friction angle, c the cohesion [Pa], gamma_w the unit weight of water [N/m^3]
and gamma the unit weight of the soil [N/m^3]. TRIGRS's choices, each a parameter here:

``chi``      1 in its saturated models; in its unsaturated models (pstpf.f95, pstpi.f95)
             the effective saturation S_e = (theta - theta_r)/(theta_s - theta_r) where
             psi < 0 and 1 where psi >= 0 (:func:`suction_stress_factor`).
``gamma``    the saturated unit weight gamma_s in its saturated models; in its unsaturated
             models the depth-averaged unit weight of the column above the node
             (:func:`depth_averaged_unit_weight`): the mean over the nodes from the surface
             down to this one of gamma_s where psi >= -1/alpha and, drier, of the moist weight
             gamma_s - (theta_s - theta) gamma_w (TRIGRS's (G_s (1 - theta_s) + theta) gamma_w
             with G_s = (gamma_s/gamma_w - theta_s)/(1 - theta_s), trigrs.f90).
``ignore_negative_pressure``  TRIGRS's ``lpge0`` (tr_in line 83, saturated models only):
             fw = 0 where psi < 0, and the psi reported at the minimum is 0 where negative.
the floor    the frictional part cannot be negative: where ff + fw < 0, FS = fc.
the cap      FS is at most :data:`FS_CAP` = 10 (TRIGRS's ``finf``).
the surface  at z <= :data:`SURFACE_DEPTH` = 0.01 m, FS = the cap (the cohesion term grows
             without bound as z -> 0).
flat cells   where |delta| <= :data:`FLAT_SLOPE` (1e-5 rad) ff is the cap and fw = fc = 0,
             so FS = the cap.

Over depth (:func:`minimum_over_depth`): TRIGRS's ``fsmin``, ``zfmin``, ``pmin`` are the first
node (from the surface) of least FS, its depth and its psi; where that least FS is the cap
(the whole column capped) the depth is the deepest node's and psi the deepest node's; cells it
skips (slope outside [slope_min, slope_max] or base depth <= 1e-4 m) get FS = cap + 1 = 11,
the base depth and psi = 0. :func:`time_of_failure` is the first output time at which the
least FS is below 1 (NaN where it never is).

Pure numpy, no rainslide import. Every function broadcasts: give per-node arrays (..., nz),
per-cell values as (..., 1) (e.g. ``slope[:, None]``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FS_CAP", "FS_SKIPPED", "SURFACE_DEPTH", "FLAT_SLOPE", "GAMMA_W",
           "factor_of_safety", "suction_stress_factor", "moist_unit_weight",
           "depth_averaged_unit_weight", "minimum_over_depth", "time_of_failure",
           "unsaturated_fs_applies"]

FS_CAP = 10.0
"""Largest factor of safety (TRIGRS's ``finf``)."""
FS_SKIPPED = FS_CAP + 1.0
"""The minimum FS TRIGRS reports for a cell it does not compute (outside its slope limits)."""
SURFACE_DEPTH = 1.0e-2
"""At depths z <= this [m] the factor of safety is the cap (TRIGRS: ``if (z<=1.e-02)``)."""
FLAT_SLOPE = 1.0e-5
"""Slopes of at most this [rad] are flat: FS = the cap."""
GAMMA_W = 9810.0
"""Unit weight of water [N/m^3] (TRIGRS reads its own ``uww`` from tr_in line 6)."""


def factor_of_safety(depth, psi, *, slope_deg, phi_deg, cohesion, unit_weight,
                     gamma_w: float = GAMMA_W, chi=1.0, ignore_negative_pressure: bool = False,
                     cap: float = FS_CAP, surface_depth: float = SURFACE_DEPTH) -> np.ndarray:
    """The infinite-slope factor of safety at every node (see the module docstring).

    ``depth`` z [m, vertical below the surface], ``psi`` pressure head [m], ``slope_deg`` and
    ``phi_deg`` [degrees], ``cohesion`` c [Pa], ``unit_weight`` gamma [N/m^3] (gamma_s, or
    :func:`depth_averaged_unit_weight`'s profile), ``chi`` (1, or
    :func:`suction_stress_factor`'s profile); all broadcast together. NaN in gives NaN out.
    """
    z = np.asarray(depth, dtype=np.float64)
    p = np.asarray(psi, dtype=np.float64)
    delta = np.deg2rad(np.asarray(slope_deg, dtype=np.float64))
    tphi = np.tan(np.deg2rad(np.asarray(phi_deg, dtype=np.float64)))
    c = np.asarray(cohesion, dtype=np.float64)
    gam = np.asarray(unit_weight, dtype=np.float64)
    chi = np.asarray(chi, dtype=np.float64)
    z, p, delta, tphi, c, gam, chi = np.broadcast_arrays(z, p, delta, tphi, c, gam, chi)
    flat = np.abs(delta) <= FLAT_SLOPE
    surface = z <= surface_depth
    with np.errstate(divide="ignore", invalid="ignore"):
        ff = tphi / np.tan(delta)
        denom = gam * z * np.sin(delta) * np.cos(delta)
        pw = np.where(ignore_negative_pressure & (p < 0.0), 0.0, p)
        fw = -chi * pw * gamma_w * tphi / denom
        fc = c / denom
        fs = ff + fw + fc
        fs = np.where(ff + fw < 0.0, fc, fs)
    fs = np.minimum(fs, cap)  # NaN stays NaN
    fs = np.where(flat | surface, cap, fs)
    nan = np.isnan(p) | np.isnan(z) | np.isnan(delta) | np.isnan(tphi) | np.isnan(c) \
        | np.isnan(gam) | np.isnan(chi)
    return np.where(nan, np.nan, fs)


def suction_stress_factor(psi, theta, theta_s, theta_r) -> np.ndarray:
    """chi of TRIGRS's unsaturated models: the effective saturation
    (theta - theta_r)/(theta_s - theta_r) where psi < 0, else 1 (broadcast together)."""
    p = np.asarray(psi, dtype=np.float64)
    th = np.asarray(theta, dtype=np.float64)
    se = (th - np.asarray(theta_r, dtype=np.float64)) / (
        np.asarray(theta_s, dtype=np.float64) - np.asarray(theta_r, dtype=np.float64))
    return np.where(np.isnan(p), np.nan, np.where(p < 0.0, se, 1.0))


def moist_unit_weight(psi, theta, *, unit_weight, theta_s, alpha,
                      gamma_w: float = GAMMA_W) -> np.ndarray:
    """The unit weight at each node as TRIGRS's unsaturated models estimate it: gamma_s where
    psi >= -1/alpha (the tension-saturated fringe and below), else the moist weight
    gamma_s - (theta_s - theta) gamma_w (the saturated weight less the missing water)."""
    p = np.asarray(psi, dtype=np.float64)
    gs = np.asarray(unit_weight, dtype=np.float64)
    moist = gs - (np.asarray(theta_s, dtype=np.float64) - np.asarray(theta, dtype=np.float64)
                  ) * gamma_w
    dry = p < -1.0 / np.asarray(alpha, dtype=np.float64)
    return np.where(np.isnan(p), np.nan, np.where(dry, moist, gs))


def depth_averaged_unit_weight(psi, theta, *, unit_weight, theta_s, alpha,
                               gamma_w: float = GAMMA_W) -> np.ndarray:
    """TRIGRS's depth-averaged unit weight: at node j (0 = the shallowest) the mean of
    :func:`moist_unit_weight` over nodes 0..j of the last axis (the nodes are equally spaced,
    so this is the mean weight of the column above)."""
    w = np.asarray(moist_unit_weight(psi, theta, unit_weight=unit_weight, theta_s=theta_s,
                                     alpha=alpha, gamma_w=gamma_w))
    n = np.arange(1, w.shape[-1] + 1, dtype=np.float64)
    return np.cumsum(w, axis=-1) / n


def minimum_over_depth(fs, depth, psi, *, skipped=None, base_depth=None,
                       ignore_negative_pressure: bool = False, cap: float = FS_CAP):
    """TRIGRS's (``fsmin``, ``zfmin``, ``pmin``): per profile (last axis) the least FS, the
    depth of the first node where it is reached and psi there.

    Where the least FS is ``cap`` the depth and psi are the deepest node's (TRIGRS's rule for
    a capped column). ``skipped`` (broadcasting against ``fs.shape[:-1]``, True = a cell TRIGRS
    does not compute) gives FS = cap + 1, depth = ``base_depth`` (default: the deepest node's)
    and psi = 0. ``ignore_negative_pressure`` reports a negative psi as 0 (``lpge0``). A
    profile with a NaN gives NaN for all three. Returns three arrays of shape ``fs.shape[:-1]``.
    """
    fs = np.asarray(fs, dtype=np.float64)
    z = np.broadcast_to(np.asarray(depth, dtype=np.float64), fs.shape)
    p = np.broadcast_to(np.asarray(psi, dtype=np.float64), fs.shape)
    bad = np.isnan(fs).any(axis=-1)
    j = np.argmin(np.where(np.isnan(fs), np.inf, fs), axis=-1)[..., None]
    fmin = np.take_along_axis(fs, j, axis=-1)[..., 0]
    zmin = np.take_along_axis(z, j, axis=-1)[..., 0]
    pmin = np.take_along_axis(p, j, axis=-1)[..., 0]
    capped = fmin == cap
    zmin = np.where(capped, z[..., -1], zmin)
    pmin = np.where(capped, p[..., -1], pmin)
    if ignore_negative_pressure:
        pmin = np.where(pmin < 0.0, 0.0, pmin)
    if skipped is not None:
        sk = np.broadcast_to(np.asarray(skipped, dtype=bool), fmin.shape)
        zb = z[..., -1] if base_depth is None else np.broadcast_to(
            np.asarray(base_depth, dtype=np.float64), fmin.shape)
        fmin = np.where(sk, cap + 1.0, fmin)
        zmin = np.where(sk, zb, zmin)
        pmin = np.where(sk, 0.0, pmin)
        bad = bad & ~sk
    nan = np.where(bad, np.nan, 0.0)
    return fmin + nan, zmin + nan, pmin + nan


def time_of_failure(fs_min, times) -> np.ndarray:
    """The first of ``times`` (nt,) at which ``fs_min`` (nt, ...) is below 1, per cell
    (shape ``fs_min.shape[1:]``); NaN where it never is (or is NaN throughout)."""
    f = np.asarray(fs_min, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if f.ndim < 1 or f.shape[0] != t.shape[0] or t.ndim != 1:
        raise ValueError(f"fs_min.shape={f.shape!r} and times.shape={t.shape!r} are "
                         "invalid: fs_min must be (nt, ...) with times (nt,)")
    failed = f < 1.0
    k = np.argmax(failed, axis=0)
    return np.where(failed.any(axis=0), t[k], np.nan)


def unsaturated_fs_applies(unsaturated, alpha, water_table_depth, *,
                           single_precision: bool = True) -> np.ndarray:
    """Whether TRIGRS's unsaturated models use the unsaturated FS (chi = S_e, the
    depth-averaged weight) in a cell: an unsaturated zone (``unsaturated``, Gardner
    ``alpha`` > 0) whose capillary fringe tops out below the surface,
    ``water_table_depth`` - 1/alpha > 0 (unsfin.f95, unsinf.f95). Elsewhere, the fringe
    reaching the surface, they solve and assess the cell as saturated (chi = 1, gamma_s,
    and ``lpge0`` applies).

    TRIGRS holds the depth and alpha in single precision, so a water table at exactly
    1/alpha (0.4 m for alpha = 2.5/m) is 6e-9 m below it there and unsaturated;
    ``single_precision`` rounds both to float32 first to take the same branch."""
    a = np.asarray(alpha, dtype=np.float64)
    d = np.asarray(water_table_depth, dtype=np.float64)
    if single_precision:
        a = a.astype(np.float32).astype(np.float64)
        d = d.astype(np.float32).astype(np.float64)
    with np.errstate(divide="ignore"):
        top = d - 1.0 / np.where(a > 0, a, np.nan)
    return np.asarray(unsaturated, dtype=bool) & (a > 0) & (top > 0.0)
