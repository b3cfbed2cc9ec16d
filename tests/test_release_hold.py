"""dem.Simulation.hold and set_pore_pressure (issue 21: a failed cell's soil released at its
time of failure, carrying its pore pressure): a held particle does not move until its step,
whatever pushes it; a fixed pore-pressure force p0 lowers eq. (7)'s F_s exactly as the
infinite-slope balance says; both survive a checkpoint; neither changes a bit when unused."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem
import dem.initial
import dem.runtime

dem.runtime.init("cpu")

STEEP = dict(slope_deg=60.0, friction_angle_deg=40.0, c_k0=0.0, water=False)


def _block(integrator: str, **cfg):
    pos, r, m = dem.initial.simulation1(6, 3, 3, seed=0)
    return dem.Simulation(pos, r, m, dem.DEMConfig(**{**STEEP, **cfg}), integrator=integrator,
                          dt=1e-3, seed=0)


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_held_particles_stay_put_until_their_step_then_move(integrator):
    s = _block(integrator)
    until = np.zeros(s.n, dtype=np.int64)
    held = np.arange(s.n) % 3 == 0  # every third particle, pushed by its free neighbours
    until[held] = 300
    s.hold(until)
    x0 = s.positions
    s.step(299)
    assert np.array_equal(s.positions[held], x0[held])
    assert not s.mobile[held].any()
    assert np.all(np.linalg.norm(s.velocities[held], axis=1) == 0.0)
    assert np.abs(s.positions[~held] - x0[~held]).max() > 1e-3  # the others slide
    s.step(100)
    assert np.abs(s.positions[held] - x0[held]).max() > 1e-4  # released at step 300


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_a_hold_of_zero_and_a_zero_pore_pressure_change_no_bit(integrator):
    a, b = _block(integrator), _block(integrator)
    b.hold(np.zeros(b.n, dtype=np.int64))
    b.set_pore_pressure(np.zeros(b.n))
    a.step(250)
    b.step(250)
    for name in ("positions", "velocities", "accelerations", "mobile", "trigger_times"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_hold_and_pore_pressure_survive_a_checkpoint():
    s = _block("euler")
    until = np.where(np.arange(s.n) < 20, 400, 0).astype(np.int64)
    s.hold(until)
    s.set_pore_pressure(np.full(s.n, 1e-3))
    s.step(150)
    state = s.state()
    s.step(400)
    r = _block("euler")
    r.load_state(state)
    assert np.array_equal(r.held_until, until)
    assert np.array_equal(r.pore_pressure_force, np.full(r.n, 1e-3))
    r.step(400)
    assert np.array_equal(r.positions, s.positions)


def _one_grain(slope_deg: float, phi_deg: float, p0: float) -> bool:
    """Does a lone grain on the plane start to slide under p0 (no cohesion, dry)?"""
    cfg = dem.DEMConfig(slope_deg=slope_deg, friction_angle_deg=phi_deg, c_k0=0.0,
                        water=False, walls=False)
    s = dem.Simulation(np.array([[5.0, 5.0, 0.5]]), np.array([0.5]), np.array([1.0]), cfg,
                       integrator="euler", dt=1e-3, seed=0)
    s.set_pore_pressure(np.array([p0]))
    s.step(20)
    return bool(s.mobile[0])


def test_pore_pressure_force_starts_a_grain_exactly_where_the_slope_balance_fails():
    """(M g cos d - p0) tan(phi) < M g sin d  <=>  p0 > M g cos d (1 - tan d / tan phi):
    the infinite slope's frictional balance (c = 0) with pore pressure ratio r_u = p0 /
    (M g cos d)."""
    d, phi, mg = 20.0, 30.0, 1.0
    p_crit = mg * math.cos(math.radians(d)) * (
        1.0 - math.tan(math.radians(d)) / math.tan(math.radians(phi)))
    assert not _one_grain(d, phi, 0.0)
    assert not _one_grain(d, phi, p_crit * (1 - 1e-6))
    assert _one_grain(d, phi, p_crit * (1 + 1e-6))


def test_hold_and_pore_pressure_refuse_bad_input():
    s = _block("euler")
    with pytest.raises(ValueError, match="until_step"):
        s.hold(np.zeros(s.n))  # floats
    with pytest.raises(ValueError, match="until_step"):
        s.hold(np.full(s.n, -1, dtype=np.int64))
    with pytest.raises(ValueError, match="p0"):
        s.set_pore_pressure(np.full(s.n, -1.0))
    off = _block("euler", triggering=False)
    with pytest.raises(ValueError, match="triggering"):
        off.hold(np.zeros(off.n, dtype=np.int64))
