"""RTCC preflight data: 80-column card decks and the MSFC PRESET tape, in and out.

The formats come from *RTCC Requirements for Apollo 8: Preflight Information* (MSC IN 68-FM-271,
seed ``003_ab75a3421c7c3090.txt``); ``docs/cards.md`` describes them as implemented and
``docs/corrections.md`` says how the OCR's shuffled tables were read.

Deck kinds (``DECK_FORMATS``):

``tli_mcc``
    Table II, the TLI and MCC tape cards: six cards per data set (launch day, azimuth,
    opportunity), identification ``YYDDDOAAAWN`` (year, day of year, opportunity, launch
    azimuth, injection window, card number).
``pfp``
    Table A-II, the powered-flight processor cards delivered to IBM (620 cards for a 10-day
    window) under the "MSC card format" rules; identification ``YYDDDONNN``.
``preset_tape``
    Table A-I, the 346 positions of the MSFC PRESET tape, four positions to a card (our
    card-image rendering of the tape; identification ``YYDDDTNNN``).
``pfp_constants``
    Table X, the powered-flight processor IGM constants, four to a card in the table's order
    (our layout; identification ``YYDDDKNNN``).
``sa203_preset``
    The SA-203 IGM, navigation and vehicle presets the simulator uses (our layout, MSC card
    rules; identification ``YYDDDSNNN``).

Every card is four 17-column numeric fields (columns 1-17, 18-34, 35-51, 52-68) and a
12-column identification (69-80). The meaning of each field is declared once, as data, in
``data/rtcc_cards.csv`` and ``data/rtcc_preset_tape.csv``; the same declaration decodes and
encodes. Decoding keeps each field's exact 17-column text beside its value, so
``encode_deck(decode_deck(deck)) == deck`` byte for byte for any deck of 80-column cards.

Problems inside a deck are issue rows (deck, card, first_column, last_column, kind, message);
:class:`~lvdc.errors.CardDeckError` is raised only when the input is not a card deck at all.

>>> card = "".join(f.rjust(17) for f in ("0.7253621E+02", "0.10300832E+01", "0.45056623E+02",
...                                       "0.938E+02")) + "693411108P5 "
>>> r = decode_deck(card, kind="tli_mcc", fragment=True)
>>> r.table.loc[r.table.card_number == 5, ["name", "value", "unit"]].to_records(index=False).tolist()
[('dpsi_tei_deg', 72.53621, 'deg'), ('dv_tei_km_s', 1.0300832, 'km/s'), ('t_te_hr', 45.056623, 'hr'), ('i_fr_deg', 93.8, 'deg')]
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from lvdc.errors import CardDeckError

__all__ = [
    "CARD_WIDTH_COLUMNS",
    "FIELD_COLUMNS",
    "ID_COLUMNS",
    "ISSUE_COLUMNS",
    "ISSUE_KINDS",
    "TABLE_COLUMNS",
    "DECK_FORMATS",
    "FieldDef",
    "IdPart",
    "BlockLayout",
    "DeckFormat",
    "DeckResult",
    "parse_fortran_number",
    "format_number",
    "field_defs",
    "decode_deck",
    "encode_deck",
    "validate_deck",
    "blank_table",
    "presets_from_deck",
]

#: A card image is 80 columns (Hollerith card).
CARD_WIDTH_COLUMNS = 80
#: The four numeric fields, 1-based inclusive columns (table II and table A-II headings).
FIELD_COLUMNS: tuple[tuple[int, int], ...] = ((1, 17), (18, 34), (35, 51), (52, 68))
#: The identification field, left-justified (MSC card format rule 1).
ID_COLUMNS: tuple[int, int] = (69, 80)
_FIELD_WIDTH = 17

ISSUE_COLUMNS = ("deck", "card", "first_column", "last_column", "kind", "message")
#: Kinds of issue row, with what each means.
ISSUE_KINDS: Mapping[str, str] = {
    "width": "a card that is not 80 columns, or a value that runs across a field boundary",
    "justification": "a number not right-justified, or an identification not left-justified",
    "blank": "a parameter field left blank (MSC rule 3 asks for zero fields)",
    "not_numeric": "a field that is not a FORTRAN number (or an injection window not a letter)",
    "form": "a real written without a decimal point, or an integer written as a real",
    "identification": "an identification that is malformed or disagrees with the card's content or position",
    "consistency": "content that disagrees with the card's position or with another card",
    "missing": "cards the layout expects that the deck lacks",
    "duplicate": "a card number that appears twice",
    "order": "a card or data set out of sequence",
    "extra": "a card the layout has no place for",
    "t_d_order": "t_D values not in ascending order (MSC rule 4)",
    "range": "a value outside its documented unit or range",
}

TABLE_COLUMNS = (
    "deck", "card", "card_number", "block", "group", "opportunity_slot", "field",
    "first_column", "last_column", "position", "symbol", "name", "unit", "type", "index",
    "value", "text", "id_text", "id_year", "id_day_of_year", "id_opportunity",
    "id_launch_azimuth_deg", "id_injection_window", "id_marker", "id_card_number",
)
_ID_VALUE_COLUMNS = (
    "id_year", "id_day_of_year", "id_opportunity", "id_launch_azimuth_deg",
    "id_injection_window", "id_marker", "id_card_number",
)
_ID_TEXT_PARTS = ("id_injection_window", "id_marker")


# ---- declarations ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class FieldDef:
    """One parameter slot of a card format, as declared in the data files.

    ``type`` is ``int``, ``real``, ``text`` (one letter), ``reserved`` (blank, or any number) or
    ``unused`` (past the end of a block; blank or zero). ``minimum``/``maximum`` are in ``unit``.
    """

    deck: str
    block: str
    symbol: str
    name: str
    unit: str
    type: str
    minimum: float = -math.inf
    maximum: float = math.inf
    ascending: bool = False
    key: str = ""
    citation: str = ""
    note: str = ""
    index: int = 0
    position: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class IdPart:
    """One part of the identification field, 1-based inclusive columns."""

    name: str
    first_column: int
    last_column: int
    type: str  # "int", "letter" or "marker"
    zero_pad: bool = True

    @property
    def width(self) -> int:
        return self.last_column - self.first_column + 1


@dataclass(frozen=True, slots=True, kw_only=True)
class BlockLayout:
    """A run of cards repeated per launch day and/or opportunity (table A-II's "same format as")."""

    block: str
    cards: int
    first_card: int
    per_day: bool = False
    per_opportunity: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class DeckFormat:
    """One deck kind: its identification layout, number style and card blocks."""

    kind: str
    title: str
    citation: str
    id_parts: tuple[IdPart, ...]
    number_style: str  # "msc" (X.XXXXXXXX, X.XXXXXXXX±XXX) or "fortran_e" (0.XXXXE+XX)
    blocks: tuple[BlockLayout, ...] = ()
    marker: str = ""
    launch_days: int = 1
    opportunities: int = 1

    @property
    def id_width(self) -> int:
        return self.id_parts[-1].last_column - ID_COLUMNS[0] + 1

    @property
    def total_cards(self) -> int | None:
        if self.kind == "tli_mcc":
            return None
        return sum(_block_repeats(self, b) * b.cards for b in self.blocks)


def _block_repeats(fmt: DeckFormat, b: BlockLayout) -> int:
    return (fmt.launch_days if b.per_day else 1) * (fmt.opportunities if b.per_opportunity else 1)


_YEAR = IdPart(name="id_year", first_column=69, last_column=70, type="int")
_DAY = IdPart(name="id_day_of_year", first_column=71, last_column=73, type="int")
_OPP = IdPart(name="id_opportunity", first_column=74, last_column=74, type="int")
_MARK = IdPart(name="id_marker", first_column=74, last_column=74, type="marker")
_CARD3 = IdPart(name="id_card_number", first_column=75, last_column=77, type="int")


def _our_format(kind: str, title: str, citation: str, marker: str, block: str, n_fields: int) -> DeckFormat:
    return DeckFormat(
        kind=kind, title=title, citation=citation, id_parts=(_YEAR, _DAY, _MARK, _CARD3),
        number_style="msc", marker=marker,
        blocks=(BlockLayout(block=block, cards=-(-n_fields // 4), first_card=1),),
    )


def _load_field_rows() -> list[dict[str, str]]:
    text = resources.files("lvdc.rtcc").joinpath("data/rtcc_cards.csv").read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines()))


def _load_tape_rows() -> list[dict[str, str]]:
    text = resources.files("lvdc.rtcc").joinpath("data/rtcc_preset_tape.csv").read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines()))


