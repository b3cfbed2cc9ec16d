"""The default execution path against one thread, idle and under a load this script starts.

Runs ``rainslide run SCENE --steps N`` as fresh processes, alternating:

* ``default``: the CPU default (the threads path, each call with all threads or one as
  measured, ``dem.workers``);
* ``one thread``: ``RAINSLIDE_THREADS=1`` (Taichi's pool of one thread);
* optionally ``first release``: the same command run from another checkout (``--first DIR``,
  e.g. a ``git worktree`` of the first release's commit), the peer of "faster than it was";

each ``--repeat`` times at each load of ``--load`` (default 0 and 2): 0 is whatever else runs
on the machine, L adds L CPU-bound processes that this script starts and stops
(``python -c 'while 1: pass'``).
It prints a table (wall seconds, best and median, and the ratio to one thread in the same
round) and writes ``benchmarks/results/default_vs_one_thread.json``. The results of every
configuration are the same bits (``benchmarks/bit_identity.py``); only the time differs.

    python benchmarks/default_vs_one_thread.py --steps 20000 --repeat 2 --load 0 2
    python benchmarks/default_vs_one_thread.py --steps 100000 --repeat 1 --load 0 --first DIR

``--tag T`` writes ``default_vs_one_thread_T.json``. ``--docs`` writes table
``default-vs-one-thread`` of docs/model/performance.md, one row per run and load, from this
run's JSON, or with ``--from-json A.json [B.json ...]`` from stored ones without rerunning
(the table of the docs combines an idle run of 10^5 steps and a loaded one of 2x10^4).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOCS_COMMAND = ("python benchmarks/default_vs_one_thread.py --docs --from-json "
                "benchmarks/results/default_vs_one_thread_idle.json "
                "benchmarks/results/default_vs_one_thread_load2.json")


@contextlib.contextmanager
def load(n: int):
    """``n`` CPU-bound processes for the length of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(0.5 if n else 0.0)
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def one_run(cwd: Path, scene: str, steps: int, env: dict, out: Path) -> float:
    cmd = [sys.executable, "-m", "coupling", "run", scene, "--out", str(out), "--overwrite",
           "-q", "--steps", str(steps)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} (in {cwd}) failed:\n{proc.stderr[-2000:]}")
    return wall


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="simulation1")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--load", type=int, nargs="+", default=[0, 2],
                    help="the loads to run at: extra CPU-bound processes (0: none)")
    ap.add_argument("--first", type=Path, default=None,
                    help="a checkout of the first release to time beside this one")
    ap.add_argument("--tag", default="", help="suffix of the JSON file name")
    ap.add_argument("--docs", action="store_true",
                    help="write this benchmark's table into docs/model/performance.md")
    ap.add_argument("--from-json", type=Path, nargs="+", default=None, metavar="JSON",
                    help="with --docs: the table from these stored JSONs, not rerun")
    args = ap.parse_args(argv)
    if args.from_json:
        docs = [json.loads(p.read_text()) for p in args.from_json]
        write_docs(docs, doc_tables.stored_caption(
            list(args.from_json), load=", ".join(_load_at_end(d) for d in docs)))
        return docs[0]

    base = dict(os.environ)
    base.pop("RAINSLIDE_THREADS", None)
    here = dict(base, PYTHONPATH=str(ROOT))
    configs = {"default": (ROOT, here), "one thread": (ROOT, dict(here, RAINSLIDE_THREADS="1"))}
    if args.first is not None:
        first = dict(base, PYTHONPATH=str(args.first.resolve()))
        configs["first release"] = (args.first.resolve(), first)
        configs["first release, one thread"] = (args.first.resolve(),
                                                dict(first, RAINSLIDE_THREADS="1"))
    loads = sorted(set(args.load))
    times: dict[str, dict[str, list[float]]] = {str(n): {c: [] for c in configs} for n in loads}
    with tempfile.TemporaryDirectory() as tmp:
        for n in loads:
            with load(n):
                for _ in range(args.repeat):
                    for name, (cwd, env) in configs.items():  # alternating
                        out = Path(tmp) / name.replace(" ", "_").replace(",", "")
                        times[str(n)][name].append(
                            one_run(cwd, args.scene, args.steps, env, out))
    rows = []
    for n in loads:
        one = statistics.median(times[str(n)]["one thread"])
        for name in configs:
            t = times[str(n)][name]
            rows.append({"load": n, "config": name, "best_s": min(t),
                         "median_s": statistics.median(t), "vs_one_thread":
                         statistics.median(t) / one, "all_s": t})
    print(f"{args.scene}, {args.steps} steps, {args.repeat} runs each, alternating; "
          f"{os.cpu_count()} CPUs; load: extra CPU-bound processes started here")
    print(f"{'load':>4}  {'config':<28} {'best s':>8} {'median s':>9} {'/ one thread':>13}")
    for r in rows:
        print(f"{r['load']:>4}  {r['config']:<28} {r['best_s']:>8.1f} {r['median_s']:>9.1f} "
              f"{r['vs_one_thread']:>13.2f}")
    doc = {"scene": args.scene, "steps": args.steps, "repeat": args.repeat,
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                       "loadavg_at_end": os.getloadavg()},
           "rows": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"default_vs_one_thread{args.tag}.json").write_text(json.dumps(doc, indent=1)
                                                                     + "\n")
    if args.docs:
        write_docs([doc], doc_tables.caption(load=_load_at_end(doc)))
    return doc


DOCS_CONFIGS = {"default": "default", "one thread": "`RAINSLIDE_THREADS=1`",
                "first release": "first release",
                "first release, one thread": "first release, 1 thread"}


def _steps(n: int) -> str:
    """10⁵, 2·10⁴: a step count as the docs write it."""
    k = len(str(n)) - 1
    m = n / 10**k
    sup = str(k).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))
    return (f"{m:g}·" if m != 1 else "") + f"10{sup}"


def _load_at_end(doc: dict) -> str:
    return ", ".join(f"{v:.2f}" for v in doc["machine"]["loadavg_at_end"]) + " at the end"


def write_docs(docs: list[dict], caption: str) -> None:
    """Table default-vs-one-thread: per run and load the median wall time of each
    configuration and its ratio to one thread."""
    configs = list(dict.fromkeys(r["config"] for d in docs for r in d["rows"]))
    header = [docs[0]["scene"].replace("simulation", "Simulation "),
              *(DOCS_CONFIGS.get(c, c) for c in configs)]
    rows = []
    for d in docs:
        for n in dict.fromkeys(r["load"] for r in d["rows"]):
            by = {r["config"]: r for r in d["rows"] if r["load"] == n}
            what = "idle" if n == 0 else f"load {n}"
            runs = "one run" if d["repeat"] == 1 else f"median of {d['repeat']}"
            rows.append([f"{_steps(d['steps'])} steps, {what}, {runs}",
                         *(f"{by[c]['median_s']:.1f} s ({by[c]['vs_one_thread']:.2f}×)"
                           if c in by else "" for c in configs)])
    doc_tables.write_table(doc_tables.DOCS / "model" / "performance.md",
                           "default-vs-one-thread", rows, header, DOCS_COMMAND, caption)


if __name__ == "__main__":
    main()
