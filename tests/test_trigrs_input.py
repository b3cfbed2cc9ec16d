"""coupling.trigrs.inputs / trigrs_output: TRIGRS 2.1 projects read back what make_projects.py
wrote, every malformed tr_in line, grid or routing list is refused in one line naming the file
and the line, and the time steps, depth nodes and outputs line up with what TRIGRS 2.1.00c
itself wrote for our synthetic projects (tests/data/trigrs/*/ref, see PROVENANCE.md)."""

from __future__ import annotations

import gzip
import importlib.util
import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from coupling.io.grids import GridError
from coupling.trigrs.inputs import (
    TrigrsInputError,
    depth_nodes,
    load_inputs,
    read_topoindex_lists,
    read_tr_in,
    time_steps,
)
from coupling.trigrs.outputs import read_list_file, read_log_output_times, read_output_grids

DATA = Path(__file__).parent / "data" / "trigrs"
_spec = importlib.util.spec_from_file_location("trigrs_make_projects", DATA / "make_projects.py")
mp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mp)

RUNS = [(proj, run) for proj, (_, runs) in mp.PROJECTS.items() for run in runs]
IDS = [f"{p}/{r}" for p, r in RUNS]


def _tr_in(proj: str, run: str) -> Path:
    return DATA / proj / f"tr_in_{run}.txt"


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


# ------------------------------------------------------------------------------------------
# round trip: the values read are the values make_projects.py wrote

@pytest.mark.parametrize("proj,run", RUNS, ids=IDS)
def test_tr_in_round_trip(proj, run):
    p = mp.run_params(proj, run)
    d = DATA / proj
    pr = read_tr_in(_tr_in(proj, run))
    assert pr.source == _tr_in(proj, run) and pr.workdir == d.resolve()
    assert pr.title == p["title"]
    assert (pr.tx, pr.nmax, pr.mmax, pr.nzs) == (p["tx"], p["nmax"], p["mmax"], p["nzs"])
    assert (pr.zmin, pr.uww, pr.t) == (p["zmin"], p["uww"], p["t"])
    for key, val in (("zmax", p["czmax"]), ("depth", p["dep"]), ("rizero", p["crizero"])):
        assert getattr(pr, key) == (None if val < 0 else val)
        f = getattr(pr, f"{key}_file")
        assert f == (None if val >= 0 else d.resolve() / p["files"][key])
    assert (pr.slope_min, pr.slope_max) == (p["slomin"], p["slomax"])
    assert pr.nzon == len(p["zones"])
    for k, (zone, want) in enumerate(zip(pr.zones, p["zones"], strict=True), 1):
        assert zone.number == k
        assert (zone.cohesion, zone.phi, zone.unit_weight, zone.diffusivity, zone.ks,
                zone.theta_sat, zone.theta_res, zone.alpha) == tuple(
            want[key] for key in ("c", "phi", "uws", "dif", "ks", "ths", "thr", "alp"))
        assert zone.unsaturated == (want["alp"] > 0)
    assert pr.rain == tuple(None if c < 0 else c for c in p["cri"])
    assert pr.capt == tuple(p["capt"])
    assert pr.rain_files == tuple(d.resolve() / p["files"][f"rain{j + 1}"] if c < 0 else None
                                  for j, c in enumerate(p["cri"]))
    assert pr.slope_file == d.resolve() / p["files"]["slope"]
    assert pr.elevation_file == d.resolve() / p["files"]["elev"]
    assert pr.zone_file == (d.resolve() / p["files"]["zone"] if pr.nzon > 1 else None)
    rf = p["files"]
    assert pr.routing_files == (tuple(d.resolve() / rf[k] for k in ("nxt", "ndx", "dsc", "wf"))
                                if "nxt" in rf else None)
    assert pr.output_folder == d.resolve() / "ref" / run
    assert pr.suffix == run[:8]
    o = p["out"]
    assert (pr.save_runoff, pr.save_fs_min, pr.save_z_fs_min, pr.save_p_fs_min,
            pr.save_water_table, pr.save_infiltration, pr.save_basal_flux) == (
        o["runoff"], o["fs"], o["zfs"], o["pfs"], o["wt"], o["inf"], False)
    assert pr.water_table_as == "depth"
    assert (pr.list_flag, pr.list_spacing) == (p["flag"], 1)
    assert pr.output_times == tuple(p["tsav"])
    assert (pr.skip_other_steps, pr.analytic_fillable_porosity, pr.water_table_rise,
            pr.psi0_air_entry, pr.flow_direction, pr.background_flux,
            pr.ignore_negative_pressure) == tuple(p[k] for k in (
                "lskip", "lany", "llus", "lps0", "flowdir", "bkgrof", "lpge0"))
    assert (pr.log_mass_balance, pr.asc_extension, pr.ignore_capillary_fringe) == (
        False, True, True)
    assert (pr.deep_z, pr.deep_option) == (-1.0, "zero")
    assert pr.warnings == ()


