"""lvdc.telemetry.geo: the space-fixed system of MDD III.B, geodetic conversions, visibility circles."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc.errors import ScenarioError
from lvdc.telemetry.geo import (FISCHER_A_M, FISCHER_F, MIN_POSITION_RADIUS_M, PadFrame, Station, ecef_to_geodetic,
                                geodetic_to_ecef, load_stations, plausible_position, visibility_circle)

millimetre_m = 1e-3
micro_deg = 1e-6


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-89.9, 89.9), lon=st.floats(-179.9, 179.9), h=st.floats(-500.0, 2.0e6),
       t=st.floats(0.0, 3 * 86400.0))
def test_space_fixed_round_trip(lat, lon, h, t):
    """An Earth-fixed point carried into the space-fixed system at time t comes back to itself."""
    frame = PadFrame()
    r_sf = frame.to_space_fixed(np.array([t]), geodetic_to_ecef(lat, lon, h)[0])
    lat2, lon2, h2 = frame.to_geodetic(np.array([t]), r_sf)
    assert abs(lat2[0] - lat) < micro_deg
    assert abs((lon2[0] - lon + 180) % 360 - 180) < micro_deg
    assert abs(h2[0] - h) < millimetre_m * 10


def test_pad_at_grr_is_lc37b_on_the_plus_y_axis():
    """MDD III.B: +Y is the launch-site vertical at GRR, so the pad is on the +Y axis."""
    frame = PadFrame()
    r_sf = frame.to_space_fixed(np.array([0.0]), geodetic_to_ecef(frame.lat_deg, frame.lon_deg, 0.0)[0])[0]
    # the geodetic vertical is not radial: the pad is off the +Y axis by the ellipsoid's deflection only
    assert r_sf[1] > 6.37e6 and math.hypot(r_sf[0], r_sf[2]) < 25e3  # 0.19 deg at 28.5 deg N


def test_earth_turns_under_a_fixed_point():
    """A point fixed in space drifts west in longitude at the Earth's rate (AS-206RAM OMEGA)."""
    frame = PadFrame()
    r_sf = np.array([[0.0, 6.6e6, 0.0]])
    lon0 = frame.to_geodetic(0.0, r_sf)[1][0]
    lon1 = frame.to_geodetic(3600.0, r_sf)[1][0]
    assert math.isclose((lon0 - lon1) % 360, math.degrees(frame.earth_rate_rad_s * 3600.0), rel_tol=1e-9)


def test_ecef_poles_and_equator():
    lat, lon, h = ecef_to_geodetic(np.array([[FISCHER_A_M + 100.0, 0, 0], [0, 0, 6356784.283 + 50.0]]))
    assert abs(lat[0]) < micro_deg and abs(lon[0]) < micro_deg and abs(h[0] - 100.0) < millimetre_m
    assert abs(lat[1] - 90.0) < micro_deg and abs(h[1] - 50.0) < 1.0  # b of Fischer 1960 to the metre


def test_visibility_circle_is_at_the_mask():
    """Points of the circle see the station at the mask elevation (to 0.3 deg: a sphere for the size)."""
    st_ = Station("TST", "test", 30.0, -60.0, 0.0, "test", "")
    lat, lon = visibility_circle(st_, 180e3, mask_deg=5.0, points=24)
    frame = PadFrame()
    r_sf = np.stack([frame.to_space_fixed(np.zeros(1), geodetic_to_ecef(a, b, 180e3)[0])[0]
                     for a, b in zip(lat, lon)])
    el = frame.elevation_deg(st_, np.zeros(len(lat)), r_sf)
    assert np.all(np.abs(el - 5.0) < 0.3)


def test_stations_load_and_bad_rows_are_reported(tmp_path):
    stations = load_stations()
    assert {"MIL", "BDA", "CRO"} <= {s.code for s in stations}
    bad = tmp_path / "s.csv"
    bad.write_text("code,name,lat_deg,lon_deg,height_m,kind,note\nXX,a,95,0,0,x,\nXX,b,notanumber,0,0,x,\n")
    with pytest.raises(ScenarioError, match="coordinates out of range.*data row 2"):
        load_stations(bad)


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-90.0, 90.0), lon=st.floats(-180.0, 180.0), h=st.floats(-500.0, 4.0e8),
       shrink=st.floats(0.0, 0.999))
def test_plausible_position_is_above_the_surface(lat, lon, h, shrink):
    """Every point from 500 m below the Fischer ellipsoid up to the Moon's distance is a position; the
    same direction scaled under MIN_POSITION_RADIUS_M (below the polar radius a(1 - f)) is not."""
    assert FISCHER_A_M * (1 - FISCHER_F) - 500.0 > MIN_POSITION_RADIUS_M
    r = geodetic_to_ecef(lat, lon, h)[0]
    low = r / np.linalg.norm(r) * MIN_POSITION_RADIUS_M * shrink
    assert plausible_position(np.array([r, low])).tolist() == [True, False]


def test_plausible_position_refuses_non_finite_rows():
    r = np.array([[7e6, 0, 0], [np.inf, 0, 0], [7e6, np.nan, 0], [-7e6, 0, 0]])
    assert plausible_position(r).tolist() == [True, False, False, True]
    assert plausible_position(np.empty((0, 3))).shape == (0,)
