"""Taichi kernels of the particle model: one fused gather loop per time step.

Every kernel takes its data as ndarray arguments, so all :class:`dem.Simulation` instances share
the compiled code.  State arrays are double-buffered, shape (2, N): a step reads slot ``p`` and
writes slot ``1 - p``; each particle sums its own neighbours' forces (gather, no atomics), so the
result does not depend on the thread count or schedule.

Per step and particle (eq. 12): F = M g_vec + sum_j F_ij (eq. 10/11 within eq. 16) + walls
+ F_d (eq. 13, on the base) - gamma v.  Triggering (eqs. 7, 9): a particle is at rest when the
in-plane part of gravity + pair forces is below its Mohr-Coulomb threshold and |v| < v_d;
resting particles keep x and have v = 0.  The water content is linear in time between two
uploads (theta_i + rate_i (t - t_set), clipped at 0) and the material (wet mass M, threshold
F_s + C' with pore pressure and cohesion, mu_D weight; eqs. 7, 8, 13) is evaluated from it per
particle and step, lazily: the threshold only for a particle slower than v_d whose demand is
not below the host's lower bound, the mu_D weight only on the base.

Heun (eq. 15) and velocity Verlet need the forces at the new positions r(t + dt) of the
neighbours.  Both store the acceleration a(t) of every particle; a first pass writes every
r' = r + v dt + a dt^2 / 2 into the new buffer and the gather reads it from there.

Three paths: serial runs many steps in one kernel call with serial loops; threads (CPU default
from 1500 particles) runs many steps, and the neighbour rebuilds between them, in one call on
every worker thread, which share each phase's particles in chunks and wait for each other
between phases (ticket and gate counters, :func:`run`);
parallel (GPU default) runs one step per call with parallel loops.  Each particle gathers its own
forces on every path, so each path is deterministic, and the threads path gives the same bits
for any thread count and chunking.  Across paths the results agree to round-off only: each path
is compiled on its own and LLVM's fast-math contractions and vectorised reductions may differ
(measured: Simulation 1's serial and threads runs part at the 16th digit after 460 steps).
"""


import taichi as ti

vec3 = ti.types.vector(3, ti.f64)
vec4 = ti.types.vector(4, ti.f64)
ivec3 = ti.types.vector(3, ti.i32)

# integrators / forces (template arguments)
EULER, HEUN, VERLET = 0, 1, 2
EQ10, EQ11 = 10, 11

# layout of the params array
P_DT = 0
P_GX = 1  # gravity acceleration vector (x, y, z) in the plane frame
P_GY = 2
P_GZ = 3
P_K1 = 4
P_K2 = 5
P_D = 6
P_LR = 7  # eq10: L_r; eq11: L_r / D (scale of R_i + R_j)
P_GAMMA = 8
P_MUD0 = 9
P_MUL0 = 10
P_FVAR = 11
P_GCOS = 12  # g cos(phi): normal load per unit mass in eq. (13)
P_VD = 13
P_KW = 14
P_LX = 15
P_W = 16
P_GAP = 17
P_BASE = 18
P_WALLS = 19
P_OPEN = 20
P_TRIG = 21
P_FRIC = 22
P_HALF_SKIN2 = 23
P_GCLIP = 24
P_REUSE = 25  # 1: reuse unchanged pair-force sums (bit-neutral), 0: always recompute
P_WATER = 26  # 1: theta enters eqs. (7), (8), (13); 0: dry (M = m, p = 0, C' = c_k, w = 1)
P_G = 27  # g
P_COS = 28  # cos(phi)
P_TANF = 29  # tan(phi')
P_KP = 30  # k_p of eq. (8)
P_KC = 31  # k_c of C' = c_k exp(-k_c theta)
P_KTH = 32  # k_theta of eq. (13)
N_PARAMS = 33

# water array: per particle (theta_i at step ``wstep``, d theta_i / dt, lb, s_lb): theta is
# linear in time; lb <= F_s + C' at every step <= s_lb (a host-side bound that lets resting
# particles skip the exp of C'; lb = -1, s_lb = -1 when there is none)
# const array: per particle (dry mass m, depth below the initial surface z, cohesion c_k)

# flags array (i64): flags[F_REBUILD] = the first step whose new positions left the skin
# (the list must be rebuilt after it), NO_REBUILD while none has
F_REBUILD = 0
N_FLAGS = 1
NO_REBUILD = 2**62

# step paths (template argument of run)
SERIAL, THREADS, PARALLEL = 0, 1, 2

# tickets array (i64) of the threads path: next ticket, finished tickets, chunks per phase,
# entries (loop iterations that start a worker: enough for Taichi to hand one to every thread),
# stop (1 once the run is over: every worker leaves), gate (phases opened: phase g may start
# once gate > g), list builds done in the call, longest list of the last scan, steps done,
# the packed length, and a ring of phase plans (phase g's at T_PLAN + g % N_PLANS, coded as
# step * 16 + kind)
T_NEXT = 0
T_DONE = 1
T_CHUNKS = 2
T_ENTRIES = 3
T_STOP = 4
T_GATE = 5
T_BUILDS = 6
T_NEED = 7
T_STEPS = 8
T_TOTAL = 9
T_PLAN = 10
N_PLANS = 4
N_TICKETS = T_PLAN + N_PLANS
# phase kinds of the threads path: the step's phases (Heun/Verlet: r', then the body), the
# neighbour rebuild in 5 phases (cells, sort, scan, offsets, packing), stop
PH_STEP0, PH_STEP1 = 0, 1
PH_CELLS, PH_SORT, PH_SCAN, PH_OFFSETS, PH_PACK = 2, 3, 4, 5, 6
PH_STOP = 15

# spatial hash: cells of side reach; slot = (c_x + H2 c_y + H3 c_z) mod 2^bits (primes of
# Teschner et al. 2003 for y and z).  x enters unmultiplied, so the ROW = 3 cells c_x - 1 ..
# c_x + 1 of a row are consecutive slots and their particles one contiguous run of the
# slot-sorted order.
ROW = 3
H2, H3 = 19349663, 83492791

