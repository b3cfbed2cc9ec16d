"""From a failure map to a runout map (issue 21): ``rainslide trigrs TR_IN --runout --out DIR``.

One chain in SI units: the TRIGRS hydrology and the infinite-slope factor of safety of every
cell (:func:`coupling.trigrs.run.run_trigrs`, its outputs in ``DIR`` as a plain TRIGRS run's),
then the soil that fails released as particles at its time of failure, which run out on the
terrain under the particle model (:mod:`dem`, a terrain run of :mod:`coupling.run.driver` in
``DIR/particles``), then the runout rasters in the grid's map frame (``DIR/runout``).

Two failure mechanisms (``mechanism``), fed by the same hydrology:

- ``"infinite-slope"``: a cell fails at the first output time with FS < 1 (TRIGRS's time of
  failure); the soil above the depth of its minimum FS, Z_f, is released. The particles'
  base is the failure surface (elevation - Z_f in a failed cell, the ground elsewhere: a cell
  that never fails is part of the base).
- ``"particle"``: the paper's per-particle Mohr-Coulomb law (eqs. 6-7 in SI): particle i of
  weight W = gamma_s d^3 and contact area A = d^2 at vertical depth z_i fails at the first
  output time with W sin(delta) > (W cos(delta) - u A) tan(phi) + c A, u = gamma_w psi(z_i)+
  (the pressure head of its cell's column). Every cell's whole soil (above zmax) is
  particles; those that never fail rest, held, as part of the ground.

The unit bridge (docs/model/runout.md derives it): the particle diameter d [m] is the model's
length unit, g = 1 in the model gives its time unit t0 = sqrt(d / g) [s]; a particle's dry
mass is m0 (the paper's 0.007; only ratios enter the dynamics). A released particle has lost
its cohesion (c_k0 = 0, k2 = 0), keeps its soil's friction angle (dem.friction_angle_deg)
and carries the pore pressure it failed under: a fixed force p0_i = r_u m_i g cos(delta), r_u
= u / (gamma_s Z cos^2 delta) of its cell at failure (:meth:`dem.Simulation.set_pore_pressure`),
so eq. (9) lets it go exactly where the cohesionless infinite slope fails,
(1 - r_u) tan(phi) < tan(delta). Its base friction (eq. 13) is mu_D = (1 - <r_u>) tan(phi)
(the released particles' mean). The pair law of eq. (10) is elastic and the base a spring, so
a heap of particles dissipates its energy only through the viscosity -gamma v of eq. (12):
gamma = M t0 / tau_d for a damping time ``damping_time`` tau_d [s] (default 6 s, about 20
t0 for d = 1 m; None: gamma = 0, a purely Coulomb slide, as eq. 19 assumes). The integrator
is velocity Verlet (energy-conserving; Euler, eq. 14, injects energy into an undamped
contact, dem.stability).

Volumes: each particle carries an equal share of its cell's released bulk soil (thickness x
cell area / the cell's particles), so the runout rasters are bulk thicknesses and the released
volume is the deposit plus what left the grid, to round-off (``summary.json`` runout block).

Time: each failure epoch (an output time at which particles fail) runs ``duration`` seconds of
particle time, epochs back to back (the hours between them, when nothing moves, are not
simulated; ``summary.json`` counts the particles still moving when the next epoch starts).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupling.analysis.figures import runout_chain
from coupling.io import output, rundir
from coupling.io.grids import Grid, read_asc, write_asc, write_geotiff, write_prj
from coupling.run.driver import build, drive
from coupling.scene.files import load_scene
from coupling.terrain import runout as tro
from coupling.terrain.outputs import read_terrain
from coupling.trigrs.inputs import TrigrsInputs
from coupling.trigrs.model import load_project
from coupling.trigrs.run import run_trigrs
from coupling.trigrs.scene import RUNOUT_MECHANISMS, is_scene, runout_table

log = logging.getLogger(__name__)

__all__ = ["MECHANISMS", "RunoutOptions", "Bridge", "FailurePlan", "run_runout",
           "runout_options", "particle_failure", "bridge"]

MECHANISMS = RUNOUT_MECHANISMS
G_SI = 9.80665
"""Standard gravity [m/s^2]: the bridge's g (TRIGRS's unit weights are given with it)."""
PAPER_M0, PAPER_K1 = 0.007, 0.006
"""Simulation 1's particle mass and repulsion k1 (eq. 10): the lattice's stiffness per weight."""


@dataclass(frozen=True)
class RunoutOptions:
    """What the particle part of the chain runs: ``diameter`` d [m] (None: a fifth of the
    cell size, at most 0.8 x the thinnest layer that turns into particles measured normal to
    the slope, so each such cell holds one), ``duration`` [s] of particle time per
    failure epoch, the failure ``mechanism`` (:data:`MECHANISMS`), the DEM step ``dt`` (model
    units), snapshots every ``snapshot_every`` seconds, the viscosity's damping time
    ``damping_time`` [s] (None: no viscosity), the lattice ``seed``."""

    diameter: float | None = None
    duration: float = 30.0
    mechanism: str = "infinite-slope"
    dt: float = 5e-3
    snapshot_every: float = 1.0
    damping_time: float | None = 6.0
    seed: int = 0

    def __post_init__(self):
        if self.mechanism not in MECHANISMS:
            raise ValueError(f"mechanism={self.mechanism!r} is invalid: one of {MECHANISMS}")
        for name in ("duration", "dt", "snapshot_every"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} is invalid: {name} must be a number > 0")
        d = self.diameter
        if d is not None and not (isinstance(d, (int, float)) and math.isfinite(d) and d > 0):
            raise ValueError(f"diameter={d!r} is invalid: diameter must be metres > 0")
        tau = self.damping_time
        if tau is not None and not (isinstance(tau, (int, float)) and tau > 0):
            raise ValueError(f"damping_time={tau!r} is invalid: seconds > 0 (or None: no "
                             "viscosity)")

    def gamma(self, time_scale: float) -> float:
        """The viscosity gamma of eq. (12) in model units: M t0 / tau_d (0 without a
        damping time)."""
        if self.damping_time is None or math.isinf(self.damping_time):
            return 0.0
        return PAPER_M0 * time_scale / float(self.damping_time)


def runout_options(tr_in: str | Path, **given) -> RunoutOptions:
    """The options of a chain on ``tr_in``: :class:`RunoutOptions`' defaults, then a TOML
    scene's ``[runout]`` table (mechanism, diameter, duration, damping_time; SI, 0 s of
    damping time: none), then the ``given`` ones that are not None (the command line's)."""
    fields: dict = runout_table(tr_in) if is_scene(tr_in) else {}
    fields.update({k: v for k, v in given.items() if v is not None})
    if fields.get("damping_time") == 0:
        fields["damping_time"] = None
    return RunoutOptions(**fields)


@dataclass(frozen=True)
class Bridge:
    """SI <-> model units of the particle run: length d [m], time t0 = sqrt(d / g) [s], force
    m0 g (the weight of one particle), and the released soil's friction."""

    diameter: float
    time_scale: float
    tan_phi: float
    mu_d: float
    r_u_mean: float

    @property
    def speed_scale(self) -> float:
        """m/s per model speed unit."""
        return self.diameter / self.time_scale


def bridge(diameter: float, tan_phi: float, r_u_mean: float) -> Bridge:
    """The unit bridge for particles of ``diameter`` [m] whose soil has friction
    ``tan_phi`` and mean pore pressure ratio ``r_u_mean`` at failure (module docstring)."""
    t0 = math.sqrt(diameter / G_SI)
    return Bridge(float(diameter), t0, float(tan_phi), float((1.0 - r_u_mean) * tan_phi),
                  float(r_u_mean))


@dataclass
class FailurePlan:
    """Per cell of the TRIGRS grid (flat, row 0 south as :mod:`coupling.io.grids`): the time
    of failure [s] (NaN: never), the failure depth Z_f [m], the pore pressure ratio r_u at
    it, the slope [rad], tan(phi), c [Pa], gamma_s [N/m^3], the ground and soil base heights."""

    grid: Grid
    t_fail: np.ndarray
    z_fail: np.ndarray
    r_u: np.ndarray
    slope: np.ndarray
    tan_phi: np.ndarray
    cohesion: np.ndarray
    unit_weight: np.ndarray
    elevation: np.ndarray
    zmax: np.ndarray
    uww: float
    crs: str | None


def _per_cell(inputs: TrigrsInputs, values: np.ndarray) -> np.ndarray:
    return inputs.to_grid(np.asarray(values, dtype=float)).values


def _map(out: Path, name: str) -> np.ndarray:
    return read_asc(out / "maps" / f"{name}.asc").values


def failure_plan(out: Path, inputs: TrigrsInputs, times: list[float]) -> FailurePlan:
    """What the hydrology run in ``out`` says of each cell (its maps): time of failure,
    depth and pressure head of the minimum FS at that time."""
    zones = inputs.project.zones
    z = np.asarray(inputs.zone, dtype=int) - 1
    g = lambda f: _per_cell(inputs, np.array([f(zones[k]) for k in z]))  # noqa: E731
    t_fail = _map(out, "time_of_failure")
    t_fail = np.where(t_fail >= 0, t_fail, np.nan)
    z_f = np.full(t_fail.shape, np.nan)
    psi_f = np.full(t_fail.shape, np.nan)
    for k, t in enumerate(times, start=1):
        at = t_fail == t
        z_f[at] = _map(out, f"z_fs_min_{k}")[at]
        psi_f[at] = _map(out, f"psi_fs_min_{k}")[at]
    slope = np.radians(_per_cell(inputs, inputs.slope))
    gam = g(lambda zn: zn.unit_weight)
    with np.errstate(invalid="ignore", divide="ignore"):
        r_u = np.clip(inputs.project.uww * np.maximum(psi_f, 0.0)
                      / (gam * z_f * np.cos(slope) ** 2), 0.0, 1.0)
    return FailurePlan(inputs.grid, t_fail, z_f, r_u, slope,
                       g(lambda zn: math.tan(math.radians(zn.phi))), g(lambda zn: zn.cohesion),
                       gam, _per_cell(inputs, inputs.elevation), _per_cell(inputs, inputs.zmax),
                       float(inputs.project.uww), inputs.prj)


def particle_failure(psi: np.ndarray, slope: np.ndarray, tan_phi,
                     cohesion, unit_weight, uww: float, diameter: float) -> np.ndarray:
    """Eqs. (6)-(7) per particle in SI: True where W sin(d) > (W cos(d) - u A) tan(phi) + c A
    with W = gamma_s d^3, A = d^2, u = gamma_w max(psi, 0), ``psi`` the pressure head at the
    particle's depth (the law sees its depth only through it)."""
    w = np.asarray(unit_weight) * diameter ** 3
    a = diameter ** 2
    u = uww * np.maximum(np.asarray(psi), 0.0)
    resist = np.maximum(w * np.cos(slope) - u * a, 0.0) * np.asarray(tan_phi) \
        + np.asarray(cohesion) * a
    return w * np.sin(slope) > resist


# ------------------------------------------------------------------------------------------
def _released_thickness(plan: FailurePlan, mechanism: str) -> np.ndarray:
    """(ny, nx) vertical thickness of the soil that turns into particles [m] (NaN: none):
    above the failure depth Z_f of a failed cell (infinite-slope), every cell's whole soil
    above zmax (particle)."""
    if mechanism == "infinite-slope":
        return np.where(np.isfinite(plan.t_fail), plan.z_fail, np.nan)
    return np.where(np.isfinite(plan.elevation), plan.zmax, np.nan)


def _choose_diameter(plan: FailurePlan, mechanism: str) -> float:
    """The default d: a fifth of the cell size, at most 0.8 x the thinnest layer that turns
    into particles measured normal to the slope (Z cos(delta): a sphere of that diameter fits
    there; the fifth to spare covers the terrain's local slope, which is not the slope grid's)."""
    thick = _released_thickness(plan, mechanism) * np.cos(plan.slope)
    thin = float(np.nanmin(thick)) if np.isfinite(thick).any() else plan.grid.cellsize
    return float(min(plan.grid.cellsize / 5.0, 0.8 * thin))


def _write_grid(path: Path, values: np.ndarray, grid: Grid, crs: str | None) -> Path:
    write_asc(path, Grid(np.asarray(values, dtype=float), grid.xll, grid.yll, grid.cellsize,
                         None, path.stem), nodata=-9999.0)
    if crs:
        write_prj(path.with_suffix(".prj"), crs)
    return path


def _scene_text(b: Bridge, opts: RunoutOptions, steps: int, snap: int) -> str:
    """The particle run's scene (model units; the bridge's scales say what they are)."""
    k1 = PAPER_K1
    return f"""# written by rainslide trigrs --runout (coupling.trigrs.runout): the particle part
[scene]
mode = "coupled"
name = "runout"
seed = {opts.seed}
length_scale = {b.diameter!r}
time_scale = {b.time_scale!r}
[rain]
a = 0.0
duration = 1.0
[hydro]
nz = 4
L = 1.0
[particles]
kind = "simulation1"
m0 = {PAPER_M0!r}
mass_range = 0.0
[dem]
integrator = "verlet"
dt = {opts.dt!r}
steps = {steps}
g = 1.0
friction_angle_deg = {math.degrees(math.atan(b.tan_phi))!r}
c_k0 = 0.0
k1 = {k1!r}
k2 = 0.0
gamma = {opts.gamma(b.time_scale)!r}
mu_d0 = {b.mu_d!r}
mu_dlow0 = {b.mu_d!r}
water = false
max_kinetic_energy = 1e6
[coupling]
exchange_interval = {max(1, snap)}
[output]
timeseries_every = {max(1, snap // 10)}
snapshot_interval = {snap}
checkpoint_interval = 0
write = ["timeseries", "triggers", "snapshots"]
[terrain]
file = "base.asc"
release = "release.asc"
thickness = "thickness.asc"
scale = {b.diameter!r}
nodata = "hole"
fill_every_cell = true
"""


def _inputs_for_particles(plan: FailurePlan, mechanism: str, d: float, pdir: Path
                          ) -> np.ndarray:
    """Write the particle run's grids into ``pdir`` (base.asc, thickness.asc, release.asc, their
    .prj) and return the (ny, nx) bool mask of cells that get particles."""
    pdir.mkdir(parents=True, exist_ok=True)
    thick = _released_thickness(plan, mechanism)
    with np.errstate(invalid="ignore"):
        cells = np.isfinite(thick) & (thick * np.cos(plan.slope) >= d)
    thick = np.where(cells, thick, np.nan)
    base = np.where(cells, plan.elevation - np.nan_to_num(thick), plan.elevation)
    g = plan.grid
    _write_grid(pdir / "base.asc", base, g, plan.crs)
    _write_grid(pdir / "thickness.asc", np.where(cells, thick, 1.0), g, plan.crs)
    _write_grid(pdir / "release.asc", cells.astype(float), g, plan.crs)
    return cells


def _particle_cells(state, plan: FailurePlan, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Each particle's cell (flat index, row 0 south: the release cell of its foot on the
    surface, the run's hydrology column) and its vertical depth below the ground [m]."""
    tin = state.scene.terrain
    x = np.asarray(state.sim.positions, dtype=float)
    flat = np.asarray(tin.cells)[np.asarray(state.terrain_column)]
    top = tin.field.height(x[:, 0], x[:, 1]) * d + np.nan_to_num(tin.thickness.ravel()[flat]) * d
    return flat, np.maximum(top - x[:, 2] * d, 0.0)


def _release_times(plan: FailurePlan, mechanism: str, flat: np.ndarray, depth: np.ndarray,
                   profiles, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Per particle: the time it fails [s] (NaN: never) and its pore pressure ratio then."""
    if mechanism == "infinite-slope":
        return plan.t_fail.ravel()[flat], plan.r_u.ravel()[flat]
    times, cell_of, node_depth, psi = profiles
    col = cell_of[flat]  # column of columns.nc per particle
    t_rel = np.full(flat.size, np.nan)
    r_u = np.zeros(flat.size)
    sl = plan.slope.ravel()[flat]
    gam = plan.unit_weight.ravel()[flat]
    for k, t in enumerate(times):
        p = np.zeros(flat.size)
        for c in np.unique(col):
            at = col == c
            p[at] = np.interp(depth[at], node_depth[c], psi[k, c])
        fail = particle_failure(p, sl, plan.tan_phi.ravel()[flat],
                                plan.cohesion.ravel()[flat], gam, plan.uww, d)
        new = fail & np.isnan(t_rel)
        t_rel[new] = t
        with np.errstate(invalid="ignore", divide="ignore"):
            r_u[new] = np.clip(plan.uww * np.maximum(p[new], 0.0) * d ** 2
                               / (gam[new] * d ** 3 * np.cos(sl[new])), 0.0, 1.0)
    return t_rel, r_u


def _profiles(out: Path, inputs: TrigrsInputs):
    """columns.nc's pressure head: (times, column per flat cell, node depths, psi)."""
    import xarray as xr

    with xr.open_dataset(out / "columns.nc") as ds:
        times = np.asarray(ds["time"].values, dtype=float)
        rows = np.asarray(ds["row"].values)
        cols = np.asarray(ds["col"].values)
        nd = np.asarray(ds["node_depth"].values, dtype=float)
        psi = np.nan_to_num(np.asarray(ds["pressure_head"].values, dtype=float))
    g = inputs.grid
    cell_of = np.full(g.nrows * g.ncols, 0, dtype=np.int64)
    cell_of[(g.nrows - 1 - rows) * g.ncols + cols] = np.arange(rows.size)
    return times, cell_of, nd, psi


def run_runout(tr_in: str | Path, out_dir: str | Path, options: RunoutOptions | None = None,
               *, overwrite: bool = False, resume: bool = False,
               progress: Callable | None = None,
               particle_progress: Callable[[int, int, dict], None] | None = None,
               trigrs_quirks: bool = True, **trigrs_options) -> dict:
    """The chain of the module docstring; returns ``DIR/summary.json``'s content (the
    hydrology run's, with a ``runout`` block). ``resume`` continues the hydrology from its
    checkpoints and runs the particles again; ``progress`` is the hydrology's (per output
    time), ``particle_progress`` the particle run's (per step, as ``coupling.run_scene``'s);
    ``trigrs_options`` (workers, scheduler, chunk) go to :func:`coupling.trigrs.run.run_trigrs`.
    Without ``options``: :func:`runout_options` (a TOML scene's ``[runout]``)."""
    opts = options or runout_options(tr_in)
    out = rundir.check_out_dir(Path(out_dir), create=not resume)
    t0 = time.perf_counter()
    with rundir.RunDirLock(out, "trigrs --runout", chain=True):
        rundir.prepare(out, overwrite=overwrite, resume=resume)
        summary = run_trigrs(tr_in, out, resume=resume, progress=progress,
                             trigrs_quirks=trigrs_quirks, **trigrs_options)
        if summary.get("status") not in ("done", "completed"):
            return summary
        _, inputs = load_project(tr_in)
        plan = failure_plan(out, inputs, [float(t) for t in summary["output_times"]])
        block: dict = {"mechanism": opts.mechanism,
                       "cells_fs_below_1": int(np.isfinite(plan.t_fail).sum())}
        if block["cells_fs_below_1"] == 0 and opts.mechanism == "infinite-slope":
            block["message"] = "no cell has FS < 1: nothing is released"
            return _finish(out, summary, block, t0)
        block.update(_particles(out, inputs, plan, opts, particle_progress))
        runout_chain(out, plan.elevation, plan.grid)  # DIR/runout.png
        return _finish(out, summary, block, t0)


def _particles(out: Path, inputs: TrigrsInputs, plan: FailurePlan, opts: RunoutOptions,
               progress: Callable[[int, int, dict], None] | None = None) -> dict:
    """Place, release and run the particles (``DIR/particles``), then account for them."""
    d = float(opts.diameter or _choose_diameter(plan, opts.mechanism))
    pdir, idir = out / "particles", out / "particles_input"
    cells = _inputs_for_particles(plan, opts.mechanism, d, idir)
    if not cells.any():
        raise ValueError(f"diameter={d!r} is invalid: no cell has soil {d:g} m deep to "
                         "release (a smaller diameter fills thinner soil)")
    fail_cells = np.isfinite(plan.t_fail) & cells
    use = fail_cells if fail_cells.any() else cells
    ru_mean = float(np.mean(plan.r_u[fail_cells])) if fail_cells.any() else 0.0
    b = bridge(d, float(np.mean(plan.tan_phi[use])), ru_mean)
    snap = max(1, int(round(opts.snapshot_every / b.time_scale / opts.dt)))
    per_epoch = int(math.ceil(opts.duration / b.time_scale / opts.dt / snap)) * snap
    scene_path = idir / "scene.toml"

    def built(steps: int):
        output.atomic_write_bytes(scene_path, _scene_text(b, opts, steps, snap).encode())
        return build(load_scene(str(scene_path)), pdir, overwrite=True, progress=progress)

    # one window of particle time per failure epoch: the infinite slope's epochs are the
    # failed cells' times (the particle law's are known once the particles are placed)
    guess = np.unique(plan.t_fail[cells]).size if opts.mechanism == "infinite-slope" else 1
    state = built(per_epoch * max(1, guess))
    flat, depth = _particle_cells(state, plan, d)
    prof = _profiles(out, inputs) if opts.mechanism == "particle" else None
    t_rel, r_u = _release_times(plan, opts.mechanism, flat, depth, prof, d)
    epochs = np.unique(t_rel[np.isfinite(t_rel)])
    total = per_epoch * max(1, epochs.size)
    if total != per_epoch * max(1, guess):
        state = built(total)
    k = np.searchsorted(epochs, np.nan_to_num(t_rel, nan=np.inf))
    hold = np.where(np.isfinite(t_rel), k * per_epoch, total + 1).astype(np.int64)
    sim = state.sim
    cosd = np.cos(plan.slope.ravel()[flat])
    sim.hold(hold)
    sim.set_pore_pressure(np.nan_to_num(r_u) * np.asarray(sim.masses) * cosd)
    log.info("runout: %d particles of %g m, %d released in %d epoch(s), %d steps",
             sim.n, d, int(np.isfinite(t_rel).sum()), epochs.size, total)
    result = drive(state)
    return _account(out, pdir, plan, b, opts, sim, flat, t_rel, epochs, per_epoch, result,
                    cells)


def _account(out: Path, pdir: Path, plan: FailurePlan, b: Bridge, opts: RunoutOptions, sim,
             flat, t_rel, epochs, per_epoch: int, result, cells) -> dict:
    """The release maps, the runout rasters in SI (DIR/runout), the project-clock index of
    the snapshots and the volume balance: the ``runout`` block of summary.json."""
    released = np.isfinite(t_rel)
    rel_cells = _release_maps(out, plan, flat, t_rel)
    frames = list(tro.snapshot_frames(pdir))
    vb = _bulk_volumes(plan, opts.mechanism, flat)
    epoch_length = per_epoch * opts.dt  # model time units
    grid = tro.CellGrid.of(read_terrain(pdir))
    final = _runout_rasters(out, plan, b, grid, frames, np.where(released, vb, 0.0),
                            float(sim.config.v_d), epochs, per_epoch, opts.dt)
    _project_clock_pvd(out, pdir, b, epochs, per_epoch, opts.dt)
    left = np.asarray(sim.left_domain, dtype=bool)
    inside = grid.cell_of(frames[-1].positions[:, :2]) >= 0
    v_rel = float(vb[released].sum())
    v_dep = float(vb[released & inside & ~left].sum())
    v_left = float(vb[released & (left | ~inside)].sum())
    fs_cells = np.isfinite(plan.t_fail)
    return {
        "diameter_m": b.diameter, "time_scale_s": b.time_scale,
        "friction_angle_deg": math.degrees(math.atan(b.tan_phi)), "mu_D": b.mu_d,
        "pore_pressure_ratio_mean": b.r_u_mean,
        "particles": int(sim.n), "particles_released": int(released.sum()),
        "cells_released": int(rel_cells.sum()),
        "cells_released_equal_fs_below_1": bool(np.array_equal(rel_cells, fs_cells)),
        "cells_fs_below_1_too_thin": int((fs_cells & ~cells).sum()),
        "cells_fs_below_1_not_released": int((fs_cells & ~rel_cells).sum()),
        "epochs_s": [float(e) for e in epochs],
        "seconds_per_epoch": epoch_length * b.time_scale,
        "moving_at_next_epoch": _moving_at_epochs(frames, epochs, epoch_length,
                                                  float(sim.config.v_d)),
        "released_volume_m3": v_rel, "deposit_volume_m3": v_dep,
        "left_domain_volume_m3": v_left,
        "volume_balance_error": abs(v_rel - v_dep - v_left) / v_rel if v_rel > 0 else 0.0,
        "final_thickness_volume_m3": float(np.nansum(final) * plan.grid.cellsize ** 2),
        "resting_volume_m3": float(vb[~released].sum()),
        "particle_run": {"status": result.status, "message": result.message,
                         "dir": str(pdir)},
    }


def _release_maps(out: Path, plan: FailurePlan, flat: np.ndarray, t_rel: np.ndarray
                  ) -> np.ndarray:
    """``DIR/released.asc`` (1: the cell released soil) and ``DIR/release_time.asc`` [s];
    returns the (ny, nx) released mask."""
    g = plan.grid
    released = np.isfinite(t_rel)
    rel = np.zeros(g.nrows * g.ncols, dtype=bool)
    rel[flat[released]] = True
    rel = rel.reshape(g.shape)
    _write_grid(out / "released.asc", rel.astype(float), g, plan.crs)
    rt = np.full(g.nrows * g.ncols, np.nan)
    np.fmin.at(rt, flat[released], t_rel[released])
    _write_grid(out / "release_time.asc", np.where(rel, rt.reshape(g.shape), np.nan), g,
                plan.crs)
    return rel


def _runout_rasters(out: Path, plan: FailurePlan, b: Bridge, grid, frames, volumes,
                    v_min: float, epochs: np.ndarray, per_epoch: int, dt: float
                    ) -> np.ndarray:
    """``DIR/runout/{max_thickness,final_thickness,max_speed,arrival_time}`` in m, m/s and
    s on the project's clock (.asc + .prj, .tif with rasterio); returns the final bulk
    thickness [m]."""
    g = plan.grid
    maps = tro.runout_maps(grid, frames, v_min, volumes)
    to_m = grid.cell_area / g.cellsize ** 2  # the maps: m^3 over model-unit areas
    si = {"max_thickness": maps.max_thickness * to_m,
          "final_thickness": maps.final_thickness * to_m,
          "max_speed": maps.max_speed * b.speed_scale,
          "arrival_time": _project_time(maps.arrival_time, epochs, per_epoch, dt,
                                        b.time_scale)}
    rdir = out / "runout"
    rdir.mkdir(parents=True, exist_ok=True)
    geotiff = tro._has_rasterio()
    for name, v in si.items():
        path = _write_grid(rdir / f"{name}.asc", v, g, plan.crs)
        if geotiff:
            write_geotiff(path.with_suffix(".tif"), Grid(v, g.xll, g.yll, g.cellsize, None,
                                                         name), crs=plan.crs, nodata=-9999.0)
    return si["final_thickness"]


def _project_time(t: np.ndarray, epochs: np.ndarray, per_epoch: int, dt: float, t0: float
                  ) -> np.ndarray:
    """Particle time (model units, epochs of ``per_epoch`` steps of ``dt`` back to back) on
    the project's clock [s]: epoch k's time of failure + t t0 - k per_epoch dt t0 (NaN stays)."""
    t = np.asarray(t, dtype=float)
    k = np.clip(np.floor(np.nan_to_num(t) / (per_epoch * dt)), 0,
                max(epochs.size - 1, 0)).astype(int)
    start = epochs[k] if epochs.size else np.zeros_like(t)
    return np.where(np.isfinite(t), start + t * t0 - k * per_epoch * dt * t0, np.nan)


def _moving_at_epochs(frames, epochs: np.ndarray, epoch_length: float, v_d: float
                      ) -> list[int]:
    """The particles still moving (|v| > v_d) when each later epoch starts."""
    out = []
    for e in range(1, epochs.size):
        fr = [f for f in frames if abs(f.time - e * epoch_length) < 1e-6 * epoch_length]
        if fr:
            out.append(int(np.sum(np.linalg.norm(fr[0].velocities, axis=1) > v_d)))
    return out


def _project_clock_pvd(out: Path, pdir: Path, b: Bridge, epochs: np.ndarray,
                       per_epoch: int, dt: float) -> Path:
    """``DIR/runout_particles.pvd``: the particle run's map-frame snapshots
    (``DIR/particles/snapshots_map``, x, y, z in metres) on the project's clock in seconds
    (:func:`_project_time`), so ParaView's time is TRIGRS's; point data stay in the particle
    model's units (speeds x d / t0 for m/s)."""
    entries = output.read_pvd(pdir / "particles_map.pvd")
    times = _project_time(np.array([t for t, _ in entries]), epochs, per_epoch, dt,
                          b.time_scale)
    path = out / "runout_particles.pvd"
    output.write_pvd(path, [(float(t), f"particles/{f}") for t, (_, f) in zip(
        times, entries, strict=True)])
    return path


def _bulk_volumes(plan: FailurePlan, mechanism: str, flat: np.ndarray) -> np.ndarray:
    """(N,) the bulk soil volume each particle stands for [m^3]: its cell's layer that turns
    into particles (thickness x cell area, :func:`_released_thickness`) shared evenly by the
    cell's particles, so the particles of a cell carry its soil exactly (pore space included;
    the runout rasters are bulk thicknesses)."""
    thick = np.nan_to_num(_released_thickness(plan, mechanism).ravel())
    count = np.bincount(flat, minlength=thick.size)
    return thick[flat] * plan.grid.cellsize ** 2 / count[flat]


def _finish(out: Path, summary: dict, block: dict, t0: float) -> dict:
    summary = {**summary, "runout": block, "wall_time": time.perf_counter() - t0}
    output.write_summary(out / "summary.json", summary)
    return summary