def _written(values: np.ndarray) -> np.ndarray:
    """``values`` (row 0 north) as write_grid wrote them ({:.6g}), data cells in TRIGRS's
    order."""
    v = values[~np.isnan(values)]
    return np.array([float(f"{x:.6g}") for x in v])


def test_grid_project_cells_are_the_written_grids_in_trigrs_order():
    f = mp.grid_fields()
    inp = load_inputs(read_tr_in(_tr_in("grid", "g_uf")))
    assert inp.ncell == 119 and inp.grid.shape == (12, 10)
    assert (inp.grid.xll, inp.grid.yll, inp.grid.cellsize) == (500000.0, 4100000.0, 10.0)
    # cell 10 (0-based 9) is the NODATA cell's neighbour: row 1 starts at cell 9
    assert (inp.rows[:10].tolist(), inp.cols[:10].tolist()) == ([0] * 9 + [1], [*range(9), 0])
    for name, arr in (("slope", inp.slope), ("elev", inp.elevation), ("zmax", inp.zmax),
                      ("depth", inp.depth), ("rizero", inp.rizero), ("rain1", inp.rain[0])):
        np.testing.assert_array_equal(arr, _written(f[name]), err_msg=name)
    np.testing.assert_array_equal(inp.zone, _written(f["zones"]).astype(int))
    np.testing.assert_array_equal(inp.rain[1], 1.2e-5)
    np.testing.assert_array_equal(inp.rain[2], 0.0)
    assert inp.zmin == 0.0 and inp.routing is None and "names no routing" in inp.routing_note
    back = inp.to_grid(inp.elevation)
    np.testing.assert_array_equal(np.isnan(back.values), np.isnan(inp.grid.values))
    np.testing.assert_array_equal(back.values[::-1][0, :9], _written(f["elev"])[:9])


def test_column_constants_fill_the_cell():
    inp = load_inputs(read_tr_in(_tr_in("column", "sf_exfil")))
    assert inp.ncell == 1 and inp.slope.tolist() == [35.0] and inp.elevation.tolist() == [100.0]
    assert (inp.zmax.tolist(), inp.depth.tolist()) == ([2.5], [0.0])
    assert inp.rizero.tolist() == [mp.RIZERO_EXFIL]  # its grid: rizero < 0 on the tr_in line
    np.testing.assert_array_equal(inp.rain[:, 0], [1.0e-5, 3.0e-5, 0.0])


def test_routing_lists_are_the_written_topoindex_lists():
    f = mp.routing_fields()
    h = mp.ROUTING["cellsize"]
    nxt, order, receptors = mp.topoindex_lists(f["elev"], mp.d8(f["elev"], h), h)
    inp = load_inputs(read_tr_in(_tr_in("routing", "r_sf")))
    r = inp.routing
    assert r is not None and inp.routing_note == ""
    np.testing.assert_array_equal(r.next_cell, nxt.ravel() - 1)
    np.testing.assert_array_equal(r.order, np.array(order) - 1)
    assert r.nwf == sum(len(rec) for rec in receptors) == r.receptor.size
    for k, rec in enumerate(receptors):
        got = list(zip(r.receptor[r.ptr[k]:r.ptr[k + 1]].tolist(),
                       r.weight[r.ptr[k]:r.ptr[k + 1]].tolist(), strict=True))
        assert got == [(c - 1, round(w, 3)) for c, w in rec], k
    off = load_inputs(read_tr_in(_tr_in("routing", "r_noroute")))
    assert off.routing is None and "none / no_input" in off.routing_note


