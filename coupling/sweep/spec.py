"""Parameter sweeps: one TOML sweep file, many runs of a scene, on ``dask.distributed``.

A sweep file names a base scene and the scene keys to vary (their dotted names)::

    [sweep]
    scene = "simulation1"        # packaged name, or a path relative to the sweep file
    mode = "grid"                # "grid" (cartesian product) | "zip" | "random"
    samples = 16                 # random only (required there)
    seed = 0                     # random only
    collect = ["steps", "scene.hydro.method"]  # more summary values into results.csv
    keep_runs = false            # keep each point's run folder (its summary is always kept)

    [set]                        # fixed overrides of every point
    "dem.steps" = 2000

    [vary]
    "hydro.alpha" = [0.5, 0.75, 1.0]             # explicit values
    "dem.slope_deg" = { linspace = [40, 70, 4] }  # start, stop, num
    "hydro.D" = { logspace = [0, 2, 3] }          # 10**start .. 10**stop, num
    "scene.seed" = { range = [0, 8] }             # integers start .. stop - 1 [, step]
    # random mode: { uniform = [lo, hi] }, { loguniform = [lo, hi] },
    #              { randint = [lo, hi] } (both ends included), { choice = [v, ...] }

``grid`` runs the cartesian product of the lists (the last key varies fastest), ``zip`` the
lists side by side (they must have the same length), ``random`` draws ``samples`` points, each
key from its own generator seeded by ``sweep.seed`` and the key's name (so adding a key does not
change the others' draws, and more samples extend the same sequence). The file is validated like
a scene: unknown keys and bad values are refused with a :class:`SweepError` naming
``sweep.<key>`` or ``vary."<scene key>"`` (a ``collect`` path must be one a run's summary
holds: :func:`collect_paths`); then every point's scene is resolved (:mod:`coupling.scene.keys`)
before anything runs, a bad point refused with its index and the key (at most
:data:`MAX_POINTS` points, milliseconds each).

:class:`Sweep` runs the points on an embedded ``LocalCluster`` (one single-threaded worker
process per usable core by default, more ``workers`` capped at the usable cores; no
dashboard), on an existing Dask cluster (``scheduler=ADDRESS``, connected to within
:data:`CONNECT_TIMEOUT_S` before anything is written), or serially in this process
(``workers=0``). The sweep directory holds::

    DIR/sweep.toml                the sweep file (a copy; --resume refuses a different one)
    DIR/points.json               every point's varied values and the fixed overrides
    DIR/results.csv               one row per point (rewritten atomically as points finish)
    DIR/points/NNNN/summary.json  each point's summary.json (always)
    DIR/points/NNNN/run/          its run folder (only with keep_runs)

A point that diverges or fails is a row with its status and message. ``resume=True`` runs only
the points without a ``completed`` summary (after checking that each one's scene is the point's);
Ctrl-C (``KeyboardInterrupt``) cancels what is left and writes ``results.csv`` with what
finished, so the sweep can be resumed.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import logging
import math
import os
import queue
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coupling.io import output, rundir
from coupling.io.output import versions
from coupling.io.rundir import RunDirError
from coupling.scene.files import loads_scene, loads_toml, packaged_scenes, scene_text
from coupling.scene.keys import (
    MAX_SCENE_BYTES,
    SCHEMA,
    SceneError,
    _show,
    dem_keys,
    demconfig_class,
    key_path,
    particle_keys,
)
from coupling.sweep.worker import run_point

log = logging.getLogger(__name__)

__all__ = ["Sweep", "SweepError", "SweepSpec", "load_sweep", "loads_sweep", "run_sweep",
           "RESULT_COLUMNS", "SUMMARY_KEYS"]

SWEEP_MODES = ("grid", "zip", "random")
LIST_FORMS = ("linspace", "logspace", "range")
RANDOM_FORMS = ("uniform", "loguniform", "randint", "choice")
SECTIONS = ("sweep", "set", "vary")
MAX_POINTS = 10_000
"""Most points of one sweep. Each point's scene is resolved before anything runs, about 2 ms
a point for the packaged scenes and 8 ms for the terrain example (which reads its grids
again for every point), measured on this project's 2-core VM: 10 000 points take 20 to 80 s,
shown by a progress bar; 100 000 took about 5 minutes, silently."""
SUMMARY_KEYS = ("scene", "versions", "first_trigger_time", "triggered_fraction",
                "final_mean_velocity", "steps", "time", "wall_time", "hydro_wall_time",
                "exchanges", "n_particles", "status", "message", "dem_config", "mode",
                "resumed_from", "warnings", "dem_workers", "water_balance", "left_domain")
"""The keys of a run's ``summary.json`` (what ``sweep.collect`` may name; dotted paths reach
into ``scene``, ``versions``, ``dem_config`` and ``water_balance``, e.g.
``water_balance.totals.runoff``; ``left_domain`` only in terrain runs; ``warnings`` the
run's one-line warnings, ``dem_workers`` the steps the threads path ran with all threads or
one, ``dem.workers``)."""
BALANCE_TERMS = ("offered", "infiltrated", "runoff", "drained", "source", "clipped",
                 "nonconservative", "storage", "storage_change", "closure",
                 "storage_physical_change", "physical_departure")
"""The water-balance terms a run's summary may hold under ``water_balance.totals`` and
``water_balance.per_column`` (:data:`hydro.balance.REPORTED` and the physical-space ones of
the Caputo backends, :meth:`hydro.abm`); ``totals`` has ``closure_relative_max``,
``per_column`` ``closure_relative``."""
CONNECT_TIMEOUT_S = 4.0  # an existing scheduler must answer within this, before anything is
# written into the sweep directory
RESULT_COLUMNS = ("status", "message", "first_trigger_time", "triggered_fraction",
                  "final_mean_velocity_x", "final_mean_velocity_y", "final_mean_velocity_z",
                  "wall_time")
"""The columns of ``results.csv`` after ``point`` and the varied keys (then ``collect``)."""
PENDING = "pending"
ERROR = "error"
WRITE_EVERY_S = 1.0  # results.csv is rewritten at most this often while points finish


class SweepError(SceneError):
    """An invalid sweep file: the message names ``sweep.<key>`` or ``vary."<key>"``, the value
    and what is allowed (a :class:`~coupling.scene.keys.SceneError`, so a ``ValueError``)."""


def _bad(path: str, value: Any, allowed: str) -> SweepError:
    return SweepError(f"{path}={_show(value)} is invalid: {path} must be {allowed}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _is_num(v) and math.isfinite(v)


# ------------------------------------------------------------------------------------------
# the sweep file
# ------------------------------------------------------------------------------------------
@dataclass
class SweepSpec:
    """A validated sweep file: its points as dotted overrides (see the module docstring)."""

    text: str  # the sweep file as read
    source: str  # where it was read from
    scene: str  # sweep.scene as written
    scene_text: str  # the base scene's TOML text
    scene_source: str  # where the base scene was read from
    mode: str
    samples: int | None
    seed: int
    collect: list[str]
    keep_runs: bool
    fixed: dict[str, Any]  # [set]
    vary: dict[str, Any]  # [vary], the specs as written
    keys: list[str]  # the varied keys, in file order
    points: list[dict[str, Any]]  # each point's varied values
    scenes: list[Any] = field(default_factory=list, repr=False)  # filled by resolve_points

    def overrides(self, i: int) -> dict[str, Any]:
        """Every dotted override of point ``i``: the fixed ones, then its varied values."""
        return {**self.fixed, **self.points[i]}

    def resolve_points(self, progress: Callable[[int, int], None] | None = None) -> list[Any]:
        """Resolve every point's scene (:class:`coupling.scene.resolver.Scene`), refusing the first
        bad
        one with its index, its values and the scene's own message naming the key.

        ``progress(done, total)`` is called after each point (resolving takes milliseconds
        a point: :data:`MAX_POINTS`). Points with the same overrides (repeated random
        draws) share one resolved scene."""
        t0 = time.perf_counter()
        base = loads_scene(self.scene_text, self.scene_source)
        n = len(self.points)
        scenes = []
        seen: dict[str, Any] = {}
        for i in range(n):
            ov = self.overrides(i)
            key = repr(list(ov.items()))
            if key not in seen:
                try:
                    seen[key] = base.with_overrides(ov)
                except SceneError as err:
                    vals = ", ".join(f"{k}={_show(v, 40)}" for k, v in self.points[i].items())
                    raise SweepError(f"point {i} ({vals}): {err}") from err
            scenes.append(seen[key])
            if progress is not None:
                progress(i + 1, n)
        self.scenes = scenes
        log.info("resolved %d points (%d distinct scenes) in %.1f s", n, len(seen),
                 time.perf_counter() - t0)
        return scenes


def known_scene_keys() -> dict[str, set[str]]:
    """Section -> the keys a scene may have there (``[particles]`` of every kind)."""
    out = {sec: set(keys) for sec, keys in SCHEMA.items()}
    for kind in SCHEMA["particles"]["kind"].choices:
        out["particles"] |= set(particle_keys(kind))
    out["dem"] |= set(dem_keys())
    return out


def _flat_keys(table: dict, section: str) -> dict[str, Any]:
    """``[set]`` / ``[vary]`` as dotted key -> value: ``"hydro.alpha" = ...`` or the nested
    form TOML makes of a bare ``hydro.alpha = ...``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if "." not in k and isinstance(v, dict) and not _looks_like_spec(v):
            for sub, x in v.items():
                out[f"{k}.{sub}"] = x
        else:
            out[k] = v
    for k, v in out.items():
        _check_scene_key(section, k, v)
    return out