arr_v = ti.types.ndarray(dtype=vec3, ndim=1)
arr_v2 = ti.types.ndarray(dtype=vec3, ndim=2)
arr_iv = ti.types.ndarray(dtype=ivec3, ndim=1)
arr_w = ti.types.ndarray(dtype=vec4, ndim=1)
arr_f = ti.types.ndarray(dtype=ti.f64, ndim=1)
arr_i = ti.types.ndarray(dtype=ti.i32, ndim=1)
arr_i2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
arr_l = ti.types.ndarray(dtype=ti.i64, ndim=1)
arr_l2 = ti.types.ndarray(dtype=ti.i64, ndim=2)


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
def wall_force(x: vec3, r: ti.f64, prm: ti.template()) -> vec3:
    """Linear springs k_w * penetration from the base z = 0, the up-slope wall x = 0, the side
    walls y = 0 and y = W (for x <= L_x) and, for a closed front, x = L_x."""
    f = vec3(0.0)
    kw = prm[P_KW]
    if prm[P_BASE] > 0.5:
        pen = r - x[2]
        if pen > 0.0:
            f[2] += kw * pen
    if prm[P_WALLS] > 0.5:
        pen = r - x[0]
        if pen > 0.0:
            f[0] += kw * pen
        if x[0] <= prm[P_LX]:
            pen = r - x[1]
            if pen > 0.0:
                f[1] += kw * pen
            pen = x[1] + r - prm[P_W]
            if pen > 0.0:
                f[1] -= kw * pen
            if prm[P_OPEN] < 0.5:
                pen = x[0] + r - prm[P_LX]
                if pen > 0.0:
                    f[0] -= kw * pen
    return f



@ti.func
def theta_at(i: ti.i32, step: ti.i64, wstep: ti.i64, water: ti.template(),
             prm: ti.template()) -> ti.f64:
    """theta_i(t) = max(theta_i + rate_i (t - t_set), 0) at t = step dt, t_set = wstep dt
    (0 without water): the water content interpolated in time within an exchange interval."""
    th = 0.0
    if prm[P_WATER] > 0.5:
        wi = water[i]
        th = ti.max(wi[0] + wi[1] * (ti.cast(step - wstep, ti.f64) * prm[P_DT]), 0.0)
    return th


@ti.func
def wet_mass(i: ti.i32, th: ti.f64, const: ti.template()) -> ti.f64:
    """M_i = m_i (1 + theta_i) (eq. 7)."""
    return const[i][0] * (1.0 + th)


@ti.func
def friction_resistance(i: ti.i32, th: ti.f64, m_wet: ti.f64, const: ti.template(),
                        prm: ti.template()) -> ti.f64:
    """F_s = max(M g cos(phi) - p, 0) tan(phi') with the pore pressure p = k_p theta m g z
    (eqs. 7, 8; as ``dem.forces``)."""
    ci = const[i]
    p = prm[P_KP] * th * ci[0] * prm[P_G] * ci[1]
    return ti.max(m_wet * prm[P_G] * prm[P_COS] - p, 0.0) * prm[P_TANF]


@ti.func
def cohesion(i: ti.i32, th: ti.f64, const: ti.template(), prm: ti.template()) -> ti.f64:
    """C' = c_k exp(-k_c theta) (below eq. 7)."""
    return const[i][2] * ti.exp(-prm[P_KC] * th)


@ti.func
def mc_threshold(i: ti.i32, th: ti.f64, m_wet: ti.f64, const: ti.template(),
                 prm: ti.template()) -> ti.f64:
    """F_s + C' of eqs. (7)-(9)."""
    return friction_resistance(i, th, m_wet, const, prm) + cohesion(i, th, const, prm)


@ti.func
def friction_coefficient(x: vec3, r: ti.f64, th: ti.f64, i: ti.i32, step: ti.i64,
                         seed: ti.u32, prm: ti.template()) -> ti.f64:
    """mu_D of eq. (13) for a particle touching the base (z <= R + gap), else 0, with
    mu_d = mu_d0 (1 + 0.1 rgn1), mu_dlow = mu_dlow0 (1 + 0.1 rgn2) drawn for (step, particle)
    and w = exp(-k_theta theta)."""
    mu = 0.0
    if prm[P_FRIC] > 0.5 and prm[P_BASE] > 0.5 and x[2] <= r + prm[P_GAP]:
        w = ti.exp(-prm[P_KTH] * th)
        gs = gaussian_pair(seed, step, i, prm[P_GCLIP])
        mu_d = prm[P_MUD0] * (1.0 + prm[P_FVAR] * gs[0])
        mu_l = prm[P_MUL0] * (1.0 + prm[P_FVAR] * gs[1])
        mu = mu_d * w + mu_l * (1.0 - w)
    return mu


@ti.func
def velocity_forces(v: vec3, mu: ti.f64, m: ti.f64, prm: ti.template()) -> vec3:
    """Acceleration of dynamic friction (eq. 13, coefficient ``mu``) and viscosity (eq. 12).

    Friction opposes the in-plane velocity; its velocity change per step is capped at the
    in-plane speed, so it can stop a particle but never reverse it.
    """
    a = -prm[P_GAMMA] / m * v
    if mu > 0.0:
        speed = ti.sqrt(v[0] * v[0] + v[1] * v[1])
        if speed > 0.0:
            mag = ti.min(mu * prm[P_GCOS], speed / prm[P_DT])
            a[0] -= mag * v[0] / speed
            a[1] -= mag * v[1] / speed
    return a


@ti.func
def predict(x: vec3, v: vec3, a: vec3, dt: ti.f64) -> vec3:
    """r(t + dt) = r + v dt + a dt^2 / 2 (eq. 15, also velocity Verlet)."""
    return x + v * dt + 0.5 * dt * dt * a


@ti.func
def gather(i: ti.i32, xi: vec3, ri: ti.f64, pos: ti.template(), p: ti.i32,
           radius: ti.template(), nbr: ti.template(), noff: ti.template(),
           prm: ti.template(), kind: ti.template()) -> vec3:
    """sum_j F_ij over the neighbour list of i, neighbours read from buffer ``p``."""
    f = vec3(0.0)
    sig0 = prm[P_D]
    lr0 = prm[P_LR]
    k1 = prm[P_K1]
    k2 = prm[P_K2]
    for k in range(noff[i], noff[i + 1]):
        j = nbr[k]
        rj = ri
        if ti.static(kind == EQ11):
            rj = radius[j]
        f += pair_force(pos[p, j] - xi, ri, rj, sig0, lr0, k1, k2, kind)
    return f