def _num(s: str, default: float) -> float:
    return float(s) if s.strip() else default


def _unused(deck: str, block: str, position: int) -> FieldDef:
    return FieldDef(deck=deck, block=block, symbol="", name="unused", unit="", type="unused",
                    position=position, note="past the end of the block")


def _expand_card_rows(rows: list[dict[str, str]]) -> dict[tuple[str, str], tuple[FieldDef, ...]]:
    """Flow each block's declared fields, expanding repeated records (table A-II cards 3-5)."""
    out: dict[tuple[str, str], list[FieldDef]] = {}
    i = 0
    while i < len(rows):
        r = rows[i]
        key = (r["deck"], r["block"])
        repeat = int(r["repeat"] or 1)
        record = [r]
        while repeat > 1 and i + len(record) < len(rows):
            nxt = rows[i + len(record)]
            if (nxt["deck"], nxt["block"]) == key and int(nxt["repeat"] or 1) == repeat:
                record.append(nxt)
            else:
                break
        flow = out.setdefault(key, [])
        for k in range(1, repeat + 1):
            for rr in record:
                flow.append(FieldDef(
                    deck=rr["deck"], block=rr["block"], symbol=rr["symbol"], name=rr["name"],
                    unit=rr["unit"], type=rr["type"], minimum=_num(rr["minimum"], -math.inf),
                    maximum=_num(rr["maximum"], math.inf), ascending=rr["ascending"] == "yes",
                    key=rr["key"], citation=rr["citation"], note=rr["note"],
                    index=k if repeat > 1 else 0, position=len(flow) + 1,
                ))
        i += len(record)
    return {k: tuple(v) for k, v in out.items()}


def _expand_tape_rows(rows: list[dict[str, str]]) -> tuple[FieldDef, ...]:
    flow: list[FieldDef] = []
    for r in rows:
        first, last = int(r["first"]), int(r["last"])
        base = r["index_base"]
        for pos in range(first, last + 1):
            if base:
                index = pos - first + int(base)
            else:
                index = pos - first + 1 if last > first and r["type"] != "reserved" else 0
            flow.append(FieldDef(
                deck="preset_tape", block="tape", symbol=r["symbol"], name=r["name"], unit=r["unit"],
                type=r["type"], minimum=_num(r["minimum"], -math.inf), maximum=_num(r["maximum"], math.inf),
                ascending=r["ascending"] == "yes", citation=f"table A-I position {pos}",
                note=r["definition"], index=index, position=pos,
            ))
    return tuple(flow)


_FLOWS: dict[tuple[str, str], tuple[FieldDef, ...]] = _expand_card_rows(_load_field_rows())
_FLOWS[("preset_tape", "tape")] = _expand_tape_rows(_load_tape_rows())

DECK_FORMATS: Mapping[str, DeckFormat] = {
    "tli_mcc": DeckFormat(
        kind="tli_mcc", title="TLI and MCC tape cards", citation="table II (p. 7)",
        id_parts=(_YEAR, _DAY, _OPP,
                  IdPart(name="id_launch_azimuth_deg", first_column=75, last_column=77, type="int"),
                  IdPart(name="id_injection_window", first_column=78, last_column=78, type="letter"),
                  IdPart(name="id_card_number", first_column=79, last_column=80, type="int", zero_pad=False)),
        number_style="fortran_e", blocks=(BlockLayout(block="dataset", cards=6, first_card=1),),
    ),
    "pfp": DeckFormat(
        kind="pfp", title="Powered-flight processor cards", citation="table A-II and MSC card format (appendix)",
        id_parts=(_YEAR, _DAY, _OPP, _CARD3), number_style="msc", launch_days=10, opportunities=2,
        blocks=(
            BlockLayout(block="targeting", cards=23, first_card=1, per_day=True, per_opportunity=True),
            BlockLayout(block="restart", cards=4, first_card=461, per_day=True, per_opportunity=True),
            BlockLayout(block="azimuth", cards=8, first_card=541, per_day=True),
        ),
    ),
    "preset_tape": _our_format("preset_tape", "MSFC PRESET tape, as card images", "table A-I (appendix)",
                               "T", "tape", len(_FLOWS[("preset_tape", "tape")])),
    "pfp_constants": _our_format("pfp_constants", "Powered-flight processor IGM constants", "table X (p. 19 ff.)",
                                 "K", "constants", len(_FLOWS[("pfp_constants", "constants")])),
    "sa203_preset": _our_format("sa203_preset", "SA-203 IGM, navigation and vehicle presets",
                                "SA-203 MDD section III.B (seed 000)", "S", "presets",
                                len(_FLOWS[("sa203_preset", "presets")])),
}
_MARKERS = {f.marker: f.kind for f in DECK_FORMATS.values() if f.marker}


