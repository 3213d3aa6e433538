"""The quantities SA-203 compresses (mission document, section III.M), read from the telemetry dictionary.

"some type of data compression will be applied to the components of inertial velocity, gimbal
angles, guidance commands, components of space-fixed velocity, displacement and gravitational
accelerations, attitude error signals, and the pitch, yaw and roll signals to the auxiliary
propulsion system" (``seeds/000_a1b0d42b7847570a.txt``, III.M).

One definition (STYLE.md): the dictionary entries that carry a default codec and aperture (its
``codec`` and ``aperture_lsb`` columns) are the section III.M quantities (``tests/test_dictionary.py``
checks that against the document's list), so this module keeps no list of its own. They come in the
dictionary's order (by identification code). Their codes and binary scales are AS-206RAM's where
that list has the quantity, and the dictionary's SA-203 additions (mode 3) for the attitude-error
and APS words.
"""

from __future__ import annotations

from dataclasses import dataclass

from lvdc.telemetry.dictionary import Measurement, default_dictionary

__all__ = ["CompressibleQuantity", "COMPRESSIBLE", "BY_MNEMONIC"]


@dataclass(frozen=True, slots=True, kw_only=True)
class CompressibleQuantity:
    """One section III.M quantity.

    Attributes
    ----------
    mnemonic : str
        Dictionary mnemonic, also the truth.parquet column name.
    group : str
        The dictionary group it belongs to (guidance, gimbal, navigation, attitude).
    unit : str
        Dictionary unit of the truth column.
    binary_scale : int
        n of "Bn": one LSB is ``2**(n - 25)`` units.
    id_code : int
        12-bit identification code (mode << 9 | channel), written as 4 octal digits.
    codec : str
        The dictionary's default codec (zop, zoi, fop or foi).
    aperture_lsb : int
        The dictionary's default aperture half-width, LSB.
    provisional_id : bool
        True when the code is an SA-203 addition of our dictionary, not from the AS-206RAM list.
    """

    mnemonic: str
    group: str
    unit: str
    binary_scale: int
    id_code: int
    codec: str
    aperture_lsb: int
    provisional_id: bool = False

    @property
    def lsb(self) -> float:
        """Value of one LSB in the quantity's unit."""
        return 2.0 ** (self.binary_scale - 25)

    @property
    def id_octal(self) -> str:
        """The identification code as 4 octal digits (``0044`` = XS)."""
        return f"{self.id_code:04o}"

    @classmethod
    def from_measurement(cls, m: Measurement) -> CompressibleQuantity:
        """The quantity a compressible dictionary entry describes."""
        return cls(mnemonic=m.name, group=m.group, unit=m.unit, binary_scale=m.binary_scale, id_code=m.id_code,
                   codec=m.codec, aperture_lsb=m.aperture_lsb, provisional_id=m.source == "SA-203")


#: In the dictionary's order.
COMPRESSIBLE: tuple[CompressibleQuantity, ...] = tuple(
    CompressibleQuantity.from_measurement(m) for m in default_dictionary() if m.compressible
)

BY_MNEMONIC: dict[str, CompressibleQuantity] = {q.mnemonic: q for q in COMPRESSIBLE}
