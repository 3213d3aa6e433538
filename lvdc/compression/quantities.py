"""The quantities SA-203 compresses (mission document, section III.M), with scales and ID codes.

"some type of data compression will be applied to the components of inertial velocity, gimbal
angles, guidance commands, components of space-fixed velocity, displacement and gravitational
accelerations, attitude error signals, and the pitch, yaw and roll signals to the auxiliary
propulsion system" (``seeds/000_a1b0d42b7847570a.txt``, III.M).

Identification codes and binary scales are those of the AS-206RAM telemetry list
(``reference/as206ram-telemetry-ids.csv``) where that list has the quantity. The attitude-error and
APS words are not in it: their codes here (mode 7, ``7000``-``7024``) are *provisional*, chosen
from a mode the AS-206RAM list does not use, until the telemetry dictionary assigns real ones.
When the dictionary lands, this table should be derived from it (one definition, STYLE.md).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CompressibleQuantity", "COMPRESSIBLE", "BY_MNEMONIC"]


@dataclass(frozen=True, slots=True, kw_only=True)
class CompressibleQuantity:
    """One section III.M quantity.

    Attributes
    ----------
    mnemonic : str
        Dictionary mnemonic, also the truth.parquet column name.
    group : str
        The III.M group it belongs to.
    unit : str
        Dictionary unit of the truth column.
    binary_scale : int
        n of "Bn": one LSB is ``2**(n - 25)`` units.
    id_code : int
        12-bit identification code (mode << 9 | channel), written as 4 octal digits.
    provisional_id : bool
        True when the code is ours, not from the AS-206RAM list.
    """

    mnemonic: str
    group: str
    unit: str
    binary_scale: int
    id_code: int
    provisional_id: bool = False

    @property
    def lsb(self) -> float:
        """Value of one LSB in the quantity's unit."""
        return 2.0 ** (self.binary_scale - 25)

    @property
    def id_octal(self) -> str:
        """The identification code as 4 octal digits (``0044`` = XS)."""
        return f"{self.id_code:04o}"


def _q(m, g, u, n, code, prov=False):
    return CompressibleQuantity(mnemonic=m, group=g, unit=u, binary_scale=n, id_code=code, provisional_id=prov)


#: In the order of section III.M.
COMPRESSIBLE: tuple[CompressibleQuantity, ...] = (
    _q("XDM", "inertial velocity", "m/s", 14, 0o1024),
    _q("YDM", "inertial velocity", "m/s", 14, 0o1030),
    _q("ZDM", "inertial velocity", "m/s", 14, 0o1020),
    _q("THETX", "gimbal angles", "pirad", 0, 0o0021),
    _q("THETY", "gimbal angles", "pirad", 0, 0o0025),
    _q("THETZ", "gimbal angles", "pirad", 0, 0o0015),
    _q("CHIX", "guidance commands", "pirad", 0, 0o0005),
    _q("CHIY", "guidance commands", "pirad", 0, 0o0011),
    _q("CHIZ", "guidance commands", "pirad", 0, 0o0001),
    _q("XDS", "space-fixed velocity", "m/s", 14, 0o0114),
    _q("YDS", "space-fixed velocity", "m/s", 14, 0o0120),
    _q("ZDS", "space-fixed velocity", "m/s", 14, 0o0110),
    _q("XS", "displacement", "m", 23, 0o0044),
    _q("YS", "displacement", "m", 23, 0o0050),
    _q("ZS", "displacement", "m", 23, 0o0034),
    _q("GX", "gravitational acceleration", "m/s^2", 4, 0o0064),
    _q("GY", "gravitational acceleration", "m/s^2", 4, 0o0070),
    _q("GZ", "gravitational acceleration", "m/s^2", 4, 0o0060),
    _q("ERRP", "attitude error signals", "pirad", 0, 0o7000, True),
    _q("ERRY", "attitude error signals", "pirad", 0, 0o7004, True),
    _q("ERRR", "attitude error signals", "pirad", 0, 0o7010, True),
    _q("APSP", "auxiliary propulsion system signals", "pirad", 0, 0o7014, True),
    _q("APSY", "auxiliary propulsion system signals", "pirad", 0, 0o7020, True),
    _q("APSR", "auxiliary propulsion system signals", "pirad", 0, 0o7024, True),
)

BY_MNEMONIC: dict[str, CompressibleQuantity] = {q.mnemonic: q for q in COMPRESSIBLE}