def test_routing_file_missing_is_skipped_as_trigrs_does_with_a_warning(tmp_path, caplog):
    d = shutil.copytree(DATA / "routing", tmp_path / "routing", ignore=_no_ref)
    (d / "TIwfactorList_synth.txt").unlink()
    with caplog.at_level(logging.WARNING, logger="coupling.trigrs.inputs"):
        inp = load_inputs(read_tr_in(d / "tr_in_r_sf.txt"))
    assert inp.routing is None and "TIwfactorList_synth.txt" in inp.routing_note
    assert sum("TRIGRS skips runoff routing" in r.message for r in caplog.records) == 1


# ------------------------------------------------------------------------------------------
# time steps, output times and depth nodes: as TRIGRS's own log and list files show them

def _ref(proj: str, run: str) -> Path:
    return DATA / proj / "ref" / run


@pytest.mark.parametrize("proj,run", RUNS, ids=IDS)
def test_time_steps_and_depth_nodes_match_trigrs(proj, run):
    pr = read_tr_in(_tr_in(proj, run))
    inp = load_inputs(pr)
    ts = time_steps(pr)
    log_table = read_log_output_times(_ref(proj, run) / "TrigrsLog.txt.gz")
    assert [n for n, _, _ in log_table] == list(range(1, len(pr.output_times) + 1))
    assert tuple(s for _, s, _ in log_table) == ts.output_steps
    np.testing.assert_allclose([t for _, _, t in log_table], ts.output_times, rtol=1e-7)
    assert ts.moved == (run == "ui")  # its 2000 s falls inside the step starting at 1800 s
    assert ts.at_t_only == (run == "sv1")
    assert ts.times.size == ts.nts + 1 and ts.times[0] == 0.0
    assert all(ts.times[s - 1] == t for s, t in zip(ts.output_steps, ts.output_times,
                                                     strict=True) if s <= ts.nts)
    lst = read_list_file(next(_ref(proj, run).glob("TRlist_z_p_fs_*.txt.gz")))
    np.testing.assert_array_equal(lst.cell, np.arange(1, inp.ncell + 1))
    assert lst.step.tolist() == list(range(1, len(pr.output_times) + 1))
    np.testing.assert_allclose(lst.time, ts.output_times, rtol=1e-7)
    assert np.abs(lst.slope - inp.slope).max() <= 0.05 + 1e-9
    z = np.array([depth_nodes(zm, inp.zmin, pr.nzs) for zm in inp.zmax])
    assert z.shape == (inp.ncell, pr.nzs + 1) == lst["z"].shape[::2]
    # the list holds 5 significant digits (g12.5)
    np.testing.assert_allclose(lst["z"], np.broadcast_to(z[:, None, :], lst["z"].shape),
                               rtol=5e-5, atol=1e-9)
    assert lst.finite_depth == (pr.mmax > 0)


def test_time_steps_move_an_output_time_to_its_step_and_raise_tx_for_unsaturated_runs():
    pr = read_tr_in(_tr_in("column", "ui"))
    ts = time_steps(pr)
    assert (ts.kper, ts.tx, ts.nts, ts.tinc) == (4, 4, 16, 900.0)
    assert ts.output_times == (0.0, 1800.0, 3600.0, 5400.0, 9000.0, 14400.0)
    np.testing.assert_array_equal(ts.times, np.arange(17) * 900.0)
    # saturated: steps of each period / tx (3600/4, 1800/4, 3600/4, 5400/4)
    sat = time_steps(read_tr_in(_tr_in("column", "sf")))
    np.testing.assert_allclose(np.diff(sat.times)[:16], [900] * 4 + [450] * 4 + [900] * 4
                               + [1350] * 4)


