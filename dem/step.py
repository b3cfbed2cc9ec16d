"""One time step of one particle, as Taichi funcs shared by every execution path.

Per step and particle (eq. 12): F = M g_vec + sum_j F_ij (eq. 10/11 within eq. 16) + walls
+ F_d (eq. 13, on the base) - gamma v.  Triggering (eqs. 7, 9): a particle is at rest when the
in-plane part of gravity + pair forces is below its Mohr-Coulomb threshold and |v| < v_d;
resting particles keep x and have v = 0.  The water content is linear in time between two
uploads (theta_i + rate_i (t - t_set), clipped at 0) and the material (wet mass M, threshold
F_s + C' with pore pressure and cohesion, mu_D weight; eqs. 7, 8, 13) is evaluated from it per
particle and step, lazily: the threshold only for a particle slower than v_d whose demand is
not below the host's lower bound, the mu_D weight only on the base.

State arrays are double-buffered, shape (2, N): a step reads slot ``p`` and writes slot
``1 - p``; each particle sums its own neighbours' forces (gather, no atomics), so the result
does not depend on the thread count or schedule.  Heun (eq. 15) and velocity Verlet need the
forces at the new positions r(t + dt) of the neighbours.  Both store the acceleration a(t) of
every particle; a first pass (:func:`prepare`) writes every r' = r + v dt + a dt^2 / 2 into the
new buffer and the gather reads it from there, so F_ij = -F_ji exactly even where the compiler
contracts multiply-adds (Taichi's fast math).

``st``, ``nl``, ``pm``: the packs of :mod:`dem.state`; the physics is :mod:`dem.physics`.
Template arguments: ``kind`` (the pair law), ``integrator``, ``half`` (half list) and
``terrain`` (the base is a height field, :mod:`dem.base`; False: the plane).
"""

import taichi as ti

from dem.base import CELL_OUT, base_code, base_frame, full_frame, local_cos, settle
from dem.params import P, S
from dem.physics import (
    EQ11,
    at_rest,
    friction_coefficient,
    pair_force,
    predict,
    theta_at,
    velocity_forces,
    wall_force,
    wet_mass,
)
from dem.state import F_REBUILD, vec3

# integrators (template argument)
EULER, HEUN, VERLET = 0, 1, 2


@ti.func
def gather(i: ti.i32, xi: vec3, ri: ti.f64, p: ti.i32, st: ti.template(), nl: ti.template(),
           pm: ti.template(), kind: ti.template()) -> vec3:
    """sum_j F_ij over the neighbour list of i, neighbours read from buffer ``p``."""
    pos = ti.static(st.pos)
    radius = ti.static(st.radius)
    nbr = ti.static(nl.nbr)
    f = vec3(0.0)
    sig0 = pm.real[P.D]
    lr0 = pm.real[P.LR]
    k1 = pm.real[P.K1]
    k2 = pm.real[P.K2]
    for k in range(nl.noff[i], nl.noff[i + 1]):
        j = nbr[k]
        rj = ri
        if ti.static(kind == EQ11):
            rj = radius[j]
        f += pair_force(pos[p, j] - xi, ri, rj, sig0, lr0, k1, k2, kind)
    return f


@ti.func
def mark_trigger(i: ti.i32, mob: ti.i32, t: ti.f64, st: ti.template()):
    """Store the eq. (9) state; the first time a particle moves is its trigger time."""
    st.mobile[i] = mob
    if mob == 1 and st.trig[i] == ti.math.inf:
        st.trig[i] = t


@ti.func
def check_skin(i: ti.i32, xnext: vec3, step: ti.i64, st: ti.template(), pm: ti.template()):
    """Record ``step`` as asking for a rebuild if x_i(t + dt) left half the skin (the earliest
    such step wins, so the record is the same whatever the thread schedule)."""
    d = xnext - st.xref[i]
    if d.dot(d) > pm.real[P.HALF_SKIN2]:
        ti.atomic_min(st.flags[F_REBUILD], step)


