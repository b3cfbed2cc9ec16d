"""Typed parameter errors of the hydrology: a refusal that carries what it refused.

:class:`ParameterError` is the ``ValueError`` every problem class of :mod:`hydro.problems`
raises for a bad parameter. Its message is the human text (``alpha=1.5 is invalid: alpha must
be in (0, 1]``); its attributes say the same for code: ``owner`` (the class, e.g.
``"FractalProblem"``), ``name`` (the parameter), ``value`` and ``allowed`` (what would have
been accepted, e.g. ``"in (0, 1]"``). Callers that re-address an error (the scene loader maps
``("FractalProblem", "rain_duration")`` to ``rain.duration``) read these fields, never the
message text.

:class:`Range` is one entry of a class's range table (``FractalProblem.RANGES``): the interval
a parameter must lie in, readable by documentation generators so the text and the check come
from one place.

:class:`StepFailed` is the ``RuntimeError`` every hydrology backend's core raises when a step
cannot be taken (richards' sub-step did not converge at ``dt_min``, abm's corrector did not
converge or its tridiagonal solve failed); the core's state is its last good one. Drivers
(``coupling``) catch this one class, never a backend's own.

``dem`` has a class of the same shape in ``dem.errors`` (``hydro`` and ``dem`` never import
each other); code that handles both treats any exception with ``owner``, ``name``, ``value``
and ``allowed`` alike.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class ParameterError(ValueError):
    """A parameter outside what its class accepts.

    ``owner``: the class (or function) that refused; ``name``: the parameter; ``value``: the
    value given; ``allowed``: what is allowed, as text (``"a finite number > 0"``).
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
    """The interval ``lo..hi`` of a number (``integer``: an integer); open ends excluded. An
    infinite end is a value only where that end is closed (``hi=inf`` closed: inf allowed)."""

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


class StepFailed(RuntimeError):
    """A backend's step could not be taken; the core keeps its last good state.

    ``time``: the time (t*) the failed step started from, NaN if unknown; ``column``: the base
    column that failed (-1 if none in particular); ``method``: the backend's registry name.
    A backend may raise a subclass carrying more (``hydro.richards.RichardsConvergenceError``).
    """

    def __init__(self, message: str, time: float = math.nan, column: int = -1,
                 method: str = ""):
        super().__init__(message)
        self.time = float(time)
        self.column = int(column)
        self.method = method

    def __reduce__(self):  # picklable (errors cross process boundaries in sweeps)
        return (type(self), (str(self), self.time, self.column, self.method))