def test_depth_nodes_from_zmin():
    np.testing.assert_allclose(depth_nodes(2.5, 0.05, 5), [0.05, 0.54, 1.03, 1.52, 2.01, 2.5],
                               atol=1e-6)
    assert depth_nodes(1.0, 0.0, 4).tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]


# ------------------------------------------------------------------------------------------
# outputs: the grids TRIGRS wrote agree with its list files

def _cells(g):
    v = g.values[::-1]
    return v[~np.isnan(v)]


@pytest.mark.parametrize("proj,run", [r for r in RUNS if r[0] != "column"],
                         ids=[i for i in IDS if not i.startswith("column")])
def test_output_grids_are_the_list_files_minimum(proj, run):
    pr = read_tr_in(_tr_in(proj, run))
    inp = load_inputs(pr)
    grids = read_output_grids(pr.output_folder, pr.suffix)
    nout = len(pr.output_times)
    want = {"fs_min", "z_fs_min", "p_fs_min", "infiltration"} | (
        {"water_depth"} if pr.save_water_table else set())
    assert want <= set(grids) and ("runoff" in grids) == (run == "r_sf")
    for name in ("fs_min", "z_fs_min", "p_fs_min"):
        assert len(grids[name]) == nout
    lst = read_list_file(next(pr.output_folder.glob("TRlist_z_p_fs_*.txt.gz")))
    skipped = ((inp.slope < pr.slope_min) | (inp.slope > pr.slope_max) | (inp.zmax <= 1e-4))
    assert skipped.any() == (proj == "grid")
    for k in range(nout):
        for g in (grids["fs_min"][k], grids["z_fs_min"][k], grids["p_fs_min"][k]):
            assert g.shape == inp.grid.shape and (g.xll, g.yll) == (inp.grid.xll, inp.grid.yll)
            np.testing.assert_array_equal(np.isnan(g.values), np.isnan(inp.grid.values))
        fs = lst["fs"][:, k]
        fs_min = _cells(grids["fs_min"][k])
        np.testing.assert_array_equal(fs_min[skipped], 11.0)
        # grids hold 4 significant digits, lists 5
        np.testing.assert_allclose(fs_min[~skipped], np.minimum(fs.min(axis=1), 10)[~skipped],
                                   rtol=6e-4, atol=6e-4)


def test_output_readers_refuse_what_is_not_a_trigrs_output(tmp_path):
    bad = tmp_path / "TRlist_z_p_fs_x.txt"
    bad.write_text("hello\n" * 6)
    with pytest.raises(ValueError, match=r"TRlist_z_p_fs_x.txt: line 1: not a TRIGRS list"):
        read_list_file(bad)
    text = (DATA / "column/ref/uf/TRlist_z_p_fs_uf.txt.gz")
    lines = gzip.decompress(text.read_bytes()).decode().splitlines()
    bad.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(ValueError, match=r"not one profile of equal length"):
        read_list_file(bad)
    lines[7] = lines[7].replace(".", ",", 1)
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"TRlist_z_p_fs_x.txt: line 8: .* is not a row of "
                                         r"numbers") as err:
        read_list_file(bad)
    _one_line(err)
    lines[4] = "cell  x  35.0  1  0.0"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"line 5: expected 'cell N slope step time'"):
        read_list_file(bad)
    log = tmp_path / "TrigrsLog.txt"
    log.write_text(" Starting TRIGRS\n")
    with pytest.raises(ValueError, match=r"TrigrsLog.txt: no '\*+ Output times"):
        read_log_output_times(log)
    assert read_output_grids(tmp_path, "nothing") == {}


# ------------------------------------------------------------------------------------------
# refusals: broken copies of our own projects

def _no_ref(folder, names):
    return [n for n in names if n == "ref"]


