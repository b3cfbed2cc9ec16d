"""Throughput of the Simulation-1 particle step: Taichi ``dem`` vs LAMMPS vs NumPy/cKDTree.

The timed step is "pure force + integrate" (paper eq. 10 pair force within ``L_r = sqrt 2``,
eq. 16, and one integration step, dt = 1e-3) on the same particles (``dem.initial.simulation1``,
or ``numpy_peer.jittered_grid`` when ``dem`` is missing), the same number of steps, zero initial
velocities and no gravity, base, walls, friction, viscosity, triggering or water on any engine:

* ``taichi``: ``dem.Simulation(..., integrator="euler")`` (eq. 14) with every optional component
  of ``dem.DEMConfig`` switched off (``minimal_config``), arch from ``--arch``, neighbour skin
  tuned over ``--taichi-skins`` (best reported, the same rule as for LAMMPS), on dem's own
  thread pool and on each of ``--taichi-threads`` (``RAINSLIDE_THREADS``; default 1 on the
  serial path, the per-core figure beside LAMMPS's 1 rank; the targets use dem's own pool);
* ``lammps``: ``pair_style table`` of eq. (10) + ``fix nve`` (velocity Verlet), ``mpirun -np 2``
  (see ``lammps_peer.py``), neighbour skin tuned over ``--lammps-skins`` (best reported);
* ``numpy``: ``numpy_peer.NumpyPeer`` (explicit Euler, cKDTree Verlet list with skin 0.2).

Every engine runs in its own fresh process (Taichi may be initialised once per process; peak RSS
is per process); warm-up steps (Taichi JIT, LAMMPS setup, first neighbour build) are excluded.
Prints a table and the target checks and writes ``benchmarks/results/dem_throughput.json`` and
``.png``.

    python benchmarks/dem_throughput.py --quick          # smoke run (small sizes)
    python benchmarks/dem_throughput.py                  # N = 3e3, 3e4, 3e5
    python benchmarks/dem_throughput.py --arch cuda      # Taichi on a GPU (peers stay on CPU)
    python benchmarks/dem_throughput.py --base planar-dem  # height-field base vs the plane

``--base planar-dem`` (issue #14) times, in one process and alternating, the Simulation-1
block (20 x 15 x 10, Table 1, dt = 1e-3, Euler, container walls off) on the plane frame
(slope 60 deg, tilted gravity) and the same block turned onto a planar height field tilted
60 deg (vertical gravity, ``DEMConfig.terrain``): both integrate the same equations, so they
do the same work apart from the base's cost.  Two states: everything sliding
(``triggering=False``) and Table 1 as is (dry: the block rests on its cohesion).  Prints the
per-step cost ratio (CPU and wall, per round and the median) against the target 1.10.
"""

from __future__ import annotations

import argparse
import inspect
import json
import logging
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import doc_tables  # noqa: E402
from lammps_peer import lammps_available, run_lammps  # noqa: E402
from numpy_peer import NumpyPeer, jittered_grid  # noqa: E402

log = logging.getLogger("dem_throughput")

GRIDS = {3000: (20, 15, 10), 30000: (50, 30, 20), 300000: (100, 60, 50)}
# steps per size and timed run (best of --repeats): ~1-3 s for LAMMPS on an idle 2-core box
DEFAULT_STEPS = {3000: 5000, 30000: 500, 300000: 50}
QUICK_GRIDS = {300: (10, 6, 5), 3000: (20, 15, 10)}
QUICK_STEPS = {300: 500, 3000: 300}
OPTIONAL = ("gravity", "base", "walls", "triggering", "friction", "water")
DT = 1e-3


# ----------------------------------------------------------------------------- helpers
def dem_api_missing() -> str | None:
    """Why the Taichi engine cannot run (``None`` if ``dem.Simulation`` & co. are importable)."""
    try:
        import dem.initial  # noqa: F401
    except Exception as exc:  # ImportError or an error inside a half-written package
        return f"import dem failed: {exc!r}"
    for name in ("Simulation", "DEMConfig"):
        if not hasattr(dem, name):
            return f"dem.{name} missing"
    if not hasattr(dem.initial, "simulation1"):
        return "dem.initial.simulation1 missing"
    return None


def minimal_config(dem, **extra):
    """``dem.DEMConfig`` with only the eq.-(10) interaction on (optional components off)."""
    params = inspect.signature(dem.DEMConfig).parameters
    kw = {s: False for s in OPTIONAL if s in params}
    if "gamma" in params:
        kw["gamma"] = 0.0
    if "force" in params:
        kw["force"] = "eq10"
    kw.update(extra)
    return dem.DEMConfig(**kw)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def make_particles(grid: tuple[int, int, int], seed: int = 0) -> tuple[dict, str]:
    """Particles for one size: ``dem.initial.simulation1`` if present, else the peer's grid."""
    if dem_api_missing() is None or _has_initial():
        import dem.initial

        pos, radii, masses = dem.initial.simulation1(*grid, seed=seed)
        src = "dem.initial.simulation1"
    else:
        pos, radii, masses = jittered_grid(*grid, seed=seed)
        src = "numpy_peer.jittered_grid"
    return {"positions": np.asarray(pos, dtype=np.float64),
            "radii": np.asarray(radii, dtype=np.float64),
            "masses": np.asarray(masses, dtype=np.float64)}, src


