"""Physics of the particle model: two-body oscillation, energy, sliding (eqs. 17-19),
measured orders of eqs. (14)/(15), the Mohr-Coulomb threshold (eqs. 7-9)."""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

import dem
from dem import forces

FREE = dem.DEMConfig(gravity=False, base=False, walls=False, triggering=False, friction=False,
                     water=False, gamma=0.0)
M = 0.007


def _two(cfg, integrator, dt, r0, m=(M, M)):
    x = np.array([[0.0, 0.0, 0.0], [r0, 0.0, 0.0]])
    return dem.Simulation(x, np.full(2, 0.5), np.array(m), cfg, integrator=integrator, dt=dt)


def _quadrature_period(cfg, r0, m):
    """T = 2 int dr / sqrt(2 (E - U(r)) / mu) between the turning points."""
    mu = m / 2

    def u(r):
        return float(forces.pair_potential(r, cfg))

    e = u(r0)
    r1 = brentq(lambda r: u(r) - e, cfg.diameter, cfg.interaction_range)

    def f(r):
        return 1.0 / np.sqrt(max(2.0 * (e - u(r)) / mu, 1e-300))

    return 2.0 * (quad(f, r0, cfg.diameter)[0] + quad(f, cfg.diameter, r1)[0]), e


def _trajectory(sim, n_samples, every):
    r, e = np.empty(n_samples), np.empty(n_samples)
    t = np.empty(n_samples)
    for k in range(n_samples):
        sim.step(every)
        p = sim.positions
        r[k] = np.linalg.norm(p[1] - p[0])
        e[k] = sim.kinetic_energy() + float(forces.pair_potential(r[k], sim.config))
        t[k] = sim.time
    return t, r, e


@pytest.fixture(scope="module")
def oscillations():
    """Twelve quadrature periods of a bound pair started at rest inside contact."""
    r0 = 0.95
    period, e0 = _quadrature_period(FREE, r0, M)
    n = int(12 * period / 0.02)
    out = {}
    for integ in ("verlet", "euler"):
        out[integ] = _trajectory(_two(FREE, integ, 1e-3, r0), n, 20)
    return period, e0, out


def test_two_body_period_matches_quadrature(oscillations):
    period, _, out = oscillations
    t, r, _ = out["verlet"]
    up = np.nonzero((r[:-1] < 1.0) & (r[1:] >= 1.0))[0]
    tc = t[up] + (1.0 - r[up]) / (r[up + 1] - r[up]) * (t[up + 1] - t[up])
    assert len(tc) >= 5
    assert np.diff(tc).mean() == pytest.approx(period, rel=2e-3)


def test_verlet_energy_does_not_drift_euler_does(oscillations):
    period, e0, out = oscillations
    _, _, ev = out["verlet"]
    _, _, ee = out["euler"]
    per = int(period / 0.02)
    drift_v = abs(ev[-per:].mean() - ev[:per].mean()) / abs(e0)
    drift_e = abs(ee[-per:].mean() - ee[:per].mean()) / abs(e0)
    assert drift_v < 2e-3
    assert np.abs(ev - e0).max() / abs(e0) < 1e-2
    assert drift_e > 20 * drift_v and drift_e > 0.05


@pytest.mark.parametrize("integrator", ["euler", "heun"])
def test_internal_forces_conserve_momentum(integrator):
    pos, radii, masses = dem.initial.simulation2(6, 5, 4, seed=5)
    cfg = FREE.replace(force="eq11", k1=0.003, k2=0.001)
    sim = dem.Simulation(pos, radii, masses, cfg, integrator=integrator, dt=1e-3)
    f = sim.pair_forces()
    assert np.abs(f).sum() > 0
    assert np.abs(f.sum(axis=0)).max() < 1e-14 * np.abs(f).sum()
    sim.step(200)
    p = (masses[:, None] * sim.velocities).sum(axis=0)
    assert np.abs(p).max() < 1e-13 * (masses[:, None] * np.abs(sim.velocities)).sum()
    ref = forces.pair_forces_bruteforce(sim.positions, radii, cfg)
    np.testing.assert_allclose(sim.pair_forces(), ref, atol=1e-15 * np.abs(ref).max())


