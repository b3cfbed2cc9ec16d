"""The particle physics as Taichi funcs: pure functions of their arguments, no scheduling.

Pair force (eqs. 10, 11 with the cutoff of eq. 16), walls, the water-dependent material (wet
mass, Mohr-Coulomb threshold, cohesion; eqs. 7, 8), dynamic friction and viscosity (eqs. 12,
13), the rest test of eq. (9) and the counter-based random numbers of Section 3.  ``pm`` is
the parameter pack (:data:`dem.state.Params`): ``pm.real[P.<NAME>]`` and the switches
``pm.switch[S.<NAME>] != 0`` of :mod:`dem.params`; per-particle arrays (``water``, ``const``)
are read only where a value is needed (the rest test's threshold is lazy).  The NumPy peers
the tests compare with are in :mod:`dem.forces`.  Where these funcs are applied per particle
and step: :mod:`dem.step`.
"""

import taichi as ti

from dem.base import CELL_NEAR_WALL, nodata_walls
from dem.params import P, S
from dem.state import vec3, vec4

# force laws (template argument ``kind``)
EQ10, EQ11 = 10, 11


# --------------------------------------------------------------------------- random numbers
@ti.func
def fmix32(h: ti.u32) -> ti.u32:
    """MurmurHash3 finaliser: the counter-based generator behind rgn1, rgn2 (Section 3)."""
    h ^= h >> 16
    h *= ti.u32(0x85EBCA6B)
    h ^= h >> 13
    h *= ti.u32(0xC2B2AE35)
    h ^= h >> 16
    return h


@ti.func
def uniform01(seed: ti.u32, step: ti.i64, i: ti.i32, salt: ti.u32) -> ti.f64:
    """U(0, 1) from a hash of (seed, step, particle, salt); never 0 or 1."""
    lo = ti.cast(step & ti.i64(0xFFFFFFFF), ti.u32)
    hi = ti.cast((step >> 32) & ti.i64(0xFFFFFFFF), ti.u32)
    h = fmix32(ti.cast(i, ti.u32) * ti.u32(0x9E3779B1) + salt)
    h = fmix32(h ^ (lo * ti.u32(0x85EBCA77) + ti.u32(0x27D4EB2F)))
    h = fmix32(h ^ (hi * ti.u32(0xC2B2AE3D) + seed))
    h = fmix32(h ^ seed)
    return (ti.cast(h, ti.f64) + 0.5) * (1.0 / 4294967296.0)


@ti.func
def gaussian_pair(seed: ti.u32, step: ti.i64, i: ti.i32, clip: ti.f64) -> ti.math.vec2:
    """Two independent N(0, 1) numbers (Box-Muller), clipped at +-clip."""
    u1 = uniform01(seed, step, i, ti.u32(1))
    u2 = uniform01(seed, step, i, ti.u32(2))
    rad = ti.sqrt(-2.0 * ti.log(u1))
    ang = 6.283185307179586 * u2
    return ti.math.vec2(ti.math.clamp(rad * ti.cos(ang), -clip, clip),
                        ti.math.clamp(rad * ti.sin(ang), -clip, clip))


# --------------------------------------------------------------------------- forces
@ti.func
def pair_force(d: vec3, ri: ti.f64, rj: ti.f64, sig0: ti.f64, lr0: ti.f64, k1: ti.f64,
               k2: ti.f64, kind: ti.template()) -> vec3:
    """F_ij on i from j, d = x_j - x_i (eq. 10 with sigma = D = ``sig0``, or eq. 11 with
    sigma = R_i + R_j), zero beyond the cutoff of eq. (16) (``lr0``, scaled by sigma / D for
    eq. 11): -k1 (r/sigma)^-2 d/r inside contact, +k2 (r/sigma)^-2 d/r outside, 0 at r = sigma.

    Branch-free (selects instead of ifs): the branches are unpredictable and cost 1.5x.
    """
    sigma = sig0
    lr = lr0
    if ti.static(kind == EQ11):
        sigma = ri + rj
        lr = lr0 * sigma
    r2 = ti.max(d.dot(d), 1e-100)  # coincident centres (and i itself) give 0, not NaN
    s2 = sigma * sigma
    c = s2 / (r2 * ti.sqrt(r2))  # (r / sigma)^-2 / r
    coef = ti.select(r2 < s2, -k1, ti.select(r2 > s2, k2, 0.0))
    coef = ti.select(r2 <= lr * lr, coef, 0.0)
    return coef * c * d


