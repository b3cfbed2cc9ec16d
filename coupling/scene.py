"""Scenes: one TOML file that describes a run, validated on load.

A scene has the sections ``[scene]``, ``[rain]``, ``[soil]``, ``[hydro]``, ``[particles]``,
``[dem]``, ``[coupling]`` and ``[output]``. :func:`load_scene` reads a file (or the name of a
packaged scene such as ``"simulation1"``), rejects unknown keys and bad values with a
:class:`SceneError` (a ``ValueError``) naming the dotted key, the value and what is allowed,
fills every default and returns a :class:`Scene`: the *resolved scene* (a plain dict that goes
into ``summary.json``) plus the typed objects a run needs (the hydro problem of eq. (2) or
eq. (1), the noise, the ``dem.DEMConfig``).

A scene says what it is with the required key ``scene.mode``:

- ``"hydro"``: a hydrology-only run (no ``[particles]`` / ``[dem]``);
- ``"first_trigger"``: the triggering time of the resting configuration, hydrology advanced
  and the Mohr-Coulomb check of eq. (9) evaluated, particles never moved;
- ``"coupled"``: a full coupled run.

Everything a run cannot do is refused here, before it starts: every number has a finite
documented range (:func:`key_reference`, ``docs/scenes.md``), the step counts fit the
9-digit checkpoint names (:data:`STEP_LIMIT`), the estimated memory fits the machine's
available memory, ``scene.threads`` fits the usable cores, ``scene.arch`` names an
architecture whose driver is present, the DEM step is below the explicit stability bound of
:mod:`dem.stability`, an explicit hydrology corrector is within its stability limit and the
particles lie inside the container.

A number that a class checks itself (the problem classes of :mod:`hydro.problems`,
``dem.DEMConfig``, the ``dem.initial`` builders) is checked by that class, from its range
table (``RANGES``), when the key is read; the scene adds only its own limits (finite upper
bounds) and the key reference states the two together. The class refuses with a typed
``ParameterError`` (``owner``, ``name``, ``value``, ``allowed``), which
:func:`parameter_keys` maps to the dotted key: no message text is parsed.
"""

from __future__ import annotations

import contextvars
import copy
import dataclasses
import functools
import inspect
import logging
import math
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

import hydro
import hydro.rain

from . import units
from .terrain_input import LAYERS_MAX

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

log = logging.getLogger(__name__)

MODES = ("coupled", "first_trigger", "hydro")
STEP_LIMIT = 999_999_999
"""Most steps of a run (DEM steps, or hydrology steps): checkpoint names have 9 digits."""
MAX_SCENE_BYTES = 1 << 20
"""Largest scene file accepted (a scene is a few kB; this keeps parsing well under 1 s)."""
PARTICLE_BYTES = 1024
"""Memory per particle used by the estimate (``dem.Simulation.memory_bytes`` is ~0.6 kB at
48 neighbours; the initial-state builder and the run's NumPy copies add the rest)."""


RAIN_MAX = 1e3
"""Largest rain rate / intensity of a scene (rain.a, rain.periods)."""
RAIN_PERIODS_MAX = 100_000
"""Most periods of a rainfall series (rain.periods, rows of rain.file)."""


class SceneError(ValueError):
    """An invalid scene: the message names the dotted key, the value and what is allowed."""


# ------------------------------------------------------------------------------------------
# a tiny schema language
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Key:
    """One scene key: its TOML type, default, an optional check with its description, and
    its meaning (``doc``) for the key reference.

    ``owner`` = (class, parameter) names the class that checks the value's range (its
    ``RANGES`` table, see :func:`_owned`); ``check`` then holds only the scene's own limits.

    ``required`` keys have no default; ``default_doc`` describes a default that is derived
    from other keys (then ``default`` is ``None``).
    """

    kind: str  # "int" | "float" | "str" | "bool" | "list" | "any"
    default: Any = None
    check: Any = None  # callable(value) -> bool
    allowed: str = ""
    choices: tuple = ()
    item: str | None = None  # element kind of a "list"
    doc: str = ""
    required: bool = False
    default_doc: str = ""
    owner: tuple[str, str] | None = None  # (class, parameter) that checks the value's range
    dim: Any = None  # coupling.units.Dim: the physical dimension in the model (numbers)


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


def _show(v: Any, limit: int = 120) -> str:
    """``repr(v)``, safe for any value (huge integers, long strings, deep nesting)."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**60:
        return f"<an integer of {len(str(abs(v))) if abs(v) < 10**4000 else 'over 4000'} digits>"
    try:
        text = repr(v)
    except (ValueError, RecursionError):
        text = f"<{type(v).__name__}>"
    return text if len(text) <= limit else text[:limit - 5] + " ...>"


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def key_path(*parts: object) -> str:
    """The dotted key of ``parts`` as TOML writes it: bare names, others quoted
    (``coupling."n z"``, ``""``)."""
    out = []
    for p in parts:
        p = str(p)
        out.append(p if _BARE.match(p) else '"' + p.encode("unicode_escape").decode("ascii")
                   .replace('"', '\\"') + '"')
    return ".".join(out)


def _fail(path: str, value: Any, allowed: str) -> SceneError:
    shown = (_SHOWN_AS.get() or {}).get(path)  # a unit string converted to this number
    text = _show(value) if shown is None or isinstance(value, str) else \
        f"{_show(value)} (given as {_show(shown)})"
    return SceneError(f"{path}={text} is invalid: {path} must be {allowed}")


def _fmt(x: float) -> str:
    """A bound as written in the key reference: 0, 90, 1e6, 0.95, 2**32 - 1 ..."""
    if isinstance(x, int) and not isinstance(x, bool):
        return "2**32 - 1" if x == 2**32 - 1 else str(x)
    if x == int(x) and abs(x) < 1e5:
        return str(int(x))
    return f"{x:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def _num(kind: str, default: Any, lo: float, hi: float | None, doc: str, *,
         lo_open: bool = False, hi_open: bool = False, inf: bool = False, note: str = "",
         default_doc: str = "", dim: Any = None) -> Key:
    """A number key with the range lo..hi (``hi=None``: bounded by the machine checks) and
    its physical dimension ``dim`` (:mod:`coupling.units`; integers: a count)."""
    word = "an integer" if kind == "int" else "a number"
    if hi is None:
        allowed = f"{word} {'>' if lo_open else '>='} {_fmt(lo)}"
    else:
        allowed = (f"{word} in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}"
                   f"{')' if hi_open else ']'}")
    if inf:
        allowed += " or inf"
    if note:
        allowed += f" ({note})"

    def check(v: Any) -> bool:
        if inf and v == math.inf:
            return True
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = hi is None or (v < hi if hi_open else v <= hi)
        return bool(ok_lo and ok_hi)

    if dim is None:
        if kind != "int":
            raise AssertionError(f"a number key needs its dimension: {doc[:40]!r}")
        dim = units.COUNT
    return Key(kind, default, check, allowed, doc=doc, default_doc=default_doc, dim=dim)


def _owned(kind: str, default: Any, owner: tuple[str, str], doc: str, lo: float | None = None,
           hi: float | None = None, *, inf: bool = False, note: str = "",
           default_doc: str = "", dim: Any = None) -> Key:
    """A number key whose range the class ``owner = (class, parameter)`` checks (its
    ``RANGES`` entry), narrowed by the scene's own limits ``lo`` / ``hi`` (closed; ``None``:
    the class's end; an infinite end becomes the generic bound) so that every documented range
    is finite. The key reference states the narrowed range; the schema checks only the scene's
    limits, the class checks the rest when the key is read (:func:`_validate_key`)."""
    r = _class_range(owner)
    d_lo, d_lo_open = (r.lo, r.lo_open) if lo is None or lo < r.lo or (
        lo == r.lo and r.lo_open) else (lo, False)
    d_hi, d_hi_open = (r.hi, r.hi_open) if hi is None or hi > r.hi or (
        hi == r.hi and r.hi_open) else (hi, False)
    if math.isinf(d_hi):
        d_hi, d_hi_open = _GENERIC_BOUND, False
    key = _num(kind, default, d_lo, d_hi, doc, lo_open=d_lo_open, hi_open=d_hi_open, inf=inf,
               note=note, default_doc=default_doc, dim=dim)
    scene_lo = d_lo if (d_lo, d_lo_open) != (r.lo, r.lo_open) else None
    scene_hi = d_hi if (d_hi, d_hi_open) != (r.hi, r.hi_open) else None

    def check(v: Any) -> bool:  # the scene's own limits (the class checks its range)
        if inf and v == math.inf:
            return True
        return bool((scene_lo is None or v >= scene_lo) and (scene_hi is None or v <= scene_hi))

    has_limit = scene_lo is not None or scene_hi is not None
    return dataclasses.replace(key, check=check if has_limit else None, owner=owner)


def _class_range(owner: tuple[str, str]):
    """The ``Range`` of parameter ``owner[1]`` in the table of class ``owner[0]``:
    ``hydro.<Class>.RANGES``, ``dem.config.RANGES`` (DEMConfig), ``dem.initial.RANGES``
    (simulation1 / simulation2)."""
    cls, name = owner
    if cls == "DEMConfig":
        from dem.config import RANGES
    elif cls in _BUILDERS:
        from dem.initial import RANGES
    else:
        RANGES = hydro.problems.OWNERS[cls].RANGES
    return RANGES[name]


def _class_check(owner: tuple[str, str], v: Any) -> None:
    """Check ``v`` as class ``owner[0]`` checks its parameter ``owner[1]`` (raises its
    ParameterError)."""
    cls, name = owner
    if cls == "DEMConfig":
        from dem.config import check_field

        check_field(name, v)
    elif cls in _BUILDERS:
        from dem.initial import check_parameter

        check_parameter(cls, name, v)
    else:
        hydro.problems.check_parameter(cls, name, v)


_BUILDERS = ("simulation1", "simulation2")  # the dem.initial builders (particles.kind)
_GENERIC_BOUND = 1e12  # for a DEMConfig / dem.initial parameter this module does not know yet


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
    if spec.kind == "float" and isinstance(v, float) and math.isnan(v):
        raise _fail(path, v, spec.allowed or "a number")
    if spec.owner is not None:  # the class's own check; the refusal says the documented range
        try:
            _class_check(spec.owner, v)
        except ValueError as err:
            raise _refusal(err, path.split(".")[0], spec.allowed, default_key=path) from None
    # the range is checked on the value as given (exact for integers of any size), so the
    # float conversion below cannot overflow
    if spec.check is not None and not spec.check(v):
        raise _fail(path, v, spec.allowed)
    if spec.kind == "float":
        v = float(v)
    return v


def _interval(r) -> str:
    """A class's ``Range`` as the key reference writes it: ``(1, 2]``."""
    def end(x: float) -> str:
        return ("-" if x < 0 else "") + "inf" if math.isinf(x) else _fmt(x)

    return f"{'(' if r.lo_open else '['}{end(r.lo)}, {end(r.hi)}{')' if r.hi_open else ']'}"


