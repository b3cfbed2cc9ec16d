"""The short Simulation 1 / 2 runs of docs/model/analysis.md and their analysis numbers.

Regenerates the table of docs/model/analysis.md, "Measured on short real runs" (``--docs``
writes table ``analysis-short`` there): for simulation1 and simulation2 runs

    rainslide run NAME --steps 10000 --set output.snapshot_interval=250 --out DIR
    rainslide analyze DIR

(this checkout's code: ``python -m coupling``) into ``benchmarks/results/analysis_short/NAME/``
and reads ``summary.json`` and ``analysis/analysis.json``: the triggering windows, the trigger
intervals' fits, eq. 19 against the simulated mean velocity and the segregation statistic.
Writes ``benchmarks/results/analysis_short.json``. ``--runs DIR`` reads run directories made
earlier (DIR/simulation1, DIR/simulation2, each analysed) instead of running.

    python benchmarks/analysis_short.py [--docs]  # ~50 s on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/analysis_short.py --docs"
DOC = doc_tables.DOCS / "model" / "analysis.md"
OUT = doc_tables.RESULTS / "analysis_short"
SCENES = {"simulation1": "Simulation 1", "simulation2": "Simulation 2"}
STEPS = 10000


def cli(*args: str) -> float:
    """``python -m coupling ARGS`` with this checkout's code; its wall time."""
    return doc_tables.run_python("-m", "coupling", *args)


def run(scene: str, out: Path) -> dict[str, float]:
    """Run and analyse SCENE into out; the wall times."""
    walls = {"run": cli("run", scene, "--steps", str(STEPS), "--set",
                        "output.snapshot_interval=250", "--out", str(out), "--overwrite", "-q")}
    walls["analyze"] = cli("analyze", str(out))
    return walls


def sci(x: float) -> str:
    """x as 6e-4 (one significant digit, no exponent padding)."""
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def max_abs_vx(run_dir: Path) -> float:
    with open(run_dir / "timeseries.csv", newline="") as f:
        return max(abs(float(r["mean_vx"])) for r in csv.DictReader(f))


def lr_verdict(r: float, p: float) -> str:
    if p >= 0.1:
        return "not significant"
    return "power law favoured" if r > 0 else "exponential favoured"


def column(run_dir: Path) -> dict[str, str]:
    """The table's cells for one run directory."""
    s = json.loads((run_dir / "summary.json").read_text())
    a = json.loads((run_dir / "analysis" / "analysis.json").read_text())
    if s["status"] != "completed" or s["steps"] != STEPS:
        raise SystemExit(f"{run_dir}: status {s['status']!r} after {s['steps']} steps")
    w, sec = a["windows"], a["sections"]
    ti, mv, seg = sec["trigger_intervals"], sec["mean_velocity"], sec["segregation"]
    lsq, ml = ti["lsq"], ti["ml"]
    verdict = "not rejected" if ml["p_value"] >= 0.1 else "rejected"
    step = "step" if ml["xmin"] == 1 else "steps"
    if seg["skipped"]:
        segregation = "—"
    else:
        frac = ", ".join(f"{n / m:.2f}" for n, m in zip(seg["n_large"], seg["n_all"], strict=True))
        segregation = (f"{frac} (χ² p = {sci(seg['p_homogeneous'])}); along the slope "
                       f"p = {seg['p_x']:.2f}")
    return {
        "windows": " / ".join(f"{w[k]:.3g}" for k in ("t_first", "t_10", "t_failure", "t_end")),
        "fraction": f"{s['triggered_fraction']:.2f}",
        "lsq": f"{lsq['alpha']:.2f} ± {lsq['alpha_err']:.2f}, {lsq['r2']:.3f}",
        "ml": (f"{ml['alpha']:.2f} ± {ml['alpha_err']:.2f} ({ml['xmin']:g} {step}), "
               f"p = {ml['p_value']:.2f} {verdict}, R = {ml['lr_exponential']:+.1f} "
               f"(p = {sci(ml['p_exponential'])}: "
               f"{lr_verdict(ml['lr_exponential'], ml['p_exponential'])})"),
        "lognormal": f"R = {ml['lr_lognormal']:+.1f}, p = {ml['p_lognormal']:.2f}",
        "mode": f"{ti['mode_steps']} step{'s' if ti['mode_steps'] != 1 else ''} "
                f"({100 * ti['mode_share']:.0f} %)",
        "eq19": (f"{mv['mean_mass']:.3g}, {mv['mean_mu_D']:.3f}, {mv['v_inf']:.3f} vs "
                 f"{mv['final_sim']:.3f}"),
        "rms": f"{100 * mv['rms'] / max_abs_vx(run_dir):.0f} %",
        "segregation": segregation,
    }


ROWS = [("first trigger / 10 % / 50 % (t0) / end of triggering", "windows"),
        ("triggered fraction at t = 10", "fraction"),
        ("trigger intervals: LSQ pdf α, R²", "lsq"),
        ("trigger intervals: ML α (x_min), bootstrap p, LR vs exp", "ml"),
        ("trigger intervals: ML LR vs lognormal", "lognormal"),
        ("most common interval", "mode"),
        ("eq. 19: ⟨m⟩, ⟨μ_D⟩, v∞ vs simulated v_x at t = 10", "eq19"),
        ("eq. 19 RMS over t ≥ t0 (% of max v_x)", "rms"),
        ("segregation (landslide only): large fraction bottom → top", "segregation")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=None, metavar="DIR",
                    help="read DIR/simulation1, DIR/simulation2 (run and analysed earlier) "
                         "instead of running")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    walls: dict[str, dict[str, float]] = {}
    base = args.runs or OUT
    cols = {}
    for scene in SCENES:
        if args.runs is None:
            walls[scene] = run(scene, base / scene)
        cols[scene] = column(base / scene)
    header = ["", *SCENES.values()]
    rows = [[label, *(cols[s][key] for s in SCENES)] for label, key in ROWS]
    if walls:
        rows.append(["wall time: run, analyze (this machine)",
                     *(f"{walls[s]['run']:.0f} s, {walls[s]['analyze']:.0f} s" for s in SCENES)])
    print(doc_tables.markdown_table(header, rows))
    doc_tables.save_json("analysis_short.json", {"columns": cols, "wall_time_s": walls,
                                                 "runs": str(base)}, load)
    if args.docs:
        if args.runs is None:
            cap = doc_tables.caption(load=load)
        else:
            cap = doc_tables.caption(f"Measured (the runs in `{base}` read, not rerun)",
                                     load=load)
        doc_tables.write_table(DOC, "analysis-short", rows, header, COMMAND, cap)


if __name__ == "__main__":
    main()