@ti.func
def cached_pair_sum(i: ti.i32, xi: vec3, ri: ti.f64, level: ti.i64, src: ti.i32,
                    st: ti.template(), nl: ti.template(), pm: ti.template(),
                    kind: ti.template()) -> vec3:
    """sum_j F_ij at the positions of ``level`` (read from buffer ``src``), reusing the value
    stored at level ctime[i, 0] when neither i nor any neighbour has moved since
    (ctime[j, 1] = level at which j's position last changed).

    The reuse never changes a bit: with unchanged positions and the same list the gather
    would repeat the same operations (a rebuild invalidates every cache).  So the decision
    may even race on the parallel path.  It makes resting regions of a slope cheap.  The check
    reads the ``ncount[i]`` listed neighbours, not the padding after them (i itself, whose
    ctime is checked first): a step only runs on a complete list, whose ``ncount`` is the
    length of each packed list (:func:`dem.rebuild.pack_row`).
    """
    ctime = ti.static(st.ctime)
    tc = ctime[i, 0]
    ok = 0
    if pm.switch[S.REUSE] != 0 and tc >= 0 and ctime[i, 1] <= tc:
        ok = 1
        k0 = nl.noff[i]
        for k in range(k0, k0 + nl.ncount[i]):
            if ctime[nl.nbr[k], 1] > tc:
                ok = 0
                break
    f = vec3(0.0)
    if ok == 1:
        f = st.fcache[i]
    else:
        f = gather(i, xi, ri, src, st, nl, pm, kind)
        st.fcache[i] = f
        ctime[i, 0] = level
    return f


@ti.func
def half_pair_pass(level: ti.i64, src: ti.i32, st: ti.template(), nl: ti.template(),
                   pm: ti.template(), kind: ti.template()):
    """Serial half-list pass: fcache[i] = sum_j F_ij at the positions of ``level`` (buffer
    ``src``) for every particle whose stored sum is stale; each listed pair (i < j) is evaluated
    once and applied as +F to i and -F to j, so F_ij = -F_ji by construction.

    Staleness is the rule of :func:`cached_pair_sum` (i or a neighbour moved after the sum's
    level ctime[i, 0]), found by one pass over the half list; a fresh sum is computed in the
    same order whether or not the others are reused, so the reuse stays bit-neutral.  Serial
    loops only (the scatter to j would race in parallel).
    """
    pos = ti.static(st.pos)
    radius = ti.static(st.radius)
    ctime = ti.static(st.ctime)
    dirty = ti.static(st.dirty)
    fcache = ti.static(st.fcache)
    nbr = ti.static(nl.nbr)
    noff = ti.static(nl.noff)
    n = pos.shape[1]
    reuse = pm.switch[S.REUSE] != 0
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
        sig0 = pm.real[P.D]
        lr0 = pm.real[P.LR]
        k1 = pm.real[P.K1]
        k2 = pm.real[P.K2]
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
def half_pair_sums(src: ti.i32, st: ti.template(), nl: ti.template(), out: ti.template(),
                   pm: ti.template(), kind: ti.template()):
    """out_i = sum_j F_ij over a half list (serial; the order of :func:`half_pair_pass`)."""
    pos = ti.static(st.pos)
    radius = ti.static(st.radius)
    nbr = ti.static(nl.nbr)
    noff = ti.static(nl.noff)
    n = pos.shape[1]
    sig0 = pm.real[P.D]
    lr0 = pm.real[P.LR]
    k1 = pm.real[P.K1]
    k2 = pm.real[P.K2]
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
def pair_sum(i: ti.i32, xi: vec3, ri: ti.f64, level: ti.i64, src: ti.i32, st: ti.template(),
             nl: ti.template(), pm: ti.template(), kind: ti.template(),
             half: ti.template()) -> vec3:
    """sum_j F_ij of particle i: from the half-list pass (``half``) or gathered over the full
    list with reuse (:func:`cached_pair_sum`)."""
    f = vec3(0.0)
    if ti.static(half):
        f = st.fcache[i]
    else:
        f = cached_pair_sum(i, xi, ri, level, src, st, nl, pm, kind)
    return f


