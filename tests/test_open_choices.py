"""examples/sweeps/open_choices.py: the bound of eqs. (7)-(9) on what pore pressure can do.

``pore_pressure_bound`` says that at a slope steeper than the friction angle pore pressure can
lower the trigger water content theta* of a resting particle by a fixed fraction, whatever
k_c and k_p, and that below the friction angle it is needed for any trigger. Checked against
theta* solved from the particle law itself (``dem.forces.mohr_coulomb_threshold``) for a lone
particle loaded by its wet weight, without pore pressure and with a saturating one.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from dem import DEMConfig
from dem.forces import mohr_coulomb_threshold

PATH = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "open_choices.py"
M, C_K, DEPTH = 0.007, 0.525, 0.5  # Table 1's particle at the top layer: c_k0 (1 + 0.1 z)


def _module():
    spec = importlib.util.spec_from_file_location("open_choices", PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _theta_star(slope: float, k_p: float, k_c: float) -> float | None:
    """theta where the in-plane wet weight m (1 + theta) g sin(phi) reaches F_s + C'."""
    cfg = DEMConfig(slope_deg=slope, k_p=k_p, k_c=k_c)

    def excess(th: float) -> float:
        demand = M * (1 + th) * cfg.g * math.sin(math.radians(slope))
        return demand - mohr_coulomb_threshold(np.array([M]), np.array([th]),
                                               np.array([DEPTH]), np.array([C_K]), cfg)[0]

    return brentq(excess, 0.0, 5.0, xtol=1e-14) if excess(5.0) > 0 else None


@pytest.mark.parametrize("slope", [45.0, 50.0, 60.0, 70.0])
@pytest.mark.parametrize("k_c", [10.0, 20.0, 40.0])
def test_bound_is_the_shift_of_theta_star(slope, k_c):
    """(theta*(k_p = 0) - theta*(saturating k_p)) / theta*(k_p = 0) equals the bound to the
    1 + theta the bound leaves out (< 2 %), for every k_c: 12.9 % at 60 deg."""
    bound = _module().pore_pressure_bound(slope, 40.0, C_K, M)
    dry, wet = _theta_star(slope, 0.0, k_c), _theta_star(slope, 1000.0, k_c)
    assert abs((dry - wet) / dry - bound) < 0.02 * bound
    if slope == 60.0:
        assert bound == pytest.approx(0.1293, abs=5e-4)


def test_below_the_friction_angle_pore_pressure_is_needed():
    assert math.isinf(_module().pore_pressure_bound(30.0, 40.0, C_K, M))
    assert _theta_star(30.0, 0.0, 20.0) is None  # friction alone holds at any theta
    assert _theta_star(30.0, 1000.0, 20.0) is not None
