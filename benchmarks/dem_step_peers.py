"""CPU cost per particle step of several source trees, measured in the same session:
``benchmarks/dem_step_cost.py`` run in a fresh process per tree and round, the trees
alternating, ``RAINSLIDE_THREADS=1``; the table gives the median CPU µs per step
(``time.process_time``) of each case and tree over the rounds, and the load (``uptime``).

    python benchmarks/dem_step_peers.py --tree first=/tmp/first --tree new=. [--rounds 3]

Each tree is put first on ``PYTHONPATH`` (a checkout of another commit: ``git worktree add``);
this tree's dem_step_cost.py drives every tree (it only uses the public dem API).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
COST = HERE / "dem_step_cost.py"


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def one(tree: Path, steps: int) -> dict[str, float]:
    env = dict(os.environ, RAINSLIDE_THREADS="1", PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(COST), "--steps", str(steps)], cwd=tree, env=env,
                         capture_output=True, text=True, check=True).stdout
    res = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[1].isdigit():
            res[cells[0]] = float(cells[4])
    return res


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args(argv)
    trees = [(t.split("=", 1)[0], Path(t.split("=", 1)[1]).resolve()) for t in args.tree]
    runs: dict[str, list[dict[str, float]]] = {name: [] for name, _ in trees}
    loads = [load()]
    for k in range(args.rounds):
        for name, path in trees:
            runs[name].append(one(path, args.steps))
            print(f"round {k + 1} {name}: " + " ".join(f"{v:.0f}" for v in runs[name][-1].values()),
                  file=sys.stderr, flush=True)
        loads.append(load())
    cases = list(runs[trees[0][0]][0])
    names = [n for n, _ in trees]
    print(f"CPU µs per step, median of {args.rounds} alternating runs, RAINSLIDE_THREADS=1, "
          f"{args.steps} steps; load averages (1, 5, 15 min) before and after each round: "
          + "; ".join(loads))
    print()
    print("| case | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for c in cases:
        med = [statistics.median(r[c] for r in runs[n]) for n in names]
        print(f"| {c} | " + " | ".join(f"{m:.0f}" for m in med) + " |")


if __name__ == "__main__":
    main()
