"""The [rain] section: periods, a rain CSV file (with unit columns), their checks and the
:class:`hydro.rain` object a run uses.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import hydro
import hydro.rain
from coupling.scene import units
from coupling.scene.keys import _SHOWN_AS, RAIN_MAX, RAIN_PERIODS_MAX, SCHEMA, _fail, _scene_dims


def _resolve_rain(rain: dict, given: Any, source: str, raw: dict | None = None) -> None:
    """``[rain]``: either the paper's shorthand (rain.a, rain.duration) or a series
    (rain.periods, or rain.file read into rain.periods); a series leaves rain.a and
    rain.duration None and rain.file None (the resolved scene holds the periods it used)."""
    given = given if isinstance(given, dict) else {}
    has = {k for k in ("a", "duration", "periods", "file") if given.get(k) is not None}
    if "periods" in has and "file" in has:
        raise _fail("rain.file", rain["file"], "left out when rain.periods is given (give the "
                    "series inline or from a file, not both)")
    series = "periods" if "periods" in has else "file" if "file" in has else None
    if series is None:
        return
    for k in ("a", "duration"):
        if k in has:
            raise _fail(f"rain.{k}", rain[k], f"left out when rain.{series} is given (rain.a "
                        "and rain.duration are the shorthand for a one-period series)")
    if series == "file":
        path = Path(rain["file"])
        if not path.is_absolute() and source and Path(source).exists():
            path = Path(source).parent / path
        columns = _csv_unit_columns(path, rain["time_column"], rain["intensity_column"])
        try:
            series_ = hydro.rain.read_rainfall_csv(path, columns[0][0], columns[1][0])
        except ValueError as err:
            raise _fail("rain.file", rain["file"], f"a readable rainfall CSV file ({err})") \
                from None
        periods = series_.as_lists()
        if columns[0][1] is not None or columns[1][1] is not None:
            periods = _csv_to_model(periods, columns, raw or {}, rain["file"])
        if len(periods) > RAIN_PERIODS_MAX:
            raise _fail("rain.file", rain["file"], f"a CSV file of at most "
                        f"{RAIN_PERIODS_MAX} periods (it has {len(periods)})")
    else:
        periods = rain["periods"]
    rain["periods"] = _check_periods(periods, "rain.file" if series == "file" else
                                     "rain.periods")
    rain["a"] = rain["duration"] = rain["file"] = None


_CSV_UNIT = re.compile(r"^(.*?)\s*\[([^\[\]]+)\]$")


def _csv_unit_columns(path: Path, tcol: str, icol: str) -> list[tuple[str, str | None]]:
    """(header name, unit or None) of the time and intensity columns of a rainfall CSV file:
    the column named as rain.time_column / rain.intensity_column, or one named
    ``"<that> [<unit>]"`` (``time [h]``, ``intensity [mm/h]``). Anything unreadable is left
    to :func:`hydro.rain.read_rainfall_csv`, which refuses it."""
    import csv

    from hydro.files import read_regular

    try:
        text = read_regular(path, hydro.rain.MAX_RAIN_BYTES)[:65536].decode("utf-8-sig",
                                                                           "replace")
        header = [c.strip() for c in next(csv.reader(text.splitlines()[:1]), [])]
    except (OSError, ValueError, csv.Error):
        header = []
    out = []
    for want in (tcol, icol):
        found = (want, None)
        if want not in header:
            for c in header:
                m = _CSV_UNIT.match(c)
                if m and m.group(1) == want:
                    found = (c, m.group(2).strip())
                    break
        out.append(found)
    return out


def _csv_to_model(periods: list, columns: list, raw: dict, file: str) -> list:
    """The periods of a CSV file whose header gives units, in model units (the factor of
    one unit of each column, as :func:`_convert_units` converts a scene value)."""
    sc = raw.get("scene") if isinstance(raw.get("scene"), dict) else {}
    scales = {units.LENGTH_SCALE: sc.get("length_scale"), units.TIME_SCALE: sc.get("time_scale")}
    dims = (units.TIME, _scene_dims(raw)["rain.periods"])
    factors = []
    for (name, unit), d in zip(columns, dims, strict=True):
        if unit is None:
            factors.append(None)
            continue
        try:
            factors.append(units.to_model(f"1 {unit}", d, scales))
        except units.UnitError as err:
            raise _fail("rain.file", file, f"a rainfall CSV file whose column {name!r} has a "
                        f"unit that converts: {err.allowed}") from None
    shown = _SHOWN_AS.get()
    if shown is not None:
        shown["rain.file"] = [file, *(name for name, _ in columns)]
    return [[x * f if f is not None else x for x, f in zip(p, factors, strict=True)]
            for p in periods]


def _check_periods(periods: list, key: str) -> list[list[float]]:
    """The [start, intensity] pairs of a rainfall series, checked (refused naming
    ``key[i]``), as floats."""
    allowed = SCHEMA["rain"]["periods"].allowed
    if not 1 <= len(periods) <= RAIN_PERIODS_MAX:
        raise _fail(key, periods, allowed)
    out: list[list[float]] = []
    for i, p in enumerate(periods):
        ok = isinstance(p, list) and len(p) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in p)
        if ok:
            s, v = p
            ok = (0 <= s <= 1e9 and 0 <= v <= RAIN_MAX and (s == 0 if i == 0 else
                                                            s > out[-1][0]))
        if not ok:
            what = ("[0, intensity]" if i == 0 else f"[start, intensity] with start > "
                    f"{out[-1][0]!r}") if isinstance(p, list) and len(p) == 2 else \
                "[start, intensity]"
            raise _fail(f"{key}[{i}]", p, f"{what} ({allowed})")
        out.append([float(p[0]), float(p[1])])
    return out


def _rainfall(rain: dict):
    """The resolved ``[rain]`` as a :class:`hydro.rain.Rainfall`."""
    if rain["periods"] is None:
        return hydro.rain.Rainfall.constant(rain["a"], rain["duration"]) if rain["a"] > 0 \
            else hydro.rain.Rainfall(((0.0, 0.0),))
    return hydro.rain.Rainfall(tuple((s, i) for s, i in rain["periods"]))