@pytest.mark.parametrize("integrator, rtol", [("euler", 3e-3), ("heun", 2e-6)])
def test_single_particle_sliding_matches_effective_model(integrator, rtol):
    """Eq. (18): dv/dt = g sin(phi) - <mu_D> g cos(phi) - gamma v / M, closed form eq. (19)."""
    theta = 0.2
    cfg = dem.DEMConfig(walls=False, friction_variation=0.0, c_k0=0.0)
    m = np.array([0.007])
    mw = m * (1 + theta)
    z_eq = 0.5 - mw[0] * cfg.g * np.cos(cfg.slope) / cfg.wall_stiffness  # spring equilibrium
    sim = dem.Simulation(np.array([[5.0, 3.0, z_eq]]), np.array([0.5]), m, cfg,
                         integrator=integrator, dt=1e-3)
    sim.set_water_content(np.array([theta]))
    state = sim.state()
    v0 = 0.05
    state["velocities"] = np.array([[v0, 0.0, 0.0]])
    state["mobile"] = np.array([1], dtype=np.int32)
    mu = float(forces.mu_dynamic(np.array([theta]), cfg)[0])
    a0 = cfg.g * (np.sin(cfg.slope) - mu * np.cos(cfg.slope)) - cfg.gamma / mw[0] * v0
    state["accelerations"] = np.array([[a0, 0.0, 0.0]])
    sim.load_state(state)
    ts, vs = [], []
    for _ in range(10):
        sim.step(500)
        ts.append(sim.time)
        vs.append(sim.velocities[0])
    vs = np.array(vs)
    ref = dem.effective.velocity(np.array(ts), v0, mw[0], mu, cfg)
    np.testing.assert_allclose(vs[:, 0], ref, rtol=rtol)
    assert np.abs(vs[:, 1:]).max() < 1e-12 and sim.mobile[0]


def test_effective_model_solves_eq18():
    cfg = dem.DEMConfig()
    t = np.linspace(0, 5, 2001)
    v = dem.effective.velocity(t, 0.1, 0.008, 0.5, cfg)
    dvdt = np.gradient(v, t)
    rhs = cfg.g * (np.sin(cfg.slope) - 0.5 * np.cos(cfg.slope)) - cfg.gamma / 0.008 * v
    np.testing.assert_allclose(dvdt[1:-1], rhs[1:-1], rtol=1e-4)
    assert v[0] == pytest.approx(0.1)
    x = dem.effective.position(t, 0.0, 0.1, 0.008, 0.5, cfg)
    assert x[-1] == pytest.approx(np.trapezoid(v, t), rel=1e-6)
    v0g = dem.effective.velocity(2.0, 0.1, 0.008, 0.5, cfg.replace(gamma=0.0))
    assert v0g == pytest.approx(0.1 + 2.0 * cfg.g * (np.sin(cfg.slope) - 0.5 * np.cos(cfg.slope)))


def _damped_reference(cfg, x0, m, t_end):
    """Two particles in the attractive branch with viscosity, by solve_ivp (rtol 1e-12)."""
    def rhs(_, y):
        x = y[:6].reshape(2, 3)
        v = y[6:].reshape(2, 3)
        d = x[1] - x[0]
        r = np.linalg.norm(d)
        f = float(forces.pair_force_magnitude(r, cfg))
        f0 = -f * d / r
        a = np.stack([f0, -f0]) / m[:, None] - cfg.gamma * v / m[:, None]
        return np.concatenate([v.ravel(), a.ravel()])
    y0 = np.concatenate([x0.ravel(), np.zeros(6)])
    sol = solve_ivp(rhs, (0, t_end), y0, rtol=1e-12, atol=1e-14, method="DOP853")
    return sol.y[:6, -1].reshape(2, 3)


