"""``rainslide trigrs --workers / --scheduler`` (issue 20): the cells chunked over a real Dask
cluster give the serial run's outputs bit for bit (columns.nc, maps/, the counts), resume per
chunk, refuse bad options in one line; and the slope grid's ``.prj`` tags the maps."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers.crs import UTM10N_ESRI

from coupling import cli
from coupling.io import rundir
from coupling.io.grids import GridError
from coupling.trigrs import chunks as trigrs_chunks
from coupling.trigrs import run as trigrs_run

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "trigrs_synthetic" / "tr_in.txt"  # 1200 cells, 2 zones
DATA = Path(__file__).parent / "data" / "trigrs"


def _same_outputs(a: Path, b: Path) -> None:
    import xarray as xr

    maps = sorted(p.name for p in (a / "maps").iterdir())
    assert maps and maps == sorted(p.name for p in (b / "maps").iterdir())
    for m in maps:
        assert (a / "maps" / m).read_bytes() == (b / "maps" / m).read_bytes(), m
    with xr.open_dataset(a / "columns.nc", engine="h5netcdf") as da, \
            xr.open_dataset(b / "columns.nc", engine="h5netcdf") as db:
        assert set(da.variables) == set(db.variables)
        assert da.attrs == db.attrs
        for v in da.variables:
            np.testing.assert_array_equal(da[v].values, db[v].values, err_msg=v)
            assert da[v].attrs == db[v].attrs, v


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False}
                      ) as c:
        yield c


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "run"
    return out, trigrs_run.run_trigrs(EXAMPLE, out)


def test_chunked_on_a_cluster_equals_the_serial_run(cluster, serial, tmp_path):
    out_s, s = serial
    out = tmp_path / "dask"
    d = trigrs_run.run_trigrs(EXAMPLE, out, scheduler=cluster.scheduler_address, chunk=100)
    assert d["status"] == "done" and s["status"] == "done"
    assert d["chunks"]["count"] == 12 and d["chunks"]["computed"] == 12
    assert len(d["chunks"]["workers"]) == 2  # both workers took chunks
    assert d["cells_fs_below_1"] == s["cells_fs_below_1"] and sum(s["cells_fs_below_1"]) > 0
    assert d["output_times"] == s["output_times"]
    _same_outputs(out_s, out)
    assert not list((out / "checkpoints").glob("chunk_*.npz"))  # removed once written


def test_embedded_cluster_from_the_cli(serial, tmp_path, capsys):
    """--workers 2 starts (and stops) its own LocalCluster; a chunk of one cell too many is
    fine (the last chunk is short)."""
    out_s, s = serial
    out = tmp_path / "cli"
    rc = cli.main(["trigrs", str(EXAMPLE), "--out", str(out), "--workers", "2", "--chunk",
                   "499", "-q"])
    assert rc == cli.EXIT_OK, capsys.readouterr().err
    d = json.loads((out / "summary.json").read_text())
    assert d["chunks"]["count"] == 3 and d["cells_fs_below_1"] == s["cells_fs_below_1"]
    _same_outputs(out_s, out)


def _stop_after(k: int):
    def progress(n, total, info):
        assert info["unit"] == "chunk"
        if n == k:
            raise KeyboardInterrupt
    return progress


def test_interrupted_chunked_run_resumes_bit_for_bit(cluster, serial, tmp_path, capsys):
    out_s, s = serial
    out = tmp_path / "b"
    addr = cluster.scheduler_address
    s1 = trigrs_run.run_trigrs(EXAMPLE, out, scheduler=addr, chunk=200,
                               progress=_stop_after(2))
    assert s1["status"] == "interrupted" and "2 of 6 chunks" in s1["message"]
    kept = sorted(p.name for p in (out / "checkpoints").glob("chunk_*.npz"))
    assert 2 <= len(kept) < 6
    assert not (out / "columns.nc").exists() and not (out / "maps").exists()
    # another --chunk is refused in one line, nothing touched
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()
              and p.name != rundir.LOCK_NAME}
    rc = cli.main(["trigrs", str(EXAMPLE), "--out", str(out), "--resume", "--scheduler", addr,
                   "--chunk", "300", "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and "\n" not in err and "--chunk" in err, err
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()
                      and p.name != rundir.LOCK_NAME}
    s2 = trigrs_run.run_trigrs(EXAMPLE, out, scheduler=addr, chunk=200, resume=True)
    assert s2["status"] == "done"
    assert s2["chunks"]["resumed"] == len(kept) and s2["chunks"]["computed"] == 6 - len(kept)
    assert s2["cells_fs_below_1"] == s["cells_fs_below_1"]
    _same_outputs(out_s, out)


def test_resume_without_chunk_files_and_bad_options_are_refused(tmp_path, capsys):
    out = tmp_path / "x"
    trigrs_run.run_trigrs(DATA / "column" / "tr_in_uf.txt", out)  # serial: step checkpoints
    for extra, word in ((["--resume", "--workers", "1"], "chunk checkpoint"),
                        (["--workers", "0"], "workers=0"),
                        (["--workers", "1", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
                        (["--workers", "1", "--chunk", "0"], "chunk=0"),
                        (["--chunk", "10"], "only to a run on Dask")):
        rc = cli.main(["trigrs", str(DATA / "column" / "tr_in_uf.txt"), "--out",
                       str(tmp_path / ("x" if "--resume" in extra else "y")), *extra, "-q"])
        err = capsys.readouterr().err.strip()
        assert rc == cli.EXIT_USAGE and "\n" not in err and word in err, (extra, err)
    assert not (tmp_path / "y").exists()


def test_unreachable_scheduler_is_refused_before_writing(tmp_path, capsys):
    out = tmp_path / "z"
    rc = cli.main(["trigrs", str(DATA / "column" / "tr_in_uf.txt"), "--out", str(out),
                   "--scheduler", "tcp://127.0.0.1:9", "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and "\n" not in err and "no Dask scheduler" in err, err
    assert not out.exists()


# ------------------------------------------------------------------------------------------
# the CRS of the slope grid's .prj
# ------------------------------------------------------------------------------------------
def _project_with_prj(tmp_path: Path, text: str) -> Path:
    proj = tmp_path / "proj"
    shutil.copytree(DATA / "column", proj)
    (proj / "slope.prj").write_text(text)
    return proj / "tr_in_uf.txt"


def test_prj_tags_the_geotiff_maps_and_is_copied_beside_each_asc(tmp_path):
    tr = _project_with_prj(tmp_path, UTM10N_ESRI)
    out = tmp_path / "run"
    s = trigrs_run.run_trigrs(tr, out)
    assert s["status"] == "done"
    maps = out / "maps"
    asc = sorted(p.stem for p in maps.glob("*.asc"))
    assert "fs_min_1" in asc
    assert sorted(p.stem for p in maps.glob("*.prj")) == asc
    assert (maps / "fs_min_1.prj").read_text().strip() == UTM10N_ESRI
    rasterio = pytest.importorskip("rasterio")
    from rasterio.crs import CRS

    with rasterio.open(maps / "fs_min_1.tif") as src:
        assert src.crs == CRS.from_epsg(32610)
        assert src.crs.to_epsg() == 32610


def test_no_prj_no_sidecar_and_a_bad_prj_is_refused(tmp_path, capsys):
    out = tmp_path / "plain"
    trigrs_run.run_trigrs(DATA / "column" / "tr_in_uf.txt", out)
    assert not list((out / "maps").glob("*.prj"))
    pytest.importorskip("rasterio")  # without it the text is kept unchecked
    tr = _project_with_prj(tmp_path, "this is no coordinate system\n")
    with pytest.raises(GridError, match=r"slope\.prj: line 1: not a coordinate system"):
        trigrs_run.run_trigrs(tr, tmp_path / "bad")
    rc = cli.main(["trigrs", str(tr), "--out", str(tmp_path / "bad2"), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and "\n" not in err and "slope.prj" in err, err


def test_chunk_bounds_cover_every_cell_once():
    b = trigrs_chunks.chunk_bounds(1200, 499)
    assert b == [(0, 499), (499, 998), (998, 1200)]
    assert trigrs_chunks.chunk_bounds(3, 50_000) == [(0, 3)]


def test_series_terms_set_by_a_chunk_change_no_bit():
    """hydro.iverson's finite-depth series takes its number of terms from the extreme
    D1 s / Z_max^2 of the cells it sums: a chunk of them gives the grid's values bit for bit
    (the terms beyond a cell's own need are below half an ulp of its sum)."""
    from hydro.iverson import unit_response

    rng = np.random.default_rng(20)
    n, nz = 1500, 11
    for _ in range(8):
        d1 = 10 ** rng.uniform(-6, -3, n)
        zmax = rng.uniform(0.3, 6.0, n)
        z = zmax[:, None] * np.linspace(0.0, 1.0, nz)[None, :]
        s = 10 ** rng.uniform(2, 5.5)
        full = unit_response(z, s, d1, zmax)
        for lo in range(0, n, 37):
            np.testing.assert_array_equal(
                unit_response(z[lo:lo + 37], s, d1[lo:lo + 37], zmax[lo:lo + 37]),
                full[lo:lo + 37])
