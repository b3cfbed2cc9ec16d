"""The measured runs of docs/model/terrain.md: a planar DEM against the plane frame; the hillslope.

``--docs`` writes two tables of docs/model/terrain.md, "Measured":

* ``terrain-planar``: the three coupled runs of
  ``tests/test_terrain_run.py::test_planar_dem_reproduces_the_plane_frame_and_turns_with_azimuth``
  (the same scenes: Simulation 1's block at 8 x 3 x 3 on a 60 degree slope, k_sigma = 0, 1500
  steps, seed 3; the plane frame, and a planar DEM with cells of 0.5, a NODATA wall column
  up-slope and wall rows at the sides, turned 0 and 90 degrees in azimuth): first trigger,
  triggered fraction, the mean velocity down the slope at the end (the plane frame's v_x, the
  DEM's along its fall line);
* ``terrain-hillslope``: ``rainslide run examples/hillslope.toml`` (this checkout's code,
  ``python -m coupling run``; the grids are the committed ones that
  ``examples/make_hillslope.py`` writes): particles, first trigger, triggered fraction, steps,
  the run's wall and user CPU time (the load average before it), the particles that left the
  domain, and the final deposit from ``runout/final_thickness.asc`` (volume-weighted centroid
  of the cell centres in x from the grid's west edge, the front = the easternmost deposit cell's
  centre, the volume's share on the valley floor x > 30 m).

The runs go to ``benchmarks/results/terrain_runs/``; writes
``benchmarks/results/terrain_runs.json``. The full-block runs of the page (3000 particles, 10^5
steps) are ``benchmarks/terrain_full.py``'s (~3 min each at load ~3).

    python benchmarks/terrain_runs.py [--docs]  # ~30 s on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from coupling.io.grids import Grid, read_asc, write_asc
from coupling.run.driver import run
from coupling.scene.files import load_scene, loads_scene

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/terrain_runs.py --docs"
OUT = doc_tables.RESULTS / "terrain_runs"
DOC = doc_tables.DOCS / "model" / "terrain.md"
BLOCK = (8, 3, 3)
STEPS = 1500
VALLEY_X = 30.0
# the scene of tests/test_terrain_run.py (RUN)
RUN = """
[scene]
mode = "coupled"
seed = 3
[rain]
a = 1.0
duration = 1.0
[hydro]
beta = 2.5
D = 100.0
L = {L}
nz = 30
k_sigma = 0.0
[particles]
kind = "simulation1"
{particles}
[dem]
steps = {steps}
max_kinetic_energy = 10.0
{dem}
[coupling]
exchange_interval = 10
[output]
timeseries_every = 10
snapshot_interval = 150
checkpoint_interval = 0
columns_every = 20
write = ["timeseries", "triggers", "snapshots", "columns"]
{terrain}
"""


def plane_run(block: tuple[int, int, int] = BLOCK, steps: int = STEPS, out: Path = OUT
              ) -> dict:
    """tests/test_terrain_run.py::_plane_run (block and steps as given) into out/plane."""
    nx, ny, nz = block
    text = RUN.format(L=float(nz), particles=f"nx = {nx}\nny = {ny}\nnz = {nz}",
                      steps=steps, dem="slope_deg = 60.0", terrain="")
    return run(loads_scene(text, "plane.toml"), out / "plane", overwrite=True)


def terrain_run(turns: int, block: tuple[int, int, int] = BLOCK, steps: int = STEPS,
                out: Path = OUT) -> dict:
    """tests/test_terrain_run.py::_terrain_run: the block on a planar DEM at 60 degrees towards
    +x, turned by turns x 90 degrees (block and steps as given), into out/terrain{turns}/run."""
    nx, ny, nz = block
    c, phi = 0.5, math.radians(60.0)
    rx, ry = int(round(nx * math.cos(phi) / c)), int(round(ny / c))
    gx, gy = 1 + rx + 2 * nx, ry + 2
    z = -math.tan(phi) * np.tile((np.arange(gx) - 0.5) * c, (gy, 1))
    z[:, 0] = z[0, :] = z[-1, :] = np.nan
    rel = np.zeros((gy, gx))
    rel[1:-1, 1:1 + rx] = 1.0
    d = out / f"terrain{turns}"
    d.mkdir(parents=True, exist_ok=True)
    write_asc(d / "terrain.asc", Grid(np.rot90(z, -turns), 0.0, 0.0, c))
    write_asc(d / "release.asc", Grid(np.rot90(rel, -turns), 0.0, 0.0, c))
    terrain = ('[terrain]\nfile = "terrain.asc"\nrelease = "release.asc"\n'
               f"thickness = {nz / math.cos(phi) + 1e-9}\nscale = 1.0\n")
    (d / "scene.toml").write_text(RUN.format(L=float(nz), particles="", steps=steps, dem="",
                                             terrain=terrain))
    return run(load_scene(d / "scene.toml"), d / "run", overwrite=True)


def planar() -> dict:
    out = {"plane frame": plane_run(), "planar DEM, azimuth 0": terrain_run(0),
           "planar DEM, azimuth 90°": terrain_run(1)}
    for name, s in out.items():
        if s["status"] != "completed":
            raise SystemExit(f"{name}: {s['status']}: {s['message']}")
    return {name: run_result(s, fall)
            for (name, s), fall in zip(out.items(), (None, (1.0, 0.0), (0.0, 1.0)), strict=True)}


def run_result(s: dict, fall: tuple[float, float] | None) -> dict:
    """The numbers of one run's summary: the mean velocity down the slope at the end is the
    plane frame's v_x (fall None), a DEM's along its fall line (the horizontal direction fall,
    60 degrees below the horizontal)."""
    v = s["final_mean_velocity"]
    down = v[0] if fall is None else \
        (v[0] * fall[0] + v[1] * fall[1]) * 0.5 - v[2] * math.sqrt(3) / 2
    return {"first_trigger_time": s["first_trigger_time"],
            "triggered_fraction": s["triggered_fraction"],
            "n_particles": s["n_particles"], "down_slope_velocity": float(down),
            "left_domain": s.get("left_domain", 0), "wall_time": s["wall_time"]}


def planar_rows(res: dict) -> list[list[str]]:
    rows = []
    for name, r in res.items():
        n = r["n_particles"]
        v = f"{r['down_slope_velocity']:.4f}" + (" (v_x)" if name == "plane frame" else "")
        rows.append([name, f"{r['first_trigger_time']:g}",
                     f"{r['triggered_fraction']:.3f} ({round(r['triggered_fraction'] * n)} of "
                     f"{n})", v])
    return rows


def hillslope() -> dict:
    """rainslide run examples/hillslope.toml, timed as a child process."""
    out = OUT / "hill"
    load = doc_tables.load_average()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = doc_tables.run_python("-m", "coupling", "run", "examples/hillslope.toml", "--out",
                                 str(out), "--overwrite", "-q", stdout=subprocess.DEVNULL)
    user = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - before.ru_utime
    s = json.loads((out / "summary.json").read_text())
    g = read_asc(out / "runout" / "final_thickness.asc")
    h = np.nan_to_num(g.values)
    x = np.tile(g.cellsize * (np.arange(g.shape[1]) + 0.5), (g.shape[0], 1))
    return {"n_particles": s["n_particles"], "first_trigger_time": s["first_trigger_time"],
            "triggered_fraction": s["triggered_fraction"], "steps": s["steps"],
            "time": s["time"], "status": s["status"], "left_domain": s.get("left_domain", 0),
            "wall_s": wall, "user_s": user, "load_before": load,
            "centroid_x_m": float((x * h).sum() / h.sum()), "front_x_m": float(x[h > 0].max()),
            "valley_share": float(h[x > VALLEY_X].sum() / h.sum())}


def hill_rows(r: dict) -> list[list[str]]:
    load = r["load_before"].split(",")[0]
    return [[str(r["n_particles"]), f"t = {r['first_trigger_time']:g}",
             f"{100 * r['triggered_fraction']:.0f} %", f"{r['steps']} (t = {r['time']:g})",
             f"{r['wall_s']:.1f} s / {r['user_s']:.1f} s (load {load})", str(r["left_domain"]),
             f"centroid {r['centroid_x_m']:.1f} m, front {r['front_x_m']:.1f} m, "
             f"{100 * r['valley_share']:.0f} % of its volume on the valley floor (x > 30 m)"]]


PLANAR_HEADER = ["run", "first trigger", "triggered fraction", "down-slope mean v at the end"]
HILL_HEADER = ["particles", "first trigger", "triggered", "steps", "wall / user CPU",
               "left the domain", "final deposit"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    load = doc_tables.load_average()
    t0 = time.perf_counter()
    hill = hillslope()  # first: its wall time is in the table
    load_planar = doc_tables.load_average()
    plan = planar()
    wall = time.perf_counter() - t0
    prows, hrows = planar_rows(plan), hill_rows(hill)
    print(doc_tables.markdown_table(PLANAR_HEADER, prows))
    print()
    print(doc_tables.markdown_table(HILL_HEADER, hrows))
    print(f"\nwall time {wall:.0f} s")
    doc_tables.save_json("terrain_runs.json", {"planar": plan, "hillslope": hill,
                                               "wall_time_s": wall}, load)
    if args.docs:
        doc_tables.write_table(DOC, "terrain-planar", prows, PLANAR_HEADER, COMMAND,
                               doc_tables.caption(load=load_planar))
        doc_tables.write_table(DOC, "terrain-hillslope", hrows, HILL_HEADER, COMMAND,
                               doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