def field_defs(kind: str, block: str | None = None) -> tuple[FieldDef, ...]:
    """The declared fields of a deck kind (one block, or all blocks in card order)."""
    fmt = _format(kind)
    blocks = [b.block for b in fmt.blocks] if block is None else [block]
    return tuple(f for b in blocks for f in _FLOWS[(kind, b)])


def _format(kind: str) -> DeckFormat:
    try:
        return DECK_FORMATS[kind]
    except KeyError:
        raise CardDeckError(f"unknown deck kind {kind!r}; expected one of {sorted(DECK_FORMATS)}") from None


@dataclass(frozen=True, slots=True)
class _Slot:
    card_number: int
    block: str
    group: int
    opportunity_slot: int
    fields: tuple[FieldDef, FieldDef, FieldDef, FieldDef]
    first_of_block: bool


def _block_cards(kind: str, block: str) -> list[tuple[FieldDef, ...]]:
    flow = list(_FLOWS[(kind, block)])
    while len(flow) % 4:
        flow.append(_unused(kind, block, len(flow) + 1))
    return [tuple(flow[i:i + 4]) for i in range(0, len(flow), 4)]


def _slots(fmt: DeckFormat) -> dict[int, _Slot]:
    """Every card the layout expects, by card number (not used for ``tli_mcc``)."""
    out: dict[int, _Slot] = {}
    for b in fmt.blocks:
        cards = _block_cards(fmt.kind, b.block)
        n = b.first_card
        days = range(1, fmt.launch_days + 1) if b.per_day else [0]
        opps = range(1, fmt.opportunities + 1) if b.per_opportunity else [0]
        for day in days:
            for opp in opps:
                for k, fields in enumerate(cards):
                    out[n] = _Slot(n, b.block, max(day, 1), opp, fields, k == 0)  # type: ignore[arg-type]
                    n += 1
    return out


# ---- numbers ------------------------------------------------------------------------------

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


# ---- reading ------------------------------------------------------------------------------


def _read_source(source: str | bytes | Path) -> tuple[str, str]:
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and len(source) < 1024 and Path(source).is_file()):
        path = Path(source)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise CardDeckError(f"cannot read deck {path}: {exc}") from exc
        name = str(path)
    elif isinstance(source, bytes):
        data, name = source, "<bytes>"
    elif isinstance(source, str):
        if "\n" not in source and len(source.rstrip("\r")) < CARD_WIDTH_COLUMNS - 8:
            raise CardDeckError(f"no deck file {source!r} (and too short to be a card image)")
        return source, "<text>"
    else:
        raise CardDeckError(f"expected a path, text or bytes, got {type(source).__name__}")
    if b"\x00" in data:
        raise CardDeckError(f"{name} is not a card deck: it holds NUL bytes (binary data)")
    try:
        return data.decode("utf-8"), name
    except UnicodeDecodeError as exc:
        raise CardDeckError(f"{name} is not a card deck: byte {exc.start} is not text") from None


def _split_cards(text: str, name: str) -> tuple[list[str], str, bool]:
    """The card lines, the line end (``\n`` or ``\r\n``), and whether the last line ends."""
    newline = "\r\n" if "\r\n" in text else "\n"
    lines = text.split(newline)
    final = bool(lines) and lines[-1] == ""
    if final:
        lines.pop()
    if not any(line.strip() for line in lines):
        raise CardDeckError(f"{name} is not a card deck: it holds no cards")
    return lines, newline, final


def _detect(lines: list[str], name: str) -> DeckFormat:
    votes: dict[str, int] = {}
    for line in lines:
        ident = line.ljust(CARD_WIDTH_COLUMNS)[ID_COLUMNS[0] - 1:ID_COLUMNS[1]]
        if not ident[:5].isdigit():
            continue
        c74, c78 = ident[5], ident[9]
        if c74.isdigit() and c78.isalpha() and ident[6:9].isdigit():
            kind = "tli_mcc"
        elif c74 in _MARKERS:
            kind = _MARKERS[c74]
        elif c74.isdigit() and ident[6:9].isdigit():
            kind = "pfp"
        else:
            continue
        votes[kind] = votes.get(kind, 0) + 1
    if not votes:
        raise CardDeckError(
            f"{name} is not a card deck this reader knows: no card carries an identification in "
            f"columns 69-80 like 693411108P1 (table II), 693410001 (table A-II) or 66186K001 (lvdc decks)"
        )
    return DECK_FORMATS[max(votes, key=lambda k: votes[k])]


class _Issues:
    def __init__(self, deck: str):
        self.deck = deck
        self.rows: list[tuple] = []

    def add(self, card: int, first: int, last: int, kind: str, message: str) -> None:
        self.rows.append((self.deck, card, first, last, kind, message))

    def frame(self) -> pd.DataFrame:
        df = pd.DataFrame(self.rows, columns=list(ISSUE_COLUMNS))
        df = df.astype({"card": "int64", "first_column": "int64", "last_column": "int64"})
        return df.sort_values(["card", "first_column"], kind="stable").reset_index(drop=True)


@dataclass(slots=True)
class _Card:
    card: int
    line: str
    fields: list[str]
    ident: str
    id_values: dict[str, object]
    id_ok: bool
    slot: _Slot | None = None
    card_number: int = 0
    values: list[float] = field(default_factory=lambda: [math.nan] * 4)
    bad_field: list[bool] = field(default_factory=lambda: [False] * 4)


def _parse_id(ident: str, fmt: DeckFormat) -> tuple[dict[str, object], list[tuple[int, int, str]]]:
    """Identification parts, and (first, last, message) for each malformed part."""
    values: dict[str, object] = {}
    problems: list[tuple[int, int, str]] = []
    for p in fmt.id_parts:
        raw = ident[p.first_column - ID_COLUMNS[0]:p.last_column - ID_COLUMNS[0] + 1]
        s = raw.strip() if not p.zero_pad else raw
        if p.type == "int":
            if s.isdigit() and (p.zero_pad or raw.rstrip() == s):
                values[p.name] = int(s)
            else:
                values[p.name] = None
                problems.append((p.first_column, p.last_column,
                                 f"identification {p.name[3:]} {raw!r} is not {p.width} digits"))
        elif p.type == "letter":
            values[p.name] = raw if raw.isalpha() else None
            if not raw.isalpha():
                problems.append((p.first_column, p.last_column,
                                 f"identification injection window {raw!r} is not a letter"))
        else:  # marker
            values[p.name] = raw
            if raw != fmt.marker:
                problems.append((p.first_column, p.last_column,
                                 f"identification deck letter {raw!r}, expected {fmt.marker!r} ({fmt.kind})"))
    tail = ident[fmt.id_width:]
    if tail.strip():
        problems.append((ID_COLUMNS[0] + fmt.id_width, ID_COLUMNS[1],
                         f"identification has {tail.strip()!r} past its {fmt.id_width} columns"))
    return values, problems