def _has_initial() -> bool:
    try:
        import dem.initial

        return hasattr(dem.initial, "simulation1")
    except Exception:
        return False


# ----------------------------------------------------------------------------- workers
def _best_of(fn, steps: int, repeats: int, sync=None) -> tuple[float, list[float]]:
    """Best wall time of ``repeats`` runs of ``fn(steps)``; also sets ``_best_of.cpu`` (the
    process CPU time, all threads, of that run: robust to time-sharing on a loaded machine)."""
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn(steps)
        if sync is not None:
            sync()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    k = int(np.argmin(walls))
    _best_of.cpu = cpus[k]
    return walls[k], walls


def worker_numpy(inp: Path, steps: int, warmup: int, skin: float, repeats: int) -> dict:
    """Time the NumPy peer in this (fresh) process (best of ``repeats`` timed runs)."""
    d = np.load(inp)
    rss0, peak0 = _rss_bytes(), _peak_rss_bytes()
    peer = NumpyPeer(d["positions"], d["masses"], dt=DT, skin=skin)
    peer.step(warmup)
    wall, walls = _best_of(peer.step, steps, repeats)
    n = len(d["positions"])
    np.save(inp.with_suffix(".numpy.npy"), peer.positions)
    return {"engine": "numpy", "n": n, "steps": steps, "wall_s": wall, "walls_s": walls,
            "cpu_s": _best_of.cpu, "steps_per_cpu_s": steps / _best_of.cpu,
            "steps_per_s": steps / wall, "particle_steps_per_s": n * steps / wall, "skin": skin,
            "rebuilds": peer.rebuilds, "memory_bytes": peer.memory_bytes(),
            "rss_delta_bytes": _rss_bytes() - rss0,
            "peak_rss_delta_bytes": _peak_rss_bytes() - peak0}


def worker_taichi(inp: Path, steps: int, warmup: int, arch: str, profile: bool,
                  repeats: int, path: str = "auto", skin: float | None = None) -> dict:
    """Time ``dem.Simulation`` in this (fresh) process; ``profile`` adds where the time goes."""
    os.environ["RAINSLIDE_ARCH"] = arch
    import taichi as ti

    if profile:  # benchmark-only: turn on Taichi's kernel profiler in dem.runtime's ti.init
        _init = ti.init

        def _init_profiled(*a, **k):
            k.setdefault("kernel_profiler", True)
            return _init(*a, **k)

        ti.init = _init_profiled
    import dem
    import dem.runtime

    dem.runtime.init(arch)
    d = np.load(inp)
    n = len(d["positions"])
    cfg = minimal_config(dem) if skin is None else minimal_config(dem, skin=skin)
    kw = {} if path == "auto" else {"path": path}
    rss0, peak0 = _rss_bytes(), _peak_rss_bytes()
    t_build = time.perf_counter()
    sim = dem.Simulation(d["positions"], d["radii"], d["masses"], cfg, integrator="euler",
                         dt=DT, seed=0, **kw)
    t_build = time.perf_counter() - t_build
    t_warm = time.perf_counter()
    sim.step(warmup)
    ti.sync()
    t_warm = time.perf_counter() - t_warm
    if profile:
        ti.profiler.clear_kernel_profiler_info()
        import cProfile
        import io
        import pstats

        prof = cProfile.Profile()
        prof.enable()
    wall, walls = _best_of(sim.step, steps, repeats, ti.sync)
    try:  # the arch Taichi really runs on (it falls back to CPU when CUDA is missing)
        real_arch = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    except Exception:
        real_arch = None
    rec = {"engine": "taichi", "arch": dem.runtime.arch(), "taichi_arch": real_arch, "n": n,
           "steps": steps,
           "wall_s": wall, "walls_s": walls, "steps_per_s": steps / wall,
           "cpu_s": _best_of.cpu, "steps_per_cpu_s": steps / _best_of.cpu,
           "particle_steps_per_s": n * steps / wall,
           "build_s": t_build, "warmup_s": t_warm, "skin": cfg.skin,
           "path": getattr(sim, "path", path),
           "threads": dem.runtime.threads() if hasattr(dem.runtime, "threads") else None,
           "neighbour_builds": getattr(sim, "neighbour_builds", None)}
    try:  # mean neighbour-list length (full list: every pair appears twice)
        rec["mean_list_length"] = float(sim._nl.ncount.to_numpy().mean())
    except Exception:
        rec["mean_list_length"] = None
    if profile:
        prof.disable()
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(25)
        rec["python_profile"] = s.getvalue()
        try:
            rec["kernel_profile"] = [
                {"name": r.name, "counts": r.counter, "total_ms": r.total_time,
                 "mean_ms": r.total_time / max(r.counter, 1)}
                for r in ti.profiler.get_kernel_profiler_total_time_records()
            ] if hasattr(ti.profiler, "get_kernel_profiler_total_time_records") else None
        except Exception as exc:  # profiler API differs between Taichi versions
            rec["kernel_profile"] = f"unavailable: {exc!r}"
        if not rec.get("kernel_profile"):
            import contextlib

            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                ti.profiler.print_kernel_profiler_info("count")
            rec["kernel_profile_text"] = buf.getvalue()
    mem = int(sim.memory_bytes()) if hasattr(sim, "memory_bytes") else None
    rec.update(memory_bytes=mem, memory_bytes_per_particle=None if mem is None else mem / n,
               rss_delta_bytes=_rss_bytes() - rss0, peak_rss_delta_bytes=_peak_rss_bytes() - peak0)
    rec["rss_delta_per_particle"] = rec["rss_delta_bytes"] / n
    rec["peak_rss_delta_per_particle"] = rec["peak_rss_delta_bytes"] / n
    np.save(inp.with_suffix(".taichi.npy"), np.asarray(sim.positions, dtype=np.float64))
    return rec


