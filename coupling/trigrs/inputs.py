"""TRIGRS 2.1 projects as input: the ``tr_in`` file and every grid and list it names (issue 20).

:func:`read_tr_in` parses a TRIGRS 2.1 initialization file (USGS TRIGRS USER_GUIDE.md,
Table 1; the reader follows ``trini.f95`` line by line) into a frozen :class:`TrigrsProject`;
:func:`load_inputs` reads the grids it names (slope, elevation, property zones, depth to the
base ``zmax``, initial water table, background infiltration, rain per period) and the runoff
routing inputs (D8 receptor grid and the TopoIndex lists) into a :class:`TrigrsInputs` of
per-cell arrays in TRIGRS's cell order. :func:`time_steps` and :func:`depth_nodes` give the
time steps, output times and depth nodes TRIGRS computes at (``trigrs.f90`` lines 284-386 and
the ``Z_loop`` of every solver), so that a peer comparison lines up node by node.

Units. TRIGRS has none of its own: every number is taken as written and the formulas only ask
for one consistent system. Its example projects (and every field documented here) use SI:
lengths in m, times in s, stresses in Pa, unit weights in N/m^3, conductivities and rain in
m/s, diffusivities in m^2/s, the Gardner alpha in 1/m, angles in degrees. A project in other
units (TRIGRS's Srivastava-Yeh example is in cm and h with ``uww = 9800``) reads the same; the
caller decides what the numbers mean.

Paths. TRIGRS opens ``tr_in.txt`` in the working directory (or asks for a name) and then opens
every file name exactly as written, relative to that working directory; the folder of the
elevation grid (the name up to its last ``/`` or ``\\``) is where it looks for the
``TIgrid_size.txt`` / ``GMgrid_size.txt`` / ``TRgrid_size.txt`` size files. Here ``workdir``
defaults to the tr_in file's folder (the working directory of a plain ``trg`` run) and may be
given; absolute names are kept; a ``\\`` in a name is read as a folder separator.

Cell order. TRIGRS numbers the data cells (not NODATA) of a grid from 1, row by row from the
file's first (northern) row, west to east. :class:`TrigrsInputs` keeps that order: cell ``k``
(0-based) is TRIGRS's cell ``k + 1`` and lies at ``rows[k]`` (0 = the file's top row, as in the
ESRI ASCII file) and ``cols[k]``.

Refusals. Every malformed line is a :class:`TrigrsInputError` (a ``ValueError``) naming the
file, the line and what was expected; a grid that is unreadable or does not match the slope
grid is a :class:`coupling.io.grids.GridError` naming the grid (and the tr_in line that named
it). Where TRIGRS itself goes on silently (a wrong-length list read on from the next line, a
zone without properties left at zero, a grid whose NODATA cells differ and so shifts every
later cell), this reader refuses; where TRIGRS corrects a value and says so in its log (tx < 1,
nmax < 2, theta_r > theta_s, the slope limits), it does the same and logs a warning, kept in
``warnings``.

This module is pure Python and numpy: it imports no other rainslide module but
:mod:`coupling.io.grids`.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path, PureWindowsPath

import numpy as np

from coupling.io.grids import Grid, GridError, check_same_grid, read_asc, read_prj

log = logging.getLogger(__name__)

__all__ = ["TrigrsInputError", "Zone", "TrigrsProject", "TrigrsRouting", "TrigrsInputs",
           "TimeSteps", "read_tr_in", "load_inputs", "time_steps", "depth_nodes",
           "read_topoindex_lists"]

FLOW_DIRECTIONS = ("gener", "slope", "hydro")
"""TRIGRS's choices for the beta line (``flowdir``): cos^2(delta) - Iz/Ks, cos^2, 1."""
WATER_TABLE_AS = ("depth", "eleva")
DEEP_OPTIONS = ("zero", "flow", "hydr", "relh")
PLACEHOLDERS = ("none", "no_input")
"""File names TRIGRS projects use for a file they do not read."""
SMT = 0.1
"""TRIGRS's early-time limit of the dimensionless unsaturated time (``smt``, trigrs.f90:44)."""


class TrigrsInputError(ValueError):
    """A malformed tr_in file or routing list: the message names the file, the line and what
    was expected."""


# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Zone:
    """Soil properties of one TRIGRS property zone (tr_in lines 9-14, one block per zone).

    ``unsaturated`` is TRIGRS's ``unsat(iz)``: alpha > 0 and theta_s >= theta_r (trini.f95
    lines 91-104); a zone with alpha <= 0 uses the saturated (Iverson) model.
    """

    number: int
    cohesion: float        # c [Pa]
    phi: float             # friction angle [degrees]
    unit_weight: float     # saturated unit weight of the soil, uws [N/m^3]
    diffusivity: float     # saturated hydraulic diffusivity D0, diffus [m^2/s]
    ks: float              # saturated hydraulic conductivity K_s [m/s]
    theta_sat: float       # saturated volumetric water content [-]
    theta_res: float       # residual volumetric water content [-]
    alpha: float           # Gardner alpha [1/m]; <= 0 selects the saturated model
    unsaturated: bool
    line: int = 0          # tr_in line of the property values


@dataclass(frozen=True)
class TrigrsProject:
    """A parsed TRIGRS 2.1 tr_in file (USER_GUIDE Table 1), values as TRIGRS uses them.

    Grid-or-constant inputs come in pairs: ``zmax``/``zmax_file``, ``depth``/``depth_file``,
    ``rizero``/``rizero_file``, ``rain``/``rain_files``: TRIGRS reads the grid where the tr_in
    value is negative (rain: per period) and then the constant is ``None``; otherwise the file
    is ``None`` (whatever name the line holds). ``lines`` maps field names to their tr_in line.
    """

    source: Path                    # the tr_in file
    workdir: Path                   # where relative names are resolved (TRIGRS's cwd)
    title: str
    tx: int                         # time steps per rain period (unsaturated models)
    nmax: int                       # max. terms of the unsaturated series (>= 2)
    mmax: int                       # > 0: finite depth, max. series terms; < 0: infinite depth
    nzs: int                        # depth intervals: nzs + 1 nodes from zmin to zmax
    zmin: float                     # shallowest depth node [m] (before TRIGRS's reset to 0)
    uww: float                      # unit weight of water [N/m^3]
    t: float                        # duration of the run [s]
    zmax: float | None              # depth of the impermeable base / potential slide [m]
    depth: float | None             # initial depth of the water table [m]
    rizero: float | None            # steady background infiltration I_Z,LT [m/s]
    slope_min: float                # cells with a smaller slope get FS = 11 [degrees]
    slope_max: float                # cells with a larger slope get FS = 11 [degrees]
    zones: tuple[Zone, ...]         # zones[i].number == i + 1
    rain: tuple[float | None, ...]  # rain intensity per period, None = from its grid [m/s]
    capt: tuple[float, ...]         # nper + 1 period limits [s]
    slope_file: Path
    elevation_file: Path
    zone_file: Path | None          # read only with more than one zone
    zmax_file: Path | None
    depth_file: Path | None
    rizero_file: Path | None
    rain_files: tuple[Path | None, ...]
    routing_files: tuple[Path, Path, Path, Path] | None  # nxtfil, ndxfil, dscfil, wffil
    output_folder: Path
    suffix: str                     # up to 8 characters, as TRIGRS truncates it
    save_runoff: bool
    save_fs_min: bool
    save_z_fs_min: bool
    save_p_fs_min: bool
    save_water_table: bool
    water_table_as: str             # "depth" or "eleva"
    save_infiltration: bool
    save_basal_flux: bool
    list_flag: int                  # -9 .. 0: which list / ijz / xmdv files
    list_spacing: int               # down-sampling interval of flags -5, -8
    output_times: tuple[float, ...]  # as written [s]; see time_steps() for TRIGRS's times
    skip_other_steps: bool          # lskip
    analytic_fillable_porosity: bool  # lany
    water_table_rise: bool          # llus: positive pressure head in the rising water table
    psi0_air_entry: bool            # lps0: psi0 = -1/alpha instead of 0
    log_mass_balance: bool
    flow_direction: str             # "gener", "slope" or "hydro"
    background_flux: bool           # bkgrof: add I_Z,LT to the transient rain
    asc_extension: bool             # lasc: output grids end in .asc (else .txt)
    ignore_negative_pressure: bool  # lpge0: psi < 0 -> 0 in FS (saturated models)
    ignore_capillary_fringe: bool   # igcapf
    deep_z: float                   # depth of the Scoops3D deep node (< 0: none) [m]
    deep_option: str                # "zero", "flow", "hydr", "relh"
    lines: dict[str, int] = field(default_factory=dict, compare=False, repr=False)
    warnings: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @property
    def nper(self) -> int:
        return len(self.rain)

    @property
    def nzon(self) -> int:
        return len(self.zones)

    @property
    def infinite_depth(self) -> bool:
        """mmax < 0: the infinite-depth solutions (satinf/ivestp, unsinf/pstpi)."""
        return self.mmax < 0

    @property
    def unsaturated(self) -> bool:
        """TRIGRS's ``unsat0``: some zone uses the unsaturated model, so the run is unsinf or
        unsfin (zones with alpha <= 0 inside it use the saturated solution)."""
        return any(z.unsaturated for z in self.zones)

    @property
    def model(self) -> str:
        """The TRIGRS driver the project runs: "iverson" / "savage" (saturated, one step:
        tx == 1 and one output time), "satinf", "satfin", "unsinf" or "unsfin"
        (trigrs.f90 lines 411-457)."""
        if self.unsaturated:
            return "unsinf" if self.infinite_depth else "unsfin"
        if self.tx == 1 and len(self.output_times) == 1:
            return "iverson" if self.infinite_depth else "savage"
        return "satfin" if self.mmax > 0 else "satinf"

    @property
    def elevation_folder(self) -> Path:
        """Where TRIGRS looks for the grid-size files (the elevation grid's folder)."""
        return self.elevation_file.parent


