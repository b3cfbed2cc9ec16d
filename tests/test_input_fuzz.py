"""Property-based proof for the input files and sections beside the scene (issue 18, "Proof"):
generated terrain grids (.asc: random headers, values, NODATA, truncations) as terrain.file,
terrain.thickness or terrain.release, rainfall CSV files, [soil] sections and sweep files
either load or are refused with the package's one usage error (``SceneError``; a sweep's
``SweepError`` is one), one line naming a key, within a time bound; never another exception
and never a hang. A refusal through the CLI prints exactly one line on stderr, no traceback,
and exits with EXIT_USAGE. Files are only loaded, never run (about 20 s in all)."""

from __future__ import annotations

import contextlib
import copy
import io
import math
import re
import tempfile
import time
from pathlib import Path

from helpers.limits import HANG_S
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coupling.cli import EXIT_USAGE, main
from coupling.scene.files import load_scene
from coupling.scene.keys import SceneError
from coupling.scene.resolver import resolve
from coupling.sweep.spec import SweepError, loads_sweep

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                       HealthCheck.data_too_large])
LIMIT_S = HANG_S  # one load or refusal (a FIFO or an unbounded read would never return)
_PART = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*")'
NAMED = re.compile(rf"^(?:point \d+ \(.*\): )?(?P<key>{_PART}(?:\.{_PART})*)(?:\[\d+\])?=")
_TMP = Path(tempfile.mkdtemp(prefix="rainslide-input-fuzz-"))
_N = {"i": 0}


def _dir() -> Path:
    _N["i"] += 1
    d = _TMP / f"c{_N['i']:05d}"
    d.mkdir()
    return d


STATS: dict[str, dict[str, int]] = {}


def check(load, keys: tuple[str, ...] | None = None, what: str = ""):
    """``load()`` loads or raises a one-line SceneError naming a key (one of ``keys`` when
    given) within LIMIT_S; returns the scene, or the refusal's message (counted in STATS
    under ``what``)."""
    stats = STATS.setdefault(what, {"loaded": 0, "refused": 0})
    t0 = time.perf_counter()
    try:
        out = load()
    except SceneError as err:
        msg = str(err)
        assert time.perf_counter() - t0 < LIMIT_S, f"refusal took too long: {msg}"
        assert "\n" not in msg and "Traceback" not in msg and len(msg) < 3000, msg
        m = NAMED.match(msg)
        assert m, f"the refusal names no key: {msg}"
        if keys is not None:
            assert m.group("key").startswith(keys), msg
        stats["refused"] += 1
        stats.setdefault(m.group("key"), 0)
        stats[m.group("key")] += 1
        return msg
    assert time.perf_counter() - t0 < LIMIT_S, "loading took too long"
    stats["loaded"] += 1
    return out


