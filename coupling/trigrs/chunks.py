"""A TRIGRS project chunked over its cells on ``dask.distributed`` (issue 20):
``rainslide trigrs TR_IN --out DIR --workers N`` (an embedded ``LocalCluster``, as sweeps
start it: :func:`coupling.sweep.spec.dask_client`) or ``--scheduler ADDRESS`` (an existing
cluster), ``--chunk CELLS`` cells per task (default :data:`DEFAULT_CHUNK`).

TRIGRS's cells are independent columns (its MPI build splits them over ranks the same way):
the cells, in TRIGRS's order, are cut into chunks of ``chunk`` cells; a Dask task builds the
chunk's :class:`hydro.SlopeProblem` from the project's per-cell arrays, steps it through
every output time and computes FS, its least value over depth and where
(:func:`coupling.trigrs.model.solve_time`, the very computation of the serial run, and
:func:`coupling.trigrs.model._minimum`), so the outputs are the serial run's bit for bit.

Memory is bounded by the chunk, not the grid: a worker holds one chunk's profiles; this
process holds the per-cell maps (least FS, its depth, psi there: (output times, cells) each)
and at most ``2 x workers`` chunk results in flight. Each finished chunk is written as
``checkpoints/chunk_NNNNNN.npz`` (atomic; its profiles, node depths, minima and the project
key); ``columns.nc`` is assembled from those files at the end, one chunk at a time
(xarray over a lazy Dask array, written through h5netcdf with Dask's synchronous scheduler),
then the chunk files are removed. An interrupted run keeps its chunk files and writes no
``columns.nc`` or maps (only summary.json); ``--resume`` computes only the chunks left (with
the same ``--chunk``), bit for bit as a straight run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from coupling.io import output, rundir
from coupling.slope import outputs as slope_outputs
from coupling.sweep.worker import worker_name
from coupling.trigrs.inputs import TrigrsInputError, TrigrsProject
from coupling.trigrs.model import (
    _columns_attrs,
    _minimum,
    _results,
    _write_maps,
    _write_summary,
    solve_time,
)

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_CHUNK", "ChunkCells", "chunk_bounds", "chunk_model", "solve_chunk",
           "find_chunks", "execute"]

DEFAULT_CHUNK = 50_000
"""Cells per task: with TRIGRS's 11 nodes and 3 output times a task's profiles are about
40 MB (psi, theta, FS), its working arrays a few times that."""

IN_FLIGHT = 2
"""Chunk tasks submitted per worker thread at a time (the results this process holds)."""


@dataclasses.dataclass(frozen=True)
class ChunkCells:
    """What :func:`coupling.trigrs.model.factor_of_safety` and ``_minimum`` read of
    :class:`coupling.trigrs.inputs.TrigrsInputs`, for one chunk's cells."""

    project: TrigrsProject
    slope: np.ndarray
    zmax: np.ndarray


def chunk_bounds(ncell: int, chunk: int) -> list[tuple[int, int]]:
    """``[(lo, hi), ...]``: the cells ``lo:hi`` of each chunk, in TRIGRS's cell order."""
    return [(lo, min(lo + chunk, ncell)) for lo in range(0, ncell, chunk)]


def chunk_model(model, inputs, lo: int, hi: int):
    """``(model, cells)`` of the cells ``lo:hi``: the model's per-cell arrays cut, its
    problem left to be built by the task (``problem=None``, its keywords in ``columns``)."""
    n = inputs.ncell

    def cut(v):
        return v[lo:hi] if isinstance(v, np.ndarray) and v.ndim == 1 and v.shape[0] == n \
            else v

    kw = {}
    for k, v in model.columns.items():
        kw[k] = [(t, cut(np.asarray(r)) if np.ndim(r) else r) for t, r in v] \
            if k == "rain" else cut(v)
    sub = dataclasses.replace(
        model, problem=None, columns=kw, skipped=model.skipped[lo:hi],
        soil={k: cut(v) for k, v in model.soil.items()},
        unsaturated_fs=model.unsaturated_fs[lo:hi],
        infiltration=model.infiltration[:, lo:hi], runoff=None)
    return sub, ChunkCells(project=inputs.project, slope=inputs.slope[lo:hi],
                           zmax=inputs.zmax[lo:hi])


