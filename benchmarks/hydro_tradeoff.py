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

Part 3 (``--tolerance``, alone): error control. (a) A sweep over rtol = 1e-2 .. 1e-5 for each
backend (one generated beta != 2 fractal column, one fractional column with the
Mittag-Leffler reference; :mod:`hydro.tolerance_cases`): the resolution ``hydro.solve(...,
rtol=)`` chose, its true error against the exact solution, its wall time (every level), the
cheapest fixed (nz, steps) of a ladder reaching the same true error, and today's default
(nz = 100, dt = 1e-3). (b) The claim study: ``--cases`` generated problems per backend at
rtol = 1e-4 (fractal: half with the rain ending inside the run; fractional: half with a
bottom jump d > 0): the fraction within the tolerance, the largest true / tol and relative
error. Writes ``benchmarks/results/hydro_tolerance.json``; ``--docs`` tables
``hydro-tolerance`` and ``hydro-tolerance-claim`` of docs/model/hydrology.md.

    OPENBLAS_NUM_THREADS=1 python benchmarks/hydro_tradeoff.py --tolerance --docs  # ~20 min
    python benchmarks/hydro_tradeoff.py --tolerance --quick                        # smoke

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
import math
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
ROOT_DOCS = Path(__file__).resolve().parent.parent / "docs" / "model"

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


# --- part 3: error control (hydro.solve(..., rtol=)) -----------------------------------------
TOLERANCE_COMMAND = "OPENBLAS_NUM_THREADS=1 python benchmarks/hydro_tradeoff.py --tolerance --docs"
TOLERANCE_HEADER = ["backend", "rtol", "nz × steps chosen", "true error / tol", "wall (levels)",
                    "cheapest fixed at that error", "default nz = 100, dt = 1e-3"]
CLAIM_HEADER = ["backend", "problems", "within tol", "max true / tol", "max true / estimate",
                "max relative error", "tolerance met", "mean wall"]
#: the sweep's problems: one generated column per kind (tolerance_cases, seeds fixed here)
SWEEP_RTOLS = (1e-2, 1e-3, 1e-4, 1e-5)
#: the fixed ladder searched for the cheapest resolution meeting an error (cells; steps per
#: cell below)
FIXED_NZ = (10, 20, 40, 80, 160, 320, 640, 1280, 2560)
FIXED_STEPS_PER_CELL = (0.5, 1, 2, 4, 8)


def _sweep_cases():
    from hydro.tolerance_cases import generate

    fractal = generate("fractal", 1, seed=101, rain_end=False)[0]
    fractional = generate("fractional", 1, seed=102, bottom_jump=False)[0]
    return [("abm", fractal), ("fipy", fractal), ("skfem", fractal), ("skfem-p2", fractal),
            ("caputo-abm", fractional)]


def _fixed(case, method, nz, steps, t_eval):
    from hydro.tolerance_cases import true_error

    t0 = time.perf_counter()
    sol = hydro.solve(case.problem, case.t_end, method=method, nz=nz,
                      dt=case.t_end / steps, t_eval=t_eval)
    wall = time.perf_counter() - t0
    return sol, wall, true_error(sol, case.problem, 0.0, 1.0).absolute


def cheapest_fixed(case, method, target: float, t_eval, budget_s: float = 60.0) -> dict | None:
    """The cheapest (wall time) fixed (nz, steps) of the ladder whose true max error is <=
    ``target``: every nz of FIXED_NZ with steps = c nz, c in FIXED_STEPS_PER_CELL, stopping a
    row at its first success (more steps only cost more)."""
    best = None
    spent = 0.0
    for c in FIXED_STEPS_PER_CELL:
        for nz in FIXED_NZ:
            steps = max(1, int(round(c * nz)))
            if nz * steps > 2.6e7 or spent > budget_s:
                break
            _, wall, err = _fixed(case, method, nz, steps, t_eval)
            spent += wall
            if err <= target:
                if best is None or wall < best["wall_time"]:
                    best = {"nz": nz, "steps": steps, "wall_time": wall, "error": err}
                break
    return best


def tolerance_sweep(rtols=SWEEP_RTOLS) -> list[dict]:
    """Per backend and rtol: the resolution solve chose, its true error against the exact
    solution, its wall time, and the cheapest fixed resolution reaching the same true error."""
    import warnings

    from hydro.tolerance import ToleranceWarning
    from hydro.tolerance_cases import true_error

    rows = []
    for method, case in _sweep_cases():
        t_eval = np.linspace(0.0, case.t_end, 101)
        _, dwall, derr = _fixed(case, method, 100, int(math.ceil(case.t_end / 1e-3 - 1e-9)),
                                t_eval)
        for rtol in rtols:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ToleranceWarning)
                sol = hydro.solve(case.problem, case.t_end, method=method, rtol=rtol)
            st = sol.stats
            err = true_error(sol, case.problem, rtol, st["atol"])
            best = cheapest_fixed(case, method, err.absolute, t_eval)
            rows.append({"method": method, "rtol": rtol, "problem": _fields(case.problem),
                         "t_end": case.t_end, "nz": st["nz"],
                         "steps": st["refinements"][-1]["steps"],
                         "levels": len(st["refinements"]), "wall_time": st["wall_time"],
                         "tolerance_met": st["tolerance_met"],
                         "error_estimate": st["error_estimate"], "atol": st["atol"],
                         "true_ratio": err.ratio, "true_error": err.absolute,
                         "true_relative": err.relative, "cheapest_fixed": best,
                         "default": {"wall_time": dwall, "error": derr},
                         "load": os.getloadavg()[0]})
            r = rows[-1]
            fixed = (f"{best['nz']}x{best['steps']} {best['wall_time']:.3f}s" if best
                     else "none in the ladder")
            print(f"{method:<11}{rtol:>8.0e}{r['nz']:>6}x{r['steps']:<7}"
                  f"{r['true_ratio']:>8.2f}{r['true_error']:>10.2e}{r['wall_time']:>9.3f}s "
                  f"({r['levels']})  fixed: {fixed}; default {derr:.2e} {dwall:.3f}s",
                  flush=True)
    return rows


