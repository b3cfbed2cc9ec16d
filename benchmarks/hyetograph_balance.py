"""The water balance of the two hyetograph scenes (value and flux surface) from their runs.

Regenerates the table of docs/model/hydrology.md, "In runs" (``--docs`` writes table
``hyetograph-balance`` there): runs ``rainslide run examples/hyetograph.toml`` and
``rainslide run examples/hyetograph_flux.toml`` (1500 steps each, this checkout's code:
``python -m coupling run``) into ``benchmarks/results/hyetograph/<scene>/`` and reads their
``summary.json``: the first trigger time, the triggered fraction and the ``water_balance``
totals (sums over the 300 columns, z* units). Writes ``benchmarks/results/hyetograph_balance.json``.

    python benchmarks/hyetograph_balance.py [--docs]  # ~15 s on a loaded 2-core machine
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

COMMAND = "python benchmarks/hyetograph_balance.py --docs"
SCENES = {"hyetograph": "hyetograph (value)", "hyetograph_flux": "hyetograph_flux"}
OUT = doc_tables.RESULTS / "hyetograph"
HEADER = ["scene", "first trigger", "triggered fraction", "offered", "infiltrated", "runoff",
          "drained", "stored", "physical departure", "closure_relative_max"]


def run(scene: str) -> tuple[dict, float]:
    """``rainslide run examples/SCENE.toml`` with this checkout's code; (summary, wall time)."""
    out = OUT / scene
    wall = doc_tables.run_python("-m", "coupling", "run", f"examples/{scene}.toml", "--out",
                                 str(out), "--overwrite", "-q")
    return json.loads((out / "summary.json").read_text()), wall


def amount(x: float) -> str:
    return "0" if x == 0 else f"{x:.1f}".replace("-", "−")


def row(name: str, s: dict) -> list[str]:
    wb = s["water_balance"]
    t = wb["totals"]
    offered = amount(t["offered"])
    if wb["surface"] == "value" and t["offered"] == t["infiltrated"]:
        offered += " (= infiltrated)"
    first = "none" if s["first_trigger_time"] is None else f"{s['first_trigger_time']:g}"
    return [name, first, f"{s['triggered_fraction']:.3f}", offered, amount(t["infiltrated"]),
            amount(t["runoff"]), amount(t["drained"]), amount(t["storage"]),
            amount(t["physical_departure"]), f"{t['closure_relative_max']:.0e}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    doc_tables.add_docs_option(ap)
    args = ap.parse_args()
    load = doc_tables.load_average()
    summaries, walls = {}, {}
    for scene in SCENES:
        summaries[scene], walls[scene] = run(scene)
        s = summaries[scene]
        if s["status"] != "completed" or s["steps"] != 1500:
            raise SystemExit(f"{scene}: status {s['status']!r} after {s['steps']} steps")
    rows = [row(name, summaries[scene]) for scene, name in SCENES.items()]
    print(doc_tables.markdown_table(HEADER, rows))
    print("\nwall time " + ", ".join(f"{k} {v:.0f} s" for k, v in walls.items()))
    doc_tables.save_json("hyetograph_balance.json", {
        scene: {"first_trigger_time": s["first_trigger_time"],
                "triggered_fraction": s["triggered_fraction"], "steps": s["steps"],
                "water_balance": {k: v for k, v in s["water_balance"].items()
                                  if k != "per_column"},
                "wall_time_s": walls[scene]} for scene, s in summaries.items()}, load)
    if args.docs:
        doc_tables.write_table(doc_tables.DOCS / "model" / "hydrology.md", "hyetograph-balance",
                               rows, HEADER, COMMAND, doc_tables.caption(load=load))


if __name__ == "__main__":
    main()
