"""Cost per step and memory of method "caputo-abm": fast (sum-of-exponentials) vs direct history.

Regenerates the cost table of docs/model/fractional.md ("Measured", table ``caputo-cost``;
``--docs`` writes it there): the
fractional eq. (1) with alpha = 0.5, beta = 1.5, nz = 50, t_end = 1, N = 1e3, 1e4, 1e5 steps,
``history="fast"`` (the default: O(1) work per step, memory grows like log N) against
``history="direct"`` (the exact L1 sum, O(n) at step n; not run at N = 1e5), the stored history
size (``Solution.stats["history_size"]``) and the maximum relative difference of the two.
Wall times include the set-up (the SOE kernel dominates at N = 1e3); noisy on a shared machine.

    python benchmarks/caputo_cost.py [--docs]  # ~25 s
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import hydro
from hydro.problems import FractionalProblem

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

HEADER = ["N", "fast µs/step", "stored", "direct µs/step", "stored",
          "fast vs direct (max rel.)"]
COMMAND = "python benchmarks/caputo_cost.py --docs"


def cost_rows() -> list[list[str]]:
    """One row per N: wall µs per step and stored history of "fast" and "direct", their gap."""
    pb = FractionalProblem(L=1.0, D=1.0, alpha=0.5, beta=1.5, a=1.0, d=0.2)
    rows = []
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
        rows.append([f"1e{len(str(n)) - 1}", *cells, diff])
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    rows = cost_rows()
    print(doc_tables.markdown_table(HEADER, rows))
    if args.docs:
        doc_tables.write_table(doc_tables.DOCS / "model" / "fractional.md", "caputo-cost", rows,
                               HEADER, COMMAND, doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
