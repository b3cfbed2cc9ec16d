"""Measured stability limits of the "abm" backend's explicit correctors (r = max_j D_j dt*/h*²).

Regenerates the table "Measured stability limits" of docs/model/hydrology.md (``--docs``
writes table ``abm-stability`` there) with the logic of ``tests/test_abm.py::_grows``: the
homogeneous problem (a = d = 0, D = 1, L = 1, alpha = 1, beta = 2, so r = dt nz²) from random
initial data (``default_rng(1)``, uniform in [-1, 1] on the unknown nodes), stepped by
``hydro.abm.Core``; a run "grows" when its max |theta| reaches 10 x the initial max within 3000
steps, or when the corrector gives up (``FloatingPointError``: "iterate" beyond its sweeps).
Bisection on r between a bounded and a growing r, to 1e-5, for correctors pece and iterate in
both phases:

* rain: the Dirichlet top (theta(0) = a = 0, the value surface while it rains);
* after rain: the no-flux top (rain_duration = 1e-12: one step to the rain end, then the 3000
  steps with the surface node free, its random value included).

Corrector "solve" is run at r = 1e4 x the pece edge 0.5/cos²(pi/2nz) at every nz and phase
and reported bounded or not. Writes ``benchmarks/results/abm_stability.json``.

    python benchmarks/abm_stability.py [--docs]  # ~1-3 min on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

import hydro
from hydro.abm import Core

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/abm_stability.py --docs"
NZ = (2, 4, 10, 50, 200)
STEPS = 3000
GROWTH = 10.0
TOL = 1e-5
RAIN_END = 1e-12  # the after-rain phase: the rain ends after one negligible step
PHASES = {"rain": "rain (Dirichlet top)", "after": "after rain (no-flux top)"}


def grows(corrector: str, nz: int, r: float, phase: str, steps: int = STEPS) -> bool:
    """tests/test_abm.py::_grows: does max |theta| reach GROWTH x its initial max (or the
    corrector give up) within ``steps`` steps of r = dt nz²?"""
    kw = {} if phase == "rain" else {"rain_duration": RAIN_END}
    pb = hydro.FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.0, **kw)
    zs = np.linspace(0.0, 1.0, nz + 1)
    core = Core(pb, zs, zs.copy(), corrector)
    rows = slice(1, -1) if phase == "rain" else slice(0, -1)
    core.theta[rows, 0] = np.random.default_rng(1).uniform(-1, 1, nz - (phase == "rain"))
    bound = GROWTH * float(np.max(np.abs(core.theta)))
    dt = r / nz**2
    try:
        if phase == "after":
            core.step(RAIN_END)
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(steps):
                core.step(core.tstar + dt)
                if not np.max(np.abs(core.theta)) < bound:
                    return True
    except FloatingPointError:  # "iterate" gives up when the fixed point does not contract
        return True
    return False


def edge(corrector: str, nz: int, phase: str, lo: float = 0.2, hi: float = 1.5) -> float:
    """The bisected r between bounded (lo) and growing (hi), to TOL."""
    assert not grows(corrector, nz, lo, phase) and grows(corrector, nz, hi, phase)
    while hi - lo > TOL:
        mid = 0.5 * (lo + hi)
        if grows(corrector, nz, mid, phase):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def theory(nz: int) -> float:
    return 0.5 / math.cos(math.pi / (2 * nz)) ** 2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    t0 = time.perf_counter()
    limits: dict[str, dict[str, dict[str, float]]] = {}
    for corrector in ("pece", "iterate"):
        for phase in PHASES:
            limits.setdefault(corrector, {})[phase] = {
                str(nz): edge(corrector, nz, phase) for nz in NZ}
            print(corrector, phase, limits[corrector][phase], flush=True)
    solve = {phase: {str(nz): not grows("solve", nz, 1e4 * theory(nz), phase) for nz in NZ}
             for phase in PHASES}
    wall = time.perf_counter() - t0
    header = ["corrector", "phase", f"nz={NZ[0]}", *(str(n) for n in NZ[1:])]
    rows = []
    for corrector in ("pece", "iterate"):
        for phase, name in PHASES.items():
            if corrector == "iterate":
                name = name.split(" (")[0]
            rows.append([corrector, name,
                         *(f"{limits[corrector][phase][str(n)]:#.4g}" for n in NZ)])
    bounded = all(all(v.values()) for v in solve.values())
    if bounded:
        cell = "bounded at r = 1e4 × 0.5/cos²(π/2nz), every nz, both phases; unconditionally stable"
        rows.append(["solve", "both", cell, *[""] * (len(NZ) - 1)])
    else:
        for phase, name in PHASES.items():
            rows.append(["solve", name, *("bounded at 1e4 ×" if solve[phase][str(n)] else
                                          "grows at 1e4 ×" for n in NZ)])
    print(doc_tables.markdown_table(header, rows))
    print(f"\nwall time {wall:.0f} s")
    doc_tables.save_json("abm_stability.json", {
        "steps": STEPS, "growth": GROWTH, "tol": TOL, "nz": NZ, "limits": limits,
        "solve_bounded_at_1e4": solve, "theory_pece": {str(n): theory(n) for n in NZ},
        "wall_time_s": wall}, load)
    if args.docs:
        doc_tables.write_table(doc_tables.DOCS / "model" / "hydrology.md", "abm-stability",
                               rows, header, COMMAND, doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
