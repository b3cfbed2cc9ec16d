"""The particle model's Taichi kernels: where each part lives, the host's one-off kernels,
and the names the rest of :mod:`dem` uses.

* :mod:`dem.physics`: the per-pair and per-particle physics (pair force, walls, friction,
  cohesion, Mohr-Coulomb threshold, rest test, random numbers), no scheduling;
* :mod:`dem.step`: one time step of one particle (Euler, Heun, Verlet bodies; pair sums with
  reuse, half-list passes), shared by every path;
* :mod:`dem.rebuild`: the neighbour rebuild (cells, sort, scan, CSR packing) and its kernels;
* :mod:`dem.path_serial`, :mod:`dem.path_threads`, :mod:`dem.path_parallel`: the three
  execution paths, each one ``run`` kernel (:data:`RUNS`); :mod:`dem.planner`: the threads
  path's phase planner;
* :mod:`dem.state` (the arrays and the argument packs ``st``, ``nl``, ``pm`` every kernel
  takes) and :mod:`dem.params` (the parameter registry).

Every kernel takes its data as ndarrays (inside argument packs), so all
:class:`dem.Simulation` instances share the compiled code.  Each particle gathers its own
forces on every path, so each path is deterministic, and the threads path gives the same bits
for any thread count and chunking.  Across paths the results agree to round-off only: each path
is compiled on its own and LLVM's fast-math contractions and vectorised reductions may differ
(measured: Simulation 1's serial and threads runs part at the 16th digit after 460 steps).
"""

import taichi as ti

from dem import path_parallel, path_serial, path_threads
from dem.base import B_LEFT, cell_code, local_cos, surface
from dem.params import P, S
from dem.physics import (
    EQ10,
    EQ11,
    at_rest,
    cohesion,
    friction_coefficient,
    friction_resistance,
    gaussian_pair,
    mc_threshold,
    pair_force,
    theta_at,
    velocity_forces,
    wall_force,
    wet_mass,
)
from dem.planner import N_TICKETS, T_BUILDS, T_CHUNKS, T_ENTRIES, T_GATE
from dem.rebuild import csr_fill, csr_offsets, rebuild
from dem.state import (
    F_REBUILD,
    N_FLAGS,
    NO_REBUILD,
    Neighbours,
    Params,
    State,
    ivec3,
    vec3,
    vec4,
)
from dem.step import (
    EULER,
    HEUN,
    VERLET,
    euler_body,
    gather,
    half_pair_pass,
    half_pair_sums,
    heun_verlet_body,
    mark_trigger,
)

# the names docs/model.md and the rest of dem refer to as dem.kernels.<name>
__all__ = ["EQ10", "EQ11", "EULER", "F_REBUILD", "HEUN", "N_FLAGS", "NO_REBUILD", "N_TICKETS",
           "PARALLEL", "RUNS", "SERIAL", "THREADS", "T_BUILDS", "T_CHUNKS", "T_ENTRIES",
           "T_GATE", "VERLET", "at_rest", "cohesion", "csr_fill", "csr_offsets", "euler_body",
           "friction_coefficient", "friction_resistance", "gaussian_pair", "half_pair_pass",
           "heun_verlet_body", "ivec3", "material", "pair_force", "pair_sums", "rebuild",
           "refresh", "sample_gaussians", "theta_at", "vec3", "vec4", "velocity_forces",
           "wall_force", "wet_mass"]

# step paths
SERIAL, THREADS, PARALLEL = 0, 1, 2
#: the ``run`` kernel of each path: run(st, nl, pm, wstep, slot, step0, nsteps, seed, kind,
#: integrator, half, terrain) -> 2 * steps done + rebuild flag (``terrain``: the base is a
#: height field, a template argument like the others: one compiled variant per scene)
RUNS = {SERIAL: path_serial.run, THREADS: path_threads.run, PARALLEL: path_parallel.run}


