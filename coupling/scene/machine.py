"""Checks against the machine: the memory a run needs (estimate and the available memory),
the step limit of a run.
"""

from __future__ import annotations

import math
import os

from coupling.scene.keys import PARTICLE_BYTES, STEP_LIMIT, _fail, log


def available_memory() -> int | None:
    """Bytes of memory available to a new run: ``MemAvailable`` of /proc/meminfo (else
    ``os.sysconf`` free pages), capped by a cgroup v2 ``memory.max`` minus what the cgroup
    uses; ``None`` if nothing can be read."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            cap = f.read().strip()
        if cap != "max":
            used = 0
            try:
                with open("/sys/fs/cgroup/memory.current") as f:
                    used = int(f.read().strip())
            except (OSError, ValueError):
                used = 0
            free = int(cap) - used
            avail = free if avail is None else min(avail, free)
    except (OSError, ValueError):
        pass
    return avail


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def memory_estimate(res: dict, mode: str, terrain=None) -> dict[str, tuple[float, str]]:
    """Estimated bytes of a run of the resolved scene ``res`` by part, each with the key
    that sets it: particles, column record, hydrology arrays, event times, time-series
    buffer. Exact integer arithmetic (sizes such as 2**62 do not overflow)."""
    h, o = res["hydro"], res["output"]
    nz1 = h["nz"] + 1
    ncol, total, col_key, particles = _extent(res, mode, terrain)
    parts: dict[str, tuple[float, str]] = {}
    if particles is not None:
        parts["particles"] = particles
    ce = o["columns_every"]
    if "columns" in o["write"] and ce > 0:
        parts["column record"] = _column_record(ce, total, nz1, ncol, col_key)
    hb, hkey = _hydrology_bytes(res, mode, ncol, col_key)
    every = _event_intervals(res, mode, total)
    events = sum(total // e + 1 for e in every.values() if e > 0)
    if h["equation"] == "fractional":  # the one column's profile at every event time
        hb = hb + 8 * nz1 * events
    parts["hydrology"] = (hb, hkey)
    parts["event times"] = (100 * events, min((k for k in every if every[k] > 0),
                                              key=lambda k: every[k]))
    if mode != "hydro" and "timeseries" in o["write"]:
        parts["time series buffer"] = _timeseries_buffer(o, mode, total, every)
    return parts


def _extent(res: dict, mode: str, terrain=None) -> tuple[int, int, str, tuple | None]:
    """The number of columns, the steps of the run, the key that sets the columns and the
    particles' bytes with their key (None for a hydrology-only run). With a terrain: the
    lattice of the release area, one column per release cell."""
    h = res["hydro"]
    if mode == "hydro":
        cx, cy = h["columns"]
        return cx * cy, math.ceil(h["t_end"] / h["dt"] - 1e-9), "hydro.columns", None
    total = res["dem"]["steps"]
    if terrain is not None:
        return (terrain.ncol, total, "terrain.release",
                (terrain.n_estimate * PARTICLE_BYTES, "terrain.release"))
    p = res["particles"]
    n = p["nx"] * p["ny"] * p["nz"]
    col_key = "particles." + max(("nx", "ny"), key=lambda k: p[k])
    big = max(("nx", "ny", "nz"), key=lambda k: p[k])
    return p["nx"] * p["ny"], total, col_key, (n * PARTICLE_BYTES, f"particles.{big}")


def _column_record(ce: int, total: int, nz1: int, ncol: int,
                   col_key: str) -> tuple[float, str]:
    """The column record (columns.npz, a frame every ``ce`` steps), read back into memory at
    the end of the run: frames x ncol x (nz + 1) doubles."""
    frames = total // ce + 1
    key = max((("output.columns_every", frames), ("hydro.nz", nz1), (col_key, ncol)),
              key=lambda kv: kv[1])[0]
    return frames * ncol * nz1 * 8, key


def _hydrology_bytes(res: dict, mode: str, ncol: int, col_key: str) -> tuple[int, str]:
    """Hydrology: ~12 work arrays of the integrated columns (one without noise) plus the
    k-scaled (ncol, nz+1) profiles and their gathers, the noise modes, the fractional
    equation's time grid and its step sizes."""
    h = res["hydro"]
    nz1 = h["nz"] + 1
    noisy = h["equation"] == "fractal" and h["noise"] > 0
    nint = ncol if noisy else 1
    hb = 8 * nz1 * (12 * nint + 3 * ncol)
    if noisy:
        hb += 8 * h["noise_modes"] * (nz1 + 3 * ncol)
    if h["equation"] == "fractional":
        nsteps = math.ceil(_hydro_run_end(res, mode) / h["dt"])
        hb += 32 * nsteps
    hkey = "hydro.nz" if nz1 >= max(ncol, 2) else col_key
    if noisy and h["noise_modes"] > nz1 and h["noise_modes"] > ncol:
        hkey = "hydro.noise_modes"
    return hb, hkey