def _copy(tmp_path, proj="column"):
    return shutil.copytree(DATA / proj, tmp_path / proj, ignore=_no_ref)


def _edit(path: Path, after: str, new: str | None, insert: bool = False) -> int:
    """Replace (or delete: None; or insert before: insert=True) the line after the first line
    starting with ``after``; returns that line's 1-based number."""
    lines = path.read_text().splitlines()
    n = next(i for i, line in enumerate(lines) if line.startswith(after)) + 1
    if insert:
        lines.insert(n, new)
    elif new is None:
        del lines[n]
    else:
        lines[n] = new
    path.write_text("\n".join(lines) + "\n")
    return n + 1


TR_IN_REFUSALS = [
    # (heading before the line, new line, message after "line N: ")
    ("tx, nmax", "4, 30, x, 1", r"item 3 of tx, nmax, mmax, zones \(4 integers\): 'x' is not an "
                                r"integer"),
    ("tx, nmax", "4, 30", r"2 value\(s\) where 4 are expected: tx, nmax, mmax, zones"),
    ("tx, nmax", "4, 30, 100, 1, 7", r"5 values where 4 are expected: tx, nmax, mmax, zones "
                                     r"\(4 integers\) \(found '4, 30, 100, 1, 7'\)"),
    ("tx, nmax", "4, 30, 0, 1", r"mmax=0 is ambiguous"),
    ("tx, nmax", "4, 30, 100, 0", r"zones=0: at least one property zone is expected"),
    ("nzs, zmin", "25.5, 0, 9810, 3, 14400", r"item 1 of nzs, .*'25.5' is not an integer"),
    ("nzs, zmin", "25, 0, 9810, 3, -1", r"t=-1 must be > 0"),
    ("zmax, depth", "2.5, 2.0, 2e-7, 0", r"4 value\(s\) where 5 are expected: zmax, depth"),
    ("tx, nmax", "4, 30, 100, 2", r"expected 'zone, N' \(a word and the zone number; zone 2 "
                                  r"of zones=2 on line 4\), found 'cri\(1\), cri\(2\), "),
    ("2.5, 2, 2e-07", "zone one", r"expected 'zone, N' \(a word and the zone number; zone 1 "
                                  r"of zones=1 on line 4\), found 'zone one'"),
    ("2.5, 2, 2e-07", "zone, 2", r"zone number 2 is not in 1..1 \(zones=1 on line 4\)"),
    ("cohesion,phi", "-4000, 32, 20000, 5e-5, 2e-5, 0.4, 0.05, 3.5",
     r"zone 1: cohesion=-4000 is negative"),
    ("cohesion,phi", "4000, 32, 20000, 5e-5, -2e-5, 0.4, 0.05, 3.5",
     r"zone 1: K-sat=-2e-05 is negative"),
    ("cohesion,phi", "4000, 32, 20000, -5e-5, 2e-5, 0.4, 0.05, 3.5",
     r"zone 1: diffus=-5e-05 is negative"),
    ("cohesion,phi", "4000, 32, 20000, 5e-5, 0, 0.4, 0.05, 3.5", r"zone 1: K-sat=0 must be > 0"),
    ("cohesion,phi", "4000, 32, 20000, 5e-5, 2e-5, 1.4, 0.05, 3.5",
     r"Theta-sat=1.4, Theta-res=0.05: water contents are fractions <= 1"),
    ("cohesion,phi", "4000, 32, 20000, 5e-5, 2e-5, 0.4, 3.5",
     r"7 value\(s\) where 8 are expected: cohesion, phi"),
    ("cri(1)", "1e-5, 3e-5", r"2 value\(s\) where 3 are expected: the rain intensity of each "
                             r"period, cri\(1..nper\) \(nper=3 numbers\)"),
    ("cri(1)", "1e-5, 3e-5, 0, 0", r"4 values where 3 are expected: the rain intensity"),
    ("capt(1)", "0, 3600, 5400", r"3 value\(s\) where 4 are expected: the period limits "
                                 r"capt\(1..nper\+1\) \(nper\+1=4 numbers\)"),
    ("capt(1)", "0, 5400, 3600, 9000", r"are not in increasing order"),
    ("File name of slope", "no_such_slope.asc", r"the slope angle grid 'no_such_slope.asc' does "
                                                r"not exist"),
    ("Save grid of minimum factor", "maybe", r"'maybe' is not T or F"),
    ("Save grid of computed water", "T, height", r"'height' is neither 'depth' nor 'eleva'"),
    ("Save listing of pressure", "-10, 1", r"list flag -10 is not in -9..0"),
    ("Times of output", "0, 1800, 3600, 5400, 9000", r"5 value\(s\) where 6 are expected: the "
                                                    r"output times \(nout=6 numbers\) \(the "
                                                    r"next line, 'Skip other timesteps\? .*', "
                                                    r"does not go on with numbers\)"),
    ("Times of output", "0, 1800, 1800, 5400, 9000, 14400", r"are not strictly increasing"),
    ("Flow direction", "down", r"flow direction 'down' is not one of gener, slope, hydro"),
    ("Parameters for deep", "-1.0, deep", r"deep pressure option 'deep' is not one of"),
]


