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
import re
from dataclasses import dataclass
from typing import Any

import hydro
import hydro.rain
from coupling.scene import units
from coupling.terrain.inputs import LAYERS_MAX

log = logging.getLogger(__name__)

_SHOWN_AS: contextvars.ContextVar[dict | None] = contextvars.ContextVar("_SHOWN_AS",
                                                                        default=None)
"""The unit strings of the scene being resolved (a refusal shows them beside the number)."""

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
    dim: Any = None  # coupling.scene.units.Dim: the physical dimension in the model (numbers)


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
    its physical dimension ``dim`` (:mod:`coupling.scene.units`; integers: a count)."""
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
        "nz": _num("int", 50, 2, None, "cells of each column", note=_MEM,
                   default_doc="50 (chosen by hydro.rtol / hydro.atol where given: none then)"),
        "dt": _num("float", None, 1e-12, 1e6, "step of the hydrology in t* = t^alpha",
                   dim=units.Dim("time^alpha (t* = t^alpha; time with hydro.alpha = 1)"),
                   note=f"and at most {STEP_LIMIT} steps; 'pece' / 'iterate': within the "
                        "corrector's stability limit",
                   default_doc="dem.dt (coupled / first_trigger; richards: "
                               "coupling.exchange_interval x dem.dt, its own sub-steps adapt "
                               "inside), 1e-3 (hydro); chosen by hydro.rtol / hydro.atol "
                               "where given (none then)"),
        "rtol": _num("float", None, 0.0, 0.5, "relative tolerance of the hydrology: the run's "
                     "hydro.nz and hydro.dt are chosen by hydro.solve(problem, t_end, "
                     "rtol=, atol=) on the scene's column (no noise, k = 1) up to the "
                     "hydrology's end, so that its error estimate is within hydro.atol + "
                     "hydro.rtol |theta| at every node and output time; the choice and its "
                     "estimate go into summary.json (hydro_tolerance). Not with hydro.nz / "
                     "hydro.dt; hydro.corrector = 'solve' only. 1e-4 is the documented "
                     "default tolerance (docs/model/hydrology.md, Error control)",
                     lo_open=True, dim=units.DIMENSIONLESS,
                     default_doc="none (the fixed hydro.nz, hydro.dt)"),
        "atol": _num("float", None, 0.0, 1e3, "absolute tolerance of the hydrology (water "
                     "content; with hydro.rtol, or alone), see hydro.rtol", lo_open=True,
                     dim=units.DIMENSIONLESS,
                     default_doc="none: hydro.rtol x max |theta| of the column (with "
                                 "hydro.rtol)"),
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
        "fill_every_cell": Key("bool", False,
                               doc="true: a release cell the particle lattice leaves empty (a "
                                   "thin layer on a slope the lattice's plane does not follow) "
                                   "gets one particle at its centre, mid-way up its layer, "
                                   "where the layer can hold one (dem.initial.on_terrain); "
                                   "false: the lattice alone (a planar DEM reproduces "
                                   "Simulation 1's lattice)"),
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

_MODEL = units.model_only("model units")

# A DEMConfig field's default, meaning, unit, valid range and the scene's narrower bounds all
# live in its one line of dem/config.py (dem.config.field_info); the unit text maps to a
# dimension here. Physical scale: diameter D = 1, g = 1, m ~ 0.007.
_DIMS_BY_TEXT = {d.text: d for d in (units.DEGREES, units.LENGTH, units.DIMENSIONLESS,
                                      units.VELOCITY, units.PER_LENGTH, units.dim(1, -2))}


def _dem_dim(unit: str | None) -> Any:
    """The scene's dimension of a DEMConfig field from its unit text (dem.config.field_info):
    a physical one the units convert, else a model-only quantity named by the text."""
    if unit is None:
        return None
    return _DIMS_BY_TEXT.get(unit) or units.model_only(unit)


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
        info = dem.initial.PARAMETERS.get(name)  # doc, unit, ranges: dem.initial, one place
        dim = _dem_dim(info.unit) if info is not None else None
        lo, hi = info.scene if info is not None and info.scene is not None else (None, None)
        if info is not None and info.range is not None:
            keys[name] = _owned("float", _plain(default), (kind, name), info.doc, lo, hi,
                                default_doc=default_doc, dim=dim or _MODEL)
        elif info is not None:  # no range of its own (r_max >= r_min): the scene's bounds
            keys[name] = _num("float", _plain(default), lo, hi, info.doc, dim=dim)
        else:
            keys[name] = _generic_key(default, f"parameter {name} of dem.initial.{kind}")
    return keys


def dem_keys() -> dict[str, Key]:
    """The keys of ``[dem]``: SCHEMA's plus every DEMConfig field."""
    return dict(_dem_keys())


_NOT_DEM_KEYS = ("terrain",)  # DEMConfig fields set by another section ([terrain])


@functools.cache
def _dem_keys() -> dict[str, Key]:
    from dem.config import RANGES, field_info

    keys = dict(SCHEMA["dem"])
    for name, default in _dem_config_fields().items():
        if name in keys or name in _NOT_DEM_KEYS:
            continue
        info = field_info(name)  # the field's doc, unit, ranges: dem.config, one place
        doc = info.get("doc") or f"DEMConfig.{name}"
        dim = _dem_dim(info.get("unit"))
        if name == "force":
            keys[name] = Key("str", default, choices=("eq10", "eq11"), doc=doc,
                             default_doc="eq10 for simulation1, eq11 for simulation2")
        elif name in RANGES:
            scene = info.get("scene") or (None, None)
            lo, hi, note = scene[0], scene[1], scene[2] if len(scene) > 2 else ""
            integer = RANGES[name].integer
            keys[name] = _owned("int" if integer else "float", _plain(default),
                                ("DEMConfig", name), doc, lo, hi, note=note,
                                default_doc="inferred" if default is None else "",
                                dim=units.COUNT if integer else dim or _MODEL)
        elif isinstance(default, bool):
            keys[name] = Key("bool", default, doc=doc)
        else:
            keys[name] = _generic_key(default, doc, dim)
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




# ------------------------------------------------------------------------------------------
# the resolved scene
# ------------------------------------------------------------------------------------------




# ------------------------------------------------------------------------------------------
# physical units (coupling.scene.units): converted once, before validation
# ------------------------------------------------------------------------------------------










































































# ------------------------------------------------------------------------------------------
# the key reference
# ------------------------------------------------------------------------------------------














# ------------------------------------------------------------------------------------------
# loading
# ------------------------------------------------------------------------------------------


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