def _looks_like_spec(v: dict) -> bool:
    return len(v) == 1 and next(iter(v)) in LIST_FORMS + RANDOM_FORMS


def _check_scene_key(section: str, key: str, value: Any) -> None:
    path = key_path(section, key)
    sec, _, name = key.partition(".")
    known = known_scene_keys()
    if not sec or not name or "." in name:
        raise SweepError(f"{path}={_show(value)} is invalid: {section} keys are dotted scene "
                         'keys SECTION.KEY, e.g. "hydro.alpha"')
    if sec not in known:
        raise SweepError(f"{path}={_show(value)} is invalid: unknown scene section [{sec}]; "
                         f"allowed sections: {list(SCHEMA)}")
    if name not in known[sec]:
        raise SweepError(f"{path}={_show(value)} is invalid: unknown scene key {key}; allowed "
                         f"keys in [{sec}]: {sorted(known[sec])}")


def _values(path: str, spec: Any, mode: str) -> list[Any] | tuple[str, list]:
    """The values of one ``[vary]`` entry: a list (grid / zip), or (form, args) (random)."""
    lists = "an array of values, { linspace = [start, stop, num] }, { logspace = [start, " \
            "stop, num] } or { range = [start, stop] / [start, stop, step] }"
    randoms = "{ uniform = [lo, hi] }, { loguniform = [lo, hi] }, { randint = [lo, hi] } or " \
              "{ choice = [value, ...] }"
    if mode == "random":
        if not (isinstance(spec, dict) and _looks_like_spec(spec)
                and next(iter(spec)) in RANDOM_FORMS):
            raise _bad(path, spec, f"{randoms} in sweep.mode = \"random\"")
    elif isinstance(spec, list):
        if not spec:
            raise _bad(path, spec, "a non-empty array of values")
        return list(spec)
    elif not (isinstance(spec, dict) and _looks_like_spec(spec)
              and next(iter(spec)) in LIST_FORMS):
        if isinstance(spec, dict) and _looks_like_spec(spec):
            raise _bad(path, spec, f"{lists} in sweep.mode = {mode!r} (random draws need "
                       'sweep.mode = "random")')
        raise _bad(path, spec, lists)
    form, args = next(iter(spec.items()))
    fpath = f"{path}.{form}"
    if form in ("linspace", "logspace"):
        if not (isinstance(args, list) and len(args) == 3 and _finite(args[0])
                and _finite(args[1]) and _is_int(args[2]) and 1 <= args[2] <= MAX_POINTS):
            raise _bad(fpath, args, f"[start, stop, num]: finite numbers start, stop and an "
                       f"integer num in [1, {MAX_POINTS}]")
        if form == "logspace" and max(abs(args[0]), abs(args[1])) > 300:
            raise _bad(fpath, args, "[start, stop, num] with exponents in [-300, 300]")
        fn = np.linspace if form == "linspace" else np.logspace
        return [float(x) for x in fn(float(args[0]), float(args[1]), int(args[2]))]
    if form == "range":
        if not (isinstance(args, list) and len(args) in (2, 3) and all(map(_is_int, args))
                and (len(args) == 2 or args[2] != 0)):
            raise _bad(fpath, args, "[start, stop] or [start, stop, step]: integers, step != 0")
        r = range(*args)
        if not 1 <= len(r) <= MAX_POINTS:
            raise _bad(fpath, args, f"a range of 1 to {MAX_POINTS} integers (start, "
                       "start + step, ... before stop)")
        return list(r)
    if form in ("uniform", "loguniform", "randint"):
        ok_type = _is_int if form == "randint" else _finite
        if not (isinstance(args, list) and len(args) == 2 and all(map(ok_type, args))
                and args[0] <= args[1]):
            what = "integers" if form == "randint" else "finite numbers"
            raise _bad(fpath, args, f"[lo, hi]: {what} with lo <= hi")
        if form == "loguniform" and args[0] <= 0:
            raise _bad(fpath, args, "[lo, hi] with 0 < lo <= hi")
        return (form, list(args))
    # choice
    if not (isinstance(args, list) and args):
        raise _bad(fpath, args, "a non-empty array of values")
    return (form, list(args))


