"""The geometry both ends share: the Earth, the SA-203 space-fixed system, the MSFN stations.

The simulator places stations and finds passes with it; the decoders, the archive's MCAP (a ground
track for Foxglove) and the report (a map) turn decoded navigation into latitude and longitude with
it. Nothing here imports numba, pandas or pyarrow.

Frame (MDD section III.B): origin the Earth's centre, +Y the launch-site geodetic vertical at
guidance reference release, +X down range along the firing azimuth, +Z completing the set; inertial
from GRR on. A point fixed on the rotating Earth (Fischer 1960 ellipsoid) is carried into that
system by the Earth's rotation since GRR about the polar axis.

Stations are data (``lvdc/telemetry/data/msfn_1966.csv``).

>>> frame = PadFrame()
>>> lat, lon, h = frame.to_geodetic(0.0, frame.to_space_fixed(0.0, geodetic_to_ecef(frame.lat_deg, frame.lon_deg, 100.0)[0]))
>>> round(float(lat[0]), 6), round(float(lon[0]), 6), round(float(h[0]), 3)
(28.531424, -80.565077, 100.0)
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from lvdc.errors import ScenarioError

__all__ = ["FISCHER_A_M", "FISCHER_F", "EARTH_RATE_RAD_S", "LC37B_LAT_DEG", "LC37B_LON_DEG",
           "Station", "PadFrame", "load_stations", "geodetic_to_ecef", "ecef_to_geodetic",
           "visibility_circle", "MIN_POSITION_RADIUS_M", "plausible_position"]

# Fischer 1960 ellipsoid (issue 3; sa203-flight-facts.md section 4 [S]).
FISCHER_A_M = 6378166.0  # a, equatorial radius
FISCHER_F = 1.0 / 298.3  # f, flattening
EARTH_RATE_RAD_S = 0.72921141e-4  # AS-206RAM OMEGA (facts section 4 [S])

# A decoded position nearer the centre than this is below every point of the Earth's surface (the
# Fischer polar radius is a(1 - f) = 6,356,784 m; the deepest land is 0.4 km below the geoid): it is
# damaged navigation, not a place. One rule for the report's map and the MCAP's ground track.
MIN_POSITION_RADIUS_M = 6.0e6

LC37B_LAT_DEG = 28.531424  # MDD III.B(1), geodetic
LC37B_LON_DEG = -80.5650772  # NASSP's LC-37B (sa203-flight-facts.md section 2) [N]


@dataclass(frozen=True, slots=True)
class Station:
    code: str
    name: str
    lat_deg: float
    lon_deg: float
    height_m: float
    kind: str
    note: str


def load_stations(path: str | Path | None = None) -> list[Station]:
    """Load a station table (the packaged 1966 MSFN one by default); every problem is reported."""
    if path is None:
        text = resources.files("lvdc.telemetry").joinpath("data/msfn_1966.csv").read_text(encoding="utf-8")
        source = "lvdc/telemetry/data/msfn_1966.csv"
    else:
        source = str(path)
        text = Path(path).read_text(encoding="utf-8")
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    out, problems = [], []
    seen = set()
    for lineno, r in enumerate(csv.DictReader(rows), start=2):
        try:
            st = Station(code=r["code"].strip(), name=r["name"].strip(), lat_deg=float(r["lat_deg"]),
                         lon_deg=float(r["lon_deg"]), height_m=float(r["height_m"]), kind=r["kind"].strip(),
                         note=(r.get("note") or "").strip())
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            problems.append(f"{source}: data row {lineno - 1}: {exc}")
            continue
        if not 1 <= len(st.code) <= 4 or st.code in seen:
            problems.append(f"{source}: data row {lineno - 1}: station code {st.code!r} empty, too long or repeated")
        if not -90 <= st.lat_deg <= 90 or not -180 <= st.lon_deg <= 180:
            problems.append(f"{source}: data row {lineno - 1}: {st.code} coordinates out of range")
        seen.add(st.code)
        out.append(st)
    if problems:
        raise ScenarioError("; ".join(problems))
    return out


def geodetic_to_ecef(lat_deg, lon_deg, height_m, a: float = FISCHER_A_M, f: float = FISCHER_F):
    """Earth-fixed Cartesian position (m) and the geodetic up, north and east unit vectors."""
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    e2 = f * (2.0 - f)
    n = a / np.sqrt(1.0 - e2 * np.sin(phi) ** 2)
    r = np.array([(n + height_m) * np.cos(phi) * np.cos(lam), (n + height_m) * np.cos(phi) * np.sin(lam),
                  (n * (1.0 - e2) + height_m) * np.sin(phi)])
    up = np.array([np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)])
    north = np.array([-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)])
    east = np.array([-np.sin(lam), np.cos(lam), 0.0])
    return r, up, north, east


def ecef_to_geodetic(r_ecef_m: np.ndarray, a: float = FISCHER_A_M, f: float = FISCHER_F):
    """Earth-fixed positions (n, 3) in m to geodetic latitude, longitude (deg) and height (m).

    Bowring's iteration (three rounds reach well under a millimetre for orbital heights).
    """
    r = np.atleast_2d(np.asarray(r_ecef_m, float))
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    e2 = f * (2.0 - f)
    p = np.hypot(x, y)
    lam = np.arctan2(y, x)
    phi = np.arctan2(z, p * (1.0 - e2))
    for _ in range(4):
        n = a / np.sqrt(1.0 - e2 * np.sin(phi) ** 2)
        h = np.where(np.abs(np.cos(phi)) > 1e-12, p / np.maximum(np.cos(phi), 1e-300) - n,
                     np.abs(z) - n * (1.0 - e2))
        phi = np.arctan2(z, p * (1.0 - e2 * n / (n + h)))
    n = a / np.sqrt(1.0 - e2 * np.sin(phi) ** 2)
    h = np.where(np.abs(np.cos(phi)) > 1e-12, p / np.maximum(np.cos(phi), 1e-300) - n,
                 np.abs(z) - n * (1.0 - e2))
    return np.degrees(phi), np.degrees(lam), h


@dataclass(frozen=True, slots=True)
class PadFrame:
    """The space-fixed system of MDD III.B, tied to the Earth at GRR."""

    lat_deg: float = LC37B_LAT_DEG
    lon_deg: float = LC37B_LON_DEG
    azimuth_deg: float = 72.0
    earth_rate_rad_s: float = EARTH_RATE_RAD_S

    def axes(self) -> np.ndarray:
        """Rows: the X, Y, Z axes of the space-fixed system in Earth-fixed coordinates at GRR."""
        _, up, north, east = geodetic_to_ecef(self.lat_deg, self.lon_deg, 0.0)
        az = math.radians(self.azimuth_deg)
        x = math.cos(az) * north + math.sin(az) * east
        return np.vstack([x, up, np.cross(x, up)])

    def to_space_fixed(self, t_grr_s, v_ecef: np.ndarray) -> np.ndarray:
        """An Earth-fixed vector (3,) at mission times t (n,) in space-fixed coordinates (n, 3)."""
        th = self.earth_rate_rad_s * np.asarray(t_grr_s, float)
        c, s = np.cos(th), np.sin(th)
        rot = np.stack([c * v_ecef[0] - s * v_ecef[1], s * v_ecef[0] + c * v_ecef[1],
                        np.full(th.shape, v_ecef[2])], axis=-1)
        return rot @ self.axes().T

    def to_ecef(self, t_grr_s, r_sf_m: np.ndarray) -> np.ndarray:
        """Space-fixed positions (n, 3) at mission times t (n,) in Earth-fixed coordinates (n, 3)."""
        w = np.atleast_2d(np.asarray(r_sf_m, float)) @ self.axes()  # the Earth-fixed frame of GRR
        th = np.broadcast_to(self.earth_rate_rad_s * np.asarray(t_grr_s, float), w.shape[:1])
        c, s = np.cos(th), np.sin(th)
        return np.stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1], w[:, 2]], axis=-1)

    def to_geodetic(self, t_grr_s, r_sf_m: np.ndarray):
        """Space-fixed positions (n, 3) at mission times t: latitude, longitude (deg), height (m)."""
        return ecef_to_geodetic(self.to_ecef(t_grr_s, r_sf_m))

    def elevation_deg(self, station: Station, t_grr_s: np.ndarray, r_sf_m: np.ndarray) -> np.ndarray:
        """Elevation (deg) of the vehicle at space-fixed positions r (n, 3) seen from a station."""
        r_st, up, _, _ = geodetic_to_ecef(station.lat_deg, station.lon_deg, station.height_m)
        pos = self.to_space_fixed(t_grr_s, r_st)
        upv = self.to_space_fixed(t_grr_s, up)
        los = np.asarray(r_sf_m, float) - pos
        return np.degrees(np.arcsin(np.clip(np.einsum("ij,ij->i", los, upv) / np.linalg.norm(los, axis=1), -1, 1)))


def visibility_circle(station: Station, altitude_m: float, mask_deg: float = 5.0, points: int = 121,
                      a: float = FISCHER_A_M):
    """Latitude and longitude (deg, arrays of ``points``) of the circle on the ground under which a
    vehicle at ``altitude_m`` is at the elevation mask seen from ``station`` (a spherical Earth of
    radius ``a`` for the circle's size, accurate to a few km at orbital heights)."""
    eps = math.radians(mask_deg)
    # Earth-central angle from the station to the sub-vehicle point at elevation eps.
    lam = math.acos(a / (a + altitude_m) * math.cos(eps)) - eps
    phi1, l1 = math.radians(station.lat_deg), math.radians(station.lon_deg)
    az = np.linspace(0.0, 2.0 * math.pi, points)
    phi2 = np.arcsin(math.sin(phi1) * math.cos(lam) + math.cos(phi1) * math.sin(lam) * np.cos(az))
    l2 = l1 + np.arctan2(np.sin(az) * math.sin(lam) * math.cos(phi1), math.cos(lam) - math.sin(phi1) * np.sin(phi2))
    return np.degrees(phi2), (np.degrees(l2) + 180.0) % 360.0 - 180.0


def plausible_position(r_m: np.ndarray) -> np.ndarray:
    """Which rows of ``r_m`` (N x 3, metres, any Earth-centred frame) can be a vehicle's position:
    every component finite and the distance from the centre at least :data:`MIN_POSITION_RADIUS_M`.

    >>> plausible_position(np.array([[6.5e6, 0, 0], [0, 0, 0], [np.nan, 0, 7e6], [3.5e6, 3.5e6, 3.5e6]])).tolist()
    [True, False, False, True]
    """
    r = np.asarray(r_m, dtype=float).reshape(-1, 3)
    ok = np.isfinite(r).all(axis=1)
    ok[ok] = np.einsum("ij,ij->i", r[ok], r[ok]) >= MIN_POSITION_RADIUS_M ** 2
    return ok
