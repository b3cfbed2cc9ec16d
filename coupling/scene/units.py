"""Physical units of scene values: ``"20 mm/h"``, ``"2.8e-6 m/s"``, ``"6 h"``, ``"1.5 m"``.

A scene number may be written with a unit, as a string; :func:`to_model` converts it once, at
load (:func:`coupling.scene.resolver.resolve`), to the model units the solvers use. The paper's
model has
its own length unit (the particle diameter D = 1) and time unit; a scene that gives a value in
SI declares the scales ``scene.length_scale`` (metres per model length unit) and
``scene.time_scale`` (seconds per model time unit). A quantity of dimension
length^p time^q is then ``value [m^p s^q] / (length_scale^p time_scale^q)`` in model units. A
bare number is already in model units (unchanged).

Every scene key has its physical dimension in the model, a :class:`Dim` (``length``,
``time``, ``length / time``, ``1 / length``, ``dimensionless``, ``degrees``, a count, or a
model-only dimension such as a mass, which no scale converts).

The units library is pint (loaded on the first unit string: a bare-number scene never pays its
~0.5 s registry start).
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

LENGTH_SCALE = "scene.length_scale"
TIME_SCALE = "scene.time_scale"
MAX_TEXT = 200
"""Longest unit string read (a quantity is a few characters)."""

# a number and a unit expression of names, '*', '/', spaces and short exponents: bounded
# before pint parses it (no 9**9**9)
_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d{1,3})?"
_NAME = r"(?:[^\W\d]\w*|%)(?:\s*(?:\^|\*\*)\s*[+-]?\d{1,2}(?:\.\d{1,3})?)?"
_SEP = r"(?:\s*[*/]\s*|\s+)"  # a name ends at a non-word character: one way to split
_QUANTITY = re.compile(rf"^\s*({_NUM})\s*((?:(?:1\s*)?/\s*)?{_NAME}(?:{_SEP}{_NAME})*)?\s*$")


class UnitError(ValueError):
    """A unit string that cannot be a value of its key: ``allowed`` says what can."""

    def __init__(self, allowed: str):
        super().__init__(allowed)
        self.allowed = allowed


@dataclass(frozen=True)
class Dim:
    """A key's physical dimension in the model: length^length x time^time (exponents), or
    ``convertible=False`` for a model-only quantity (a mass, a count) that no scale converts.
    ``text`` is how the key reference writes it."""

    text: str
    length: float = 0.0
    time: float = 0.0
    convertible: bool = True
    angle: bool = False  # degrees (pint's angles are dimensionless: checked by name)

    @property
    def needs(self) -> tuple[str, ...]:
        """The scale keys a conversion needs."""
        return tuple(k for k, p in ((LENGTH_SCALE, self.length), (TIME_SCALE, self.time))
                     if p != 0)


def _name(p: float, word: str) -> str:
    p = abs(p)
    if p == 1:
        return word
    return f"{word}^{p:g}" if p != int(p) else f"{word}^{int(p)}"


def dim(length: float = 0.0, time: float = 0.0, text: str | None = None) -> Dim:
    """The :class:`Dim` length^length time^time (``text`` defaults to e.g. ``length / time``)."""
    if text is None:
        up = [_name(p, w) for p, w in ((length, "length"), (time, "time")) if p > 0]
        down = [_name(p, w) for p, w in ((length, "length"), (time, "time")) if p < 0]
        text = " ".join(up) or ("1" if down else "dimensionless")
        if down:
            text += " / " + " ".join(down)
    return Dim(text, float(length), float(time))


DIMENSIONLESS = dim()
LENGTH = dim(1)
TIME = dim(0, 1)
VELOCITY = dim(1, -1)
PER_LENGTH = dim(-1)
PER_TIME = dim(0, -1)
DEGREES = Dim("degrees", angle=True)
COUNT = Dim("count", convertible=False)


def model_only(text: str) -> Dim:
    """A dimension no scale of the scene converts (masses, forces): bare numbers only."""
    return Dim(text, convertible=False)


@functools.cache
def registry():
    """The pint unit registry (created once, on the first unit string)."""
    import pint

    return pint.UnitRegistry()


def parse(text: str):
    """``text`` as a pint Quantity; :class:`UnitError` for anything that is not a number
    with a known unit expression."""
    example = "a quantity such as '20 mm/h', '2.8e-6 m/s', '6 h' or '1.5 m'"
    if len(text) > MAX_TEXT or not _QUANTITY.match(text):
        raise UnitError(f"a number or {example}")
    try:
        q = registry().Quantity(text.strip())
    except Exception as err:  # pint's UndefinedUnitError, DefinitionSyntaxError, ...
        what = str(err).split("\n")[0][:80]
        raise UnitError(f"a number or {example} ({what})") from None
    mag = q.magnitude
    if not isinstance(mag, (int, float)) or not math.isfinite(mag):
        raise UnitError(f"a finite number with its unit ({example})")
    return q


def _dimension_text(q) -> str:
    d = q.dimensionality
    if not d:
        return "dimensionless"
    up = [_name(v, k.strip("[]")) for k, v in d.items() if v > 0]
    down = [_name(v, k.strip("[]")) for k, v in d.items() if v < 0]
    return (" ".join(up) or "1") + (" / " + " ".join(down) if down else "")


def to_model(text: str, d: Dim, scales: dict[str, float | None]) -> float:
    """The model-unit number of the unit string ``text`` for a key of dimension ``d``, with
    ``scales`` = {scene.length_scale: metres, scene.time_scale: seconds} (None: not
    declared). Raises :class:`UnitError` (wrong dimension, unknown unit, a model-only
    dimension) or :class:`MissingScale`."""
    q = parse(text)
    if not d.convertible:
        raise UnitError(f"a number in model units ({d.text}: a dimension that "
                        f"{LENGTH_SCALE} and {TIME_SCALE} do not convert)")
    ureg = registry()
    if d.angle:
        if q.unitless or q.units not in (ureg.degree, ureg.radian, ureg.arcminute,
                                         ureg.arcsecond, ureg.turn):
            raise UnitError(f"a number of degrees or an angle such as '30 deg' (not "
                            f"{str(q.units)!r})")
        return _finite(float(q.to(ureg.degree).magnitude), text)
    target = ureg.meter ** d.length * ureg.second ** d.time
    if q.dimensionality != target.dimensionality:
        raise UnitError(f"a number or a quantity of dimension {d.text} ({text!r} is "
                        f"{_dimension_text(q)})")
    if q.unitless or not d.needs:
        return _finite(float(q.to(target).magnitude), text)
    missing = [k for k in d.needs if scales.get(k) is None]
    if missing:
        raise MissingScale(missing)
    ls, ts = scales[LENGTH_SCALE] or 1.0, scales[TIME_SCALE] or 1.0
    return _finite(float(q.to(target).magnitude) / (ls ** d.length * ts ** d.time), text)


def _finite(x: float, text: str) -> float:
    if not math.isfinite(x):
        raise UnitError(f"a quantity whose value in model units is finite ({text!r} is {x})")
    return x


class MissingScale(UnitError):
    """A unit string whose conversion needs a scale the scene does not declare."""

    def __init__(self, missing: list[str]):
        what = {LENGTH_SCALE: f"{LENGTH_SCALE} (metres per model length unit, e.g. '0.01 m')",
                TIME_SCALE: f"{TIME_SCALE} (seconds per model time unit, e.g. '1 s')"}
        super().__init__("a number in model units, or a quantity in a scene that declares "
                         + " and ".join(what[k] for k in missing))
        self.missing = missing


def scale(text_or_number, unit: str) -> float:
    """A scale key's value in SI (``unit`` ``"m"`` or ``"s"``): a bare number is already in
    it; a string is converted. Raises :class:`UnitError`."""
    if not isinstance(text_or_number, str):
        return float(text_or_number)
    q = parse(text_or_number)
    target = registry().Unit(unit)
    if q.dimensionality != target.dimensionality or q.unitless:
        word = "length" if unit == "m" else "time"
        raise UnitError(f"a number of {'metres' if unit == 'm' else 'seconds'} or a {word} "
                        f"such as {'0.01 m' if unit == 'm' else '1 s'!r} ({text_or_number!r} "
                        f"is {_dimension_text(q)})")
    return _finite(float(q.to(target).magnitude), text_or_number)
