"""RTCC preflight data (lvdc.rtcc): 80-column card decks and the MSFC PRESET tape, in and out.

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

The room, by stage: :mod:`~lvdc.rtcc.formats` (the card's columns and the declared fields),
:mod:`~lvdc.rtcc.fortran` (FORTRAN numbers), :mod:`~lvdc.rtcc.read` (``decode_deck``, checks,
issue rows), :mod:`~lvdc.rtcc.result` (``DeckResult`` and its JSON shape),
:mod:`~lvdc.rtcc.write` (``encode_deck``, ``blank_table``) and :mod:`~lvdc.rtcc.presets`
(simulator presets from a deck).
"""

from lvdc.rtcc.formats import (
    CARD_WIDTH_COLUMNS, DECK_FORMATS, FIELD_COLUMNS, ID_COLUMNS, TABLE_COLUMNS, BlockLayout,
    DeckFormat, FieldDef, IdPart, field_defs,
)
from lvdc.rtcc.fortran import format_number, parse_fortran_number
from lvdc.rtcc.presets import presets_from_deck
from lvdc.rtcc.read import ISSUE_COLUMNS, ISSUE_KINDS, decode_deck, validate_deck
from lvdc.rtcc.result import DeckResult
from lvdc.rtcc.write import blank_table, encode_deck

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