def _int_ge(n):
    return lambda v: v >= n


_MEM = "bounded by the memory check"
_RAIN_DIM = units.Dim("1 / time with rain.surface = 'value' (water content per time unit), "
                      "length / time with rain.surface = 'flux' or hydro.method = 'richards' "
                      "(a water depth per time unit)")
"""rain.a and the intensities of rain.periods (the dimension depends on the scene:
:func:`_scene_dims`)."""

SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "mode": Key("str", None, choices=MODES, required=True,
                    doc="what the scene runs: 'coupled' (hydrology + moving particles), "
                        "'first_trigger' (hydrology + the Mohr-Coulomb check of eq. 9 on the "
                        "resting particles, stops at the first trigger) or 'hydro' "
                        "(hydrology only, no [particles] / [dem])"),
        "name": Key("str", None, lambda v: 0 < len(v) <= 200, "a string of 1 to 200 characters",
                    doc="name of the run", default_doc="the file name without .toml"),
        "seed": _num("int", 0, 0, 2**32 - 1, "seed of every random draw (initial state, "
                     "parameter variations, noise, k(x, y))",
                     dim=units.model_only("none (an integer seed)")),
        "arch": Key("str", "cpu", choices=("cpu", "cuda", "vulkan", "gpu"),
                    allowed="an architecture available here",
                    doc="Taichi backend of the particles; 'cuda' needs a loadable libcuda and a "
                        "/dev/nvidia* device, 'vulkan' a loadable libvulkan and a GPU device "
                        "node, 'gpu' either (refused on a machine without)"),
        "threads": Key("int", 0, _int_ge(0), "an integer in [0, the usable cores]",
                       dim=units.COUNT,
                       doc="size of the CPU thread pool, 0: one per usable core; at most the "
                           "usable cores (CPU affinity and cgroup quota): the threads path's "
                           "workers spin-wait for each other, so more threads than cores only "
                           "slow it down"),
        "length_scale": _num("float", None, 0.0, 1e12, "metres per model length unit (the "
                             "paper's model: per particle diameter, D = 1): a value given with "
                             "a unit that has a length ('1.5 m', '2.8e-6 m/s') is converted "
                             "with it; a number is metres, a string a length ('0.01 m'). "
                             "docs/model.md, Physical units", lo_open=True,
                             default_doc="none (values with a length unit are refused)",
                             dim=units.Dim("metres per model length unit")),
        "time_scale": _num("float", None, 0.0, 1e12, "seconds per model time unit: a value "
                           "given with a unit that has a time ('6 h', '20 mm/h') is converted "
                           "with it; a number is seconds, a string a time ('1 s')",
                           lo_open=True,
                           default_doc="none (values with a time unit are refused)",
                           dim=units.Dim("seconds per model time unit")),
        "given_units": Key("any", None, lambda v: isinstance(v, dict) and all(
            isinstance(k, str) and re.fullmatch(r"[a-z_]+\.[A-Za-z0-9_]+", k)
            and isinstance(x, (str, list)) for k, x in v.items()),
                           "a table of dotted keys (SECTION.KEY) and the values as written "
                           "(strings, or rain.periods' array)",
                           doc="recorded by the loader: the values the scene gave with units, "
                               "as written (dotted key -> text); the resolved scene holds "
                               "their model-unit numbers (an entry whose text no longer "
                               "converts to its key's number is dropped)",
                           default_doc="none (only where a value has a unit)"),
    },
    "rain": {
        "a": _owned("float", 1.0, ("FractalProblem", "a"), "rain rate: the surface water "
                    "content grows as theta(0, t) = a t while it rains (eq. 3); the shorthand "
                    "for one period (not with rain.periods / rain.file)", hi=RAIN_MAX,
                    dim=_RAIN_DIM,
                    default_doc="1.0 (none with rain.periods / rain.file)"),
        "duration": _owned("float", 1.0, ("FractalProblem", "rain_duration"), "rain duration; "
                           "afterwards the surface is a no-flux boundary (not with "
                           "rain.periods / rain.file)", 1e-9, 1e9, inf=True, dim=units.TIME,
                           default_doc="1.0 (none with rain.periods / rain.file)"),
        "periods": Key("list", None, item="list",
                       allowed=f"an array of 1 to {RAIN_PERIODS_MAX} [start, intensity] pairs: "
                               "starts from 0, strictly increasing, in [0, 1e9]; intensities "
                               f"in [0, {_fmt(RAIN_MAX)}]",
                       doc="a rainfall series of piecewise-constant periods (as TRIGRS's): "
                           "[[0.0, i0], [t1, i1], ...], each intensity (water content per "
                           "model time unit) from its start (model time units) to the next; "
                           "the surface value is the cumulative rain R(t) (eq. 3 read as "
                           "R(t) = a t), capped at soil.theta_s - soil.theta_r; the rain ends "
                           "at the start of a last zero-intensity period (then no-flux). "
                           "The resolved scene records the periods used. unit: starts time, "
                           "intensities as rain.a (either may be a string with a unit, "
                           "['6 h', '20 mm/h'])"),
        "file": Key("str", None, lambda v: 0 < len(v) <= 4096, "a path of 1 to 4096 characters",
                    doc="a rainfall series from a CSV file (path relative to the scene file; "
                        "a regular file of at most 64 MiB): a header row naming the columns "
                        "rain.time_column (period start, model time units) and "
                        "rain.intensity_column (water content per model time unit), one row "
                        "per period; read into rain.periods (the resolved scene holds the "
                        "periods, not the file). A header name may carry the column's unit "
                        "in brackets, 'time [h]', 'intensity [mm/h]' (converted as a scene "
                        "value with a unit; scene.given_units records the file and columns)"),
        "time_column": Key("str", "time", lambda v: 0 < len(v) <= 200,
                           "a string of 1 to 200 characters",
                           doc="the CSV column of the period starts (rain.file)"),
        "intensity_column": Key("str", "intensity", lambda v: 0 < len(v) <= 200,
                                "a string of 1 to 200 characters",
                                doc="the CSV column of the intensities (rain.file)"),
        "surface": Key("str", "value", choices=("value", "flux"),
                       doc="surface condition while it rains: 'value' (the paper's theta(0, t) "
                           "= R(t) capped at saturation) or 'flux' (the intensity enters as the "
                           "flux through the surface, a water depth per model time unit, in "
                           "the model's time t*: dR/dt*; where the surface would pass "
                           "soil.theta_s - soil.theta_r it is held there (ponding) and the "
                           "excess runs off; hydro.method 'abm' or 'caputo-abm'; richards "
                           "columns always take the rain as a flux)"),
    },
    "soil": {
        "theta_r": _owned("float", 0.0, ("Soil", "theta_r"), "residual water content theta_r; "
                          "the column's theta is the water content above it (theta(z, 0) = 0), "
                          "so theta <= theta_s - theta_r", dim=units.DIMENSIONLESS),
        "theta_s": _owned("float", None, ("Soil", "theta_s"), "saturated water content "
                          "theta_s > theta_r: the surface (rain) and bottom values are capped at "
                          "theta_s - theta_r and the noise never drives theta out of "
                          "[0, theta_s - theta_r]; none or inf: no bound (the paper's model)",
                          inf=True, default_doc="none (no bound; hydro.method = 'richards' "
                          "needs it)", dim=units.DIMENSIONLESS),
        # the soil model of hydro.method = "richards" (hydro.richards_problem)
        "model": Key("str", "van_genuchten", choices=("van_genuchten", "gardner"),
                     doc="soil model of hydro.method = 'richards' (not used by the others): "
                         "'van_genuchten' (van Genuchten-Mualem theta(h), K(h) from soil.alpha, "
                         "soil.n, soil.l, soil.K_s) or 'gardner' (K = K_s exp(soil.alpha h), "
                         "theta linear in K); theta_r, theta_s are soil.theta_r, soil.theta_s"),
        "alpha": _num("float", None, 0.0, 1e6, "the soil model's alpha, 1 / length (van "
                      "Genuchten's inverse air-entry head, Gardner's exponent); lengths are the "
                      "model's (particle diameters, as hydro.L)", lo_open=True,
                      dim=units.PER_LENGTH,
                      default_doc="none (required with hydro.method = 'richards')"),
        "n": _num("float", None, 1.0, 100.0, "van Genuchten's n (m = 1 - 1/n)", lo_open=True,
                  dim=units.DIMENSIONLESS,
                  default_doc="none (required with soil.model = 'van_genuchten')"),
        "l": _num("float", 0.5, -100.0, 100.0, "Mualem's pore-connectivity exponent of the van "
                  "Genuchten conductivity", dim=units.DIMENSIONLESS),
        "K_s": _num("float", None, 0.0, 1e6, "saturated hydraulic conductivity, length per model "
                    "time unit (the rain intensities of a richards column are surface fluxes in "
                    "the same units)", lo_open=True, dim=units.VELOCITY,
                    default_doc="none (required with hydro.method = 'richards')"),
        "h0": _num("float", None, -1e9, 1e6, "initial pressure head of a richards column "
                   "(uniform; negative: unsaturated), in length units",
                   note="and < 0 with hydro.bottom = 'free'", dim=units.LENGTH,
                   default_doc="none (required with hydro.method = 'richards')"),
        "ponding_depth": _num("float", 0.0, 0.0, 1e6, "surface head of a ponded richards column "
                              "(where the soil cannot take the rain; the excess runs off)",
                              dim=units.LENGTH),
    },
    "hydro": {
        "equation": Key("str", "fractal", choices=("fractal", "fractional"),
                        doc="'fractal': eq. (2) (Hausdorff derivatives); 'fractional': eq. (1) "
                            "(Caputo in time, Riesz in space)"),
        "method": Key("str", None, choices=tuple(hydro.METHODS),
                      doc="hydrology backend, any of hydro.methods(problem): 'abm', 'fipy', "
                          "'skfem', 'skfem-p2', 'analytic' for eq. (2) (analytic: constant D, "
                          "no noise); 'caputo-abm' for eq. (1); 'richards' solves the classical "
                          "Richards equation of the [soil] model instead (hydro.equation, "
                          "hydro.alpha, hydro.beta, hydro.D, hydro.D0, hydro.gamma, hydro.d, "
                          "hydro.d_rate are then not used; the particles get the water content "
                          "above soil.theta_r; model time and length units, docs/model.md)",
                      default_doc="'abm' (fractal), 'caputo-abm' (fractional)"),
        "alpha": _owned("float", 1.0, ("FractalProblem", "alpha"), "time order alpha",
                        dim=units.DIMENSIONLESS),
        "beta": _owned("float", 2.0, ("FractalProblem", "beta"), "space order beta (z* = "
                       "z^(beta/2))", 0.1, 4.0, note="fractional: in "
                       + _interval(hydro.FractionalProblem.RANGES["beta"]),
                       dim=units.DIMENSIONLESS),
        "D": _owned("float", None, ("FractalProblem", "D"), "constant diffusivity D", hi=1e6,
                    dim=units.Dim("length^beta / time^alpha (z* = z^(beta/2), t* = t^alpha)"),
                    default_doc="100 unless hydro.D0 / hydro.gamma are given"),
        "D0": _owned("float", None, ("PowerLaw", "D0"), "D(z) = D0 z^-gamma (give with "
                     "hydro.gamma, not with hydro.D)", hi=1e6, default_doc="none",
                     dim=units.Dim("length^(beta + gamma) / time^alpha")),
        "gamma": _owned("float", None, ("PowerLaw", "gamma"), "exponent of D(z) = D0 z^-gamma",
                        default_doc="none", dim=units.DIMENSIONLESS),
        "d": _owned("float", 0.0, ("FractalProblem", "d"), "bottom water content theta(L, t) = "
                    "d + d_rate t", hi=1e3, dim=units.DIMENSIONLESS),
        "d_rate": _owned("float", 0.0, ("FractalProblem", "d_rate"), "growth rate of the "
                         "bottom water content", hi=1e3, dim=units.PER_TIME),
        "L": _owned("float", None, ("FractalProblem", "L"), "column length (depth of the soil "
                    "column)", 1e-3, 1e6, dim=units.LENGTH,
                    default_doc="the deposit's thickness particles.nz x lattice spacing "
                                "(coupled / first_trigger), 10 (hydro)"),
        "nz": _num("int", 50, 2, None, "cells of each column", note=_MEM),
        "dt": _num("float", None, 1e-12, 1e6, "step of the hydrology in t* = t^alpha",
                   dim=units.Dim("time^alpha (t* = t^alpha; time with hydro.alpha = 1)"),
                   note=f"and at most {STEP_LIMIT} steps; 'pece' / 'iterate': within the "
                        "corrector's stability limit",
                   default_doc="dem.dt (coupled / first_trigger; richards: "
                               "coupling.exchange_interval x dem.dt, its own sub-steps adapt "
                               "inside), 1e-3 (hydro)"),
        "noise": _owned("float", 0.0, ("Noise", "amplitude"), "amplitude of the stochastic "
                        "forcing delta(z, t) of eq. (2), one independent field per column",
                        hi=100.0, dim=units.Dim("1 / time^alpha (water content per t*)")),
        "noise_modes": _owned("int", 8, ("Noise", "modes"), "sine modes of the noise",
                              hi=10_000),
        "noise_frequency": _owned("float", 1.0, ("Noise", "frequency"), "largest temporal "
                                  "frequency of the noise", hi=1e6, dim=units.PER_TIME),
        "k_sigma": _num("float", 0.0, 0.0, 10.0, "spread of k(x, y) = max(0, 1 + k_sigma N(0, 1)) "
                        "of eq. (8)", dim=units.DIMENSIONLESS),
        "corrector": Key("str", "solve", choices=("solve", "pece", "iterate"),
                         doc="corrector of the abm scheme: 'solve' (implicit, unconditionally "
                             "stable), 'pece' / 'iterate' (explicit, step-limited); "
                             "'solve' only for hydro.equation='fractional'"),
        "t_end": _num("float", None, 1e-12, 1e9, "end time of a hydrology-only run", dim=units.TIME,
                      note=f"and at most {STEP_LIMIT} steps of hydro.dt",
                      default_doc="dem.steps x dem.dt (coupled / first_trigger; any other "
                                  "value is refused), 2 x rain.duration or 1 (hydro)"),
        "columns": Key("list", [1, 1], lambda v: len(v) == 2 and min(v) >= 1,
                       "[nx, ny] with integers >= 1", item="int",
                       doc="columns along x and y of a hydrology-only run (coupled scenes use "
                           "particles.nx, particles.ny)",
                       default_doc="[1, 1] (hydro), [particles.nx, particles.ny] (coupled / "
                                   "first_trigger; any other value is refused)"),
        # the bottom and the solver of hydro.method = "richards" (hydro.richards)
        "bottom": Key("str", "free", choices=("free", "head"),
                      doc="bottom of a richards column: 'free' drainage (unit gradient, q = "
                          "K(h)) or a fixed 'head' hydro.bottom_head (the others use hydro.d)"),
        "bottom_head": _num("float", 0.0, -1e6, 1e6, "the pressure head at the bottom with "
                            "hydro.bottom = 'head' (0: a water table there)",
                            dim=units.LENGTH),
        "iteration": Key("str", "newton", choices=("newton", "picard"),
                         doc="richards: the nonlinear iteration of each sub-step (Newton, or "
                             "Celia's modified Picard)"),
        "max_iter": _num("int", 25, 1, 1000, "richards: iterations of a sub-step before it is "
                         "cut to a quarter"),
        "dt_min": _num("float", None, 1e-300, 1e6, "richards: the smallest sub-step; a sub-step "
                       "that does not converge there stops the run (status 'failed')",
                       lo_open=True, note="and at most hydro.dt", dim=units.TIME,
                       default_doc="1e-9 x hydro.dt"),
    },
    "particles": {
        "kind": Key("str", "simulation1", choices=("simulation1", "simulation2"),
                    doc="initial state: dem.initial.simulation1 (equal radii, Sec. 3.1) or "
                        "simulation2 (random radii, Sec. 3.2)"),
        "nx": _num("int", 30, 1, None, "particles along x (down-slope)", note=_MEM),
        "ny": _num("int", 10, 1, None, "particles along y (across)", note=_MEM),
        "nz": _num("int", 10, 1, None, "layers of particles (normal to the slope)", note=_MEM),
    },
    "terrain": {
        "file": Key("str", None, lambda v: 0 < len(v) <= 4096, "a path of 1 to 4096 characters",
                    required=True,
                    doc="the terrain: an ESRI ASCII grid (.asc: ncols, nrows, xllcorner or "
                        "xllcenter, yllcorner or yllcenter, cellsize, NODATA_value; as TRIGRS "
                        "reads) or a GeoTIFF (.tif, .tiff: band 1, north-up, square cells; "
                        "needs the geotiff extra, rasterio), heights in metres within "
                        "+-1e5, path relative to the scene file; a regular file of at most "
                        "1 GiB; a grid that declares no NODATA_value must hold no NODATA "
                        "sentinel (-9999, -32768, -3.4e38, ... <= -1e30). With "
                        "[terrain] the base is this surface in a global frame with vertical "
                        "gravity (dem.slope_deg is not used), the particles fill the soil layer "
                        "of the release area (dem.initial.on_terrain: particles.nx, ny, nz are "
                        "not used) and the hydrology has one column per release cell"),
        "thickness": Key("any", 1.0, lambda v: (isinstance(v, str) and 0 < len(v) <= 4096) or (
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1e6),
            "a number in (0, 1e6] (metres) or the path of a thickness grid (.asc on the "
            f"terrain's grid); at most {LAYERS_MAX} particle layers (of terrain.scale x the "
            "lattice spacing metres each) and thick enough for the release area to hold a particle",
            doc="vertical thickness of the soil layer above the bedrock (metres): one number, "
                "or a grid on the terrain's grid (finite and > 0 on every release cell); the "
                "particles fill z_b .. z_b + thickness; a particle's depth (eqs. 2, 8) is "
                "measured along the local normal below the top of its grain column, hydro.L "
                "defaults to the thickest layer measured along the normal"),
        "release": Key("str", None, lambda v: 0 < len(v) <= 4096, "a path of 1 to 4096 "
                       "characters",
                       doc="release mask (.asc on the terrain's grid): a nonzero value marks a "
                           "release cell, where particles are placed; it must hold one on a "
                           "data cell", default_doc="none (every data cell of the terrain)"),
        "scale": _num("float", 1.0, 1e-6, 1e6, "metres per model unit (the grids are in "
                      "metres; the model's unit is the particle diameter D = 1); with "
                      "scene.length_scale: that value (another one is refused)",
                      dim=units.Dim("metres per model length unit")),
        "nodata": Key("str", "wall", choices=("wall", "hole"),
                      doc="a NODATA cell of the terrain is a vertical 'wall' (particles bounce "
                          "off its edge with dem.wall_stiffness) or a 'hole' (a particle over "
                          "it leaves the domain); particles that leave the grid's extent leave "
                          "the domain too (no longer integrated; summary.json left_domain)"),
    },
    "dem": {
        "integrator": Key("str", None, choices=("euler", "heun", "verlet"),
                          doc="'euler' (eq. 14), 'heun' (eq. 15) or velocity 'verlet'",
                          default_doc="euler for simulation1, heun for simulation2"),
        "dt": _num("float", 1e-3, 1e-12, 1.0, "time step of the particles", dim=units.TIME,
                   note="and at most the stability bound of dem.stability"),
        "steps": _num("int", 1000, 1, STEP_LIMIT, "steps of the run (checkpoint names have 9 "
                      "digits)"),
        "max_kinetic_energy": _num("float", 1e3, 0.0, 1e12, "the run stops as diverged when "
                                   "the mean kinetic energy exceeds this", lo_open=True,
                                   dim=units.model_only("energy (model: mass length^2 / time^2)")),
    },
    "coupling": {
        "exchange_interval": _num("int", 10, 1, STEP_LIMIT, "DEM steps between two exchanges "
                                  "of water content (eq. 8)"),
    },
    "output": {
        "timeseries_every": _num("int", 10, 1, STEP_LIMIT, "DEM steps between two rows of "
                                 "timeseries.csv"),
        "snapshot_interval": _num("int", 1000, 0, STEP_LIMIT, "DEM steps between two particle "
                                  "snapshots (0: none)"),
        "checkpoint_interval": _num("int", 10000, 0, STEP_LIMIT, "steps between two "
                                    "checkpoints (0: only at the end)"),
        "keep_checkpoints": _num("int", 3, 1, 1000, "checkpoints kept on disk"),
        "columns_every": _num("int", 100, 0, STEP_LIMIT, "steps between two frames of the "
                              "column record columns.npz (0: none)"),
        "write": Key("list", ["timeseries", "triggers", "snapshots", "columns"],
                     choices=("timeseries", "triggers", "snapshots", "columns"), item="str",
                     doc="outputs to write"),
    },
}