def solve_chunk(model, cells: ChunkCells) -> dict:
    """What a Dask worker runs for one chunk (:func:`chunk_model`): the profiles ``psi``,
    ``theta``, ``fs`` (nt, n, nz+1), the node depths ``z`` (n, nz+1) and the minima ``fm``,
    ``zm``, ``pm`` (nt, n), with ``worker`` (host:pid) and ``wall`` [s]."""
    import hydro

    t0 = time.perf_counter()
    problem = hydro.SlopeProblem(**model.columns)
    model = dataclasses.replace(model, problem=problem)
    n, nt, nz1 = problem.ncell, len(model.times), model.nz + 1
    stepper = hydro.Stepper(model.method, problem, ncol=n, nz=model.nz, dt=1.0,
                            **model.options)
    z = problem.nodes(model.nz)
    psi, theta, fs = (np.empty((nt, n, nz1)) for _ in range(3))
    for k, t in enumerate(model.times):
        psi[k], theta[k], fs[k], _ = solve_time(model, cells, stepper, z, t)
    fm, zm, pm = _minimum(model, cells, fs, z, psi)
    return {"psi": psi, "theta": theta, "fs": fs, "z": z, "fm": fm, "zm": zm, "pm": pm,
            "worker": worker_name(), "wall": time.perf_counter() - t0}


# ------------------------------------------------------------------------------------------
# the chunk files
# ------------------------------------------------------------------------------------------
_PROFILES = ("psi", "theta", "fs", "z")
_MINIMA = ("fm", "zm", "pm")


def chunk_path(out: Path, i: int) -> Path:
    return Path(out) / "checkpoints" / f"chunk_{i:06d}.npz"


def _save_chunk(out: Path, i: int, lo: int, hi: int, key: dict, res: dict) -> Path:
    path = chunk_path(out, i)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"chunk": i, "lo": lo, "hi": hi, "project": key}
    buf = io.BytesIO()
    np.savez(buf, meta=np.asarray(json.dumps(meta)),
             **{k: res[k] for k in (*_PROFILES, *_MINIMA)})
    output.atomic_write_bytes(path, buf.getvalue())
    return path


def _read_member(path: Path, name: str) -> np.ndarray:
    with np.load(path, allow_pickle=False) as f:
        return f[name]


def find_chunks(out: Path, key: dict, bounds: list[tuple[int, int]], *,
                resume: bool) -> dict[int, Path]:
    """The chunk files of ``out`` a ``--resume`` keeps: ``{chunk: path}`` of each that reads
    back with this project's key and bounds. Refuses (:class:`coupling.io.rundir.RunDirError`,
    one line) a directory without any chunk file and one whose chunks are of another project
    or another ``--chunk``; an unreadable chunk file is computed again (logged)."""
    d = Path(out) / "checkpoints"
    files = sorted(d.glob("chunk_*.npz")) if d.is_dir() else []
    if not resume:
        return {}
    if not files:
        raise rundir.RunDirError(f"out={str(out)!r} is invalid for --resume: it holds no chunk "
                                 "checkpoint (checkpoints/chunk_*.npz) of a run with --workers "
                                 "or --scheduler")
    found = {}
    for p in files:
        try:
            meta = json.loads(str(_read_member(p, "meta")))
            i = int(meta["chunk"])
        except Exception as err:  # noqa: BLE001 - a torn or foreign file: computed again
            log.warning("%s cannot be read (%s: %s): its chunk is computed again", p.name,
                        type(err).__name__, err)
            continue
        if meta.get("project") != key:
            raise rundir.RunDirError(
                f"out={str(out)!r} is invalid for --resume: {p.name} is of another project "
                "(its values, grids or --exact differ from this one's)")
        if not (0 <= i < len(bounds)) or (meta["lo"], meta["hi"]) != bounds[i]:
            raise rundir.RunDirError(
                f"out={str(out)!r} is invalid for --resume: {p.name} holds cells "
                f"{meta['lo']}:{meta['hi']}, not chunk {i} of --chunk {bounds[0][1]} "
                "(resume with the --chunk of the interrupted run)")
        found[i] = p
    return found