def _read_card(card: int, line: str, fmt: DeckFormat, issues: _Issues) -> _Card:
    if len(line) != CARD_WIDTH_COLUMNS:
        lo, hi = sorted((len(line) + 1, CARD_WIDTH_COLUMNS))
        if len(line) > CARD_WIDTH_COLUMNS:
            lo, hi = CARD_WIDTH_COLUMNS + 1, len(line)
        issues.add(card, lo, hi, "width", f"card is {len(line)} columns, expected {CARD_WIDTH_COLUMNS}")
    padded = line.ljust(CARD_WIDTH_COLUMNS)[:CARD_WIDTH_COLUMNS]
    fields = [padded[a - 1:b] for a, b in FIELD_COLUMNS]
    ident = padded[ID_COLUMNS[0] - 1:]
    values, problems = _parse_id(ident, fmt)
    if ident.strip() and ident[0] == " ":
        issues.add(card, ID_COLUMNS[0], ID_COLUMNS[1], "justification",
                   f"identification {ident!r} is not left-justified in columns 69-80")
        values, problems = _parse_id(ident.lstrip().ljust(12), fmt)
    for lo, hi, msg in problems:
        issues.add(card, lo, hi, "identification", msg)
    c = _Card(card, line, fields, ident, values, id_ok=not problems)
    # A value that runs across a field boundary (a field punched one column off) shows as a
    # non-blank column on both sides of the boundary; neither field can then be trusted.
    for k in range(3):
        left, right = fields[k], fields[k + 1]
        if left[-1] != " " and right[0] != " ":
            a = FIELD_COLUMNS[k][1] - len(left.split(" ")[-1]) + 1
            run_right = right.split(" ")[0]
            b = FIELD_COLUMNS[k + 1][0] + len(run_right) - 1
            issues.add(card, a, b, "width",
                       f"value {padded[a - 1:b]!r} runs across the boundary of fields {k + 1} and {k + 2} "
                       f"(columns {FIELD_COLUMNS[k][1]}/{FIELD_COLUMNS[k + 1][0]})")
            c.bad_field[k] = c.bad_field[k + 1] = True
    return c


def _decode_fields(c: _Card, issues: _Issues) -> None:
    slot = c.slot
    for k, (a, b) in enumerate(FIELD_COLUMNS):
        raw = c.fields[k]
        fd = slot.fields[k] if slot else None
        typ = fd.type if fd else "reserved"  # a card with no place in the layout: numbers only
        s = raw.strip()
        if c.bad_field[k]:
            continue
        label = f"{fd.symbol or fd.name} (field {k + 1})" if fd else f"field {k + 1}"
        if typ == "text":
            if len(s) == 1 and s.isalpha():
                if raw[-1] == " ":
                    issues.add(c.card, a, b, "justification", f"{label} {s!r} is not right-justified")
            else:
                issues.add(c.card, a, b, "not_numeric", f"{label} {s!r} is not a one-letter injection window")
            continue
        if s == "":
            if typ in ("int", "real"):
                issues.add(c.card, a, b, "blank", f"{label} is blank; expected a number (zero if none)")
            continue
        parsed = _parse(s)
        if parsed is None:
            why = " (embedded blank)" if " " in s else ""
            issues.add(c.card, a, b, "not_numeric", f"{label} {s!r} is not a FORTRAN number{why}")
            continue
        value, has_point = parsed
        c.values[k] = value
        if raw[-1] == " ":
            issues.add(c.card, a, b, "justification", f"{label} {s!r} is not right-justified")
        if typ == "int" and not _INT.match(s):
            issues.add(c.card, a, b, "form", f"{label} {s!r}: expected an integer")
        elif typ == "real" and not has_point:
            issues.add(c.card, a, b, "form",
                       f"{label} {s!r} has no decimal point (an Ew.d read would scale it by 10^-d)")
        if fd and not (fd.minimum <= value <= fd.maximum):
            unit = f" {fd.unit}" if fd.unit else ""
            issues.add(c.card, a, b, "range",
                       f"{label} {value!r}{unit} outside [{fd.minimum:g}, {fd.maximum:g}]{unit}")


def _id_col(fmt: DeckFormat, part: str) -> tuple[int, int]:
    for p in fmt.id_parts:
        if p.name == part:
            return p.first_column, p.last_column
    return ID_COLUMNS


def _missing_runs(numbers: list[int]) -> list[tuple[int, int]]:
    runs: list[tuple[int, int]] = []
    for n in numbers:
        if runs and runs[-1][1] == n - 1:
            runs[-1] = (runs[-1][0], n)
        else:
            runs.append((n, n))
    return runs


def _assign_numbered(cards: list[_Card], fmt: DeckFormat, issues: _Issues) -> None:
    slots = _slots(fmt)
    total = len(slots)
    seen: set[int] = set()
    highest = 0
    prev = 0
    for c in cards:
        n = c.id_values.get("id_card_number")
        if not isinstance(n, int):
            n = prev + 1  # unreadable number: take the card as the next in sequence
        if n > total or n < 1:
            issues.add(c.card, *_id_col(fmt, "id_card_number"), "extra",
                       f"card number {n} is outside the layout's cards 1-{total}")
            c.card_number = n
            prev = n
            continue
        if n in seen:
            issues.add(c.card, *_id_col(fmt, "id_card_number"), "duplicate", f"card number {n} appears again")
        elif n < highest:
            issues.add(c.card, *_id_col(fmt, "id_card_number"), "order",
                       f"card number {n} comes after card number {highest}")
        seen.add(n)
        highest = max(highest, n)
        c.slot, c.card_number, prev = slots[n], n, n
    missing = sorted(set(slots) - seen)
    for lo, hi in _missing_runs(missing):
        what = f"card {lo}" if lo == hi else f"cards {lo}-{hi}"
        issues.add(lo, 1, CARD_WIDTH_COLUMNS, "missing", f"{what} of {total} missing ({slots[lo].block} block)")