@dataclass(frozen=True)
class TrigrsRouting:
    """Runoff routing inputs (TopoIndex's files), 0-based cell numbers in TRIGRS's order.

    ``order``: the cells in computation order (highest first; TIcelindxList); receptors of
    cell ``k`` are ``receptor[ptr[k]:ptr[k + 1]]`` with weights ``weight[...]`` (TIdscelList,
    TIwfactorList; a cell listed as its own receptor keeps that share); ``next_cell``: the D8
    receptor of each cell (TIdscelGrid); ``nwf``: TIgrid_size.txt's count of list entries.
    """

    next_cell: np.ndarray
    order: np.ndarray
    ptr: np.ndarray
    receptor: np.ndarray
    weight: np.ndarray
    nwf: int


@dataclass(frozen=True)
class TrigrsInputs:
    """A project's grids as per-cell arrays in TRIGRS's cell order (see the module docstring).

    ``grid`` is the slope grid (degrees; row 0 south, as :mod:`coupling.io.grids` keeps it);
    ``rows``/``cols`` place each cell (row 0 = the file's top row). ``rain`` is (nper, ncell)
    [m/s]; ``zmin`` is TRIGRS's effective shallowest node (0 where the tr_in value is deeper
    than some cell's base or water table, trigrs.f90 line 215).
    """

    project: TrigrsProject
    grid: Grid
    rows: np.ndarray
    cols: np.ndarray
    slope: np.ndarray       # [degrees]
    elevation: np.ndarray   # [m]
    zone: np.ndarray        # 1-based zone numbers
    zmax: np.ndarray        # [m]
    depth: np.ndarray       # [m]
    rizero: np.ndarray      # [m/s]
    rain: np.ndarray        # [m/s]
    zmin: float             # [m]
    routing: TrigrsRouting | None
    routing_note: str       # why routing is off (empty when on)
    prj: str | None = None  # the slope grid's .prj (its CRS as ESRI WKT), None without one

    @property
    def ncell(self) -> int:
        return int(self.rows.size)

    def to_grid(self, values: np.ndarray, source: str = "") -> Grid:
        """Per-cell ``values`` (ncell,) on the slope grid (NaN at NODATA), e.g. for
        :func:`coupling.io.grids.write_asc`."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (self.ncell,):
            raise ValueError(f"values.shape={values.shape!r} is invalid: one value per cell "
                             f"({self.ncell},) is expected")
        v = np.full(self.grid.shape, np.nan)
        v[self.grid.nrows - 1 - self.rows, self.cols] = values
        return Grid(v, self.grid.xll, self.grid.yll, self.grid.cellsize, self.grid.nodata,
                    source=source)


# ------------------------------------------------------------------------------------------
# Fortran list-directed input, the subset tr_in files use
_REAL = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eEdDqQ][+-]?\d+)?$")
_INT = re.compile(r"^[+-]?\d+$")
_LOGICAL = re.compile(r"^\.?([TtFf])")
_SPLIT = re.compile(r"\s*,\s*|\s+")


def _tokens(text: str) -> list[str]:
    """Items of a list-directed record: separated by a comma (with optional blanks) or by
    blanks; ``r*v`` repeats ``v`` r times. An empty item (two commas) stays ""."""
    text = text.strip()
    if not text:
        return []
    out: list[str] = []
    for tok in _SPLIT.split(text):
        m = re.fullmatch(r"(\d+)\*(.*)", tok)
        if m and int(m.group(1)) > 0 and m.group(2):
            out.extend([m.group(2)] * int(m.group(1)))
        else:
            out.append(tok)
    return out


class _Reader:
    """Reads a tr_in file record by record as trini.f95 does, naming line numbers."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.lines = text.splitlines()
        self.i = 0  # index of the next line

    def error(self, line: int, msg: str) -> TrigrsInputError:
        return TrigrsInputError(f"{self.path}: line {line}: {msg}")

    def _next(self, what: str) -> tuple[int, str]:
        if self.i >= len(self.lines):
            raise TrigrsInputError(
                f"{self.path}: the file ends after line {len(self.lines)}; expected {what} "
                "(a TRIGRS 2.1 tr_in file, USER_GUIDE Table 1: is this an older layout?)")
        self.i += 1
        return self.i, self.lines[self.i - 1]

    def text(self, what: str) -> tuple[int, str]:
        """A '(a)' record: the whole line, blanks stripped."""
        n, line = self._next(what)
        return n, line.strip()

    def values(self, kinds: str, what: str) -> tuple[int, list]:
        """A list-directed read of len(kinds) items ('i' integer, 'r' real, 'l' logical,
        'c' word); a list may go on over the next lines, as Fortran reads it, but only
        onto lines of numbers; extra items on the last line are refused."""
        n0, line = self._next(what)
        toks = _tokens(line)
        while len(toks) < len(kinds):
            nxt = self.lines[self.i] if self.i < len(self.lines) else None
            nt = _tokens(nxt) if nxt is not None else []
            if not nt or not all(_REAL.match(t) for t in nt) or any(k not in "ir" for k in
                                                                     kinds[len(toks):]):
                raise self.error(n0, f"{len(toks)} value(s) where {len(kinds)} are expected: "
                                 f"{what}" + (f" (the next line, {nxt.strip()!r}, does not "
                                              "go on with numbers)" if nxt is not None and
                                              nt else ""))
            self.i += 1
            toks += nt
        if len(toks) > len(kinds):
            if len(toks) == len(kinds) + 1 and toks[-1] == "":
                toks = toks[:-1]  # a trailing comma
            else:
                raise self.error(n0, f"{len(toks)} values where {len(kinds)} are expected: "
                                 f"{what} (found {line.strip()!r})")
        out = []
        for k, (kind, tok) in enumerate(zip(kinds, toks, strict=True)):
            item = f"item {k + 1} of {what}"
            if tok == "":
                raise self.error(n0, f"{item} is empty (two commas in a row)")
            if kind == "i":
                if not _INT.match(tok):
                    raise self.error(n0, f"{item}: {tok!r} is not an integer")
                out.append(int(tok))
            elif kind == "r":
                if not _REAL.match(tok):
                    raise self.error(n0, f"{item}: {tok!r} is not a number")
                out.append(float(re.sub("[dDqQ]", "e", tok)))
            elif kind == "l":
                m = _LOGICAL.match(tok)
                if not m:
                    raise self.error(n0, f"{item}: {tok!r} is not T or F (.true. / .false.)")
                out.append(m.group(1) in "Tt")
            else:
                out.append(tok.strip("'\""))
        return n0, out


