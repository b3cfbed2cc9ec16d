"""Particle mechanics of the rain-induced landslide model (paper Section 2.3, eqs. 6-19).

``dem`` never imports ``hydro``: the water content arrives as a per-particle array through
:meth:`dem.Simulation.set_water_content`.  Taichi is imported only when :class:`Simulation` is
first used (``dem.initial``, ``dem.forces``, ``dem.effective``, ``dem.terrain`` are plain
NumPy).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

# Library code logs instead of printing: keep Taichi's import banner off stdout (dem.runtime
# logs the version and the arch instead). An explicit setting by the user wins.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")

from dem import effective, forces, initial, terrain
from dem.config import DEMConfig
from dem.terrain import HeightField

if TYPE_CHECKING:
    from dem.simulation import Simulation

__all__ = ["DEMConfig", "HeightField", "Simulation", "effective", "forces", "initial",
           "terrain"]


def __getattr__(name: str) -> object:
    if name == "Simulation":
        from dem.simulation import Simulation

        return Simulation
    raise AttributeError(f"module 'dem' has no attribute {name!r}")
