"""ESRI ASCII grids (``.asc``): the terrain, soil-thickness and release-mask inputs (issue 14).

The format TRIGRS, Scoops3D, ArcGIS and GDAL read and write::

    ncols         4
    nrows         3
    xllcorner     500000.0        (or xllcenter: the centre of the lower-left cell)
    yllcorner     4100000.0       (or yllcenter)
    cellsize      10.0
    NODATA_value  -9999           (optional)
    z z z z                       (the northernmost row first, one row per line)
    ...

Header keys are case-insensitive and may come in any order. :func:`read_asc` returns a
:class:`Grid` whose ``values`` are (nrows, ncols) float64 with **row 0 the southernmost**
(the file's last row: the flip is done here) and NaN for NODATA; :func:`write_asc` writes the
file back (north first, ``xllcorner``, NODATA for NaN) so that a round trip returns the same
numbers bit for bit (values are written with ``repr``).

Every refusal is a :class:`GridError` (a ``ValueError``) naming the file, the line (and for a
value its row and column) and what is wrong: a malformed header (a missing, repeated, unknown
or non-numeric key, corner and centre both given, a non-positive size), a row of the wrong
length, a value that is not a number, a NaN or infinite value outside NODATA, too few or too
many rows; :func:`check_same_grid` refuses a mask or thickness grid that does not lie on the
terrain's grid.

A grid is in the file's units (metres); :func:`height_field` turns a terrain grid into the
particles' :class:`dem.terrain.HeightField` in model units (``scale`` metres per model unit).
GeoTIFF (``.tif``, ``.tiff``) is read by :func:`read_geotiff` through ``rasterio``, the
optional extra ``pip install 'rainslide[geotiff]'``: band 1 of a north-up raster with square
cells, its nodata value as NaN; :func:`read_grid` picks the reader by the file's ending.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coupling.io.output import atomic_path, atomic_write_bytes
from hydro.files import InputFileError, check_regular, read_regular

log = logging.getLogger(__name__)

__all__ = ["Grid", "GridError", "check_same_grid", "height_field", "read_asc", "read_geotiff",
           "read_crs", "read_grid", "read_prj", "write_asc", "write_geotiff", "write_prj"]

DEFAULT_NODATA = -9999.0
"""NODATA_value written for NaN cells when the grid has none of its own."""
MAX_CELLS = 50_000_000
"""Largest grid read (ncols x nrows): 400 MB of float64, far beyond a particle scene."""
MAX_GRID_BYTES = 1 << 30
"""Largest grid file read (1 GiB: MAX_CELLS values of about 20 characters); a path that is
not a regular file (a FIFO, /dev/zero) is refused before it is opened."""
SENTINELS = (-9999.0, -99999.0, -999999.0, -32767.0, -32768.0, -3.4028234663852886e38,
             -3.4028235e38)
"""Values that GIS tools write for a missing cell (and any value <= -1e30, a float fill): in a
grid that declares no NODATA_value they are refused, not read as heights."""
_KEYS = ("ncols", "nrows", "xllcorner", "xllcenter", "yllcorner", "yllcenter", "cellsize",
         "nodata_value")


class GridError(ValueError):
    """An unusable grid file: the message names the file, where (line, row, column) and what
    is wrong."""


@dataclass(frozen=True)
class Grid:
    """A raster on a regular square grid, in the file's units.

    ``values`` (nrows, ncols) float64, row 0 = the southernmost row (lowest y), column 0 = the
    westernmost (lowest x), NaN = NODATA. ``xll, yll`` = the lower-left *corner* of cell
    (0, 0); ``nodata`` the NODATA_value of the file (``None``: the file had none).
    """

    values: np.ndarray
    xll: float
    yll: float
    cellsize: float
    nodata: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 1:
            raise ValueError(f"values.shape={v.shape!r} is invalid: values must be "
                             "(nrows, ncols) with nrows, ncols >= 1")
        for name in ("xll", "yll", "cellsize"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float, np.floating)) and math.isfinite(x)):
                raise ValueError(f"{name}={x!r} is invalid: {name} must be a finite number")
        if not self.cellsize > 0:
            raise ValueError(f"cellsize={self.cellsize!r} is invalid: cellsize must be > 0")
        if np.isinf(v).any():
            raise ValueError("values is invalid: values must be finite or NaN (NODATA)")
        object.__setattr__(self, "values", v)

    @property
    def nrows(self) -> int:
        return int(self.values.shape[0])

    @property
    def ncols(self) -> int:
        return int(self.values.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return self.nrows, self.ncols

    @property
    def x0(self) -> float:
        """x of the centre of cell (0, 0)."""
        return self.xll + 0.5 * self.cellsize

    @property
    def y0(self) -> float:
        """y of the centre of cell (0, 0)."""
        return self.yll + 0.5 * self.cellsize

    @property
    def name(self) -> str:
        return self.source or "<grid>"

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(x (ncols,), y (nrows,)) of the cell centres."""
        return (self.x0 + self.cellsize * np.arange(self.ncols),
                self.y0 + self.cellsize * np.arange(self.nrows))


