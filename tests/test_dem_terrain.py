"""The base as a height field (issue #14, particle side): dem.terrain.HeightField, the base
contact on the local surface (eqs. 7, 9, 13 with the local normal), the plane as its special
case, leaving the domain, NODATA walls and holes, dem.initial.on_terrain."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import dem
from dem import effective, stability
from dem.terrain import HeightField

KW = 1.0  # Table-1 wall spring


def _on_surface(field, x, y, r, m, g=1.0, kw=KW):
    """A centre at (x, y) resting on the base: the spring carries the normal load m g n_z."""
    n = field.normal(x, y)
    pen = m * g * n[2] / kw
    return np.array([x, y, float(field.height(x, y)) + (r - pen) / n[2]])


def _start(sim, velocities):
    st = sim.state()
    st["velocities"] = np.asarray(velocities, dtype=np.float64)
    sim.load_state(st)


# ----------------------------------------------------------------------------- HeightField
def test_interpolation_is_exact_on_bilinear_data_with_its_normal():
    a, b, c, d = 0.7, -0.31, 0.45, 0.013
    x0, y0, h = -3.0, 2.0, 0.5
    xc = x0 + h * np.arange(9)
    yc = y0 + h * np.arange(7)
    z = a + b * xc[None, :] + c * yc[:, None] + d * xc[None, :] * yc[:, None]
    f = HeightField(x0, y0, h, z)
    xmin, xmax, ymin, ymax = f.extent
    assert (xmin, xmax, ymin, ymax) == (x0 - h / 2, x0 + 8.5 * h, y0 - h / 2, y0 + 6.5 * h)
    rng = np.random.default_rng(1)
    x = rng.uniform(xmin, xmax, 500)  # the border half cells (extrapolated patches) included
    y = rng.uniform(ymin, ymax, 500)
    np.testing.assert_allclose(f.height(x, y), a + b * x + c * y + d * x * y, atol=1e-12)
    zx, zy = b + d * y, c + d * x
    np.testing.assert_allclose(f.gradient(x, y), np.stack([zx, zy], axis=1), atol=1e-12)
    n = f.normal(x, y)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)
    assert np.all(n[:, 2] > 0)
    # perpendicular to both tangent vectors (1, 0, z_x), (0, 1, z_y)
    np.testing.assert_allclose(n[:, 0] + n[:, 2] * zx, 0.0, atol=1e-13)
    np.testing.assert_allclose(n[:, 1] + n[:, 2] * zy, 0.0, atol=1e-13)
    # the tangent-plane distance is exact for a plane: a point 0.3 along the normal
    p = np.stack([x, y, f.height(x, y)], axis=1) + 0.3 * n
    planar = HeightField.planar(25.0, 40.0, 9, 7, h, x0, y0)
    npl = planar.normal(x, y)
    q = np.stack([x, y, planar.height(x, y)], axis=1) + 0.3 * npl
    np.testing.assert_allclose(planar.distance(q), 0.3, atol=1e-12)
    assert np.all(np.abs(f.distance(p) - 0.3) < 0.3 * d**2 * 50)  # curved: second order


def test_planar_and_flat_fields():
    f = HeightField.planar(60.0, 30.0, 5, 4, 2.0, 1.0, -1.0, z0=3.0)
    x, y = np.array([1.0, 4.0, 8.3]), np.array([-1.0, 2.5, 4.0])
    t = math.tan(math.radians(60.0))
    a = math.radians(30.0)
    np.testing.assert_allclose(f.height(x, y), 3.0 - t * ((x - 1) * math.cos(a) + (y + 1)
                                                         * math.sin(a)), atol=1e-12)
    # the normal leans down-slope: its horizontal part points along the azimuth
    n = f.normal(x, y)
    np.testing.assert_allclose(n[:, :2] / np.linalg.norm(n[:, :2], axis=1)[:, None],
                               np.tile([math.cos(a), math.sin(a)], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(n[:, 2], 0.5, atol=1e-12)  # cos 60
    assert f.min_cos() == pytest.approx(0.5, abs=1e-12)
    g = HeightField.flat(3, 3, 1.0)
    assert np.all(g.z == 0) and g.min_cos() == 1.0


def test_bad_inputs_are_refused_by_name():
    z = np.zeros((3, 4))
    for kw, text in (({"cellsize": 0.0}, "HeightField.cellsize=0.0"),
                     ({"cellsize": -1.0}, "HeightField.cellsize=-1.0"),
                     ({"cellsize": math.nan}, "HeightField.cellsize=nan"),
                     ({"x0": math.inf}, "HeightField.x0=inf"),
                     ({"nodata": "lake"}, "HeightField.nodata='lake'")):
        args = {"x0": 0.0, "y0": 0.0, "cellsize": 1.0, "z": z, **kw}
        with pytest.raises(ValueError, match=text.replace("(", r"\(").replace(".", r"\.")):
            HeightField(**args)
    bad = z.copy()
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"HeightField\.z\[2, 1\]=inf is not finite"):
        HeightField(0.0, 0.0, 1.0, bad)
    for shape in ((4,), (1, 5), (5, 1), (2, 2, 2)):
        with pytest.raises(ValueError, match=r"HeightField\.z has shape"):
            HeightField(0.0, 0.0, 1.0, np.zeros(shape))
    with pytest.raises(ValueError, match="no valid height"):
        HeightField(0.0, 0.0, 1.0, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match=r"DEMConfig\.terrain"):
        dem.DEMConfig(terrain=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="slope_deg"):
        HeightField.planar(90.0, 0.0, 3, 3, 1.0)
    # NODATA walls are felt from the 8 neighbour cells: a radius above the cell is refused
    walls = np.zeros((4, 4))
    walls[0, 0] = np.nan
    cfg = dem.DEMConfig(terrain=HeightField(0.0, 0.0, 0.4, walls))
    with pytest.raises(ValueError, match="radii has max 0.5 > terrain cellsize 0.4"):
        dem.Simulation(np.array([[0.6, 0.6, 0.6]]), [0.5], [0.007], cfg)


# ----------------------------------------------------------------------------- dynamics
def _bowl_period(h, amp=4.0, rb=100.0, r=0.05, m=1.0, dt=2e-3, every=250):
    """The measured period of a particle released at rest at x = amp on the bilinear bowl
    z = (x^2 + y^2) / (2 rb) sampled with cell h (y = 0 in the middle of a patch row)."""
    c = h * (np.arange(2 * int(round(6.0 / h)) + 1) - round(6.0 / h))
    cy = h * (np.arange(8) - 3.5)
    field = HeightField(c[0], cy[0], h, (c[None, :] ** 2 + cy[:, None] ** 2) / (2.0 * rb))
    kw = 1e3  # stiff base: normal frequency 31.6 >> the pendulum's 0.1
    cfg = dem.DEMConfig(terrain=field, friction=False, gamma=0.0, triggering=False,
                        water=False, wall_stiffness=kw)
    p = _on_surface(field, amp, 0.0, r, m, kw=kw)
    sim = dem.Simulation(p[None], [r], [m], cfg, integrator="verlet", dt=dt)
    xs = [p[0]]
    for _ in range(int(1.3 * 2 * math.pi * math.sqrt(rb) / (dt * every))):
        sim.step(every)
        xs.append(sim.positions[0, 0])
    assert abs(sim.positions[0, 1]) < 1e-9 and sim.left_count == 0
    xs = np.array(xs)
    t = np.arange(len(xs)) * every * dt
    k = np.flatnonzero(np.sign(xs[:-1]) != np.sign(xs[1:]))  # x = A cos(w t): zero crossings
    tz = t[k] - xs[k] * (t[k + 1] - t[k]) / (xs[k + 1] - xs[k])
    return tz[2] - tz[0]


def test_frictionless_particle_in_a_bowl_has_the_pendulum_period():
    """z = (x^2 + y^2) / (2 R_b), R_b = 100, g = 1: small oscillations of a point mass sliding
    on it have the period 2 pi sqrt(R_b / g).  Tolerance 0.2 % at cell h = 1/8, amplitude
    A = 4: the bilinear interpolant's slope is piecewise constant along the path, which
    lengthens the period by ~0.045 h / A (measured 8.9e-3, 3.3e-3, 1.4e-3 at h / A = 1/8,
    1/16, 1/32: first order), plus the finite amplitude (+A^2 / (4 R_b^2) = 4e-4) and the
    centre riding r = 0.05 above the surface (-r / (2 R_b) = -2.5e-4); the error must shrink
    with h."""
    exact = 2 * math.pi * math.sqrt(100.0 / 1.0)
    fine = _bowl_period(0.125)
    coarse = _bowl_period(0.25)
    assert fine == pytest.approx(exact, rel=2e-3)
    assert abs(fine - exact) < 0.6 * abs(coarse - exact)


@pytest.mark.parametrize("azimuth", [0.0, 123.0])
def test_sliding_on_a_tilted_dem_follows_eq19_down_the_steepest_descent(azimuth):
    """Gravity vertical, the DEM tilted 35 deg, friction mu_D = 0.3 (no variation) and
    viscosity: the velocity along the steepest descent is eq. (19) with phi = the tilt."""
    phi, mu, m = 35.0, 0.3, 0.007
    field = HeightField.planar(phi, azimuth, 30, 30, 1.0, -15.0, -15.0, z0=20.0)
    cfg = dem.DEMConfig(terrain=field, triggering=False, water=False, mu_d0=mu,
                        friction_variation=0.0)
    p = _on_surface(field, 0.0, 0.0, 0.5, m)
    sim = dem.Simulation(p[None], [0.5], [m], cfg, integrator="verlet", dt=1e-3)
    a, f = math.radians(azimuth), math.radians(phi)
    t1 = np.array([math.cos(a) * math.cos(f), math.sin(a) * math.cos(f), -math.sin(f)])
    t2 = np.array([-math.sin(a), math.cos(a), 0.0])
    ref = dem.DEMConfig(slope_deg=phi)
    for k in range(1, 6):
        sim.step(1000)
        v = sim.velocities[0]
        expect = effective.velocity(float(k), 0.0, m, mu, ref)
        assert v @ t1 == pytest.approx(expect, rel=1e-3)  # measured 1.7e-4
        assert abs(v @ t2) < 1e-12
    assert float(effective.velocity(5.0, 0.0, m, mu, ref)) > 0.1  # it really slides


def _frame(phi_deg, az_deg):
    f, a = math.radians(phi_deg), math.radians(az_deg)
    t1 = np.array([math.cos(a) * math.cos(f), math.sin(a) * math.cos(f), -math.sin(f)])
    t2 = np.array([-math.sin(a), math.cos(a), 0.0])
    return np.stack([t1, t2, np.cross(t1, t2)])  # rows: plane x, y, z in the global frame


@pytest.mark.parametrize(("azimuth", "integrator"), [(0.0, "euler"), (130.0, "heun")])
def test_planar_dem_gives_the_plane_frame_trajectories_turned(azimuth, integrator):
    """A small block on the plane frame (slope 60 deg, tilted gravity) and on a planar DEM
    tilted 60 deg (vertical gravity): the same trajectories up to the rotation, to round-off
    (1e-9; both integrate the same equations, only the frame differs).  Cohesion c_k0 =
    0.004 holds a few particles at first, which their neighbours later set moving (rest test,
    the cached base frame of resting particles and its invalidation all take part)."""
    pos, radii, masses = dem.initial.simulation1(4, 3, 3, seed=3)
    common = {"walls": False, "water": False, "c_k0": 0.004, "cohesion_variation": 0.0,
              "cohesion_depth_gradient": 0.0}
    plane = dem.Simulation(pos, radii, masses, dem.DEMConfig(slope_deg=60.0, **common),
                           integrator=integrator, seed=5)
    field = HeightField.planar(60.0, azimuth, 40, 40, 1.0, -20.0, -20.0, z0=5.0)
    rot = _frame(60.0, azimuth)
    origin = np.array([0.0, 0.0, float(field.height(0.0, 0.0))])
    glob = dem.Simulation(origin + pos @ rot, radii, masses,
                          dem.DEMConfig(terrain=field, **common), integrator=integrator, seed=5)
    moving = []
    for _ in range(3):
        plane.step(100)
        glob.step(100)
        moving.append(int(plane.mobile.sum()))
        back = (glob.positions - origin) @ rot.T
        np.testing.assert_allclose(back, plane.positions, atol=1e-9, rtol=0)
        np.testing.assert_allclose(glob.velocities @ rot.T, plane.velocities, atol=1e-9,
                                   rtol=0)
        np.testing.assert_array_equal(glob.mobile, plane.mobile)
    assert 0 < moving[0] < moving[-1] and np.abs(plane.velocities).max() > 1e-3


def test_leaving_the_extent_and_holes_are_counted_and_frozen():
    z = np.zeros((6, 12))
    z[3, 6] = np.nan  # a hole in row y = 3 at x in [5.5, 6.5]
    field = HeightField(0.0, 0.0, 1.0, z, nodata="hole")
    cfg = dem.DEMConfig(terrain=field, friction=False, gamma=0.0, triggering=False,
                        water=False)
    r, m = 0.5, 0.007
    x = np.array([_on_surface(field, 2.0, 3.0, r, m),  # A: into the hole
                  _on_surface(field, 9.0, 1.0, r, m),  # B: out through x = 11.5
                  _on_surface(field, 2.0, 5.0, r, m),  # C: at rest
                  _on_surface(field, 6.95, 3.0, r, m)])  # D: at rest beside the hole
    sim = dem.Simulation(x, np.full(4, r), np.full(4, m), cfg, integrator="verlet")
    _start(sim, [[1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], [0, 0, 0]])
    sim.step(4000)
    np.testing.assert_array_equal(sim.left_domain, [True, True, False, False])
    assert sim.left_count == 2
    p, v = sim.positions, sim.velocities
    assert 5.5 <= p[0, 0] < 5.5 + 2e-3 and 11.5 <= p[1, 0] < 11.5 + 2e-3
    assert np.all(v[:2] == 0) and not sim.mobile[:2].any()
    # frozen, no forces: D (1.45 from A, within L_r) feels nothing from the removed A
    np.testing.assert_array_equal(sim.pair_forces()[3], 0.0)
    before = sim.positions
    sim.step(500)
    np.testing.assert_array_equal(sim.positions[:2], before[:2])
    ke = 0.5 * m * (sim.velocities[2:] ** 2).sum()
    assert sim.kinetic_energy() == pytest.approx(ke, abs=1e-300)
    # the state carries it
    other = dem.Simulation(x, np.full(4, r), np.full(4, m), cfg, integrator="verlet")
    other.load_state(sim.state())
    np.testing.assert_array_equal(other.left_domain, sim.left_domain)
    sim.step(50)
    other.step(50)
    np.testing.assert_array_equal(other.positions, sim.positions)


def test_nodata_walls_reflect_at_faces_and_corners():
    z = np.zeros((8, 12))
    z[:, 8] = np.nan  # a straight wall x in [7.5, 8.5] made of 8 cells
    z[6, 3] = np.nan  # a pillar [2.5, 3.5] x [5.5, 6.5]
    field = HeightField(0.0, 0.0, 1.0, z)
    assert field.has_walls
    cfg = dem.DEMConfig(terrain=field, gravity=False, base=False, friction=False, gamma=0.0,
                        triggering=False, water=False)
    # A meets the wall where two of its cells join (y = 2.5 at mid-contact); B hits the
    # pillar's corner (2.5, 5.5) along the diagonal
    x = np.array([[5.0, 2.5 - 0.4 - 0.0135, 1.0], [1.0, 4.0, 1.0]])
    va = [0.5, 0.1, 0.0]
    vb = [0.5 / math.sqrt(2), 0.5 / math.sqrt(2), 0.0]
    sim = dem.Simulation(x, [0.5, 0.5], [0.007, 0.007], cfg, integrator="verlet")
    _start(sim, [va, vb])
    sim.step(8000)
    v = sim.velocities
    np.testing.assert_allclose(v[0], [-0.5, 0.1, 0.0], atol=1e-3)
    assert v[0, 1] == pytest.approx(0.1, abs=1e-12)  # faces push along x only: no corner
    np.testing.assert_allclose(v[1], [-vb[0], -vb[1], 0.0], atol=1e-3)
    assert sim.positions[0, 0] < 7.0 and sim.left_count == 0


def test_stability_and_memory_account_for_the_terrain():
    walls = np.zeros((5, 6))
    walls[0, 0] = np.nan
    plane = dem.DEMConfig()
    with_walls = dem.DEMConfig(terrain=HeightField(0.0, 0.0, 1.0, walls))
    holes = dem.DEMConfig(terrain=HeightField(0.0, 0.0, 1.0, walls, nodata="hole"))
    b0 = stability.max_stable_dt(plane, 0.005, 1.0, "verlet")
    b1 = stability.max_stable_dt(with_walls, 0.005, 1.0, "verlet")
    b2 = stability.max_stable_dt(holes, 0.005, 1.0, "verlet")
    assert b1.k_max == 2.0 and b0.k_max == b2.k_max == 1.0
    assert b1.oscillator == pytest.approx(b0.oscillator / math.sqrt(2.0), rel=1e-15)
    pos = np.array([[2.0, 2.0, 0.6], [3.0, 2.0, 0.6]])
    a = dem.Simulation(pos, [0.5, 0.5], [0.007, 0.007], dem.DEMConfig(walls=False))
    b = dem.Simulation(pos, [0.5, 0.5], [0.007, 0.007], holes)
    # the patch coefficients (4 f64 per patch), the cell codes (1 i32 per cell) and the
    # cached base frame (4 f64 per particle) instead of the plane's 1-element placeholders
    assert b.memory_bytes() - a.memory_bytes() == (4 * 5 * 32 + 5 * 6 * 4 + 2 * 32) - (
        32 + 4 + 32)


def test_kernel_surface_matches_numpy_on_a_curved_field():
    """The kernels' local slope (in F_s of eq. 7) equals HeightField.normal's n_z."""
    rng = np.random.default_rng(4)
    field = HeightField(0.0, 0.0, 1.0, rng.uniform(0.0, 2.0, (7, 9)))
    x = np.stack([rng.uniform(0.0, 8.0, 30), rng.uniform(0.0, 6.0, 30),
                  np.full(30, 9.0)], axis=1)
    x[:, 0] = np.sort(x[:, 0]) + np.arange(30) * 1e-3  # keep them apart
    x[:, 2] += 1.5 * np.arange(30)
    cfg = dem.DEMConfig(terrain=field, water=False)
    sim = dem.Simulation(x, np.full(30, 0.5), np.full(30, 0.007), cfg)
    np.testing.assert_allclose(sim.material()[:, 1], sim.threshold, rtol=1e-12)


# ----------------------------------------------------------------------------- on_terrain
def test_on_terrain_on_a_planar_dem_is_simulation1_turned():
    field = HeightField.planar(60.0, 0.0, 20, 12, 1.0, z0=30.0)
    release = np.zeros(field.shape, dtype=bool)
    release[2:7, 4:7] = True  # 3 cells along x = 6 along the 60 deg slope, 5 across
    thick = 3.0 / math.cos(math.radians(60.0))  # vertical, for 3 layers normal to the slope
    pos, radii, masses, column, depth = dem.initial.on_terrain(field, thick, release,
                                                               jitter=0.0, seed=7)
    ref, rr, mr = dem.initial.simulation1(6, 5, 3, seed=7, jitter=0.0)
    assert len(pos) == len(ref) == 90
    np.testing.assert_array_equal(masses, mr)
    rot = _frame(60.0, 0.0)
    back = (pos - pos[0]) @ rot.T + ref[0]
    np.testing.assert_allclose(back, ref, atol=1e-9)
    np.testing.assert_allclose(field.distance(pos), ref[:, 2], atol=1e-9)  # layers at R, R + s
    ix, iy = field.cell_index(pos[:, 0], pos[:, 1])
    np.testing.assert_array_equal(column, iy * field.nx + ix)
    zb = field.height(pos[:, 0], pos[:, 1])
    np.testing.assert_allclose(depth, zb + thick - pos[:, 2], atol=1e-12)
    assert depth.min() > 0
    # jittered: the same masses, no pair closer than 0.7 D, none closer than R to the base
    p2, _, m2, _, _ = dem.initial.on_terrain(field, thick, release, seed=7)
    np.testing.assert_array_equal(m2, mr)
    d = np.linalg.norm(p2[:, None] - p2[None], axis=-1) + np.eye(len(p2)) * 9
    assert d.min() >= 0.7 and field.distance(p2).min() >= 0.5 - 1e-12


def test_on_terrain_refusals():
    field = HeightField.flat(6, 5, 1.0)
    rel = np.ones(field.shape, dtype=bool)
    with pytest.raises(ValueError, match=r"release has shape \(4, 6\)"):
        dem.initial.on_terrain(field, 2.0, rel[:4])
    with pytest.raises(ValueError, match="release area is empty"):
        dem.initial.on_terrain(field, 2.0, np.zeros(field.shape, dtype=bool))
    with pytest.raises(ValueError, match=r"thickness has shape \(2, 2\)"):
        dem.initial.on_terrain(field, np.ones((2, 2)), rel)
    with pytest.raises(ValueError, match=r"thickness\[0, 0\]=-1.0"):
        dem.initial.on_terrain(field, -1.0, rel)
    with pytest.raises(ValueError, match="max_particles=10"):
        dem.initial.on_terrain(field, 2.0, rel, max_particles=10)
    holes = field.z.copy()
    holes[:, :] = np.nan
    holes[0, 0] = 0.0
    masked = HeightField(0.0, 0.0, 1.0, holes)
    only_nodata = np.zeros(field.shape, dtype=bool)
    only_nodata[2, 2] = True
    with pytest.raises(ValueError, match="release area is empty"):
        dem.initial.on_terrain(masked, 2.0, only_nodata)


def test_fill_every_cell_puts_a_particle_in_each_release_cell_the_lattice_misses():
    """A thin layer on a curved slope: the lattice (in the release area's mean plane) leaves
    some release cells empty; fill_every_cell adds one particle at the centre of each such
    cell that holds a sphere, mid-way up its layer, after the lattice's own (which stay bit
    for bit), and keeps every pair at least min_fraction D apart."""
    y, x = np.mgrid[0:12, 0:16] * 2.0
    z = 40.0 - 0.9 * x + 0.02 * (x - 16.0) ** 2 + 0.05 * (y - 11.0) ** 2
    field = HeightField(0.0, 0.0, 2.0, z)
    release = np.ones(field.shape, dtype=bool)
    nz = field.normal(*np.meshgrid(*field.centres()))[..., 2].reshape(-1)
    thick = np.full(field.shape, 1.3)  # one to two layers, as a runout chain's thin soils
    base = dem.initial.on_terrain(field, thick, release, seed=3)
    filled = dem.initial.on_terrain(field, thick, release, seed=3, fill_every_cell=True)
    n = len(base[0])
    for a, b in zip(base, filled, strict=True):
        np.testing.assert_array_equal(b[:n], a)  # the lattice's particles are unchanged
    empty_before = np.setdiff1d(np.arange(field.nx * field.ny), base[3])
    holds = 1.3 >= 1.0 / nz  # a sphere of R = 0.5 fits between surface and top
    assert empty_before.size and holds[empty_before].any()
    column_after = set(filled[3].tolist())
    assert all(c in column_after for c in empty_before[holds[empty_before]])
    new = filled[0][n:]
    assert len(new) == int(holds[empty_before].sum())
    zb = field.height(new[:, 0], new[:, 1])
    n_new = field.normal(new[:, 0], new[:, 1])[:, 2]
    assert ((new[:, 2] - zb) * n_new >= 0.5 - 1e-12).all()  # R from the surface along n
    assert (new[:, 2] <= zb + 1.3 - 0.5 / n_new + 1e-12).all()  # and below the layer's top
    assert not len(cKDTree(filled[0]).query_pairs(0.7 * 1.0))
