"""The figure sweeps of docs/model/sweeps.md (Sec. 3.3, Figs. 19-23) and their power-law fits.

Regenerates the table of docs/model/sweeps.md (``--docs`` writes table ``paper-sweeps``): runs

    rainslide sweep examples/sweeps/NAME.toml --out DIR --workers 1
    rainslide analyze DIR

for NAME in fig19, fig20, fig21, fig21_wetbase, fig22, fig23_k1, fig23_k2 (this checkout's
code, ``python -m coupling``) into ``benchmarks/results/paper_sweeps/NAME/`` and reads
``results.csv`` (the trend of each figure's quantity) and ``analysis/analysis.json`` (the
least-squares power law ``y = c x^p`` per curve: exponent, its standard error, R^2). The
paper's side of the table (trend and fit as Sec. 3.3 states them) is fixed text in
:data:`FIGURES`. Writes ``benchmarks/results/paper_sweeps.json``. ``--runs DIR`` reads sweep
folders made earlier (DIR/NAME, analysed) instead of running.

    python benchmarks/paper_sweeps.py [--docs]  # ~5 min on a loaded 2-core machine
    python benchmarks/paper_sweeps.py --only fig19 --only fig21  # a part (not for --docs)
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/paper_sweeps.py --docs"
DOC = doc_tables.DOCS / "model" / "sweeps.md"
OUT = doc_tables.RESULTS / "paper_sweeps"
VX, SPEED, T1 = "final_mean_velocity_x", "final_mean_speed", "first_trigger_time"
# name: (figure, varied (fixed), the paper's trend and fit, the varied key)
FIGURES = {
    "fig19": ("19", "α ∈ [0.5, 1] (β = 2), slopes 40–70°",
              "trigger time rises as α falls; power law, R² = 0.9998", "hydro.alpha"),
    "fig20": ("20", "β ∈ [2, 3] (α = 1), slopes 40–70°",
              "rises with β (\"the same behaviour\", sub-diffusive); power law, R² = 0.9996",
              "hydro.beta"),
    "fig21": ("21", "μ_dlow0 ∈ [0.1, 0.8] (μ_d0 = 1.4)",
              "a power law, R² = 0.9929 (the text gives no direction or exponent)",
              "dem.mu_dlow0"),
    "fig21_wetbase": ("21, wet base (`fig21_wetbase`, θ(L) = d = 1)", "same", "same",
                      "dem.mu_dlow0"),
    "fig22": ("22", "γ ∈ [10⁻³, 10⁻¹]",
              "a power law, R² = 0.983 (no direction or exponent in the text)", "dem.gamma"),
    "fig23_k1": ("23 top", "k1 ∈ [0.002, 0.012] (k2 = 0.002)",
                 "\"not regular\", small variations", "dem.k1"),
    "fig23_k2": ("23 bottom", "k2 ∈ [0.0005, 0.004] (k1 = 0.004)",
                 "\"not regular\", small variations", "dem.k2"),
}
HEADER = ["figure", "varied (fixed)", "paper: trend, fit", "ours: trend",
          "ours: p (R²) per curve", "sweep wall time"]


def cli(*args: str) -> float:
    """``python -m coupling ARGS`` with this checkout's code; its wall time."""
    return doc_tables.run_python("-m", "coupling", *args)


def g(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}".replace("-", "−")


def signed(x: float, fmt: str) -> str:
    return format(x, fmt).replace("-", "−")


