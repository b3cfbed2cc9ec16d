"""The factor of safety per column and depth (coupling.run.safety): eqs. (7)-(9) for a particle at
rest under gravity and water, checked by hand and against the particle model's own trigger."""

from __future__ import annotations

import math

import numpy as np
from helpers.scenes import ONE_PARTICLE, tiny, with_keys
from scipy.optimize import brentq

from coupling.run import safety
from coupling.run.driver import run
from coupling.scene.files import loads_scene
from dem import DEMConfig

ONE = with_keys(ONE_PARTICLE, scene='mode = "coupled"', dem="steps = 600",
                output="columns_every = 1\nsnapshot_interval = 0")


def test_factor_of_safety_by_hand():
    c = DEMConfig()
    m, z, rn1 = 0.007, 0.5, 0.3
    phi, phi_f = math.radians(c.slope_deg), math.radians(c.friction_angle_deg)
    ck = c.c_k0 * (1 + c.cohesion_variation * rn1) * (1 + c.cohesion_depth_gradient * z)

    def fs_hand(th):
        M = m * (1 + th)
        fs = max(M * c.g * math.cos(phi) - c.k_p * th * m * c.g * z, 0.0) * math.tan(phi_f)
        return (fs + ck * math.exp(-c.k_c * th)) / (M * c.g * math.sin(phi))

    th = np.array([[[0.0, 0.1, 0.2, 0.3]]]).transpose(2, 1, 0)  # (nt=4, ncol=1, nz+1=1)
    got = safety.factor_of_safety(th, np.array([z]), c, np.array([m]), np.array([rn1]))
    np.testing.assert_allclose(got[:, 0, 0], [fs_hand(x) for x in th[:, 0, 0]], rtol=1e-14)
    # dry, the particle stands (FS > 1); wet enough it fails
    assert got[0, 0, 0] > 1 > fs_hand(0.5)
    # first_below_one: the first frame with FS < 1 anywhere in the column, and where
    fs = np.array([[[2.0, 1.5]], [[1.2, 0.9]], [[0.8, 0.7]]])  # (nt, ncol, nz+1)
    t_fail, z_fail = safety.first_below_one(fs, np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0]))
    assert t_fail[0] == 1.0 and z_fail[0] == 1.0
    t_fail, _ = safety.first_below_one(fs + 5, np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0]))
    assert np.isnan(t_fail[0])


def test_factor_of_safety_crosses_one_when_the_particle_triggers(tmp_path):
    """One particle, no neighbours (the forces are only gravity and water): FS at its depth
    drops below 1 at its trigger time (within one step and the hydrology's error)."""
    scene = loads_scene(ONE, "one.toml")
    s = run(scene, tmp_path / "one")
    assert s["first_trigger_time"] is not None
    with np.load(tmp_path / "one" / "columns.npz") as f:
        fs, t, z, tf = f["fs"], f["t"], f["z"], f["t_fs_below_1"]
    j = int(np.argmin(np.abs(z - 0.5)))  # a top particle sits one radius below the surface
    assert abs(z[j] - 0.5) < 1e-12
    below = np.flatnonzero(fs[:, 0, j] < 1.0)
    assert below.size
    t_cross = brentq(lambda x: np.interp(x, t, fs[:, 0, j]) - 1.0, t[below[0] - 1], t[below[0]])
    assert abs(t_cross - s["first_trigger_time"]) <= 2e-3
    assert tf[0] <= t[below[0]] + 1e-12  # the column fails first where it is weakest


def test_analyze_draws_the_factor_of_safety(tmp_path, monkeypatch):
    from helpers.figures import watch_saved_figures

    from coupling.analysis import sections as analysis

    run(loads_scene(ONE.replace("steps = 600", "steps = 300"), "one.toml"), tmp_path / "r")
    bad = watch_saved_figures(monkeypatch)
    names = {p.name for p in analysis.analyze(tmp_path / "r")}
    assert {"factor_of_safety.png", "water_content.png"} <= names and not bad
    report = (tmp_path / "r" / "analysis" / "report.md").read_text()
    assert "1 of 1 columns drop below FS = 1" in report


def test_first_fs_below_one_is_watched_at_every_exchange(tmp_path):
    """The first FS < 1 of each column is the one a record of every node holds (exchange
    resolution), however sparse the column record: a run with a frame every 100 steps gives
    the same t_fs_below_1 and z_fs_min as one with a frame at every exchange (10 steps), and
    it falls between the sparse frames (it used to read the next frame's time)."""

    def first(every, name):
        text = tiny().replace("columns_every = 50", f"columns_every = {every}")
        run(loads_scene(text, f"{name}.toml"), tmp_path / name)
        with np.load(tmp_path / name / "columns.npz") as f:
            return f["t_fs_below_1"], f["z_fs_min"], f["t"], f["fs"], f["z"]

    t_s, z_s, frames_s, _, _ = first(100, "sparse")
    t_d, z_d, frames_d, fs_d, depth = first(10, "dense")
    assert np.isfinite(t_d).any()
    np.testing.assert_array_equal(t_s, t_d)
    np.testing.assert_array_equal(z_s, z_d)
    # the dense record's frames are every node: its own first_below_one agrees
    t_f, z_f = safety.first_below_one(fs_d, frames_d, depth)
    np.testing.assert_allclose(t_d, t_f, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.isnan(z_d), np.isnan(z_f))
    ok = np.isfinite(t_d)
    assert not np.all(np.isin(np.round(t_s[ok], 9), np.round(frames_s, 9))), \
        "some column fails between two sparse frames"
