"""Runoff routing between grid cells as TRIGRS 2.1 does it (``rnoff``), derived from the TRIGRS
2.0 report (Baum, Savage & Godt 2008, USGS OFR 2008-1159, "Runoff routing") and the user guide
at commit 9bb5ec2; pure numpy, SI units (rates in m/s).

In each rain period n the water arriving at a cell is its rain plus the runoff sent to it by
the cells upslope (run-on). The cells are visited in the computation order of TopoIndex's
``TIcelindxList`` (highest first), so every donor is done before its receptors::

    inflow_i = rain_i + runon_i
    inflow_i >  Ks_i:  infiltration_i = Ks_i,  runoff_i = inflow_i - Ks_i
    inflow_i <= Ks_i:  infiltration_i = inflow_i,  runoff_i = 0
    d_i = 0 and Iz_i < 0 (an exfiltrating cell, water table at the surface):
                       infiltration_i = 0,  runoff_i = inflow_i - Iz_i

and ``runoff_i`` is shared among the receptors r of cell i with TopoIndex's weights w_ir
(``TIdscelList`` / ``TIwfactorList``, summing to 1): runon_r += w_ir runoff_i. The runoff a
cell reports (TRIGRS's ``ro``, its runoff grid) is ``runoff_i``, or only the share w_ii it
keeps where it is listed as its own receptor (an outlet or a pit: that share leaves the grid).
Runoff sent to a cell visited before its donor is added to the runoff that cell reports and
never infiltrates (TRIGRS does the same).

Without routing every cell takes ``min(rain, Ks)`` and the rest is lost
(:attr:`hydro.SlopeProblem.infiltration`); TRIGRS then applies no exfiltration rule.
"""

from __future__ import annotations

import numpy as np

__all__ = ["route_runoff"]


def route_runoff(rain, ks, order, ptr, receptor, weight, *, water_table=None,
                 background=None) -> tuple[np.ndarray, np.ndarray]:
    """Infiltration and runoff per period and cell with run-on (module docstring).

    ``rain`` (nper, ncell) or (ncell,) [m/s]; ``ks`` (ncell,) [m/s]; ``order`` (ncell,) the
    0-based cells in computation order; the receptors of cell k are
    ``receptor[ptr[k]:ptr[k + 1]]`` with weights ``weight[...]`` (``ptr`` (ncell + 1,));
    ``water_table`` (ncell,) initial depths d [m] and ``background`` (ncell,) Iz [m/s] mark
    the exfiltrating cells (d = 0, Iz < 0; None: none). Returns ``(infiltration, runoff)``,
    both shaped like ``rain``. Runoff sent to a cell already visited does not infiltrate (as
    in TRIGRS; :func:`coupling.trigrs.inputs.load_inputs` warns about such lists)."""
    r = np.asarray(rain, dtype=np.float64)
    one = r.ndim == 1
    r = np.atleast_2d(r)
    nper, ncell = r.shape
    ks = np.broadcast_to(np.asarray(ks, dtype=np.float64), (ncell,))
    order = np.asarray(order, dtype=np.int64)
    ptr = np.asarray(ptr, dtype=np.int64)
    receptor = np.asarray(receptor, dtype=np.int64)
    weight = np.asarray(weight, dtype=np.float64)
    if order.shape != (ncell,) or ptr.shape != (ncell + 1,) or \
            receptor.shape != weight.shape or receptor.shape != (int(ptr[-1]),):
        raise ValueError(f"order/ptr/receptor/weight are invalid: order must be ({ncell},), "
                         f"ptr ({ncell + 1},) and receptor, weight (ptr[-1],) alike")
    exfil = np.zeros(ncell, dtype=bool)
    iz = np.zeros(ncell)
    if water_table is not None and background is not None:
        iz = np.broadcast_to(np.asarray(background, dtype=np.float64), (ncell,))
        exfil = (np.broadcast_to(np.asarray(water_table, dtype=np.float64), (ncell,)) == 0.0) \
            & (iz < 0.0)
    infil = np.empty_like(r)
    runoff = np.empty_like(r)
    for n in range(nper):
        ro = np.zeros(ncell)  # run-on until a cell is visited, then what leaves it
        inf = np.empty(ncell)
        rn = r[n]
        for c in order:
            inflow = ro[c] + rn[c]
            if exfil[c]:
                inf[c] = 0.0
                q = inflow - iz[c]
            elif inflow > ks[c]:
                inf[c] = ks[c]
                q = inflow - ks[c]
            else:
                inf[c] = inflow
                ro[c] = 0.0
                continue
            ro[c] = q
            a, b = ptr[c], ptr[c + 1]
            for rc, w in zip(receptor[a:b], weight[a:b], strict=True):
                ro[rc] += q * (w - 1.0) if rc == c else q * w
        infil[n] = inf
        runoff[n] = ro
    if one:
        return infil[0], runoff[0]
    return infil, runoff
