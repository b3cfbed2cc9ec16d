"""The NumPy peer of the benchmark (benchmarks/numpy_peer.py) and dem's step against it.

Physical facts checked: eq. (10) force direction/magnitude and Newton's third law, momentum
conservation over many Euler steps (eq. 14) with pair-list rebuilds, the Verlet pair list
(cKDTree + skin) reproducing the brute-force all-pairs trajectory, first-order energy error of
Euler (eq. 14) for a two-body orbit, and -- once ``dem.Simulation`` exists -- dem's Euler step
with all extra physics switched off matching the peer to round-off.
"""

from __future__ import annotations

import importlib.util
import inspect
import math
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "numpy_peer.py"
_spec = importlib.util.spec_from_file_location("numpy_peer", _PATH)
peer = importlib.util.module_from_spec(_spec)
sys.modules["numpy_peer"] = peer
_spec.loader.exec_module(peer)


def _two(r: float, direction=(0.3, -0.5, 0.8)):
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3] + r * u]), u


@pytest.mark.parametrize("r", [0.6, 0.95, 1.0, 1.2, 1.41, 1.415, 2.0])
def test_eq10_pair_force_direction_and_magnitude(r):
    pos, u = _two(r)
    i, j = peer.all_pairs(2)
    f = peer.pair_forces(pos, i, j)
    if r < 1.0:  # repulsive: force on particle 0 points away from particle 1
        expect = -peer.K1 * r**-2
    elif r < math.sqrt(2):  # attractive, including r == D exactly (eq. 10 "else" branch)
        expect = peer.K2 * r**-2
    else:
        expect = 0.0
    np.testing.assert_allclose(f[0], expect * u, rtol=1e-13, atol=1e-18)
    np.testing.assert_array_equal(f[1], -f[0])  # F_ji = -F_ij


def test_table_force_is_minus_energy_derivative():
    r = np.concatenate([np.linspace(0.3, 0.99, 50), np.linspace(1.01, 1.41, 50)])
    h = 1e-6
    du = (peer.eq10_pair_energy(r + h) - peer.eq10_pair_energy(r - h)) / (2 * h)
    np.testing.assert_allclose(peer.eq10_radial_force(r), -du, rtol=1e-7)
    # continuous at D and zero at L_r (the potential used for the energy checks)
    assert abs(peer.eq10_pair_energy(1 - 1e-12) - peer.eq10_pair_energy(1.0)) < 1e-10
    assert abs(peer.eq10_pair_energy(math.sqrt(2) - 1e-12)) < 1e-12


def test_momentum_conserved_over_rebuilds():
    pos, _, m = peer.jittered_grid(8, 6, 5, seed=3, jitter=0.15)
    rng = np.random.default_rng(1)
    v0 = 0.5 * rng.standard_normal(pos.shape)  # fast enough to force several list rebuilds
    sim = peer.NumpyPeer(pos, m, velocities=v0, dt=1e-3, skin=0.05)
    p0 = sim.momentum()
    sim.step(300)
    assert sim.rebuilds >= 3
    scale = np.abs(m[:, None] * v0).sum()
    np.testing.assert_allclose(sim.momentum(), p0, atol=1e-13 * scale)


def test_verlet_list_matches_brute_force():
    pos, _, m = peer.jittered_grid(6, 5, 4, seed=7, jitter=0.15)
    v0 = 0.3 * np.random.default_rng(2).standard_normal(pos.shape)
    a = peer.NumpyPeer(pos, m, velocities=v0, skin=0.1)
    b = peer.NumpyPeer(pos, m, velocities=v0, brute_force=True)
    a.step(200)
    b.step(200)
    assert a.rebuilds >= 2
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.velocities, b.velocities, rtol=0, atol=1e-10)


@pytest.mark.parametrize(("integrator", "order"), [("euler", 1.0), ("verlet", 2.0)])
def test_energy_error_order(integrator, order):
    """Two particles released at rest at r = 1.2 fall together (attractive branch); at t = 0.5 they
    are still at r > D, so the force is smooth and the energy error at fixed t is O(dt) for Euler
    (eq. 14) and O(dt^2) for velocity Verlet (LAMMPS's fix nve)."""
    pos, _ = _two(1.2)
    m = np.array([0.007, 0.009])
    errs = []
    for dt in (2e-2, 1e-2, 5e-3):
        sim = peer.NumpyPeer(pos, m, dt=dt, skin=0.0, brute_force=True, integrator=integrator)
        e0 = sim.energy()
        sim.step(round(0.5 / dt))
        assert np.linalg.norm(sim.positions[1] - sim.positions[0]) > 1.0
        errs.append(abs(sim.energy() - e0))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - order) < 0.15), orders


def _dem_simulation():
    try:
        import dem
    except ImportError:
        return None
    return dem if hasattr(dem, "Simulation") and hasattr(dem, "DEMConfig") else None


def _minimal_config(dem):
    """DEMConfig with every component other than the eq.-(10) interaction switched off."""
    params = inspect.signature(dem.DEMConfig).parameters
    kw = {s: False for s in ("gravity", "base", "walls", "triggering", "friction", "water")
          if s in params}
    if "gamma" in params:
        kw["gamma"] = 0.0
    if "force" in params:
        kw["force"] = "eq10"
    return dem.DEMConfig(**kw)


def test_dem_euler_step_matches_numpy_peer():
    dem = _dem_simulation()
    if dem is None:
        pytest.skip("dem.Simulation not available yet")
    pos, radii, m = dem.initial.simulation1(5, 4, 3, seed=0)
    pos, m = np.asarray(pos, float), np.asarray(m, float)
    v0 = 0.05 * np.random.default_rng(5).standard_normal(pos.shape)
    sim = dem.Simulation(pos, radii, m, _minimal_config(dem), integrator="euler", dt=1e-3, seed=0)
    if hasattr(sim, "state") and hasattr(sim, "load_state"):  # non-zero initial velocities
        sim.load_state({**sim.state(), "velocities": v0})
    else:
        v0 = np.zeros_like(pos)
    ref = peer.NumpyPeer(pos, m, velocities=v0, dt=1e-3, skin=0.0)
    sim.step(20)
    ref.step(20)
    scale = np.abs(ref.positions - pos).max()
    assert scale > 0
    np.testing.assert_allclose(np.asarray(sim.positions), ref.positions, rtol=0,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(np.asarray(sim.velocities), ref.velocities, rtol=0,
                               atol=1e-12 * np.abs(ref.velocities).max())


_LMP = importlib.util.spec_from_file_location(
    "lammps_peer", Path(__file__).resolve().parents[1] / "benchmarks" / "lammps_peer.py"
)
lammps_peer = importlib.util.module_from_spec(_LMP)
_LMP.loader.exec_module(lammps_peer)


@pytest.mark.skipif(lammps_peer.lammps_available() is None, reason="LAMMPS (lmp) not installed")
def test_lammps_table_reproduces_eq10_forces():
    """The benchmark's LAMMPS peer (pair_style table) computes the peer's eq.-(10) forces."""
    pos, _, m = peer.jittered_grid(6, 5, 4, seed=11, jitter=0.15)
    f_lmp = lammps_peer.lammps_forces(pos, m, table_n=20000)
    f_np = peer.NumpyPeer(pos, m).forces()
    # linear interpolation in r^2 on 20000 nodes: relative error ~1e-7 away from r = D
    np.testing.assert_allclose(f_lmp, f_np, rtol=0, atol=1e-6 * np.abs(f_np).max())
