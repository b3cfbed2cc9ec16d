"""Coupled Simulation 1 against the DEM alone: what the coupling costs.

Times, in one process and back to back:

1. ``DEM dry``: the bare DEM on the scene's particles, one ``sim.step(N)`` (no water, so
   nothing triggers: the cheapest possible loop);
2. ``DEM + water replay``: the same DEM receiving the same water content at the same
   exchange steps as the coupled run (theta(t_k) and the rate towards theta(t_{k+1}), which
   the step kernel interpolates; ``set_water_content`` + ``sim.step(E)`` timed, the
   hydrology that produces theta advanced with the clock stopped), so the particles
   trigger and move as in the coupled run: the fair baseline;
3. ``coupled``: the full ``rainslide run`` loop (hydrology columns, exchange, time series,
   snapshots, checkpoints, columns output).

The coupling overhead is (3) / (2): what the hydrology, the exchange bookkeeping and the
outputs add to the DEM it drives. The DEM's own time varies by 10 % from run to run on a
shared machine, so (3) also reports the CPU time of its DEM calls and of the rest of its loop
(the coupling's own work, the hydrology apart), summed inside the one run. Another checkout's
coupling is measured with this script and its ``PYTHONPATH`` (run from outside the trees):

    cd /tmp && PYTHONPATH=DIR python /path/to/benchmarks/coupled_sim1.py --steps 20000

    python benchmarks/coupled_sim1.py                  # 1e5 steps (Sec. 3.1)
    python benchmarks/coupled_sim1.py --steps 5000     # quicker

Writes ``benchmarks/results/coupled_sim1.json``. Wall times on a shared machine are noisy.
Since the DEM's threads path (the CPU default from 1500 particles) the process CPU times
(``time.process_time``) count both threads, including the time they spend waiting for each
other, so their ratio is no longer the cleaner number: read the wall ratio, or run with
``RAINSLIDE_THREADS=1`` for a one-thread DEM whose CPU ratio means what it did.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _particles(scene):
    import dem.initial

    p = dict(scene.resolved["particles"])
    kind = p.pop("kind")
    nx, ny, nz = p.pop("nx"), p.pop("ny"), p.pop("nz")
    return getattr(dem.initial, kind)(nx, ny, nz, seed=scene.seed,
                                      **{k: v for k, v in p.items() if v is not None})


def _simulation(scene):
    import dem

    pos, radii, masses = _particles(scene)
    d = scene.resolved["dem"]
    sim = dem.Simulation(pos, radii, masses, scene.dem_config, integrator=d["integrator"],
                         dt=d["dt"], seed=scene.seed)
    return sim, pos


def dem_alone(scene, steps: int) -> dict:
    """The bare DEM (no water): construction and one ``sim.step(steps)`` timed."""
    t0 = time.perf_counter()
    sim, _ = _simulation(scene)
    t1 = time.perf_counter()
    c1 = time.process_time()
    sim.step(steps)
    t2 = time.perf_counter()
    return {"setup_s": t1 - t0, "loop_s": t2 - t1, "cpu_s": time.process_time() - c1,
            "n_mobile_end": int(sim.mobile.sum())}


def dem_replay(scene, steps: int) -> dict:
    """The DEM fed the coupled run's water content; only set_water_content + step timed."""
    try:
        from coupling.run.exchange import ParticleMap, hydrology, k_field
    except ImportError:  # a checkout before coupling's rooms (issue 19)
        from coupling.exchange import ParticleMap, hydrology, k_field

    t0 = time.perf_counter()
    sim, pos = _simulation(scene)
    h = scene.resolved["hydro"]
    nx, ny = scene.ncol_xy
    E = scene.resolved["coupling"]["exchange_interval"]
    dt = scene.dt
    k = k_field(nx * ny, h["k_sigma"], scene.seed)
    hyd = hydrology(scene.problem, k, h, scene.noise, t_end=(steps + E) * dt)
    pmap = ParticleMap(pos[:, :2], sim.depth, nx, ny, hyd.z, hyd.power)
    t1 = time.perf_counter()
    timed = cpu = 0.0
    step = 0
    hyd.advance(0.0)
    theta = pmap.theta(hyd.theta)
    while step < steps:
        hyd.advance((step + E) * dt)  # the look-ahead of coupling.run.driver: one node ahead
        theta_next = pmap.theta(hyd.theta)
        rate = (theta_next - theta) / (E * dt)
        n = min(E, steps - step)
        a, ac = time.perf_counter(), time.process_time()
        sim.set_water_content(theta, rate, until=E)
        sim.step(n)
        timed += time.perf_counter() - a
        cpu += time.process_time() - ac
        theta = theta_next
        step += n
    return {"setup_s": t1 - t0, "loop_s": timed, "cpu_s": cpu,
            "n_mobile_end": int(sim.mobile.sum())}