# ------------------------------------------------------------------------------------------
def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise GridError(f"{where}: {text!r} is not a number") from None


def _sentinels(values: np.ndarray) -> np.ndarray:
    """Where ``values`` holds a NODATA sentinel of :data:`SENTINELS` (or a value <= -1e30)."""
    return np.isin(values, SENTINELS) | (values <= -1e30)


def _sentinel_refusal(where: str, cell: str, fix: str | None = None) -> str:
    fix = fix or f"the header line 'NODATA_value {cell}'"
    return (f"{where}: {cell} looks like a NODATA sentinel but the file declares no NODATA "
            f"value, so it would be read as data; add {fix}, or replace the value")


def _header(lines: list[str], name: str) -> tuple[dict[str, float], int]:
    """The header keys (lower case) -> value and the index of the first data line."""
    head: dict[str, float] = {}
    i = 0
    while i < len(lines):
        cells = lines[i].split()
        if not cells:
            i += 1
            continue
        key = cells[0].lower()
        if key not in _KEYS:
            try:
                float(cells[0])
            except ValueError:
                raise GridError(f"{name}: line {i + 1}: unknown header key {cells[0]!r} "
                                f"(an ESRI ASCII grid has ncols, nrows, xllcorner or "
                                "xllcenter, yllcorner or yllcenter, cellsize, "
                                "NODATA_value)") from None
            break  # the first data row
        if len(cells) != 2:
            raise GridError(f"{name}: line {i + 1}: header line {lines[i].strip()!r} must be "
                            f"'{cells[0]} VALUE'")
        if key in head:
            raise GridError(f"{name}: line {i + 1}: header key {cells[0]!r} given twice")
        head[key] = _number(cells[1], f"{name}: line {i + 1}: header {cells[0]}")
        i += 1
    for k in ("ncols", "nrows", "cellsize"):
        if k not in head:
            raise GridError(f"{name}: malformed header: {k} is missing")
    for axis in ("x", "y"):
        corner, centre = f"{axis}llcorner", f"{axis}llcenter"
        if corner in head and centre in head:
            raise GridError(f"{name}: malformed header: both {corner} and {centre} given")
        if corner not in head and centre not in head:
            raise GridError(f"{name}: malformed header: {corner} (or {centre}) is missing")
    for k in ("ncols", "nrows"):
        v = head[k]
        if not (math.isfinite(v) and v == int(v) and v >= 1):
            raise GridError(f"{name}: malformed header: {k}={v!r} must be an integer >= 1")
    cs = head["cellsize"]
    if not (math.isfinite(cs) and cs > 0):
        raise GridError(f"{name}: malformed header: cellsize={cs!r} must be a finite number > 0")
    for k in ("xllcorner", "xllcenter", "yllcorner", "yllcenter", "nodata_value"):
        if k in head and not math.isfinite(head[k]):
            raise GridError(f"{name}: malformed header: {k}={head[k]!r} must be finite")
    if head["ncols"] * head["nrows"] > MAX_CELLS:
        raise GridError(f"{name}: malformed header: {int(head['ncols'])} x "
                        f"{int(head['nrows'])} cells, more than {MAX_CELLS}")
    return head, i


