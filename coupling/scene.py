"""Scenes: one TOML file that describes a run, validated on load.

A scene has the sections ``[scene]``, ``[rain]``, ``[hydro]``, ``[particles]``, ``[dem]``,
``[coupling]`` and ``[output]``. :func:`load_scene` reads a file (or the name of a packaged
scene such as ``"simulation1"``), rejects unknown keys and bad values with a
:class:`SceneError` (a ``ValueError``) naming the dotted key, the value and what is allowed,
fills every default and returns a :class:`Scene`: the *resolved scene* (a plain dict that goes
into ``summary.json``) plus the typed objects a run needs (the hydro problem of eq. (2) or
eq. (1), the noise, the ``dem.DEMConfig``).

What a scene builds depends on what it has:

- no ``[particles]`` / ``[dem]``: a hydrology-only run (``Scene.mode == "hydro"``);
- ``dem.stop = "first_trigger"``: the triggering time of the resting configuration, hydrology
  advanced and the Mohr-Coulomb check of eq. (9) evaluated, particles never moved
  (``"first_trigger"``);
- otherwise a full coupled run (``"coupled"``).
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import hydro

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


class SceneError(ValueError):
    """An invalid scene: the message names the dotted key, the value and what is allowed."""


# ------------------------------------------------------------------------------------------
# a tiny schema language
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Key:
    """One scene key: its TOML type, default, and an optional check with its description."""

    kind: str  # "int" | "float" | "str" | "bool" | "list" | "any"
    default: Any = None
    check: Any = None  # callable(value) -> bool
    allowed: str = ""
    choices: tuple = ()
    item: str | None = None  # element kind of a "list"


def _type_ok(kind: str, v: Any) -> bool:
    if kind == "any":
        return True
    if kind == "bool":
        return isinstance(v, bool)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "float":
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "str":
        return isinstance(v, str)
    if kind == "list":
        return isinstance(v, list)
    raise AssertionError(kind)


_TYPE_TEXT = {"int": "an integer", "float": "a number", "str": "a string", "bool": "true or false",
              "list": "an array", "any": "a value"}


def _fail(path: str, value: Any, allowed: str) -> SceneError:
    return SceneError(f"{path}={value!r} is invalid: {path} must be {allowed}")


def _validate_key(path: str, spec: Key, v: Any) -> Any:
    if not _type_ok(spec.kind, v):
        extra = f" ({spec.allowed})" if spec.allowed else ""
        raise _fail(path, v, _TYPE_TEXT[spec.kind] + extra)
    if spec.kind == "list" and spec.item is not None:
        for i, x in enumerate(v):
            if not _type_ok(spec.item, x):
                raise _fail(f"{path}[{i}]", x, _TYPE_TEXT[spec.item])
    if spec.choices:
        items = v if spec.kind == "list" else [v]
        for x in items:
            if x not in spec.choices:
                raise _fail(path, v, f"one of {list(spec.choices)}" if spec.kind != "list"
                            else f"a list drawn from {list(spec.choices)}")
    if spec.kind == "float":
        v = float(v)
        if math.isnan(v):
            raise _fail(path, v, spec.allowed or "a number")
    if spec.check is not None and not spec.check(v):
        raise _fail(path, v, spec.allowed)
    return v


def _pos(v):
    return math.isfinite(v) and v > 0


def _nonneg(v):
    return math.isfinite(v) and v >= 0


def _int_ge(n):
    return lambda v: v >= n


SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key("str", None),
        "seed": Key("int", 0, _int_ge(0), "an integer >= 0"),
        "arch": Key("str", "cpu", choices=("cpu", "cuda", "vulkan", "gpu")),
        "threads": Key("int", 0, _int_ge(0), "an integer >= 0 (0: Taichi's default)"),
    },
    "rain": {
        "a": Key("float", 1.0, _nonneg, "a finite number >= 0"),
        "duration": Key("float", 1.0, lambda v: v > 0, "a number > 0 (inf allowed)"),
    },
    "hydro": {
        "equation": Key("str", "fractal", choices=("fractal", "fractional")),
        "method": Key("str", None, choices=("abm", "caputo-abm")),
        "alpha": Key("float", 1.0, lambda v: 0 < v <= 1, "in (0, 1]"),
        "beta": Key("float", 2.0, _pos, "a finite number > 0 (fractional: in (1, 2])"),
        "D": Key("float", None, _pos, "a finite number > 0"),
        "D0": Key("float", None, _pos, "a finite number > 0"),
        "gamma": Key("float", None, lambda v: 0 <= v < 2, "in [0, 2)"),
        "d": Key("float", 0.0, _nonneg, "a finite number >= 0"),
        "d_rate": Key("float", 0.0, _nonneg, "a finite number >= 0"),
        "L": Key("float", 10.0, _pos, "a finite number > 0"),
        "nz": Key("int", 50, _int_ge(2), "an integer >= 2"),
        "dt": Key("float", None, _pos, "a finite number > 0"),
        "noise": Key("float", 0.0, _nonneg, "a finite number >= 0"),
        "noise_modes": Key("int", 8, _int_ge(1), "an integer >= 1"),
        "noise_frequency": Key("float", 1.0, _nonneg, "a finite number >= 0"),
        "k_sigma": Key("float", 0.0, _nonneg, "a finite number >= 0"),
        "corrector": Key("str", "solve"),
        "t_end": Key("float", None, _pos, "a finite number > 0"),
        "columns": Key("list", [1, 1], lambda v: len(v) == 2 and min(v) >= 1,
                       "[nx, ny] with integers >= 1", item="int"),
    },
    "particles": {
        "kind": Key("str", "simulation1", choices=("simulation1", "simulation2")),
        "nx": Key("int", 30, _int_ge(1), "an integer >= 1"),
        "ny": Key("int", 10, _int_ge(1), "an integer >= 1"),
        "nz": Key("int", 10, _int_ge(1), "an integer >= 1"),
    },
    "dem": {
        "integrator": Key("str", None, choices=("euler", "heun", "verlet")),
        "dt": Key("float", 1e-3, _pos, "a finite number > 0"),
        "steps": Key("int", 1000, _int_ge(1), "an integer >= 1"),
        "stop": Key("str", "none", choices=("none", "first_trigger")),
        "max_kinetic_energy": Key("float", 1e3, _pos,
                                  "a finite number > 0 (bound on the mean kinetic energy)"),
    },
    "coupling": {
        "exchange_interval": Key("int", 10, _int_ge(1), "an integer >= 1 (DEM steps)"),
    },
    "output": {
        "timeseries_every": Key("int", 10, _int_ge(1), "an integer >= 1 (DEM steps)"),
        "snapshot_interval": Key("int", 1000, _int_ge(0), "an integer >= 0 (DEM steps, 0: none)"),
        "checkpoint_interval": Key("int", 10000, _int_ge(0),
                                   "an integer >= 0 (DEM steps, 0: only at the end)"),
        "keep_checkpoints": Key("int", 3, _int_ge(1), "an integer >= 1"),
        "columns_every": Key("int", 100, _int_ge(0), "an integer >= 0 (steps, 0: none)"),
        "write": Key("list", ["timeseries", "triggers", "snapshots", "columns"],
                     choices=("timeseries", "triggers", "snapshots", "columns"), item="str"),
    },
}

DEFAULT_INTEGRATOR = {"simulation1": "euler", "simulation2": "heun"}
DEFAULT_FORCE = {"simulation1": "eq10", "simulation2": "eq11"}


# ------------------------------------------------------------------------------------------
# the DEM side, read from dem itself (so new DEMConfig fields need no change here)
# ------------------------------------------------------------------------------------------
def demconfig_class():
    """``dem.DEMConfig`` (from ``dem.config`` while ``dem`` does not export it yet)."""
    import dem

    cls = getattr(dem, "DEMConfig", None)
    if cls is None:
        from dem.config import DEMConfig as cls
    return cls


def _dem_config_fields() -> dict[str, Any]:
    """DEMConfig field name -> default, from the dataclass itself."""
    out = {}
    for f in dataclasses.fields(demconfig_class()):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            out[f.name] = f.default_factory()  # type: ignore[misc]
        else:
            out[f.name] = None
    return out


def _initial_params(kind: str) -> dict[str, Any]:
    """Keyword parameters (beyond nx, ny, nz, seed) of dem.initial.<kind> with defaults."""
    import dem.initial

    fn = getattr(dem.initial, kind)
    out = {}
    for name, p in inspect.signature(fn).parameters.items():
        if name in ("nx", "ny", "nz", "seed") or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        out[name] = None if p.default is inspect.Parameter.empty else p.default
    return out


def _kind_of_default(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "str"
    if isinstance(v, (list, tuple)):
        return "list"
    return "any"


def _plain(v: Any) -> Any:
    """A JSON/TOML-friendly copy of a config value (tuples -> lists, numpy -> python)."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if hasattr(v, "item") and callable(v.item):
        return v.item()
    return v


