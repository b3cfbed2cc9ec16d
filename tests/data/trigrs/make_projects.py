"""Write rainslide's own synthetic TRIGRS 2.1 projects (inputs only) and collect TRIGRS's
reference outputs for them.

    python tests/data/trigrs/make_projects.py            # (re)write the inputs
    python tests/data/trigrs/make_projects.py --run TRG  # run a TRIGRS binary TRG on every
                                                         # run and store its outputs in ref/

Three projects, all in SI units (m, s, Pa, N/m^3, m/s, m^2/s, 1/m, degrees):

``column/``  one cell (like TRIGRS's Srivastava-Yeh column, but on a 35 degree slope):
             a matrix of runs over TRIGRS's switches, one ``tr_in_<run>.txt`` each.
``grid/``    10 x 12 cells, one NODATA cell, two zones, slope, base depth, water table,
             background infiltration and the first period's rain as grids, three rain periods,
             flat and steep cells outside the slope limits, an exfiltration cell.
``routing/`` 9 x 7 cells with a D8 flow-direction grid and TopoIndex-style lists (receptor
             grid, computation order, receptors and weights proportional to the downslope
             gradient), written here from the DEM as TopoIndex 1.0.14 would (slofac.f with
             exponent 1): rain above K_s upslope runs off onto more permeable cells below.

Every input is generated from the formulas below (nothing is copied from TRIGRS's examples).
``--run`` does not build TRIGRS: it runs the binary it is given in a scratch copy of each
project (feeding the tr_in name on stdin, as trg asks for it when there is no tr_in.txt) and
keeps only the reference outputs: the list file of profiles (gzip), the grids of minimum
factor of safety, its depth, the pressure head there, the water table, runoff and
infiltration where the run saves them, and TRIGRS's log (gzip). See PROVENANCE.md.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
NODATA = -9999

# ------------------------------------------------------------------------------------------
# grids


def write_grid(path: Path, values: np.ndarray, cellsize: float, xll: float = 0.0,
               yll: float = 0.0, fmt: str = "{:.6g}") -> None:
    """An ESRI ASCII grid with the 6 header lines TRIGRS needs; ``values`` row 0 = north,
    NaN written as NODATA."""
    nrow, ncol = values.shape
    out = [f"ncols         {ncol}", f"nrows         {nrow}", f"xllcorner     {xll:.10g}",
           f"yllcorner     {yll:.10g}", f"cellsize      {cellsize:.10g}",
           f"NODATA_value  {NODATA}"]
    for row in values:
        out.append(" ".join(str(NODATA) if math.isnan(v) else fmt.format(v) for v in row))
    path.write_text("\n".join(out) + "\n")


def slope_degrees(elev: np.ndarray, cellsize: float) -> np.ndarray:
    """Steepest slope [degrees] by central differences (one-sided at the edges)."""
    gy, gx = np.gradient(elev, cellsize)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


# ------------------------------------------------------------------------------------------
# tr_in files (the TRIGRS 2.1 layout of USER_GUIDE Table 1)

FLAG_HELP = ('Save listing of pressure head and factor of safety ("flag")? (-9 sparse xmdv , '
             '-8 down-sampled xmdv, -7 full xmdv, -6 sparse ijz, -5 down-sampled ijz, -4 full '
             'ijz, -3 Z-P-Fs-saturation list -2 detailed Z-P-Fs, -1 Z-P-Fs list, 0 none). '
             'Enter flag value followed by down-sampling interval (integer).')


def _num(v: float) -> str:
    return f"{v:g}" if not isinstance(v, str) else v


def tr_in(p: dict) -> str:
    """The tr_in text of run parameters ``p`` (keys as below; ``style`` varies separators,
    logicals, line ends and list layout the way hand-edited TRIGRS files do)."""
    st = p.get("style", {})
    sep = st.get("sep", ", ")

    def row(*vals) -> str:
        return sep.join(_num(v) for v in vals)

    def lg(b: bool) -> str:
        return (".true." if b else ".false.") if st.get("dotted") else ("T" if b else "F")

    z = p["zones"]
    L = ["Name of project (up to 255 characters)", p["title"],
         "tx, nmax, mmax, zones", row(p["tx"], p["nmax"], p["mmax"], len(z)),
         "nzs, zmin, uww, nper, t", row(p["nzs"], p["zmin"], p["uww"], len(p["cri"]), p["t"]),
         "zmax, depth, rizero, Min_Slope_Angle (degrees), Max_Slope_Angle (degrees)",
         row(p["czmax"], p["dep"], p["crizero"], p["slomin"], p["slomax"])]
    for k, zone in enumerate(z, 1):
        L += [f"zone, {k}", "cohesion,phi,uws,diffus,K-sat,Theta-sat,Theta-res,Alpha",
              row(*(zone[key] for key in ("c", "phi", "uws", "dif", "ks", "ths", "thr",
                                          "alp")))]
    L += ["cri(1), cri(2), ..., cri(nper)", row(*p["cri"]),
          "capt(1), capt(2), ..., capt(n), capt(n+1)", row(*p["capt"])]
    files = p["files"]
    for head, key in (("File name of slope angle grid (slofil)", "slope"),
                      ("File name of digital elevation grid (elevfil)", "elev"),
                      ("File name of property zone grid (zonfil)", "zone"),
                      ("File name of depth grid (zfil)", "zmax"),
                      ("File name of initial depth of water table grid   (depfil)", "depth"),
                      ("File name of initial infiltration rate grid   (rizerofil)", "rizero")):
        L += [head, files.get(key, "none")]
    L.append("List of file name(s) of rainfall intensity for each period, (rifil())")
    L += [files.get(f"rain{j + 1}", "none") for j in range(len(p["cri"]))]
    for head, key in (("File name of grid of D8 runoff receptor cell numbers (nxtfil)", "nxt"),
                      ("File name of list of cells defining runoff computation order (ndxfil)",
                       "ndx"),
                      ("File name of list of all runoff receptor cells  (dscfil)", "dsc"),
                      ("File name of list of runoff weighting factors  (wffil)", "wf")):
        L += [head, files.get(key, "none")]
    o = p["out"]
    tsav = [_num(v) for v in p["tsav"]]
    times = ("\n".join(tsav) if st.get("times_per_line") else sep.join(tsav))
    L += ["Folder where output grid files will be stored  (folder)", p["folder"],
          "Identification code to be added to names of output files (suffix)", p["suffix"],
          "Save grid files of runoff? Enter T (.true.) or F (.false.)", lg(o["runoff"]),
          "Save grid of minimum factor of safety? Enter T (.true.) or F (.false.)",
          lg(o["fs"]),
          "Save grid of depth of minimum factor of safety? Enter T (.true.) or F (.false.)",
          lg(o["zfs"]),
          "Save grid of pressure head at depth of minimum factor of safety? Enter T (.true.) "
          "or F (.false.)", lg(o["pfs"]),
          "Save grid of computed water table depth or elevation? Enter T (.true.) or F "
          "(.false.) followed by 'depth,' or 'eleva'", f"{lg(o['wt'])}, depth",
          "Save grid files of actual infiltration rate? Enter T (.true.) or F (.false.)",
          lg(o["inf"]),
          "Save grid files of unsaturated zone basal flux? Enter T (.true.) or F (.false.)",
          lg(False), FLAG_HELP, row(p["flag"], 1),
          "Number of times to save output grids and (or) ijz/xmdv files", str(len(tsav)),
          "Times of output grids and (or) ijz/xmdv files", times,
          "Skip other timesteps? Enter T (.true.) or F (.false.)", lg(p["lskip"]),
          "Use analytic solution for fillable porosity?  Enter T (.true.) or F (.false.)",
          lg(p["lany"]),
          "Estimate positive pressure head in rising water table zone (i.e. in lower part of "
          "unsat zone)?  Enter T (.true.) or F (.false.)", lg(p["llus"]),
          "Use psi0=-1/alpha? Enter T (.true.) or F (.false.) (False selects the default "
          "value, psi0=0)", lg(p["lps0"]),
          "Log mass balance results?   Enter T (.true.) or F (.false.)", lg(False),
          'Flow direction (Enter "gener", "slope", or "hydro")', p["flowdir"],
          "Add steady background flux to transient infiltration rate to prevent drying "
          "beyond the initial conditions during periods of zero infiltration?",
          lg(p["bkgrof"]),
          'Specify file extension for output grids. Enter T (.true.) for ".asc" or F for '
          '".txt"', lg(True),
          "Ignore negative pressure head in computing factor of safety (saturated "
          "infiltration only)?   Enter T (.true.) or F (.false.)", lg(p["lpge0"]),
          "Ignore height of capillary fringe in computing pressure head for unsaturated "
          "infiltration option?   Enter T (.true.) or F (.false.)", lg(True),
          "Parameters for deep pressure-head estimate in SCOOPS ijz output: Depth below "
          "ground surface (positive, use negative value to cancel this option), pressure "
          "option (enter 'zero' , 'flow' , 'hydr' , or 'relh')", "-1.0,zero"]
    if st.get("notes"):
        L += ["", "*** Notes ***", "Anything below the last line is ignored by TRIGRS."]
    eol = "\r\n" if st.get("crlf") else "\n"
    return eol.join(L) + eol


NO_OUT = {"runoff": False, "fs": False, "zfs": False, "pfs": False, "wt": False,
          "inf": False}
ALL_OUT = {"runoff": False, "fs": True, "zfs": True, "pfs": True, "wt": True, "inf": True}
SWITCHES = {"lskip": False, "lany": True, "llus": True, "lps0": False, "flowdir": "gener",
            "bkgrof": True, "lpge0": True}

# ------------------------------------------------------------------------------------------
# column: one cell on a 35 degree slope

COL_UNSAT = {"c": 4000.0, "phi": 32.0, "uws": 20000.0, "dif": 5.0e-5, "ks": 2.0e-5,
             "ths": 0.40, "thr": 0.05, "alp": 3.5}
COL_SAT = dict(COL_UNSAT, alp=-3.5)  # alpha <= 0: TRIGRS's saturated (Iverson) model
COLUMN = {
    "slope": 35.0, "elev": 100.0,
    "base": {"title": "rainslide synthetic column", "tx": 4, "nmax": 30, "mmax": 100,
             "nzs": 25, "zmin": 0.0, "uww": 9810.0, "t": 14400.0, "czmax": 2.5, "dep": 2.0,
             "crizero": 2.0e-7, "slomin": 0.0, "slomax": 90.0, "zones": [COL_UNSAT],
             # 36 mm/h for an hour, then 108 mm/h (above K_s: infiltration capped), then dry
             "cri": [1.0e-5, 3.0e-5, 0.0], "capt": [0.0, 3600.0, 5400.0, 9000.0],
             "files": {"slope": "slope.asc", "elev": "elev.asc", "zone": "zones.asc"},
             "tsav": [0.0, 1800.0, 3600.0, 5400.0, 9000.0, 14400.0], "flag": -3,
             "out": NO_OUT, **SWITCHES},
}
SAT = {"zones": [COL_SAT], "flag": -2}
COLUMN_RUNS = {
    # unsaturated (Srivastava-Yeh / Gardner) zone above the water table
    "uf": {"doc": "unsaturated, finite depth (unsfin), psi0 = 0, water-table rise on"},
    "ui": {"doc": "unsaturated, infinite depth (unsinf); output 2000 s is not on a step "
                  "(TRIGRS reports 1800 s)", "mmax": -100,
           "tsav": [0.0, 2000.0, 3600.0, 5400.0, 9000.0, 14400.0],
           "style": {"sep": "\t", "dotted": True}},
    "uf_psi0": {"doc": "psi0 = -1/alpha (lps0)", "lps0": True},
    "uf_nollus": {"doc": "no positive pressure from the rising water table (llus = F)",
                  "llus": False},
    "uf_nobkg": {"doc": "no steady background flux added to the rain (bkgrof = F)",
                 "bkgrof": False},
    "uf_vfnum": {"doc": "numerical fillable porosity (lany = F)", "lany": False},
    "uf_slope": {"doc": "beta = cos^2(delta) (flow direction 'slope')", "flowdir": "slope"},
    "uf_hydro": {"doc": "beta = 1 (flow direction 'hydro')", "flowdir": "hydro"},
    "uf_skip": {"doc": "skip the steps between output times (lskip)", "lskip": True},
    "uf_shallow": {"doc": "water table 0.2 m < 1/alpha: tension saturated to the surface, "
                          "the saturated solution inside unsfin", "dep": 0.2},
    # saturated (Iverson 2000) model: alpha <= 0
    "sf": {"doc": "saturated, finite depth (satfin), detailed list (-2)", **SAT},
    "si": {"doc": "saturated, infinite depth (satinf)", **SAT, "mmax": -100,
           "style": {"crlf": True, "times_per_line": True}},
    "sf_neg": {"doc": "negative pressure head kept in FS (lpge0 = F)", **SAT, "lpge0": False},
    "si_neg": {"doc": "infinite depth, negative pressure head kept in FS", **SAT,
               "mmax": -100, "lpge0": False},
    "sf_slope": {"doc": "beta = cos^2(delta)", **SAT, "flowdir": "slope"},
    "sf_hydro": {"doc": "beta = 1", **SAT, "flowdir": "hydro"},
    "si_zmin": {"doc": "shallowest node at zmin = 0.05 m, infinite depth", **SAT,
                "mmax": -100, "zmin": 0.05},
    "sf_steady": {"doc": "background infiltration >= K_s cos^2(delta): TRIGRS sets "
                         "rizero/K_s = cos(delta) and beta = 0", **SAT, "crizero": 2.0e-5},
    "sf_exfil": {"doc": "water table at the surface, upward seepage (rizero < 0, its grid)",
                 **SAT, "dep": 0.0, "crizero": -1.0,
                 "files": dict(COLUMN["base"]["files"], rizero="rizero_exfil.asc")},
    "sv1": {"doc": "one-step savage() driver (tx = 1, one output time): computes at t, "
                   "labels it with the output time", **SAT, "tx": 1, "tsav": [5400.0]},
}
RIZERO_EXFIL = -1.0e-7

# ------------------------------------------------------------------------------------------
# grid: 10 x 12 cells, two zones


def grid_fields() -> dict[str, np.ndarray]:
    """DEM and soil fields of the grid project, row 0 = north."""
    nrow, ncol, h = 12, 10, 10.0
    r, c = np.mgrid[0:nrow, 0:ncol].astype(float)
    x, y = c * h, (nrow - 1 - r) * h
    elev = 100.0 + 0.55 * y + 18.0 * np.exp(-((x - 45.0) / 30.0) ** 2) * (y / 110.0) ** 2 \
        - 6.0 * np.exp(-((x - 45.0) / 12.0) ** 2)
    elev[10:, :] = np.minimum(elev[10:, :], elev[10, :].min())  # a flat valley floor
    slope = slope_degrees(elev, h)
    slope[10:, :] = 0.0
    slope[0, 0] = 62.0   # a scarp above slope_max = 60
    slope[5, 3] = 1.0    # below slope_min = 2
    zones = np.where(r + 0.4 * np.abs(c - 4.5) < 6.5, 1, 2).astype(float)
    zmax = np.clip(0.8 + 0.25 * r - 0.01 * slope, 0.6, 3.0).round(2)
    zmax[2, 7] = 0.0     # bedrock at the surface: TRIGRS's zmax <= 1e-4 default
    depth = (0.7 * zmax + 0.15 * np.cos(c)).round(2)
    depth[1, 1] = zmax[1, 1] + 0.5  # water table below the base
    rizero = (1.0e-8 * (1.0 + 0.3 * r)).round(10)
    depth[9, 5], rizero[9, 5] = 0.0, -2.0e-8  # exfiltration: water table at the surface
    rain1 = (4.0e-6 + 4.0e-6 * (1 - r / (nrow - 1)) * (0.5 + 0.5 * np.sin(c))).round(9)
    out = {"elev": elev.round(3), "slope": slope.round(2), "zones": zones, "zmax": zmax,
           "depth": depth, "rizero": rizero, "rain1": rain1}
    for v in out.values():
        v[0, 9] = np.nan  # one NODATA cell in every grid
    return out


GRID_Z1 = {"c": 3000.0, "phi": 34.0, "uws": 19500.0, "dif": 2.0e-5, "ks": 8.0e-6,
           "ths": 0.42, "thr": 0.06, "alp": 2.5}
GRID_Z2 = {"c": 1500.0, "phi": 30.0, "uws": 20500.0, "dif": 6.0e-5, "ks": 2.0e-5,
           "ths": 0.45, "thr": 0.08, "alp": 1.8}
GRID = {
    "cellsize": 10.0, "xll": 500000.0, "yll": 4100000.0,
    "base": {"title": "rainslide synthetic grid, two zones", "tx": 6, "nmax": 30, "mmax": 100,
             "nzs": 10, "zmin": 0.0, "uww": 9810.0, "t": 21600.0, "czmax": -1.0,
             "dep": -1.0, "crizero": -1.0, "slomin": 2.0, "slomax": 60.0,
             "zones": [dict(GRID_Z1, alp=-2.5), dict(GRID_Z2, alp=-1.8)],
             "cri": [-1.0, 1.2e-5, 0.0], "capt": [0.0, 7200.0, 10800.0, 18000.0],
             "files": {"slope": "slope.asc", "elev": "elev.asc", "zone": "zones.asc",
                       "zmax": "zmax.asc", "depth": "depth.asc", "rizero": "rizero.asc",
                       "rain1": "rain1.asc", "rain2": "none", "rain3": "none"},
             "tsav": [3600.0, 10800.0, 21600.0], "flag": -1, "out": ALL_OUT, **SWITCHES},
}
GRID_RUNS = {
    "g_sf": {"doc": "saturated, finite depth (satfin)"},
    "g_si": {"doc": "saturated, infinite depth (satinf)", "mmax": -100},
    "g_uf": {"doc": "unsfin: zone 1 unsaturated, zone 2 saturated (alpha < 0)", "flag": -3,
             "zones": [GRID_Z1, dict(GRID_Z2, alp=-1.8)]},
    "g_ui": {"doc": "unsinf: both zones unsaturated", "flag": -3, "mmax": -100,
             "zones": [GRID_Z1, GRID_Z2], "style": {"notes": True}},
}

# ------------------------------------------------------------------------------------------
# routing: 9 x 7 cells, TopoIndex-style lists

TOPO_DIRS = {(-1, -1): 1, (-1, 0): 2, (-1, 1): 3, (0, -1): 4, (0, 0): 5, (0, 1): 6,
             (1, -1): 7, (1, 0): 8, (1, 1): 9}
"""TopoIndex's flow-direction numbers (row offset, column offset; row -1 = north)."""