@ti.func
def at_rest(fshear: vec3, v: vec3, i: ti.i32, th: ti.f64, m_wet: ti.f64, const: ti.template(),
            water: ti.template(), step: ti.i64, prm: ti.template()) -> ti.i32:
    """Eq. (9): |F_i| < F_s + C' and |v| < v_d, with F_i's in-plane (x, y) part, at ``step``.

    The threshold (eqs. 7, 8) is evaluated only for a particle slower than v_d, and not at all
    while the demand is below the host's lower bound of it (``water[i][2]``, valid up to step
    ``water[i][3]``): the decision is the same, only the exp of C' is saved.
    """
    rest = 0
    if prm[P_TRIG] > 0.5 and v.norm() < prm[P_VD]:
        fs = ti.sqrt(fshear[0] * fshear[0] + fshear[1] * fshear[1])
        wi = water[i]
        if ti.cast(step, ti.f64) <= wi[3] and fs < wi[2]:
            rest = 1
        elif fs < mc_threshold(i, th, m_wet, const, prm):
            rest = 1
    return rest


@ti.func
def mark_trigger(i: ti.i32, mob: ti.i32, t: ti.f64, mobile: ti.template(),
                 trig: ti.template()):
    mobile[i] = mob
    if mob == 1 and trig[i] == ti.math.inf:
        trig[i] = t


@ti.func
def check_skin(i: ti.i32, xnext: vec3, step: ti.i64, xref: ti.template(),
               flags: ti.template(), prm: ti.template()):
    """Record ``step`` as asking for a rebuild if x_i(t + dt) left half the skin (the earliest
    such step wins, so the record is the same whatever the thread schedule)."""
    d = xnext - xref[i]
    if d.dot(d) > prm[P_HALF_SKIN2]:
        ti.atomic_min(flags[F_REBUILD], step)


@ti.func
def cached_pair_sum(i: ti.i32, xi: vec3, ri: ti.f64, level: ti.i64, src: ti.i32,
                    pos: ti.template(), radius: ti.template(), nbr: ti.template(),
                    noff: ti.template(), fcache: ti.template(), ctime: ti.template(),
                    prm: ti.template(), kind: ti.template()) -> vec3:
    """sum_j F_ij at the positions of ``level`` (read from buffer ``src``), reusing the value
    stored at level ctime[i, 0] when neither i nor any neighbour has moved since
    (ctime[j, 1] = level at which j's position last changed).

    The reuse never changes a bit: with unchanged positions and the same list the gather
    would repeat the same operations (a rebuild invalidates every cache).  So the decision
    may even race on the parallel path.  It makes resting regions of a slope cheap.
    """
    tc = ctime[i, 0]
    ok = 0
    if prm[P_REUSE] > 0.5 and tc >= 0 and ctime[i, 1] <= tc:
        ok = 1
        for k in range(noff[i], noff[i + 1]):
            if ctime[nbr[k], 1] > tc:
                ok = 0
                break
    f = vec3(0.0)
    if ok == 1:
        f = fcache[i]
    else:
        f = gather(i, xi, ri, pos, src, radius, nbr, noff, prm, kind)
        fcache[i] = f
        ctime[i, 0] = level
    return f


@ti.func
def half_pair_pass(level: ti.i64, src: ti.i32, pos: ti.template(), radius: ti.template(),
                   nbr: ti.template(), noff: ti.template(), fcache: ti.template(),
                   ctime: ti.template(), dirty: ti.template(), prm: ti.template(),
                   kind: ti.template()):
    """Serial half-list pass: fcache[i] = sum_j F_ij at the positions of ``level`` (buffer
    ``src``) for every particle whose stored sum is stale; each listed pair (i < j) is evaluated
    once and applied as +F to i and -F to j, so F_ij = -F_ji by construction.

    Staleness is the rule of :func:`cached_pair_sum` (i or a neighbour moved after the sum's
    level ctime[i, 0]), found by one pass over the half list; a fresh sum is computed in the
    same order whether or not the others are reused, so the reuse stays bit-neutral.  Serial
    loops only (the scatter to j would race in parallel).
    """
    n = pos.shape[1]
    reuse = prm[P_REUSE] > 0.5
    ti.loop_config(serialize=True)
    for _ in range(1):
        clean = 0
        for i in range(n):
            tc = ctime[i, 0]
            d = 1
            if reuse and tc >= 0 and ctime[i, 1] <= tc:
                d = 0
                clean += 1
            dirty[i] = d
        if clean > 0:  # a stored sum is stale when a neighbour moved after it
            for i in range(n):
                tci = ctime[i, 0]
                mi = ctime[i, 1]
                di = dirty[i]
                for k in range(noff[i], noff[i + 1]):
                    j = nbr[k]
                    if di == 0 and ctime[j, 1] > tci:
                        di = 1
                    if dirty[j] == 0 and mi > ctime[j, 0]:
                        dirty[j] = 1
                dirty[i] = di
        for i in range(n):
            if dirty[i] == 1:
                fcache[i] = vec3(0.0)
        sig0 = prm[P_D]
        lr0 = prm[P_LR]
        k1 = prm[P_K1]
        k2 = prm[P_K2]
        for i in range(n):
            di = dirty[i]
            xi = pos[src, i]
            ri = radius[i]
            fi = vec3(0.0)
            for k in range(noff[i], noff[i + 1]):
                j = nbr[k]
                dj = dirty[j]
                if di == 1 or dj == 1:
                    rj = ri
                    if ti.static(kind == EQ11):
                        rj = radius[j]
                    f = pair_force(pos[src, j] - xi, ri, rj, sig0, lr0, k1, k2, kind)
                    fi += f
                    if dj == 1:
                        fcache[j] -= f
            if di == 1:
                fcache[i] += fi
                ctime[i, 0] = level