def read_asc(path: str | Path) -> Grid:
    """Read an ESRI ASCII grid (see the module docstring); raises :class:`GridError`."""
    path = Path(path)
    name = str(path)
    try:
        text = read_regular(path, MAX_GRID_BYTES).decode("ascii", errors="strict")
    except InputFileError as err:
        raise GridError(f"{name}: {err}") from None
    except UnicodeDecodeError as err:
        raise GridError(f"{name}: not an ASCII grid (byte 0x{err.object[err.start]:02x} at "
                        f"offset {err.start})") from None
    lines = text.splitlines()
    head, first = _header(lines, name)
    ncols, nrows = int(head["ncols"]), int(head["nrows"])
    cs = head["cellsize"]
    xll = head["xllcorner"] if "xllcorner" in head else head["xllcenter"] - 0.5 * cs
    yll = head["yllcorner"] if "yllcorner" in head else head["yllcenter"] - 0.5 * cs
    nodata = head.get("nodata_value")
    rows: list[np.ndarray] = []
    row_lines: list[int] = []
    for i in range(first, len(lines)):
        cells = lines[i].split()
        if not cells:
            continue
        r = len(rows) + 1  # row number in the file, 1 = north
        if r > nrows:
            raise GridError(f"{name}: line {i + 1}: more data rows than nrows={nrows}")
        if len(cells) != ncols:
            raise GridError(f"{name}: line {i + 1} (row {r} of {nrows}, counted from the "
                            f"north): {len(cells)} values, ncols is {ncols}")
        row = np.empty(ncols)
        for c, cell in enumerate(cells):
            where = f"{name}: line {i + 1} (row {r}, column {c + 1})"
            v = _number(cell, where)
            if not math.isfinite(v):
                raise GridError(f"{where}: {cell!r} is not a finite number (a missing value "
                                f"is written as NODATA_value"
                                + (f"={nodata:g})" if nodata is not None else ", which this "
                                   "file's header does not give)"))
            row[c] = v
        rows.append(row)
        row_lines.append(i + 1)
    if len(rows) != nrows:
        raise GridError(f"{name}: {len(rows)} data rows, nrows is {nrows}")
    values = np.stack(rows)
    if nodata is None:
        sent = _sentinels(values)
        if sent.any():
            r, c = (int(v[0]) for v in np.nonzero(sent))
            raise GridError(_sentinel_refusal(f"{name}: line {row_lines[r]} (row {r + 1}, "
                                              f"column {c + 1})", lines[row_lines[r] - 1]
                                              .split()[c]))
    values = values[::-1].copy()  # row 0 = south
    if nodata is not None:
        values[values == nodata] = np.nan
    log.info("read %s: %d x %d cells of %g, lower-left corner (%g, %g), %d NODATA", name,
             nrows, ncols, cs, xll, yll, int(np.isnan(values).sum()))
    return Grid(values, float(xll), float(yll), float(cs), nodata, source=name)


GEOTIFF_SUFFIXES = (".tif", ".tiff")


