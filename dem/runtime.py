"""The one place that calls ``ti.init``.

Taichi may be initialised once per process. Every part of :mod:`dem` that needs Taichi calls
:func:`init` first; the first call decides the architecture, later calls with a different
architecture raise instead of silently re-initialising (which would drop every field).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os

import taichi as ti

log = logging.getLogger(__name__)

_ARCHES = {"cpu": "cpu", "cuda": "cuda", "vulkan": "vulkan", "gpu": "gpu"}
_state: dict[str, str | None] = {"arch": None}


def init(arch: str | None = None, *, threads: int | None = None) -> str:
    """Initialise Taichi once (default arch ``cpu``, default float f64) and return the arch name.

    ``arch`` comes from the scene; the environment variable ``RAINSLIDE_ARCH`` overrides it.
    ``threads`` (else ``RAINSLIDE_THREADS``, else :func:`usable_cores`) is the size of Taichi's
    CPU thread pool. It changes speed only, never a result: set it to 1 when several runs share
    a small machine (the threads path's workers wait for each other by spinning, which wastes
    a time-shared core).
    """
    requested = os.environ.get("RAINSLIDE_ARCH") or arch or "cpu"
    if requested not in _ARCHES:
        raise ValueError(f"arch={requested!r} is not one of {sorted(_ARCHES)}")
    if threads is None and os.environ.get("RAINSLIDE_THREADS"):
        env = os.environ["RAINSLIDE_THREADS"]
        if not env.isdigit() or int(env) < 1:
            raise ValueError(f"RAINSLIDE_THREADS={env!r} is not a positive integer")
        threads = int(env)
    if _state["arch"] is not None:
        if requested != _state["arch"] and arch is not None:
            raise RuntimeError(
                f"Taichi already initialised with arch={_state['arch']!r}; "
                f"cannot switch to {requested!r} in the same process"
            )
        return _state["arch"]  # type: ignore[return-value]
    kwargs = {"default_fp": ti.f64, "default_ip": ti.i32, "random_seed": 0, "log_level": ti.WARN}
    # Taichi's default is every core of the machine, even those this process may not use
    kwargs["cpu_max_num_threads"] = int(threads) if threads is not None else usable_cores()
    banner = io.StringIO()
    with contextlib.redirect_stdout(banner):  # ti.init prints "[Taichi] Starting on arch=..."
        ti.init(arch=getattr(ti, _ARCHES[requested]), **kwargs)
    _state["arch"] = requested
    started = banner.getvalue().strip()
    log.info("taichi %s initialised (%s requested): %s", ti.__version__, requested, started)
    if requested != "cpu" and "arch=x64" in started:
        log.warning("arch=%r is not available here: Taichi fell back to the CPU", requested)
    return requested


def cpu_quota(cpu_max: str) -> float | None:
    """Cores granted by a cgroup v2 ``cpu.max`` line ("quota period", or "max period")."""
    parts = cpu_max.split()
    if len(parts) != 2 or parts[0] == "max":
        return None
    return float(parts[0]) / float(parts[1])


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity, capped by a cgroup CPU quota (v2
    ``cpu.max`` or v1 ``cfs_quota_us``/``cfs_period_us``), rounded down, at least 1.

    More pool threads than usable cores would make the threads path's workers spin on shared
    cores (measured: pinned to one core with a 2-thread pool, 317 instead of 4684 steps/s).
    """
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    quota = None
    try:
        with open("/sys/fs/cgroup/cpu.max") as f:
            quota = cpu_quota(f.read())
    except OSError:
        try:
            with open("/sys/fs/cgroup/cpu/cpu.cfs_quota_us") as f:
                q = float(f.read())
            with open("/sys/fs/cgroup/cpu/cpu.cfs_period_us") as f:
                quota = q / float(f.read()) if q > 0 else None
        except (OSError, ValueError):
            quota = None
    if quota is not None:
        n = min(n or 1, int(quota))
    return max(int(n or 1), 1)


def arch() -> str | None:
    """The architecture Taichi was initialised with, or ``None`` before :func:`init`."""
    return _state["arch"]


def threads() -> int:
    """Worker threads of Taichi's CPU thread pool (as :func:`init` sized it); 1 off the CPU."""
    if _state["arch"] != "cpu":
        return 1
    return int(ti.lang.impl.current_cfg().cpu_max_num_threads)


_GPU_LIBS = {"cuda": ("libcuda.so.1", "libcuda.so", "nvcuda.dll", "libcuda.dylib"),
             "vulkan": ("libvulkan.so.1", "libvulkan.so", "vulkan-1.dll", "libvulkan.1.dylib",
                        "libMoltenVK.dylib")}


def _loadable(names: tuple[str, ...]) -> bool:
    """True if one of the shared libraries ``names`` can be loaded (nothing is called)."""
    import ctypes

    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def _device_nodes(patterns: tuple[str, ...]) -> bool:
    import glob

    return any(glob.glob(p) for p in patterns)


def arch_unavailable_reason(arch: str) -> str | None:
    """Why ``arch`` cannot run here (``None`` if it can), found WITHOUT calling ``ti.init``
    (Taichi can crash the process when a GPU backend is asked for on a machine without one).

    ``cuda`` needs a loadable CUDA driver library (libcuda) and an NVIDIA device node
    (/dev/nvidia*); ``vulkan`` a loadable Vulkan loader (libvulkan) and a GPU device node
    (/dev/dri/renderD* or /dev/nvidia*); ``gpu`` either; ``cpu`` always runs.
    """
    if arch == "cpu":
        return None
    if arch == "gpu":
        reasons = [arch_unavailable_reason(a) for a in ("cuda", "vulkan")]
        if None in reasons:
            return None
        return "; ".join(r for r in reasons if r)
    if arch == "cuda":
        if not _loadable(_GPU_LIBS["cuda"]):
            return "no CUDA driver: libcuda cannot be loaded"
        if not _device_nodes(("/dev/nvidia[0-9]*",)):
            return "no NVIDIA device: no /dev/nvidia0..."
        return None
    if arch == "vulkan":
        if not _loadable(_GPU_LIBS["vulkan"]):
            return "no Vulkan loader: libvulkan cannot be loaded"
        if not _device_nodes(("/dev/dri/renderD*", "/dev/nvidia[0-9]*")):
            return "no GPU device: no /dev/dri/renderD* or /dev/nvidia0..."
        return None
    return f"unknown architecture (one of {sorted(_ARCHES)})"


def available_arches() -> tuple[str, ...]:
    """The architectures :func:`init` can start here: ``"cpu"`` and each GPU backend whose
    driver and device are present (see :func:`arch_unavailable_reason`), without ``ti.init``.
    """
    return tuple(a for a in ("cpu", "cuda", "vulkan", "gpu") if arch_unavailable_reason(a) is None)
