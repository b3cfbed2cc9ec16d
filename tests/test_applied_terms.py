"""The eq. (18) columns of timeseries.csv (dem.effective.applied_terms) against the particle
arrays of the same steps, computed here by hand from the snapshots (the DEM's state)."""

from __future__ import annotations

import math

import meshio
import numpy as np
from helpers.scenes import tiny

from coupling.io import output
from coupling.run.driver import Run
from coupling.scene.files import loads_scene


def test_sliding_columns_equal_the_particle_arrays(tmp_path):
    # heavy rain: every particle triggers and the bottom layer (on the base) slides too
    scene = loads_scene(tiny(**{"steps = 300": "steps = 400", "a = 3.0": "a = 30.0"}), "t.toml")
    run = Run(scene, tmp_path / "r")
    run.execute()
    cfg = run.sim.config
    ts = np.genfromtxt(tmp_path / "r" / "timeseries.csv", delimiter=",", names=True)
    assert list(ts.dtype.names) == output.TIMESERIES_COLUMNS
    checked_base = 0
    for t, f in output.read_pvd(tmp_path / "r" / "particles.pvd"):
        snap = meshio.read(tmp_path / "r" / f)
        row = ts[np.argmin(np.abs(ts["time"] - t))]
        assert abs(row["time"] - t) < 1e-12
        mob = snap.point_data["mobile"].astype(bool)
        if not mob.any():
            assert all(math.isnan(row[c]) for c in output.SLIDING_COLUMNS)
            continue
        pos, vel = snap.points, snap.point_data["velocity"]
        th, r, m = (snap.point_data[k] for k in ("theta", "radius", "mass"))
        assert row["mean_vx_mobile"] == np.mean(vel[mob, 0])
        np.testing.assert_allclose(row["mobile_wet_mass"], np.mean(m[mob] * (1 + th[mob])),
                                   rtol=1e-14)
        on = mob & (pos[:, 2] <= r + cfg.base_contact_gap)  # eq. (13): only on the base
        assert row["base_fraction"] == on.sum() / mob.sum()
        # the all-particle mean is the mobile mean diluted by the particles at rest (v = 0)
        np.testing.assert_allclose(row["mean_vx"], row["mean_vx_mobile"] * mob.mean(),
                                   rtol=1e-12, atol=1e-300)
        if on.any():
            w = np.exp(-cfg.k_theta * th[on])
            np.testing.assert_allclose(row["mean_mu_D_base"],
                                       np.mean(cfg.mu_d0 * w + cfg.mu_dlow0 * (1 - w)),
                                       rtol=1e-13)
            checked_base += 1
        else:
            assert math.isnan(row["mean_mu_D_base"])
    assert checked_base >= 2