DEFAULT_INTEGRATOR = {"simulation1": "euler", "simulation2": "heun"}
DEFAULT_FORCE = {"simulation1": "eq10", "simulation2": "eq11"}

# The dem.initial.<kind> keyword parameters: name -> (doc, scene lo, scene hi). Their ranges
# are dem.initial.RANGES (checked by the builders); lo / hi (None: the builder's end) narrow
# them to a finite documented range. r_max has no range of its own there (>= r_min).
_INITIAL_SPECS: dict[str, tuple[str, float | None, float | None]] = {
    "spacing": ("lattice spacing of the initial grid (>= min_fraction x the contact distance)",
                1e-3, 100.0),
    "m0": ("mean particle mass (simulation1)", None, 1e3),
    "radius": ("particle radius (simulation1)", 1e-3, 10.0),
    "jitter": ("position jitter, a fraction of the spacing (normal, 95 % within it)", None,
               None),
    "mass_range": ("mass variation, a fraction of m0 (normal, 95 % within it, clipped at 3.5 "
                   "sigma)", None, None),
    "min_fraction": ("no pair starts closer than this fraction of its contact distance", None,
                     None),
    "density": ("mass density, m = density 4/3 pi R^3 (simulation2)", None, 1e3),
    "r_min": ("smallest radius, R ~ U[r_min, r_max] (simulation2)", 1e-3, 10.0),
}
_R_MAX = (1e-3, 10.0, "largest radius (>= r_min; simulation2)")  # a scene-only range
_MASS = units.model_only("mass (model: a particle of diameter 1 weighs ~0.007)")
_PARTICLE_DIMS = {"spacing": units.LENGTH, "m0": _MASS, "radius": units.LENGTH,
                  "jitter": units.DIMENSIONLESS, "mass_range": units.DIMENSIONLESS,
                  "min_fraction": units.DIMENSIONLESS, "r_min": units.LENGTH,
                  "r_max": units.LENGTH,
                  "density": units.model_only("mass / length^3 (model)")}
