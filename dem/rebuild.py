"""The neighbour rebuild: cells, counting sort, 27-cell scan and CSR packing, as Taichi funcs
(shared by the host's :func:`rebuild` kernel and the serial and threads paths, which rebuild
inside their own call) and the host's kernels.

Spatial hash: cells of side reach; slot = (c_x + H2 c_y + H3 c_z) mod 2^bits (primes of
Teschner et al. 2003 for y and z).  x enters unmultiplied, so the ROW = 3 cells c_x - 1 ..
c_x + 1 of a row are consecutive slots and their particles one contiguous run of the
slot-sorted order.  ``st`` and ``nl`` are the packs of :mod:`dem.state`.
"""

import taichi as ti

from dem.state import F_REBUILD, NO_REBUILD, Neighbours, State, ivec3, vec3
from dem.terrain import B_LEFT

ROW = 3
H2, H3 = 19349663, 83492791
#: the cell coordinate (x = y = z) of particles that left the domain (dem.base): far from any
#: cell a particle in the domain can have, and scanned by none
LEFT_CELL = -(2**30)


@ti.func
def cell_slot(c: ivec3, mask: ti.i32) -> ti.i32:
    """The hash slot of integer cell ``c``."""
    h = ti.cast(c[0], ti.u32) + ti.cast(c[1], ti.u32) * ti.u32(H2) + ti.cast(
        c[2], ti.u32) * ti.u32(H3)
    return ti.cast(h & ti.cast(mask, ti.u32), ti.i32)


@ti.func
def scan_run(i: ti.i32, xi: vec3, k0: ti.i32, k1: ti.i32, cc: ivec3, c: ti.i32, cap: ti.i32,
             half: ti.i32, reach2: ti.f64, xref: ti.template(), nl: ti.template()) -> ti.i32:
    """Append to row i every j of order[k0:k1] in the cells (cc_x .. cc_x + ROW - 1, cc_y,
    cc_z) within sqrt(reach2) of xi (j != i; j > i only for a half list); returns the new
    length.  Other cells sharing these slots are told apart by their integer coordinates."""
    for k in range(k0, k1):
        j = nl.order[k]
        cj = nl.cells[j]
        d = xref[j] - xi
        ox = cj[0] - cc[0]
        ok = (j != i) & ((half == 0) | (j > i)) & (ox >= 0) & (ox < ROW) & (
            cj[1] == cc[1]) & (cj[2] == cc[2]) & (d.dot(d) <= reach2)
        nl.rows[i, ti.min(c, cap)] = j  # written always, kept only if ok (branch-free)
        c += ti.select(ok != 0, 1, 0)
    return c


@ti.func
def rebuild_cell(i: ti.i32, x: vec3, cell: ti.f64, mask: ti.i32, st: ti.template(),
                 nl: ti.template()):
    """Step 1 of a rebuild for particle i at position x: xref, integer cell, hash slot; its
    cached pair sum belongs to the old list."""
    st.xref[i] = x
    c = ivec3(ti.floor(x[0] / cell, ti.i32), ti.floor(x[1] / cell, ti.i32),
              ti.floor(x[2] / cell, ti.i32))
    if st.bstate[i] == B_LEFT:  # out of the domain: a cell no particle in it can neighbour
        c = ivec3(LEFT_CELL)
    nl.cells[i] = c
    nl.keys[i] = cell_slot(c, mask)
    st.ctime[i, 0] = -1


