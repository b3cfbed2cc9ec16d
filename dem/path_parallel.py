"""The parallel execution path (default off the CPU): exactly one step per kernel call with
one parallel particle loop (two for Heun/Verlet: r', then the body), the GPU way.  The call
stops after the step that asks for a neighbour rebuild; the host rebuilds."""

import taichi as ti

from dem.state import F_REBUILD, NO_REBUILD, Neighbours, Params, State
from dem.step import EULER, body, prepare


@ti.kernel
def run(st: State, nl: Neighbours, pm: Params, wstep: ti.i64, slot: ti.i32, step0: ti.i64,
        nsteps: ti.i32, seed: ti.u32, kind: ti.template(), integrator: ti.template(),
        half: ti.template(), terrain: ti.template()) -> ti.i32:
    """Advance one step from buffer ``slot`` (``nsteps`` >= 1 is not read); returns
    2 + rebuild flag."""
    ti.static_assert(not half, "a half list needs the serial path")
    n = st.pos.shape[1]
    if ti.static(integrator != EULER):
        for i in range(n):
            prepare(i, slot % 2, step0, st, pm)
    for i in range(n):
        body(i, slot % 2, step0, seed, wstep, st, nl, pm, kind, integrator, half, terrain)
    return 2 + ti.select(st.flags[F_REBUILD] != ti.i64(NO_REBUILD), 1, 0)