_TLI_KEY = ("id_year", "id_day_of_year", "id_opportunity", "id_launch_azimuth_deg", "id_injection_window")


def _assign_tli(cards: list[_Card], fmt: DeckFormat, issues: _Issues) -> None:
    per_set = fmt.blocks[0].cards
    cards_fields = _block_cards(fmt.kind, "dataset")
    group = 0
    key: tuple | None = None
    prev = 0
    first_card = 0
    members: dict[int, list[tuple[_Card, tuple]]] = {}

    def close(last: int, at_card: int) -> None:
        if key is not None and last < per_set:
            what = f"card {last + 1}" if last + 1 == per_set else f"cards {last + 1}-{per_set}"
            issues.add(at_card, 1, CARD_WIDTH_COLUMNS, "missing",
                       f"data set {group} (begun at card {first_card}) lacks {what}")

    for c in cards:
        n = c.id_values.get("id_card_number")
        if not isinstance(n, int):
            n = prev + 1
        ckey = tuple(c.id_values.get(k) for k in _TLI_KEY)
        new = key is None or n == 1 or (ckey != key and n <= prev)
        if new:
            close(prev, c.card)
            group, key, first_card, prev = group + 1, ckey, c.card, 0
            if n > 1:
                issues.add(c.card, 1, CARD_WIDTH_COLUMNS, "missing",
                           f"data set {group} begins at card {n}; " +
                           ("card 1 missing" if n == 2 else f"cards 1-{n - 1} missing"))
        members.setdefault(group, []).append((c, ckey))
        if n < 1 or n > per_set:
            issues.add(c.card, *_id_col(fmt, "id_card_number"), "extra",
                       f"card number {n} is outside a data set's cards 1-{per_set}")
            c.card_number = n
            continue
        if not new:
            if n == prev:
                issues.add(c.card, *_id_col(fmt, "id_card_number"), "duplicate",
                           f"card number {n} appears twice in data set {group}")
            elif n < prev:
                issues.add(c.card, *_id_col(fmt, "id_card_number"), "order",
                           f"card number {n} comes after card number {prev} in data set {group}")
            elif n > prev + 1:
                what = f"card {prev + 1}" if n == prev + 2 else f"cards {prev + 1}-{n - 1}"
                issues.add(c.card, 1, CARD_WIDTH_COLUMNS, "missing", f"data set {group} lacks {what}")
        c.slot = _Slot(n, "dataset", group, 0, cards_fields[n - 1], n == 1)  # type: ignore[arg-type]
        c.card_number = n
        prev = max(prev, n)
    close(prev, cards[-1].card)
    # The cards of a data set repeat one identification (but their card numbers); the one most
    # of them carry is taken as right, and each card that differs is reported where it differs.
    for group, cs in members.items():
        for k, part in enumerate(_TLI_KEY):
            seen = [key[k] for _, key in cs if key[k] is not None]
            if not seen:
                continue
            ref = max(seen, key=seen.count)
            for c, key in cs:
                if key[k] is not None and key[k] != ref:
                    issues.add(c.card, *_id_col(fmt, part), "identification",
                               f"identification {part[3:]} {key[k]!r} disagrees with the {ref!r} of the "
                               f"other cards of data set {group}")


def _check_same_id(cards: list[_Card], fmt: DeckFormat, issues: _Issues, part: str, what: str,
                   digits: int) -> None:
    """Every card's identification ``part`` must equal the first one given in the deck."""
    first = None
    for c in cards:
        v = c.id_values.get(part)
        if first is None and isinstance(v, int):
            first = v
        elif isinstance(v, int) and v != first:
            issues.add(c.card, *_id_col(fmt, part), "identification",
                       f"identification {what} {v:0{digits}d} differs from the deck's {first:0{digits}d}")


def _check_tli(cards: list[_Card], fmt: DeckFormat, issues: _Issues) -> None:
    _check_same_id(cards, fmt, issues, "id_year", "year", 2)
    last_key = None
    for c in cards:
        if not (c.slot and c.slot.card_number == 1):
            continue
        v = c.values
        checks = (
            ("id_day_of_year", v[0], "launch day"),
            ("id_opportunity", v[1], "opportunity"),
            ("id_launch_azimuth_deg", round(v[2]) if math.isfinite(v[2]) else v[2], "launch azimuth (rounded)"),
        )
        for part, content, what in checks:
            idv = c.id_values.get(part)
            if isinstance(idv, int) and math.isfinite(content) and idv != content:
                k = ("id_day_of_year", "id_opportunity", "id_launch_azimuth_deg").index(part)
                issues.add(c.card, *_id_col(fmt, part), "identification",
                           f"identification {part[3:]} {idv} disagrees with the card's {what} "
                           f"{content:g} (columns {FIELD_COLUMNS[k][0]}-{FIELD_COLUMNS[k][1]})")
        window = c.fields[3].strip()
        idw = c.id_values.get("id_injection_window")
        if isinstance(idw, str) and len(window) == 1 and window.isalpha() and idw != window:
            issues.add(c.card, *_id_col(fmt, "id_injection_window"), "identification",
                       f"identification injection window {idw!r} disagrees with the card's {window!r} "
                       f"(columns 52-68)")
        # Data sets are ordered by launch day, then launch azimuth, the second opportunity
        # before the first (p. 2, "The data sets will be ordered on the cards as follows").
        if all(math.isfinite(x) for x in v[:3]):
            order_key = (v[0], v[2], -v[1])
            if last_key is not None and order_key < last_key:
                issues.add(c.card, 1, 51, "order",
                           f"data set (day {v[0]:g}, azimuth {v[2]:g}, opportunity {v[1]:g}) comes after "
                           f"(day {last_key[0]:g}, azimuth {last_key[1]:g}, opportunity {-last_key[2]:g})")
            last_key = order_key