@pytest.mark.parametrize("after,new,msg", TR_IN_REFUSALS,
                         ids=[f"{i}-{r[0][:12]}" for i, r in enumerate(TR_IN_REFUSALS)])
def test_tr_in_malformed_line_refused_naming_file_line_and_expectation(tmp_path, after, new,
                                                                      msg):
    f = _copy(tmp_path) / "tr_in_uf.txt"
    n = _edit(f, after, new)
    with pytest.raises(TrigrsInputError) as err:
        read_tr_in(f)
    text = _one_line(err)
    assert text.startswith(f"{f}: line ")
    assert re.search(msg, text), text
    if "zone 2 of zones=2" in msg:  # the second zone's missing block is found further on
        n = 12
    assert text.startswith(f"{f}: line {n}: "), text


def test_rain_file_list_of_the_wrong_length_is_refused(tmp_path):
    d = _copy(tmp_path)
    f = d / "tr_in_uf.txt"
    n = _edit(f, "List of file name(s) of rainfall", None)  # 2 names for nper = 3
    with pytest.raises(TrigrsInputError) as err:
        read_tr_in(f)
    assert _one_line(err).startswith(
        f"{f}: line {n + 2}: expected the rain grid of period 3 of nper=3 (one file name or "
        "placeholder a line), found 'File name of grid of D8")
    f = d / "tr_in_sf.txt"
    n = _edit(f, "List of file name(s) of rainfall", "none", insert=True)  # 4 names
    with pytest.raises(TrigrsInputError) as err:
        read_tr_in(f)
    assert _one_line(err).startswith(f"{f}: line {n + 4}: expected the file name of the D8 "
                                     "runoff receptor grid (nxtfil), found the heading 'File "
                                     "name of grid of D8")


def test_truncated_and_unreadable_tr_in_refused(tmp_path):
    d = _copy(tmp_path)
    f = d / "tr_in_uf.txt"
    f.write_text("\n".join(f.read_text().splitlines()[:30]) + "\n")
    with pytest.raises(TrigrsInputError) as err:
        read_tr_in(f)
    text = _one_line(err)
    assert text.startswith(f"{f}: the file ends after line 30; expected the rain grid of period "
                           "3 of nper=3 (one name a line)")
    assert text.endswith("is this an older layout?)")
    with pytest.raises(TrigrsInputError, match=r"nothing.txt: cannot be read"):
        read_tr_in(d / "nothing.txt")


def test_file_names_in_other_case_get_a_hint(tmp_path):
    f = _copy(tmp_path) / "tr_in_uf.txt"
    _edit(f, "File name of slope", "SLOPE.asc")
    with pytest.raises(TrigrsInputError, match=r"slope.asc exists: names are case-sensitive"):
        read_tr_in(f)