"""The physical dimension of each dem.initial parameter (others: model units, no unit)."""
_MODEL = units.model_only("model units")

# The DEMConfig fields' scene limits: name -> (lo, hi, note). Their ranges are
# dem.config.RANGES (checked by DEMConfig); lo / hi (None: the class's end) narrow them to a
# finite documented range; the meaning is the field's comment in dem/config.py. Physical
# scale: diameter D = 1, g = 1, m ~ 0.007.
_DEM_LIMITS: dict[str, tuple[float | None, float | None, str]] = {
    **{name: (None, 1e3, "") for name in ("k1", "k2", "g", "c_k0", "gamma", "k_c", "k_theta",
                                          "k_p")},
    "mu_d0": (None, 10.0, ""),
    "mu_dlow0": (None, 10.0, ""),
    "diameter": (1e-3, 100.0, ""),
    "interaction_range": (1e-3, 400.0,
                          "and in [diameter, 4 diameter]: the neighbour grid stays finite"),
    "v_d": (None, 100.0, ""),
    "cohesion_depth_gradient": (None, 100.0, ""),
    "column_spacing": (1e-3, 1e3, ""),
    "wall_stiffness": (None, 1e6, ""),
    "base_contact_gap": (None, 10.0, ""),
    "container_length": (None, 1e6, "and >= the particle block's max(x + R)"),
    "container_width": (None, 1e6, "and >= the particle block's max(y + R)"),
    "skin": (None, 100.0, "and <= diameter"),
}
_DEM_DIMS = {
    **{name: units.DEGREES for name in ("slope_deg", "friction_angle_deg")},
    **{name: units.LENGTH for name in ("diameter", "interaction_range", "column_spacing",
                                       "base_contact_gap", "container_length",
                                       "container_width", "skin")},
    **{name: units.DIMENSIONLESS for name in ("mu_d0", "mu_dlow0", "k_c", "k_theta", "k_p",
                                              "cohesion_variation", "friction_variation",
                                              "gaussian_clip")},
    "g": units.dim(1, -2), "v_d": units.VELOCITY, "cohesion_depth_gradient": units.PER_LENGTH,
    **{name: units.model_only("force constant (model: mass length / time^2)")
       for name in ("k1", "k2")},
    "c_k0": units.model_only("cohesion (model)"),
    "gamma": units.model_only("viscosity (model: mass / time)"),
    "wall_stiffness": units.model_only("force / length (model: mass / time^2)"),
}
"""The physical dimension of each DEMConfig field (others: model units, no unit)."""
_DEM_DOCS = {
    "gravity": "gravity on", "base": "the base z = 0 on", "walls": "the container walls on",
    "triggering": "the Mohr-Coulomb triggering of eq. (9) on (off: every particle moves)",
    "friction": "the dynamic friction of eq. (13) on", "water": "water content acts (eqs. 7, 8, "
    "13)",
    "force": "pair force: 'eq10' (one diameter D) or 'eq11' (R_i + R_j)",
    "container_length": "L_x; up-slope wall at x = 0, open front at x = L_x (default: the "
                        "particle block's max(x + R))",
    "container_width": "W; side walls at y = 0 and y = W (default: the particle block's "
                       "max(y + R))",
}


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


_FIELD_COMMENT = re.compile(r"^    (\w+): [^=\n]+= [^#\n]*#\s*(.*)$", re.M)


def _dem_field_comments() -> dict[str, str]:
    """DEMConfig field -> its comment in dem/config.py (the meaning in the key reference)."""
    try:
        src = inspect.getsource(demconfig_class())
    except (OSError, TypeError):
        return {}
    return {m.group(1): m.group(2).strip() for m in _FIELD_COMMENT.finditer(src)}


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


def _generic_key(default: Any, doc: str, dim: Any = None) -> Key:
    kind = _kind_of_default(default)
    if kind in ("int", "float"):
        return _num(kind, _plain(default), -_GENERIC_BOUND, _GENERIC_BOUND, doc,
                    dim=dim if kind == "float" and dim is not None else
                    units.COUNT if kind == "int" else _MODEL)
    return Key(kind if kind != "any" else "float", _plain(default), doc=doc,
               dim=_MODEL if kind in ("any", "float") else None)


def particle_keys(kind: str) -> dict[str, Key]:
    """The keys of ``[particles]`` for ``kind``: SCHEMA's plus dem.initial.<kind>'s."""
    return dict(_particle_keys(kind))


@functools.cache
def _particle_keys(kind: str) -> dict[str, Key]:
    import dem.initial

    keys = dict(SCHEMA["particles"])
    for name, default in _initial_params(kind).items():
        default_doc = "2 r_max" if default is None else ""
        if name in dem.initial.RANGES:
            doc, lo, hi = _INITIAL_SPECS.get(name, (f"parameter {name} of dem.initial.{kind}",
                                                    None, None))
            keys[name] = _owned("float", _plain(default), (kind, name), doc, lo, hi,
                                default_doc=default_doc,
                                dim=_PARTICLE_DIMS.get(name, _MODEL))
        elif name == "r_max":
            lo, hi, doc = _R_MAX
            keys[name] = _num("float", _plain(default), lo, hi, doc, dim=units.LENGTH)
        else:
            keys[name] = _generic_key(default, f"parameter {name} of dem.initial.{kind}",
                                      _PARTICLE_DIMS.get(name))
    return keys


def dem_keys() -> dict[str, Key]:
    """The keys of ``[dem]``: SCHEMA's plus every DEMConfig field."""
    return dict(_dem_keys())


_NOT_DEM_KEYS = ("terrain",)  # DEMConfig fields set by another section ([terrain])


@functools.cache
def _dem_keys() -> dict[str, Key]:
    from dem.config import RANGES

    keys = dict(SCHEMA["dem"])
    comments = _dem_field_comments()
    for name, default in _dem_config_fields().items():
        if name in keys or name in _NOT_DEM_KEYS:
            continue
        doc = _DEM_DOCS.get(name) or comments.get(name) or f"DEMConfig.{name}"
        if name == "force":
            keys[name] = Key("str", default, choices=("eq10", "eq11"), doc=doc,
                             default_doc="eq10 for simulation1, eq11 for simulation2")
        elif name in RANGES:
            lo, hi, note = _DEM_LIMITS.get(name, (None, None, ""))
            integer = RANGES[name].integer
            keys[name] = _owned("int" if integer else "float", _plain(default),
                                ("DEMConfig", name), doc, lo, hi, note=note,
                                default_doc="inferred" if default is None else "",
                                dim=units.COUNT if integer else _DEM_DIMS.get(name, _MODEL))
        elif isinstance(default, bool):
            keys[name] = Key("bool", default, doc=doc)
        else:
            keys[name] = _generic_key(default, doc, _DEM_DIMS.get(name))
    return keys


@functools.cache
def parameter_keys() -> dict[tuple[str, str], str]:
    """(owner, parameter) -> the dotted scene key that sets it, for every parameter the loader
    hands to a class: ``("FractalProblem", "rain_duration") -> "rain.duration"``,
    ``("DEMConfig", "k1") -> "dem.k1"``, ``("simulation1", "jitter") -> "particles.jitter"``.
    A ``ParameterError`` (``hydro.errors``, ``dem.errors``) is re-addressed through this
    table, never by its message text."""
    table = {}
    for owner in ("FractalProblem", "FractionalProblem"):
        table.update({(owner, name): key for name, key in _PROBLEM_KEYS.items()})
    table.update(_HYDRO_KEYS)
    table.update({("DEMConfig", name): f"dem.{name}" for name in _dem_config_fields()})
    if ("DEMConfig", "terrain") in table:
        table[("DEMConfig", "terrain")] = "terrain.file"
    for kind in _BUILDERS:
        for name in ("nx", "ny", "nz", *_initial_params(kind)):
            table[(kind, name)] = f"particles.{name}"
    return table


# the problem classes' parameters (FractalProblem, FractionalProblem) and their scene keys
_PROBLEM_KEYS = {"L": "hydro.L", "D": "hydro.D", "alpha": "hydro.alpha", "beta": "hydro.beta",
                 "a": "rain.a", "d": "hydro.d", "d_rate": "hydro.d_rate",
                 "rain_duration": "rain.duration"}
