"""The full coupled Simulation 1 on a planar DEM against the plane frame (docs/model/terrain.md).

The two scenes of ``tests/test_terrain_run.py`` (the plane frame and the planar DEM at 60
degrees, azimuth 0) with ``BLOCK = (30, 10, 10)`` (3000 particles) and ``STEPS = 100000``,
k_sigma = 0, built by ``benchmarks/terrain_runs.py``'s scene builders; each run is followed by
``rainslide analyze`` (its library call, :func:`coupling.analysis.sections.analyze`).

``--docs`` writes two tables of docs/model/terrain.md, "Measured":

* ``terrain-full``: the runs' first trigger, triggered fraction, final mean velocity down the
  slope (the plane frame's v_x, the DEM's along its fall line, over the particles still on the
  grid), the particles that left the domain, wall and user CPU time of each run (the load
  average before it);
* ``terrain-full-analyze``: ``analysis/analysis.json`` of each run (trigger intervals, kinetic
  energy, eq. 19, the first column FS < 1).

The runs go to ``benchmarks/results/terrain_full/`` (``--runs DIR``: reuse the run folders a
previous call made there, only analyze them again); writes ``benchmarks/results/terrain_full.json``.

    nice -n 10 python benchmarks/terrain_full.py [--docs] [--runs DIR]
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402
import terrain_runs  # noqa: E402

COMMAND = "python benchmarks/terrain_full.py --docs"
OUT = doc_tables.RESULTS / "terrain_full"
DOC = doc_tables.DOCS / "model" / "terrain.md"
BLOCK = (30, 10, 10)
STEPS = 100_000
# name, run folder under the runs' folder, horizontal fall direction (None: the plane frame)
RUNS = (("plane frame", "plane", None), ("planar DEM", "terrain0/run", (1.0, 0.0)))
TIMES = "timing.json"  # per run folder: wall, user CPU, load before


def _user_cpu() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_utime


def run_scenes(out: Path) -> None:
    """Run the two scenes into out, one after the other, each with its timing.json."""
    for name, sub, fall in RUNS:
        load = doc_tables.load_average()
        u0, t0 = _user_cpu(), time.perf_counter()
        if fall is None:
            s = terrain_runs.plane_run(BLOCK, STEPS, out)
        else:
            s = terrain_runs.terrain_run(0, BLOCK, STEPS, out)
        wall, user = time.perf_counter() - t0, _user_cpu() - u0
        if s["status"] != "completed":
            raise SystemExit(f"{name}: {s['status']}: {s['message']}")
        (out / sub / TIMES).write_text(json.dumps({"wall_s": wall, "user_s": user,
                                                   "load_before": load}))
        print(f"{name}: {wall:.0f} s wall, {user:.0f} s user CPU (load before {load})",
              flush=True)


def analyze_runs(out: Path) -> dict:
    """rainslide analyze on each run folder under out; the numbers of both."""
    from coupling.analysis.sections import analyze

    res = {}
    for name, sub, fall in RUNS:
        d = out / sub
        s = json.loads((d / "summary.json").read_text())
        t0 = time.perf_counter()
        analyze(d)
        a = json.loads((d / "analysis" / "analysis.json").read_text())
        res[name] = {**terrain_runs.run_result(s, fall),
                     **json.loads((d / TIMES).read_text()), "steps": s["steps"],
                     "analyze_wall_s": time.perf_counter() - t0,
                     "analysis": a["sections"]}
        print(f"{name}: analyzed in {res[name]['analyze_wall_s']:.0f} s", flush=True)
    return res


def run_rows(res: dict) -> list[list[str]]:
    rows = []
    for name, r in res.items():
        n = r["n_particles"]
        v = f"{r['down_slope_velocity']:.4f}" + (" (v_x)" if name == "plane frame" else "")
        load = r["load_before"].split(",")[0]
        rows.append([name, str(n), str(r["steps"]), f"{r['first_trigger_time']:g}",
                     f"{r['triggered_fraction']:.4f} ({round(r['triggered_fraction'] * n)})",
                     v, str(r["left_domain"]),
                     f"{r['wall_s']:.0f} s / {r['user_s']:.0f} s (load {load})"])
    return rows


RUN_HEADER = ["run", "particles", "steps", "first trigger", "triggered fraction",
              "down-slope mean v at the end", "left the domain", "wall / user CPU"]


def _get(d: dict, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _num(x, fmt: str) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        format(x, fmt)


def analyze_rows(res: dict) -> list[list[str]]:
    """The statistics of each run's analysis.json, one row each, a column per run."""
    cols = [r["analysis"] for r in res.values()]

    def row(label: str, cell) -> list[str]:
        return [label, *(cell(a) for a in cols)]

    def exponent(a: dict) -> str:
        e = _get(a, "trigger_intervals", "ml", "alpha")
        err = _get(a, "trigger_intervals", "ml", "alpha_err")
        return _num(e, ".2f") + ("" if _num(err, "") == "–" else f" ± {err:.2f}")

    return [
        row("trigger intervals: particles triggered / intervals",
            lambda a: f"{_num(_get(a, 'trigger_intervals', 'n_triggered'), 'd')} / "
                      f"{_num(_get(a, 'trigger_intervals', 'n_intervals'), 'd')}"),
        row("trigger intervals: ML power-law exponent", exponent),
        row("kinetic energy: peak (time)",
            lambda a: f"{_num(_get(a, 'kinetic_energy', 'peak_ke'), '.3e')} "
                      f"({_num(_get(a, 'kinetic_energy', 't_peak'), '.3g')})"),
        row("kinetic energy: final",
            lambda a: _num(_get(a, "kinetic_energy", "final_ke"), ".2e")),
        row("eq. 19: t0, v0", lambda a: f"{_num(_get(a, 'mean_velocity', 't0'), '.3g')}, "
                                        f"{_num(_get(a, 'mean_velocity', 'v0'), '.4f')}"),
        row("eq. 19: final mean velocity, simulated / model",
            lambda a: f"{_num(_get(a, 'mean_velocity', 'final_sim'), '.4f')} / "
                      f"{_num(_get(a, 'mean_velocity', 'final_model'), '.4f')}"),
        row("eq. 19: RMS gap", lambda a: _num(_get(a, "mean_velocity", "rms"), ".3f")),
        row("first column FS < 1", lambda a: _num(_get(a, "factor_of_safety", "t_first"), "g")),
        row("columns with FS < 1 / columns",
            lambda a: f"{_num(_get(a, 'factor_of_safety', 'n_fail'), 'd')} / "
                      f"{_num(_get(a, 'factor_of_safety', 'n_columns'), 'd')}"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    ap.add_argument("--runs", type=Path, default=None, metavar="DIR",
                    help="reuse the run folders an earlier call made in DIR (only analyze them "
                         "again; default: run both scenes into " f"{OUT})")
    args = ap.parse_args()
    out = args.runs or OUT
    path = doc_tables.RESULTS / "terrain_full.json"
    load, at, when = doc_tables.load_average(), doc_tables.commit(), None
    t0 = time.perf_counter()
    if args.runs is None:
        out.mkdir(parents=True, exist_ok=True)
        run_scenes(out)
    else:  # the caption names the call that made the runs, where its JSON says
        prev = json.loads(path.read_text()) if path.is_file() else {}
        if Path(prev.get("runs_dir", OUT)).resolve() == out.resolve() and "commit" in prev:
            load, at, when = prev["load"], prev["commit"], prev.get("date")
        else:
            load, at = json.loads((out / RUNS[0][1] / TIMES).read_text())["load_before"], \
                "not recorded"
    res = analyze_runs(out)
    wall = time.perf_counter() - t0
    doc_tables.RESULTS.mkdir(parents=True, exist_ok=True)
    when = when or datetime.date.fromtimestamp((out / RUNS[0][1] / TIMES).stat().st_mtime
                                               ).isoformat()
    path.write_text(json.dumps({"runs": res, "wall_time_s": wall, "load": load, "commit": at,
                                "date": when, "runs_dir": str(out.resolve()),
                                "reused": args.runs is not None}, indent=1))
    rrows, arows = run_rows(res), analyze_rows(res)
    print(doc_tables.markdown_table(RUN_HEADER, rrows))
    print()
    print(doc_tables.markdown_table(["statistic", *res], arows))
    print(f"\nwall time {wall:.0f} s; wrote {path}")
    if args.docs:
        cap = doc_tables.caption(load=load, at=at, when=when)
        if args.runs is not None:
            cap = cap[:-1] + f" Analyzed again at `{doc_tables.commit()}` (`--runs`).*"
        doc_tables.write_table(DOC, "terrain-full", rrows, RUN_HEADER, COMMAND, cap)
        doc_tables.write_table(DOC, "terrain-full-analyze", arows, ["statistic", *res], COMMAND,
                               cap)


if __name__ == "__main__":
    main()
