"""The running water balance of a block of columns (per column, volume per unit area).

Every backend that keeps a balance reports the same terms (running totals since t = 0):

``offered``      rain offered at the surface (the flux surface: R(t); the value surface: what
                 the Dirichlet value draws, = ``infiltrated``; Richards: the rain flux)
``infiltrated``  water that entered through the surface
``runoff``       offered but not taken (a ponded flux surface: offered - infiltrated)
``drained``      water that left through the bottom (negative: it entered there)
``source``       the noise delta of eq. (2) integrated over the column
``clipped``      water added (< 0: removed) by the saturation clip of :meth:`_Problem.clip`
``nonconservative``  eq. (2) with a depth-dependent D(z) is not in conservation form
                 (D multiplies the Laplacian): sum_j w_j (A theta)_j less the two boundary face
                 fluxes; 0 (round-off) for constant D

and, from the storage S = sum_j w_j theta_j (``storage``): ``storage_change`` = S - S(0) and
``closure`` = storage_change - (infiltrated - drained + source + clipped + nonconservative),
``closure_relative`` = |closure| over the largest term. The fractal eq. (2) keeps it in the
transformed variables (w: trapezoid weights in z*, time t*), where the scheme conserves it
(docs/model.md, "Flux surface and water balance"); ``storage_physical_change`` is the same
change of the integral of theta dz in physical depth and ``physical_departure`` its difference
from ``storage_change`` (a property of the fractal model, not an error).
"""

from __future__ import annotations

from typing import Any

import numpy as np

TERMS = ("offered", "infiltrated", "runoff", "drained", "source", "clipped", "nonconservative")
"""The accumulated terms (running totals per column)."""

REPORTED = TERMS + ("storage", "storage_change", "closure", "closure_relative")
"""The keys of :meth:`Balance.report` (Stepper.balance adds the physical-space ones)."""

ROW = {k: i for i, k in enumerate(TERMS)}
"""The row of each term in :attr:`Balance.stacked` and in the rows of :meth:`Balance.add_rows`."""


def trapezoid_weights(x: np.ndarray) -> np.ndarray:
    """w_j with sum_j w_j f_j the trapezoid rule of f over the nodes ``x`` (half cells at the
    ends): the storage weights of the balance."""
    x = np.asarray(x, dtype=float)
    d = np.diff(x)
    w = np.zeros(x.size)
    w[:-1] += 0.5 * d
    w[1:] += 0.5 * d
    return w


def closure(terms: dict[str, np.ndarray], storage_change: np.ndarray) -> tuple[np.ndarray,
                                                                                np.ndarray]:
    """(closure, closure_relative) of a balance: storage change less infiltrated - drained +
    source (+ clipped + nonconservative where present), and |closure| over the largest
    term."""
    net = terms["infiltrated"] - terms["drained"] + terms["source"]
    for k in ("clipped", "nonconservative"):
        if k in terms:
            net = net + terms[k]
    c = storage_change - net
    scale = np.maximum.reduce([np.abs(np.asarray(v, dtype=float)) for k, v in terms.items()
                               if k in TERMS] + [np.abs(storage_change)])
    return c, np.abs(c) / np.maximum(scale, 1e-300)


class Balance:
    """Running totals of :data:`TERMS` for ``ncol`` columns with storage weights ``w``.

    ``theta0`` (n, ncol) the initial columns (their storage is S(0)). :meth:`add` adds a
    step's amounts (to a subset of columns), :meth:`report` gives the balance for the current
    columns, :meth:`state` / :meth:`load_state` carry it through a checkpoint (keys
    ``balance_<term>`` and ``balance_storage0``).

    The totals are one (len(TERMS), ncol) array, :attr:`stacked` (row :data:`ROW` [term]), so
    that a step's amounts are added with one in-place add (:meth:`add_rows`); :attr:`totals`
    are its rows by name.
    """

    def __init__(self, w: np.ndarray, theta0: np.ndarray):
        self.w = np.asarray(w, dtype=float)
        theta0 = np.asarray(theta0, dtype=float)
        self.ncol = theta0.shape[1]
        self.stacked = np.zeros((len(TERMS), self.ncol))
        self.storage0 = self.storage(theta0)

    @property
    def totals(self) -> dict[str, np.ndarray]:
        """The running totals by term (views of the rows of :attr:`stacked`)."""
        return dict(zip(TERMS, self.stacked, strict=True))

    def storage(self, theta: np.ndarray) -> np.ndarray:
        """S = sum_j w_j theta_j per column, (ncol,)."""
        return self.w @ np.asarray(theta, dtype=float)

    def add(self, amounts: dict[str, Any], cols: Any = slice(None)) -> None:
        """Add one step's amounts (a number or an array over ``cols``) to the totals."""
        whole = isinstance(cols, slice) and cols == slice(None)
        for k, v in amounts.items():
            row = self.stacked[ROW[k]]
            if whole:
                row += v
            else:
                row[cols] += v

    def add_rows(self, rows: np.ndarray, cols: np.ndarray | None = None) -> None:
        """Add one step's amounts of every term, ``rows`` (len(TERMS), m) in the order of
        :data:`TERMS`, to the columns ``cols`` (m distinct indices; None: all columns)."""
        if cols is None:
            self.stacked += rows
        else:
            self.stacked[:, cols] += rows

    def report(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The balance of the columns ``theta`` (n, ncol): :data:`REPORTED`, each (ncol,)."""
        out = {k: v.copy() for k, v in self.totals.items()}
        s = self.storage(theta)
        out["storage"] = s
        out["storage_change"] = s - self.storage0
        out["closure"], out["closure_relative"] = closure(out, out["storage_change"])
        return out

    def state(self) -> dict[str, np.ndarray]:
        s = {f"balance_{k}": v.copy() for k, v in self.totals.items()}
        s["balance_storage0"] = self.storage0.copy()
        return s

    def load_state(self, s: dict) -> None:
        for k in (*TERMS, "storage0"):
            name = f"balance_{k}"
            if name not in s:
                raise ValueError(f"state is invalid: it lacks {name!r} (the water balance; a "
                                 "checkpoint of another version?)")
            v = np.array(s[name], dtype=float).reshape(-1)
            if v.shape != (self.ncol,):
                raise ValueError(f"state {name} shape={v.shape} is invalid: expected "
                                 f"{(self.ncol,)}")
            if k == "storage0":
                self.storage0 = v
            else:
                self.stacked[ROW[k]] = v


def scaled(balance: dict[str, np.ndarray], k: np.ndarray) -> dict[str, np.ndarray]:
    """Each column's balance times its multiplier k of eq. (8) (theta = k theta_base; the
    relative closure is unchanged)."""
    k = np.asarray(k, dtype=float)
    return {name: (v if name == "closure_relative" else v * k) for name, v in balance.items()}


def totals(balance: dict[str, np.ndarray]) -> dict[str, float]:
    """The sums over the columns of every amount (unit-area columns), with the worst relative
    closure of any column as ``closure_relative_max``."""
    out = {k: float(np.sum(v)) for k, v in balance.items() if k != "closure_relative"}
    if "closure_relative" in balance:
        out["closure_relative_max"] = float(np.max(balance["closure_relative"], initial=0.0))
    return out
