"""How a sweep scales: serial in one process, the embedded LocalCluster, an external cluster.

Two sweeps, each run in every configuration below:

- ``first-trigger x16``: 16 first-trigger points of the Fig. 19 grid
  (``examples/sweeps/fig19.toml``, slopes 40-70 deg x alpha 1.0-0.7; ~0.4 s a point);
- ``full-run x8``: 8 coupled runs of Simulation 1 (3000 particles, ``--steps`` DEM steps,
  default 20000: ~20 s a point on one core, so a worker's one-off start-up (Taichi's kernel
  load, ~5 s) is a small part of a point as in real sweeps of 10^5-step runs), a Monte-Carlo
  over ``scene.seed`` 0..7 (the stochastic variations).

Configurations, each in a fresh process (Taichi starts once per process, with its thread
count fixed then; every configuration pays its own kernel compilation):

1. ``serial, 1 thread``: ``workers=0`` (the points one after the other, no Dask) with
   ``RAINSLIDE_THREADS=1``, one point at a time on one core;
2. ``serial, default threads``: the same with Taichi's default pool (the usable cores), what
   running the points one by one with ``rainslide run`` does;
3. ``LocalCluster 1 worker`` and 4. ``LocalCluster 2 workers``: the embedded cluster
   (``--workers N``; one single-threaded worker process each, cluster start-up included);
5. ``scheduler + 2 workers``: a ``dask scheduler`` and two ``dask worker`` processes
   (``--nthreads 1 --no-nanny``) started on localhost before the timing, the sweep submitted
   with ``--scheduler``.

Reported per sweep and configuration: wall time, points per minute, the speed-up over both
serial baselines and the overhead per point: (wall x worker slots - the sum of the points'
own run wall times) / points, the core-seconds a point costs beyond its run (cluster
start-up, scheduling, transfers, summaries, idle slots at the end). Every configuration's
first trigger times, triggered fractions and final mean velocities are checked equal, bit
for bit, to the first's.

    python benchmarks/sweep_scaling.py                # full-run points of 20000 steps (~10 min)
    python benchmarks/sweep_scaling.py --steps 2000   # quicker (start-up dominates)

Writes ``benchmarks/results/sweep_scaling.json``. Wall times on a shared machine are noisy:
the table's last column is the machine's 1-minute load average before and after each
configuration (above the core count, other processes took part of the time). ``--docs``
writes table ``sweep-scaling`` of docs/model/sweeps.md; ``--docs --from-json`` rebuilds it
from the stored JSON without rerunning (the full run takes ~10 min).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).resolve().parent / "results"

FULL_RUN = """
[sweep]
scene = "simulation1"
mode = "grid"
collect = ["steps", "n_particles"]

[set]
"dem.steps" = {steps}

