"""The per-column water balance of a run (:meth:`hydro.Stepper.balance`, :mod:`hydro.balance`).

* :class:`BalanceColumnsRecorder`: the column record (:class:`coupling.io.output.ColumnsRecorder`)
  that also keeps the balance at every frame, in a scratch file of its own that a resumed run
  continues (as the theta frames); ``columns.npz`` gets ``balance_<term>`` arrays (nt, ncol).
* :func:`summary`: the ``water_balance`` block of ``summary.json`` (totals over the columns,
  the worst relative closure, per-column values for up to :data:`PER_COLUMN_MAX` columns).
* :func:`section_water_balance`, :func:`figure` and :func:`storm_figure`: the water-balance
  section of ``rainslide analyze`` (rain, infiltration, runoff, storage, drainage and closure
  against time; and the storm with the landslide: intensity, infiltration rate, balance, the
  fraction of columns with FS < 1 and of mobile particles).

The amounts are volumes per unit area of a column, in the variables the backend conserves:
z* and t* for the fractal eq. (2), the L1 (Caputo) sense for eq. (1), physical for richards
(docs/model.md, "Flux surface and water balance").
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path
from typing import Any

import numpy as np

from coupling.io import output
from hydro.balance import totals

log = logging.getLogger(__name__)

SAVED = ("offered", "infiltrated", "runoff", "drained", "source", "clipped", "nonconservative",
         "storage_change", "closure", "physical_departure")
"""The balance terms written per frame into ``columns.npz`` (``balance_<term>``), where the
backend reports them."""

PER_COLUMN_MAX = 4096
"""summary.json lists the per-column balance up to this many columns (columns.npz always)."""


def variables(hyd) -> str:
    """In which variables the backend's balance is kept (for the reports)."""
    from hydro import FractalProblem, FractionalProblem

    pb = hyd.problem
    if isinstance(pb, FractalProblem):
        return "z*, t* (eq. 2: storage = integral of theta dz*)"
    if isinstance(pb, FractionalProblem):
        return "L1 (eq. 1: each amount is the discrete I^alpha of its rate)"
    return "physical depth and time"


def summary(hyd) -> dict[str, Any] | None:
    """The ``water_balance`` block of summary.json, or None without a balance."""
    if hyd is None:
        return None
    b = hyd.balance()
    if b is None:
        return None
    out: dict[str, Any] = {
        "variables": variables(hyd),
        "surface": getattr(hyd.problem, "surface_condition", "flux"),
        "totals": totals(b),
        "columns": hyd.ncol,
    }
    if hyd.ncol <= PER_COLUMN_MAX:
        out["per_column"] = {k: [float(x) for x in v] for k, v in b.items()}
    return out


class BalanceColumnsRecorder(output.ColumnsRecorder):
    """The column record with the water balance of every frame (the balance of ``hyd`` when
    a frame is recorded); resumed like the theta frames."""

    def __init__(self, run_dir: Path, every: int, total_steps: int, ncol: int, nz1: int,
                 dt: float, hyd, resume: bool = False, at_end: bool = False):
        super().__init__(run_dir, every, total_steps, ncol, nz1, dt, resume=resume,
                         at_end=at_end)
        self.hyd = hyd
        self._pm = self._head_record(Path(run_dir), ncol, nz1, resume)
        b = hyd.balance()
        self.terms = tuple(k for k in SAVED if b is not None and k in b)
        self._bm = None
        if not self.terms:
            return
        self.bpath = Path(run_dir) / "columns.balance.scratch.npy"

        def stored(f) -> np.ndarray | None:
            if all(f"balance_{k}" in f.files for k in self.terms):
                return np.stack([f[f"balance_{k}"] for k in self.terms], axis=1)
            return None

        self._bm = self._scratch(self.bpath, (len(self.terms), ncol), stored, resume)

    def _head_record(self, run_dir: Path, ncol: int, nz1: int, resume: bool):
        """The pressure head's frames (nframes, ncol, nz+1) where the backend has one
        (``hydro.Stepper.pressure_head``: richards, iverson, srivastava-yeh), else None;
        resumed from its scratch file or ``columns.npz``'s ``pressure_head``."""
        if self.hyd.pressure_head is None:
            return None
        self.ppath = run_dir / "columns.psi.scratch.npy"
        return self._scratch(self.ppath, (ncol, nz1), lambda f: f["pressure_head"]
                             if "pressure_head" in f.files else None, resume)

    def _scratch(self, path: Path, frame: tuple[int, ...], stored, resume: bool):
        """A scratch record (nframes, *frame) at ``path``; resumed from the scratch file, else
        from ``stored(columns.npz)`` (None: nothing stored), the frames that fit."""
        shape = (len(self.frame_steps), *frame)
        old = None
        npz = path.parent / "columns.npz"
        if resume and path.exists():
            old = np.load(path, mmap_mode="r")
        elif resume and npz.exists():
            with np.load(npz) as f:
                old = stored(f)
        new = path.with_suffix(".tmp.npy")
        mm = np.lib.format.open_memmap(new, mode="w+", dtype=np.float64, shape=shape)
        if old is not None and old.shape[1:] == shape[1:]:
            n = min(old.shape[0], shape[0])
            mm[:n] = old[:n]
        del old
        new.replace(path)
        output.rundir.note_written(path)
        return mm

    def record(self, step: int, theta_cols: np.ndarray) -> None:
        super().record(step, theta_cols)
        i = self.index(step)
        if self._pm is not None and i < self._pm.shape[0]:
            self._pm[i] = self.hyd.pressure_head
        if self._bm is not None and i < self._bm.shape[0]:
            b = self.hyd.balance()
            self._bm[i] = np.stack([b[k] for k in self.terms])

    def arrays(self, last_step: int, z: np.ndarray, xy: np.ndarray, k: np.ndarray,
               extra: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The column arrays with ``balance_<term>`` (nt, ncol) after the ``extra`` ones."""
        extra = dict(extra or {})
        if self._pm is not None:
            self._pm.flush()
            extra["pressure_head"] = np.array(self._pm[:self.count(last_step)])
        if self._bm is not None:
            n = self.count(last_step)
            self._bm.flush()
            for j, name in enumerate(self.terms):
                extra[f"balance_{name}"] = np.array(self._bm[:n, j, :])
        return super().arrays(last_step, z, xy, k, extra)

    def close(self, delete: bool = False) -> None:
        super().close(delete)
        if self._pm is not None:
            self._pm.flush()
            self._pm = None
            if delete:
                with contextlib.suppress(FileNotFoundError):
                    self.ppath.unlink()
        if self._bm is None:
            return
        self._bm.flush()
        self._bm = None
        if delete:
            with contextlib.suppress(FileNotFoundError):
                self.bpath.unlink()


# ------------------------------------------------------------------------------------------
# analysis
# ------------------------------------------------------------------------------------------
_CURVES = (("offered", "rain offered"), ("infiltrated", "infiltrated"), ("runoff", "runoff"),
           ("storage_change", "stored (change)"), ("drained", "drained at the bottom"),
           ("source", "noise source"))








