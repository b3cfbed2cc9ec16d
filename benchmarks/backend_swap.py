"""Swapping the hydrology backend inside a coupled run: what each costs and what it changes.

Two scenes, each run for its first ``--steps`` steps (default 2000: t = 2, the triggering
phase during and after the rain) with every backend in ``hydro.methods`` of the scene, at its
default resolution (the scene's nz, dt) and at a coarser (nz/2, 2 dt) and a finer (2 nz, dt/2)
one:

- ``simulation1``: the paper's Simulation 1 (constant D, no noise: the analytic series applies);
- ``sim1-Dz-noise``: the same block with D(z) = 100 z^-0.5 and a stochastic forcing of
  amplitude 0.05 (every column its own), which leaves abm, fipy, skfem (and skfem-p2).

``richards`` (the classical Richards equation, not the paper's eq. 2) runs on both scenes too,
on the soil of ``examples/richards.toml`` (van Genuchten, K_s = 10, h0 = -20) under the scene's
rain read as a surface flux (1 length unit per time unit until t = 1), with the scene's noise in
the second one (every one of the 300 columns its own); its hydro.dt is its scene default, one
exchange (sub-steps adapt inside), halved / doubled by the levels. Its theta (above theta_r) is
other physics: its reference is its own finest run.

Per run: the first trigger time, the triggered fraction at the end, the mean |theta - theta_ref|
over the particles at the end against the reference run (the finest run of ``analytic`` where
it applies, else of ``abm``; richards: its own), the hydrology's wall time per exchange and in total
(``summary.json``'s ``hydro_wall_time`` / ``exchanges``) and the whole run's wall time. Per
scene it names the cheapest run whose first trigger time is within 1 % of the reference's.

    python benchmarks/backend_swap.py                     # both scenes, every backend
    python benchmarks/backend_swap.py --steps 1000 --scenes simulation1
    python benchmarks/backend_swap.py --richards-cost     # richards' cost per exchange only
    python benchmarks/backend_swap.py --richards-cost --docs  # ... into docs/model/richards.md

Writes ``benchmarks/results/backend_swap.json``. Wall times on a shared machine are noisy; the
backends of one scene run back to back in one process (Taichi compiled once).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import doc_tables  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
RICHARDS_COST_HEADER = ["hydro.dt", "sub-steps / exchange", "iterations / exchange",
                        "ms / exchange"]

SCENES = {
    "simulation1": {},
    "sim1-Dz-noise": {"hydro.D0": 100.0, "hydro.gamma": 0.5, "hydro.noise": 0.05},
}
LEVELS = {"coarse": (0.5, 2.0), "default": (1.0, 1.0), "fine": (2.0, 0.5)}
#: the soil of examples/richards.toml (method "richards" only)
RICHARDS = {"soil.model": "van_genuchten", "soil.theta_r": 0.05, "soil.theta_s": 0.45,
            "soil.alpha": 1.0, "soil.n": 2.0, "soil.K_s": 10.0, "soil.h0": -20.0}


def _scene(name: str, steps: int, method: str, level: str):
    import copy

    from coupling.scene.files import load_scene
    from coupling.scene.overrides import apply_overrides
    from coupling.scene.resolver import resolve

    base = load_scene("simulation1")
    h = base.resolved["hydro"]
    fz, fdt = LEVELS[level]
    dt = h["dt"]
    extra = {}
    if method == "richards":  # its scene default: one exchange; the [soil] model
        dt = base.resolved["dem"]["dt"] * base.resolved["coupling"]["exchange_interval"]
        extra = RICHARDS
    over = {**SCENES[name], **extra, "dem.steps": steps, "hydro.method": method,
            "hydro.nz": max(2, int(round(h["nz"] * fz))), "hydro.dt": dt * fdt,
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
    return hydro.methods(pb, sc.resolved["hydro"]["t_end"]) + ["richards"]


def _final_theta(out: Path) -> np.ndarray:
    import meshio

    last = sorted((out / "snapshots").glob("particles_*.vtu"))[-1]
    return np.asarray(meshio.read(last).point_data["theta"], dtype=float)


def one(name: str, steps: int, method: str, level: str, out: Path) -> dict:
    from coupling.run.driver import run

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


def richards_cost(exchanges: int = 30) -> list[dict]:
    """The hydrology alone of the noisy scene with richards (300 own columns, nz = 50): sub-steps,
    iterations and wall time per exchange (dt = 0.01) at hydro.dt = dem.dt and at the default,
    one exchange (docs/model.md, "The classical Richards equation")."""
    from coupling.run.exchange import hydrology, k_field

    sc = _scene("sim1-Dz-noise", 2000, "richards", "default")
    E = sc.resolved["coupling"]["exchange_interval"] * sc.resolved["dem"]["dt"]
    out = []
    for dt in (sc.resolved["dem"]["dt"], E):
        h = dict(sc.resolved["hydro"], dt=dt)
        st = hydrology(sc.problem, k_field(300, h["k_sigma"], sc.seed), h, sc.noise)
        t0 = time.perf_counter()
        for j in range(1, exchanges + 1):
            st.advance(E * j)
        wall = time.perf_counter() - t0
        s = st.stats()
        out.append({"hydro_dt": dt, "label": f"{dt:g} (= dem.dt)" if dt < E else
                    f"{dt:g} (one exchange, the default)", "substeps": s["substeps"] / exchanges,
                    "iterations": s["iterations"] / exchanges,
                    "ms_per_exchange": 1e3 * wall / exchanges})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--methods", nargs="+", default=None, help="default: hydro.methods(scene)")
    ap.add_argument("--tag", default="")
    ap.add_argument("--richards-cost", action="store_true",
                    help="only richards' hydrology cost per exchange (300 noisy columns)")
    doc_tables.add_docs_option(ap)
    args = ap.parse_args(argv)
    if args.richards_cost:
        load = doc_tables.load_average()
        cells = [[r["label"], f"{r['substeps']:.1f}", f"{r['iterations']:.1f}",
                  f"{r['ms_per_exchange']:.0f}"] for r in richards_cost()]
        print(doc_tables.markdown_table(RICHARDS_COST_HEADER, cells))
        if args.docs:
            doc_tables.write_table(doc_tables.DOCS / "model" / "richards.md", "richards-cost",
                                   cells, RICHARDS_COST_HEADER,
                                   "python benchmarks/backend_swap.py --richards-cost --docs",
                                   doc_tables.caption(load=load))
        return 0
    if args.docs:
        ap.error("--docs writes the --richards-cost table only (the full run's table is in "
                 "benchmarks/results/backend_swap.json)")
    rows: list[dict] = []
    best: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            methods = args.methods or _methods(name, args.steps)
            ref_method = "analytic" if "analytic" in methods else "abm"
            recs: list[dict] = []
            for m in methods:
                for level in LEVELS:
                    r = one(name, args.steps, m, level, Path(tmp) / f"{name}-{m}-{level}")
                    recs.append(r)
                    print(f"  {name:14s} {m:10s} {level:8s} t1 = {r['first_trigger_time']} "
                          f"wall {r['wall_s']:.1f} s", flush=True)
            fine = {r["method"]: r for r in recs if r["level"] == "fine"}
            for r in recs:
                # richards is other physics: against its own finest run
                own = r["method"] == "richards" or ref_method not in fine
                ref = fine[r["method"] if own else ref_method]
                r["mean_abs_dtheta"] = float(np.mean(np.abs(r["theta"] - ref["theta"])))
                t1, t1r = r["first_trigger_time"], ref["first_trigger_time"]
                r["trigger_rel_err"] = (abs(t1 - t1r) / t1r if t1 is not None and t1r
                                        else None)
                r["reference"] = f"{ref['method']} fine"
            ok = [r for r in recs if r["trigger_rel_err"] is not None
                  and r["trigger_rel_err"] <= 0.01 and r["method"] != "richards"]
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
