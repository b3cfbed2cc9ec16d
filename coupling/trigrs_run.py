"""Run a TRIGRS 2.1 project end to end (issue 20): ``rainslide trigrs TR_IN --out DIR``.

:func:`run_trigrs` reads the tr_in file and every grid it names
(:mod:`coupling.trigrs_input`), builds one :class:`hydro.SlopeProblem` column per data cell
(:func:`build_problem`), advances a :class:`hydro.Stepper` over all cells to TRIGRS's output
times at TRIGRS's depth nodes, computes the infinite-slope factor of safety with TRIGRS's
choices (:mod:`coupling.infinite_slope`) and writes, in a run directory handled like
``rainslide run``'s (:mod:`coupling.rundir`: a lock, ``--overwrite`` removes only files this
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
tsav                   the output times of :func:`coupling.trigrs_input.time_steps` (each
                       moved to the step it falls in); the one-step drivers (``iverson`` /
                       ``savage``: tx = 1 and one output time) compute at t, as TRIGRS does
lpge0                  psi < 0 counts as 0 in FS in the saturated cells
slope limits,          skipped cells: FS_min = 11, its depth the base, psi 0; their profiles
zmax <= 1e-4 m         are NaN in columns.nc
=====================  =====================================================================

``trigrs_quirks=True`` (the default of a TRIGRS run) passes TRIGRS's own choices to the
hydrology methods (:mod:`hydro.iverson`: the kept steady term of ended periods summed by
Fourier modes; :mod:`hydro.srivastava_yeh`: the rise applied as one step); False solves
exactly. Library code: it logs, raises :class:`coupling.trigrs_input.TrigrsInputError` /
:class:`coupling.grids.GridError` for bad input and
:class:`coupling.rundir.RunDirError` for an unusable run directory.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import infinite_slope as isl
from . import output, rundir, slope_outputs
from .trigrs_input import (
    TrigrsInputError,
    TrigrsInputs,
    TrigrsProject,
    load_inputs,
    read_tr_in,
    time_steps,
)

log = logging.getLogger(__name__)

__all__ = ["TrigrsModel", "build_problem", "load_project", "run_trigrs", "SKIP_BASE"]

SKIP_BASE = 1.0e-4
"""Cells whose base is at most this deep [m] are skipped (TRIGRS: ``zmax(i)<=0.0001``)."""


@dataclasses.dataclass(frozen=True)
class TrigrsModel:
    """What :func:`build_problem` makes of a project: the problem, its method and options,
    the output times, the skipped cells and the per-cell soil for the factor of safety."""

    problem: object                # hydro.SlopeProblem
    method: str                    # "iverson" or "srivastava-yeh"
    options: dict
    nz: int
    times: tuple[float, ...]       # the times computed at [s]
    labels: tuple[float, ...]      # the output times TRIGRS reports [s]
    skipped: np.ndarray            # (ncell,) bool
    soil: dict                     # (ncell,) arrays: phi, cohesion, unit_weight, theta_s, ...
    unsaturated_fs: np.ndarray     # (ncell,) bool: chi = S_e, depth-averaged weight
    infiltration: np.ndarray       # (nper, ncell) what enters each cell [m/s]
    runoff: np.ndarray | None      # (nper, ncell) routed runoff [m/s], None without routing
    notes: tuple[str, ...] = ()    # TRIGRS switches not modelled (warnings)
    columns: dict = dataclasses.field(default_factory=dict, repr=False)  # SlopeProblem kw


def _zone_field(project: TrigrsProject, zone: np.ndarray, name: str) -> np.ndarray:
    vals = np.array([getattr(z, name) for z in project.zones], dtype=np.float64)
    return vals[zone - 1]


def build_problem(inputs: TrigrsInputs, *, trigrs_quirks: bool = True) -> TrigrsModel:
    """The :class:`hydro.SlopeProblem` and the run settings of a loaded project (module
    docstring). Raises :class:`TrigrsInputError` naming the tr_in file where the values make
    no column (e.g. rain periods that do not increase)."""
    import hydro
    from hydro.errors import ParameterError
    from hydro.routing import route_runoff

    pj = inputs.project
    zone = inputs.zone
    f = {k: _zone_field(pj, zone, k) for k in ("cohesion", "phi", "unit_weight",
                                                "diffusivity", "ks", "theta_sat",
                                                "theta_res", "alpha")}
    unsat_zone = np.array([pj.zones[k - 1].unsaturated for k in zone], dtype=bool)
    slope = inputs.slope
    skipped = (slope < pj.slope_min) | (slope > pj.slope_max) | (inputs.zmax <= SKIP_BASE) \
        | (slope >= 90.0)
    # skipped cells still need a valid column (their results are not used)
    z_max = np.where(skipped, np.maximum(inputs.zmax, 1.0) + inputs.zmin, inputs.zmax)
    slope_c = np.where(skipped, 30.0, slope)
    if pj.routing_files is not None and inputs.routing is not None:
        r = inputs.routing
        infil, runoff = route_runoff(inputs.rain, f["ks"], r.order, r.ptr, r.receptor,
                                     r.weight, water_table=inputs.depth,
                                     background=inputs.rizero)
    else:
        infil, runoff = np.minimum(inputs.rain, f["ks"]), None
    capt = pj.capt
    rain = [(float(capt[n]), infil[n]) for n in range(pj.nper)]
    rain.append((float(capt[pj.nper]), 0.0))
    unsat = pj.unsaturated
    kw = dict(slope=np.deg2rad(slope_c), z_max=z_max, water_table=inputs.depth, Ks=f["ks"],
              D0=f["diffusivity"], theta_s=f["theta_sat"], rain=rain, Iz=inputs.rizero,
              base="infinite" if pj.infinite_depth else "finite", flow=pj.flow_direction,
              zmin=float(inputs.zmin))
    if unsat:
        # upward seepage (Iz < 0) where the fringe reaches the surface: TRIGRS solves such a
        # cell as saturated; srivastava-yeh takes none in a Gardner cell, so it is one here
        with np.errstate(divide="ignore"):
            fringe = unsat_zone & (inputs.depth <= 1.0 / np.where(f["alpha"] > 0, f["alpha"],
                                                                    np.inf))
        up = unsat_zone & (inputs.rizero < 0) & ~skipped
        if np.any(up & ~fringe):
            k = int(np.flatnonzero(up & ~fringe)[0])
            raise TrigrsInputError(
                f"{pj.source}: cell {k + 1} (row {inputs.rows[k]}, col {inputs.cols[k]}) has "
                f"upward background seepage (rizero = {inputs.rizero[k]:g} < 0) below an "
                "unsaturated zone: not modelled by method 'srivastava-yeh'")
        gardner = unsat_zone & ~(up & fringe)
        if np.any(up & fringe):
            log.info("%d cell(s) with upward seepage and the fringe at the surface are "
                     "solved as saturated", int(np.sum(up & fringe)))
        kw.update(theta_r=np.where(gardner, f["theta_res"], 0.0),
                  alpha=np.where(gardner, f["alpha"], 0.0))
    try:
        problem = hydro.SlopeProblem(**kw)
    except ParameterError as err:
        raise TrigrsInputError(f"{pj.source}: the project makes no soil column: {err}") from None
    if unsat:
        method = "srivastava-yeh"
        options = {"trigrs_quirks": bool(trigrs_quirks),
                   "background_offset": float(capt[pj.nper]) if pj.background_flux else False,
                   "water_table_rise": bool(pj.water_table_rise)}
    else:
        method, options = "iverson", {"trigrs_quirks": bool(trigrs_quirks)}
    ts = time_steps(pj)
    labels = tuple(float(t) for t in ts.output_times)
    times = tuple(float(np.float32(pj.t)) for _ in labels) if ts.at_t_only else labels
    ufs = isl.unsaturated_fs_applies(unsat_zone, f["alpha"], inputs.depth) if unsat else \
        np.zeros(inputs.ncell, dtype=bool)
    soil = {k: f[k] for k in ("cohesion", "phi", "unit_weight", "theta_sat", "theta_res",
                              "alpha")}
    notes = []
    if unsat and pj.psi0_air_entry:
        notes.append("psi0 = -1/alpha (tr_in lps0 = T) is not modelled: the run uses psi0 = 0")
    if unsat and not pj.analytic_fillable_porosity:
        notes.append("the numerical fillable porosity (tr_in lany = F) is not modelled: the "
                     "run uses the analytic one")
    if ts.at_t_only and any(t != lab for t, lab in zip(times, labels, strict=True)):
        notes.append(f"TRIGRS's one-step {pj.model} driver computes at t = {times[0]:g} s and "
                     f"labels it {labels[0]:g} s; the outputs hold t = {times[0]:g} s")
    for line in notes:  # in summary.json's warnings (the CLI prints them)
        log.info("%s: %s", pj.source, line)
    return TrigrsModel(problem=problem, method=method, options=options, nz=int(pj.nzs),
                       times=times, labels=labels, skipped=skipped, soil=soil,
                       unsaturated_fs=ufs, infiltration=infil, runoff=runoff,
                       notes=tuple(notes), columns=kw)


def factor_of_safety(model: TrigrsModel, inputs: TrigrsInputs, z: np.ndarray,
                     psi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """FS (ncell, nz+1) at the nodes ``z`` with heads ``psi`` and water contents ``theta``
    (module docstring; TRIGRS's choices of chi, gamma and lpge0 per cell)."""
    pj = inputs.project
    s = {k: v[:, None] for k, v in model.soil.items()}
    u = model.unsaturated_fs[:, None]
    chi = np.where(u, isl.suction_stress_factor(psi, theta, s["theta_sat"], s["theta_res"]),
                   1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        gam_u = isl.depth_averaged_unit_weight(
            psi, theta, unit_weight=s["unit_weight"], theta_s=s["theta_sat"],
            alpha=np.where(s["alpha"] > 0, s["alpha"], np.inf), gamma_w=pj.uww)
    gam = np.where(u, gam_u, s["unit_weight"])
    return isl.factor_of_safety(z, psi, slope_deg=inputs.slope[:, None], phi_deg=s["phi"],
                                cohesion=s["cohesion"], unit_weight=gam, gamma_w=pj.uww,
                                chi=chi,
                                ignore_negative_pressure=pj.ignore_negative_pressure & ~u)


def trigrs_water_content(model: TrigrsModel, psi: np.ndarray,
                         theta: np.ndarray) -> np.ndarray:
    """The water content TRIGRS reports (and uses in FS) in its unsaturated cells:
    theta_r + (theta_s - theta_r) exp(alpha1 psi) where psi < 0, alpha1 = alpha cos^2(delta)
    (its Gardner curve in the transformed head; the conserved K/Ks of
    :mod:`hydro.srivastava_yeh` is exp(alpha1 psi / cos(delta))); ``theta`` elsewhere."""
    pb = model.problem
    s = model.soil
    c = np.cos(pb.cells("slope"))
    a1 = (np.where(s["alpha"] > 0, s["alpha"], 0.0) * c * c)[:, None]
    ths, thr = s["theta_sat"][:, None], s["theta_res"][:, None]
    tr = thr + (ths - thr) * np.exp(a1 * np.minimum(psi, 0.0))
    on = model.unsaturated_fs[:, None] & (psi < 0.0)
    return np.where(on, np.minimum(tr, ths), theta)


def solve_time(model: TrigrsModel, inputs, stepper, z: np.ndarray, t: float):
    """Advance ``stepper`` (over the cells of ``model``) to ``t`` and return ``(psi, theta,
    fs, fs_all)`` (ncell, nz+1) there: the profiles with NaN in the skipped cells, and FS in
    every cell. The one computation of an output time, for the whole grid (the serial run) or
    one chunk of it (:mod:`coupling.trigrs_chunks`): every step is per cell, so a chunk gets
    the grid's numbers bit for bit."""
    stepper.advance(max(t, stepper.time))
    p = stepper.pressure_head
    th = stepper.theta
    if model.options.get("trigrs_quirks") and model.method == "srivastava-yeh":
        th = trigrs_water_content(model, p, th)
    f = factor_of_safety(model, inputs, z, p, th)
    keep = ~model.skipped[:, None]
    return (np.where(keep, p, np.nan), np.where(keep, th, np.nan), np.where(keep, f, np.nan),
            f)


def _project_record(pj: TrigrsProject, inputs: TrigrsInputs) -> dict:
    rec = {}
    for fld in dataclasses.fields(pj):
        if fld.name in ("lines", "warnings"):
            continue
        v = getattr(pj, fld.name)
        if fld.name == "zones":
            v = [{k: x for k, x in dataclasses.asdict(z).items()} for z in v]
        rec[fld.name] = _plain(v)
    rec["model"] = pj.model
    rec["warnings"] = list(pj.warnings)
    rec["cells"] = inputs.ncell
    rec["grid"] = {"nrows": inputs.grid.nrows, "ncols": inputs.grid.ncols,
                   "xllcorner": inputs.grid.xll, "yllcorner": inputs.grid.yll,
                   "cellsize": inputs.grid.cellsize}
    rec["zmin_used"] = inputs.zmin
    rec["routing"] = inputs.routing is not None
    rec["routing_note"] = inputs.routing_note
    return rec


def _plain(v):
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def load_project(path: str | Path, *, workdir: str | Path | None = None
                 ) -> tuple[TrigrsProject, TrigrsInputs]:
    """The project and its grids of a tr_in file or of a TOML scene
    (:mod:`coupling.trigrs_scene`, by the ``.toml`` name; ``workdir`` does not apply)."""
    from . import trigrs_scene

    path = Path(path)
    if trigrs_scene.is_scene(path):
        return trigrs_scene.load(path)
    project = read_tr_in(path, workdir=workdir)
    return project, load_inputs(project)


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
    :class:`coupling.rundir.RunDirError`.

    After each output time a checkpoint (``checkpoints/step_NNNNNNNNN.npz``, k = the output
    time, atomic with its SHA-256: :func:`coupling.output.save_checkpoint`) holds the
    stepper's state and the profiles computed so far; ``resume=True`` continues from the
    newest valid one (a project, its grids or ``trigrs_quirks`` that differ from the
    checkpoint's are refused before anything is written) and gives the outputs of a straight
    run, bit for bit.

    ``workers`` (an embedded ``LocalCluster`` of that many worker processes, capped at the
    usable cores) or ``scheduler`` (the address of an existing Dask scheduler) run the cells
    in chunks of ``chunk`` cells (default :data:`coupling.trigrs_chunks.DEFAULT_CHUNK`) on
    ``dask.distributed`` instead (:mod:`coupling.trigrs_chunks`: the same outputs bit for
    bit, memory bounded by the chunk, checkpoints and ``resume`` per chunk); without either
    the run is serial and starts no Dask. ``progress`` then counts chunks
    (``info["unit"] == "chunk"``)."""
    from . import trigrs_chunks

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
    """:func:`run_trigrs` on dask.distributed (:mod:`coupling.trigrs_chunks`)."""
    import contextlib

    from . import sweep, trigrs_chunks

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


def _minimum(model, inputs, fs, z, psi):
    """fs_min, z_fs_min, psi_fs_min (nt, ncell) with TRIGRS's rules."""
    pj = inputs.project
    zz = np.broadcast_to(z, fs.shape)
    fm, zm, pm = isl.minimum_over_depth(np.where(np.isnan(fs), isl.FS_CAP, fs), zz,
                                        np.nan_to_num(psi), skipped=model.skipped[None, :],
                                        base_depth=inputs.zmax[None, :])
    lp = pj.ignore_negative_pressure & ~model.unsaturated_fs
    pm = np.where(lp[None, :] & (pm < 0.0), 0.0, pm)
    return fm, zm, pm


def _results(project, inputs, model, out, fm, done) -> dict:
    """The summary of a run of ``done`` output times whose least FS over depth is ``fm``
    (done, ncell) (None: nothing computed)."""
    times = list(model.times[:done])
    below = [int(np.sum(fm[k] < 1.0)) for k in range(done)] if done else []
    return {
        "command": "trigrs",
        "tr_in": str(project.source),
        "project": _project_record(project, inputs),
        "method": model.method,
        "options": dict(model.options),
        "nodes_per_cell": model.nz + 1,
        "skipped_cells": int(model.skipped.sum()),
        "output_times": times,
        "trigrs_output_times": list(model.labels[:done]),
        "cells_fs_below_1": below,
        "warnings": [*project.warnings, *model.notes],
        "versions": output.versions(),
        "out": str(out),
    }


def _columns_attrs(inputs) -> dict:
    return {"title": f"rainslide trigrs: {inputs.project.title}",
            "source": f"rainslide trigrs {inputs.project.source}"}


def _write(inputs, model, out, psi, theta, fs, z, summary, mins) -> None:
    t = np.asarray(summary["output_times"], dtype=np.float64)
    slope_outputs.write_columns_nc(
        out / slope_outputs.COLUMNS_NC, time=t, depth=z, pressure_head=psi, theta=theta,
        factor_of_safety=fs, row=inputs.rows, col=inputs.cols, grid=inputs.grid,
        attrs=_columns_attrs(inputs))
    _write_maps(inputs, model, out, t, *mins)


def _write_maps(inputs, model, out, t, fm, zm, pm) -> None:
    """maps/ (:func:`coupling.slope_outputs.write_maps`; with routing also the infiltration
    and runoff per rain period), tagged with the slope grid's CRS (its ``.prj``) if it has
    one."""
    slope_outputs.write_maps(out, inputs.grid, inputs.rows, inputs.cols, t, fm, zm, pm,
                             crs=inputs.prj, prj=inputs.prj)
    if model.runoff is not None:
        from .grids import write_asc

        maps = out / slope_outputs.MAPS_DIR
        for n in range(model.infiltration.shape[0]):
            for name, v in (("infiltration", model.infiltration[n]),
                            ("runoff", model.runoff[n])):
                write_asc(maps / f"{name}_{n + 1}.asc", inputs.to_grid(v, f"{name}_{n + 1}"))
                if inputs.prj is not None:
                    slope_outputs.write_prj(maps / f"{name}_{n + 1}.prj", inputs.prj)