def claim_study(n: int, rtol: float = 1e-4) -> list[dict]:
    """Per backend, ``n`` generated problems (fractal: half with the rain ending inside the
    run; fractional: with and without a bottom jump) at ``rtol``: the fraction within the
    tolerance, the largest true / tol, the largest relative error."""
    import warnings

    from hydro.tolerance import ToleranceWarning
    from hydro.tolerance_cases import generate, true_error

    fractal = generate("fractal", n, seed=201)
    fractional = generate("fractional", n, seed=202)
    rows = []
    for method, cases in (("abm", fractal), ("skfem", fractal), ("fipy", fractal),
                          ("skfem-p2", fractal), ("caputo-abm", fractional)):
        ratios, rels, met, walls, honest = [], [], [], [], []
        for case in cases:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ToleranceWarning)
                sol = hydro.solve(case.problem, case.t_end, method=method, rtol=rtol)
            err = true_error(sol, case.problem, rtol, sol.stats["atol"])
            ratios.append(err.ratio)
            rels.append(err.relative)
            met.append(bool(sol.stats["tolerance_met"]))
            honest.append(err.ratio / max(sol.stats["error_ratio"], 1e-300))
            walls.append(sol.stats["wall_time"])
        rows.append({"method": method, "rtol": rtol, "n": len(cases),
                     "within": float(np.mean(np.array(ratios) <= 1.0)),
                     "max_ratio": float(max(ratios)), "max_relative": float(max(rels)),
                     "max_true_over_estimate": float(max(honest)),
                     "met": float(np.mean(met)), "mean_wall": float(np.mean(walls)),
                     "ratios": ratios, "load": os.getloadavg()[0]})
        r = rows[-1]
        print(f"{method:<11} n={r['n']:<3} within {r['within']:.0%}  max true/tol "
              f"{r['max_ratio']:.2f}  true/est {r['max_true_over_estimate']:.2f}  max rel "
              f"{r['max_relative']:.2e}  met {r['met']:.0%}  "
              f"mean wall {r['mean_wall']:.2f}s", flush=True)
    return rows


def tolerance_rows(sweep: list[dict]) -> list[list[str]]:
    out = []
    for r in sweep:
        b = r["cheapest_fixed"]
        fixed = (f"{b['nz']} × {b['steps']}: {b['wall_time']:.2g} s" if b
                 else "none up to 2560 cells")
        d = r["default"]
        out.append([r["method"], f"{r['rtol']:.0e}", f"{r['nz']} × {r['steps']}",
                    f"{r['true_ratio']:.2f}" + ("" if r["tolerance_met"] else " (not met)"),
                    f"{r['wall_time']:.2g} s ({r['levels']})", fixed,
                    f"{d['error']:.1e} in {d['wall_time']:.2g} s"])
    return out


def claim_rows(claim: list[dict]) -> list[list[str]]:
    return [[r["method"], str(r["n"]), f"{r['within']:.0%}", f"{r['max_ratio']:.2f}",
             f"{r['max_true_over_estimate']:.2f}", f"{r['max_relative']:.1e}",
             f"{r['met']:.0%}", f"{r['mean_wall']:.2g} s"]
            for r in claim]


def run_tolerance(args) -> int:
    """Part 3 alone (``--tolerance``): the sweep and the claim study; JSON and tables."""
    load = doc_tables.load_average()
    rtols = (1e-2, 1e-4) if args.quick else SWEEP_RTOLS
    n = 2 if args.quick else args.cases
    print("Tolerance sweep: true error (at every output time t > 0, between the nodes) and "
          "wall time against rtol; cheapest fixed resolution at the same true error")
    sweep = tolerance_sweep(rtols)
    print(f"\nClaim study: {n} generated problems per backend at rtol = 1e-4")
    claim = claim_study(n)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
           "quick": args.quick, "sweep": sweep, "claim": claim,
           "note": "wall times measured on a shared machine: noisy"}
    js = RESULTS / ("hydro_tolerance_quick.json" if args.quick else "hydro_tolerance.json")
    js.write_text(json.dumps(out, indent=1, default=float))
    print(f"\nwrote {js}")
    if args.docs and not args.quick:
        cap = doc_tables.caption("Measured", load=load)
        doc = ROOT_DOCS / "hydrology.md"
        doc_tables.write_table(doc, "hydro-tolerance", tolerance_rows(sweep), TOLERANCE_HEADER,
                               TOLERANCE_COMMAND, cap)
        doc_tables.write_table(doc, "hydro-tolerance-claim", claim_rows(claim), CLAIM_HEADER,
                               TOLERANCE_COMMAND, cap)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: coarse levels, 10^2 cols")
    ap.add_argument("--repeat", type=int, default=None, help="timing repeats (best is kept)")
    ap.add_argument("--tolerance", action="store_true",
                    help="part 3 alone: the rtol sweep and the claim study (minutes)")
    ap.add_argument("--cases", type=int, default=20,
                    help="generated problems per backend in the claim study (--tolerance)")
    doc_tables.add_docs_option(ap, from_json=True)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.tolerance:
        return run_tolerance(args)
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
