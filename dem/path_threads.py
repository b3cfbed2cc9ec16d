"""The threads execution path (CPU default from ``dem.simulation.THREADS_FROM`` particles):
all steps of a call, and the neighbour rebuilds between them, in one kernel call shared by
every worker thread, without a launch per step.

The call is a sequence of phases of ``tickets[T_CHUNKS]`` chunks each: a step's phases (one
for Euler, r' and the body for Heun/Verlet) and, before a step whose predecessor asked for
it, the 5 phases of a rebuild (:func:`dem.rebuild.rebuild`'s steps: cells and the scan by
chunks, the sort and the CSR offsets by one worker, the packing by chunks).  Ticket t is chunk
t mod C of phase t div C.  A worker takes the next ticket (an atomic counter) and waits until
the gate counter has opened its phase; the phase's state is then in the plan ring.  The
worker that finishes the last chunk of phase g (the finished counter tells it) computes the
state of phase g + 1 with the planner (:func:`dem.planner.transition`) from what phase g left
(the rebuild request, the list's fit) and opens the gate.  A worker holds at most one
unfinished ticket and waits only for lower phases, whose tickets are all taken and being
worked on, so this cannot deadlock, whatever the number of threads (one thread does every
ticket in order).  The plan is a function of the arrays only, and each particle gathers its
own forces, so the arrays do not depend on the threads or the chunking.  The counters must
be as :class:`dem.Simulation` sets them on entry (gate 1, plan of phase 0: step 0).
"""

import taichi as ti

from dem.planner import (
    N_PLANS,
    PH_CELLS,
    PH_OFFSETS,
    PH_PACK,
    PH_SCAN,
    PH_SORT,
    PH_STEP1,
    PH_STOP,
    T_BUILDS,
    T_CHUNKS,
    T_DONE,
    T_ENTRIES,
    T_GATE,
    T_NEED,
    T_NEXT,
    T_PLAN,
    T_STEPS,
    T_STOP,
    T_TOTAL,
    kind_of_ti,
    step_of_ti,
    transition_ti,
)
from dem.rebuild import pack_offsets, pack_row, rebuild_cell, rebuild_scan, rebuild_sort
from dem.state import F_REBUILD, NO_REBUILD, Neighbours, Params, State
from dem.step import EULER, body, prepare


@ti.func
def phase_chunk(i0: ti.i32, i1: ti.i32, ph: ti.i32, p: ti.i32, step: ti.i64, seed: ti.u32,
                wstep: ti.i64, st: ti.template(), nl: ti.template(), pm: ti.template(),
                kind: ti.template(), integrator: ti.template(), terrain: ti.template()):
    """Particles i0 <= i < i1 of one phase of a step: Euler has one phase (the body),
    Heun/Verlet two (phase 0 writes r', phase 1 the body)."""
    first = 0  # the r' phase (Heun/Verlet only)
    if ti.static(integrator != EULER):
        first = ti.select(ph == 0, 1, 0)
    for i in range(i0, i1):
        if first == 1:
            prepare(i, p, step, st, pm)
        else:
            body(i, p, step, seed, wstep, st, nl, pm, kind, integrator, False, terrain)