_NAMED = re.compile(r"^\s*(?:[A-Za-z_]\w*\.)?([A-Za-z_][A-Za-z0-9_]*)\s*=")


def _prefix_error(section: str, err: Exception) -> SceneError:
    msg = str(err)
    m = _NAMED.match(msg)
    if m:
        msg = f"{section}.{m.group(1)}" + msg[m.end(1):]
    else:
        msg = f"[{section}]: {msg}"
    return SceneError(msg)


# ------------------------------------------------------------------------------------------
# the resolved scene
# ------------------------------------------------------------------------------------------
@dataclass
class Scene:
    """A validated scene: ``resolved`` (plain dict, every default filled) + typed objects."""

    resolved: dict
    source: str = ""
    problem: Any = None  # hydro.FractalProblem | hydro.FractionalProblem
    noise: Any = None  # hydro.Noise | None
    dem_config: Any = None  # dem.DEMConfig | None
    extra: dict = field(default_factory=dict)

    @property
    def mode(self) -> str:
        """"hydro" (no particles), "first_trigger" or "coupled"."""
        if "dem" not in self.resolved:
            return "hydro"
        return "first_trigger" if self.resolved["dem"]["stop"] == "first_trigger" else "coupled"

    @property
    def name(self) -> str:
        return self.resolved["scene"]["name"]

    @property
    def seed(self) -> int:
        return self.resolved["scene"]["seed"]

    @property
    def steps(self) -> int:
        """Total steps of the run (DEM steps, or hydro steps of a hydrology-only run)."""
        if "dem" in self.resolved:
            return self.resolved["dem"]["steps"]
        h = self.resolved["hydro"]
        return int(math.ceil(h["t_end"] / h["dt"] - 1e-9))

    @property
    def dt(self) -> float:
        if "dem" in self.resolved:
            return self.resolved["dem"]["dt"]
        return self.resolved["hydro"]["dt"]

    @property
    def ncol_xy(self) -> tuple[int, int]:
        """Columns along x and y: the particle grid's nx, ny (or hydro.columns)."""
        if "particles" in self.resolved:
            p = self.resolved["particles"]
            return p["nx"], p["ny"]
        c = self.resolved["hydro"]["columns"]
        return int(c[0]), int(c[1])

    def with_steps(self, steps: int) -> Scene:
        """The same scene with another step count (``rainslide run --steps``)."""
        raw = copy.deepcopy(self.extra["raw"])
        if "dem" in raw:
            raw["dem"]["steps"] = int(steps)
        else:
            raw.setdefault("hydro", {})["t_end"] = float(steps) * self.dt
        return resolve(raw, source=self.source)