_HYDRO_KEYS = {("PowerLaw", "D0"): "hydro.D0", ("PowerLaw", "gamma"): "hydro.gamma",
               ("Soil", "theta_r"): "soil.theta_r", ("Soil", "theta_s"): "soil.theta_s",
               ("Noise", "amplitude"): "hydro.noise", ("Noise", "modes"): "hydro.noise_modes",
               ("Noise", "frequency"): "hydro.noise_frequency", ("Noise", "seed"): "scene.seed",
               # the richards column (hydro.richards_problem's typed refusals)
               **{(cls, name): f"soil.{key}" for cls in ("VanGenuchten", "Gardner")
                  for name, key in (("theta_r", "theta_r"), ("theta_s", "theta_s"),
                                    ("alpha", "alpha"), ("n", "n"), ("l", "l"),
                                    ("Ks", "K_s"))},
               ("RichardsProblem", "L"): "hydro.L", ("RichardsProblem", "h0"): "soil.h0",
               ("RichardsProblem", "ponding_depth"): "soil.ponding_depth",
               ("RichardsProblem", "bottom"): "hydro.bottom_head"}


def _refusal(err: Exception, section: str, allowed: str | None = None,
             default_key: str | None = None) -> SceneError:
    """The SceneError of a class's refusal: a ParameterError (anything with ``owner``,
    ``name``, ``value``, ``allowed``) named by its dotted key from :func:`parameter_keys`
    (else ``default_key``), in the scene's form ``key=value is invalid: key must be allowed``
    (``allowed``: the documented range instead of the class's words); anything else as
    ``[section]: message``. The message text of ``err`` is never parsed."""
    owner, name = getattr(err, "owner", None), getattr(err, "name", None)
    typed = owner is not None and name is not None and hasattr(err, "allowed")
    key = parameter_keys().get((owner, name), default_key) if typed else None
    if key is None:
        return SceneError(f"[{section}]: {err}")
    return _fail(key, err.value, allowed or err.allowed)  # type: ignore[attr-defined]


# ------------------------------------------------------------------------------------------
# what this machine can do
# ------------------------------------------------------------------------------------------
def available_memory() -> int | None:
    """Bytes of memory available to a new run: ``MemAvailable`` of /proc/meminfo (else
    ``os.sysconf`` free pages), capped by a cgroup v2 ``memory.max`` minus what the cgroup
    uses; ``None`` if nothing can be read."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            cap = f.read().strip()
        if cap != "max":
            used = 0
            try:
                with open("/sys/fs/cgroup/memory.current") as f:
                    used = int(f.read().strip())
            except (OSError, ValueError):
                used = 0
            free = int(cap) - used
            avail = free if avail is None else min(avail, free)
    except (OSError, ValueError):
        pass
    return avail


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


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
    terrain: Any = None  # coupling.terrain_input.TerrainInput | None ([terrain])
    extra: dict = field(default_factory=dict)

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
        return int(math.ceil(h["t_end"] / h["dt"] - 1e-9))

    @property
    def dt(self) -> float:
        if "dem" in self.resolved:
            return self.resolved["dem"]["dt"]
        return self.resolved["hydro"]["dt"]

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


def _section(raw: dict, name: str, spec: dict[str, Key] | None = None) -> dict:
    spec = SCHEMA[name] if spec is None else spec
    given = raw.get(name, {})
    if not isinstance(given, dict):
        raise _fail(name, given, "a table ([" + name + "])")
    unknown = sorted((k for k in given if k not in spec), key=str)
    if unknown:
        k = unknown[0]
        dotted = key_path(name, k)
        raise SceneError(f"{dotted}={_show(given[k])} is invalid: unknown key {dotted}; "
                         f"allowed keys in [{name}]: {sorted(spec)}")
    out = {}
    for k, s in spec.items():
        if k in given and given[k] is not None:  # (None: not given, in a dict built in Python)
            out[k] = _validate_key(f"{name}.{k}", s, given[k])
        elif s.required:
            raise SceneError(f"{name}.{k}=None is invalid: {name}.{k} must be given: "
                             + (f"one of {list(s.choices)}" if s.choices else s.allowed))
        else:
            out[k] = copy.deepcopy(s.default)
    return out


# ------------------------------------------------------------------------------------------
# physical units (coupling.units): converted once, before validation
# ------------------------------------------------------------------------------------------
_SCALE_KEYS = {"scene.length_scale": "m", "scene.time_scale": "s", "terrain.scale": "m"}
_SCENE_DIM_KEYS = ("rain.a", "rain.periods", "hydro.D", "hydro.D0", "hydro.dt", "hydro.noise")
_SHOWN_AS: contextvars.ContextVar[dict | None] = contextvars.ContextVar("_SHOWN_AS",
                                                                        default=None)
"""The unit strings of the scene being resolved (a refusal shows them beside the number)."""


def _number_of(table: Any, key: str, default: float) -> float:
    v = table.get(key) if isinstance(table, dict) else None
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else default


def _scene_dims(raw: dict) -> dict[str, units.Dim]:
    """The dimensions that depend on other keys: the rain intensity (rain.surface,
    hydro.method) and the keys in t* = t^alpha, z* = z^(beta/2) (hydro.alpha, hydro.beta,
    hydro.gamma; already converted numbers)."""
    h, r = raw.get("hydro"), raw.get("rain")
    h = h if isinstance(h, dict) else {}
    r = r if isinstance(r, dict) else {}
    richards = h.get("method") == "richards"
    alpha = 1.0 if richards else _number_of(h, "alpha", 1.0)
    beta = _number_of(h, "beta", 2.0)
    gamma = _number_of(h, "gamma", 0.0)
    if richards or r.get("surface") == "flux":
        why = "hydro.method = 'richards'" if richards else "rain.surface = 'flux'"
        rain = units.dim(1, -1, f"length / time (a water depth per time unit, {why})")
    else:
        rain = units.dim(0, -1, "1 / time (water content per time unit, rain.surface = "
                                "'value'; length / time with rain.surface = 'flux')")
    return {"rain.a": rain, "rain.periods": rain,
            "hydro.D": units.dim(beta, -alpha), "hydro.D0": units.dim(beta + gamma, -alpha),
            "hydro.dt": units.dim(0, alpha), "hydro.noise": units.dim(0, -alpha)}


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


def _convert_units(raw: dict) -> tuple[dict, dict[str, Any]]:
    """``raw`` with every unit string of a number key converted to model units (a copy;
    ``raw`` itself is returned where it has none) and the strings as given (dotted key ->
    value as written). The scales first (scene.length_scale in metres, scene.time_scale in
    seconds), then the keys of a fixed dimension, then those whose dimension depends on
    other keys (:func:`_scene_dims`). A unit that does not convert, a missing scale, an
    unknown unit are refused naming the key and the value."""
    sc = raw.get("scene")
    carried = sc.get("given_units") if isinstance(sc, dict) else None
    todo = [(sec, k) for sec, t in raw.items() if isinstance(t, dict)
            for k, v in t.items() if isinstance(v, str) or (sec, k) == ("rain", "periods")]
    if not todo and carried is None and not (isinstance(sc, dict) and "terrain" in raw
                                             and sc.get("length_scale") is not None):
        return raw, {}
    out = copy.deepcopy(raw)
    given: dict[str, Any] = {}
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
    scales = {k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool)
                  and 0 < v < math.inf else None) for k, v in scales.items()}
    _terrain_scale(out, scales[units.LENGTH_SCALE])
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
                    out[sec][k] = [[_to_model(f"{path}[{i}]", x, units.TIME if j == 0
                                              else dims[path], scales)
                                    if isinstance(x, str) else x for j, x in enumerate(p)]
                                   if isinstance(p, list) and len(p) == 2 else p
                                   for i, p in enumerate(v)]
                continue
            if key is None or key.kind != "float" or not isinstance(v, str):
                continue  # (refused by the schema as today)
            out[sec][k] = _to_model(path, v, dims.get(path, key.dim), scales)
            given[path] = v
    if isinstance(carried, dict):  # a resolved scene's record: kept where it still holds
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


def _resolve(raw: dict, source: str) -> Scene:
    """:func:`resolve` of a scene whose numbers are in model units."""
    res: dict[str, Any] = {}
    sc = res["scene"] = _section(raw, "scene")
    mode = sc["mode"]
    if sc["name"] is None:
        sc["name"] = (Path(source).stem if source else "scene") or "scene"
    _check_machine(sc)
    res["rain"] = _section(raw, "rain")
    _resolve_rain(res["rain"], raw.get("rain", {}), source, raw)
    res["soil"] = _section(raw, "soil")
    if res["soil"]["theta_s"] == math.inf:  # no bound: recorded as none (JSON has no inf)
        res["soil"]["theta_s"] = None
    _check_mode_sections(raw, mode)
    h = res["hydro"] = _section(raw, "hydro")
    res["coupling"] = _section(raw, "coupling")
    res["output"] = _section(raw, "output")
    given_h = raw.get("hydro", {})

    kind = None
    tin = None  # the checked [terrain] (coupling.terrain_input.TerrainInput)
    if mode == "hydro" and "terrain" in raw:
        raise SceneError(f"terrain={_show(raw['terrain'])} is invalid: scene.mode='hydro' has no "
                         "particles and no [terrain] (set scene.mode = 'coupled' or "
                         "'first_trigger')")
    if mode != "hydro":
        pk = raw["particles"].get("kind") if isinstance(raw["particles"], dict) else None
        kind = SCHEMA["particles"]["kind"].default if pk is None else \
            _validate_key("particles.kind", SCHEMA["particles"]["kind"], pk)
        p = res["particles"] = _section(raw, "particles", particle_keys(kind))
        if "terrain" in raw:
            res["terrain"], tin = _resolve_terrain(raw, p, kind, source)
        dkeys = dem_keys()
        d = _section(raw, "dem", dkeys)
        if d["integrator"] is None:
            d["integrator"] = DEFAULT_INTEGRATOR[kind]
        if "force" in d and ("force" not in raw["dem"] or raw["dem"]["force"] is None):
            d["force"] = DEFAULT_FORCE[kind]
        res["dem"] = d
        if h["dt"] is None:  # richards: one stepper step per exchange, sub-steps inside
            h["dt"] = d["dt"] * (res["coupling"]["exchange_interval"]
                                 if h["method"] == "richards" else 1)
        run_end = d["steps"] * d["dt"]
        if h["t_end"] is None:
            h["t_end"] = run_end
        elif abs(h["t_end"] - run_end) > 1e-9 * max(1.0, run_end):
            raise _fail("hydro.t_end", h["t_end"], f"dem.steps x dem.dt = {run_end!r} or left "
                        f"out in scene.mode={mode!r} (the run lasts dem.steps steps)")
        cols = [p["nx"], p["ny"]] if tin is None else [tin.ncol, 1]
        if "columns" in given_h and given_h["columns"] is not None and h["columns"] != cols:
            raise _fail("hydro.columns", h["columns"], f"[particles.nx, particles.ny] = {cols} "
                        f"or left out in scene.mode={mode!r} (one column per particle column)")
        h["columns"] = cols
    else:
        if h["dt"] is None:
            h["dt"] = 1e-3
        if h["t_end"] is None:
            r = res["rain"]
            end = r["duration"] if r["periods"] is None else _rainfall(r).end
            h["t_end"] = 2.0 * end if math.isfinite(end) else 1.0
    _check_steps(res, mode)
    _check_memory(res, mode, tin)
    if tin is not None:  # (after the memory check: it walks the lattice's first layers)
        _check_terrain_particles(tin, res["terrain"], kind, res["particles"])
    if h["L"] is None and tin is not None:  # the thickest soil of the release area
        h["L"] = tin.column_length()
    if h["L"] is None:  # (after the memory check: particles.nz is bounded now)
        h["L"] = float(res["particles"]["nz"] * _lattice_spacing(kind, res["particles"])) \
            if mode != "hydro" else 10.0

    scene = Scene(resolved=res, source=source, terrain=tin)
    if mode != "hydro":
        p, d = res["particles"], res["dem"]
        _check_initial(kind, p, sc["seed"])
        dem_fields = _dem_config_fields()
        scene.dem_config = _build_dem_config(d, dem_fields, None if tin is None else tin.field)
        # the resolved values are the config's own (after its __post_init__ normalisation)
        for k in dem_fields:
            if k not in _NOT_DEM_KEYS:
                d[k] = _plain(getattr(scene.dem_config, k))
        _check_dem_config(scene.dem_config)
        _check_dem_dt(scene.dem_config, kind, p, d)
        _check_container(scene.dem_config, kind, p, sc["seed"])
    scene.extra["raw"] = copy.deepcopy(raw)
    _build_hydro(scene)
    return scene


def _check_machine(sc: dict) -> None:
    """scene.arch must be available here, scene.threads at most the usable cores."""
    from dem import runtime

    why = runtime.arch_unavailable_reason(sc["arch"]) if sc["arch"] != "cpu" else None
    if why is not None:
        raise _fail("scene.arch", sc["arch"], f"one of the architectures available here "
                    f"{list(runtime.available_arches())} ({why})")
    cores = runtime.usable_cores()
    if sc["threads"] > cores:
        raise _fail("scene.threads", sc["threads"], f"an integer in [0, {cores}] (0: one per "
                    f"usable core; this process may use {cores} core(s), and the threads "
                    "path's workers spin-wait for each other, so more threads than cores "
                    "only slow it down)")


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


def _lattice_spacing(kind: str, p: dict) -> float:
    """The initial grid's spacing (dem.initial: ``spacing``, for simulation2 default 2 r_max)."""
    s = p.get("spacing")
    if s is None:
        s = 2.0 * p["r_max"] if kind == "simulation2" else 1.0
    return float(s)


