"""MSFN ground stations and their view of the vehicle.

Stations are data (``lvdc/simulator/data/msfn_1966.csv``). Geometry: the vehicle's position is in
the SA-203 space-fixed system of MDD section III.B (origin the Earth's centre, +Y the launch-site
geodetic vertical at guidance reference release, +X down range along the firing azimuth, +Z
completing the set), which is inertial from GRR on. A station fixed on the rotating Earth (Fischer
ellipsoid) is carried into that system by the Earth's rotation since GRR about the polar axis.
The elevation is the angle of the line of sight above the station's geodetic horizon.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from lvdc.errors import ScenarioError
from lvdc.simulator.earth import EARTH_RATE_RAD_S, FISCHER_A_M, FISCHER_F  # Fischer 1960, AS-206RAM OMEGA

__all__ = ["Station", "Pass", "PadFrame", "load_stations", "geodetic_to_ecef", "find_passes"]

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


@dataclass(frozen=True, slots=True)
class Pass:
    """One station pass: acquisition and loss of signal, in mission time (s from GRR)."""

    station: str
    aos_s: float
    los_s: float
    max_elevation_deg: float

    @property
    def duration_s(self) -> float:
        return self.los_s - self.aos_s


def load_stations(path: str | Path | None = None) -> list[Station]:
    """Load a station table (the packaged 1966 MSFN one by default); every problem is reported."""
    if path is None:
        text = resources.files("lvdc.simulator").joinpath("data/msfn_1966.csv").read_text(encoding="utf-8")
        source = "lvdc/simulator/data/msfn_1966.csv"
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
        except (KeyError, TypeError, ValueError) as exc:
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

    def to_space_fixed(self, t_grr_s: np.ndarray, v_ecef: np.ndarray) -> np.ndarray:
        """An Earth-fixed vector (3,) at mission times t (n,) in space-fixed coordinates (n, 3)."""
        th = self.earth_rate_rad_s * np.asarray(t_grr_s, float)
        c, s = np.cos(th), np.sin(th)
        rot = np.stack([c * v_ecef[0] - s * v_ecef[1], s * v_ecef[0] + c * v_ecef[1],
                        np.full(th.shape, v_ecef[2])], axis=-1)
        return rot @ self.axes().T

    def elevation_deg(self, station: Station, t_grr_s: np.ndarray, r_sf_m: np.ndarray) -> np.ndarray:
        """Elevation (deg) of the vehicle at space-fixed positions r (n, 3) seen from a station."""
        r_st, up, _, _ = geodetic_to_ecef(station.lat_deg, station.lon_deg, station.height_m)
        pos = self.to_space_fixed(t_grr_s, r_st)
        upv = self.to_space_fixed(t_grr_s, up)
        los = np.asarray(r_sf_m, float) - pos
        return np.degrees(np.arcsin(np.clip(np.einsum("ij,ij->i", los, upv) / np.linalg.norm(los, axis=1), -1, 1)))


def _crossing(t: np.ndarray, el: np.ndarray, i: int) -> float:
    """Time where the elevation above the mask (el) crosses zero between samples i-1 and i."""
    y0, y1 = el[i - 1], el[i]
    return float(t[i - 1] + (t[i] - t[i - 1]) * (-y0) / (y1 - y0))


def find_passes(frame: PadFrame, stations: list[Station], t_grr_s: np.ndarray, r_sf_m: np.ndarray,
                mask_deg: float = 5.0) -> list[Pass]:
    """Station passes (elevation >= mask), AOS/LOS interpolated linearly between samples."""
    t = np.asarray(t_grr_s, float)
    out: list[Pass] = []
    for st in stations:
        el = frame.elevation_deg(st, t, r_sf_m) - mask_deg
        above = el >= 0
        if not above.any():
            continue
        edges = np.flatnonzero(np.diff(above.astype(np.int8)))
        starts = [0] if above[0] else []
        ends: list[int] = []
        for e in edges.tolist():
            (starts if above[e + 1] else ends).append(e + 1)
        if above[-1]:
            ends.append(len(t))
        for a, b in zip(starts, ends):
            aos = float(t[0]) if a == 0 else _crossing(t, el, a)
            los = float(t[-1]) if b == len(t) else _crossing(t, el, b)
            out.append(Pass(st.code, aos, los, float(el[a:b].max() + mask_deg)))
    out.sort(key=lambda p: (p.aos_s, p.station))
    return out
