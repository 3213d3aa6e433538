"""RTCC preflight data (lvdc.rtcc): 80-column card decks and the MSFC PRESET tape, in and out."""

from lvdc.rtcc.read import (
    CARD_WIDTH_COLUMNS, DECK_FORMATS, FIELD_COLUMNS, ID_COLUMNS, ISSUE_COLUMNS, ISSUE_KINDS,
    TABLE_COLUMNS, BlockLayout, DeckFormat, DeckResult, FieldDef, IdPart, blank_table, decode_deck,
    encode_deck, field_defs, format_number, parse_fortran_number, presets_from_deck, validate_deck,
)

__all__ = [
    "CARD_WIDTH_COLUMNS", "FIELD_COLUMNS", "ID_COLUMNS", "ISSUE_COLUMNS", "ISSUE_KINDS",
    "TABLE_COLUMNS", "DECK_FORMATS", "FieldDef", "IdPart", "BlockLayout", "DeckFormat",
    "DeckResult", "parse_fortran_number", "format_number", "field_defs", "decode_deck",
    "encode_deck", "validate_deck", "blank_table", "presets_from_deck",
]