def _draw(key: str, form: str, args: list, samples: int, seed: int) -> list[Any]:
    """``samples`` draws of one key from a generator seeded by (seed, crc32(key))."""
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
    if form == "uniform":
        return [float(x) for x in rng.uniform(float(args[0]), float(args[1]), samples)]
    if form == "loguniform":
        lo, hi = math.log(args[0]), math.log(args[1])
        return [float(math.exp(x)) for x in rng.uniform(lo, hi, samples)]
    if form == "randint":
        return [int(x) for x in rng.integers(args[0], args[1], samples, endpoint=True)]
    idx = rng.integers(0, len(args), samples)
    return [args[int(i)] for i in idx]


def expand(mode: str, vary: dict[str, Any], samples: int | None = None,
           seed: int = 0) -> list[dict[str, Any]]:
    """The points (dicts of varied dotted key -> value) of a validated ``[vary]``."""
    values = {k: _values(key_path("vary", k), spec, mode) for k, spec in vary.items()}
    keys = list(values)
    if mode == "grid":
        n = math.prod(len(v) for v in values.values())
        if n > MAX_POINTS:
            raise SweepError(f"vary={_show(keys)} is invalid: the grid has {n} points, more "
                             f"than a sweep may have ({MAX_POINTS})")
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*values.values())]
    if mode == "zip":
        n = len(values[keys[0]])
        for k in keys[1:]:
            if len(values[k]) != n:
                path = key_path("vary", k)
                raise SweepError(f"{path}={_show(vary[k])} is invalid: in sweep.mode = \"zip\" "
                                 f"every key has as many values as the first "
                                 f"({key_path('vary', keys[0])}: {n}); {path} has "
                                 f"{len(values[k])}")
        return [{k: values[k][i] for k in keys} for i in range(n)]
    drawn = {k: _draw(k, form, args, int(samples), seed) for k, (form, args) in values.items()}
    return [{k: drawn[k][i] for k in keys} for i in range(int(samples))]