def _check_numbered(cards: list[_Card], fmt: DeckFormat, issues: _Issues) -> None:
    placed = [c for c in cards if c.slot is not None]
    _check_same_id(placed, fmt, issues, "id_year", "year", 2)
    if fmt.kind != "pfp":
        _check_same_id(placed, fmt, issues, "id_day_of_year", "day", 3)
        return
    # Table A-II: a block's first card carries its launch day and opportunity; every card of
    # the block repeats them in its identification, and the opportunity matches its position.
    blocks: dict[tuple[str, int, int], list[_Card]] = {}
    for c in placed:
        s = c.slot
        blocks.setdefault((s.block, s.group, s.opportunity_slot), []).append(c)
    heads: dict[int, list[_Card]] = {}  # launch day index -> block head cards carrying its day
    for (block, group, opp), members in blocks.items():
        members.sort(key=lambda c: c.slot.card_number)
        head = members[0] if members[0].slot.first_of_block else None
        empty = all(v == 0.0 for c in members for v in c.values)
        if head is None:
            continue
        content_day = head.values[0]
        if block != "azimuth":
            content_opp = head.values[1]
            if math.isfinite(content_opp) and content_opp != opp and not (empty and content_opp == 0.0):
                issues.add(head.card, 18, 34, "consistency",
                           f"opportunity {content_opp:g} on card {head.slot.card_number}, whose position "
                           f"is opportunity {opp} of launch day {group}")
        if math.isfinite(content_day) and not empty:
            heads.setdefault(group, []).append(head)
        head_day = head.id_values.get("id_day_of_year")
        if isinstance(head_day, int) and math.isfinite(content_day) and head_day != content_day:
            issues.add(head.card, *_id_col(fmt, "id_day_of_year"), "identification",
                       f"identification day {head_day:03d} disagrees with the card's launch day "
                       f"{content_day:g} (columns 1-17)")
        for c in members:
            d, o = c.id_values.get("id_day_of_year"), c.id_values.get("id_opportunity")
            if c is not head and isinstance(d, int) and isinstance(head_day, int) and d != head_day:
                issues.add(c.card, *_id_col(fmt, "id_day_of_year"), "identification",
                           f"identification day {d:03d} disagrees with day {head_day:03d} of card "
                           f"{head.slot.card_number}, which begins its block")
            if isinstance(o, int) and o != opp:
                issues.add(c.card, *_id_col(fmt, "id_opportunity"), "identification",
                           f"identification opportunity {o} disagrees with the card's position "
                           f"(card {c.slot.card_number} is opportunity {opp} of launch day {group})")
    # The blocks of one launch day agree on its day of year (the most common one is taken as
    # right), and launch days ascend through the deck; empty days are skipped.
    day_of_group: dict[int, float] = {}
    for group, hs in sorted(heads.items()):
        days = [h.values[0] for h in hs]
        ref = max(days, key=days.count)
        day_of_group[group] = ref
        for h in hs:
            if h.values[0] != ref:
                issues.add(h.card, 1, 17, "consistency",
                           f"launch day {h.values[0]:g} on card {h.slot.card_number}, but {ref:g} on the "
                           f"other cards of launch day {group} of the window")
    ordered = sorted(day_of_group.items())
    for (g0, d0), (g1, d1) in zip(ordered, ordered[1:]):
        if d1 <= d0:
            head = min(heads[g1], key=lambda c: c.slot.card_number)
            issues.add(head.card, 1, 17, "order",
                       f"launch day {d1:g} (launch day {g1} of the window) does not follow {d0:g}")


def _check_ascending(cards: list[_Card], fmt: DeckFormat, issues: _Issues) -> None:
    """t_D values ascend (MSC card format rule 4; table A-I positions 61-113 and 268-282)."""
    tables: dict[tuple, list[tuple[int, float, int, int, int, str]]] = {}
    entries: dict[tuple, dict[int, bool]] = {}
    n_azimuths = None
    for c in cards:
        if c.slot is None:
            continue
        for k, fd in enumerate(c.slot.fields):
            if fd.name == "number_of_azimuths" and math.isfinite(c.values[k]):
                n_azimuths = int(c.values[k])
            key = (c.slot.block, c.slot.group, c.slot.opportunity_slot)
            if fd.index and fd.type == "real":
                nonzero = entries.setdefault(key, {})
                nonzero[fd.index] = nonzero.get(fd.index, False) or (c.values[k] != 0.0)
            if fd.ascending:
                tables.setdefault(key + (fd.name,), []).append(
                    (fd.index, c.values[k], c.card, *FIELD_COLUMNS[k], fd.symbol))
    for key, vals in tables.items():
        vals.sort()
        if fmt.kind == "pfp":
            used = entries.get(key[:3], {})
            vals = [v for v in vals if used.get(v[0], True)]  # all-zero entries pad the table
        elif key[3] == "t_d_s" and n_azimuths and 0 < n_azimuths <= len(vals):
            vals = vals[:n_azimuths]
        else:
            while vals and vals[-1][1] == 0.0:
                vals.pop()
        for (i0, v0, *_), (i1, v1, card, a, b, sym) in zip(vals, vals[1:]):
            if math.isfinite(v0) and math.isfinite(v1) and v1 <= v0:
                issues.add(card, a, b, "t_d_order",
                           f"{sym}[{i1}] = {v1!r} does not ascend from {sym}[{i0}] = {v0!r}")


# ---- the result ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DeckResult:
    """A decoded deck.

    ``table`` has one row per field of every card read (``TABLE_COLUMNS``: the card, the
    field's columns, the declared symbol, name and unit, the value and its exact 17-column
    text, and the card's identification and its parts). ``cards`` has one row per card read.
    ``issues`` has one row per problem (``ISSUE_COLUMNS``); an empty ``issues`` means valid.
    """

    kind: str
    source: str
    table: pd.DataFrame
    cards: pd.DataFrame
    issues: pd.DataFrame

    @property
    def valid(self) -> bool:
        return self.issues.empty

    def values(self) -> dict[str, float]:
        """``{name: value}`` for the decoded numbers, the name qualified where it repeats.

        ``name[i]`` for entry *i* of a table (PRESET tape), ``name[set]`` for table II data set
        *set*, ``name[day,opportunity]`` / ``name[day,opportunity,i]`` for table A-II (launch day
        1-10 of the window, opportunity 0 for the per-day cards 541-620).
        """
        t = self.table
        t = t[t["type"].isin(["int", "real"]) & t["value"].notna()]
        out: dict[str, float] = {}
        for n, i, g, o, v in zip(t["name"], t["index"], t["group"], t["opportunity_slot"], t["value"]):
            where = [str(x) for x in {"pfp": (g, o), "tli_mcc": (g,)}.get(self.kind, ()) + ((i,) if i else ())]
            out[f"{n}[{','.join(where)}]" if where else n] = float(v)
        return out


def _dtype(col: str) -> str:
    if col == "value":
        return "float64"
    if col in ("card", "card_number", "group", "opportunity_slot", "field", "first_column",
               "last_column", "position", "index"):
        return "int64"
    if col.startswith("id_") and col not in _ID_TEXT_PARTS and col != "id_text":
        return "Int64"
    return "object"


def _frame(rows: list[dict], columns: Sequence[str]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=list(columns))
    return df.astype({c: _dtype(c) for c in columns})