[vary]
"scene.seed" = {{ range = [0, 8] }}
"""

CONFIGS = [
    ("serial, 1 thread", {"workers": 0, "threads": "1"}),
    ("serial, default threads", {"workers": 0, "threads": None}),
    ("LocalCluster 1 worker", {"workers": 1, "threads": None}),
    ("LocalCluster 2 workers", {"workers": 2, "threads": None}),
    ("scheduler + 2 workers", {"scheduler": True, "threads": None}),
]


def first_trigger_sweep() -> str:
    """The Fig. 19 sweep file cut to 16 points (4 slopes x alpha 1.0, 0.9, 0.8, 0.7)."""
    text = (ROOT / "examples" / "sweeps" / "fig19.toml").read_text()
    old = '"hydro.alpha" = [1.0, 0.9, 0.8, 0.7, 0.6, 0.5]'
    assert old in text, "examples/sweeps/fig19.toml changed"
    return text.replace(old, '"hydro.alpha" = [1.0, 0.9, 0.8, 0.7]')


def child(sweep: str, out: str, workers: int | None, scheduler: str | None) -> None:
    """One timed sweep in this process; prints its result as JSON on the last line."""
    try:
        from coupling.sweep.spec import load_sweep, run_sweep
    except ImportError:  # a checkout before coupling's rooms (issue 19)
        from coupling.sweep import load_sweep, run_sweep

    spec = load_sweep(sweep)
    spec.resolve_points()
    t0 = time.perf_counter()
    res = run_sweep(spec, out, workers=workers, scheduler=scheduler)
    wall = time.perf_counter() - t0
    points = []
    for i in range(len(spec.points)):
        s = json.loads((Path(out) / "points" / f"{i:04d}" / "summary.json").read_text())
        points.append({k: s.get(k) for k in ("status", "message", "first_trigger_time",
                                             "triggered_fraction", "final_mean_velocity",
                                             "wall_time", "steps")})
    print(json.dumps({"wall": wall, "counts": res["counts"], "points": points,
                      "workers": sorted({w for w in res["workers"] if w})}))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalDaskCluster:
    """A ``dask scheduler`` and ``n`` ``dask worker`` processes on 127.0.0.1 (stopped on
    exit; they also stop themselves: idle timeout, lifetime)."""

    def __init__(self, n: int, env: dict):
        self.n, self.env, self.procs = n, env, []
        self.address = f"tcp://127.0.0.1:{_free_port()}"

    def __enter__(self) -> str:
        port = self.address.rsplit(":", 1)[1]
        py = sys.executable
        self.procs.append(subprocess.Popen(
            [py, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", port,
             "--no-dashboard", "--idle-timeout", "900"], env=self.env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(self.n):
            self.procs.append(subprocess.Popen(
                [py, "-m", "distributed.cli.dask_worker", self.address, "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--death-timeout", "60", "--lifetime",
                 "1800s"], env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(self.address, timeout=60) as c:
            c.wait_for_workers(self.n, timeout=60)
        return self.address

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def _run_config(name: str, cfg: dict, sweep: Path, out: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "RAINSLIDE_THREADS"}
    if cfg.get("threads"):
        env["RAINSLIDE_THREADS"] = cfg["threads"]
    cmd = [sys.executable, __file__, "--child", str(sweep), "--child-out", str(out)]

    def go(extra):
        p = subprocess.run(cmd + extra, env=env, capture_output=True, text=True, timeout=1800)
        if p.returncode != 0:
            raise RuntimeError(f"{name}: exit {p.returncode}\n{p.stderr[-3000:]}")
        return json.loads(p.stdout.strip().splitlines()[-1])

    if cfg.get("scheduler"):
        with LocalDaskCluster(2, env) as addr:
            res = go(["--scheduler", addr])
        res["slots"] = 2
    else:
        res = go(["--workers", str(cfg["workers"])])
        res["slots"] = max(1, cfg["workers"])
    return res


def _key(p: dict) -> tuple:
    return (p["status"], json.dumps(p["first_trigger_time"]), json.dumps(p["triggered_fraction"]),
            json.dumps(p["final_mean_velocity"]))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="DEM steps of a full-run point")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--scheduler", default=None, help=argparse.SUPPRESS)
    doc_tables.add_docs_option(ap, from_json=True)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child, args.child_out, args.workers, args.scheduler)
        return {}
    if args.from_json:
        path = RESULTS / "sweep_scaling.json" if args.from_json is True else args.from_json
        out = json.loads(Path(path).read_text())
        write_docs(out, doc_tables.stored_caption(path, load=_load_span(out)))
        return out

    from dem.runtime import usable_cores

    out: dict = {"steps": args.steps, "usable_cores": usable_cores(),
                 "machine": platform.processor() or platform.machine(),
                 "python": platform.python_version(), "sweeps": {}}
    rows = []
    with tempfile.TemporaryDirectory(prefix="sweep-scaling-") as tmp:
        tmp = Path(tmp)
        sweeps = {"first-trigger x16": first_trigger_sweep(),
                  "full-run x8": FULL_RUN.format(steps=args.steps)}
        for sname, text in sweeps.items():
            f = tmp / f"{sname.split()[0]}.toml"
            f.write_text(text)
            res = {}
            for i, (cname, cfg) in enumerate(CONFIGS):
                t0, load0 = time.perf_counter(), os.getloadavg()[0]
                r = _run_config(cname, cfg, f, tmp / f"{f.stem}-{i}")
                r["process_wall"] = time.perf_counter() - t0
                # the machine's 1-minute load before / after: other processes skew the timing
                r["loadavg"] = [load0, os.getloadavg()[0]]
                res[cname] = r
                print(f"  {sname} / {cname}: {r['wall']:.1f} s {r['counts']}", file=sys.stderr,
                      flush=True)
                for p in r["points"]:
                    if p["status"] != "completed":
                        print(f"    {p['status']}: {p['message']}", file=sys.stderr)
            ref = [_key(p) for p in res[CONFIGS[0][0]]["points"]]
            base1 = res["serial, 1 thread"]["wall"]
            based = res["serial, default threads"]["wall"]
            for cname, r in res.items():
                n = len(r["points"])
                run_sum = sum(p["wall_time"] or 0.0 for p in r["points"])
                r.update(points_per_min=60 * n / r["wall"],
                         speedup_vs_serial_1thread=base1 / r["wall"],
                         speedup_vs_serial_default=based / r["wall"],
                         overhead_per_point=(r["wall"] * r["slots"] - run_sum) / n,
                         mean_point_wall=run_sum / n,
                         identical_to_serial=[_key(p) for p in r["points"]] == ref)
                rows.append((sname, cname, r))
            out["sweeps"][sname] = res
    print(f"sweep scaling on {out['usable_cores']} usable cores; full-run points: Simulation 1, "
          f"{args.steps} steps")
    head = (f"{'sweep':18s} {'configuration':24s} {'wall s':>7s} {'pts/min':>8s} "
            f"{'x serial1':>9s} {'x serialN':>9s} {'point s':>8s} {'overhead/pt s':>13s} "
            f"{'same bits':>9s} {'load':>9s}")
    print(head)
    print("-" * len(head))
    for sname, cname, r in rows:
        print(f"{sname:18s} {cname:24s} {r['wall']:7.1f} {r['points_per_min']:8.1f} "
              f"{r['speedup_vs_serial_1thread']:9.2f} {r['speedup_vs_serial_default']:9.2f} "
              f"{r['mean_point_wall']:8.2f} {r['overhead_per_point']:13.2f} "
              f"{'yes' if r['identical_to_serial'] else 'NO':>9s} "
              f"{r['loadavg'][0]:4.1f}-{r['loadavg'][1]:<4.1f}")
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "sweep_scaling.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    if args.docs:
        write_docs(out, doc_tables.caption(
            f"{args.steps} steps a full-run point, load (1 min) {_load_span(out)} during the "
            "run; measured"))
    return out


DOCS_HEADER = ["sweep", "configuration", "wall s", "points/min", "× serial, 1 thread",
               "× serial, default threads", "overhead/point s"]


def _load_span(out: dict) -> str:
    loads = [v for res in out["sweeps"].values() for r in res.values() for v in r["loadavg"]]
    return f"{min(loads):.1f}–{max(loads):.1f}" if loads else "not recorded"


def write_docs(out: dict, caption: str) -> None:
    """Table sweep-scaling of docs/model/sweeps.md from this benchmark's JSON."""
    rows = [[sname.replace(" x", " ×"), cname, f"{r['wall']:.1f}", f"{r['points_per_min']:.1f}",
             f"{r['speedup_vs_serial_1thread']:.2f}", f"{r['speedup_vs_serial_default']:.2f}",
             f"{r['overhead_per_point']:.2f}"]
            for sname, res in out["sweeps"].items() for cname, r in res.items()]
    doc_tables.write_table(doc_tables.DOCS / "model" / "sweeps.md", "sweep-scaling", rows,
                           DOCS_HEADER, "python benchmarks/sweep_scaling.py --docs", caption)


if __name__ == "__main__":
    main()
