"""TRIGRS projects as TOML scenes with units (issue 20): ``rainslide trigrs TR_IN --to-toml FILE``.

:func:`to_toml` writes a :class:`coupling.trigrs.inputs.TrigrsProject` as a TOML file that holds
the whole project in SI units with unit strings (``"2e-06 m/s"``, ``"10800.0 s"``,
``"33.0 deg"``), grids by path relative to the TOML file, the zones as tables
``[zones.N]``, the rain periods as a list ``[[rain]]`` and TRIGRS's switches named in words
(:data:`KEYS`, the table of docs/trigrs.md). :func:`load` reads such a file back into the same
project (and its grids), so that ``rainslide trigrs FILE.toml`` runs it exactly as the tr_in
it came from: every value is written as the shortest ``repr`` that reads back to the same
float and a value in its SI unit converts by the factor 1.

A value may be edited in any unit of its dimension (``"20 mm/h"``, ``"6 h"``, ``"0.5 rad"``);
a dimensional value without a unit is refused (a bare number is ambiguous: TRIGRS itself has
no units). The values then go through the tr_in reader's own checks
(:func:`coupling.trigrs.inputs.read_tr_in`, on the project written as tr_in records), so that a
TOML scene is refused or corrected exactly where its tr_in would be; every refusal is one
:class:`TrigrsSceneError` line naming the TOML file and key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from coupling.io.grids import GridError
from coupling.io.output import atomic_write_bytes
from coupling.scene import units
from coupling.trigrs.inputs import (
    TrigrsInputError,
    TrigrsInputs,
    TrigrsProject,
    load_inputs,
    read_tr_in,
)

__all__ = ["KEYS", "Key", "TrigrsSceneError", "to_toml", "write_toml", "load", "keys_table",
           "is_scene"]

FORMAT = "rainslide-trigrs-1"


class TrigrsSceneError(TrigrsInputError):
    """A TOML scene that is not a valid TRIGRS project: one line naming the file and key."""


@dataclass(frozen=True)
class Key:
    """One TOML key: ``kind`` is ``quantity`` (a unit string converted to ``unit``),
    ``number`` (dimensionless), ``integer``, ``bool``, ``text``, ``path`` (relative to the
    TOML file) or ``word`` (one of ``words``); ``list`` for a list of quantities."""

    name: str
    kind: str
    unit: str = ""
    doc: str = ""
    words: tuple[str, ...] = ()
    optional: bool = False
    tr_in: str = ""  # the tr_in field (USER_GUIDE Table 1)


FLOW_WORDS = {"gener": "general", "slope": "slope", "hydro": "hydrostatic"}
DEEP_WORDS = {"zero": "zero", "flow": "flow", "hydr": "hydrostatic", "relh": "relative-height"}
WT_WORDS = {"depth": "depth", "eleva": "elevation"}
BASE_WORDS = ("finite", "infinite")
RUNOUT_MECHANISMS = ("infinite-slope", "particle")

KEYS: tuple[Key, ...] = (
    Key("format", "text", doc=f'"{FORMAT}" (this layout)'),
    Key("title", "text", doc="the project name", tr_in="title"),
    Key("duration", "quantity", "s", "duration of the run", tr_in="t"),
    Key("water_unit_weight", "quantity", "N/m^3", "unit weight of water", tr_in="uww"),
    Key("slope_min", "quantity", "deg", "cells with a smaller slope are skipped (FS = 11)",
        tr_in="Min_Slope_Angle"),
    Key("slope_max", "quantity", "deg", "cells with a larger slope are skipped (FS = 11)",
        tr_in="Max_Slope_Angle"),
    Key("output_times", "list", "s", "the output times", tr_in="tsav"),
    Key("model.base", "word", doc="an impermeable base at depth.base (finite) or none",
        words=BASE_WORDS, tr_in="sign of mmax"),
    Key("model.series_terms", "integer", doc="series terms of the finite-depth solutions",
        tr_in="|mmax|"),
    Key("model.unsaturated_terms", "integer", doc="terms of the unsaturated series (>= 2)",
        tr_in="nmax"),
    Key("model.steps_per_period", "integer", doc="time steps per rain period (unsaturated)",
        tr_in="tx"),
    Key("model.flow_direction", "word", doc="the beta line: cos^2 - Iz/Ks, cos^2 or 1",
        words=tuple(FLOW_WORDS.values()), tr_in="flowdir"),
    Key("model.background_flux", "bool", doc="add the background flux to the rain",
        tr_in="bkgrof"),
    Key("model.water_table_rise", "bool", doc="positive pressure head in the rising water "
        "table", tr_in="llus"),
    Key("model.psi0_air_entry", "bool", doc="psi0 = -1/alpha instead of 0", tr_in="lps0"),
    Key("model.analytic_fillable_porosity", "bool", doc="the analytic fillable porosity",
        tr_in="lany"),
    Key("model.ignore_negative_pressure", "bool", doc="psi < 0 counts as 0 in FS (saturated)",
        tr_in="lpge0"),
    Key("model.ignore_capillary_fringe", "bool", doc="ignore the capillary fringe height",
        tr_in="igcapf"),
    Key("model.skip_other_steps", "bool", doc="TRIGRS's lskip", tr_in="lskip"),
    Key("depth.intervals", "integer", doc="depth intervals (intervals + 1 nodes)", tr_in="nzs"),
    Key("depth.shallowest", "quantity", "m", "the shallowest depth node", tr_in="zmin"),
    Key("depth.base", "quantity", "m", "depth of the base (or depth.base_grid)", tr_in="zmax"),
    Key("depth.base_grid", "path", doc="grid of the base depth [m]", optional=True,
        tr_in="zfil"),
    Key("initial.water_table", "quantity", "m", "initial water table depth (or "
        "initial.water_table_grid)", tr_in="depth"),
    Key("initial.water_table_grid", "path", doc="grid of the water table depth [m]",
        optional=True, tr_in="depfil"),
    Key("initial.background_infiltration", "quantity", "m/s", "steady background "
        "infiltration I_Z,LT (or initial.background_infiltration_grid)", tr_in="rizero"),
    Key("initial.background_infiltration_grid", "path", doc="its grid [m/s]", optional=True,
        tr_in="rizerofil"),
    Key("grids.slope", "path", doc="slope angle grid [degrees]", tr_in="slofil"),
    Key("grids.elevation", "path", doc="elevation grid [m]", tr_in="elevfil"),
    Key("grids.zones", "path", doc="property zone grid (needed with more than one zone)",
        optional=True, tr_in="zonfil"),
    Key("zones.N.cohesion", "quantity", "Pa", "cohesion c", tr_in="cohesion"),
    Key("zones.N.friction_angle", "quantity", "deg", "friction angle phi", tr_in="phi"),
    Key("zones.N.unit_weight", "quantity", "N/m^3", "saturated unit weight of the soil",
        tr_in="uws"),
    Key("zones.N.diffusivity", "quantity", "m^2/s", "saturated hydraulic diffusivity D0",
        tr_in="diffus"),
    Key("zones.N.ks", "quantity", "m/s", "saturated hydraulic conductivity", tr_in="K-sat"),
    Key("zones.N.theta_sat", "number", doc="saturated water content", tr_in="Theta-sat"),
    Key("zones.N.theta_res", "number", doc="residual water content", tr_in="Theta-res"),
    Key("zones.N.alpha", "quantity", "1/m", "Gardner alpha (<= 0: saturated model)",
        tr_in="Alpha"),
    Key("rain[n].start", "quantity", "s", "start of period n (the first: 0 s or later)",
        tr_in="capt(n)"),
    Key("rain[n].end", "quantity", "s", "its end (= the next period's start)",
        tr_in="capt(n+1)"),
    Key("rain[n].intensity", "quantity", "m/s", "rain intensity (or rain[n].grid)",
        tr_in="cri(n)"),
    Key("rain[n].grid", "path", doc="grid of the rain intensity [m/s]", optional=True,
        tr_in="rifil(n)"),
    Key("routing.receptor_grid", "path", doc="D8 runoff receptor grid (no [routing]: none)",
        optional=True, tr_in="nxtfil"),
    Key("routing.order_list", "path", doc="cells in runoff computation order", optional=True,
        tr_in="ndxfil"),
    Key("routing.receptor_list", "path", doc="runoff receptor cells", optional=True,
        tr_in="dscfil"),
    Key("routing.weight_list", "path", doc="runoff weighting factors", optional=True,
        tr_in="wffil"),
    Key("trigrs_output.folder", "path", doc="TRIGRS's output folder", tr_in="folder"),
    Key("trigrs_output.suffix", "text", doc="TRIGRS's output file code", tr_in="suffix"),
    *(Key(f"trigrs_output.{k}", "bool", doc=d, tr_in=t) for k, d, t in (
        ("save_runoff", "grids of runoff", "rodoc"),
        ("save_fs_min", "grid of minimum FS", "outp(3)"),
        ("save_z_fs_min", "grid of its depth", "outp(4)"),
        ("save_p_fs_min", "grid of psi there", "outp(5)"),
        ("save_water_table", "grid of the water table", "outp(1)"),
        ("save_infiltration", "grids of infiltration", "outp(6)"),
        ("save_basal_flux", "grids of the basal flux", "outp(7)"),
        ("log_mass_balance", "log the mass balance", "lmass"),
        ("asc_extension", "output grids end in .asc (else .txt)", "lasc"))),
    Key("trigrs_output.water_table_as", "word", doc="the water table grid holds",
        words=tuple(WT_WORDS.values()), tr_in="el_or_dep"),
    Key("trigrs_output.list_flag", "integer", doc="list file flag (-9..0)", tr_in="flag"),
    Key("trigrs_output.list_spacing", "integer", doc="its down-sampling interval",
        tr_in="spcg"),
    Key("trigrs_output.deep_node_depth", "quantity", "m", "Scoops3D deep node (< 0: none)",
        tr_in="deepz"),
    Key("trigrs_output.deep_node_pressure", "word", doc="its pressure option",
        words=tuple(DEEP_WORDS.values()), tr_in="deepwat"),
    # what `rainslide trigrs FILE --runout` runs (coupling.trigrs.runout; no tr_in field)
    Key("runout.mechanism", "word", doc="with --runout: what fails, the cells with FS < 1 or "
        "each particle by the paper's eqs. 6-7", words=RUNOUT_MECHANISMS, optional=True),
    Key("runout.diameter", "quantity", "m", "with --runout: the particle diameter (default: "
        "a fifth of the cell, at most 0.8 x the thinnest failed layer normal to the slope)",
        optional=True),
    Key("runout.duration", "quantity", "s", "with --runout: runout per failure epoch "
        "(default 30 s)", optional=True),
    Key("runout.damping_time", "quantity", "s", "with --runout: the particles' viscous "
        "damping time (default 6 s; 0 s: none)", optional=True),
)
_BY_NAME = {k.name: k for k in KEYS}


def keys_table() -> str:
    """The Markdown table of :data:`KEYS` (docs/trigrs.md holds it)."""
    rows = ["| key | value | meaning | tr_in |", "|---|---|---|---|"]
    for k in KEYS:
        if k.kind in ("quantity", "list"):
            v = f"`\"... {k.unit}\"`" + (" list" if k.kind == "list" else "")
        elif k.kind == "word":
            v = " / ".join(f"`{w}`" for w in k.words)
        else:
            v = k.kind
        doc = k.doc + (" (optional)" if k.optional else "")
        rows.append(f"| `{k.name}` | {v} | {doc} | {k.tr_in} |")
    return "\n".join(rows) + "\n"


def is_scene(path: str | Path) -> bool:
    """A TOML scene (by its name) rather than a tr_in file."""
    return Path(path).suffix.lower() == ".toml"


# ------------------------------------------------------------------------------------------
# writing
def _q(x: float, unit: str) -> str:
    return f"{float(x)!r} {unit}"


def _rel(p: Path, base: Path) -> str:
    return Path(os.path.relpath(Path(p).resolve(), base)).as_posix()


def to_toml(project: TrigrsProject, toml_path: str | Path) -> str:
    """The TOML text of ``project`` for a file at ``toml_path`` (grids relative to it)."""
    base = Path(toml_path).resolve().parent
    pj = project
    out = [f"# rainslide TRIGRS scene (docs/trigrs.md) of {pj.source.name}; SI units",
           f"format = {_s(FORMAT)}", f"title = {_s(pj.title)}",
           f"duration = {_s(_q(pj.t, 's'))}", f"water_unit_weight = {_s(_q(pj.uww, 'N/m^3'))}",
           f"slope_min = {_s(_q(pj.slope_min, 'deg'))}",
           f"slope_max = {_s(_q(pj.slope_max, 'deg'))}",
           "output_times = [" + ", ".join(_s(_q(t, "s")) for t in pj.output_times) + "]", "",
           "[model]", f"base = {_s('infinite' if pj.infinite_depth else 'finite')}",
           f"series_terms = {abs(pj.mmax)}", f"unsaturated_terms = {pj.nmax}",
           f"steps_per_period = {pj.tx}",
           f"flow_direction = {_s(FLOW_WORDS[pj.flow_direction])}"]
    for k in ("background_flux", "water_table_rise", "psi0_air_entry",
              "analytic_fillable_porosity", "ignore_negative_pressure",
              "ignore_capillary_fringe", "skip_other_steps"):
        out.append(f"{k} = {_b(getattr(pj, k))}")
    out += ["", "[depth]", f"intervals = {pj.nzs}",
            f"shallowest = {_s(_q(pj.zmin, 'm'))}"]
    out.append(f"base = {_s(_q(pj.zmax, 'm'))}" if pj.zmax_file is None else
               f"base_grid = {_s(_rel(pj.zmax_file, base))}")
    out += ["", "[initial]"]
    out.append(f"water_table = {_s(_q(pj.depth, 'm'))}" if pj.depth_file is None else
               f"water_table_grid = {_s(_rel(pj.depth_file, base))}")
    out.append(f"background_infiltration = {_s(_q(pj.rizero, 'm/s'))}"
               if pj.rizero_file is None else
               f"background_infiltration_grid = {_s(_rel(pj.rizero_file, base))}")
    out += ["", "[grids]", f"slope = {_s(_rel(pj.slope_file, base))}",
            f"elevation = {_s(_rel(pj.elevation_file, base))}"]
    if pj.zone_file is not None:
        out.append(f"zones = {_s(_rel(pj.zone_file, base))}")
    for z in pj.zones:
        out += ["", f"[zones.{z.number}]", f"cohesion = {_s(_q(z.cohesion, 'Pa'))}",
                f"friction_angle = {_s(_q(z.phi, 'deg'))}",
                f"unit_weight = {_s(_q(z.unit_weight, 'N/m^3'))}",
                f"diffusivity = {_s(_q(z.diffusivity, 'm^2/s'))}",
                f"ks = {_s(_q(z.ks, 'm/s'))}", f"theta_sat = {float(z.theta_sat)!r}",
                f"theta_res = {float(z.theta_res)!r}",
                f"alpha = {_s(_q(z.alpha, '1/m'))}"]
    for n in range(pj.nper):
        out += ["", "[[rain]]", f"start = {_s(_q(pj.capt[n], 's'))}",
                f"end = {_s(_q(pj.capt[n + 1], 's'))}"]
        out.append(f"intensity = {_s(_q(pj.rain[n], 'm/s'))}" if pj.rain[n] is not None else
                   f"grid = {_s(_rel(pj.rain_files[n], base))}")
    if pj.routing_files is not None:
        out += ["", "[routing]"]
        for k, p in zip(("receptor_grid", "order_list", "receptor_list", "weight_list"),
                        pj.routing_files, strict=True):
            out.append(f"{k} = {_s(_rel(p, base))}")
    out += ["", "[trigrs_output]", f"folder = {_s(_rel(pj.output_folder, base))}",
            f"suffix = {_s(pj.suffix)}"]
    for k in ("save_runoff", "save_fs_min", "save_z_fs_min", "save_p_fs_min",
              "save_water_table", "save_infiltration", "save_basal_flux", "log_mass_balance",
              "asc_extension"):
        out.append(f"{k} = {_b(getattr(pj, k))}")
    out += [f"water_table_as = {_s(WT_WORDS[pj.water_table_as])}",
            f"list_flag = {pj.list_flag}", f"list_spacing = {pj.list_spacing}",
            f"deep_node_depth = {_s(_q(pj.deep_z, 'm'))}",
            f"deep_node_pressure = {_s(DEEP_WORDS[pj.deep_option])}"]
    return "\n".join(out) + "\n"


def _s(text: str) -> str:
    return json.dumps(text, ensure_ascii=False)  # a TOML basic string


def _b(v: bool) -> str:
    return "true" if v else "false"


def write_toml(project: TrigrsProject, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write :func:`to_toml` to ``path`` (atomic); refuses an existing file unless
    ``overwrite``."""

    path = Path(path)
    if path.exists() and not overwrite:
        raise TrigrsSceneError(f"{path}: exists; pass --overwrite to replace it")
    if not is_scene(path):
        raise TrigrsSceneError(f"{path}: a TOML scene's name ends in .toml")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, to_toml(project, path).encode("utf-8"))
    return path