@ti.func
def half_pair_sums(src: ti.i32, pos: ti.template(), radius: ti.template(), nbr: ti.template(),
                   noff: ti.template(), out: ti.template(), prm: ti.template(),
                   kind: ti.template()):
    """out_i = sum_j F_ij over a half list (serial; the order of :func:`half_pair_pass`)."""
    n = pos.shape[1]
    sig0 = prm[P_D]
    lr0 = prm[P_LR]
    k1 = prm[P_K1]
    k2 = prm[P_K2]
    ti.loop_config(serialize=True)
    for _ in range(1):
        for i in range(n):
            out[i] = vec3(0.0)
        for i in range(n):
            xi = pos[src, i]
            ri = radius[i]
            fi = vec3(0.0)
            for k in range(noff[i], noff[i + 1]):
                j = nbr[k]
                rj = ri
                if ti.static(kind == EQ11):
                    rj = radius[j]
                f = pair_force(pos[src, j] - xi, ri, rj, sig0, lr0, k1, k2, kind)
                fi += f
                out[j] -= f
            out[i] += fi


@ti.func
def pair_sum(i: ti.i32, xi: vec3, ri: ti.f64, level: ti.i64, src: ti.i32,
             pos: ti.template(), radius: ti.template(), nbr: ti.template(),
             noff: ti.template(), fcache: ti.template(), ctime: ti.template(),
             prm: ti.template(), kind: ti.template(), half: ti.template()) -> vec3:
    """sum_j F_ij of particle i: from the half-list pass (``half``) or gathered over the full
    list with reuse (:func:`cached_pair_sum`)."""
    f = vec3(0.0)
    if ti.static(half):
        f = fcache[i]
    else:
        f = cached_pair_sum(i, xi, ri, level, src, pos, radius, nbr, noff, fcache, ctime,
                            prm, kind)
    return f


# --------------------------------------------------------------------------- step bodies
@ti.func
def euler_body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, pos: ti.template(),
               vel: ti.template(), acc: ti.template(), xref: ti.template(),
               mobile: ti.template(), trig: ti.template(), radius: ti.template(),
               water: ti.template(), const: ti.template(),
               wstep: ti.i64, fcache: ti.template(), ctime: ti.template(),
               nbr: ti.template(), noff: ti.template(), prm: ti.template(),
               flags: ti.template(), kind: ti.template(), half: ti.template()):
    """Eq. (14): r' = r + v dt, v' = v + F(r, v) dt / M, everything at the old time."""
    q = 1 - p
    x = pos[p, i]
    v = vel[p, i]
    r = radius[i]
    th = theta_at(i, step, wstep, water, prm)
    m = wet_mass(i, th, const)
    dt = prm[P_DT]
    g = vec3(prm[P_GX], prm[P_GY], prm[P_GZ])
    fp = pair_sum(i, x, r, step, p, pos, radius, nbr, noff, fcache, ctime, prm, kind, half)
    fi = m * g + fp
    mob = 1 - at_rest(fi, v, i, th, m, const, water, step, prm)
    mark_trigger(i, mob, ti.cast(step, ti.f64) * dt, mobile, trig)
    if mob == 1:
        mu = friction_coefficient(x, r, th, i, step, seed, prm)
        a = (fi + wall_force(x, r, prm)) / m + velocity_forces(v, mu, m, prm)
        xn = x + v * dt
        pos[q, i] = xn
        ctime[i, 1] = step + 1
        vel[q, i] = v + a * dt
        acc[q, i] = a
        check_skin(i, xn, step, xref, flags, prm)
    else:
        pos[q, i] = x
        vel[q, i] = vec3(0.0)
        acc[q, i] = vec3(0.0)


@ti.func
def heun_verlet_body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, pos: ti.template(),
                     vel: ti.template(), acc: ti.template(), xref: ti.template(),
                     mobile: ti.template(), trig: ti.template(), radius: ti.template(),
                     water: ti.template(), const: ti.template(),
               wstep: ti.i64, fcache: ti.template(), ctime: ti.template(),
                     nbr: ti.template(), noff: ti.template(), prm: ti.template(),
                     flags: ti.template(), kind: ti.template(), integrator: ti.template(),
                     half: ti.template()):
    """Eq. (15) (Heun) or velocity Verlet from (r, v, a)(t) to (r, v, a)(t + dt).

    Heun: a1 = a(r', v + a dt), v^ = v + (a + a1) dt / 2, a2 = a(r', v^),
    v' = v + (a + a2) dt / 2 as printed.  Verlet: v_h = v + a dt / 2, r' = r + v_h dt; the
    conservative forces at r' and viscosity by the trapezoidal rule (closed form, implicit in
    v'), friction evaluated with v_h.  Mobility for the next step is decided at t + dt.
    """
    q = 1 - p
    v = vel[p, i]
    a = acc[p, i]
    r = radius[i]
    dt = prm[P_DT]
    s1 = step + 1
    th = theta_at(i, s1, wstep, water, prm)  # the forces are evaluated at t + dt
    m = wet_mass(i, th, const)
    g = vec3(prm[P_GX], prm[P_GY], prm[P_GZ])
    xn = pos[q, i]  # r' = r + v dt + a dt^2 / 2, written for every particle by the caller
    fp = pair_sum(i, xn, r, s1, q, pos, radius, nbr, noff, fcache, ctime, prm, kind, half)
    fi = m * g + fp
    apos = (fi + wall_force(xn, r, prm)) / m
    vn = vec3(0.0)
    mu = 0.0
    was_mobile = mobile[i]
    if was_mobile == 1:  # (mu_D is drawn only for a particle that moves: resting ones skip it)
        mu = friction_coefficient(xn, r, th, i, s1, seed, prm)
        if ti.static(integrator == HEUN):
            a1 = apos + velocity_forces(v + a * dt, mu, m, prm)
            vhat = v + 0.5 * dt * (a + a1)
            a2 = apos + velocity_forces(vhat, mu, m, prm)
            vn = v + 0.5 * dt * (a + a2)
        else:
            vh = v + 0.5 * dt * a
            vfric = velocity_forces(vh, mu, m, prm) + prm[P_GAMMA] / m * vh
            vn = (vh + 0.5 * dt * (apos + vfric)) / (1.0 + 0.5 * dt * prm[P_GAMMA] / m)
    mob = 1 - at_rest(fi, vn, i, th, m, const, water, s1, prm)
    mark_trigger(i, mob, ti.cast(s1, ti.f64) * dt, mobile, trig)
    if mob == 1:
        if was_mobile == 0:
            mu = friction_coefficient(xn, r, th, i, s1, seed, prm)
        an = apos + velocity_forces(vn, mu, m, prm)
        vel[q, i] = vn
        acc[q, i] = an
        check_skin(i, predict(xn, vn, an, dt), step, xref, flags, prm)
    else:
        vel[q, i] = vec3(0.0)
        acc[q, i] = vec3(0.0)