def collect_paths() -> dict[str, set[str] | None]:
    """What a run's summary can hold under each summary key: the dotted paths below it that
    ``sweep.collect`` may name (``None``: a plain value, nothing below it)."""
    import dataclasses


    nested = {k: None for k in SUMMARY_KEYS}
    nested["versions"] = set(versions())
    dem = {f.name for f in dataclasses.fields(demconfig_class())}
    dem |= {f"terrain.{k}" for k in ("x0", "y0", "cellsize", "nx", "ny", "nodata")}
    nested["dem_config"] = dem
    scene: set[str] = set()
    for sec, keys in known_scene_keys().items():
        scene |= {sec, *(f"{sec}.{k}" for k in keys)}
    nested["scene"] = scene
    terms = set(BALANCE_TERMS)
    nested["water_balance"] = {"variables", "surface", "columns", "totals", "per_column",
                               *(f"totals.{t}" for t in (*terms, "closure_relative_max")),
                               *(f"per_column.{t}" for t in (*terms, "closure_relative"))}
    return nested


def _below(head: str, rest: str, paths: set[str]) -> str:
    """What ``head.rest`` (not in ``paths``) could be: the valid keys below its longest valid
    prefix (a few of them)."""
    parts = rest.split(".")
    rel = next((".".join(parts[:j]) for j in range(len(parts) - 1, 0, -1)
                if ".".join(parts[:j]) in paths), "")
    known = f"{head}.{rel}" if rel else head
    kids = sorted(p for p in paths if (p.startswith(rel + ".") and "." not in p[len(rel) + 1:]
                                       if rel else "." not in p))
    if not kids:
        return f"a path a run's summary holds: {known} is a value, with no keys below it"
    shown = [f"{head}.{k}" for k in kids]
    more = f", ... ({len(shown)} in all)" if len(shown) > 10 else ""
    return f"a path a run's summary holds; below {known}: {', '.join(shown[:10])}{more}"


def _check_collect(value: Any) -> list[str]:
    if not isinstance(value, list):
        raise _bad("sweep.collect", value, "an array of summary keys")
    out = []
    nested = None
    for i, name in enumerate(value):
        path = f"sweep.collect[{i}]"
        head, _, rest = name.partition(".") if isinstance(name, str) else (None, "", "")
        if head not in SUMMARY_KEYS:
            raise _bad(path, name, f"a summary key, one of {list(SUMMARY_KEYS)} (dotted to "
                       "reach into scene, versions, dem_config, water_balance: "
                       "\"scene.hydro.method\")")
        if "." in name and head not in ("scene", "versions", "dem_config", "water_balance"):
            raise _bad(path, name, "a dotted path only into scene, versions, dem_config or "
                       "water_balance")
        if "." in name:
            nested = nested or collect_paths()
            if rest not in nested[head]:
                raise _bad(path, name, _below(head, rest, nested[head]))
        if name not in out:
            out.append(name)
    return out


