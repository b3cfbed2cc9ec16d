"""What the hydrology -> DEM exchange interval costs in accuracy and gains in speed.

Runs the coupled Simulation 1 scene (its first ``--steps`` steps: the triggering phase during
and after the rain) with ``coupling.exchange_interval`` = 1 (the reference: theta handed over
every DEM step) and larger intervals, and compares

- the first trigger time (from ``summary.json``),
- the mobile fraction at fixed times (from ``timeseries.csv``),
- the fraction of the intervals between successive trigger events (sorted distinct trigger
  times, positive differences, as ``coupling.analysis.sections`` takes them for Figs. 8, 15) that
  are
  exact multiples of the exchange interval E (``mult_E``; E = 1 has every interval a
  multiple, so it is left out there): a lattice artifact when theta changes only at exchange
  steps; ``ref`` is the same fraction among the E = 1 run's intervals (no lattice),
- the wall time of the run,

against the interval-1 run, measured back to back in one process. Between exchanges the DEM
interpolates theta linearly in time per step (``sim.set_water_content(theta, rate)``), so
triggers are not tied to exchange steps.

    python benchmarks/exchange_interval.py                 # 3000 steps, E = 1 .. 100
    python benchmarks/exchange_interval.py --steps 1500 --intervals 1 10 50

Writes ``benchmarks/results/exchange_interval.json`` and ``exchange_interval.png``. Wall
times on a shared machine are noisy. ``--docs`` writes table ``exchange-interval`` of
docs/model/particles.md (``python benchmarks/exchange_interval.py --times 0.75 1.5 3 --docs``).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
COMMAND = "python benchmarks/exchange_interval.py --times 0.75 1.5 3 --docs"


def one_run(scene, interval: int, steps: int, out: Path) -> dict:
    from coupling.run.driver import run
    from coupling.scene.resolver import resolve

    raw = copy.deepcopy(scene.extra["raw"])
    raw.setdefault("coupling", {})["exchange_interval"] = int(interval)
    raw["dem"]["steps"] = int(steps)
    out_cfg = raw.setdefault("output", {})
    out_cfg.update({"snapshot_interval": 0, "checkpoint_interval": 0, "columns_every": 0,
                    "write": ["timeseries", "triggers"]})
    sc = resolve(raw, source=scene.source)
    t0 = time.perf_counter()
    summary = run(sc, out, overwrite=True)
    wall = time.perf_counter() - t0
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    return {"interval": interval, "wall_s": wall, **multiples(out, interval, sc.dt),
            "first_trigger_time":
            summary["first_trigger_time"], "triggered_fraction": summary["triggered_fraction"],
            "t": ts["time"].tolist(), "mobile_fraction": (ts["n_mobile"] /
                                                         summary["n_particles"]).tolist()}


def multiples(out: Path, interval: int, dt: float) -> dict:
    """Trigger intervals (in steps) of a run and the fraction that are multiples of E."""
    trig = np.genfromtxt(out / "triggers.csv", delimiter=",", names=True, ndmin=1)
    tt = np.asarray(trig["trigger_time"], dtype=float)
    steps = np.unique(np.rint(tt[np.isfinite(tt)] / dt).astype(np.int64))
    gaps = np.diff(steps)
    gaps = gaps[gaps > 0]
    frac = float(np.mean(gaps % interval == 0)) if gaps.size and interval > 1 else None
    return {"n_trigger_intervals": int(gaps.size), "multiple_of_E_fraction": frac,
            "trigger_intervals": gaps.tolist(),
            "interval_equal_E_fraction": float(np.mean(gaps == interval)) if gaps.size
            else None}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="simulation1")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--intervals", type=int, nargs="+", default=[1, 5, 10, 20, 50, 100])
    ap.add_argument("--times", type=float, nargs="+", default=None,
                    help="times at which the mobile fraction is compared (default: 4 times)")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args(argv)
    load = doc_tables.load_average()

    from coupling.scene.files import load_scene

    scene = load_scene(args.scene)
    intervals = sorted(set([1] + args.intervals))
    dt = scene.dt
    t_end = args.steps * dt
    times = args.times or [round(t_end * f, 6) for f in (0.25, 0.5, 0.75, 1.0)]
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        one_run(scene, 10, 20, Path(tmp) / "warm")  # compile kernels before timing
        for e in intervals:
            runs.append(one_run(scene, e, args.steps, Path(tmp) / f"e{e}"))
            print(f"  interval {e:4d}: {runs[-1]['wall_s']:.1f} s", flush=True)
    ref = runs[0]

    def frac_at(r, t):
        return float(np.interp(t, r["t"], r["mobile_fraction"]))

    rows = []
    for r in runs:
        ft, ft0 = r["first_trigger_time"], ref["first_trigger_time"]
        rows.append({
            "interval": r["interval"], "wall_s": r["wall_s"],
            "speedup": ref["wall_s"] / r["wall_s"],
            "first_trigger_time": ft,
            "n_trigger_intervals": r["n_trigger_intervals"],
            "multiple_of_E_fraction": r["multiple_of_E_fraction"],
            "interval_equal_E_fraction": r["interval_equal_E_fraction"],
            # the same statistic in the E = 1 reference: what it is without any lattice
            "reference_multiple_of_E_fraction": _mult(ref["trigger_intervals"], r["interval"]),
            "first_trigger_error": None if ft is None or ft0 is None else ft - ft0,
            "mobile_fraction": {str(t): frac_at(r, t) for t in times},
            "mobile_fraction_error": {str(t): frac_at(r, t) - frac_at(ref, t) for t in times},
        })
    print(f"{args.scene}: {args.steps} steps (t_end = {t_end:g}), reference = interval 1")
    head = (f"{'E':>5s} {'wall [s]':>9s} {'speedup':>8s} {'t_trig':>8s} {'dt_trig':>9s} "
            f"{'n_gaps':>7s} {'mult_E':>7s} {'ref':>6s} {'=E':>6s}")
    head += "".join(f" {'dmob@' + format(t, 'g'):>10s}" for t in times)
    print(head)
    for row in rows:
        ft = row["first_trigger_time"]
        err = row["first_trigger_error"]
        line = (f"{row['interval']:5d} {row['wall_s']:9.2f} {row['speedup']:8.2f} "
                f"{'-' if ft is None else format(ft, '.4f'):>8s} "
                f"{'-' if err is None else format(err, '+.4f'):>9s} "
                f"{row['n_trigger_intervals']:7d} {_pct(row['multiple_of_E_fraction']):>7s} "
                f"{_pct(row['reference_multiple_of_E_fraction']):>6s} "
                f"{_pct(row['interval_equal_E_fraction'] if row['interval'] > 1 else None):>6s}")
        line += "".join(f" {row['mobile_fraction_error'][str(t)]:+10.4f}" for t in times)
        print(line)
    result = {"scene": args.scene, "steps": args.steps, "dt": dt, "times": times,
              "rows": rows, "series": runs,
              "note": "wall times on a shared machine are noisy"}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "exchange_interval.json"
    path.write_text(json.dumps(result, indent=1))
    png = RESULTS / "exchange_interval.png"
    _plot(runs, rows, times, png)
    print(f"wrote {path} and {png}")
    if args.docs:
        header, cells = docs_table(rows, times)
        cap = doc_tables.caption(f"{args.scene}, {args.steps} steps; measured", load=load)
        doc_tables.write_table(doc_tables.DOCS / "model" / "particles.md", "exchange-interval",
                               cells, header, COMMAND, cap)
    return result


def _signed(x: float | None, fmt: str = "+.4f") -> str:
    return "–" if x is None else "0" if x == 0 else format(x, fmt)


def docs_table(rows: list[dict], times: list[float]) -> tuple[list[str], list[list[str]]]:
    """The docs' table: one row per interval E (the columns the script prints, but speed-up)."""
    header = ["E", "wall [s]", "t_trig", "dt_trig", "n_gaps", "mult_E", "ref", "=E",
              *(f"dmob@{t:g}" for t in times)]
    cells = []
    for r in rows:
        ft = r["first_trigger_time"]
        eq = r["interval_equal_E_fraction"] if r["interval"] > 1 else None
        cells.append([str(r["interval"]), f"{r['wall_s']:.2f}",
                      "–" if ft is None else f"{ft:.4f}", _signed(r["first_trigger_error"]),
                      str(r["n_trigger_intervals"]), _pct(r["multiple_of_E_fraction"]),
                      _pct(r["reference_multiple_of_E_fraction"]), _pct(eq),
                      *(_signed(r["mobile_fraction_error"][str(t)]) for t in times)])
    return header, cells


def _mult(gaps: list[int], interval: int) -> float | None:
    g = np.asarray(gaps)
    return float(np.mean(g % interval == 0)) if g.size and interval > 1 else None


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _plot(runs, rows, times, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    for r in runs:
        ax.plot(r["t"], r["mobile_fraction"], label=f"E = {r['interval']}")
    ax.set_xlabel("time")
    ax.set_ylabel("mobile fraction")
    ax.set_title("mobile fraction vs exchange interval E (steps)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    e = [row["interval"] for row in rows]
    err = [max(abs(v) for v in row["mobile_fraction_error"].values()) for row in rows]
    ax.plot(e, [row["speedup"] for row in rows], "o-", label="speed-up vs E = 1")
    ax.set_xscale("log")
    ax.set_xlabel("exchange interval E (DEM steps)")
    ax.set_ylabel("speed-up")
    ax2 = ax.twinx()
    ax2.plot(e, err, "s--", color="C3", label="max |mobile fraction error|")
    ax2.set_ylabel("max |mobile fraction - reference|", color="C3")
    ax.grid(alpha=0.3)
    ax.set_title("cost and accuracy of the exchange interval")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
