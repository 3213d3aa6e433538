"""FORTRAN numbers as a card reader reads them and as the MSC card format punches them.

Reading accepts F and E notation and the MSC card format's exponent without a letter
(``7.79214140+003``); writing gives the shortest text that reads back as exactly the value, in
the MSC style (appendix, rule 2, seed 003) or the ``0.XXXXE+XX`` of table II's example cards.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal

from lvdc.errors import CardDeckError
from lvdc.rtcc.formats import _FIELD_WIDTH

__all__ = ["parse_fortran_number", "format_number"]

_NUMBER = re.compile(
    r"^(?P<sign>[+-]?)(?P<int>\d*)(?P<point>\.(?P<frac>\d*))?"
    r"(?:[EeDd](?P<exp1>[+-]?\d+)|(?P<exp2>[+-]\d+))?$"
)
_INT = re.compile(r"^[+-]?\d+$")


def _parse(text: str) -> tuple[float, bool] | None:
    """(value, has_decimal_point), or None when ``text`` is not a FORTRAN number."""
    m = _NUMBER.match(text)
    if m is None or not (m["int"] or m["frac"]):
        return None
    exp = m["exp1"] or m["exp2"] or "0"
    value = float(f"{m['sign']}{m['int'] or '0'}.{m['frac'] or '0'}e{int(exp)}")
    return value, m["point"] is not None


def parse_fortran_number(text: str) -> float:
    """Read a number in FORTRAN F or E notation, as a card reader would.

    Accepts ``123.45``, ``.5``, ``0.108E+03``, ``1.0D-3`` and the exponent-without-letter form of
    the MSC card format (``7.79214140+003``). Surrounding blanks are ignored; embedded blanks are
    not (FORTRAN would read them as zeros, which is never what a deck means).

    >>> parse_fortran_number("  0.10300832E+01"), parse_fortran_number("7.79214140+003")
    (1.0300832, 7792.1414)
    """
    parsed = _parse(text.strip())
    if parsed is None:
        raise ValueError(f"not a FORTRAN number: {text!r}")
    return parsed[0]


def _digits(value: float) -> tuple[str, str, int]:
    """(sign, significant digits, decimal exponent of the first digit), shortest round trip."""
    value = float(value)  # numpy scalars too (their repr is not the number's digits)
    if not math.isfinite(value):
        raise CardDeckError(f"cannot punch {value!r} on a card")
    sign = "-" if math.copysign(1.0, value) < 0 else ""
    if value == 0:
        return sign, "0", 0
    t = Decimal(repr(abs(value))).normalize().as_tuple()
    digits = "".join(map(str, t.digits))
    return sign, digits, len(digits) + int(t.exponent) - 1


def format_number(value: float, style: str = "msc") -> str:
    """The shortest card text that reads back as exactly ``value`` (no padding).

    ``style="msc"`` writes the MSC card format's ``X.XXXXXXXX`` or ``X.XXXXXXXX±XXX`` (appendix,
    rule 2); ``"fortran_e"`` writes ``0.XXXXXXXE+XX`` like the example cards of table II.
    Raises :class:`CardDeckError` when the value needs more digits than 17 columns hold.

    >>> format_number(7792.1414), format_number(1.0300832, "fortran_e"), format_number(0.0)
    ('7.79214140+003', '0.10300832E+01', '0.00000000')
    """
    sign, digits, exp = _digits(value)
    if style == "msc":
        mantissa = digits[0] + "." + digits[1:].ljust(8, "0")
        text = sign + mantissa + ("" if exp == 0 or digits == "0" else f"{exp:+04d}")
    elif style == "fortran_e":
        text = sign + "0." + digits + ("E+00" if digits == "0" else f"E{exp + 1:+03d}")
    else:
        raise CardDeckError(f"unknown number style {style!r}")
    if len(text) > _FIELD_WIDTH - 1:
        raise CardDeckError(
            f"{value!r} needs {len(digits)} significant digits: {text!r} is {len(text)} columns, "
            f"a field holds {_FIELD_WIDTH - 1} and a separating blank"
        )
    return text
