"""``rainslide trigrs --to-toml``: a TRIGRS project as a TOML scene with units, run exactly as
its tr_in (tests/data/trigrs), and the scene's one-line refusals naming the key."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from coupling import cli
from coupling.trigrs import scene as trigrs_scene

DATA = Path(__file__).parent / "data" / "trigrs"
# one of each kind: saturated finite / infinite, unsaturated finite / infinite, grids of
# every input (zmax, depth, rizero, rain), runoff routing (grid/g_ui takes minutes: left out)
PROJECTS = ["column/sf", "column/si", "column/uf", "column/ui", "grid/g_sf", "grid/g_si",
            "routing/r_sf"]


def _tr_in(name: str) -> Path:
    project, run = name.split("/")
    return DATA / project / f"tr_in_{run}.txt"


def _to_toml(name: str, path: Path) -> Path:
    assert cli.main(["trigrs", str(_tr_in(name)), "--to-toml", str(path)]) == cli.EXIT_OK
    return path


@pytest.mark.parametrize("name", PROJECTS)
def test_toml_scene_runs_bit_identical_to_its_tr_in(name, tmp_path):
    import xarray as xr

    toml = _to_toml(name, tmp_path / "scene" / "project.toml")
    text = toml.read_text()
    assert "m/s" in text and " deg\"" in text and "[[rain]]" in text and "[zones.1]" in text
    assert not re.search(r'^\w+ = "/', text, re.M)  # grids relative to the TOML file
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["trigrs", str(_tr_in(name)), "--out", str(a), "-q"]) == cli.EXIT_OK
    assert cli.main(["trigrs", str(toml), "--out", str(b), "-q"]) == cli.EXIT_OK
    maps = sorted(p.name for p in (a / "maps").glob("*.asc"))
    assert maps and maps == sorted(p.name for p in (b / "maps").glob("*.asc"))
    for m in maps:
        assert (a / "maps" / m).read_bytes() == (b / "maps" / m).read_bytes(), m
    with xr.open_dataset(a / "columns.nc", engine="h5netcdf") as da, \
            xr.open_dataset(b / "columns.nc", engine="h5netcdf") as db:
        assert set(da.variables) == set(db.variables)
        for v in da.variables:
            np.testing.assert_array_equal(da[v].values, db[v].values, err_msg=v)


def test_toml_accepts_other_units_of_the_same_dimension(tmp_path):
    toml = _to_toml("column/sf", tmp_path / "p.toml")
    pj0, _ = trigrs_scene.load(toml)
    text = toml.read_text()
    text = re.sub(r'^duration = ".*"$', 'duration = "3 h"', text, flags=re.M)
    text = re.sub(r'^friction_angle = ".*"$', 'friction_angle = "0.5 rad"', text, count=1,
                  flags=re.M)
    toml.write_text(text)
    pj, _ = trigrs_scene.load(toml)
    assert pj.t == 10800.0
    assert pj.zones[0].phi == pytest.approx(np.rad2deg(0.5))
    assert pj.capt == pj0.capt


def _edit(tmp_path, old: str, new: str, name: str = "column/sf") -> Path:
    toml = _to_toml(name, tmp_path / "p.toml")
    text = toml.read_text()
    assert re.search(old, text, re.M), old
    toml.write_text(re.sub(old, new, text, count=1, flags=re.M))
    return toml


@pytest.mark.parametrize("old, new, key, what", [
    (r'^ks = ".*"$', 'ks = "2e-6 m"', "zones.1.ks", "does not convert to m/s"),
    (r'^ks = ".*"$', "ks = 2e-6", "zones.1.ks", "has no unit"),
    (r'^ks = ".*"$', 'ks = "-2e-6 m/s"', "zones.1.ks", "negative"),
    (r'^duration = ".*"$', 'duration = "6 furlongs"', "duration", "does not convert to s"),
    (r'^\[model\]$', "[model]\nwetness = 3", "model.wetness", "is not a key"),
    (r'^title = ', "colour = 1\ntitle = ", "colour", "is not a key of a TRIGRS scene"),
    (r'^slope = ".*"$', 'slope = "nowhere.asc"', "grids.slope", "does not exist"),
    (r'^flow_direction = ".*"$', 'flow_direction = "gener"', "model.flow_direction",
     "is not one of general"),
    (r'^intensity = ".*"$', 'intensity = "1e-6 m/s"\ngrid = "x.asc"', "rain[1].intensity",
     "exactly one of"),
    (r'^duration = ".*"$', 'duration = "-1 s"', "duration", "must be > 0"),
])
def test_toml_refusals_are_one_line_naming_the_key(tmp_path, capsys, old, new, key, what):
    toml = _edit(tmp_path, old, new)
    rc = cli.main(["trigrs", str(toml), "--out", str(tmp_path / "out"), "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == cli.EXIT_USAGE
    assert "\n" not in err and "Traceback" not in err
    assert f"{toml}: {key}" in err and what in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_to_toml_refuses_an_existing_file_unless_overwrite(tmp_path, capsys):
    toml = tmp_path / "p.toml"
    toml.write_text("mine\n")
    rc = cli.main(["trigrs", str(_tr_in("column/sf")), "--to-toml", str(toml)])
    assert rc == cli.EXIT_USAGE and "exists" in capsys.readouterr().err
    assert toml.read_text() == "mine\n"
    assert cli.main(["trigrs", str(_tr_in("column/sf")), "--to-toml", str(toml),
                     "--overwrite"]) == cli.EXIT_OK
    assert toml.read_text().startswith("# rainslide TRIGRS scene")


def test_docs_hold_the_generated_key_table():
    doc = (Path(__file__).parents[1] / "docs" / "trigrs.md").read_text()
    assert trigrs_scene.keys_table() in doc
