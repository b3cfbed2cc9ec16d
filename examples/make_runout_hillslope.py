"""Write examples/runout_hillslope/: a TRIGRS 2.1 project of our own for the runout chain
(issue 21), run by ``rainslide trigrs examples/runout_hillslope/tr_in.txt --runout --out DIR``.

    python examples/make_runout_hillslope.py [--out DIR]   (default: examples/runout_hillslope/)

A 48 x 20 grid of 5 m cells (lower-left corner (512000, 4180000), UTM zone 10N: ``slope.prj``
beside the slope grid, so every map carries the CRS): a 38-degree hillslope falling east
that eases into a basin whose floor rises again at 12 degrees between side slopes, with two
hollows down the hillslope. Two
zones: a silty colluvium on the open slope (zone 1) and a sandier, more permeable soil in the hollow
(zone 2), which wets up faster. Soil 1.2 - 2.2 m thick (thickest in the hollow), water table
at 70 % (slope) / 50 % (hollow) of it. A storm of 10 mm/h for 6 h and 40 mm/h for 3 h, then dry;
FS and profiles at 3, 6, 9 and 12 h. The hollow fails first, the slope beside it later; the
released soil runs out into the basin. Values written with ``%.6g`` (the same files on
every machine; tests/test_examples.py writes them again and compares).
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "runout_hillslope"
NX, NY, CELL = 48, 20, 5.0
XLL, YLL = 512000.0, 4180000.0
ZONES = (  # c [Pa], phi [deg], gamma_s [N/m^3], D0 [m^2/s], Ks [m/s], theta_s, theta_r, alpha
    (14000.0, 33.0, 20000.0, 5.0e-5, 5.0e-6, 0.42, 0.06, -3.0),
    (10000.0, 32.0, 19500.0, 2.0e-4, 2.0e-5, 0.38, 0.04, -4.0),
)
RAIN = (10.0 / 3.6e6, 40.0 / 3.6e6, 0.0)  # m/s
CAPT = (0.0, 21600.0, 32400.0, 43200.0)
TIMES = (10800.0, 21600.0, 32400.0, 43200.0)
UTM10N = (
    'PROJCS["WGS_1984_UTM_Zone_10N",GEOGCS["GCS_WGS_1984",DATUM["D_WGS_1984",'
    'SPHEROID["WGS_1984",6378137.0,298.257223563]],PRIMEM["Greenwich",0.0],'
    'UNIT["Degree",0.0174532925199433]],PROJECTION["Transverse_Mercator"],'
    'PARAMETER["False_Easting",500000.0],PARAMETER["False_Northing",0.0],'
    'PARAMETER["Central_Meridian",-123.0],PARAMETER["Scale_Factor",0.9996],'
    'PARAMETER["Latitude_Of_Origin",0.0],UNIT["Meter",1.0]]')


def _base():
    """examples/make_trigrs_synthetic.py: the tr_in writer and the grid writer."""
    spec = importlib.util.spec_from_file_location("make_trigrs_synthetic",
                                                  HERE / "make_trigrs_synthetic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def fields() -> dict[str, np.ndarray]:
    """The grids (row 0 = north)."""
    y, x = np.mgrid[0:NY, 0:NX] * CELL + CELL / 2
    y = y[::-1]
    # the slope angle down the fall line (east): 38 degrees up to x = 60 m, easing into a
    # basin whose floor rises again at 12 degrees from x = 110 m, between side slopes
    xs = np.linspace(0.0, NX * CELL, 2001)
    w = np.clip((xs - 60.0) / 50.0, 0.0, 1.0)
    angle = np.radians(38.0 - 50.0 * (0.5 - 0.5 * np.cos(np.pi * w)))
    drop = np.concatenate([[0.0], np.cumsum(np.tan(angle[1:]) * np.diff(xs))])
    hollow = np.maximum(np.exp(-(((y - 62.0) / 14.0) ** 2)),
                        0.75 * np.exp(-(((y - 22.0) / 9.0) ** 2)))
    sides = 10.0 * ((y - 50.0) / 50.0) ** 2 * np.clip((x - 70.0) / 40.0, 0.0, 1.0)
    elev = 300.0 - np.interp(x, xs, drop) - 2.0 * hollow * (x < 90.0) + sides
    gy, gx = np.gradient(elev, CELL)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    zones = np.where(hollow > 0.4, 2, 1)
    zmax = 1.2 + 1.0 * hollow
    depth = np.where(zones == 2, 0.5, 0.7) * zmax
    return {"elev": elev, "slope": slope, "zones": zones.astype(float), "zmax": zmax,
            "depth": depth}


def write(out: Path = OUT) -> Path:
    base = _base()
    out.mkdir(parents=True, exist_ok=True)
    for name, values in fields().items():
        base.write_grid(out / f"{name}.asc", values, XLL, YLL, CELL)
    (out / "slope.prj").write_text(UTM10N + "\n")
    text = base.tr_in("rainslide runout hillslope: a hollow above a valley floor (saturated, "
                      "finite depth)", ZONES, RAIN, CAPT, TIMES, "runout", tx=6)
    (out / "tr_in.txt").write_text(text)
    return out / "tr_in.txt"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    print(write(ap.parse_args(argv).out))


if __name__ == "__main__":
    main()
