"""Initial states of Simulations 1 and 2 (Section 3) and DEMConfig validation."""

import numpy as np
import pytest
from scipy import stats
from scipy.spatial import cKDTree

import dem
from dem import initial


def _min_gap_ratio(pos, radii, contact):
    pairs = cKDTree(pos).query_pairs(2.0 * radii.max(), output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    sig = 2 * radii.max() if contact == "diameter" else radii[pairs[:, 0]] + radii[pairs[:, 1]]
    return (d / sig).min()


def test_simulation1_distributions_and_geometry():
    pos, radii, masses = initial.simulation1(20, 15, 10, seed=3)
    assert pos.shape == (3000, 3) and radii.shape == masses.shape == (3000,)
    assert np.all(radii == 0.5)
    # masses: normal with sigma = 10 % of m0 (range 40 % = +-2 sigma), clipped at +-3.5 sigma
    m0 = 0.007
    assert masses.min() >= 0.65 * m0 - 1e-15 and masses.max() <= 1.35 * m0 + 1e-15
    assert abs(masses.mean() / m0 - 1) < 0.01
    assert abs(masses.std() / (0.1 * m0) - 1) < 0.06
    assert stats.normaltest(masses).pvalue > 1e-3
    # inside the container, on or above the base
    assert np.all(pos[:, 2] >= radii) and np.all(pos[:, 0] >= radii)
    assert np.all(pos[:, 0] <= 20 - radii) and np.all(pos[:, 1] <= 15 - radii)
    assert np.all(pos[:, 1] >= radii)
    # jitter: interior displacement from the grid node has sigma = 5 % of the spacing
    disp = pos - initial.grid(20, 15, 10)
    inner = disp[(pos[:, 2] > 1.5) & (pos[:, 0] > 1.5) & (pos[:, 0] < 18.5)]
    assert abs(inner[:, 0].std() / 0.05 - 1) < 0.08
    assert np.abs(disp).max() <= 0.175 + 1e-12
    assert _min_gap_ratio(pos, radii, "diameter") >= 0.7


def test_simulation1_reproducible_and_seed_dependent():
    a = initial.simulation1(5, 4, 3, seed=7)
    b = initial.simulation1(5, 4, 3, seed=7)
    c = initial.simulation1(5, 4, 3, seed=8)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_min_distance_is_enforced_under_heavy_jitter():
    # 50 % jitter draws many close pairs that must be redrawn
    pos, radii, _ = initial.simulation1(8, 8, 4, seed=1, jitter=0.5, min_fraction=0.8)
    assert _min_gap_ratio(pos, radii, "diameter") >= 0.8


def test_simulation2_radii_masses_density():
    pos, radii, masses = initial.simulation2(20, 15, 10, seed=2)
    assert radii.min() >= 0.5 and radii.max() <= 0.6666
    assert stats.kstest((radii - 0.5) / 0.1666, "uniform").pvalue > 1e-3
    np.testing.assert_allclose(masses, 8e-3 * 4 / 3 * np.pi * radii**3, rtol=1e-14)
    assert 0.0041 < masses.min() and masses.max() < 0.0100
    assert _min_gap_ratio(pos, radii, "sum") >= 0.7
    assert np.all(pos[:, 2] >= radii)


@pytest.mark.parametrize("kw, field", [
    ({"slope_deg": 95.0}, "slope_deg"), ({"k1": -1.0}, "k1"), ({"force": "eq12"}, "force"),
    ({"skin": 0.0}, "skin"), ({"friction_variation": 0.5}, "friction_variation"),
    ({"interaction_range": 0.5}, "interaction_range"), ({"max_neighbours": 2}, "max_neighbours"),
    ({"container_length": -3.0}, "container_length"), ({"gamma": float("nan")}, "gamma"),
])
def test_config_rejects_bad_values_naming_field(kw, field):
    with pytest.raises(ValueError, match=field):
        dem.DEMConfig(**kw)


def test_config_defaults_are_table1():
    c = dem.DEMConfig()
    assert (c.slope_deg, c.friction_angle_deg, c.k1, c.k2, c.g) == (60, 40, 0.006, 0.002, 1)
    assert (c.c_k0, c.mu_d0, c.mu_dlow0, c.gamma) == (0.5, 0.69, 0.4, 0.01)
    assert c.interaction_range == pytest.approx(np.sqrt(2)) and c.diameter == 1.0
    t2 = dem.DEMConfig.table2()
    assert (t2.force, t2.k1, t2.k2, t2.c_k0, t2.mu_d0) == ("eq11", 0.003, 0.001, 0.5, 0.69)


@pytest.mark.parametrize("call, name", [
    (lambda: initial.simulation1(0, 3, 3), "nx"),
    (lambda: initial.simulation1(3, 3, 3, m0=-1.0), "m0"),
    (lambda: initial.simulation1(3, 3, 3, spacing=0.5), "spacing"),
    (lambda: initial.simulation2(3, 3, 3, density=0.0), "density"),
])
def test_initial_rejects_bad_arguments(call, name):
    with pytest.raises(ValueError, match=name):
        call()
