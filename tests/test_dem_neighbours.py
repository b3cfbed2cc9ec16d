"""Neighbour search (eq. 16) against brute force; determinism and bit-identical checkpoints."""

import numpy as np
import pytest
import taichi as ti

import dem
from dem import forces
from dem.neighbours import brute_force_pairs

FREE = dem.DEMConfig(gravity=False, base=False, walls=False, triggering=False, friction=False,
                     water=False, gamma=0.0)


def _bf(sim):
    x = sim.positions
    r = sim.radii
    cut = forces.cutoff(sim.config, r[:, None], r[None, :])
    return brute_force_pairs(x, cut)


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b)


def test_pairs_monodisperse_match_brute_force():
    pos, radii, masses = dem.initial.simulation1(7, 6, 4, seed=2)
    sim = dem.Simulation(pos, radii, masses, FREE)
    assert len(sim.interacting_pairs()) > 500
    assert _same(sim.interacting_pairs(), _bf(sim))


def test_pairs_polydisperse_far_runout_match_brute_force():
    """Clusters far beyond the container in every direction: hashed cells, no wrapping."""
    pos, radii, masses = dem.initial.simulation2(5, 4, 3, seed=4)
    n = len(pos)
    shifts = np.array([[0, 0, 0], [1e5, 0, 0], [-3.3e4, 7e3, 0], [2.5e5, -4e4, 50.0]])
    blocks = [pos + s for s in shifts]
    x = np.concatenate(blocks)
    # two clusters touching across a cell boundary at large coordinates
    x[n:2 * n, 0] -= 0.01
    cfg = FREE.replace(force="eq11", k1=0.003, k2=0.001)
    sim = dem.Simulation(x, np.tile(radii, 4), np.tile(masses, 4), cfg)
    got = sim.interacting_pairs()
    assert _same(got, _bf(sim))
    # each far cluster has the same internal pairs as the original one
    per = [got[(got[:, 0] >= k * n) & (got[:, 0] < (k + 1) * n)] - k * n for k in range(4)]
    assert all(_same(per[0], p) for p in per[1:])


def test_pairs_in_rows_wrapping_around_the_hash_table_match_brute_force():
    """A cluster placed where the slots of a row of cells run past the end of the table (the
    row is then scanned cell by cell instead of as one run) and across negative cells."""
    from dem.neighbours import table_bits

    pos, radii, masses = dem.initial.simulation1(6, 5, 4, seed=5)
    n = len(pos)
    mask = (1 << table_bits(2 * n)) - 1
    cell = FREE.interaction_range + FREE.skin  # the cell side: the list's reach
    # slot(c) = (c_x + H2 c_y + H3 c_z) mod 2^bits: at c = (mask, 0, 0) the row c_x - 1 ..
    # c_x + 1 occupies the slots mask - 1, mask, 0
    wrap = pos - pos.mean(axis=0) + np.array([(mask + 0.5) * cell, 0.0, 0.0])
    neg = pos - pos.mean(axis=0) - np.array([3.0 * cell, 5.0 * cell, 2.0 * cell])
    x = np.concatenate([wrap, neg])
    sim = dem.Simulation(x, np.tile(radii, 2), np.tile(masses, 2), FREE)
    got = sim.interacting_pairs()
    assert len(got) > 200
    assert _same(got, _bf(sim))


def test_pairs_after_motion_and_rebuilds():
    """A hot gas spreading out: the lists stay complete through many rebuilds."""
    pos, radii, masses = dem.initial.simulation1(6, 6, 5, seed=9)
    sim = dem.Simulation(pos, radii, masses, FREE.replace(skin=0.2), dt=0.01)
    st = sim.state()
    st["velocities"] = np.random.default_rng(0).normal(0, 2.0, pos.shape)
    sim.load_state(st)
    for _ in range(3):
        sim.step(150)
        assert _same(sim.interacting_pairs(), _bf(sim))
    assert sim.neighbour_builds > 5
    assert np.abs(sim.positions).max() > 10.0


def _active_scene(n=(5, 4, 4), seed=3, integrator="euler", path=None, reuse=True,
                  c_k0=0.002, half=None):
    pos, radii, masses = dem.initial.simulation1(*n, seed=1)
    cfg = dem.DEMConfig(c_k0=c_k0, skin=0.1)
    sim = dem.Simulation(pos, radii, masses, cfg, integrator=integrator, seed=seed,
                         path=path, reuse_pair_sums=reuse, half_list=half)
    sim.set_water_content(np.linspace(0.0, 0.3, len(pos)))
    return sim


def _arrays(sim):
    return [sim.positions, sim.velocities, sim.mobile, sim.trigger_times]


