"""coupling.slope.infinite_slope: TRIGRS 2.1's infinite-slope factor of safety, against hand
numbers."""

import math

import numpy as np
import pytest

from coupling.slope import infinite_slope as isl

# c = 4000 Pa, phi = 32 deg, delta = 35 deg, gamma_s = 20000 N/m^3, gamma_w = 9810 N/m^3
# tan 32 = 0.6248693519093275, tan 35 = 0.7002075382097097, ff = tan32/tan35 = 0.8924059194035
# sin 35 cos 35 = 0.46984631039295416
SOIL = {"slope_deg": 35.0, "phi_deg": 32.0, "cohesion": 4000.0, "unit_weight": 20000.0,
        "gamma_w": 9810.0}


def test_hand_computation_at_three_nodes():
    # z = 1.0, psi = 0.5: gamma z sin cos = 9396.926207859084
    #   fc = 4000/9396.93 = 0.4256711089904, fw = -0.5*9810*tan32/9396.93 = -0.3261688027891
    #   FS = 0.8924059194035 + 0.4256711089904 - 0.3261688027891 = 0.9919082256048
    # z = 0.5, psi = -0.3: gamma z sin cos = 4698.463103929542
    #   fc = 0.8513422179807, fw = +0.3914025633470  -> FS = 2.1351507007312
    # z = 2.0, psi = 1.2: gamma z sin cos = 18793.852415718167
    #   fc = 0.2128355544952, fw = -0.3914025633470  -> FS = 0.7138389105518
    fs = isl.factor_of_safety([1.0, 0.5, 2.0], [0.5, -0.3, 1.2], **SOIL)
    np.testing.assert_allclose(fs, [0.9919082256048, 2.1351507007312, 0.7138389105518],
                               rtol=0, atol=1e-12)


def test_dry_cohesionless_limit_is_tan_phi_over_tan_delta():
    z = np.linspace(0.1, 3.0, 7)
    for slope, phi in ((35.0, 32.0), (20.0, 38.0), (45.0, 30.0)):
        fs = isl.factor_of_safety(z, 0.0 * z, slope_deg=slope, phi_deg=phi, cohesion=0.0,
                                  unit_weight=18000.0)
        want = min(math.tan(math.radians(phi)) / math.tan(math.radians(slope)), 10.0)
        np.testing.assert_allclose(fs, want, rtol=1e-14)


def test_psi_zero_keeps_friction_and_cohesion_only():
    # z = 1: FS = ff + fc = 0.8924059194035 + 0.4256711089904
    fs = isl.factor_of_safety(1.0, 0.0, **SOIL)
    assert fs == pytest.approx(1.3180770283939, abs=1e-12)
    # chi does not matter where psi = 0
    assert isl.factor_of_safety(1.0, 0.0, **SOIL, chi=0.3) == fs


def test_cap_at_ten_near_surface_and_flat():
    # a large cohesion: fc = 1e6/9396.9 = 106 -> capped
    assert isl.factor_of_safety(1.0, 0.0, **{**SOIL, "cohesion": 1e6}) == 10.0
    # z <= 0.01 m: the cap, whatever the pressure head; just below it, not
    fs = isl.factor_of_safety([0.0, 0.005, 0.01, 0.5], [0.0, 2.0, 5.0, 0.3], **SOIL)
    assert list(fs[:3]) == [10.0, 10.0, 10.0] and fs[3] < 10.0
    # flat (|delta| <= 1e-5 rad) is the cap, a wet steep column is not
    assert isl.factor_of_safety(1.0, 0.5, **{**SOIL, "slope_deg": 0.0}) == 10.0
    assert isl.factor_of_safety(1.0, 0.5, **{**SOIL, "slope_deg": 1e-4}) == 10.0
    assert isl.factor_of_safety(1.0, 0.5, **{**SOIL, "slope_deg": 60.0}) < 1.0
    # a smaller cap is honoured
    assert isl.factor_of_safety(1.0, 0.0, **SOIL, cap=1.2) == 1.2


def test_frictional_part_never_negative():
    # z = 1, psi = 3: ff + fw = 0.8924 - 3*9810*tan32/9396.93 = 0.8924 - 1.9570 < 0 -> FS = fc
    fs = isl.factor_of_safety(1.0, 3.0, **SOIL)
    assert fs == pytest.approx(0.4256711089904, abs=1e-12)


def test_ignore_negative_pressure_drops_suction_only():
    kw = dict(SOIL, ignore_negative_pressure=True)
    # psi = -0.3 at z = 0.5: fw -> 0, FS = ff + fc = 0.8924059194035 + 0.8513422179807
    assert isl.factor_of_safety(0.5, -0.3, **kw) == pytest.approx(1.7437481373842, abs=1e-12)
    # a positive psi is kept
    assert isl.factor_of_safety(1.0, 0.5, **kw) == pytest.approx(0.9919082256048, abs=1e-12)


