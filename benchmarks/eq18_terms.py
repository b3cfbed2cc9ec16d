"""What eq. (18) leaves out: the mean acceleration along the slope, term by term, on a run.

For every VTU snapshot of a run directory (positions, velocities, mobile, theta, radius, mass)
the x-accelerations the step kernel applies to the mobile particles are recomputed in NumPy
and averaged over *all* N particles (resting ones have none), which is d<v_x>/dt of the mean
velocity of Figs. 11, 18:

    gravity     (1/N) sum_mob g sin(phi)                           (M g / M: any mass)
    friction    (1/N) sum_mob,base -min(mu_D g cos phi, |v_xy|/dt) v_x / |v_xy|   (eq. 13)
    viscosity   (1/N) sum_mob -gamma v_x / M_i                     (eq. 12, wet mass)
    pairs       (1/N) sum_mob sum_j F_ij,x / M_i, split by whether j is mobile or at rest
    walls       (1/N) sum_mob k_w max(R - x, 0) / M_i              (the up-slope wall)

mu_D is eq. (13) at the mean of its Gaussian variations; the pairs come from a KD-tree within
the cutoff of eq. (16) (``dem.forces.pair_force_magnitude``). Printed beside them: eq. (18)'s
own terms with the time-series coefficients (a = f_mob g (sin phi - f_base <mu_D>_base cos phi),
b <v_x> with b = gamma / <M>_mob), so the gap between eq. (18) and the simulation is split into
the internal forces (pairs), the walls and the averaging (<v/M> vs <v>/<M>, the friction cap).

    python benchmarks/eq18_terms.py RUN_DIR [--every 5]

Writes ``RUN_DIR/eq18_terms.json`` and prints a table (plane runs only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from coupling.io import readers as aio
from dem import forces
from dem.config import DEMConfig


def _config(summary: dict) -> DEMConfig:
    names = {f.name for f in dataclasses.fields(DEMConfig)}
    cfg = {k: v for k, v in summary["dem_config"].items() if k in names}
    return DEMConfig(**cfg)


def pair_accelerations(x: np.ndarray, r: np.ndarray, wet: np.ndarray, mobile: np.ndarray,
                       config: DEMConfig) -> tuple[np.ndarray, np.ndarray]:
    """x-accelerations sum_j F_ij,x / M_i on each particle from mobile and from resting j."""
    tree = cKDTree(x)
    reach = float(np.max(forces.cutoff(config, r.max(), r.max())))
    p = tree.query_pairs(reach, output_type="ndarray")
    i, j = p[:, 0], p[:, 1]
    d = x[j] - x[i]
    dist = np.sqrt((d * d).sum(axis=1))
    f = forces.pair_force_magnitude(dist, config, r[i], r[j])  # > 0 pushes apart
    fx_i = -f * d[:, 0] / dist  # on i; on j the opposite
    from_mob = np.zeros(x.shape[0])
    from_rest = np.zeros(x.shape[0])
    for a, b, fx in ((i, j, fx_i), (j, i, -fx_i)):
        np.add.at(from_mob, a[mobile[b]], fx[mobile[b]])
        np.add.at(from_rest, a[~mobile[b]], fx[~mobile[b]])
    return from_mob / wet, from_rest / wet


def terms(snap: aio.Snapshot, config: DEMConfig, dt: float) -> dict:
    """The mean x-acceleration terms of one snapshot (module docstring)."""
    mob = snap.get("mobile").astype(bool)
    n = mob.size
    x, v = snap.points, snap.get("velocity")
    r, m, th = snap.get("radius"), snap.get("mass"), snap.get("theta")
    wet = forces.wet_mass(m, th, config)
    phi, g, gamma = config.slope, config.g, config.gamma
    out = {"time": snap.time, "f_mob": float(mob.mean())}
    out["gravity"] = float(mob.sum() * g * math.sin(phi) / n)
    on = mob & (x[:, 2] <= r + config.base_contact_gap)
    speed = np.hypot(v[:, 0], v[:, 1])
    mu = forces.mu_dynamic(th, config)
    mag = np.minimum(mu * g * math.cos(phi), speed / dt)
    fr = np.where(on & (speed > 0), -mag * v[:, 0] / np.where(speed > 0, speed, 1.0), 0.0)
    out["friction"] = float(fr.sum() / n)
    out["viscosity"] = float(np.sum(np.where(mob, -gamma * v[:, 0] / wet, 0.0)) / n)
    a_mob, a_rest = pair_accelerations(x, r, wet, mob, config)
    out["pairs_mobile"] = float(a_mob[mob].sum() / n)
    out["pairs_resting"] = float(a_rest[mob].sum() / n)
    out["walls"] = float(np.sum(np.where(mob, config.wall_stiffness
                                         * np.maximum(r - x[:, 0], 0.0) / wet, 0.0)) / n)
    out["total"] = sum(out[k] for k in ("gravity", "friction", "viscosity", "pairs_mobile",
                                        "pairs_resting", "walls"))
    # eq. (18) with the time-series coefficients at this state
    vx_all = float(v[:, 0].mean())
    f_base = float(on.sum() / max(mob.sum(), 1))
    mu_base = float(mu[on].mean()) if on.any() else 0.0
    out["eq18_friction"] = -out["f_mob"] * f_base * mu_base * g * math.cos(phi)
    out["eq18_viscosity"] = -gamma / float(wet[mob].mean()) * vx_all if mob.any() else 0.0
    out["mean_vx"] = vx_all
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--every", type=int, default=1, help="use every k-th snapshot")
    a = ap.parse_args(argv)
    summary = aio.read_summary(a.run_dir)
    config = _config(summary)
    dt = float(summary["scene"]["dem"]["dt"])
    rows = []
    for t, p in aio.list_snapshots(a.run_dir)[:: a.every]:
        snap = aio.read_snapshot(t, p)
        if snap.get("mobile").any():
            rows.append(terms(snap, config, dt))
    (a.run_dir / "eq18_terms.json").write_text(json.dumps(rows, indent=1))
    keys = ["time", "f_mob", "mean_vx", "gravity", "friction", "eq18_friction", "viscosity",
            "eq18_viscosity", "pairs_mobile", "pairs_resting", "walls", "total"]
    print(" ".join(f"{k:>13s}" for k in keys))
    for row in rows:
        print(" ".join(f"{row[k]:13.4g}" for k in keys))


if __name__ == "__main__":
    main()
