"""The backend contract as types: what a hydrology backend module provides and what its core
does (SciPy's ``OdeSolver`` in spirit: the backend steps, one driver loops).

A backend is a module (one line in :data:`hydro.registry.METHODS`) that satisfies
:class:`Backend`; :func:`hydro.registry.backend` returns it typed as one, and
``tests/test_hydro_contract.py`` checks every registered module and a core built by each on a
small problem it applies to. The meaning of each member (depths, times, the state's keys) is
in :mod:`hydro.stepper`'s docstring.

Required of the module (:class:`Backend`):

* ``applies(problem) -> str | None``: None if it solves this problem, else why not;
* ``make_core(problem, zstar, z, noises, *, dt, t_end=None, **options) -> Core``;
* ``BATCHED = True``: its core steps every column as one array (the only kind the driver
  steps since the per-column cores went);
* ``EXACT: bool``: no stepping error, the core may jump to any time in one step;
* ``FLUX_SURFACE: bool``: it takes the flux surface (``surface_condition="flux"``).

Optional on the module: ``refuses(problem, t_eval) -> str | None`` (:class:`Refusing`; too
costly or inaccurate at these output times; :func:`hydro.registry.refuses` calls it).

Required of the core (:class:`Core`): ``tstar``, ``theta`` ((nz+1, nbase)), ``step(t1s)``,
``state()``, ``load_state(s)``, ``stats()``. Optional, each its own protocol the drivers test
for: ``check_stability(dtstar, dt)`` (:class:`Stable`), ``balance()`` (:class:`Balanced`),
``theta_at(z)`` (:class:`ExactAt`), ``psi`` and ``nodes`` (:class:`PressureHead`).

A step that fails raises :class:`hydro.StepFailed`; a bad argument raises ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

#: the module attributes every backend defines (the test checks their types: a bool each)
FLAGS = ("BATCHED", "EXACT", "FLUX_SURFACE")


@runtime_checkable
class Core(Protocol):
    """One backend's state of every base column, stepped by the driver."""

    @property
    def tstar(self) -> float:
        """The current time in t* (t* = t^alpha for eq. 2, t otherwise)."""
        ...

    @property
    def theta(self) -> np.ndarray:
        """(nz+1, nbase) water content of the base columns at ``tstar``."""
        ...

    def step(self, t1s: float) -> None:
        """Advance from ``tstar`` to ``t1s`` in one step (raise StepFailed if it cannot)."""
        ...

    def state(self) -> dict[str, Any]:
        """Numpy arrays and Python scalars (no pickle) to continue bit-identically."""
        ...

    def load_state(self, s: dict[str, Any]) -> None:
        """Restore a :meth:`state` of a core built with the same arguments."""
        ...

    def stats(self) -> dict[str, Any]:
        """The backend's own counters for :attr:`hydro.Solution.stats`."""
        ...


@runtime_checkable
class Stable(Protocol):
    """A core with a step-size limit: ``check_stability`` raises ValueError past it."""

    def check_stability(self, dtstar: float, dt: float) -> None: ...


@runtime_checkable
class Balanced(Protocol):
    """A core that keeps the running water balance of its columns
    (:data:`hydro.balance.REPORTED` keys, (nbase,) arrays)."""

    def balance(self) -> dict[str, np.ndarray]: ...


@runtime_checkable
class ExactAt(Protocol):
    """An exact core that evaluates theta of its single column at any physical depths."""

    def theta_at(self, z: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class PressureHead(Protocol):
    """A core that computes the pressure head (the infinite-slope methods): ``psi``
    (nz+1, ncol) at ``nodes`` ((ncol, nz+1) depths of its own)."""

    psi: np.ndarray
    nodes: np.ndarray


@runtime_checkable
class Backend(Protocol):
    """A backend module (modules satisfy protocols: ``hydro.abm`` is a ``Backend``)."""

    BATCHED: bool
    EXACT: bool
    FLUX_SURFACE: bool

    def applies(self, problem: Any) -> str | None: ...

    # make_core(problem, zstar, z, noises, *, dt, t_end=None, **own_options): each backend
    # has its own keywords, so the type says only what it returns; the parameters every one
    # takes are MAKE_CORE_PARAMETERS (checked by tests/test_hydro_contract.py)
    make_core: Callable[..., Core]


#: the parameters every ``make_core`` takes, by name (positional first, then keywords)
MAKE_CORE_PARAMETERS = ("problem", "zstar", "z", "noises", "dt", "t_end")


@runtime_checkable
class Refusing(Protocol):
    """A backend with the optional cost refusal at given output times."""

    def refuses(self, problem: Any, t_eval: np.ndarray) -> str | None: ...