def _resolve(name: str, workdir: Path) -> Path:
    if "\\" in name:
        name = PureWindowsPath(name).as_posix()
    p = Path(name).expanduser()
    return p if p.is_absolute() else workdir / p


def _other_case(p: Path) -> Path | None:
    """An existing file whose path differs from ``p`` only in letter case (a project written
    on Windows), or None."""
    parts = p.parts
    cur = Path(parts[0])
    for part in parts[1:]:
        if (cur / part).exists():
            cur = cur / part
            continue
        try:
            match = [c for c in cur.iterdir() if c.name.lower() == part.lower()]
        except OSError:
            return None
        if not match:
            return None
        cur = match[0]
    return cur if cur.is_file() else None


class _TrIn:
    """The state of one tr_in read: its reader, working folder, the line of each field and
    the corrections TRIGRS makes (logged once, kept as warnings)."""

    def __init__(self, path: Path, text: str, wd: Path):
        self.path = path
        self.wd = wd
        self.rd = _Reader(path, text)
        self.lines: dict[str, int] = {}
        self.warn: list[str] = []
        self.nper = 0  # set by the header

    def note(self, msg: str) -> None:
        """A correction TRIGRS makes (and logs): logged as a warning and kept."""
        self.warn.append(msg)
        log.warning("%s", msg)

    def filename(self, key: str, what: str) -> str:
        """A heading line, then a file name (not empty, not the next heading)."""
        rd = self.rd
        rd.text(f"the heading line of the {what}")
        n, name = rd.text(f"the file name of the {what}")
        self.lines[key] = n
        if not name:
            raise rd.error(n, f"the file name of the {what} is empty")
        if re.match(r"(?i)(file name|list of|folder where)\b", name):
            raise rd.error(n, f"expected the file name of the {what}, found the heading "
                           f"{name[:40]!r}... (does the list of rain grids above hold more "
                           f"or fewer than nper={self.nper} names?)")
        return name

    def existing(self, key: str, name: str, what: str) -> Path:
        """The file ``name`` (named on the line of ``key``) resolved; refused where missing."""
        p = _resolve(name, self.wd)
        if not p.is_file():
            other = _other_case(p)
            hint = (f"; {other} exists: names are case-sensitive here, as for TRIGRS on this "
                    "system" if other else "")
            raise self.rd.error(self.lines[key], f"the {what} {name!r} does not exist ({p}{hint})")
        return p

    def flag(self, key: str, what: str, kinds: str = "l") -> list:
        """A heading line, then the values of one option line."""
        self.rd.text(f"the heading line before {what}")
        n, v = self.rd.values(kinds, what)
        self.lines[key] = n
        return v


def _read_sizes(p: _TrIn) -> tuple[dict, int]:
    """Lines 1-4: the title; tx, nmax, mmax (TRIGRS's corrections of tx and nmax) and the
    number of zones (returned apart)."""
    rd = p.rd
    rd.text("the heading line 'Name of project'")
    _, title = rd.text("the project name")
    rd.text("the heading line 'tx, nmax, mmax, zones'")
    n, (tx, nmax, mmax, nzon) = rd.values("iiii", "tx, nmax, mmax, zones (4 integers)")
    p.lines["tx"] = n
    if tx < 1:
        p.note(f"{p.path}: line {n}: tx={tx} < 1; TRIGRS uses tx=1")
        tx = 1
    if nmax < 2:
        p.note(f"{p.path}: line {n}: nmax={nmax} < 2; TRIGRS uses nmax=2")
        nmax = 2
    if mmax == 0:
        raise rd.error(n, "mmax=0 is ambiguous (TRIGRS's saturated driver reads it as infinite "
                       "depth, its unsaturated one as finite depth with no series terms): "
                       "mmax > 0 is a finite depth with mmax series terms, mmax < 0 an "
                       "infinite depth")
    if nzon < 1:
        raise rd.error(n, f"zones={nzon}: at least one property zone is expected")
    return dict(title=title, tx=tx, nmax=nmax, mmax=mmax), nzon


def _read_depths_and_time(p: _TrIn) -> dict:
    """Lines 5-6: nzs, zmin, uww, nper, t (nper kept in ``p``)."""
    rd = p.rd
    rd.text("the heading line 'nzs, zmin, uww, nper, t'")
    n, (nzs, zmin, uww, nper, t) = rd.values("irrir", "nzs, zmin, uww, nper, t "
                                             "(integer, 2 numbers, integer, number)")
    p.lines["nzs"] = n
    for bad, msg in ((nzs < 1, f"nzs={nzs}: at least 1 depth interval is expected"),
                     (not zmin >= 0, f"zmin={zmin:g} must be >= 0 (a depth below the ground)"),
                     (not uww > 0, f"uww={uww:g} must be > 0 (the unit weight of water)"),
                     (nper < 1, f"nper={nper}: at least one rain period is expected"),
                     (not t > 0, f"t={t:g} must be > 0 (the duration of the run)")):
        if bad:
            raise rd.error(n, msg)
    p.nper = nper
    return dict(nzs=nzs, zmin=zmin, uww=uww, t=t)


def _read_constants(p: _TrIn) -> tuple[float, float, float, dict]:
    """Lines 7-8: zmax, depth, rizero as written (negative: read the grid) and the slope
    limits as TRIGRS corrects them."""
    p.rd.text("the heading line 'zmax, depth, rizero, Min_Slope_Angle, Max_Slope_Angle'")
    n, (czmax, dep, crizero, slomin, slomax) = p.rd.values(
        "rrrrr", "zmax, depth, rizero, Min_Slope_Angle, Max_Slope_Angle (5 numbers; a "
        "negative zmax, depth or rizero reads its grid)")
    p.lines["zmax"] = n
    s0, s1 = slomin, slomax
    if slomax < 0 or slomax > 90:
        slomax = 90.0
    if slomin < 0 or slomin >= slomax:
        slomin = 0.0
    if (slomin, slomax) != (s0, s1):
        p.note(f"{p.path}: line {n}: slope limits ({s0:g}, {s1:g}) degrees; TRIGRS uses "
               f"({slomin:g}, {slomax:g})")
    return czmax, dep, crizero, dict(slope_min=slomin, slope_max=slomax)


