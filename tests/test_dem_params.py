"""The particle model's parameter registry (dem.params) and the memory count of its arrays."""

import math

import numpy as np
import taichi as ti

import dem
from dem import forces
from dem.params import REALS, SWITCHES, P, S, kernel_params
from dem.state import STATE_ARRAYS, nbytes


def test_registry_indices_follow_the_rows():
    assert P.count == len(REALS) and S.count == len(SWITCHES)
    assert [getattr(P, p.name) for p in REALS] == list(range(len(REALS)))
    assert [getattr(S, p.name) for p in SWITCHES] == list(range(len(SWITCHES)))


def test_kernel_params_are_typed_and_derived_from_the_config():
    c = dem.DEMConfig(container_length=30.0, container_width=10.0, water=False, k_c=7.0)
    reals, switches = kernel_params(c, 2e-3, reuse_pair_sums=False)
    assert reals.dtype == np.float64 and reals.shape == (P.count,)
    assert switches.dtype == np.int32 and set(switches.tolist()) <= {0, 1}
    assert reals[P.DT] == 2e-3 and reals[P.KC] == 7.0 and reals[P.LX] == 30.0
    assert tuple(reals[[P.GX, P.GY, P.GZ]]) == tuple(forces.gravity_acceleration(c))
    assert reals[P.GHZ] == -math.cos(c.slope) and reals[P.GHX] == math.sin(c.slope)
    assert reals[P.HALF_SKIN2] == (0.5 * c.skin) ** 2
    assert switches[S.WATER] == 0 and switches[S.REUSE] == 0 and switches[S.BASE] == 1
    eq11 = dem.DEMConfig.table2(container_length=30.0, container_width=10.0)
    assert kernel_params(eq11, 1e-3)[0][P.LR] == eq11.interaction_range / eq11.diameter


def test_memory_bytes_counts_what_was_allocated():
    pos, radii, masses = dem.initial.simulation1(6, 5, 3, seed=2)
    sim = dem.Simulation(pos, radii, masses)
    n = sim.n
    state = sum(nbytes(getattr(sim, "_" + a.name)) for a in STATE_ARRAYS)
    assert state >= 284 * n  # x, v, a (2 buffers each), xref, water, const, cache, ...
    before = sim.memory_bytes()
    assert before > state + sim._nl.memory_bytes()
    sim._nl.nbr = ti.ndarray(ti.i32, shape=(sim._nl.nbr.shape[0] + 1000,))  # a grown list
    assert sim.memory_bytes() == before + 4 * 1000