def check_cli(scene: Path, out: Path) -> None:
    """A refused scene through ``rainslide run``: one line on stderr, EXIT_USAGE, no run."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["run", str(scene), "--out", str(out)])
    lines = err.getvalue().strip().splitlines()
    assert rc == EXIT_USAGE, (rc, lines)
    assert len(lines) == 1 and lines[0].startswith("rainslide run: "), lines
    assert "Traceback" not in err.getvalue()
    assert not out.exists()
    STATS.setdefault("cli", {"refused": 0})["refused"] += 1


# ------------------------------------------------------------------------------------------
# terrain grids
# ------------------------------------------------------------------------------------------
NUMBERS = st.one_of(
    st.floats(-200.0, 200.0, allow_nan=False).map(repr),
    st.sampled_from(["-9999", "-9999.0", "-32768", "-3.4028234663852886e+38", "1e300",
                     "-1e308", "1e308", "nan", "inf", "-inf", "0", "1", "", "x", "1,5",
                     "0x10", "1e", "--1", "+5", "1e-320", "99999"]),
)
HEADER_VALUES = st.one_of(st.integers(-2, 7).map(str), st.sampled_from(
    ["0.5", "1e9", "nan", "inf", "-1", "2.0", "3", "abc", "", "10 20", "1e400"]))


@st.composite
def asc_texts(draw, nrows: int = 4, ncols: int = 5) -> str:
    """An ESRI ASCII grid on the scene's 5 x 4 grid of 2 m cells, mostly valid, mutated."""
    head = {"ncols": str(ncols), "nrows": str(nrows), "xllcorner": "1000.0",
            "yllcorner": "2000.0", "cellsize": "2.0"}
    if draw(st.integers(0, 3)) == 0:  # a valid grid, values in any order of header keys
        items = draw(st.permutations(list(head.items())))
        return "\n".join(f"{k} {v}" for k, v in items) + "\n" + _plane_text().split(
            "cellsize 2.0\n", 1)[1]
    nodata = draw(st.sampled_from([None, None, None, "-9999", "-32768", "nan", "1.0"]))
    if nodata is not None:
        head["NODATA_value"] = nodata
    for _ in range(draw(st.sampled_from([0, 0, 0, 0, 1, 2]))):  # mutate, drop, add, rename
        op = draw(st.sampled_from(["set", "drop", "add", "centre"]))
        k = draw(st.sampled_from(sorted(head)))
        if op == "set":
            head[k] = draw(HEADER_VALUES)
        elif op == "drop":
            head.pop(k)
        elif op == "add":
            head[draw(st.sampled_from(["NCOLS", "xllcenter", "bogus", "cellsize"]))] = "1"
        else:
            head.pop("xllcorner", None)
            head["xllcenter"] = "1001.0"
    items = list(head.items())
    if draw(st.booleans()):  # any order
        items = draw(st.permutations(items))
    # values: a 30-degree plane, some cells replaced
    rows = [[repr(100.0 - 0.5773502691896257 * 2.0 * (c + 0.5)) for c in range(ncols)]
            for _ in range(nrows)]
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 1, 2, 3]))):
        r, c = draw(st.integers(0, nrows - 1)), draw(st.integers(0, ncols - 1))
        rows[r][c] = draw(NUMBERS)
    extra = draw(st.sampled_from(["", "", "", "", "", "row-", "row+", "col-", "blank"]))
    if extra == "row-":
        rows.pop()
    elif extra == "row+":
        rows.append(list(rows[-1]))
    elif extra == "col-":
        rows[0].pop()
    lines = [f"{k} {v}" for k, v in items] + [" ".join(r) for r in rows]
    if extra == "blank":
        lines.insert(len(items), "")
    text = "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n", "\n\n"]))
    if draw(st.integers(0, 7)) == 0:  # truncated anywhere
        text = text[:draw(st.integers(0, len(text)))]
    return text


TERRAIN_SCENE = """
[scene]
mode = "first_trigger"
seed = 2
[rain]
a = 1.0
duration = 1.0
[hydro]
nz = 8
[particles]
kind = "simulation1"
[dem]
steps = 100
[terrain]
file = "terrain.asc"
scale = {scale}
{extra}
"""


def _plane_text(nrows: int = 4, ncols: int = 5, value=None) -> str:
    head = (f"ncols {ncols}\nnrows {nrows}\nxllcorner 1000.0\nyllcorner 2000.0\n"
            "cellsize 2.0\n")
    rows = [" ".join(repr(100.0 - 0.5773502691896257 * 2.0 * (c + 0.5)) if value is None
                     else value for c in range(ncols)) for _ in range(nrows)]
    return head + "\n".join(rows) + "\n"


@settings(max_examples=300, **SETTINGS)
@given(asc_texts(), st.sampled_from(["file", "thickness", "release"]),
       st.sampled_from(["1.0", "1.0", "1.0", "2.0", "0.5", "1e6", "1e-6"]),
       st.sampled_from(["", "", "thickness = 3.0", "thickness = 3.0", "thickness = 0.5",
                        "thickness = 1e6", "nodata = \"hole\""]))