def _zone_number(p: _TrIn, k: int, nzon: int, zones: dict[int, Zone]) -> int:
    """The heading 'zone, N' of the k-th zone block: N in 1..nzon, not given before."""
    rd = p.rd
    n, head = rd.text(f"the heading 'zone, {k}' of zone {k} of zones={nzon}")
    toks = _tokens(head)
    if len(toks) != 2 or not _INT.match(toks[1]):
        raise rd.error(n, f"expected 'zone, N' (a word and the zone number; zone {k} of "
                       f"zones={nzon} on line {p.lines['tx']}), found {head!r}")
    iz = int(toks[1])
    if not 1 <= iz <= nzon:
        raise rd.error(n, f"zone number {iz} is not in 1..{nzon} (zones={nzon} on line "
                       f"{p.lines['tx']})")
    if iz in zones:
        raise rd.error(n, f"zone {iz} is given twice (first on line {zones[iz].line - 2})")
    return iz


def _check_zone_values(p: _TrIn, n: int, iz: int, vals: list[float]) -> None:
    """The 8 property values of zone ``iz``: not negative, the unit weight, diffusivity and
    conductivity positive, phi < 90 degrees, the water contents fractions."""
    c, phi, uws, dif, ks, ths, thr, alp = vals
    names = ("cohesion", "phi", "uws", "diffus", "K-sat", "Theta-sat", "Theta-res")
    for name, v in zip(names, vals[:7], strict=True):
        if v < 0:
            raise p.rd.error(n, f"zone {iz}: {name}={v:g} is negative")
    for name, v in (("uws", uws), ("diffus", dif), ("K-sat", ks)):
        if not v > 0:
            raise p.rd.error(n, f"zone {iz}: {name}={v:g} must be > 0")
    if not phi < 90:
        raise p.rd.error(n, f"zone {iz}: phi={phi:g} degrees must be < 90")
    if ths > 1 or thr > 1:
        raise p.rd.error(n, f"zone {iz}: Theta-sat={ths:g}, Theta-res={thr:g}: water "
                         "contents are fractions <= 1")


def _zone_unsaturated(p: _TrIn, n: int, iz: int, ths: float, thr: float, alp: float) -> bool:
    """TRIGRS's ``unsat(iz)``: alpha > 0 and theta_s >= theta_r (trini.f95 lines 91-104);
    theta_s = theta_r and theta_s >= 1 are refused for the unsaturated model."""
    unsat = alp > 0
    if unsat and ths < thr:
        p.note(f"{p.path}: line {n}: zone {iz}: Theta-res={thr:g} > Theta-sat={ths:g}; TRIGRS "
               "uses the saturated model in this zone")
        unsat = False
    elif unsat and ths == thr:
        raise p.rd.error(n, f"zone {iz}: Theta-sat = Theta-res = {ths:g} with Alpha > 0 "
                         "(the unsaturated model divides by Theta-sat - Theta-res)")
    if unsat and ths >= 1:
        raise p.rd.error(n, f"zone {iz}: Theta-sat={ths:g} must be < 1 for the unsaturated "
                         "model (the specific gravity of the solids divides by 1 - Theta-sat)")
    if ths > 0.95:
        p.note(f"{p.path}: line {n}: zone {iz}: Theta-sat={ths:g} > 0.95 (TRIGRS 2.1.00c says "
               "it will use 0.45, but keeps the value)")
    return unsat


def _read_zones(p: _TrIn, nzon: int) -> tuple[Zone, ...]:
    """Lines 9-14 once per zone: 'zone, N', a heading, the 8 property values."""
    zones: dict[int, Zone] = {}
    for k in range(1, nzon + 1):
        iz = _zone_number(p, k, nzon, zones)
        p.rd.text("the heading line 'cohesion, phi, uws, diffus, K-sat, Theta-sat, Theta-res, "
                  "Alpha'")
        n, vals = p.rd.values("rrrrrrrr", "cohesion, phi, uws, diffus, K-sat, Theta-sat, "
                              "Theta-res, Alpha (8 numbers)")
        _check_zone_values(p, n, iz, vals)
        c, phi, uws, dif, ks, ths, thr, alp = vals
        unsat = _zone_unsaturated(p, n, iz, ths, thr, alp)
        zones[iz] = Zone(iz, c, phi, uws, dif, ks, ths, thr, alp, unsat, line=n)
    return tuple(zones[i] for i in range(1, nzon + 1))


def _read_periods(p: _TrIn) -> tuple[list[float], list[float]]:
    """The rain intensity cri of each period (negative: its grid) and the nper + 1 period
    limits capt (>= 0, increasing)."""
    rd, nper = p.rd, p.nper
    rd.text("the heading line 'cri(1), cri(2), ..., cri(nper)'")
    n, cri = rd.values("r" * nper, f"the rain intensity of each period, cri(1..nper) "
                       f"(nper={nper} numbers)")
    p.lines["cri"] = n
    rd.text("the heading line 'capt(1), capt(2), ..., capt(n), capt(n+1)'")
    n, capt = rd.values("r" * (nper + 1), f"the period limits capt(1..nper+1) (nper+1="
                        f"{nper + 1} numbers)")
    p.lines["capt"] = n
    if any(c < 0 for c in capt):
        raise rd.error(n, f"the period limits {capt} must be >= 0")
    if any(b < a for a, b in zip(capt, capt[1:], strict=False)):
        raise rd.error(n, f"the period limits {capt} are not in increasing order")
    return cri, capt


def _read_grid_files(p: _TrIn, nzon: int, czmax: float, dep: float, crizero: float) -> dict:
    """The six grid names (slope, elevation, zones, zmax, depth, rizero); each grid the
    project reads must exist (zones with more than one zone, the others where their
    constant is negative)."""
    names = {}
    for key, what in (("slope", "slope angle grid (slofil)"),
                      ("elevation", "digital elevation grid (elevfil)"),
                      ("zone", "property zone grid (zonfil)"),
                      ("zmax", "depth grid (zfil)"),
                      ("depth", "initial water table depth grid (depfil)"),
                      ("rizero", "initial infiltration rate grid (rizerofil)")):
        names[key] = p.filename(key + "_file", what)
    return dict(
        slope_file=p.existing("slope_file", names["slope"], "slope angle grid"),
        elevation_file=p.existing("elevation_file", names["elevation"], "elevation grid"),
        zone_file=(p.existing("zone_file", names["zone"], "property zone grid") if nzon > 1
                   else None),
        zmax_file=p.existing("zmax_file", names["zmax"], "depth grid") if czmax < 0 else None,
        depth_file=(p.existing("depth_file", names["depth"], "water table depth grid")
                    if dep < 0 else None),
        rizero_file=(p.existing("rizero_file", names["rizero"], "infiltration rate grid")
                     if crizero < 0 else None))


def _read_rain_files(p: _TrIn, cri: list[float]) -> tuple[Path | None, ...]:
    """One rain grid name a period; the grid must exist where cri of the period is negative."""
    rd, nper = p.rd, p.nper
    rd.text("the heading line 'List of file name(s) of rainfall intensity for each period'")
    rain_files: list[Path | None] = []
    for j in range(nper):
        n, name = rd.text(f"the rain grid of period {j + 1} of nper={nper} (one name a line)")
        p.lines[f"rain_file_{j + 1}"] = n
        if not name or _tokens(name)[0].lower().rstrip(",") in ("file", "list"):
            raise rd.error(n, f"expected the rain grid of period {j + 1} of nper={nper} (one "
                           f"file name or placeholder a line), found {name!r}")
        if cri[j] < 0:
            rain_files.append(p.existing(f"rain_file_{j + 1}", name, f"rain grid of period "
                                         f"{j + 1}"))
        else:
            rain_files.append(None)
    return tuple(rain_files)