def loads_sweep(text: str, source: str = "", base_dir: Path | str | None = None) -> SweepSpec:
    """Parse and validate sweep TOML ``text``; ``sweep.scene`` paths are relative to
    ``base_dir`` (default: the directory of ``source``, else the working directory). Every
    point is listed, not yet resolved (:meth:`SweepSpec.resolve_points`)."""
    where = source or "<text>"
    raw = loads_toml(text, "sweep", where, SweepError)
    for sec in raw:
        if sec not in SECTIONS:
            p = key_path(sec)
            raise SweepError(f"{p}={_show(raw[sec])} is invalid: unknown section [{p}]; "
                             f"allowed sections: {list(SECTIONS)}")
        if not isinstance(raw[sec], dict):
            raise _bad(sec, raw[sec], f"a table ([{sec}])")
    sw = raw.get("sweep", {})
    allowed = ("scene", "mode", "samples", "seed", "collect", "keep_runs")
    for k in sw:
        if k not in allowed:
            p = key_path("sweep", k)
            raise SweepError(f"{p}={_show(sw[k])} is invalid: unknown key {p}; allowed keys "
                             f"in [sweep]: {list(allowed)}")
    if "scene" not in sw:
        raise SweepError("sweep.scene=None is invalid: sweep.scene must be given: a packaged "
                         "scene name or a scene file (relative to the sweep file)")
    scene = sw["scene"]
    if not isinstance(scene, str) or not scene:
        raise _bad("sweep.scene", scene, "a packaged scene name or a scene file path")
    mode = sw.get("mode", "grid")
    if mode not in SWEEP_MODES:
        raise _bad("sweep.mode", mode, f"one of {list(SWEEP_MODES)}")
    samples = sw.get("samples")
    seed = sw.get("seed", 0)
    if mode == "random":
        if samples is None:
            raise SweepError('sweep.samples=None is invalid: sweep.mode = "random" needs '
                             f"sweep.samples, an integer in [1, {MAX_POINTS}]")
        if not _is_int(samples) or not 1 <= samples <= MAX_POINTS:
            raise _bad("sweep.samples", samples, f"an integer in [1, {MAX_POINTS}]")
        if not _is_int(seed) or not 0 <= seed <= 2**32 - 1:
            raise _bad("sweep.seed", seed, "an integer in [0, 2**32 - 1]")
    else:
        for k in ("samples", "seed"):
            if k in sw:
                raise _bad(f"sweep.{k}", sw[k], f'left out in sweep.mode = {mode!r} (it is for '
                           'sweep.mode = "random")')
    collect = _check_collect(sw.get("collect", []))
    keep = sw.get("keep_runs", False)
    if not isinstance(keep, bool):
        raise _bad("sweep.keep_runs", keep, "true or false")

    fixed = _flat_keys(raw.get("set", {}), "set")
    vary = _flat_keys(raw.get("vary", {}), "vary")
    if not vary:
        raise SweepError("vary={} is invalid: [vary] must name at least one scene key to vary")
    for k in vary:
        if k in fixed:
            raise SweepError(f"{key_path('vary', k)}={_show(vary[k])} is invalid: {k} is also "
                             f"in [set]; a key is either fixed or varied")
    points = expand(mode, vary, samples, seed)

    if base_dir is None:
        base_dir = Path(source).parent if source else Path.cwd()
    cand = Path(base_dir) / scene
    try:
        found = cand.exists()
    except (OSError, ValueError):
        found = False
    # a file beside the sweep file, else a packaged name, else the path (the refusal names it)
    ref = cand if found or scene.removesuffix(".toml") not in packaged_scenes() else scene
    try:
        stext, ssource = scene_text(ref)
    except SceneError as err:
        raise SweepError(f"sweep.scene={scene!r} is invalid: {err}") from err
    return SweepSpec(text=text, source=where, scene=scene, scene_text=stext,
                     scene_source=ssource, mode=mode, samples=samples if mode == "random"
                     else None, seed=seed, collect=collect, keep_runs=keep, fixed=fixed,
                     vary=vary, keys=list(vary), points=points)


