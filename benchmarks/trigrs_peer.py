"""TRIGRS's own example projects through ``rainslide trigrs`` and through TRIGRS 2.1, node by
node, and the wall time of both (issue 20, "Proof").

    python benchmarks/trigrs_peer.py --trg PATH/trg --projects DIR [--speed] [--big N]

``DIR`` is a copy of TRIGRS's repository files (its ``tr_in*.txt`` and ``data/``; nothing of
it is in this repository). Each project is copied to a scratch folder twice: TRIGRS runs in
one (``trg`` reads ``tr_in.txt``, or asks for the tr_in name on stdin), ``run_trigrs`` in the
other (its files resolved from that folder, as TRIGRS resolves them). Compared: TRIGRS's list
file (flag -2, 5 significant digits) against our ``columns.nc`` at every node and output time
of every cell TRIGRS computes (max |d psi| [m], max |d FS|), and where TRIGRS writes them its
minimum-FS grids against ``maps/fs_min_<k>.asc`` (% of cells within 2e-3, whether the same
cells are below 1). Targets: 2e-3 m, 2e-3, >= 95 % of cells.

``--speed`` adds the wall time of the tutorial grid and of a synthetic N x N saturated grid
(``--big``, default 500: a smooth DEM z = 40 sin(x/70) cos(y/90) + 0.15 x, its slope, one
zone, 3 rain periods, 3 output times on TRIGRS's time steps: with tx = 1 it substitutes the
step before for a time between steps, and where two output times fall on one step its first
grid is left 0), each run by TRIGRS and by ``run_trigrs`` in the same
process order, as cells x output times per second; the machine's load average is printed
with them. Prints a table and writes ``benchmarks/results/trigrs_peer.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coupling.io.grids import read_asc  # noqa: E402
from coupling.trigrs.inputs import read_tr_in  # noqa: E402
from coupling.trigrs.outputs import read_list_file  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "trigrs_peer.json"
TOL_PSI, TOL_FS, TOL_CELLS = 2e-3, 2e-3, 0.95

PROJECTS = {  # label: (tr_in file in DIR, what it is)
    "sy": ("tr_in_sy.txt", "Srivastava-Yeh column (unsaturated, infinite depth)"),
    "flume": ("tr_in_flume.txt", "USGS debris-flow flume (saturated, infinite depth)"),
    "mc": ("tr_in_mc.txt", "Minor Creek (saturated, infinite depth)"),
    "tutorial": ("tr_in.txt", "10 x 10 tutorial grid, two zones (saturated, finite depth)"),
}


def _copy_project(src: Path, dest: Path, tr_in: str) -> Path:
    dest.mkdir(parents=True)
    shutil.copytree(src / "data", dest / "data")
    (dest / "Data").symlink_to("data")  # the tutorial names Data/tutorial/...
    shutil.copyfile(src / tr_in, dest / tr_in)
    return dest / tr_in


def run_peer(trg: Path, work: Path, tr_in: str) -> float:
    """Run TRIGRS in ``work``; its wall time [s]."""
    stdin = "" if tr_in == "tr_in.txt" else f"{tr_in}\n"
    t0 = time.perf_counter()
    res = subprocess.run([str(trg)], cwd=work, input=stdin, capture_output=True, text=True,
                         timeout=3600)
    wall = time.perf_counter() - t0
    if res.returncode != 0 or "TRIGRS finished" not in res.stdout:
        sys.exit(f"{work / tr_in}: TRIGRS failed ({res.returncode}): {res.stdout[-800:]}"
                 f"{res.stderr[-800:]}")
    return wall


def run_ours(tr_in: Path, out: Path) -> tuple[dict, float]:
    from coupling.trigrs.run import run_trigrs

    t0 = time.perf_counter()
    summary = run_trigrs(tr_in, out, workdir=tr_in.parent)
    wall = time.perf_counter() - t0
    if summary["status"] != "done":
        sys.exit(f"{tr_in}: rainslide trigrs: {summary['status']}: {summary['message']}")
    return summary, wall


def compare(tr_in: Path, peer_dir: Path, out: Path) -> dict:
    """Our run in ``out`` against TRIGRS's outputs of the same project in ``peer_dir``."""
    import xarray as xr

    pj = read_tr_in(tr_in, workdir=tr_in.parent)
    folder = peer_dir / pj.output_folder.relative_to(pj.workdir)
    ref = read_list_file(folder / f"TRlist_z_p_fs_{pj.suffix}.txt")
    with xr.open_dataset(out / "columns.nc", engine="h5netcdf") as ds:
        idx = ref.cell - 1
        ours = {k: ds[v].values[:, idx, :].transpose(1, 0, 2)
                for k, v in (("p", "pressure_head"), ("fs", "factor_of_safety"))}
        z = np.broadcast_to(ds.node_depth.values[idx][:, None, :], ref["z"].shape)
    ok = ~np.isnan(ours["p"][:, 0, 0])
    dp = np.abs(ours["p"] - ref["p"])[ok]
    dfs = np.abs(ours["fs"] - ref["fs"])[ok]
    rec = {"cells": int(ref.cell.size), "cells_compared": int(ok.sum()),
           "output_times": [float(t) for t in ref.time], "nodes": int(ref["z"].shape[2]),
           "max_dz": float(np.abs(z - ref["z"])[ok].max()),
           "max_dpsi": float(dp.max()), "max_dfs": float(dfs.max()),
           "max_dpsi_per_time": [float(v) for v in dp.max(axis=(0, 2))],
           "max_dfs_per_time": [float(v) for v in dfs.max(axis=(0, 2))]}
    grids = []
    ext = ".asc" if pj.asc_extension else ".txt"
    for k in range(1, ref.time.size + 1):
        g = folder / f"TRfs_min_{pj.suffix}_{k}{ext}"
        if not g.is_file():
            continue
        theirs = read_asc(g).values
        mine = read_asc(out / "maps" / f"fs_min_{k}.asc").values
        cells = ~np.isnan(theirs)
        d = np.abs(mine[cells] - theirs[cells])
        grids.append({"k": k, "cells": int(cells.sum()),
                      "same_nodata": bool(np.array_equal(cells, ~np.isnan(mine))),
                      "within": float(np.mean(d <= TOL_FS)), "max_dfs_min": float(d.max()),
                      "below_1_ours": int(np.sum(mine[cells] < 1)),
                      "below_1_trigrs": int(np.sum(theirs[cells] < 1)),
                      "same_below_1": bool(np.array_equal(mine[cells] < 1,
                                                          theirs[cells] < 1))})
    rec["fs_min_grids"] = grids
    rec["meets_target"] = bool(rec["max_dpsi"] <= TOL_PSI and rec["max_dfs"] <= TOL_FS and all(
        g["within"] >= TOL_CELLS and g["same_below_1"] for g in grids))
    return rec


