"""Reading card decks: decode_deck, its checks, and the issue rows (``ISSUE_KINDS``).

Decoding keeps each field's exact 17-column text beside its value (so :mod:`lvdc.rtcc.write`
gives the deck back byte for byte). Problems inside a deck are issue rows (deck, card,
first_column, last_column, kind, message); :class:`~lvdc.errors.CardDeckError` is raised only
when the input is not a card deck at all.

>>> card = "".join(f.rjust(17) for f in ("0.7253621E+02", "0.10300832E+01", "0.45056623E+02",
...                                       "0.938E+02")) + "693411108P5 "
>>> r = decode_deck(card, kind="tli_mcc", fragment=True)
>>> r.table.loc[r.table.card_number == 5, ["name", "value", "unit"]].to_records(index=False).tolist()
[('dpsi_tei_deg', 72.53621, 'deg'), ('dv_tei_km_s', 1.0300832, 'km/s'), ('t_te_hr', 45.056623, 'hr'), ('i_fr_deg', 93.8, 'deg')]
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from lvdc.errors import CardDeckError
from lvdc.rtcc.formats import (
    _ID_VALUE_COLUMNS, CARD_WIDTH_COLUMNS, DECK_FORMATS, FIELD_COLUMNS, ID_COLUMNS, TABLE_COLUMNS,
    DeckFormat, _block_cards, _format, _frame, _MARKERS, _parse_id, _Slot, _slots,
)
from lvdc.rtcc.fortran import _INT, _parse
from lvdc.rtcc.result import DeckResult
from lvdc.rtcc.write import encode_deck

__all__ = ["ISSUE_COLUMNS", "ISSUE_KINDS", "decode_deck", "validate_deck"]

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


def validate_deck(deck: str | bytes | Path | DeckResult | pd.DataFrame, *, kind: str | None = None) -> pd.DataFrame:
    """The issue rows of a deck (empty when valid): a deck file or text, a result, or a table."""
    if isinstance(deck, DeckResult):
        return deck.issues
    if isinstance(deck, pd.DataFrame):
        return decode_deck(encode_deck(deck), kind=kind or str(deck["deck"].iloc[0])).issues
    return decode_deck(deck, kind=kind).issues