@ti.func
def body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, pos: ti.template(),
         vel: ti.template(), acc: ti.template(), xref: ti.template(), mobile: ti.template(),
         trig: ti.template(), radius: ti.template(), water: ti.template(),
         const: ti.template(), wstep: ti.i64, fcache: ti.template(), ctime: ti.template(),
         nbr: ti.template(), noff: ti.template(), prm: ti.template(),
         flags: ti.template(), kind: ti.template(), integrator: ti.template(),
         half: ti.template()):
    if ti.static(integrator == EULER):
        euler_body(i, p, step, seed, pos, vel, acc, xref, mobile, trig, radius, water, const,
                   wstep, fcache, ctime, nbr, noff, prm, flags, kind, half)
    else:
        heun_verlet_body(i, p, step, seed, pos, vel, acc, xref, mobile, trig, radius, water,
                         const, wstep, fcache, ctime, nbr, noff, prm, flags, kind, integrator,
                         half)


@ti.func
def prepare(i: ti.i32, p: ti.i32, step: ti.i64, pos: ti.template(), vel: ti.template(),
            acc: ti.template(), mobile: ti.template(), ctime: ti.template(),
            prm: ti.template()):
    """Heun/Verlet first pass: r' = r + v dt + a dt^2 / 2 into the new buffer; a mobile
    particle's position changes at level step + 1."""
    pos[1 - p, i] = predict(pos[p, i], vel[p, i], acc[p, i], prm[P_DT])
    if mobile[i] == 1:
        ctime[i, 1] = step + 1


@ti.func
def phase_chunk(i0: ti.i32, i1: ti.i32, ph: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32,
                pos: ti.template(), vel: ti.template(), acc: ti.template(), xref: ti.template(),
                mobile: ti.template(), trig: ti.template(), radius: ti.template(),
                water: ti.template(), const: ti.template(), wstep: ti.i64,
                fcache: ti.template(), ctime: ti.template(), nbr: ti.template(),
                noff: ti.template(), prm: ti.template(), flags: ti.template(),
                kind: ti.template(), integrator: ti.template()):
    """Particles i0 <= i < i1 of one phase of a step: Euler has one phase (the body),
    Heun/Verlet two (phase 0 writes r', phase 1 the body)."""
    first = 0  # the r' phase (Heun/Verlet only)
    if ti.static(integrator != EULER):
        first = ti.select(ph == 0, 1, 0)
    for i in range(i0, i1):
        if first == 1:
            prepare(i, p, step, pos, vel, acc, mobile, ctime, prm)
        else:
            body(i, p, step, seed, pos, vel, acc, xref, mobile, trig, radius, water, const,
                 wstep, fcache, ctime, nbr, noff, prm, flags, kind, integrator, False)


