"""Punching card decks: a deck table (decoded, or :func:`blank_table` filled in) back to cards.

``encode_deck(decode_deck(deck)) == deck`` byte for byte for any deck of 80-column cards: a field
whose 17-column text still reads as its value is written as that text.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from lvdc.errors import CardDeckError
from lvdc.rtcc.formats import (
    _FIELD_WIDTH, _ID_VALUE_COLUMNS, FIELD_COLUMNS, ID_COLUMNS, TABLE_COLUMNS, DeckFormat,
    _block_cards, _format, _frame, _parse_id, _Slot, _slots,
)
from lvdc.rtcc.fortran import _parse, format_number
from lvdc.rtcc.result import DeckResult

__all__ = ["encode_deck", "blank_table"]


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
