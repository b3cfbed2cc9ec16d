"""The base as a height field (issue #14, particle side): dem.terrain.HeightField."""

import math

import numpy as np
import pytest

from dem.terrain import HeightField

KW = 1.0  # Table-1 wall spring


def _on_surface(field, x, y, r, m, g=1.0, kw=KW):
    """A centre at (x, y) resting on the base: the spring carries the normal load m g n_z."""
    n = field.normal(x, y)
    pen = m * g * n[2] / kw
    return np.array([x, y, float(field.height(x, y)) + (r - pen) / n[2]])


def _start(sim, velocities):
    st = sim.state()
    st["velocities"] = np.asarray(velocities, dtype=np.float64)
    sim.load_state(st)


# ----------------------------------------------------------------------------- HeightField
def test_interpolation_is_exact_on_bilinear_data_with_its_normal():
    a, b, c, d = 0.7, -0.31, 0.45, 0.013
    x0, y0, h = -3.0, 2.0, 0.5
    xc = x0 + h * np.arange(9)
    yc = y0 + h * np.arange(7)
    z = a + b * xc[None, :] + c * yc[:, None] + d * xc[None, :] * yc[:, None]
    f = HeightField(x0, y0, h, z)
    xmin, xmax, ymin, ymax = f.extent
    assert (xmin, xmax, ymin, ymax) == (x0 - h / 2, x0 + 8.5 * h, y0 - h / 2, y0 + 6.5 * h)
    rng = np.random.default_rng(1)
    x = rng.uniform(xmin, xmax, 500)  # the border half cells (extrapolated patches) included
    y = rng.uniform(ymin, ymax, 500)
    np.testing.assert_allclose(f.height(x, y), a + b * x + c * y + d * x * y, atol=1e-12)
    zx, zy = b + d * y, c + d * x
    np.testing.assert_allclose(f.gradient(x, y), np.stack([zx, zy], axis=1), atol=1e-12)
    n = f.normal(x, y)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)
    assert np.all(n[:, 2] > 0)
    # perpendicular to both tangent vectors (1, 0, z_x), (0, 1, z_y)
    np.testing.assert_allclose(n[:, 0] + n[:, 2] * zx, 0.0, atol=1e-13)
    np.testing.assert_allclose(n[:, 1] + n[:, 2] * zy, 0.0, atol=1e-13)
    # the tangent-plane distance is exact for a plane: a point 0.3 along the normal
    p = np.stack([x, y, f.height(x, y)], axis=1) + 0.3 * n
    planar = HeightField.planar(25.0, 40.0, 9, 7, h, x0, y0)
    npl = planar.normal(x, y)
    q = np.stack([x, y, planar.height(x, y)], axis=1) + 0.3 * npl
    np.testing.assert_allclose(planar.distance(q), 0.3, atol=1e-12)
    assert np.all(np.abs(f.distance(p) - 0.3) < 0.3 * d**2 * 50)  # curved: second order


def test_planar_and_flat_fields():
    f = HeightField.planar(60.0, 30.0, 5, 4, 2.0, 1.0, -1.0, z0=3.0)
    x, y = np.array([1.0, 4.0, 8.3]), np.array([-1.0, 2.5, 4.0])
    t = math.tan(math.radians(60.0))
    a = math.radians(30.0)
    np.testing.assert_allclose(f.height(x, y), 3.0 - t * ((x - 1) * math.cos(a) + (y + 1)
                                                         * math.sin(a)), atol=1e-12)
    # the normal leans down-slope: its horizontal part points along the azimuth
    n = f.normal(x, y)
    np.testing.assert_allclose(n[:, :2] / np.linalg.norm(n[:, :2], axis=1)[:, None],
                               np.tile([math.cos(a), math.sin(a)], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(n[:, 2], 0.5, atol=1e-12)  # cos 60
    assert f.min_cos() == pytest.approx(0.5, abs=1e-12)
    g = HeightField.flat(3, 3, 1.0)
    assert np.all(g.z == 0) and g.min_cos() == 1.0


def test_bad_inputs_are_refused_by_name():
    z = np.zeros((3, 4))
    for kw, text in (({"cellsize": 0.0}, "HeightField.cellsize=0.0"),
                     ({"cellsize": -1.0}, "HeightField.cellsize=-1.0"),
                     ({"cellsize": math.nan}, "HeightField.cellsize=nan"),
                     ({"x0": math.inf}, "HeightField.x0=inf"),
                     ({"nodata": "lake"}, "HeightField.nodata='lake'")):
        args = {"x0": 0.0, "y0": 0.0, "cellsize": 1.0, "z": z, **kw}
        with pytest.raises(ValueError, match=text.replace("(", r"\(").replace(".", r"\.")):
            HeightField(**args)
    bad = z.copy()
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"HeightField\.z\[2, 1\]=inf is not finite"):
        HeightField(0.0, 0.0, 1.0, bad)
    for shape in ((4,), (1, 5), (5, 1), (2, 2, 2)):
        with pytest.raises(ValueError, match=r"HeightField\.z has shape"):
            HeightField(0.0, 0.0, 1.0, np.zeros(shape))
    with pytest.raises(ValueError, match="no valid height"):
        HeightField(0.0, 0.0, 1.0, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="slope_deg"):
        HeightField.planar(90.0, 0.0, 3, 3, 1.0)