@ti.func
def wall_force(x: vec3, r: ti.f64, geo: vec4, code: ti.i32, pm: ti.template()) -> vec3:
    """Linear springs k_w * penetration: the base along its normal n (``geo`` = (n, h) of
    :func:`dem.base.surface`: R - h; on the plane z = 0, n = e_z), on the plane the up-slope
    wall x = 0, the side walls y = 0 and y = W (for x <= L_x) and, for a closed front,
    x = L_x; on a terrain the NODATA walls next to a cell of code CELL_NEAR_WALL."""
    f = vec3(0.0)
    kw = pm.real[P.KW]
    if pm.switch[S.BASE] != 0:
        pen = r - geo[3]
        if pen > 0.0:
            f += kw * pen * vec3(geo[0], geo[1], geo[2])
    if pm.switch[S.WALLS] != 0:
        pen = r - x[0]
        if pen > 0.0:
            f[0] += kw * pen
        if x[0] <= pm.real[P.LX]:
            pen = r - x[1]
            if pen > 0.0:
                f[1] += kw * pen
            pen = x[1] + r - pm.real[P.W]
            if pen > 0.0:
                f[1] -= kw * pen
            if pm.switch[S.OPEN] == 0:
                pen = x[0] + r - pm.real[P.LX]
                if pen > 0.0:
                    f[0] -= kw * pen
    if code == CELL_NEAR_WALL:
        f += nodata_walls(x, r, pm)
    return f


@ti.func
def theta_at(i: ti.i32, step: ti.i64, wstep: ti.i64, water: ti.template(),
             pm: ti.template()) -> ti.f64:
    """theta_i(t) = max(theta_i + rate_i (t - t_set), 0) at t = step dt, t_set = wstep dt
    (0 without water): the water content interpolated in time within an exchange interval."""
    th = 0.0
    if pm.switch[S.WATER] != 0:
        wi = water[i]
        th = ti.max(wi[0] + wi[1] * (ti.cast(step - wstep, ti.f64) * pm.real[P.DT]), 0.0)
    return th


@ti.func
def wet_mass(i: ti.i32, th: ti.f64, const: ti.template()) -> ti.f64:
    """M_i = m_i (1 + theta_i) (eq. 7)."""
    return const[i][0] * (1.0 + th)


@ti.func
def friction_resistance(i: ti.i32, th: ti.f64, m_wet: ti.f64, cosl: ti.f64,
                        const: ti.template(), pm: ti.template()) -> ti.f64:
    """F_s = max(M g cos - p - p0, 0) tan(phi') with the pore pressure p = k_p theta m g z,
    ``cosl`` the cosine of the local slope (cos(phi) on the plane; eqs. 7, 8; as
    ``dem.forces``) and p0 a fixed pore-pressure force per particle (0 unless set by
    :meth:`dem.Simulation.set_pore_pressure`)."""
    ci = const[i]
    p = pm.real[P.KP] * th * ci[0] * pm.real[P.G] * ci[1]
    return ti.max(m_wet * pm.real[P.G] * cosl - p - ci[3], 0.0) * pm.real[P.TANF]


@ti.func
def cohesion(i: ti.i32, th: ti.f64, const: ti.template(), pm: ti.template()) -> ti.f64:
    """C' = c_k exp(-k_c theta) (below eq. 7)."""
    return const[i][2] * ti.exp(-pm.real[P.KC] * th)


@ti.func
def mc_threshold(i: ti.i32, th: ti.f64, m_wet: ti.f64, cosl: ti.f64, const: ti.template(),
                 pm: ti.template()) -> ti.f64:
    """F_s + C' of eqs. (7)-(9)."""
    return friction_resistance(i, th, m_wet, cosl, const, pm) + cohesion(i, th, const, pm)


