"""Checkpoints and ``--resume`` of ``rainslide trigrs`` (issue 20): an interrupted run
continued from its checkpoint gives a straight run's outputs bit for bit; a resume of another
project is refused in one line before anything is written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from coupling import cli
from coupling.io import output, rundir
from coupling.trigrs import run as trigrs_run

DATA = Path(__file__).parent / "data" / "trigrs"


def _stop_after(k: int):
    def progress(n, total, info):
        if n == k:
            raise KeyboardInterrupt
    return progress


def _same_outputs(a: Path, b: Path) -> None:
    import xarray as xr

    maps = sorted(p.name for p in (a / "maps").iterdir())
    assert maps and maps == sorted(p.name for p in (b / "maps").iterdir())
    for m in maps:
        assert (a / "maps" / m).read_bytes() == (b / "maps" / m).read_bytes(), m
    with xr.open_dataset(a / "columns.nc", engine="h5netcdf") as da, \
            xr.open_dataset(b / "columns.nc", engine="h5netcdf") as db:
        assert set(da.variables) == set(db.variables)
        for v in da.variables:
            np.testing.assert_array_equal(da[v].values, db[v].values, err_msg=v)


@pytest.mark.parametrize("tr_in", ["column/tr_in_uf.txt", "grid/tr_in_g_sf.txt",
                                   "routing/tr_in_r_sf.txt"])
def test_interrupted_then_resumed_equals_a_straight_run(tr_in, tmp_path):
    src = DATA / tr_in
    straight = trigrs_run.run_trigrs(src, tmp_path / "a")
    assert straight["status"] == "done"
    nt = len(straight["output_times"])
    assert nt >= 2
    s1 = trigrs_run.run_trigrs(src, tmp_path / "b", progress=_stop_after(1))
    assert s1["status"] == "interrupted"
    assert [p.name for p in output.list_checkpoints(tmp_path / "b")] == ["step_000000001.npz"]
    s2 = trigrs_run.run_trigrs(src, tmp_path / "b", resume=True)
    assert s2["status"] == "done" and s2["resumed_from"]["checkpoint"] == "step_000000001.npz"
    assert s2["cells_fs_below_1"] == straight["cells_fs_below_1"]
    _same_outputs(tmp_path / "a", tmp_path / "b")


def test_resume_of_another_project_is_refused_before_writing(tmp_path, capsys):
    src = DATA / "column" / "tr_in_uf.txt"
    out = tmp_path / "b"
    trigrs_run.run_trigrs(src, out, progress=_stop_after(1))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()
              and p.name != rundir.LOCK_NAME}
    other = tmp_path / "proj"
    shutil.copytree(DATA / "column", other)
    tr = other / "tr_in_uf.txt"  # the same tr_in, a steeper slope grid
    lines = (other / "slope.asc").read_text().splitlines()
    lines[-1] = " ".join(str(float(x) + 1.0) for x in lines[-1].split())
    (other / "slope.asc").write_text("\n".join(lines) + "\n")
    rc = cli.main(["trigrs", str(tr), "--out", str(out), "--resume", "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE and "\n" not in err
    assert "invalid for --resume" in err and "differs" in err, err
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()
             and p.name != rundir.LOCK_NAME}
    assert after == before


def test_cli_resume_without_a_checkpoint_and_the_exit_codes(tmp_path, capsys):
    src = str(DATA / "column" / "tr_in_uf.txt")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["trigrs", src, "--out", str(empty), "--resume", "-q"]) == cli.EXIT_USAGE
    assert "holds no checkpoints" in capsys.readouterr().err
    out = tmp_path / "run"
    assert cli.main(["trigrs", src, "--out", str(out), "-q"]) == cli.EXIT_OK
    assert cli.main(["trigrs", src, "--out", str(out), "--resume", "-q"]) == cli.EXIT_OK
    assert "resumed from checkpoints/" in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["status"] == "done"
