"""The threads path's phase planner: a small state machine, the same code in Python and in
the kernel.

A call of the threads path (:mod:`dem.paths.threads`) is a sequence of phases; each phase is a
state ``code = step * 16 + kind`` (``step`` counted from the call's first step): the step's
phases (Euler: ``PH_STEP0``; Heun / Verlet: ``PH_STEP0`` writes r', ``PH_STEP1`` the body),
the five phases of a neighbour rebuild (``PH_CELLS`` .. ``PH_PACK``) or ``PH_STOP``.  The
worker that finishes a phase's last chunk computes the next state with :func:`transition`
from what the phase left (is a rebuild due before the next step, does the new list fit its
arrays) and writes it into the plan ring, slot ``T_PLAN + g % N_PLANS`` for phase g.

:func:`transition` (and the encoding helpers) are plain Python functions that the kernel
compiles as Taichi funcs (``*_ti``), so the unit tests of the transitions
(``tests/test_dem_planner.py``) test the kernel's own code; :func:`plan` runs the machine in
Python for a whole call.
"""

from __future__ import annotations

import taichi as ti

# tickets array (i64) of the threads path: next ticket, finished tickets, chunks per phase,
# entries (loop iterations that start a worker: enough for Taichi to hand one to every thread),
# stop (1 once the run is over: every worker leaves), gate (phases opened: phase g may start
# once gate > g), list builds done in the call, longest list of the last scan, steps done,
# the packed length, and the plan ring (phase g's state at T_PLAN + g % N_PLANS)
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

# phase kinds: the step's phases (Heun/Verlet: r', then the body), the neighbour rebuild in 5
# phases (cells, sort, scan, offsets, packing), stop
PH_STEP0, PH_STEP1 = 0, 1
PH_CELLS, PH_SORT, PH_SCAN, PH_OFFSETS, PH_PACK = 2, 3, 4, 5, 6
PH_STOP = 15
KINDS = 16  # code = step * KINDS + kind


def encode(step, kind):
    """The state of phase ``kind`` of step ``step``."""
    return step * KINDS + kind


def step_of(code):
    """The step (since the call's first) of a state."""
    return code // KINDS


def kind_of(code):
    """The phase kind of a state."""
    return code - KINDS * (code // KINDS)


def transition(code, nph, nsteps, rebuild_due, fits):
    """The state after ``code``.

    ``nph``: phases per step (1 Euler, 2 Heun / Verlet); ``nsteps``: steps of the call;
    ``rebuild_due`` (0 / 1): a step up to this one asked for a neighbour rebuild (read at the
    end of a step's last phase); ``fits`` (0 / 1): the scanned list fits the scratch rows and
    the flat array (read at the end of ``PH_OFFSETS``).

    After a step's last phase: the next step, a rebuild before it, or stop after the last
    step; after the offsets: stop if the list does not fit (the host grows the arrays and
    rebuilds), else pack; after the packing: the step the rebuild preceded.
    """
    s = code // KINDS
    kind = code - KINDS * s
    nxt = s * KINDS + kind + 1  # the next phase of this step or rebuild
    if kind == nph - 1:  # the step is done: the next one, a rebuild or stop
        nxt = (s + 1) * KINDS + PH_STEP0
        if s + 1 >= nsteps:
            nxt = (s + 1) * KINDS + PH_STOP
        elif rebuild_due != 0:
            nxt = (s + 1) * KINDS + PH_CELLS
    elif kind == PH_OFFSETS:
        if fits == 0:
            nxt = s * KINDS + PH_STOP
    elif kind == PH_PACK:
        nxt = s * KINDS + PH_STEP0
    return nxt


step_of_ti = ti.func(step_of)
kind_of_ti = ti.func(kind_of)
transition_ti = ti.func(transition)


def plan(nph: int, nsteps: int, rebuild_after: set[int] | frozenset[int] = frozenset(),
         overflow_at: int | None = None) -> list[tuple[int, int]]:
    """The phases of a whole call as (step, kind), from the first (step 0's ``PH_STEP0``) to
    ``PH_STOP``: run :func:`transition` with a rebuild requested after each step in
    ``rebuild_after`` and the list not fitting at the rebuild before step ``overflow_at``."""
    code = encode(0, PH_STEP0)
    due = False
    out = [(0, PH_STEP0)]
    while kind_of(code) != PH_STOP:
        s, kind = step_of(code), kind_of(code)
        if kind == nph - 1 and s in rebuild_after:
            due = True
        if kind == PH_SORT:
            due = False  # the sort clears the request
        code = transition(code, nph, nsteps, int(due),
                          int(not (kind == PH_OFFSETS and s == overflow_at)))
        out.append((step_of(code), kind_of(code)))
    return out
