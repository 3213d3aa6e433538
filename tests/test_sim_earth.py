"""Earth model: gravity against the numerical gradient of its potential, the LVDC model against the
truth model, atmosphere spot values, the Fischer ellipsoid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lvdc.simulator import earth
from lvdc.simulator.flight_program import a_pr4, lvdc_gravity

MU = 3.986032e14
A = 6378166.0
# LVDC set (sa203-flight-facts.md section 4): J = 1.5 J2, H = -2.5 J3, D = -(35/8) J4
J2, J3, J4 = 1.0823e-3, -2.3e-6, -1.8e-6
LVDC_J, LVDC_H, LVDC_D = 1.62345e-3, 0.575e-5, 0.7875e-5
K = earth.north_axis(28.531424, 72.0)

gradient_tolerance_m_s2 = 2e-7  # central difference with 1 m steps on a ~1e7 m^2/s^2 potential


def _points(n=25, seed=3):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3))
    radii = rng.uniform(6.36e6, 6.9e6, n)
    pts = pts / np.linalg.norm(pts, axis=1)[:, None] * radii[:, None]
    # include points near the poles and the equator, where the odd terms matter most
    return np.vstack([pts, 6.5e6 * K, -6.5e6 * K, 6.5e6 * np.cross(K, [1.0, 0, 0]) / np.linalg.norm(np.cross(K, [1.0, 0, 0]))])


def _numerical_gradient(r, j2=J2, j3=J3, j4=J4, h=1.0):
    g = np.empty(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        up = earth.potential(*(r + e), *K, MU, A, j2, j3, j4)
        dn = earth.potential(*(r - e), *K, MU, A, j2, j3, j4)
        g[i] = (up - dn) / (2 * h)
    return g


@pytest.mark.parametrize("terms", [(J2, 0.0, 0.0), (0.0, J3, 0.0), (0.0, 0.0, J4), (J2, J3, J4)])
def test_truth_gravity_is_the_gradient_of_the_potential(terms):
    for r in _points():
        g = np.array(earth.gravity_zonal(*r, *K, MU, A, *terms))
        assert np.max(np.abs(g - _numerical_gradient(r, *terms))) < gradient_tolerance_m_s2


def test_lvdc_gravity_equals_truth_with_the_derived_p34():
    # The LVDC form uses the axis towards the SOUTH pole; with the J3 term of P derived in
    # docs/guidance.md ((H/5)(a/r)(15 s^2 - 3)) it is the same field as the truth's.
    for r in _points():
        gl = np.array(lvdc_gravity(*r, *(-K), MU, A, LVDC_J, LVDC_H, LVDC_D))
        assert np.max(np.abs(gl - _numerical_gradient(r))) < gradient_tolerance_m_s2


def test_nassp_p34_typo_is_detectably_wrong():
    # NASSP's (H/5)(a/r)^2 (15 s - 3) (facts section 4 flag) differs from the gradient by far more
    # than the tolerance: the test above would catch it.
    r = _points()[0]
    rr = np.linalg.norm(r)
    s = float((-K) @ r) / rr
    q = A / rr
    ours = LVDC_H / 5.0 * q * (15 * s * s - 3)
    nassp = LVDC_H / 5.0 * q * q * (15 * s - 3)
    wrong_by_m_s2 = MU / rr**2 * q * q * abs(ours - nassp)
    assert wrong_by_m_s2 > 100 * gradient_tolerance_m_s2


# U.S. Standard Atmosphere 1976 (NOAA-S/T 76-1562), Table I (geometric altitude):
# (h m, pressure Pa, density kg/m^3, speed of sound m/s)
US76 = [
    (0.0, 101325.0, 1.2250, 340.29),
    (20000.0, 5529.3, 0.088910, 295.07),
    (50000.0, 79.779, 1.0269e-3, 329.80),
    (86000.0, 0.37338, 6.958e-6, None),
]
relative_tolerance = 1e-3


@pytest.mark.parametrize("h_m, p_pa, rho, sound", US76)
def test_atmosphere_spot_values(h_m, p_pa, rho, sound):
    p, d, a = earth.atmosphere(h_m)
    assert p == pytest.approx(p_pa, rel=relative_tolerance)
    assert d == pytest.approx(rho, rel=relative_tolerance)
    if sound is not None:
        assert a == pytest.approx(sound, rel=relative_tolerance)


def test_atmosphere_above_86_km_follows_the_exponential_table():
    # Vallado, Fundamentals of Astrodynamics, Table 8-4: 180 km base 5.464e-10 kg/m^3
    assert earth.atmosphere(180000.0)[1] == pytest.approx(5.464e-10, rel=1e-9)
    assert earth.atmosphere(185000.0)[1] < 5.464e-10
    # continuous at the 86 km join
    assert earth.atmosphere(85999.0)[1] == pytest.approx(earth.atmosphere(86001.0)[1], rel=1e-3)


height_tolerance_m = 0.01


@pytest.mark.parametrize("lat_deg", [-80.0, -31.95, 0.0, 28.531424, 60.0])
def test_fischer_ellipsoid_heights(lat_deg):
    f = 1.0 / 298.3
    e2 = f * (2 - f)
    phi = math.radians(lat_deg)
    n = A / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    for h in (0.0, 185000.0):
        rho = (n + h) * math.cos(phi)
        z = (n * (1 - e2) + h) * math.sin(phi)
        east = np.cross(K, [0.0, 1.0, 0.0])
        east /= np.linalg.norm(east)
        r = rho * east + z * K
        hh, lat = earth.geodetic_altitude(*r, *K, A, f)
        assert hh == pytest.approx(h, abs=height_tolerance_m)
        assert math.degrees(lat) == pytest.approx(lat_deg, abs=1e-7)


def test_initial_state_is_at_the_pad():
    # Section III.B(3): the GRR state, measured to the IU, is ~58 m above the Fischer ellipsoid
    # at about the Complex 37-B latitude (the 0.004 deg gap is in the document's numbers).
    r = np.array([-5662.0936, 6373352.2, 17426.132])
    h, lat = earth.geodetic_altitude(*r, *K, A, 1.0 / 298.3)
    assert 40.0 < h < 80.0
    assert math.degrees(lat) == pytest.approx(28.531424, abs=0.01)


def test_a_pr4_is_a_rotation_onto_the_orbit_plane():
    m = a_pr4(math.radians(28.531424), math.radians(72.0), math.radians(120.43206),
              math.radians(31.952112))
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m) == pytest.approx(1.0)
    # Z_4 (normal of the target plane) makes the inclination with the south-pole axis
    z4 = m[2]
    assert math.degrees(math.acos(z4 @ (-K))) == pytest.approx(31.952112, abs=1e-9)


def test_node_measurement_matches_the_igm_target_plane():
    """summary.json's descending node is measured the way appendix A defines the preset
    (lambda_N - lambda_L east of the GRR launch meridian): a state in the [A_PR4] target plane,
    moving from Y_4 towards X_4, reads back the presets."""
    from lvdc.simulator.summary import orbit_elements

    m = a_pr4(math.radians(28.531424), math.radians(72.0), math.radians(120.43206),
              math.radians(31.952112))
    x4, y4 = m.T @ np.array([1.0, 0, 0]), m.T @ np.array([0, 1.0, 0])
    ang = math.radians(-40.0)
    r = 6557572.9 * (math.cos(ang) * y4 + math.sin(ang) * x4)
    v = 7792.1414 * (-math.sin(ang) * y4 + math.cos(ang) * x4)
    el = orbit_elements(r, v, MU, K)
    assert el["descending_node_deg"] == pytest.approx(120.43206, abs=1e-9)
    assert el["inclination_deg"] == pytest.approx(31.952112, abs=1e-9)
    assert el["flight_path_angle_deg"] == pytest.approx(0.0, abs=1e-9)