def load_sweep(path: Path | str) -> SweepSpec:
    """Read and validate a sweep file (see :func:`loads_sweep`)."""
    p = Path(path)
    try:
        if not p.is_file():
            raise SweepError(f"sweep={str(p)!r} is invalid: "
                             + ("not a regular file" if p.exists() else "no such file"))
        if p.stat().st_size > MAX_SCENE_BYTES:
            raise SweepError(f"sweep={str(p)!r} is invalid: more than {MAX_SCENE_BYTES} bytes")
        data = p.read_bytes()
    except OSError as err:
        raise SweepError(f"sweep={str(p)!r} is invalid: cannot be read "
                         f"({err.strerror or err})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SweepError(f"sweep={str(p)!r} is invalid: not UTF-8 text (byte "
                         f"0x{data[err.start]:02x} at offset {err.start})") from None
    return loads_sweep(text.removeprefix("\ufeff"), str(p), p.parent)


# ------------------------------------------------------------------------------------------
# rows of results.csv
# ------------------------------------------------------------------------------------------
def _lookup(summary: dict, dotted: str) -> Any:
    cur: Any = summary
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def point_row(index: int, values: dict[str, Any], summary: dict | None,
              collect: list[str]) -> dict[str, Any]:
    """The ``results.csv`` row of point ``index`` from its summary (``None``: pending)."""
    s = summary or {"status": PENDING, "message": ""}
    row: dict[str, Any] = {"point": index, **values}
    row["status"] = s.get("status")
    row["message"] = s.get("message", "")
    row["first_trigger_time"] = s.get("first_trigger_time")
    row["triggered_fraction"] = s.get("triggered_fraction")
    v = s.get("final_mean_velocity")
    v = v if isinstance(v, list) and len(v) == 3 else [None] * 3
    row["final_mean_velocity_x"], row["final_mean_velocity_y"], row["final_mean_velocity_z"] = v
    row["wall_time"] = s.get("wall_time")
    for c in collect:
        if c not in row:
            row[c] = _lookup(s, c)
    return row


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))  # read back bit for bit
    if isinstance(v, str):
        return v
    return json.dumps(output._json_safe(v))


def results_csv(rows: list[dict[str, Any]], columns: list[str]) -> bytes:
    """``results.csv`` text: a header and one line per row (floats as ``repr``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue().encode()


def read_results(path: Path | str) -> list[dict[str, str]]:
    """The rows of a ``results.csv`` as dicts of strings (empty cell: ``""``)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------------
# running a sweep
# ------------------------------------------------------------------------------------------
ProgressFn = Callable[[int, int, dict], None]