def _section(raw: dict, name: str, extra_keys: dict[str, Key] | None = None) -> dict:
    spec = dict(SCHEMA[name])
    if extra_keys:
        spec.update(extra_keys)
    given = raw.get(name, {})
    if not isinstance(given, dict):
        raise _fail(name, given, "a table ([" + name + "])")
    unknown = sorted(set(given) - set(spec))
    if unknown:
        k = unknown[0]
        raise SceneError(f"{name}.{k}={given[k]!r} is invalid: unknown key {name}.{k}; "
                         f"allowed keys in [{name}]: {sorted(spec)}")
    out = {}
    for k, s in spec.items():
        if k in given:
            out[k] = _validate_key(f"{name}.{k}", s, given[k])
        else:
            out[k] = copy.deepcopy(s.default)
    return out


def resolve(raw: dict, source: str = "") -> Scene:
    """Validate a parsed scene dict and fill its defaults (see the module docstring)."""
    if not isinstance(raw, dict):
        raise SceneError(f"scene={raw!r} is invalid: a scene must be a TOML table")
    unknown = sorted(set(raw) - set(SCHEMA))
    if unknown:
        raise SceneError(f"{unknown[0]}={raw[unknown[0]]!r} is invalid: unknown section "
                         f"[{unknown[0]}]; allowed sections: {list(SCHEMA)}")
    res: dict[str, Any] = {}
    res["scene"] = _section(raw, "scene")
    if res["scene"]["name"] is None:
        res["scene"]["name"] = Path(source).stem if source else "scene"
    res["rain"] = _section(raw, "rain")
    has_dem = "dem" in raw or "particles" in raw
    if "dem" in raw and "particles" not in raw:
        raise SceneError("particles=None is invalid: a scene with [dem] needs a [particles] "
                         "table (leave out both for a hydrology-only run)")
    if "particles" in raw and "dem" not in raw:
        raise SceneError("dem=None is invalid: a scene with [particles] needs a [dem] table "
                         "(leave out both for a hydrology-only run)")

    h = _section(raw, "hydro")
    res["hydro"] = h
    out = _section(raw, "output")
    res["coupling"] = _section(raw, "coupling")
    res["output"] = out
    scene = Scene(resolved=res, source=source, extra={"raw": copy.deepcopy(raw)})

    if has_dem:
        kind = raw["particles"].get("kind", SCHEMA["particles"]["kind"].default) \
            if isinstance(raw["particles"], dict) else None
        if kind not in SCHEMA["particles"]["kind"].choices:
            _validate_key("particles.kind", SCHEMA["particles"]["kind"], kind)
        init_keys = {k: Key(_kind_of_default(v), _plain(v)) for k, v in
                     _initial_params(kind).items()}
        res["particles"] = _section(raw, "particles", init_keys)
        _check_initial(kind, res["particles"], res["scene"]["seed"])
        dem_fields = _dem_config_fields()
        dem_keys = {k: Key(_kind_of_default(v), _plain(v)) for k, v in dem_fields.items()
                    if k not in SCHEMA["dem"]}
        d = _section(raw, "dem", dem_keys)
        if d["integrator"] is None:
            d["integrator"] = DEFAULT_INTEGRATOR[kind]
        if "force" in dem_fields and "force" not in raw["dem"]:
            d["force"] = DEFAULT_FORCE[kind]
        scene.dem_config = _build_dem_config(d, dem_fields)
        # the resolved values are the config's own (after its __post_init__ normalisation)
        for k in dem_fields:
            d[k] = _plain(getattr(scene.dem_config, k))
        res["dem"] = d
        if h["dt"] is None:
            h["dt"] = d["dt"]
        if h["t_end"] is None:
            h["t_end"] = d["steps"] * d["dt"]
    else:
        if h["dt"] is None:
            h["dt"] = 1e-3
        if h["t_end"] is None:
            h["t_end"] = 2.0 * res["rain"]["duration"] if math.isfinite(
                res["rain"]["duration"]) else 1.0
    _build_hydro(scene)
    return scene