# ------------------------------------------------------------------------------------------
# the run
# ------------------------------------------------------------------------------------------
def execute(project, inputs, model, out: Path, progress, reserve, t0: float, tr_in: Path,
            key: dict, found: dict[int, Path], client, chunk: int) -> dict:
    """The chunked counterpart of :func:`coupling.trigrs.run._execute` (module docstring):
    returns the summary, with ``chunks`` = ``{"size", "count", "computed", "resumed",
    "workers"}``."""
    from distributed import as_completed


    ncell, nt = inputs.ncell, len(model.times)
    bounds = chunk_bounds(ncell, chunk)
    fm, zm, pm = (np.full((nt, ncell), np.nan) for _ in range(3))
    for i, p in found.items():
        lo, hi = bounds[i]
        for name, a in zip(_MINIMA, (fm, zm, pm), strict=True):
            a[:, lo:hi] = _read_member(p, name)
    done = set(found)
    todo = [i for i in range(len(bounds)) if i not in done]
    log.info("TRIGRS project %s (%s): %d cells in %d chunks of %d (%d left), %d output "
             "times, method %r %s", tr_in, project.model, ncell, len(bounds), chunk,
             len(todo), nt, model.method, model.options)
    status, message = "done", ""
    workers: dict[str, int] = {}
    task_wall = 0.0
    slots = max(1, sum(client.nthreads().values()))
    keys: dict[str, int] = {}
    futures: dict = {}
    queue = iter(todo)
    ac = as_completed()
    salt = os.urandom(4).hex()

    def submit() -> bool:
        i = next(queue, None)
        if i is None:
            return False
        m, c = chunk_model(model, inputs, *bounds[i])
        f = client.submit(solve_chunk, m, c, key=f"rainslide-trigrs-chunk-{i}-{salt}",
                          pure=False, retries=0)
        keys[f.key] = i
        futures[f.key] = f
        ac.add(f)
        return True

    def report() -> None:
        if progress is not None:
            below = int(np.sum(fm[-1][~np.isnan(fm[-1])] < 1.0))
            progress(len(done), len(bounds), {"n_below_1": below, "time": model.times[-1],
                                              "unit": "chunk"})

    try:
        for _ in range(IN_FLIGHT * slots):
            if not submit():
                break
        for f in ac:
            i = keys.pop(f.key)
            futures.pop(f.key, None)
            res = f.result()  # a task's exception is raised here, as the serial run's
            f.release()
            lo, hi = bounds[i]
            _save_chunk(out, i, lo, hi, key, res)
            for name, a in zip(_MINIMA, (fm, zm, pm), strict=True):
                a[:, lo:hi] = res[name]
            workers[res["worker"]] = workers.get(res["worker"], 0) + 1
            task_wall += res["wall"]
            del res
            done.add(i)
            submit()
            report()
    except KeyboardInterrupt:
        status = "interrupted"
        message = (f"interrupted after {len(done)} of {len(bounds)} chunks; the chunks "
                   "computed are kept in checkpoints/ (no columns.nc or maps)")
        with contextlib.suppress(Exception):
            client.cancel(list(futures.values()))
    except OSError as err:
        status = "failed"
        message = f"{rundir.describe_os_error(err, out)} (a chunk checkpoint); the run stopped"
    ndone = nt if status == "done" else 0
    summary = _results(project, inputs, model, out, fm if ndone else None, ndone)
    summary.update(status=status, message=message or
                   f"{project.model} project {tr_in.name}: {ncell} cells, {nt} output times "
                   f"({len(bounds)} chunks)")
    summary["chunks"] = {"size": chunk, "count": len(bounds),
                         "computed": len(done) - len(found), "resumed": len(found),
                         "workers": workers,
                         "task_wall_time": task_wall}
    if status == "done":
        try:
            t = np.asarray(summary["output_times"], dtype=np.float64)
            _write_columns(inputs, model, out, t, bounds)
            _write_maps(inputs, model, out, t, fm, zm, pm)
            for i in range(len(bounds)):
                with contextlib.suppress(FileNotFoundError):
                    chunk_path(out, i).unlink()
        except OSError as err:
            reserve.release()
            summary["status"] = "failed"
            summary["message"] = f"{rundir.describe_os_error(err, out)}; the run stopped"
            log.error("%s", summary["message"])
        except KeyboardInterrupt:
            summary["status"] = "interrupted"
            summary["message"] = "interrupted while writing the outputs"
    summary["hydro_wall_time"] = task_wall
    summary["wall_time"] = time.perf_counter() - t0
    if found:
        summary["resumed_from"] = {"checkpoint": f"chunk_*.npz ({len(found)} chunks)",
                                   "skipped": []}
    _write_summary(out, summary)
    log.info("%s: %s", summary["status"], summary["message"])
    return summary