def test_corrections_trigrs_makes_are_logged_once(tmp_path, caplog):
    f = _copy(tmp_path) / "tr_in_uf.txt"
    n = _edit(f, "tx, nmax", "0, 1, 100, 1")
    with caplog.at_level(logging.WARNING, logger="coupling.trigrs.inputs"):
        pr = read_tr_in(f)
    assert (pr.tx, pr.nmax) == (1, 2)
    assert pr.warnings == (f"{f}: line {n}: tx=0 < 1; TRIGRS uses tx=1",
                           f"{f}: line {n}: nmax=1 < 2; TRIGRS uses nmax=2")
    assert [r.message for r in caplog.records] == list(pr.warnings)


def _set_cell(path: Path, row: int, col: int, value: str) -> int:
    """Set the grid file's data cell (row from the north, 0-based) to ``value``; returns the
    file line."""
    lines = path.read_text().splitlines()
    cells = lines[6 + row].split()
    cells[col] = value
    lines[6 + row] = " ".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return 7 + row


def _refusal(f: Path) -> str:
    with pytest.raises((GridError, TrigrsInputError)) as err:
        load_inputs(read_tr_in(f))
    return _one_line(err)


def test_grid_not_matching_the_slope_grid_refused(tmp_path):
    d = _copy(tmp_path, "grid")
    f = d / "tr_in_g_sf.txt"
    text = (d / "elev.asc").read_text()
    (d / "elev.asc").write_text(text.replace("cellsize      10", "cellsize      5"))
    assert _refusal(f) == (f"{d / 'elev.asc'}: the elevation grid does not match the slope "
                           f"grid {d / 'slope.asc'}: cellsize 5, the slope grid's is 10")
    (d / "elev.asc").write_text(text)
    lines = (d / "zmax.asc").read_text().splitlines()
    (d / "zmax.asc").write_text("\n".join([lines[0], "nrows         11", *lines[2:-1]]) + "\n")
    assert _refusal(f).startswith(f"{d / 'zmax.asc'}: the depth grid does not match the slope "
                                  "grid")
    shutil.copyfile(DATA / "grid/zmax.asc", d / "zmax.asc")
    _set_cell(d / "depth.asc", 3, 4, "-9999")
    assert _refusal(f).startswith(f"{d / 'depth.asc'}: the water table depth grid has NODATA "
                                  "at row 4 (from the north), column 5, the slope grid")


def test_zone_number_without_properties_refused(tmp_path):
    d = _copy(tmp_path, "grid")
    _set_cell(d / "zones.asc", 5, 2, "3")
    assert _refusal(d / "tr_in_g_sf.txt") == (
        f"{d / 'zones.asc'}: row 6 (from the north), column 3: zone number 3 has no properties "
        f"in {d / 'tr_in_g_sf.txt'} (zones 1..2)")


@pytest.mark.parametrize("grid,row,col,value,msg", [
    ("slope.asc", 2, 2, "95", r"row 3 \(from the north\), column 3: slope 95 is not in 0..90"),
    ("zmax.asc", 4, 1, "-1.5", r"row 5 \(from the north\), column 2: depth grid -1.5 is "
                               r"negative"),
    ("rain1.asc", 1, 1, "-4e-06", r"row 2 \(from the north\), column 2: rain intensity -4e-06 "
                                  r"is negative"),
])
def test_grid_value_out_of_range_refused(tmp_path, grid, row, col, value, msg):
    d = _copy(tmp_path, "grid")
    _set_cell(d / grid, row, col, value)
    text = _refusal(d / "tr_in_g_sf.txt")
    assert text.startswith(f"{d / grid}: ")
    assert re.search(msg, text), text


@pytest.mark.parametrize("grid,key,what", [
    ("rain1.asc", "rain_file_1", "the rain grid of period 1, line {}"),
    ("elev.asc", "elevation_file", "the elevation grid named on line {}"),
    ("rizero.asc", "rizero_file", "the infiltration rate grid named on line {}")])
