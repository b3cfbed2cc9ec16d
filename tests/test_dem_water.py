"""Water content inside the step kernel: theta(t) linear in time between exchanges.

The wet mass, the Mohr-Coulomb threshold F_s + C' (with pore pressure and cohesion) and the
mu_D weight are evaluated per particle and step by the Taichi kernels (eqs. 7, 8, 13); these
tests compare them with the NumPy forms of ``dem.forces`` and check that a threshold falling
with a linearly rising theta is crossed at the step predicted by hand, not at an exchange step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import dem
import dem.initial
from dem import forces


def _scattered(n: int, seed: int):
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(0, 60, n), rng.uniform(0, 60, n), rng.uniform(0.5, 10, n)], 1)
    return pos, np.full(n, 0.5), rng.uniform(0.004, 0.01, n), rng


@pytest.mark.parametrize("cfg", [dem.DEMConfig(), dem.DEMConfig(k_p=2.0, k_c=5.0),
                                 dem.DEMConfig(water=False)],
                         ids=["table1", "pressure-clipped", "dry"])
def test_kernel_material_equals_numpy_eqs_7_8_13(cfg):
    pos, radii, masses, rng = _scattered(400, 7)
    sim = dem.Simulation(pos, radii, masses, cfg)
    depth = rng.uniform(0.0, 10.0, sim.n)
    sim.set_depth(depth)
    theta = rng.uniform(0.0, 1.2, sim.n)
    rate = rng.normal(0.0, 2.0, sim.n)  # negative rates reach theta = 0 (clipped) by step 600
    sim.set_water_content(theta, rate)
    ck = sim.cohesion_coefficient
    np.testing.assert_allclose(ck, forces.cohesion_coefficient(
        np.asarray(sim.state()["rn1"]), depth, cfg), rtol=1e-15)
    clipped = 0
    for step in (0, 1, 37, 600):
        th = forces.interpolated_theta(theta, rate, step * sim.dt, cfg)
        clipped += int((th == 0).sum())
        got = sim.material(step)
        m_wet = forces.wet_mass(masses, th, cfg)
        thr = forces.mohr_coulomb_threshold(masses, th, depth, ck, cfg)
        w = forces.friction_weight(th, cfg)
        # F_s = (M g cos - p) tan phi' cancels: round-off relative to its terms, not to F_s
        scale = m_wet * cfg.g + forces.pore_pressure(masses, th, depth, cfg) + ck
        np.testing.assert_allclose(got[:, 0], m_wet, rtol=1e-15)
        np.testing.assert_array_less(np.abs(got[:, 1] - thr), 1e-14 * scale + 1e-300)
        np.testing.assert_allclose(got[:, 2], w, rtol=1e-14)
    if cfg.water:
        assert clipped > 0  # the clip at theta = 0 was exercised
        if cfg.k_p > 1:  # the clip F_s >= 0 was exercised
            th = forces.interpolated_theta(theta, rate, 0.0)
            assert np.any(masses * (1 + th) * cfg.g * math.cos(cfg.slope)
                          < forces.pore_pressure(masses, th, depth, cfg))
    # the current-time views agree with the kernel
    sim.step(5)
    np.testing.assert_allclose(sim.wet_masses, sim.material()[:, 0], rtol=1e-15)
    np.testing.assert_allclose(sim.theta, forces.interpolated_theta(theta, rate, 5 * sim.dt),
                               rtol=1e-15)


def _crossing(cfg: dem.DEMConfig, m: float, z: float) -> float:
    """theta* where M g sin(phi) = F_s + C' for a lone resting particle (eqs. 7-9)."""
    ck = cfg.c_k0 * (1 + cfg.cohesion_depth_gradient * z)

    def margin(th):
        M = m * (1 + th)
        fs = max(M * cfg.g * math.cos(cfg.slope) - cfg.k_p * th * m * cfg.g * z, 0.0) \
            * math.tan(cfg.friction_angle)
        return M * cfg.g * math.sin(cfg.slope) - (fs + ck * math.exp(-cfg.k_c * th))

    return brentq(margin, 0.0, 5.0, xtol=1e-15)