def _read_routing_files(p: _TrIn) -> tuple[Path, ...] | None:
    """The four runoff routing names (nxtfil, ndxfil, dscfil, wffil); ``None`` where one is a
    placeholder (no routing)."""
    rnames = [p.filename(k, w) for k, w in (("nxt_file", "D8 runoff receptor grid (nxtfil)"),
                                            ("ndx_file", "runoff computation order list "
                                                         "(ndxfil)"),
                                            ("dsc_file", "runoff receptor list (dscfil)"),
                                            ("wf_file", "runoff weighting factor list (wffil)"))]
    if any(r.lower() in PLACEHOLDERS for r in rnames):
        return None
    return tuple(_resolve(r, p.wd) for r in rnames)


def _read_output_names(p: _TrIn) -> dict:
    """The output folder (not empty) and the suffix of output names (cut to 8 characters,
    as TRIGRS does)."""
    rd = p.rd
    rd.text("the heading line 'Folder where output grid files will be stored'")
    n, folder = rd.text("the output folder")
    p.lines["output_folder"] = n
    if not folder:
        raise rd.error(n, "the output folder is empty (TRIGRS writes into folder + name; "
                       "write ./ for the working directory)")
    rd.text("the heading line 'Identification code to be added to names of output files'")
    n, suffix = rd.text("the identification code (suffix) of output files")
    if len(suffix) > 8:
        p.note(f"{p.path}: line {n}: suffix {suffix!r} is longer than 8 characters; TRIGRS uses "
               f"{suffix[:8]!r}")
        suffix = suffix[:8]
    return dict(output_folder=_resolve(folder, p.wd), suffix=suffix)


def _read_save_flags(p: _TrIn) -> dict:
    """Which grids TRIGRS saves, and the list file flag and its down-sampling interval."""
    flag = p.flag
    (save_runoff,) = flag("save_runoff", "'Save grid files of runoff?' (T or F)")
    (save_fs,) = flag("save_fs_min", "'Save grid of minimum factor of safety?' (T or F)")
    (save_z,) = flag("save_z_fs_min", "'Save grid of depth of minimum factor of safety?' "
                     "(T or F)")
    (save_p,) = flag("save_p_fs_min", "'Save grid of pressure head at depth of minimum "
                     "factor of safety?' (T or F)")
    save_wt, wt_as = flag("save_water_table", "'Save grid of computed water table?' (T or F, "
                          "then depth or eleva)", "lc")
    if wt_as[:5] not in WATER_TABLE_AS:
        raise p.rd.error(p.lines["save_water_table"], f"{wt_as!r} is neither 'depth' nor "
                         "'eleva' (TRIGRS would silently save elevations)")
    (save_inf,) = flag("save_infiltration", "'Save grid files of actual infiltration rate?' "
                       "(T or F)")
    (save_qb,) = flag("save_basal_flux", "'Save grid files of unsaturated zone basal flux?' "
                      "(T or F)")
    list_flag, spacing = flag("list_flag", "the list file flag and the down-sampling "
                              "interval (2 integers)", "ii")
    if not -9 <= list_flag <= 0:
        raise p.rd.error(p.lines["list_flag"], f"list flag {list_flag} is not in -9..0")
    return dict(save_runoff=save_runoff, save_fs_min=save_fs, save_z_fs_min=save_z,
                save_p_fs_min=save_p, save_water_table=save_wt, water_table_as=wt_as[:5],
                save_infiltration=save_inf, save_basal_flux=save_qb, list_flag=list_flag,
                list_spacing=spacing)


def _read_output_times(p: _TrIn) -> tuple[float, ...]:
    """nout, then the nout output times (>= 0, strictly increasing)."""
    (nout,) = p.flag("nout", "the number of output times (an integer)", "i")
    if nout < 1:
        raise p.rd.error(p.lines["nout"], f"{nout} output times: at least one is expected")
    tsav = p.flag("output_times", f"the output times (nout={nout} numbers)", "r" * nout)
    n = p.lines["output_times"]
    if any(v < 0 for v in tsav):
        raise p.rd.error(n, f"output times {tsav} must be >= 0")
    if any(b <= a for a, b in zip(tsav, tsav[1:], strict=False)):
        raise p.rd.error(n, f"output times {tsav} are not strictly increasing (TRIGRS's "
                         "unsaturated time step search never ends on repeated or decreasing "
                         "times)")
    return tuple(tsav)


def _read_model_flags(p: _TrIn) -> dict:
    """The options of the model: skipped steps, fillable porosity, water-table rise, psi0,
    mass balance, flow direction, background flux, output extension, negative pressure,
    capillary fringe, the deep node."""
    flag = p.flag
    (lskip,) = flag("skip_other_steps", "'Skip other timesteps?' (T or F)")
    (lany,) = flag("analytic_fillable_porosity", "'Use analytic solution for fillable "
                   "porosity?' (T or F)")
    (llus,) = flag("water_table_rise", "'Estimate positive pressure head in rising water "
                   "table zone?' (T or F)")
    (lps0,) = flag("psi0_air_entry", "'Use psi0=-1/alpha?' (T or F)")
    (lmass,) = flag("log_mass_balance", "'Log mass balance results?' (T or F)")
    (flowdir,) = flag("flow_direction", "the flow direction (gener, slope or hydro)", "c")
    if flowdir[:5] not in FLOW_DIRECTIONS:
        raise p.rd.error(p.lines["flow_direction"], f"flow direction {flowdir!r} is not one "
                         "of gener, slope, hydro (TRIGRS would silently use 'gener'; write "
                         "gener to keep its result)")
    (bkgrof,) = flag("background_flux", "'Add steady background flux to transient "
                     "infiltration rate?' (T or F)")
    (lasc,) = flag("asc_extension", "'Specify file extension for output grids' (T for .asc, "
                   "F for .txt)")
    (lpge0,) = flag("ignore_negative_pressure", "'Ignore negative pressure head in computing "
                    "factor of safety?' (T or F)")
    (igcapf,) = flag("ignore_capillary_fringe", "'Ignore height of capillary fringe?' "
                     "(T or F)")
    deepz, deepwat = flag("deep", "the deep node's depth and pressure option (a number, then "
                          "zero, flow, hydr or relh)", "rc")
    if deepwat[:4] not in DEEP_OPTIONS:
        raise p.rd.error(p.lines["deep"], f"deep pressure option {deepwat!r} is not one of "
                         "zero, flow, hydr, relh")
    return dict(skip_other_steps=lskip, analytic_fillable_porosity=lany,
                water_table_rise=llus, psi0_air_entry=lps0, log_mass_balance=lmass,
                flow_direction=flowdir[:5], background_flux=bkgrof, asc_extension=lasc,
                ignore_negative_pressure=lpge0, ignore_capillary_fringe=igcapf, deep_z=deepz,
                deep_option=deepwat[:4])