# ------------------------------------------------------------------------------------------
# reading
class _Scene:
    """The checked values of a parsed TOML file, read key by key."""

    def __init__(self, path: Path, raw: dict):
        self.path = path
        self.raw = raw
        self.base = path.resolve().parent
        self.seen: set[str] = set()

    def error(self, key: str, msg: str) -> TrigrsSceneError:
        return TrigrsSceneError(f"{self.path}: {key}: {msg}")

    def get(self, table: dict, key: str, spec: str, *, optional: bool = False):
        """The value of ``key`` in ``table`` (dotted name ``key`` for messages, its spec
        ``spec`` in :data:`KEYS`), checked and converted."""
        k = _BY_NAME[spec]
        leaf = key.rsplit(".", 1)[-1]
        if leaf not in table:
            if optional or k.optional:
                return None
            raise self.error(key, f"is missing ({k.doc})")
        v = table[leaf]
        kind = k.kind
        if kind == "quantity":
            return self.quantity(key, v, k.unit)
        if kind == "list":
            if not isinstance(v, list) or not v:
                raise self.error(key, f"must be a list of quantities such as ['3600 {k.unit}']")
            return [self.quantity(f"{key}[{i + 1}]", x, k.unit) for i, x in enumerate(v)]
        if kind == "number":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.error(key, f"{v!r} is not a number (a dimensionless fraction)")
            return float(v)
        if kind == "integer":
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.error(key, f"{v!r} is not an integer")
            return v
        if kind == "bool":
            if not isinstance(v, bool):
                raise self.error(key, f"{v!r} is not true or false")
            return v
        if kind == "word":
            if v not in k.words:
                raise self.error(key, f"{v!r} is not one of " + ", ".join(k.words))
            return v
        if not isinstance(v, str) or "\n" in v or "\r" in v or not v.strip():
            raise self.error(key, f"{v!r} is not a one-line, non-empty string")
        if v != v.strip():
            raise self.error(key, f"{v!r} begins or ends with blanks")
        if kind == "path":
            p = Path(v).expanduser()
            return p if p.is_absolute() else self.base / p
        return v

    def quantity(self, key: str, v, unit: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise self.error(key, f"{v!r} is not a quantity such as '1.5 {unit}'")
        if not isinstance(v, str):
            raise self.error(key, f"{v!r} has no unit: write it with one, e.g. '{v!r} {unit}'")
        try:
            q = units.parse(v)
        except units.UnitError as err:
            raise self.error(key, f"{v!r} is not {err.allowed}") from None
        ureg = units.registry()
        target = ureg.Unit("degree" if unit == "deg" else unit)
        if q.unitless:
            raise self.error(key, f"{v!r} has no unit: write it with one, e.g. '{v} {unit}'")
        if unit == "deg":
            if q.units not in (ureg.degree, ureg.radian, ureg.arcminute, ureg.arcsecond,
                               ureg.turn):
                raise self.error(key, f"{v!r} is not an angle such as '30 deg'")
        elif q.dimensionality != target.dimensionality:
            raise self.error(key, f"{v!r} does not convert to {unit} (it is "
                             f"{units._dimension_text(q)})")
        x = float(q.to(target).magnitude)
        if not math.isfinite(x):
            raise self.error(key, f"{v!r} is not finite in {unit}")
        return x


def _table(sc: _Scene, raw: dict, name: str, allowed: set[str], *, optional=False) -> dict:
    v = raw.get(name)
    if v is None:
        if optional:
            return {}
        raise sc.error(name, "is missing (a table)")
    if not isinstance(v, dict):
        raise sc.error(name, "must be a table")
    for k in v:
        if k not in allowed:
            raise sc.error(f"{name}.{k}", "is not a key of this table (docs/trigrs.md: "
                           + ", ".join(sorted(allowed)) + ")")
    return v


def _leaves(prefix: str) -> set[str]:
    return {k.name[len(prefix) + 1:] for k in KEYS if k.name.startswith(prefix + ".")}


def _one_of(sc: _Scene, table: dict, section: str, const: str, grid: str,
            spec: str | None = None):
    spec = spec or section
    c, g = const in table, grid in table
    if c == g:
        raise sc.error(f"{section}.{const}", f"give exactly one of {section}.{const} and "
                       f"{section}.{grid}")
    if c:
        return sc.get(table, f"{section}.{const}", f"{spec}.{const}"), None
    return None, sc.get(table, f"{section}.{grid}", f"{spec}.{grid}")


_Record = tuple[str, dict[str, str] | str]
"""One tr_in record: (line text, the TOML key(s) of its values)."""


def _parse(path: Path) -> tuple[_Scene, dict]:
    """The TOML file parsed, its top-level keys and its format checked."""
    import tomllib

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise TrigrsSceneError(f"{path}: cannot be read ({getattr(err, 'strerror', '') or err})"
                               ) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise TrigrsSceneError(f"{path}: is not TOML: {err}") from None
    sc = _Scene(path, raw)
    top = {k.name for k in KEYS if "." not in k.name and "[" not in k.name}
    tables = {"model", "depth", "initial", "grids", "zones", "rain", "routing",
              "trigrs_output", "runout"}
    for k in raw:
        if k not in top | tables:
            raise sc.error(k, "is not a key of a TRIGRS scene (docs/trigrs.md: "
                           + ", ".join(sorted(top | tables)) + ")")
    fmt = sc.get(raw, "format", "format")
    if fmt != FORMAT:
        raise sc.error("format", f"{fmt!r} is not {FORMAT!r}")
    return sc, raw


def _read_model(sc: _Scene, raw: dict) -> tuple[dict, int]:
    """[model], and TRIGRS's mmax: the series terms, negative for an infinite base."""
    m = _table(sc, raw, "model", _leaves("model"))
    g = {k: sc.get(m, f"model.{k}", f"model.{k}") for k in _leaves("model")}
    if g["series_terms"] < 1:
        raise sc.error("model.series_terms", f"{g['series_terms']} must be >= 1")
    return g, g["series_terms"] * (1 if g["base"] == "finite" else -1)


_ZONE_FIELDS = ("cohesion", "friction_angle", "unit_weight", "diffusivity", "ks", "theta_sat",
                "theta_res", "alpha")


def _read_zone_tables(sc: _Scene, raw: dict, zgrid: Path | None) -> list[dict]:
    """The [zones.N] tables, numbered 1..n (a zone grid with more than one)."""
    zt = _table(sc, raw, "zones", set(raw.get("zones", {}) if isinstance(raw.get("zones"),
                                                                         dict) else ()))
    if not zt:
        raise sc.error("zones", "holds no zone (a table [zones.1] is expected)")
    zleaves = {k.name.split(".", 2)[2] for k in KEYS if k.name.startswith("zones.N.")}
    for name in zt:
        if not re.fullmatch(r"[1-9]\d*", name):
            raise sc.error(f"zones.{name}", "a zone is named by its number, e.g. [zones.1]")
    nums = sorted(int(n) for n in zt)
    if nums != list(range(1, len(nums) + 1)):
        raise sc.error("zones", f"the zones {nums} are not numbered 1..{len(nums)}")
    if len(nums) > 1 and zgrid is None:
        raise sc.error("grids.zones", f"is missing: {len(nums)} zones need a zone grid")
    zones = []
    for n in nums:
        key = f"zones.{n}"
        zd = _table(sc, zt, str(n), zleaves)
        zones.append({f: sc.get(zd, f"{key}.{f}", f"zones.N.{f}") for f in _ZONE_FIELDS})
    return zones


def _read_periods(sc: _Scene, raw: dict) -> list[tuple]:
    """The [[rain]] periods: (start, end, intensity or None, grid or None), each starting
    where the one before ends."""
    rain = raw.get("rain")
    if not isinstance(rain, list) or not rain or not all(isinstance(r, dict) for r in rain):
        raise sc.error("rain", "must be a list of periods ([[rain]] tables)")
    rleaves = {k.name.split(".", 1)[1] for k in KEYS if k.name.startswith("rain[n].")}
    periods: list[tuple] = []
    for i, r in enumerate(rain):
        key = f"rain[{i + 1}]"
        for k in r:
            if k not in rleaves:
                raise sc.error(f"{key}.{k}", "is not a key of a rain period (docs/trigrs.md: "
                               + ", ".join(sorted(rleaves)) + ")")
        s = sc.get(r, f"{key}.start", "rain[n].start")
        e = sc.get(r, f"{key}.end", "rain[n].end")
        if i and s != periods[-1][1]:
            raise sc.error(f"{key}.start", f"{s!r} s is not the end of rain[{i}] "
                           f"({periods[-1][1]!r} s): the periods follow one another")
        inten, grid = _one_of(sc, r, key, "intensity", "grid", "rain[n]")
        periods.append((s, e, inten, grid))
    return periods


def _read_routing(sc: _Scene, raw: dict) -> list[Path] | None:
    """The four [routing] files, ``None`` without the table (all four or none)."""
    ro = _table(sc, raw, "routing", _leaves("routing"), optional=True)
    if not ro:
        return None
    return [sc.get(ro, f"routing.{k}", f"routing.{k}", optional=False) or
            _missing(sc, f"routing.{k}") for k in ("receptor_grid", "order_list",
                                                  "receptor_list", "weight_list")]


@dataclass
class _Values:
    """The checked values of a TOML scene, in TRIGRS's terms where they differ."""

    title: str
    t: float
    uww: float
    smin: float
    smax: float
    tsav: list[float]
    g: dict                       # [model]
    mmax: int
    nzs: int
    zmin: float
    zmax: float | None
    zmax_file: Path | None
    dep: float | None
    dep_file: Path | None
    riz: float | None
    riz_file: Path | None
    slope: Path
    elev: Path
    zgrid: Path | None
    zones: list[dict]
    periods: list[tuple]
    routing: list[Path] | None
    ov: dict                      # [trigrs_output]


def _values(sc: _Scene, raw: dict) -> _Values:
    """Every value of the scene, read table by table (the first wrong key refused)."""
    title = sc.get(raw, "title", "title")
    t = sc.get(raw, "duration", "duration")
    uww = sc.get(raw, "water_unit_weight", "water_unit_weight")
    smin = sc.get(raw, "slope_min", "slope_min")
    smax = sc.get(raw, "slope_max", "slope_max")
    tsav = sc.get(raw, "output_times", "output_times")
    g, mmax = _read_model(sc, raw)
    d = _table(sc, raw, "depth", _leaves("depth"))
    nzs = sc.get(d, "depth.intervals", "depth.intervals")
    zmin = sc.get(d, "depth.shallowest", "depth.shallowest")
    zmax, zmax_file = _one_of(sc, d, "depth", "base", "base_grid")
    ini = _table(sc, raw, "initial", _leaves("initial"))
    dep, dep_file = _one_of(sc, ini, "initial", "water_table", "water_table_grid")
    riz, riz_file = _one_of(sc, ini, "initial", "background_infiltration",
                            "background_infiltration_grid")
    gr = _table(sc, raw, "grids", _leaves("grids"))
    slope = sc.get(gr, "grids.slope", "grids.slope")
    elev = sc.get(gr, "grids.elevation", "grids.elevation")
    zgrid = sc.get(gr, "grids.zones", "grids.zones")
    zones = _read_zone_tables(sc, raw, zgrid)
    periods = _read_periods(sc, raw)
    routing = _read_routing(sc, raw)
    o = _table(sc, raw, "trigrs_output", _leaves("trigrs_output"))
    ov = {k: sc.get(o, f"trigrs_output.{k}", f"trigrs_output.{k}")
          for k in _leaves("trigrs_output")}
    return _Values(title, t, uww, smin, smax, tsav, g, mmax, nzs, zmin, zmax, zmax_file, dep,
                   dep_file, riz, riz_file, slope, elev, zgrid, zones, periods, routing, ov)


def _name(p: Path | None) -> str:
    return "none" if p is None else str(p)


def _num(x: float) -> str:
    return repr(float(x))


def _lg(v: bool) -> str:
    return "T" if v else "F"


def _header_records(v: _Values) -> list[_Record]:
    """tr_in lines 1-8: title, sizes, depths and time, constants and slope limits."""
    g = v.g
    return [
        ("Name of project", ""), (v.title, "title"), ("tx, nmax, mmax, zones", ""),
        (f"{g['steps_per_period']}, {g['unsaturated_terms']}, {v.mmax}, {len(v.zones)}",
         {"tx": "model.steps_per_period", "nmax": "model.unsaturated_terms",
          "mmax": "model.series_terms", "zones": "zones"}),
        ("nzs, zmin, uww, nper, t", ""),
        (f"{v.nzs}, {_num(v.zmin)}, {_num(v.uww)}, {len(v.periods)}, {_num(v.t)}",
         {"nzs": "depth.intervals", "zmin": "depth.shallowest", "uww": "water_unit_weight",
          "nper": "rain", "t": "duration"}),
        ("zmax, depth, rizero, Min_Slope_Angle, Max_Slope_Angle", ""),
        (", ".join(_num(-1.0 if x is None else x) for x in (v.zmax, v.dep, v.riz, v.smin,
                                                             v.smax)),
         {"zmax": "depth.base", "depth": "initial.water_table",
          "rizero": "initial.background_infiltration", "slope limits": "slope_min"}),
    ]


def _zone_records(zones: list[dict]) -> list[_Record]:
    """Three records a zone: 'zone, N', the heading, the 8 property values."""
    R: list[_Record] = []
    for n, z in enumerate(zones, 1):
        R += [(f"zone, {n}", ""), ("cohesion, phi, uws, diffus, K-sat, Theta-sat, Theta-res, "
                                   "Alpha", ""),
              (", ".join(_num(z[f]) for f in _ZONE_FIELDS),
               {f"zone {n}: ": "", "cohesion": f"zones.{n}.cohesion",
                "phi": f"zones.{n}.friction_angle", "uws": f"zones.{n}.unit_weight",
                "diffus": f"zones.{n}.diffusivity", "K-sat": f"zones.{n}.ks",
                "Theta-sat": f"zones.{n}.theta_sat", "Theta-res": f"zones.{n}.theta_res",
                "Alpha": f"zones.{n}.alpha", "": f"zones.{n}"})]
    return R


def _period_records(periods: list[tuple]) -> list[_Record]:
    """The intensities cri (-1: the period's grid) and the period limits capt."""
    return [("cri(1), ..., cri(nper)", ""),
            (", ".join(_num(-1.0 if p[2] is None else p[2]) for p in periods), "rain"),
            ("capt(1), ..., capt(n+1)", ""),
            (", ".join(_num(x) for x in [p[0] for p in periods] + [periods[-1][1]]), "rain")]


def _file_records(v: _Values) -> list[_Record]:
    """The six grid names, the rain grids, the four routing names."""
    R: list[_Record] = []
    for key, p in (("grids.slope", v.slope), ("grids.elevation", v.elev),
                   ("grids.zones", v.zgrid), ("depth.base_grid", v.zmax_file),
                   ("initial.water_table_grid", v.dep_file),
                   ("initial.background_infiltration_grid", v.riz_file)):
        R += [("File name of a grid", ""), (_name(p), key)]
    R.append(("List of rain grids", ""))
    for i, p in enumerate(v.periods):
        R.append((_name(p[3]), f"rain[{i + 1}].grid"))
    for i, k in enumerate(("receptor_grid", "order_list", "receptor_list", "weight_list")):
        R += [("File name of a routing input", ""),
              (_name(v.routing[i] if v.routing else None), f"routing.{k}")]
    return R


def _output_records(ov: dict, tsav: list[float]) -> list[_Record]:
    """The output folder and suffix, the save flags, the list flag, the output times."""
    winv = {v: k for k, v in WT_WORDS.items()}
    R: list[_Record] = [("Output folder", ""), (str(ov["folder"]), "trigrs_output.folder"),
                       ("Identification code", ""), (ov["suffix"], "trigrs_output.suffix")]
    for k in ("save_runoff", "save_fs_min", "save_z_fs_min", "save_p_fs_min"):
        R += [("Save?", ""), (_lg(ov[k]), f"trigrs_output.{k}")]
    R += [("Save water table?", ""),
          (f"{_lg(ov['save_water_table'])}, {winv[ov['water_table_as']]}",
           "trigrs_output.save_water_table")]
    for k in ("save_infiltration", "save_basal_flux"):
        R += [("Save?", ""), (_lg(ov[k]), f"trigrs_output.{k}")]
    R += [("List flag", ""), (f"{ov['list_flag']}, {ov['list_spacing']}",
                              "trigrs_output.list_flag"),
          ("Number of output times", ""), (str(len(tsav)), "output_times"),
          ("Output times", ""), (", ".join(_num(x) for x in tsav), "output_times")]
    return R


def _option_records(g: dict, ov: dict) -> list[_Record]:
    """The model options and the deep node."""
    inv = {v: k for k, v in FLOW_WORDS.items()}
    dinv = {v: k for k, v in DEEP_WORDS.items()}
    R: list[_Record] = []
    for k in ("skip_other_steps", "analytic_fillable_porosity", "water_table_rise",
              "psi0_air_entry"):
        R += [("Flag?", ""), (_lg(g[k]), f"model.{k}")]
    R += [("Flag?", ""), (_lg(ov["log_mass_balance"]), "trigrs_output.log_mass_balance"),
          ("Flow direction", ""), (inv[g["flow_direction"]], "model.flow_direction"),
          ("Flag?", ""), (_lg(g["background_flux"]), "model.background_flux"),
          ("Flag?", ""), (_lg(ov["asc_extension"]), "trigrs_output.asc_extension"),
          ("Flag?", ""), (_lg(g["ignore_negative_pressure"]), "model.ignore_negative_pressure"),
          ("Flag?", ""), (_lg(g["ignore_capillary_fringe"]), "model.ignore_capillary_fringe"),
          ("Deep node", ""), (f"{_num(ov['deep_node_depth'])}, "
                              f"{dinv[ov['deep_node_pressure']]}",
                              "trigrs_output.deep_node_depth")]
    return R


def _read(path: Path) -> tuple[list[_Record], Path]:
    """The project as tr_in records: (line text, the TOML key(s) of its values)."""
    sc, raw = _parse(path)
    v = _values(sc, raw)
    return [*_header_records(v), *_zone_records(v.zones), *_period_records(v.periods),
            *_file_records(v), *_output_records(v.ov, v.tsav),
            *_option_records(v.g, v.ov)], sc.base


def _missing(sc: _Scene, key: str):
    raise sc.error(key, "is missing ([routing] needs all four files)")


def _rewrite(msg: str, tmp: Path, toml: Path, keys: dict[int, dict | str]) -> str:
    """A tr_in reader message about the generated file ``tmp`` as one about the TOML key."""
    m = re.match(rf"^{re.escape(str(tmp))}: line (\d+): (.*)$", msg, re.S)
    if not m:
        return msg.replace(str(tmp), str(toml))
    line, rest = int(m.group(1)), m.group(2)
    k = keys.get(line, "")
    if isinstance(k, dict):
        hit = None
        for old, new in k.items():
            if old and new and re.search(rf"(?<![\w-]){re.escape(old)}(?![\w-])", rest):
                hit = hit or new
                rest = re.sub(rf"(?<![\w-]){re.escape(old)}(?![\w-])", new, rest)
            elif old and not new:
                rest = rest.replace(old, "")
        key = hit or k.get("", "") or next(iter(v for v in k.values() if v), "")
    else:
        key = k
    return f"{toml}: {key}: {rest}" if key else f"{toml}: {rest}"


def runout_table(path: str | Path) -> dict:
    """The checked ``[runout]`` table of the TOML scene ``path`` (SI floats, the keys it
    gives: mechanism, diameter, duration, damping_time; {} without one). Raises
    :class:`TrigrsSceneError` naming the key."""
    sc, raw = _parse(Path(path))
    r = _table(sc, raw, "runout", _leaves("runout"), optional=True)
    out = {}
    for k in _leaves("runout"):
        v = sc.get(r, f"runout.{k}", f"runout.{k}")
        if v is not None:
            out[k] = v
    return out


def load(path: str | Path) -> tuple[TrigrsProject, TrigrsInputs]:
    """The project of the TOML scene ``path`` and its grids (:func:`load_inputs`), as
    :func:`coupling.trigrs.inputs.read_tr_in` would read the tr_in it stands for. Raises
    :class:`TrigrsSceneError` (one line naming the file and key)."""
    path = Path(path)
    records, base = _read(path)
    keys = {i + 1: k for i, (_, k) in enumerate(records)}
    with tempfile.TemporaryDirectory(prefix="rainslide-trigrs-") as td:
        tmp = Path(td) / "tr_in.txt"
        _latin1(records, path)
        tmp.write_text("\n".join(t for t, _ in records) + "\n", encoding="latin-1")
        try:
            pj = read_tr_in(tmp, workdir=base)
        except TrigrsInputError as err:
            raise TrigrsSceneError(_rewrite(str(err), tmp, path, keys)) from None
    lines_key = {f: keys.get(n) for f, n in pj.lines.items()}
    pj = dataclasses.replace(pj, source=path,
                             warnings=tuple(_rewrite(w, tmp, path, keys) for w in pj.warnings))
    try:
        inputs = load_inputs(pj)
    except (GridError, TrigrsInputError) as err:
        msg = str(err)
        m = re.search(r"named on line (\d+) of " + re.escape(str(path)), msg)
        if m:
            k = keys.get(int(m.group(1)))
            msg = msg.replace(m.group(0), f"named by {k if isinstance(k, str) else ''} in "
                              f"{path}")
        else:
            for f, line in pj.lines.items():
                msg = msg.replace(f"line {line} of {path}", f"{lines_key.get(f)} in {path}")
        raise type(err)(msg) from None
    return pj, inputs


def _latin1(records, path: Path) -> None:
    for text, key in records:
        try:
            text.encode("latin-1")
        except UnicodeEncodeError:
            raise TrigrsSceneError(f"{path}: {key}: {text!r} holds characters a TRIGRS "
                                   "project cannot (latin-1 only)") from None