def coupled(scene, steps: int, out: Path) -> dict:
    """The coupled run; the loop time is measured from the step-0 event to the end.

    Inside it, the CPU time of the DEM calls (``Simulation.step`` and
    ``set_water_content``) and of the hydrology (``Run._advance_hydrology``) is summed as it
    goes, so ``outside_dem_cpu_s`` (the loop less the DEM calls: the hydrology, the exchange,
    the observations and the outputs) is the coupling's own work, measured without the DEM's
    run-to-run spread that the ratio to the replay carries."""
    import dem.simulation
    try:
        from coupling.run import driver as run_mod
    except ImportError:  # a checkout before coupling's rooms (issue 19)
        from coupling import run as run_mod

    marks: dict[str, float] = {}
    spent = {"dem": 0.0, "hydro": 0.0}

    def timed(fn, key):
        def wrapper(*a, **k):
            c = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.process_time() - c
        return wrapper

    def progress(step, total, info):
        marks.setdefault("first", time.perf_counter())
        marks.setdefault("cpu", time.process_time())

    patched = [(dem.simulation.Simulation, "step", "dem"),
               (dem.simulation.Simulation, "set_water_content", "dem"),
               (run_mod.Run, "_advance_hydrology", "hydro")]
    patched = [p for p in patched if hasattr(p[0], p[1])]
    saved = [(cls, name, getattr(cls, name)) for cls, name, _ in patched]
    for cls, name, key in patched:
        setattr(cls, name, timed(getattr(cls, name), key))
    try:
        t0 = time.perf_counter()
        summary = run_mod.run(scene.with_steps(steps), out, overwrite=True, progress=progress)
        t2 = time.perf_counter()
        cpu = time.process_time() - marks["cpu"]
    finally:
        for cls, name, fn in saved:
            setattr(cls, name, fn)
    last = (out / "timeseries.csv").read_text().splitlines()[-1].split(",")
    return {"setup_s": marks["first"] - t0, "loop_s": t2 - marks["first"], "total_s": t2 - t0,
            "cpu_s": cpu, "dem_cpu_s": spent["dem"], "hydro_cpu_s": spent["hydro"],
            "outside_dem_cpu_s": cpu - spent["dem"], "n_mobile_end": int(last[6]),
            "status": summary["status"], "first_trigger_time": summary["first_trigger_time"],
            "triggered_fraction": summary["triggered_fraction"]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="simulation1")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    args = ap.parse_args(argv)

    import dem.runtime
    try:
        from coupling.scene.files import load_scene
    except ImportError:  # a checkout before coupling's rooms (issue 19)
        from coupling.scene import load_scene

    scene = load_scene(args.scene)
    dem.runtime.init(scene.resolved["scene"]["arch"])
    # warm-up: compile the step kernels once so neither timing pays for it
    warm = scene.with_steps(20)
    dem_alone(warm, 20)

    bare = dem_alone(scene, args.steps)
    replay = dem_replay(scene, args.steps)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "run"
        cpl = coupled(scene, args.steps, out)
    ratio = cpl["loop_s"] / replay["loop_s"]
    cpu_ratio = cpl["cpu_s"] / replay["cpu_s"]
    n = int(np.prod([scene.resolved["particles"][k] for k in ("nx", "ny", "nz")]))
    rows = [("DEM dry (sim.step(N))", bare), ("DEM + water replay", replay),
            ("coupled (rainslide run)", cpl)]
    print(f"{args.scene}: {n} particles, {args.steps} steps, exchange every "
          f"{scene.resolved['coupling']['exchange_interval']} steps, "
          f"time series every {scene.resolved['output']['timeseries_every']}")
    print(f"{'':26s} {'setup [s]':>10s} {'wall [s]':>9s} {'cpu [s]':>8s} {'steps/s':>8s} "
          f"{'wall/rep':>9s} {'cpu/rep':>8s} {'mobile':>7s}")
    for name, r in rows:
        print(f"{name:26s} {r['setup_s']:10.2f} {r['loop_s']:9.2f} {r['cpu_s']:8.2f} "
              f"{args.steps / r['loop_s']:8.0f} {r['loop_s'] / replay['loop_s']:9.3f} "
              f"{r['cpu_s'] / replay['cpu_s']:8.3f} {r['n_mobile_end']:7d}")
    print(f"coupling overhead: {100 * (cpu_ratio - 1):.1f} % CPU time ({100 * (ratio - 1):.1f} % "
          f"wall) of the DEM loop it drives; coupled total {cpl['total_s']:.1f} s wall "
          f"(status {cpl['status']}, first trigger {cpl['first_trigger_time']}, triggered "
          f"fraction {cpl['triggered_fraction']:.3f})")
    rest = cpl["outside_dem_cpu_s"]
    print(f"inside the coupled loop: DEM calls {cpl['dem_cpu_s']:.2f} s CPU, the rest "
          f"{rest:.2f} s ({100 * rest / cpl['dem_cpu_s']:.1f} % of the DEM calls), of which "
          f"the hydrology {cpl['hydro_cpu_s']:.2f} s")
    result = {"scene": args.scene, "n_particles": n, "steps": args.steps,
              "exchange_interval": scene.resolved["coupling"]["exchange_interval"],
              "dem_dry": bare, "dem_replay": replay, "coupled": cpl, "overhead_ratio": ratio,
              "overhead_ratio_cpu": cpu_ratio,
              "machine": {"python": platform.python_version(), "cpus": _cpus()},
              "note": "wall times on a shared machine are noisy; the ratio is measured back "
                      "to back in one process"}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "coupled_sim1.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return result


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


if __name__ == "__main__":
    main()
