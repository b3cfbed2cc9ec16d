"""Cost of one particle step of ``dem.Simulation`` in the configurations of the paper's scenes.

Regenerates the table ``dem-step-cost`` of docs/model/performance.md (``--docs`` writes it
there; ``--large --docs`` for all its rows): wall and
CPU microseconds per step (CPU = ``time.process_time``, all threads of the process) of
``sim.step(steps)`` after a warm-up (compilation) of 10 steps, for

* Simulation 1's grid (``dem.initial.simulation1(20, 15, 10)``, N = 3000, eq. 10, Euler) with
  every component on and triggering off (everything slides);
* the same with triggering on and no water (everything rests: the pair-sum reuse);
* the same particles with the throughput benchmark's minimal config (pair force only);
* Simulation 2's grid (``simulation2(20, 15, 10)``, eq. 11, Table 2), triggering off, with each
  integrator (euler, heun, verlet);
* with ``--large``: the minimal config at N = 3e4 and 3e5 (fewer steps).

The path (serial below 1500 particles, threads above on the CPU) is dem's default;
``RAINSLIDE_THREADS=1`` gives the per-core figure. Numbers move with the machine's load.

    python benchmarks/dem_step_cost.py [--steps 2000] [--large] [--docs]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import dem

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

HEADER = ["case", "CPU µs / step", "particle-steps / CPU s"]
COMMAND = "RAINSLIDE_THREADS=1 python benchmarks/dem_step_cost.py --large --docs"

MINIMAL = dict(gravity=False, base=False, walls=False, triggering=False, friction=False,
               water=False, gamma=0.0)


def cases(large: bool):
    s1 = dem.initial.simulation1(20, 15, 10, seed=1)
    s2 = dem.initial.simulation2(20, 15, 10, seed=1)
    yield "Sim 1 grid, all on, triggering off (all slide), euler", s1, dem.DEMConfig(
        triggering=False), "euler", 1
    yield "Sim 1 grid, all on, at rest (triggering on, dry), euler", s1, dem.DEMConfig(), \
        "euler", 1
    yield "Sim 1 grid, minimal config (pair force only), euler", s1, dem.DEMConfig(**MINIMAL), \
        "euler", 1
    for integ in ("euler", "heun", "verlet"):
        yield f"Sim 2 grid (eq. 11, Table 2), triggering off, {integ}", s2, \
            dem.DEMConfig.table2(triggering=False), integ, 1
    if large:
        yield "N = 3e4, minimal config, euler", dem.initial.simulation1(50, 30, 20, seed=1), \
            dem.DEMConfig(**MINIMAL), "euler", 10
        yield "N = 3e5, minimal config, euler", dem.initial.simulation1(100, 60, 50, seed=1), \
            dem.DEMConfig(**MINIMAL), "euler", 100


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="timed steps at N = 3000")
    ap.add_argument("--large", action="store_true", help="add N = 3e4 and 3e5")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args(argv)
    load = doc_tables.load_average()
    rows = []
    print("| case | N | path | wall µs / step | CPU µs / step | particle-steps / CPU s |")
    print("|---|---|---|---|---|---|")
    for name, (x, r, m), config, integ, div in cases(args.large):
        sim = dem.Simulation(x, r, m, config, integrator=integ)
        sim.step(10)  # compile + warm up
        n = max(args.steps // div, 10)
        w, c = time.perf_counter(), time.process_time()
        sim.step(n)
        w, c = (time.perf_counter() - w) / n, (time.process_time() - c) / n
        path = getattr(sim, "path", "?")  # (the first release's Simulation has none)
        print(f"| {name} | {len(m)} | {path} | {w * 1e6:.0f} | {c * 1e6:.0f} | "
              f"{len(m) / c:.2e} |", flush=True)
        label = name if name.startswith("N =") else f"N = {len(m)}, {name}"
        rows.append([f"{label} ({path} path)", f"{c * 1e6:.0f}", f"{len(m) / c:.2e}"])
    if args.docs:
        threads = os.environ.get("RAINSLIDE_THREADS", "unset (dem's default)")
        cap = doc_tables.caption(f"RAINSLIDE_THREADS={threads}; {args.steps} steps at N = 3000;"
                                 " measured", load=load)
        doc_tables.write_table(doc_tables.DOCS / "model" / "performance.md", "dem-step-cost",
                               rows, HEADER, COMMAND, cap)


if __name__ == "__main__":
    main()