def read_geotiff(path: str | Path) -> Grid:
    """Read band 1 of a GeoTIFF as a :class:`Grid` (row 0 south, NaN for its nodata value)
    through ``rasterio`` (the ``geotiff`` extra); refuses, naming the file, a raster that is
    rotated, not north-up or without square cells, and says how to install rasterio."""
    path = Path(path)
    name = str(path)
    try:
        check_regular(path, MAX_GRID_BYTES)
    except InputFileError as err:
        raise GridError(f"{name}: " + str(err).replace("cannot be read", "cannot be read as a "
                                                       "GeoTIFF", 1)) from None
    try:
        import rasterio
    except ImportError:
        raise GridError(f"{name}: reading GeoTIFF needs rasterio (pip install "
                        f"'rainslide[geotiff]'), or convert it: gdal_translate -of AAIGrid "
                        f"{path.name} {path.stem}.asc") from None
    try:
        with rasterio.open(path) as src:
            values = src.read(1).astype(np.float64)
            tr, nodata = src.transform, src.nodata
    except (rasterio.errors.RasterioError, OSError) as err:
        raise GridError(f"{name}: cannot be read as a GeoTIFF ({err})") from None
    if tr.b != 0.0 or tr.d != 0.0:
        raise GridError(f"{name}: a rotated raster (transform {tuple(tr)[:6]}) is not a grid "
                        "of square cells along x and y")
    if not (tr.a > 0.0 and tr.e < 0.0):
        raise GridError(f"{name}: not north-up (pixel size {tr.a:g} x {tr.e:g}; expected a "
                        "positive width and a negative height)")
    if not math.isclose(tr.a, -tr.e, rel_tol=1e-9):
        raise GridError(f"{name}: cells of {tr.a:g} x {-tr.e:g} are not square")
    nrows = values.shape[0]
    values = values[::-1].copy()  # row 0 = south
    if nodata is not None and math.isfinite(nodata):
        values[values == nodata] = np.nan
    elif nodata is not None:
        values[~np.isfinite(values)] = np.nan
    bad = ~np.isfinite(values) & ~np.isnan(values)
    if bad.any():
        iy, ix = (int(v[0]) for v in np.nonzero(bad))
        raise GridError(f"{name}: row {nrows - iy} (from the north), column {ix + 1}: "
                        f"{values[iy, ix]!r} is not a finite number")
    if nodata is None:
        sent = _sentinels(values)
        if sent.any():
            iy, ix = (int(v[0]) for v in np.nonzero(sent))
            raise GridError(_sentinel_refusal(f"{name}: row {nrows - iy} (from the north), "
                                              f"column {ix + 1}", repr(float(values[iy, ix])),
                                              f"a nodata value (gdal_edit.py -a_nodata "
                                              f"{float(values[iy, ix]):g} FILE)"))
    if np.isnan(values).any() and nodata is None:
        iy, ix = (int(v[0]) for v in np.nonzero(np.isnan(values)))
        raise GridError(f"{name}: row {nrows - iy} (from the north), column {ix + 1}: NaN, "
                        "and the file declares no nodata value")
    xll, yll = float(tr.c), float(tr.f + tr.e * nrows)
    log.info("read %s: %d x %d cells of %g, lower-left corner (%g, %g), %d NODATA", name,
             nrows, values.shape[1], tr.a, xll, yll, int(np.isnan(values).sum()))
    return Grid(values, xll, yll, float(tr.a), None if nodata is None else float(nodata),
                source=name)


def read_grid(path: str | Path) -> Grid:
    """:func:`read_geotiff` for a ``.tif`` / ``.tiff`` file, else :func:`read_asc`."""
    if Path(path).suffix.lower() in GEOTIFF_SUFFIXES:
        return read_geotiff(path)
    return read_asc(path)


