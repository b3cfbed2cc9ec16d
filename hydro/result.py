"""The one result object every backend returns (like SciPy's ``OdeResult``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import RegularGridInterpolator


@dataclass
class Solution:
    """theta(z, t) of one column.

    ``z`` (nz+1,) physical depths, ``t`` (nt,) output times, ``theta`` (nt, nz+1),
    ``method`` the backend name, ``stats`` at least ``{"steps": int, "wall_time": float}``.
    """

    z: np.ndarray
    t: np.ndarray
    theta: np.ndarray
    method: str
    stats: dict = field(default_factory=dict)
    problem: object = None

    def at(self, z, t) -> np.ndarray:
        """theta interpolated (linearly) at depths ``z`` and times ``t`` (broadcast together)."""
        z, t = np.broadcast_arrays(np.asarray(z, float), np.asarray(t, float))
        if self.t.size == 1:
            return np.interp(z, self.z, self.theta[0])
        f = RegularGridInterpolator((self.t, self.z), self.theta, bounds_error=True)
        return f(np.stack([t.ravel(), z.ravel()], axis=-1)).reshape(z.shape)
