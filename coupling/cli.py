"""The ``rainslide`` command: ``run``, ``analyze``, ``verify``, ``trigrs`` (and ``scenes``).

Only this module prints; everything below it logs.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED, EXIT_IO, EXIT_INTERRUPTED = 0, 2, 3, 4, 130
LOG_EVERY_S = 10.0  # seconds between progress lines when stderr is not a terminal


class _Progress:
    """Progress of a run: a tqdm bar on a terminal, else one line every LOG_EVERY_S seconds
    (a batch log gets readable lines, not carriage-return updates). Subclasses name the unit
    and word the postfix and the line."""

    unit = "step"

    def __init__(self, total: int, disable: bool, stream=None):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.disable = disable
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.bar = None
        self.first: tuple[int, float] | None = None
        self.last_line = -math.inf
        if not disable and self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit=self.unit, dynamic_ncols=True, smoothing=0.1,
                            file=self.stream)

    def postfix(self, info: dict) -> dict:
        out = {"mobile": info["n_mobile"]} if "n_mobile" in info else {}
        if info.get("n_left") is not None:  # a run on a terrain: particles that left it
            out["left"] = info["n_left"]
        return out

    def line(self, n: int, total: int, info: dict, rate: float) -> str:
        left = f", about {(total - n) / rate:.0f} s left" if rate > 0 else ""
        mob = f", {info['n_mobile']} mobile" if "n_mobile" in info else ""
        if info.get("n_left") is not None:
            mob += f", {info['n_left']} left the domain"
        speed = f", {rate:.0f} steps/s" if rate > 0 else ""
        return (f"rainslide: step {n}/{total} ({100 * n / max(total, 1):.1f} %)"
                f"{speed}{mob}{left}")

    def __call__(self, n: int, total: int, info: dict) -> None:
        if self.disable:
            return
        now = time.monotonic()
        if self.first is None:
            self.first = (n, now)
            if self.bar is not None:
                self.bar.n = self.bar.last_print_n = n
                self.bar.start_t = time.time()
                self.bar.refresh()
        if self.bar is not None:
            if n > self.bar.n:
                self.bar.update(n - self.bar.n)
            post = self.postfix(info)
            if post:
                self.bar.set_postfix(**post, refresh=False)
            return
        if now - self.last_line < LOG_EVERY_S and n < total:
            return
        self.last_line = now
        n0, t0 = self.first
        rate = (n - n0) / (now - t0) if now > t0 and n > n0 else math.nan
        print(self.line(n, total, info, rate), file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _fail(cmd: str, err: BaseException) -> None:
    from coupling.io.rundir import describe_os_error

    text = describe_os_error(err) if isinstance(err, OSError) else str(err)
    print(f"rainslide {cmd}: {text}", file=sys.stderr)


def _cmd_run(args) -> int:
    from coupling.run.driver import RunDirError, run
    from coupling.scene.files import load_scene
    from coupling.scene.keys import SceneError
    from coupling.scene.overrides import parse_override

    try:
        overrides = dict(parse_override(x) for x in args.set or ())
        scene = load_scene(args.scene, overrides)
        if args.steps is not None:
            if args.steps < 1:
                raise SceneError(f"steps={args.steps!r} is invalid: --steps must be an "
                                 "integer >= 1")
            scene = scene.with_steps(args.steps)
    except (SceneError, OSError) as err:
        _fail("run", err)
        return EXIT_USAGE
    progress = _Progress(scene.steps, disable=args.quiet)
    try:
        summary = run(scene, Path(args.out), resume=args.resume, overwrite=args.overwrite,
                      progress=progress)
    except (RunDirError, SceneError, OSError) as err:
        progress.close()
        _fail("run", err)
        return EXIT_USAGE
    progress.close()
    if _report_start(summary, "run"):
        return EXIT_IO
    ft = summary["first_trigger_time"]
    print(f"{summary['message']}")
    print(f"  mode {summary['mode']}, {summary['steps']} steps, t = {summary['time']:g}, "
          f"wall {summary['wall_time']:.1f} s, {summary['n_particles']} particles")
    print(f"  first trigger time: {'none' if ft is None else f'{ft:g}'}, "
          f"triggered fraction {summary['triggered_fraction']:.3f}")
    print(f"  run directory: {args.out}")
    if summary["status"] == "diverged":
        return EXIT_DIVERGED
    if summary["status"] == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK


class _TrigrsProgress(_Progress):
    """Progress of ``rainslide trigrs`` over its output times (cells with FS < 1 shown)."""

    unit = "output"

    def postfix(self, info: dict) -> dict:
        return {"FS<1": info.get("n_below_1", 0)}

    def line(self, n: int, total: int, info: dict, rate: float) -> str:
        left = f", about {(total - n) / rate:.0f} s left" if rate > 0 and n < total else ""
        if info.get("unit") == "chunk":  # the chunked run (--workers, --scheduler)
            return (f"rainslide trigrs: chunk {n}/{total}, {info.get('n_below_1', 0)} cells "
                    f"with FS < 1 at t = {info.get('time', 0):g} s so far{left}")
        return (f"rainslide trigrs: output time {n}/{total} (t = {info.get('time', 0):g} s), "
                f"{info.get('n_below_1', 0)} cells with FS < 1{left}")


class _LazyProgress:
    """A run's step progress (:class:`_Progress`) opened at its first call, when the total is
    known (the runout chain's particle run is built after the hydrology)."""

    def __init__(self, disable: bool):
        self.disable = disable
        self.bar: _Progress | None = None

    def __call__(self, n: int, total: int, info: dict) -> None:
        if self.bar is None:
            self.bar = _Progress(total, disable=self.disable)
        self.bar(n, total, info)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _trigrs_to_toml(args) -> int:
    from coupling.io.grids import GridError
    from coupling.trigrs.inputs import TrigrsInputError
    from coupling.trigrs.run import load_project
    from coupling.trigrs.scene import write_toml

    try:
        project, _inputs = load_project(Path(args.tr_in))  # the grids are checked too
        path = write_toml(project, Path(args.to_toml), overwrite=args.overwrite)
    except (TrigrsInputError, GridError, OSError) as err:
        _fail("trigrs", err)
        return EXIT_USAGE
    for line in project.warnings:
        print(f"rainslide trigrs: warning: {line}", file=sys.stderr)
    print(f"wrote {path} ({project.nzon} zones, {project.nper} rain periods, "
          f"{len(project.output_times)} output times)")
    return EXIT_OK


def _cmd_trigrs(args) -> int:
    from coupling.io.grids import GridError
    from coupling.io.rundir import RunDirError
    from coupling.trigrs.inputs import TrigrsInputError
    from coupling.trigrs.run import run_trigrs

    if args.to_toml is not None:
        return _trigrs_to_toml(args)
    if args.out is None:
        _fail("trigrs", ValueError("--out is required (or --to-toml FILE)"))
        return EXIT_USAGE
    progress = _TrigrsProgress(0, disable=args.quiet)

    def tick(n: int, total: int, info: dict) -> None:
        if progress.bar is not None and progress.bar.total != total:
            progress.bar.total = total
        progress(n, total, info)

    try:
        if args.runout:
            from coupling.trigrs.runout import run_runout, runout_options

            opts = runout_options(Path(args.tr_in), diameter=args.diameter,
                                  duration=args.duration, mechanism=args.mechanism,
                                  damping_time=args.damping_time)
            particles = _LazyProgress(args.quiet)
            try:
                summary = run_runout(Path(args.tr_in), Path(args.out), opts,
                                     overwrite=args.overwrite, resume=args.resume,
                                     progress=tick, particle_progress=particles,
                                     trigrs_quirks=not args.exact, workers=args.workers,
                                     scheduler=args.scheduler, chunk=args.chunk)
            finally:
                particles.close()
        else:
            summary = run_trigrs(Path(args.tr_in), Path(args.out), overwrite=args.overwrite,
                                 progress=tick, trigrs_quirks=not args.exact,
                                 resume=args.resume, workers=args.workers,
                                 scheduler=args.scheduler, chunk=args.chunk)
    except (TrigrsInputError, GridError, RunDirError, OSError, ValueError) as err:
        progress.close()
        _fail("trigrs", err)
        return EXIT_USAGE
    progress.close()
    if _report_start(summary, "trigrs"):
        return EXIT_IO
    below = summary["cells_fs_below_1"]
    print(summary["message"])
    print(f"  method {summary['method']}, {summary['project']['cells']} cells x "
          f"{summary['nodes_per_cell']} nodes, wall {summary['wall_time']:.1f} s")
    print(f"  cells with FS < 1 per output time: {', '.join(map(str, below)) or 'none'}")
    if "runout" in summary:
        _print_runout(summary["runout"])
    print(f"  run directory: {args.out}")
    if summary["status"] == "interrupted":
        print(f"rainslide trigrs: interrupted; continue with: rainslide trigrs {args.tr_in} "
              f"--out {args.out} --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def _print_runout(r: dict) -> None:
    """The runout chain's lines of ``rainslide trigrs --runout``."""
    if "particles" not in r:
        print(f"  runout: {r.get('message', 'nothing released')}")
        return
    print(f"  runout ({r['mechanism']}): {r['particles_released']} of {r['particles']} "
          f"particles of {r['diameter_m']:g} m released from {r['cells_released']} cells "
          f"({r['cells_fs_below_1']} with FS < 1) in {len(r['epochs_s'])} epoch(s)")
    print(f"  volume: released {r['released_volume_m3']:.6g} m3 = deposit "
          f"{r['deposit_volume_m3']:.6g} + left the grid {r['left_domain_volume_m3']:.6g} "
          f"(balance {r['volume_balance_error']:.1e}); particle run "
          f"{r['particle_run']['status']}")


def _report_start(summary: dict, command: str) -> bool:
    """The run's warnings (stderr), its failure (one line; True: exit EXIT_IO) and where it
    resumed from: what ``run`` and ``trigrs`` print first."""
    for line in summary.get("warnings", []):
        print(f"rainslide {command}: warning: {line}", file=sys.stderr)
    if summary["status"] == "failed":
        _fail(command, RuntimeError(summary["message"]))
        return True
    res = summary.get("resumed_from")
    if res:
        skipped = res["skipped"]
        print(f"resumed from checkpoints/{res['checkpoint']}"
              + (f" (skipped {len(skipped)} invalid: {'; '.join(skipped)})" if skipped else ""))
    return False


def _cmd_analyze(args) -> int:
    from coupling.analysis.sections import analyze  # matplotlib: imported only when asked for
    from coupling.io.rundir import RunDirError
    from coupling.sweep.analysis import analyze_sweep, is_sweep_dir

    try:
        out = Path(args.out) if args.out else None
        if is_sweep_dir(args.run_dir):  # a sweep folder (rainslide sweep): Figs. 19-23
            paths = analyze_sweep(args.run_dir, out)
        else:
            paths = analyze(Path(args.run_dir), out_dir=out)
    except (RunDirError, OSError) as err:
        _fail("analyze", err)
        return EXIT_USAGE
    for p in paths:
        print(p)
    return EXIT_OK


def _cmd_verify(args) -> int:
    from hydro import verify  # written by hydro-verify; imported only when asked for

    out = Path(args.out) if args.out else Path("verify")
    try:
        if args.problem is None:
            paths = verify.run_study(out, quick=args.quick)
        else:
            import dataclasses

            from coupling.scene.files import load_scene
            from coupling.scene.keys import SceneError

            try:
                scene = load_scene(Path(args.problem))
            except SceneError as err:
                _fail("verify", err)
                return EXIT_USAGE
            problem = scene.problem
            if scene.noise is not None and hasattr(problem, "noise"):  # (not richards')
                problem = dataclasses.replace(problem, noise=scene.noise)
            paths = verify.run_study(out, quick=args.quick, problem=problem,
                                     t_end=scene.resolved["hydro"]["t_end"], name=scene.name)
    except (OSError, ValueError) as err:
        _fail("verify", err)
        return EXIT_USAGE
    for p in paths:
        p = Path(p)
        if p.suffix in (".txt", ".md", ".csv") and p.is_file():
            print(p.read_text())
    for p in paths:
        print(p)
    return EXIT_OK


KEYS_MAX_WIDTH = 100  # columns of the terminal view of the scene keys, at most


def _terminal_width() -> int:
    import shutil

    return max(60, min(shutil.get_terminal_size((KEYS_MAX_WIDTH, 24)).columns, KEYS_MAX_WIDTH))


def _keys_view(tables, width: int) -> str:
    """The scene keys as a terminal table: key, type, default and range columns wrapped to
    ``width``, each key's meaning wrapped and indented below it."""
    import itertools
    import textwrap

    rows = [r for _, _, rr in tables for r in rr]
    wk = min(max(len(r[0]) for r in rows), 28)
    wt = max(len(r[1]) for r in rows)
    wd = min(max(len(r[2]) for r in rows), 18)
    short = max(24 - (width - wk - wt - wd - 6), 0)  # a narrow terminal: the range keeps 24
    wd -= min(short, wd - 10)
    short = max(24 - (width - wk - wt - wd - 6), 0)
    wk -= min(short, wk - 20)
    wr = max(width - wk - wt - wd - 6, 16)
    out = []
    for _, heading, rr in tables:
        if not rr:
            continue
        out += ["", *textwrap.wrap(heading, width),
                f"{'key':<{wk}}  {'type':<{wt}}  {'default':<{wd}}  range",
                "-" * min(width, wk + wt + wd + wr + 6)]
        for key, typ, default, allowed, doc in rr:
            cols = [textwrap.wrap(c, w, break_on_hyphens=False) or [""]
                    for c, w in ((key, wk), (typ, wt), (default, wd), (allowed, wr))]
            for k, t, d, a in itertools.zip_longest(*cols, fillvalue=""):
                out.append(f"{k:<{wk}}  {t:<{wt}}  {d:<{wd}}  {a}".rstrip())
            out += textwrap.wrap(doc, width, initial_indent="    ", subsequent_indent="    ")
    return "\n".join(out[1:]) + "\n"


def _scene_summary(text: str, limit: int = 160) -> str:
    """One line on what a scene shows: the first clause of its leading comment (up to the
    first sentence end or top-level semicolon; cut at its first top-level colon too when
    longer than ``limit`` characters)."""
    import re

    words = []
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("#"):
            if words or line:
                break
            continue
        body = line.lstrip("#").strip()
        if not body:
            if words:
                break
            continue
        words.append(body)
    lead = " ".join(words)
    m = re.search(r"[.!?](?=\s+[A-Z])", lead)  # "Sec. 3.1" and "eq. (2)" do not end it
    first = lead[: m.end()] if m else lead

    def cut(text: str, marks: str) -> str:
        depth = 0
        for i, ch in enumerate(text):
            depth += {"(": 1, ")": -1}.get(ch, 0)
            if depth == 0 and ch in marks and i >= 20:
                return text[:i]
        return text

    first = cut(first, ";")
    if len(first) > limit:
        first = cut(first, ":")
    return first.rstrip(".:;, ") or "(no description)"


def _scene_list(width: int) -> str:
    """The packaged scenes and the examples of a source checkout, one line on what each
    shows, wrapped to ``width``."""
    import textwrap

    from coupling.scene.files import example_scenes, packaged_scenes, scene_text

    packaged = {name: scene_text(name)[0] for name in packaged_scenes()}
    examples = {}
    for name, path in example_scenes().items():
        try:
            text = scene_text(path)[0]
        except Exception:  # noqa: BLE001 - an unreadable example is listed without its line
            text = ""
        if packaged.get(name) != text:  # (examples/simulation1.toml is the packaged one)
            examples[name] = (path, text)
    w = max(len(n) for n in [*packaged, *examples]) + 2
    out = textwrap.wrap("packaged scenes (rainslide run NAME --out DIR; rainslide scenes NAME "
                        "prints one):", width)

    def item(name: str, text: str) -> None:
        out.extend(textwrap.wrap(_scene_summary(text), width, initial_indent=f"  {name:<{w}}",
                                 subsequent_indent=" " * (w + 2)) or [f"  {name}"])

    for name, text in packaged.items():
        item(name, text)
    if examples:
        folder = next(iter(examples.values()))[0].parent
        out += ["", *textwrap.wrap(f"examples in {folder} (found by name from this source "
                                   "checkout):", width)]
        for name, (path, text) in examples.items():
            item(name if name not in packaged else f"{path.name}", text)
    return "\n".join(out) + "\n"


def _cmd_scenes(args) -> int:
    from coupling.scene.files import scene_text
    from coupling.scene.keys import SCHEMA, SceneError
    from coupling.scene.reference import key_reference, key_tables

    if args.keys is not None or args.markdown:
        section = args.keys or None
        if section is not None and section.strip("[]") not in SCHEMA:
            _fail("scenes", SceneError(f"--keys {section!r} is invalid: not a section (sections:"
                                       f" {', '.join(SCHEMA)})"))
            return EXIT_USAGE
        section = section.strip("[]") if section else None
        if args.markdown and section is None:
            print(key_reference(), end="")
            return EXIT_OK
        tables = [t for t in key_tables() if section in (None, t[0])]
        if args.markdown:  # one section's tables, as docs/scenes.md has them
            for _, heading, rows in tables:
                print(f"## {heading}\n\n| key | type | default | allowed | meaning |\n"
                      "|---|---|---|---|---|")
                for key, *cells in rows:
                    print(f"| `{key}` | " + " | ".join(c.replace("|", "\\|") for c in cells)
                          + " |")
                print()
            return EXIT_OK
        print(_keys_view(tables, _terminal_width()), end="")
        return EXIT_OK
    if args.name:
        try:
            print(scene_text(args.name)[0], end="")
        except SceneError as err:
            _fail("scenes", err)
            return EXIT_USAGE
        return EXIT_OK
    print(_scene_list(_terminal_width()), end="")
    return EXIT_OK


class _SweepProgress(_Progress):
    """Progress of a sweep over its points: a tqdm bar (done, running, failed in the postfix,
    time left) on a terminal, else one line every LOG_EVERY_S seconds."""

    unit = "point"

    def postfix(self, info: dict) -> dict:
        return {"running": info.get("running", 0), "failed": info.get("failed", 0)}

    def line(self, done: int, total: int, info: dict, rate: float) -> str:
        left = f", about {(total - done) / rate:.0f} s left" if rate > 0 and done < total \
            else ""
        return (f"rainslide sweep: {done}/{total} points ({100 * done / max(total, 1):.1f} %), "
                f"{info.get('running', 0)} running, {info.get('failed', 0)} failed{left}")


class _ResolveProgress(_Progress):
    """Progress of resolving a sweep's points before anything runs (milliseconds a point):
    a tqdm bar after its first second on a terminal, else a line every LOG_EVERY_S seconds
    (none for a sweep resolved sooner)."""

    unit = "point"

    def __init__(self, total: int, disable: bool, stream=None):
        super().__init__(total, disable=True, stream=stream)
        self.disable = disable
        self.t0 = self.last_line = time.monotonic()
        if not disable and self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit=self.unit, desc="resolving", delay=1.0,
                            dynamic_ncols=True, file=self.stream, leave=False)

    def __call__(self, n: int, total: int, info: dict | None = None) -> None:
        if self.disable:
            return
        if self.bar is not None:
            self.bar.update(n - self.bar.n)
            return
        now = time.monotonic()
        if now - self.last_line < LOG_EVERY_S or n >= total:
            return
        self.last_line = now
        rate = n / (now - self.t0) if now > self.t0 else 0.0
        left = f", about {(total - n) / rate:.0f} s left" if rate > 0 else ""
        print(f"rainslide sweep: resolving the points' scenes: {n}/{total} "
              f"({100 * n / max(total, 1):.1f} %){left}", file=self.stream, flush=True)


def _cmd_sweep(args) -> int:
    from coupling.io.rundir import RunDirError
    from coupling.scene.keys import SceneError
    from coupling.sweep.spec import Sweep, load_sweep

    try:
        spec = load_sweep(Path(args.sweep))
        sweep = Sweep(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                      resume=args.resume)
        resolving = _ResolveProgress(len(spec.points), disable=args.quiet)
        try:
            spec.resolve_points(resolving)  # every point's scene, before anything runs
        finally:
            resolving.close()
    except (SceneError, OSError) as err:
        _fail("sweep", err)
        return EXIT_USAGE
    sweep.progress = progress = _SweepProgress(len(spec.points), disable=args.quiet)
    try:
        result = sweep.execute()
    except (RunDirError, SceneError, OSError) as err:
        progress.close()
        _fail("sweep", err)
        return EXIT_USAGE
    progress.close()
    counts = ", ".join(f"{n} {st}" for st, n in sorted(result["counts"].items()))
    print(f"{result['points']} points ({counts}); ran {len(result['ran'])}, "
          f"{len(result['skipped'])} completed before; wall {result['wall_time']:.1f} s")
    print(f"  results: {result['results']}")
    if result["status"] == "interrupted":
        print(f"rainslide sweep: interrupted; continue with rainslide sweep {args.sweep} "
              f"--out {args.out} --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("rainslide")
    except md.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rainslide", description="Rain-induced landslide "
                                "simulation: fractal/fractional infiltration + particles.")
    p.add_argument("-v", "--verbose", action="store_true", help="log to stderr (INFO)")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene into a run directory")
    r.add_argument("scene", help="scene TOML file or packaged scene name (e.g. simulation1)")
    r.add_argument("--out", required=True, help="run directory")
    r.add_argument("--steps", type=int, default=None, help="override the step count")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="change one scene key (repeatable), validated like the file and "
                        "recorded in summary.json, e.g. --set hydro.method=skfem --set rain.a=0.5")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    g.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    t = sub.add_parser("trigrs", help="run a TRIGRS 2.x project (tr_in file) into a run "
                       "directory: columns.nc, maps/, summary.json")
    t.add_argument("tr_in", help="the TRIGRS initialization file (tr_in.txt; the files it "
                   "names are resolved from its folder) or a TOML scene of it (FILE.toml)")
    t.add_argument("--out", help="run directory")
    t.add_argument("--to-toml", metavar="FILE", help="write the project as a TOML scene with "
                   "units (docs/trigrs.md) instead of running it")
    tg = t.add_mutually_exclusive_group()
    tg.add_argument("--overwrite", action="store_true", help="replace an existing run directory "
                    "(with --to-toml: the TOML file)")
    tg.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--exact", action="store_true",
                   help="exact solutions instead of TRIGRS's own approximations "
                        "(trigrs_quirks off; docs/model.md)")
    t.add_argument("--workers", type=int, default=None,
                   help="run the cells in chunks on an embedded Dask cluster of this many "
                        "worker processes (at most the usable cores; default: serial, no Dask)")
    t.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the chunks on an existing Dask scheduler (e.g. tcp://host:8786)")
    t.add_argument("--chunk", type=int, default=None, metavar="CELLS",
                   help="cells per Dask task with --workers/--scheduler (default 50000)")
    t.add_argument("--runout", action="store_true",
                   help="then release the soil of the cells that fail as particles at their "
                        "time of failure and run them out on the terrain (DIR/particles, "
                        "DIR/runout, DIR/runout.png; docs/model/runout.md)")
    t.add_argument("--diameter", type=float, default=None, metavar="M",
                   help="with --runout: particle diameter in metres (default: a fifth of the "
                        "cell size, at most 0.8 x the thinnest failed layer normal to the slope)")
    t.add_argument("--duration", type=float, default=None, metavar="S",
                   help="with --runout: seconds of runout per failure epoch (default: the "
                        "scene's [runout], else 30)")
    t.add_argument("--mechanism", choices=("infinite-slope", "particle"), default=None,
                   help="with --runout: what fails: the cells with FS < 1 (default) or each "
                        "particle by the paper's Mohr-Coulomb law on the same hydrology "
                        "(default: the scene's [runout], else infinite-slope)")
    t.add_argument("--damping-time", type=float, default=None, metavar="S",
                   help="with --runout: the particles' viscous damping time in seconds "
                        "(eq. 12's gamma = M t0 / S; default: the scene's [runout], else 6; "
                        "0: no viscosity)")
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_trigrs)

    a = sub.add_parser("analyze", help="figures and statistics of a run directory")
    a.add_argument("run_dir")
    a.add_argument("--out", default=None, help="output directory (default: RUN_DIR/analysis)")
    a.set_defaults(func=_cmd_analyze)

    v = sub.add_parser("verify", help="hydrology verification study (eq. 5 vs the schemes)")
    v.add_argument("--out", default=None, help="output directory (default: ./verify)")
    v.add_argument("--quick", action="store_true", help="coarse resolutions only")
    v.add_argument("--problem", default=None, metavar="FILE.toml",
                   help="study this scene's problem ([rain] and [hydro], e.g. a hydro-only "
                        "scene) instead of the paper's cases")
    v.set_defaults(func=_cmd_verify)

    s = sub.add_parser("scenes", help="list the packaged scenes and the examples, print one, "
                       "or the scene keys")
    s.add_argument("name", nargs="?", default=None)
    s.add_argument("--keys", nargs="?", const="", default=None, metavar="SECTION",
                   help="the scene keys (of one SECTION, e.g. --keys dem): key, type, default, "
                        "range and meaning, wrapped to the terminal")
    s.add_argument("--markdown", action="store_true",
                   help="the keys as Markdown tables (without SECTION: docs/scenes.md)")
    s.set_defaults(func=_cmd_scenes)

    w = sub.add_parser("sweep", help="run a parameter sweep of a scene (on dask.distributed)")
    w.add_argument("sweep", help="sweep TOML file: [sweep] scene/mode, [set], [vary]")
    w.add_argument("--out", required=True, help="sweep directory (results.csv, points/)")
    w.add_argument("--workers", type=int, default=None,
                   help="worker processes of the embedded Dask cluster (default and most: the "
                        "usable cores; 0: run the points in this process)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="submit to an existing Dask scheduler (e.g. tcp://host:8786)")
    w.add_argument("--resume", action="store_true", help="run only the points not completed")
    w.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=_cmd_sweep)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rainslide`` console script."""
    args = build_parser().parse_args(argv)
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except KeyboardInterrupt:  # outside a run (a run checkpoints and returns itself)
        print(f"rainslide {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