def routing_fields() -> dict[str, np.ndarray]:
    nrow, ncol, h = 9, 7, 10.0
    r, c = np.mgrid[0:nrow, 0:ncol].astype(float)
    elev = 150.0 - 3.1 * r + 1.6 * np.abs(c - 3.0) + 0.07 * c - 0.013 * (r * c % 3)
    slope = slope_degrees(elev, h)
    zones = np.where(r < 4, 1, 2).astype(float)
    return {"elev": elev.round(3), "slope": slope.round(2), "zones": zones}


def d8(elev: np.ndarray, h: float) -> np.ndarray:
    """TopoIndex flow directions: the steepest descent among the 8 neighbours (5: none)."""
    nrow, ncol = elev.shape
    out = np.full(elev.shape, 5, dtype=int)
    for i in range(nrow):
        for j in range(ncol):
            best = 0.0
            for (di, dj), code in TOPO_DIRS.items():
                a, b = i + di, j + dj
                if (di, dj) == (0, 0) or not (0 <= a < nrow and 0 <= b < ncol):
                    continue
                s = (elev[a, b] - elev[i, j]) / (h * math.hypot(di, dj))
                if s < best:
                    best, out[i, j] = s, code
    return out


def topoindex_lists(elev: np.ndarray, dirs: np.ndarray, h: float, pwr: float = 1.0):
    """TopoIndex's outputs for a DEM without NODATA: the D8 receptor grid (cell numbers), the
    computation order, and each cell's receptors and weights (slofac.f: weights |dz/dx|^pwr
    over the downslope neighbours, normalized, below 0.001 dropped, rounded to 3 decimals,
    the remainder given to the D8 receptor; a cell without a downslope neighbour keeps its
    water with weight 1)."""
    nrow, ncol = elev.shape
    num = np.arange(1, nrow * ncol + 1).reshape(nrow, ncol)
    inv = {v: k for k, v in TOPO_DIRS.items()}
    nxt = np.zeros_like(num)
    receptors: list[list[tuple[int, float]]] = []
    for i in range(nrow):
        for j in range(ncol):
            di, dj = inv[int(dirs[i, j])]
            a, b = i + di, j + dj
            nxt[i, j] = num[a, b] if 0 <= a < nrow and 0 <= b < ncol else num[i, j]
            w = {}
            for (di, dj), _ in sorted(TOPO_DIRS.items(), key=lambda kv: kv[1]):
                a, b = i + di, j + dj
                if not (0 <= a < nrow and 0 <= b < ncol) or (di, dj) == (0, 0):
                    continue
                s = (elev[a, b] - elev[i, j]) / (h * math.hypot(di, dj))
                if s < 0:
                    w[int(num[a, b])] = abs(s) ** pwr
            total = sum(w.values())
            w = {k: round(v / total, 3) for k, v in w.items() if v / total >= 0.001}
            w = {k: v for k, v in w.items() if v > 0}
            if not w:
                receptors.append([(int(nxt[i, j]), 1.0)])
                continue
            rest = 1.0 - sum(w.values())
            if int(nxt[i, j]) in w:
                w[int(nxt[i, j])] += rest
            receptors.append(list(w.items()))  # in TopoIndex's neighbour order
    flat = elev.ravel()
    order = sorted(range(flat.size), key=lambda k: (-flat[k], k))
    pos = {cell: n for n, cell in enumerate(order)}
    for k, rec in enumerate(receptors):
        for cell, _ in rec:
            assert cell - 1 == k or pos[cell - 1] > pos[k], "a receptor before its donor"
    return nxt, [k + 1 for k in order], receptors


