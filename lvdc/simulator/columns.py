"""The columns of a run's truth table (``truth.parquet``) and the units of every flight-program word.

One row per minor loop: ``t_grr_s``, the truth columns (:data:`TRUTH_UNITS`), then the flight
program's words by their telemetry-dictionary mnemonics (:data:`FP_UNITS`; the event words of
:data:`EVENT_UNITS` are telemetry requests only, not columns). :data:`COL` maps a column's name to
its index.
"""

from __future__ import annotations

__all__ = ["FP_UNITS", "EVENT_UNITS", "TRUTH_UNITS", "TRUTH_STORED", "COLUMNS", "COL", "ANGLE_WORDS"]

# Flight-program columns (telemetry-dictionary mnemonics) and their units.
FP_UNITS: dict[str, str] = {
    "TASEC": "s", "TB": "s", "TBN": "1",
    "CHIX": "pirad", "CHIY": "pirad", "CHIZ": "pirad",
    "MLCHIX": "pirad", "MLCHIY": "pirad", "MLCHIZ": "pirad",
    "DCHIX": "pirad", "DCHIY": "pirad", "DCHIZ": "pirad",
    "THETX": "pirad", "THETY": "pirad", "THETZ": "pirad",
    "FINEX": "pirad", "FINEY": "pirad", "FINEZ": "pirad",
    "ERRP": "pirad", "ERRY": "pirad", "ERRR": "pirad",
    "APSP": "pirad", "APSY": "pirad", "APSR": "pirad",
    "LAD1": "pirad", "LAD2": "pirad", "LAD3": "pirad", "LAD4": "pirad", "LAD5": "pirad",
    "ACCX": "pulse_0.05m/s", "ACCY": "pulse_0.05m/s", "ACCZ": "pulse_0.05m/s", "ACCT": "s",
    "XS": "m", "YS": "m", "ZS": "m", "XDS": "m/s", "YDS": "m/s", "ZDS": "m/s", "V": "m/s",
    "1/R": "1/m", "GX": "m/s^2", "GY": "m/s^2", "GZ": "m/s^2",
    "XDM": "m/s", "YDM": "m/s", "ZDM": "m/s", "XDDM": "m/s^2", "YDDM": "m/s^2", "ZDDM": "m/s^2",
    "F/M": "m/s^2", "(M/F)I": "s^2/m", "(M/F)S": "s^2/m", "IGX": "m/s", "IGY": "m/s", "IGZ": "m/s",
    "ALT": "m",
    "T1I": "s", "T2I": "s", "TT": "s", "TAU1": "s", "TAU2": "s", "PSI(T)": "pirad",
    "XV": "m", "YV": "m", "XDV": "m/s", "YDV": "m/s", "ZDV": "m/s",
    "DXDV": "m/s", "DYDV": "m/s", "DZDV": "m/s", "CHITY": "pirad", "CHITZ": "pirad",
    "CHIYP": "pirad", "CHIZP": "pirad", "N1": "pirad", "N2": "pirad/s", "N3": "pirad",
    "N4": "pirad/s", "SMCY": "pirad", "SMCZ": "pirad", "X4": "m", "Y4": "m", "Z4": "m",
    "TCO": "s", "DRAGX": "m/s^2", "DRAGY": "m/s^2", "DRAGZ": "m/s^2",
}
ANGLE_WORDS = {k for k, u in FP_UNITS.items() if u.startswith("pirad")}
_FP_COLUMNS = list(FP_UNITS)
# Event words (telemetry requests only, not truth-table columns): time word and identity word of
# each event pair, and the error monitor register (docs/sequencing.md section 4)
EVENT_UNITS: dict[str, str] = {
    "T(I)": "s", "INTT": "s", "INTW": "1", "DINT": "s", "DINW": "1", "DOUTT": "s", "DOUTW": "1",
    "SST": "s", "SSW": "1", "GCVT": "s", "GCVW": "1", "EMR": "1",
}
FP_UNITS.update(EVENT_UNITS)

TRUTH_UNITS: dict[str, str] = {
    "truth_x_eci_m": "m", "truth_y_eci_m": "m", "truth_z_eci_m": "m",
    "truth_vx_eci_m_s": "m/s", "truth_vy_eci_m_s": "m/s", "truth_vz_eci_m_s": "m/s",
    "truth_mass_kg": "kg", "truth_thrust_vac_n": "N",
    "truth_pitch_rad": "rad", "truth_yaw_rad": "rad", "truth_roll_rad": "rad",
    "truth_sensed_dvx_m_s": "m/s", "truth_sensed_dvy_m_s": "m/s", "truth_sensed_dvz_m_s": "m/s",
    "truth_altitude_m": "m", "truth_radius_m": "m", "truth_velocity_m_s": "m/s",
    "truth_flight_path_angle_deg": "deg",
}
TRUTH_STORED = list(TRUTH_UNITS)[:14]
COLUMNS = ["t_grr_s"] + list(TRUTH_UNITS) + _FP_COLUMNS
COL = {name: i for i, name in enumerate(COLUMNS)}
