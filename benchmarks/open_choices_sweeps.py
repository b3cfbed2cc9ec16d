"""The sweeps of docs/model/open-choices.md (a) and (b): first trigger against k_p, beta, alpha.

Regenerates two tables of docs/model/open-choices.md (``--docs``):

* ``open-kp``: ``rainslide sweep examples/sweeps/open_kp.toml`` (75 first-trigger points: k_c x
  slope x k_p): the first trigger time at each k_p for every (k_c, slope), its relative change
  from k_p = 0 to 100 and the depth of the first failing particles;
* ``open-alpha-beta``: ``rainslide sweep examples/sweeps/open_alpha_beta.toml`` (243 points: a,
  k_c, L, beta, alpha): per column length L, the (a, k_c) pairs whose nine (alpha, beta) points
  all trigger by t = 5, the range over them of the change of the trigger time from beta = 2 to
  3 (alpha = 1) and from alpha = 1 to 0.5 (beta = 2.5), the range of their trigger times and
  the depths of their first failures.

The sweeps run with this checkout's code (``python -m coupling sweep ... --workers 1``) into
``benchmarks/results/open_choices/NAME/`` and are read with ``examples/sweeps/open_choices.py``
(``read_points``: results.csv and the kept runs' triggers.csv). ``--runs DIR`` reads sweep
folders made earlier (DIR/open_kp, DIR/open_alpha_beta) instead. Writes
``benchmarks/results/open_choices_sweeps.json``.

    python benchmarks/open_choices_sweeps.py [--docs]  # ~1.5 min on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

sys.path.insert(0, str(doc_tables.ROOT / "examples" / "sweeps"))
import open_choices  # noqa: E402

COMMAND = "python benchmarks/open_choices_sweeps.py --docs"
DOC = doc_tables.DOCS / "model" / "open-choices.md"
OUT = doc_tables.RESULTS / "open_choices"
SWEEPS = ("open_kp", "open_alpha_beta")
T_END = 5.0


def sweep(name: str, out: Path) -> float:
    """``rainslide sweep examples/sweeps/NAME.toml --out OUT --workers 1``; its wall time."""
    if out.exists():  # rainslide sweep refuses a used folder (its --resume would mix)
        shutil.rmtree(out)
    return doc_tables.run_python("-m", "coupling", "sweep", f"examples/sweeps/{name}.toml",
                                 "--out", str(out), "--workers", "1", "-q")


def pct(x: float) -> str:
    return f"{100 * x:+.1f} %".replace("-", "−")


def span(xs: list[float], fmt: str = "{:.3g}") -> str:
    lo, hi = min(xs), max(xs)
    return fmt.format(lo) if lo == hi else f"{fmt.format(lo)} … {fmt.format(hi)}"


def pct_span(xs: list[float]) -> str:
    lo, hi = min(xs), max(xs)
    return pct(lo) if lo == hi else f"{pct(lo)} … {pct(hi)}"


def depths(pts: list[dict]) -> str:
    ds = sorted({p["depth"] for p in pts if p["depth"] is not None})
    return ", ".join(f"{d:g}" for d in ds) if ds else "—"


def kp_table(pts: list[dict]) -> tuple[list[str], list[list[str]], dict]:
    kps = sorted({p["dem.k_p"] for p in pts})
    header = ["k_c", "slope", *(f"k_p = {k:g}" if i == 0 else f"{k:g}"
                               for i, k in enumerate(kps)),
              f"k_p {kps[0]:g} → {kps[-1]:g}", "depth of the first failures"]
    rows, stats = [], {"triggering_40_70": 0, "depths_40_70": set()}
    for kc in sorted({p["dem.k_c"] for p in pts}):
        for slope in sorted({p["dem.slope_deg"] for p in pts}):
            grp = {p["dem.k_p"]: p for p in pts
                   if p["dem.k_c"] == kc and p["dem.slope_deg"] == slope}
            ts = [grp[k]["t"] for k in kps]
            cells = [f"{t:.3f}" if t is not None else f"none (t ≤ {T_END:g})" for t in ts]
            if ts[0] is None:
                change = "triggers only with pore pressure" if ts[-1] is not None else "—"
            else:
                change = pct((ts[-1] - ts[0]) / ts[0]) if ts[-1] is not None else "—"
            if slope >= 40:
                trig = [p for p in grp.values() if p["t"] is not None]
                stats["triggering_40_70"] += len(trig)
                stats["depths_40_70"] |= {p["depth"] for p in trig}
            rows.append([f"{kc:g}", f"{slope:g}°", *cells, change, depths(list(grp.values()))])
    stats["depths_40_70"] = sorted(stats["depths_40_70"])
    return header, rows, stats


def ab_table(pts: list[dict]) -> tuple[list[str], list[list[str]], dict]:
    header = ["L", "pairs triggering", "β 2 → 3", "α 1 → 0.5", "first trigger times",
              "depth of the first failures"]
    rows, stats = [], {"triggering_points": 0}
    pairs = sorted({(p["rain.a"], p["dem.k_c"]) for p in pts})
    for L in sorted({p["hydro.L"] for p in pts}):
        ok, beta, alpha = [], [], []
        for a, kc in pairs:
            grp = [p for p in pts if (p["rain.a"], p["dem.k_c"], p["hydro.L"]) == (a, kc, L)]
            if not grp or any(p["t"] is None for p in grp):
                continue
            at = {(p["hydro.alpha"], p["hydro.beta"]): p["t"] for p in grp}
            beta.append((at[(1.0, 3.0)] - at[(1.0, 2.0)]) / at[(1.0, 2.0)])
            alpha.append((at[(0.5, 2.5)] - at[(1.0, 2.5)]) / at[(1.0, 2.5)])
            ok += grp
        stats["triggering_points"] += len(ok)
        rows.append([f"{L:g}", f"{len(ok) // 9} of {len(pairs)}", pct_span(beta),
                     pct_span(alpha), span([p["t"] for p in ok], "{:.3f}"), depths(ok)])
    return header, rows, stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=None, metavar="DIR",
                    help="read the sweep folders DIR/open_kp, DIR/open_alpha_beta made earlier")
    ap.add_argument("--only", choices=SWEEPS, action="append", default=None,
                    help="only this sweep (repeatable; a test of the script, not for the docs)")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    names = args.only or list(SWEEPS)
    if args.docs and args.only:
        ap.error("--docs writes both tables: drop --only")
    load = doc_tables.load_average()
    base = args.runs or OUT
    walls: dict[str, float] = {}
    tables, stats = {}, {}
    for name in names:
        if args.runs is None:
            walls[name] = sweep(name, base / name)
        varied, pts = open_choices.read_points(base / name)
        make = kp_table if name == "open_kp" else ab_table
        header, rows, stats[name] = make(pts)
        tables[name] = (header, rows)
        print(f"{name}: {len(pts)} points" + (f", {walls[name]:.0f} s" if walls else ""))
        print(doc_tables.markdown_table(header, rows))
        print(json.dumps(stats[name]))
    doc_tables.save_json("open_choices_sweeps.json", {"tables": tables, "stats": stats,
                                                      "wall_time_s": walls}, load)
    if args.docs:
        for name in names:
            header, rows = tables[name]
            what = (f"Measured (sweep wall time {walls[name]:.0f} s)" if walls else
                    f"Measured (the sweep in `{base / name}` read, not rerun)")
            doc_tables.write_table(DOC, name.replace("_", "-"), rows, header, COMMAND,
                                   doc_tables.caption(what, load=load))


if __name__ == "__main__":
    main()