@pytest.mark.parametrize("integrator, lo, hi", [("euler", 0.85, 1.2), ("heun", 1.8, 2.25),
                                                ("verlet", 1.8, 2.25)])
def test_measured_convergence_order(integrator, lo, hi):
    cfg = FREE.replace(gamma=0.01)
    m = np.array([0.007, 0.009])
    x0 = np.array([[0.0, 0.0, 0.0], [1.1, 0.3, 0.2]])  # r = 1.16, attractive branch only
    t_end = 1.0
    ref = _damped_reference(cfg, x0, m, t_end)
    dts = np.array([0.04, 0.02, 0.01, 0.005])
    err = []
    for dt in dts:
        sim = dem.Simulation(x0, np.full(2, 0.5), m, cfg, integrator=integrator, dt=float(dt))
        sim.step(int(round(t_end / dt)))
        err.append(np.abs(sim.positions - ref).max())
    slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert lo < slope < hi, (slope, err)


@pytest.mark.parametrize("factor, moves", [(0.999, False), (1.001, True)])
def test_mohr_coulomb_threshold(factor, moves):
    """Eqs. (7)-(9): a particle on the base with |F_shear| = M g sin(phi) stays when its
    threshold F_s + C' is just above the demand and goes when just below."""
    theta, m0, r = 0.15, 0.007, 0.5
    base = dem.DEMConfig(walls=False, cohesion_variation=0.0)
    mw = m0 * (1 + theta)
    depth = r  # a lone particle: its centre lies one radius below the column top
    demand = mw * base.g * np.sin(base.slope)
    p = base.k_p * theta * m0 * base.g * depth
    fs = (mw * base.g * np.cos(base.slope) - p) * np.tan(base.friction_angle)
    c_needed = demand / factor - fs  # threshold = demand / factor
    c_k0 = c_needed / np.exp(-base.k_c * theta) / (1 + base.cohesion_depth_gradient * depth)
    cfg = base.replace(c_k0=float(c_k0))
    x0 = np.array([[4.0, 2.0, 0.5 - mw * cfg.g * np.cos(cfg.slope) / cfg.wall_stiffness]])
    sim = dem.Simulation(x0, np.array([r]), np.array([m0]), cfg, integrator="euler")
    assert sim.depth[0] == pytest.approx(depth)
    sim.set_water_content(np.array([theta]))
    np.testing.assert_allclose(sim.threshold, demand / factor, rtol=1e-12)
    sim.step(20)
    assert bool(sim.mobile[0]) is moves
    moved = sim.positions[0, 0] - x0[0, 0]
    if moves:
        assert moved > 0 and sim.trigger_times[0] == 0.0
    else:
        assert moved == 0.0 and np.isinf(sim.trigger_times[0])
        assert np.all(sim.velocities == 0)


def test_friction_variation_is_standard_normal_per_step_and_particle():
    """rgn1, rgn2 of Section 3: N(0, 1), independent, fresh per step, fixed by the seed."""
    import taichi as ti
    from scipy import stats

    from dem import kernels, runtime

    runtime.init()

    def draw(seed, step, n=40000):
        out = ti.ndarray(ti.f64, shape=(2 * n,))
        kernels.sample_gaussians(seed, step, 8.0, out)
        return out.to_numpy().reshape(n, 2)

    a = draw(1, 10)
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1) < 0.01
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.02
    assert stats.kstest(a.ravel(), "norm").pvalue > 1e-3
    b = draw(1, 11)
    assert abs(np.corrcoef(a[:, 0], b[:, 0])[0, 1]) < 0.02
    assert np.array_equal(a, draw(1, 10)) and not np.array_equal(a, draw(2, 10))