ROUT_Z1 = {"c": 2500.0, "phi": 33.0, "uws": 19500.0, "dif": 1.0e-5, "ks": 2.0e-6,
           "ths": 0.40, "thr": 0.07, "alp": -2.0}
ROUT_Z2 = {"c": 2000.0, "phi": 31.0, "uws": 20000.0, "dif": 8.0e-5, "ks": 3.0e-5,
           "ths": 0.43, "thr": 0.06, "alp": -1.5}
ROUTING = {
    "cellsize": 10.0, "xll": 0.0, "yll": 0.0, "pwr": 1.0,
    "base": {"title": "rainslide synthetic routing", "tx": 3, "nmax": 30, "mmax": 100,
             "nzs": 10, "zmin": 0.0, "uww": 9810.0, "t": 10800.0, "czmax": 1.5, "dep": 1.2,
             "crizero": 1.0e-8, "slomin": 0.0, "slomax": 90.0, "zones": [ROUT_Z1, ROUT_Z2],
             # 18 mm/h > K_s of zone 1 (7.2 mm/h), < K_s of zone 2: runoff from above
             # infiltrates below
             "cri": [5.0e-6, 1.0e-6], "capt": [0.0, 5400.0, 10800.0],
             "files": {"slope": "slope.asc", "elev": "elev.asc", "zone": "zones.asc",
                       "nxt": "TIdscelGrid_synth.asc", "ndx": "TIcelindxList_synth.txt",
                       "dsc": "TIdscelList_synth.txt", "wf": "TIwfactorList_synth.txt"},
             "tsav": [5400.0, 10800.0], "flag": -1,
             "out": dict(ALL_OUT, runoff=True, wt=False), **SWITCHES},
}
ROUTING_RUNS = {
    "r_sf": {"doc": "saturated, finite depth, runoff routed over the TopoIndex lists"},
    "r_noroute": {"doc": "the same without routing files (none): rain above K_s is lost",
                  "files": {"slope": "slope.asc", "elev": "elev.asc", "zone": "zones.asc"}},
}

