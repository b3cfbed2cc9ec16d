"""Run a scene into a run directory: coupled, first-trigger or hydrology-only.

The coupled loop advances the particles between *events* that fall on fixed step multiples:
exchange (every ``coupling.exchange_interval`` steps and at every column frame: eq. (8)
gathered per particle at this node t_k, the hydrology advanced to the next node t_{k+1} at once
(it does not depend on the particles), ``sim.set_water_content(theta(t_k), rate)`` with the
rate towards theta(t_{k+1}), which the DEM interpolates per step), a time-series row
(``output.timeseries_every``), a column frame (``output.columns_every``), a snapshot
(``output.snapshot_interval``) and a checkpoint (``output.checkpoint_interval``). Particle
arrays are copied to NumPy only at those events.

A checkpoint holds the DEM state, the hydrology state and the output counters; a resumed run
truncates the time series to the checkpoint and continues, so its files and its final state
equal the uninterrupted run's bit for bit. SIGINT (Ctrl-C) is turned into a stop at the next
event with a checkpoint (status ``"interrupted"``); a non-finite state or a mean kinetic energy
above ``dem.max_kinetic_energy`` stops the run (status ``"diverged"``) without overwriting the
last good checkpoint.

The run directory is locked for the life of the run, ``overwrite`` removes only the files a run
writes, and a full or read-only disk stops the run with status ``"failed"`` and a one-line
reason (``coupling.io.rundir``); ``--resume`` then continues from the newest checkpoint that
passes its checksum. A hydrology that cannot be advanced (``hydro.method = "richards"`` whose
sub-step does not converge even at ``hydro.dt_min``) stops the run the same way: status
``"failed"``, a one-line message naming the time and the column, no checkpoint written for
the failed state (the newest one stays the last good one) and no water content handed to the
particles past the last converged state; ``--resume`` may change the richards solver controls
(``hydro.iteration``, ``hydro.max_iter``, ``hydro.dt_min``) to get past it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coupling.io import output, rundir
from coupling.io.rundir import RunDirError
from coupling.run import balance as water_balance
from coupling.run import columns_nc, safety
from coupling.run import events as ev
from coupling.run.errors import Diverged, HydrologyFailed
from coupling.run.exchange import ParticleMap, column_theta, hydrology, k_field
from coupling.run.result import RunResult
from coupling.scene.keys import PARTICLE_BYTES
from coupling.scene.machine import available_memory
from coupling.scene.resolver import Scene
from coupling.terrain.outputs import runout_from_run, write_terrain
from hydro import StepFailed, Stepper

log = logging.getLogger(__name__)

__all__ = ["Diverged", "Run", "RunDirError", "build", "drive", "run", "static_failure"]






#: solver controls of the richards backend that ``--resume`` may change (to get past a
#: failed sub-step; the run is then not bit-identical to a straight run of either setting)
RESUMABLE_HYDRO_KEYS = ("iteration", "max_iter", "dt_min")


class _QuietFileHandler(logging.FileHandler):
    """A log file that stays silent when the disk is full (the run reports that itself).

    With ``hold`` it keeps the records in memory (the file not even opened) until
    :meth:`write_held`: a ``--resume`` writes nothing into the run directory before the
    checkpoint has been checked against the scene; a refused one leaves no trace."""

    def __init__(self, path: Path, hold: bool = False):
        super().__init__(path, mode="a", delay=True)
        self.held: list[logging.LogRecord] | None = [] if hold else None

    def emit(self, record: logging.LogRecord) -> None:
        if self.held is not None:
            self.held.append(record)
        else:
            super().emit(record)

    def write_held(self) -> None:
        held, self.held = self.held, None
        for record in held or ():
            super().emit(record)

    def _open(self):
        stream = super()._open()
        rundir.note_written(Path(self.baseFilename))
        return stream

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 - logging's name
        pass


@contextlib.contextmanager
def _log_to(path: Path, hold: bool = False):
    handler = _QuietFileHandler(path, hold=hold)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.setLevel(logging.INFO)
    root = logging.getLogger()
    old = root.level
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.INFO)
    root.addHandler(handler)
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        root.setLevel(old)
        handler.close()


class _SigintFlag:
    """SIGINT sets a flag the loop checks at every event; a second SIGINT raises at once."""

    def __init__(self):
        self.set = False
        self._old = None

    def __enter__(self):
        try:
            self._old = signal.signal(signal.SIGINT, self._handler)
        except ValueError:  # not the main thread
            self._old = None
        return self

    def _handler(self, signum, frame):
        if self.set:
            raise KeyboardInterrupt
        self.set = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def _shield_sigint() -> Callable[[], None] | None:
    """Ignore SIGINT from now on (a run that has been interrupted is closing: its checkpoint
    and summary are written whatever else arrives); returns the undo, None off the main
    thread."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        return None
    return lambda: signal.signal(signal.SIGINT, old)


