"""The verification study's tables in docs/ (``rainslide verify``, ``hydro.verify.run_study``).

Runs the study into ``benchmarks/results/verify/`` (``verify.json``, ``verify.md``, the
figures: ~2-5 min on a loaded 2-core machine), or with ``--from-json`` reads a stored
``verify.json`` (``rainslide verify --out DIR`` writes ``DIR/verify.json``), and with ``--docs``
writes two tables from it:

* ``verify-study`` in docs/model/verification.md: each backend's error at the finest nz and its
  observed order per case of Figs. 2-3 and eq. (1);
* ``richards-orders`` in docs/model/richards.md: the richards backend against the exact Gardner
  infiltration (space and time orders, the water balance's closure).

    python benchmarks/verify_tables.py --docs [--from-json [benchmarks/results/verify/verify.json]]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hydro import verify

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

OUT = doc_tables.RESULTS / "verify"
COMMAND = "python benchmarks/verify_tables.py --docs"
FRACTIONS = {"1": "1", "0.75": "3/4", "0.5": "1/2", "0.333": "1/3"}
FIG3 = {"beta=2.5": "β = 2.5", "beta=2.5 noise": "β = 2.5 + noise",
        "beta=2.5 D0 z^-g noise": "β = 2.5, D0 z^-γ + noise", "beta=1.6": "β = 1.6"}
SAME_ALGEBRA = ("abm", "fipy", "skfem")
STUDY_HEADER = ["case", "abm", "fipy", "skfem", "skfem-p2", "order abm/fipy/skfem",
                "order skfem-p2"]
RICHARDS_HEADER = ["case", "runs", "error at the finest", "order"]


def case_label(case: str) -> str:
    """The docs' name of a study case ("fig2 alpha=0.75" -> "Fig. 2 α = 3/4")."""
    if case.startswith("fig2 alpha="):
        return f"Fig. 2 α = {FRACTIONS.get(case.split('=')[1], case.split('=')[1])}"
    if case.startswith("fig3 "):
        return f"Fig. 3 {FIG3.get(case[5:], case[5:])}"
    if case.startswith("eq1 fractional"):
        return "eq. (1), α = 3/4, β = 2: caputo-abm vs Mittag-Leffler"
    return case


def order_span(orders: list[float]) -> str:
    """One order, or the range "lo–hi" when they differ in print."""
    printed = sorted({f"{o:.2f}" for o in orders}, key=float)
    return printed[0] if len(printed) == 1 else f"{printed[0]}–{printed[-1]}"


def study_rows(summary: list[dict]) -> list[list[str]]:
    """One row per study case: the errors of the four backends, the orders (eq. 1: caputo-abm's
    order and error in the order column)."""
    by_case: dict[str, dict[str, dict]] = {}
    for s in summary:
        if not s["case"].startswith("richards"):
            by_case.setdefault(s["case"], {})[s["backend"]] = s
    rows = []
    for case, runs in by_case.items():
        if "caputo-abm" in runs and not any(b in runs for b in SAME_ALGEBRA):
            c = runs["caputo-abm"]
            rows.append([case_label(case), "", "", "", "", f"{c['order']:.2f} ({c['error']:.1e})",
                         ""])
            continue
        errors = [f"{runs[b]['error']:.2e}" if b in runs else "" for b in (*SAME_ALGEBRA,
                                                                           "skfem-p2")]
        same = [runs[b]["order"] for b in SAME_ALGEBRA if b in runs]
        p2 = f"{runs['skfem-p2']['order']:.2f}" if "skfem-p2" in runs else ""
        rows.append([case_label(case), *errors, order_span(same) if same else "", p2])
    return rows


def richards_table(study: dict) -> list[list[str]]:
    """The space and time rows of method richards and the worst balance closure."""
    rows = [r for r in study["rows"] if r["backend"] == "richards"]
    out = []
    for kind, level, fmt in (("space", "nz", "{:g}"), ("time", "dt", "{:g}")):
        runs = [r for r in rows if f" {kind} " in r["case"]]
        if not runs:
            continue
        name = runs[0]["case"].split(f"{kind} ", 1)[1].removeprefix("(").removesuffix(")")
        name = name.replace("^2", "²")
        values = [fmt.format(r[level]) for r in runs]
        steps = [study["constants"]["L"] / r["nz"] if kind == "space" else r["dt"] for r in runs]
        err = [r["error"] for r in runs]
        cells = [f"{e:.1e} ({level} = {v})" for e, v in zip(err[-2:], values[-2:], strict=True)]
        orders = [f"{verify.fit_order(steps[:3], err[:3]):.2f} ({values[0]}–{values[2]})"]
        if len(runs) > 3:
            orders.append(f"{verify.fit_order(steps, err):.2f} ({values[0]}–{values[-1]})")
        out.append([f"{kind}, {name}", f"{level} = " + ", ".join(values), ", ".join(cells),
                    ", ".join(orders)])
    closure = study["constants"]["richards"]["balance_closure_relative_max"]
    out.append(["water balance", "every run", f"closure ≤ {closure:.0e} relative", ""])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="nz <= 40 (not for the docs)")
    doc_tables.add_docs_option(ap, from_json=True)
    args = ap.parse_args()
    load = doc_tables.load_average()
    if args.from_json:
        path = OUT / "verify.json" if args.from_json is True else args.from_json
    else:
        verify.run_study(OUT, quick=args.quick)
        path = OUT / "verify.json"
    study = json.loads(Path(path).read_text())
    rows, rich = study_rows(study["summary"]), richards_table(study)
    print(doc_tables.markdown_table(STUDY_HEADER, rows))
    print()
    print(doc_tables.markdown_table(RICHARDS_HEADER, rich))
    if args.docs:
        if args.quick:
            ap.error("--docs with --quick: the docs' tables are of the full study")
        when = (doc_tables.stored_caption(path) if args.from_json
                else doc_tables.caption(load=load))
        doc_tables.write_table(doc_tables.DOCS / "model" / "verification.md", "verify-study",
                               rows, STUDY_HEADER, COMMAND, when)
        doc_tables.write_table(doc_tables.DOCS / "model" / "richards.md", "richards-orders",
                               rich, RICHARDS_HEADER, COMMAND, when)


if __name__ == "__main__":
    main()
