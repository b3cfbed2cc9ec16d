"""The Simulation 1 / 2 runs of docs/model/open-choices.md: eq. 19 and eq. 18 against the
particle model, what eq. 18 leaves out, Simulation 2 with bounded theta, the energy increments.

Regenerates four tables of docs/model/open-choices.md (``--docs``), all from the runs below
(this checkout's code, ``python -m coupling``), each analysed with ``rainslide analyze`` and,
where a table needs it, ``python benchmarks/eq18_terms.py DIR --every 2``:

* ``s1_every``, ``s2_every``: ``rainslide run simulationN --steps 3000 --set
  output.timeseries_every=1`` (a time-series row every step);
* ``s1_t20``: ``rainslide run simulation1 --steps 20000``;
* ``s2_t40``, ``s2_t100``: ``rainslide run simulation2 --steps 40000``, and its 10^5 steps;
* ``s2b_t40``, ``s2b_t100``: the same with ``--set soil.theta_s=0.4 --set soil.theta_r=0.0``.

The tables:

* ``eq19-applied``: per run the simulated mean v_x at the end, (1) eq. 19 as printed, (2) eq. 19
  with the applied coefficients against the mobile mean, (3) eq. 18 with the applied
  coefficients (``analysis.json``, ``sections.mean_velocity``; RMS over t >= t0 in % of
  max |<v_x>|), and the mean base share f_base over t >= t0;
* ``eq18-terms``: the mean x-accelerations term by term at one snapshot (``eq18_terms.json``);
* ``s2-bounded``: mean kinetic energy, <v_x>, mobile particles and mean theta of ``s2_t100`` and
  ``s2b_t100`` at t = 1 ... 100 (``timeseries.csv``);
* ``ke-increments``: the energy increments' fits, both readings (``sections.ke_increments``; the
  count of positive increments from ``report.md``).

The runs go to ``benchmarks/results/open_choices_runs/NAME/``; ``--runs DIR`` reads run
directories made earlier (DIR/NAME, analysed, with eq18_terms.json) instead of running.
Writes ``benchmarks/results/open_choices_runs.json``.

    python benchmarks/open_choices_runs.py [--docs]  # ~6 min on a loaded 2-core machine
    python benchmarks/open_choices_runs.py --quick   # 1/10 of the steps, ~2 min (no --docs)
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/open_choices_runs.py --docs"
DOC = doc_tables.DOCS / "model" / "open-choices.md"
OUT = doc_tables.RESULTS / "open_choices_runs"
BOUNDED = ["--set", "soil.theta_s=0.4", "--set", "soil.theta_r=0.0"]
EVERY_STEP = ["--set", "output.timeseries_every=1"]
ALPHA_MAX = 20.0  # the ML exponent's upper bound (coupling.analysis.fits.ALPHA_MAX)
# name: (scene, steps, extra arguments, eq18_terms)
RUNS = {
    "s1_every": ("simulation1", 3000, EVERY_STEP, False),
    "s2_every": ("simulation2", 3000, EVERY_STEP, False),
    "s1_t20": ("simulation1", 20000, [], True),
    "s2_t40": ("simulation2", 40000, [], True),
    "s2_t100": ("simulation2", 100000, [], True),
    "s2b_t40": ("simulation2", 40000, BOUNDED, True),
    "s2b_t100": ("simulation2", 100000, BOUNDED, True),
}
LABELS = {
    "s1_every": "Simulation 1, every step (t = 3)",
    "s2_every": "Simulation 2, every step (t = 3)",
    "s1_t20": "Simulation 1 (t = 20)",
    "s2_t40": "Simulation 2 (t = 40)",
    "s2_t100": "Simulation 2 (t = 100)",
    "s2b_t40": "Simulation 2, θ_s = 0.4 (t = 40)",
    "s2b_t100": "Simulation 2, θ_s = 0.4 (t = 100)",
}
EQ19_RUNS = ["s1_every", "s1_t20", "s2_t40", "s2_t100", "s2b_t40", "s2b_t100"]
# (run, snapshot time) of the eq18-terms table
EQ18_ROWS = [("s1_t20", 20.0), ("s2_t40", 12.0), ("s2_t40", 40.0), ("s2_t100", 100.0),
             ("s2b_t100", 100.0)]
TIMES = [1, 2, 5, 10, 20, 30, 40, 60, 80, 100]
# (run, reading, label) of the ke-increments table
KE_ROWS = [("s1_every", "rows", "Sim. 1, every step, rows"),
           ("s1_every", "events", "Sim. 1, every step, trigger events"),
           ("s2_every", "rows", "Sim. 2, every step, rows"),
           ("s2_every", "events", "Sim. 2, every step, trigger events"),
           ("s1_t20", "rows", "Sim. 1 (t = 20), rows of 10 steps"),
           ("s1_t20", "events", "Sim. 1 (t = 20), trigger events on those rows"),
           ("s2_t40", "rows", "Sim. 2 (t = 40), rows of 10 steps"),
           ("s2_t40", "events", "Sim. 2 (t = 40), trigger events on those rows"),
           ("s2b_t40", "rows", "Sim. 2 θ_s = 0.4 (t = 40), rows of 10 steps"),
           ("s2b_t40", "events", "Sim. 2 θ_s = 0.4 (t = 40), trigger events on those rows")]


def py(*args: str) -> float:
    """``python ARGS`` in the checkout with its code on the path; the wall time."""
    return doc_tables.run_python(*args)


def make(name: str, out: Path, scale: float) -> dict[str, float]:
    """Run, analyse and (where needed) eq18_terms one run; the wall times."""
    scene, steps, extra, eq18 = RUNS[name]
    if out.exists():  # rainslide run --overwrite refuses eq18_terms.json, a file no run writes
        shutil.rmtree(out)
    walls = {"run": py("-m", "coupling", "run", scene, "--steps", str(round(steps * scale)),
                       *extra, "--out", str(out), "--overwrite", "-q")}
    walls["analyze"] = py("-m", "coupling", "analyze", str(out))
    if eq18:
        walls["eq18_terms"] = py("benchmarks/eq18_terms.py", str(out), "--every", "2")
    return walls


def sci(x: float) -> str:
    """x as 6e-4 (one significant digit)."""
    if x == 0:
        return "0"
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def signed(x: float, fmt: str) -> str:
    return format(x, fmt).replace("-", "−")


def p_value(x: float) -> str:
    """A p-value: two decimals, or one significant digit below 0.01."""
    return f"{x:.2f}" if x >= 0.01 else sci(x)


def e2(x: float) -> str:
    """x as 3.29e-4 (three significant digits, no exponent padding)."""
    m, e = f"{x:.2e}".split("e")
    return f"{m}e{int(e)}"


def timeseries(run_dir: Path) -> dict[str, list[float]]:
    with open(run_dir / "timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def at(ts: dict[str, list[float]], key: str, t: float) -> float | None:
    """The row's value at time t (None when the run ends before t)."""
    times = ts["time"]
    i = min(range(len(times)), key=lambda k: abs(times[k] - t))
    return ts[key][i] if abs(times[i] - t) < 1e-6 else None


