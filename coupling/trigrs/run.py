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
import dataclasses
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
    _write_summary,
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
            return _execute(_Run(project, inputs, model, out, tr_in, key, t0, progress,
                                 reserve), found)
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


@dataclasses.dataclass(frozen=True)
class _Run:
    """What a serial run works with: the loaded project, its model, where it writes, what a
    checkpoint must match (``key``), when it started (``t0``) and whom it tells."""

    project: TrigrsProject
    inputs: TrigrsInputs
    model: TrigrsModel
    out: Path
    tr_in: Path
    key: dict
    t0: float
    progress: Callable[[int, int, dict], None] | None
    reserve: rundir.SpaceReserve


@dataclasses.dataclass
class _Profiles:
    """The profiles (output time, cell, depth) of the first ``done`` output times and the wall
    times they took, those of the run resumed from (``wall_before``, ``resumed``) included."""

    psi: np.ndarray
    theta: np.ndarray
    fs: np.ndarray
    done: int = 0
    hydro_wall: float = 0.0
    wall_before: float = 0.0
    resumed: dict | None = None

    @classmethod
    def empty(cls, nt: int, ncell: int, nz1: int) -> _Profiles:
        """NaN profiles for nt output times, ncell cells and nz1 depth nodes."""
        return cls(*(np.full((nt, ncell, nz1), np.nan) for _ in range(3)))

    def computed(self) -> dict[str, np.ndarray]:
        """psi, theta and fs of the output times computed so far."""
        return {"psi": self.psi[:self.done], "theta": self.theta[:self.done],
                "fs": self.fs[:self.done]}


def _execute(run: _Run, found) -> dict:
    """The serial run in the locked run directory: resume from ``found`` (a checkpoint) if
    given, solve the output times left, write the outputs and the summary."""
    import hydro

    model, inputs = run.model, run.inputs
    prof = _Profiles.empty(len(model.times), inputs.ncell, model.nz + 1)
    log.info("TRIGRS project %s (%s): %d cells, %d output times, method %r %s", run.tr_in,
             run.project.model, inputs.ncell, len(model.times), model.method, model.options)
    stepper = hydro.Stepper(model.method, model.problem, ncol=inputs.ncell, nz=model.nz,
                            dt=1.0, **model.options)
    z = model.problem.nodes(model.nz)
    if found is not None:
        _resume(run, stepper, prof, found)
    status, message = _solve_times(run, stepper, prof, z)
    summary = _summarize(run, prof, z, status, message)
    _write_summary(run.out, summary)
    log.info("%s: %s", summary["status"], summary["message"])
    return summary


def _resume(run: _Run, stepper, prof: _Profiles, found) -> None:
    """Load the stepper's state and the profiles computed so far from the checkpoint
    ``found``; raise :class:`coupling.io.rundir.RunDirError` where it does not fit."""
    path, (_dem, hyd_state, meta), skipped = found
    try:
        stepper.load_state(hyd_state)
        prof.done = int(meta["step"])
        for name, a in (("psi", prof.psi), ("theta", prof.theta), ("fs", prof.fs)):
            a[:prof.done] = np.asarray(meta["arrays"][name], dtype=np.float64)
    except (ValueError, KeyError, TypeError) as err:
        raise rundir.RunDirError(f"out={str(run.out)!r} is invalid for --resume: checkpoint "
                                 f"{path.name} does not fit this project ({err})") from None
    prof.hydro_wall = float(meta.get("hydro_wall_time", 0.0))
    prof.wall_before = float(meta.get("wall_time", 0.0))
    prof.resumed = {"checkpoint": path.name, "skipped": skipped}
    log.info("resumed from %s (output time %d of %d)", path.name, prof.done,
             len(run.model.times))


def _solve_times(run: _Run, stepper, prof: _Profiles, z: np.ndarray) -> tuple[str, str]:
    """Solve the output times after ``prof.done``, a checkpoint and a progress report after
    each; return the status and its message ("done", "" unless Ctrl-C or an OSError)."""
    model, nt = run.model, len(run.model.times)
    t_start = time.perf_counter()
    try:
        for k, t in enumerate(model.times):
            if k < prof.done:
                continue
            h0 = time.perf_counter()
            prof.psi[k], prof.theta[k], prof.fs[k], f = solve_time(model, run.inputs, stepper,
                                                                   z, t)
            prof.hydro_wall += time.perf_counter() - h0
            prof.done = k + 1
            output.save_checkpoint(
                run.out, prof.done, None, stepper.state(),
                {"step": prof.done, "project": run.key, "hydro_wall_time": prof.hydro_wall,
                 "wall_time": prof.wall_before + time.perf_counter() - t_start},
                arrays=prof.computed())
            if run.progress is not None:
                _report(run, prof.done, f, t)
    except KeyboardInterrupt:
        return "interrupted", (f"interrupted after {prof.done} of {nt} output times; the "
                               "outputs hold those computed")
    except OSError as err:
        return "failed", (f"{rundir.describe_os_error(err, run.out)} (a checkpoint); the run "
                          "stopped")
    return "done", ""


def _report(run: _Run, done: int, f: np.ndarray, t: float) -> None:
    """Tell ``run.progress`` the cells with FS_min < 1 after ``done`` output times (f: the
    factor of safety at time t per cell and node)."""
    model = run.model
    keep = ~model.skipped[:, None]
    fm = np.where(model.skipped, isl.FS_SKIPPED, np.nanmin(np.where(keep, f, np.inf), axis=1))
    run.progress(done, len(model.times), {"n_below_1": int(np.sum(fm < 1.0)), "time": t})


def _summarize(run: _Run, prof: _Profiles, z: np.ndarray, status: str, message: str) -> dict:
    """The summary of the run, with columns.nc and the maps of the output times computed
    written (an OSError or Ctrl-C while writing them is the summary's status)."""
    model, inputs, out, done = run.model, run.inputs, run.out, prof.done
    mins = _minimum(model, inputs, prof.fs[:done], z, prof.psi[:done]) if done else None
    summary = _results(run.project, inputs, model, out, mins[0] if done else None, done)
    summary.update(status=status, message=message or f"{run.project.model} project "
                   f"{run.tr_in.name}: {inputs.ncell} cells, {done} output times")
    try:
        if done:
            _write(run, prof, z, summary, mins)
    except OSError as err:
        run.reserve.release()
        summary["status"] = "failed"
        summary["message"] = f"{rundir.describe_os_error(err, out)}; the run stopped"
        log.error("%s", summary["message"])
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        summary["message"] = "interrupted while writing the outputs"
    summary["hydro_wall_time"] = prof.hydro_wall
    summary["wall_time"] = prof.wall_before + time.perf_counter() - run.t0
    if prof.resumed is not None:
        summary["resumed_from"] = prof.resumed
    return summary




def _write(run: _Run, prof: _Profiles, z: np.ndarray, summary: dict, mins) -> None:
    """columns.nc (the profiles computed) and the maps (``mins``: FS_min, its depth, psi)."""
    inputs, out = run.inputs, run.out
    c = prof.computed()
    t = np.asarray(summary["output_times"], dtype=np.float64)
    slope_outputs.write_columns_nc(
        out / slope_outputs.COLUMNS_NC, time=t, depth=z, pressure_head=c["psi"],
        theta=c["theta"], factor_of_safety=c["fs"], row=inputs.rows, col=inputs.cols,
        grid=inputs.grid, attrs=_columns_attrs(inputs))
    _write_maps(inputs, run.model, out, t, *mins)
