"""The outcome of a run: :class:`RunResult`, the summary as a dict with its fields as attributes.

In the manner of SciPy's ``OdeResult`` (``solve_ivp``): one object, a ``dict`` (so it is the
``summary.json`` a run writes, JSON- and pickle-able for dask), whose keys read as attributes:
``result.status``, ``result.message``, ``result.steps``, ``result.first_trigger_time``, ...
"""

from __future__ import annotations

import json
from typing import Any

from coupling.io.output import _json_safe

STATUSES = ("running", "completed", "diverged", "interrupted", "failed")
"""``status`` of a run: still running (the summary written at its start), done, or stopped
early (particles diverged, Ctrl-C, an output that could not be written or a hydrology that
failed)."""


class RunResult(dict):
    """The summary of a run (the keys of ``summary.json``; docs/outputs.md) with attribute
    access. ``status`` is one of :data:`STATUSES`; ``message`` says what happened in one line;
    ``steps``, ``time``, ``wall_time``, ``exchanges``, ``first_trigger_time``,
    ``triggered_fraction``, ``final_mean_velocity``, ``n_particles``, ``warnings``, ``mode``,
    ``scene`` (the resolved scene), ``versions``."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"RunResult has no field {name!r}") from None

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | {k for k in self if isinstance(k, str)})

    @property
    def ok(self) -> bool:
        """True when the run completed."""
        return self.get("status") == "completed"

    def to_json(self) -> str:
        """``summary.json``'s text (non-finite floats as JSON null / "inf")."""
        return json.dumps(_json_safe(dict(self)), indent=2) + "\n"
