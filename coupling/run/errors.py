"""How a run stops early: the particles diverged, or the hydrology failed.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)


class Diverged(RuntimeError):
    """The particle state became non-finite or its kinetic energy exploded."""


class HydrologyFailed(RuntimeError):
    """The hydrology could not be advanced (its solver did not converge, or it produced a
    non-finite water content): the run stops with status "failed" (module docstring)."""
