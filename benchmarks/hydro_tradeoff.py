"""Accuracy against cost of the infiltration backends, and the batched-column exchange cost.

Part 1 (Pareto): one Fig. 2 case of eq. (2) with an analytic solution (eq. (5), corrected:
beta = 2, alpha = 1/2, constant D, theta(0, t) = a t, bottom d_rate t) solved by every backend
variant at several resolutions (dt proportional to dz*; the explicit abm correctors use
dt* = 0.35 dz*^2 / D, inside their stability limits 0.5 (pece) and 0.4 (iterate)); max-norm
error against the series vs wall time (best of ``--repeat``), one line per backend/variant.

Part 2 (exchange interval): the cost of one coupling exchange interval (100 steps of
dt = 1e-3, nz = 50) for 10^3 and 10^4 columns advanced together by
``hydro.columns.ColumnBatch``, with and without noise, beside its peer: looping single-column
``hydro.solve(..., method="abm")`` calls, timed on a subset of columns and scaled per column.

Writes ``benchmarks/results/hydro_tradeoff.json`` and ``hydro_tradeoff.png``; prints tables.
The machine may be shared with other jobs: wall times are noisy (the script reports the best
of the repeats, and each JSON record carries the load average at the time). On an overloaded
machine a multi-threaded BLAS makes the noisy batch superlinear in the column count (measured:
9.9 s for 3000 columns against 0.53 s for 1000 at load 7 on 2 cores); run with
``OPENBLAS_NUM_THREADS=1`` for per-column-linear numbers (then 0.37 s, 1.0 s, 2.9 s for
10^3, 3x10^3, 10^4 columns). The thread settings are recorded in the JSON.

    python benchmarks/hydro_tradeoff.py            # full run (a few minutes)
    python benchmarks/hydro_tradeoff.py --quick    # smoke run (seconds)

``--docs`` writes table ``hydro-tradeoff`` of docs/model/verification.md (wall time per variant
at nz = 40 and nz = 320) and table ``exchange-cost`` of docs/model/hydrology.md (part 2);
``--docs --from-json`` rebuilds them from the stored ``hydro_tradeoff.json`` without rerunning.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import hydro
from hydro.verify import available_methods, max_error

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "OPENBLAS_NUM_THREADS=1 python benchmarks/hydro_tradeoff.py --repeat 1 --docs"
TRADEOFF_HEADER = ["variant", "nz = 40: wall (error)", "nz = 320: wall (error)"]
EXCHANGE_HEADER = ["columns", "batch", "per column-step", "against the loop"]

RESULTS = Path(__file__).resolve().parent / "results"

# the Pareto problem: a Fig. 2-like case (alpha = 1/2) with a bottom that moves
PROBLEM = hydro.FractalProblem(L=1.0, D=0.05, alpha=0.5, beta=2.0, a=0.04, d_rate=0.01)
T_END = 10.0
T_EVAL = np.array([1.0, 2.5, 5.0, 10.0])


def _variants(problem) -> list[tuple[str, str, dict, bool]]:
    """(label, method, options, explicit) for every installed backend variant."""
    out = []
    for m in available_methods(problem):
        if m == "analytic":
            continue
        if m == "abm":
            out += [("abm solve", "abm", {"corrector": "solve"}, False),
                    ("abm iterate", "abm", {"corrector": "iterate"}, True),
                    ("abm pece", "abm", {"corrector": "pece"}, True)]
        elif m == "skfem":
            out += [("skfem", "skfem", {}, False),
                    ("skfem consistent", "skfem", {"lumped": False}, False)]
        else:
            out.append((m, m, {}, False))
    return out


def _timed(fn, repeat: int):
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def pareto(levels, repeat: int) -> list[dict]:
    """Error vs wall time for each backend variant and resolution."""
    p = PROBLEM
    rows = []
    for label, method, opts, explicit in _variants(p):
        try:  # warm-up: imports and first-call caches are not part of the timing
            hydro.solve(p, T_END, method=method, nz=levels[0], dt=T_END / 4, t_eval=[T_END],
                        **opts)
        except ValueError:
            pass
        for nz in levels:
            if explicit and nz > 160:  # dt* ~ h*^2: 10^5 steps, minutes, and no new information
                continue
            h = p.L_star / nz
            dt = 0.35 * h**2 / float(p.D) if explicit else 2.0 / nz
            # in t* = t^alpha the step is T^alpha / n; the explicit limit is on dt*
            if explicit:
                n = int(np.ceil(T_END**p.alpha / dt))
                dt = T_END / n
            try:
                wall, sol = _timed(lambda m=method, nz=nz, dt=dt, o=opts: hydro.solve(
                    p, T_END, method=m, nz=nz, dt=dt, t_eval=T_EVAL, **o), repeat)
            except ValueError as err:
                logging.warning("%s nz=%d dt=%g refused: %s", label, nz, dt, err)
                continue
            ref = hydro.solve(p, T_END, method="analytic", nz=nz, dt=T_END, t_eval=T_EVAL)
            rows.append({"variant": label, "nz": nz, "dt": dt, "steps": sol.stats["steps"],
                         "error": max_error(sol, ref), "wall_time": wall,
                         "load": os.getloadavg()[0]})
    return rows


def exchange(ncols, steps: int, subset: int, repeat: int) -> list[dict]:
    """One exchange interval (``steps`` steps) for batched columns vs looped single solves."""
    from hydro.columns import ColumnBatch

    dt, nz = 1e-3, 50  # dt is the step in t* = t^alpha (ColumnBatch's convention)
    p = hydro.FractalProblem(L=1.0, D=0.05, alpha=0.75, beta=2.2, a=0.5, d_rate=0.01)
    t_int = (steps * dt) ** (1 / p.alpha)  # physical length of the interval: `steps` steps
    noises = {"no noise": None, "noise": hydro.Noise(amplitude=0.1, seed=1)}
    rows = []
    for nname, noise in noises.items():
        # the peer: single-column solves of the same interval (same steps), scaled per column
        def loop(noise=noise):
            for i in range(subset):
                q = p if noise is None else hydro.FractalProblem(
                    **{**_fields(p), "noise": noise.for_column(i)})
                hydro.solve(q, t_int, method="abm", nz=nz, dt=t_int / steps, t_eval=[t_int])

        loop()  # warm-up (imports, caches)
        wall_loop, _ = _timed(loop, repeat)
        per_col = wall_loop / subset
        for ncol in ncols:
            def batch(ncol=ncol, noise=noise):
                b = ColumnBatch(p, ncol, nz=nz, dt=dt, noise=noise)
                t0 = time.perf_counter()
                b.advance(t_int)
                wall = time.perf_counter() - t0
                assert b.steps == steps, (b.steps, steps)
                return wall

            wall = min(batch() for _ in range(repeat))
            rows.append({"noise": nname, "ncol": ncol, "steps": steps, "nz": nz, "dt": dt,
                         "batch_s": wall, "batch_per_col_step_us": 1e6 * wall / ncol / steps,
                         "loop_s_scaled": per_col * ncol, "loop_subset": subset,
                         "speedup": per_col * ncol / wall, "load": os.getloadavg()[0]})
    return rows


def _fields(p) -> dict:
    return {k: getattr(p, k) for k in ("L", "D", "alpha", "beta", "a", "d", "d_rate",
                                       "rain_duration")}


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for label in dict.fromkeys(r["variant"] for r in rows):
        rr = [r for r in rows if r["variant"] == label]
        ax.loglog([r["wall_time"] for r in rr], [r["error"] for r in rr], "o-", label=label)
        for r in rr:
            ax.annotate(str(r["nz"]), (r["wall_time"], r["error"]), fontsize=6,
                        textcoords="offset points", xytext=(3, 3))
    ax.set_xlabel("wall time per solve [s] (best of repeats; shared machine, noisy)")
    ax.set_ylabel("max error vs eq. (5)")
    ax.set_title(f"beta=2, alpha={PROBLEM.alpha}, D={PROBLEM.D}, t_end={T_END}; labels: nz")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tradeoff_rows(pareto_rows: list[dict], coarse: int = 40, fine: int = 320) -> list[list[str]]:
    """Per variant the wall time (and error) at nz = coarse and nz = fine (else its finest)."""
    out = []
    for label in dict.fromkeys(r["variant"] for r in pareto_rows):
        by_nz = {r["nz"]: r for r in pareto_rows if r["variant"] == label}
        cells = []
        for nz in (coarse, fine):
            r = by_nz.get(nz)
            if r is not None:
                cells.append(f"{r['wall_time']:.2g} s ({r['error']:.1e})")
            else:
                last = by_nz[max(by_nz)]
                cells.append(f"(nz = {last['nz']}: {last['error']:.1e} in "
                             f"{last['wall_time']:.2g} s)")
        out.append([label, *cells])
    return out


def exchange_rows(ex: list[dict]) -> list[list[str]]:
    """Per column count and noise: the batch's wall time, per column-step, and the speed-up."""
    return [[f"{r['ncol']:,}" + (", no noise" if r["noise"] == "no noise" else ""),
             f"{r['batch_s']:.2g} s", f"{r['batch_per_col_step_us']:.2g} µs",
             f"{r['speedup']:.0f}× faster"] for r in ex]


