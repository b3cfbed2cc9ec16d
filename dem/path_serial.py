"""The serial execution path: all steps of a call inside one kernel with serial particle
loops (no per-step launch, no thread sync; the CPU default below
``dem.simulation.THREADS_FROM`` particles), neighbour rebuilds included.

With ``half`` (a half neighbour list, this path only) each step first evaluates every listed
pair once (:func:`dem.step.half_pair_pass`), then integrates per particle.
"""

import taichi as ti

from dem.planner import T_BUILDS
from dem.rebuild import pack_offsets, pack_row, rebuild_cell, rebuild_scan, rebuild_sort
from dem.state import F_REBUILD, NO_REBUILD, Neighbours, Params, State
from dem.step import EULER, body, half_pair_pass, prepare


@ti.kernel
def run(st: State, nl: Neighbours, pm: Params, wstep: ti.i64, slot: ti.i32, step0: ti.i64,
        nsteps: ti.i32, seed: ti.u32, kind: ti.template(), integrator: ti.template(),
        half: ti.template(), terrain: ti.template()) -> ti.i32:
    """Advance up to ``nsteps`` steps from buffer ``slot``; returns 2 * done + rebuild flag.

    Before a step whose predecessor left the skin the list is rebuilt inside the call (the
    host rebuild's funcs, the same bits); if it outgrows its scratch rows or the flat array,
    the call stops before the step with the rebuild request standing and the host rebuilds
    (growing them).
    """
    n = st.pos.shape[1]
    side = nl.cell
    hmask = nl.mask
    r2 = nl.reach2
    padding = nl.pad
    flg = ti.static(st.flags)
    done = 0
    cap = nl.rows.shape[1] - 1
    stop = 0
    while done < nsteps and stop == 0:
        p = (slot + done) % 2
        if flg[F_REBUILD] != ti.i64(NO_REBUILD):  # the list first, as the host would
            for i in range(n):
                rebuild_cell(i, st.pos[p, i], side, hmask, st, nl)
            rebuild_sort(st, nl)
            need = 0
            for i in range(n):
                need = ti.max(need, rebuild_scan(i, hmask, 1 if ti.static(half) else 0, r2,
                                                 st.xref, st.bstate, nl))
            total = 0
            if need <= cap:
                total = pack_offsets(nl, padding)
            if need > cap or total > nl.nbr.shape[0]:  # the host grows them and rebuilds
                flg[F_REBUILD] = step0 + done - 1
                stop = 1
            else:
                for i in range(n):
                    pack_row(i, nl)
                st.tickets[T_BUILDS] += 1
        if stop == 1:
            break
        if ti.static(integrator != EULER):
            for i in range(n):  # r' of every particle once, instead of per neighbour
                prepare(i, p, step0 + done, st, pm)
        if ti.static(half):
            if ti.static(integrator == EULER):
                half_pair_pass(step0 + done, p, st, nl, pm, kind)
            else:
                half_pair_pass(step0 + done + 1, 1 - p, st, nl, pm, kind)
        for i in range(n):
            body(i, p, step0 + done, seed, wstep, st, nl, pm, kind, integrator, half, terrain)
        done += 1
    return 2 * done + ti.select(flg[F_REBUILD] != ti.i64(NO_REBUILD), 1, 0)
