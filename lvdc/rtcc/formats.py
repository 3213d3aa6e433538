"""RTCC card formats: the card's columns, and every deck kind's fields, declared as data.

``data/rtcc_cards.csv`` (table II, table A-II, table X and the SA-203 presets) and
``data/rtcc_preset_tape.csv`` (table A-I) declare what each 17-column field of a card means; the
same declaration serves :mod:`lvdc.rtcc.read` and :mod:`lvdc.rtcc.write`. ``DECK_FORMATS`` holds
each deck kind's identification layout, number style and card blocks (``docs/cards.md``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources

import pandas as pd

from lvdc.errors import CardDeckError

__all__ = [
    "CARD_WIDTH_COLUMNS", "FIELD_COLUMNS", "ID_COLUMNS", "TABLE_COLUMNS", "DECK_FORMATS",
    "FieldDef", "IdPart", "BlockLayout", "DeckFormat", "field_defs",
]

#: A card image is 80 columns (Hollerith card).
CARD_WIDTH_COLUMNS = 80
#: The four numeric fields, 1-based inclusive columns (table II and table A-II headings).
FIELD_COLUMNS: tuple[tuple[int, int], ...] = ((1, 17), (18, 34), (35, 51), (52, 68))
#: The identification field, left-justified (MSC card format rule 1).
ID_COLUMNS: tuple[int, int] = (69, 80)
_FIELD_WIDTH = 17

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
