"""The hydrology -> particle map of eq. (8) against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

import hydro
from coupling.run.exchange import ParticleMap, column_index, depth_weights, k_field, particle_theta


def test_column_index_2x2():
    # four particles near the four cell centres of a 2 x 2 layer on [0, 2] x [0, 2]
    xy = np.array([[0.1, 0.2], [0.2, 1.9], [1.8, 0.1], [1.9, 1.7], [1.0 - 1e-9, 1.0 + 1e-9]])
    col, centres = column_index(xy, 2, 2)
    # col = ix * ny + iy
    assert col.tolist() == [0, 1, 2, 3, 1]
    assert centres.shape == (4, 2)
    lo, hi = xy.min(0), xy.max(0)
    np.testing.assert_allclose(centres[3], lo + 0.75 * (hi - lo))


def test_depth_weights_linear_interpolation_and_clamping():
    z = np.array([0.0, 1.0, 3.0])
    j, w = depth_weights(z, np.array([0.0, 0.5, 1.0, 2.5, 3.0, 7.0, -1.0]))
    assert j.tolist() == [0, 0, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(w, [0.0, 0.5, 0.0, 0.75, 1.0, 1.0, 0.0])


def test_particle_theta_hand_computed_columns():
    # 2 x 2 columns, nodes at z = 0, 1, 2 (L = 2); column c has theta(z) = (c + 1) (2 - z) / 2,
    # i.e. a linear profile from (c+1) at the surface to 0 at the bottom.
    z = np.array([0.0, 1.0, 2.0])
    theta_cols = np.array([(c + 1) * (2 - z) / 2 for c in range(4)])
    xy = np.array([[0.2, 0.2], [0.3, 1.7], [1.6, 0.4], [1.8, 1.8], [1.8, 1.8]])
    depth = np.array([0.5, 1.0, 1.5, 0.25, 4.0])  # the last is below the column: bottom value
    pmap = ParticleMap(xy, depth, 2, 2, z)
    assert pmap.col.tolist() == [0, 1, 2, 3, 3]
    expected = [1 * 0.75, 2 * 0.5, 3 * 0.25, 4 * 0.875, 0.0]
    np.testing.assert_allclose(pmap.theta(theta_cols), expected, rtol=0, atol=1e-15)
    # the pure gather gives the same numbers
    j, w = depth_weights(z, depth)
    np.testing.assert_array_equal(particle_theta(theta_cols, pmap.col, j, w),
                                  pmap.theta(theta_cols))


def test_map_agrees_with_the_steppers_at_depth():
    """The gather (linear in z* = z^(beta/2)) equals hydro's own Stepper.at_depth."""
    from coupling.run.exchange import hydrology

    prob = hydro.FractalProblem(L=3.0, D=5.0, alpha=0.8, beta=2.5, a=1.0)
    k = k_field(6, 0.3, seed=2)
    hyd = hydrology(prob, k, {"method": "abm", "nz": 15, "dt": 1e-3, "corrector": "solve"})
    hyd.advance(0.05)
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 3, (40, 2))
    depth = rng.uniform(0, 3.5, 40)
    pmap = ParticleMap(xy, depth, 3, 2, hyd.z, hyd.power)
    ref = hyd.at_depth(depth, pmap.col)
    np.testing.assert_allclose(pmap.theta(hyd.theta), np.maximum(ref, 0), rtol=1e-12,
                               atol=1e-15)
    # every depth above the dry bottom (theta(L) = d = 0) is wet at t = 0.05 with D = 5
    assert np.all(pmap.theta(hyd.theta)[depth < 2.9] > 0)


def test_k_field_is_eq8_gaussian_clipped_and_reproducible():
    k = k_field(20000, 0.3, seed=5)
    assert np.all(k >= 0)
    np.testing.assert_array_equal(k, k_field(20000, 0.3, seed=5))
    assert not np.array_equal(k, k_field(20000, 0.3, seed=6))
    # mean 1 and sd 0.3 (clipping at 0 is a > 3 sigma event here): 4-sigma sampling bounds
    assert abs(k.mean() - 1.0) < 4 * 0.3 / np.sqrt(k.size)
    assert abs(k.std() - 0.3) < 4 * 0.3 / np.sqrt(2 * k.size)
    np.testing.assert_array_equal(k_field(7, 0.0, seed=1), np.ones(7))
    # a wide spread clips: k = max(0, 1 + 2 N) is 0 with probability Phi(-1/2) ~ 0.3085
    k2 = k_field(20000, 2.0, seed=1)
    assert abs((k2 == 0).mean() - 0.3085) < 0.015


@pytest.mark.parametrize("bad", [dict(nx=0, ny=1), dict(nx=1, ny=1.5)])
def test_column_index_rejects_bad_counts(bad):
    with pytest.raises(ValueError, match="n[xy]="):
        column_index(np.zeros((3, 2)), **bad)


def test_k_field_rejects_negative_sigma():
    with pytest.raises(ValueError, match="k_sigma=-1"):
        k_field(3, -1.0, 0)