def _check_initial(kind: str, p: dict, seed: int) -> None:
    """Let dem.initial validate the [particles] values now (on a 2 x 2 x 2 grid, cheap)."""
    import dem.initial

    kwargs = {k: v for k, v in p.items() if k not in ("kind", "nx", "ny", "nz")
              and v is not None}
    try:
        getattr(dem.initial, kind)(2, 2, 2, seed=seed, **kwargs)
    except (ValueError, TypeError) as err:
        raise _prefix_error("particles", err) from err


def _build_dem_config(d: dict, dem_fields: dict):
    kwargs = {k: (tuple(v) if isinstance(dem_fields[k], tuple) and isinstance(v, list) else v)
              for k, v in d.items() if k in dem_fields}
    try:
        return demconfig_class()(**kwargs)
    except (ValueError, TypeError) as err:
        raise _prefix_error("dem", err) from err


def _build_hydro(scene: Scene) -> None:
    h = scene.resolved["hydro"]
    rain = scene.resolved["rain"]
    if h["D"] is not None and (h["D0"] is not None or h["gamma"] is not None):
        raise SceneError(f"hydro.D0={h['D0']!r} is invalid: give either hydro.D (constant) or "
                         "hydro.D0 and hydro.gamma (D = D0 z^-gamma), not both")
    if (h["D0"] is None) != (h["gamma"] is None):
        missing = "hydro.gamma" if h["gamma"] is None else "hydro.D0"
        raise SceneError(f"{missing}=None is invalid: hydro.D0 and hydro.gamma go together")
    if h["D"] is None and h["D0"] is None:
        h["D"] = 100.0
    D = h["D"] if h["D"] is not None else hydro.PowerLaw(h["D0"], h["gamma"])
    if h["method"] is None:
        h["method"] = "abm" if h["equation"] == "fractal" else "caputo-abm"
    want = "abm" if h["equation"] == "fractal" else "caputo-abm"
    if h["method"] != want:
        raise _fail("hydro.method", h["method"],
                    f"{want!r} for hydro.equation={h['equation']!r}")
    kw = dict(L=h["L"], D=D, alpha=h["alpha"], beta=h["beta"], a=rain["a"], d=h["d"],
              d_rate=h["d_rate"], rain_duration=rain["duration"])
    try:
        if h["equation"] == "fractal":
            noise = None
            if h["noise"] > 0:
                noise = hydro.Noise(h["noise"], seed=scene.seed, modes=h["noise_modes"],
                                    frequency=h["noise_frequency"])
            scene.noise = noise
            scene.problem = hydro.FractalProblem(**kw, noise=None)
        else:
            if h["noise"] > 0:
                raise _fail("hydro.noise", h["noise"], "0 for hydro.equation='fractional'")
            scene.problem = hydro.FractionalProblem(**kw)
    except ValueError as err:
        msg = str(err)
        m = _NAMED.match(msg)
        if m:
            name = m.group(1)
            sec = "rain" if name in ("a", "rain_duration") else "hydro"
            key = "duration" if name == "rain_duration" else name
            msg = f"{sec}.{key}" + msg[m.end(1):]
        raise SceneError(msg) from err


