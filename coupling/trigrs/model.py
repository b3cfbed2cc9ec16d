"""A TRIGRS project as rainslide solves it: the per-cell problem built from the project
(:func:`build_problem`, :class:`TrigrsModel`), one output time computed for any set of
cells (:func:`solve_time`: the serial run's and a chunk's), its factor of safety, minima,
maps and summary fields. Shared by :mod:`coupling.trigrs.run` (the serial run) and
:mod:`coupling.trigrs.chunks` (chunks on dask).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from coupling.io import output, rundir
from coupling.io.grids import write_asc
from coupling.slope import infinite_slope as isl
from coupling.slope import outputs as slope_outputs
from coupling.trigrs import scene as trigrs_scene
from coupling.trigrs.inputs import (
    TrigrsInputError,
    TrigrsInputs,
    TrigrsProject,
    load_inputs,
    read_tr_in,
    time_steps,
)

log = logging.getLogger(__name__)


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


_ZONE_FIELDS = ("cohesion", "phi", "unit_weight", "diffusivity", "ks", "theta_sat",
                "theta_res", "alpha")


def build_problem(inputs: TrigrsInputs, *, trigrs_quirks: bool = True) -> TrigrsModel:
    """The :class:`hydro.SlopeProblem` and the run settings of a loaded project (module
    docstring). Raises :class:`TrigrsInputError` naming the tr_in file where the values make
    no column (e.g. rain periods that do not increase)."""
    pj = inputs.project
    f = {k: _zone_field(pj, inputs.zone, k) for k in _ZONE_FIELDS}
    unsat_zone = np.array([pj.zones[k - 1].unsaturated for k in inputs.zone], dtype=bool)
    unsat = pj.unsaturated
    skipped = _skipped_cells(inputs)
    infil, runoff = _infiltration(inputs, f["ks"])
    kw = _column_kw(inputs, f, skipped, infil)
    if unsat:
        kw.update(_unsaturated_kw(inputs, f, unsat_zone, skipped))
    problem = _slope_problem(pj, kw)
    method, options = _method(pj, trigrs_quirks)
    ts = time_steps(pj)
    labels = tuple(float(t) for t in ts.output_times)
    times = tuple(float(np.float32(pj.t)) for _ in labels) if ts.at_t_only else labels
    ufs = isl.unsaturated_fs_applies(unsat_zone, f["alpha"], inputs.depth) if unsat else \
        np.zeros(inputs.ncell, dtype=bool)
    soil = {k: f[k] for k in ("cohesion", "phi", "unit_weight", "theta_sat", "theta_res",
                              "alpha")}
    notes = _notes(pj, trigrs_quirks, ts.at_t_only, times, labels)
    return TrigrsModel(problem=problem, method=method, options=options, nz=int(pj.nzs),
                       times=times, labels=labels, skipped=skipped, soil=soil,
                       unsaturated_fs=ufs, infiltration=infil, runoff=runoff,
                       notes=tuple(notes), columns=kw)


def _skipped_cells(inputs: TrigrsInputs) -> np.ndarray:
    """The cells TRIGRS skips: slope outside [slope_min, slope_max] or >= 90 degrees, or
    zmax <= :data:`SKIP_BASE`."""
    pj, slope = inputs.project, inputs.slope
    return (slope < pj.slope_min) | (slope > pj.slope_max) | (inputs.zmax <= SKIP_BASE) \
        | (slope >= 90.0)


def _infiltration(inputs: TrigrsInputs, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """What enters each cell per rain period and the runoff: routed
    (:func:`hydro.routing.route_runoff`) with the routing lists, else I = min(rain, Ks) and
    no runoff."""
    from hydro.routing import route_runoff

    if inputs.project.routing_files is not None and inputs.routing is not None:
        r = inputs.routing
        return route_runoff(inputs.rain, ks, r.order, r.ptr, r.receptor, r.weight,
                            water_table=inputs.depth, background=inputs.rizero)
    return np.minimum(inputs.rain, ks), None


def _column_kw(inputs: TrigrsInputs, f: dict, skipped: np.ndarray, infil: np.ndarray) -> dict:
    """The saturated :class:`hydro.SlopeProblem` arguments: the rain periods (capt_n, I_n) and
    the dry period from capt_{nper+1}; skipped cells get a valid column (30 degrees, z_max at
    least 1 m below zmin) whose results are not used."""
    pj = inputs.project
    z_max = np.where(skipped, np.maximum(inputs.zmax, 1.0) + inputs.zmin, inputs.zmax)
    slope_c = np.where(skipped, 30.0, inputs.slope)
    capt = pj.capt
    rain = [(float(capt[n]), infil[n]) for n in range(pj.nper)]
    rain.append((float(capt[pj.nper]), 0.0))
    return dict(slope=np.deg2rad(slope_c), z_max=z_max, water_table=inputs.depth, Ks=f["ks"],
                D0=f["diffusivity"], theta_s=f["theta_sat"], rain=rain, Iz=inputs.rizero,
                base="infinite" if pj.infinite_depth else "finite", flow=pj.flow_direction,
                zmin=float(inputs.zmin))


def _unsaturated_kw(inputs: TrigrsInputs, f: dict, unsat_zone: np.ndarray,
                    skipped: np.ndarray) -> dict:
    """theta_r and alpha of the Gardner cells (0 elsewhere). Upward seepage (Iz < 0) where the
    fringe 1/alpha reaches the surface: TRIGRS solves such a cell as saturated; srivastava-yeh
    takes none in a Gardner cell, so it is one here; below the fringe it is refused."""
    pj = inputs.project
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
    return dict(theta_r=np.where(gardner, f["theta_res"], 0.0),
                alpha=np.where(gardner, f["alpha"], 0.0))


def _slope_problem(pj: TrigrsProject, kw: dict):
    """:class:`hydro.SlopeProblem` of ``kw``; its :class:`hydro.errors.ParameterError` is a
    :class:`TrigrsInputError` naming the tr_in file."""
    import hydro
    from hydro.errors import ParameterError

    try:
        return hydro.SlopeProblem(**kw)
    except ParameterError as err:
        raise TrigrsInputError(f"{pj.source}: the project makes no soil column: {err}") from None


def _method(pj: TrigrsProject, trigrs_quirks: bool) -> tuple[str, dict]:
    """The hydrology method and its options (module docstring): "srivastava-yeh" with an
    unsaturated zone (background offset from bkgrof, water-table rise from llus, with
    ``trigrs_quirks`` the fillable porosity from lany, run_time = t, run_steps = nts), else
    "iverson"."""
    if not pj.unsaturated:
        return "iverson", {"trigrs_quirks": bool(trigrs_quirks)}
    options = {"trigrs_quirks": bool(trigrs_quirks),
               "background_offset": float(pj.capt[pj.nper]) if pj.background_flux else False,
               "water_table_rise": bool(pj.water_table_rise)}
    if trigrs_quirks:
        options.update(fillable_porosity="analytic" if pj.analytic_fillable_porosity
                       else "numeric", run_time=float(np.float32(pj.t)),
                       run_steps=int(time_steps(pj).nts))
    return "srivastava-yeh", options


def _notes(pj: TrigrsProject, trigrs_quirks: bool, at_t_only: bool, times: tuple,
           labels: tuple) -> list[str]:
    """The TRIGRS switches not modelled as TRIGRS has them, each logged (summary.json's
    warnings; the CLI prints them)."""
    unsat = pj.unsaturated
    notes = []
    if unsat and pj.psi0_air_entry:
        notes.append("psi0 = -1/alpha (tr_in lps0 = T) is not modelled: the run uses psi0 = 0")
    if unsat and not pj.analytic_fillable_porosity and not trigrs_quirks:
        notes.append("the numerical fillable porosity (tr_in lany = F) is TRIGRS's "
                     "approximation: the exact run (--exact) uses the analytic one")
    if at_t_only and any(t != lab for t, lab in zip(times, labels, strict=True)):
        notes.append(f"TRIGRS's one-step {pj.model} driver computes at t = {times[0]:g} s and "
                     f"labels it {labels[0]:g} s; the outputs hold t = {times[0]:g} s")
    for line in notes:
        log.info("%s: %s", pj.source, line)
    return notes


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


def solve_time(model: TrigrsModel, inputs, stepper, z: np.ndarray, t: float):
    """Advance ``stepper`` (over the cells of ``model``) to ``t`` and return ``(psi, theta,
    fs, fs_all)`` (ncell, nz+1) there: the profiles with NaN in the skipped cells, and FS in
    every cell. The one computation of an output time, for the whole grid (the serial run) or
    one chunk of it (:mod:`coupling.trigrs.chunks`): every step is per cell, so a chunk gets
    the grid's numbers bit for bit."""
    stepper.advance(max(t, stepper.time))
    p = stepper.pressure_head
    th = stepper.theta  # TRIGRS's theta under trigrs_quirks (hydro.srivastava_yeh)
    f = factor_of_safety(model, inputs, z, p, th)
    keep = ~model.skipped[:, None]
    return (np.where(keep, p, np.nan), np.where(keep, th, np.nan), np.where(keep, f, np.nan),
            f)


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


