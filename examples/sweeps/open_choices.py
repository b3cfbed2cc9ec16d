"""Tables of the open-choice study (docs/model.md, "Open choices"): first trigger against k_p,
alpha and beta, and the depth of the first failing particles.

Reads a sweep folder written by ``rainslide sweep`` (``results.csv``, and, for the depth,
``points/NNNN/run/triggers.csv`` of a sweep with ``keep_runs = true`` and ``"triggers"`` in
``output.write``) and prints, for every combination of the varied keys other than the one
studied, the first trigger time at each value of the studied key, the relative change across
it and the depth below the surface of the first failing particles::

    python examples/sweeps/open_choices.py runs/open_kp [--key dem.k_p]
    python examples/sweeps/open_choices.py runs/open_ab --key hydro.beta --fix hydro.alpha=1
    python examples/sweeps/open_choices.py runs/open_ab --key hydro.alpha --fix hydro.beta=2.5

Also prints the bound of eqs. (7)-(9) on what pore pressure can do at a slope steeper than
the friction angle (:func:`pore_pressure_bound`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import defaultdict
from pathlib import Path


def pore_pressure_bound(slope_deg: float, friction_angle_deg: float, c_k: float,
                        m: float, g: float = 1.0) -> float:
    """Largest relative lowering of the trigger water content theta* that pore pressure can
    bring to a resting particle (eqs. 7-9, pair forces left out, 1 + theta ~ 1).

    Without pore pressure a particle fails when C' = c_k exp(-k_c theta) falls below the
    demand left over by friction, m g (sin phi - cos phi tan phi'); a pore pressure at least
    the normal load removes F_s, so C' has to fall only below m g sin phi. The two theta* differ
    by ln(sin phi / (sin phi - cos phi tan phi')) / k_c, the dry one is
    ln(c_k / (m g (sin phi - cos phi tan phi'))) / k_c: their ratio does not depend on k_c (nor
    on k_p). Infinite where friction alone holds (phi <= phi'): pore pressure is then needed.
    """
    phi, phf = math.radians(slope_deg), math.radians(friction_angle_deg)
    rest = math.sin(phi) - math.cos(phi) * math.tan(phf)
    if rest <= 0:
        return math.inf
    return math.log(math.sin(phi) / rest) / math.log(c_k / (m * g * rest))


def _num(s: str) -> float | None:
    return float(s) if s not in ("", None) else None


def read_points(folder: Path) -> tuple[list[str], list[dict]]:
    """The varied keys and one dict per completed point: the varied values, ``t`` (first
    trigger time or None), ``depth`` (of the first failing particles, None without a
    triggers.csv) and ``n_first`` (how many fail in the first interval)."""
    rows = list(csv.DictReader((folder / "results.csv").open()))
    head = list(rows[0].keys()) if rows else []
    varied = head[1:head.index("status")] if "status" in head else []
    out = []
    for r in rows:
        if r["status"] != "completed":
            continue
        p = {k: float(r[k]) for k in varied}
        p["t"] = _num(r["first_trigger_time"])
        p["depth"], p["n_first"] = _first_depth(folder, int(r["point"]), p["t"])
        out.append(p)
    return varied, out


def _first_depth(folder: Path, point: int, t: float | None) -> tuple[float | None, int]:
    run = folder / "points" / f"{point:04d}" / "run"
    trig, summ = run / "triggers.csv", run / "summary.json"
    if t is None or not trig.exists() or not summ.exists():
        return None, 0
    part = json.loads(summ.read_text())["scene"]["particles"]
    # the surface of the regular (unjittered) block: its bottom layer at z = R, top at z + R
    surface = (part["nz"] - 1) * part["spacing"] + 2 * part["radius"]
    rows = [r for r in csv.DictReader(trig.open()) if abs(float(r["trigger_time"]) - t) < 1e-9]
    if not rows:
        return None, 0
    return max(surface - float(r["z0"]) for r in rows), len(rows)


def table(varied: list[str], pts: list[dict], key: str, fix: dict[str, float]) -> list[str]:
    """Markdown rows: the other keys, t at each value of ``key``, (t_last - t_first)/t_first
    over the values of ``key`` in increasing order, and the depth range of the first
    failures."""
    pts = [p for p in pts if all(abs(p[k] - v) < 1e-12 for k, v in fix.items())]
    others = [k for k in varied if k != key and k not in fix]
    vals = sorted({p[key] for p in pts})
    groups: dict[tuple, dict[float, dict]] = defaultdict(dict)
    for p in pts:
        groups[tuple(p[k] for k in others)][p[key]] = p
    short = [k.split(".")[-1] for k in others]
    lines = ["| " + " | ".join(short + [f"t at {key.split('.')[-1]} = {v:g}" for v in vals]
                               + ["change", "depth"]) + " |",
             "|" + "---|" * (len(short) + len(vals) + 2)]
    for g in sorted(groups):
        row = groups[g]
        ts = [row.get(v, {}).get("t") for v in vals]
        t0, t1 = ts[0], ts[-1]
        change = ("%+.1f %%" % (100 * (t1 - t0) / t0) if t0 and t1 else
                  "no trigger at first" if t1 else "no trigger at last" if t0 else "-")
        ds = [row[v]["depth"] for v in vals if v in row and row[v]["depth"] is not None]
        depth = (f"{min(ds):g}" if ds and min(ds) == max(ds) else
                 f"{min(ds):g}-{max(ds):g}" if ds else "-")
        lines.append("| " + " | ".join([f"{x:g}" for x in g]
                                       + [f"{t:.4g}" if t is not None else "none" for t in ts]
                                       + [change, depth]) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--key", default="dem.k_p", help="the varied key studied (columns)")
    ap.add_argument("--fix", action="append", default=[], metavar="KEY=VALUE",
                    help="keep only the points with this value of another varied key")
    ap.add_argument("--bound", action="store_true",
                    help="also print pore_pressure_bound for the Simulation 1 particle")
    a = ap.parse_args(argv)
    varied, pts = read_points(a.folder)
    fix = {k: float(v) for k, v in (f.split("=", 1) for f in a.fix)}
    print("\n".join(table(varied, pts, a.key, fix)))
    if a.bound:
        for s in (30, 40, 50, 60, 70):
            b = pore_pressure_bound(s, 40.0, 0.5 * 1.05, 0.007)
            print(f"slope {s}: pore pressure can lower theta* by at most {100 * b:.1f} %"
                  if math.isfinite(b) else f"slope {s}: friction alone holds; pore pressure "
                  "is needed to trigger")


if __name__ == "__main__":
    main()