@ti.kernel
def refresh(st: State, nl: Neighbours, pm: Params, wstep: ti.i64, slot: ti.i32, step: ti.i64,
            seed: ti.u32, set_mobility: ti.i32, kind: ti.template(), serial: ti.template(),
            half: ti.template(), terrain: ti.template()):
    """Recompute a(t) (and, if ``set_mobility``, the eq. (9) state) at the current positions:
    the starting point of Heun/Verlet after construction or a change of theta.  ``st.fsum``
    is scratch for the pair sums of a half list."""
    if ti.static(half):
        half_pair_sums(slot, st, nl, st.fsum, pm, kind)
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(st.pos.shape[1]):
        x = st.pos[slot, i]
        v = st.vel[slot, i]
        r = st.radius[i]
        th = theta_at(i, step, wstep, st.water, pm)
        m = wet_mass(i, th, st.const)
        g = vec3(pm.real[P.GX], pm.real[P.GY], pm.real[P.GZ])
        fp = vec3(0.0)
        if ti.static(half):
            fp = st.fsum[i]
        else:
            fp = gather(i, x, r, slot, st, nl, pm, kind)
        geo = surface(x, pm, terrain)
        n = vec3(geo[0], geo[1], geo[2])
        cosl = local_cos(n, pm)
        code = cell_code(x, pm, terrain)
        gone = 0
        if ti.static(terrain):
            if pm.switch[S.TERRAIN] != 0:  # (as dem.base: the terrain's code as before)
                gone = ti.select(st.bstate[i] == B_LEFT, 1, 0)
        fi = m * g + fp
        mob = st.mobile[i]
        if set_mobility == 1 and gone == 0:
            mob = 1 - at_rest(fi, v, n, cosl, i, th, m, st.const, st.water, step, pm)
            mark_trigger(i, mob, ti.cast(step, ti.f64) * pm.real[P.DT], st)
        if mob == 1 and gone == 0:
            mu = friction_coefficient(geo[3], r, th, i, step, seed, pm)
            st.acc[slot, i] = (fi + wall_force(x, r, geo, code, pm)) / m + velocity_forces(
                v, mu, m, n, pm.real[P.G] * cosl, pm)
        else:
            st.acc[slot, i] = vec3(0.0)
            st.vel[slot, i] = vec3(0.0)
            if gone != 0:
                st.mobile[i] = 0


@ti.kernel
def pair_sums(st: State, nl: Neighbours, pm: Params, slot: ti.i32,
              out: ti.types.ndarray(dtype=vec3, ndim=1), kind: ti.template(),
              serial: ti.template(), half: ti.template()):
    """out_i = sum_j F_ij at the current positions (diagnostics and tests)."""
    if ti.static(half):
        half_pair_sums(slot, st, nl, out, pm, kind)
    else:
        if ti.static(serial):
            ti.loop_config(serialize=True)
        for i in range(st.pos.shape[1]):
            out[i] = gather(i, st.pos[slot, i], st.radius[i], slot, st, nl, pm, kind)


@ti.kernel
def material(st: State, pm: Params, step: ti.i64, wstep: ti.i64, slot: ti.i32,
             out: ti.types.ndarray(dtype=vec3, ndim=1), terrain: ti.template()):
    """out_i = (M_i, F_s + C', exp(-k_theta theta_i)) at ``step`` as the step kernels compute
    them, F_s with the local slope at the positions of buffer ``slot`` (eqs. 7, 8, 13;
    diagnostics and tests)."""
    for i in range(out.shape[0]):
        th = theta_at(i, step, wstep, st.water, pm)
        m = wet_mass(i, th, st.const)
        geo = surface(st.pos[slot, i], pm, terrain)
        cosl = local_cos(vec3(geo[0], geo[1], geo[2]), pm)
        out[i] = vec3(m, mc_threshold(i, th, m, cosl, st.const, pm),
                      ti.exp(-pm.real[P.KTH] * th))


@ti.kernel
def sample_gaussians(seed: ti.u32, step: ti.i64, clip: ti.f64,
                     out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
    """out[2i], out[2i+1] = the (rgn1, rgn2) pair of particle i at ``step`` (diagnostics)."""
    for i in range(out.shape[0] // 2):
        g = gaussian_pair(seed, step, i, clip)
        out[2 * i] = g[0]
        out[2 * i + 1] = g[1]
