"""What a Dask worker runs for one point of a sweep (:mod:`coupling.sweep.spec`).

:func:`run_point` takes the base scene's text, the point's dotted overrides and (only when the
sweep keeps its run folders) the point's run directory, runs it with
:func:`coupling.run.driver.run` and returns the run's summary as plain JSON values. It never raises:
anything that goes wrong inside the point (a scene the worker cannot resolve, an exception in
the run) comes back as a summary with ``status = "error"`` and the message, so one bad point
is a row of the results, never a crashed sweep.

Taichi is initialised once per process (:func:`dem.runtime.init`), so a worker process starts
it at its first point and reuses it for every later one; each point builds a fresh
``dem.Simulation`` (fields and seeds of its own), so a result does not depend on which worker
ran the point or what it ran before. Unless the worker's environment says otherwise,
``RAINSLIDE_THREADS`` is set to 1 before Taichi starts: a sweep gets its parallelism from
running points side by side, one core each. Points running in one process are serialised by a
lock (a worker started with several threads runs one point at a time: Taichi's runtime is
per process).

:func:`dask_setup` is the worker preload of the embedded cluster: it makes the worker
process ignore SIGINT, so Ctrl-C at the terminal reaches only the client, which cancels the
sweep and shuts the cluster down itself.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from coupling.io import output
from coupling.run.driver import run
from coupling.scene.files import loads_scene

log = logging.getLogger(__name__)

_LOCK = threading.Lock()


def worker_name() -> str:
    """``host:pid`` of this process (which worker ran a point)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def run_point(scene_text: str, scene_source: str, overrides: dict[str, Any],
              run_dir: str | None = None, *, one_thread: bool = True) -> dict[str, Any]:
    """Run one point: the scene ``scene_text`` (read from ``scene_source``) with ``overrides``.

    ``run_dir`` is the run folder to keep (created or overwritten); ``None`` runs in a
    temporary folder that is removed afterwards. ``one_thread`` sets ``RAINSLIDE_THREADS=1``
    (if the environment does not set it) before Taichi starts. Returns
    ``{"summary": summary, "worker": "host:pid", "wall": seconds}`` where ``summary`` is the
    dict of ``summary.json`` (JSON-safe values), or one with ``status = "error"`` and the
    ``message`` if the point could not run.
    """
    if one_thread:
        os.environ.setdefault("RAINSLIDE_THREADS", "1")
    with _LOCK:
        t0 = time.perf_counter()
        try:
            summary = _run(scene_text, scene_source, overrides, run_dir)
        except Exception as err:  # noqa: BLE001 - any failure of the point is its row
            log.warning("point %s failed: %s: %s", overrides, type(err).__name__, err)
            summary = {"status": "error", "message": f"{type(err).__name__}: {err}",
                       "wall_time": time.perf_counter() - t0}
        return {"summary": summary, "worker": worker_name(), "wall": time.perf_counter() - t0}


def _run(scene_text: str, scene_source: str, overrides: dict[str, Any],
         run_dir: str | None) -> dict[str, Any]:

    scene = loads_scene(scene_text, scene_source)
    if overrides:
        scene = scene.with_overrides(overrides)
    if run_dir is not None:
        return output._json_safe(run(scene, Path(run_dir), overwrite=True))
    tmp = tempfile.mkdtemp(prefix="rainslide-point-")
    try:
        return output._json_safe(run(scene, Path(tmp) / "run"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def dask_setup(worker: Any = None) -> None:
    """Worker preload of the embedded cluster: ignore SIGINT (the client handles Ctrl-C)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