# ------------------------------------------------------------------------------------------
# the synthetic speed grid


def _write_grid(path: Path, values: np.ndarray, cellsize: float) -> None:
    nrow, ncol = values.shape
    head = (f"ncols {ncol}\nnrows {nrow}\nxllcorner 0\nyllcorner 0\ncellsize {cellsize:g}\n"
            "NODATA_value -9999\n")
    with path.open("w") as fh:
        fh.write(head)
        np.savetxt(fh, values, fmt="%.6g")


def _make_projects():
    """tests/data/trigrs/make_projects.py (its grid writer, slope and tr_in layout)."""
    import importlib.util

    path = ROOT / "tests" / "data" / "trigrs" / "make_projects.py"
    spec = importlib.util.spec_from_file_location("_trigrs_make_projects", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def write_big_project(folder: Path, n: int) -> Path:
    """A saturated, finite-depth n x n project from formulas (module docstring)."""
    mp = _make_projects()
    h = 10.0
    y, x = np.mgrid[0:n, 0:n] * h
    elev = 40.0 * np.sin(x / 70.0) * np.cos(y / 90.0) + 0.15 * x + 500.0
    folder.mkdir(parents=True, exist_ok=True)
    _write_grid(folder / "elev.asc", elev, h)
    _write_grid(folder / "slope.asc", mp.slope_degrees(elev, h), h)
    (folder / "tr_in.txt").write_text(mp.tr_in(big_params(n, mp)))
    return folder / "tr_in.txt"


def big_params(n: int, mp) -> dict:
    """One zone (saturated: alpha < 0), base 2.5 m, water table 1.5 m, 3 rain periods."""
    zone = {"c": 3000.0, "phi": 33.0, "uws": 20000.0, "dif": 5.0e-5, "ks": 2.0e-5,
            "ths": 0.40, "thr": 0.05, "alp": -3.5}
    return {"title": f"rainslide synthetic {n} x {n} saturated grid", "tx": 1, "nmax": 30,
            "mmax": 100, "nzs": 10, "zmin": 0.001, "uww": 9810.0, "t": 86400.0,
            "czmax": 2.5, "dep": 1.5, "crizero": 1.0e-8, "slomin": 0.0, "slomax": 90.0,
            "zones": [zone], "cri": [5.0e-6, 2.0e-5, 1.0e-6],
            "capt": [0.0, 21600.0, 43200.0, 86400.0],
            "files": {"slope": "slope.asc", "elev": "elev.asc"}, "folder": "./",
            "suffix": "big", "out": dict(mp.NO_OUT, fs=True, zfs=True, pfs=True),
            "tsav": [21600.0, 43200.0, 86400.0], "flag": 0, **mp.SWITCHES}


def speed(trg: Path, tr_in: Path, scratch: Path, label: str, cells: int, nt: int) -> dict:
    peer = scratch / f"speed_trg_{label}"
    ours = scratch / f"speed_rs_{label}"
    shutil.copytree(tr_in.parent, peer, symlinks=True)
    shutil.copytree(tr_in.parent, ours, symlinks=True)
    tw = run_peer(trg, peer, tr_in.name)
    summary, rw = run_ours(ours / tr_in.name, ours / "out")
    pj = read_tr_in(ours / tr_in.name)
    folder = peer / pj.output_folder.relative_to(pj.workdir)
    within, same, differ = [], [], []
    for k in range(1, nt + 1):
        theirs = read_asc(folder / f"TRfs_min_{pj.suffix}_{k}.asc").values
        mine = read_asc(ours / "out" / "maps" / f"fs_min_{k}.asc").values
        c = ~np.isnan(theirs)
        within.append(float(np.mean(np.abs(mine[c] - theirs[c]) <= TOL_FS)))
        same.append(bool(np.array_equal(mine[c] < 1, theirs[c] < 1)))
        # the cells on either side of 1: |FS - 1| within TRIGRS's 4-digit print?
        dif = (mine[c] < 1) != (theirs[c] < 1)
        differ.append({"cells": int(dif.sum()),
                       "max_abs_fs_minus_1": float(np.max(np.abs(mine[c][dif] - 1), initial=0))})
    return {"label": label, "cells": cells, "output_times": nt, "trigrs_wall": tw,
            "rainslide_wall": rw, "rainslide_hydro_wall": summary["hydro_wall_time"],
            "trigrs_rate": cells * nt / tw, "rainslide_rate": cells * nt / rw,
            "fs_min_within": within, "fs_min_same_below_1": same,
            "fs_min_other_side_of_1": differ}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trg", type=Path, required=True, help="a TRIGRS 2.1 trg binary")
    ap.add_argument("--projects", type=Path, required=True,
                    help="a copy of TRIGRS's repository files (tr_in*.txt, data/)")
    ap.add_argument("--only", nargs="*", choices=sorted(PROJECTS), default=None)
    ap.add_argument("--speed", action="store_true", help="also time the tutorial and a big grid")
    ap.add_argument("--big", type=int, default=500, help="side of the synthetic speed grid")
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    trg, src = a.trg.resolve(), a.projects.resolve()
    res: dict = {"trg": str(trg), "projects_dir": str(src), "targets": {
        "psi": TOL_PSI, "fs": TOL_FS, "cells": TOL_CELLS}, "projects": {}, "speed": []}
    with tempfile.TemporaryDirectory(prefix="trigrs_peer_") as tmp:
        scratch = Path(tmp)
        print(f"{'project':9} {'cells x times x nodes':>22} {'max|dpsi| m':>12} "
              f"{'max|dFS|':>10} {'fs_min grids (within 2e-3, same < 1)':>38} "
              f"{'TRIGRS s':>9} {'ours s':>8}")
        for label in a.only or PROJECTS:
            name, what = PROJECTS[label]
            peer_tr = _copy_project(src, scratch / f"trg_{label}", name)
            ours_tr = _copy_project(src, scratch / f"rs_{label}", name)
            tw = run_peer(trg, peer_tr.parent, name)
            summary, rw = run_ours(ours_tr, ours_tr.parent / "out")
            rec = compare(ours_tr, peer_tr.parent, ours_tr.parent / "out")
            rec.update(tr_in=name, what=what, method=summary["method"],
                       model=summary["project"]["model"], trigrs_wall=tw, rainslide_wall=rw,
                       warnings=summary["warnings"])
            res["projects"][label] = rec
            g = rec["fs_min_grids"]
            gtxt = ", ".join(f"k={x['k']}: {100 * x['within']:.0f} %, "
                             f"{'yes' if x['same_below_1'] else 'no'}" for x in g) or "-"
            print(f"{label:9} {rec['cells']:>8} x {len(rec['output_times'])} x {rec['nodes']:<4}"
                  f" {rec['max_dpsi']:12.2e} {rec['max_dfs']:10.2e} {gtxt:>38} {tw:9.2f}"
                  f" {rw:8.2f}")
        if a.speed:
            tut = _copy_project(src, scratch / "speed_src_tutorial", "tr_in.txt")
            res["speed"].append(speed(trg, tut, scratch, "tutorial", 100, 2))
            big = write_big_project(scratch / "speed_src_big", a.big)
            res["speed"].append(speed(trg, big, scratch, f"synthetic {a.big}x{a.big}",
                                      a.big * a.big, 3))
            res["loadavg"] = os.getloadavg()
            res["cpus"] = os.cpu_count()
            print(f"\nspeed (load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}, "
                  f"{os.cpu_count()} CPUs)")
            print(f"{'grid':22} {'cells x times':>14} {'TRIGRS s':>9} {'ours s':>8} "
                  f"{'(hydro s)':>9} {'TRIGRS c.t/s':>13} {'ours c.t/s':>11}  fs_min within")
            for s in res["speed"]:
                print(f"{s['label']:22} {s['cells']:>9} x {s['output_times']} "
                      f"{s['trigrs_wall']:9.2f} {s['rainslide_wall']:8.2f} "
                      f"{s['rainslide_hydro_wall']:9.2f} {s['trigrs_rate']:13.3g} "
                      f"{s['rainslide_rate']:11.3g}  "
                      f"{min(s['fs_min_within']) * 100:.1f} %, same < 1: "
                      f"{all(s['fs_min_same_below_1'])} (cells on the other side: "
                      f"{[d['cells'] for d in s['fs_min_other_side_of_1']]}, |FS - 1| <= "
                      f"{max(d['max_abs_fs_minus_1'] for d in s['fs_min_other_side_of_1']):.1e})")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1, default=float) + "\n")
    print(f"\nwrote {a.out}")
    return 0 if all(r["meets_target"] for r in res["projects"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