def write_geotiff(path: str | Path, grid: Grid, crs: Any = None,
                  nodata: float | None = None) -> Path:
    """Write ``grid`` as a single-band float64 north-up GeoTIFF through ``rasterio`` (the
    ``geotiff`` extra), NaN as ``nodata`` (default: the grid's own NODATA_value, else -9999),
    tagged with ``crs`` (anything rasterio takes: "EPSG:32610", WKT; None: untagged).
    Atomic (``coupling.io.output.atomic_path``); :func:`read_geotiff` reads it back."""

    path = Path(path)
    try:
        import rasterio
        from rasterio.transform import from_origin
    except ImportError:
        raise GridError(f"{path}: writing GeoTIFF needs rasterio (pip install "
                        "'rainslide[geotiff]')") from None
    nd = nodata if nodata is not None else (grid.nodata if grid.nodata is not None
                                            else DEFAULT_NODATA)
    if not math.isfinite(nd) or np.any(grid.values == nd):
        raise ValueError(f"nodata={nd!r} is invalid: nodata must be a finite number that is "
                         "not a value of the grid")
    band = np.where(np.isnan(grid.values), nd, grid.values)[::-1]  # row 0 = north
    transform = from_origin(grid.xll, grid.yll + grid.cellsize * grid.nrows, grid.cellsize,
                            grid.cellsize)
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", height=grid.nrows, width=grid.ncols,
                           count=1, dtype="float64", crs=crs, transform=transform,
                           nodata=nd) as dst:
            dst.write(np.ascontiguousarray(band), 1)
    return path


def read_prj(grid_path: str | Path) -> str | None:
    """The coordinate system of an ESRI ASCII grid: the text of its ``.prj`` sidecar (same
    name, ``.prj`` or ``.PRJ``; ESRI WKT, as ArcGIS and GDAL write it), None without one.
    With rasterio installed the text is checked (``rasterio.crs.CRS.from_wkt``, which takes
    ESRI's WKT too): one that is no CRS is refused (:class:`GridError` naming the file);
    without it the text is kept as it is."""
    p = Path(grid_path)
    found = next((q for q in (p.with_suffix(".prj"), p.with_suffix(".PRJ")) if q.is_file()),
                 None)
    if found is None:
        return None
    try:
        text = found.read_text(encoding="utf-8", errors="replace").strip()
    except OSError as err:
        raise GridError(f"{found}: cannot be read ({err.strerror or err})") from None
    if not text:
        raise GridError(f"{found}: line 1: empty (expected a coordinate system in WKT)")
    try:
        import rasterio
        from rasterio.crs import CRS
    except ImportError:
        return text
    try:
        with rasterio.Env():  # GDAL's own message goes to logging, not stderr
            CRS.from_wkt(text)
    except Exception as err:  # noqa: BLE001 - rasterio's CRSError and friends
        why = " ".join(str(err).split())
        raise GridError(f"{found}: line 1: not a coordinate system in WKT ({why})") from None
    return text


def write_prj(path: str | Path, text: str) -> Path:
    """Write the ``.prj`` sidecar ``path`` of an ESRI ASCII map (``text``: its CRS as ESRI
    WKT, as read by :func:`read_prj`), atomically."""

    path = Path(path)
    atomic_write_bytes(path, (text.rstrip("\n") + "\n").encode())
    return path


def read_crs(grid_path: str | Path) -> str | None:
    """The coordinate system of a grid file as WKT, None without one: its ``.prj`` sidecar's
    text (:func:`read_prj`) when it has one, else a GeoTIFF's own CRS (through rasterio, as
    ESRI WKT so that it can stand in a ``.prj``; None without rasterio)."""
    text = read_prj(grid_path)
    if text is not None or Path(grid_path).suffix.lower() not in GEOTIFF_SUFFIXES:
        return text
    try:
        import rasterio
    except ImportError:
        return None
    try:
        with rasterio.open(grid_path) as src:
            crs = src.crs
    except (rasterio.errors.RasterioError, OSError) as err:
        raise GridError(f"{grid_path}: cannot be read as a GeoTIFF ({err})") from None
    return None if crs is None else crs.to_wkt(version="WKT1_ESRI")


def _fmt(v: float) -> str:
    return repr(float(v))