def test_same_seed_identical_other_seed_differs():
    a, b, c = _active_scene(seed=3), _active_scene(seed=3), _active_scene(seed=4)
    for s in (a, b, c):
        s.step(400)
    assert a.mobile.any() and a.neighbour_builds > 1
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(b), strict=True))
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize("integrator", ["euler", "heun", "verlet"])
def test_serial_threads_and_parallel_paths_agree(integrator):
    """A partly triggering scene with rebuilds: the three paths (compiled separately, so equal
    only to round-off in general) give the same motion, rebuilds and trigger decisions."""
    a = _active_scene(integrator=integrator, path="serial")
    b = _active_scene(integrator=integrator, path="parallel")
    c = _active_scene(integrator=integrator, path="threads")
    for s in (a, b, c):
        s.step(120)
        s.step(1)
        s.step(179)
    assert a.neighbour_builds > 1 and a.mobile.any() and not a.mobile.all()
    moved = np.abs(a.positions - _active_scene().positions).max()
    assert moved > 1e-3
    for other in (b, c):
        assert other.neighbour_builds == a.neighbour_builds
        assert np.array_equal(other.mobile, a.mobile)
        assert np.abs(other.positions - a.positions).max() <= 1e-12 * moved
        assert np.abs(other.velocities - a.velocities).max() <= 1e-9 * moved


@pytest.mark.parametrize("integrator", ["euler", "heun"])
@pytest.mark.parametrize("entries,chunks", [(1, 3), (2048, 7), (4, 64)])
def test_threads_path_any_worker_count_and_chunking(integrator, entries, chunks):
    """The ticket scheme gives the same bits with one worker (every ticket in order, no
    deadlock), with more workers than threads and with more chunks than particles per chunk:
    the arrays do not depend on the thread count or schedule."""
    a = _active_scene(integrator=integrator, path="threads")
    b = _active_scene(integrator=integrator, path="threads")
    b._ticket_init[2:4] = (chunks, entries)
    b.workers.policy = "all"  # every call with these tickets
    for s in (a, b):
        s.step(300)
    assert a.neighbour_builds > 1
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(b), strict=True))


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_threads_path_same_bits_whichever_way_each_call_runs(integrator):
    """A call of the threads path runs with all threads or with one (dem.workers, chosen by
    measured speed as the run goes): 60 calls of 5 steps with the choice measured, always
    all, always one, or alternating give the same arrays bit for bit."""
    sims = {way: _active_scene(integrator=integrator, path="threads")
            for way in ("auto", "all", "one", "alternate")}
    for way, s in sims.items():
        if way != "auto":
            s.workers.policy = "all" if way == "alternate" else way
    for k in range(60):
        sims["alternate"].workers.policy = "one" if k % 2 else "all"
        for s in sims.values():
            s.step(5)
    ref = _arrays(sims["all"])
    assert sims["all"].neighbour_builds > 1
    assert sims["one"].workers.steps == {"all": 0, "one": 300}
    for way, s in sims.items():
        assert all(np.array_equal(x, y) for x, y in zip(ref, _arrays(s), strict=True)), way


@pytest.mark.parametrize("integrator,path,half", [("euler", "threads", None),
                                                  ("verlet", "threads", None),
                                                  ("heun", "serial", None),
                                                  ("euler", "serial", True)])
def test_rebuilds_inside_the_call_give_the_host_bits(integrator, path, half):
    """The serial and threads paths rebuild the list inside a long call (threads: in phases of
    their own: cells, sort, scan, offsets, packing); one-step calls leave every rebuild to the
    host's kernels.  Both give the same bits; with scratch rows too small for the list the
    call stops and the host grows them, again with the same bits."""
    from dem import kernels as K

    a, b, c = (_active_scene(integrator=integrator, path=path, half=half) for _ in range(3))
    inside = 0
    for _ in range(3):
        a.step(100)
        inside += int(a._tickets[K.T_BUILDS])
    for _ in range(300):
        b.step(1)
        assert int(b._tickets[K.T_BUILDS]) == 0
    c._nl.rows = ti.ndarray(ti.i32, shape=(c.n, 5))  # room for 4 neighbours: too few
    c._nl.capacity = 4
    c.step(300)
    assert inside >= 2 and c._nl.capacity > 4
    for other in (b, c):
        assert other.neighbour_builds == a.neighbour_builds
        assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(other),
                                                        strict=True))