def write_docs(out: dict, caption: str) -> None:
    """The two tables of this benchmark into docs/model/."""
    model = doc_tables.DOCS / "model"
    doc_tables.write_table(model / "verification.md", "hydro-tradeoff",
                           tradeoff_rows(out["pareto"]), TRADEOFF_HEADER, COMMAND, caption)
    if out["exchange"]:
        doc_tables.write_table(model / "hydrology.md", "exchange-cost",
                               exchange_rows(out["exchange"]), EXCHANGE_HEADER, COMMAND, caption)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: coarse levels, 10^2 cols")
    ap.add_argument("--repeat", type=int, default=None, help="timing repeats (best is kept)")
    doc_tables.add_docs_option(ap, from_json=True)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.from_json:
        js = RESULTS / "hydro_tradeoff.json" if args.from_json is True else args.from_json
        out = json.loads(Path(js).read_text())
        loads = [r["load"] for r in out["pareto"] + out["exchange"]]
        load = f"{min(loads):.1f}–{max(loads):.1f} (1 min)" if loads else None
        write_docs(out, doc_tables.stored_caption(js, load=load))
        return 0
    load = doc_tables.load_average()
    repeat = args.repeat or (1 if args.quick else 3)
    levels = (10, 20, 40) if args.quick else (10, 20, 40, 80, 160, 320)
    ncols = (100,) if args.quick else (1_000, 10_000)
    steps = 10 if args.quick else 100
    subset = 5 if args.quick else 20

    rows = pareto(levels, repeat)
    print(f"Pareto: {PROBLEM}, t_end={T_END}  (wall times noisy: shared machine)")
    print(f"{'variant':<14}{'nz':>6}{'steps':>8}{'error':>11}{'wall [s]':>11}")
    for r in rows:
        print(f"{r['variant']:<14}{r['nz']:>6}{r['steps']:>8}{r['error']:>11.2e}"
              f"{r['wall_time']:>11.4f}")
    try:
        ex = exchange(ncols, steps, subset, repeat)
    except ImportError as err:
        logging.warning("hydro.columns not available, exchange part skipped: %s", err)
        ex = []
    if ex:
        print(f"\nExchange interval: {steps} steps, nz=50, dt=1e-3; peer = looped hydro.solve "
              "on a subset, scaled per column")
        print(f"{'noise':<10}{'ncol':>7}{'batch [s]':>11}{'us/col/step':>13}{'loop [s]':>11}"
              f"{'speedup':>9}")
        for r in ex:
            print(f"{r['noise']:<10}{r['ncol']:>7}{r['batch_s']:>11.4f}"
                  f"{r['batch_per_col_step_us']:>13.3f}{r['loop_s_scaled']:>11.3f}"
                  f"{r['speedup']:>9.1f}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    threads = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                               "MKL_NUM_THREADS")}
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "blas_threads_env": threads},
           "quick": args.quick, "repeat": repeat, "pareto": rows, "exchange": ex,
           "note": "wall times measured on a shared machine: noisy"}
    js = RESULTS / ("hydro_tradeoff_quick.json" if args.quick else "hydro_tradeoff.json")
    js.write_text(json.dumps(out, indent=1))
    png = js.with_suffix(".png")
    _plot(rows, png)
    print(f"\nwrote {js} and {png}")
    if args.docs and not args.quick:
        blas = ", ".join(f"{k}={v}" for k, v in threads.items() if v) or "BLAS threads unset"
        write_docs(out, doc_tables.caption(f"{blas}, best of {repeat}; measured", load=load))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