@ti.kernel
def run(st: State, nl: Neighbours, pm: Params, wstep: ti.i64, slot: ti.i32, step0: ti.i64,
        nsteps: ti.i32, seed: ti.u32, kind: ti.template(), integrator: ti.template(),
        half: ti.template(), terrain: ti.template()) -> ti.i32:
    """Advance up to ``nsteps`` steps from buffer ``slot``; returns 2 * done + rebuild flag
    (module docstring).  If the list outgrows its scratch rows or the flat array, the call
    stops before the step with the rebuild request standing and the host rebuilds."""
    ti.static_assert(not half, "a half list needs the serial path")
    n = st.pos.shape[1]
    tk = ti.static(st.tickets)
    flg = ti.static(st.flags)
    side = nl.cell
    hmask = nl.mask
    r2 = nl.reach2
    padding = nl.pad
    nph = 1 if ti.static(integrator == EULER) else 2
    nch = tk[T_CHUNKS]
    cap = nl.rows.shape[1] - 1
    for _ in range(ti.cast(tk[T_ENTRIES], ti.i32)):  # a worker per thread
        t = ti.i64(-1)
        if tk[T_STOP] == 0:  # (plain read: only saves the atomic once all is done)
            t = ti.atomic_add(tk[T_NEXT], 1)
        while t >= 0:
            g = t // nch  # phase index since the call began
            c = t - g * nch
            while ti.atomic_add(tk[T_GATE], 0) <= g and ti.atomic_add(
                    tk[T_STOP], 0) == 0:
                pass  # the phase before is still running elsewhere
            if ti.atomic_add(tk[T_GATE], 0) <= g:
                break  # stopped before this phase opened
            code = tk[T_PLAN + g % N_PLANS]
            s = step_of_ti(code)  # step since step0
            phk = kind_of_ti(code)
            if phk == PH_STOP:
                break
            i0 = ti.cast(n * c // nch, ti.i32)
            i1 = ti.cast(n * (c + 1) // nch, ti.i32)
            q = ti.cast((slot + s) % 2, ti.i32)
            if phk <= PH_STEP1:
                phase_chunk(i0, i1, ti.cast(phk, ti.i32), q, step0 + s, seed, wstep, st, nl,
                            pm, kind, integrator, terrain)
            elif phk == PH_CELLS:
                for i in range(i0, i1):
                    rebuild_cell(i, st.pos[q, i], side, hmask, st, nl)
            elif phk == PH_SORT:
                if c == 0:
                    rebuild_sort(st, nl)
                    tk[T_NEED] = 0
            elif phk == PH_SCAN:
                need = 0
                for i in range(i0, i1):
                    need = ti.max(need, rebuild_scan(i, hmask, 0, r2, st.xref, st.bstate, nl))
                ti.atomic_max(tk[T_NEED], ti.cast(need, ti.i64))
            elif phk == PH_OFFSETS:
                if c == 0 and tk[T_NEED] <= cap:
                    tk[T_TOTAL] = pack_offsets(nl, padding)
            elif phk == PH_PACK:
                for i in range(i0, i1):
                    pack_row(i, nl)
            if ti.atomic_add(tk[T_DONE], 1) + 1 == (g + 1) * nch:
                # the last of phase g plans phase g + 1, then opens it
                due = 0  # a step up to this one asked for a rebuild
                fits = 1  # the scanned list fits its scratch rows and the flat array
                if phk == nph - 1:
                    due = ti.select(ti.atomic_add(flg[F_REBUILD], 0) < step0 + s + 1, 1, 0)
                elif phk == PH_OFFSETS:
                    fits = ti.select((tk[T_NEED] > cap) | (
                        tk[T_TOTAL] > nl.nbr.shape[0]), 0, 1)
                nxt = transition_ti(code, nph, nsteps, due, fits)
                if phk == PH_OFFSETS and fits == 0:
                    # the host rebuilds it (growing them) before step s: the request stays
                    flg[F_REBUILD] = step0 + s - 1
                elif phk == PH_PACK:
                    tk[T_BUILDS] += 1
                over = kind_of_ti(nxt) == PH_STOP
                if over:
                    tk[T_STEPS] = step_of_ti(nxt)
                tk[T_PLAN + (g + 1) % N_PLANS] = nxt
                ti.atomic_add(tk[T_GATE], 1)
                if over:
                    ti.atomic_or(tk[T_STOP], 1)
            t = ti.atomic_add(tk[T_NEXT], 1)
    done = ti.cast(tk[T_STEPS], ti.i32)
    return 2 * done + ti.select(flg[F_REBUILD] != ti.i64(NO_REBUILD), 1, 0)
