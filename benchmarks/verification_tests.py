"""The numbers `tests/test_verification.py` measures (orders, error constant): abm, fipy, skfem.

Regenerates the table of docs/model/verification.md, "Measured (tests; ...)" (``--docs`` writes
table ``verification-tests`` there). The tests assert ranges and print nothing; this script
runs their cases (the problem theta(0, t) = a t, L = 1, D = 0.5, a = 1, T = 0.5, bottom
d_rate = 1 unless stated) and reports what they measure, next to the range each test asserts:

* ``test_space_order``: errors against the series (eq. 5) at nz = 5, 10, 20, 40, dt = T/400,
  outputs T/2, T: least-squares order;
* ``test_space_order_singular_power_law``: D = 0.5 z^-0.5, successive differences at
  nz = 10 ... 80: least-squares order;
* ``test_time_order``: nz = 20, n = 20 ... 160 steps against n = 1280 of the same backend, late
  window [T/2, T] (6 outputs) and early window t <= T/10 (5 outputs);
* ``test_backends_match_fourier_series``: at nz = 20, dt = T/20, the worst error / h*² against
  the series over the Fig. 2 cases (alpha = 1, 3/4, 1/2, 1/3 at beta = 2) and alpha = 1 at
  beta = 1.6, 2.5 (L = 2), bottoms theta = 0.5 (errors for t >= T/2) and theta = t.

abm with its default corrector "solve", skfem with its default lumped mass. Writes
``benchmarks/results/verification_tests.json``.

    python benchmarks/verification_tests.py [--docs]  # ~10 s on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import hydro
from hydro.verify import fit_order, max_error

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/verification_tests.py --docs"
L, D, A, T = 1.0, 0.5, 1.0, 0.5
BACKENDS = ("abm", "fipy", "skfem")
BOTTOMS = {"d": dict(d=0.5), "d_rate": dict(d_rate=1.0)}
FIG2 = [(alpha, 2.0, b) for alpha in (1.0, 0.75, 0.5, 1 / 3) for b in BOTTOMS] + \
    [(1.0, beta, b) for beta in (1.6, 2.5) for b in BOTTOMS]
LATE = np.linspace(T / 2, T, 6)
EARLY = np.array([0.01, 0.02, 0.03, 0.04, 0.05]) * T / 0.5
TIME_CASES = [(1.0, "late", "[1.8, 2.3]"), (0.5, "late", "[1.8, 2.3]"),
              (1.0, "early", "[1.2, 2.3]"), (0.75, "early", "[1.7, 2.3]"),
              (0.5, "early", "[1.7, 2.3]")]
ALPHA = {1.0: "1", 0.75: "3/4", 0.5: "1/2"}


def fractal(**kw) -> hydro.FractalProblem:
    return hydro.FractalProblem(**{**dict(L=L, D=D, alpha=1.0, beta=2.0, a=A), **kw})


def h_star(p, nz: int) -> float:
    return p.L ** (p.beta / 2) / nz


def analytic(p, nz, t_eval):
    return hydro.solve(p, T, method="analytic", nz=nz, dt=T, t_eval=t_eval)


def space_order(method: str) -> float:
    p = fractal(d_rate=1.0)
    t_eval = np.array([T / 2, T])
    hs, errs = [], []
    for nz in (5, 10, 20, 40):
        s = hydro.solve(p, T, method=method, nz=nz, dt=T / 400, t_eval=t_eval)
        errs.append(max_error(s, analytic(p, nz, t_eval)))
        hs.append(h_star(p, nz))
    return fit_order(hs, errs)


def singular_order(method: str) -> float:
    p = fractal(d_rate=1.0, D=hydro.PowerLaw(D0=D, gamma=0.5))
    t_eval = np.array([T / 2, T])
    sols = {nz: hydro.solve(p, T, method=method, nz=nz, dt=T / 400, t_eval=t_eval)
            for nz in (10, 20, 40, 80)}
    return fit_order([h_star(p, nz) for nz in (10, 20, 40)],
                     [max_error(sols[nz], sols[2 * nz]) for nz in (10, 20, 40)])


def time_order(method: str, alpha: float, window: str) -> float:
    p = fractal(alpha=alpha, d_rate=1.0)
    t_eval = LATE if window == "late" else EARLY
    ref = hydro.solve(p, T, method=method, nz=20, dt=T / 1280, t_eval=t_eval)
    ns = (20, 40, 80, 160)
    errs = [max_error(hydro.solve(p, T, method=method, nz=20, dt=T / n, t_eval=t_eval), ref)
            for n in ns]
    return fit_order([T / n for n in ns], errs)


def worst_constant(method: str) -> float:
    nz = 20
    t_eval = np.array([T / 4, T / 2, 3 * T / 4, T])
    worst = 0.0
    for alpha, beta, bottom in FIG2:
        p = fractal(alpha=alpha, beta=beta, L=L if beta == 2 else 2.0, **BOTTOMS[bottom])
        s = hydro.solve(p, T, method=method, nz=nz, dt=T / 20, t_eval=t_eval)
        err = max_error(s, analytic(p, nz, t_eval), t_min=T / 2 if bottom == "d" else 0.0)
        worst = max(worst, err / h_star(p, nz) ** 2)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    t0 = time.perf_counter()
    res: dict[str, dict[str, float]] = {}
    for m in BACKENDS:
        r = {"space": space_order(m), "singular": singular_order(m)}
        for alpha, window, _ in TIME_CASES:
            r[f"time {window} alpha={alpha:g}"] = time_order(m, alpha, window)
        r["worst_error_over_h2"] = worst_constant(m)
        res[m] = r
        print(m, {k: round(v, 3) for k, v in r.items()}, flush=True)
    wall = time.perf_counter() - t0
    header = ["quantity", *BACKENDS, "asserted"]
    rows = [["space order, constant D (nz = 5…40)",
             *(f"{res[m]['space']:.2f}" for m in BACKENDS), "[1.8, 2.2]"],
            ["space order, D0 z^-0.5 singular at z = 0 (successive differences, nz = 10…80)",
             *(f"{res[m]['singular']:.2f}" for m in BACKENDS), "[1.5, 2.5]"]]
    for alpha, window, asserted in TIME_CASES:
        where = "t ∈ [T/2, T]" if window == "late" else "window t ≤ T/10"
        rows.append([f"time order, α = {ALPHA[alpha]}, {where}",
                     *(f"{res[m][f'time {window} alpha={alpha:g}']:.2f}" for m in BACKENDS),
                     asserted])
    rows.append(["worst error / h*² vs series (nz = 20, all Fig. 2 cases, β = 1.6, 2.5, both "
                 "bottoms)", *(f"{res[m]['worst_error_over_h2']:.2f}" for m in BACKENDS), "≤ 1"])
    print(doc_tables.markdown_table(header, rows))
    print(f"\nwall time {wall:.0f} s")
    doc_tables.save_json("verification_tests.json", {"results": res, "wall_time_s": wall},
                         load)
    if args.docs:
        doc_tables.write_table(doc_tables.DOCS / "model" / "verification.md",
                               "verification-tests", rows, header, COMMAND,
                               doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