def test_unsaturated_chi_is_effective_saturation_above_water_table():
    # theta = 0.30, theta_s = 0.40, theta_r = 0.05: S_e = 0.25/0.35 = 0.7142857142857
    chi = isl.suction_stress_factor([-0.3, 0.0, 0.4], [0.30, 0.30, 0.40], 0.40, 0.05)
    np.testing.assert_allclose(chi, [0.25 / 0.35, 1.0, 1.0], rtol=1e-15)
    # z = 0.5, psi = -0.3: FS = 0.8924059194035 + (4000 + 0.7142857*0.3*9810*tan32)/4698.46
    #    = 2.0233213969178
    fs = isl.factor_of_safety(0.5, -0.3, **SOIL, chi=chi[0])
    assert fs == pytest.approx(2.0233213969178, abs=1e-12)


def test_depth_averaged_moist_unit_weight():
    # alpha = 2.5 /m: psi < -0.4 is moist, gamma = 20000 - (0.4 - theta)*9810
    psi = np.array([-1.0, -0.5, -0.1, 0.2])
    theta = np.array([0.2, 0.3, 0.38, 0.4])
    kw = dict(unit_weight=20000.0, theta_s=0.4, alpha=2.5, gamma_w=9810.0)
    w = isl.moist_unit_weight(psi, theta, **kw)
    np.testing.assert_allclose(w, [18038.0, 19019.0, 20000.0, 20000.0], rtol=1e-14)
    avg = isl.depth_averaged_unit_weight(np.stack([psi, psi]), np.stack([theta, theta]), **kw)
    np.testing.assert_allclose(avg, [[18038.0, 18528.5, 19019.0, 19264.25]] * 2, rtol=1e-14)


def test_minimum_over_depth_first_node_capped_skipped_and_nan():
    z = np.array([0.0, 0.5, 1.0, 1.5])
    psi = np.array([[[0.0, -0.2, 0.3, 0.9],      # min 1.2 first at z = 0.5
                     [0.0, -0.4, -0.6, -0.8],    # all capped: deepest node
                     [0.0, -0.1, -0.2, np.nan],  # a NaN: NaN out
                     [0.0, 0.1, 0.2, 0.3]]])     # skipped
    fs = np.array([[[10.0, 1.2, 1.5, 1.2],
                    [10.0, 10.0, 10.0, 10.0],
                    [10.0, 2.0, 1.0, np.nan],
                    [10.0, 0.5, 0.4, 0.3]]])
    skipped = np.array([False, False, False, True])
    fmin, zmin, pmin = isl.minimum_over_depth(fs, z, psi, skipped=skipped)
    assert fmin.shape == (1, 4)
    np.testing.assert_array_equal(fmin[0, [0, 1, 3]], [1.2, 10.0, 11.0])
    np.testing.assert_array_equal(zmin[0, [0, 1, 3]], [0.5, 1.5, 1.5])
    np.testing.assert_array_equal(pmin[0, [0, 1, 3]], [-0.2, -0.8, 0.0])
    assert np.isnan([fmin[0, 2], zmin[0, 2], pmin[0, 2]]).all()
    # lpge0: a negative psi at the minimum is reported as 0; base_depth for skipped cells
    _, zmin, pmin = isl.minimum_over_depth(fs, z, psi, skipped=skipped, base_depth=2.0,
                                           ignore_negative_pressure=True)
    np.testing.assert_array_equal(pmin[0, [0, 1, 3]], [0.0, 0.0, 0.0])
    assert zmin[0, 3] == 2.0


def test_time_of_failure_first_output_below_one():
    t = np.array([0.0, 3600.0, 7200.0])
    fs_min = np.array([[1.5, 1.2, 2.0, np.nan],
                       [1.1, 0.99, 2.0, np.nan],
                       [0.8, 1.3, 1.0, np.nan]])
    tf = isl.time_of_failure(fs_min, t)
    np.testing.assert_array_equal(tf[:2], [7200.0, 3600.0])
    assert np.isnan(tf[2]) and np.isnan(tf[3])  # FS = 1 is not a failure; NaN never fails
    with pytest.raises(ValueError, match="fs_min must be"):
        isl.time_of_failure(fs_min, t[:2])


def test_unsaturated_fs_applies_only_below_the_fringe_in_single_precision():
    # water table at exactly 1/alpha = 0.4 m: float32(0.4) - 1/float32(2.5) = +6e-9 > 0
    got = isl.unsaturated_fs_applies([True, True, True, False], [2.5, 2.5, -1.0, 2.5],
                                     [0.4, 0.3, 2.0, 2.0])
    np.testing.assert_array_equal(got, [True, False, False, False])
    assert not isl.unsaturated_fs_applies(True, 2.5, 0.4, single_precision=False)