def _hydro_run_end(res: dict, mode: str) -> float:
    """The last time the hydrology is advanced to (coupled: one exchange beyond the end)."""
    h = res["hydro"]
    if mode == "hydro":
        return h["t_end"]
    d = res["dem"]
    return (d["steps"] + res["coupling"]["exchange_interval"]) * d["dt"]


def _check_steps(res: dict, mode: str) -> None:
    """At most STEP_LIMIT steps (DEM steps are range-checked; here the hydrology's)."""
    h = res["hydro"]
    t = h["t_end"]  # (coupled: dem.steps x dem.dt; the one-exchange look-ahead is not counted)
    limit = STEP_LIMIT
    if h["equation"] == "fractional":
        import hydro.grid

        limit = min(limit, int(getattr(hydro.grid, "MAX_STEPS", limit)))
    # steps in t* = t^alpha (ColumnBatch) and in t (the run's loop, caputo-abm's grid)
    span = max(t, t ** h["alpha"])
    n = span / h["dt"]
    if n - 1e-9 * n > limit:  # (the run's own step count is ceil(t_end / dt - 1e-9))
        why = "checkpoint names have 9 digits" if limit == STEP_LIMIT else "caputo-abm's limit"
        raise _fail("hydro.dt", h["dt"], f">= {span / limit:.6g} here: the run needs {n:.4g} "
                    f"hydrology steps to t={t:g}, at most {limit} ({why})")
    if h["equation"] == "fractional" and h["dt"] > h["t_end"] and mode == "hydro":
        raise _fail("hydro.dt", h["dt"], f"<= hydro.t_end={h['t_end']!r} (at least one step)")