def points(sweep_dir: Path) -> list[dict[str, str]]:
    with open(sweep_dir / "results.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "completed"]
    for r in rows:
        vx, vy, vz = (float(r[f"final_mean_velocity_{c}"]) for c in "xyz")
        r[SPEED] = str((vx * vx + vy * vy + vz * vz) ** 0.5)
    return rows


def fits(sweep_dir: Path, key: str, quantity: str) -> list[dict]:
    doc = json.loads((sweep_dir / "analysis" / "analysis.json").read_text())
    return [f for f in doc["fits"] if f["parameter"] == key and f["quantity"] == quantity]


def curve(rows: list[dict[str, str]], key: str, quantity: str,
          where: dict[str, float] | None = None) -> list[tuple[float, float]]:
    """(x, y) sorted by x, of the points with the values ``where`` of the other keys."""
    sel = [r for r in rows if all(abs(float(r[k]) - v) < 1e-12
                                  for k, v in (where or {}).items())]
    return sorted((float(r[key]), float(r[quantity])) for r in sel if r[quantity] != "")


def direction(ys: list[float]) -> str:
    d = [b - a for a, b in zip(ys, ys[1:], strict=False)]
    if all(x == 0 for x in d):
        return "none"
    if all(x > 0 for x in d):
        return "rises"
    if all(x < 0 for x in d):
        return "falls"
    return "not monotone"


def fit_range(fs: list[dict]) -> str:
    """The exponents (R²) of several curves as a range."""
    ok = [f for f in fs if f.get("fitted")]
    if not ok:
        return "no fit"
    ps = sorted(f["exponent"] for f in ok)
    rs = sorted(f["r2"] for f in ok)
    p = g(ps[0], 3) if ps[0] == ps[-1] else f"{signed(ps[0], '.3f')} … {signed(ps[-1], '.3f')}"
    r = f"{rs[0]:.4f}" if rs[0] == rs[-1] else f"{rs[0]:.4f}–{rs[-1]:.4f}"
    return f"{p} ({r})"


def one_fit(fs: list[dict], err: bool = True) -> str:
    if len(fs) != 1 or not fs[0].get("fitted"):
        return "constant, no fit" if fs and not fs[0].get("fitted") else "no fit"
    f = fs[0]
    e = f" ± {f['exponent_err']:.3f}" if err else ""
    return f"{signed(f['exponent'], '.3f')}{e} ({f['r2']:.4g})"


def first_trigger_row(name: str, d: Path) -> tuple[str, str]:
    key = FIGURES[name][3]
    rows = points(d)
    c60 = curve(rows, key, T1, {"dem.slope_deg": 60.0})
    lo, hi = c60[0], c60[-1]
    if name == "fig19":  # the paper: rises as alpha falls
        trend = direction([y for _, y in reversed(c60)])
        by_slope = [(float(r["dem.slope_deg"]), float(r[T1])) for r in rows
                    if float(r[key]) == 1.0]
        by_slope.sort()
        text = (f"{trend}: 60°: {g(hi[1])} (α = {hi[0]:g}) → {g(lo[1])} (α = {lo[0]:g}); "
                f"{direction([y for _, y in by_slope])} with the slope (α = 1: "
                f"{g(by_slope[0][1])} at {by_slope[0][0]:g}° → {g(by_slope[-1][1])} at "
                f"{by_slope[-1][0]:g}°)")
        if trend != "rises":
            text = f"**{text}**"
    else:  # fig20, the paper: rises with beta
        trend = direction([y for _, y in c60])
        text = f"{trend}: 60°: {g(lo[1])} (β = {lo[0]:g}) → {g(hi[1])} (β = {hi[0]:g})"
        if trend != "rises":
            text = f"**{trend}**" + text[len(trend):]
    return text, fit_range(fits(d, key, T1))


def velocity_row(name: str, d: Path) -> tuple[str, str]:
    key = FIGURES[name][3]
    rows = points(d)
    c = curve(rows, key, VX)
    ys = [y for _, y in c]
    trend = direction(ys)
    if trend == "none":
        return (f"**none**: v_x = {g(ys[0], 5)} for all {len(ys)}, bit for bit",
                "constant, no fit")
    if trend == "not monotone":
        lo, hi = min(ys), max(ys)
        half = 100 * (hi - lo) / (hi + lo)
        text = f"not monotone, v_x {g(lo, 3)}–{g(hi, 3)} (±{half:.1f} % about the middle)"
    else:
        text = f"{trend}: v_x {g(ys[0])} → {g(ys[-1])}"
    if name == "fig23_k2":
        t = [y for _, y in curve(rows, key, T1)]
        text += f"; first trigger {g(t[0], 3)} → {g(t[-1], 3)}"
    fit = one_fit(fits(d, key, VX))
    if name == "fig22":
        fit = f"v_x {fit}, \\|v\\| {one_fit(fits(d, key, SPEED), err=False)}"
    return text, fit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=None, metavar="DIR",
                    help="read the sweep folders DIR/NAME (run and analysed) instead of running")
    ap.add_argument("--only", choices=list(FIGURES), action="append", default=None,
                    help="only this sweep (repeatable; a test of the script, not for --docs)")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    if args.docs and args.only:
        ap.error("--docs writes every figure's row: drop --only")
    names = args.only or list(FIGURES)
    load = doc_tables.load_average()
    base = args.runs or OUT
    walls: dict[str, dict[str, float]] = {}
    rows = []
    for name in names:
        d = base / name
        if args.runs is None:
            if d.exists():  # rainslide sweep refuses a used folder (its --resume would mix)
                shutil.rmtree(d)
            walls[name] = {"sweep": cli("sweep", f"examples/sweeps/{name}.toml", "--out",
                                        str(d), "--workers", "1", "-q")}
            walls[name]["analyze"] = cli("analyze", str(d))
            print(f"{name}: sweep {walls[name]['sweep']:.0f} s, analyze "
                  f"{walls[name]['analyze']:.0f} s", flush=True)
        make = first_trigger_row if name in ("fig19", "fig20") else velocity_row
        trend, fit = make(name, d)
        fig, varied, paper, _ = FIGURES[name]
        wall = f"{walls[name]['sweep']:.0f} s" if name in walls else "not rerun"
        rows.append([fig, varied, paper, trend, fit, wall])
    print(doc_tables.markdown_table(HEADER, rows))
    doc_tables.save_json("paper_sweeps.json", {"rows": rows, "wall_time_s": walls,
                                               "runs": str(base)}, load)
    if args.docs:
        what = ("Measured (one worker)" if walls else
                f"Measured (the sweeps in `{base}` read, not rerun)")
        doc_tables.write_table(DOC, "paper-sweeps", rows, HEADER, COMMAND,
                               doc_tables.caption(what, load=load))


if __name__ == "__main__":
    main()
