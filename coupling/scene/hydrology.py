"""The hydrology of a scene: the problem and backend built from [hydro], [soil] and [rain]
(fractal, fractional or Richards), the keys a backend does not use, and the rain-above-K_s
warning.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np

import hydro
import hydro.rain
from coupling.scene.keys import _SHOWN_AS, SCHEMA, SceneError, _fail, _refusal, _show, log
from coupling.scene.rain import _rainfall


class _Scene(Protocol):
    """What building the hydrology reads and sets of a scene being resolved (a
    :class:`coupling.scene.resolver.Scene`; this module sits below the resolver)."""

    resolved: dict
    extra: dict
    problem: Any
    noise: Any

    @property
    def seed(self) -> int: ...


def _build_hydro(scene: _Scene) -> None:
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


def _given(scene: _Scene, section: str, key: str) -> bool:
    """True when the scene sets ``section.key`` to other than its default (a resolved scene,
    which holds every default, resolves to itself)."""
    table = scene.extra["raw"].get(section, {})
    v = table.get(key) if isinstance(table, dict) else None
    return v is not None and v != SCHEMA[section][key].default


def _check_richards_keys(scene: _Scene) -> None:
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


def _build_richards(scene: _Scene) -> None:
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


def _warn_rain_above_ks(scene: _Scene, rain) -> None:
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


def _check_method(scene: _Scene) -> None:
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