# ------------------------------------------------------------------------------------------
def read_tr_in(path: str | Path, workdir: str | Path | None = None) -> TrigrsProject:
    """Parse a TRIGRS 2.1 tr_in file (USER_GUIDE Table 1, trini.f95) into a
    :class:`TrigrsProject`; relative file names resolve against ``workdir`` (default: the
    file's folder). Every grid the project reads must exist; raises
    :class:`TrigrsInputError` naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as err:
        raise TrigrsInputError(f"{path}: cannot be read ({err.strerror or err})") from None
    wd = Path(workdir) if workdir is not None else path.resolve().parent
    p = _TrIn(path, text, wd)
    sizes, nzon = _read_sizes(p)
    depths = _read_depths_and_time(p)
    czmax, dep, crizero, slopes = _read_constants(p)
    zones = _read_zones(p, nzon)
    cri, capt = _read_periods(p)
    grids = _read_grid_files(p, nzon, czmax, dep, crizero)
    rain_files = _read_rain_files(p, cri)
    routing_files = _read_routing_files(p)
    outputs = _read_output_names(p)
    saved = _read_save_flags(p)
    output_times = _read_output_times(p)
    options = _read_model_flags(p)
    return TrigrsProject(
        source=path, workdir=wd, **sizes, **depths,
        zmax=None if czmax < 0 else czmax, depth=None if dep < 0 else dep,
        rizero=None if crizero < 0 else crizero, **slopes, zones=zones,
        rain=tuple(None if c < 0 else c for c in cri), capt=tuple(capt), **grids,
        rain_files=rain_files, routing_files=routing_files, **outputs, **saved,
        output_times=output_times, **options, lines=p.lines, warnings=tuple(p.warn))


# ------------------------------------------------------------------------------------------
def _grid(project: TrigrsProject, key: str, what: str) -> Grid:
    p = getattr(project, key)
    line = project.lines.get(key)
    try:
        return read_asc(p)
    except GridError as err:
        raise GridError(f"{err} (the {what} named on line {line} of {project.source})") from None


def _on_slope_grid(slope: Grid, other: Grid, what: str, mask: np.ndarray) -> np.ndarray:
    """``other``'s data cells, refused unless it lies on the slope grid with the same NODATA
    cells (TRIGRS numbers each grid's data cells on their own, so a NODATA cell more or less
    shifts every later cell)."""
    check_same_grid(slope, other, what, reference="slope grid")
    omask = ~np.isnan(other.values)
    if not np.array_equal(omask, mask):
        iy, ix = (int(v[0]) for v in np.nonzero(omask != mask))
        has = "a value" if omask[iy, ix] else "NODATA"
        raise GridError(f"{other.name}: the {what} has {has} at row {other.nrows - iy} (from "
                        f"the north), column {ix + 1}, the slope grid {slope.name} "
                        f"{'NODATA' if omask[iy, ix] else 'a value'} (TRIGRS would shift "
                        "every later cell)")
    return other.values[::-1][mask[::-1]]


def _check_range(values: np.ndarray, ok: np.ndarray, grid: Grid, what: str, rule: str,
                 rows: np.ndarray, cols: np.ndarray) -> None:
    if not ok.all():
        k = int(np.nonzero(~ok)[0][0])
        raise GridError(f"{grid.name}: row {rows[k] + 1} (from the north), column "
                        f"{cols[k] + 1}: {what} {values[k]:g} {rule}")


def load_inputs(project: TrigrsProject) -> TrigrsInputs:
    """Read every grid and routing list ``project`` names (as TRIGRS does: a grid only where
    its tr_in value asks for one) into a :class:`TrigrsInputs`.

    Refuses (:class:`coupling.io.grids.GridError`, naming the grid) a grid that does not lie on
    the slope grid or has other NODATA cells, a slope outside 0-90 degrees, a zone number
    without properties (or a zone grid whose largest number is not the number of zones, which
    TRIGRS refuses), a negative depth, base depth or rain; and malformed routing lists
    (:class:`TrigrsInputError`). Runoff routing is on, as in TRIGRS's rnoff.f95, only where
    the four routing files and ``TIgrid_size.txt`` (in the elevation grid's folder) exist;
    otherwise ``routing`` is None and ``routing_note`` says why (logged as a warning when some
    of them exist)."""
    cells = _SlopeCells(project)
    slo = cells.slope_values
    cells.check(slo, (slo >= 0) & (slo <= 90), cells.slope, "slope", "is not in 0..90 degrees")
    elev = cells.on_grid(_grid(project, "elevation_file", "elevation grid"), "elevation grid")
    zone = cells.zones()
    zmax = cells.grid_or_const(project.zmax, "zmax_file", "depth grid", True)
    depth = cells.grid_or_const(project.depth, "depth_file", "water table depth grid", True)
    rizero = cells.grid_or_const(project.rizero, "rizero_file", "infiltration rate grid", False)
    rain = cells.rain()
    zmin = project.zmin
    if zmin > zmax.min() or zmin > depth.min():
        zmin = 0.0  # trigrs.f90 line 215
    routing, why = cells.routing()
    _check_size_files(project, cells.slope, cells.ncell)
    return TrigrsInputs(project=project, grid=cells.slope, rows=cells.rows, cols=cells.cols,
                        slope=slo, elevation=elev, zone=zone, zmax=zmax, depth=depth,
                        rizero=rizero, rain=rain, zmin=zmin, routing=routing,
                        routing_note=why, prj=read_prj(project.slope_file))


class _SlopeCells:
    """The data cells of a project's slope grid (``rows``, ``cols``: row 0 = north, as TRIGRS
    numbers cells) and the reading of the project's other grids onto them."""

    def __init__(self, project: TrigrsProject):
        self.project = project
        self.slope = _grid(project, "slope_file", "slope angle grid")
        self.mask = ~np.isnan(self.slope.values)
        if not self.mask.any():
            raise GridError(f"{self.slope.name}: the slope grid has no data cells")
        top = self.mask[::-1]
        self.rows, self.cols = (a.astype(np.int64) for a in np.nonzero(top))
        self.ncell = self.rows.size
        self.slope_values = self.slope.values[::-1][top]

    def on_grid(self, g: Grid, what: str) -> np.ndarray:
        """The values of ``g`` at the cells (refused where it does not lie on the slope grid
        or has other NODATA cells)."""
        return _on_slope_grid(self.slope, g, what, self.mask)

    def check(self, values: np.ndarray, ok: np.ndarray, g: Grid, what: str, rule: str) -> None:
        """Refuse the first cell where ``ok`` is False, naming it and ``rule``."""
        _check_range(values, ok, g, what, rule, self.rows, self.cols)

    def zones(self) -> np.ndarray:
        """The zone number of each cell: from the zone grid with more than one zone (each
        1..nzon, the largest nzon, as TRIGRS asks), else 1."""
        project = self.project
        if project.nzon <= 1:
            return np.ones(self.ncell, dtype=np.int64)
        zg = _grid(project, "zone_file", "property zone grid")
        zv = self.on_grid(zg, "property zone grid")
        ok = (zv == np.round(zv)) & (zv >= 1) & (zv <= project.nzon)
        self.check(zv, ok, zg, "zone number", f"has no properties in {project.source} "
                   f"(zones 1..{project.nzon})")
        if int(zv.max()) != project.nzon:
            raise GridError(f"{zg.name}: the largest zone number is {int(zv.max())}, the "
                            f"project has {project.nzon} zones (TRIGRS stops: 'Maximum zone "
                            "number does not equal number of property zones')")
        return zv.astype(np.int64)

    def grid_or_const(self, const: float | None, key: str, what: str,
                      nonneg: bool) -> np.ndarray:
        """``const`` at every cell where the tr_in file gives one, else the grid ``key``
        (refused where negative with ``nonneg``)."""
        if const is not None:
            return np.full(self.ncell, float(const))
        g = _grid(self.project, key, what)
        v = self.on_grid(g, what)
        if nonneg:
            self.check(v, v >= 0, g, what, "is negative")
        return v

    def rain(self) -> np.ndarray:
        """(nper, ncell) rain intensity of each period: the tr_in value or its rain grid
        (refused where negative)."""
        project = self.project
        rain = np.empty((project.nper, self.ncell))
        for j, (c, f) in enumerate(zip(project.rain, project.rain_files, strict=True)):
            if c is not None:
                rain[j] = c
                continue
            try:
                g = read_asc(f)
            except GridError as err:
                raise GridError(f"{err} (the rain grid of period {j + 1}, line "
                                f"{project.lines.get(f'rain_file_{j + 1}')} of "
                                f"{project.source})") from None
            rain[j] = self.on_grid(g, f"rain grid of period {j + 1}")
            self.check(rain[j], rain[j] >= 0, g, "rain intensity", "is negative")
        return rain

    def routing(self) -> tuple[TrigrsRouting | None, str]:
        """The routing lists where the four routing files and TIgrid_size.txt exist (as
        rnoff.f95), else None and why (a warning when some of them exist)."""
        project = self.project
        if project.routing_files is None:
            return None, "the tr_in file names no routing files (none / no_input)"
        size_file = project.elevation_folder / "TIgrid_size.txt"
        missing = [str(p) for p in (*project.routing_files, size_file) if not p.is_file()]
        if missing:
            why = ("TRIGRS skips runoff routing when a routing file is missing: "
                   + ", ".join(missing))
            log.warning("%s: %s", project.source, why)
            return None, why
        return _routing(project, self.slope, self.mask, self.rows, self.cols, size_file), ""


