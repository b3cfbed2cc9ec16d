"""The backend registry: every hydrology backend by the name a caller chooses it by.

``METHODS`` maps a name (``method="abm"``) to the module that implements the backend contract
(:class:`hydro.contract.Backend`); a new backend is one module plus one line here.
:func:`backend` loads a module by its name (imported on first use: FiPy and scikit-fem load only
when asked for) and :func:`why_not` says whether it solves a problem. :func:`hydro.solve`,
:class:`hydro.Stepper`, :func:`hydro.methods`, :mod:`hydro.verify` and the scene checks of
``coupling`` all choose their backend here.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from .contract import Backend

METHODS: dict[str, str] = {
    "analytic": "hydro.analytic",
    "abm": "hydro.abm",
    "fipy": "hydro.fipy_fv",
    "skfem": "hydro.skfem_fe",
    "skfem-p2": "hydro.skfem_p2",
    "caputo-abm": "hydro.caputo",
    "richards": "hydro.richards",
    "iverson": "hydro.iverson",
    "srivastava-yeh": "hydro.srivastava_yeh",
}


def backend(method: str) -> Backend:
    """The backend module registered under ``method`` in :data:`METHODS` (ValueError naming
    the valid names if there is none)."""
    if method not in METHODS:
        raise ValueError(f"method={method!r} is invalid: method must be one of {sorted(METHODS)}")
    return cast("Backend", importlib.import_module(METHODS[method]))


def why_not(mod: Backend, problem: Any) -> str | None:
    """None if the backend module ``mod`` solves ``problem``, else the reason: its own
    ``applies(problem)``, or that it has no flux surface (``FLUX_SURFACE``)."""
    why = mod.applies(problem)
    if why is None and getattr(problem, "surface_condition", "value") == "flux" \
            and not mod.FLUX_SURFACE:
        why = ("it has no flux surface condition (surface_condition='flux'; 'abm' and "
               "'caputo-abm' have one)")
    return why


def refuses(mod: Backend, problem: Any, t_eval: Any) -> str | None:
    """The backend's refusal for these output times (its optional ``refuses(problem,
    t_eval)``: too costly or inaccurate there), else None."""
    own = getattr(mod, "refuses", None)
    return None if own is None else own(problem, t_eval)
