"""What a run does at fixed step multiples: small event objects for the one run loop.

In the manner of ``solve_ivp``'s events, each event says when it is due and what it does; a
*terminal* event ends the run when it returns True. :func:`coupling.run.driver.Run._drive` is the
only
loop: at every step where it stops it calls the due events in order, then advances to the next
stop. Which events a run has depends on its mode (``coupling.run.driver``):

=================  ==========================================================================
coupled            Node (exchange + columns frame), Observe, TimeSeriesRow, Snapshot, Checkpoint
first_trigger      Node, FirstTrigger (terminal), TriggerRow
hydro              Columns, FiniteWater, Checkpoint, Progress
=================  ==========================================================================

An event reads and writes the run's state (``run.sim``, ``run.hyd``, ``run.ts``, ``run.rec``,
``run.obs``): the events are the run's steps spelled out one by one, not independent objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coupling.run.errors import Diverged
from coupling.run.exchange import column_theta


def next_multiple(step: int, every: int) -> int:
    """The first multiple of ``every`` after ``step``."""
    return (step // every + 1) * every


@dataclass
class Event:
    """Due at the multiples of ``every`` (> 0), at step 0 (``at_start``), at the run's last
    step (``at_end``); ``terminal`` events may stop the run."""

    every: int = 0
    at_start: bool = False
    at_end: bool = False
    terminal: bool = False

    def due(self, step: int, last: bool) -> bool:
        return bool((self.every > 0 and step % self.every == 0) or (self.at_start and step == 0)
                    or (self.at_end and last))

    def __call__(self, run, step: int) -> bool | None:  # pragma: no cover - abstract
        raise NotImplementedError


# ------------------------------------------------------------------------------------------
# coupled and first-trigger runs
# ------------------------------------------------------------------------------------------
@dataclass
class Node(Event):
    """A hydrology node (every exchange interval and every columns frame): the columns frame
    is recorded at the node, then theta(t_k) and its rate towards the next node go to the DEM
    (eq. 8, :meth:`coupling.run.driver.Run._exchange`)."""

    intervals: list[int] = field(default_factory=list)

    def due(self, step: int, last: bool) -> bool:
        return any(step % e == 0 for e in self.intervals)

    def __call__(self, run, step: int) -> None:
        run._hyd_at(run.hyd, step)
        if run.unbounded:
            run._check_water_bound(step)
        if run.rec is not None and run.rec.due(step):
            run.rec.record(step, column_theta(run.hyd))  # what the particles read (eq. 8)
        if run.fs_watch is not None:
            run._watch_failure(step)
        run._exchange(run.hyd, run.pmap, step)


@dataclass
class Observe(Event):
    """Copy the particle state and check it (raises ``Diverged``) at its own multiples, at the
    end and where an event of ``positions_for`` (snapshot, checkpoint) needs the state with its
    positions; report progress (counts only)."""

    positions_for: list[Event] = field(default_factory=list)

    def _positions(self, step: int, last: bool) -> bool:
        return last or any(e.due(step, last) for e in self.positions_for)

    def due(self, step: int, last: bool) -> bool:
        return super().due(step, last) or self._positions(step, last)

    def __call__(self, run, step: int) -> None:
        run.obs = run._observe(step, positions=self._positions(step, step >= run.total))
        run._report(step, {"n_mobile": run.obs["n_mobile"], "mean_ke": run.obs["mean_ke"]})


@dataclass
class TimeSeriesRow(Event):
    """One row of ``timeseries.csv``: mean kinetic energy, mean velocity, mobile count, mean
    theta and mean mu_D of the mobile particles, then the eq. (18) terms of the mobile
    particles (``coupling.io.output.SLIDING_COLUMNS``)."""

    def __call__(self, run, step: int) -> None:
        obs = run.obs
        run.ts.add(step, step * run.dt, obs["mean_ke"], obs["mean_v"], obs["n_mobile"],
                   float(np.mean(run._theta_now())), run._mu_d(obs["mobile"]),
                   self.sliding(run, obs))

    @staticmethod
    def sliding(run, obs: dict):
        """The eq. (18) terms of the mobile particles as the DEM applies them
        (:func:`dem.effective.applied_terms`: <v_x>, wet mass, share on the base, mu_D there)."""
        from dem import effective

        pos = obs["pos"] if obs["pos"] is not None else np.asarray(run.sim.positions)
        return effective.applied_terms(pos, obs["vel"], run.radii, run.masses,
                                       run._theta_now(), obs["mobile"], run.sim.config)


@dataclass
class Snapshot(Event):
    """A VTU snapshot of the particles and the ``.pvd`` index."""

    def __call__(self, run, step: int) -> None:
        run._snapshot(step, run.obs)


@dataclass
class Checkpoint(Event):
    """A checkpoint at its multiples and at step 0; the last step's is written when the run
    completes (so a checkpoint is never written for a state that failed a check)."""

    def due(self, step: int, last: bool) -> bool:
        return not last and super().due(step, last)

    def __call__(self, run, step: int) -> None:
        run.step = step
        run._checkpoint(run.hyd, run.ts)


@dataclass
class FirstTrigger(Event):
    """Terminal: the first particle that fails eq. (9) (the DEM's trigger times)."""

    terminal: bool = True

    def __call__(self, run, step: int) -> bool:
        tt = np.asarray(run.sim.trigger_times, dtype=float)
        run.tt = tt
        fin = np.isfinite(tt)
        if fin.any():
            run.first_trigger_time = float(tt[fin].min())
            run.failing = tt == run.first_trigger_time
        return bool(run.failing.any())


@dataclass
class TriggerRow(Event):
    """The first-trigger run's time-series row (resting particles: no kinetic energy) and its
    progress report."""

    def __call__(self, run, step: int) -> None:
        n = int(run.failing.sum())
        if run.ts is not None:
            run.ts.add(step, step * run.dt, 0.0, np.zeros(3), n,
                       float(np.mean(run._theta_now())), math.nan)
        run._report(step, {"n_mobile": n})


# ------------------------------------------------------------------------------------------
# hydrology-only runs
# ------------------------------------------------------------------------------------------
@dataclass
class Columns(Event):
    """A columns frame of a hydrology-only run (the coupled runs' quantity: richards columns
    record the water content above theta_r, :func:`coupling.run.exchange.column_theta`)."""

    def __call__(self, run, step: int) -> None:
        run.rec.record(step, column_theta(run.hyd))


@dataclass
class FiniteWater(Event):
    """Raises ``Diverged`` when a column holds a non-finite water content."""

    def __call__(self, run, step: int) -> None:
        if not np.all(np.isfinite(run.hyd.theta)):

            raise Diverged(f"diverged at step {step}: non-finite water content")
        if run.unbounded:
            run._check_water_bound(step)


@dataclass
class Progress(Event):
    """The progress report of a hydrology-only run."""

    def __call__(self, run, step: int) -> None:
        run._report(step, {"n_mobile": 0})
