"""Cross-key rules: mode and sections, the initial packing, the terrain's particles, the
particle model's configuration, its time step and container.
"""

from __future__ import annotations

from coupling.scene.keys import (
    SCHEMA,
    SceneError,
    _fail,
    _refusal,
    _section,
    _show,
    _validate_key,
    demconfig_class,
)
from coupling.scene.machine import _lattice_spacing
from coupling.terrain.inputs import TerrainKeyError, check_holds_a_particle, load_terrain


def _check_mode_sections(raw: dict, mode: str) -> None:
    if mode == "hydro":
        for sec in ("particles", "dem"):
            if sec in raw:
                raise SceneError(f"{sec}={_show(raw[sec])} is invalid: scene.mode='hydro' is a "
                                 f"hydrology-only run and has no [{sec}] table (remove it, or "
                                 "set scene.mode = 'coupled' or 'first_trigger')")
        return
    for sec in ("particles", "dem"):
        if sec not in raw:
            raise SceneError(f"{sec}=None is invalid: scene.mode={mode!r} needs a [{sec}] "
                             "table (a hydrology-only run is scene.mode = 'hydro')")


def _check_initial(kind: str, p: dict, seed: int) -> None:
    """Let dem.initial validate the [particles] values now (on a 2 x 2 x 2 grid, cheap)."""
    import dem.initial

    kwargs = {k: v for k, v in p.items() if k not in ("kind", "nx", "ny", "nz")
              and v is not None}
    try:
        getattr(dem.initial, kind)(2, 2, 2, seed=seed, **kwargs)
    except (ValueError, TypeError, RuntimeError) as err:
        raise _refusal(err, "particles") from err


def _resolve_terrain(raw: dict, p: dict, kind: str, source: str):
    """``[terrain]`` (coupling.terrain.inputs): the resolved table and the checked grids. The
    particles fill the release area, so particles.nx / ny / nz are not used (resolved as
    none), and the plane's slope and container keys do not apply."""

    given_t = raw["terrain"] if isinstance(raw["terrain"], dict) else {}
    for k, v in given_t.items():  # a bad value is named before a missing terrain.file
        if k in SCHEMA["terrain"] and v is not None:
            _validate_key(f"terrain.{k}", SCHEMA["terrain"][k], v)
    t = _section(raw, "terrain")
    if kind != "simulation1":
        raise _fail("particles.kind", kind, "'simulation1' with [terrain] "
                    "(dem.initial.on_terrain places particles of one radius, particles.radius)")
    given_p = raw["particles"] if isinstance(raw["particles"], dict) else {}
    for k in ("nx", "ny", "nz"):
        if given_p.get(k) is not None:
            raise _fail(f"particles.{k}", given_p[k], "left out with [terrain] (the particles "
                        "fill the soil layer of the release area, terrain.release and "
                        "terrain.thickness)")
        p[k] = None
    given_d = raw["dem"] if isinstance(raw["dem"], dict) else {}
    for k in ("slope_deg", "container_length", "container_width"):
        if given_d.get(k) is not None:
            raise _fail(f"dem.{k}", given_d[k], "left out with [terrain] (the terrain's local "
                        "slope replaces dem.slope_deg; its extent and NODATA cells bound the "
                        "domain)")
    try:
        tin = load_terrain(t, source, _lattice_spacing(kind, p))
    except TerrainKeyError as err:
        raise _fail(err.key, err.value, err.allowed) from None
    radius = p.get("radius") if p.get("radius") is not None else 0.5
    if getattr(tin.field, "has_walls", False) and radius > tin.field.cellsize:
        raise _fail("terrain.scale", t["scale"], f"at most {tin.grid.cellsize / radius:g} (the "
                    f"terrain's cellsize {tin.grid.cellsize:g} m / particles.radius "
                    f"{radius:g}) with NODATA walls: a wall is felt from the 8 neighbour cells "
                    "only, so a particle's radius must not exceed a cell")
    return t, tin


def _check_terrain_particles(tin, t: dict, kind: str, p: dict) -> None:
    """The release area holds at least one particle (refused naming terrain.thickness)."""

    radius = p.get("radius") if p.get("radius") is not None else 0.5
    try:
        check_holds_a_particle(tin, t, _lattice_spacing(kind, p), radius)
    except TerrainKeyError as err:
        raise _fail(err.key, err.value, err.allowed) from None


def _build_dem_config(d: dict, dem_fields: dict, terrain=None):
    kwargs = {k: (tuple(v) if isinstance(dem_fields[k], tuple) and isinstance(v, list) else v)
              for k, v in d.items() if k in dem_fields}
    if terrain is not None:
        kwargs["terrain"] = terrain
    try:
        return demconfig_class()(**kwargs)
    except (ValueError, TypeError) as err:
        raise _refusal(err, "dem") from err


def _check_dem_config(cfg) -> None:
    """Cross-key ranges of [dem]: interaction range and skin relative to the diameter."""
    D = cfg.diameter
    if not cfg.interaction_range <= 4.0 * D:
        raise _fail("dem.interaction_range", cfg.interaction_range,
                    f"in [dem.diameter, 4 dem.diameter] = [{D:g}, {4 * D:g}] (the neighbour "
                    "grid's cell is the interaction range plus the skin)")
    if not cfg.skin <= D:
        raise _fail("dem.skin", cfg.skin, f"in (0, dem.diameter] = (0, {D:g}] (a larger skin "
                    "only lengthens the neighbour lists)")


def _check_dem_dt(cfg, kind: str, p: dict, d: dict) -> None:
    """dem.dt at most the explicit stability bound of dem.stability."""
    from dem import stability

    params = {k: v for k, v in p.items() if v is not None}
    bound = stability.max_stable_dt(cfg, stability.lightest_mass(kind, params),
                                    stability.smallest_contact(cfg, kind, params),
                                    integrator=d["integrator"])
    if d["dt"] > bound.dt_max:
        raise _fail("dem.dt", d["dt"], f"<= {bound.dt_max:.6g} for this scene: "
                    f"{bound.describe()}")


def _check_container(cfg, kind: str, p: dict, seed: int) -> None:
    """A given container_length / container_width must hold every initial particle."""
    if cfg.container_length is None and cfg.container_width is None:
        return
    import dem.initial

    kwargs = {k: v for k, v in p.items() if k not in ("kind", "nx", "ny", "nz")
              and v is not None}
    try:
        pos, radii, _ = getattr(dem.initial, kind)(p["nx"], p["ny"], p["nz"], seed=seed,
                                                   **kwargs)
    except (ValueError, TypeError, RuntimeError) as err:
        raise _refusal(err, "particles") from err
    for key, axis, side in (("container_length", 0, "beyond the front x = L_x"),
                            ("container_width", 1, "outside the side walls")):
        v = getattr(cfg, key)
        if v is None:
            continue
        need = float((pos[:, axis] + radii).max())
        if v < need:
            outside = int(((pos[:, axis] + radii) > v).sum())
            raise _fail(f"dem.{key}", v, f">= {need:.6g}, the particle block's max("
                        f"{'xy'[axis]} + R) from [particles] ({outside} of {len(radii)} "
                        f"particles would start {side})")