@ti.func
def freeze(i: ti.i32, q: ti.i32, x: vec3, st: ti.template()):
    """A particle that has left the domain: kept at x, v = a = 0, not mobile (its lists are
    empty from the next rebuild on, so it exerts no force)."""
    st.pos[q, i] = x
    st.vel[q, i] = vec3(0.0)
    st.acc[q, i] = vec3(0.0)
    st.mobile[i] = 0


@ti.func
def euler_body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, wstep: ti.i64,
               st: ti.template(), nl: ti.template(), pm: ti.template(), kind: ti.template(),
               half: ti.template(), terrain: ti.template()):
    """Eq. (14): r' = r + v dt, v' = v + F(r, v) dt / M, everything at the old time."""
    q = 1 - p
    x = st.pos[p, i]
    v = st.vel[p, i]
    r = st.radius[i]
    geo = base_frame(i, x, r, v, True, step, st, pm, terrain)
    code = base_code(i, st, pm, terrain)
    if code == CELL_OUT:
        freeze(i, q, x, st)
    else:
        th = theta_at(i, step, wstep, st.water, pm)
        m = wet_mass(i, th, st.const)
        dt = pm.real[P.DT]
        g = vec3(pm.real[P.GX], pm.real[P.GY], pm.real[P.GZ])
        fp = pair_sum(i, x, r, step, p, st, nl, pm, kind, half)
        n = vec3(geo[0], geo[1], geo[2])
        cosl = local_cos(n, pm)
        fi = m * g + fp
        mob = 1 - at_rest(fi, v, n, cosl, i, th, m, st.const, st.water, step, pm)
        mark_trigger(i, mob, ti.cast(step, ti.f64) * dt, st)
        settle(i, geo, mob, st, pm, terrain)
        if mob == 1:
            mu = friction_coefficient(geo[3], r, th, i, step, seed, pm)
            a = (fi + wall_force(x, r, geo, code, pm)) / m + velocity_forces(
                v, mu, m, n, pm.real[P.G] * cosl, pm)
            xn = x + v * dt
            st.pos[q, i] = xn
            st.ctime[i, 1] = step + 1
            st.vel[q, i] = v + a * dt
            st.acc[q, i] = a
            check_skin(i, xn, step, st, pm)
        else:
            st.pos[q, i] = x
            st.vel[q, i] = vec3(0.0)
            st.acc[q, i] = vec3(0.0)