def decode_deck(source: str | bytes | Path, *, kind: str | None = None, fragment: bool = False) -> DeckResult:
    """Decode a card deck.

    Parameters
    ----------
    source
        A path to a deck file, or the deck itself as text or bytes (80-column lines).
    kind
        One of ``DECK_FORMATS``; detected from the identification field when omitted.
    fragment
        The input is a few cards out of a deck (such as the lone example card 5 of table II):
        cards the layout expects before, after or between them are not reported missing.

    Raises
    ------
    CardDeckError
        Only when the input cannot be read as a card deck at all (missing file, binary data,
        no cards, no recognisable identification). Everything else is an issue row.
    """
    text, name = _read_source(source)
    lines, newline, final_newline = _split_cards(text, name)
    fmt = _detect(lines, name) if kind is None else _format(kind)
    issues = _Issues(name)
    cards = [_read_card(i + 1, line, fmt, issues) for i, line in enumerate(lines)]
    assign = _assign_tli if fmt.kind == "tli_mcc" else _assign_numbered
    if fragment:
        sub = _Issues(name)
        assign(cards, fmt, sub)
        issues.rows += [r for r in sub.rows if r[4] != "missing"]
    else:
        assign(cards, fmt, issues)
    for c in cards:
        _decode_fields(c, issues)
    if fmt.kind == "tli_mcc":
        _check_tli(cards, fmt, issues)
    else:
        _check_numbered(cards, fmt, issues)
    _check_ascending(cards, fmt, issues)
    rows, card_rows = [], []
    for c in cards:
        ids = {k: c.id_values.get(k) for k in _ID_VALUE_COLUMNS}
        s = c.slot
        base = dict(deck=fmt.kind, card=c.card, card_number=c.card_number, block=s.block if s else "",
                    group=s.group if s else 0, opportunity_slot=s.opportunity_slot if s else 0)
        card_rows.append({**base, "line": c.line, "id_text": c.ident, **ids})
        for k, (a, b) in enumerate(FIELD_COLUMNS):
            fd = s.fields[k] if s else None
            rows.append({**base, "field": k + 1, "first_column": a, "last_column": b,
                         "position": fd.position if fd else 0, "symbol": fd.symbol if fd else "",
                         "name": fd.name if fd else "", "unit": fd.unit if fd else "",
                         "type": fd.type if fd else "real", "index": fd.index if fd else 0,
                         "value": c.values[k], "text": c.fields[k], "id_text": c.ident, **ids})
    table = _frame(rows, TABLE_COLUMNS)
    # How the lines ended, so that encode_deck gives the same bytes back.
    table.attrs.update(newline=newline, final_newline=final_newline)
    card_cols = ("deck", "card", "card_number", "block", "group", "opportunity_slot", "line", "id_text",
                 *_ID_VALUE_COLUMNS)
    return DeckResult(fmt.kind, name, table, _frame(card_rows, card_cols), issues.frame())


# ---- writing ------------------------------------------------------------------------------


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _missing(v: object) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v))


def _encode_field(typ: str, value: float, text: object, style: str, where: str) -> str:
    if isinstance(text, str) and len(text) == _FIELD_WIDTH:
        if typ == "text":
            return text
        # NaN means "no value was decoded" (a blank, unreadable or straddled field): the text
        # is then all there is, and is kept.
        parsed = _parse(text.strip())
        if math.isnan(value) or (parsed is not None and _same(parsed[0], value)):
            return text
    if typ == "text":
        s = text.strip() if isinstance(text, str) else ""
        return s.rjust(_FIELD_WIDTH)
    if math.isnan(value):
        return " " * _FIELD_WIDTH
    if typ == "int":
        if value != int(value):
            raise CardDeckError(f"{where}: {value!r} is not an integer")
        return str(int(value)).rjust(_FIELD_WIDTH)
    try:
        return format_number(value, style).rjust(_FIELD_WIDTH)
    except CardDeckError as exc:
        raise CardDeckError(f"{where}: {exc}") from None


def _encode_id(fmt: DeckFormat, id_text: object, parts: Mapping[str, object]) -> str:
    if isinstance(id_text, str) and len(id_text) == ID_COLUMNS[1] - ID_COLUMNS[0] + 1:
        got, _ = _parse_id(id_text, fmt)
        if all(_missing(parts.get(k)) and got.get(k) is None or got.get(k) == parts.get(k)
               for k in got):
            return id_text
    out = []
    for p in fmt.id_parts:
        v = parts.get(p.name)
        if p.type == "marker":
            s = fmt.marker
        elif _missing(v):
            s = " " * p.width
        elif p.type == "letter":
            s = str(v)
        else:
            s = str(int(v)).zfill(p.width) if p.zero_pad else str(int(v)).ljust(p.width)
        if len(s) != p.width:
            raise CardDeckError(f"identification {p.name[3:]} {v!r} does not fit columns "
                                f"{p.first_column}-{p.last_column}")
        out.append(s)
    return "".join(out).ljust(ID_COLUMNS[1] - ID_COLUMNS[0] + 1)


def encode_deck(table: DeckResult | pd.DataFrame) -> str:
    """Punch a deck: the inverse of :func:`decode_deck`.

    ``table`` is a :class:`DeckResult` or its ``table`` (for instance read back from Parquet, or
    made by :func:`blank_table` and filled in). A field whose 17-column ``text`` still reads as
    its ``value``, or whose value is NaN (nothing decoded), is written as that text, byte for
    byte; otherwise the value is written in the deck's number style (:func:`format_number`).
    An identification is kept the same way unless its parts (``id_*`` columns) were changed.
    Returns the cards, one line each, ended with ``\\n`` (or as the decoded deck's lines were:
    ``table.attrs["newline"]`` and ``table.attrs["final_newline"]``).
    """
    df = table.table if isinstance(table, DeckResult) else table
    need = {"deck", "card", "field", "type", "value"}
    if not need <= set(df.columns):
        raise CardDeckError(f"a deck table needs columns {sorted(need)}; missing {sorted(need - set(df.columns))}")
    if df.empty:
        raise CardDeckError("the deck table has no cards")
    kinds = df["deck"].unique()
    if len(kinds) != 1:
        raise CardDeckError(f"a deck table holds one deck kind, found {sorted(map(str, kinds))}")
    fmt = _format(str(kinds[0]))
    attrs = dict(df.attrs)
    df = df.sort_values(["card", "field"], kind="stable")
    lines = []
    cols = {c: df[c].to_numpy() if c in df.columns else np.full(len(df), None, dtype=object)
            for c in ("card", "field", "type", "value", "text", "id_text", *_ID_VALUE_COLUMNS)}
    rows_by_card: dict[int, list[int]] = {}
    for i, card in enumerate(cols["card"]):
        rows_by_card.setdefault(int(card), []).append(i)
    for card, idx in rows_by_card.items():
        fields = [" " * _FIELD_WIDTH] * 4
        for i in idx:
            k = int(cols["field"][i]) - 1
            value = cols["value"][i]
            value = math.nan if _missing(value) else float(value)
            fields[k] = _encode_field(str(cols["type"][i]), value, cols["text"][i], fmt.number_style,
                                      f"card {card} field {k + 1}")
        i0 = idx[0]
        parts = {k: (None if _missing(cols[k][i0]) else cols[k][i0]) for k in _ID_VALUE_COLUMNS}
        lines.append("".join(fields) + _encode_id(fmt, cols["id_text"][i0], parts))
    newline = attrs.get("newline", "\n")
    return newline.join(lines) + (newline if attrs.get("final_newline", True) else "")


