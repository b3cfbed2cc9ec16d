"""Write examples/trigrs_synthetic/: a TRIGRS 2.1 project of our own (rainslide's inputs, no
TRIGRS data), run by ``rainslide trigrs examples/trigrs_synthetic/tr_in.txt --out runs/trigrs``.

    python examples/make_trigrs_synthetic.py [--out DIR]   (default: examples/trigrs_synthetic/)

A 40 x 30 grid of 10 m cells (lower-left corner (500000, 4100000)): a hillslope rising to the
west with a hollow along its middle, z = 0.35 x' + 4 sin(x'/25) - 6 exp(-((y - 150)/45)^2)
(x' the distance from the east edge, metres); its slope by central differences. Two zones: a
silty colluvium on the slope (zone 1) and a sandier soil in the hollow (zone 2). The soil is
thickest in the hollow (1.5 - 3 m, ``zmax.asc``), the water table lies at 60 % of it
(``depth.asc``). A 24 h storm of three periods (5 mm/h for 6 h, 30 mm/h for 6 h, 2 mm/h for
12 h) on a steady background infiltration, saturated model (alpha <= 0), finite depth; FS and
profiles at 6, 12 and 24 h (on TRIGRS's time steps). Every value is written with ``%.6g``:
the same files on every machine (tests/test_examples.py writes them again and compares).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NX, NY, CELL = 40, 30, 10.0
XLL, YLL = 500000.0, 4100000.0
OUT = Path(__file__).resolve().parent / "trigrs_synthetic"

ZONES = (  # c [Pa], phi [deg], gamma_s [N/m^3], D0 [m^2/s], Ks [m/s], theta_s, theta_r, alpha
    (4000.0, 32.0, 20000.0, 6.0e-5, 1.0e-5, 0.42, 0.06, -3.0),
    (2000.0, 34.0, 19500.0, 2.0e-4, 4.0e-5, 0.38, 0.04, -4.0),
)
RAIN = (5.0 / 3.6e6, 30.0 / 3.6e6, 2.0 / 3.6e6)  # m/s
CAPT = (0.0, 21600.0, 43200.0, 86400.0)
TIMES = (21600.0, 43200.0, 86400.0)


def fields() -> dict[str, np.ndarray]:
    """The grids (row 0 = north)."""
    y, x = np.mgrid[0:NY, 0:NX] * CELL + CELL / 2
    y = y[::-1]  # row 0 is the northern row
    xe = NX * CELL - x  # distance from the east edge
    hollow = np.exp(-(((y - 150.0) / 45.0) ** 2))
    elev = 200.0 + 0.35 * xe + 4.0 * np.sin(xe / 25.0) - 6.0 * hollow
    gy, gx = np.gradient(elev, CELL)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    zones = np.where(hollow > 0.5, 2, 1)
    zmax = 1.5 + 1.5 * hollow
    return {"elev": elev, "slope": slope, "zones": zones.astype(float), "zmax": zmax,
            "depth": 0.6 * zmax}


def write_grid(path: Path, values: np.ndarray, xll: float = XLL, yll: float = YLL,
               cell: float = CELL) -> None:
    ny, nx = values.shape
    head = [f"ncols         {nx}", f"nrows         {ny}", f"xllcorner     {xll:.10g}",
            f"yllcorner     {yll:.10g}", f"cellsize      {cell:.10g}", "NODATA_value  -9999"]
    rows = [" ".join(f"{v:.6g}" for v in row) for row in values]
    path.write_text("\n".join(head + rows) + "\n")


def tr_in(title: str = "rainslide synthetic hillslope with a hollow (saturated, finite depth)",
          zones=ZONES, rain=RAIN, capt=CAPT, times=TIMES, suffix: str = "synth",
          tx: int = 1) -> str:
    """The tr_in text (TRIGRS 2.1's layout, USER_GUIDE Table 1); ``tx``: TRIGRS's time steps
    per rain period (an output time falls on the nearest step: with 1, on a period's end)."""
    def row(*v):
        return ", ".join(f"{x:g}" if not isinstance(x, str) else x for x in v)

    lines = ["Name of project (up to 255 characters)",
             title,
             "tx, nmax, mmax, zones", row(tx, 30, 100, len(zones)),
             "nzs, zmin, uww, nper, t", row(10, 0.001, 9810.0, len(rain), capt[-1]),
             "zmax, depth, rizero, Min_Slope_Angle (degrees), Max_Slope_Angle (degrees)",
             row(-1, -1, 1.0e-8, 0.0, 90.0)]
    for k, z in enumerate(zones, 1):
        lines += [f"zone, {k}", "cohesion,phi,uws,diffus,K-sat,Theta-sat,Theta-res,Alpha",
                  row(*z)]
    lines += ["cri(1), cri(2), ..., cri(nper)", row(*rain),
              "capt(1), capt(2), ..., capt(n), capt(n+1)", row(*capt)]
    files = [("slope angle grid (slofil)", "slope.asc"),
             ("digital elevation grid (elevfil)", "elev.asc"),
             ("property zone grid (zonfil)", "zones.asc"), ("depth grid (zfil)", "zmax.asc"),
             ("initial depth of water table grid (depfil)", "depth.asc"),
             ("initial infiltration rate grid (rizerofil)", "none")]
    for what, name in files:
        lines += [f"File name of {what}", name]
    lines.append("List of file name(s) of rainfall intensity for each period, (rifil())")
    lines += ["none"] * len(rain)
    for what in ("grid of D8 runoff receptor cell numbers (nxtfil)",
                 "list of cells defining runoff computation order (ndxfil)",
                 "list of all runoff receptor cells (dscfil)",
                 "list of runoff weighting factors (wffil)"):
        lines += [f"File name of {what}", "none"]
    yes, no = "T", "F"
    lines += ["Folder where output grid files will be stored (folder)", "./",
              "Identification code to be added to names of output files (suffix)", suffix]
    for q, a in (("runoff", no), ("minimum factor of safety", yes),
                 ("depth of minimum factor of safety", yes),
                 ("pressure head at depth of minimum factor of safety", yes)):
        lines += [f"Save grid {'files ' if q == 'runoff' else ''}of {q}? Enter T (.true.) or F "
                  "(.false.)", a]
    lines += ["Save grid of computed water table depth or elevation? Enter T (.true.) or F "
              "(.false.) followed by 'depth,' or 'eleva'", "F, depth",
              "Save grid files of actual infiltration rate? Enter T (.true.) or F (.false.)", no,
              "Save grid files of unsaturated zone basal flux? Enter T (.true.) or F (.false.)",
              no,
              'Save listing of pressure head and factor of safety ("flag")? (-9 sparse xmdv , '
              "-8 down-sampled xmdv, -7 full xmdv, -6 sparse ijz, -5 down-sampled ijz, -4 full "
              "ijz, -3 Z-P-Fs-saturation list -2 detailed Z-P-Fs, -1 Z-P-Fs list, 0 none). "
              "Enter flag value followed by down-sampling interval (integer).", "0,1",
              "Number of times to save output grids and (or) ijz/xmdv files", str(len(times)),
              "Times of output grids and (or) ijz/xmdv files", row(*times),
              "Skip other timesteps? Enter T (.true.) or F (.false.)", no,
              "Use analytic solution for fillable porosity?  Enter T (.true.) or F (.false.)",
              yes,
              "Estimate positive pressure head in rising water table zone (i.e. in lower part "
              "of unsat zone)?  Enter T (.true.) or F (.false.)", yes,
              "Use psi0=-1/alpha? Enter T (.true.) or F (.false.) (False selects the default "
              "value, psi0=0)", no,
              "Log mass balance results?   Enter T (.true.) or F (.false.)", no,
              'Flow direction (Enter "gener", "slope", or "hydro")', "gener",
              "Add steady background flux to transient infiltration rate to prevent drying "
              "beyond the initial conditions during periods of zero infiltration?", yes,
              'Specify file extension for output grids. Enter T (.true.) for ".asc" or F for '
              '".txt"', yes,
              "Ignore negative pressure head in computing factor of safety (saturated "
              "infiltration only)?   Enter T (.true.) or F (.false.)", yes,
              "Ignore height of capillary fringe in computing pressure head for unsaturated "
              "infiltration option?   Enter T (.true.) or F (.false.)", yes,
              "Parameters for deep pressure-head estimate in SCOOPS ijz output: Depth below "
              "ground surface (positive, use negative value to cancel this option), pressure "
              "option (enter 'zero' , 'flow' , 'hydr' , or 'relh')", "-1.0,zero"]
    return "\n".join(lines) + "\n"


def write(out: Path = OUT) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, values in fields().items():
        write_grid(out / f"{name}.asc", values)
    (out / "tr_in.txt").write_text(tr_in())
    return out / "tr_in.txt"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    print(write(ap.parse_args(argv).out))


if __name__ == "__main__":
    main()
