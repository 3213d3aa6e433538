"""Simulator presets from an RTCC preset deck (``lvdc simulate --preset DECK``)."""

from __future__ import annotations

import math
from pathlib import Path

from lvdc.errors import CardDeckError
from lvdc.rtcc.formats import field_defs
from lvdc.rtcc.read import decode_deck
from lvdc.rtcc.result import DeckResult

__all__ = ["presets_from_deck"]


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
