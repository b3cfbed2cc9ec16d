"""Orders and per-step cost of the FiPy ("fipy") and scikit-fem ("skfem") backends of eq. (2).

Regenerates the tables of docs/model/hydrology.md, "Measured orders and cost" (``--docs`` writes
tables 1 and 2 there, ``fv-fe-space-orders`` and ``fv-fe-time-orders``; 3 and 4 are quoted in
its text):

1. space order: PowerLaw D = z^-1/2, noise amplitude 2, alpha = 0.75, beta = 2.5, rain ends at
   t = 0.1, outputs t = 0.05, 0.1, 0.2, dt = 2e-3; error against the same backend at nz = 512
   (max over nodes and outputs), nz = 8 ... 128;
2. time order: the same forcing with alpha = 0.5, beta = 2, rain ends at t = 0.13 inside the
   run, nz = 20, t_end = 0.3, n = 10 ... 160 steps against n = 2560;
3. against "analytic": D = 1, alpha = 0.75, beta = 2.5, d = 0.2, d_rate = 0.3, rain ends at
   t = 0.13, outputs up to t = 0.3 (after the rain), dt = 1e-3, nz = 10 ... 80;
4. wall time per step at nz = 100, D = 100, beta = 2.5 (Table 1), with noise, best of 3
   (``Solution.stats["wall_time"] / steps``; noisy on a shared machine).

Variants: fipy (cached system, the default), skfem (lumped mass, the default) and skfem with
the consistent mass (``lumped=False``); abm for comparison. Prints markdown tables.

    python benchmarks/fv_fe_orders.py [--docs]  # ~30 s on 2 cores
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hydro import FractalProblem, Noise, PowerLaw, solve

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/fv_fe_orders.py --docs"

VARIANTS = [("abm", {}), ("fipy", {}), ("skfem", {}), ("skfem", {"lumped": False})]


def order(ns, errs) -> float:
    """Least-squares slope of log(error) against log(n), sign flipped."""
    return float(-np.polyfit(np.log(ns), np.log(errs), 1)[0])


def label(method: str, options: dict) -> str:
    if method == "skfem" and not options:
        return "skfem (lumped, default)"
    return method + "".join(f" `{k}={v}`" for k, v in options.items())


def table(title: str, head: str, ns, rows) -> tuple[list[str], list[list[str]]]:
    """Print the errors per backend and level with their order; return (header, rows)."""
    header = ["backend", f"{head}={ns[0]}", *(str(n) for n in ns[1:]), "order"]
    cells = [[name, *(f"{e:.2e}" for e in errs), f"{order(ns, errs):.2f}"]
             for name, errs in rows]
    print(f"\n{title}\n")
    print(doc_tables.markdown_table(header, cells))
    return header, cells


def space() -> tuple[list[str], list[list[str]]]:
    p = FractalProblem(L=1.0, D=PowerLaw(1.0, 0.5), alpha=0.75, beta=2.5, a=1.0, d=0.2,
                       d_rate=0.5, noise=Noise(2.0, seed=3), rain_duration=0.1)
    ns = np.array([8, 16, 32, 64, 128])
    rows = []
    for m, o in VARIANTS:
        kw = dict(dt=2e-3, t_eval=[0.05, 0.1, 0.2], **o)
        ref = solve(p, 0.2, method=m, nz=512, **kw).theta
        errs = [np.abs(solve(p, 0.2, method=m, nz=int(n), **kw).theta - ref[:, ::512 // n]).max()
                for n in ns]
        rows.append((label(m, o), errs))
    return table("Space (PowerLaw D, noise, alpha 0.75, beta 2.5; reference nz = 512)", "nz", ns,
                 rows)


def time_order() -> tuple[list[str], list[list[str]]]:
    p = FractalProblem(L=1.0, D=PowerLaw(1.0, 0.5), alpha=0.5, beta=2.0, a=1.0, d=0.2,
                       d_rate=0.5, noise=Noise(2.0, seed=3), rain_duration=0.13)
    ns = np.array([10, 20, 40, 80, 160])
    rows = []
    for m, o in VARIANTS:
        kw = dict(nz=20, t_eval=[0.1, 0.2, 0.3], **o)
        ref = solve(p, 0.3, method=m, dt=0.3 / 2560, **kw).theta
        errs = [np.abs(solve(p, 0.3, method=m, dt=0.3 / n, **kw).theta - ref).max() for n in ns]
        rows.append((label(m, o), errs))
    return table("Time (alpha 0.5, beta 2, rain ends at 0.13, nz = 20; reference n = 2560)", "n",
                 ns, rows)


def against_analytic() -> None:
    p = FractalProblem(L=1.0, D=1.0, alpha=0.75, beta=2.5, a=1.0, d=0.2, d_rate=0.3,
                       rain_duration=0.13)
    ns = np.array([10, 20, 40, 80])
    rows = []
    for m, o in VARIANTS:
        errs = []
        for n in ns:
            kw = dict(nz=int(n), dt=1e-3, t_eval=[0.1, 0.13, 0.2, 0.3])
            ref = solve(p, 0.3, method="analytic", **kw).theta
            errs.append(np.abs(solve(p, 0.3, method=m, **kw, **o).theta - ref).max())
        rows.append((label(m, o), errs))
    table("Against the series (alpha 0.75, beta 2.5, across the rain end, dt = 1e-3)", "nz", ns,
          rows)


def cost() -> None:
    p = FractalProblem(L=1.0, D=100.0, alpha=1.0, beta=2.5, a=1.0, d=0.0, noise=Noise(1.0))
    print("\nWall time per step (nz = 100, D = 100, beta = 2.5, noise; best of 3)\n")
    print("| backend | ms / step |\n|---|---|")
    runs = [(m, o, 2000) for m, o in VARIANTS] + [("fipy", {"cache": False}, 200)]
    for m, o, n in runs:
        best = np.inf
        for _ in range(3):
            s = solve(p, n * 1e-3, method=m, nz=100, dt=1e-3, **o)
            best = min(best, s.stats["wall_time"] / s.stats["steps"])
        print(f"| {label(m, o)} | {best * 1e3:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    space_table = space()
    time_table = time_order()
    against_analytic()
    cost()
    if args.docs:
        doc = doc_tables.DOCS / "model" / "hydrology.md"
        cap = doc_tables.caption(load=load)
        doc_tables.write_table(doc, "fv-fe-space-orders", space_table[1], space_table[0],
                               COMMAND, cap)
        doc_tables.write_table(doc, "fv-fe-time-orders", time_table[1], time_table[0],
                               COMMAND, cap)


if __name__ == "__main__":
    main()