# ------------------------------------------------------------------------------------------
# loading
# ------------------------------------------------------------------------------------------
def packaged_scenes() -> list[str]:
    """Names of the scenes shipped in ``coupling/scenes/``."""
    root = resources.files("coupling") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def scene_text(path_or_name: str | Path) -> tuple[str, str]:
    """(TOML text, source) of a scene file, or of a packaged scene given by name."""
    p = Path(path_or_name)
    if p.is_file():
        return p.read_text(), str(p)
    name = str(path_or_name)
    if name.endswith(".toml"):
        name = name[:-5]
    if name in packaged_scenes():
        f = resources.files("coupling") / "scenes" / f"{name}.toml"
        return f.read_text(), f"{name}.toml"
    raise SceneError(f"scene={str(path_or_name)!r} is invalid: no such file, and not a packaged "
                     f"scene (packaged: {packaged_scenes()})")


def loads_scene(text: str, source: str = "") -> Scene:
    """Parse and resolve scene TOML text."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"scene={source or '<text>'!r} is invalid: not valid TOML ({err})") \
            from err
    return resolve(raw, source=source)


def load_scene(path_or_name: str | Path) -> Scene:
    """Load, validate and resolve a scene file or packaged scene name."""
    text, source = scene_text(path_or_name)
    return loads_scene(text, source)