def _write_columns(inputs, model, out: Path, t: np.ndarray,
                   bounds: list[tuple[int, int]]) -> None:
    """columns.nc from the chunk files, one chunk in memory at a time (module docstring)."""
    import dask
    import dask.array as da


    nt, nz1 = len(t), model.nz + 1

    def lazy(name: str, shape) -> da.Array:
        parts = [da.from_delayed(dask.delayed(_read_member)(chunk_path(out, i), name),
                                 shape=shape(hi - lo), dtype=np.float64)
                 for i, (lo, hi) in enumerate(bounds)]
        return da.concatenate(parts, axis=1 if len(shape(1)) == 3 else 0)

    # the depth coordinate when every cell has the same nodes (as the serial run decides)
    first, same = None, True
    for i in range(len(bounds)):
        z = _read_member(chunk_path(out, i), "z")
        if first is None:
            first = z[0].copy()
        same = same and bool((z == first).all())
        del z
        if not same:
            break
    depth = first if same else lazy("z", lambda n: (n, nz1))
    with dask.config.set(scheduler="synchronous"):
        slope_outputs.write_columns_nc(
            out / slope_outputs.COLUMNS_NC, time=t, depth=depth,
            pressure_head=lazy("psi", lambda n: (nt, n, nz1)),
            theta=lazy("theta", lambda n: (nt, n, nz1)),
            factor_of_safety=lazy("fs", lambda n: (nt, n, nz1)),
            row=inputs.rows, col=inputs.cols, grid=inputs.grid, attrs=_columns_attrs(inputs))


def check_options(workers, scheduler, chunk) -> None:
    """Refuse (:class:`TrigrsInputError`, one line) workers < 1, workers with a scheduler,
    chunk < 1 and a chunk without either (None: the default)."""
    if workers is not None and scheduler is not None:
        raise TrigrsInputError(f"workers={workers!r} is invalid: give either workers (the "
                               "embedded cluster) or scheduler (an existing one), not both")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise TrigrsInputError(f"workers={workers!r} is invalid: workers must be an integer "
                               ">= 1 (leave it out for the serial run)")
    if chunk is None:
        return
    if workers is None and scheduler is None:
        raise TrigrsInputError(f"chunk={chunk!r} is invalid: chunk applies only to a run "
                               "on Dask (give workers or scheduler too)")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise TrigrsInputError(f"chunk={chunk!r} is invalid: chunk must be an integer >= 1 "
                               "(cells per task)")