def _write_maps(inputs, model, out, t, fm, zm, pm) -> None:
    """maps/ (:func:`coupling.slope.outputs.write_maps`; with routing also the infiltration
    and runoff per rain period), tagged with the slope grid's CRS (its ``.prj``) if it has
    one."""
    slope_outputs.write_maps(out, inputs.grid, inputs.rows, inputs.cols, t, fm, zm, pm,
                             crs=inputs.prj, prj=inputs.prj)
    if model.runoff is not None:

        maps = out / slope_outputs.MAPS_DIR
        for n in range(model.infiltration.shape[0]):
            for name, v in (("infiltration", model.infiltration[n]),
                            ("runoff", model.runoff[n])):
                write_asc(maps / f"{name}_{n + 1}.asc", inputs.to_grid(v, f"{name}_{n + 1}"))
                if inputs.prj is not None:
                    slope_outputs.write_prj(maps / f"{name}_{n + 1}.prj", inputs.prj)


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
    (:mod:`coupling.trigrs.scene`, by the ``.toml`` name; ``workdir`` does not apply)."""

    path = Path(path)
    if trigrs_scene.is_scene(path):
        return trigrs_scene.load(path)
    project = read_tr_in(path, workdir=workdir)
    return project, load_inputs(project)


def _write_summary(out: Path, summary: dict) -> None:
    """Write summary.json; where it cannot be written a "done" run is "failed"."""
    try:
        output.write_summary(out / "summary.json", summary)
    except OSError as err:
        log.error("cannot write summary.json: %s", rundir.describe_os_error(err, out))
        if summary["status"] == "done":
            summary["status"] = "failed"
            summary["message"] = rundir.describe_os_error(err, out)