def _size_file(path: Path) -> tuple[int, int, int, int]:
    """imax, nrow, ncol, nwf of a TIgrid_size.txt-style file (a heading, then 4 integers)."""
    lines = path.read_text(encoding="latin-1").splitlines()
    toks = _tokens(lines[1]) if len(lines) > 1 else []
    if len(toks) < 4 or not all(_INT.match(t) for t in toks[:4]):
        raise TrigrsInputError(f"{path}: line 2: expected imax, nrow, ncol, nwf (4 integers), "
                               f"found {lines[1].strip() if len(lines) > 1 else 'nothing'!r}")
    a, b, c, d = (int(t) for t in toks[:4])
    return a, b, c, d


def _check_size_files(project: TrigrsProject, slope: Grid, ncell: int) -> None:
    """TRIGRS takes imax, nrow, ncol from the first of TI/GM/TRgrid_size.txt in the elevation
    grid's folder (trigrs.f90 lines 68-95); a stale one would mislead it: warn."""
    for pid in ("TI", "GM", "TR"):
        f = project.elevation_folder / f"{pid}grid_size.txt"
        if f.is_file():
            try:
                imax, nrow, ncol, _ = _size_file(f)
            except (TrigrsInputError, OSError) as err:
                log.warning("%s", err)
                return
            if (imax, nrow, ncol) != (ncell, slope.nrows, slope.ncols):
                log.warning("%s: imax, nrow, ncol = %d, %d, %d, the grids have %d, %d, %d: "
                            "TRIGRS would use the file's numbers (delete it to let TRIGRS "
                            "recount)", f, imax, nrow, ncol, ncell, slope.nrows, slope.ncols)
            return


