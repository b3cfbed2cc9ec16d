"""Resolve a parsed scene: units converted once, every section checked against the key
table, defaults filled, cross-key rules and machine checks run; the result is a
:class:`Scene`.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coupling.scene import tolerance, units
from coupling.scene.checks import (
    _build_dem_config,
    _check_container,
    _check_dem_config,
    _check_dem_dt,
    _check_initial,
    _check_mode_sections,
    _check_terrain_particles,
    _resolve_terrain,
)
from coupling.scene.hydrology import _build_hydro
from coupling.scene.keys import (
    _BUILDERS,
    _NOT_DEM_KEYS,
    _SHOWN_AS,
    DEFAULT_FORCE,
    DEFAULT_INTEGRATOR,
    SCHEMA,
    Key,
    SceneError,
    _dem_config_fields,
    _fail,
    _plain,
    _scene_dims,
    _section,
    _show,
    _validate_key,
    dem_keys,
    key_path,
    particle_keys,
)
from coupling.scene.machine import _check_machine, _check_memory, _check_steps, _lattice_spacing
from coupling.scene.overrides import apply_overrides
from coupling.scene.rain import _rainfall, _resolve_rain
from coupling.scene.sections import Sections

_SCALE_KEYS = {"scene.length_scale": "m", "scene.time_scale": "s", "terrain.scale": "m"}


_SCENE_DIM_KEYS = ("rain.a", "rain.periods", "hydro.D", "hydro.D0", "hydro.dt", "hydro.noise")








def _to_model(path: str, v: str, d: units.Dim, scales: dict) -> float:
    try:
        return units.to_model(v, d, scales)
    except units.UnitError as err:
        raise _fail(path, v, err.allowed) from None


def _section_keys(raw: dict, sec: str) -> dict[str, Key] | None:
    if sec == "dem":
        return dem_keys()
    if sec == "particles":
        p = raw.get("particles")
        kind = p.get("kind", "simulation1") if isinstance(p, dict) else "simulation1"
        return particle_keys(kind) if kind in _BUILDERS else None
    return SCHEMA.get(sec)


def _terrain_scale(out: dict, length_scale: float | None) -> None:
    """terrain.scale is the scene's length scale (metres per model unit): with
    scene.length_scale it defaults to it, and another value is refused."""
    t = out.get("terrain")
    if length_scale is None or not isinstance(t, dict):
        return
    v = t.get("scale")
    if v is None:
        t["scale"] = length_scale
    elif not (isinstance(v, (int, float)) and not isinstance(v, bool)
              and abs(v - length_scale) <= 1e-12 * length_scale):
        raise _fail("terrain.scale", v, f"scene.length_scale = {length_scale!r} m or left out "
                    "(both are metres per model length unit)")


def _unit_strings(raw: dict) -> list[tuple[str, str]]:
    """(section, key) of every string value (a unit to convert) and of rain.periods."""
    return [(sec, k) for sec, t in raw.items() if isinstance(t, dict)
            for k, v in t.items() if isinstance(v, str) or (sec, k) == ("rain", "periods")]


def _convert_scales(out: dict, given: dict[str, Any]) -> dict[str, float | None]:
    """The scale keys (:data:`_SCALE_KEYS`) of ``out`` converted in place (metres, seconds);
    returns the scales of :func:`units.to_model` (``None`` where unset or not a positive
    number)."""
    for path, unit in _SCALE_KEYS.items():
        sec, k = path.split(".")
        v = out.get(sec, {}).get(k) if isinstance(out.get(sec), dict) else None
        if isinstance(v, str):
            try:
                out[sec][k] = units.scale(v, unit)
            except units.UnitError as err:
                raise _fail(path, v, err.allowed) from None
            given[path] = v
    sc_out = out.get("scene") if isinstance(out.get("scene"), dict) else {}
    scales = {units.LENGTH_SCALE: sc_out.get("length_scale"),
              units.TIME_SCALE: sc_out.get("time_scale")}
    return {k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool)
                and 0 < v < math.inf else None) for k, v in scales.items()}


def _convert_periods(path: str, v: Any, dim: units.Dim, scales: dict) -> Any:
    """rain.periods [[duration, intensity], ...] with their unit strings converted (the
    duration a time, the intensity of dimension ``dim``)."""
    return [[_to_model(f"{path}[{i}]", x, units.TIME if j == 0 else dim, scales)
             if isinstance(x, str) else x for j, x in enumerate(p)]
            if isinstance(p, list) and len(p) == 2 else p
            for i, p in enumerate(v)]


def _convert_keys(out: dict, todo: list[tuple[str, str]], scales: dict,
                  given: dict[str, Any]) -> None:
    """The unit strings of ``todo`` converted in place: the keys of a fixed dimension first,
    then those whose dimension depends on other keys (:data:`_SCENE_DIM_KEYS`)."""
    for late in (False, True):
        dims = _scene_dims(out) if late else {}
        for sec, k in todo:
            path = f"{sec}.{k}"
            if path in _SCALE_KEYS or (path in _SCENE_DIM_KEYS) != late:
                continue
            spec = _section_keys(out, sec)
            key = spec.get(k) if spec else None
            v = out[sec][k]
            if path == "rain.periods":
                if isinstance(v, list) and any(isinstance(x, str) for p in v
                                               if isinstance(p, list) for x in p):
                    given[path] = copy.deepcopy(v)
                    out[sec][k] = _convert_periods(path, v, dims[path], scales)
                continue
            if key is None or key.kind != "float" or not isinstance(v, str):
                continue  # (refused by the schema as today)
            out[sec][k] = _to_model(path, v, dims.get(path, key.dim), scales)
            given[path] = v


def _keep_carried(out: dict, carried: dict, given: dict[str, Any]) -> None:
    """A resolved scene's record of the strings as given (scene.given_units): each kept in
    ``given`` where it still converts to the value in ``out``."""
    for path, v in carried.items():
        if path in given or not isinstance(path, str) or path.count(".") != 1:
            continue
        if path == "rain.file":  # the columns of a CSV file read with units
            if isinstance(out.get("rain"), dict) and out["rain"].get("periods"):
                given[path] = v
            continue
        sec, k = path.split(".")
        now = out.get(sec, {}).get(k) if isinstance(out.get(sec), dict) else None
        try:
            again, _ = _convert_units({**out, sec: {**out[sec], k: v},
                                       "scene": {**out.get("scene", {}),
                                                 "given_units": None}})
        except (SceneError, KeyError, TypeError):
            continue
        if again.get(sec, {}).get(k) == now:
            given[path] = v


def _convert_units(raw: dict) -> tuple[dict, dict[str, Any]]:
    """``raw`` with every unit string of a number key converted to model units (a copy;
    ``raw`` itself is returned where it has none) and the strings as given (dotted key ->
    value as written). The scales first (scene.length_scale in metres, scene.time_scale in
    seconds), then the keys of a fixed dimension, then those whose dimension depends on
    other keys (:func:`_scene_dims`). A unit that does not convert, a missing scale, an
    unknown unit are refused naming the key and the value."""
    sc = raw.get("scene")
    carried = sc.get("given_units") if isinstance(sc, dict) else None
    todo = _unit_strings(raw)
    if not todo and carried is None and not (isinstance(sc, dict) and "terrain" in raw
                                             and sc.get("length_scale") is not None):
        return raw, {}
    out = copy.deepcopy(raw)
    given: dict[str, Any] = {}
    scales = _convert_scales(out, given)
    _terrain_scale(out, scales[units.LENGTH_SCALE])
    _convert_keys(out, todo, scales, given)
    if isinstance(carried, dict):  # a resolved scene's record: kept where it still holds
        _keep_carried(out, carried, given)
        out["scene"].pop("given_units", None)
    if not given and carried is None and out == raw:
        return raw, {}
    return out, given


def resolve(raw: dict, source: str = "") -> Scene:
    """Validate a parsed scene dict and fill its defaults (see the module docstring).

    Raises :class:`SceneError` naming the dotted key, the value and what is allowed for
    anything a run could not do or would do wrongly; builds nothing whose size the scene sets
    before the memory estimate has passed.
    """
    if not isinstance(raw, dict):
        raise SceneError(f"scene={_show(raw)} is invalid: a scene must be a TOML table")
    unknown = sorted((k for k in raw if k not in SCHEMA), key=str)
    if unknown:
        u = key_path(unknown[0])
        raise SceneError(f"{u}={_show(raw[unknown[0]])} is invalid: unknown section "
                         f"[{u}]; allowed sections: {list(SCHEMA)}")
    sc = raw.get("scene")
    if isinstance(sc, dict) and sc.get("given_units") is not None:
        _validate_key("scene.given_units", SCHEMA["scene"]["given_units"], sc["given_units"])
    converted, given = _convert_units(raw)
    token = _SHOWN_AS.set(given)
    try:
        scene = _resolve(converted, source)
    finally:
        _SHOWN_AS.reset(token)
    sc = scene.resolved["scene"]
    for k in ("length_scale", "time_scale"):  # (a bare-number scene resolves as before)
        if sc[k] is None:
            del sc[k]
    del sc["given_units"]
    if given:
        sc["given_units"] = given
    scene.extra["raw"] = copy.deepcopy(raw)  # as given: --set and --steps convert it again
    return scene


def _resolve_plain_sections(raw: dict, source: str) -> dict[str, Any]:
    """The sections that need no particles: scene (with its name and machine checked), rain,
    soil, hydro, coupling, output; and the sections the mode allows checked."""
    res: dict[str, Any] = {}
    sc = res["scene"] = _section(raw, "scene")
    if sc["name"] is None:
        sc["name"] = (Path(source).stem if source else "scene") or "scene"
    _check_machine(sc)
    res["rain"] = _section(raw, "rain")
    _resolve_rain(res["rain"], raw.get("rain", {}), source, raw)
    res["soil"] = _section(raw, "soil")
    if res["soil"]["theta_s"] == math.inf:  # no bound: recorded as none (JSON has no inf)
        res["soil"]["theta_s"] = None
    _check_mode_sections(raw, sc["mode"])
    res["hydro"] = _section(raw, "hydro")
    res["coupling"] = _section(raw, "coupling")
    res["output"] = _section(raw, "output")
    return res


def _particle_kind(raw: dict) -> str:
    """particles.kind, checked (its default where left out)."""
    pk = raw["particles"].get("kind") if isinstance(raw["particles"], dict) else None
    return SCHEMA["particles"]["kind"].default if pk is None else \
        _validate_key("particles.kind", SCHEMA["particles"]["kind"], pk)


def _resolve_dem(raw: dict, kind: str) -> dict[str, Any]:
    """[dem] with the integrator and force of the particle kind where left out."""
    d = _section(raw, "dem", dem_keys())
    if d["integrator"] is None:
        d["integrator"] = DEFAULT_INTEGRATOR[kind]
    if "force" in d and ("force" not in raw["dem"] or raw["dem"]["force"] is None):
        d["force"] = DEFAULT_FORCE[kind]
    return d


def _coupled_hydro_times(h: dict, d: dict, exchange_interval: int, mode: str) -> None:
    """hydro.dt (dem.dt, x coupling.exchange_interval for richards) and hydro.t_end
    (= dem.steps x dem.dt, the run's length: another value is refused) of a coupled run."""
    if h["dt"] is None:  # richards: one stepper step per exchange, sub-steps inside
        h["dt"] = d["dt"] * (exchange_interval if h["method"] == "richards" else 1)
    run_end = d["steps"] * d["dt"]
    if h["t_end"] is None:
        h["t_end"] = run_end
    elif abs(h["t_end"] - run_end) > 1e-9 * max(1.0, run_end):
        raise _fail("hydro.t_end", h["t_end"], f"dem.steps x dem.dt = {run_end!r} or left "
                    f"out in scene.mode={mode!r} (the run lasts dem.steps steps)")


def _coupled_columns(h: dict, given_h: dict, cols: list[int], mode: str) -> None:
    """hydro.columns: one column per particle column (``cols``); another value is refused."""
    if "columns" in given_h and given_h["columns"] is not None and h["columns"] != cols:
        raise _fail("hydro.columns", h["columns"], f"[particles.nx, particles.ny] = {cols} "
                    f"or left out in scene.mode={mode!r} (one column per particle column)")
    h["columns"] = cols


def _resolve_particles(raw: dict, res: dict[str, Any], source: str) -> tuple[str, Any]:
    """The particle sections of a coupled scene: particles, terrain, dem, and the hydrology
    they fix (its steps, its columns); returns (particles.kind, the checked terrain or
    ``None``)."""
    mode, h = res["scene"]["mode"], res["hydro"]
    kind = _particle_kind(raw)
    tin = None  # the checked [terrain] (coupling.terrain.inputs.TerrainInput)
    p = res["particles"] = _section(raw, "particles", particle_keys(kind))
    if "terrain" in raw:
        res["terrain"], tin = _resolve_terrain(raw, p, kind, source)
    d = res["dem"] = _resolve_dem(raw, kind)
    _coupled_hydro_times(h, d, res["coupling"]["exchange_interval"], mode)
    cols = [p["nx"], p["ny"]] if tin is None else [tin.ncol, 1]
    _coupled_columns(h, raw.get("hydro", {}), cols, mode)
    return kind, tin


def _hydro_alone_times(h: dict, rain: dict) -> None:
    """hydro.dt (1e-3) and hydro.t_end (twice the rain's end, else 1) of a hydrology run."""
    if h["dt"] is None:
        h["dt"] = 1e-3
    if h["t_end"] is None:
        end = rain["duration"] if rain["periods"] is None else _rainfall(rain).end
        h["t_end"] = 2.0 * end if math.isfinite(end) else 1.0


def _column_length(res: dict[str, Any], kind: str | None, tin: Any) -> None:
    """hydro.L where left out: the thickest soil of the release area on a terrain, else the
    particle block's height (10 without particles)."""
    h = res["hydro"]
    if h["L"] is None and tin is not None:  # the thickest soil of the release area
        h["L"] = tin.column_length()
    if h["L"] is None:  # (after the memory check: particles.nz is bounded now)
        h["L"] = float(res["particles"]["nz"] * _lattice_spacing(kind, res["particles"])) \
            if res["scene"]["mode"] != "hydro" else 10.0


def _build_dem(scene: Scene, kind: str, seed: Any) -> None:
    """The scene's DEM config, built and checked; [dem] then holds the config's own values
    (after its __post_init__ normalisation)."""
    res, tin = scene.resolved, scene.terrain
    p, d = res["particles"], res["dem"]
    _check_initial(kind, p, seed)
    dem_fields = _dem_config_fields()
    scene.dem_config = _build_dem_config(d, dem_fields, None if tin is None else tin.field)
    # the resolved values are the config's own (after its __post_init__ normalisation)
    for k in dem_fields:
        if k not in _NOT_DEM_KEYS:
            d[k] = _plain(getattr(scene.dem_config, k))
    _check_dem_config(scene.dem_config)
    _check_dem_dt(scene.dem_config, kind, p, d)
    _check_container(scene.dem_config, kind, p, seed)


def _resolve(raw: dict, source: str) -> Scene:
    """:func:`resolve` of a scene whose numbers are in model units."""
    res = _resolve_plain_sections(raw, source)
    sc, mode = res["scene"], res["scene"]["mode"]
    kind = None
    tin = None  # the checked [terrain] (coupling.terrain.inputs.TerrainInput)
    if mode == "hydro" and "terrain" in raw:
        raise SceneError(f"terrain={_show(raw['terrain'])} is invalid: scene.mode='hydro' has no "
                         "particles and no [terrain] (set scene.mode = 'coupled' or "
                         "'first_trigger')")
    tolerance.check_keys(raw, res["hydro"])  # (a tolerance refuses hydro.nz / hydro.dt)
    if mode != "hydro":
        kind, tin = _resolve_particles(raw, res, source)
    else:
        _hydro_alone_times(res["hydro"], res["rain"])
    _check_steps(res, mode)
    _check_memory(res, mode, tin)
    if tin is not None:  # (after the memory check: it walks the lattice's first layers)
        _check_terrain_particles(tin, res["terrain"], kind, res["particles"])
    _column_length(res, kind, tin)

    scene = Scene(resolved=res, source=source, terrain=tin)
    if mode != "hydro":
        _build_dem(scene, kind, sc["seed"])
    scene.extra["raw"] = copy.deepcopy(raw)
    _build_hydro(scene)

    def recheck(trial: dict) -> None:  # the chosen resolution through the same checks
        _check_steps(trial, mode)
        _check_memory(trial, mode, tin)

    tolerance.choose(scene, mode, recheck)
    return scene


@dataclass
class Scene:
    """A validated scene: ``resolved`` (plain dict, every default filled) + typed objects."""

    resolved: dict
    source: str = ""
    problem: Any = None  # hydro.FractalProblem | hydro.FractionalProblem
    noise: Any = None  # hydro.Noise | None
    dem_config: Any = None  # dem.DEMConfig | None
    terrain: Any = None  # coupling.terrain.inputs.TerrainInput | None ([terrain])
    extra: dict = field(default_factory=dict)

    @functools.cached_property
    def sections(self) -> Sections:
        """The resolved scene as typed, frozen sections (``scene.sections.output.
        timeseries_every``), generated from the key table (:mod:`coupling.scene.sections`)."""
        return Sections.of(self.resolved)

    @property
    def mode(self) -> str:
        """``scene.mode``: "coupled", "first_trigger" or "hydro"."""
        return self.resolved["scene"]["mode"]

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
        return int(math.ceil(h["t_end"] / self.hydro_resolution["dt"] - 1e-9))

    @property
    def dt(self) -> float:
        if "dem" in self.resolved:
            return self.resolved["dem"]["dt"]
        return self.hydro_resolution["dt"]

    @property
    def hydro_resolution(self) -> dict[str, Any]:
        """``{"nz", "dt"}`` of the run's hydrology: hydro.nz, hydro.dt, or those chosen by
        hydro.rtol / hydro.atol (:mod:`coupling.scene.tolerance`; then the resolved scene
        records them as None)."""
        chosen = self.extra.get("hydro_resolution")
        if chosen is not None:
            return dict(chosen)
        h = self.resolved["hydro"]
        return {"nz": h["nz"], "dt": h["dt"]}

    @property
    def ncol_xy(self) -> tuple[int, int]:
        """Columns along x and y: the particle grid's nx, ny (or hydro.columns)."""
        if self.terrain is not None:  # one column per release cell
            return self.terrain.ncol, 1
        if "particles" in self.resolved:
            p = self.resolved["particles"]
            return p["nx"], p["ny"]
        c = self.resolved["hydro"]["columns"]
        return int(c[0]), int(c[1])

    def with_overrides(self, overrides: dict[str, Any]) -> Scene:
        """The scene with dotted keys changed (``{"hydro.method": "skfem"}``), validated like
        the file (``rainslide run --set KEY=VALUE``)."""
        return resolve(apply_overrides(self.extra["raw"], overrides), source=self.source)

    def with_steps(self, steps: int) -> Scene:
        """The same scene with another step count (``rainslide run --steps``)."""
        raw = copy.deepcopy(self.extra["raw"])
        if "dem" in raw:
            raw["dem"]["steps"] = int(steps)
        else:
            raw.setdefault("hydro", {})["t_end"] = float(steps) * self.dt
        return resolve(raw, source=self.source)