@pytest.mark.parametrize("integrator", ["euler", "heun"])
@pytest.mark.parametrize("exchange", [None, 10])
def test_threshold_crossing_at_predicted_step(integrator, exchange):
    """theta = theta0 + rate t falls through the threshold between two exchange steps: the
    particle triggers at the first step with theta(t) >= theta*, step 124 (t* = 123.4 dt),
    whether theta is handed over once or every 10 steps on the same line."""
    cfg = dem.DEMConfig(cohesion_variation=0.0)
    m, z = 0.007, 0.5
    sim = dem.Simulation(np.array([[5.0, 5.0, 0.5]]), np.array([0.5]), np.array([m]), cfg,
                         integrator=integrator)
    sim.set_depth(np.array([z]))
    th_star = _crossing(cfg, m, z)
    theta0, dt = 0.1, sim.dt
    rate = (th_star - theta0) / (123.4 * dt)
    if exchange is None:
        sim.set_water_content(np.array([theta0]), np.array([rate]))
        sim.step(300)
    else:
        for k in range(30):
            sim.set_water_content(np.array([theta0 + rate * (k * exchange * dt)]),
                                  np.array([rate]))
            sim.step(exchange)
    tt = sim.trigger_times[0]
    assert tt == pytest.approx(124 * dt, abs=1e-12)
    assert round(tt / dt) % 10 != 0  # not an exchange step


def test_zero_order_hold_triggers_at_exchange_step():
    """The old behaviour (rate=None, theta held between exchanges) on the same line of theta:
    the crossing is seen at the first exchange after t*, step 130."""
    cfg = dem.DEMConfig(cohesion_variation=0.0)
    m, z = 0.007, 0.5
    sim = dem.Simulation(np.array([[5.0, 5.0, 0.5]]), np.array([0.5]), np.array([m]), cfg)
    sim.set_depth(np.array([z]))
    th_star = _crossing(cfg, m, z)
    theta0, dt = 0.1, sim.dt
    rate = (th_star - theta0) / (123.4 * dt)
    for k in range(30):
        sim.set_water_content(np.array([theta0 + rate * (k * 10 * dt)]))
        sim.step(10)
    assert sim.trigger_times[0] == pytest.approx(130 * dt, abs=1e-12)


def _slope(n_side: int = 6):
    pos, radii, masses = dem.initial.simulation1(n_side, 4, 4, seed=3)
    return pos, radii, masses


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_rate_none_is_constant_theta_bit_for_bit(integrator):
    """rate=None holds theta: identical bits to a zero rate (Euler; Heun/Verlet additionally
    recompute a(t), which repeats the same operations) and to handing the same theta again."""
    pos, radii, masses = _slope()
    theta = np.linspace(0.2, 0.45, len(pos))  # part of the slope triggers
    runs = []
    for mode in ("none", "zero", "repeat"):
        sim = dem.Simulation(pos, radii, masses, integrator=integrator, seed=5)
        if mode == "none":
            sim.set_water_content(theta)
            sim.step(400)
        elif mode == "zero":
            sim.set_water_content(theta, np.zeros(len(pos)))
            if integrator != "euler":
                sim.set_water_content(theta)  # the a(t) refresh of the hold
                sim.set_water_content(theta, np.zeros(len(pos)))
            sim.step(400)
        else:
            for _ in range(40):
                sim.set_water_content(theta)
                sim.step(10)
        runs.append(sim.state())
    assert np.isfinite(runs[0]["trigger_times"]).sum() > 0
    for other in runs[1:]:
        for key in ("positions", "velocities", "accelerations", "trigger_times", "mobile"):
            np.testing.assert_array_equal(other[key], runs[0][key], err_msg=key)


def test_checkpoint_with_rate_continues_bit_identically():
    pos, radii, masses = _slope()
    n = len(pos)
    theta = np.linspace(0.15, 0.3, n)
    rate = np.linspace(0.0, 2.0, n)
    a = dem.Simulation(pos, radii, masses, integrator="heun", seed=2)
    a.set_water_content(theta, rate)
    a.step(137)
    st = a.state()
    a.step(263)
    b = dem.Simulation(pos, radii, masses, integrator="heun", seed=2)
    b.load_state(st)
    np.testing.assert_array_equal(b.theta, forces.interpolated_theta(theta, rate, 0.137))
    b.step(263)
    assert np.isfinite(a.trigger_times).sum() > np.isfinite(st["trigger_times"]).sum() > 0
    for key in ("positions", "velocities", "accelerations", "trigger_times"):
        np.testing.assert_array_equal(b.state()[key], a.state()[key], err_msg=key)


def test_rate_is_validated():
    sim = dem.Simulation(np.array([[1.0, 1.0, 0.5]]), np.array([0.5]), np.array([0.007]))
    with pytest.raises(ValueError, match="rate"):
        sim.set_water_content(np.array([0.1]), np.array([np.nan]))
    with pytest.raises(ValueError, match="rate"):
        sim.set_water_content(np.array([0.1]), np.zeros(2))


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_threshold_bound_hint_changes_no_bit(integrator):
    """``until`` only lets resting particles skip the exp of C' while their demand is below a
    host-side lower bound of F_s + C': a partly triggering slope, theta rising (and for some
    particles falling to the clip at 0) in intervals of 10 steps, gives identical bits with
    and without it, also when the calls come later than promised (bound expired)."""
    pos, radii, masses = _slope()
    n = len(pos)
    rng = np.random.default_rng(4)
    theta0 = rng.uniform(0.0, 0.3, n)
    rates = [rng.normal(0.5, 1.0, n) for _ in range(30)]
    states = []
    for until in (None, 10, 4, 0):
        sim = dem.Simulation(pos, radii, masses, integrator=integrator, seed=5)
        th = theta0.copy()
        for rate in rates:
            sim.set_water_content(th, rate, until=until)
            sim.step(10)
            th = np.maximum(th + rate * 10 * sim.dt, 0.0)
        states.append(sim.state())
    tt = states[0]["trigger_times"]
    assert 0 < np.isfinite(tt).sum() < n
    for other in states[1:]:
        for key in ("positions", "velocities", "accelerations", "trigger_times", "mobile"):
            np.testing.assert_array_equal(other[key], states[0][key], err_msg=key)


