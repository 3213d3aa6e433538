"""A decoded card deck (:class:`DeckResult`) and its JSON shape (``lvdc cards ... --json``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

__all__ = ["DeckResult"]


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

    def to_dict(self, *, content: bool = True) -> dict:
        """The deck as plain JSON-ready values: what ``lvdc cards decode --json`` prints.

        ``{"kind", "source", "valid", "cards", "fields", "issues"}``: one dict per card (without
        its line), per field (its columns, declared symbol, name and unit, value and text) and per
        issue row; NaN and missing values become ``None``. Without ``content`` only the kind,
        source, validity and issue rows (``lvdc cards validate --json``).
        """
        head = {"kind": self.kind, "source": self.source, "valid": self.valid}
        if not content:
            return {**head, "issues": _records(self.issues)}
        return {**head, "cards": _records(self.cards.drop(columns=["deck", "line"])),
                "fields": _records(self.table[list(_JSON_FIELD_COLUMNS)]), "issues": _records(self.issues)}


#: The columns of ``table`` that :meth:`DeckResult.to_dict` gives per field.
_JSON_FIELD_COLUMNS = ("card", "card_number", "block", "group", "opportunity_slot", "field", "first_column",
                       "last_column", "symbol", "name", "unit", "index", "value", "text")


def _records(df: pd.DataFrame) -> list[dict]:
    return [{c: _plain(v) for c, v in row.items()} for row in df.astype(object).to_dict("records")]


def _plain(v):
    """A table cell as a JSON value: NaN and missing as None, NumPy scalars as Python ones."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    return v.item() if hasattr(v, "item") else v