PROJECTS = {"column": (COLUMN, COLUMN_RUNS), "grid": (GRID, GRID_RUNS),
            "routing": (ROUTING, ROUTING_RUNS)}


def run_params(project: str, run: str) -> dict:
    """The full parameters of one run (base updated by the run's own)."""
    spec, runs = PROJECTS[project]
    p = dict(spec["base"])
    p.update({k: v for k, v in runs[run].items() if k != "doc"})
    p["folder"] = f"ref/{run}/"
    p["suffix"] = run[:8]
    return p


# ------------------------------------------------------------------------------------------
def write_inputs() -> None:
    d = HERE / "column"
    d.mkdir(exist_ok=True)
    one = np.ones((1, 1))
    write_grid(d / "slope.asc", one * COLUMN["slope"], 10.0)
    write_grid(d / "elev.asc", one * COLUMN["elev"], 10.0)
    write_grid(d / "zones.asc", one, 10.0)
    write_grid(d / "rizero_exfil.asc", one * RIZERO_EXFIL, 10.0)

    d = HERE / "grid"
    d.mkdir(exist_ok=True)
    for name, v in grid_fields().items():
        write_grid(d / f"{name}.asc", v, GRID["cellsize"], GRID["xll"], GRID["yll"])

    d = HERE / "routing"
    d.mkdir(exist_ok=True)
    f = routing_fields()
    h = ROUTING["cellsize"]
    for name, v in f.items():
        write_grid(d / f"{name}.asc", v, h)
    dirs = d8(f["elev"], h)
    write_grid(d / "directions.asc", dirs.astype(float), h)
    nxt, order, receptors = topoindex_lists(f["elev"], dirs, h, ROUTING["pwr"])
    write_grid(d / "TIdscelGrid_synth.asc", nxt.astype(float), h)
    (d / "TIcelindxList_synth.txt").write_text(
        "".join(f"{n:12d}{c:12d}\n" for n, c in enumerate(order, 1)))
    dsc, wf = [], []
    for k, rec in enumerate(receptors, 1):
        dsc += [f"{NODATA:12d}", f"{k:12d}"] + [f"{c:12d}" for c, _ in rec]
        wf += [f"{NODATA:12d}", f"{k:12d}"] + [f"{w:6.3f}" for _, w in rec]
    (d / "TIdscelList_synth.txt").write_text("\n".join(dsc) + "\n")
    (d / "TIwfactorList_synth.txt").write_text("\n".join(wf) + "\n")
    nwf = sum(len(r) for r in receptors)
    (d / "TIgrid_size.txt").write_text(
        " imax      nrow      ncol      nwf\n"
        f"{nxt.size:12d}{nxt.shape[0]:12d}{nxt.shape[1]:12d}{nwf:12d}\n \n")

    for project, (_, runs) in PROJECTS.items():
        for run in runs:
            text = tr_in(run_params(project, run))
            (HERE / project / f"tr_in_{run}.txt").write_bytes(text.encode("ascii"))