def write_asc(path: str | Path, grid: Grid, nodata: float | None = None) -> Path:
    """Write ``grid`` as an ESRI ASCII grid (north row first, ``xllcorner``); NaN cells are
    written as ``nodata`` (default: the grid's own NODATA_value, else -9999), which must not
    be a value of the grid. Atomic (``coupling.io.output.atomic_write_bytes``)."""

    v = grid.values
    nd = nodata if nodata is not None else (grid.nodata if grid.nodata is not None
                                            else DEFAULT_NODATA)
    if not math.isfinite(nd):
        raise ValueError(f"nodata={nd!r} is invalid: nodata must be a finite number")
    if np.any(v == nd):
        raise ValueError(f"nodata={nd!r} is invalid: it is a value of the grid (it would read "
                         "back as NODATA)")
    has_nan = bool(np.isnan(v).any())
    lines = [f"ncols {grid.ncols}", f"nrows {grid.nrows}", f"xllcorner {_fmt(grid.xll)}",
             f"yllcorner {_fmt(grid.yll)}", f"cellsize {_fmt(grid.cellsize)}"]
    if has_nan or grid.nodata is not None or nodata is not None:
        lines.append(f"NODATA_value {_fmt(nd)}")
    # repr of Python floats (what _fmt writes), a row at a time; NaN written as nd (no value
    # of the grid equals nd: checked above)
    filled = np.where(np.isnan(v), float(nd), v).astype(np.float64, copy=False)
    for row in filled[::-1].tolist():
        lines.append(" ".join(map(repr, row)))
    path = Path(path)
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("ascii"))
    return path


# ------------------------------------------------------------------------------------------
def check_same_grid(terrain: Grid, other: Grid, what: str = "grid",
                    reference: str = "terrain") -> None:
    """Refuse ``other`` (a ``what``: "release mask", "thickness grid") unless it lies on
    ``terrain``'s grid: same nrows, ncols, cellsize and lower-left corner (to 1e-6 of a
    cell). ``reference`` names ``terrain`` in the message ("terrain", "slope grid")."""
    problems = []
    if other.shape != terrain.shape:
        problems.append(f"{other.nrows} x {other.ncols} cells (nrows x ncols), the {reference} "
                        f"has {terrain.nrows} x {terrain.ncols}")
    tol = 1e-6 * terrain.cellsize
    if abs(other.cellsize - terrain.cellsize) > tol:
        problems.append(f"cellsize {other.cellsize:g}, the {reference}'s is "
                        f"{terrain.cellsize:g}")
    if abs(other.xll - terrain.xll) > tol or abs(other.yll - terrain.yll) > tol:
        problems.append(f"lower-left corner ({other.xll:g}, {other.yll:g}), the {reference}'s "
                        f"is ({terrain.xll:g}, {terrain.yll:g})")
    if problems:
        raise GridError(f"{other.name}: the {what} does not match the {reference} "
                        f"{terrain.name}: " + "; ".join(problems))


def height_field(grid: Grid, scale: float = 1.0, nodata: str = "wall", origin: Any = None):
    """The terrain ``grid`` (metres) as the particles' ``dem.terrain.HeightField`` in model
    units: every length divided by ``scale`` (metres per model unit), NODATA kept as NaN and
    handled as ``nodata`` ("wall" or "hole").

    ``origin`` = (x, y) in metres subtracted from the coordinates first (``None``: the grid's
    lower-left corner, so the model frame starts at (0, 0) and stays well inside float32)."""
    from dem.terrain import HeightField

    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale={scale!r} is invalid: scale must be a finite number > 0 "
                         "(metres per model unit)")
    ox, oy = (grid.xll, grid.yll) if origin is None else (float(origin[0]), float(origin[1]))
    return HeightField(x0=(grid.x0 - ox) / scale, y0=(grid.y0 - oy) / scale,
                       cellsize=grid.cellsize / scale, z=grid.values / scale, nodata=nodata)