class Sweep:
    """The points of ``spec`` run into the sweep directory ``out_dir``.

    ``workers``: size of the embedded ``LocalCluster`` (default and most: the usable cores,
    a larger number is capped with a warning; one single-threaded worker process each);
    ``0`` runs the points one after the other in this process, without Dask.
    ``scheduler``: the address of an existing Dask scheduler to submit to instead (its
    workers need rainslide installed; with ``keep_runs`` they write the run folders into
    ``out_dir``, so it must be a shared filesystem; otherwise only the client writes).
    ``progress(done, total, info)`` is called as points finish and about once a second, with
    ``info`` = ``{"running", "failed", "skipped"}`` counts.
    """

    def __init__(self, spec: SweepSpec, out_dir: Path | str, *, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False,
                 progress: ProgressFn | None = None):
        if workers is not None and (not _is_int(workers) or workers < 0):
            raise SweepError(f"workers={workers!r} is invalid: workers must be an integer >= 0 "
                             "(0: run the points in this process)")
        if scheduler is not None and workers is not None:
            raise SweepError(f"workers={workers!r} is invalid: give either workers (the "
                             "embedded cluster) or scheduler (an existing one), not both")
        if scheduler is None and workers:
            workers = capped_workers(workers)
        self.spec = spec
        self.out = Path(out_dir)
        self.workers = workers
        self.scheduler = scheduler
        self.resume = resume
        self.progress = progress
        n = len(spec.points)
        self.width = max(4, len(str(n - 1)))
        self.summaries: list[dict | None] = [None] * n
        self.workers_used: list[str | None] = [None] * n
        self.columns = ["point", *spec.keys, *RESULT_COLUMNS,
                        *[c for c in spec.collect if c not in RESULT_COLUMNS]]
        self._last_write = -math.inf
        self._external = None  # the client of an existing scheduler, while executing

    # --------------------------------------------------------------------------------------
    def point_dir(self, i: int) -> Path:
        """``DIR/points/NNNN`` of point ``i``."""
        return self.out / "points" / f"{i:0{self.width}d}"

    def rows(self) -> list[dict[str, Any]]:
        """The current ``results.csv`` rows (pending points included)."""
        return [point_row(i, self.spec.points[i], self.summaries[i], self.spec.collect)
                for i in range(len(self.spec.points))]

    def write_results(self) -> None:
        """Rewrite ``DIR/results.csv`` atomically."""
        output.atomic_write_bytes(self.out / "results.csv",
                                  results_csv(self.rows(), self.columns))
        self._last_write = time.monotonic()

    # --------------------------------------------------------------------------------------
    def execute(self) -> dict[str, Any]:
        """Validate every point, prepare the directory, run the points that are left and
        return ``{"status": "completed" | "interrupted", "points", "ran", "skipped",
        "counts" (status -> points), "wall_time", "results"}``. Raises
        :class:`SweepError` for a bad point and :class:`RunDirError` for a directory that
        cannot be used as asked."""
        t0 = time.perf_counter()
        scenes = self.spec.scenes or self.spec.resolve_points()
        # an existing scheduler answers before anything is written into the directory
        self._external = self._connect() if self.scheduler is not None else None
        try:
            return self._execute(scenes, t0)
        finally:
            if self._external is not None:
                self._external.close()
                self._external = None

    def _execute(self, scenes: list[Any], t0: float) -> dict[str, Any]:
        rundir.check_out_dir(self.out)
        with rundir.RunDirLock(self.out, "sweep"):
            skipped = self._prepare(scenes)
            todo = [i for i in range(len(scenes)) if i not in skipped]
            self.write_results()
            log.info("sweep %s: %d points, %d to run, %d completed before", self.spec.source,
                     len(scenes), len(todo), len(skipped))
            self._done = len(skipped)
            self._failed = 0
            self._skipped = len(skipped)
            status = "completed"
            try:
                if todo:
                    if self.workers == 0:
                        status = self._run_serial(todo)
                    else:
                        status = self._run_dask(todo)
            except KeyboardInterrupt:
                status = "interrupted"
            finally:
                self.write_results()
        counts: dict[str, int] = {}
        for s in self.summaries:
            st = PENDING if s is None else s.get("status", ERROR)
            counts[st] = counts.get(st, 0) + 1
        ran = [i for i in todo if self.summaries[i] is not None]
        log.info("sweep %s %s: %s", self.spec.source, status, counts)
        return {"status": status, "points": len(scenes), "ran": ran,
                "skipped": sorted(skipped), "counts": counts,
                "wall_time": time.perf_counter() - t0, "results": str(self.out / "results.csv"),
                "workers": list(self.workers_used)}

    def _prepare(self, scenes: list[Any]) -> set[int]:
        """Check (resume) or fill (fresh) the directory; returns the completed points."""
        here = [p for p in self.out.iterdir()
                if p.name not in (rundir.LOCK_NAME, rundir.RESERVE_NAME)]
        copy = self.out / "sweep.toml"
        done: set[int] = set()
        if self.resume:
            if not copy.is_file():
                raise RunDirError(f"out={str(self.out)!r} is invalid for --resume: it holds no "
                                  "sweep.toml (no sweep to resume)")
            if copy.read_bytes() != self.spec.text.encode():
                raise RunDirError(f"sweep={self.spec.source!r} is invalid for --resume: it "
                                  f"differs from {str(copy)!r}, the sweep file of that "
                                  "directory (resume with the same file, or choose another "
                                  "--out)")
            for i, sc in enumerate(scenes):
                s = self._read_summary(i)
                if s is None:
                    continue
                if s.get("status") == "completed":
                    if s.get("scene") != output._json_safe(sc.resolved):
                        raise RunDirError(f"out={str(self.out)!r} is invalid for --resume: "
                                          f"point {i}'s summary was run with another scene "
                                          f"than the point's now (has the base scene "
                                          f"{self.spec.scene_source!r} changed?)")
                    done.add(i)
                self.summaries[i] = s
        elif here:
            raise RunDirError(f"out={str(self.out)!r} is invalid: the directory exists and is "
                              "not empty; pass --resume to continue the sweep in it, or choose "
                              "another --out")
        output.atomic_write_bytes(copy, self.spec.text.encode())
        pts = {"sweep": self.spec.source, "scene": self.spec.scene_source,
               "mode": self.spec.mode, "varied": self.spec.keys, "set": self.spec.fixed,
               "points": [{"point": i, "values": v} for i, v in enumerate(self.spec.points)]}
        output.atomic_write_bytes(self.out / "points.json",
                                  (json.dumps(output._json_safe(pts), indent=1) + "\n").encode())
        return done

    def _read_summary(self, i: int) -> dict | None:
        p = self.point_dir(i) / "summary.json"
        try:
            s = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        return s if isinstance(s, dict) else None

    def _args(self, i: int) -> tuple:
        run_dir = str(self.point_dir(i) / "run") if self.spec.keep_runs else None
        return (self.spec.scene_text, self.spec.scene_source, self.spec.overrides(i), run_dir)

    def _finish(self, i: int, result: dict) -> None:
        """Record point ``i``'s outcome: its summary.json, its row, the progress."""
        summary = result["summary"]
        self.summaries[i] = summary
        self.workers_used[i] = result.get("worker")
        d = self.point_dir(i)
        d.mkdir(parents=True, exist_ok=True)
        output.write_summary(d / "summary.json", summary)
        self._done += 1
        if summary.get("status") != "completed":
            self._failed += 1
        log.info("point %d: %s (%s) on %s", i, summary.get("status"), summary.get("message"),
                 result.get("worker"))
        if time.monotonic() - self._last_write >= WRITE_EVERY_S:
            self.write_results()

    def _report(self, running: int) -> None:
        if self.progress is not None:
            self.progress(self._done, len(self.spec.points),
                          {"running": running, "failed": self._failed,
                           "skipped": self._skipped})

    # --------------------------------------------------------------------------------------
    def _run_serial(self, todo: list[int]) -> str:

        self._report(0)
        for i in todo:
            self._report(1)
            result = run_point(*self._args(i), one_thread=False)
            if result["summary"].get("status") == "interrupted":  # Ctrl-C inside the run
                log.info("point %d interrupted: the sweep stops", i)
                return "interrupted"
            self._finish(i, result)
        self._report(0)
        return "completed"

    def _connect(self):
        """A client of the existing scheduler (:func:`connect`)."""
        return connect(self.scheduler)

    @contextlib.contextmanager
    def _client(self):
        if self.scheduler is not None and self._external is not None:  # connected by execute
            yield self._external
            return
        with dask_client(self.workers, self.scheduler) as client:
            yield client

    def _run_dask(self, todo: list[int]) -> str:

        with self._client() as client:
            slots = max(1, sum(client.nthreads().values()))
            done_q: queue.Queue = queue.Queue()
            futures = {}
            for i in todo:
                f = client.submit(run_point, *self._args(i), key=f"rainslide-point-{i}-"
                                  f"{os.urandom(4).hex()}", pure=False, retries=0)
                futures[f.key] = (f, i)
                f.add_done_callback(done_q.put)
            left = set(futures)
            last_slots = time.monotonic()
            try:
                while left:
                    self._report(min(len(left), slots))
                    try:
                        f = done_q.get(timeout=1.0)
                    except queue.Empty:
                        if time.monotonic() - last_slots > 10:
                            slots = max(1, sum(client.nthreads().values()))
                            last_slots = time.monotonic()
                        continue
                    if f.key not in left:
                        continue
                    left.discard(f.key)
                    self._finish(futures[f.key][1], self._result(f))
                self._report(0)
            except KeyboardInterrupt:
                log.info("interrupted: cancelling %d points", len(left))
                with contextlib.suppress(Exception):
                    client.cancel([futures[k][0] for k in left])
                return "interrupted"
        return "completed"

    @staticmethod
    def _result(f) -> dict:
        """The worker's result of a finished future, or an error summary."""
        if f.status == "finished":
            try:
                return f.result()
            except Exception as err:  # noqa: BLE001
                msg = f"{type(err).__name__}: {err}"
        elif f.status == "error":
            err = f.exception()
            msg = f"{type(err).__name__}: {err}"
        else:
            msg = f"the task was {f.status} by the cluster"
        return {"summary": {"status": ERROR, "message": msg}, "worker": None}