def analysis(run_dir: Path) -> dict:
    return json.loads((run_dir / "analysis" / "analysis.json").read_text())


def eq19_row(run_dir: Path) -> list[str]:
    mv = analysis(run_dir)["sections"]["mean_velocity"]
    ap = mv["applied"]
    vmax = max(abs(v) for v in timeseries(run_dir)["mean_vx"])

    def rms(x: float) -> str:
        return f"{100 * x / vmax:.1f} %"
    return [f"{mv['final_sim']:.3f}", f"{mv['final_model']:.3f}, {rms(mv['rms'])}",
            f"{ap['final_model_eq19']:.3f} ({ap['final_sim_mobile']:.3f}), "
            f"{rms(ap['rms_eq19'])}",
            f"{ap['final_model_eq18']:.3f}, {rms(ap['rms_eq18'])}",
            f"{ap['base_fraction']:.3f}", f"{mv['t0']:.3g}"]


def eq18_row(run_dir: Path, t: float) -> list[str] | None:
    rows = json.loads((run_dir / "eq18_terms.json").read_text())
    near = [r for r in rows if abs(r["time"] - t) < 1e-6]
    if not near:
        return None
    r = near[0]

    def f(x: float) -> str:
        return "0" if x == 0 else signed(x, ".3g") if abs(x) >= 0.01 else signed(x, ".2g")
    return [f(r["gravity"]), f"{f(r['friction'])} ({f(r['eq18_friction'])})",
            f"{f(r['viscosity'])} ({f(r['eq18_viscosity'])})", f(r["pairs_resting"]),
            signed(r["pairs_mobile"], "+.3f"), f(r["walls"])]


POSITIVE = re.compile(r"Up to the end of triggering \([^)]*\): (\d+) increments, (\d+) positive")


def ke_row(run_dir: Path, reading: str) -> list[str]:
    ke = analysis(run_dir)["sections"]["ke_increments"]
    positives = POSITIVE.findall((run_dir / "analysis" / "report.md").read_text())
    sec, pos = (ke, positives[0]) if reading == "rows" else (ke["events"], positives[1])
    g, lsq, cc, ml = sec["gauss"], sec["lsq"], sec["ccdf"], sec["ml"]
    early = f"{sec['n_early']}, {signed(g['r2'], '.2f')}, {sci(g['normal_p'])}" if g else "—"
    if ml:
        verdict = "not rejected" if ml["p_value"] >= 0.1 else "rejected"
        edge = (f" (edge of the range 1–{ALPHA_MAX:g}: cut off)"
                if ml["alpha"] >= 0.95 * ALPHA_MAX else "")
        fit = (f"{ml['alpha']:.2f} ± {ml['alpha_err']:.2f} ({ml['n_tail']}){edge}, p = "
               f"{ml['p_value']:.2f} {verdict}, R = {signed(ml['lr_exponential'], '+.1f')} "
               f"({p_value(ml['p_exponential'])}); vs lognormal R = "
               f"{signed(ml['lr_lognormal'], '+.1f')} ({p_value(ml['p_lognormal'])})")
    else:
        fit = "—"
    events = ""
    if reading == "events":
        ev = ke["events"]
        events = f" ({ev['n_events']} events on {ev['n_rows']} rows)"
    return [events, early, f"{pos[0]} ({pos[1]})",
            f"{signed(lsq['alpha'], '.2f')}, {lsq['r2']:.2f}" if lsq else "—",
            f"{signed(cc['alpha'], '.2f')}, {cc['r2']:.2f}" if cc else "—", fit]