@ti.kernel
def run(pos: arr_v2, vel: arr_v2, acc: arr_v2, xref: arr_v, mobile: arr_i, trig: arr_f,
        radius: arr_f, water: arr_w, const: arr_v, wstep: ti.i64, fcache: arr_v, ctime: arr_l2,
        nbr: arr_i, noff: arr_i, dirty: arr_i, prm: arr_f, flags: arr_l, tickets: arr_l,
        cells: arr_iv, keys: arr_i, order: arr_i, start: arr_i, count: arr_i, rows: arr_i2,
        ncount: arr_i, cell: ti.f64, reach2: ti.f64, mask: ti.i32, pad: ti.i32,
        slot: ti.i32, step0: ti.i64, nsteps: ti.i32, seed: ti.u32, kind: ti.template(),
        integrator: ti.template(), path: ti.template(), half: ti.template()) -> ti.i32:
    """Advance up to ``nsteps`` steps from buffer ``slot``; returns 2 * done + rebuild flag.

    The serial and threads paths rebuild the neighbour list inside the call (:func:`rebuild`'s
    steps, the same bits as the host's rebuild); if the list outgrows its scratch rows or the
    flat array, the call stops before the step with the rebuild request standing and the host
    rebuilds (growing them).  The parallel path stops after the step that asks for a rebuild.

    * SERIAL: all steps inside this call with serial particle loops (no per-step launch or
      thread sync); with ``half`` (a half neighbour list, serial only) each step first
      evaluates every pair once (:func:`half_pair_pass`), then integrates per particle.
    * THREADS: all steps inside this call, shared by the worker threads without a launch per
      step, list rebuilds included.  The call is a sequence of phases of ``tickets[T_CHUNKS]``
      chunks each: a step's phases (one for Euler, r' and the body for Heun/Verlet) and, before
      a step whose predecessor asked for it, the 5 phases of a rebuild (:func:`rebuild`'s
      steps: cells and the scan by chunks, the sort and the CSR offsets by one worker, the
      packing by chunks).  Ticket t is chunk t mod C of phase t div C.  A worker takes the next
      ticket (an atomic counter) and waits until the gate counter has opened its phase; the
      phase's kind is then in the plan ring.  The worker that finishes the last chunk of phase
      g (the finished counter tells it) plans phase g + 1 from what phase g left (the rebuild
      request, the list's fit) and opens the gate.  A worker holds at most one unfinished
      ticket and waits only for lower phases, whose tickets are all taken and being worked on,
      so this cannot deadlock, whatever the number of threads (one thread does every ticket in
      order).  The plan is a function of the arrays only, and each particle gathers its own
      forces, so the arrays do not depend on the threads or the chunking.  The counters must
      be as :class:`dem.Simulation` sets them on entry (gate 1, plan of phase 0: step 0).
    * PARALLEL: exactly one step with one parallel particle loop (two for Heun/Verlet).

    Heun/Verlet first write every predicted position r' into the new buffer; everybody reads r'
    from there, so F_ij = -F_ji exactly even where the compiler contracts multiply-adds
    (Taichi's fast math).  Paths agree to round-off (module docstring).
    """
    n = pos.shape[1]
    done = 0
    if ti.static(path == SERIAL):
        cap = rows.shape[1] - 1
        stop = 0
        while done < nsteps and stop == 0:
            p = (slot + done) % 2
            if flags[F_REBUILD] != ti.i64(NO_REBUILD):  # the list first, as the host would
                for i in range(n):
                    rebuild_cell(i, pos[p, i], cell, mask, xref, cells, keys, ctime)
                rebuild_sort(keys, order, start, count, flags)
                need = 0
                for i in range(n):
                    need = ti.max(need, rebuild_scan(i, mask, 1 if ti.static(half) else 0,
                                                     reach2, xref, cells, order, start, count,
                                                     rows, ncount))
                total = 0
                if need <= cap:
                    total = pack_offsets(ncount, noff, pad)
                if need > cap or total > nbr.shape[0]:  # the host grows them and rebuilds
                    flags[F_REBUILD] = step0 + done - 1
                    stop = 1
                else:
                    for i in range(n):
                        pack_row(i, rows, ncount, noff, nbr)
                    tickets[T_BUILDS] += 1
            if stop == 1:
                break
            if ti.static(integrator != EULER):
                for i in range(n):  # r' of every particle once, instead of per neighbour
                    prepare(i, p, step0 + done, pos, vel, acc, mobile, ctime, prm)
            if ti.static(half):
                if ti.static(integrator == EULER):
                    half_pair_pass(step0 + done, p, pos, radius, nbr, noff, fcache, ctime,
                                   dirty, prm, kind)
                else:
                    half_pair_pass(step0 + done + 1, 1 - p, pos, radius, nbr, noff, fcache,
                                   ctime, dirty, prm, kind)
            for i in range(n):
                body(i, p, step0 + done, seed, pos, vel, acc, xref, mobile, trig, radius, water,
                     const, wstep, fcache, ctime, nbr, noff, prm, flags, kind, integrator,
                     half)
            done += 1
    elif ti.static(path == THREADS):
        ti.static_assert(not half, "a half list needs the serial path")
        nph = 1 if ti.static(integrator == EULER) else 2
        nch = tickets[T_CHUNKS]
        cap = rows.shape[1] - 1
        for _ in range(ti.cast(tickets[T_ENTRIES], ti.i32)):  # a worker per thread
            t = ti.i64(-1)
            if tickets[T_STOP] == 0:  # (plain read: only saves the atomic once all is done)
                t = ti.atomic_add(tickets[T_NEXT], 1)
            while t >= 0:
                g = t // nch  # phase index since the call began
                c = t - g * nch
                while ti.atomic_add(tickets[T_GATE], 0) <= g and ti.atomic_add(
                        tickets[T_STOP], 0) == 0:
                    pass  # the phase before is still running elsewhere
                if ti.atomic_add(tickets[T_GATE], 0) <= g:
                    break  # stopped before this phase opened
                code = tickets[T_PLAN + g % N_PLANS]
                s = code // 16  # step since step0
                phk = code - 16 * s
                if phk == PH_STOP:
                    break
                i0 = ti.cast(n * c // nch, ti.i32)
                i1 = ti.cast(n * (c + 1) // nch, ti.i32)
                q = ti.cast((slot + s) % 2, ti.i32)
                if phk <= PH_STEP1:
                    phase_chunk(i0, i1, ti.cast(phk, ti.i32), q, step0 + s, seed, pos, vel,
                                acc, xref, mobile, trig, radius, water, const, wstep, fcache,
                                ctime, nbr, noff, prm, flags, kind, integrator)
                elif phk == PH_CELLS:
                    for i in range(i0, i1):
                        rebuild_cell(i, pos[q, i], cell, mask, xref, cells, keys, ctime)
                elif phk == PH_SORT:
                    if c == 0:
                        rebuild_sort(keys, order, start, count, flags)
                        tickets[T_NEED] = 0
                elif phk == PH_SCAN:
                    need = 0
                    for i in range(i0, i1):
                        need = ti.max(need, rebuild_scan(i, mask, 0, reach2, xref, cells, order,
                                                         start, count, rows, ncount))
                    ti.atomic_max(tickets[T_NEED], ti.cast(need, ti.i64))
                elif phk == PH_OFFSETS:
                    if c == 0 and tickets[T_NEED] <= cap:
                        tickets[T_TOTAL] = pack_offsets(ncount, noff, pad)
                elif phk == PH_PACK:
                    for i in range(i0, i1):
                        pack_row(i, rows, ncount, noff, nbr)
                if ti.atomic_add(tickets[T_DONE], 1) + 1 == (g + 1) * nch:
                    # the last of phase g plans phase g + 1, then opens it
                    nxt = s * 16 + phk + 1  # the next phase of this step or rebuild
                    if phk == nph - 1:  # the step is done: the next one, a rebuild or stop
                        nxt = (s + 1) * 16 + PH_STEP0
                        if s + 1 >= nsteps:
                            nxt = (s + 1) * 16 + PH_STOP
                        elif ti.atomic_add(flags[F_REBUILD], 0) < step0 + s + 1:
                            nxt = (s + 1) * 16 + PH_CELLS
                    elif phk == PH_OFFSETS:
                        # the list fits its scratch rows and the flat array, else the host
                        # rebuilds it (growing them) before step s: stop, the request stays
                        if tickets[T_NEED] > cap or tickets[T_TOTAL] > nbr.shape[0]:
                            flags[F_REBUILD] = step0 + s - 1
                            nxt = s * 16 + PH_STOP
                    elif phk == PH_PACK:
                        tickets[T_BUILDS] += 1
                        nxt = s * 16 + PH_STEP0
                    over = nxt - 16 * (nxt // 16) == PH_STOP
                    if over:
                        tickets[T_STEPS] = nxt // 16
                    tickets[T_PLAN + (g + 1) % N_PLANS] = nxt
                    ti.atomic_add(tickets[T_GATE], 1)
                    if over:
                        ti.atomic_or(tickets[T_STOP], 1)
                t = ti.atomic_add(tickets[T_NEXT], 1)
        done = ti.cast(tickets[T_STEPS], ti.i32)
    else:
        ti.static_assert(not half, "a half list needs the serial path")
        if ti.static(integrator != EULER):
            for i in range(n):
                prepare(i, slot % 2, step0, pos, vel, acc, mobile, ctime, prm)
        for i in range(n):
            body(i, slot % 2, step0, seed, pos, vel, acc, xref, mobile, trig, radius, water,
                 const, wstep, fcache, ctime, nbr, noff, prm, flags, kind, integrator, half)
        done = 1
    return 2 * done + ti.select(flags[F_REBUILD] != ti.i64(NO_REBUILD), 1, 0)


@ti.kernel
def refresh(pos: arr_v2, vel: arr_v2, acc: arr_v2, mobile: arr_i, trig: arr_f, radius: arr_f,
            water: arr_w, const: arr_v, wstep: ti.i64, nbr: arr_i, noff: arr_i, prm: arr_f,
            slot: ti.i32, step: ti.i64, seed: ti.u32, set_mobility: ti.i32, fsum: arr_v,
            kind: ti.template(), serial: ti.template(), half: ti.template()):
    """Recompute a(t) (and, if ``set_mobility``, the eq. (9) state) at the current positions:
    the starting point of Heun/Verlet after construction or a change of theta.  ``fsum`` is
    scratch for the pair sums of a half list."""
    if ti.static(half):
        half_pair_sums(slot, pos, radius, nbr, noff, fsum, prm, kind)
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(pos.shape[1]):
        x = pos[slot, i]
        v = vel[slot, i]
        r = radius[i]
        th = theta_at(i, step, wstep, water, prm)
        m = wet_mass(i, th, const)
        g = vec3(prm[P_GX], prm[P_GY], prm[P_GZ])
        fp = vec3(0.0)
        if ti.static(half):
            fp = fsum[i]
        else:
            fp = gather(i, x, r, pos, slot, radius, nbr, noff, prm, kind)
        fi = m * g + fp
        mob = mobile[i]
        if set_mobility == 1:
            mob = 1 - at_rest(fi, v, i, th, m, const, water, step, prm)
            mark_trigger(i, mob, ti.cast(step, ti.f64) * prm[P_DT], mobile, trig)
        if mob == 1:
            mu = friction_coefficient(x, r, th, i, step, seed, prm)
            acc[slot, i] = (fi + wall_force(x, r, prm)) / m + velocity_forces(v, mu, m, prm)
        else:
            acc[slot, i] = vec3(0.0)
            vel[slot, i] = vec3(0.0)


@ti.kernel
def pair_sums(pos: arr_v2, radius: arr_f, nbr: arr_i, noff: arr_i, prm: arr_f, slot: ti.i32,
              out: arr_v, kind: ti.template(), serial: ti.template(), half: ti.template()):
    """out_i = sum_j F_ij at the current positions (diagnostics and tests)."""
    if ti.static(half):
        half_pair_sums(slot, pos, radius, nbr, noff, out, prm, kind)
    else:
        if ti.static(serial):
            ti.loop_config(serialize=True)
        for i in range(pos.shape[1]):
            out[i] = gather(i, pos[slot, i], radius[i], pos, slot, radius, nbr, noff, prm,
                            kind)


# --------------------------------------------------------------------------- neighbour lists
@ti.func
def cell_slot(c: ivec3, mask: ti.i32) -> ti.i32:
    h = ti.cast(c[0], ti.u32) + ti.cast(c[1], ti.u32) * ti.u32(H2) + ti.cast(
        c[2], ti.u32) * ti.u32(H3)
    return ti.cast(h & ti.cast(mask, ti.u32), ti.i32)


@ti.func
def scan_run(i: ti.i32, xi: vec3, k0: ti.i32, k1: ti.i32, cc: ivec3, c: ti.i32, cap: ti.i32,
             half: ti.i32, reach2: ti.f64, order: ti.template(), cells: ti.template(),
             xref: ti.template(), nbr: ti.template()) -> ti.i32:
    """Append to row i every j of order[k0:k1] in the cells (cc_x .. cc_x + ROW - 1, cc_y,
    cc_z) within sqrt(reach2) of xi (j != i; j > i only for a half list); returns the new
    length.  Other cells sharing these slots are told apart by their integer coordinates."""
    for k in range(k0, k1):
        j = order[k]
        cj = cells[j]
        d = xref[j] - xi
        ox = cj[0] - cc[0]
        ok = (j != i) & ((half == 0) | (j > i)) & (ox >= 0) & (ox < ROW) & (
            cj[1] == cc[1]) & (cj[2] == cc[2]) & (d.dot(d) <= reach2)
        nbr[i, ti.min(c, cap)] = j  # written always, kept only if ok (branch-free)
        c += ti.select(ok != 0, 1, 0)
    return c


@ti.func
def rebuild_cell(i: ti.i32, x: vec3, cell: ti.f64, mask: ti.i32, xref: ti.template(),
                 cells: ti.template(), keys: ti.template(), ctime: ti.template()):
    """Step 1 of a rebuild for particle i at position x: xref, integer cell, hash slot; its
    cached pair sum belongs to the old list."""
    xref[i] = x
    c = ivec3(ti.floor(x[0] / cell, ti.i32), ti.floor(x[1] / cell, ti.i32),
              ti.floor(x[2] / cell, ti.i32))
    cells[i] = c
    keys[i] = cell_slot(c, mask)
    ctime[i, 0] = -1


@ti.func
def rebuild_sort(keys: ti.template(), order: ti.template(), start: ti.template(),
                 count: ti.template(), flags: ti.template()):
    """Step 2 (serial): stable counting sort of the particle ids by slot (ids ascending within
    a slot); no rebuild is due any more."""
    n = keys.shape[0]
    nslots = start.shape[0]
    flags[F_REBUILD] = ti.i64(NO_REBUILD)
    for s in range(nslots):
        count[s] = 0
    for i in range(n):
        count[keys[i]] += 1
    acc = 0
    for s in range(nslots):
        start[s] = acc
        acc += count[s]
        count[s] = 0
    for i in range(n):
        k = keys[i]
        order[start[k] + count[k]] = i
        count[k] += 1


@ti.func
def rebuild_scan(i: ti.i32, mask: ti.i32, half: ti.i32, reach2: ti.f64, xref: ti.template(),
                 cells: ti.template(), order: ti.template(), start: ti.template(),
                 count: ti.template(), rows: ti.template(), ncount: ti.template()) -> ti.i32:
    """Step 3 for particle i: scan the 27 cells around its own in a fixed order, as 9 rows of
    three x-adjacent cells (consecutive slots: one run of the sorted order each), keep every
    j != i within sqrt(reach2) at xref (``half``: only j > i) in row i; returns the length
    needed (ncount[i] is capped at the rows' capacity)."""
    cap = rows.shape[1] - 1  # the last column is scratch for the branch-free append
    xi = xref[i]
    ci = cells[i]
    c = 0
    for r in range(9):  # (a run-time loop: unrolled, the code compiles ~4x longer)
        cc = ci + ivec3(-1, r % 3 - 1, r // 3 - 1)  # the row of ROW x-adjacent cells
        s0 = cell_slot(cc, mask)
        k0 = start[s0]
        k1 = start[(s0 + ROW - 1) & mask] + count[(s0 + ROW - 1) & mask]
        nrun = 1
        if s0 + ROW - 1 > mask:  # the row wraps around the end of the table: a run per cell
            nrun = ROW
            k1 = k0 + count[s0]
        for q in range(nrun):
            if q > 0:
                sq = (s0 + q) & mask
                k0 = start[sq]
                k1 = k0 + count[sq]
            c = scan_run(i, xi, k0, k1, cc, c, cap, half, reach2, order, cells, xref, rows)
    ncount[i] = ti.min(c, cap)
    return c


@ti.func
def pack_offsets(ncount: ti.template(), noff: ti.template(), pad: ti.i32) -> ti.i32:
    """noff = exclusive prefix sum of the list lengths, each rounded up to a multiple of
    ``pad`` (serial); returns the total."""
    n = ncount.shape[0]
    acc = 0
    for i in range(n):
        noff[i] = acc
        acc += (ncount[i] + pad - 1) // pad * pad
    noff[n] = acc
    return acc


@ti.func
def pack_row(i: ti.i32, rows: ti.template(), ncount: ti.template(), noff: ti.template(),
             flat: ti.template()):
    """Row i at flat[noff[i]:], same order, padded up to noff[i + 1] with i itself
    (F_ii = 0 exactly, :func:`pair_force`)."""
    o = noff[i]
    c = ncount[i]
    for k in range(c):
        flat[o + k] = rows[i, k]
    for k in range(o + c, noff[i + 1]):
        flat[k] = i


@ti.kernel
def rebuild(pos: arr_v2, slot: ti.i32, from_xref: ti.i32, xref: arr_v, cells: arr_iv,
            keys: arr_i, order: arr_i, start: arr_i, count: arr_i, nbr: arr_i2, ncount: arr_i,
            cell: ti.f64, reach2: ti.f64, mask: ti.i32, flags: arr_l, ctime: arr_l2,
            half: ti.i32, serial: ti.template()) -> ti.i32:
    """Rebuild every neighbour list in one call; returns the largest list length needed.

    1. xref = current positions (unless ``from_xref``: checkpoints rebuild the same list);
       cell = floor(x / reach), slot = hash(cell) & mask (:func:`rebuild_cell`).
    2. Counting sort of the particle ids by slot, stable (:func:`rebuild_sort`).
    3. Each particle scans its 27 cells as 9 rows (:func:`rebuild_scan`); hash collisions are
       told apart by the integer cell coordinates.  The list is a deterministic function of
       xref.
    Steps 1 and 3 are parallel unless ``serial``; the sort is always serial.  The serial and
    threads paths of :func:`run` do the same steps inside their own call.
    """
    n = xref.shape[0]
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(n):
        x = xref[i]
        if from_xref == 0:
            x = pos[slot, i]
        rebuild_cell(i, x, cell, mask, xref, cells, keys, ctime)
    ti.loop_config(serialize=True)
    for _ in range(1):
        rebuild_sort(keys, order, start, count, flags)
    need = 0
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(n):
        c = rebuild_scan(i, mask, half, reach2, xref, cells, order, start, count, nbr, ncount)
        ti.atomic_max(need, c)
    return need


@ti.kernel
def material(water: arr_w, const: arr_v, prm: arr_f, step: ti.i64, wstep: ti.i64,
             out: arr_v):
    """out_i = (M_i, F_s + C', exp(-k_theta theta_i)) at ``step`` as the step kernels compute
    them (eqs. 7, 8, 13; diagnostics and tests)."""
    for i in range(out.shape[0]):
        th = theta_at(i, step, wstep, water, prm)
        m = wet_mass(i, th, const)
        out[i] = vec3(m, mc_threshold(i, th, m, const, prm), ti.exp(-prm[P_KTH] * th))


@ti.kernel
def sample_gaussians(seed: ti.u32, step: ti.i64, clip: ti.f64, out: arr_f):
    """out[2i], out[2i+1] = the (rgn1, rgn2) pair of particle i at ``step`` (diagnostics)."""
    for i in range(out.shape[0] // 2):
        g = gaussian_pair(seed, step, i, clip)
        out[2 * i] = g[0]
        out[2 * i + 1] = g[1]


@ti.kernel
def csr_offsets(ncount: arr_i, noff: arr_i, pad: ti.i32) -> ti.i32:
    """noff = exclusive prefix sum of the padded list lengths (:func:`pack_offsets`); returns
    the total.  Serial: one pass of n additions."""
    total = 0
    ti.loop_config(serialize=True)
    for _ in range(1):
        total = pack_offsets(ncount, noff, pad)
    return total


@ti.kernel
def csr_fill(rows: arr_i2, ncount: arr_i, noff: arr_i, flat: arr_i, serial: ti.template()):
    """Copy each particle's row of the rebuild into the flat CSR array (:func:`pack_row`; same
    order within each list, so every gather sums in the same order as over the rows)."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(noff.shape[0] - 1):
        pack_row(i, rows, ncount, noff, flat)