def capped_workers(workers: int) -> int:
    """``workers`` capped at the usable cores of this machine (a warning when capped): the
    size of an embedded ``LocalCluster``, one single-threaded worker process each."""
    cores = _usable_cores()
    if workers > cores:
        log.warning("workers=%d is capped at %d, the usable cores of this machine "
                    "(one worker process each; a --scheduler's cluster sets its own "
                    "size)", workers, cores)
        return cores
    return workers


def connect(scheduler: str):
    """A ``distributed.Client`` of the existing scheduler at ``scheduler``, or
    :class:`RunDirError` naming its address if none answers within
    :data:`CONNECT_TIMEOUT_S`."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        why = " ".join(str(err).split()) or type(err).__name__
        raise RunDirError(f"scheduler={scheduler!r} is invalid: no Dask scheduler "
                          f"answered there within {CONNECT_TIMEOUT_S:g} s ({why}); "
                          "nothing was written") from None


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: of the existing scheduler ``scheduler`` (:func:`connect`),
    else of an embedded ``LocalCluster`` of ``workers`` single-threaded worker processes
    (default: the usable cores; no dashboard; the workers ignore SIGINT, so Ctrl-C reaches
    only this process), closed (cluster and all) on exit. Used by sweeps and by the chunked
    ``rainslide trigrs`` (:mod:`coupling.trigrs.run`)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = connect(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or _usable_cores()
    env = {"RAINSLIDE_THREADS": os.environ.get("RAINSLIDE_THREADS", "1")}
    # no dashboard: the scheduler's HTTP server (health routes only) on a free local port,
    # not distributed's default 8787 (taken by any other cluster: a warning every sweep)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0",
                           scheduler_kwargs={"dashboard": False}, env=env,
                           silence_logs=logging.ERROR, preload=["coupling.sweep.worker"])
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _usable_cores() -> int:
    """The cores this process may run on (:func:`dem.runtime.usable_cores`)."""
    from dem.runtime import usable_cores

    return usable_cores()


def run_sweep(spec: SweepSpec, out_dir: Path | str, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False,
              progress: ProgressFn | None = None) -> dict[str, Any]:
    """Run the sweep ``spec`` into ``out_dir`` (see :class:`Sweep`); returns its result."""
    return Sweep(spec, out_dir, workers=workers, scheduler=scheduler, resume=resume,
                 progress=progress).execute()