def test_generated_grids_load_or_are_refused_naming_the_key(text, key, scale, extra):
    d = _dir()
    if key == "file":
        (d / "terrain.asc").write_text(text)
        lines = [extra]
    else:
        (d / "terrain.asc").write_text(_plane_text())
        (d / "g.asc").write_text(text)
        lines = [f'{key} = "g.asc"'] + ([] if key == "thickness" and
                                        extra.startswith("thickness") else [extra])
    p = d / "scene.toml"
    p.write_text(TERRAIN_SCENE.format(scale=scale, extra="\n".join(lines)))
    got = check(lambda: load_scene(p), ("terrain.",), "grids")
    if isinstance(got, str):
        if "NODATA sentinel" in got:
            assert "NODATA_value" in got
        if _N["i"] % 10 == 0:  # every tenth refusal also through the CLI
            check_cli(p, d / "out")
    else:
        assert got.terrain is not None and got.terrain.ncol >= 1


def test_terrain_inputs_that_are_not_files_are_refused_fast():
    import os

    d = _dir()
    os.mkfifo(d / "pipe.asc")
    (d / "terrain.asc").write_text(_plane_text())
    for key, path in [("file", "pipe.asc"), ("file", "/dev/zero"), ("thickness", "pipe.asc"),
                      ("release", "/dev/zero"), ("file", ".")]:
        extra = "" if key == "file" else f'{key} = "{path}"'
        text = TERRAIN_SCENE.format(scale="2.0", extra=extra)
        if key == "file":
            text = text.replace('"terrain.asc"', f'"{path}"')
        (d / "scene.toml").write_text(text)
        msg = check(lambda: load_scene(d / "scene.toml"), (f"terrain.{key}",))
        assert isinstance(msg, str) and "not a regular file" in msg, msg
    check_cli(d / "scene.toml", d / "out")


# ------------------------------------------------------------------------------------------
# rainfall CSV files
# ------------------------------------------------------------------------------------------
RAIN_SCENE = """
[scene]
mode = "hydro"
[rain]
file = "rain.csv"
{columns}
[hydro]
L = 5.0
nz = 10
dt = 0.01
"""
CELLS = st.one_of(st.floats(0.0, 50.0, allow_nan=False).map(repr), st.sampled_from(
    ["0", "-1", "nan", "inf", "1e400", "", "x", "1e3", "1001", " 2 ", "\"3\"", "1;2"]))


