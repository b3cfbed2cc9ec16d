"""The kernels' data, each array declared once: element types, the per-particle state table,
the neighbour-list table and the three argument packs every kernel takes.

A kernel receives ``st`` (:data:`State`: the particles' arrays), ``nl`` (:data:`Neighbours`:
the list and its rebuild scratch) and ``pm`` (:data:`Params`: the real parameters and the
switches of :mod:`dem.params`) as Taichi argument packs of ndarrays, and passes them on to
its funcs as templates; a func reads ``st.pos[p, i]``.  A new per-particle quantity is one row
of :data:`STATE_ARRAYS` (:class:`dem.Simulation` allocates every row zero-filled as
``sim._<name>``, packs it and counts its bytes) and its use in the funcs; no signature
changes.  Inside a func an array member is aliased with ``ti.static`` (``pos = ti.static(st.pos)``;
a plain assignment would try to copy it).

Measured against the flat ndarray arguments of the single-module version (8975f29): the same
bits, the same compile time per kernel, the same time per step at N = 3000 and 3e5 (the data
pointers are loaded once per call); each launch costs ~0.1 ms more in Taichi's Python
argument walk (step(1) at N = 90: 1.30 -> 1.42 ms), which only a one-step-per-call loop sees.
Locals of a kernel must not share a member's name (Taichi registers pack members as kernel
arguments): the paths alias ``nl.mask`` as ``hmask`` etc.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import taichi as ti

from dem.planner import N_TICKETS

vec3 = ti.types.vector(3, ti.f64)
vec4 = ti.types.vector(4, ti.f64)
ivec3 = ti.types.vector(3, ti.i32)

# flags array (i64): flags[F_REBUILD] = the first step whose new positions left the skin
# (the list must be rebuilt after it), NO_REBUILD while none has
F_REBUILD = 0
N_FLAGS = 1
NO_REBUILD = 2**62


@dataclass(frozen=True)
class Array:
    """One kernel array: element type, shape from (n particles, n of the half-list scratch,
    n of the terrain's per-particle arrays: n with a terrain, else 1)."""

    name: str
    dtype: object
    shape: Callable[[int, int, int], tuple[int, ...]]
    doc: str

    @property
    def ndim(self) -> int:
        return len(self.shape(1, 1, 1))

    def annotation(self) -> ti.types.ndarray:
        return ti.types.ndarray(dtype=self.dtype, ndim=self.ndim)


#: every per-particle (and per-simulation scratch) array of the step kernels
STATE_ARRAYS: tuple[Array, ...] = (
    Array("pos", vec3, lambda n, nh, nt: (2, n),
          "positions, double-buffered (read p, write 1 - p)"),
    Array("vel", vec3, lambda n, nh, nt: (2, n), "velocities, double-buffered"),
    Array("acc", vec3, lambda n, nh, nt: (2, n),
          "accelerations a(t) (Heun / Verlet), double-buffered"),
    Array("xref", vec3, lambda n, nh, nt: (n,), "positions at the last neighbour rebuild"),
    Array("mobile", ti.i32, lambda n, nh, nt: (n,), "eq. (9) state: 1 = in motion"),
    Array("trig", ti.f64, lambda n, nh, nt: (n,), "first time mobile, inf if never"),
    Array("bstate", ti.i32, lambda n, nh, nt: (n,),
          "terrain (dem.base): B_NONE, B_OK / B_WALL (gcache holds the base frame of the "
          "current position, cell code OK / next to a wall), B_LEFT (left the domain: frozen)"),
    Array("gcache", vec4, lambda n, nh, nt: (nt,),
          "terrain: (n, h) of the base at the particle's position (valid while it rests)"),
    Array("radius", ti.f64, lambda n, nh, nt: (n,), "R_i"),
    Array("water", vec4, lambda n, nh, nt: (n,),
          "(theta at step wstep, d theta / dt, lower bound lb of F_s + C', last step s_lb of "
          "the bound; -1, -1: none): theta is linear in time, lb <= F_s + C' up to s_lb"),
    Array("const", vec4, lambda n, nh, nt: (n,),
          "(dry mass m, depth below the surface z, c_k, fixed pore-pressure force p0)"),
    Array("fcache", vec3, lambda n, nh, nt: (n,), "stored pair-force sum"),
    Array("ctime", ti.i64, lambda n, nh, nt: (n, 2),
          "(level the stored sum was computed at, level the particle last moved)"),
    Array("dirty", ti.i32, lambda n, nh, nt: (nh,), "half list: the pair sum is recomputed"),
    Array("fsum", vec3, lambda n, nh, nt: (nh,), "half list: scratch pair sums (refresh)"),
    Array("flags", ti.i64, lambda n, nh, nt: (N_FLAGS,), "flags[F_REBUILD]"),
    Array("tickets", ti.i64, lambda n, nh, nt: (N_TICKETS,),
          "threads path: counters and plan ring (dem.planner)"),
)

#: the neighbour list (CSR: nbr[noff[i]:noff[i + 1]] = the list of i) and its rebuild scratch;
#: shape from (n, hash table slots, capacity + 1 of the scratch rows)
NEIGHBOUR_ARRAYS: tuple[tuple[str, object, int, str], ...] = (
    ("cells", ivec3, 1, "integer cell of each particle"),
    ("keys", ti.i32, 1, "hash slot of each particle"),
    ("order", ti.i32, 1, "particle ids sorted by slot"),
    ("start", ti.i32, 1, "first index in order of each slot"),
    ("count", ti.i32, 1, "particles per slot"),
    ("ncount", ti.i32, 1, "list length of each particle (capped at the rows' capacity)"),
    ("rows", ti.i32, 2, "fixed-width scratch rows of the rebuild (+ a scratch column)"),
    ("noff", ti.i32, 1, "CSR offsets, n + 1"),
    ("nbr", ti.i32, 1, "CSR neighbour ids, each list padded with i itself"),
)
#: scalars of the neighbour pack
NEIGHBOUR_SCALARS: tuple[tuple[str, object, str], ...] = (
    ("cell", ti.f64, "cell side (= reach)"),
    ("reach2", ti.f64, "reach^2"),
    ("mask", ti.i32, "hash table slots - 1"),
    ("pad", ti.i32, "lists padded to a multiple of this"),
    ("half", ti.i32, "1: half list (j > i only)"),
)

State = ti.types.argpack(**{a.name: a.annotation() for a in STATE_ARRAYS})
Neighbours = ti.types.argpack(
    **{name: ti.types.ndarray(dtype=dt, ndim=nd) for name, dt, nd, _ in NEIGHBOUR_ARRAYS},
    **{name: dt for name, dt, _ in NEIGHBOUR_SCALARS})
#: ``real``, ``switch``: :mod:`dem.params`; ``surf`` (ny - 1, nx - 1) patch coefficients and
#: ``cell`` (ny, nx) cell codes of the terrain (:meth:`dem.terrain.HeightField.kernel_arrays`;
#: 1 x 1 zeros on the plane)
Params = ti.types.argpack(real=ti.types.ndarray(dtype=ti.f64, ndim=1),
                          switch=ti.types.ndarray(dtype=ti.i32, ndim=1),
                          surf=ti.types.ndarray(dtype=vec4, ndim=2),
                          cell=ti.types.ndarray(dtype=ti.i32, ndim=2))

_SCALAR_BYTES = {"f64": 8, "i64": 8, "i32": 4, "f32": 4}


def nbytes(a: object) -> int:
    """Bytes of a kernel array: a NumPy array's ``nbytes``, or a ``ti.ndarray``'s elements x
    components x the size of its scalar type."""
    if hasattr(a, "nbytes"):
        return int(a.nbytes)
    size = 1
    for s in tuple(a.shape) + tuple(getattr(a, "element_shape", ())):
        size *= int(s)
    return size * _SCALAR_BYTES[str(a.dtype)]