def memory_estimate(res: dict, mode: str, terrain=None) -> dict[str, tuple[float, str]]:
    """Estimated bytes of a run of the resolved scene ``res`` by part, each with the key
    that sets it: particles, column record, hydrology arrays, event times, time-series
    buffer. Exact integer arithmetic (sizes such as 2**62 do not overflow)."""
    h, o, c = res["hydro"], res["output"], res["coupling"]
    nz1 = h["nz"] + 1
    parts: dict[str, tuple[float, str]] = {}
    if mode == "hydro":
        cx, cy = h["columns"]
        total = math.ceil(h["t_end"] / h["dt"] - 1e-9)
        col_key = "hydro.columns"
        n = 0
    elif terrain is not None:  # the lattice of the release area, one column per release cell
        cx, cy = terrain.ncol, 1
        n = terrain.n_estimate
        total = res["dem"]["steps"]
        col_key = "terrain.release"
        parts["particles"] = (n * PARTICLE_BYTES, "terrain.release")
    else:
        p = res["particles"]
        cx, cy = p["nx"], p["ny"]
        n = p["nx"] * p["ny"] * p["nz"]
        total = res["dem"]["steps"]
        col_key = "particles." + max(("nx", "ny"), key=lambda k: p[k])
        big = max(("nx", "ny", "nz"), key=lambda k: p[k])
        parts["particles"] = (n * PARTICLE_BYTES, f"particles.{big}")
    ncol = cx * cy
    # the column record (columns.npz), read back into memory at the end of the run
    ce = o["columns_every"]
    if "columns" in o["write"] and ce > 0:
        frames = total // ce + 1
        key = max((("output.columns_every", frames), ("hydro.nz", nz1), (col_key, ncol)),
                  key=lambda kv: kv[1])[0]
        parts["column record"] = (frames * ncol * nz1 * 8, key)
    # hydrology: ~12 work arrays of the integrated columns (one without noise) plus the
    # k-scaled (ncol, nz+1) profiles and their gathers
    noisy = h["equation"] == "fractal" and h["noise"] > 0
    nint = ncol if noisy else 1
    hb = 8 * nz1 * (12 * nint + 3 * ncol)
    if noisy:
        hb += 8 * h["noise_modes"] * (nz1 + 3 * ncol)
    if h["equation"] == "fractional":
        nsteps = math.ceil(_hydro_run_end(res, mode) / h["dt"])
        hb += 32 * nsteps  # the shared time grid and its step sizes
    hkey = "hydro.nz" if nz1 >= max(ncol, 2) else col_key
    if noisy and h["noise_modes"] > nz1 and h["noise_modes"] > ncol:
        hkey = "hydro.noise_modes"
    parts["hydrology"] = (hb, hkey)
    # event times (a Python set and an array of every exchange / output step)
    if mode == "hydro":
        chunk = ce if ce > 0 else max(1, total // 100)
        every = {"output.columns_every" if ce > 0 else "hydro.t_end": chunk,
                 "output.checkpoint_interval": o["checkpoint_interval"]}
    else:
        every = {"coupling.exchange_interval": c["exchange_interval"]}
        if "columns" in o["write"] and ce > 0:
            every["output.columns_every"] = ce
    events = sum(total // e + 1 for e in every.values() if e > 0)
    parts["event times"] = (100 * events, min((k for k in every if every[k] > 0),
                                              key=lambda k: every[k]))
    # time-series rows, buffered between two checkpoints (first_trigger: the whole run)
    if mode != "hydro" and "timeseries" in o["write"]:
        ck = o["checkpoint_interval"]
        if mode == "first_trigger":
            rows = total // min(every.values()) + 1
            tkey = "coupling.exchange_interval"
        else:
            rows = (ck if ck > 0 else total) // o["timeseries_every"] + 1
            tkey = "output.timeseries_every"
        parts["time series buffer"] = (200 * rows, tkey)
    if h["equation"] == "fractional":  # the one column's profile at every event time
        parts["hydrology"] = (parts["hydrology"][0] + 8 * nz1 * events, hkey)
    return parts


def _check_memory(res: dict, mode: str, terrain=None) -> None:
    parts = memory_estimate(res, mode, terrain)
    total = sum(b for b, _ in parts.values())
    avail = available_memory()
    if avail is None:
        log.warning("available memory unknown: the scene's estimate of %s is not checked",
                    _gib(total))
        return
    if total <= avail:
        return
    part, (big, key) = max(parts.items(), key=lambda kv: kv[1][0])
    sec, name = key.split(".")
    value = res[sec][name] if sec in res and name in res[sec] else None
    detail = ", ".join(f"{k} {_gib(b)}" for k, (b, _) in parts.items() if b)
    fix = "larger" if key.endswith(("_every", "_interval")) else "smaller"
    raise _fail(key, value, f"{fix}: the run needs an estimated {_gib(total)} of memory "
                f"({detail}; the largest, the {part}, is set by {key}), more than the "
                f"{_gib(avail)} available on this machine (MemAvailable)")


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
    """``[terrain]`` (coupling.terrain_input): the resolved table and the checked grids. The
    particles fill the release area, so particles.nx / ny / nz are not used (resolved as
    none), and the plane's slope and container keys do not apply."""
    from .terrain_input import TerrainKeyError, load_terrain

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
    from .terrain_input import TerrainKeyError, check_holds_a_particle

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
    _check_richards_keys(scene)
    if h["method"] == "richards":
        _build_richards(scene)
        return
    if h["method"] != "abm" and h["corrector"] != "solve":
        raise _fail("hydro.corrector", h["corrector"],
                    f"'solve' for hydro.method={h['method']!r} (the corrector is abm's)")
    if rain["periods"] is None:
        kw = dict(a=rain["a"], rain_duration=rain["duration"])
    else:
        kw = dict(rain=_rainfall(rain))
    kw.update(L=h["L"], D=D, alpha=h["alpha"], beta=h["beta"], d=h["d"], d_rate=h["d_rate"],
              surface_condition=rain["surface"])
    soil = scene.resolved["soil"]
    if soil["theta_r"] != 0 or soil["theta_s"] is not None:
        try:
            kw["soil"] = hydro.problems.Soil(soil["theta_r"], math.inf if soil["theta_s"] is None
                                             else soil["theta_s"])
        except ValueError as err:
            raise _refusal(err, "soil") from err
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
    except SceneError:
        raise
    except ValueError as err:
        raise _refusal(err, "hydro") from err
    _check_method(scene)
    if h["method"] == "abm" and h["corrector"] != "solve":
        # the explicit correctors' stability limit, checked by the stepper the run builds
        try:
            hydro.ColumnBatch(scene.problem, 1, nz=h["nz"], dt=h["dt"],
                              corrector=h["corrector"])
        except ValueError as err:
            raise SceneError(f"hydro.dt={h['dt']!r} is invalid: hydro.dt must be within the "
                             f"stability limit of hydro.corrector={h['corrector']!r}: {err}") \
                from err


_RICHARDS_SOIL = ("model", "alpha", "n", "l", "K_s", "h0", "ponding_depth")
_RICHARDS_HYDRO = ("bottom", "bottom_head", "iteration", "max_iter", "dt_min")
_FRACTAL_ONLY = ("alpha", "beta", "D", "D0", "gamma", "d", "d_rate")
_WARNED: set[tuple[str, ...]] = set()  # the unused-keys warnings given in this process


def _given(scene: Scene, section: str, key: str) -> bool:
    """True when the scene sets ``section.key`` to other than its default (a resolved scene,
    which holds every default, resolves to itself)."""
    table = scene.extra["raw"].get(section, {})
    v = table.get(key) if isinstance(table, dict) else None
    return v is not None and v != SCHEMA[section][key].default


def _check_richards_keys(scene: Scene) -> None:
    """The [soil] model and the richards keys of [hydro] go with hydro.method = 'richards'
    only (refused with another method, and left out of its resolved scene); with it,
    hydro.equation = 'fractional' is refused and the keys of the paper's
    equations that it does not use are named in the log."""
    h = scene.resolved["hydro"]
    richards = h["method"] == "richards"
    keys = [("soil", k) for k in _RICHARDS_SOIL] + [("hydro", k) for k in _RICHARDS_HYDRO]
    if not richards:
        for sec, k in keys:
            if _given(scene, sec, k):
                raise _fail(f"{sec}.{k}", scene.resolved[sec][k], "left out unless "
                            f"hydro.method = 'richards' (hydro.method={h['method']!r})")
        # not in the resolved scene either: summary.json and the checkpoints' scene of the
        # paper's equations stay what they were (older runs still --resume)
        for sec, k in keys:
            scene.resolved[sec].pop(k, None)
        return
    if h["equation"] != "fractal":
        raise _fail("hydro.equation", h["equation"], "left out (or 'fractal') with "
                    "hydro.method = 'richards' (it solves the Richards equation)")
    unused = [f"hydro.{k}" for k in _FRACTAL_ONLY if _given(scene, "hydro", k)]
    if unused and tuple(unused) not in _WARNED:  # (a scene resolves again per --set/--steps)
        _WARNED.add(tuple(unused))
        log.warning("hydro.method = 'richards' solves the Richards equation of [soil]: %s "
                    "not used", ", ".join(unused))


def _build_richards(scene: Scene) -> None:
    """scene.problem = the :class:`hydro.RichardsProblem` of [soil], [rain] and [hydro]
    (rain intensities as surface fluxes, length per model time unit), scene.noise its
    source delta(z, t); refusals by dotted key (docs/scenes.md)."""
    h, s = scene.resolved["hydro"], scene.resolved["soil"]
    vg = s["model"] == "van_genuchten"
    need = ["theta_s", "alpha", "K_s", "h0"] + (["n"] if vg else [])
    for k in need:
        if s[k] is None:
            what = SCHEMA["soil"][k].allowed if k != "theta_s" else "a number in (0, 1]"
            also = f" and soil.model = {s['model']!r}" if k == "n" else ""
            raise SceneError(f"soil.{k}=None is invalid: soil.{k} must be given with "
                             f"hydro.method = 'richards'{also} ({what})")
    if not vg:
        for k in ("n", "l"):
            if _given(scene, "soil", k):
                raise _fail(f"soil.{k}", s[k], "left out with soil.model = 'gardner' (a van "
                            "Genuchten parameter)")
    if h["bottom"] == "free" and _given(scene, "hydro", "bottom_head"):
        raise _fail("hydro.bottom_head", h["bottom_head"], "left out with hydro.bottom = "
                    "'free' (or set hydro.bottom = 'head')")
    if h["bottom"] == "free" and s["h0"] >= 0:
        # saturated everywhere and draining freely at the base: no unsaturated storage
        # anywhere, so the first sub-step has no solution and the run would stop at t = 0
        raise _fail("soil.h0", s["h0"], "< 0 with hydro.bottom = 'free' (a column saturated "
                    "from top to base has no storage to start from; give a negative, "
                    "unsaturated head, or set hydro.bottom = 'head' for a water table)")
    if h["dt_min"] is not None and h["dt_min"] > h["dt"]:
        raise _fail("hydro.dt_min", h["dt_min"], f"<= hydro.dt = {h['dt']!r} (the first "
                    "sub-step)")
    rain = _rainfall(scene.resolved["rain"])
    _warn_rain_above_ks(scene, rain)
    try:
        if vg:
            soil = hydro.VanGenuchten(theta_r=s["theta_r"], theta_s=s["theta_s"],
                                      alpha=s["alpha"], n=s["n"], Ks=s["K_s"], l=s["l"])
        else:
            soil = hydro.Gardner(theta_r=s["theta_r"], theta_s=s["theta_s"], alpha=s["alpha"],
                                 Ks=s["K_s"])
        scene.problem = hydro.RichardsProblem(
            L=h["L"], soil=soil, h0=s["h0"], rain=rain.periods,
            ponding_depth=s["ponding_depth"],
            bottom="free" if h["bottom"] == "free" else h["bottom_head"])
    except ValueError as err:
        raise _refusal(err, "soil") from err
    scene.noise = None
    if h["noise"] > 0:
        scene.noise = hydro.Noise(h["noise"], seed=scene.seed, modes=h["noise_modes"],
                                  frequency=h["noise_frequency"])
    _check_method(scene)


RAIN_KS_WARN = 10.0
"""A richards scene whose largest rain intensity exceeds this many times soil.K_s without
ponding (soil.ponding_depth = 0) is warned about at load: most of the rain runs off, often a
storm in mm/h read as model units."""


def _warn_rain_above_ks(scene: Scene, rain) -> None:
    s = scene.resolved["soil"]
    peak = max(i for _, i in rain.periods)
    if not (peak > RAIN_KS_WARN * s["K_s"] and s["ponding_depth"] == 0):
        return
    key = "rain.a" if scene.resolved["rain"]["periods"] is None else "rain.periods"
    shown = (_SHOWN_AS.get() or {}).get(key)
    shown = f" (given as {_show(shown)})" if shown is not None else ""
    msg = (f"{key}: the largest rain intensity {peak:g}{shown} is {peak / s['K_s']:.3g} x "
           f"soil.K_s = {s['K_s']:g} with soil.ponding_depth = 0: most of the rain runs off "
           "at the surface; check the units (a bare number is in model units: "
           "scene.length_scale, scene.time_scale convert SI)")
    if ("rain_ks", msg) not in _WARNED:  # (a scene resolves again per --set/--steps)
        _WARNED.add(("rain_ks", msg))
        log.warning("%s", msg)


def _check_method(scene: Scene) -> None:
    """hydro.method must be one of hydro.methods(problem) for this scene's problem (its noise
    included) and run length; the refusal lists those and says why each other one does not
    apply."""
    from hydro.registry import backend, refuses, why_not

    h = scene.resolved["hydro"]
    pb = scene.problem
    if scene.noise is not None and not isinstance(pb, hydro.RichardsProblem):
        pb = dataclasses.replace(pb, noise=scene.noise)
    t_end = float(h["t_end"])
    ok = hydro.methods(pb, t_end)
    if h["method"] in ok:
        return
    t_eval = np.linspace(0.0, t_end, 101)
    why = []
    for m in hydro.METHODS:
        if m in ok:
            continue
        mod = backend(m)
        reason = why_not(mod, pb)
        if reason is None:
            reason = refuses(mod, pb, t_eval)
        why.append(f"{m}: {reason}")
    raise _fail("hydro.method", h["method"],
                f"one of {ok} for this scene ({'; '.join(why)})")


# ------------------------------------------------------------------------------------------
# the key reference
# ------------------------------------------------------------------------------------------
def _default_text(k: Key) -> str:
    if k.required:
        return "required"
    if k.default_doc:
        return k.default_doc
    if k.default is None:
        return "none"
    if isinstance(k.default, bool):
        return "true" if k.default else "false"
    if isinstance(k.default, str):
        return f'"{k.default}"'
    if isinstance(k.default, list):
        return "[" + ", ".join(f'"{x}"' if isinstance(x, str) else str(x)
                               for x in k.default) + "]"
    if isinstance(k.default, float):
        return repr(k.default)
    return str(k.default)


def _allowed_text(k: Key) -> str:
    if k.choices:
        return ("one of " if k.kind != "list" else "a list drawn from ") + ", ".join(
            f'"{c}"' for c in k.choices) + (f" ({k.allowed})" if k.allowed and k.kind != "list"
                                            else "")
    return k.allowed or _TYPE_TEXT[k.kind]


_TOML_TYPE = {"int": "integer", "float": "float", "str": "string", "bool": "boolean",
              "list": "array", "any": "value"}


def _key_row(section: str, name: str, k: Key) -> tuple[str, str, str, str, str]:
    doc = k.doc if k.dim is None else f"unit: {k.dim.text}. {k.doc}"
    return (f"{section}.{name}", _TOML_TYPE[k.kind], _default_text(k), _allowed_text(k), doc)


def _table(section: str, keys: dict[str, Key]) -> list[str]:
    rows = ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    for name, k in keys.items():
        key, *cells = _key_row(section, name, k)
        cells = [f"`{key}`", *cells]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return rows


def key_tables() -> list[tuple[str, str, list[tuple[str, str, str, str, str]]]]:
    """The tables of :func:`key_reference` as data: (section, heading, rows), each row
    (dotted key, TOML type, default, allowed, meaning); ``[particles]`` has one table of its
    common keys and one per ``particles.kind`` (heading ``particles.kind = "..."``)."""
    out = []
    for sec in SCHEMA:
        if sec == "particles":
            keys = dict(SCHEMA["particles"])
            out.append((sec, f"[{sec}]", [_key_row(sec, n, k) for n, k in keys.items()]))
            for kind in SCHEMA["particles"]["kind"].choices:
                extra = {n: k for n, k in particle_keys(kind).items() if n not in keys}
                out.append((sec, f"[{sec}] with particles.kind = \"{kind}\" "
                            f"(dem.initial.{kind})", [_key_row(sec, n, k)
                                                      for n, k in extra.items()]))
        else:
            keys = dem_keys() if sec == "dem" else SCHEMA[sec]
            out.append((sec, f"[{sec}]", [_key_row(sec, n, k) for n, k in keys.items()]))
    return out


def key_reference() -> str:
    """Every scene key (type, default, allowed range, meaning) as Markdown, generated from
    :data:`SCHEMA`, ``dem.DEMConfig`` and the ``dem.initial`` builders the loader uses
    (``docs/scenes.md`` is this text)."""
    lines = [
        "# Scene keys",
        "",
        "Generated by `coupling.scene.key_reference()` from the schema the loader uses; "
        "regenerate with",
        "`python -c \"from coupling.scene import key_reference; print(key_reference(), "
        "end='')\" > docs/scenes.md`.",
        "",
        "A scene is a TOML file with the sections `[scene]`, `[rain]`, `[soil]`, `[hydro]`, "
        "`[particles]`, `[dem]`, `[coupling]` and `[output]`. `scene.mode` is required: "
        "`\"coupled\"` and `\"first_trigger\"` need `[particles]` and `[dem]`, `\"hydro\"` "
        "must have neither; `[terrain]` (optional) puts the particles on a digital terrain "
        "model instead of the inclined plane. Unknown keys and values outside the ranges "
        "below are refused with "
        "the dotted key, the value and what is allowed. Beyond the ranges the loader refuses:",
        "",
        f"- more than {STEP_LIMIT} steps (DEM steps, or hydrology steps of hydro.dt to the "
        "end of the run; checkpoint names have 9 digits);",
        "- an estimated memory above the machine's available memory (/proc/meminfo "
        f"MemAvailable): {PARTICLE_BYTES} bytes per particle, the column record (frames x "
        "columns x (nz + 1) x 8 bytes), the hydrology arrays, the event times and the "
        "time-series buffer;",
        "- `scene.threads` above the usable cores, and a `scene.arch` whose GPU driver or "
        "device is missing;",
        "- a `dem.dt` above the explicit stability bound of `dem.stability` (0.1 x the "
        "critical step 2 sqrt(m_min / k_max) of the stiffest contact, the viscous bound "
        "2 m_min / gamma and, for Euler, gamma / k_max);",
        "- a `hydro.dt` beyond the stability limit of `hydro.corrector = \"pece\"` or "
        "`\"iterate\"`;",
        "- a container (`dem.container_length`, `dem.container_width`) smaller than the "
        "particle block;",
        "- with `[terrain]`: a grid that is not a readable ESRI ASCII grid or GeoTIFF "
        "(naming the file, line, row and column), a release mask or thickness grid off the "
        "terrain's grid, a release area with no cells, and a lattice whose particles exceed "
        "the memory check (named `terrain.release`).",
        "",
        "Units are the model's: the particle diameter D = 1, gravity g = 1, particle masses "
        "~0.007 (Table 1). Each number's meaning starts with its physical dimension in the "
        "model (\"unit: length / time\"). A number may also be given as a string with a "
        "unit (`rain.a = \"20 mm/h\"`, `soil.K_s = \"2.8e-6 m/s\"`, `rain.duration = "
        "\"6 h\"`, `hydro.L = \"1.5 m\"`; read by pint) where its dimension has only "
        "lengths and times (or degrees): it is converted once, at load, with the scene's "
        "`scene.length_scale` (metres per model length unit) and `scene.time_scale` (seconds "
        "per model time unit), which the scene must then give; a dimensionless quantity "
        "(`\"45 %\"`) needs neither. The resolved scene holds the model-unit numbers and, "
        "in `scene.given_units`, the strings as written. A bare number is in model units, as "
        "before. See docs/model.md, Physical units.",
    ]
    for sec in SCHEMA:
        lines += ["", f"## [{sec}]", ""]
        if sec == "particles":
            lines += _table(sec, dict(SCHEMA["particles"]))
            for kind in SCHEMA["particles"]["kind"].choices:
                extra = {k: v for k, v in particle_keys(kind).items()
                         if k not in SCHEMA["particles"]}
                lines += ["", f"### particles.kind = \"{kind}\" (dem.initial.{kind})", ""]
                lines += _table(sec, extra)
        elif sec == "dem":
            lines += _table(sec, dem_keys())
        else:
            lines += _table(sec, SCHEMA[sec])
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------
# loading
# ------------------------------------------------------------------------------------------
def packaged_scenes() -> list[str]:
    """Names of the scenes shipped in ``coupling/scenes/``."""
    root = resources.files("coupling") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def example_scenes() -> dict[str, Path]:
    """The scenes ``examples/*.toml`` of a source checkout (the folder beside the package), by
    name; empty where the package is installed without them. A name is looked up among the
    packaged scenes first, then here (:func:`scene_bytes`)."""
    root = Path(__file__).resolve().parent.parent / "examples"
    try:
        return {p.stem: p for p in sorted(root.glob("*.toml")) if p.is_file()}
    except OSError:
        return {}


def _decode(data: bytes, source: str) -> str:
    """Strict UTF-8 (a leading byte-order mark is dropped); refuses anything else."""
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(f"scene={source!r} is invalid: {len(data)} bytes, more than a scene "
                         f"file may have ({MAX_SCENE_BYTES} bytes)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"scene={source!r} is invalid: not UTF-8 text (byte "
                         f"0x{data[err.start]:02x} at offset {err.start})") from None
    return text[1:] if text.startswith("\ufeff") else text


def scene_bytes(path_or_name: str | Path) -> tuple[bytes, str]:
    """(bytes, source) of a scene file, or of a packaged scene given by name."""
    p = Path(path_or_name)
    try:
        exists = p.exists()
        regular = p.is_file()
    except (OSError, ValueError) as err:
        raise SceneError(f"scene={str(path_or_name)!r} is invalid: not a usable path "
                         f"({err})") from None
    if regular:
        try:
            size = p.stat().st_size
            if size > MAX_SCENE_BYTES:
                raise SceneError(f"scene={str(p)!r} is invalid: {size} bytes, more than a "
                                 f"scene file may have ({MAX_SCENE_BYTES} bytes)")
            with p.open("rb") as f:
                return f.read(MAX_SCENE_BYTES + 1), str(p)
        except OSError as err:
            raise SceneError(f"scene={str(p)!r} is invalid: cannot be read "
                             f"({err.strerror or err})") from None
    if exists:
        what = "a directory" if p.is_dir() else "not a regular file"
        raise SceneError(f"scene={str(p)!r} is invalid: {what} (a scene is a TOML file)")
    name = str(path_or_name)
    if name.endswith(".toml"):
        name = name[:-5]
    if name in packaged_scenes():
        f = resources.files("coupling") / "scenes" / f"{name}.toml"
        return f.read_bytes(), f"{name}.toml"
    examples = example_scenes()
    if name in examples and Path(name).name == name:  # by its path: its grids resolve beside it
        return scene_bytes(examples[name])
    more = f", examples: {sorted(examples)}" if examples else ""
    raise SceneError(f"scene={str(path_or_name)!r} is invalid: no such file, and not a packaged "
                     f"scene (packaged: {packaged_scenes()}{more})")


def scene_text(path_or_name: str | Path) -> tuple[str, str]:
    """(TOML text, source) of a scene file, or of a packaged scene given by name."""
    data, source = scene_bytes(path_or_name)
    return _decode(data, source), source


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``: the value is read as a TOML value
    (``0.5``, ``true``, ``[2, 3]``, ``"abm"``); anything that is not one is a string
    (``hydro.method=skfem``)."""
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*\.[A-Za-z_][A-Za-z0-9_]*", key):
        raise SceneError(f"--set {text!r} is invalid: --set must be SECTION.KEY=VALUE, e.g. "
                         "hydro.method=skfem or rain.a=0.5")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except (ValueError, RecursionError):
        parsed = value
    return key, parsed


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """A copy of the parsed scene ``raw`` with each dotted key set (sections created as
    needed; what is allowed is checked by :func:`resolve`)."""
    out = copy.deepcopy(raw)
    for key, value in overrides.items():
        section, _, name = str(key).partition(".")
        if not section or not name or "." in name:
            raise SceneError(f"{key}={value!r} is invalid: an override names SECTION.KEY")
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise SceneError(f"{section}={table!r} is invalid: {section} must be a table")
        table[name] = value
    return out


def loads_scene(text: str, source: str = "") -> Scene:
    """Parse and resolve scene TOML text."""
    where = source or "<text>"
    if not isinstance(text, str):
        raise SceneError(f"scene={where!r} is invalid: the scene text must be a str, not "
                         f"{type(text).__name__}")
    if len(text) > MAX_SCENE_BYTES:
        raise SceneError(f"scene={where!r} is invalid: {len(text)} characters, more than a "
                         f"scene file may have ({MAX_SCENE_BYTES})")
    try:
        raw = tomllib.loads(text)
    except RecursionError:
        raise SceneError(f"scene={where!r} is invalid: not valid TOML (nested too deeply)") \
            from None
    except ValueError as err:  # TOMLDecodeError, and the int-str conversion limit
        raise SceneError(f"scene={where!r} is invalid: not valid TOML ({err})") from None
    return resolve(raw, source=source)


def load_scene(path_or_name: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
    """Load, validate and resolve a scene file or packaged scene name, with dotted-key
    ``overrides`` applied before validation."""
    text, source = scene_text(path_or_name)
    scene = loads_scene(text, source)
    return scene.with_overrides(overrides) if overrides else scene
