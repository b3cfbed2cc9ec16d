"""Run a TRIGRS 2.1 project end to end (issue 20): ``rainslide trigrs TR_IN --out DIR``.

:func:`run_trigrs` reads the tr_in file and every grid it names
(:mod:`coupling.trigrs.inputs`), builds one :class:`hydro.SlopeProblem` column per data cell
(:func:`build_problem`), advances a :class:`hydro.Stepper` over all cells to TRIGRS's output
times at TRIGRS's depth nodes, computes the infinite-slope factor of safety with TRIGRS's
choices (:mod:`coupling.slope.infinite_slope`) and writes, in a run directory handled like
``rainslide run``'s (:mod:`coupling.io.rundir`: a lock, ``--overwrite`` removes only files this
tool wrote, atomic writes noted in the manifest)::

    DIR/columns.nc       pressure_head, theta, factor_of_safety (time, cell, depth)
    DIR/maps/            fs_min_<k>, z_fs_min_<k>, psi_fs_min_<k>, time_of_failure (.asc,
                         .tif with rasterio); with runoff routing also infiltration_<n> and
                         runoff_<n> per rain period n [m/s]
    DIR/summary.json     the resolved project, versions, status, counts of cells with
                         FS < 1 per output time, wall time

The mapping from TRIGRS's inputs (tr_in fields as in USER_GUIDE Table 1):

=====================  =====================================================================
TRIGRS                 here
=====================  =====================================================================
zones, zone grid       per-cell c, phi, gamma_s, D0, Ks, theta_s, theta_r, alpha (alpha <= 0:
                       no unsaturated zone, alpha = 0 in the SlopeProblem)
cri / rain grids,      rain periods ``(capt_n, I_n)`` and a dry period from capt_{nper+1};
capt                   with routing (:func:`hydro.routing.route_runoff`) the routed
                       infiltration is the rain given
rizero, depth, zmax    ``Iz``, ``water_table``, ``z_max`` per cell
mmax > 0 / < 0         ``base="finite"`` / ``"infinite"``
flowdir                ``flow``
zmin, nzs              ``zmin`` and nz = nzs: nodes zmin + j (zmax - zmin)/nzs
unsat0 (a zone with    method ``"srivastava-yeh"`` with ``background_offset`` = capt_{nper+1}
alpha > 0)             when bkgrof is on (TRIGRS adds Iz to its nper periods), else off;
                       otherwise method ``"iverson"``
llus                   ``water_table_rise`` of ``"srivastava-yeh"`` (F: the water table
                       does not rise)
lany                   ``fillable_porosity`` (F: "numeric"), with ``trigrs_quirks`` only
tsav                   the output times of :func:`coupling.trigrs.inputs.time_steps` (each
                       moved to the step it falls in); the one-step drivers (``iverson`` /
                       ``savage``: tx = 1 and one output time) compute at t, as TRIGRS does
lpge0                  psi < 0 counts as 0 in FS in the saturated cells
slope limits,          skipped cells: FS_min = 11, its depth the base, psi 0; their profiles
zmax <= 1e-4 m         are NaN in columns.nc
=====================  =====================================================================

``trigrs_quirks=True`` (the default of a TRIGRS run) passes TRIGRS's own choices to the
hydrology methods (:mod:`hydro.iverson`: the kept steady term of ended periods summed by
Fourier modes; :mod:`hydro.srivastava_yeh`: TRIGRS's basal flux, water-table rise, smoothing
and water content, its item 4, with ``fillable_porosity`` from lany, ``run_time`` = t and
``run_steps`` = nts); False solves exactly. Library code: it logs, raises
:class:`coupling.trigrs.inputs.TrigrsInputError` / :class:`coupling.io.grids.GridError` for
bad input and :class:`coupling.io.rundir.RunDirError` for an unusable run directory.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from coupling.io import output, rundir
from coupling.slope import infinite_slope as isl
from coupling.slope import outputs as slope_outputs
from coupling.sweep import spec as sweep
from coupling.trigrs import chunks as trigrs_chunks
from coupling.trigrs.inputs import (
    TrigrsInputs,
    TrigrsProject,
)
from coupling.trigrs.model import (
    TrigrsModel,
    _columns_attrs,
    _minimum,
    _project_record,
    _results,
    _write_maps,
    build_problem,
    load_project,
    solve_time,
)

log = logging.getLogger(__name__)

__all__ = ["TrigrsModel", "build_problem", "load_project", "run_trigrs"]



















def run_trigrs(tr_in: str | Path, out_dir: str | Path, *, overwrite: bool = False,
               progress: Callable[[int, int, dict], None] | None = None,
               trigrs_quirks: bool = True, workdir: str | Path | None = None,
               resume: bool = False, workers: int | None = None,
               scheduler: str | None = None, chunk: int | None = None) -> dict:
    """Run the TRIGRS project ``tr_in`` into ``out_dir`` (module docstring) and return the
    summary (the dict of ``summary.json``): ``status`` "done", "interrupted" (Ctrl-C: the
    output times computed so far are written) or "failed" (an output could not be written;
    ``message`` says which). ``progress(k, nt, info)`` is called after each output time k.
    Bad input raises before anything is written; an unusable ``out_dir`` raises
    :class:`coupling.io.rundir.RunDirError`.

    After each output time a checkpoint (``checkpoints/step_NNNNNNNNN.npz``, k = the output
    time, atomic with its SHA-256: :func:`coupling.io.output.save_checkpoint`) holds the
    stepper's state and the profiles computed so far; ``resume=True`` continues from the
    newest valid one (a project, its grids or ``trigrs_quirks`` that differ from the
    checkpoint's are refused before anything is written) and gives the outputs of a straight
    run, bit for bit.

    ``workers`` (an embedded ``LocalCluster`` of that many worker processes, capped at the
    usable cores) or ``scheduler`` (the address of an existing Dask scheduler) run the cells
    in chunks of ``chunk`` cells (default :data:`coupling.trigrs.chunks.DEFAULT_CHUNK`) on
    ``dask.distributed`` instead (:mod:`coupling.trigrs.chunks`: the same outputs bit for
    bit, memory bounded by the chunk, checkpoints and ``resume`` per chunk); without either
    the run is serial and starts no Dask. ``progress`` then counts chunks
    (``info["unit"] == "chunk"``)."""
    t0 = time.perf_counter()
    tr_in = Path(tr_in)
    chunked = workers is not None or scheduler is not None
    trigrs_chunks.check_options(workers, scheduler, chunk)
    chunk = trigrs_chunks.DEFAULT_CHUNK if chunk is None else chunk
    project, inputs = load_project(tr_in, workdir=workdir)
    model = build_problem(inputs, trigrs_quirks=trigrs_quirks)
    key = _project_key(project, inputs, model)
    if chunked:
        return _run_chunked(project, inputs, model, Path(out_dir), progress, t0, tr_in, key,
                            overwrite=overwrite, resume=resume, workers=workers,
                            scheduler=scheduler, chunk=chunk)
    out = rundir.check_out_dir(Path(out_dir), create=not resume)
    with rundir.RunDirLock(out, "trigrs"):
        found = None
        if resume:
            try:
                found = output.latest_valid_checkpoint(out)
            except output.CheckpointError as err:
                raise rundir.RunDirError(f"out={str(out)!r} is invalid for --resume: {err}"
                                         ) from err
            meta = found[1][2]
            if meta.get("project") != key:
                raise rundir.RunDirError(
                    f"{tr_in} is invalid for --resume: the project (its values, grids or "
                    f"--exact) differs from the one of the run in {str(out)!r}")
        rundir.prepare(out, overwrite=overwrite, resume=resume)
        reserve = rundir.SpaceReserve(out)
        reserve.take()
        try:
            return _execute(project, inputs, model, out, progress, reserve, t0, tr_in,
                            key, found)
        finally:
            reserve.release()


def _run_chunked(project, inputs, model, out_dir, progress, t0, tr_in, key, *, overwrite,
                 resume, workers, scheduler, chunk) -> dict:
    """:func:`run_trigrs` on dask.distributed (:mod:`coupling.trigrs.chunks`)."""
    if workers is not None:
        workers = sweep.capped_workers(workers)
    # an existing scheduler answers before anything is written (as a sweep's)
    external = sweep.connect(scheduler) if scheduler is not None else None
    try:
        out = rundir.check_out_dir(out_dir, create=not resume)
        with rundir.RunDirLock(out, "trigrs"):
            bounds = trigrs_chunks.chunk_bounds(inputs.ncell, chunk)
            found = trigrs_chunks.find_chunks(out, key, bounds, resume=resume)
            rundir.prepare(out, overwrite=overwrite, resume=resume)
            with (contextlib.nullcontext(external) if external is not None
                  else sweep.dask_client(workers)) as client:
                reserve = rundir.SpaceReserve(out)
                reserve.take()
                try:
                    return trigrs_chunks.execute(project, inputs, model, out, progress,
                                                 reserve, t0, tr_in, key, found, client, chunk)
                finally:
                    reserve.release()
    finally:
        if external is not None:
            external.close()


def _project_key(project: TrigrsProject, inputs: TrigrsInputs, model: TrigrsModel) -> dict:
    """What a checkpoint must match to be resumed: the project's values (not where its files
    lie), a digest of every per-cell input, the method and its options."""
    import hashlib

    rec = _project_record(project, inputs)
    for k in ("source", "workdir", "warnings", "lines", "output_folder"):
        rec.pop(k, None)
    for k in list(rec):
        if k.endswith("_file") or k.endswith("_files"):
            rec.pop(k)
    h = hashlib.sha256()
    for a in (inputs.rows, inputs.cols, inputs.slope, inputs.elevation, inputs.zone,
              inputs.zmax, inputs.depth, inputs.rizero, inputs.rain, model.infiltration):
        h.update(np.ascontiguousarray(a).tobytes())
    rec = output._json_safe(rec)
    return json.loads(json.dumps({"project": rec, "inputs_sha256": h.hexdigest(),
                                  "method": model.method,
                                  "options": output._json_safe(dict(model.options))}))


def _execute(project, inputs, model, out, progress, reserve, t0, tr_in, key,
             found) -> dict:
    import hydro

    nt, ncell, nz1 = len(model.times), inputs.ncell, model.nz + 1
    psi = np.full((nt, ncell, nz1), np.nan)
    theta = np.full((nt, ncell, nz1), np.nan)
    fs = np.full((nt, ncell, nz1), np.nan)
    status, message, done = "done", "", 0
    log.info("TRIGRS project %s (%s): %d cells, %d output times, method %r %s", tr_in,
             project.model, ncell, nt, model.method, model.options)
    stepper = hydro.Stepper(model.method, model.problem, ncol=ncell, nz=model.nz, dt=1.0,
                            **model.options)
    z = model.problem.nodes(model.nz)
    keep = ~model.skipped[:, None]
    hydro_wall, wall_before, resumed = 0.0, 0.0, None
    if found is not None:
        path, (_dem, hyd_state, meta), skipped = found
        try:
            stepper.load_state(hyd_state)
            done = int(meta["step"])
            for name, a in (("psi", psi), ("theta", theta), ("fs", fs)):
                a[:done] = np.asarray(meta["arrays"][name], dtype=np.float64)
        except (ValueError, KeyError, TypeError) as err:
            raise rundir.RunDirError(f"out={str(out)!r} is invalid for --resume: checkpoint "
                                     f"{path.name} does not fit this project ({err})") from None
        hydro_wall = float(meta.get("hydro_wall_time", 0.0))
        wall_before = float(meta.get("wall_time", 0.0))
        resumed = {"checkpoint": path.name, "skipped": skipped}
        log.info("resumed from %s (output time %d of %d)", path.name, done, nt)
    t_start = time.perf_counter()
    try:
        for k, t in enumerate(model.times):
            if k < done:
                continue
            h0 = time.perf_counter()
            psi[k], theta[k], fs[k], f = solve_time(model, inputs, stepper, z, t)
            hydro_wall += time.perf_counter() - h0
            done = k + 1
            output.save_checkpoint(
                out, done, None, stepper.state(),
                {"step": done, "project": key, "hydro_wall_time": hydro_wall,
                 "wall_time": wall_before + time.perf_counter() - t_start},
                arrays={"psi": psi[:done], "theta": theta[:done], "fs": fs[:done]})
            if progress is not None:
                fm = np.where(model.skipped, isl.FS_SKIPPED, np.nanmin(
                    np.where(keep, f, np.inf), axis=1))
                progress(done, nt, {"n_below_1": int(np.sum(fm < 1.0)), "time": t})
    except KeyboardInterrupt:
        status = "interrupted"
        message = (f"interrupted after {done} of {nt} output times; the outputs hold those "
                   "computed")
    except OSError as err:
        status = "failed"
        message = f"{rundir.describe_os_error(err, out)} (a checkpoint); the run stopped"
    mins = _minimum(model, inputs, fs[:done], z, psi[:done]) if done else None
    summary = _results(project, inputs, model, out, mins[0] if done else None, done)
    summary.update(status=status, message=message or
                   f"{project.model} project {tr_in.name}: {ncell} cells, {done} output times")
    try:
        if done:
            _write(inputs, model, out, psi[:done], theta[:done], fs[:done], z, summary, mins)
    except OSError as err:
        reserve.release()
        summary["status"] = "failed"
        summary["message"] = f"{rundir.describe_os_error(err, out)}; the run stopped"
        log.error("%s", summary["message"])
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        summary["message"] = "interrupted while writing the outputs"
    summary["hydro_wall_time"] = hydro_wall
    summary["wall_time"] = wall_before + time.perf_counter() - t0
    if resumed is not None:
        summary["resumed_from"] = resumed
    try:
        output.write_summary(out / "summary.json", summary)
    except OSError as err:
        log.error("cannot write summary.json: %s", rundir.describe_os_error(err, out))
        if summary["status"] == "done":
            summary["status"] = "failed"
            summary["message"] = rundir.describe_os_error(err, out)
    log.info("%s: %s", summary["status"], summary["message"])
    return summary








def _write(inputs, model, out, psi, theta, fs, z, summary, mins) -> None:
    t = np.asarray(summary["output_times"], dtype=np.float64)
    slope_outputs.write_columns_nc(
        out / slope_outputs.COLUMNS_NC, time=t, depth=z, pressure_head=psi, theta=theta,
        factor_of_safety=fs, row=inputs.rows, col=inputs.cols, grid=inputs.grid,
        attrs=_columns_attrs(inputs))
    _write_maps(inputs, model, out, t, *mins)


