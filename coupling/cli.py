"""The ``rainslide`` command: ``run``, ``analyze``, ``verify`` (and ``scenes``).

Only this module prints; everything below it logs.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130


def _progress_bar(total: int, disable: bool):
    from tqdm import tqdm

    bar = tqdm(total=total, unit="step", dynamic_ncols=True, disable=disable, smoothing=0.1)
    state = {"last": None}

    def update(step: int, total_: int, info: dict) -> None:
        if state["last"] is None:
            bar.n = step
            bar.last_print_n = step
            bar.start_t = time.time()
            state["last"] = step
            bar.refresh()
            return
        if step > state["last"]:
            bar.update(step - state["last"])
            state["last"] = step
        if "n_mobile" in info:
            bar.set_postfix(mobile=info["n_mobile"], refresh=False)

    return bar, update


def _cmd_run(args) -> int:
    from .run import RunDirError, run
    from .scene import SceneError, load_scene

    try:
        scene = load_scene(args.scene)
        if args.steps is not None:
            if args.steps < 1:
                raise SceneError(f"steps={args.steps!r} is invalid: --steps must be an "
                                 "integer >= 1")
            scene = scene.with_steps(args.steps)
    except (SceneError, OSError) as err:
        print(f"rainslide run: {err}", file=sys.stderr)
        return EXIT_USAGE
    bar, update = _progress_bar(scene.steps, disable=args.quiet)
    try:
        summary = run(scene, Path(args.out), resume=args.resume, overwrite=args.overwrite,
                      progress=update)
    except (RunDirError, SceneError) as err:
        bar.close()
        print(f"rainslide run: {err}", file=sys.stderr)
        return EXIT_USAGE
    bar.close()
    ft = summary["first_trigger_time"]
    print(f"{summary['status']}: {summary['message']}")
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


def _cmd_analyze(args) -> int:
    from . import analysis  # written by coupling-analysis; imported only when asked for

    paths = analysis.analyze(Path(args.run_dir), out_dir=Path(args.out) if args.out else None)
    for p in paths:
        print(p)
    return EXIT_OK


def _cmd_verify(args) -> int:
    from hydro import verify  # written by hydro-verify; imported only when asked for

    out = Path(args.out) if args.out else Path("verify")
    paths = verify.run_study(out, quick=True) if args.quick else verify.run_study(out)
    for p in paths:
        p = Path(p)
        if p.suffix in (".txt", ".md", ".csv") and p.is_file():
            print(p.read_text())
    for p in paths:
        print(p)
    return EXIT_OK


def _cmd_scenes(args) -> int:
    from .scene import packaged_scenes, scene_text

    if args.name:
        print(scene_text(args.name)[0], end="")
        return EXIT_OK
    for name in packaged_scenes():
        print(name)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rainslide", description="Rain-induced landslide "
                                "simulation: fractal/fractional infiltration + particles.")
    p.add_argument("-v", "--verbose", action="store_true", help="log to stderr (INFO)")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene into a run directory")
    r.add_argument("scene", help="scene TOML file or packaged scene name (e.g. simulation1)")
    r.add_argument("--out", required=True, help="run directory")
    r.add_argument("--steps", type=int, default=None, help="override the step count")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    g.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    a = sub.add_parser("analyze", help="figures and statistics of a run directory")
    a.add_argument("run_dir")
    a.add_argument("--out", default=None, help="output directory (default: RUN_DIR/analysis)")
    a.set_defaults(func=_cmd_analyze)

    v = sub.add_parser("verify", help="hydrology verification study (eq. 5 vs the schemes)")
    v.add_argument("--out", default=None, help="output directory (default: ./verify)")
    v.add_argument("--quick", action="store_true", help="coarse resolutions only")
    v.set_defaults(func=_cmd_verify)

    s = sub.add_parser("scenes", help="list the packaged scenes, or print one")
    s.add_argument("name", nargs="?", default=None)
    s.set_defaults(func=_cmd_scenes)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rainslide`` console script."""
    args = build_parser().parse_args(argv)
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
