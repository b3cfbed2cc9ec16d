"""TRIGRS 2.1's outputs read back: list files of depth profiles, output grids, the log.

TRIGRS writes them with list flag -1, -2 or -3 (tr_in line 61; svlist.f95, header in
prpijz.f90)::

    Depth profiles at each cell, TRIGRS, v. 2.1.00c
    Finite-depth no-flow boundary            (or Infinite-depth)
    Cell Number, Slope angle, Step#, Time
    Z         P      Pzero     Ptran      Pbeta       FS      (the columns of the flag)
    cell            1  16.7           1    172800.00          (a5,i12,f6.1,i12,2x,g15.8)
      0.0000       0.0000      -1.0761  ...                   (6(g12.5,1x)), nzs + 1 lines
    cell            1  16.7           2    216000.00
    ...

one block per cell (TRIGRS's cell order) and output time, values to 5 significant digits:
flag -1 ``Z P FS``, -2 ``Z P Pzero Ptran Pbeta FS``, -3 ``Z P FS TH`` (``TH`` only in an
unsaturated run). Z is the depth [m, vertical], P the pressure head [m], TH the volumetric
water content. :func:`read_list_file` returns them as arrays (a ``.gz`` file is read
compressed). The list's ``Step#`` column is the output number 1..nout, not the time step.

Output grids are ESRI ASCII (``.asc``, or ``.txt`` when the tr_in's extension flag is F) in
the output folder: per output time k = 1..nout ``TRfs_min_<suffix>_<k>``,
``TRz_at_fs_min_<suffix>_<k>``, ``TRp_at_fs_min_<suffix>_<k>``,
``TRwater_depth_<suffix>_<k>``, and per rain period ``TRinfilratPer<k><suffix>``,
``TRrunoffPer<k><suffix>``; :func:`read_output_grids` reads those present (FS is 11 at cells
outside the slope limits and where the base is at the surface). :func:`read_log_output_times`
reads the table of output times (number, time step, time) from ``TrigrsLog.txt``.

Pure Python and numpy; imports no other rainslide module but :mod:`coupling.io.grids`.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupling.io.grids import Grid, read_asc

__all__ = ["TrigrsList", "read_list_file", "COLUMNS", "GRIDS", "read_output_grids",
           "read_log_output_times"]

COLUMNS = {"Z P FS": ("z", "p", "fs"),
           "Z P Pzero Ptran Pbeta FS": ("z", "p", "pzero", "ptran", "pbeta", "fs"),
           "Z P FS TH": ("z", "p", "fs", "theta")}
"""The column header lines of the list flags and the names they are read as."""


@dataclass(frozen=True)
class TrigrsList:
    """A TRIGRS list file: ``data[name]`` is (ncell, nout, nz) for each column name; ``cell``
    (ncell,) TRIGRS's 1-based cell numbers, ``slope`` (ncell,) [degrees, to 0.1],
    ``step`` (nout,) output numbers, ``time`` (nout,) [s]."""

    path: Path
    finite_depth: bool
    columns: tuple[str, ...]
    cell: np.ndarray
    slope: np.ndarray
    step: np.ndarray
    time: np.ndarray
    data: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]


def _read_lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt", encoding="latin-1") as fh:
            return fh.read().splitlines()
    except OSError as err:
        raise ValueError(f"{path}: cannot be read ({err.strerror or err})") from None


def read_list_file(path: str | Path) -> TrigrsList:
    """Read a TRIGRS list file (flag -1, -2 or -3; see the module docstring); raises
    ``ValueError`` naming the file and line where it is not one."""
    path = Path(path)
    lines = _read_lines(path)
    if len(lines) < 5 or not lines[0].startswith("Depth profiles at each cell"):
        raise ValueError(f"{path}: line 1: not a TRIGRS list file (expected 'Depth profiles "
                         "at each cell, TRIGRS, ...')")
    finite = lines[1].strip().lower().startswith("finite")
    head = " ".join(lines[3].split())
    if head not in COLUMNS:
        raise ValueError(f"{path}: line 4: column header {lines[3].strip()!r} is not one of "
                         f"{sorted(COLUMNS)}")
    cols = COLUMNS[head]
    blocks: list[tuple[int, float, int, float, list[list[float]]]] = []
    for n, line in enumerate(lines[4:], 5):
        toks = line.split()
        if not toks:
            continue
        if toks[0] == "cell":
            if len(toks) != 5:
                raise ValueError(f"{path}: line {n}: expected 'cell N slope step time', "
                                 f"found {line.strip()!r}")
            try:
                blocks.append((int(toks[1]), float(toks[2]), int(toks[3]), float(toks[4]),
                               []))
            except ValueError:
                raise ValueError(f"{path}: line {n}: expected 'cell N slope step time' (N and "
                                 f"step integers), found {line.strip()!r}") from None
            continue
        if not blocks:
            raise ValueError(f"{path}: line {n}: values before the first 'cell' line")
        if len(toks) != len(cols):
            raise ValueError(f"{path}: line {n}: {len(toks)} values, the header "
                             f"{head!r} has {len(cols)}")
        try:
            blocks[-1][4].append([float(t) for t in toks])
        except ValueError:
            raise ValueError(f"{path}: line {n}: {line.strip()!r} is not a row of numbers"
                             ) from None
    cells = sorted({b[0] for b in blocks})
    steps = sorted({b[2] for b in blocks})
    nz = {len(b[4]) for b in blocks}
    if len(nz) != 1 or len(blocks) != len(cells) * len(steps):
        raise ValueError(f"{path}: {len(blocks)} profiles of {sorted(nz)} nodes for "
                         f"{len(cells)} cells x {len(steps)} output times: not one profile "
                         "of equal length per cell and time")
    nzv = nz.pop()
    arr = np.full((len(cells), len(steps), nzv, len(cols)), np.nan)
    ci = {c: i for i, c in enumerate(cells)}
    si = {s: i for i, s in enumerate(steps)}
    slope = np.zeros(len(cells))
    time = np.zeros(len(steps))
    for c, sl, s, t, rows in blocks:
        arr[ci[c], si[s]] = rows
        slope[ci[c]] = sl
        time[si[s]] = t
    return TrigrsList(path=path, finite_depth=finite, columns=cols,
                      cell=np.asarray(cells), slope=slope, step=np.asarray(steps), time=time,
                      data={name: arr[..., k] for k, name in enumerate(cols)})


GRIDS = {"fs_min": "TRfs_min_{suffix}_{k}", "z_fs_min": "TRz_at_fs_min_{suffix}_{k}",
         "p_fs_min": "TRp_at_fs_min_{suffix}_{k}", "water_depth": "TRwater_depth_{suffix}_{k}",
         "infiltration": "TRinfilratPer{k}{suffix}", "runoff": "TRrunoffPer{k}{suffix}"}
"""TRIGRS's output grid names (k: output number, or rain period for infiltration and
runoff) under the names :func:`read_output_grids` returns them as."""


def read_output_grids(folder: str | Path, suffix: str, asc: bool = True
                      ) -> dict[str, list[Grid]]:
    """The output grids of a TRIGRS run in ``folder`` with identification code ``suffix``
    (the tr_in's, at most 8 characters): ``{name: [grid k=1, k=2, ...]}`` for each name of
    :data:`GRIDS` with a file for k = 1 (then k = 2, ... while they exist). ``asc``: the
    ``.asc`` extension (tr_in flag T), else ``.txt``. A grid that is not an ESRI ASCII grid
    raises :class:`coupling.io.grids.GridError` naming it."""
    folder, ext = Path(folder), ".asc" if asc else ".txt"
    out: dict[str, list[Grid]] = {}
    for name, pattern in GRIDS.items():
        k, grids = 1, []
        while (f := folder / (pattern.format(suffix=suffix, k=k) + ext)).is_file():
            grids.append(read_asc(f))
            k += 1
        if grids:
            out[name] = grids
    return out


def read_log_output_times(path: str | Path) -> list[tuple[int, int, float]]:
    """``(number, time step, time)`` of each output time from TRIGRS's log (``TrigrsLog.txt``
    or its ``.gz``): the table after ``******** Output times ********`` (TRIGRS's notes
    "Nearest available time substituted." between its rows are skipped). Raises ``ValueError``
    naming the file (and line) where the table is missing or malformed."""
    path = Path(path)
    lines = _read_lines(path)
    start = next((n for n, line in enumerate(lines) if "Output times" in line), None)
    if start is None:
        raise ValueError(f"{path}: no '******** Output times ********' table (not a TRIGRS "
                         "2.1 log?)")
    out = []
    for n, line in enumerate(lines[start + 2:], start + 3):
        toks = line.split()
        if "time" in line.lower() and ("unavailable" in line or "substituted" in line):
            continue  # TRIGRS's note after a requested time not on a step
        if len(toks) != 3 or not (toks[0].isdigit() and toks[1].isdigit()):
            break
        try:
            out.append((int(toks[0]), int(toks[1]), float(toks[2])))
        except ValueError:
            raise ValueError(f"{path}: line {n}: expected 'number, timestep #, time', found "
                             f"{line.strip()!r}") from None
    if not out:
        raise ValueError(f"{path}: line {start + 3}: the output times table is empty")
    return out
