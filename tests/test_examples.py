"""The examples run in the suite, on a small setting, and print what is physically true.

- ``examples/first_trigger_sweep.py --quick`` (the script as a user runs it): its two printed
  tables of first trigger times are parsed; every entry is a finite positive time, a steeper
  slope triggers earlier (the Mohr-Coulomb margin of eq. (9) shrinks as g sin(phi) grows and
  g cos(phi) tan(phi') falls), the two tables agree where they describe the same scene
  (alpha = 1, beta = 2), alpha < 1 delays a trigger that comes after t = 1 (the hydrology
  runs in t* = t^alpha < t there), and the JSON it writes holds the printed numbers.
- every scene ``examples/*.toml`` loads and runs 200 steps to completion.
- every sweep ``examples/sweeps/*.toml`` loads and resolves each of its points.

The README's Python snippets run in tests/test_readme.py.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coupling.run.driver import run
from coupling.scene.files import load_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCENES = sorted(EXAMPLES.glob("*.toml"))
SWEEPS = sorted((EXAMPLES / "sweeps").glob("*.toml"))


def _terrain_ready() -> bool:
    """The particle side of issue 14 is there (DEMConfig.terrain, dem.initial.on_terrain)."""
    import dataclasses

    import dem.config
    import dem.initial

    return hasattr(dem.initial, "on_terrain") and "terrain" in {
        f.name for f in dataclasses.fields(dem.config.DEMConfig)}


def _example_module(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _tables(stdout: str) -> dict[str, dict[float, list[float | None]]]:
    """The printed tables: {"alpha": {x: [time per slope]}, "beta": {...}} and the slopes."""
    tables: dict = {}
    current = None
    for line in stdout.splitlines():
        m = re.match(r"first trigger time vs (alpha|beta) ", line)
        if m:
            current = tables.setdefault(m.group(1), {})
            continue
        cells = line.split()
        if current is None or not cells:
            continue
        if cells[0] in ("alpha", "beta"):
            current["slopes"] = [float(c) for c in re.findall(r"slope (\S+)", line)]
            continue
        if line.startswith("wrote "):
            current = None
            continue
        current[float(cells[0])] = [None if c == "never" else float(c) for c in cells[1:]]
    return tables


def test_first_trigger_sweep_quick(tmp_path):
    mod = _example_module("first_trigger_sweep")
    out = tmp_path / "sweep"
    proc = subprocess.run([sys.executable, str(EXAMPLES / "first_trigger_sweep.py"), "--quick",
                           "--out", str(out)], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    tables = _tables(proc.stdout)
    assert set(tables) == {"alpha", "beta"}, proc.stdout
    for name, xs in (("alpha", mod.QUICK_ALPHAS), ("beta", mod.QUICK_BETAS)):
        t = tables[name]
        assert t.pop("slopes") == list(mod.SLOPES)
        assert sorted(t) == sorted(xs), proc.stdout
        for x, row in t.items():
            assert len(row) == len(mod.SLOPES)
            assert all(v is not None and math.isfinite(v) and v > 0 for v in row), (name, x)
            # a steeper slope triggers earlier
            assert all(a > b for a, b in zip(row, row[1:], strict=False)), (name, x, row)
    # alpha = 1, beta = 2 is one scene in both tables
    assert tables["alpha"][1.0] == tables["beta"][2.0]
    # the first trigger waits for the infiltration (t > 1), where t^0.6 < t: later at 0.6
    assert all(v > 1 for v in tables["alpha"][1.0])
    assert all(s < f for s, f in zip(tables["alpha"][1.0], tables["alpha"][0.6], strict=True))
    # the files it says it wrote, with the printed numbers
    data = json.loads((out / "first_trigger_sweep.json").read_text())
    assert (out / "first_trigger_sweep.png").stat().st_size > 1000
    assert data["grid"] == list(mod.QUICK_GRID)
    for name in ("alpha", "beta"):
        for i, x in enumerate(data[f"{name}s"]):
            printed = tables[name][x]
            stored = [data[name][str(s)][i] for s in mod.SLOPES]
            assert stored == pytest.approx(printed, abs=5e-5)


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_example_scene_runs(path, tmp_path):
    if "\n[terrain]" in path.read_text() and not _terrain_ready():
        pytest.skip("a [terrain] scene needs dem.DEMConfig.terrain and dem.initial.on_terrain")
    scene = load_scene(path).with_steps(200)
    p = scene.resolved["particles"] if "particles" in scene.resolved else None
    summary = run(scene, tmp_path / "run")
    assert summary["status"] == "completed", summary.get("message")
    assert summary["steps"] == 200
    assert summary["time"] == pytest.approx(200 * scene.dt)
    if p is not None:
        if "terrain" in scene.resolved:  # the lattice of the release area
            assert summary["n_particles"] > 0
            assert 0 <= summary["left_domain"] <= summary["n_particles"]
        else:
            assert summary["n_particles"] == p["nx"] * p["ny"] * p["nz"]
        assert 0.0 <= summary["triggered_fraction"] <= 1.0
        v = summary["final_mean_velocity"]
        assert len(v) == 3 and all(math.isfinite(c) for c in v)
        t = summary["first_trigger_time"]
        assert t is None or 0 < t <= summary["time"] + 1e-12
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["status"] == "completed" and on_disk["steps"] == 200


@pytest.mark.skipif(not SWEEPS, reason="no examples/sweeps/*.toml")
@pytest.mark.parametrize("path", SWEEPS, ids=[p.name for p in SWEEPS])
def test_example_sweep_resolves_every_point(path):
    from coupling.sweep.spec import load_sweep

    spec = load_sweep(path)
    scenes = spec.resolve_points()
    assert len(scenes) == len(spec.points) > 0
    grid = [list(v) for v in spec.vary.values() if isinstance(v, list)]
    if spec.mode == "grid" and len(grid) == len(spec.vary):
        assert len(scenes) == math.prod(len(v) for v in grid)
    # what the file's comment says it holds ("24 first-trigger points")
    m = re.search(r"(\d+) first-trigger points", path.read_text())
    if m:
        assert len(scenes) == int(m.group(1))
        assert all(s.mode == "first_trigger" for s in scenes)
    # the figures' sweeps are the grid of examples/first_trigger_sweep.py
    mod = _example_module("first_trigger_sweep")
    axis = {"fig19.toml": ("hydro.alpha", mod.ALPHAS), "fig20.toml": ("hydro.beta", mod.BETAS)}
    if path.name in axis:
        key, xs = axis[path.name]
        sec, name = key.split(".")
        got = {(s.resolved["dem"]["slope_deg"], s.resolved[sec][name]) for s in scenes}
        assert got == set(itertools.product(mod.SLOPES, xs))


def test_trigrs_synthetic_example_is_generated_and_runs(tmp_path):
    """examples/trigrs_synthetic/ is what examples/make_trigrs_synthetic.py writes (byte for
    byte), and ``rainslide trigrs`` runs it (the README's command) to its maps."""
    from coupling import cli
    from coupling.io.grids import read_asc

    spec = importlib.util.spec_from_file_location(
        "make_trigrs_synthetic", EXAMPLES / "make_trigrs_synthetic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.write(tmp_path / "gen")
    here = EXAMPLES / "trigrs_synthetic"
    names = sorted(p.name for p in here.iterdir())
    assert names == sorted(p.name for p in (tmp_path / "gen").iterdir())
    for n in names:
        assert (here / n).read_bytes() == (tmp_path / "gen" / n).read_bytes(), n
    out = tmp_path / "runs" / "trigrs"
    assert cli.main(["trigrs", str(here / "tr_in.txt"), "--out", str(out), "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "done" and summary["method"] == "iverson"
    assert summary["output_times"] == [21600.0, 43200.0, 86400.0]
    below = summary["cells_fs_below_1"]
    assert below[0] == 0 < below[1] < below[2] < 30 * 40  # the storm's 30 mm/h fails cells
    fs = read_asc(out / "maps" / "fs_min_3.asc").values
    assert fs.shape == (30, 40) and int(np.sum(fs < 1)) == below[2]


def test_runout_hillslope_example_is_generated(tmp_path):
    """examples/runout_hillslope/ is what examples/make_runout_hillslope.py writes (byte for
    byte); the chain itself runs in tests/test_runout_chain.py on smaller projects."""
    spec = importlib.util.spec_from_file_location(
        "make_runout_hillslope", EXAMPLES / "make_runout_hillslope.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.write(tmp_path)
    here = EXAMPLES / "runout_hillslope"
    names = sorted(p.name for p in here.iterdir())
    assert names == sorted(p.name for p in tmp_path.iterdir())
    for n in names:
        assert (here / n).read_bytes() == (tmp_path / n).read_bytes(), n
