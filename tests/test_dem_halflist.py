"""Half neighbour list (each pair once, +F / -F) and the automatic parallel path for large N."""

import numpy as np
import pytest

import dem
import dem.simulation as dsim
from dem import forces
from dem.neighbours import brute_force_pairs

FREE = dem.DEMConfig(gravity=False, base=False, walls=False, triggering=False, friction=False,
                     water=False, gamma=0.0)


def _arrays(sim):
    return [sim.positions, sim.velocities, sim.mobile, sim.trigger_times]


def _bf(sim):
    r = sim.radii
    return brute_force_pairs(sim.positions, forces.cutoff(sim.config, r[:, None], r[None, :]))


def test_half_list_pairs_match_brute_force_and_hold_each_pair_once():
    pos, radii, masses = dem.initial.simulation2(6, 5, 4, seed=8)
    cfg = FREE.replace(force="eq11", k1=0.003, k2=0.001)
    sim = dem.Simulation(pos, radii, masses, cfg, half_list=True)
    got = sim.interacting_pairs()
    assert len(got) > 200 and np.array_equal(got, _bf(sim))
    nbr, off = sim._nl.nbr.to_numpy(), sim._nl.noff.to_numpy()
    cnt = np.diff(off)
    full = dem.Simulation(pos, radii, masses, cfg, half_list=False)
    assert cnt.sum() * 2 == full._nl.ncount.to_numpy().sum()  # every pair once
    assert all((nbr[off[i]:off[i + 1]] > i).all() for i in range(len(cnt)))


@pytest.mark.parametrize("force", ["eq10", "eq11"])
def test_half_list_forces_equal_full_list_to_round_off(force):
    """sum_j F_ij from the half list (+F on i, -F on j) equals the gather over the full list
    to round-off; Newton's third law makes the total pair force vanish."""
    if force == "eq10":
        pos, radii, masses = dem.initial.simulation1(7, 6, 4, seed=2)
        cfg = FREE
    else:
        pos, radii, masses = dem.initial.simulation2(6, 5, 4, seed=8)
        cfg = FREE.replace(force="eq11", k1=0.003, k2=0.001)
    h = dem.Simulation(pos, radii, masses, cfg, half_list=True).pair_forces()
    f = dem.Simulation(pos, radii, masses, cfg, half_list=False).pair_forces()
    scale = np.abs(f).max()
    assert scale > 0
    assert np.abs(h - f).max() <= 1e-13 * scale
    assert np.abs(h.sum(axis=0)).max() <= 1e-12 * scale


def _scene(integrator="euler", half=True, reuse=True, c_k0=0.002, seed=3, n=(5, 4, 4),
           path=None):
    pos, radii, masses = dem.initial.simulation1(*n, seed=1)
    sim = dem.Simulation(pos, radii, masses, dem.DEMConfig(c_k0=c_k0, skin=0.1),
                         integrator=integrator, seed=seed, half_list=half, reuse_pair_sums=reuse,
                         path=path)
    sim.set_water_content(np.linspace(0.0, 0.3, len(pos)))
    return sim


def test_half_list_trajectory_follows_full_list():
    """A free gas for 300 steps: the two summation orders give the same motion to round-off."""
    pos, radii, masses = dem.initial.simulation1(6, 5, 4, seed=9)
    a = dem.Simulation(pos, radii, masses, FREE, half_list=True)
    b = dem.Simulation(pos, radii, masses, FREE, half_list=False)
    a.step(300)
    b.step(300)
    moved = np.abs(b.positions - pos).max()
    assert moved > 1e-3
    assert np.abs(a.positions - b.positions).max() < 1e-9 * max(moved, 1.0)


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_half_list_deterministic_and_reuse_bit_neutral(integrator):
    """Same seed, same bits; reusing resting pair sums on the half list changes no bit on a
    partly triggering scene with rebuilds."""
    a = _scene(integrator, reuse=True, c_k0=1.0, n=(8, 5, 4))
    b = _scene(integrator, reuse=True, c_k0=1.0, n=(8, 5, 4))
    c = _scene(integrator, reuse=False, c_k0=1.0, n=(8, 5, 4))
    for s in (a, b, c):
        s.step(300)
        s.set_water_content(np.linspace(0.0, 0.3, s.n)[::-1].copy())
        s.step(300)
    m = a.mobile
    assert m.any() and not m.all() and a.neighbour_builds > 2
    for other in (b, c):
        assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(other), strict=True))


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_half_list_checkpoint_continues_bit_identically(integrator):
    full = _scene(integrator)
    full.step(400)
    first = _scene(integrator)
    first.step(170)
    resumed = _scene(integrator)
    resumed.load_state(first.state())
    resumed.step(230)
    assert full.neighbour_builds > 2 and full.mobile.any()
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(full), _arrays(resumed),
                                                     strict=True))


@pytest.mark.parametrize("path", ["threads", "parallel"])
def test_half_list_needs_serial_path(path):
    pos, radii, masses = dem.initial.simulation1(3, 3, 2, seed=1)
    with pytest.raises(ValueError, match="half_list"):
        dem.Simulation(pos, radii, masses, FREE, path=path, half_list=True)


def test_large_n_picks_threads_path_with_same_bits(monkeypatch):
    """From THREADS_FROM particles on (and PARALLEL_FROM for the one-off kernels), the CPU
    default is the threads path; same arrays as the threads path run with one worker."""
    monkeypatch.setattr(dsim, "PARALLEL_FROM", 50)
    monkeypatch.setattr(dsim, "THREADS_FROM", 50)
    auto = _scene(half=None)
    assert auto.n >= 50 and not auto._serial
    assert auto.path == "threads"
    one = _scene(half=None, path="threads")
    one._ticket_init[2:4] = (1, 1)  # one chunk per step, one worker
    one.workers.policy = "all"  # (every call with these tickets)
    for s in (auto, one):
        s.step(400)
    assert auto.neighbour_builds > 1 and auto.mobile.any()
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(auto), _arrays(one),
                                                     strict=True))