def tables(base: Path) -> dict[str, tuple[list[str], list[list[str]]]]:
    out = {}
    out["eq19-applied"] = (
        ["run (horizon)", "simulated ⟨v_x⟩ at the end", "(1) eq. 19 as printed: end, RMS",
         "(2) eq. 19 applied, vs the mobile mean: end (sim), RMS", "(3) eq. 18 applied: end, RMS",
         "f_base (mean over t ≥ t0)", "t0"],
        [[LABELS[n], *eq19_row(base / n)] for n in EQ19_RUNS])
    rows = []
    for n, t in EQ18_ROWS:
        r = eq18_row(base / n, t)
        if r is not None:
            rows.append([f"{LABELS[n].split(' (')[0]}, t = {t:g}", *r])
    out["eq18-terms"] = (
        ["run, t", "gravity", "friction (eq. 18's)", "viscosity (eq. 18's γ⟨v⟩/⟨M⟩)",
         "pairs from resting", "pairs among mobile", "walls"], rows)
    pk, bd = timeseries(base / "s2_t100"), timeseries(base / "s2b_t100")

    def cells(ts: dict, key: str, fmt: str) -> list[str]:
        def show(v: float) -> str:
            return e2(v) if fmt == "e2" else format(v, fmt)
        return [show(v) if (v := at(ts, key, t)) is not None else "—" for t in TIMES]

    def pair(key: str, fmt: str) -> list[str]:
        return [f"{a} / {b}" for a, b in zip(cells(pk, key, fmt), cells(bd, key, fmt),
                                             strict=True)]
    out["s2-bounded"] = (
        ["t", *(f"{t:g}" for t in TIMES)],
        [["mean KE, packaged", *cells(pk, "mean_ke", "e2")],
         ["mean KE, θ_s = 0.4", *cells(bd, "mean_ke", "e2")],
         ["⟨v_x⟩, packaged", *cells(pk, "mean_vx", ".3f")],
         ["⟨v_x⟩, θ_s = 0.4", *cells(bd, "mean_vx", ".3f")],
         ["mobile, packaged / bounded", *pair("n_mobile", ".0f")],
         ["mean θ, packaged / bounded", *pair("mean_theta", ".3f")],
         ["f_base, packaged / bounded", *pair("base_fraction", ".2f")]])
    rows = []
    for n, reading, label in KE_ROWS:
        events, *rest = ke_row(base / n, reading)
        rows.append([label + events, *rest])
    out["ke-increments"] = (
        ["run, reading", "early: n, Gaussian R², normality p", "late: n (positive)",
         "LSQ pdf α, R²", "CCDF α, R²",
         "ML α ± σ (tail n), bootstrap p, LR vs exp (p); vs lognormal"], rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=None, metavar="DIR",
                    help="read DIR/NAME (run and analysed earlier) instead of running")
    ap.add_argument("--quick", action="store_true",
                    help="1/10 of the steps into benchmarks/results/open_choices_runs_quick/ "
                         "(tests the script; not for --docs)")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    if args.quick and args.docs:
        ap.error("--quick is a test of the script: its tables are not the page's")
    load = doc_tables.load_average()
    base = args.runs or (OUT.with_name(OUT.name + "_quick") if args.quick else OUT)
    walls: dict[str, dict[str, float]] = {}
    if args.runs is None:
        t0 = time.perf_counter()
        for name in RUNS:
            walls[name] = make(name, base / name, 0.1 if args.quick else 1.0)
            print(f"{name}: " + ", ".join(f"{k} {v:.0f} s" for k, v in walls[name].items()),
                  flush=True)
        walls["total"] = {"wall": time.perf_counter() - t0}
    tabs = tables(base)
    for name, (header, rows) in tabs.items():
        print(f"\n{name}\n" + doc_tables.markdown_table(header, rows))
    doc_tables.save_json("open_choices_runs_quick.json" if args.quick
                         else "open_choices_runs.json",
                         {"tables": tabs, "wall_time_s": walls, "runs": str(base)}, load)
    if args.docs:
        if walls:
            what = f"Measured (all runs {walls['total']['wall'] / 60:.0f} min)"
        else:
            what = f"Measured (the runs in `{base}` read, not rerun)"
        for name, (header, rows) in tabs.items():
            doc_tables.write_table(DOC, name, rows, header, COMMAND,
                                   doc_tables.caption(what, load=load))


if __name__ == "__main__":
    main()