def validate_deck(deck: str | bytes | Path | DeckResult | pd.DataFrame, *, kind: str | None = None) -> pd.DataFrame:
    """The issue rows of a deck (empty when valid): a deck file or text, a result, or a table."""
    if isinstance(deck, DeckResult):
        return deck.issues
    if isinstance(deck, pd.DataFrame):
        return decode_deck(encode_deck(deck), kind=kind or str(deck["deck"].iloc[0])).issues
    return decode_deck(deck, kind=kind).issues


def blank_table(kind: str, *, year: int, day_of_year: int = 0, launch_days: Sequence[int] = (),
                datasets: Sequence[Mapping[str, object]] = ()) -> pd.DataFrame:
    """A deck table with every card of the layout and no values yet, ready to fill and encode.

    ``pfp``: ``launch_days`` lists up to 10 launch days (day of year); their blocks get their
    day and opportunity fields and zeros elsewhere, the other days are empty (all zero, MSC
    rule 3). ``tli_mcc``: ``datasets`` lists dicts with ``launch_day_of_year``, ``opportunity``,
    ``launch_azimuth_deg`` and ``injection_window``. Other kinds: ``year`` and ``day_of_year``
    go in every identification; values are NaN until filled.
    """
    fmt = _format(kind)
    rows: list[dict] = []

    def add(card: int, card_number: int, slot: _Slot, values: Sequence[float], texts: Sequence[object],
            ids: Mapping[str, object]) -> None:
        for k, (a, b) in enumerate(FIELD_COLUMNS):
            fd = slot.fields[k]
            rows.append(dict(deck=kind, card=card, card_number=card_number, block=slot.block,
                             group=slot.group, opportunity_slot=slot.opportunity_slot, field=k + 1,
                             first_column=a, last_column=b, position=fd.position, symbol=fd.symbol,
                             name=fd.name, unit=fd.unit, type=fd.type, index=fd.index, value=values[k],
                             text=texts[k], id_text=None, **{c: ids.get(c) for c in _ID_VALUE_COLUMNS}))

    if kind == "tli_mcc":
        cards_fields = _block_cards(kind, "dataset")
        card = 0
        for g, ds in enumerate(datasets, start=1):
            day, opp = int(ds["launch_day_of_year"]), int(ds["opportunity"])
            az, window = float(ds["launch_azimuth_deg"]), str(ds["injection_window"])
            ids = dict(id_year=year, id_day_of_year=day, id_opportunity=opp,
                       id_launch_azimuth_deg=int(round(az)), id_injection_window=window)
            for n, fields in enumerate(cards_fields, start=1):
                card += 1
                slot = _Slot(n, "dataset", g, 0, fields, n == 1)  # type: ignore[arg-type]
                values = [float(day), float(opp), az, math.nan] if n == 1 else [math.nan] * 4
                texts = [None, None, None, window] if n == 1 else [None] * 4
                add(card, n, slot, values, texts, {**ids, "id_card_number": n})
        return _frame(rows, TABLE_COLUMNS)
    days = list(launch_days)
    if len(days) > fmt.launch_days:
        raise CardDeckError(f"{kind} holds {fmt.launch_days} launch days, got {len(days)}")
    for n, slot in sorted(_slots(fmt).items()):
        if kind == "pfp":
            day = days[slot.group - 1] if slot.group <= len(days) else 0
            values = [0.0] * 4
            if slot.first_of_block and day:
                values[0] = float(day)
                if slot.block != "azimuth":
                    values[1] = float(slot.opportunity_slot)
            ids = dict(id_year=year, id_day_of_year=day, id_opportunity=slot.opportunity_slot)
        else:
            values = [math.nan] * 4
            ids = dict(id_year=year, id_day_of_year=day_of_year, id_marker=fmt.marker)
        add(n, n, slot, values, [None] * 4, {**ids, "id_card_number": n})
    return _frame(rows, TABLE_COLUMNS)


def presets_from_deck(deck: str | bytes | Path | DeckResult, *, strict: bool = True) -> dict[str, float]:
    """Flat scenario keys and values from a preset deck (``sa203_preset`` or ``pfp_constants``).

    The keys are declared in ``data/rtcc_cards.csv`` (column ``key``), e.g.
    ``igm.terminal_velocity_m_s -> 7792.1414``: the ``section.key`` names of the simulator's
    ``lvdc/simulator/data/sa203.toml`` (a list entry is ``key[i]``; an ``int`` field comes back as
    an int). With ``strict`` (the default) a deck with any issue row raises
    :class:`CardDeckError`: presets from a damaged deck cannot be used at all.
    """
    result = deck if isinstance(deck, DeckResult) else decode_deck(deck)
    if result.kind not in ("sa203_preset", "pfp_constants"):
        raise CardDeckError(f"{result.source} is a {result.kind} deck; presets come from "
                            f"sa203_preset or pfp_constants decks")
    if strict and not result.issues.empty:
        first = result.issues.iloc[0]
        raise CardDeckError(
            f"{result.source}: {len(result.issues)} problem(s), first at card {first.card} columns "
            f"{first.first_column}-{first.last_column}: {first.message}"
        )
    keys = {f.name: f.key for f in field_defs(result.kind) if f.key}
    t = result.table
    out: dict[str, float] = {}
    for name, typ, value in zip(t["name"], t["type"], t["value"]):
        if name in keys and math.isfinite(value):
            out[keys[name]] = int(value) if typ == "int" else float(value)
    return out
