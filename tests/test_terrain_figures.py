"""The figures of a run on a terrain name the map's coordinates (x east, y north, z the
elevation), not the plane frame's (x down slope, z normal to it)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.figures import watch_saved_figures

import dem.initial
from coupling.io.grids import Grid, write_asc

pytestmark = pytest.mark.skipif(not hasattr(dem.initial, "on_terrain"),
                                reason="dem.initial.on_terrain not there yet")

SCENE = """
[scene]
mode = "coupled"
seed = 3
[rain]
a = 1.0
duration = 1.0
[hydro]
L = 2.0
nz = 8
[particles]
kind = "simulation1"
[dem]
steps = 200
[output]
snapshot_interval = 100
checkpoint_interval = 0
columns_every = 50
write = ["timeseries", "triggers", "snapshots", "columns"]
[terrain]
file = "terrain.asc"
release = "release.asc"
thickness = 2.0
scale = 1.0
"""


def _labels(monkeypatch) -> dict[str, list[tuple[str, str]]]:
    """(x label, y label) of every axes of each figure coupling.analysis.figures saves, by file
    name."""
    from coupling.analysis import figures

    seen: dict[str, list[tuple[str, str]]] = {}
    save = figures._save

    def record(fig, path):
        seen[Path(path).name] = [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes]
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", record)
    monkeypatch.setattr(figures, "DPI", 30)
    return seen


def test_terrain_run_figures_label_map_coordinates(tmp_path, monkeypatch):
    from coupling.analysis import sections as analysis
    from coupling.run.driver import run
    from coupling.scene.files import load_scene

    # a plane falling towards +y (north) at 40 degrees: down slope is not x
    c, phi = 0.5, math.radians(40.0)
    gx, gy = 8, 12
    z = 10.0 - math.tan(phi) * np.tile(((np.arange(gy) + 0.5) * c)[:, None], (1, gx))
    rel = np.zeros((gy, gx))
    rel[1:4, 2:6] = 1.0
    write_asc(tmp_path / "terrain.asc", Grid(z, 0.0, 0.0, c))
    write_asc(tmp_path / "release.asc", Grid(rel, 0.0, 0.0, c))
    (tmp_path / "scene.toml").write_text(SCENE)
    summary = run(load_scene(tmp_path / "scene.toml"), tmp_path / "run")
    assert summary["status"] == "completed", summary["message"]
    monkeypatch.setattr(analysis, "N_BOOT", 20)
    seen = _labels(monkeypatch)
    overlaps = watch_saved_figures(monkeypatch)
    analysis.analyze(tmp_path / "run")
    assert not overlaps
    cfg = seen["configurations.png"]
    assert {x for x, _ in cfg} == {"x (east) [model units]"}
    assert {y for _, y in cfg} == {"z (elevation) [model units]", "y (north) [model units]"}
    every = " ".join(a + " " + b for labels in seen.values() for a, b in labels)
    assert "down slope" not in every.replace("down the fall line", "")
    assert "normal to slope" not in every and "across slope" not in every
    # the final configuration: along the terrain's mean fall line, not rotated by phi
    assert seen["final_configuration.png"] == [
        ("horizontal distance down the fall line [model units]", "elevation [model units]")]
    report = (tmp_path / "run" / "analysis" / "report.md").read_text()
    assert "x east, z the elevation" in report and "mean slope 40.0 deg" in report


def test_plane_run_figures_keep_the_plane_frame_labels(tmp_path, monkeypatch):
    from coupling.analysis import figures

    seen = _labels(monkeypatch)
    p = np.random.default_rng(0).uniform(0, 3, (20, 3))
    mob = np.arange(20) % 2 == 0
    figures.configurations([(0.0, p, mob)], tmp_path / "configurations.png")
    assert seen["configurations.png"] == [
        ("x (down slope) [model units]", "z (normal to slope) [model units]"),
        ("x (down slope) [model units]", "y (across slope) [model units]")]