def read_topoindex_lists(order_file: Path, receptor_file: Path, weight_file: Path,
                         ncell: int, marker: int = -9999
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """TopoIndex's TIcelindxList, TIdscelList and TIwfactorList (as rnoff.f95, irdswm.f and
    srdswm.f read them) -> ``order, ptr, receptor, weight`` with 0-based cell numbers.

    The order list holds ``position cell`` per line for positions 1..ncell; the receptor and
    weight lists hold, one value a line, for each cell 1..ncell in turn: ``marker`` (the
    receptor grid's NODATA in the receptor list, -9999 in the weight list), the cell number,
    then its receptors / weights. Refuses (naming file and line) a short or malformed list,
    cells out of order or missing, receptor and weight lists that disagree, a receptor that is
    not a cell, weights outside (0, 1] or not summing to 1 within 0.005."""
    order = _read_order_list(order_file, ncell)
    receptors = _read_sawtooth(receptor_file, "i", float(marker), ncell)
    weights = _read_sawtooth(weight_file, "r", -9999.0, ncell)
    _check_receptors_weights(receptors, weights, ncell)
    return order, receptors.ptr, receptors.values.astype(np.int64) - 1, weights.values


def _read_order_list(order_file: Path | str, ncell: int) -> np.ndarray:
    """The 0-based cell of each position 1..ncell of TIcelindxList (``position cell`` per
    line, each position and each cell once)."""
    order = np.full(ncell, -1, dtype=np.int64)
    text = Path(order_file).read_text(encoding="latin-1").splitlines()
    seen = np.zeros(ncell, dtype=bool)
    k = 0
    for n, line in enumerate(text, 1):
        toks = _tokens(line)
        if not toks:
            continue
        if k == ncell:
            raise TrigrsInputError(f"{order_file}: line {n}: more than imax={ncell} entries")
        if len(toks) < 2 or not (_INT.match(toks[0]) and _INT.match(toks[1])):
            raise TrigrsInputError(f"{order_file}: line {n}: expected 'position cell' (2 "
                                   f"integers), found {line.strip()!r}")
        j, c = int(toks[0]), int(toks[1])
        if not (1 <= j <= ncell and 1 <= c <= ncell):
            raise TrigrsInputError(f"{order_file}: line {n}: position {j}, cell {c}: both "
                                   f"must be in 1..{ncell}")
        if order[j - 1] >= 0 or seen[c - 1]:
            raise TrigrsInputError(f"{order_file}: line {n}: position {j} or cell {c} is "
                                   "listed twice")
        order[j - 1] = c - 1
        seen[c - 1] = True
        k += 1
    if k < ncell:
        raise TrigrsInputError(f"{order_file}: {k} entries, imax={ncell} cells (TRIGRS stops: "
                               "'Attempt to read past end of file')")
    return order


@dataclass(frozen=True)
class _Sawtooth:
    """A sawtooth list read: cell i's values are ``values[ptr[i]:ptr[i + 1]]``, read from the
    lines ``lines[ptr[i]:ptr[i + 1]]`` of the file ``name`` (as given)."""

    name: Path | str
    ptr: np.ndarray
    values: np.ndarray
    lines: list[int]


def _read_sawtooth(name: Path | str, kind: str, mark: float, ncell: int) -> _Sawtooth:
    """A TIdscelList (``kind`` "i": integers) or TIwfactorList ("r": numbers): for each cell
    1..ncell in turn the marker ``mark``, the cell number, then its values."""
    path = Path(name)
    ptr = np.zeros(ncell + 1, dtype=np.int64)
    vals: list[float] = []
    lines_of: list[int] = []
    cell, expect, pending = 0, "marker", 0
    for n, line in enumerate(path.read_text(encoding="latin-1").splitlines(), 1):
        toks = _tokens(line)
        if not toks:
            continue
        tok = toks[0]
        pat = _INT if kind == "i" else _REAL
        if not pat.match(tok):
            raise TrigrsInputError(f"{path}: line {n}: {tok!r} is not "
                                   f"{'an integer' if kind == 'i' else 'a number'}")
        v = float(re.sub("[dDqQ]", "e", tok))
        if v == mark:
            cell += 1
            if cell > ncell:
                raise TrigrsInputError(f"{path}: line {n}: more than imax={ncell} cells")
            ptr[cell - 1] = len(vals)
            expect = "cell number"
            pending = n
            continue
        if cell == 0:
            raise TrigrsInputError(f"{path}: line {n}: expected the marker {mark:g} that "
                                   "starts each cell's entries")
        if expect == "cell number":
            if v != cell:
                raise TrigrsInputError(f"{path}: line {n}: cell {v:g} where cell {cell} "
                                       f"is expected (cells 1..{ncell} in order, each "
                                       f"after the marker {mark:g} of line {pending})")
            expect = "value"
            continue
        vals.append(v)
        lines_of.append(n)
    if cell < ncell:
        raise TrigrsInputError(f"{path}: {cell} cells listed, imax={ncell}")
    ptr[ncell] = len(vals)
    return _Sawtooth(name, ptr, np.asarray(vals), lines_of)


def _check_receptors_weights(receptors: _Sawtooth, weights: _Sawtooth, ncell: int) -> None:
    """Refuse receptor and weight lists that disagree in their counts, a receptor that is not
    a cell 1..ncell, a weight outside (0, 1] and a cell's weights not summing to 1 within
    0.005."""
    ptr, wptr, rec, w = receptors.ptr, weights.ptr, receptors.values, weights.values
    if not np.array_equal(ptr, wptr):
        c = int(np.nonzero(np.diff(ptr) != np.diff(wptr))[0][0])
        raise TrigrsInputError(f"{weights.name}: cell {c + 1} has {wptr[c + 1] - wptr[c]} "
                               f"weights, {receptors.name} lists {ptr[c + 1] - ptr[c]} "
                               "receptors")
    bad = (rec < 1) | (rec > ncell) | (rec != np.round(rec))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise TrigrsInputError(f"{receptors.name}: line {receptors.lines[i]}: receptor "
                               f"{rec[i]:g} is not a cell 1..{ncell}")
    bad = ~((w > 0) & (w <= 1))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise TrigrsInputError(f"{weights.name}: line {weights.lines[i]}: weight {w[i]:g} is "
                               "not in (0, 1]")
    sums = np.add.reduceat(w, ptr[:-1]) if w.size else np.zeros(ncell)
    sums[np.diff(ptr) == 0] = 0.0
    bad = np.abs(sums - 1.0) > 0.005
    if bad.any():
        c = int(np.nonzero(bad)[0][0])
        raise TrigrsInputError(f"{weights.name}: the weights of cell {c + 1} sum to "
                               f"{sums[c]:.4g}, not 1 (runoff would not be conserved)")


def _routing(project: TrigrsProject, slope: Grid, mask: np.ndarray, rows: np.ndarray,
             cols: np.ndarray, size_file: Path) -> TrigrsRouting:
    nxt_f, ndx_f, dsc_f, wf_f = project.routing_files
    ncell = rows.size
    imax, nrow, ncol, nwf = _size_file(size_file)
    if (imax, nrow, ncol) != (ncell, slope.nrows, slope.ncols):
        raise TrigrsInputError(f"{size_file}: imax, nrow, ncol = {imax}, {nrow}, {ncol}, the "
                               f"slope grid has {ncell} cells in {slope.nrows} x {slope.ncols}")
    try:
        g = read_asc(nxt_f)
    except GridError as err:
        raise GridError(f"{err} (the D8 receptor grid, line {project.lines.get('nxt_file')} "
                        f"of {project.source})") from None
    nxt = _on_slope_grid(slope, g, "D8 receptor grid", mask)
    ok = (nxt == np.round(nxt)) & (nxt >= 1) & (nxt <= ncell)
    _check_range(nxt, ok, g, "receptor", f"is not a cell 1..{ncell}", rows, cols)
    marker = int(g.nodata) if g.nodata is not None else -9999
    order, ptr, rec, w = read_topoindex_lists(ndx_f, dsc_f, wf_f, ncell, marker)
    room = nwf if nwf >= ncell else 2 * ncell  # rnoff.f95 lines 87-93
    if rec.size > room:
        raise TrigrsInputError(f"{size_file}: nwf={nwf}, the lists hold {rec.size} receptors "
                               "(TRIGRS's arrays would overflow)")
    pos = np.empty(ncell, dtype=np.int64)
    pos[order] = np.arange(ncell)
    donor = np.repeat(np.arange(ncell), np.diff(ptr))
    early = (rec != donor) & (pos[rec] < pos[donor])
    if early.any():
        log.warning("%s: %d receptor(s) come before their donor in the computation order %s; "
                    "TRIGRS loses the runoff sent to them", project.source, int(early.sum()),
                    ndx_f)
    return TrigrsRouting(next_cell=nxt.astype(np.int64) - 1, order=order, ptr=ptr,
                         receptor=rec, weight=w, nwf=nwf)


# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeSteps:
    """TRIGRS's time stepping of a project (trigrs.f90 lines 284-386).

    ``times`` (nts + 1,) are the step start times [s] the solvers loop over; ``output_times``
    are the times TRIGRS reports (each requested time moved down to the step it falls in, or
    to t), ``output_steps`` their 1-based step numbers (``ksav``). ``tx`` is the steps per
    period after TRIGRS's increase for the unsaturated models (until a step is no longer than
    the shortest gap between output times). ``moved``: some output time was not on a step.
    ``at_t_only``: the one-step saturated drivers (iverson/savage) compute at ``t`` whatever
    the output time says.
    """

    kper: int
    tx: int
    nts: int
    tinc: float
    times: np.ndarray
    output_steps: tuple[int, ...]
    output_times: tuple[float, ...]
    moved: bool
    at_t_only: bool


def time_steps(project: TrigrsProject) -> TimeSteps:
    """The steps and output times TRIGRS uses for ``project`` (see :class:`TimeSteps`)."""
    f32 = np.float32
    t = float(f32(project.t))
    capt = [float(f32(c)) for c in project.capt] + [t]
    nper = project.nper
    kper = nper
    if t > capt[nper]:
        kper = nper + 1
    else:
        for k in range(nper):
            if capt[k] <= t <= capt[k + 1]:
                kper = k + 1
    tx = project.tx
    nts = kper * tx
    tinc = t / nts
    tsav = [float(f32(v)) for v in project.output_times]
    unsat = project.unsaturated
    if unsat:
        gap = t
        for a, b in zip(tsav, tsav[1:], strict=False):
            gap = min(gap, b - a)
        while tinc > gap:
            tx += 1
            nts = kper * tx
            tinc = t / nts
    tinc_sat = np.zeros(nts + 1)
    m = 0
    for k in range(kper):
        for _ in range(tx):
            tinc_sat[m] = ((capt[k + 1] - capt[k]) if t >= capt[k + 1] else (t - capt[k])) / tx
            m += 1
    steps = np.full(nts + 1, tinc) if unsat else tinc_sat
    times = np.zeros(nts + 1)
    ts = 0.0
    for j in range(nts + 1):
        times[j] = ts
        ts += steps[j]
    ksav, out, moved = [], [], False
    for v in tsav:
        ts, kj, tj = 0.0, 0, v
        for j in range(nts):
            if ts <= v < ts + steps[j]:
                moved |= v != ts
                kj, tj = j + 1, ts
                break
            if v >= t:
                kj, tj = nts + 1, t
                break
            ts += steps[j]
        ksav.append(kj)
        out.append(float(tj))
    return TimeSteps(kper=kper, tx=tx, nts=nts, tinc=tinc, times=times,
                     output_steps=tuple(ksav), output_times=tuple(out), moved=moved,
                     at_t_only=project.model in ("iverson", "savage"))


def depth_nodes(zmax: float, zmin: float, nzs: int) -> np.ndarray:
    """The nzs + 1 depths [m, vertical below the surface] TRIGRS computes at in a cell of base
    depth ``zmax``: from ``zmin`` in steps of (zmax - zmin)/nzs, accumulated as its Z loops do
    (z = z + zinc, from single-precision zmax and zmin)."""
    z0, z1 = float(np.float32(zmin)), float(np.float32(zmax))
    zinc = (z1 - z0) / float(nzs)
    return np.cumsum(np.r_[z0, np.full(nzs, zinc)])

