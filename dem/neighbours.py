"""Verlet neighbour lists by spatial hashing in an unbounded domain (eq. 16).

Cells of side ``reach = max cutoff + skin`` are hashed into a fixed table of 2^k slots (k from N),
so a particle that runs out far beyond the container is neither lost nor wrapped: a collision of
two cells in one slot only adds candidates, which are told apart by their integer cell
coordinates.  Particles are sorted by slot with a stable counting sort inside the rebuild kernel,
so each list comes out in a deterministic order (cells in fixed order, ids ascending within a
cell).
"""

from __future__ import annotations

import logging

import numpy as np
import taichi as ti

from dem import kernels as K
from dem.state import NEIGHBOUR_ARRAYS, Neighbours, nbytes

log = logging.getLogger(__name__)


PARALLEL_SCAN_FROM = 20000  # particle count from which the rebuild's scan runs in parallel
# lists padded to a multiple of 8 (the vectorised gather, :class:`NeighbourList`) below this
# many particles on the CPU; measured: +5-13 % steps/s at N = 3e3 and 3e4, even at 1e5, -5 %
# at 3e5 (the padding's extra gathers then come from beyond the L2 cache)
PAD_BELOW = 100_000


def table_bits(n: int) -> int:
    """log2 of the hash table size: the next power of two >= 2 n (at least 2^10)."""
    return max(10, int(np.ceil(np.log2(max(2 * n, 2)))))


class NeighbourList:
    """Per-particle neighbour lists (ids within ``reach`` at the reference positions): full
    (every j != i) or, with ``half``, only the j > i (each pair once, for the serial path).

    Each list is padded with i itself to a multiple of ``pad`` entries (F_ii = 0 exactly):
    LLVM vectorises the gather 8 entries at a time and does the rest one by one, so with
    ``pad=8`` (the CPU default below ``PAD_BELOW`` particles) every entry takes the vector path
    (step 153 -> 136 us serial, 82 -> 76 us on 2 threads at N = 3000, 11.8 -> 15.0 entries per
    particle).
    """

    def __init__(self, n: int, reach: float, capacity: int, serial: bool = True,
                 half: bool = False, pad: int = 1) -> None:
        self.n = n
        self.half = bool(half)  # each pair once (j > i) instead of in both lists
        self.pad = int(pad)
        self.reach = float(reach)
        self.capacity = int(capacity)
        # serial loops avoid thread sync for small N; the list scan of large N pays to share
        self.serial = bool(serial) and n < PARALLEL_SCAN_FROM
        self.bits = table_bits(n)
        self.mask = (1 << self.bits) - 1
        self.builds = 0
        slots = 1 << self.bits
        # the rebuild writes fixed-width rows (+ scratch column), then they are packed into
        # CSR: nbr = all lists back to back, noff[i]:noff[i + 1] = the list of i
        shapes = {"start": (slots,), "count": (slots,), "rows": (n, self.capacity + 1),
                  "noff": (n + 1,), "nbr": (16,)}
        arrays = {name: ti.ndarray(dtype, shape=shapes.get(name, (n,)))
                  for name, dtype, _, _ in NEIGHBOUR_ARRAYS}
        #: the argument pack the kernels take (:data:`dem.state.Neighbours`)
        self.pack = Neighbours(**arrays, cell=self.reach, reach2=self.reach**2, mask=self.mask,
                               pad=self.pad, half=int(self.half))
        self._arrays = arrays
        for name, a in arrays.items():
            if name not in ("rows", "nbr"):
                setattr(self, name, a)

    # the two arrays that are reallocated as the lists grow or shrink: kept in the pack
    @property
    def rows(self) -> ti.Ndarray:
        """The rebuild's fixed-width scratch rows (capacity + 1 columns)."""
        return self._arrays["rows"]

    @rows.setter
    def rows(self, a: ti.Ndarray) -> None:
        self._arrays["rows"] = a
        self.pack.rows = a

    @property
    def nbr(self) -> ti.Ndarray:
        """The flat CSR neighbour ids."""
        return self._arrays["nbr"]

    @nbr.setter
    def nbr(self, a: ti.Ndarray) -> None:
        self._arrays["nbr"] = a
        self.pack.nbr = a

    def build(self, state: object, slot: int, from_xref: bool = False) -> None:
        """Rebuild from the positions in buffer ``slot`` of the state pack ``state``
        (:data:`dem.state.State`; copied to its ``xref``), or from ``xref`` itself
        (``from_xref``, used by checkpoints so the list is the same as before).  One
        kernel call into fixed-width scratch rows (a second one only when the capacity per
        particle has to grow; an oversized capacity shrinks to 1.25 x the longest list + 4),
        then packed into CSR (``nbr``, ``noff``) in the same order per list, so every result is
        unchanged; the step reads only the used entries (~10 % faster at N = 3e5)."""
        while True:
            need = K.rebuild(state, self.pack, slot, int(from_xref), self.serial)
            if need <= self.capacity:
                break
            self.capacity = int(need * 1.25) + 4
            log.info("neighbour capacity grows to %d per particle", self.capacity)
            self.rows = ti.ndarray(ti.i32, shape=(self.n, self.capacity + 1))
        total = K.csr_offsets(self.pack)
        if total > self.nbr.shape[0]:
            self.nbr = ti.ndarray(ti.i32, shape=(int(total * 1.1) + 16,))
        K.csr_fill(self.pack, self.serial)
        fit = int(need * 1.25) + 4
        if self.capacity > fit + 4:  # smaller scratch rows for the next rebuild
            self.capacity = fit
            self.rows = ti.ndarray(ti.i32, shape=(self.n, self.capacity + 1))
            log.debug("neighbour capacity shrinks to %d per particle", self.capacity)
        self.builds += 1

    def memory_bytes(self) -> int:
        """Bytes of the arrays the list holds now (the list, its scratch and the hash table)."""
        return sum(nbytes(a) for a in self._arrays.values())

    def pairs(self) -> np.ndarray:
        """All listed (i, j) with i < j, shape (P, 2), sorted (for tests)."""
        off = self.noff.to_numpy()
        cnt = np.diff(off)
        ii = np.repeat(np.arange(self.n), cnt)
        jj = self.nbr.to_numpy()[:off[-1]]
        keep = ii < jj
        p = np.stack([ii[keep], jj[keep]], axis=1).astype(np.int64)
        return p[np.lexsort((p[:, 1], p[:, 0]))]


def brute_force_pairs(positions: np.ndarray, cut: np.ndarray | float) -> np.ndarray:
    """All (i, j), i < j, with |x_i - x_j| <= cut (scalar or (N, N) matrix), O(N^2) reference."""
    x = np.asarray(positions, dtype=np.float64)
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    cut2 = np.asarray(cut, dtype=np.float64) ** 2
    i, j = np.nonzero(np.triu(d2 <= cut2, k=1))
    return np.stack([i, j], axis=1).astype(np.int64)
