"""``hydro.rtol`` / ``hydro.atol`` of a scene: the hydrology resolution chosen by a tolerance.

With either key the scene's ``hydro.nz`` and ``hydro.dt`` are not given but chosen: by
:func:`hydro.solve` ``(problem, t_end, method=hydro.method, rtol=, atol=)`` on the scene's
column problem (``Scene.problem``: the column without the noise of ``hydro.noise`` and with
k = 1, the base column every k(x, y) column scales) up to the hydrology's end (``hydro.t_end``;
coupled: ``(dem.steps + coupling.exchange_interval) x dem.dt``, the run's one-exchange
look-ahead included). The run's :class:`hydro.Stepper` is then built at that ``nz`` and at the
step in t* of the finest level the driver kept (its lattice: ``t_end**p / n`` with ``n`` the
level's uniform steps, the node next to the rain's end moved onto it, as
:func:`hydro.grid.make_grid`). An exact backend (``analytic``) has no stepping error: only
``nz`` is chosen and ``hydro.dt`` keeps its default (the output cadence of a hydrology run).

The resolved scene records ``hydro.nz = hydro.dt = None`` (chosen, not given: the resolved
scene resolves to itself) and :attr:`Scene.extra` holds ``"hydro_resolution"`` (the nz, dt
the run uses) and ``"hydro_tolerance"`` (the block of ``summary.json``: :func:`choose`). A
scene that gives ``hydro.nz`` or ``hydro.dt`` together with a tolerance is refused naming both
keys, before anything is solved; so is an explicit ``hydro.corrector``. Without a tolerance
``hydro.rtol`` / ``hydro.atol`` are left out of the resolved scene (the fixed-resolution scenes,
their summaries and checkpoints stay byte for byte what they were).

The choice is computed once per process for the same problem, method, end and tolerance (a
scene resolves again for ``--set``, ``--steps`` and ``--resume``).
"""

from __future__ import annotations

import copy
import logging
import math
import warnings
from typing import Any

from coupling.scene.keys import SceneError, _fail, _show
from coupling.scene.machine import _hydro_run_end

log = logging.getLogger(__name__)

_CHOSEN: dict[tuple, dict[str, Any]] = {}
"""The blocks chosen in this process, by (problem, method, t_end, rtol, atol, options)."""


def given(h: dict) -> bool:
    """True when the resolved ``[hydro]`` table asks for a tolerance."""
    return h.get("rtol") is not None or h.get("atol") is not None


def _tolerance_text(h: dict) -> str:
    parts = [f"hydro.{k}={_show(h[k])}" for k in ("rtol", "atol") if h.get(k) is not None]
    return " and ".join(parts)


def check_keys(raw: dict, h: dict) -> None:
    """Refuse ``hydro.nz`` / ``hydro.dt`` given with a tolerance (naming both keys) and an
    explicit corrector; cheap, before the problem is built."""
    if not given(h):
        return
    table = raw.get("hydro", {})
    table = table if isinstance(table, dict) else {}
    tol = _tolerance_text(h)
    for k in ("nz", "dt"):
        if table.get(k) is not None:
            raise _fail(f"hydro.{k}", h[k], f"left out with {tol}: the tolerance chooses "
                        "hydro.nz and hydro.dt (give hydro.rtol / hydro.atol or hydro.nz / "
                        "hydro.dt, not both)")
    if h["corrector"] != "solve":
        raise _fail("hydro.corrector", h["corrector"], f"'solve' with {tol} (the tolerance "
                    "refines hydro.dt past the explicit correctors' stability limit)")


