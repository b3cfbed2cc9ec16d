"""Write the grids of examples/hillslope.toml: a synthetic concave hillslope above a valley.

    python examples/make_hillslope.py [--out DIR]      (default: examples/hillslope/)

The terrain (metres, ESRI ASCII, 1 m cells, 48 x 40 cells, lower-left corner (500000,
4100000) as a projected grid would have) is a hillslope falling to the east into a valley that
runs north-south:

- across x (west -> east) the profile is concave over the distance u from the valley's west
  edge (U = 30 m): 60 degrees (the angle of the paper's Simulation 1) on the upper third,
  easing through 40 degrees at u = 7.5 m and 30 at u = 4 m to 0 at the valley (34 m high);
- the valley floor (the 18 easternmost metres) is a trough 1.5 m deep whose east side rises
  8 m over its last 8 m, sloping 2 % to the north, where the runout comes to rest;
- a shallow hollow (2 m deep, Gaussian across y) in the slope funnels the slide.

The release mask marks 12 x 8 m on the upper slope (local slope 43 to 60 degrees) in the hollow;
``hillslope.toml`` gives the soil a vertical thickness of 7 m there (about 4 particle layers
normal to the slope). Every value is a round-trip of ``repr``: the files are the same on
every machine (tests/test_terrain_run.py writes them again and compares).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

NX, NY, CELL = 48, 40, 1.0
XLL, YLL = 500000.0, 4100000.0
U = 30.0  # hillslope width (m)
VALLEY = 18.0  # valley floor width (m)
RELEASE = (8.0, 20.0, 16.0, 24.0)  # x0, x1, y0, y1 of the release area (m from the corner)


def _profile(u: np.ndarray) -> np.ndarray:
    """Height (m) of the hillslope at distance u (m) up from the valley's west edge: the slope
    angle falls from 60 degrees (u > 0.65 U) through 40 (u = U / 4) and 30 (u = 4 m) to 0 at
    the valley, z = integral of tan(angle) du (concave: the slope eases downhill)."""
    fine = np.linspace(0.0, U, 4401)
    ang = np.radians(np.interp(fine, [0.0, 4.0, 0.25 * U, 0.65 * U, U],
                               [0.0, 30.0, 40.0, 60.0, 60.0]))
    z = np.concatenate([[0.0], np.cumsum(0.5 * (np.tan(ang[1:]) + np.tan(ang[:-1]))
                                         * np.diff(fine))])
    return np.interp(u, fine, z)


def grids() -> tuple[np.ndarray, np.ndarray]:
    """(terrain, release) as (NY, NX) arrays, row 0 = south."""
    x = (np.arange(NX) + 0.5) * CELL
    y = (np.arange(NY) + 0.5) * CELL
    gx, gy = np.meshgrid(x, y)
    u = np.clip(U - gx, 0.0, None)  # distance up the slope from the valley's west edge
    hollow = 2.0 * np.exp(-((gy - 20.0) / 6.0) ** 2) * np.clip(u / U, 0.0, 1.0)
    z = _profile(u) - hollow
    # the valley: a trough 1.5 m deep, its east side rising 8 m over the last 8 m
    w = np.clip((gx - U) / VALLEY, 0.0, 1.0)
    east = 8.0 * np.clip((gx - U - VALLEY + 8.0) / 8.0, 0.0, 1.0) ** 2
    z = np.where(gx > U, -1.5 * np.sin(np.pi * w) + east, z) - 0.02 * gy
    z = np.round(z, 6)
    x0, x1, y0, y1 = RELEASE
    rel = ((gx > x0) & (gx < x1) & (gy > y0) & (gy < y1)).astype(float)
    return z, rel


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here.parent))
    from coupling.io.grids import Grid, write_asc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=here / "hillslope")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    z, rel = grids()
    write_asc(args.out / "terrain.asc", Grid(z, XLL, YLL, CELL))
    write_asc(args.out / "release.asc", Grid(rel, XLL, YLL, CELL))
    print(f"wrote {args.out / 'terrain.asc'} and {args.out / 'release.asc'}: {NX} x {NY} cells, "
          f"{int(rel.sum())} release cells")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
