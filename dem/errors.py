"""Typed parameter errors of the particle model: a refusal that carries what it refused.

:class:`ParameterError` is the ``ValueError`` that ``dem.DEMConfig`` and the ``dem.initial``
builders raise for a bad parameter. Its message is the human text (``DEMConfig.k1=-1.0 is
outside the valid range [0.0, inf)``); its attributes say the same for code: ``owner`` (the
class or builder, e.g. ``"DEMConfig"``, ``"simulation1"``), ``name`` (the field or keyword),
``value`` and ``allowed`` (what would have been accepted, e.g. ``"in [0.0, inf)"``). Callers
that re-address an error (the scene loader maps ``("DEMConfig", "k1")`` to ``dem.k1``) read
these fields, never the message text.

:class:`Range` is one entry of a range table (``dem.config.RANGES``, ``dem.initial.RANGES``,
from ``dem.initial.PARAMETERS``):
the interval a parameter must lie in, readable by documentation generators so the text and
the check come from one place.

``hydro`` has a class of the same shape in ``hydro.errors`` (``dem`` and ``hydro`` never
import each other); code that handles both treats any exception with ``owner``, ``name``,
``value`` and ``allowed`` alike.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class ParameterError(ValueError):
    """A parameter outside what its class accepts.

    ``owner``: the class or builder that refused; ``name``: the parameter; ``value``: the
    value given; ``allowed``: what is allowed, as text (``"in [0.0, inf)"``).
    """

    def __init__(self, message: str, owner: str, name: str, value: object, allowed: str):
        super().__init__(message)
        self.owner = owner
        self.name = name
        self.value = value
        self.allowed = allowed

    def __reduce__(self):  # picklable (errors cross process boundaries in sweeps)
        return (type(self), (str(self), self.owner, self.name, self.value, self.allowed))


class Range(NamedTuple):
    """The interval ``lo..hi`` of a number (``integer``: an integer); open ends excluded."""

    lo: float
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def contains(self, v: float) -> bool:
        """True if ``v`` (a real number) lies in the interval (NaN never does)."""
        ok_lo = v > self.lo if self.lo_open else v >= self.lo
        ok_hi = v < self.hi if self.hi_open else v <= self.hi
        return bool(ok_lo and ok_hi)

    def text(self) -> str:
        """The interval as ``[0.0, inf)``."""
        return (f"{'(' if self.lo_open else '['}{self.lo}, {self.hi}"
                f"{')' if self.hi_open else ']'}")
