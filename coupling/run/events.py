"""What a run does at fixed step multiples: small event objects for the one run loop.

In the manner of ``solve_ivp``'s events, each event says when it is due and what it does; a
*terminal* event ends the run when it returns True. :meth:`coupling.run.driver.Run._drive` is
the only loop: at every step where it stops it calls the due events in order, then advances to
the next stop. Which events a run has depends on its mode (``coupling.run.driver``):

=================  ==========================================================================
coupled            Node (exchange + columns frame), Observe, TimeSeriesRow, Snapshot, Checkpoint
first_trigger      Node, FirstTrigger (terminal), TriggerRow
hydro              Columns, FiniteWater, Checkpoint, Progress
=================  ==========================================================================

An event is called as ``event(ctx, step)`` with the run's public face,
:class:`coupling.run.context.RunContext` (the particles, the columns, the last observation,
the time series; exchange, observe, snapshot, checkpoint, ...), and uses nothing else: a user's
event is written the same way and given to :func:`coupling.run.driver.run` (``events=``),
which calls it after the mode's own events at its multiples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coupling.run.context import RunContext
from coupling.run.errors import Diverged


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

    def __call__(self, ctx: RunContext, step: int) -> bool | None:  # pragma: no cover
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

    def __call__(self, ctx: RunContext, step: int) -> None:
        ctx.advance_hydrology(step)
        ctx.watch_water(step)
        ctx.record_columns(step)
        ctx.watch_failure(step)
        ctx.exchange(step)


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

    def __call__(self, ctx: RunContext, step: int) -> None:
        obs = ctx.observe(step, positions=self._positions(step, step >= ctx.total))
        ctx.report(step, {"n_mobile": obs["n_mobile"], "mean_ke": obs["mean_ke"]})


@dataclass
class TimeSeriesRow(Event):
    """One row of ``timeseries.csv``: mean kinetic energy, mean velocity, mobile count, mean
    theta and mean mu_D of the mobile particles, then the eq. (18) terms of the mobile
    particles (``coupling.io.output.SLIDING_COLUMNS``)."""

    def __call__(self, ctx: RunContext, step: int) -> None:
        obs = ctx.obs
        ctx.ts.add(step, step * ctx.dt, obs["mean_ke"], obs["mean_v"], obs["n_mobile"],
                   float(np.mean(ctx.theta_now())), ctx.mu_d(obs["mobile"]),
                   self.sliding(ctx, obs))

    @staticmethod
    def sliding(ctx: RunContext, obs: dict):
        """The eq. (18) terms of the mobile particles as the DEM applies them
        (:func:`dem.effective.applied_terms`: <v_x>, wet mass, share on the base, mu_D there)."""
        from dem import effective

        pos = obs["pos"] if obs["pos"] is not None else np.asarray(ctx.sim.positions)
        return effective.applied_terms(pos, obs["vel"], ctx.radii, ctx.masses,
                                       ctx.theta_now(), obs["mobile"], ctx.sim.config)


@dataclass
class Snapshot(Event):
    """A VTU snapshot of the particles and the ``.pvd`` index."""

    def __call__(self, ctx: RunContext, step: int) -> None:
        ctx.snapshot(step)


@dataclass
class Checkpoint(Event):
    """A checkpoint at its multiples and at step 0; the last step's is written when the run
    completes (so a checkpoint is never written for a state that failed a check)."""

    def due(self, step: int, last: bool) -> bool:
        return not last and super().due(step, last)

    def __call__(self, ctx: RunContext, step: int) -> None:
        ctx.checkpoint(step)


@dataclass
class FirstTrigger(Event):
    """Terminal: the first particle that fails eq. (9) (the DEM's trigger times). Holds what
    it found: ``time`` (None until then), ``failing`` (the particles triggered at that time),
    ``trigger_times`` (the DEM's, as last read)."""

    terminal: bool = True
    time: float | None = None
    failing: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    trigger_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __call__(self, ctx: RunContext, step: int) -> bool:
        tt = np.asarray(ctx.sim.trigger_times, dtype=float)
        self.trigger_times = tt
        if self.failing.shape != tt.shape:
            self.failing = np.zeros(tt.shape, dtype=bool)
        fin = np.isfinite(tt)
        if fin.any():
            self.time = float(tt[fin].min())
            self.failing = tt == self.time
        return bool(self.failing.any())


@dataclass
class TriggerRow(Event):
    """The first-trigger run's time-series row (resting particles: no kinetic energy) and its
    progress report; the count of failing particles is ``trigger``'s."""

    trigger: FirstTrigger = field(default_factory=FirstTrigger)

    def __call__(self, ctx: RunContext, step: int) -> None:
        n = int(self.trigger.failing.sum())
        if ctx.ts is not None:
            ctx.ts.add(step, step * ctx.dt, 0.0, np.zeros(3), n,
                       float(np.mean(ctx.theta_now())), math.nan)
        ctx.report(step, {"n_mobile": n})


# ------------------------------------------------------------------------------------------
# hydrology-only runs
# ------------------------------------------------------------------------------------------
@dataclass
class Columns(Event):
    """A columns frame of a hydrology-only run (the coupled runs' quantity: richards columns
    record the water content above theta_r, :func:`coupling.run.exchange.column_theta`)."""

    def __call__(self, ctx: RunContext, step: int) -> None:
        ctx.record_columns(step, always=True)


@dataclass
class FiniteWater(Event):
    """Raises ``Diverged`` when a column holds a non-finite water content."""

    def __call__(self, ctx: RunContext, step: int) -> None:
        if not np.all(np.isfinite(ctx.hyd.theta)):
            raise Diverged(f"diverged at step {step}: non-finite water content")
        ctx.watch_water(step)


@dataclass
class Progress(Event):
    """The progress report of a hydrology-only run."""

    def __call__(self, ctx: RunContext, step: int) -> None:
        ctx.report(step, {"n_mobile": 0})