def test_malformed_grid_line_refused_naming_grid_line_and_tr_in_line(tmp_path, grid, key,
                                                                     what):
    d = _copy(tmp_path, "grid")
    what = what.format(read_tr_in(d / "tr_in_g_sf.txt").lines[key])
    n = _set_cell(d / grid, 3, 6, "1.2.3")
    text = _refusal(d / "tr_in_g_sf.txt")
    assert text.startswith(f"{d / grid}: line {n}"), text
    assert "'1.2.3' is not a" in text and text.endswith(f"({what} of {d / 'tr_in_g_sf.txt'})")
    lines = (d / grid).read_text().splitlines()
    lines[6 + 3] = " ".join(lines[6 + 3].split()[:-1])  # a short row
    (d / grid).write_text("\n".join(lines) + "\n")
    assert _refusal(d / "tr_in_g_sf.txt").startswith(f"{d / grid}: line {n}")


# routing lists

def _routing_copy(tmp_path):
    d = _copy(tmp_path, "routing")
    return d, [d / n for n in ("TIcelindxList_synth.txt", "TIdscelList_synth.txt",
                               "TIwfactorList_synth.txt")]


def _replace_line(path: Path, n: int, new: str) -> None:
    lines = path.read_text().splitlines()
    lines[n - 1] = new
    path.write_text("\n".join(lines) + "\n")


def test_topoindex_lists_refusals(tmp_path):
    d, (ndx, dsc, wf) = _routing_copy(tmp_path)
    good = [p.read_text() for p in (ndx, dsc, wf)]
    order, ptr, rec, w = read_topoindex_lists(ndx, dsc, wf, 63)
    assert order.size == 63 and ptr[-1] == rec.size == w.size

    def refused(path, n, new, msg):
        for p, t in zip((ndx, dsc, wf), good, strict=True):
            p.write_text(t)
        _replace_line(path, n, new)
        with pytest.raises(TrigrsInputError) as err:
            read_topoindex_lists(ndx, dsc, wf, 63)
        assert _one_line(err).startswith(f"{path}: {msg}"), str(err.value)

    refused(ndx, 5, "5 x", "line 5: expected 'position cell' (2 integers), found '5 x'")
    first = good[0].splitlines()[0].split()[1]
    refused(ndx, 5, f"5 {first}", f"line 5: position 5 or cell {first} is listed twice")
    refused(ndx, 5, "5 64", "line 5: position 5, cell 64: both must be in 1..63")
    refused(dsc, 3, "abc", "line 3: 'abc' is not an integer")
    refused(dsc, 2, "7", "line 2: cell 7 where cell 1 is expected (cells 1..63 in order, each "
                         "after the marker -9999 of line 1)")
    refused(dsc, 3, "99", "line 3: receptor 99 is not a cell 1..63")
    wlines = good[2].splitlines()
    k = next(i for i, t in enumerate(wlines) if t.strip() not in ("-9999",) and i > 1)
    refused(wf, k + 1, " 1.500", f"line {k + 1}: weight 1.5 is not in (0, 1]")
    refused(wf, 3, " 0.400", "the weights of cell 1 sum to")
    ndx.write_text(good[0])
    ndx.write_text("\n".join(good[0].splitlines()[:-1]) + "\n")
    with pytest.raises(TrigrsInputError, match=r"62 entries, imax=63 cells"):
        read_topoindex_lists(ndx, dsc, wf, 63)


def test_routing_size_file_must_match_the_slope_grid(tmp_path):
    d, _ = _routing_copy(tmp_path)
    size = d / "TIgrid_size.txt"
    _replace_line(size, 2, f"{62:12d}{9:12d}{7:12d}{100:12d}")
    assert _refusal(d / "tr_in_r_sf.txt") == (
        f"{size}: imax, nrow, ncol = 62, 9, 7, the slope grid has 63 cells in 9 x 7")
    _replace_line(size, 2, "a b c d")
    assert _refusal(d / "tr_in_r_sf.txt").startswith(
        f"{size}: line 2: expected imax, nrow, ncol, nwf (4 integers), found 'a b c d'")
