"""coupling.io.grids: ESRI ASCII grids read back what was written, and every bad file is refused
naming the file, the line / row / column and what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

from coupling.io.grids import Grid, GridError, check_same_grid, read_asc, write_asc

# a 3 x 4 grid as ArcGIS writes it: north row first, mixed-case keys
ASC = """NCOLS 4
NROWS 3
XLLCORNER 100.0
YLLCORNER 200.0
CELLSIZE 10.0
NODATA_value -9999
9 10 11 12
5 6 -9999 8
1 2 3 4
"""


def _write(tmp_path, text, name="g.asc"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_flips_rows_south_first_and_nodata_is_nan(tmp_path):
    g = read_asc(_write(tmp_path, ASC))
    assert g.shape == (3, 4)
    # row 0 = south (the file's last row), column 0 = west
    assert g.values[0].tolist() == [1, 2, 3, 4]
    assert g.values[2].tolist() == [9, 10, 11, 12]
    assert np.isnan(g.values[1, 2]) and np.isnan(g.values).sum() == 1
    assert (g.xll, g.yll, g.cellsize, g.nodata) == (100.0, 200.0, 10.0, -9999.0)
    # cell centres: half a cell in from the lower-left corner
    x, y = g.centres()
    assert x.tolist() == [105, 115, 125, 135] and y.tolist() == [205, 215, 225]


def test_centre_registration_is_half_a_cell_from_the_corner(tmp_path):
    text = ASC.replace("XLLCORNER 100.0", "xllcenter 105.0").replace("YLLCORNER", "yllcorner")
    g = read_asc(_write(tmp_path, text))
    assert (g.xll, g.yll) == (100.0, 200.0)


def test_round_trip_is_bit_identical(tmp_path):
    rng = np.random.default_rng(3)
    v = rng.normal(500.0, 30.0, (7, 5))
    v[2, 3] = np.nan
    v[0, 0] = 1e-300  # extremes survive repr
    g = Grid(v, 1234.5, -0.125, 2.5, None, "mem")
    p = write_asc(tmp_path / "r.asc", g)
    back = read_asc(p)
    assert back.shape == g.shape
    np.testing.assert_array_equal(back.values, g.values)  # NaN where NaN, bits elsewhere
    assert (back.xll, back.yll, back.cellsize) == (g.xll, g.yll, g.cellsize)
    # and the file lists the north row first
    lines = p.read_text().splitlines()
    assert float(lines[6].split()[0]) == v[-1, 0]


def test_write_refuses_a_nodata_that_is_a_value(tmp_path):
    g = Grid(np.array([[1.0, -9999.0]]), 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="nodata=-9999.0 is invalid"):
        write_asc(tmp_path / "x.asc", g)


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("NROWS 3\n", ""), r"g\.asc: malformed header: nrows is missing"),
    (lambda t: t.replace("XLLCORNER 100.0\n", ""), r"xllcorner \(or xllcenter\) is missing"),
    (lambda t: t.replace("NCOLS 4", "NCOLS 4.5"), r"ncols=4\.5 must be an integer >= 1"),
    (lambda t: t.replace("CELLSIZE 10.0", "CELLSIZE -1"), r"cellsize=-1\.0 must be a finite"),
    (lambda t: t.replace("CELLSIZE 10.0", "CELLSIZE ten"), r"line 5: header CELLSIZE: 'ten' is"
     " not a number"),
    (lambda t: t.replace("NCOLS 4\n", "NCOLS 4\nncols 4\n"), r"line 2: header key 'ncols' "
     "given twice"),
    (lambda t: "dx 10\n" + t, r"line 1: unknown header key 'dx'"),
    (lambda t: t.replace("XLLCORNER 100.0", "XLLCORNER 100.0\nxllcenter 105"),
     "both xllcorner and xllcenter"),
    (lambda t: t.replace("CELLSIZE 10.0", "CELLSIZE 10 20"), r"line 5: header line"),
])
def test_malformed_header_is_refused_naming_the_file(tmp_path, edit, match):
    with pytest.raises(GridError, match=match):
        read_asc(_write(tmp_path, edit(ASC)))


def test_row_of_the_wrong_length_names_the_row(tmp_path):
    with pytest.raises(GridError, match=r"g\.asc: line 8 \(row 2 of 3, counted from the "
                       r"north\): 3 values, ncols is 4"):
        read_asc(_write(tmp_path, ASC.replace("5 6 -9999 8", "5 6 8")))


def test_non_numeric_value_names_row_and_column(tmp_path):
    with pytest.raises(GridError, match=r"line 9 \(row 3, column 2\): 'x2' is not a number"):
        read_asc(_write(tmp_path, ASC.replace("1 2 3 4", "1 x2 3 4")))


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf"])
def test_nan_heights_outside_nodata_are_refused(tmp_path, bad):
    with pytest.raises(GridError, match=rf"line 7 \(row 1, column 4\): '{bad}' is not a "
                       r"finite number \(a missing value is written as NODATA_value=-9999\)"):
        read_asc(_write(tmp_path, ASC.replace("9 10 11 12", f"9 10 11 {bad}")))


def test_too_few_and_too_many_rows(tmp_path):
    with pytest.raises(GridError, match="2 data rows, nrows is 3"):
        read_asc(_write(tmp_path, ASC.replace("1 2 3 4\n", "")))
    with pytest.raises(GridError, match=r"line 10: more data rows than nrows=3"):
        read_asc(_write(tmp_path, ASC + "1 1 1 1\n"))


def test_unreadable_files(tmp_path):
    with pytest.raises(GridError, match="cannot be read"):
        read_asc(tmp_path / "missing.asc")
    p = tmp_path / "bin.asc"
    p.write_bytes(b"ncols 1\xff\n")
    with pytest.raises(GridError, match=r"bin\.asc: not an ASCII grid \(byte 0xff"):
        read_asc(p)


def test_mask_on_another_grid_is_refused(tmp_path):
    terrain = read_asc(_write(tmp_path, ASC, "terrain.asc"))
    check_same_grid(terrain, read_asc(_write(tmp_path, ASC, "same.asc")), "release mask")
    shifted = ASC.replace("XLLCORNER 100.0", "XLLCORNER 105.0")
    with pytest.raises(GridError, match=r"mask\.asc: the release mask does not match the "
                       r"terrain .*terrain\.asc: lower-left corner \(105, 200\)"):
        check_same_grid(terrain, read_asc(_write(tmp_path, shifted, "mask.asc")),
                        "release mask")
    small = ASC.replace("NROWS 3", "NROWS 2").replace("1 2 3 4\n", "")
    with pytest.raises(GridError, match=r"2 x 4 cells \(nrows x ncols\), the terrain has 3 x 4"):
        check_same_grid(terrain, read_asc(_write(tmp_path, small, "m2.asc")), "release mask")
    coarse = ASC.replace("CELLSIZE 10.0", "CELLSIZE 20.0")
    with pytest.raises(GridError, match="cellsize 20, the terrain's is 10"):
        check_same_grid(terrain, read_asc(_write(tmp_path, coarse, "m3.asc")), "thickness grid")


def test_height_field_is_in_model_units(tmp_path):
    terrain = pytest.importorskip("dem.terrain")
    from coupling.io.grids import height_field

    g = read_asc(_write(tmp_path, ASC))
    f = height_field(g, scale=2.0, nodata="hole")
    assert isinstance(f, terrain.HeightField)
    # the model frame starts at the grid's lower-left corner; lengths / scale
    assert (f.x0, f.y0, f.cellsize) == (2.5, 2.5, 5.0)
    np.testing.assert_array_equal(f.z, g.values / 2.0)
    assert f.nodata == "hole"
    # the interpolant passes through the cell centres
    assert f.height(np.array([2.5 + 5.0]), np.array([2.5]))[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="scale=0 is invalid"):
        height_field(g, scale=0)


def test_the_shipped_hillslope_grids_are_what_the_script_writes(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    ex = Path(__file__).resolve().parents[1] / "examples"
    out = subprocess.run([sys.executable, str(ex / "make_hillslope.py"), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for name in ("terrain.asc", "release.asc"):
        assert (tmp_path / name).read_bytes() == (ex / "hillslope" / name).read_bytes(), name
    rel = read_asc(ex / "hillslope" / "release.asc")
    assert rel.values.sum() == 96  # 12 x 8 m of 1 m cells


# ------------------------------------------------------------------------------------------
# GeoTIFF (the optional geotiff extra: rasterio)
# ------------------------------------------------------------------------------------------
def _write_tif(path, values_north_first, transform, nodata=-9999.0):
    rasterio = pytest.importorskip("rasterio")
    with rasterio.open(path, "w", driver="GTiff", height=values_north_first.shape[0],
                       width=values_north_first.shape[1], count=1, dtype="float64",
                       transform=transform, nodata=nodata) as dst:
        dst.write(values_north_first, 1)
    return path


def test_geotiff_reads_as_the_same_grid_as_its_ascii_twin(tmp_path):
    pytest.importorskip("rasterio")
    from affine import Affine

    from coupling.io.grids import read_grid

    rng = np.random.default_rng(5)
    north_first = rng.uniform(100.0, 200.0, (4, 6))
    north_first[1, 2] = -9999.0
    # upper-left corner (500000, 4100040), 10 m cells: lower-left corner (500000, 4100000)
    tif = _write_tif(tmp_path / "dem.tif", north_first,
                     Affine(10.0, 0.0, 500000.0, 0.0, -10.0, 4100040.0))
    g = read_grid(tif)
    want = north_first[::-1].copy()
    want[want == -9999.0] = np.nan
    np.testing.assert_array_equal(g.values, want)  # row 0 south, NODATA as NaN
    assert (g.xll, g.yll, g.cellsize) == (500000.0, 4100000.0, 10.0)
    twin = read_grid(write_asc(tmp_path / "dem.asc", g))
    np.testing.assert_array_equal(twin.values, g.values)
    assert (twin.xll, twin.yll, twin.cellsize) == (g.xll, g.yll, g.cellsize)


def test_geotiff_without_square_north_up_cells_is_refused_naming_the_file(tmp_path):
    pytest.importorskip("rasterio")
    from affine import Affine

    from coupling.io.grids import read_geotiff

    v = np.ones((3, 3))
    cases = {
        "rect.tif": (Affine(10.0, 0.0, 0.0, 0.0, -5.0, 30.0), "are not square"),
        "southup.tif": (Affine(10.0, 0.0, 0.0, 0.0, 10.0, 0.0), "not north-up"),
        "rotated.tif": (Affine(10.0, 1.0, 0.0, 1.0, -10.0, 30.0), "a rotated raster"),
    }
    for name, (tr, why) in cases.items():
        p = _write_tif(tmp_path / name, v, tr)
        with pytest.raises(GridError, match=rf"{name}: .*{why}"):
            read_geotiff(p)
    with pytest.raises(GridError, match=r"nothing\.tif: cannot be read as a GeoTIFF"):
        read_geotiff(tmp_path / "nothing.tif")