@ti.func
def friction_coefficient(h: ti.f64, r: ti.f64, th: ti.f64, i: ti.i32, step: ti.i64,
                         seed: ti.u32, pm: ti.template()) -> ti.f64:
    """mu_D of eq. (13) for a particle touching the base (distance h <= R + gap along the
    base normal; h = z on the plane), else 0, with
    mu_d = mu_d0 (1 + 0.1 rgn1), mu_dlow = mu_dlow0 (1 + 0.1 rgn2) drawn for (step, particle)
    and w = exp(-k_theta theta)."""
    mu = 0.0
    if pm.switch[S.FRIC] != 0 and pm.switch[S.BASE] != 0 and h <= r + pm.real[P.GAP]:
        w = ti.exp(-pm.real[P.KTH] * th)
        gs = gaussian_pair(seed, step, i, pm.real[P.GCLIP])
        mu_d = pm.real[P.MUD0] * (1.0 + pm.real[P.FVAR] * gs[0])
        mu_l = pm.real[P.MUL0] * (1.0 + pm.real[P.FVAR] * gs[1])
        mu = mu_d * w + mu_l * (1.0 - w)
    return mu


@ti.func
def tangential(a: vec3, n: vec3) -> vec3:
    """a - (a . n) n: the part of ``a`` along the base ((a_x, a_y, 0) on the plane)."""
    return a - a.dot(n) * n


@ti.func
def velocity_forces(v: vec3, mu: ti.f64, m: ti.f64, n: vec3, gn: ti.f64,
                    pm: ti.template()) -> vec3:
    """Acceleration of dynamic friction (eq. 13, coefficient ``mu``, normal load per unit
    mass ``gn`` = |g . n| = g cos(local slope)) and viscosity (eq. 12).

    Friction opposes the velocity along the base (normal n); its velocity change per step is
    capped at that speed, so it can stop a particle but never reverse it.
    """
    a = -pm.real[P.GAMMA] / m * v
    if mu > 0.0:
        vt = tangential(v, n)
        speed = ti.sqrt(vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2])
        if speed > 0.0:
            mag = ti.min(mu * gn, speed / pm.real[P.DT])
            a -= mag * vt / speed
    return a


@ti.func
def predict(x: vec3, v: vec3, a: vec3, dt: ti.f64) -> vec3:
    """r(t + dt) = r + v dt + a dt^2 / 2 (eq. 15, also velocity Verlet)."""
    return x + v * dt + 0.5 * dt * dt * a



@ti.func
def at_rest(fshear: vec3, v: vec3, n: vec3, cosl: ti.f64, i: ti.i32, th: ti.f64,
            m_wet: ti.f64, const: ti.template(), water: ti.template(), step: ti.i64,
            pm: ti.template()) -> ti.i32:
    """Eq. (9): |F_i| < F_s + C' and |v| < v_d, with F_i's part along the base (normal n; the
    (x, y) part on the plane) and the local slope's cosine ``cosl`` in F_s, at ``step``.

    The threshold (eqs. 7, 8) is evaluated only for a particle slower than v_d, and not at all
    while the demand is below the host's lower bound of it (``water[i][2]``, valid up to step
    ``water[i][3]``): the decision is the same, only the exp of C' is saved. An infinite
    bound holds the particle at rest at any speed up to its step (``dem.Simulation.hold``).
    """
    rest = 0
    if pm.switch[S.TRIG] != 0 and v.norm() < pm.real[P.VD]:
        ft = tangential(fshear, n)
        fs = ti.sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2])
        wi = water[i]
        if ti.cast(step, ti.f64) <= wi[3] and fs < wi[2]:
            rest = 1
        elif fs < mc_threshold(i, th, m_wet, cosl, const, pm):
            rest = 1
    elif pm.switch[S.TRIG] != 0:  # a held particle rests at any speed (an infinite bound)
        wi = water[i]
        if wi[2] == ti.math.inf and ti.cast(step, ti.f64) <= wi[3]:
            rest = 1
    return rest
