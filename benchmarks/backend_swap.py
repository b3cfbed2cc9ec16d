"""Swapping the hydrology backend inside a coupled run: what each costs and what it changes.

Two scenes, each run for its first ``--steps`` steps (default 2000: t = 2, the triggering
phase during and after the rain) with every backend in ``hydro.methods`` of the scene, at its
default resolution (the scene's nz, dt) and at a coarser (nz/2, 2 dt) and a finer (2 nz, dt/2)
one:

- ``simulation1``: the paper's Simulation 1 (constant D, no noise: the analytic series applies);
- ``sim1-Dz-noise``: the same block with D(z) = 100 z^-0.5 and a stochastic forcing of
  amplitude 0.05 (every column its own), which leaves abm, fipy, skfem (and skfem-p2).

Per run: the first trigger time, the triggered fraction at the end, the mean |theta - theta_ref|
over the particles at the end against the reference run (the finest run of ``analytic`` where
it applies, else of ``abm``), the hydrology's wall time per exchange and in total
(``summary.json``'s ``hydro_wall_time`` / ``exchanges``) and the whole run's wall time. Per
scene it names the cheapest run whose first trigger time is within 1 % of the reference's.

    python benchmarks/backend_swap.py                     # both scenes, every backend
    python benchmarks/backend_swap.py --steps 1000 --scenes simulation1

Writes ``benchmarks/results/backend_swap.json``. Wall times on a shared machine are noisy; the
backends of one scene run back to back in one process (Taichi compiled once).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"

SCENES = {
    "simulation1": {},
    "sim1-Dz-noise": {"hydro.D0": 100.0, "hydro.gamma": 0.5, "hydro.noise": 0.05},
}
LEVELS = {"coarse": (0.5, 2.0), "default": (1.0, 1.0), "fine": (2.0, 0.5)}


def _scene(name: str, steps: int, method: str, level: str):
    import copy

    from coupling.scene import apply_overrides, load_scene, resolve

    base = load_scene("simulation1")
    h = base.resolved["hydro"]
    fz, fdt = LEVELS[level]
    over = {**SCENES[name], "dem.steps": steps, "hydro.method": method,
            "hydro.nz": max(2, int(round(h["nz"] * fz))), "hydro.dt": h["dt"] * fdt,
            "output.snapshot_interval": steps, "output.checkpoint_interval": 0,
            "output.columns_every": 0, "output.write": ["snapshots"]}
    raw = copy.deepcopy(base.extra["raw"])
    if "hydro.D0" in over:
        raw["hydro"].pop("D", None)  # D(z) = D0 z^-gamma replaces the constant D
    return resolve(apply_overrides(raw, over), source="simulation1.toml")


def _methods(name: str, steps: int) -> list[str]:
    import dataclasses

    import hydro

    sc = _scene(name, steps, "abm", "default")
    pb = sc.problem if sc.noise is None else dataclasses.replace(sc.problem, noise=sc.noise)
    return hydro.methods(pb, sc.resolved["hydro"]["t_end"])


def _final_theta(out: Path) -> np.ndarray:
    import meshio

    last = sorted((out / "snapshots").glob("particles_*.vtu"))[-1]
    return np.asarray(meshio.read(last).point_data["theta"], dtype=float)


def one(name: str, steps: int, method: str, level: str, out: Path) -> dict:
    from coupling.run import run

    sc = _scene(name, steps, method, level)
    t0 = time.perf_counter()
    s = run(sc, out, overwrite=True)
    wall = time.perf_counter() - t0
    h = sc.resolved["hydro"]
    return {"scene": name, "method": method, "level": level, "nz": h["nz"], "dt": h["dt"],
            "status": s["status"], "first_trigger_time": s["first_trigger_time"],
            "triggered_fraction": s["triggered_fraction"], "wall_s": wall,
            "hydro_s": s["hydro_wall_time"], "exchanges": s["exchanges"],
            "hydro_ms_per_exchange": 1e3 * s["hydro_wall_time"] / max(s["exchanges"], 1),
            "theta": _final_theta(out)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--methods", nargs="+", default=None, help="default: hydro.methods(scene)")
    ap.add_argument("--tag", default="")
    args = ap.parse_args(argv)
    rows: list[dict] = []
    best: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            methods = args.methods or _methods(name, args.steps)
            ref_method = "analytic" if "analytic" in methods else "abm"
            recs = []
            for m in methods:
                for level in LEVELS:
                    r = one(name, args.steps, m, level, Path(tmp) / f"{name}-{m}-{level}")
                    recs.append(r)
                    print(f"  {name:14s} {m:10s} {level:8s} t1 = {r['first_trigger_time']} "
                          f"wall {r['wall_s']:.1f} s", flush=True)
            ref = next(r for r in recs if r["method"] == ref_method and r["level"] == "fine")
            for r in recs:
                r["mean_abs_dtheta"] = float(np.mean(np.abs(r["theta"] - ref["theta"])))
                t1, t1r = r["first_trigger_time"], ref["first_trigger_time"]
                r["trigger_rel_err"] = (abs(t1 - t1r) / t1r if t1 is not None and t1r
                                        else None)
                r["reference"] = f"{ref_method} fine"
            ok = [r for r in recs if r["trigger_rel_err"] is not None
                  and r["trigger_rel_err"] <= 0.01]
            cheapest = min(ok, key=lambda r: r["hydro_s"]) if ok else None
            best[name] = (f"{cheapest['method']} {cheapest['level']} (nz={cheapest['nz']}, "
                          f"dt={cheapest['dt']:g})" if cheapest else "none")
            rows += recs
    print()
    print("| scene | method | level | nz | hydro dt | first trigger | rel. err | triggered "
          "fraction | mean abs dtheta | hydro ms / exchange | hydro s | run s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        t1 = "none" if r["first_trigger_time"] is None else f"{r['first_trigger_time']:.4f}"
        re_ = "n/a" if r["trigger_rel_err"] is None else f"{100 * r['trigger_rel_err']:.2f} %"
        print(f"| {r['scene']} | {r['method']} | {r['level']} | {r['nz']} | {r['dt']:g} | {t1} "
              f"| {re_} | {r['triggered_fraction']:.3f} | {r['mean_abs_dtheta']:.2e} | "
              f"{r['hydro_ms_per_exchange']:.3f} | {r['hydro_s']:.3f} | {r['wall_s']:.1f} |")
    print()
    for name, b in best.items():
        print(f"{name}: cheapest hydrology with the first trigger within 1 % of the reference: "
              f"{b}")
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"backend_swap{args.tag}.json"
    path.write_text(json.dumps({"steps": args.steps, "cheapest_within_1pct": best,
                                "rows": [{k: v for k, v in r.items() if k != "theta"}
                                         for r in rows]}, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
