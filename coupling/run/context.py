"""What an event may read and do: the public face of a run (:class:`RunContext`).

An event (:mod:`coupling.run.events`) is called as ``event(ctx, step)`` with this context and
uses nothing else of the run, so a user writes one the same way and passes it to
:func:`coupling.run.driver.run` (``events=[...]``). :class:`coupling.run.driver.Run` is the one
implementation; ``tests/test_run_contract.py`` checks that every event of the package uses
only these members and that ``Run`` has them all.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class RunContext(Protocol):
    """A run as its events see it. Quantities are in the scene's model units."""

    step: int
    """The step the run is at (the event's step while events are called)."""
    total: int
    """The run's last step."""
    dt: float
    """The step's time (a DEM step, or a hydrology step of a hydrology-only run)."""
    scene: Any
    """The resolved :class:`coupling.scene.resolver.Scene` (read only)."""
    sim: Any
    """The particles (:class:`dem.Simulation`), None in a hydrology-only run."""
    hyd: Any
    """The columns (:class:`hydro.Stepper`): ``theta``, ``z``, ``time``."""
    radii: np.ndarray
    masses: np.ndarray
    obs: dict | None
    """The last observation of the particles (:meth:`observe`): ``pos`` (or None), ``vel``,
    ``mobile``, ``mean_ke``, ``mean_v``, ``n_mobile``, ``n_left``."""
    ts: Any
    """The time series (:class:`coupling.io.output.TimeSeries`), None when not written."""

    def advance_hydrology(self, step: int) -> None:
        """Advance the columns to ``step`` (never backwards)."""

    def watch_water(self, step: int) -> None:
        """Warn once when theta passes 1 in a scene that does not bound it."""

    def record_columns(self, step: int, always: bool = False) -> None:
        """Record a frame of the columns where one is due (``always``: the frame's own event)."""

    def watch_failure(self, step: int) -> None:
        """The per-column factor of safety, at the columns that have not failed yet."""

    def exchange(self, step: int) -> None:
        """Eq. (8): hand the particles theta at this node and its rate to the next."""

    def observe(self, step: int, positions: bool = False) -> dict:
        """Copy the particle state once and check it (raises ``Diverged``); stored as ``obs``."""

    def report(self, step: int, info: dict) -> None:
        """Progress (counts only) to the caller's ``progress``."""

    def theta_now(self) -> np.ndarray:
        """Theta per particle as the particle model uses it at its current step."""

    def mu_d(self, mobile: np.ndarray) -> float:
        """Mean eq. (13) friction coefficient of the ``mobile`` particles."""

    def snapshot(self, step: int) -> None:
        """A VTU snapshot of the particles (of ``obs``) and the ``.pvd`` index."""

    def checkpoint(self, step: int) -> None:
        """A checkpoint at ``step`` (outputs flushed first)."""
