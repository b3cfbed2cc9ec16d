"""``rainslide trigrs``: our synthetic TRIGRS 2.1 projects (tests/data/trigrs) against TRIGRS
2.1's own outputs for them, the routing, the run directory and the CLI's refusals."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from coupling import cli
from coupling.io.grids import read_asc
from coupling.trigrs import run as trigrs_run
from coupling.trigrs.inputs import load_inputs, read_tr_in
from coupling.trigrs.outputs import read_list_file

DATA = Path(__file__).parent / "data" / "trigrs"
TOL_PSI, TOL_FS = 2e-3, 2e-3

SATURATED = ["column/sf", "column/si", "column/sf_neg", "column/si_neg", "column/sf_slope",
             "column/si_zmin", "column/sf_hydro", "column/sf_steady", "column/sf_exfil",
             "column/sv1", "grid/g_sf", "grid/g_si", "routing/r_sf", "routing/r_noroute"]


def _run(name: str, out: Path, *extra: str) -> tuple[int, dict | None]:
    project, run = name.split("/")
    rc = cli.main(["trigrs", str(DATA / project / f"tr_in_{run}.txt"), "--out", str(out),
                   "-q", *extra])
    s = out / "summary.json"
    return rc, (json.loads(s.read_text()) if s.is_file() else None)


def _against_ref(name: str, out: Path):
    """(ours, TRIGRS's list, ok cells) with our profiles in the list's (cell, time, node)."""
    import xarray as xr

    project, run = name.split("/")
    ref = read_list_file(next((DATA / project / "ref" / run).glob("TRlist_z_p_fs_*.txt.gz")))
    with xr.open_dataset(out / "columns.nc", engine="h5netcdf") as ds:
        idx = ref.cell - 1
        ours = {k: ds[v].values[:, idx, :].transpose(1, 0, 2) for k, v in (
            ("p", "pressure_head"), ("fs", "factor_of_safety"), ("theta", "theta"))}
        ours["z"] = np.broadcast_to(ds.node_depth.values[idx][:, None, :], ref["z"].shape)
        ours["time"] = ds.time.values
    ok = ~np.isnan(ours["p"][:, 0, 0])  # cells TRIGRS skips have no profile here
    return ours, ref, ok


@pytest.mark.parametrize("name", SATURATED)
def test_saturated_runs_match_trigrs_at_every_node_and_output_time(name, tmp_path):
    rc, summary = _run(name, tmp_path / "out")
    assert rc == cli.EXIT_OK and summary["status"] == "done"
    assert summary["method"] == "iverson"
    ours, ref, ok = _against_ref(name, tmp_path / "out")
    assert ok.sum() >= 1
    np.testing.assert_allclose(ours["z"][ok], ref["z"][ok], atol=1e-4)
    assert np.abs(ours["p"] - ref["p"])[ok].max() <= TOL_PSI
    assert np.abs(ours["fs"] - ref["fs"])[ok].max() <= TOL_FS
    if name != "column/sv1":  # sv1: TRIGRS computes at t and labels the output 5400 s
        np.testing.assert_allclose(ours["time"], ref.time)
    assert len(summary["cells_fs_below_1"]) == ref.time.size
    project, run = name.split("/")
    suffix = summary["project"]["suffix"]
    grids = sorted((DATA / project / "ref" / run).glob(f"TRfs_min_{suffix}_*.asc"))
    assert (project == "column") == (not grids)
    for g in grids:
        k = g.stem.rsplit("_", 1)[1]
        theirs = read_asc(g).values
        mine = read_asc(tmp_path / "out" / "maps" / f"fs_min_{k}.asc").values
        cells = ~np.isnan(theirs)
        assert np.array_equal(cells, ~np.isnan(mine))
        assert np.mean(np.abs(mine[cells] - theirs[cells]) <= TOL_FS) >= 0.95
        assert np.array_equal(mine[cells] < 1, theirs[cells] < 1)
        assert int(np.sum(mine[cells] < 1)) == summary["cells_fs_below_1"][int(k) - 1]


def test_unsaturated_infinite_depth_matches_trigrs(tmp_path):
    rc, summary = _run("column/ui", tmp_path / "out")
    assert rc == 0 and summary["method"] == "srivastava-yeh"
    ours, ref, ok = _against_ref("column/ui", tmp_path / "out")
    for key, tol in (("p", TOL_PSI), ("fs", TOL_FS), ("theta", 1e-4)):
        assert np.abs(ours[key] - ref[key])[ok].max() <= tol, key
    np.testing.assert_allclose(ours["time"], ref.time)  # 2000 s moved to its step, 1800 s


def test_without_water_table_rise_unsaturated_finite_depth_matches_trigrs(tmp_path):
    """uf_nollus (llus = F: TRIGRS raises no water table) agrees at every node and output
    time to the list's print precision (before llus was passed on: 2.5e-2 m at the base)."""
    rc, summary = _run("column/uf_nollus", tmp_path / "out")
    assert rc == 0 and summary["options"]["water_table_rise"] is False
    ours, ref, ok = _against_ref("column/uf_nollus", tmp_path / "out")
    assert np.abs(ours["p"] - ref["p"])[ok].max() <= 1e-4
    assert np.abs(ours["fs"] - ref["fs"])[ok].max() <= 1e-4


UNSATURATED = ["column/uf", "column/uf_skip", "column/uf_slope", "column/uf_nobkg",
               "column/uf_vfnum", "column/uf_hydro", "column/uf_shallow", "grid/g_uf",
               "grid/g_ui"]


@pytest.mark.parametrize("name", UNSATURATED)
def test_unsaturated_runs_with_the_water_table_rise_match_trigrs(name, tmp_path):
    """The finite-depth unsaturated runs with TRIGRS's water-table rise (and the grids, finite
    and infinite) agree at every node and output time to the list's print precision, and
    their minimum-FS grids in every cell (before TRIGRS's rise was modelled: 2.5e-2 m in uf,
    0.13 m in uf_hydro, 0.16 m and FS 1.3 in g_uf / g_ui; docs/model/trigrs.md)."""
    rc, summary = _run(name, tmp_path / "out")
    assert rc == cli.EXIT_OK and summary["method"] == "srivastava-yeh"
    ours, ref, ok = _against_ref(name, tmp_path / "out")
    assert ok.sum() >= 1
    for key in ("p", "fs", "theta"):
        assert np.abs(ours[key] - ref[key])[ok].max() <= 1e-4, key
    project, run = name.split("/")
    suffix = summary["project"]["suffix"]
    grids = sorted((DATA / project / "ref" / run).glob(f"TRfs_min_{suffix}_*.asc"))
    assert (project == "grid") == bool(grids)
    for g in grids:
        k = g.stem.rsplit("_", 1)[1]
        theirs = read_asc(g).values
        mine = read_asc(tmp_path / "out" / "maps" / f"fs_min_{k}.asc").values
        cells = ~np.isnan(theirs)
        assert np.array_equal(cells, ~np.isnan(mine))
        assert np.all(np.abs(mine[cells] - theirs[cells]) <= TOL_FS)
        assert np.array_equal(mine[cells] < 1, theirs[cells] < 1)


def test_route_runoff_matches_trigrs_grids():
    from hydro.routing import route_runoff

    pj = read_tr_in(DATA / "routing" / "tr_in_r_sf.txt")
    inp = load_inputs(pj)
    r = inp.routing
    ks = np.array([z.ks for z in pj.zones])[inp.zone - 1]
    infil, runoff = route_runoff(inp.rain, ks, r.order, r.ptr, r.receptor, r.weight,
                                 water_table=inp.depth, background=inp.rizero)
    rows, cols = inp.grid.nrows - 1 - inp.rows, inp.cols
    for name, ours in (("TRinfilratPer1r_sf", infil[0]), ("TRrunoffPer1r_sf", runoff[0])):
        theirs = read_asc(DATA / "routing" / "ref" / "r_sf" / f"{name}.asc").values[rows, cols]
        np.testing.assert_allclose(ours, theirs, rtol=5e-4, atol=1e-12)  # 4 digits printed
    assert np.any(infil[0] > np.minimum(inp.rain[0], ks) - 1e-15)
    assert np.any(infil[0] > inp.rain[0])  # run-on infiltrates downslope
    # water is conserved: rain = infiltration + what leaves at the outlets
    outlets = np.zeros(inp.ncell)
    for c in range(inp.ncell):
        sl = slice(r.ptr[c], r.ptr[c + 1])
        if c in r.receptor[sl] or r.ptr[c] == r.ptr[c + 1]:
            outlets[c] = 1
    assert np.isclose(inp.rain[0].sum(), infil[0].sum() + (runoff[0] * outlets).sum(),
                      rtol=1e-12)
    # no run-on: the infiltration is min(rain, Ks)
    f2, _ = route_runoff(inp.rain[1], ks, r.order, r.ptr, r.receptor, r.weight)
    np.testing.assert_array_equal(f2, np.minimum(inp.rain[1], ks))


def test_routed_run_writes_the_infiltration_it_used(tmp_path):
    rc, summary = _run("routing/r_sf", tmp_path / "out")
    assert rc == 0 and summary["project"]["routing"]
    mine = read_asc(tmp_path / "out" / "maps" / "infiltration_1.asc").values
    theirs = read_asc(DATA / "routing" / "ref" / "r_sf" / "TRinfilratPer1r_sf.asc").values
    np.testing.assert_allclose(mine, theirs, rtol=5e-4)
    rc, summary = _run("routing/r_noroute", tmp_path / "o2")
    assert not summary["project"]["routing"]
    assert not (tmp_path / "o2" / "maps" / "infiltration_1.asc").exists()


def test_summary_records_the_resolved_project(tmp_path):
    rc, s = _run("column/sf", tmp_path / "out")
    assert s["tr_in"].endswith("tr_in_sf.txt") and s["project"]["model"] == "satfin"
    assert s["project"]["zones"][0]["ks"] == 2e-5 and s["project"]["capt"] == [0, 3600,
                                                                                5400, 9000]
    assert {"python", "numpy", "rainslide"} <= set(s["versions"])
    assert s["output_times"] == [0, 1800, 3600, 5400, 9000, 14400]
    assert s["wall_time"] > 0 and s["options"] == {"trigrs_quirks": True}


def _bad_project(tmp_path: Path, line: int, text: str) -> Path:
    d = tmp_path / "proj"
    d.mkdir()
    for f in (DATA / "column").glob("*.asc"):
        shutil.copy(f, d)
    lines = (DATA / "column" / "tr_in_sf.txt").read_text().splitlines()
    lines[line - 1] = text
    (d / "tr_in.txt").write_text("\n".join(lines) + "\n")
    return d / "tr_in.txt"


def test_a_bad_tr_in_line_is_one_line_naming_file_and_line(tmp_path, capsys):
    tr = _bad_project(tmp_path, 4, "4, 30, x, 1")
    rc = cli.main(["trigrs", str(tr), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE
    assert len(err.splitlines()) == 1
    assert err.startswith("rainslide trigrs: ") and str(tr) in err and "line 4" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", ["missing", "mismatch"])
def test_a_bad_grid_is_refused_in_one_line(tmp_path, capsys, case):
    tr = _bad_project(tmp_path, 19, "missing.asc" if case == "missing" else "small.asc")
    lines = (DATA / "grid" / "slope.asc").read_text()  # a 10 x 12 grid, not 1 x 1
    (tr.parent / "small.asc").write_text(lines)
    rc = cli.main(["trigrs", str(tr), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and len(err.splitlines()) == 1, err
    assert ("missing.asc" if case == "missing" else "small.asc") in err
    assert not (tmp_path / "out").exists()


def test_run_directory_refuses_a_non_empty_dir_without_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    rc, _ = _run("column/sf", out)
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and len(err.splitlines()) == 1
    assert "not empty" in err and "--overwrite" in err and "--resume" in err
    rc, _ = _run("column/sf", out, "--overwrite")  # a file no run writes: refused, kept
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and "notes.txt" in err
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    assert _run("column/sf", out)[0] == 0
    assert _run("column/sf", out)[0] == cli.EXIT_USAGE
    rc, s = _run("column/si", out, "--overwrite")
    assert rc == 0 and s["project"]["model"] == "satinf"


def test_ctrl_c_writes_the_output_times_done_and_status_interrupted(tmp_path):
    seen = []

    def progress(k, nt, info):
        seen.append((k, nt))
        if k == 2:
            raise KeyboardInterrupt

    s = trigrs_run.run_trigrs(DATA / "column" / "tr_in_sf.txt", tmp_path / "out",
                              progress=progress)
    assert s["status"] == "interrupted" and seen == [(1, 6), (2, 6)]
    assert s["output_times"] == [0.0, 1800.0]
    import xarray as xr

    with xr.open_dataset(tmp_path / "out" / "columns.nc", engine="h5netcdf") as ds:
        assert ds.sizes["time"] == 2
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == \
        "interrupted"


def test_cli_interrupted_exit_code_and_failed_write_exit_code(tmp_path, monkeypatch, capsys):
    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(trigrs_run.isl, "factor_of_safety", stop)
    assert _run("column/sf", tmp_path / "a")[0] == cli.EXIT_INTERRUPTED
    monkeypatch.undo()

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(trigrs_run.slope_outputs, "write_maps", full)
    rc, s = _run("column/sf", tmp_path / "b")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == cli.EXIT_IO and s["status"] == "failed"
    assert "No space left on device" in err[-1]