KEEP = ("TRlist_z_p_fs_", "TRfs_min_", "TRz_at_fs_min_", "TRp_at_fs_min_", "TRwater_depth_",
        "TRrunoffPer", "TRinfilratPer")


def run_trigrs(trg: Path) -> list[dict]:
    """Run ``trg`` on every run in a scratch copy; store the kept outputs in ref/<run>/."""
    table = []
    for project, (_, runs) in PROJECTS.items():
        for run in runs:
            with tempfile.TemporaryDirectory() as tmp:
                work = Path(tmp) / project
                shutil.copytree(HERE / project, work, ignore=shutil.ignore_patterns("ref"))
                (work / "ref" / run).mkdir(parents=True)
                res = subprocess.run([str(trg)], cwd=work, input=f"tr_in_{run}.txt\n",
                                     capture_output=True, text=True, timeout=600)
                if res.returncode != 0 or "TRIGRS finished" not in res.stdout:
                    sys.exit(f"{project}/{run}: TRIGRS failed ({res.returncode}):\n"
                             f"{res.stdout[-2000:]}\n{res.stderr[-2000:]}")
                dest = HERE / project / "ref" / run
                if dest.exists():
                    shutil.rmtree(dest)
                dest.mkdir(parents=True)
                files = []
                for src in sorted((work / "ref" / run).iterdir()):
                    if not src.name.startswith(KEEP):
                        continue
                    if src.name.startswith("TRlist"):
                        out = dest / (src.name + ".gz")
                        out.write_bytes(gzip.compress(src.read_bytes(), mtime=0))
                    else:
                        out = dest / src.name
                        shutil.copyfile(src, out)
                    files.append(out.name)
                logf = dest / "TrigrsLog.txt.gz"
                logf.write_bytes(gzip.compress((work / "TrigrsLog.txt").read_bytes(), mtime=0))
                files.append(logf.name)
                size = sum((dest / n).stat().st_size for n in files)
                table.append({"project": project, "run": run, "doc": runs[run]["doc"],
                              "files": files, "bytes": size})
                print(f"{project}/{run}: {len(files)} files, {size} bytes")
    return table


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", metavar="TRG", type=Path,
                    help="a TRIGRS 2.1 trg binary to run on every project (not built here)")
    ap.add_argument("--table", metavar="JSON", type=Path,
                    help="with --run: write the runs, their files and sizes to JSON")
    a = ap.parse_args(argv)
    write_inputs()
    if a.run:
        table = run_trigrs(a.run.resolve())
        if a.table:
            a.table.write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