@ti.func
def rebuild_sort(st: ti.template(), nl: ti.template()):
    """Step 2 (serial): stable counting sort of the particle ids by slot (ids ascending within
    a slot); no rebuild is due any more."""
    keys = ti.static(nl.keys)
    order = ti.static(nl.order)
    start = ti.static(nl.start)
    count = ti.static(nl.count)
    n = keys.shape[0]
    nslots = start.shape[0]
    st.flags[F_REBUILD] = ti.i64(NO_REBUILD)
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
                 bstate: ti.template(), nl: ti.template()) -> ti.i32:
    """Step 3 for particle i: scan the 27 cells around its own in a fixed order, as 9 rows of
    three x-adjacent cells (consecutive slots: one run of the sorted order each), keep every
    j != i within sqrt(reach2) at xref (``half``: only j > i) in row i; returns the length
    needed (ncount[i] is capped at the rows' capacity).  A particle that left the domain
    (``bstate[i] == B_LEFT``) gets an empty list."""
    start = ti.static(nl.start)
    count = ti.static(nl.count)
    cap = nl.rows.shape[1] - 1  # the last column is scratch for the branch-free append
    xi = xref[i]
    ci = nl.cells[i]
    c = 0
    nrows = ti.select(bstate[i] == B_LEFT, 0, 9)
    for r in range(nrows):  # (a run-time loop: unrolled, the code compiles ~4x longer)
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
            c = scan_run(i, xi, k0, k1, cc, c, cap, half, reach2, xref, nl)
    nl.ncount[i] = ti.min(c, cap)
    return c


@ti.func
def pack_offsets(nl: ti.template(), pad: ti.i32) -> ti.i32:
    """noff = exclusive prefix sum of the list lengths, each rounded up to a multiple of
    ``pad`` (serial); returns the total."""
    ncount = ti.static(nl.ncount)
    noff = ti.static(nl.noff)
    n = ncount.shape[0]
    acc = 0
    for i in range(n):
        noff[i] = acc
        acc += (ncount[i] + pad - 1) // pad * pad
    noff[n] = acc
    return acc


@ti.func
def pack_row(i: ti.i32, nl: ti.template()):
    """Row i at nbr[noff[i]:], same order, padded up to noff[i + 1] with i itself
    (F_ii = 0 exactly, :func:`dem.physics.pair_force`)."""
    o = nl.noff[i]
    c = nl.ncount[i]
    for k in range(c):
        nl.nbr[o + k] = nl.rows[i, k]
    for k in range(o + c, nl.noff[i + 1]):
        nl.nbr[k] = i


@ti.kernel
def rebuild(st: State, nl: Neighbours, slot: ti.i32, from_xref: ti.i32,
            serial: ti.template()) -> ti.i32:
    """Rebuild every neighbour list in one call into the scratch rows; returns the largest
    list length needed.

    1. xref = current positions (unless ``from_xref``: checkpoints rebuild the same list);
       cell = floor(x / reach), slot = hash(cell) & mask (:func:`rebuild_cell`).
    2. Counting sort of the particle ids by slot, stable (:func:`rebuild_sort`).
    3. Each particle scans its 27 cells as 9 rows (:func:`rebuild_scan`); hash collisions are
       told apart by the integer cell coordinates.  The list is a deterministic function of
       xref.
    Steps 1 and 3 are parallel unless ``serial``; the sort is always serial.  The serial and
    threads paths do the same steps inside their own call.
    """
    n = st.xref.shape[0]
    side = nl.cell
    hmask = nl.mask
    r2 = nl.reach2
    half_list = nl.half
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(n):
        x = st.xref[i]
        if from_xref == 0:
            x = st.pos[slot, i]
        rebuild_cell(i, x, side, hmask, st, nl)
    ti.loop_config(serialize=True)
    for _ in range(1):
        rebuild_sort(st, nl)
    need = 0
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(n):
        c = rebuild_scan(i, hmask, half_list, r2, st.xref, st.bstate, nl)
        ti.atomic_max(need, c)
    return need


@ti.kernel
def csr_offsets(nl: Neighbours) -> ti.i32:
    """noff = exclusive prefix sum of the padded list lengths (:func:`pack_offsets`); returns
    the total.  Serial: one pass of n additions."""
    total = 0
    ti.loop_config(serialize=True)
    for _ in range(1):
        total = pack_offsets(nl, nl.pad)
    return total


@ti.kernel
def csr_fill(nl: Neighbours, serial: ti.template()):
    """Copy each particle's row of the rebuild into the flat CSR array (:func:`pack_row`; same
    order within each list, so every gather sums in the same order as over the rows)."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for i in range(nl.noff.shape[0] - 1):
        pack_row(i, nl)