def _event_intervals(res: dict, mode: str, total: int) -> dict[str, int]:
    """The intervals (steps) of the event times, a Python set and an array of every
    exchange / output step, by the key that sets each."""
    o, c = res["output"], res["coupling"]
    ce = o["columns_every"]
    if mode == "hydro":
        chunk = ce if ce > 0 else max(1, total // 100)
        return {"output.columns_every" if ce > 0 else "hydro.t_end": chunk,
                "output.checkpoint_interval": o["checkpoint_interval"]}
    every = {"coupling.exchange_interval": c["exchange_interval"]}
    if "columns" in o["write"] and ce > 0:
        every["output.columns_every"] = ce
    return every


def _timeseries_buffer(o: dict, mode: str, total: int, every: dict) -> tuple[float, str]:
    """Time-series rows, buffered between two checkpoints (first_trigger: the whole run)."""
    ck = o["checkpoint_interval"]
    if mode == "first_trigger":
        return 200 * (total // min(every.values()) + 1), "coupling.exchange_interval"
    rows = (ck if ck > 0 else total) // o["timeseries_every"] + 1
    return 200 * rows, "output.timeseries_every"


def _check_memory(res: dict, mode: str, terrain=None) -> None:
    parts = memory_estimate(res, mode, terrain)
    total = sum(b for b, _ in parts.values())
    avail = available_memory()
    if avail is None:
        log.warning("available memory unknown: the scene's estimate of %s is not checked",
                    _gib(total))
        return
    if total <= avail:
        return
    part, (big, key) = max(parts.items(), key=lambda kv: kv[1][0])
    sec, name = key.split(".")
    value = res[sec][name] if sec in res and name in res[sec] else None
    detail = ", ".join(f"{k} {_gib(b)}" for k, (b, _) in parts.items() if b)
    fix = "larger" if key.endswith(("_every", "_interval")) else "smaller"
    raise _fail(key, value, f"{fix}: the run needs an estimated {_gib(total)} of memory "
                f"({detail}; the largest, the {part}, is set by {key}), more than the "
                f"{_gib(avail)} available on this machine (MemAvailable)")


def _check_machine(sc: dict) -> None:
    """scene.arch must be available here, scene.threads at most the usable cores."""
    from dem import runtime

    why = runtime.arch_unavailable_reason(sc["arch"]) if sc["arch"] != "cpu" else None
    if why is not None:
        raise _fail("scene.arch", sc["arch"], f"one of the architectures available here "
                    f"{list(runtime.available_arches())} ({why})")
    cores = runtime.usable_cores()
    if sc["threads"] > cores:
        raise _fail("scene.threads", sc["threads"], f"an integer in [0, {cores}] (0: one per "
                    f"usable core; this process may use {cores} core(s), and the threads "
                    "path's workers spin-wait for each other, so more threads than cores "
                    "only slow it down)")


def _lattice_spacing(kind: str, p: dict) -> float:
    """The initial grid's spacing (dem.initial: ``spacing``, for simulation2 default 2 r_max)."""
    s = p.get("spacing")
    if s is None:
        s = 2.0 * p["r_max"] if kind == "simulation2" else 1.0
    return float(s)


def _hydro_run_end(res: dict, mode: str) -> float:
    """The last time the hydrology is advanced to (coupled: one exchange beyond the end)."""
    h = res["hydro"]
    if mode == "hydro":
        return h["t_end"]
    d = res["dem"]
    return (d["steps"] + res["coupling"]["exchange_interval"]) * d["dt"]


def _check_steps(res: dict, mode: str) -> None:
    """At most STEP_LIMIT steps (DEM steps are range-checked; here the hydrology's)."""
    h = res["hydro"]
    t = h["t_end"]  # (coupled: dem.steps x dem.dt; the one-exchange look-ahead is not counted)
    limit = STEP_LIMIT
    if h["equation"] == "fractional":
        import hydro.grid

        limit = min(limit, int(getattr(hydro.grid, "MAX_STEPS", limit)))
    # steps in t* = t^alpha (ColumnBatch) and in t (the run's loop, caputo-abm's grid)
    span = max(t, t ** h["alpha"])
    n = span / h["dt"]
    if n - 1e-9 * n > limit:  # (the run's own step count is ceil(t_end / dt - 1e-9))
        why = "checkpoint names have 9 digits" if limit == STEP_LIMIT else "caputo-abm's limit"
        raise _fail("hydro.dt", h["dt"], f">= {span / limit:.6g} here: the run needs {n:.4g} "
                    f"hydrology steps to t={t:g}, at most {limit} ({why})")
    if h["equation"] == "fractional" and h["dt"] > h["t_end"] and mode == "hydro":
        raise _fail("hydro.dt", h["dt"], f"<= hydro.t_end={h['t_end']!r} (at least one step)")
