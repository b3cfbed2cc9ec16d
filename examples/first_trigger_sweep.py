"""Triggering time vs the fractal orders alpha and beta for four slope angles (Figs. 19-20).

Uses the first-trigger mode of a scene (``scene.mode = "first_trigger"``): the hydrology is
advanced and the Mohr-Coulomb check of eq. (9) is evaluated on the resting configuration,
particles never move, so each point costs a fraction of a second. As in Sec. 3.3 every
stochastic variation is removed (no jitter, equal masses, no cohesion / friction / k
variations).

    python examples/first_trigger_sweep.py [--scene simulation1] [--out sweep]
        [--a 0.1] [--D 1] [--rain inf] [--grid 10 5 10] [--quick]

Writes ``OUT/first_trigger_sweep.json`` and ``OUT/first_trigger_sweep.png`` and prints the
table (trigger time per alpha / beta and slope angle).

``--quick`` is the small setting the test suite runs (tests/test_examples.py, ~15 s): a
4 x 3 x 4 grid (unless ``--grid`` is given) and only alpha in (1, 0.6), beta in (2, 3), for
the same four slopes.
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path

import numpy as np

from coupling.run.driver import run
from coupling.scene.files import load_scene
from coupling.scene.resolver import resolve

SLOPES = (40.0, 50.0, 60.0, 70.0)
ALPHAS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
BETAS = (2.0, 2.25, 2.5, 2.75, 3.0)
QUICK_GRID = (4, 3, 4)
QUICK_ALPHAS = (1.0, 0.6)
QUICK_BETAS = (2.0, 3.0)


def deterministic(raw: dict, grid: tuple[int, int, int]) -> dict:
    """The scene without its stochastic variations (Sec. 3.3), on a smaller grid."""
    raw = copy.deepcopy(raw)
    p = raw["particles"]
    p["nx"], p["ny"], p["nz"] = grid
    p["jitter"] = 0.0
    if p.get("kind", "simulation1") == "simulation1":
        p["mass_range"] = 0.0
    else:
        p["r_max"] = p.get("r_min", 0.5)
    raw.setdefault("scene", {})["mode"] = "first_trigger"
    d = raw["dem"]
    d.update(cohesion_variation=0.0, friction_variation=0.0, steps=100000)
    raw["hydro"].update(k_sigma=0.0, noise=0.0)
    raw["output"] = {"write": ["timeseries"], "columns_every": 0, "snapshot_interval": 0,
                     "checkpoint_interval": 0}
    return raw


def trigger_time(raw: dict, tmp: Path, **changes) -> float | None:
    r = copy.deepcopy(raw)
    for dotted, v in changes.items():
        sec, key = dotted.split("__")
        r[sec][key] = v
    s = run(resolve(r, source="sweep.toml"), tmp / "run", overwrite=True)
    return s["first_trigger_time"]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="simulation1")
    ap.add_argument("--out", default="sweep")
    ap.add_argument("--grid", type=int, nargs=3, default=None,
                    help="particles nx ny nz (default 10 5 10; --quick: 4 3 4)")
    # With the Simulation 1 hydrology (a = 1, D = 100) the first failure is a surface particle
    # at t ~ 0.2, where theta ~ a t whatever alpha and beta: the sweep uses a slow rain on a
    # slowly diffusing soil, so the first trigger waits for the infiltration (t > 1).
    ap.add_argument("--a", type=float, default=0.1, help="rain rate a (default 0.1)")
    ap.add_argument("--D", type=float, default=1.0, help="diffusivity D (default 1)")
    ap.add_argument("--rain", type=float, default=float("inf"),
                    help="rain duration (default inf: it rains until the trigger)")
    ap.add_argument("--quick", action="store_true",
                    help="the small setting of the test suite: a 4 x 3 x 4 grid, alpha in "
                         "(1, 0.6), beta in (2, 3)")
    args = ap.parse_args(argv)
    alphas, betas = (QUICK_ALPHAS, QUICK_BETAS) if args.quick else (ALPHAS, BETAS)
    grid = tuple(args.grid) if args.grid else (QUICK_GRID if args.quick else (10, 5, 10))
    raw = deterministic(load_scene(args.scene).extra["raw"], grid)
    raw["rain"].update(a=args.a, duration=args.rain)
    raw["hydro"]["D"] = args.D
    res: dict = {"alpha": {}, "beta": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for slope in SLOPES:
            res["alpha"][slope] = [trigger_time(raw, tmp, hydro__alpha=a, hydro__beta=2.0,
                                                dem__slope_deg=slope) for a in alphas]
            res["beta"][slope] = [trigger_time(raw, tmp, hydro__alpha=1.0, hydro__beta=b,
                                               dem__slope_deg=slope) for b in betas]
    for name, xs in (("alpha", alphas), ("beta", betas)):
        print(f"first trigger time vs {name} ({'beta = 2' if name == 'alpha' else 'alpha = 1'})")
        print(f"{name:>7s}" + "".join(f" {f'slope {s:g}':>10s}" for s in SLOPES))
        for i, x in enumerate(xs):
            cells = [res[name][s][i] for s in SLOPES]
            print(f"{x:7.3g}" + "".join(f" {'never' if c is None else format(c, '.4f'):>10s}"
                                         for c in cells))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "first_trigger_sweep.json").write_text(json.dumps(
        {"slopes": SLOPES, "alphas": alphas, "betas": betas, "grid": grid,
         "alpha": {str(k): v for k, v in res["alpha"].items()},
         "beta": {str(k): v for k, v in res["beta"].items()}}, indent=1))
    _plot(res, alphas, betas, out / "first_trigger_sweep.png")
    print(f"wrote {out / 'first_trigger_sweep.json'} and {out / 'first_trigger_sweep.png'}")
    return res


def _plot(res: dict, alphas: tuple, betas: tuple, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, name, xs in ((axes[0], "alpha", alphas), (axes[1], "beta", betas)):
        for s in SLOPES:
            y = np.array([np.nan if v is None else v for v in res[name][s]], dtype=float)
            ax.plot(xs, y, "D-", label=f"slope {s:g} deg")
        ax.set_xlabel(f"fractal order {name}")
        ax.set_ylabel("triggering time")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("Fig. 19: vs time order alpha (beta = 2)")
    axes[1].set_title("Fig. 20: vs space order beta (alpha = 1)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
