"""Cost per step and memory of method "caputo-abm": fast (sum-of-exponentials) vs direct history.

Regenerates the cost table of docs/model.md, "Fractional infiltration", "Measured": the
fractional eq. (1) with alpha = 0.5, beta = 1.5, nz = 50, t_end = 1, N = 1e3, 1e4, 1e5 steps,
``history="fast"`` (the default: O(1) work per step, memory grows like log N) against
``history="direct"`` (the exact L1 sum, O(n) at step n; not run at N = 1e5), the stored history
size (``Solution.stats["history_size"]``) and the maximum relative difference of the two.
Wall times include the set-up (the SOE kernel dominates at N = 1e3); noisy on a shared machine.

    python benchmarks/caputo_cost.py           # ~25 s
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import hydro
from hydro.problems import FractionalProblem


def main() -> None:
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0, d=0.2)
    print("| N | fast µs/step | stored | direct µs/step | stored | max rel. diff |")
    print("|---|---|---|---|---|---|")
    for n in (10**3, 10**4, 10**5):
        cells, out = [], {}
        for hist in ("fast", "direct"):
            if hist == "direct" and n > 10**4:
                cells += ["(not run)", "—"]
                continue
            t0 = time.perf_counter()
            sol = hydro.solve(pb, 1.0, method="caputo-abm", nz=50, dt=1.0 / n,
                              t_eval=[0.5, 1.0], history=hist)
            us = (time.perf_counter() - t0) / n * 1e6
            out[hist] = sol.theta
            cells += [f"{us:.0f}", str(sol.stats["history_size"])]
        diff = (f"{np.abs(out['fast'] - out['direct']).max() / np.abs(out['direct']).max():.1e}"
                if "direct" in out else "—")
        print(f"| {n:.0e} | " + " | ".join(cells) + f" | {diff} |")


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    main()
