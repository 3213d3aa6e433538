"""The quantities SA-203 compresses (mission document, section III.M), with scales and ID codes.

"some type of data compression will be applied to the components of inertial velocity, gimbal
angles, guidance commands, components of space-fixed velocity, displacement and gravitational
accelerations, attitude error signals, and the pitch, yaw and roll signals to the auxiliary
propulsion system" (``seeds/000_a1b0d42b7847570a.txt``, III.M).

Derived from the telemetry dictionary (one definition, STYLE.md): the entries that carry a default
codec are exactly the section III.M quantities (``tests/test_dictionary.py`` checks it). Their
identification codes and binary scales are AS-206RAM's where that list has the quantity, and the
dictionary's SA-203 additions (mode 3) for the attitude-error and APS words.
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
        True when the code is an SA-203 addition of our dictionary, not from the AS-206RAM list.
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


# section III.M groups, in the document's order
_GROUPS = (
    ("inertial velocity", ("XDM", "YDM", "ZDM")),
    ("gimbal angles", ("THETX", "THETY", "THETZ")),
    ("guidance commands", ("CHIX", "CHIY", "CHIZ")),
    ("space-fixed velocity", ("XDS", "YDS", "ZDS")),
    ("displacement", ("XS", "YS", "ZS")),
    ("gravitational acceleration", ("GX", "GY", "GZ")),
    ("attitude error signals", ("ERRP", "ERRY", "ERRR")),
    ("auxiliary propulsion system signals", ("APSP", "APSY", "APSR")),
)


def _from_dictionary() -> tuple[CompressibleQuantity, ...]:
    from lvdc.telemetry.dictionary import default_dictionary

    d = default_dictionary()
    return tuple(
        CompressibleQuantity(mnemonic=name, group=group, unit=d[name].unit, binary_scale=d[name].binary_scale,
                             id_code=d[name].id_code, provisional_id=d[name].source == "SA-203")
        for group, names in _GROUPS for name in names
    )


#: In the order of section III.M.
COMPRESSIBLE: tuple[CompressibleQuantity, ...] = _from_dictionary()

BY_MNEMONIC: dict[str, CompressibleQuantity] = {q.mnemonic: q for q in COMPRESSIBLE}