def _turned_block(dem, grid: tuple[int, int, int], slope_deg: float, azimuth_deg: float,
                  seed: int):
    """(positions on the plane, radii, masses, the planar field, positions on it): the
    Simulation-1 block and the same block turned onto a planar DEM of the same tilt."""
    pos, radii, masses = dem.initial.simulation1(*grid, seed=seed)
    f, a = np.radians(slope_deg), np.radians(azimuth_deg)
    t1 = np.array([np.cos(a) * np.cos(f), np.sin(a) * np.cos(f), -np.sin(f)])
    t2 = np.array([-np.sin(a), np.cos(a), 0.0])
    rot = np.stack([t1, t2, np.cross(t1, t2)])
    ext = float(pos[:, :2].max()) + 30.0  # room to slide within the extent
    n = int(np.ceil(2 * ext))
    field = dem.HeightField.planar(slope_deg, azimuth_deg, n, n, 1.0, -ext, -ext,
                                   z0=float(np.tan(f) * 2 * ext))
    origin = np.array([0.0, 0.0, float(field.height(0.0, 0.0))])
    return pos, radii, masses, field, origin + pos @ rot


def base_comparison(args) -> dict:
    """The ``--base planar-dem`` mode (module docstring): one process, both simulations,
    alternating rounds of ``steps`` steps; returns the records (also written as JSON)."""
    import taichi as ti

    import dem
    import dem.runtime

    dem.runtime.init(args.arch)
    grid = (20, 15, 10)
    steps = args.steps[0] if args.steps else 500
    path = None if args.taichi_path == "auto" else args.taichi_path
    if path is None and args.arch == "cpu":
        path = "serial"  # one thread: its CPU time is the work, robust on a shared machine
    pos, radii, masses, field, gpos = _turned_block(dem, grid, 60.0, args.azimuth, args.seed)
    out = {"benchmark": "base planar-dem", "grid": list(grid), "n": len(pos), "steps": steps,
           "rounds": args.rounds, "path": path, "arch": args.arch, "git": _git("rev-parse", "HEAD"),
           "loadavg_start": os.getloadavg(), "cases": {}}
    for case, extra in (("sliding", {"triggering": False}), ("resting", {})):
        plane_cfg = dem.DEMConfig(slope_deg=60.0, walls=False, **extra)
        dem_cfg = dem.DEMConfig(terrain=field, **extra)
        kw = {} if path is None else {"path": path}
        sims = {"plane": dem.Simulation(pos, radii, masses, plane_cfg, dt=DT, **kw),
                "planar-dem": dem.Simulation(gpos, radii, masses, dem_cfg, dt=DT, **kw)}
        for sim in sims.values():  # JIT and the first neighbour builds
            sim.step(max(10, steps // 10))
            ti.sync()
        rec = {k: {"wall_s": [], "cpu_s": []} for k in sims}
        for _ in range(args.rounds):
            for name, sim in sims.items():
                c0, t0 = time.process_time(), time.perf_counter()
                sim.step(steps)
                ti.sync()
                rec[name]["wall_s"].append(time.perf_counter() - t0)
                rec[name]["cpu_s"].append(time.process_time() - c0)
        ratio_cpu = [b / a for a, b in zip(rec["plane"]["cpu_s"], rec["planar-dem"]["cpu_s"],
                                           strict=True)]
        ratio_wall = [b / a for a, b in zip(rec["plane"]["wall_s"],
                                            rec["planar-dem"]["wall_s"], strict=True)]
        p, g = sims["plane"], sims["planar-dem"]
        # the fastest round of each: the least disturbed by other tenants
        best_ratio_cpu = min(rec["planar-dem"]["cpu_s"]) / min(rec["plane"]["cpu_s"])
        rec.update(ratio_cpu=ratio_cpu, ratio_wall=ratio_wall, best_ratio_cpu=best_ratio_cpu,
                   median_ratio_cpu=float(np.median(ratio_cpu)),
                   median_ratio_wall=float(np.median(ratio_wall)),
                   us_per_step_plane_cpu=1e6 * float(np.median(rec["plane"]["cpu_s"])) / steps,
                   us_per_step_dem_cpu=1e6 * float(np.median(rec["planar-dem"]["cpu_s"]))
                   / steps,
                   mobile=[int(p.mobile.sum()), int(g.mobile.sum())],
                   neighbour_builds=[p.neighbour_builds, g.neighbour_builds],
                   left_domain=g.left_count)
        out["cases"][case] = rec
    out["loadavg_end"] = os.getloadavg()
    return out


BASE_COST_COMMAND = ("python benchmarks/dem_throughput.py --base planar-dem --steps 100 "
                     "--rounds 41 --docs")
BASE_CASES = {"sliding": "everything sliding (`triggering=False`)",
              "resting": "Table 1 as is (dry: the block rests)"}


def base_cost_table(res: dict) -> tuple[list[str], list[list[str]]]:
    """The docs' table of the ``--base planar-dem`` mode: CPU µs per step of both, the ratio."""
    header = [f"N = {res['n']} Simulation-1 block, Table 1, Euler", "plane µs/step (CPU)",
              "planar DEM µs/step", f"ratio (median of {res['rounds']} rounds)",
              "target ≤ 1.10"]
    rows = [[BASE_CASES.get(case, case), f"{r['us_per_step_plane_cpu']:.0f}",
             f"{r['us_per_step_dem_cpu']:.0f}",
             f"{r['median_ratio_cpu']:.3f} (fastest rounds {r['best_ratio_cpu']:.3f})",
             "met" if r["median_ratio_cpu"] <= 1.10 else "missed"]
            for case, r in res["cases"].items()]
    return header, rows


def _spawn(args: list[str], timeout: float, threads: int = 0) -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    if threads:  # Taichi's pool size in the worker (0: dem's own choice)
        env["RAINSLIDE_THREADS"] = str(threads)
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args],
                       capture_output=True, text=True, timeout=timeout, check=False, env=env)
    last = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not last:
        raise RuntimeError(f"worker {args[:2]} failed (rc={p.returncode}): "
                           f"{(p.stderr or p.stdout)[-1500:]}")
    return json.loads(last[-1])