def test_threshold_bound_is_below_the_threshold():
    pos, radii, masses, rng = _scattered(300, 11)
    cfg = dem.DEMConfig(k_p=1.5)
    sim = dem.Simulation(pos, radii, masses, cfg)
    sim.set_depth(rng.uniform(0.0, 10.0, sim.n))
    theta = rng.uniform(0.0, 1.0, sim.n)
    rate = rng.normal(0.0, 3.0, sim.n)
    rate[::3] = 0.0  # held particles: their bound holds for ever
    sim.set_water_content(theta, rate, until=50)
    bound, last = sim._threshold_bound()
    assert np.all(last[::3] == np.inf) and np.all(np.delete(last, np.s_[::3]) == 50)
    for step in list(range(0, 51, 5)) + [10**6]:
        ok = last >= step
        assert np.all(bound[ok] <= sim.material(step)[ok, 1])
    # tight: within 10 % of the smallest threshold over the interval for most particles
    thr_min = np.min([sim.material(s)[:, 1] for s in range(51)], axis=0)
    assert np.median(bound / thr_min) > 0.9
    # without until only the held particles have a bound
    sim.set_water_content(theta, rate)
    _, last = sim._threshold_bound()
    assert np.all(last[::3] == np.inf) and np.all(np.delete(last, np.s_[::3]) == -1)


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_numpy_backed_arrays_equal_taichi_ndarrays(integrator):
    """On CPU the kernel arrays are NumPy arrays passed zero-copy; ``host_arrays=False`` runs
    the ``ti.ndarray`` code path of the other backends: identical bits, checkpoints included."""
    pos, radii, masses = _slope()
    n = len(pos)
    rng = np.random.default_rng(8)
    theta, rate = rng.uniform(0.1, 0.3, n), rng.uniform(0.0, 1.0, n)
    out = []
    for host in (True, False):
        sim = dem.Simulation(pos, radii, masses, integrator=integrator, seed=3,
                             host_arrays=host)
        sim.set_water_content(theta, rate, until=100)
        sim.step(150)
        st = sim.state()
        sim.step(50)
        again = dem.Simulation(pos, radii, masses, integrator=integrator, seed=3,
                               host_arrays=not host)
        again.load_state(st)
        again.step(50)
        out.append((sim.state(), again.state()))
    assert np.isfinite(out[0][0]["trigger_times"]).sum() > 0
    ref = out[0][0]
    for st in (out[0][1], out[1][0], out[1][1]):
        for key in ("positions", "velocities", "accelerations", "trigger_times", "mobile",
                    "reference_positions"):
            np.testing.assert_array_equal(st[key], ref[key], err_msg=key)


@pytest.mark.parametrize("integrator", ["heun", "verlet"])
def test_theta_jump_with_rate_recomputes_acceleration(integrator):
    """Heun / Verlet store a(t) with the wet mass: a theta that jumps (here from the dry
    start, every particle mobile) recomputes it with a rate too, exactly as the hold does;
    a continuous theta(t) keeps it (no force evaluation)."""
    pos, radii, masses = _slope()
    n = len(pos)
    cfg = dem.DEMConfig(triggering=False)
    theta = np.linspace(0.2, 0.6, n)
    a = dem.Simulation(pos, radii, masses, cfg, integrator=integrator)
    b = dem.Simulation(pos, radii, masses, cfg, integrator=integrator)
    a.set_water_content(theta, np.full(n, 0.5))
    b.set_water_content(theta)
    np.testing.assert_array_equal(a.accelerations, b.accelerations)
    m_dry = dem.Simulation(pos, radii, masses, cfg, integrator=integrator).accelerations
    assert not np.array_equal(a.accelerations, m_dry)  # the wet mass entered a(t)
    a.step(10)
    before = a.accelerations
    a.set_water_content(np.maximum(theta + 0.5 * 10 * a.dt, 0.0), np.full(n, 0.5))
    np.testing.assert_array_equal(a.accelerations, before)  # continuous: a(t) kept