@st.composite
def rain_csvs(draw) -> tuple[str, str]:
    header = draw(st.sampled_from([["time", "intensity"]] * 4 + [
        ["intensity", "time"], ["time", "intensity", "note"], ["t", "i"], ["time"],
        ["time", "time"], ["time", ""], []]))
    if draw(st.integers(0, 3)) == 0:  # a valid series
        n = draw(st.integers(1, 6))
        rows = [f"{float(r)!r},{draw(st.floats(0.0, 50.0))!r}" for r in range(n)]
        return "time,intensity\n" + "\n".join(rows) + "\n", ""
    n = draw(st.integers(0, 8))
    rows = []
    for r in range(n):
        cells = {"time": repr(float(r)) if draw(st.integers(0, 9)) else draw(CELLS),
                 "intensity": draw(CELLS) if draw(st.integers(0, 3)) == 0 else
                 repr(draw(st.floats(0.0, 50.0)))}
        rows.append(",".join(cells.get(h, "a") for h in header) if header else draw(CELLS))
    sep = draw(st.sampled_from(["\n", "\r\n"]))
    text = draw(st.sampled_from(["", "\ufeff"])) + sep.join([",".join(header)] + rows) + sep
    if draw(st.integers(0, 7)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    columns = draw(st.sampled_from(["", "", "", 'time_column = "t"\nintensity_column = "i"',
                                    'time_column = "note"']))
    return text, columns


@settings(max_examples=300, **SETTINGS)
@given(rain_csvs(), st.sampled_from(["utf-8", "utf-8", "utf-8", "latin-1", "utf-16"]))
def test_generated_rain_files_load_or_are_refused_naming_the_key(case, encoding):
    text, columns = case
    d = _dir()
    try:
        data = text.encode(encoding)
    except UnicodeEncodeError:
        data = text.encode("utf-8")
    (d / "rain.csv").write_bytes(data)
    p = d / "s.toml"
    p.write_text(RAIN_SCENE.format(columns=columns))
    got = check(lambda: load_scene(p), ("rain.", "hydro."), "rain")
    if isinstance(got, str):
        if _N["i"] % 10 == 0:
            check_cli(p, d / "out")
    else:
        periods = got.resolved["rain"]["periods"]
        assert periods[0][0] == 0.0 and all(math.isfinite(v) for p_ in periods for v in p_)


# ------------------------------------------------------------------------------------------
# [soil] sections
# ------------------------------------------------------------------------------------------
RICHARDS = {"scene": {"mode": "hydro"}, "rain": {"periods": [[0.0, 0.0], [0.2, 5.0]]},
            "soil": {"model": "van_genuchten", "theta_r": 0.05, "theta_s": 0.45,
                     "alpha": 1.0, "n": 2.0, "K_s": 10.0, "h0": -20.0},
            "hydro": {"method": "richards", "L": 10.0, "nz": 20, "dt": 0.01, "t_end": 0.1}}
SOIL_VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 1e300, -1e300,
                     1e-300, 1e6, -1e9, 2, 0, True, "", "gardner", "van_genuchten", "x", [],
                     {}, None]),
    st.floats(-1e3, 1e3, allow_nan=False),
)
SOIL_KEYS = ["model", "theta_r", "theta_s", "alpha", "n", "l", "K_s", "h0", "ponding_depth",
             "bogus"]


@settings(max_examples=300, **SETTINGS)
@given(st.lists(st.tuples(st.sampled_from(SOIL_KEYS), SOIL_VALUES), max_size=3),
       st.sampled_from(["richards", "richards", "richards", "abm", "fipy", None]),
       st.sampled_from(["free", "head"]), st.sampled_from([False, False, False, True]))
def test_generated_soil_sections_load_or_are_refused_naming_the_key(changes, method, bottom,
                                                                    drop):
    raw = copy.deepcopy(RICHARDS)
    soil = raw["soil"]
    for k, v in changes:
        if v is None or drop:
            soil.pop(k, None)
        else:
            soil[k] = v
    if method is None:
        raw["hydro"].pop("method")
    else:
        raw["hydro"]["method"] = method
    if bottom == "head":
        raw["hydro"]["bottom"] = "head"
    got = check(lambda: resolve(copy.deepcopy(raw), source="fuzz.toml"),
                ("soil", "hydro.", "rain.", "scene"), "soil")
    if not isinstance(got, str) and got.resolved["hydro"]["method"] == "richards":
        h0 = got.resolved["soil"]["h0"]
        assert h0 < 0 or got.resolved["hydro"]["bottom"] == "head"  # else it cannot start


# ------------------------------------------------------------------------------------------
# sweep files
# ------------------------------------------------------------------------------------------
BASE_SCENE = """[scene]
mode = "hydro"
[rain]
a = 0.5
duration = 1.0
[hydro]
L = 5.0
nz = 10
dt = 0.01
t_end = 0.1
"""
SWEEP_KEYS = ["hydro.alpha", "hydro.D", "hydro.nz", "rain.a", "scene.seed", "soil.h0",
              "hydro.bogus", "nope", "dem.steps", "hydro.method", "rain.file"]
GOOD = {"hydro.alpha": [[0.8, 1.0], {"linspace": [0.5, 1.0, 3]}],
        "hydro.D": [[10.0, 100.0], {"logspace": [0, 2, 3]}], "hydro.nz": [[8, 12]],
        "rain.a": [[0.5, 1.0]], "scene.seed": [{"range": [0, 3]}, [1, 2]]}