# ------------------------------------------------------------------------------------------
class Run:
    """One run of a scene into ``out_dir`` (see the module docstring)."""

    def __init__(self, scene: Scene, out_dir: Path, *, resume: bool = False,
                 overwrite: bool = False,
                 progress: Callable[[int, int, dict], None] | None = None,
                 events: Sequence[ev.Event] = ()):
        self.scene = scene
        self.user_events = list(events)  # called after the mode's own, at their multiples
        self.out = Path(out_dir)
        self.overwrite = overwrite
        self.resume = resume
        self.progress = progress
        self.res = scene.resolved
        self.total = scene.steps
        self.dt = scene.dt
        self.cfg = scene.sections  # typed, frozen (coupling.scene.sections)
        self.write = set(self.cfg.output.write or ())
        self.status = "running"
        self.message = ""
        self.step = 0
        self.wall_before = 0.0
        self.snapshots: list[int] = []
        self.sim = None
        self.hyd: Stepper | None = None
        self.ts: output.TimeSeries | None = None
        self.rec: output.ColumnsRecorder | None = None
        self.obs: dict | None = None  # the last observation of the particles
        self.radii = self.masses = np.zeros(0)  # the particles' (set when they are built)
        self.hydro_wall = 0.0  # seconds spent advancing the hydrology (this process)
        self.exchanges = 0
        self.first_trigger_time: float | None = None
        self.fs_watch = None  # the first FS < 1 per column, at every node (coupling.run.safety)
        self.warnings: list[str] = []  # one line each, in the summary (the CLI prints them)
        tol = scene.extra.get("hydro_tolerance")
        if tol is not None and tol.get("warning"):  # hydro.rtol / hydro.atol not reached
            self.warnings.append(f"hydro tolerance not reached: {tol['warning']}")
        # theta has no upper bound without [soil]: watched until it passes 1 (warned once)
        self.unbounded = not getattr(scene.problem, "bounded", True)
        # the particles and their columns (set when they are built: build())
        self.built = False
        self.positions0 = np.zeros((0, 3))
        self.n = 0
        self.nxy = scene.ncol_xy
        self.k: np.ndarray | None = None  # k(x, y) of eq. 8 per column
        self.pmap: ParticleMap | None = None
        self.terrain_column: np.ndarray | None = None
        self.terrain_depth: np.ndarray | None = None
        # the exchange: theta(t_k) handed to the particles, the look-ahead, a per-step cache
        self.theta_p: np.ndarray | None = None
        self._ahead: tuple | None = None
        self._theta_cache: tuple | None = None
        # the per-column factor of safety: particle means, slopes, what a checkpoint held
        self._fs_args: tuple | None = None
        self._fs_slope: np.ndarray | None = None
        self._fs_held: dict[str, np.ndarray] = {}
        # the run directory: the checkpoint a resume continues, the log, the clock
        self._checkpoint_found: tuple | None = None
        self.resumed_from: dict | None = None
        self._log: Any = None
        self._t0 = 0.0
        self._unshield: Callable[[], None] | None = None
        self.wall = 0.0
        # the summary's outcome of the particles
        self.triggered_fraction = 0.0
        self.final_mean_velocity: list[float] | None = None
        self.left_count = 0

    # --------------------------------------------------------------------------------------
    def execute(self) -> RunResult:
        """Run to the end (or interruption / divergence / a failed write); returns the summary
        dict. Raises :class:`RunDirError` when the run directory cannot be used as asked."""
        rundir.check_out_dir(self.out, create=not self.resume)
        with rundir.RunDirLock(self.out, "run"):
            if self.resume:
                try:
                    self._checkpoint_found = output.latest_valid_checkpoint(self.out)
                except output.CheckpointError as err:
                    raise RunDirError(f"out={str(self.out)!r} is invalid for --resume: "
                                      f"{err}") from err
                self._check_resume_scene()  # before anything is written
            rundir.prepare(self.out, overwrite=self.overwrite, resume=self.resume)
            reserve = rundir.SpaceReserve(self.out)
            reserve.take()
            try:
                return self._execute_locked(reserve)
            finally:
                reserve.release()

    def _execute_locked(self, reserve: rundir.SpaceReserve) -> dict:
        with _log_to(self.out / "run.log", hold=self.resume) as self._log:
            log.info("%s scene %r (%s) into %s", "resuming" if self.resume else "starting",
                     self.scene.name, self.scene.mode, self.out)
            t0 = time.perf_counter()
            self._t0 = t0
            self._unshield = None
            try:
                try:
                    if self.scene.mode == "hydro":
                        self._run_hydro()
                    elif self.scene.mode == "first_trigger":
                        self._run_first_trigger()
                    else:
                        self._run_coupled()
                except OSError as err:
                    reserve.release()  # room for summary.json and the log lines below
                    self.status = "failed"
                    self.message = (f"{rundir.describe_os_error(err, self.out)}; the run "
                                    f"stopped at step {self.step}. Free space (or fix the "
                                    f"permissions), then {self._how_to_continue()}")
                except KeyboardInterrupt:  # outside the loop, or a Ctrl-C while closing
                    self._closing()
                    self.status = "interrupted"
                    self.message = f"interrupted at step {self.step}; {self._how_to_continue()}"
                finally:
                    self.wall = self.wall_before + time.perf_counter() - t0
                summary = self._summary()
                try:
                    output.write_summary(self.out / "summary.json", summary)
                except OSError as err:
                    log.error("cannot write summary.json: %s",
                              rundir.describe_os_error(err, self.out))
                log.info("%s at step %d (t=%g): %s", self.status, self.step,
                         self.step * self.dt, self.message)
                return RunResult(summary)
            finally:
                if self._unshield is not None:
                    self._unshield()

    def _warn(self, line: str) -> None:
        log.warning("%s", line)
        self.warnings.append(line)

    def _check_water_bound(self, step: int) -> None:
        """Warn once when theta passes 1 in a scene without [soil] (nothing bounds it then:
        a storm in mm/h read as model units gives theta of 45)."""
        top = float(np.max(self.hyd.theta))
        if top > 1.0:
            self.unbounded = False  # once
            self._warn(f"theta reached {top:.6g} > 1 at t={step * self.dt:g} and nothing "
                       "bounds it: the scene has no [soil] section; set soil.theta_s (the "
                       "saturated water content, e.g. 0.45) to cap it, or check the rain's "
                       "units (model units, not mm/h)")

    def _closing(self) -> None:
        """An interrupted run closes: further Ctrl-C are ignored until its summary is out."""
        if self._unshield is None:
            self._unshield = _shield_sigint()

    def _how_to_continue(self) -> str:
        """The advice of a run that stopped early: --resume where a valid checkpoint is on
        disk, else a fresh run (nothing to resume from)."""
        ck = output.list_checkpoints(self.out) if self.scene.mode != "first_trigger" else []
        if ck:
            return "continue with --resume (the last good checkpoint is kept)"
        return ("run it again with --overwrite (no checkpoint was written, so there is "
                "nothing to resume from)")

    # --------------------------------------------------------------------------------------
    def _build_hydrology(self, ncol: int, t_end: float) -> Stepper:
        """The scene's columns; ``t_end`` is the last time the run advances them to."""
        h = {**self.res["hydro"], **self.scene.hydro_resolution}  # (chosen by a tolerance)
        self.k = k_field(ncol, h["k_sigma"], self.scene.seed)
        return hydrology(self.scene.problem, self.k, h, self.scene.noise, t_end=t_end)

    def _columns_recorder(self, ncol: int, nz1: int):
        ce = self.cfg.output.columns_every
        if "columns" not in self.write or ce <= 0:
            return None
        # the column record with the water balance of every frame (coupling.run.balance)
        return water_balance.BalanceColumnsRecorder(self.out, ce, self.total, ncol, nz1,
                                                    self.dt, self.hyd, resume=self.resume,
                                                    at_end=self.scene.mode == "hydro")

    def _finish_columns(self, rec, hyd: Stepper, xy: np.ndarray) -> None:
        if rec is None:
            return
        last = int(rec.frame_steps[rec.count(self.step) - 1])
        extra = {}
        if self.sim is not None:
            t, theta = rec.frames(last)
            extra = self._factor_of_safety(t, theta, hyd.z)
        arrays = rec.arrays(last, hyd.z, xy, self.k, extra=extra)
        rec.write(self.out, arrays)
        columns_nc.write_columns_nc(self.out, arrays, self.scene,
                                    balance_variables=water_balance.variables(hyd))
        rec.close(delete=self.status == "completed")

    def _column_particles(self, ncol: int) -> tuple[np.ndarray, np.ndarray]:
        """Each column's mean particle mass and cohesion variation rn1 (coupling.run.safety)."""

        col = self.pmap.col
        mass = safety.column_means(self.masses, col, ncol)
        rn1 = safety.column_means(np.asarray(self.sim.state()["rn1"], dtype=float), col, ncol)
        return mass, rn1

    def _start_failure_watch(self, ncol: int) -> None:
        """Watch the first FS < 1 of each column at every node, where the column record is
        written (its ``t_fs_below_1`` and ``z_fs_min``)."""

        if self.rec is None or self.sim is None:
            return
        self.fs_watch = safety.FirstFailure(ncol)
        self._fs_args = self._column_particles(ncol)
        self._fs_slope = None
        if self.scene.terrain is not None:  # each column (release cell) at its own slope
            xy = self.scene.terrain.cell_centres()
            n_z = np.clip(self.sim.config.terrain.normal(xy[:, 0], xy[:, 1])[:, 2], -1.0, 1.0)
            self._fs_slope = np.radians(np.minimum(np.degrees(np.arccos(n_z)), 89.999))
        held = self._fs_held  # a resumed run: what its checkpoint had seen
        if "fs_t_fail" in held and held["fs_t_fail"].shape == (ncol,):
            self.fs_watch.t[:], self.fs_watch.z[:] = held["fs_t_fail"], held["fs_z_fail"]

    def _watch_failure(self, step: int) -> None:
        """FS of the columns that have not failed yet (none left: nothing to compute)."""

        cols = self.fs_watch.pending()
        if cols.size == 0:
            return
        mass, rn1 = self._fs_args
        slope = None if self._fs_slope is None else self._fs_slope[cols]
        fs = safety.factor_of_safety(column_theta(self.hyd)[cols], self.hyd.z, self.sim.config,
                                     mass[cols], rn1[cols], slope=slope)
        self.fs_watch.update(step * self.dt, fs, self.hyd.z, cols)

    def _factor_of_safety(self, t: np.ndarray, theta: np.ndarray,
                          z: np.ndarray) -> dict[str, np.ndarray]:
        """FS(z, t) per column (coupling.run.safety) with the column's mean particle mass and
        cohesion variation at the frames, and the first time each column drops below 1 (at
        any node, :class:`coupling.run.safety.FirstFailure`)."""

        ncol = theta.shape[1]
        mass, rn1 = self._column_particles(ncol)
        cfg = self.sim.config
        if self.scene.terrain is None:
            fs = safety.factor_of_safety(theta, z, cfg, mass, rn1)
        else:  # a terrain: each column (release cell) at its own local slope
            xy = self.scene.terrain.cell_centres()
            n_z = np.clip(cfg.terrain.normal(xy[:, 0], xy[:, 1])[:, 2], -1.0, 1.0)
            slope = np.degrees(np.arccos(n_z))
            fs = np.empty_like(np.asarray(theta, dtype=float))
            for i in range(ncol):
                c_i = cfg.replace(slope_deg=float(min(slope[i], 89.999)))
                fs[:, i:i + 1] = safety.factor_of_safety(theta[:, i:i + 1], z, c_i,
                                                         mass[i:i + 1], rn1[i:i + 1])
        t_fail, z_fail = safety.first_below_one(fs, t, z)
        if self.fs_watch is not None:
            t_fail, z_fail = self.fs_watch.t.copy(), self.fs_watch.z.copy()
        return {"fs": fs, "t_fs_below_1": t_fail, "z_fs_min": z_fail}

    # --------------------------------------------------------------------------------------
    def _build_particles(self):
        import dem
        import dem.initial
        import dem.runtime

        sc = self.cfg.scene
        dem.runtime.init(sc.arch, threads=sc.threads or None)
        p = dict(self.res["particles"])
        kind = p.pop("kind")
        nx, ny, nz = p.pop("nx"), p.pop("ny"), p.pop("nz")
        kwargs = {k: v for k, v in p.items() if v is not None}
        if self.scene.terrain is not None:
            pos, radii, masses = self._terrain_particles(self.scene.terrain, kwargs)
        else:
            pos, radii, masses = getattr(dem.initial, kind)(nx, ny, nz, seed=self.scene.seed,
                                                            **kwargs)
        d = self.cfg.dem
        self.sim = dem.Simulation(pos, radii, masses, self.scene.dem_config,
                                  integrator=d.integrator, dt=d.dt, seed=self.scene.seed,
                                  arch=sc.arch)
        if self.scene.terrain is not None:  # eq. 8's depth is the hydrology map's
            self.sim.set_depth(self.terrain_depth)
        self.positions0 = np.asarray(pos, dtype=float).copy()
        self.radii = np.asarray(self.sim.radii, dtype=float)
        self.masses = np.asarray(self.sim.masses, dtype=float)
        self.n = self.positions0.shape[0]
        self.nxy = (nx, ny) if self.scene.terrain is None else (self.scene.terrain.ncol, 1)

    # --------------------------------------------------------------------------------------
    # a terrain ([terrain], issue 14)
    # --------------------------------------------------------------------------------------
    def _terrain_particles(self, tin, kwargs: dict):
        """The soil layer of the release area on the scene's lattice
        (``dem.initial.on_terrain``); keeps each particle's hydrology column (its release
        cell) and depth below the local soil surface for the map of eq. (8)."""
        import dem.initial

        avail = available_memory()
        cap = {} if avail is None else {"max_particles": max(1, int(avail // PARTICLE_BYTES))}
        pos, radii, masses, _column, _depth = dem.initial.on_terrain(
            tin.field, np.nan_to_num(tin.thickness, nan=0.0), tin.release,
            seed=self.scene.seed, fill_every_cell=tin.fill_every_cell, **kwargs, **cap)
        # the column of eq. (2) and the depth of eqs. (2), (8): the release cell under the
        # particle and the depth below the top of its grain column, both along the local
        # normal (on a planar DEM the plane frame's; TerrainInput.columns_and_depth)
        spacing = float(kwargs.get("spacing", 1.0))
        self.terrain_column, self.terrain_depth = tin.columns_and_depth(pos, radii, spacing)
        log.info("terrain: %d particles in %d release cells", len(radii), tin.ncol)
        return pos, radii, masses

    def _left_domain(self) -> np.ndarray | None:
        """(N,) bool: particles that left the terrain's domain (None on the plane)."""
        if self.scene.terrain is None or self.sim is None:
            return None
        return np.asarray(self.sim.left_domain).astype(bool)

    def _write_terrain(self) -> None:
        """terrain.vtu / terrain.npz / terrain_map.vtu (+ terrain.prj) beside particles.pvd
        (coupling.terrain.outputs)."""
        if self.scene.terrain is None:
            return

        tin = self.scene.terrain
        write_terrain(self.out, tin.field, tin.scale, tin.grid.xll, tin.grid.yll, tin.crs)

    def _finish_runout(self) -> None:
        """The runout maps (runout/*, point data of terrain.vtu and terrain_map.vtu) and the
        map-frame snapshots (particles_map.pvd) from the snapshots."""
        if self.scene.terrain is None or not self.snapshots:
            return

        runout_from_run(self.out, v_min=float(self.sim.config.v_d))

    def _map(self, hyd: Stepper) -> ParticleMap:
        if self.scene.terrain is not None:  # one column per release cell, depth from z_b + h
            return ParticleMap.on_columns(self.terrain_column, self.terrain_depth,
                                          self.scene.terrain.cell_centres(), hyd.z, hyd.power)
        depth0 = np.asarray(self.sim.depth, dtype=float)
        return ParticleMap(self.positions0[:, :2], depth0, self.nxy[0], self.nxy[1], hyd.z,
                           hyd.power)

    def _node_every(self) -> list[int]:
        """Intervals of the hydrology nodes: every exchange and every columns frame."""
        ce = self.cfg.output.columns_every
        cols = "columns" in self.write and ce > 0
        return [self.cfg.coupling.exchange_interval] + ([ce] if cols else [])

    def _next_node(self, step: int) -> int:
        """The hydrology node after ``step`` (not capped at the run's end: a run extended with
        ``--steps`` then continues with the same interpolation as an uninterrupted one)."""
        return min(ev.next_multiple(step, e) for e in self._node_every())

    def _last_node_time(self) -> float:
        """The last time the hydrology is advanced to: the look-ahead past the end."""
        return self._next_node(self.total) * self.dt

    def _hyd_at(self, hyd: Stepper, step: int) -> None:
        """Advance the hydrology to ``step``; it must not be ahead of it already."""
        t = step * self.dt
        if hyd.time > t * (1 + 1e-12) + 1e-12:
            raise RuntimeError(f"hydrology at t={hyd.time!r} is ahead of step {step}")
        self._advance_hydrology(t)

    # --------------------------------------------------------------------------------------
    # the run as its events see it (coupling.run.context.RunContext)
    # --------------------------------------------------------------------------------------
    def advance_hydrology(self, step: int) -> None:
        """Advance the columns to ``step`` (never backwards)."""
        self._hyd_at(self.hyd, step)

    def watch_water(self, step: int) -> None:
        """Warn once when theta passes 1 in a scene that does not bound it."""
        if self.unbounded:
            self._check_water_bound(step)

    def record_columns(self, step: int, always: bool = False) -> None:
        """Record a frame of the columns where one is due (what the particles read, eq. 8)."""
        if self.rec is not None and (always or self.rec.due(step)):
            self.rec.record(step, column_theta(self.hyd))

    def watch_failure(self, step: int) -> None:
        """The per-column factor of safety at the columns that have not failed yet."""
        if self.fs_watch is not None:
            self._watch_failure(step)

    def exchange(self, step: int) -> None:
        """Eq. (8) at this node (:meth:`_exchange`)."""
        self._exchange(self.hyd, self.pmap, step)

    def checkpoint(self, step: int) -> None:
        """A checkpoint at ``step`` (the time series and triggers flushed first)."""
        self.step = step
        self._checkpoint(self.hyd, self.ts)

    def _advance_hydrology(self, t: float) -> None:
        t0 = time.perf_counter()
        try:
            self.hyd.advance(t)
        except StepFailed as err:
            raise HydrologyFailed(self._convergence_failure(err)) from err
        finally:
            self.hydro_wall += time.perf_counter() - t0

    def _convergence_failure(self, err: StepFailed) -> str:
        """The one-line message of a richards sub-step that failed at hydro.dt_min."""
        nx, ny = self.scene.ncol_xy
        c = err.column
        where = (f"column {c} (cell ix={c // ny}, iy={c % ny} of {nx} x {ny})"
                 if self.hyd.noisy else "the unforced column (every column is k times it)")
        return (f"the hydrology (richards) did not converge at t={err.time:.10g} in {where}: "
                f"a sub-step failed after max_iter={self.cfg.hydro.max_iter} iterations even "
                f"when cut "
                f"to hydro.dt_min; the water content stays at its last converged state, the "
                f"last good checkpoint is kept ({self._newest_checkpoint()}). Continue with "
                "--resume and --set hydro.max_iter=..., hydro.dt_min=... or "
                "hydro.iteration=picard")

    def _newest_checkpoint(self) -> str:
        found = output.list_checkpoints(self.out)
        return f"checkpoints/{found[-1].name}" if found else "none was written yet"

    def _exchange(self, hyd: Stepper, pmap: ParticleMap, step: int) -> None:
        """Hand the DEM theta(t_k) and the rate towards theta(t_{k+1}) (eq. 8 per particle).

        The hydrology does not depend on the particles, so at the node t_k the columns are
        advanced to the next node t_{k+1} at once; the DEM interpolates theta linearly in time
        per step inside its step kernel. The next exchange starts from the same theta(t_{k+1})
        (the columns are already there), so theta(t) is continuous and piecewise linear.
        """
        self._hyd_at(hyd, step)
        ahead = self._ahead  # theta(t_k) gathered by the last look-ahead
        if ahead is not None and ahead[0] == step and ahead[1] is hyd:
            self.theta_p = ahead[2]
        else:  # (same function of the same columns: the same bits)
            self.theta_p = pmap.theta_of(hyd)
        nxt = self._next_node(step)
        self._advance_hydrology(nxt * self.dt)
        self.exchanges += 1
        theta_next = pmap.theta_of(hyd)
        if not np.all(np.isfinite(theta_next)):  # never hand the particles a NaN
            raise HydrologyFailed(f"the hydrology ({hyd.method}) produced a non-finite water "
                                  f"content at t={nxt * self.dt:.10g}; the last good "
                                  f"checkpoint is kept ({self._newest_checkpoint()})")
        self._ahead = (nxt, hyd, theta_next)
        self._theta_cache = None
        rate = (theta_next - self.theta_p) / ((nxt - step) * self.dt)
        self.sim.set_water_content(self.theta_p, rate, until=nxt - step)

    def theta_now(self) -> np.ndarray:
        """Per-particle theta the DEM uses at its current step (interpolated), cached per
        step."""
        cached = self._theta_cache
        if cached is None or cached[0] != self.sim.steps:
            self._theta_cache = (self.sim.steps, np.asarray(self.sim.theta, dtype=float))
        return self._theta_cache[1]

    def mu_d(self, mobile: np.ndarray) -> float:
        """Mean eq. (13) friction coefficient over the mobile particles (NaN if none).

        mu_D(theta) with the mean mu_d0, mu_dlow0 (the Section 3 Gaussian variations have
        zero mean).
        """
        if not mobile.any():
            return math.nan
        from dem import forces

        return float(np.mean(forces.mu_dynamic(self.theta_now()[mobile], self.sim.config)))

    def observe(self, step: int, positions: bool = False) -> dict:
        """Copy the particle state once and check it (raises Diverged).

        Velocities and mobility are copied at every observation; positions only when a
        snapshot or checkpoint needs them (non-finite positions follow non-finite
        velocities within a step, so the velocity check catches an explosion first).
        """
        sim = self.sim
        vel = np.asarray(sim.velocities, dtype=float)
        pos = np.asarray(sim.positions, dtype=float) if positions else None
        mobile = np.asarray(sim.mobile).astype(bool)
        v_in, m_in = vel, self.masses
        left = self._left_domain()
        if left is not None:  # a particle that left the domain counts no more
            mobile = mobile & ~left
            v_in, m_in = vel[~left], self.masses[~left]
        ke = 0.5 * m_in * np.einsum("ij,ij->i", v_in, v_in)
        mean_ke = float(ke.mean()) if ke.size else 0.0
        bound = self.cfg.dem.max_kinetic_energy
        t = step * self.dt
        if not (np.all(np.isfinite(vel)) and (pos is None or np.all(np.isfinite(pos)))):
            raise Diverged(f"diverged at step {step} (t={t:g}): non-finite particle "
                           "positions or velocities")
        if mean_ke > bound:
            raise Diverged(f"diverged at step {step} (t={t:g}): mean kinetic energy "
                           f"{mean_ke:.6g} exceeds dem.max_kinetic_energy={bound:g}")
        self.obs = {"pos": pos, "vel": vel, "mobile": mobile, "mean_ke": mean_ke,
                    "mean_v": v_in.mean(axis=0) if len(v_in) else np.zeros(3),
                    "n_mobile": int(mobile.sum()),
                    "n_left": None if left is None else int(left.sum())}
        return self.obs

    def snapshot(self, step: int) -> None:
        """A VTU snapshot of the particles (the last observation's) and the ``.pvd`` index."""
        obs = self.obs
        name = output.snapshot_name(step)
        (self.out / "snapshots").mkdir(exist_ok=True)
        data = output.snapshot_point_data(obs["vel"], obs["mobile"], self.theta_now(),
                                          self.radii,
                                          self.masses, np.asarray(self.sim.trigger_times))
        left = self._left_domain()
        if left is not None:
            data["left_domain"] = left.astype(np.int32)
        output.write_vtu(self.out / "snapshots" / name, obs["pos"], data)
        if step not in self.snapshots:
            self.snapshots.append(step)
        self._write_pvd()

    def _write_pvd(self) -> None:
        entries = [(s * self.dt, f"snapshots/{output.snapshot_name(s)}") for s in self.snapshots]
        output.write_pvd(self.out / "particles.pvd", entries)

    def _meta(self) -> dict:
        return {"step": self.step, "snapshots": self.snapshots, "wall_time":
                self.wall_before + time.perf_counter() - self._t0,
                "first_trigger_time": self.first_trigger_time,
                "exchanges": self.exchanges, "hydro_wall_time": self.hydro_wall,
                "scene": output._json_safe(self._scene_key())}

    def _scene_key(self) -> dict:
        """The resolved scene without the step count (a resume may extend the run)."""
        import copy

        r = copy.deepcopy(self.res)
        if "dem" in r:
            r["dem"].pop("steps", None)
        r["hydro"].pop("t_end", None)
        if "hydro_resolution" in self.scene.extra:  # chosen by hydro.rtol / hydro.atol for
            r["hydro"].update(self.scene.extra["hydro_resolution"])  # this end: must match
        for k in RESUMABLE_HYDRO_KEYS:  # richards' solver controls may change on --resume
            r["hydro"].pop(k, None)
        return r

    def _checkpoint(self, hyd: Stepper, ts: output.TimeSeries | None) -> None:
        if ts is not None:
            ts.flush()
        if self.sim is not None and "triggers" in self.write:
            self._write_triggers()
        dem_state = self.sim.state() if self.sim is not None else None
        arrays = {"theta_p": self.theta_p} if self.sim is not None else {}
        if self.fs_watch is not None:
            arrays |= {"fs_t_fail": self.fs_watch.t, "fs_z_fail": self.fs_watch.z}
        output.save_checkpoint(self.out, self.step, dem_state, hyd.state(), self._meta(),
                               keep=self.cfg.output.keep_checkpoints, arrays=arrays)

    def _write_triggers(self) -> None:
        output.write_triggers(self.out / "triggers.csv", np.asarray(self.sim.trigger_times),
                              self.positions0, self.radii, self.masses)

    def _check_resume_scene(self) -> None:
        """Refuse a resume whose scene differs from the checkpoint's (only the step count may
        change) or whose checkpoint lies past the end: before any file is touched."""
        path, (_dem, _hyd, meta), _skipped = self._checkpoint_found
        if meta.get("scene") != output._json_safe(self._scene_key()):
            raise RunDirError(f"scene={self.scene.source!r} is invalid for --resume: it differs "
                              f"from the scene of the run in {str(self.out)!r} (only the step "
                              "count may change)")
        if int(meta["step"]) > self.total:
            raise RunDirError(f"steps={self.total} is invalid for --resume: the checkpoint is "
                              f"at step {int(meta['step'])}")

    def _load_checkpoint(self, hyd: Stepper) -> None:
        """Load the checkpoint found into the built particles and columns (their shapes are
        checked: a checkpoint that does not fit is refused naming it) and the run's counters.
        Writes nothing; :meth:`_restore_outputs` then cuts the outputs back to its step."""
        path, (dem_state, hyd_state, meta), skipped = self._checkpoint_found
        self._check_resume_scene()
        try:
            if self.sim is not None and dem_state is not None:
                # the DEM state holds theta(t_k), its rate and t_k; the hydrology is at t_{k+1}
                self.sim.load_state(dem_state)
            hyd.load_state(hyd_state)
        except (ValueError, KeyError, TypeError) as err:
            raise RunDirError(f"out={str(self.out)!r} is invalid for --resume: checkpoint "
                              f"{path.name} does not fit this scene ({err})") from None
        self.resumed_from = {"checkpoint": path.name, "skipped": skipped}
        self.step = int(meta["step"])
        self.wall_before = float(meta["wall_time"])
        self.first_trigger_time = meta.get("first_trigger_time")
        self.exchanges = int(meta.get("exchanges", 0))  # the run's count, all segments
        self.hydro_wall = float(meta.get("hydro_wall_time", 0.0))
        sn = self.cfg.output.snapshot_interval
        self.snapshots = [s for s in meta["snapshots"]
                          if s <= self.step and sn and (s % sn == 0 or s == self.total)]
        if self.sim is not None and dem_state is not None:
            self.theta_p = np.asarray(meta["arrays"]["theta_p"], dtype=float)
            self._fs_held = {k: np.asarray(meta["arrays"][k], dtype=float)
                             for k in ("fs_t_fail", "fs_z_fail") if k in meta["arrays"]}
        log.info("resumed from %s (step %d)%s", path.name, self.step,
                 f"; skipped {len(skipped)} newer, invalid: " + "; ".join(skipped)
                 if skipped else "")
        self._log.write_held()  # the checkpoint fits: the run directory may be written now

    def _restore_outputs(self, ts: output.TimeSeries | None) -> None:
        if ts is not None:
            ts.truncate_after(self.step, self.cfg.output.timeseries_every, self.total)
        self._prune_snapshots()

    def _prune_snapshots(self) -> None:
        d = self.out / "snapshots"
        if not d.is_dir():
            return
        keep = {output.snapshot_name(s) for s in self.snapshots}
        for f in d.glob("particles_*.vtu"):
            if f.name not in keep:
                f.unlink()
        self._write_pvd()

    def report(self, step: int, info: dict) -> None:
        """Progress (counts only) to the caller's ``progress``."""
        if self.obs is not None and self.obs.get("n_left") is not None and "n_mobile" in info:
            info = {**info, "n_left": self.obs["n_left"]}
        if self.progress is not None:
            self.progress(step, self.total, info)

    # --------------------------------------------------------------------------------------
    # the one loop
    # --------------------------------------------------------------------------------------
    def _drive(self, stops: list[int], events: list[ev.Event],
               advance: Callable[[int, int], None]) -> None:
        """Call the due events at each stop, then advance to the next stop (the multiples of
        ``stops`` and the last step), until the end or a terminal event. Raises ``Diverged``
        (an event's check) and ``KeyboardInterrupt`` (Ctrl-C, seen at the next stop; a second
        one at once). A resumed run does not repeat the events of its checkpoint's step."""
        step = self.step
        fresh = not self.resume
        with _SigintFlag() as sig:
            while True:
                if fresh or step != self.step:
                    self.step = step
                    last = step >= self.total
                    stop = False
                    for e in events:
                        if e.due(step, last):
                            stop = bool(e(self, step)) and e.terminal or stop
                    if stop:
                        return
                fresh = False
                self.step = step
                if step >= self.total:
                    return
                if sig.set:
                    raise KeyboardInterrupt
                every = stops + [e.every for e in self.user_events]
                nxt = min([ev.next_multiple(step, e) for e in every if e > 0] + [self.total])
                advance(step, nxt)
                step = nxt

    def _drive_to_outcome(self, stops: list[int], events: list[ev.Event],
                          advance: Callable[[int, int], None], unit: str) -> None:
        """Drive the mode's events (then the user's) and turn how the loop ended into the
        run's status and message: the one mapping of outcomes (completed: a last checkpoint;
        diverged: outputs flushed, no checkpoint of the bad state; the hydrology failed: the
        same; Ctrl-C: a checkpoint at the step reached)."""
        try:
            self._drive(stops, events + self.user_events, advance)
            self.status, self.message = "completed", f"completed {self.step} {unit}"
            self._checkpoint(self.hyd, self.ts)
        except Diverged as err:
            self.status, self.message = "diverged", str(err)
            self._flush_outputs()
        except HydrologyFailed as err:
            self.status, self.message = "failed", str(err)
            log.error("%s", err)
            self._flush_outputs()
        except KeyboardInterrupt:
            self._closing()
            if self.sim is not None:  # a second Ctrl-C may land inside sim.step: its counter
                self.step = int(self.sim.steps)
            self.status = "interrupted"
            self._checkpoint(self.hyd, self.ts)
            self.message = f"interrupted at step {self.step}; {self._how_to_continue()}"

    def _flush_outputs(self) -> None:
        """The time series and the triggers as far as the run went."""
        if self.ts is not None:
            self.ts.flush()
        if self.sim is not None and "triggers" in self.write:
            self._write_triggers()

    def _open_outputs(self, ncol: int) -> None:
        self.ts = output.TimeSeries(self.out / "timeseries.csv") if "timeseries" in self.write \
            else None
        self.rec = self._columns_recorder(ncol, self.hyd.z.size)
        if self.resume:
            self._restore_outputs(self.ts)
        else:
            output.write_summary(self.out / "summary.json", self._summary())

    # --------------------------------------------------------------------------------------
    def build(self) -> Run:
        """Build the run's pieces from the scene: the particles (``sim``), the columns
        (``hyd``) and the map between them (``pmap``); writes nothing. :meth:`execute` builds
        what is not built yet; :func:`build` / :func:`drive` split the two for a caller who
        looks at (or changes) the state in between."""
        if self.built:
            return self
        if self.scene.mode == "hydro":
            nx, ny = self.scene.ncol_xy
            self.hyd = self._build_hydrology(nx * ny, self.total * self.dt)
        else:
            self._build_particles()
            self.hyd = self._build_hydrology(self.nxy[0] * self.nxy[1], self._last_node_time())
            self.pmap = self._map(self.hyd)
        self.built = True
        return self

    def _run_coupled(self) -> None:
        self.build()
        o = self.cfg.output
        E = self.cfg.coupling.exchange_interval
        TS, SN, CK = o.timeseries_every, o.snapshot_interval, o.checkpoint_interval
        if self.resume:  # everything checked before the first file is written
            self._load_checkpoint(self.hyd)
        self._write_terrain()
        self._open_outputs(self.nxy[0] * self.nxy[1])
        self._start_failure_watch(self.nxy[0] * self.nxy[1])
        snap = ev.Snapshot(SN, at_end=True) if "snapshots" in self.write and SN else None
        ckpt = ev.Checkpoint(CK, at_start=True)
        events = [ev.Node(intervals=self._node_every()),
                  ev.Observe(TS, at_end=True, positions_for=[e for e in (snap, ckpt) if e]),
                  ev.TimeSeriesRow(TS, at_end=True) if self.ts is not None else None,
                  snap, ckpt]
        stops = [E, TS, CK] + [x for x in (SN, o.columns_every) if x > 0]
        try:
            self._drive_to_outcome(stops, [e for e in events if e is not None],
                                   lambda step, nxt: self.sim.step(nxt - step), "steps")
        finally:
            self._finish_columns(self.rec, self.hyd, self.pmap.centres)
            self._finalise_sim_summary()
            self._finish_runout()

    def _finalise_sim_summary(self) -> None:
        tt = np.asarray(self.sim.trigger_times, dtype=float)
        fin = np.isfinite(tt)
        self.first_trigger_time = float(tt[fin].min()) if fin.any() else None
        self.triggered_fraction = float(fin.mean())
        obs = self.obs
        if obs is None:  # e.g. a resume of a finished run: no event ran in this process
            with contextlib.suppress(Diverged):
                obs = self.observe(self.step)
        self.final_mean_velocity = (None if obs is None else
                                    [float(x) for x in obs["mean_v"]])
        left = self._left_domain()
        if left is not None:
            self.left_count = int(left.sum())
            log.info("%d of %d particles left the domain", self.left_count, left.size)

    # --------------------------------------------------------------------------------------
    def _run_hydro(self) -> None:
        nx, ny = self.scene.ncol_xy
        o = self.cfg.output
        chunk = o.columns_every if o.columns_every > 0 else max(1, self.total // 100)
        CK = o.checkpoint_interval
        self.build()
        cx = np.arange(nx) + 0.5
        cy = np.arange(ny) + 0.5
        xy = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
        self.write.discard("timeseries")
        if self.resume:
            self._load_checkpoint(self.hyd)
        self._open_outputs(nx * ny)
        events = [ev.Columns(self.rec.every, at_end=True) if self.rec is not None else None,
                  ev.FiniteWater(1), ev.Checkpoint(CK, at_start=True), ev.Progress(1)]
        try:
            self._drive_to_outcome([chunk, CK], [e for e in events if e is not None],
                                   lambda step, nxt: self._advance_hydrology(nxt * self.dt),
                                   "hydro steps")
        finally:
            self._finish_columns(self.rec, self.hyd, xy)
        self.triggered_fraction = 0.0
        self.final_mean_velocity = None
        self.n = 0

    # --------------------------------------------------------------------------------------
    def _run_first_trigger(self) -> None:
        """Triggering time of the resting configuration (Figs. 19-20): stops at the first
        trigger.

        The DEM runs exactly as in the coupled run (same exchanges, theta interpolated in time
        per step, eq. (9) checked every step by the step kernel against F_s + C' of eqs. 7-8)
        until the exchange interval in which the first particle triggers; before that every
        particle rests at its initial position, so the steps are cheap (resting particles
        reuse their pair-force sums) and the first trigger time and set are the coupled run's
        by construction (the DEM stamps the check's step for Euler, the step after it for
        Heun / Verlet, which decide mobility at t + dt). No outputs beyond the time series
        (one row per exchange), triggers and columns are written.
        """
        self.build()
        self.resume = False  # nothing to resume: a first-trigger run keeps no checkpoints
        self._log.write_held()
        self._open_outputs(self.nxy[0] * self.nxy[1])
        self._start_failure_watch(self.nxy[0] * self.nxy[1])
        self.theta_p = np.zeros(self.n)
        trig = ev.FirstTrigger(1, failing=np.zeros(self.n, dtype=bool),
                               trigger_times=np.full(self.n, np.inf))
        events = [ev.Node(intervals=self._node_every()), trig, ev.TriggerRow(1, trigger=trig)]
        interrupted = False
        failed = None
        try:
            self._drive(self._node_every(), events + self.user_events,
                        lambda step, nxt: self.sim.step(nxt - step))
        except KeyboardInterrupt:
            self._closing()
            interrupted = True
        except HydrologyFailed as err:
            failed = err
        self.first_trigger_time = trig.time
        tt = np.where(trig.failing, trig.trigger_times, np.inf)
        n_fail = int(trig.failing.sum())
        if self.first_trigger_time is not None:
            self.status = "completed"
            self.message = (f"first trigger at t={self.first_trigger_time:g} (found in the "
                            f"interval ending at step {self.step}): {n_fail} "
                            "particle(s) fail eq. (9)")
        elif interrupted:
            self.status = "interrupted"
            self.message = f"interrupted at step {self.step}; {self._how_to_continue()}"
        else:
            self.status = "completed"
            self.message = f"no particle triggers within {self.total} steps"
        if failed is not None and self.first_trigger_time is None:
            self.status, self.message = "failed", str(failed)
            log.error("%s", failed)
        if self.ts is not None:
            self.ts.flush()
        if "triggers" in self.write:
            output.write_triggers(self.out / "triggers.csv", tt, self.positions0, self.radii,
                                  self.masses)
        self.triggered_fraction = float(trig.failing.mean())
        self.final_mean_velocity = [0.0, 0.0, 0.0]
        self._finish_columns(self.rec, self.hyd, self.pmap.centres)

    # --------------------------------------------------------------------------------------
    def _summary(self) -> dict:
        dem_config = None
        cfg = self.sim.config if self.sim is not None else self.scene.dem_config
        if cfg is not None:
            import dataclasses

            # the simulation's config: container size inferred from the particles included
            dem_config = output._json_safe(cfg.to_dict() if getattr(cfg, "terrain", None)
                                           is not None else dataclasses.asdict(cfg))
        return {
            "scene": self.res,
            "versions": output.versions(),
            "first_trigger_time": self.first_trigger_time,
            "triggered_fraction": self.triggered_fraction,
            "final_mean_velocity": self.final_mean_velocity,
            "steps": self.step,
            "time": self.step * self.dt,
            "wall_time": self.wall,
            "hydro_wall_time": self.hydro_wall,
            "exchanges": self.exchanges,
            "n_particles": self.n,
            "status": self.status,
            "message": self.message,
            "dem_config": dem_config,
            "mode": self.scene.mode,
            "resumed_from": self.resumed_from,
            "warnings": self.warnings,
            # the threads path's calls with all threads or one, as measured (dem.workers)
            "dem_workers": (self.sim.workers.summary() if self.sim is not None
                            and hasattr(self.sim, "workers") else None),
            "water_balance": water_balance.summary(self.hyd),
            # hydro.rtol / hydro.atol: the resolution chosen, its estimate and cost
            **({"hydro_tolerance": self.scene.extra["hydro_tolerance"]}
               if "hydro_tolerance" in self.scene.extra else {}),
            **({"left_domain": self.left_count}
               if self.scene.terrain is not None else {}),
        }


def static_failure(wet_masses: np.ndarray, pair_forces: np.ndarray, gvec: np.ndarray,
                   threshold: np.ndarray, config) -> np.ndarray:
    """Eq. (9) for particles at rest: True where |F_i,xy| >= F_s,i + C' (or v_d <= 0).

    F_i = M_i g + sum_j F_ij (eqs. 9-11); only its in-plane (x, y) part loads the
    Mohr-Coulomb criterion of eqs. (6)-(7), as in the DEM.
    """
    if not config.triggering or config.v_d <= 0:
        # without triggering (or with |v| < v_d impossible) the DEM moves every particle
        return np.ones(wet_masses.shape, dtype=bool)
    fx = wet_masses * gvec[0] + pair_forces[:, 0]
    fy = wet_masses * gvec[1] + pair_forces[:, 1]
    return ~(np.sqrt(fx * fx + fy * fy) < threshold)


def build(scene: Scene, out_dir: Path | str, *, resume: bool = False, overwrite: bool = False,
          progress: Callable[[int, int, dict], None] | None = None) -> Run:
    """The state of a run of ``scene`` into ``out_dir``: the particles, the columns and their
    map built (:meth:`Run.build`), no file touched yet; :func:`drive` runs it. The state is the
    run's :class:`coupling.run.context.RunContext` (``state.sim``, ``state.hyd``, ...).
    ``drive(build(scene, out))`` gives the outputs of :func:`run`, bit for bit (which builds
    inside the run directory's lock, so its refusals come before any building and run.log
    holds the building's log lines)."""
    return Run(scene, Path(out_dir), resume=resume, overwrite=overwrite,
               progress=progress).build()


def drive(state: Run, events: Sequence[ev.Event] = ()) -> RunResult:
    """Run a built state (:func:`build`) to its end with the user's ``events`` (as
    :func:`run`'s) and return its :class:`coupling.run.result.RunResult`. Raises
    :class:`RunDirError` when the run directory cannot be used as asked."""
    state.user_events = list(events)
    return state.execute()


def run(scene: Scene, out_dir: Path | str, *, resume: bool = False, overwrite: bool = False,
        progress: Callable[[int, int, dict], None] | None = None,
        events: Sequence[ev.Event] = ()) -> RunResult:
    """Run ``scene`` into ``out_dir`` and return its :class:`coupling.run.result.RunResult`
    (the dict of ``summary.json``, its fields as attributes).

    ``progress(step, total, info)`` is called at every observation (each
    ``output.timeseries_every`` steps) with counts only: ``info["n_mobile"]`` (and
    ``info["mean_ke"]`` in a coupled run); the particle arrays are ``Run.sim``'s. Raises
    :class:`RunDirError` when ``out_dir`` cannot be used as asked; the run's own outcome is the
    summary's ``status``: ``"completed"``, ``"diverged"``, ``"interrupted"`` or ``"failed"``
    (an output could not be written) with its ``message``. Exposed as ``coupling.run_scene``.

    ``events``: the user's own :class:`coupling.run.events.Event` objects, each called as
    ``event(ctx, step)`` with the run's :class:`coupling.run.context.RunContext` at its
    multiples (``every``, ``at_start``, ``at_end``), after the mode's events; a terminal one
    that returns True ends the run (status ``"completed"``). They change no result of the run.
    """
    return Run(scene, Path(out_dir), resume=resume, overwrite=overwrite,
               progress=progress, events=events).execute()