# ----------------------------------------------------------------------------- driver
def run_size(n_nominal: int, grid: tuple[int, int, int], steps: int, args, tmp: Path) -> list:
    """All engines at one size, interleaved over ``args.rounds`` rounds (best round counts).

    Interleaving makes every engine sample the same (shared-machine) load conditions, instead of
    one engine running in a quiet minute and the next in a busy one.
    """
    parts, src = make_particles(grid, seed=args.seed)
    n = len(parts["positions"])
    inp = tmp / f"particles_{n}.npz"
    np.savez(inp, **parts)
    warm = max(10, steps // 20)  # the same warm-up on every engine (same final step count)
    common = {"n": n, "grid": list(grid), "steps": steps, "particles_from": src}
    have_lmp = lammps_available() is not None
    why_dem = dem_api_missing() if "taichi" in args.engines else None

    def lammps(ranks: int, skin: float) -> dict:
        r = run_lammps(parts["positions"], parts["masses"], steps, warmup=warm, dt=DT,
                       skin=skin, ranks=ranks, repeats=args.repeats,
                       workdir=tmp / f"lmp_{n}_{ranks}_{skin}")
        np.save(tmp / f"particles_{n}.lammps_{ranks}_{skin}.npy", r.pop("positions_final"))
        return r

    def numpy_run() -> dict:
        return _spawn(["--worker", "numpy", "--input", str(inp), "--steps", str(steps),
                       "--warmup", str(warm), "--skin", "0.2", "--repeats", str(args.repeats)],
                      timeout=args.timeout)

    def taichi_run(skin: float, threads: int) -> dict:
        # one thread: the serial path, a core's fastest (unless --taichi-path says otherwise)
        tpath = "serial" if threads == 1 and args.taichi_path == "auto" else args.taichi_path
        wargs = ["--worker", "taichi", "--input", str(inp), "--steps", str(steps),
                 "--warmup", str(warm), "--arch", args.arch, "--repeats", str(args.repeats),
                 "--taichi-path", tpath, "--taichi-skins", str(skin)]
        if args.profile:
            wargs.append("--profile")
        return _spawn(wargs, timeout=args.timeout, threads=threads)

    jobs: list[tuple[tuple, object]] = []  # (key, callable)
    if "lammps" in args.engines and have_lmp:
        for ranks in args.lammps_ranks:
            for skin in args.lammps_skins:
                jobs.append((("lammps", ranks, skin), lambda a=ranks, b=skin: lammps(a, b)))
    if "numpy" in args.engines:
        jobs.append((("numpy",), numpy_run))
    if "taichi" in args.engines and why_dem is None:
        for threads in [0] + [t for t in args.taichi_threads if t > 0]:
            for skin in args.taichi_skins:
                jobs.append((("taichi", skin, threads),
                             lambda b=skin, t=threads: taichi_run(b, t)))

    best: dict[tuple, dict] = {}
    rates: dict[tuple, list] = {k: [] for k, _ in jobs}
    errors: dict[tuple, str] = {}
    for rnd in range(args.rounds):
        for key, fn in jobs:
            try:
                r = fn()
            except Exception as exc:
                errors[key] = repr(exc)[:1500]
                rates[key].append(None)
                log.warning("N=%s %s round %d failed: %s", n, key, rnd, errors[key][:200])
                continue
            r["loadavg_after"] = os.getloadavg()[0]
            rates[key].append(r["steps_per_s"])
            log.info("N=%s %s round %d: %.1f steps/s (load %.1f)", n, "/".join(map(str, key)),
                     rnd, r["steps_per_s"], r["loadavg_after"])
            if key not in best or r["steps_per_s"] > best[key]["steps_per_s"]:
                best[key] = r

    recs: list[dict] = []
    if "lammps" in args.engines:
        if not have_lmp:
            recs.append({**common, "engine": "lammps", "missing": "lmp not found"})
        for ranks in args.lammps_ranks if have_lmp else []:
            keys = [k for k in best if k[0] == "lammps" and k[1] == ranks]
            if not keys:
                recs.append({**common, "engine": "lammps", "ranks": ranks,
                             "missing": str({k: errors.get(k) for k, _ in jobs
                                             if k[:2] == ("lammps", ranks)})[:1500]})
                continue
            k = max(keys, key=lambda k: best[k]["steps_per_s"])
            r = {**best[k], **common}
            r["skin_scan"] = [{"skin": kk[2], "best_steps_per_s": best[kk]["steps_per_s"],
                               "rounds_steps_per_s": rates[kk],
                               "comm_pct": best[kk]["breakdown_pct"].get("Comm")}
                              for kk in sorted(keys, key=lambda x: x[2])]
            recs.append(r)
    groups = [("numpy", None)] + [("taichi", t) for t in
                                  [0] + [t for t in args.taichi_threads if t > 0]]
    for eng, threads in groups:
        if eng not in args.engines:
            continue
        keys = [k for k in best if k[0] == eng and (threads is None or k[2] == threads)]
        if keys:  # taichi: the best skin, as for LAMMPS (the same rule for both engines)
            k = max(keys, key=lambda k: best[k]["steps_per_s"])
            r = {**best[k], **common, "rounds_steps_per_s": rates[k]}
            if eng == "taichi":
                r["pool"] = "dem default" if threads == 0 else f"RAINSLIDE_THREADS={threads}"
                r["skin_scan"] = [{"skin": kk[1], "best_steps_per_s": best[kk]["steps_per_s"],
                                   "rounds_steps_per_s": rates[kk]}
                                  for kk in sorted(keys, key=lambda x: x[1])]
            recs.append(r)
        elif threads:
            continue  # (the default pool's record says why Taichi is missing)
        else:
            recs.append({**common, "engine": eng,
                         "missing": why_dem if eng == "taichi" and why_dem else
                         str({k: errors.get(k, "not run") for k, _ in jobs if k[0] == eng})})

    # agreement of the final positions (Euler engines should agree closely; LAMMPS is Verlet)
    ref_path = inp.with_suffix(".numpy.npy")
    if ref_path.exists():
        ref = np.load(ref_path)
        disp = np.abs(ref - parts["positions"]).max()
        for r in recs:
            if "missing" in r:
                continue
            other = (inp.with_suffix(".taichi.npy") if r["engine"] == "taichi" else
                     tmp / f"particles_{n}.lammps_{r.get('ranks')}_{r.get('skin')}.npy"
                     if r["engine"] == "lammps" else None)
            if other is not None and Path(other).exists():
                r["max_dev_vs_numpy"] = float(np.abs(np.load(other) - ref).max())
                r["max_displacement_numpy"] = float(disp)
    # baseline: the fastest LAMMPS configuration measured (ranks x skin)
    lams = [r for r in recs if r["engine"] == "lammps" and "missing" not in r]
    lam = max(lams, key=lambda r: r["steps_per_s"]) if lams else None
    for r in recs:
        if lam is not None and "missing" not in r:
            r["ratio_vs_lammps"] = r["steps_per_s"] / lam["steps_per_s"]
            r["lammps_baseline"] = r is lam
    return recs


def print_table(recs: list[dict]) -> None:
    hdr = (f"{'N':>8} {'engine':>8} {'steps/s':>11} {'particle-steps/s':>17} {'vs LAMMPS':>10}"
           f" {'p-steps/CPU-s':>14}")
    print(hdr)
    print("-" * len(hdr))
    for r in recs:
        if "missing" in r:
            print(f"{r['n']:>8} {r['engine']:>8} {'missing':>11} {'-':>17} {'-':>10} {'-':>14}"
                  f"   ({r['missing'][:60]})")
            continue
        ratio = r.get("ratio_vs_lammps")
        pcpu = r["n"] * r["steps_per_cpu_s"] if r.get("steps_per_cpu_s") else float("nan")
        extra = ""
        if r["engine"] == "lammps":
            extra = (f"   {r['ranks']} rank(s), skin={r['skin']}, comm "
                     f"{r['breakdown_pct'].get('Comm', float('nan')):.0f}%"
                     + (" [baseline]" if r.get("lammps_baseline") else ""))
        if r["engine"] == "taichi":
            extra = (f"   arch={r.get('arch')} ({r.get('taichi_arch')}), skin={r.get('skin')}, "
                     f"{r.get('path', '?')} path, {r.get('threads', '?')} thread(s)")
        print(f"{r['n']:>8} {r['engine']:>8} {r['steps_per_s']:>11.1f} "
              f"{r['particle_steps_per_s']:>17.3e} "
              f"{'-' if ratio is None else f'{ratio:.2f}x':>10} "
              f"{pcpu:>14.3e}"
              f"{extra}")


def default_pool(r: dict) -> bool:
    """A record of dem as users get it (not one of the ``--taichi-threads`` extra runs)."""
    return r.get("pool", "dem default") == "dem default"


def target_checks(recs: list[dict]) -> list[dict]:
    """The project's throughput/memory targets, evaluated on what was measured."""
    out = []
    by = {}
    for r in recs:
        if "missing" in r:
            continue
        key = (r["n"], r["engine"])
        if r["engine"] == "taichi" and not default_pool(r):
            continue  # the targets compare dem as users get it
        if r["engine"] != "lammps" or r.get("lammps_baseline"):
            by[key] = r
    ns = sorted({r["n"] for r in recs})
    small = [n for n in ns if n == 3000]
    large = [n for n in ns if n == 300000]
    for n in small:
        t, lam = by.get((n, "taichi")), by.get((n, "lammps"))
        out.append({"check": f"N={n}: Taichi steps/s >= 2x LAMMPS", "target": 2.0,
                    "value": None if not (t and lam) else t["steps_per_s"] / lam["steps_per_s"]})
    for n in small + large:  # per core, for information: 1 thread against 1 rank
        t1 = [r for r in recs if r["engine"] == "taichi" and r["n"] == n and "missing" not in r
              and r.get("threads") == 1 and not default_pool(r)]
        l1 = [r for r in recs if r["engine"] == "lammps" and r["n"] == n and "missing" not in r
              and r.get("ranks") == 1]
        if t1 and l1:
            out.append({"check": f"N={n}: per core, Taichi 1 thread / LAMMPS 1 rank steps/s "
                                 "(information, no target)", "target": None,
                        "value": t1[0]["steps_per_s"] / l1[0]["steps_per_s"]})
    for n in large:
        t, lam = by.get((n, "taichi")), by.get((n, "lammps"))
        out.append({"check": f"N={n}: Taichi particle-steps/s >= 1.5x LAMMPS", "target": 1.5,
                    "value": None if not (t and lam) else
                    t["particle_steps_per_s"] / lam["particle_steps_per_s"]})
    for n in ns:
        t = by.get((n, "taichi"))
        if t is not None and t.get("memory_bytes_per_particle") is not None:
            out.append({"check": f"N={n}: Taichi sim.memory_bytes()/N < 1024 B", "target": 1024,
                        "value": t["memory_bytes_per_particle"], "smaller_is_better": True})
    marg = marginal_rss(recs)
    if marg is not None:
        out.append({"check": f"Taichi marginal RSS per particle, N={marg['n_lo']}->"
                             f"{marg['n_hi']} < 1024 B (independent of memory_bytes; "
                             f"RSS {marg['rss_bytes_per_particle']:.0f}, peak "
                             f"{marg['peak_rss_bytes_per_particle']:.0f})",
                    "target": 1024, "value": marg["bytes_per_particle"],
                    "smaller_is_better": True})
    for c in out:
        v = c["value"]
        if c["target"] is None:
            c["status"] = "INFO"
        elif v is None:
            c["status"] = "NOT MEASURED"
        elif c.get("smaller_is_better"):
            c["status"] = "PASS" if v < c["target"] else "FAIL"
        else:
            c["status"] = "PASS" if v >= c["target"] else "FAIL"
    return out


def marginal_rss(recs: list[dict]) -> dict | None:
    """RSS growth per added particle between the two largest Taichi sizes measured.

    The raw growth of one process also holds N-independent costs (JIT-compiled kernels, Taichi
    runtime buffers, ~10 MB); the slope between two sizes removes them. Both the current-RSS and
    the peak-RSS growth are used; the larger slope is reported (the conservative one: the peak
    can sit before the simulation was built, which makes its growth an underestimate).
    """
    t = sorted((r for r in recs if r["engine"] == "taichi" and "missing" not in r
                and default_pool(r) and r.get("peak_rss_delta_bytes") is not None),
               key=lambda r: r["n"])
    if len(t) < 2 or t[-1]["n"] == t[-2]["n"]:
        return None
    lo, hi = t[-2], t[-1]
    dn = hi["n"] - lo["n"]
    peak = (hi["peak_rss_delta_bytes"] - lo["peak_rss_delta_bytes"]) / dn
    cur = (hi["rss_delta_bytes"] - lo["rss_delta_bytes"]) / dn
    return {"n_lo": lo["n"], "n_hi": hi["n"], "peak_rss_bytes_per_particle": peak,
            "rss_bytes_per_particle": cur, "bytes_per_particle": max(peak, cur)}


def plot(recs: list[dict], path: Path) -> None:
    """Bars of particle-steps per wall second (left) and per CPU second (right) per engine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    engines = ["taichi", "lammps", "numpy"]
    ns = sorted({r["n"] for r in recs})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    w = 0.27
    for ax, key, label in ((axes[0], "particle_steps_per_s", "particle-steps / wall s"),
                           (axes[1], "steps_per_cpu_s", "particle-steps / CPU s (all cores)")):
        for k, e in enumerate(engines):
            vals = []
            for n in ns:
                cand = [r for r in recs if r["n"] == n and r["engine"] == e and "missing" not in r
                        and default_pool(r)]
                if e == "lammps":
                    cand = [r for r in cand if r.get("lammps_baseline")] or cand
                v = [r.get(key) for r in cand if r.get(key)]
                if key == "steps_per_cpu_s":
                    v = [x * n for x in v]
                vals.append(max(v) if v else np.nan)
            ax.bar(np.arange(len(ns)) + (k - 1) * w, vals, w, label=e)
        ax.set_xticks(np.arange(len(ns)), [f"N={n}" for n in ns])
        ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.legend(fontsize=8, framealpha=0.6)
    axes[0].set_title("eq. (10) force + integrate, dt=1e-3 (LAMMPS: baseline config)")
    axes[1].set_title("per CPU second (load-robust, per-core efficiency)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _git(*a: str) -> str:
    try:
        return subprocess.run(["git", *a], cwd=HERE, capture_output=True, text=True,
                              timeout=30, check=False).stdout.strip()
    except Exception:
        return ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+",
                    help="nominal N (3000, 30000, 300000) or any N: grid chosen as GRIDS or cubic")
    ap.add_argument("--steps", type=int, nargs="+",
                    help="timed steps, one value for all sizes or one per size")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda", "vulkan", "gpu"])
    ap.add_argument("--quick", action="store_true", help="small sizes, few steps (smoke run)")
    ap.add_argument("--engines", nargs="+", default=["lammps", "numpy", "taichi"])
    ap.add_argument("--lammps-skins", type=float, nargs="+", default=[0.1, 0.2, 0.3])
    ap.add_argument("--lammps-ranks", type=int, nargs="+", default=[2, 1],
                    help="MPI rank counts to run; the fastest is the baseline")
    ap.add_argument("--profile", action="store_true", help="Taichi: cProfile + kernel profiler")
    ap.add_argument("--taichi-path", choices=["auto", "serial", "threads", "parallel"],
                    default="auto", help="dem.Simulation(path=...): auto = dem's own choice")
    ap.add_argument("--taichi-skins", type=float, nargs="+", default=[0.1, 0.2, 0.3],
                    help="DEMConfig.skin values to run (the best counts, as for LAMMPS)")
    ap.add_argument("--taichi-threads", type=int, nargs="*", default=[1],
                    help="extra Taichi runs with RAINSLIDE_THREADS=T (besides dem's own pool); "
                         "1 gives the per-core figure; none: --taichi-threads")
    ap.add_argument("--rounds", type=int, default=None,
                    help="rounds over all engines (interleaved, fresh processes); best counts "
                         "(default 3; --base planar-dem: alternating rounds, default 7)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="timed runs inside each engine process after its warm-up")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=1800.0, help="per engine run, seconds")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--tag", default="", help="suffix for the output file names")
    ap.add_argument("--base", choices=["plane", "planar-dem"], default="plane",
                    help="planar-dem: time the height-field base against the plane path "
                         "(Simulation-1 block, alternating rounds; --steps per round)")
    ap.add_argument("--azimuth", type=float, default=0.0,
                    help="--base planar-dem: down-slope azimuth of the planar DEM (degrees)")
    doc_tables.add_docs_option(ap)  # --base planar-dem: table dem-base-cost of particles.md
    # internal: one engine in a fresh process
    ap.add_argument("--worker", choices=["numpy", "taichi"], help=argparse.SUPPRESS)
    ap.add_argument("--input", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--warmup", type=int, default=10, help=argparse.SUPPRESS)
    ap.add_argument("--skin", type=float, default=0.2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.worker == "numpy":
        print(json.dumps(worker_numpy(args.input, args.steps[0], args.warmup, args.skin,
                                      args.repeats)))
        return 0
    if args.worker == "taichi":
        print(json.dumps(worker_taichi(args.input, args.steps[0], args.warmup, args.arch,
                                       args.profile, args.repeats, args.taichi_path,
                                       args.taichi_skins[0])))
        return 0

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.base == "planar-dem":
        args.rounds = 7 if args.rounds is None else args.rounds
        res = base_comparison(args)
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / f"dem_base_cost{args.tag}.json"
        path.write_text(json.dumps(res, indent=1))
        print(f"height-field base vs plane, N = {res['n']}, {res['steps']} steps x "
              f"{res['rounds']} alternating rounds, path {res['path']}, load "
              f"{res['loadavg_start'][0]:.1f} -> {res['loadavg_end'][0]:.1f}")
        for case, r in res["cases"].items():
            print(f"  {case:8s} plane {r['us_per_step_plane_cpu']:7.1f} us/step, planar DEM "
                  f"{r['us_per_step_dem_cpu']:7.1f} us/step (CPU); ratio median "
                  f"{r['median_ratio_cpu']:.3f} CPU, {r['median_ratio_wall']:.3f} wall "
                  f"(rounds {min(r['ratio_cpu']):.3f}..{max(r['ratio_cpu']):.3f}), fastest "
                  f"rounds {r['best_ratio_cpu']:.3f} CPU; target <= 1.10: "
                  f"{'met' if r['median_ratio_cpu'] <= 1.10 else 'MISSED'}"
                  f"; mobile {r['mobile']}, builds {r['neighbour_builds']}")
        print(f"  written: {path}")
        if args.docs:
            header, rows = base_cost_table(res)
            load = f"{res['loadavg_start'][0]:.2f} → {res['loadavg_end'][0]:.2f} (1 min)"
            doc_tables.write_table(doc_tables.DOCS / "model" / "particles.md", "dem-base-cost",
                                   rows, header, BASE_COST_COMMAND,
                                   doc_tables.caption(f"{res['path']} path; measured",
                                                      load=load))
        return 0
    if args.docs:
        ap.error("--docs writes the --base planar-dem table only")
    args.rounds = 3 if args.rounds is None else args.rounds
    grids, steps_tab = (QUICK_GRIDS, QUICK_STEPS) if args.quick else (GRIDS, DEFAULT_STEPS)
    sizes = args.sizes or list(grids)
    if args.quick and args.lammps_skins == [0.1, 0.2, 0.3]:
        args.lammps_skins = [0.2]
    if args.quick and args.taichi_skins == [0.1, 0.2, 0.3]:
        args.taichi_skins = [0.2]
    if args.quick and args.lammps_ranks == [2, 1]:
        args.lammps_ranks = [2]
    for s in sizes:
        if s < 2:
            raise ValueError(f"sizes={s!r} is out of range: every size must be >= 2")
    if args.steps and len(args.steps) not in (1, len(sizes)):
        raise ValueError(f"steps={args.steps!r} is out of range: give 1 or {len(sizes)} values")
    for name in ("repeats", "rounds"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name}={getattr(args, name)!r} is out of range: must be >= 1")
    for s in args.steps or []:
        if s < 1:
            raise ValueError(f"steps={s!r} is out of range: must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    head0 = (_git("rev-parse", "HEAD"), bool(_git("status", "--porcelain", "--", "dem")))
    recs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="dem_throughput_") as td:
        for k, s in enumerate(sizes):
            grid = GRIDS.get(s) or QUICK_GRIDS.get(s) or (round(s ** (1 / 3)),) * 3
            if args.steps:
                st = args.steps[0] if len(args.steps) == 1 else args.steps[k]
            else:
                st = steps_tab.get(s) or max(20, int(2.4e7 / s))
            recs += run_size(s, tuple(grid), st, args, Path(td))
    print()
    print_table(recs)
    checks = target_checks(recs)
    print()
    for c in checks:
        v = "-" if c["value"] is None else f"{c['value']:.3g}"
        tgt = "" if c["target"] is None else f" (target {c['target']})"
        print(f"[{c['status']:>12}] {c['check']}: {v}{tgt}")
    for r in recs:
        if r["engine"] == "taichi" and "memory_bytes" in r and default_pool(r):
            print(f"N={r['n']} Taichi memory: sim.memory_bytes()/N = "
                  f"{r['memory_bytes_per_particle']} B, RSS growth/N = "
                  f"{r['rss_delta_per_particle']:.0f} B, peak-RSS growth/N = "
                  f"{r['peak_rss_delta_per_particle']:.0f} B")
    meta = {"git_head_start": head0[0], "dem_dirty_start": head0[1],
            "git_head": _git("rev-parse", "HEAD"),
            "dem_dirty": bool(_git("status", "--porcelain", "--", "dem")),
            "host": platform.node(), "cpu_count": os.cpu_count(), "python": sys.version.split()[0],
            "loadavg_start_end": list(os.getloadavg()), "dt": DT, "arch": args.arch,
            "lammps_ranks": args.lammps_ranks, "lammps_skins": args.lammps_skins,
            "physics": "eq. (10) force within L_r=sqrt(2) + one integration step; no gravity, "
                       "base, walls, friction, viscosity, triggering, water; v0 = 0",
            "integrators": {"taichi": "euler (eq. 14)", "numpy": "euler (eq. 14)",
                            "lammps": "velocity Verlet (fix nve)"}}
    name = f"dem_throughput{args.tag}"
    for r in recs:  # large text blobs go to the JSON only
        r.pop("positions_final", None)
    (args.out / f"{name}.json").write_text(
        json.dumps({"meta": meta, "results": recs, "checks": checks}, indent=1))
    plot(recs, args.out / f"{name}.png")
    print(f"\nwrote {args.out / (name + '.json')} and .png")
    for r in recs:
        if r.get("python_profile"):
            print(f"\n--- Taichi profile N={r['n']} (cProfile of sim.step, cumulative) ---")
            print("\n".join(r["python_profile"].splitlines()[:40]))
            if r.get("kernel_profile"):
                for k in sorted(r["kernel_profile"], key=lambda x: -x["total_ms"])[:12]:
                    print(f"  kernel {k['name']:<50} calls={k['counts']:>7} "
                          f"total={k['total_ms']:.1f} ms mean={k['mean_ms']:.4f} ms")
            elif r.get("kernel_profile_text"):
                print(r["kernel_profile_text"][:3000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
