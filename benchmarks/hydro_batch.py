"""Cost of one hydrology exchange interval: ColumnBatch against a loop over single columns.

One exchange interval = ``--steps`` steps of ``--dt`` (default 100 steps of dt* = 1e-3, i.e.
0.1 time units for alpha = 1, the DEM's 100 steps of 1e-3 between two water updates) of eq.
(2) with noise, so every column differs and must be integrated (nz = 50, corrector "solve").

* ``batch``: :class:`hydro.ColumnBatch` with 10^3 and 10^4 columns (one tridiagonal factor
  per step size, all columns as right-hand sides, noise evaluated for the whole block).
* ``loop`` (the peer): the same columns one at a time through the public single-column path
  ``hydro.solve(problem_i, method="abm")`` with ``noise.for_column(i)``, timed on a smaller
  count and extrapolated per column. The first columns of both are compared (same numbers).

    python benchmarks/hydro_batch.py                 # 1e3 and 1e4 columns, loop on 50
    python benchmarks/hydro_batch.py --loop 20 --ncols 1000

Prints a table and writes ``benchmarks/results/hydro_batch.json``. Wall times on the shared
2-core machine are noisy (other jobs run); the ratio, measured back to back in the same
process, is the number to read.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

import hydro

RESULTS = Path(__file__).resolve().parent / "results"


def _problem() -> hydro.FractalProblem:
    return hydro.FractalProblem(L=1.0, D=0.5, alpha=1.0, beta=2.5, a=1.0, d=0.1)


def time_batch(ncol: int, nz: int, dt: float, steps: int, noise: hydro.Noise,
               repeats: int) -> tuple[float, np.ndarray]:
    best = np.inf
    theta = None
    for _ in range(repeats):
        batch = hydro.ColumnBatch(_problem(), ncol, nz=nz, dt=dt, noise=noise)
        t0 = time.perf_counter()
        batch.advance(steps * dt)
        best = min(best, time.perf_counter() - t0)
        theta = batch.theta
    return best, theta


def time_loop(ncol: int, nz: int, dt: float, steps: int, noise: hydro.Noise
              ) -> tuple[float, np.ndarray]:
    out = []
    t0 = time.perf_counter()
    for i in range(ncol):
        pb = dataclasses.replace(_problem(), noise=noise.for_column(i))
        sol = hydro.solve(pb, steps * dt, method="abm", nz=nz, dt=dt, t_eval=[steps * dt])
        out.append(sol.theta[-1])
    return time.perf_counter() - t0, np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ncols", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--loop", type=int, default=50, help="columns timed in the peer loop")
    ap.add_argument("--nz", type=int, default=50)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    noise = hydro.Noise(0.05, seed=7)

    loop_s, loop_theta = time_loop(args.loop, args.nz, args.dt, args.steps, noise)
    per_col_loop = loop_s / args.loop
    rows = []
    for ncol in args.ncols:
        s, theta = time_batch(ncol, args.nz, args.dt, args.steps, noise, args.repeats)
        m = min(args.loop, ncol)
        diff = float(np.max(np.abs(theta[:m] - loop_theta[:m])))
        rows.append({"ncol": ncol, "batch_s": s, "batch_per_col_us": 1e6 * s / ncol,
                     "loop_extrapolated_s": per_col_loop * ncol,
                     "speedup": per_col_loop * ncol / s, "max_diff_vs_loop": diff})

    print(f"exchange interval: {args.steps} steps of dt*={args.dt}, nz={args.nz}, noise on, "
          f"corrector='solve'; loop peer timed on {args.loop} columns "
          f"({1e3 * per_col_loop:.2f} ms per column)")
    print(f"{'ncol':>7} {'batch [s]':>10} {'us/col':>8} {'loop (extrap.) [s]':>19} "
          f"{'speedup':>8} {'max|diff|':>10}")
    for r in rows:
        print(f"{r['ncol']:>7} {r['batch_s']:>10.3f} {r['batch_per_col_us']:>8.1f} "
              f"{r['loop_extrapolated_s']:>19.2f} {r['speedup']:>8.1f} "
              f"{r['max_diff_vs_loop']:>10.1e}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "hydro_batch.json"
    out.write_text(json.dumps({
        "config": vars(args), "loop_columns": args.loop, "loop_s": loop_s,
        "loop_per_col_s": per_col_loop, "rows": rows,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "note": "shared 2-core machine, wall times noisy"},
    }, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
