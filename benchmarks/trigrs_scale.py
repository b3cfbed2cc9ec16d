"""A large TRIGRS project chunked over its cells on ``dask.distributed`` (issue 20, "Proof"):
the synthetic N x N saturated grid of ``benchmarks/trigrs_peer.py --big`` run by
``rainslide trigrs`` serially (no Dask) and with ``--workers 1`` and ``--workers 2`` (an
embedded LocalCluster), each as its own process, one after the other.

    python benchmarks/trigrs_scale.py [--n 2000] [--workers 1 2] [--chunk 50000] [--no-serial]

Per run: the wall time of the command (reading the grids, the solve, writing columns.nc and
maps/), the cells x output times per second over it, the summary's own wall and hydrology
(for a chunked run: the tasks' summed) times, and the peak resident memory of the driver
(the ``rainslide`` process) and of the largest Dask worker process, sampled every 0.2 s with
psutil (a process and its children; the worker is the largest descendant that is not the
driver). The chunked runs' outputs are checked against the serial run's (maps byte for byte,
the counts of cells with FS < 1) when the serial run was made. The machine's load average
and core count are printed with the table, which is also written to
``benchmarks/results/trigrs_scale.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

RESULTS = ROOT / "benchmarks" / "results" / "trigrs_scale.json"


class _Peak(threading.Thread):
    """Peak RSS of a process (the driver) and of its largest descendant (a worker)."""

    def __init__(self, pid: int, every: float = 0.2):
        super().__init__(daemon=True)
        self.pid, self.every = pid, every
        self.driver = 0
        self.worker = 0
        self.total = 0
        self._halt = threading.Event()

    def run(self) -> None:
        import psutil

        try:
            root = psutil.Process(self.pid)
        except psutil.Error:
            return
        while not self._halt.is_set():
            try:
                d = root.memory_info().rss
                kids = []
                for c in root.children(recursive=True):
                    try:
                        kids.append(c.memory_info().rss)
                    except psutil.Error:
                        pass
            except psutil.Error:
                break
            self.driver = max(self.driver, d)
            self.worker = max([self.worker, *kids])
            self.total = max(self.total, d + sum(kids))
            self._halt.wait(self.every)

    def stop(self) -> None:
        self._halt.set()
        self.join()


def run_one(tr_in: Path, out: Path, extra: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH",
                                                                                  ""))
    cmd = [sys.executable, "-m", "coupling", "trigrs", str(tr_in), "--out", str(out), "-q",
           *extra]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    peak = _Peak(p.pid)
    peak.start()
    so, se = p.communicate()
    wall = time.perf_counter() - t0
    peak.stop()
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {se.strip()[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"command": " ".join(["rainslide", *cmd[3:]]), "wall": wall,
            "summary_wall": s["wall_time"], "hydro_wall": s["hydro_wall_time"],
            "driver_rss_mb": peak.driver / 2**20, "worker_rss_mb": peak.worker / 2**20,
            "total_rss_mb": peak.total / 2**20, "cells_fs_below_1": s["cells_fs_below_1"],
            "chunks": s.get("chunks"), "columns_nc_mb": (out / "columns.nc").stat().st_size
            / 2**20}


def _same_maps(a: Path, b: Path) -> bool:
    names = sorted(p.name for p in (a / "maps").iterdir())
    return names == sorted(p.name for p in (b / "maps").iterdir()) and all(
        (a / "maps" / n).read_bytes() == (b / "maps" / n).read_bytes() for n in names)


def main(argv: list[str] | None = None) -> int:
    import trigrs_peer

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="side of the synthetic grid")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--chunk", type=int, default=None, help="cells per task (default: "
                    "rainslide's)")
    ap.add_argument("--no-serial", action="store_true", help="skip the serial run")
    ap.add_argument("--scratch", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    scratch = Path(tempfile.mkdtemp(prefix="trigrs_scale_", dir=a.scratch))
    try:
        t0 = time.perf_counter()
        tr_in = trigrs_peer.write_big_project(scratch / "project", a.n)
        made = time.perf_counter() - t0
        ncell, nt = a.n * a.n, 3
        runs = []
        plan = ([] if a.no_serial else [("serial", [])]) + [
            (f"{w} worker{'s' if w > 1 else ''}", ["--workers", str(w)]
             + (["--chunk", str(a.chunk)] if a.chunk else [])) for w in a.workers]
        for label, extra in plan:
            out = scratch / label.replace(" ", "_")
            print(f"running {label} ...", flush=True)
            r = run_one(tr_in, out, extra)
            r["label"] = label
            r["rate"] = ncell * nt / r["wall"]
            if runs and runs[0]["label"] == "serial" and label != "serial":
                r["same_as_serial"] = (_same_maps(scratch / "serial", out)
                                       and r["cells_fs_below_1"] == runs[0]["cells_fs_below_1"])
            runs.append(r)
            if label != "serial":
                shutil.rmtree(out)  # keep the serial run for the comparison only
        load = os.getloadavg()
        res = {"n": a.n, "cells": ncell, "output_times": nt, "project_written_s": made,
               "cores": os.cpu_count(), "loadavg": load, "runs": runs}
        print(f"\nsynthetic {a.n} x {a.n} saturated grid: {ncell} cells x {nt} output times; "
              f"{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} "
              f"{load[2]:.2f} after the runs")
        print("| run | wall [s] | cells·times/s | summary wall [s] | hydrology [s] | "
              "driver peak RSS [MB] | largest worker peak RSS [MB] | same as serial |")
        print("|---|---|---|---|---|---|---|---|")
        for r in runs:
            same = {True: "yes", False: "NO"}.get(r.get("same_as_serial"), "–")
            wrk = f"{r['worker_rss_mb']:.0f}" if r["chunks"] else "–"
            print(f"| {r['label']} | {r['wall']:.1f} | {r['rate']:.3g} | "
                  f"{r['summary_wall']:.1f} | {r['hydro_wall']:.1f} | "
                  f"{r['driver_rss_mb']:.0f} | {wrk} | {same} |")
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {a.out}")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