def choose(scene: Any, mode: str, recheck) -> None:
    """Choose the resolution of a tolerance scene (module docstring) and record it in
    ``scene.extra``; ``recheck(res)`` runs the resolver's step and memory checks on a copy of
    the resolved scene holding the chosen ``nz``, ``dt``. Refusals name ``hydro.rtol`` (or
    ``hydro.atol``)."""
    res = scene.resolved
    h = res["hydro"]
    if not given(h):
        # not in the resolved scene either: summary.json and the checkpoints' scene of a
        # fixed resolution stay what they were (older runs still --resume)
        h.pop("rtol", None)
        h.pop("atol", None)
        return
    import hydro
    from hydro.registry import backend
    from hydro.stepper import time_power
    from hydro.tolerance import ToleranceWarning

    key_name = "hydro.rtol" if h["rtol"] is not None else "hydro.atol"
    t_end = float(_hydro_run_end(res, mode))
    method = h["method"]
    # richards: the solver controls the run's Stepper gets (coupling.run.exchange.
    # richards_options, the layer above this one)
    options = ({"iteration": h.get("iteration", "newton"), "max_iter": h.get("max_iter", 25),
                **({"dt_min": h["dt_min"]} if h.get("dt_min") is not None else {})}
               if method == "richards" else {})
    cache_key = (repr(scene.problem), method, t_end, h["rtol"], h["atol"],
                 tuple(sorted(options.items())))
    block = _CHOSEN.get(cache_key)
    if block is None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ToleranceWarning)
            try:
                sol = hydro.solve(scene.problem, t_end, method=method, rtol=h["rtol"],
                                  atol=h["atol"], **options)
            except (ValueError, FloatingPointError) as err:
                raise SceneError(f"{key_name}={_show(h[key_name.split('.')[1]])} is invalid: "
                                 f"hydro.solve(..., method={method!r}) to this tolerance up "
                                 f"to t={t_end:g} failed: {err}") from None
        st = sol.stats
        exact = bool(backend(method).EXACT)
        n = max(1, int(round(t_end / float(st["dt"]))))
        dt_star = None if exact else float(t_end ** time_power(scene.problem) / n)
        block = {
            "rtol": st["rtol"] if h["rtol"] is not None else None,
            "atol": float(st["atol"]),
            "atol_given": h["atol"] is not None,
            "method": method,
            "t_end": t_end,
            "problem": "the scene's column: no hydro.noise, k = 1",
            "error_estimate": float(st["error_estimate"]),
            "error_ratio": float(st["error_ratio"]),
            "tolerance_met": bool(st["tolerance_met"]),
            "nz": int(st["nz"]),
            "dt": dt_star,
            "steps": None if exact else n,
            "solve_dt": float(st["dt"]),
            "levels": [{"nz": int(lv["nz"]), "dt": float(lv["dt"]), "steps": int(lv["steps"]),
                        "wall_time": float(lv["wall_time"]),
                        "estimate": lv.get("estimate")} for lv in st["refinements"]],
            "wall_time": float(st["wall_time"]),
            "warning": next((str(w.message) for w in caught
                             if issubclass(w.category, ToleranceWarning)), None),
        }
        _CHOSEN[cache_key] = block
        log.info("%s: hydrology resolution nz=%d dt=%s (estimate %.3g, %s) in %.2f s",
                 _tolerance_text(h), block["nz"], block["dt"], block["error_estimate"],
                 "met" if block["tolerance_met"] else "NOT met", block["wall_time"])
    if block["warning"] is not None:
        log.warning("%s: %s", _tolerance_text(h), block["warning"])
    nz = block["nz"]
    dt = h["dt"] if block["dt"] is None else block["dt"]
    trial = copy.deepcopy(res)
    trial["hydro"].update(nz=nz, dt=dt)
    try:
        recheck(trial)
    except SceneError as err:
        raise SceneError(f"{key_name}={_show(h[key_name.split('.')[1]])} is invalid: the "
                         f"resolution it chooses (hydro.nz={nz}, hydro.dt={dt:.6g}) is "
                         f"refused: {err}") from None
    if method == "richards" and h.get("dt_min") is not None and h["dt_min"] > dt:
        raise _fail("hydro.dt_min", h["dt_min"], f"<= the hydro.dt = {dt:.6g} chosen by "
                    f"{_tolerance_text(h)}")
    if not math.isfinite(dt) or dt <= 0:  # (a level's step is finite and > 0)
        raise AssertionError(dt)
    h["nz"] = None
    h["dt"] = None
    scene.extra["hydro_resolution"] = {"nz": nz, "dt": dt}
    scene.extra["hydro_tolerance"] = copy.deepcopy(block)