def test_threads_path_same_bits_with_one_pool_thread(tmp_path):
    """A real one-thread Taichi pool (RAINSLIDE_THREADS=1, a fresh process) gives the bits of
    this process's pool on the threads path."""
    import os
    import subprocess
    import sys

    script = (
        "import numpy as np, dem.runtime\n"
        "from tests.test_dem_neighbours import _active_scene\n"
        "assert dem.runtime.init() == 'cpu'\n"
        "assert dem.runtime.threads() == 1, dem.runtime.threads()\n"
        "s = _active_scene(integrator='heun', path='threads')\n"
        "s.step(250)\n"
        f"np.save({str(tmp_path / 'x.npy')!r}, s.positions)\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, RAINSLIDE_THREADS="1", PYTHONPATH=root)
    subprocess.run([sys.executable, "-c", script], check=True, cwd=root, env=env, timeout=300)
    here = _active_scene(integrator="heun", path="threads")
    here.step(250)
    assert here.neighbour_builds > 1
    assert np.array_equal(np.load(tmp_path / "x.npy"), here.positions)


def test_unknown_path_is_refused():
    pos, radii, masses = dem.initial.simulation1(3, 3, 2, seed=1)
    with pytest.raises(ValueError, match="path='fast'"):
        dem.Simulation(pos, radii, masses, path="fast")


@pytest.mark.parametrize("integrator", ["euler", "heun", "verlet"])
def test_checkpoint_continues_bit_identically(integrator):
    full = _active_scene(integrator=integrator)
    full.step(500)
    first = _active_scene(integrator=integrator)
    first.step(230)
    state = first.state()
    resumed = _active_scene(integrator=integrator)
    resumed.load_state(state)
    resumed.step(270)
    assert resumed.steps == full.steps and resumed.time == full.time
    assert full.neighbour_builds > 2
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(full), _arrays(resumed),
                                                     strict=True))
    assert full.kinetic_energy() > 0


def test_parallel_list_scan_matches_brute_force(monkeypatch):
    """The rebuild's scan runs in parallel for large N; force that path on a small set."""
    import dem.neighbours as nb

    monkeypatch.setattr(nb, "PARALLEL_SCAN_FROM", 0)
    pos, radii, masses = dem.initial.simulation2(6, 5, 4, seed=8)
    cfg = FREE.replace(force="eq11", k1=0.003, k2=0.001)
    sim = dem.Simulation(pos, radii, masses, cfg)
    assert not sim._nl.serial
    assert _same(sim.interacting_pairs(), _bf(sim))


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_pair_sum_reuse_is_bit_neutral(integrator):
    """Resting particles reuse their pair-force sum while no neighbour moved; a triggering
    scene (part at rest, part moving, rebuilds) must not change by a single bit."""
    a = _active_scene(n=(8, 5, 4), integrator=integrator, reuse=True, c_k0=1.0)
    b = _active_scene(n=(8, 5, 4), integrator=integrator, reuse=False, c_k0=1.0)
    for s in (a, b):
        s.step(300)
        s.set_water_content(np.linspace(0.0, 0.3, s.n)[::-1].copy())
        s.step(300)
    m = a.mobile
    assert m.any() and not m.all() and a.neighbour_builds > 2
    assert all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(b), strict=True))


@pytest.mark.parametrize("force", ["eq10", "eq11"])
def test_padded_lists_hold_i_itself_and_add_no_force(force):
    """On the CPU each full list is padded with i to a multiple of 8 entries (the vectorised
    gather); the padding is no pair and adds no force, also with radii of 10^4 (sigma^2 / r^3
    at the clamped r^2 = 1e-100 of i itself stays finite, 0 times it is 0)."""
    scale = 1.0 if force == "eq10" else 2e4
    cfg = FREE.replace(force=force, diameter=scale, interaction_range=1.4 * scale)
    if force == "eq10":
        pos, radii, masses = dem.initial.simulation1(6, 5, 4, seed=5)
    else:
        pos, radii, masses = dem.initial.simulation2(6, 5, 4, seed=5)
        pos, radii = pos * scale, radii * scale
    sim = dem.Simulation(pos, radii, masses, cfg)
    off = sim._nl.noff.to_numpy()
    nbr = sim._nl.nbr.to_numpy()
    cnt = sim._nl.ncount.to_numpy()
    assert np.all(np.diff(off) % 8 == 0) and np.all(np.diff(off) - cnt < 8)
    assert (np.diff(off) > cnt).mean() > 0.5  # most lists are padded
    for i in range(sim.n):
        row = nbr[off[i]:off[i + 1]]
        assert np.all(row[cnt[i]:] == i) and np.all(row[:cnt[i]] != i)
    assert _same(sim.interacting_pairs(), _bf(sim))
    f = sim.pair_forces()
    assert np.all(np.isfinite(f))
    ref = forces.pair_forces_bruteforce(sim.positions, sim.radii, cfg)
    np.testing.assert_allclose(f, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
