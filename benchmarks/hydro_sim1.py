"""Simulation 1's hydrology as the coupled run advances it: CPU seconds, this tree against other
checkouts of the package (peers) in the same invocation, alternating.

Each measurement is a fresh process (``PYTHONPATH`` = the checkout, cwd outside it) that builds
the scene's columns (``coupling.run.exchange.hydrology``, or the first release's ``Hydrology``)
and
advances them node by node as ``rainslide run`` does (to t_k, then the look-ahead to t_{k+1},
every exchange interval) for ``--steps`` DEM steps; only that loop is timed
(``time.process_time``). The last column's theta and water balance are hashed: equal hashes
say the peers compute the same bits (the first release keeps no balance).

    python benchmarks/hydro_sim1.py --steps 20000 --repeat 5 \\
        --peer base=/tmp/perfhydro-base --peer first=/tmp/first

Prints a table (median and best CPU s, ratio to this tree) and writes
``benchmarks/results/hydro_sim1.json``. Set ``RAINSLIDE_THREADS=1`` on a shared machine (the
hydrology is one thread either way; the DEM is not built).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


def worker(steps: int, scene_name: str) -> dict:
    """One measurement in this process (the package found on ``sys.path``)."""
    import numpy as np

    try:
        from coupling.run import exchange
        from coupling.scene.files import load_scene
    except ImportError:  # a checkout before coupling's rooms (issue 19)
        from coupling import exchange
        from coupling.scene import load_scene

    scene = load_scene(scene_name)
    h = scene.resolved["hydro"]
    E = scene.resolved["coupling"]["exchange_interval"]
    dt = scene.dt
    nx, ny = scene.ncol_xy
    k = exchange.k_field(nx * ny, h["k_sigma"], scene.seed)
    if hasattr(exchange, "hydrology"):
        hyd = exchange.hydrology(scene.problem, k, h, scene.noise, t_end=(steps + E) * dt)
    else:  # the first release
        hyd = exchange.Hydrology(scene.problem, k, nz=h["nz"], dt=h["dt"], noise=scene.noise,
                                 corrector=h["corrector"])
    c0 = time.process_time()
    for step in range(0, steps + 1, E):
        hyd.advance(step * dt)  # the node (Node event, _hyd_at)
        hyd.advance((step + E) * dt)  # the look-ahead of _exchange
    cpu = time.process_time() - c0
    theta = np.ascontiguousarray(np.asarray(hyd.theta, dtype=float))
    out = {"cpu_s": cpu, "theta_sha": hashlib.sha256(theta.tobytes()).hexdigest()[:16]}
    bal = getattr(hyd, "balance", None)
    if callable(bal) and bal() is not None:
        b = bal()
        blob = b"".join(np.ascontiguousarray(b[key], dtype=float).tobytes() for key in sorted(b))
        out["balance_sha"] = hashlib.sha256(blob).hexdigest()[:16]
    return out


def measure(path: Path, steps: int, scene: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(path)}
    with tempfile.TemporaryDirectory() as tmp:  # a cwd that shadows no checkout
        r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker",
                            "--steps", str(steps), "--scene", scene], cwd=tmp, env=env,
                           capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--scene", default="simulation1")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--peer", action="append", default=[], metavar="NAME=DIR",
                    help="another checkout of the package, e.g. base=/tmp/base")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.steps, args.scene)))
        return {}
    trees = [("this tree", ROOT)] + [(p.split("=", 1)[0], Path(p.split("=", 1)[1]))
                                     for p in args.peer]
    runs: dict[str, list[dict]] = {name: [] for name, _ in trees}
    load = []
    for _ in range(args.repeat):
        load.append(os.getloadavg()[0])
        for name, path in trees:  # alternating: one of each per round
            runs[name].append(measure(path, args.steps, args.scene))
    ref = statistics.median(r["cpu_s"] for r in runs["this tree"])
    print(f"{args.scene} hydrology, {args.steps} steps as rainslide run advances it; "
          f"{args.repeat} alternating rounds, load {min(load):.2f}-{max(load):.2f}")
    print(f"{'tree':12s} {'median cpu [s]':>15s} {'best [s]':>9s} {'/ this':>7s}  "
          f"{'theta sha':16s} {'balance sha':16s}")
    table = {}
    for name, _ in trees:
        cpus = [r["cpu_s"] for r in runs[name]]
        med = statistics.median(cpus)
        last = runs[name][-1]
        print(f"{name:12s} {med:15.3f} {min(cpus):9.3f} {med / ref:7.2f}  "
              f"{last['theta_sha']:16s} {last.get('balance_sha', '-'):16s}")
        table[name] = {"cpu_s": cpus, "median_cpu_s": med, **{k: v for k, v in last.items()
                                                               if k != "cpu_s"}}
    result = {"scene": args.scene, "steps": args.steps, "repeat": args.repeat,
              "load_1min": load, "trees": {n: str(p) for n, p in trees}, "results": table}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "hydro_sim1.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