@ti.func
def heun_verlet_body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, wstep: ti.i64,
                     st: ti.template(), nl: ti.template(), pm: ti.template(),
                     kind: ti.template(), integrator: ti.template(), half: ti.template(),
                     terrain: ti.template()):
    """Eq. (15) (Heun) or velocity Verlet from (r, v, a)(t) to (r, v, a)(t + dt).

    Heun: a1 = a(r', v + a dt), v^ = v + (a + a1) dt / 2, a2 = a(r', v^),
    v' = v + (a + a2) dt / 2 as printed.  Verlet: v_h = v + a dt / 2, r' = r + v_h dt; the
    conservative forces at r' and viscosity by the trapezoidal rule (closed form, implicit in
    v'), friction evaluated with v_h.  Mobility for the next step is decided at t + dt.  A
    particle whose r' is out of the domain stays there (frozen).
    """
    q = 1 - p
    xn = st.pos[q, i]  # r' = r + v dt + a dt^2 / 2, written for every particle by prepare
    r = st.radius[i]
    geo = base_frame(i, xn, r, vec3(0.0), False, step, st, pm, terrain)  # (v' not known yet)
    code = base_code(i, st, pm, terrain)
    if code == CELL_OUT:
        freeze(i, q, xn, st)
    else:
        v = st.vel[p, i]
        a = st.acc[p, i]
        dt = pm.real[P.DT]
        s1 = step + 1
        th = theta_at(i, s1, wstep, st.water, pm)  # the forces are evaluated at t + dt
        m = wet_mass(i, th, st.const)
        g = vec3(pm.real[P.GX], pm.real[P.GY], pm.real[P.GZ])
        fp = pair_sum(i, xn, r, s1, q, st, nl, pm, kind, half)
        n = vec3(geo[0], geo[1], geo[2])
        cosl = local_cos(n, pm)
        gn = pm.real[P.G] * cosl
        fi = m * g + fp
        apos = (fi + wall_force(xn, r, geo, code, pm)) / m
        vn = vec3(0.0)
        mu = 0.0
        was_mobile = st.mobile[i]
        if was_mobile == 1:  # (mu_D is drawn only for a particle that moves: resting ones skip it)
            mu = friction_coefficient(geo[3], r, th, i, s1, seed, pm)
            if ti.static(integrator == HEUN):
                a1 = apos + velocity_forces(v + a * dt, mu, m, n, gn, pm)
                vhat = v + 0.5 * dt * (a + a1)
                a2 = apos + velocity_forces(vhat, mu, m, n, gn, pm)
                vn = v + 0.5 * dt * (a + a2)
            else:
                vh = v + 0.5 * dt * a
                vfric = velocity_forces(vh, mu, m, n, gn, pm) + pm.real[P.GAMMA] / m * vh
                vn = (vh + 0.5 * dt * (apos + vfric)) / (1.0 + 0.5 * dt * pm.real[P.GAMMA] / m)
        if ti.static(terrain):
            if geo[2] == 0.0:  # (base_frame skipped the normal; the rest test needs it)
                if pm.switch[S.TRIG] != 0 and vn.norm() < pm.real[P.VD]:
                    geo = full_frame(geo, xn, pm, terrain)
                n = vec3(geo[0], geo[1], geo[2])
                cosl = local_cos(n, pm)
        mob = 1 - at_rest(fi, vn, n, cosl, i, th, m, st.const, st.water, s1, pm)
        mark_trigger(i, mob, ti.cast(s1, ti.f64) * dt, st)
        settle(i, geo, mob, st, pm, terrain)
        if mob == 1:
            if was_mobile == 0:
                mu = friction_coefficient(geo[3], r, th, i, s1, seed, pm)
            an = apos + velocity_forces(vn, mu, m, n, gn, pm)
            st.vel[q, i] = vn
            st.acc[q, i] = an
            check_skin(i, predict(xn, vn, an, dt), step, st, pm)
        else:
            st.vel[q, i] = vec3(0.0)
            st.acc[q, i] = vec3(0.0)


@ti.func
def body(i: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32, wstep: ti.i64, st: ti.template(),
         nl: ti.template(), pm: ti.template(), kind: ti.template(), integrator: ti.template(),
         half: ti.template(), terrain: ti.template()):
    """The step of particle i from buffer p: :func:`euler_body` or :func:`heun_verlet_body`
    (after :func:`prepare` wrote every r')."""
    if ti.static(integrator == EULER):
        euler_body(i, p, step, seed, wstep, st, nl, pm, kind, half, terrain)
    else:
        heun_verlet_body(i, p, step, seed, wstep, st, nl, pm, kind, integrator, half, terrain)


@ti.func
def prepare(i: ti.i32, p: ti.i32, step: ti.i64, st: ti.template(), pm: ti.template()):
    """Heun/Verlet first pass: r' = r + v dt + a dt^2 / 2 into the new buffer; a mobile
    particle's position changes at level step + 1."""
    st.pos[1 - p, i] = predict(st.pos[p, i], st.vel[p, i], st.acc[p, i], pm.real[P.DT])
    if st.mobile[i] == 1:
        st.ctime[i, 1] = step + 1