SPECS = st.one_of(
    st.lists(st.one_of(st.floats(-2.0, 200.0, allow_nan=False), st.integers(-3, 60),
                       st.sampled_from([math.nan, math.inf, "abm", "x", True, "/dev/zero"])),
             max_size=3),
    st.sampled_from([{"linspace": [0.5, 1.0, 3]}, {"linspace": [0.5, 1.0, 0]},
                     {"logspace": [0, 2, 3]}, {"logspace": [0, 400, 2]},
                     {"range": [0, 3]}, {"range": [0, 10**9]}, {"uniform": [0.5, 1.0]},
                     {"loguniform": [-1, 1]}, {"randint": [1, 3]}, {"choice": ["abm", "fipy"]},
                     {"choice": []}, {"bogus": 1}, {}, 3, "x"]),
)


@st.composite
def sweep_texts(draw) -> str:
    mode = draw(st.sampled_from(["grid", "grid", "grid", "zip", "random", "bogus"]))
    lines = ["[sweep]", 'scene = "base.toml"' if draw(st.integers(0, 7)) else
             draw(st.sampled_from(['scene = "missing.toml"', "scene = 3", 'scene = "/dev/zero"',
                                   'scene = "."'])), f'mode = "{mode}"']
    if mode == "random" or draw(st.integers(0, 9)) == 0:
        lines.append(f"samples = {draw(st.sampled_from([1, 3, 3, 0, -1, 10**7, 2.5]))}")
    if draw(st.integers(0, 4)) == 0:
        collect = draw(st.sampled_from(['["steps"]', "[3]", '"x"', "[]", '["a.b.c"]']))
        lines.append(f"collect = {collect}")
    if draw(st.integers(0, 3)) == 0:
        key = draw(st.sampled_from(SWEEP_KEYS))
        lines += ["[set]", f'"{key}" = {_toml(draw(SPECS))}']
    lines.append("[vary]")
    for key in draw(st.lists(st.sampled_from(SWEEP_KEYS[:5] * 3 + SWEEP_KEYS), min_size=0
                             if draw(st.integers(0, 9)) == 0 else 1, max_size=2, unique=True)):
        good = draw(st.sampled_from(GOOD.get(key, [[1.0]]))) if mode != "random" else \
            {"uniform": [0.5, 1.0]}
        lines.append(f'"{key}" = {_toml(draw(SPECS) if draw(st.integers(0, 2)) == 0 else good)}')
    text = "\n".join(lines) + "\n"
    if draw(st.integers(0, 9)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else repr(v))
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return str(v)


_SWEEP_DIR = _TMP / "sweep"
_SWEEP_DIR.mkdir()
(_SWEEP_DIR / "base.toml").write_text(BASE_SCENE)


@settings(max_examples=300, **SETTINGS)
@given(sweep_texts())
def test_generated_sweep_files_load_or_are_refused_naming_the_key(text):
    def load():
        spec = loads_sweep(text, str(_SWEEP_DIR / "fuzz.toml"), _SWEEP_DIR)
        if len(spec.points) <= 50:
            spec.resolve_points()
        return spec

    got = check(load, what="sweep")
    if isinstance(got, str):
        try:
            load()
        except SceneError as err:
            assert isinstance(err, SweepError), f"a sweep refusal must be a SweepError: {err}"
    else:
        assert got.points and set(got.keys) == set(got.points[0])


def test_the_fuzz_both_loaded_and_refused():
    """Each generator above made inputs that load and inputs that are refused (this test
    runs last in this file)."""
    for what in ("grids", "rain", "soil", "sweep"):
        assert STATS[what]["loaded"] >= 10 and STATS[what]["refused"] >= 50, (what, STATS)
    assert STATS["cli"]["refused"] >= 5, STATS  # refusals checked through rainslide run
